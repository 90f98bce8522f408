"""Gymnasium ids of manigraph's environments (one family per task, three kinds each)."""

from __future__ import annotations

RECOVERY_STEPS = 80
TASK_STEPS = 400
#: Corrective retries per episode of the retry kind (``envs.retry``: one per step).
RETRY_ATTEMPTS = 4
#: Id suffix and time limit per kind.
KIND_IDS = {
    "task": ("", TASK_STEPS),
    "recovery": ("Recovery", RECOVERY_STEPS),
    "retry": ("Retry", RETRY_ATTEMPTS),
}

_FAMILIES = {
    "Grasp": "manigraph.envs.grasp_v0:GraspEnv",
    "Unscrew": "manigraph.envs.unscrew_v0:UnscrewEnv",
    "PegInHole": "manigraph.envs.peg_in_hole_v0:PegInHoleEnv",
}

#: Every registered id.
ENV_IDS = tuple(
    f"manigraph/{name}{suffix}-v0" for name in _FAMILIES for suffix, _ in KIND_IDS.values()
)


def env_id(task: str, kind: str = "recovery") -> str:
    family = {"grasp": "Grasp", "unscrew": "Unscrew", "peg": "PegInHole"}[task]
    return f"manigraph/{family}{KIND_IDS[kind][0]}-v0"


def max_episode_steps(kind: str) -> int:
    return KIND_IDS[kind][1]


def register_envs() -> None:
    try:
        import gymnasium as gym
    except ImportError:  # pragma: no cover - gymnasium is a dependency
        return
    for name, entry in _FAMILIES.items():
        for kind, (suffix, steps) in KIND_IDS.items():
            id_ = f"manigraph/{name}{suffix}-v0"
            if id_ in gym.registry:
                continue
            gym.register(id_, entry_point=entry, max_episode_steps=steps, kwargs={"kind": kind})
