"""Gymnasium ids of manigraph's environments (one family per task, two kinds each)."""

from __future__ import annotations

RECOVERY_STEPS = 80
TASK_STEPS = 400

_FAMILIES = {
    "Grasp": "manigraph.envs.grasp_v0:GraspEnv",
    "Unscrew": "manigraph.envs.unscrew_v0:UnscrewEnv",
    "PegInHole": "manigraph.envs.peg_in_hole_v0:PegInHoleEnv",
}

#: Every registered id.
ENV_IDS = tuple(f"manigraph/{name}{suffix}-v0" for name in _FAMILIES for suffix in ("", "Recovery"))


def env_id(task: str, kind: str = "recovery") -> str:
    family = {"grasp": "Grasp", "unscrew": "Unscrew", "peg": "PegInHole"}[task]
    return f"manigraph/{family}{'Recovery' if kind == 'recovery' else ''}-v0"


def register_envs() -> None:
    try:
        import gymnasium as gym
    except ImportError:  # pragma: no cover - gymnasium is a dependency
        return
    for name, entry in _FAMILIES.items():
        for suffix, kind, steps in (
            ("", "task", TASK_STEPS),
            ("Recovery", "recovery", RECOVERY_STEPS),
        ):
            id_ = f"manigraph/{name}{suffix}-v0"
            if id_ in gym.registry:
                continue
            gym.register(id_, entry_point=entry, max_episode_steps=steps, kwargs={"kind": kind})
