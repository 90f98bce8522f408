"""What an agent controls and sees: Cartesian pose, force and grip increments of the hand's
force-position controller, and an observation built from the robot's signals and the oracle.

Shared by the Gymnasium environments and by evaluation (a recovery policy takes over a replay
when the oracle reports a failure), so that a policy acts the same way in both.

Action (``ACTION_DIM`` = 6, each in [-1, 1], scaled by ``ACTION_SCALE`` per step): tcp
displacement x, y, z (2 mm), yaw (0.02 rad), desired contact force along -z (0.5 N; the total
is kept in [0, ``MAX_FORCE``] N) and finger closing (the task's ``recovery_grip_step``, kept
within its ``recovery_grip_range`` of the skill's grip: 0.5 mm within 5 mm, for the grasp 2 mm
within 20 mm). One step runs ``FRAMES_PER_STEP`` frames (50 ms).

Observation (``obs_dim(n_skills, n_modes)`` values, each clipped to [-10, 10]):
``[0:4]`` commanded displacement from the start (x, y, z per cm, yaw per 0.1 rad), ``[4]`` the
desired force (per 5 N), ``[5]`` the grip change (per 2 mm), ``[6:9]`` wrist force and
``[9:12]`` wrist torque (per the task's ``wrist_units``: 10 N and 1 N m, for unscrewing 0.25 N
and 0.025 N m), ``[12:18]`` per finger the mean and peak electrode response
relative to where the agent took over (a corrective retry's: to the episode's first frames, see
``envs.retry``; per 100 counts), then the oracle's belief over modes
(``n_modes``) and its current skill, one-hot (``n_skills``).
"""

from __future__ import annotations

import numpy as np

from manigraph._core import FRAME_DIM
from manigraph.envs.episodes import Episode, oracle_frame
from manigraph.envs.hand import BASE_KP_LINEAR, ELECTRODES

ACTION_DIM = 6
ACTION_SCALE = np.array([0.002, 0.002, 0.002, 0.02, 0.5, 0.0005])
FRAMES_PER_STEP = 5
MAX_FORCE = 10.0
OBS_CLIP = 10.0
BASE_OBS = 18


def obs_dim(n_skills: int, n_modes: int) -> int:
    return BASE_OBS + n_modes + n_skills


def electrode_descriptor(frames: np.ndarray) -> np.ndarray:
    """Per finger the mean and the peak electrode response, averaged over the frames (6,)."""
    e = frames[:, 6 : 6 + 3 * len(ELECTRODES)].reshape(len(frames), 3, len(ELECTRODES))
    return np.concatenate([e.mean(axis=2).mean(axis=0), e.max(axis=2).mean(axis=0)])


class Driver:
    """Runs agent actions on an episode's controller from where the hand is."""

    def __init__(self, episode: Episode) -> None:
        self.episode = episode
        self.scale = ACTION_SCALE.copy()
        self.scale[5] = episode.task.recovery_grip_step
        self.grip_range = episode.task.recovery_grip_range
        self.wrist_units = np.repeat(np.asarray(episode.task.wrist_units, dtype=float), 3)
        self.begin()

    def begin(self) -> None:
        """Takes the present command as the origin of the increments."""
        ctl = self.episode.controller
        self.start = ctl.command.copy()
        self.start_grip = ctl.fingers.copy()
        self.offset = np.zeros(4)  # x, y, z, yaw
        # The force the present command already presses with (servo overtravel), along -z.
        self.force = float(np.clip(-(ctl.command[2] - ctl.pose[2]) * BASE_KP_LINEAR, 0, MAX_FORCE))
        self.start_force = self.force
        self.grip = 0.0
        self.baseline: np.ndarray | None = None

    def act(self, action: np.ndarray) -> np.ndarray:
        """Applies one action; returns the step's raw oracle frames (FRAMES_PER_STEP, 64)."""
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0) * self.scale
        self.offset += a[:4]
        self.force = float(np.clip(self.force + a[4], 0.0, MAX_FORCE))
        self.grip = float(np.clip(self.grip + a[5], -self.grip_range, self.grip_range))
        ctl, sim = self.episode.controller, self.episode.sim
        pose = self.start.copy()
        pose[:3] += self.offset[:3]
        pose[5] += self.offset[3]
        # The commanded start already pushes with start_force; only the change is added.
        cmd = pose.copy()
        cmd[2] -= (self.force - self.start_force) / BASE_KP_LINEAR
        grip = self.start_grip + self.grip
        frames = np.empty((FRAMES_PER_STEP, FRAME_DIM))
        for k in range(FRAMES_PER_STEP):
            sim.command(ctl.joints_for(cmd), grip)
            ctl.command, ctl.fingers = cmd, grip
            frame = sim.step()
            self.episode.record_frame(frame)
            frames[k] = oracle_frame(frame)
        ctl.pose = pose
        ctl.grip = grip
        return frames

    def skill_posture(self) -> dict:
        """The grip, contact force and orientation the skill left the hand in when the agent
        took over: a confirming exploration probes in them, as mode discovery explored."""
        return {
            "grip": self.start_grip.copy(),
            "force": np.array([0.0, 0.0, -self.start_force]),
            "orientation": self.start[3:].copy(),
        }

    def observation(self, frames: np.ndarray, belief: np.ndarray, skill_onehot: np.ndarray):
        desc = electrode_descriptor(frames)
        if self.baseline is None:
            self.baseline = desc.copy()
        ft = frames[:, :6].mean(axis=0)
        obs = np.concatenate(
            [
                self.offset[:3] / 0.01,
                self.offset[3:] / 0.1,
                [self.force / 5.0, self.grip / 0.002],
                ft / self.wrist_units,
                (desc - self.baseline) / 100.0,
                belief,
                skill_onehot,
            ]
        )
        return np.clip(obs, -OBS_CLIP, OBS_CLIP).astype(np.float32)
