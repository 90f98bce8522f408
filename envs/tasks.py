"""The three tasks: their scenes, scripted demonstrators, ground-truth events and success.

Each task turns a :class:`TaskConfig` and a :class:`Perturbation` into a scene, knows how a
human teacher would demonstrate it (a list of :class:`~manigraph.envs.control.Motion`, with
human-like variability in timing, path and object pose drawn from a seeded generator), and reads
ground truth from the simulator: which contact states hold (events are their changes) and whether
the task succeeded. Ground truth is for evaluation only; nothing that learns reads it.

Perturbations are what the robot does not know: an object moved or turned, friction changed.
They produce the papers' failures: missing the groove, jamming at the corner, the tip missing the
screw head, twisting without insertion, the object slipping out of the grasp.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from manigraph.envs import scenes
from manigraph.envs.control import Motion
from manigraph.envs.hand import FINGER_KP
from manigraph.envs.haptics import NoiseModel
from manigraph.envs.scenes import Scene
from manigraph.envs.simulation import Simulation

TASKS = ("grasp", "unscrew", "peg")


class TaskConfigError(ValueError):
    """A task configuration that cannot be simulated (unknown task, impossible geometry...)."""


@dataclass(frozen=True)
class Perturbation:
    """Changes to the world that the robot does not know about."""

    object_offset: tuple[float, float] = (0.0, 0.0)  # m, in the table plane
    object_yaw: float = 0.0  # rad (the screw's slot for unscrew)
    friction_scale: float = 1.0

    def __post_init__(self) -> None:
        if not np.all(np.isfinite(self.object_offset)) or not np.isfinite(self.object_yaw):
            raise TaskConfigError("perturbation offsets must be finite")
        if not (0.05 <= self.friction_scale <= 5.0):
            raise TaskConfigError(
                f"perturbation.friction_scale must be in [0.05, 5], got {self.friction_scale}"
            )


#: The world as the robot was shown it.
NOMINAL = Perturbation()


@dataclass(frozen=True)
class TaskConfig:
    """Which task, its geometry, sensor noise and the teacher's variability."""

    task: str = "grasp"
    groove: str = "straight"  # peg only: straight, square, curved
    clearance: float = 0.001  # peg only: hole width minus peg diameter, m
    noise: NoiseModel = field(default_factory=NoiseModel)
    variability: float = 1.0  # scale of the demonstrator's timing, path and pose variation

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise TaskConfigError(f"unknown task {self.task!r}; known: {list(TASKS)}")
        if self.groove not in scenes.GROOVES:
            raise TaskConfigError(f"unknown groove {self.groove!r}; known: {list(scenes.GROOVES)}")
        try:
            scenes.check_clearance(self.clearance)
        except ValueError as e:
            raise TaskConfigError(str(e)) from None
        if not (np.isfinite(self.variability) and 0.0 <= self.variability <= 3.0):
            raise TaskConfigError(f"variability must be in [0, 3], got {self.variability}")

    @property
    def name(self) -> str:
        return f"peg-{self.groove}" if self.task == "peg" else self.task

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], where: str = "task config") -> TaskConfig:
        known = {f.name for f in fields(cls)}
        bad = set(data) - known
        if bad:
            raise TaskConfigError(
                f"{where}: unknown key(s) {sorted(bad)}; allowed: {sorted(known)}"
            )
        kwargs = dict(data)
        if "noise" in kwargs:
            noise = dict(kwargs["noise"])
            nk = {f.name for f in fields(NoiseModel)}
            if set(noise) - nk:
                bad_noise = sorted(set(noise) - nk)
                raise TaskConfigError(
                    f"{where}: noise: unknown key(s) {bad_noise}; allowed: {sorted(nk)}"
                )
            try:
                kwargs["noise"] = NoiseModel(**noise)
            except ValueError as e:
                raise TaskConfigError(f"{where}: {e}") from None
        return cls(**kwargs)

    def to_mapping(self) -> dict[str, Any]:
        return {
            "task": self.task,
            "groove": self.groove,
            "clearance": self.clearance,
            "noise": dict(self.noise.__dict__),
            "variability": self.variability,
        }


# -- helpers -----------------------------------------------------------------------------------
def _polyline_length(points) -> float:
    return float(np.linalg.norm(np.diff(np.asarray(points, dtype=float), axis=0), axis=1).sum())


def _pose(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    return np.array([x, y, z, 0.0, 0.0, yaw])


@dataclass(frozen=True)
class RetryExtents:
    """How far a corrective retry (``envs.retry``) goes at full action: the start's displacement
    (m, along x, y, z), its turn (rad), the extra force along -z (N) and the grip's change (m)."""

    displacement: tuple[float, float, float] = (0.03, 0.03, 0.01)
    yaw: float = 0.3
    force: float = 2.0
    grip: float = 0.005

    def pose_scale(self) -> np.ndarray:
        """(4,): the start's displacement x, y, z and yaw at full action."""
        return np.array([*self.displacement, self.yaw])


class Task:
    """A task's scene, demonstrator and ground truth; subclasses fill them in."""

    #: Ground-truth events in the order a nominal demonstration produces them.
    events: tuple[str, ...] = ()
    #: How far (m) a recovery policy may open or close the fingers from the skill's grip, and
    #: by how much per step at most.
    recovery_grip_range: float = 0.005
    recovery_grip_step: float = 0.0005
    #: Whether a recovery may land in a later skill's success (the peg found the groove and
    #: dropped straight into the hole).
    recovery_skips_ahead: bool = True
    #: How many of the plan's next skills a recovery's probe runs at least before its
    #: explorations judge the last one (``envs.exploration.confirm_by_probe``; it runs more
    #: where a skill's success shows nothing the one after it needs); None: the rest of the
    #: plan.
    probe_skills: int | None = 1
    #: How a learned recovery acts: ``"recovery"``, 2 mm steps of the hand's force-position
    #: controller (``envs.driver``), or ``"retry"``, corrective retries of the failed skill
    #: from a displaced start (``envs.retry``).
    recovery_kind: str = "recovery"
    #: How far a corrective retry goes at full action (``recovery_kind = "retry"``).
    retry_extents: RetryExtents = RetryExtents()
    #: The units (N, N m) in which a recovery policy observes the wrist's force and torque
    #: (``envs.driver``): about the spread of the contacts a recovery starts from, so that a
    #: policy network's inputs are of order one.
    wrist_units: tuple[float, float] = (10.0, 1.0)

    def __init__(self, config: TaskConfig) -> None:
        self.config = config

    def scene(self, perturbation: Perturbation = NOMINAL) -> Scene:
        raise NotImplementedError

    def demonstration(
        self, sim: Simulation, scene: Scene, rng: np.random.Generator
    ) -> list[Motion]:
        raise NotImplementedError

    def contact_state(self, sim: Simulation) -> dict[str, bool]:
        """Ground-truth states whose rising edges are the task's events."""
        raise NotImplementedError

    def success(self, sim: Simulation, history: dict[str, bool]) -> bool:
        raise NotImplementedError

    # shared
    def _jitter(self, rng: np.random.Generator, scale: float) -> float:
        return float(rng.uniform(-scale, scale) * self.config.variability)

    def _duration(self, rng: np.random.Generator, nominal: float) -> float:
        return nominal * float(np.exp(rng.normal(0.0, 0.12 * self.config.variability)))

    def prepare(self, sim: Simulation) -> None:
        """Caches geom sets for the ground-truth checks."""

    def track(self, sim: Simulation, history: dict[str, bool]) -> None:
        """Per-frame ground-truth bookkeeping that success needs (e.g. 'was it lifted')."""

    def physics_update(self, sim: Simulation) -> None:
        """Per-frame changes of the world's own physics (e.g. thread stiction)."""

    def probe_length(self, plan: list, at: int) -> int:
        """How many skills of ``plan`` (a list of :class:`~manigraph.skills.PlannedSkill`)
        after index ``at``, the skill a recovery is confirmed for, its probe runs at least."""
        return len(plan) - 1 - at if self.probe_skills is None else self.probe_skills


class GraspTask(Task):
    """Reach a cylinder, close one finger, pinch, lift ~15 cm, squeeze, place it back, release.

    At the top the teacher tightens its pinch before carrying the cylinder back down, as people
    do once a load hangs from their fingers (the hold phase's grip force, Johansson and
    Westling). That squeeze is the sensory event that ends the lift: a smooth stop in the air
    changes neither the fingertips nor the wrist, so without it lift-off to touch-down is one
    segment that ends where it began (000 labels this event "lifting the object above the
    targeted pose"). It also tells placing from pinching, which end at one pose.
    """

    events = ("finger_contact", "grasp", "lift_off", "squeeze", "touch_down", "release")
    LIFT = 0.15
    #: An off-centre pinch holds the cylinder by its edge: letting go and pinching again 2 cm
    #: along takes the fingers about 15 mm open.
    recovery_grip_range = 0.02
    #: In a quarter of a second, as a hand lets go; at 0.5 mm a step, a policy exploring at
    #: random hardly ever opened far enough.
    recovery_grip_step = 0.002
    #: Pinched again on the table, the cylinder reads like it does once placed (held on the
    #: table): skipping ahead, a re-pinch was paid as the place's success, confirmed by the
    #: release that follows it. A grasp's recovery has to show its own skill's success.
    recovery_skips_ahead = False
    #: Letting go, moving ~2 cm along the pinch and pinching again: a sequence 2 mm steps
    #: explored at random hardly ever meet (PPO found none in 20,480 steps), one retry.
    recovery_kind = "retry"
    #: Along the pinch as far as the default (the off-centre pinch is 19-24 mm off), across it
    #: and turned less: a retry 23 mm across and 0.18 rad turned swept the cylinder into the
    #: closing hand, which every contact state then read as a success, and the relative
    #: replay carried it 2.4-9.3 cm from where it stood (PPO found it within 1,500 retries).
    retry_extents = RetryExtents(displacement=(0.03, 0.01, 0.01), yaw=0.1)
    #: Extra finger closing force (N) of the squeeze at the top, over the pinch's 6, 3, 3 N.
    SQUEEZE = np.array([4.0, 2.0, 2.0])
    #: Pad normal force (N, all three fingers) above which the cylinder counts as squeezed
    #: (ground truth; the pinch presses ~8 N, the squeeze ~12 N).
    SQUEEZED_FORCE = 10.0
    #: How far (m) the thumb closes past touching the cylinder before the others close (~0.6 N).
    #: Pressed 1.5 mm, seed 1's reach no longer split between two modes, but the thumb on an
    #: off-centre cylinder's edge showed the reach failed: a failure no retry of it recovered.
    THUMB_PRESS = 0.0006
    #: Roll and pitch (rad) within which the cylinder stands upright (success, ``tilted``).
    UPRIGHT = 0.2

    def scene(self, perturbation: Perturbation = NOMINAL) -> Scene:
        return scenes.grasp_scene(
            object_xy=perturbation.object_offset, friction=0.8 * perturbation.friction_scale
        )

    def prepare(self, sim: Simulation) -> None:
        self.cyl = sim.geoms_of("object")
        self.table = {sim.model.geom("table").id}
        self.pads = [{sim.model.geom(f"{f}_tip").id} for f in ("thumb", "finger1", "finger2")]
        self.cylinder = sim.model.body("object").id  # looked up once: track runs every frame
        self.start_xy = sim.data.xpos[self.cylinder][:2].copy()
        m = sim.model
        # The cylinder's surface sets its contacts' friction (priority 2 in the scene).
        self.friction = float(m.geom_friction[m.geom("cylinder").id][0])
        self.weight = float(m.body_mass[self.cylinder]) * -float(m.opt.gravity[2])

    def demonstration(self, sim, scene, rng):
        # The teacher sees where the cylinder is.
        cx, cy = sim.data.body("object").xpos[:2]
        z = scenes.CYLINDER_HALF_HEIGHT * 0.9 + self._jitter(rng, 0.004)
        grasp = _pose(cx + self._jitter(rng, 0.002), cy, z)
        touch = scenes.cylinder_touch()
        fopen = scene.grip
        thumb = np.array([touch[0] + self.THUMB_PRESS, fopen[1], fopen[2]])
        pinch = touch + np.array([6.0, 3.0, 3.0]) / FINGER_KP
        squeeze = pinch + self.SQUEEZE / FINGER_KP
        lift = grasp + _pose(0, 0, self.LIFT + self._jitter(rng, 0.01))
        place = grasp + _pose(0, 0, -0.001)  # a touch below where it was: set it down firmly
        d = self._duration
        via = np.array([0.0, self._jitter(rng, 0.01), 0.03 + self._jitter(rng, 0.01), 0, 0, 0])
        return [
            Motion("reach", grasp, d(rng, 2.0), fopen, via=via, hold=d(rng, 0.3)),
            Motion("close_finger", grasp, d(rng, 0.5), thumb, hold=d(rng, 0.3)),
            Motion("pinch", grasp, d(rng, 0.5), pinch, hold=d(rng, 0.4)),
            Motion("lift", lift, d(rng, 2.0), pinch, hold=d(rng, 0.2)),
            Motion("squeeze", lift, d(rng, 0.3), squeeze, hold=d(rng, 0.3)),
            Motion(
                "place", place, d(rng, 2.0), squeeze, force=np.array([0, 0, -2.0]), hold=d(rng, 0.4)
            ),
            Motion("release", place, d(rng, 0.4), fopen, hold=d(rng, 0.3)),
            Motion("retreat", place + _pose(0, 0, 0.08), d(rng, 1.0), fopen),
        ]

    def contact_state(self, sim):
        pads = [sim.in_contact(p, self.cyl) for p in self.pads]
        on_table = sim.in_contact(self.cyl, self.table)
        pressed = sum(sim.contact_force(p, self.cyl) for p in self.pads) if all(pads) else 0.0
        return {
            "finger_contact": pads[0],
            "grasp": all(pads),
            "lift_off": not on_table,
            "squeeze": not on_table and pressed > self.SQUEEZED_FORCE,
            "touch_down": on_table,
            "release": not any(pads),
            # The pinch's friction cannot carry the cylinder (it would slip out when lifted):
            # what tells a slippery pinch from a firm one in the evaluation (they touch alike,
            # and their explorations fell into one mode); not an event of the task.
            "weak_grasp": all(pads) and self.friction * pressed < self.weight,
            # Not upright, as the task's success tests it: an off-centre pinch lifts the
            # cylinder by its edge, hanging ~1 rad over, and places it so, pressing 14 N into
            # the table with the hand 6 mm higher. Its flags were otherwise those of a clean
            # placement, and mode discovery's failure mode for it counted as the placement's
            # missed success; not an event of the task.
            "tilted": not self._upright(sim),
        }

    def _upright(self, sim) -> bool:
        roll, pitch = sim.body_pose("object")[3:5]
        return bool(abs(roll) < self.UPRIGHT and abs(pitch) < self.UPRIGHT)

    def success(self, sim, history):
        pos = sim.data.xpos[self.cylinder]
        back = np.linalg.norm(pos[:2] - self.start_xy) < 0.02 and pos[2] < 0.06
        return bool(history.get("lifted", False) and self._upright(sim) and back)

    def track(self, sim, history):
        if sim.data.xpos[self.cylinder][2] > scenes.CYLINDER_HALF_HEIGHT + 0.8 * self.LIFT * 0.9:
            history["lifted"] = True


class UnscrewTask(Task):
    """Bring a held screwdriver to a screw, insert the blade into the slot, twist until it turns."""

    events = ("tip_contact", "insertion", "loosen")
    #: The blade beside the head is recovered by landing it again, displaced: 2 mm steps
    #: lifting it over the head's end, along and down again are a sequence PPO never met.
    recovery_kind = "retry"
    #: The blade (0.6 mm) has 0.3 mm either way across the 1.2 mm slot and misses it turned
    #: by 0.05 rad, where the grasp's extents (30 mm, 0.3 rad) would put a random retry;
    #: along the slot the head is 10 mm long. So only along the slot does a retry go far; the
    #: rest stays within what the slot forgives (with 1 mm across, 3 mm up or down, 0.03 rad
    #: and 1 mm of grip most exploring retries missed whatever they did along it: 8-24% of
    #: PPO's training episodes were confirmed, with these 46-74%; in the quick run's
    #: evaluation random retries recover 1 of 10 failure starts, PPO's 8). None up or down:
    #: the blade lands on the head's hard top, where a lower target only presses harder (the
    #: force's part of the action), and the probe's turn and insert, run from the landing,
    #: kept that press: PPO's retries 0.6-0.85 mm low put the blade centred in the slot and
    #: the probe's exploration pressed 1 N harder than mode discovery's (4.9 sd, novel), so
    #: that such recoveries were refused and the next retry lost the slot. No grip change
    #: either: the tool stays held, and a looser hold lets it shift as it lands (of 10 failure
    #: starts, a retry 7.2 mm along was confirmed at 10, with 0.35 mm less grip, what PPO
    #: learned, at 7: the blade came down 1.4 mm further from the head's centre).
    retry_extents = RetryExtents(displacement=(0.012, 0.0002, 0.0), yaw=0.02, grip=0.0)
    #: A retried landing reads, on its way down, like the turn's success: skipping ahead, the
    #: probe then left the turn out and its insert started with the blade across the slot.
    recovery_skips_ahead = False
    #: The blade beside the head pushes on it with 0.2 +- 0.2 N and 0.02 +- 0.02 N m (40 failure
    #: starts); those tell how far off the screw is (a linear fit: 0.28 mm rms), but per 10 N and
    #: per N m they were inputs of 0.02 to the policy network.
    wrist_units = (0.25, 0.025)

    #: Through the rest of the plan: a landing that reads as success after the turn, the
    #: insert or the first twist can still fail a later twist (the blade at the head's end
    #: walked out of the slot). Judged by their last skill, retries landed along the slot
    #: agree with ground truth (the rest of the plan run open loop after them,
    #: ``benches/unscrew_probe_agreement.py``) in 23 of 24 with seed 0's graph, 24 of 24 with
    #: seed 1's and 15 of 16 with seed 2's, no bad landing confirmed; probes through the
    #: first twist after the insert agreed in 21 of 24, 24 of 24 and 12 of 16 (seed 2: 4 bad
    #: landings confirmed, and PPO learned to land there), through the turn and the insert
    #: less. A confirmed retry's probe takes about 1.5 times as long (seed 2: 19 s, 13 s).
    probe_skills = None

    def scene(self, perturbation: Perturbation = NOMINAL) -> Scene:
        return scenes.unscrew_scene(
            screw_xy=perturbation.object_offset,
            slot_yaw=perturbation.object_yaw,
            friction=0.35 * perturbation.friction_scale,
        )

    def prepare(self, sim):
        self.blade = {sim.model.geom("driver_blade").id}
        self.head = {sim.model.geom(g).id for g in ("head_a", "head_b", "head_floor")}
        self.turn = sim.model.joint("screw_turn").qposadr[0]
        self.tip = sim.model.site("driver_tip").id
        self.screw = sim.model.body("screw").id
        self.loose = False

    def demonstration(self, sim, scene, rng):
        # The teacher sees the screw and its slot, and aims with a small error.
        tipoff = sim.data.site_xpos[sim.model.site("driver_tip").id][2]
        tcp_z = sim.data.site_xpos[sim.model.site("tcp").id][2]
        off = tcp_z - tipoff
        zh = scenes.BLOCK_TOP + scenes.HEAD_HEIGHT
        sx, sy = sim.data.body("screw").xpos[:2]
        slot = float(scenes.quat_yaw(sim.data.body("screw").xquat))
        x, y = sx + self._jitter(rng, 0.0001), sy + self._jitter(rng, 0.0001)
        yaw0 = slot + self._jitter(rng, 0.01)
        # The blade lands across the slot, is turned into line with it and drops in (the search a
        # person makes with a screwdriver), then twists.
        across = yaw0 - 0.35 - self._jitter(rng, 0.1)
        above = _pose(x, y, zh + 0.004 + off, across)
        press = _pose(x, y, zh - 0.002 + off, across)
        align = _pose(x, y, zh - 0.002 + off, yaw0)
        twist = align + _pose(0, 0, 0, 1.2 + self._jitter(rng, 0.15))
        d, g = self._duration, scene.grip
        down = np.array([0, 0, -2.0])
        return [
            Motion("approach", above, d(rng, 1.2), g, via=np.array([0, 0, 0.01, 0, 0, 0])),
            Motion("touch", press, d(rng, 1.0), g, force=0.5 * down, hold=d(rng, 0.3)),
            # Lifted a little to turn freely: dragging the blade over the head tilts the tool.
            Motion("turn", align + _pose(0, 0, 0.0015), d(rng, 0.8), g),
            Motion("insert", align, d(rng, 0.6), g, force=down, hold=d(rng, 0.3)),
            Motion("twist", twist, d(rng, 3.0), g, force=down, hold=d(rng, 0.3)),
        ]

    def contact_state(self, sim):
        zh = scenes.BLOCK_TOP + scenes.HEAD_HEIGHT
        tip_z = sim.data.site_xpos[self.tip][2]
        touching = sim.in_contact(self.blade, self.head)
        tip_xy = sim.data.site_xpos[self.tip][:2] - sim.data.xpos[self.screw][:2]
        over_slot = np.linalg.norm(tip_xy) < 0.001
        turned = sim.data.qpos[self.turn] > 0.02  # unscrewing turns it positive (see success)
        # The blade's centre beyond the head's square while it touches the head: it rests on
        # the head's end or edge (the screw was not where the replay expected it), not across
        # its top. Touch alone reads the same; not an event of the task.
        screw = sim.data.xmat[self.screw].reshape(3, 3)
        in_head = screw.T[:2, :2] @ tip_xy
        head_edge = touching and float(np.abs(in_head).max()) > scenes.HEAD_HALF
        return {
            "tip_contact": touching,
            "insertion": over_slot and tip_z < zh - 0.0006,
            "loosen": turned,
            "head_edge": head_edge,
        }

    def success(self, sim, history):
        # Loosened: turned the unscrewing way (positive yaw). A blade walked off the slot and
        # rubbing the head's side turns it back like a gear (recovered episodes: +0.54 rad,
        # then -0.92): that screw is tighter than it was, not loose.
        return bool(sim.data.qpos[self.turn] > 0.5)

    def physics_update(self, sim: Simulation) -> None:
        """Stiction of the thread: once the screw has broken loose it turns with less friction."""
        if not self.loose and abs(sim.data.qpos[self.turn]) > 0.02:
            sim.model.dof_frictionloss[sim.model.joint("screw_turn").dofadr[0]] = (
                scenes.SCREW_RUNNING
            )
            self.loose = True


#: How far past a cornered groove's leg end (the corner, the hole) a demonstrator pushes the
#: peg, as a hand slides on until it feels the peg stop: the end wall stops it 0.75 mm past the
#: corner's centre line (the hand then presses ~4.5 N into it through the base's impedance),
#: the hole's far wall 0.25 mm past the hole's centre. Aimed at the hole itself, the peg ended
#: that leg ~6 mm short (the drag along the groove tilts it in the grip) and the replay of the
#: skill that ends there left it on the groove's floor in 5 of 6 nominal executions.
END_PUSH = 0.003


class PegTask(Task):
    """Slide a held peg over the board into a groove, follow it to the hole and insert it."""

    #: Through the rest of the plan, as unscrewing's. At the papers' sizes (10
    #: demonstrations) the straight groove's graph has the hole's top and its bottom as two
    #: skills after the groove entry; a recovery into the groove probed by the hole's top
    #: alone was judged on explorations at the top, which PPO's recoveries seldom passed (16%
    #: of its first training episodes confirmed, none of the last 50 from 13,000 steps on; the
    #: learned recovery 8 of 20 perturbed executions, 3 false positives). Probed through the
    #: bottom: 88% of its last 50 training episodes confirmed, the learned recovery 20 of 20,
    #: agreement 100% of 160. The quick graph's groove entry ends at the hole's top, and its
    #: one skill after it is the rest of its plan.
    probe_skills = None

    #: A cornered groove's peg is recovered by corrective retries (``envs.retry``): across,
    #: along the first leg and with more force; not turned, the grip as it is (the peg stays
    #: held), not up or down (a lower start only presses harder). In 2 mm steps PPO's
    #: recoveries on the square board were confirmed in none of 20,000 steps: sliding across
    #: into the groove reads as novel or as the hole's top (pushed sideways against a wall),
    #: and the probe through the rest of the plan needs the landing near the skill's target
    #: along the leg, as relative targets carry any offset on to the corner and beyond. A
    #: retry of the failed slide displaced across by the board's offset was confirmed, and
    #: succeeded, at 4 of 4 failure starts there; PPO's retries recover 10 of 10 perturbed
    #: executions of the square's quick run and 20 of 20 of the curved board's at the papers'
    #: sizes; none of its quick run's, whose graph lacks the groove entry (the peg, dragged
    #: beside the groove up to the corner, jams tilted in the S bend: docs, session 39).
    CORNERED_RETRY = RetryExtents(displacement=(0.01, 0.015, 0.0), yaw=0.0, grip=0.0)

    def __init__(self, config: TaskConfig) -> None:
        super().__init__(config)
        turn = () if config.groove == "straight" else ("corner",)
        self.events = ("surface_contact", "groove_entry", *turn, "hole_top", "hole_bottom")
        if turn:
            self.recovery_kind, self.retry_extents = "retry", self.CORNERED_RETRY

    def scene(self, perturbation: Perturbation = NOMINAL) -> Scene:
        return scenes.peg_scene(
            self.config.groove,
            self.config.clearance,
            board_xy=perturbation.object_offset,
            friction=0.3 * perturbation.friction_scale,
        )

    def prepare(self, sim):
        self.peg = {sim.model.geom("peg_shaft").id}
        self.board = sim.geoms_of("board")
        self.tip = sim.model.site("peg_tip").id
        self.board_xy = sim.data.body("board").xpos[:2].copy()  # the hole's axis
        self.hole_half = scenes.hole_half_width(self.config.clearance)
        corner = scenes.corner_point(self.config.groove)
        self.corner = None if corner is None else corner + self.board_xy
        self.path = Polyline(scenes.groove_path(self.config.groove) + self.board_xy)

    def demonstration(self, sim, scene, rng):
        # The teacher follows the groove they see (the board where the robot was shown it).
        path = scenes.groove_path(self.config.groove) + self.board_xy
        tip = sim.data.site_xpos[self.tip]
        off = sim.data.site_xpos[sim.model.site("tcp").id][2] - tip[2]
        top = scenes.BOARD_TOP
        d, g = self._duration, scene.grip
        push = np.array([0.0, 0.0, -3.0 - self._jitter(rng, 0.5)])

        def at(xy, z):
            return _pose(
                xy[0] + self._jitter(rng, 0.0004), xy[1] + self._jitter(rng, 0.0004), z + off
            )

        entry = path[0] - np.array([0.012, 0.0])
        motions = [
            Motion("approach", at(entry, top + 0.004), d(rng, 1.0), g),
            Motion("touch", at(entry, top - 0.002), d(rng, 0.8), g, force=push, hold=d(rng, 0.3)),
        ]
        # Slide to the hole. A cornered groove's legs each end pushing on into their end wall
        # (END_PUSH), the first held there a moment: reaching the corner is that contact. The S
        # bend is traced in one motion.
        slides = [(path[-1], None)]
        if self.config.groove != "straight":
            bend = scenes.groove_bend(self.config.groove)
            bend = None if bend is None else bend + self.board_xy
            slides = [
                (path[-2] + np.array([END_PUSH, 0.0]), bend),
                (path[-1] + np.array([0.0, END_PUSH]), None),
            ]
        speed = 0.04 * float(np.exp(rng.normal(0, 0.1 * self.config.variability)))
        previous = path[0]
        for i, (target, through) in enumerate(slides):
            length = _polyline_length([previous, *([] if through is None else through), target])
            hold = d(rng, 0.3) if i < len(slides) - 1 else 0.0  # at the corner
            motions.append(
                Motion(
                    "slide",
                    at(target, top - 0.004),
                    max(0.25, length / speed),
                    g,
                    force=push,
                    hold=hold,
                    waypoints=through,
                )
            )
            previous = target
        bottom = top - scenes.GROOVE_DEPTH - scenes.HOLE_DEPTH
        motions.append(
            Motion(
                "insert", at(path[-1], bottom - 0.002), d(rng, 1.5), g, force=push, hold=d(rng, 0.4)
            )
        )
        return motions

    def contact_state(self, sim):
        tip = sim.data.site_xpos[self.tip]
        touching = sim.in_contact(self.peg, self.board)
        floor = scenes.BOARD_TOP - scenes.GROOVE_DEPTH
        bottom = floor - scenes.HOLE_DEPTH
        # The tip site is the capsule's lowest point; "in the groove" means below the top surface.
        out = {
            "surface_contact": touching,
            # Only the groove lets the tip below the top surface (contacts flicker while sliding,
            # so they make poor edges).
            "groove_entry": tip[2] < scenes.BOARD_TOP - scenes.GROOVE_DEPTH / 2,
            "hole_top": tip[2] < floor - 0.001,
            "hole_bottom": tip[2] < bottom + 0.0005,
            # The peg inside the groove's width (its 0.75 mm of play and 0.5 mm more), however
            # deep: where a peg pushed across the groove's edge ends up, though it may hang
            # shallower than groove_entry's half depth. Not an event of the task.
            "over_groove": bool(
                tip[2] < scenes.BOARD_TOP and self.path.distance(tip) < scenes.PEG_PLAY + 0.0005
            ),
            # The tip over the (square) hole's mouth, in the groove, however deep: where a
            # cornered groove's last slide ends, the peg tilted in the grip and on the hole's
            # rim, which hole_top's drop misses; a peg stopped short of the hole in the groove
            # is not. Not an event of the task.
            "at_hole": bool(
                tip[2] < scenes.BOARD_TOP
                and abs(tip[0] - self.board_xy[0]) < self.hole_half
                and abs(tip[1] - self.board_xy[1]) < self.hole_half
            ),
        }
        if self.corner is not None:
            # Against the corner's end wall (at +x), where the peg's centre stops 0.75 mm past
            # the corner's centre line.
            play = scenes.PEG_PLAY
            dx, dy = tip[0] - self.corner[0], tip[1] - self.corner[1]
            out["corner"] = bool(
                dx > play - 0.00025 and abs(dy) < play + 0.0005 and tip[2] < floor + 0.001
            )
        return out

    def success(self, sim, history):
        bottom = scenes.BOARD_TOP - scenes.GROOVE_DEPTH - scenes.HOLE_DEPTH
        return bool(sim.data.site_xpos[self.tip][2] < bottom + 0.001)


class Polyline:
    """A 2-D polyline (N, 2) and the distance of points to it. Plain floats: it runs for every
    recorded frame, where numpy's per-call overhead would cost ten times more."""

    def __init__(self, points: np.ndarray) -> None:
        self.segments = [
            (float(a[0]), float(a[1]), float(b[0] - a[0]), float(b[1] - a[1]))
            for a, b in zip(points[:-1], points[1:], strict=True)
        ]

    def distance(self, point) -> float:
        px, py = float(point[0]), float(point[1])
        best = math.inf
        for ax, ay, dx, dy in self.segments:
            t = ((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy)
            t = min(max(t, 0.0), 1.0)
            ex, ey = ax + t * dx - px, ay + t * dy - py
            best = min(best, ex * ex + ey * ey)
        return math.sqrt(best)


def make_task(config: TaskConfig) -> Task:
    return {"grasp": GraspTask, "unscrew": UnscrewTask, "peg": PegTask}[config.task](config)
