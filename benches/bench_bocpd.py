"""BOCPD throughput table: manigraph's exact, default and capped modes beside the PyPI
``changepoint`` package (Redpoll's Rust BOCPD) on the same series and the same NIW model.

    python benches/bench_bocpd.py            # the full table (a few minutes)
    python benches/bench_bocpd.py --quick    # a smoke run

Samples/s are wall-clock over the whole series through each package's Python API, one thread,
the best of three runs (this machine's speed varies between runs).
GFLOP/s counts the arithmetic of the rank-one kernel actually run (run-length updates times
2 d^2 + 9 d flops: two fused multiply-adds per element of the L D L^T factor below its
diagonal, eight operations per column, three per channel for the mean) against a peak you
pass with --peak-gflops (default 55, the figure quoted for one core of this machine's kind);
not for default mode from d = 16, whose young runs are updated in low rank.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import manigraph as mg

DIMS = (1, 6, 26, 50)


def series(rows: int, d: int, seed: int = 7) -> np.ndarray:
    """Piecewise-constant means (a new level every 100 frames) plus noise."""
    rng = np.random.default_rng(seed)
    levels = rng.normal(0, 1, (rows // 100 + 1, d))
    return np.repeat(levels, 100, axis=0)[:rows] + rng.normal(0, 0.2, (rows, d))


def flops_per_update(d: int) -> float:
    return 2.0 * d * d + 9 * d


REPEATS = 3

#: From this dimension on, default mode uses the NIW model's per-run layout (`niw_per_run.rs`).
PER_RUN_FROM = 16


def time_manigraph(x: np.ndarray, prior: mg.NiwPrior, **kwargs) -> tuple[float, float, int]:
    det = mg.Bocpd(prior, **kwargs)
    det.run(x[: min(200, len(x))])  # warm-up: page in, build the constant table
    best = float("inf")
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        seg = det.run(x)
        best = min(best, time.perf_counter() - t0)
    return len(x) / best, seg.mean_run_lengths, len(seg.changepoints)


def time_changepoint(x: np.ndarray, prior: mg.NiwPrior) -> float | None:
    try:
        import changepoint as cp
    except ImportError:
        return None
    d = x.shape[1]
    p = cp.Prior.normal_inv_wishart(prior.mean, prior.kappa, int(prior.dof), prior.scale)
    best = float("inf")
    for _ in range(REPEATS):
        det = cp.Bocpd(p, 250.0)
        t0 = time.perf_counter()
        for row in x:
            det.step(row if d > 1 else row)
        best = min(best, time.perf_counter() - t0)
    return len(x) / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small series, for a smoke test")
    ap.add_argument("--peak-gflops", type=float, default=55.0)
    args = ap.parse_args()
    scale = 0.05 if args.quick else 1.0

    rows = []
    for d in DIMS:
        # The PyPI package's dof must be an integer: use the same integer dof for both.
        default = mg.NiwPrior.default(d)
        prior = mg.NiwPrior(
            mean=default.mean, kappa=default.kappa, dof=float(int(default.dof)), scale=default.scale
        )
        n_exact = max(int((600 if d <= 6 else 400) * scale), 50)
        n_default = max(int((200_000 if d <= 6 else 50_000) * scale), 500)
        n_cap = max(int(4_000 * scale), 450)
        x_exact, x_default, x_cap = series(n_exact, d), series(n_default, d), series(n_cap, d)
        ref = time_changepoint(x_exact, prior)
        modes = [
            ("exact", x_exact, dict(exact=True)),
            ("default", x_default, {}),
            ("top-400", x_cap, dict(prune_below=0.0, max_run_lengths=400)),
        ]
        for name, x, kwargs in modes:
            sps, kept, _ = time_manigraph(x, prior, **kwargs)
            # From 16 dimensions the default mode stores runs one by one and its young runs
            # cost O(n d), not a rank-one update's O(d^2): its flops are not counted.
            per_run = name == "default" and d >= PER_RUN_FROM
            gflops = None if per_run else sps * kept * flops_per_update(d) / 1e9
            ratio = "" if ref is None or name != "exact" else f"{sps / ref:8.1f}x"
            rows.append((d, name, len(x), sps, kept, gflops, ratio))
        if ref is not None:
            rows.append(
                (d, "changepoint 0.4 (PyPI)", len(x_exact), ref, float(len(x_exact)) / 2, None, "")
            )

    print(
        f"{'d':>3}  {'detector':<24} {'frames':>7} {'samples/s':>12} {'runs kept':>9} "
        f"{'GFLOP/s':>8} {'% peak':>7} {'vs PyPI':>9}"
    )
    for d, name, n, sps, kept, gflops, ratio in rows:
        g = "" if gflops is None else f"{gflops:8.2f}"
        pct = "" if gflops is None else f"{100 * gflops / args.peak_gflops:6.1f}%"
        print(f"{d:>3}  {name:<24} {n:>7} {sps:>12,.0f} {kept:>9.1f} {g:>8} {pct:>7} {ratio:>9}")
    print(
        f"\npeak assumed: {args.peak_gflops} GFLOP/s (one core, FP64); "
        "'vs PyPI' compares exact modes on the same series (both keep every run length).\n"
        f"default mode from d = {PER_RUN_FROM}: runs stored one by one, the young ones in low "
        "rank (O(n d) each), so no GFLOP/s is given."
    )


if __name__ == "__main__":
    main()
