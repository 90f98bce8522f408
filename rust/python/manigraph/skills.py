"""From segmented demonstrations to a skill graph, and from the graph to skills a robot replays.

METHODS §3: each BOCPD segment ends in a sensory event; its final pose, and the controller's
targets shortly after the event (100 ms, ``TARGET_DELAY`` frames), describe the skill. Segments
are clustered across demonstrations into skills (:meth:`manigraph.SkillGraph.build`).

METHODS §4: a replayed skill is a force-position motion whose target is *relative to where the
skill starts* (a skill ended early by its goal detector shifts the ones after it), so the plan
stores each skill's learned target and replays the difference to the previous skill's target.
The commanded targets (a real robot knows them) already hold the contact force as servo
overtravel, so a replay pushes as the demonstration did.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from manigraph._core import REPLAY_MAX_SKILLS, EmptyInputError, ShapeError, SkillGraph

#: Frames after a segment's end event at which its controller targets are read (100 ms).
TARGET_DELAY = 10
RATE_HZ = 100


@dataclass(frozen=True)
class SegmentTable:
    """One row per segment of every demonstration."""

    demo: np.ndarray  # (N,)
    start: np.ndarray  # (N,)
    end: np.ndarray  # (N,) exclusive
    final_pose: np.ndarray  # (N, 6)
    target_pose: np.ndarray  # (N, 6) commanded tcp pose TARGET_DELAY frames after the end
    target_grip: np.ndarray  # (N, 3) commanded finger targets at the same time
    target_force: np.ndarray  # (N, 6) measured wrist wrench at the same time

    def __len__(self) -> int:
        return int(self.demo.shape[0])


def segment_table(
    poses: Sequence[np.ndarray],
    actions: Sequence[np.ndarray],
    forces: Sequence[np.ndarray],
    changepoints: Sequence[Sequence[int]],
) -> SegmentTable:
    """Cuts each demonstration (pose (T, 6), actions (T, 9), F/T (T, 6)) at its changepoints."""
    if not poses:
        raise EmptyInputError("demonstrations: none given")
    if not (len(poses) == len(actions) == len(forces) == len(changepoints)):
        raise ShapeError(
            "poses, actions, forces and changepoints must have one entry per demonstration"
        )
    rows: dict[str, list] = {k: [] for k in SegmentTable.__dataclass_fields__}
    demos = zip(poses, actions, forces, changepoints, strict=True)
    for d, (pose, act, ft, cps) in enumerate(demos):
        t = pose.shape[0]
        if t == 0:
            raise EmptyInputError(f"demonstration {d}: no frames")
        if act.shape != (t, 9) or ft.shape != (t, 6) or pose.shape != (t, 6):
            raise ShapeError(
                f"demonstration {d}: pose {pose.shape}, actions {act.shape}, ft {ft.shape}; "
                f"expected ({t}, 6), ({t}, 9), ({t}, 6)"
            )
        bounds = [0, *sorted(int(c) for c in cps if 0 < int(c) < t), t]
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            if b <= a:
                continue
            k = min(b - 1 + TARGET_DELAY, t - 1)
            rows["demo"].append(d)
            rows["start"].append(a)
            rows["end"].append(b)
            rows["final_pose"].append(pose[b - 1])
            rows["target_pose"].append(act[k, :6])
            rows["target_grip"].append(act[k, 6:9])
            rows["target_force"].append(ft[k])
    return SegmentTable(**{k: np.asarray(v) for k, v in rows.items()})


def learn_skill_graph(table: SegmentTable, task: str, seed: int = 0, **options) -> SkillGraph:
    """Clusters the segments' final poses into skills (eigengap-chosen count unless given)."""
    return SkillGraph.build(
        table.final_pose,
        table.demo,
        table.start,
        table.target_pose,
        table.target_force,
        target_grips=table.target_grip,
        end=table.end,
        task=task,
        seed=seed,
        **options,
    )


@dataclass(frozen=True)
class PlannedSkill:
    """One step of a replay plan: a skill node and its learned controller targets."""

    skill: int
    target: np.ndarray  # (6,) tcp pose
    grip: np.ndarray  # (3,) finger closing targets
    duration: float  # s
    # (3,) the wrist force the demonstrations measured as the skill ended (N; zeros where the
    # graph has none): a probe presses with it (see manigraph.envs.exploration.confirm_by_probe).
    force: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def to_mapping(self) -> dict:
        return {
            "skill": self.skill,
            "target": self.target.tolist(),
            "grip": self.grip.tolist(),
            "duration": self.duration,
            "force": self.force.tolist(),
        }


def replay_plan(graph: SkillGraph, max_len: int = REPLAY_MAX_SKILLS) -> list[PlannedSkill]:
    """The most probable path through the graph (``SkillGraph.replay_path``): from the likeliest
    start skill, each time the likeliest next skill, until ending is likelier than going on or a
    skill would repeat. Its last skill is the manipulation graph's ``goal_skill``."""
    nodes = graph.nodes
    missing = [n["id"] for n in nodes if n.get("target_pose") is None or not n.get("target_grip")]
    if missing:
        raise ShapeError(
            f"skills {missing} have no controller targets: build the graph with target_poses "
            "and target_grips (manigraph.skills.learn_skill_graph does)"
        )
    path = graph.replay_path(max_len)
    plan = []
    for s in path:
        n = nodes[s]
        force = n.get("target_force")
        plan.append(
            PlannedSkill(
                s,
                np.asarray(n["target_pose"], dtype=float),
                np.asarray(n["target_grip"], dtype=float),
                max(0.2, float(n["duration"]) / RATE_HZ),
                np.zeros(3) if force is None else np.asarray(force[:3], dtype=float),
            )
        )
    return plan
