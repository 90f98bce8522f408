"""Skill execution with tactile goal detectors (001 §3.2, §4.3) against the oracle's goals.

    python benches/bench_goal_replay.py [--task peg] [--executions 10] [--quick] [--out DIR]

Learns the pipeline up to the manipulation graph (a run folder, resumed when it exists), fits
one ST-HMP goal detector per skill on the demonstrations' changepoint windows, then replays the
skill graph on held-out seeds, nominal and under the task's failure case, twice: with the
oracle's goal verdict (``retry``) and with the tactile detectors (``retry_tactile``: a skill
ends when its detector fires; +1 N and again when it does not). Prints task success (ground
truth), how often a goal was reported missed (a failure detected), and seconds per execution.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from manigraph.envs import failures
from manigraph.envs.episodes import Episode
from manigraph.pipeline.learn import goal_detectors_from
from manigraph.pipeline.stages import Run, RunOptions
from manigraph.policies.evaluation import policy_replay, wilson


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", default="peg")
    ap.add_argument("--executions", type=int, default=10)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=None)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    options = RunOptions.quick(args.seed, args.task) if args.quick else RunOptions(seed=args.seed)
    out = args.out or f"runs/{args.task}-{'quick' if args.quick else 'full'}"
    run = Run(out, args.task, options)
    run.run_until("graph")
    recs = run.demonstrations()
    cps = [np.asarray(c, dtype=int) for c in run.segmentation()["changepoints"]]
    t0 = time.perf_counter()
    detectors = goal_detectors_from(recs, cps, run.skill_graph(), seed=args.seed)
    print(
        f"{run.task}: goal detectors for skills {sorted(detectors)} of plan "
        f"{[p.skill for p in run.plan()]} ({time.perf_counter() - t0:.1f} s)"
    )
    case = failures.failure_case(run.config, None)
    print(
        f"{'policy':<15}{'nominal success':>18}{'perturbed success':>20}"
        f"{'goal missed (nom)':>19}{'goal missed (pert)':>20}{'s/execution':>13}"
    )
    for name in ("retry", "retry_tactile"):
        stats = {True: [0, 0], False: [0, 0]}  # successes, executions with a missed goal
        t1 = time.perf_counter()
        for nominal in (True, False):
            for k in range(args.executions):
                rng = np.random.default_rng([args.seed + 9000, 17, int(nominal), k])
                p = failures.nominal(run.config, rng) if nominal else case.draw(rng)
                ep = Episode(run.config, p, int(rng.integers(2**31)))
                try:
                    replay = policy_replay(name, run.plan(), run.graph(), goal_detectors=detectors)
                    result, _ = replay.run(ep)
                finally:
                    ep.close()
                stats[nominal][0] += int(result.success)
                stats[nominal][1] += int(result.failure_detected)
        secs = (time.perf_counter() - t1) / (2 * args.executions)
        n = args.executions
        print(
            f"{name:<15}{_rate(stats[True][0], n):>18}{_rate(stats[False][0], n):>20}"
            f"{stats[True][1]:>14} of {n:<2}{stats[False][1]:>15} of {n:<2}{secs:>13.1f}"
        )


def _rate(k: int, n: int) -> str:
    lo, hi = wilson(k, n)
    return f"{k / n:.0%} [{lo:.0%},{hi:.0%}]"


if __name__ == "__main__":
    main()
