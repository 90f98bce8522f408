"""Simulation throughput: env-level frames (22 physics steps + sensors) against raw mj_step.

Runs each task's nominal demonstration twice on the same scene: once through manigraph's
Episode (sensor read-out, haptic models, recording, ground-truth bookkeeping), once replaying the
same controls with bare ``mj_step`` calls. Prints physics steps per second for both and the
overhead (target of issue 4: <= 15% on top of raw physics).

    python3 benches/bench_sim.py
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from manigraph.envs.episodes import Episode
from manigraph.envs.haptics import SUBSTEPS
from manigraph.envs.tasks import TaskConfig


def main() -> None:
    configs = [
        TaskConfig("grasp"),
        TaskConfig("unscrew"),
        TaskConfig("peg", groove="straight"),
        TaskConfig("peg", groove="square"),
        TaskConfig("peg", groove="curved"),
    ]
    print(f"{'task':<14}{'frames':>8}{'env steps/s':>14}{'raw steps/s':>14}{'overhead':>10}")
    for cfg in configs:
        ep = Episode(cfg, seed=0)
        motions = ep.task.demonstration(ep.sim, ep.scene, np.random.default_rng(0))
        ctrls = []
        state0 = ep.sim.data
        snapshot = mujoco.MjData(ep.sim.model)
        mujoco.mj_copyData(snapshot, ep.sim.model, state0)
        model0 = ep.sim.model.dof_frictionloss.copy()
        ep.on_frame = lambda _f, ep=ep, ctrls=ctrls: ctrls.append(ep.sim.data.ctrl.copy())
        t0 = time.perf_counter()
        for m in motions:
            ep.run(m)
        env = time.perf_counter() - t0
        frames = ep.frames
        # The same controls, bare physics, from the same state.
        m, d = ep.sim.model, snapshot
        m.dof_frictionloss[:] = model0
        t0 = time.perf_counter()
        for c in ctrls:
            d.ctrl[:] = c
            mujoco.mj_step(m, d, nstep=SUBSTEPS)
        raw = time.perf_counter() - t0
        steps = frames * SUBSTEPS
        print(
            f"{cfg.name:<14}{frames:>8}{steps / env:>14,.0f}{steps / raw:>14,.0f}"
            f"{env / raw - 1:>9.0%}"
        )


if __name__ == "__main__":
    main()
