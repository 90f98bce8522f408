"""Perturbations that make a replayed skill graph fail, per task: the papers' failure cases.

The robot never sees these: they change the world (where the object is, its friction) and the
replay, which only knows what it learned, runs into a failure mode. Mode discovery replays the
graph under them to find the failure modes; recovery environments start from them. Each case
draws its perturbation from a range, seeded, so no two failure starts are quite the same.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from manigraph.envs.tasks import Perturbation, TaskConfig, TaskConfigError


@dataclass(frozen=True)
class FailureCase:
    name: str
    description: str
    draw: Callable[[np.random.Generator], Perturbation]


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


_CASES: dict[str, tuple[FailureCase, ...]] = {
    "grasp": (
        FailureCase(
            "off_centre",
            "cylinder 19-24 mm off along the pinch: one finger misses, the others hold it by its"
            " edge and it tips over when lifted",
            lambda r: Perturbation(object_offset=(_u(r, 0.019, 0.024), 0.0)),
        ),
        FailureCase(
            "slip",
            "slippery sides: the cylinder slips out of the pinch when lifted",
            # The learned squeeze holds the cylinder from 0.12 of the friction up; a pinch
            # closed 5 mm harder holds it from 0.06.
            lambda r: Perturbation(friction_scale=_u(r, 0.06, 0.10)),
        ),
    ),
    "unscrew": (
        FailureCase(
            "miss_head",
            "screw 6-9 mm off: the blade lands beside the head",
            lambda r: Perturbation(object_offset=(_u(r, 0.006, 0.009), 0.0)),
        ),
        FailureCase(
            "slot_turned",
            "slot turned ~90 degrees: the blade twists on the head without entering it",
            lambda r: Perturbation(object_yaw=_u(r, 1.4, 1.75)),
        ),
    ),
    "peg": (
        FailureCase(
            "miss_groove",
            "board 7-11 mm off across the groove: the peg slides over the surface beside it",
            lambda r: Perturbation(object_offset=(0.0, _u(r, 0.007, 0.011))),
        ),
    ),
}


def failure_cases(config: TaskConfig) -> tuple[FailureCase, ...]:
    return _CASES[config.task]


def failure_case(config: TaskConfig, name: str | None = None) -> FailureCase:
    """The named failure case of the task (default: its first)."""
    cases = failure_cases(config)
    if name is None:
        return cases[0]
    for c in cases:
        if c.name == name:
            return c
    raise TaskConfigError(
        f"unknown failure case {name!r} for task {config.task}; known: {[c.name for c in cases]}"
    )


def nominal(config: TaskConfig, rng: np.random.Generator) -> Perturbation:
    """The world as demonstrated, with the small placement differences of a real setup (+-1 mm).

    The screw's block sits in a rail along the slot: across it, 0.3 mm off would put the blade
    (0.6 mm) beside the 1.2 mm slot, which no replay of a learned target survives (the teacher
    aims at the slot it sees); along it, the block sits within +-1 mm. Without that spread mode
    discovery saw the blade only ever centred in the slot, and the oracle called a blade 0.5 mm
    along it a failure of the twist that ground truth calls a success.
    """
    if config.task == "unscrew":
        return Perturbation(object_offset=(float(rng.uniform(-0.001, 0.001)), 0.0))
    return Perturbation(object_offset=tuple(rng.uniform(-0.001, 0.001, size=2)))
