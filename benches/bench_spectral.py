"""Spectral clustering: manigraph against scikit-learn on the same 6-D blobs.

    python benches/bench_spectral.py [--quick]

Prints wall time (best of 5), the speed ratio, the adjusted Rand index of both, and the k that
manigraph chose by itself (scikit-learn is told the true k).
"""

from __future__ import annotations

import argparse
import time

import manigraph as mg


def best_of(f, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    from sklearn.cluster import SpectralClustering as SkSpectral
    from sklearn.datasets import make_blobs
    from sklearn.metrics import adjusted_rand_score

    sizes = (200,) if args.quick else (200, 500, 1000)
    print(
        f"{'n':>5} {'k':>3} {'manigraph s':>12} {'sklearn s':>10} {'speed-up':>9} "
        f"{'ARI ours':>9} {'ARI sk':>7} {'k found':>8}"
    )
    for n in sizes:
        for centers in (3, 5):
            X, y = make_blobs(n, n_features=6, centers=centers, random_state=0)
            ours = mg.SpectralClustering(seed=0)
            theirs = SkSpectral(n_clusters=centers, random_state=0)
            t_ours = best_of(lambda: ours.fit(X))  # noqa: B023
            t_sk = best_of(lambda: theirs.fit(X))  # noqa: B023
            print(
                f"{n:>5} {centers:>3} {t_ours:>12.4f} {t_sk:>10.4f} {t_sk / t_ours:>8.1f}x "
                f"{adjusted_rand_score(y, ours.labels_):>9.3f} "
                f"{adjusted_rand_score(y, theirs.labels_):>7.3f} {ours.n_clusters_:>8}"
            )


if __name__ == "__main__":
    main()
