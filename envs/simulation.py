"""One MuJoCo simulation of a task scene, stepped in 100 Hz frames of 22 physics sub-steps.

:class:`Simulation` owns the model and data, applies the force-position command of a frame, runs
the frame's sub-steps in one ``mj_step`` call and reads every multi-rate sensor from MuJoCo's
history buffers with one numpy gather (no Python per sub-step). What a real robot could measure
comes back as a :class:`Frame`; simulator ground truth (object pose, contacts) is kept apart in
:meth:`Simulation.ground_truth`, for evaluation only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from manigraph.envs.hand import BASE_JOINTS, ELECTRODES, FINGERS
from manigraph.envs.haptics import SUBSTEPS, HapticModel, NoiseModel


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
        self.haptics = HapticModel(self.noise, self.rng)
        self._render_size = render_size
        self._renderer = None
        m = self.model
        self.base_qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in BASE_JOINTS])
        self.base_dadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in BASE_JOINTS])
        self.base_act = np.array([m.actuator(j).id for j in BASE_JOINTS])
        self.finger_act = np.array([m.actuator(f).id for f in FINGERS])
        self.finger_qadr = np.array([m.jnt_qposadr[m.joint(f"{f}_close").id] for f in FINGERS])
        self._tcp_pos = m.sensor("tcp_pos").adr[0]
        self._tcp_quat = m.sensor("tcp_quat").adr[0]
        self._build_history_index()
        self.frame_index = 0
        self._pairs_frame, self._pairs = -1, []

    # -- sensor history -------------------------------------------------------------------------
    def _values_block(self, name: str) -> tuple[int, int]:
        m = self.model
        sid = m.sensor(name).id
        if m.sensor_history[sid, 0] != SUBSTEPS:
            raise ValueError(f"sensor {name} must keep {SUBSTEPS} samples of history")
        return int(m.sensor_historyadr[sid]), int(m.sensor_dim[sid])

    def _build_history_index(self) -> None:
        """Flat gather indices into ``data.history``, sample-major in ring order (resolved per
        frame from the ring cursor, which is the same for every sensor)."""
        groups: dict[str, list[str]] = {
            "force": ["wrist_force"],
            "torque": ["wrist_torque"],
            "accel": [f"{f}_accel" for f in FINGERS],
            "pad": [f"{f}_pad_{j}" for f in FINGERS for j in ("n", "s1", "s2")],
            "touch": [f"{f}_{e}" for f in FINGERS for e in ELECTRODES],
        }
        self._groups = {}
        first = None
        for key, names in groups.items():
            cols = []
            for name in names:
                adr, dim = self._values_block(name)
                if first is None:
                    first = adr
                values = adr + 2 + SUBSTEPS
                # index [k, j] = value j of the k-th physical slot
                cols.append(values + np.arange(SUBSTEPS)[:, None] * dim + np.arange(dim)[None, :])
            self._groups[key] = np.concatenate(cols, axis=1)  # (22, total dim) physical slots
        self._cursor_adr = first + 1
        self._order_cursor = None

    def _gather(self) -> dict[str, np.ndarray]:
        cursor = int(self.data.history[self._cursor_adr])
        if cursor != self._order_cursor:
            self._order = (cursor + 1 + np.arange(SUBSTEPS)) % SUBSTEPS
            self._ordered = {k: v[self._order] for k, v in self._groups.items()}
            self._order_cursor = cursor
        h = self.data.history
        return {k: h[v] for k, v in self._ordered.items()}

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
        g = self._gather()
        hm = self.haptics
        ft = hm.wrist(g["force"], g["torque"])
        touch = g["touch"].mean(axis=0).reshape(len(FINGERS), len(ELECTRODES))
        pad = g["pad"].mean(axis=0).reshape(len(FINGERS), 3)[:, 1:]  # shear deflections
        electrodes = hm.with_virtual(hm.electrodes(touch, pad))
        vibration = hm.vibration(g["accel"].reshape(SUBSTEPS, len(FINGERS), 3))
        sd = self.data.sensordata
        pos = sd[self._tcp_pos : self._tcp_pos + 3]
        euler = quat_to_euler(sd[self._tcp_quat : self._tcp_quat + 4])
        n = self.noise
        pose = np.concatenate(
            [
                pos + n.position * self.rng.standard_normal(3),
                euler + n.angle * self.rng.standard_normal(3),
            ]
        )
        return Frame(pose, ft, electrodes, vibration, self.data.qpos[self.finger_qadr].copy())

    def settle(self, frames: int) -> Frame:
        """Holds the current command for ``frames`` frames, then tares the wrist F/T sensor."""
        for _ in range(frames):
            self.step()
        g = self._gather()
        self.haptics.set_tare(np.concatenate([g["force"].mean(axis=0), g["torque"].mean(axis=0)]))
        self.haptics.hp_prev_in = None
        return self.read()

    # -- ground truth (evaluation only) ---------------------------------------------------------
    def body_pose(self, name: str) -> np.ndarray:
        b = self.data.body(name)
        return np.concatenate([b.xpos, quat_to_euler(b.xquat)])

    def in_contact(self, geoms_a: set[int], geoms_b: set[int]) -> bool:
        # A handful of contacts per frame: plain Python beats numpy's set operations here.
        if self._pairs_frame != self.frame_index:
            d = self.data
            self._pairs = d.contact.geom[: d.ncon].tolist()
            self._pairs_frame = self.frame_index
        return any(
            (a in geoms_a and b in geoms_b) or (b in geoms_a and a in geoms_b)
            for a, b in self._pairs
        )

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
