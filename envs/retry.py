"""A corrective retry: the failed skill run again from a displaced start, the displacement, extra
force and grip chosen by the agent (a parameterised action primitive in place of 2 mm steps).

The papers' strategy retries a skill whose goal was not detected with 1 N more. A corrective
retry generalises it: the hand lets go (the fingers the skill closes open ``RELEASE`` beyond
where the skill started them; a held tool stays held), clears the contact, moves over the
skill's start displaced by the action, lowers onto it, takes the skill's starting grip again and
runs the skill, as learned, from there. Some recoveries are a sequence that 2 mm steps chosen
at random hardly ever meet: an off-centre pinch is recovered by letting go, moving ~2 cm along
the pinch and pinching again, which PPO did not find in 20,480 steps; as one retry displaced by
~2 cm it is one choice. What the agent learns is still what the oracle pays for: where to
retry from, as the signals of the failure tell it.

Action (``ACTION_DIM`` = 6, each in [-1, 1]): the start's displacement x, y, z and its yaw,
extra desired force along -z (none at or below 0) and the grip's change (more closing at 1,
less at -1), each scaled by the task's :class:`~manigraph.envs.tasks.RetryExtents` (by
default 30, 30, 10 mm and 0.3 rad, 2 N and 5 mm; the grasp's are 10 mm across the pinch and
0.1 rad, as wider ones swept the cylinder into the hand; unscrewing's are narrower still: its
blade has 0.3 mm across the slot, and it lands on the head's top, so none up or down, and the
screwdriver's grip stays as it is). One step is one retry: ``RETRY_ATTEMPTS``
(``envs.registration``) of them at most per episode.
"""

from __future__ import annotations

import numpy as np

from manigraph.envs.control import Motion
from manigraph.envs.driver import FRAMES_PER_STEP, Driver, electrode_descriptor
from manigraph.envs.episodes import Episode

#: Height above the higher of the failed end and the skill's start at which the hand moves over.
CLEARANCE = 0.005  # m
#: How far (m) the fingers a skill closes open beyond its starting grip to let go: an
#: off-centre pinch holds the cylinder by its edge, and the fingers must clear it to move along.
RELEASE = 0.016
#: Durations (s) of letting go, clearing the contact, moving over the start, lowering onto it
#: and taking the skill's starting grip again.
LET_GO, CLEAR, MOVE_OVER, LOWER, REGRIP = 0.3, 0.5, 0.7, 0.5, 0.3
#: The retried skill's target is held this long (s), as a replay holds it for the oracle's window.
HOLD = 0.3


class RetryDriver(Driver):
    """Runs corrective retries of one skill (a :class:`~manigraph.skills.PlannedSkill`) that
    started at ``start_pose`` with ``start_grip`` and aimed at ``target`` (the controller pose
    the replay commanded)."""

    def __init__(
        self, episode: Episode, skill, start_pose: np.ndarray, start_grip: np.ndarray, target
    ) -> None:
        self.skill = skill
        self.skill_start = np.asarray(start_pose, dtype=float).copy()
        self.skill_start_grip = np.asarray(start_grip, dtype=float).copy()
        self.skill_target = np.asarray(target, dtype=float).copy()
        super().__init__(episode)
        self.retry_grip = np.asarray(skill.grip, dtype=float).copy()
        self.extents = episode.task.retry_extents
        # The electrodes are reported relative to the episode's first frames (the hand before
        # it touched anything), not to the failed state as a step-wise recovery's are: where
        # the failed pinch touched the cylinder tells how far off it is (at the papers' sizes
        # the fingers' responses give its offset to 0.12 mm, leave-one-out, of a 1.4 mm
        # spread). Zeroed at the failure, they left the policy only the wrist.
        self.baseline = electrode_descriptor(episode.oracle_frames(0, FRAMES_PER_STEP))

    def act(self, action: np.ndarray) -> np.ndarray:
        """One retry; returns its raw oracle frames (n, 64), from letting go to the hold."""
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        shift = a[:4] * self.extents.pose_scale()
        delta = np.array([shift[0], shift[1], shift[2], 0.0, 0.0, shift[3]])
        force = self.extents.force * max(float(a[4]), 0.0)
        grip = np.asarray(self.skill.grip, dtype=float) + self.extents.grip * float(a[5])
        ep, ctl = self.episode, self.episode.controller
        first = ep.frames
        here = ctl.pose.copy()
        start_grip = self.skill_start_grip
        closes = np.asarray(self.skill.grip, dtype=float) > start_grip + 1e-3
        let_go = np.where(closes, start_grip - RELEASE, start_grip)
        ep.run(Motion("retry_let_go", here, LET_GO, let_go))
        start = self.skill_start + delta
        height = max(here[2], self.skill_start[2], start[2]) + CLEARANCE
        up = here.copy()
        up[2] = height
        ep.run(Motion("retry_clear", up, CLEAR, let_go))
        over = start.copy()
        over[2] = height
        ep.run(Motion("retry_move_over", over, MOVE_OVER, let_go))
        ep.run(Motion("retry_lower", start, LOWER, let_go))
        ep.run(Motion("retry_regrip", start, REGRIP, start_grip))
        ep.run(
            Motion(
                f"retry_{self.skill.skill}",
                self.skill_target + delta,
                self.skill.duration,
                grip,
                np.array([0.0, 0.0, -force]),
                hold=HOLD,
            )
        )
        # What the observation reports: this retry's choice.
        self.offset, self.force, self.grip = shift, force, float(self.extents.grip * a[5])
        self.retry_grip = grip
        return ep.oracle_frames(first)

    def skill_posture(self) -> dict:
        """The retried skill's grip, force and orientation: a confirming exploration without a
        next skill probes in them."""
        ctl = self.episode.controller
        return {
            "grip": self.retry_grip.copy(),
            "force": np.array([0.0, 0.0, -self.force]),
            "orientation": ctl.pose[3:].copy(),
        }
