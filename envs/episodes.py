"""Episodes: a task run in simulation, recorded frame by frame, with ground-truth events.

An :class:`Episode` builds the task's scene (with the perturbation the robot does not know
about), grips the held object, tares the wrist sensor and then runs motions, recording every
100 Hz frame: the robot's signals, the commanded action, and, apart from them, the ground truth
(object pose, contact states). :meth:`Episode.recording` returns a :class:`Recording`, whose
events are the debounced rising edges of the task's ground-truth contact states, searched in the
task's event order.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from manigraph.envs.control import Controller, Motion
from manigraph.envs.hand import ELECTRODES, FINGERS
from manigraph.envs.haptics import tactile_arrays
from manigraph.envs.simulation import Frame, Simulation
from manigraph.envs.tasks import Perturbation, TaskConfig, make_task

#: A state change counts as an event once it has held for this many frames (a sliding contact in
#: MuJoCo opens for single steps).
DEBOUNCE_FRAMES = 3
RATE_HZ = 100


@dataclass
class Recording:
    """One recorded episode. Signals are (T, ...) arrays at 100 Hz; ``object_pose`` and
    ``events`` are simulator ground truth, for evaluation only."""

    task: str
    config: TaskConfig
    perturbation: Perturbation
    seed: int
    pose: np.ndarray  # (T, 6)
    ft: np.ndarray  # (T, 6)
    electrodes: np.ndarray  # (T, 3, 21): E1..E19, V1, V2 per finger
    vibration: np.ndarray  # (T, 3, 22)
    fingers: np.ndarray  # (T, 3)
    actions: np.ndarray  # (T, 9): commanded tcp pose (6) and finger closing targets (3)
    object_pose: np.ndarray  # (T, 6)
    events: list[tuple[str, int]] = field(default_factory=list)
    motions: list[tuple[str, int]] = field(default_factory=list)
    success: bool = False

    @property
    def num_frames(self) -> int:
        return self.pose.shape[0]

    def signals(self) -> dict[str, np.ndarray]:
        """The four modalities as (T, d) arrays, as segmentation reads them: pose (6), ft (6),
        electrodes (57: E1..E19 of each finger), vibration (66: 22 samples of each finger)."""
        t = self.num_frames
        return {
            "pose": self.pose,
            "ft": self.ft,
            "electrodes": self.electrodes[:, :, : len(ELECTRODES)].reshape(t, -1),
            "vibration": self.vibration.reshape(t, -1),
        }

    def tactile_arrays(self) -> list[np.ndarray]:
        """The four tactile arrays that ST-HMP reads (``haptics.tactile_arrays``)."""
        return tactile_arrays(self.electrodes, self.vibration)

    def oracle_frames(self) -> np.ndarray:
        """(T, 64): the raw frames the oracle reads (F/T, E1..E19 of each finger, tcp height)."""
        return oracle_rows(self.ft, self.electrodes, self.pose)

    def to_demonstration(self):
        from manigraph.synthetic import Demonstration

        return Demonstration(self.signals(), list(self.events), RATE_HZ)


def oracle_rows(ft: np.ndarray, electrodes: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(T, 64): frames as the oracle reads them (F/T, E1..E19 of each finger, tcp height) from
    ft (T, 6), electrodes (T, 3, 21) and pose (T, 6)."""
    el = np.asarray(electrodes)[:, :, : len(ELECTRODES)].reshape(len(ft), -1)
    return np.concatenate([ft, el, np.asarray(pose)[:, 2:3]], axis=1)


def oracle_frame(frame: Frame) -> np.ndarray:
    """(64,): one frame as the oracle reads it."""
    return oracle_rows(frame.ft[None], frame.electrodes[None], frame.pose[None])[0]


def extract_events(states: list[dict[str, bool]], order: tuple[str, ...]) -> list[tuple[str, int]]:
    """First debounced rising edge of each state, each searched after the previous event."""
    events, start = [], 0
    n = len(states)
    for name in order:
        series = np.array([s.get(name, False) for s in states], dtype=bool)
        found = None
        for f in range(max(start, 1), n - DEBOUNCE_FRAMES + 1):
            if not series[f - 1] and series[f : f + DEBOUNCE_FRAMES].all():
                found = f
                break
        if found is not None:
            events.append((name, found))
            start = found + 1
    return events


class Episode:
    """A task scene in simulation with a controller and a recorder."""

    def __init__(
        self,
        config: TaskConfig,
        perturbation: Perturbation | None = None,
        seed: int = 0,
        settle_frames: int = 40,
    ) -> None:
        perturbation = perturbation if perturbation is not None else Perturbation()
        self.config, self.perturbation, self.seed = config, perturbation, seed
        self.task = make_task(config)
        self.scene = self.task.scene(perturbation)
        self.sim = Simulation(self.scene.xml, noise=config.noise, seed=seed)
        self.sim.data.qpos[self.sim.finger_qadr] = self.scene.fingers
        mujoco.mj_forward(self.sim.model, self.sim.data)
        self.controller = Controller(self.sim, self.scene.hand_origin)
        self.controller.fingers = np.asarray(self.scene.grip, dtype=float)
        self.sim.command(self.controller.joints_for(self.controller.pose), self.scene.grip)
        self.sim.settle(settle_frames)
        self.task.prepare(self.sim)
        self._rows: dict[str, list[np.ndarray]] = {
            k: [] for k in ("pose", "ft", "electrodes", "vibration", "fingers", "actions", "object")
        }
        self._states: list[dict[str, bool]] = []
        self.history: dict[str, bool] = {}
        self.motions: list[tuple[str, int]] = []
        self.on_frame: Callable[[Frame], None] | None = None

    @property
    def frames(self) -> int:
        return len(self._states)

    def record_frame(self, frame: Frame) -> None:
        """Records one frame (the controller calls it for every frame it runs)."""
        sim, ctl, r = self.sim, self.controller, self._rows
        self.task.physics_update(sim)
        self.task.track(sim, self.history)
        r["pose"].append(frame.pose)
        r["ft"].append(frame.ft)
        r["electrodes"].append(frame.electrodes)
        r["vibration"].append(frame.vibration)
        r["fingers"].append(frame.fingers)
        r["actions"].append(np.concatenate([ctl.command, ctl.fingers]))
        r["object"].append(sim.body_pose("object"))
        self._states.append(self.task.contact_state(sim))
        if self.on_frame is not None:
            self.on_frame(frame)

    def oracle_frames(self, first: int = 0, last: int | None = None) -> np.ndarray:
        """(n, 64): recorded frames ``first:last`` as the oracle reads them."""
        r = self._rows
        return oracle_rows(
            np.asarray(r["ft"][first:last]),
            np.asarray(r["electrodes"][first:last]),
            np.asarray(r["pose"][first:last]),
        )

    def electrodes(self, first: int = 0, last: int | None = None) -> np.ndarray:
        """(n, 3, 21): the electrodes (E1..E19, V1, V2 per finger) of frames ``first:last``."""
        return np.asarray(self._rows["electrodes"][first:last])

    def recording_success(self) -> bool:
        """Ground truth: whether the task has succeeded so far (evaluation only)."""
        return bool(self.task.success(self.sim, self.history))

    def contact_state(self) -> dict[str, bool]:
        """Ground truth of the present frame (evaluation only)."""
        return self._states[-1] if self._states else self.task.contact_state(self.sim)

    def contact_states(self, first: int = 0, last: int | None = None) -> list[dict[str, bool]]:
        """Ground truth of frames ``first:last`` (evaluation only)."""
        return self._states[first:last]

    def run(self, motion: Motion, goal: Callable[[Frame], bool] | None = None) -> bool:
        """Runs one motion, recording it; returns whether ``goal`` ended it early."""
        self.motions.append((motion.name, self.frames))
        _, fired = self.controller.run(motion, self.record_frame, goal)
        return fired

    def demonstrate(self, rng: np.random.Generator | None = None) -> Recording:
        """Runs the task's scripted demonstration and returns the recording."""
        rng = rng if rng is not None else np.random.default_rng(self.seed)
        for motion in self.task.demonstration(self.sim, self.scene, rng):
            self.run(motion)
        return self.recording()

    def recording(self) -> Recording:
        r = self._rows
        if not self._states:
            raise ValueError("the episode has no frames yet")
        return Recording(
            task=self.config.name,
            config=self.config,
            perturbation=self.perturbation,
            seed=self.seed,
            pose=np.array(r["pose"]),
            ft=np.array(r["ft"]),
            electrodes=np.array(r["electrodes"]),
            vibration=np.array(r["vibration"]),
            fingers=np.array(r["fingers"]),
            actions=np.array(r["actions"]),
            object_pose=np.array(r["object"]),
            events=extract_events(self._states, self.task.events),
            motions=list(self.motions),
            success=self.task.success(self.sim, self.history),
        )

    def close(self) -> None:
        self.sim.close()


def demonstrate(
    config: TaskConfig,
    seed: int,
    perturbation: Perturbation | None = None,
    on_frame: Callable[[Episode], None] | None = None,
) -> Recording:
    """One seeded demonstration: the object pose varies as a teacher would place it.
    ``on_frame(episode)`` runs after every recorded frame (a video grabs its pictures there)."""
    rng = np.random.default_rng(seed)
    if perturbation is None and config.variability > 0:
        # Human-like placement of the object (+-5 mm): the teacher sees it; a replay would not.
        offset = tuple(rng.uniform(-0.005, 0.005, size=2) * config.variability)
        if config.task == "unscrew":
            offset = (0.0, 0.0)  # the screw is fixed in the fixture
        perturbation = Perturbation(object_offset=offset)
    ep = Episode(config, perturbation, seed)  # None: the unperturbed world
    if on_frame is not None:
        ep.on_frame = lambda _frame: on_frame(ep)
    try:
        return ep.demonstrate(rng)
    finally:
        ep.close()


__all__ = ["Episode", "Recording", "demonstrate", "extract_events", "oracle_frame", "FINGERS"]
