"""Simulation throughput: env-level frames (22 physics steps + sensors) against raw mj_step.

Runs each task's nominal demonstration through manigraph's Episode (sensor read-out, haptic
models, recording, ground-truth bookkeeping), then replays the same controls (and unscrew's
per-frame thread friction) from the same state with bare ``mj_step`` calls; best of three of
each, alternating. Prints physics steps per second for both and the overhead (target of issue
4: <= 15% on top of raw physics).

    python3 benches/bench_sim.py
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from manigraph.envs.episodes import Episode
from manigraph.envs.haptics import SUBSTEPS
from manigraph.envs.tasks import TaskConfig

REPEATS = 3


def env_run(cfg: TaskConfig):
    """One demonstration through Episode; returns its seconds, frames, the controls of every
    frame, the joint friction in force during each (unscrew's thread changes it per frame)
    and the state the demonstration started from."""
    ep = Episode(cfg, seed=0)
    motions = ep.task.demonstration(ep.sim, ep.scene, np.random.default_rng(0))
    start = mujoco.MjData(ep.sim.model)
    mujoco.mj_copyData(start, ep.sim.model, ep.sim.data)
    ctrls, friction = [], [ep.sim.model.dof_frictionloss.copy()]

    def capture(_frame, ep=ep):
        ctrls.append(ep.sim.data.ctrl.copy())
        friction.append(ep.sim.model.dof_frictionloss.copy())

    ep.on_frame = capture
    t0 = time.perf_counter()
    for m in motions:
        ep.run(m)
    return time.perf_counter() - t0, ep.frames, ctrls, friction[:-1], ep.sim.model, start


def raw_run(model, start, ctrls, friction) -> float:
    """The same controls and friction, bare ``mj_step``, from the same state."""
    d = mujoco.MjData(model)
    mujoco.mj_copyData(d, model, start)
    t0 = time.perf_counter()
    for c, f in zip(ctrls, friction, strict=True):
        d.ctrl[:] = c
        model.dof_frictionloss[:] = f
        mujoco.mj_step(model, d, nstep=SUBSTEPS)
    return time.perf_counter() - t0


def main() -> None:
    configs = [
        TaskConfig("grasp"),
        TaskConfig("unscrew"),
        TaskConfig("peg", groove="straight"),
        TaskConfig("peg", groove="square"),
        TaskConfig("peg", groove="curved"),
    ]
    print(f"best of {REPEATS} alternating runs each (this VM's speed drifts between runs)")
    print(f"{'task':<14}{'frames':>8}{'env steps/s':>14}{'raw steps/s':>14}{'overhead':>10}")
    env_run(configs[0])  # warm-up: first calls into MuJoCo and the read-out
    for cfg in configs:
        env, raw = [], []
        for _ in range(REPEATS):
            seconds, frames, ctrls, friction, model, start = env_run(cfg)
            env.append(seconds)
            raw.append(raw_run(model, start, ctrls, friction))
        steps = frames * SUBSTEPS
        print(
            f"{cfg.name:<14}{frames:>8}{steps / min(env):>14,.0f}{steps / min(raw):>14,.0f}"
            f"{min(env) / min(raw) - 1:>9.0%}"
        )


if __name__ == "__main__":
    main()
