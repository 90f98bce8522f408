"""Does the unscrew retry's probe reward what works? Its verdicts on retries landed along the slot,
against ground truth.

``manigraph/UnscrewRetry-v0`` pays for a retried landing that its probe confirms (the next
skills run open loop, then the explorations, judged by the graph). A probe that confirms
landings from which the task then fails teaches the policy to land there (session 29: seed 2's
PPO landed the blade at the head's end, confirmed by the turn and the insert, and the twists
failed). For failure starts of the graph's task, this script retries the landing at offsets
along the slot from the head's centre (aimed by the simulator's ground truth: a diagnostic,
not a policy; the rest of the action random), and prints the probe's verdict, by the task's
``probe_length`` and by fixed counts of next skills, against ground truth: the rest of the plan
run open loop after the same retry, with the explorations after each skill as the open-loop
replay runs them, loosens the screw or not.

    python3 benches/unscrew_probe_agreement.py [RUN_FOLDER] [--starts 3] [--offsets 8]
        [--counts 2] [--strict]   (default: the bundled graph; RUN_FOLDER/graph.json otherwise)
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from manigraph.envs import tasks
from manigraph.envs.control import Motion
from manigraph.envs.exploration import explore
from manigraph.envs.unscrew_v0 import UnscrewEnv
from manigraph.policies.training import STRICT_PROBE

#: The landings aimed at, m from the head's centre along the slot (the head is 10 mm long).
FURTHEST = 0.0055


def tip_offset(env: UnscrewEnv) -> float:
    """Ground truth: the blade's tip along x from the screw's axis (m)."""
    sim = env.episode.sim
    tip = sim.data.site_xpos[sim.model.site("driver_tip").id]
    return float(tip[0] - sim.data.body("screw").xpos[0])


def rest_of_plan_succeeds(env: UnscrewEnv) -> bool:
    """Ground truth: the plan's skills after the failed one, open loop from here, loosen it."""
    ep, plan = env.episode, env.plan
    at = [p.skill for p in plan].index(env.start_skill)
    for this, after in zip(plan[at:], plan[at + 1 :], strict=False):
        travel = after.target - this.target
        target = ep.controller.pose + travel
        ep.run(Motion(f"rest_{after.skill}", target, after.duration, after.grip))
        explore(ep, rotations=True)
    return bool(ep.recording().success)


def verdict(
    graph: str | None, seed: int, action: np.ndarray, count: int | None, oracle: dict | None
) -> bool:
    """The probe's verdict on ``action`` from the failure start of ``seed``: the task's own
    probe (``count`` None) or one of ``count`` next skills at least."""
    task_length = tasks.UnscrewTask.probe_length
    if count is not None:
        tasks.UnscrewTask.probe_length = lambda self, plan, at: count
    env = UnscrewEnv(kind="retry", graph=graph, oracle=oracle)
    try:
        env.reset(seed=seed)
        _, _, _, _, info = env.step(action)
        return bool(info["oracle_success"])
    finally:
        tasks.UnscrewTask.probe_length = task_length
        env.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", nargs="?", help="a run folder of `manigraph run unscrew`")
    ap.add_argument("--starts", type=int, default=3, help="failure starts (reset seeds 100...)")
    ap.add_argument("--offsets", type=int, default=8, help="landings per start")
    ap.add_argument("--counts", default="2", help="fixed probe lengths to compare, comma-separated")
    ap.add_argument(
        "--strict",
        action="store_true",
        help="judge the probes by the exploration detector, as a strict-probe phase of training "
        "does (default: the window detector, as training's reward and the evaluation do)",
    )
    args = ap.parse_args()
    oracle = STRICT_PROBE if args.strict else None
    graph = f"{args.run}/graph.json" if args.run else None
    probes = {"task": None, **{f"{c} skills": int(c) for c in args.counts.split(",") if c}}
    rng = np.random.default_rng(7)
    rows, t0 = [], time.time()
    for s in range(args.starts):
        seed = 100 + s
        for aim in np.linspace(-FURTHEST, FURTHEST, args.offsets):
            env = UnscrewEnv(kind="retry", graph=graph)
            env.reset(seed=seed)
            if not env.failure_start:
                env.close()
                print(f"start {seed}: the replay did not fail; skipped")
                break
            extents = env.episode.task.retry_extents.displacement
            action = rng.uniform(-1, 1, 6).astype(np.float32)
            action[0] = np.clip((aim - tip_offset(env)) / extents[0], -1, 1)
            env.apply(action)
            landed = tip_offset(env)
            truth = rest_of_plan_succeeds(env)
            env.close()
            said = {name: verdict(graph, seed, action, c, oracle) for name, c in probes.items()}
            rows.append((truth, said))
            shown = ", ".join(f"{n} {'confirms' if v else 'refuses'}" for n, v in said.items())
            print(
                f"start {seed}: landed {1000 * landed:+5.1f} mm, ground truth "
                f"{'loosens' if truth else 'fails'}; {shown}  ({time.time() - t0:.0f} s)",
                flush=True,
            )
    print(f"\n{len(rows)} retries")
    for name in probes:
        tp = sum(t and v[name] for t, v in rows)
        fp = sum(v[name] and not t for t, v in rows)
        fn = sum(t and not v[name] for t, v in rows)
        agree = (len(rows) - fp - fn) / max(1, len(rows))
        print(f"probe ({name}): agreement {agree:.0%}, {tp} confirmed rightly, {fp} FP, {fn} FN")


if __name__ == "__main__":
    main()
