"""Force-position control of the hand: the primitive every skill and demonstration runs.

A :class:`Motion` moves the tool centre point (between the fingertips) from where it is to a
target pose along a minimum-jerk path while commanding grip forces, and adds a desired contact
force along an axis as servo overtravel (the base servos are an impedance of
``BASE_KP_LINEAR`` N/m: a target ``F / kp`` past where the hand is stopped pushes with ``F``).
:class:`Controller` turns tcp poses into base joint targets and runs motions frame by frame,
with a hook that ends a motion early when a goal detector fires (METHODS §4).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from manigraph._core import NonFiniteError, ShapeError
from manigraph.envs.hand import BASE_KP_LINEAR, FINGER_LENGTH
from manigraph.envs.simulation import Frame, Simulation


def rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rz(yaw) Ry(pitch) Rx(roll): the order of the base's hinge joints."""
    cr, sr, cp, sp, cy, sy = (
        np.cos(roll),
        np.sin(roll),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(yaw),
        np.sin(yaw),
    )
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


@dataclass
class Motion:
    """One primitive: reach ``target`` (tcp x, y, z, roll, pitch, yaw) in ``duration`` s."""

    name: str
    target: np.ndarray
    duration: float
    grip: np.ndarray = field(default_factory=lambda: np.zeros(3))  # finger closing targets, m
    force: np.ndarray = field(default_factory=lambda: np.zeros(3))  # desired contact force, N
    hold: float = 0.0  # seconds to keep commanding the target after arriving
    via: np.ndarray | None = None  # optional offset of the path's midpoint (human-like paths)
    # Optional tcp x, y (K, 2) the path passes through on its way to the target: a hand tracing
    # a curve in the plane. The minimum-jerk phase runs along the polyline's length (the hand
    # does not stop at them); height and orientation move as in a straight motion.
    waypoints: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.waypoints is not None:
            w = np.asarray(self.waypoints, dtype=float)
            if w.ndim != 2 or w.shape[1] != 2:
                raise ShapeError(
                    f"motion {self.name!r}: waypoints of shape {w.shape}, expected (K, 2) tcp x, y"
                )
            if not np.all(np.isfinite(w)):
                raise NonFiniteError(f"motion {self.name!r}: non-finite waypoint")
            self.waypoints = w

    @property
    def frames(self) -> int:
        return max(1, int(round((self.duration + self.hold) * 100)))


class Controller:
    """Runs motions on a :class:`Simulation`; ``origin`` is the base position at joint zero."""

    def __init__(self, sim: Simulation, origin: np.ndarray) -> None:
        self.sim = sim
        self.origin = np.asarray(origin, dtype=float)
        self.grip = np.zeros(3)
        self.pose = self.tcp_of_joints(sim.base_joints())
        self.command = self.pose.copy()  # last commanded tcp pose, force overtravel included
        self.fingers = np.zeros(3)  # last commanded finger closing targets
        self._tcp_offset: tuple[bytes, np.ndarray] = (b"", np.zeros(3))

    def joints_for(self, tcp_pose: np.ndarray) -> np.ndarray:
        """Base joint targets (x, y, z, yaw, pitch, roll) that put the tcp at ``tcp_pose``."""
        p, (roll, pitch, yaw) = tcp_pose[:3], tcp_pose[3:]
        # The tcp's offset from the base, kept while the angles stay the same to the bit (most
        # motions hold the orientation; the rotation's numpy calls cost ~10 us a frame).
        key = np.asarray(tcp_pose[3:], dtype=float).tobytes()
        if key != self._tcp_offset[0]:
            offset = rotation(roll, pitch, yaw) @ np.array([0.0, 0.0, -FINGER_LENGTH])
            self._tcp_offset = (key, offset)
        base = p - self._tcp_offset[1]
        return np.concatenate([base - self.origin, [yaw, pitch, roll]])

    def tcp_of_joints(self, q: np.ndarray) -> np.ndarray:
        yaw, pitch, roll = q[3:]
        p = self.origin + q[:3] + rotation(roll, pitch, yaw) @ np.array([0.0, 0.0, -FINGER_LENGTH])
        return np.concatenate([p, [roll, pitch, yaw]])

    def run(
        self,
        motion: Motion,
        on_frame: Callable[[Frame], None] | None = None,
        goal: Callable[[Frame], bool] | None = None,
    ) -> tuple[list[Frame], bool]:
        """Runs ``motion``; returns its frames and whether ``goal`` fired (ending it early)."""
        start = self.pose.copy()
        n_move = max(1, int(round(motion.duration * 100)))
        frames = []
        overtravel = np.asarray(motion.force, dtype=float) / BASE_KP_LINEAR
        grip = np.asarray(motion.grip, dtype=float)
        travel = motion.target - start
        trace = None if motion.waypoints is None else _Trace(start[:2], motion)
        for k in range(motion.frames):
            s = min_jerk((k + 1) / n_move)
            pose = start + s * travel
            if trace is not None:
                pose[:2] = trace.at(s)
            if motion.via is not None:
                pose = pose + np.sin(np.pi * min(1.0, (k + 1) / n_move)) * motion.via
            cmd = pose.copy()
            cmd[:3] += overtravel * s
            self.sim.command(self.joints_for(cmd), grip)
            self.command, self.fingers = cmd, grip
            frame = self.sim.step()
            frames.append(frame)
            if on_frame is not None:
                on_frame(frame)
            self.pose = pose
            if goal is not None and goal(frame):
                return frames, True
        self.pose = motion.target.copy()
        self.grip = np.asarray(motion.grip, dtype=float)
        return frames, False


class _Trace:
    """A motion's path in the plane, from its start through its waypoints to its target."""

    def __init__(self, start: np.ndarray, motion: Motion) -> None:
        pts = np.vstack([start, motion.waypoints, motion.target[:2]])
        self.points = pts
        self.cumulative = np.concatenate(
            [[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
        )

    def at(self, s: float) -> np.ndarray:
        total = self.cumulative[-1]
        if total == 0.0:
            return self.points[-1].copy()
        d = s * total
        return np.array([np.interp(d, self.cumulative, self.points[:, i]) for i in range(2)])
