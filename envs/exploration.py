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


#: A probe's next skill stops once the wrist force exceeds this (N). Blocked (the peg resting
#: beside the hole), the position-controlled motion would press ever harder and push the peg
#: through the pinch grasp (it slips from about 8 N) until the hand stands where it would with
#: the peg in the hole: a slipped grasp the electrodes do not show.
PROBE_FORCE_LIMIT = 6.0

#: A probe's next skill that ended pressing along its motion (its demonstrations' wrist force
#: along the move, N, more than this) and ends the probe's move feeling less than half that...
PROBE_PRESSING = 1.0
#: ...goes on along its move, for at most this far (m), until the hand presses as hard: a
#: recovery leaves the hand where it leaves it, and the skill's move from there may end short
#: of the contact, where exploring would not press as mode discovery's explorations did (the
#: peg in the hole, unpressed, read as novel). A lift, whose wrist carries the object's
#: weight along the move, already feels its demonstrated force and goes no further.
PROBE_OVERREACH = 0.005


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


def _too_hard(frame) -> bool:
    return float(np.linalg.norm(frame.ft[:3])) > PROBE_FORCE_LIMIT


def _press_as_demonstrated(episode: Episode, skill, travel: np.ndarray) -> None:
    """After a probe's move of ``skill`` (a :class:`~manigraph.skills.PlannedSkill`) along
    ``travel``: if the skill ended pressing along it and the hand now feels less than half
    that, the move goes on until it presses as hard (see ``PROBE_OVERREACH``)."""
    distance = float(np.linalg.norm(travel))
    if distance < 1e-3:
        return
    along = travel / distance
    press = float(np.asarray(skill.force, dtype=float) @ along)
    feels = float(episode.oracle_frames(episode.frames - 1)[0, :3] @ along)
    if press <= PROBE_PRESSING or feels >= 0.5 * press:
        return
    target = episode.controller.pose.copy()
    target[:3] += PROBE_OVERREACH * along
    motion = Motion(f"confirm_{skill.skill}_press", target, 0.5, skill.grip)
    episode.run(motion, lambda f: _too_hard(f) or float(f.ft[:3] @ along) >= press)


def _success_fails(graph, skill: int, other: int) -> bool:
    """Whether ``skill``'s success mode is also a failure mode of skill ``other``."""
    if graph is None:
        return False
    mode = graph.success_mode(skill)
    return mode is not None and mode in graph.failure_modes(other)


def confirm_by_probe(
    oracle,
    index: int,
    episode: Episode,
    judgement: dict,
    posture: dict | None = None,
    plan: list | None = None,
    graph=None,
) -> dict:
    """The oracle's ``verify`` handshake for environment ``index`` of a batch judgement.

    When the judgement asks for it (a success mode was entered), probes the state and lets the
    oracle judge the probe (``Oracle.confirm``): when ``plan`` (the replay plan, a list of
    :class:`~manigraph.skills.PlannedSkill`) has a skill after the pending one, that next skill
    runs open loop from here (one that ended pressing: until the hand presses as hard as its
    demonstrations did) and the exploratory movements follow in its posture, as mode
    discovery explored after it; a state that only looked like success (the peg hovering
    above the board, or resting in the groove beside the hole) then ends in one of the next
    skill's failure modes. With ``graph`` (the manipulation graph), a next skill whose success
    mode is also a failure mode of the skill after it shows nothing that skill needs (the
    unscrew's 0.2 s turn leaves the blade as a failed insert does, wherever along the slot it
    sits): the probe runs the skill after it too, and so on, and the last one's success is
    what confirms; so it does for as many next skills as the task's ``probe_length`` asks at
    least (see :class:`~manigraph.envs.tasks.UnscrewTask`). A next skill whose success mode is
    a failure mode of the pending one is not run (its success would confirm that failure).
    Otherwise the explorations run here, in ``posture`` (the skill's grip, force and
    orientation, see :meth:`~manigraph.envs.driver.Driver.skill_posture`).
    The probe's reward terms are added to the step's and its verdicts replace the step's.
    Returns ``judgement``, updated in place.
    """
    if not judgement["verify"][index]:
        return judgement
    pending = oracle.pending_skill(index)
    shown = None
    steps = plan or []
    rotations = explores_rotations(episode.config)
    at = next((k for k, p in enumerate(steps) if p.skill == pending), len(steps))
    least = episode.task.probe_length(steps, at)
    start = at
    while at + 1 < len(steps):
        this, after = steps[at], steps[at + 1]
        # Its success would show nothing of the pending skill: the release's empty hand on
        # the table is also how a place that lost the cylinder ends (probed by the release,
        # learned retries of the place were confirmed where ground truth had the task fail).
        if _success_fails(graph, after.skill, pending):
            break
        travel = after.target - this.target
        motion = Motion(
            f"confirm_{after.skill}", episode.controller.pose + travel, after.duration, after.grip
        )
        episode.run(motion, _too_hard)
        _press_as_demonstrated(episode, after, travel[:3])
        shown, posture, at = after.skill, None, at + 1
        rest = steps[at + 1 :]
        enough = at - start >= least
        if not rest or (enough and not _success_fails(graph, after.skill, rest[0].skill)):
            break
        # As mode discovery went on: after the explorations of this skill.
        explore(episode, rotations=rotations)
    first, last = explore(episode, rotations=rotations, posture=posture)
    confirmed = oracle.confirm(index, episode.oracle_frames(first, last), shown)
    for key, value in confirmed.items():
        if key in ("reward", "terms"):
            judgement[key][index] += value[0]
        else:
            judgement[key][index] = value[0]
    return judgement
