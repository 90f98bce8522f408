"""The learning steps of the pipeline on simulated data (METHODS §1-§5).

Ground truth (events, contact states) is collected alongside, but only for evaluation: no
learning step reads it.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from manigraph._core import (
    ConfigError,
    ManipulationGraph,
    ShapeError,
    SkillGraph,
    window_features,
)
from manigraph.envs import failures
from manigraph.envs.episodes import RATE_HZ, Episode, Recording, demonstrate
from manigraph.envs.exploration import REST, explore, explores_rotations
from manigraph.envs.haptics import region_activation
from manigraph.envs.tasks import NOMINAL, TaskConfig
from manigraph.goals import GoalDetector, GoalSamples, goal_samples
from manigraph.progress import progress
from manigraph.segmentation import SegmentationConfig, segment
from manigraph.skills import PlannedSkill, SegmentTable, learn_skill_graph, segment_table

#: Window and stride (frames) of the mode features; the oracle judges windows of the same size.
MODE_WINDOW = 20
MODE_STRIDE = 10
#: Frames an exploration rests before it moves.
EXPLORATION_REST = int(round(REST * RATE_HZ))


def record_demonstrations(
    config: TaskConfig, n: int, seed: int, show: bool = True
) -> list[Recording]:
    """``n`` seeded scripted demonstrations (seeds ``seed .. seed + n - 1``)."""
    return [
        demonstrate(config, seed + i) for i in progress(range(n), "demonstrations", enabled=show)
    ]


def segment_recordings(
    recordings: list[Recording], config: SegmentationConfig, show: bool = True
) -> list[np.ndarray]:
    """Joint BOCPD changepoints of each recording."""
    return [
        segment(r.signals(), config).changepoints
        for r in progress(recordings, "segmentation", enabled=show)
    ]


def skill_graph_from(
    recordings: list[Recording], changepoints: list[np.ndarray], task: str, seed: int = 0
) -> tuple[SkillGraph, SegmentTable]:
    table = segment_table(
        [r.pose for r in recordings],
        [r.actions for r in recordings],
        [r.ft for r in recordings],
        changepoints,
    )
    return learn_skill_graph(table, task, seed=seed), table


def goal_samples_from(
    recordings: list[Recording],
    changepoints: list[np.ndarray],
    skill_graph: SkillGraph,
    seed: int = 0,
) -> GoalSamples:
    """The goal-detection samples of METHODS §6 from the demonstrations' tactile arrays, each
    changepoint labelled with the skill its segment was clustered into (the same segment table
    the skill graph was built from)."""
    table = segment_table(
        [r.pose for r in recordings],
        [r.actions for r in recordings],
        [r.ft for r in recordings],
        changepoints,
    )
    if len(skill_graph.assignments) != len(table):
        raise ShapeError(
            f"the skill graph assigns {len(skill_graph.assignments)} segments, these "
            f"demonstrations' changepoints cut {len(table)}: it was learned from other data"
        )
    skill_of = {
        (int(d), int(e)): int(a)
        for d, e, a in zip(table.demo, table.end, skill_graph.assignments, strict=True)
    }
    cps = [
        sorted(int(c) for c in cc if 0 < int(c) < r.num_frames)
        for r, cc in zip(recordings, changepoints, strict=True)
    ]
    prims = [[skill_of.get((d, c), -1) for c in cc] for d, cc in enumerate(cps)]
    return goal_samples([r.tactile_arrays() for r in recordings], cps, prims, seed=seed)


def goal_detectors_from(
    recordings: list[Recording],
    changepoints: list[np.ndarray],
    skill_graph: SkillGraph,
    features: str = "st-hmp",
    seed: int = 0,
) -> dict[int, GoalDetector]:
    """One goal detector per skill, fitted on all of that skill's samples (skill execution's
    detectors; skills whose goal no changepoint marks get none)."""
    samples = goal_samples_from(recordings, changepoints, skill_graph, seed=seed)
    out = {}
    for k in np.unique(samples.primitive):
        mine = np.flatnonzero(samples.primitive == k)
        if k < 0 or len(np.unique(samples.label[mine])) < 2:
            continue
        det = GoalDetector(features, seed=seed)
        out[int(k)] = det.fit([a[mine] for a in samples.arrays], samples.label[mine])
    return out


@dataclass
class ExplorationSet:
    """Mode features of the explorations after each replayed skill, one row per window of
    ``MODE_WINDOW`` frames (what the oracle judges online)."""

    features: np.ndarray  # (N, FEATURE_DIM)
    skill: np.ndarray  # (N,) the skill the exploration followed
    nominal: np.ndarray  # (N,) bool: the execution was not perturbed
    execution: np.ndarray  # (N,) which execution
    exploration: np.ndarray  # (N,) which exploration (one per skill of each execution)
    state: list[str]  # ground truth the exploration probed (exploration_state; evaluation only)
    # (N, 15) the exploration's mean region activation (contact templates, METHODS §7)
    regions: np.ndarray | None = None

    def _windows(self) -> tuple[np.ndarray, list[np.ndarray]]:
        """The exploration index of every window (into ``per_exploration``'s rows), and per
        exploration the indices of its windows, in order."""
        _, index = np.unique(self.exploration, return_inverse=True)
        return index, [np.flatnonzero(index == i) for i in range(index.max() + 1)]

    def per_exploration(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One row per exploration (the mean of its windows): features, skill, nominal, and
        the exploration index of every window into those rows."""
        index, windows = self._windows()
        feats = np.stack([self.features[w].mean(axis=0) for w in windows])
        first = np.array([w[0] for w in windows])
        return feats, self.skill[first], self.nominal[first], index

    def discovery_features(self) -> np.ndarray:
        """One row per exploration (``per_exploration`` order), what modes are clustered
        from: the mean of its windows at rest and the mean of the others, side by side.

        The mean over a whole exploration mixes a contact state with how it answers being
        pushed; two states that differ at rest but answer the movements alike then look the
        same. The screwdriver resting on the head's jaw aligned with the slot, or at the
        head's end with the screw 6-9 mm off, read alike over the whole exploration (one mode,
        so the miss went undetected) and apart at rest (1.1 N against 0.1 N).
        """
        _, windows = self._windows()
        out = np.empty((len(windows), 2 * self.features.shape[1]))
        for i, w in enumerate(windows):
            rows = self.features[w]
            # Window k of an exploration ends at frame MODE_WINDOW + k MODE_STRIDE.
            ends = MODE_WINDOW + MODE_STRIDE * np.arange(len(rows))
            rest = ends <= EXPLORATION_REST
            if rest.all() or not rest.any():
                raise ShapeError(
                    f"exploration {self.exploration[w[0]]} has {len(rows)} windows: it needs "
                    f"windows at rest (its first {EXPLORATION_REST} frames) and after"
                )
            out[i] = np.concatenate([rows[rest].mean(axis=0), rows[~rest].mean(axis=0)])
        return out

    def exploration_states(self) -> list[str]:
        """The ground-truth state of each exploration, in ``per_exploration`` order."""
        return [self.state[int(w[0])] for w in self._windows()[1]]

    def plan_steps(self) -> np.ndarray:
        """(explorations,) which of its execution's explorations each one is (0 for the
        first), in ``per_exploration`` order: one per step of the replayed plan, in order."""
        windows = self._windows()[1]
        execution = [int(self.execution[w[0]]) for w in windows]
        seen: Counter = Counter()
        out = np.empty(len(windows), dtype=int)
        for i, e in enumerate(execution):
            out[i] = seen[e]
            seen[e] += 1
        return out

    def exploration_regions(self) -> np.ndarray:
        """(explorations, 15) region activations, in ``per_exploration`` order."""
        if self.regions is None:
            raise ConfigError("these explorations were recorded without region activations")
        _, first = np.unique(self.exploration, return_index=True)
        return self.regions[first]

    def subset(self, mask: np.ndarray) -> ExplorationSet:
        return ExplorationSet(
            self.features[mask],
            self.skill[mask],
            self.nominal[mask],
            self.execution[mask],
            self.exploration[mask],
            [s for s, m in zip(self.state, mask, strict=True) if m],
            None if self.regions is None else self.regions[mask],
        )

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "features": self.features,
            "skill": self.skill,
            "nominal": self.nominal,
            "execution": self.execution,
            "exploration": self.exploration,
            "state": np.array(self.state, dtype=str),
            **({} if self.regions is None else {"regions": self.regions}),
        }

    @classmethod
    def from_arrays(cls, a) -> ExplorationSet:
        return cls(
            np.asarray(a["features"]),
            np.asarray(a["skill"]),
            np.asarray(a["nominal"]).astype(bool),
            np.asarray(a["execution"]),
            np.asarray(a["exploration"]),
            [str(s) for s in a["state"]],
            np.asarray(a["regions"]) if "regions" in a else None,
        )


def state_key(state: dict[str, bool]) -> str:
    """A contact state as a readable key: the ground-truth flags that hold."""
    on = sorted(k for k, v in state.items() if v)
    return "+".join(on) if on else "free"


#: Frames (30 ms) a ground-truth flag must hold during the movements to count as reached: a
#: peg pushed across the groove's edge dips into it only briefly before the movement returns.
EXPLORATION_HOLD = 3


def exploration_state(states: list[dict[str, bool]], rest: int) -> str:
    """The ground-truth state an exploration probed (evaluation only), from its frames' flags:
    those that hold in most of the first ``rest`` frames (the hand at rest: the contact as the
    skill left it, robust to a contact that flickers in one frame), then the first flag the
    movements brought about (off at rest, on for ``EXPLORATION_HOLD`` frames in a row), if any.

    The movements belong to what a mode is: a peg left just beside the groove slides into it
    when the exploration pushes it across, one left further away stays on the surface; both
    rest in plain surface contact, and mode discovery rightly tells them apart. Only the first
    change names the state: what follows it (a peg that slid in far enough to count as
    ``groove_entry`` too) is the same contact going further.
    """
    if not states:
        raise ShapeError("an exploration without frames has no state")
    at_rest = states[:rest] or states[:1]
    start = {k: 2 * sum(s.get(k, False) for s in at_rest) > len(at_rest) for k in states[0]}
    off = sorted(k for k, v in start.items() if not v)
    runs = dict.fromkeys(off, 0)
    reached = None
    for s in states[rest:]:
        for flag in off:
            runs[flag] = runs[flag] + 1 if s.get(flag, False) else 0
        done = [flag for flag in off if runs[flag] >= EXPLORATION_HOLD]
        if done:
            reached = done[0]
            break
    key = state_key(start)
    return f"{key} then {reached}" if reached else key


def explore_replays(
    config: TaskConfig,
    plan: list[PlannedSkill],
    n_nominal: int,
    n_perturbed: int,
    seed: int,
    failure_case: str | None = None,
    show: bool = True,
) -> ExplorationSet:
    """Replays the plan open loop, ``n_nominal`` times in the demonstrated world and
    ``n_perturbed`` times under the task's failure case, exploring after every skill."""
    from manigraph.policies.replay import GraphReplay

    case = failures.failure_case(config, failure_case)
    rows: dict[str, list] = {
        "features": [],
        "skill": [],
        "nominal": [],
        "execution": [],
        "exploration": [],
        "regions": [],
    }
    states: list[str] = []
    rotations = explores_rotations(config)
    runs = [(True, k) for k in range(n_nominal)] + [(False, k) for k in range(n_perturbed)]
    for execution, (is_nominal, k) in enumerate(
        progress(runs, "replays with exploration", enabled=show)
    ):
        rng = np.random.default_rng([seed, int(is_nominal), k])
        perturbation = failures.nominal(config, rng) if is_nominal else case.draw(rng)

        def after(episode: Episode, index: int, ps: PlannedSkill, _ex=execution, _n=is_nominal):
            first, last = explore(episode, rotations=rotations)
            state = exploration_state(episode.contact_states(first, last), EXPLORATION_REST)
            f = window_features(episode.oracle_frames(first, last), MODE_WINDOW, MODE_STRIDE)
            rows["features"].append(f)
            rows["skill"] += [ps.skill] * len(f)
            rows["nominal"] += [_n] * len(f)
            rows["execution"] += [_ex] * len(f)
            rows["exploration"] += [len(rows["features"]) - 1] * len(f)
            act = region_activation(episode.electrodes(first, last)).mean(axis=0)
            rows["regions"] += [act] * len(f)
            states.extend([state] * len(f))

        ep = Episode(
            config, perturbation if perturbation is not None else NOMINAL, seed + execution
        )
        try:
            # The free-space state before the first skill is explored too, so that the detector
            # knows what "no task contact yet" looks like; it counts as a state in which the
            # first skill has not succeeded (a non-nominal exploration of it).
            after(ep, -1, plan[0], _n=False)
            GraphReplay(plan, None, goal_detection=False, after_skill=after).run(ep)
        finally:
            ep.close()
    return ExplorationSet(
        np.concatenate(rows["features"]),
        np.asarray(rows["skill"]),
        np.asarray(rows["nominal"], dtype=bool),
        np.asarray(rows["execution"]),
        np.asarray(rows["exploration"]),
        states,
        np.asarray(rows["regions"]),
    )


def manipulation_graph_from(
    skill_graph: SkillGraph, explorations: ExplorationSet, seed: int = 0, **options
) -> ManipulationGraph:
    """Modes from one row per exploration (000 §III-D): its rest and its movements side by
    side (``ExplorationSet.discovery_features``); the online detector from the windows, the
    exploration detector from each exploration's mean window."""
    feats, skills, nominal, rows = explorations.per_exploration()
    return ManipulationGraph.build(
        skill_graph,
        feats,
        skills,
        nominal,
        detector_features=explorations.features,
        detector_rows=rows,
        discovery_features=explorations.discovery_features(),
        seed=seed,
        **options,
    )
