"""One MuJoCo simulation of a task scene, stepped in 100 Hz frames of 22 physics sub-steps.

:class:`Simulation` owns the model and data, applies the force-position command of a frame, runs
the frame's sub-steps in one ``mj_step`` call and reads every multi-rate sensor from MuJoCo's
history buffers in one call of the Rust read-out (no Python per sub-step). What a real robot
could measure comes back as a :class:`Frame`; simulator ground truth (object pose, contacts) is
kept apart (:meth:`Simulation.body_pose`, :meth:`Simulation.in_contact`), for evaluation only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from manigraph._core import HapticReadout
from manigraph.envs.hand import BASE_JOINTS, ELECTRODES, FINGERS
from manigraph.envs.haptics import SUBSTEPS, NoiseModel, haptic_readout


@dataclass
class Frame:
    """One 100 Hz frame of the signals a real robot has."""

    pose: np.ndarray  # (6,) tcp position (m) and Euler angles roll, pitch, yaw (rad)
    ft: np.ndarray  # (6,) wrist force (N) and torque (N m), tared
    electrodes: np.ndarray  # (3, 21) E1..E19, V1, V2 per finger (counts)
    vibration: np.ndarray  # (3, 22) PAC samples per finger (m/s^2)
    fingers: np.ndarray  # (3,) finger closing positions (m)


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """MuJoCo (w, x, y, z) -> roll, pitch, yaw (intrinsic z-y-x)."""
    w, x, y, z = (float(v) for v in q)  # scalar math: numpy's per-call cost dominates here
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(min(1.0, max(-1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


class Simulation:
    """A compiled scene plus its sensor read-out."""

    def __init__(
        self, xml: str, noise: NoiseModel | None = None, seed: int = 0, render_size=(480, 640)
    ) -> None:
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        if abs(self.model.opt.timestep * SUBSTEPS * 100 - 1.0) > 1e-6:
            raise ValueError("the scene's timestep must be 1/2200 s (22 sub-steps per 10 ms frame)")
        self.noise = noise if noise is not None else NoiseModel()
        self.rng = np.random.default_rng(seed)
        self._render_size = render_size
        self._renderer = None
        m = self.model
        self.base_qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in BASE_JOINTS])
        self.base_dadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in BASE_JOINTS])
        self.base_act = np.array([m.actuator(j).id for j in BASE_JOINTS])
        self.finger_act = np.array([m.actuator(f).id for f in FINGERS])
        self.finger_qadr = np.array([m.jnt_qposadr[m.joint(f"{f}_close").id] for f in FINGERS])
        self.haptics = haptic_readout(self.noise, **self.sensor_layout())
        self.frame_index = 0
        self._pairs_frame, self._pairs = -1, []
        self._body_ids: dict[str, int] = {}

    # -- sensor history -------------------------------------------------------------------------
    def _values_block(self, name: str) -> tuple[int, int]:
        m = self.model
        sid = m.sensor(name).id
        if m.sensor_history[sid, 0] != SUBSTEPS:
            raise ValueError(f"sensor {name} must keep {SUBSTEPS} samples of history")
        return int(m.sensor_historyadr[sid]), int(m.sensor_dim[sid])

    def sensor_layout(self) -> dict:
        """Where the read-out finds this scene's sensors (``haptic_readout``'s arguments):
        ``slots``, (22, 81) indices into ``data.history``: per physical ring slot, the frame's
        block columns (force 3, torque 3, pad 9, touch 57, accelerometers 9); ``cursor``, the
        index of the rings' shared cursor (after the first sensor's history header), from which
        the read-out orders the slots; ``tcp_pos`` and ``tcp_quat`` in ``data.sensordata``."""
        m = self.model
        sensors = (
            ["wrist_force", "wrist_torque"]
            + [f"{f}_pad_{j}" for f in FINGERS for j in ("n", "s1", "s2")]
            + [f"{f}_{e}" for f in FINGERS for e in ELECTRODES]
            + [f"{f}_accel" for f in FINGERS]
        )
        cols = []
        for name in sensors:
            adr, dim = self._values_block(name)
            values = adr + 2 + SUBSTEPS
            # index [k, j] = value j of the k-th physical slot
            cols.append(values + np.arange(SUBSTEPS)[:, None] * dim + np.arange(dim)[None, :])
        return {
            "slots": np.concatenate(cols, axis=1),
            "cursor": self._values_block(sensors[0])[0] + 1,
            "tcp_pos": int(m.sensor("tcp_pos").adr[0]),
            "tcp_quat": int(m.sensor("tcp_quat").adr[0]),
        }

    # -- control --------------------------------------------------------------------------------
    def command(self, pose_target: np.ndarray, grip: np.ndarray) -> None:
        """Base servo targets (x, y, z, yaw, pitch, roll joint values) and finger forces (N)."""
        self.data.ctrl[self.base_act] = pose_target
        self.data.ctrl[self.finger_act] = grip

    def base_joints(self) -> np.ndarray:
        return self.data.qpos[self.base_qadr].copy()

    def step(self) -> Frame:
        """Runs one frame of sub-steps and returns its signals."""
        mujoco.mj_step(self.model, self.data, nstep=SUBSTEPS)
        self.frame_index += 1
        return self.read()

    def read(self) -> Frame:
        z = self.rng.standard_normal(HapticReadout.NOISE_DRAWS)
        d = self.data
        pose, ft, electrodes, vibration = self.haptics.read(d.history, d.sensordata, z)
        return Frame(pose, ft, electrodes, vibration, d.qpos[self.finger_qadr].copy())

    def settle(self, frames: int) -> Frame:
        """Holds the current command for ``frames`` frames, then tares the wrist F/T sensor."""
        for _ in range(frames):
            self.step()
        self.haptics.tare(self.data.history)
        return self.read()

    # -- ground truth (evaluation only) ---------------------------------------------------------
    def body_pose(self, name: str) -> np.ndarray:
        # Body ids cached: a named lookup costs more than the pose itself, every frame.
        i = self._body_ids.get(name)
        if i is None:
            i = self._body_ids[name] = self.model.body(name).id
        out = np.empty(6)
        out[:3] = self.data.xpos[i]
        out[3:] = quat_to_euler(self.data.xquat[i])
        return out

    def _contact_pairs(self) -> list[list[int]]:
        """This frame's contacts as geom id pairs, read once a frame (in MuJoCo's order)."""
        # A handful of contacts per frame: plain Python beats numpy's set operations here.
        if self._pairs_frame != self.frame_index:
            d = self.data
            self._pairs = d.contact.geom[: d.ncon].tolist()
            self._pairs_frame = self.frame_index
        return self._pairs

    def in_contact(self, geoms_a: set[int], geoms_b: set[int]) -> bool:
        return any(
            (a in geoms_a and b in geoms_b) or (b in geoms_a and a in geoms_b)
            for a, b in self._contact_pairs()
        )

    def contact_force(self, geoms_a: set[int], geoms_b: set[int]) -> float:
        """Total normal force (N) of the contacts between two geom sets (ground truth)."""
        total, wrench = 0.0, np.zeros(6)
        for i, (a, b) in enumerate(self._contact_pairs()):
            if (a in geoms_a and b in geoms_b) or (b in geoms_a and a in geoms_b):
                mujoco.mj_contactForce(self.model, self.data, i, wrench)
                total += float(wrench[0])
        return total

    def geoms_of(self, *bodies: str, prefix: str | None = None) -> set[int]:
        m = self.model
        out = set()
        for g in range(m.ngeom):
            body = m.body(m.geom_bodyid[g]).name
            name = m.geom(g).name
            if body in bodies or (prefix is not None and name.startswith(prefix)):
                out.add(g)
        return out

    # -- rendering ------------------------------------------------------------------------------
    def render(self, camera: str | int = -1) -> np.ndarray:
        if self._renderer is None:
            h, w = self._render_size
            self._renderer = mujoco.Renderer(self.model, height=h, width=w)
        self._renderer.update_scene(self.data, camera=camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
