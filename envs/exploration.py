"""Skill replay with goal detection and retry, and the exploratory movements after each skill.

METHODS §4: a skill is a force-position controller with a goal detector; its targets are relative
to where the skill starts (an early finish offsets the following skills); when the goal is not
detected the desired force is raised by 1 N and the skill repeated. After each skill the robot
explores: a moment at rest, then +-5 mm along the tangential axes of the end-effector frame (the
papers also use the approach axis, see ``AXES``; for unscrewing also +-5 degrees about the palm
normal), and the signals of those movements are what mode discovery clusters.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from manigraph.envs.control import Motion, rotation
from manigraph.envs.episodes import Episode
from manigraph.envs.hand import BASE_KP_LINEAR
from manigraph.envs.simulation import Frame

EXPLORATION_STEP = 0.005  # m
EXPLORATION_TURN = np.deg2rad(5.0)
REST = 1.0  # s
#: End-effector axes explored: the two tangential ones. The papers also move +-5 mm along the
#: approach axis; here that lifted the peg out of the hole it was exploring and made every
#: mode's height spread +-5 mm, so that hovering 2 mm above the board passed for "in the hole".
AXES = (0, 1)


@dataclass
class Skill:
    """A learned primitive: a target relative to its start pose, finger targets, a contact force."""

    name: str
    offset: np.ndarray  # (6,) tcp pose change from the skill's start
    fingers: np.ndarray  # (3,) closing targets
    force: np.ndarray  # (3,) desired contact force, N
    duration: float

    @classmethod
    def from_motion(cls, motion: Motion, start: np.ndarray) -> Skill:
        return cls(motion.name, motion.target - start, motion.grip, motion.force, motion.duration)


@dataclass
class SkillOutcome:
    name: str
    start_frame: int
    end_frame: int
    goal_reached: bool
    attempts: int


def execute(
    episode: Episode,
    skill: Skill,
    goal: Callable[[Frame], bool] | None = None,
    max_retries: int = 0,
) -> SkillOutcome:
    """Runs ``skill`` from where the hand is; retries with +1 N while ``goal`` has not fired."""
    start_frame = episode.frames
    start = episode.controller.pose.copy()
    force = np.asarray(skill.force, dtype=float)
    push = force / np.linalg.norm(force) if np.linalg.norm(force) > 0 else np.array([0, 0, -1.0])
    attempts, reached = 0, False
    while True:
        attempts += 1
        motion = Motion(skill.name, start + skill.offset, skill.duration, skill.fingers, force)
        reached = episode.run(motion, goal)
        if reached or goal is None or attempts > max_retries:
            break
        force = force + push  # the papers' retry: the same skill with 1 N more
    return SkillOutcome(skill.name, start_frame, episode.frames, bool(reached), attempts)


def explores_rotations(config) -> bool:
    """Whether the task's explorations also turn about the palm normal (unscrewing)."""
    return config.task == "unscrew"


def explore(
    episode: Episode,
    rotations: bool = False,
    duration: float = 0.25,
    posture: dict | None = None,
) -> tuple[int, int]:
    """The exploratory movements at the end of a skill; returns their frame range.

    After a moment at rest, each movement goes out by 5 mm along one end-effector axis (+ and
    -) and back, keeping the skill's grip and contact force, so the tactile signals show how the
    contact state responds. ``posture`` (keys ``grip``, ``force``, ``orientation``) replaces
    the present grip, force and orientation, so that a probe after a recovery policy moved
    explores as mode discovery did.
    """
    ctl = episode.controller
    home = ctl.pose.copy()
    grip, first = ctl.fingers.copy(), episode.frames
    force = (ctl.command[:3] - ctl.pose[:3]) * BASE_KP_LINEAR  # the overtravel the skill left
    if posture is not None:
        grip = np.asarray(posture.get("grip", grip), dtype=float)
        force = np.asarray(posture.get("force", force), dtype=float)
        home[3:] = posture.get("orientation", home[3:])
    # A moment at rest first: the contact state as it is, not only as it answers a movement
    # (an oracle judges both).
    episode.run(Motion("explore_rest", home, REST, grip, force))
    frame = rotation(*home[3:])
    moves = [frame[:, a] * s * EXPLORATION_STEP for a in AXES for s in (1.0, -1.0)]
    deltas = [np.concatenate([m, np.zeros(3)]) for m in moves]
    if rotations:
        for s in (1.0, -1.0):
            deltas.append(np.array([0, 0, 0, 0, 0, s * EXPLORATION_TURN]))
    for k, delta in enumerate(deltas):
        episode.run(Motion(f"explore_{k}", home + delta, duration, grip, force))
        episode.run(Motion(f"explore_{k}_back", home, duration, grip, force))
    return first, episode.frames


def confirm_by_exploration(
    oracle, index: int, episode: Episode, judgement: dict, posture: dict | None = None
) -> dict:
    """The oracle's ``verify`` handshake for environment ``index`` of a batch judgement.

    When the judgement asks for it (a success mode was entered), runs the exploratory movements
    of mode discovery in ``episode`` (in ``posture``: the skill's grip, force and orientation,
    see :meth:`~manigraph.envs.driver.Driver.skill_posture`) and lets the oracle judge them
    (``Oracle.confirm``); the exploration's reward terms are added to the step's and its
    verdicts replace the step's. Returns ``judgement``, updated in place.
    """
    if not judgement["verify"][index]:
        return judgement
    rotations = explores_rotations(episode.config)
    first, last = explore(episode, rotations=rotations, posture=posture)
    confirmed = oracle.confirm(index, episode.oracle_frames(first, last))
    for key, value in confirmed.items():
        if key in ("reward", "terms"):
            judgement[key][index] += value[0]
        else:
            judgement[key][index] = value[0]
    return judgement
