"""Does the oracle confirm a recovery of unscrewing's failure case? A scripted one, as a check.

The failure start of ``UnscrewRecovery-v0`` leaves the blade beside the screw head (the screw
6-9 mm off). This script recovers by hand: lift 6 mm, move along x by the offset (read from the
simulator's ground truth: a diagnostic, not a policy), lower onto the head and press; it prints
the oracle's mode per step and, when the oracle probes (the next skill, then the explorations),
what the probe's exploration reads: the graph's two detectors and the ground-truth state.
A recovery the oracle cannot confirm here cannot be learned from its reward either.

    python3 benches/probe_unscrew_recovery.py [GRAPH]   (default: the bundled unscrew graph)

Measured on the bundled graph (7 skills): the blade ends centred on the head; the probe runs
the 0.2 s turn and, since the turn's success is one of the insert's failure modes, the insert,
exploring after each. Seed 0: its exploration reads as the insert's success (window detector
M3; ground truth inserted), confirmed. Seed 1: novel to both detectors (window d 2.0; ground
truth inserted), not confirmed. (On the graph before, whose probe ran the turn alone: neither
confirmed.) See the notes of issue 6.
"""

from __future__ import annotations

import sys

import numpy as np

import manigraph.envs.oracle_env as oracle_env
from manigraph._core import window_features
from manigraph.envs.unscrew_v0 import UnscrewEnv
from manigraph.pipeline.learn import EXPLORATION_REST, MODE_STRIDE, MODE_WINDOW, exploration_state

STEP = 0.002  # m per full action along an axis (driver.ACTION_SCALE)


def main() -> None:
    env = UnscrewEnv(graph=sys.argv[1] if len(sys.argv) > 1 else None)
    graph = env.graph
    probe = oracle_env.confirm_by_probe

    def reporting_probe(oracle, index, episode, judgement, posture=None, plan=None, g=None):
        out = probe(oracle, index, episode, judgement, posture, plan, g)
        # The probe's exploration: from its last moment at rest (the next skill ran before it).
        first = [f for name, f in episode.motions if name == "explore_rest"][-1]
        frames = episode.oracle_frames(first)
        x = window_features(frames, MODE_WINDOW, MODE_STRIDE).mean(axis=0)
        ve, vw = graph.classify(x), graph.classify_window(x)
        state = exploration_state(episode.contact_states(first), EXPLORATION_REST)
        print(
            f"   probe: exploration detector {ve.mode} (nearest {ve.nearest}, d {ve.distance:.1f}),"
            f" window detector {vw.mode} (d {vw.distance:.1f}); ground truth '{state}';"
            f" confirmed: {bool(judgement['success'][index])}"
        )
        return out

    oracle_env.confirm_by_probe = reporting_probe
    try:
        for seed in (0, 1):
            obs, info = env.reset(seed=seed)
            sim = env.episode.sim
            tip = sim.model.site("driver_tip").id
            dist = -(sim.data.site_xpos[tip] - sim.data.body("screw").xpos)[0]
            full = int(dist // STEP)
            print(f"seed {seed}: blade {1000 * dist:.1f} mm short of the head's centre")
            plan = [(2, 1.0)] * 3 + [(0, 1.0)] * full + [(0, dist / STEP - full)] + [(2, -1.0)] * 3
            for t in range(len(plan) + 12):
                a = np.zeros(6)
                if t < len(plan):
                    axis, value = plan[t]
                    a[axis] = value
                obs, reward, terminated, truncated, info = env.step(a)
                print(f"  step {t:2d}: mode {info['mode']:2d}, reward {reward:+.2f}")
                if terminated or truncated:
                    break
    finally:
        oracle_env.confirm_by_probe = probe
        env.close()


if __name__ == "__main__":
    main()
