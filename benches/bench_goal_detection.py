"""Goal detection on the simulated peg-in-hole tasks: the protocol of 001 §4.2 (METHODS §6).

    python benches/bench_goal_detection.py [--trials 35] [--grooves straight square curved]

For each groove: ``trials`` seeded scripted demonstrations, joint BOCPD changepoints, the skill
graph (each changepoint labelled with the skill its segment was clustered into), a positive
16-frame window around every changepoint but the first and a negative one before it, then
5-fold cross-validation of one ST-HMP and one HMP detector for all events, and of both with
one detector per primitive (the paper's). Prints accuracy +- spread over folds per primitive,
beside the paper's 77.5%-100%.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from manigraph.goals import cross_validate
from manigraph.pipeline.learn import goal_samples_from, record_demonstrations, skill_graph_from
from manigraph.pipeline.stages import _nearest_events
from manigraph.segmentation import SegmentationConfig, segment


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=35)
    ap.add_argument("--grooves", nargs="+", default=["straight", "square", "curved"])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    from manigraph.envs.tasks import TaskConfig

    overall = []
    for groove in args.grooves:
        config = TaskConfig(task="peg", groove=groove)
        t0 = time.perf_counter()
        recs = record_demonstrations(config, args.trials, args.seed, show=False)
        cps = [segment(r.signals(), SegmentationConfig()).changepoints for r in recs]
        graph, _ = skill_graph_from(recs, cps, config.name, seed=args.seed)
        samples = goal_samples_from(recs, cps, graph, seed=args.seed)
        names = _nearest_events(recs, samples)
        t_data = time.perf_counter() - t0
        runs = {}
        for key, feats, per in (
            ("ST-HMP", "st-hmp", False),
            ("HMP", "hmp", False),
            ("ST-HMP/primitive", "st-hmp", True),
            ("HMP/primitive", "hmp", True),
        ):
            t1 = time.perf_counter()
            runs[key] = (
                cross_validate(samples, feats, seed=args.seed, per_primitive=per),
                time.perf_counter() - t1,
            )
        pos = int(samples.label.sum())
        print(
            f"\npeg-{groove}: {args.trials} trials, {pos} positive + {len(samples) - pos} negative "
            f"windows, {graph.num_skills} skills (data {t_data:.1f} s)"
        )
        print(f"{'primitive':<24}" + "".join(f"{k:>20}" for k in runs))
        prims = sorted({k for cv, _ in runs.values() for k in cv.by_primitive})
        for k in prims:
            label = "unclustered" if k < 0 else f"skill {k} ({names.get(str(k), '?')})"
            cells = []
            for cv, _ in runs.values():
                m = cv.by_primitive.get(k)
                cells.append(f"{m[0]:>11.1%} +- {m[1]:>4.1%}" if m else f"{'-':>20}")
            print(f"{label:<24}" + "".join(cells))
        print(
            f"{'all':<24}"
            + "".join(f"{cv.accuracy:>11.1%} +- {cv.accuracy_sd:>4.1%}" for cv, _ in runs.values())
        )
        print(f"{'seconds (5 folds)':<24}" + "".join(f"{t:>20.1f}" for _, t in runs.values()))
        overall.append([groove] + [cv.accuracy for cv, _ in runs.values()])
    print("\nthe paper (001 Fig. 9, real robot): 77.5% to 100% per primitive")
    keys = ("ST-HMP", "HMP", "ST-HMP, a detector per primitive", "HMP, a detector per primitive")
    for i, key in enumerate(keys, start=1):
        accs = [row[i] for row in overall]
        print(
            f"{key}: "
            + ", ".join(f"{row[0]} {row[i]:.1%}" for row in overall)
            + f"; mean {np.mean(accs):.1%}"
        )


if __name__ == "__main__":
    main()
