"""What the oracle adds to an environment step (target: <= 5%).

Steps the peg recovery environment with a fixed action sequence twice per round: the
environment without the oracle (the simulation, the agent's controller and the observation,
with the belief held fixed) and the whole step (``env.step``: the same with the oracle's
batched call, its belief in the observation, the info record and the ground-truth check). Also
times the batched oracle alone for N environments at once. Needs a graph file: the bundled
one, or ``--graph``.

    python benches/bench_oracle.py [--graph runs/peg-quick/graph.json] [--steps 400]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import manigraph.envs  # noqa: F401  (registers the ids)
from manigraph._core import FRAME_DIM, Oracle


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--graph", default=None)
    ap.add_argument("--steps", type=int, default=400)
    args = ap.parse_args()
    kw = {} if args.graph is None else {"graph": args.graph}
    env = gym.make("manigraph/PegInHoleRecovery-v0", **kw).unwrapped
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, (args.steps, 6)).astype(np.float32)
    t_sim, t_full = 0.0, 0.0
    for _round in range(3):
        env.reset(seed=1)
        t0 = time.perf_counter()
        belief, onehot = np.zeros(env.n_modes), np.zeros(env.n_skills)
        for a in actions:
            env.driver.observation(env.apply(a), belief, onehot)
        t_sim += time.perf_counter() - t0
        env.reset(seed=1)
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        t_full += time.perf_counter() - t0
    n = 3 * args.steps
    print(f"environment step without the oracle: {1e3 * t_sim / n:.3f} ms")
    print(f"environment step with the oracle:    {1e3 * t_full / n:.3f} ms")
    print(f"oracle overhead: {100 * (t_full - t_sim) / t_sim:.1f}% (target <= 5%)")
    for n_envs in (1, 8, 64):
        o = Oracle(env.graph, n_envs)
        frames = rng.normal(0, 1, (n_envs, 5, FRAME_DIM))
        o.step(frames)
        t0 = time.perf_counter()
        reps = 200
        for _ in range(reps):
            o.step(frames)
        dt = (time.perf_counter() - t0) / reps
        print(f"batched oracle, {n_envs:>3} environments x 5 frames: {1e6 * dt:8.1f} us per call")
    env.close()


if __name__ == "__main__":
    main()
