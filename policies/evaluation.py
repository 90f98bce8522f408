"""Evaluation against simulator ground truth: success rates with 95% intervals for every
policy, the oracle's agreement with ground truth, per-mode detection rates, and segmentation
scores per event (METHODS §2, §5).

Policies: ``open_loop`` (replay of the skill graph), ``retry`` (goal detection by the oracle
and retry with +1 N, the papers' strategy), ``retry_tactile`` (the same with each skill's
ST-HMP goal detector, as 001 runs it; ``benches/bench_goal_replay.py``), ``random`` (a random
recovery policy where a goal is not detected) and ``rl`` (the learned recovery policy there,
for the skills its training started at the failure of; elsewhere the retries with +1 N).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from manigraph._core import ContactTemplates, ManipulationGraph, slot_patterns
from manigraph.envs import failures
from manigraph.envs.driver import ACTION_DIM
from manigraph.envs.episodes import Episode
from manigraph.envs.tasks import TaskConfig
from manigraph.progress import progress
from manigraph.skills import PlannedSkill

POLICIES = ("open_loop", "retry", "retry_tactile", "random", "rl")
RETRIES = 2


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95% by default)."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass
class Rate:
    successes: int
    trials: int

    @property
    def rate(self) -> float:
        return self.successes / self.trials if self.trials else 0.0

    def to_mapping(self) -> dict:
        lo, hi = wilson(self.successes, self.trials)
        return {
            "success_rate": self.rate,
            "ci95": [lo, hi],
            "successes": self.successes,
            "trials": self.trials,
        }


@dataclass
class PolicyEvaluation:
    name: str
    nominal: Rate
    perturbed: Rate
    failure_starts: int = 0  # perturbed executions where the oracle reported a failure
    recovered: int = 0  # of those, where the recovery reached the skill's success (oracle)
    # Executions where a skill's goal was missed that the policy never trained at (its +1 N
    # retries ran instead: ``GraphReplay.recovery_skills``).
    untrained_failures: int = 0
    oracle_verdicts: list[tuple[bool, bool]] = field(default_factory=list)  # (oracle, truth)

    def to_mapping(self) -> dict:
        both = Rate(
            self.nominal.successes + self.perturbed.successes,
            self.nominal.trials + self.perturbed.trials,
        )
        out = both.to_mapping()
        out["nominal"] = self.nominal.to_mapping()
        out["perturbed"] = self.perturbed.to_mapping()
        if self.name in ("random", "rl"):
            out["recovery"] = Rate(self.recovered, self.failure_starts).to_mapping()
        if self.name == "rl":
            out["untrained_failures"] = self.untrained_failures
        return out


def policy_replay(
    name: str,
    plan: list[PlannedSkill],
    graph: ManipulationGraph,
    rl_policy: Callable | None = None,
    seed: int = 0,
    goal_detectors: dict | None = None,
    judge: str = "online",
):
    from manigraph.policies.replay import GraphReplay

    if name == "open_loop":
        return GraphReplay(plan, graph, goal_detection=False, judge=judge)
    if name == "retry":
        return GraphReplay(plan, graph, max_retries=RETRIES, judge=judge)
    if name == "retry_tactile":  # 001's own: the skills' ST-HMP goal detectors, retry +1 N
        if not goal_detectors:
            raise ValueError("retry_tactile needs goal detectors (learn.goal_detectors_from)")
        return GraphReplay(plan, graph, max_retries=RETRIES, goal_detectors=goal_detectors)
    if name == "random":
        rng = np.random.default_rng(seed)
        return GraphReplay(
            plan,
            graph,
            recovery=lambda obs: rng.uniform(-1, 1, ACTION_DIM).astype(np.float32),
            judge=judge,
        )
    if name == "rl":
        if rl_policy is None:
            raise ValueError("the rl policy needs a trained model")
        # Where it never trained (a later failure), the papers' +1 N retries.
        skills = getattr(rl_policy, "trained_skills", None)
        return GraphReplay(
            plan,
            graph,
            max_retries=RETRIES,
            recovery=rl_policy,
            judge=judge,
            recovery_skills=skills,
        )
    raise ValueError(f"unknown policy {name!r}; known: {list(POLICIES)}")


def evaluate_policy(
    name: str,
    config: TaskConfig,
    plan: list[PlannedSkill],
    graph: ManipulationGraph,
    n: int,
    seed: int,
    rl_policy: Callable | None = None,
    failure_case: str | None = None,
    show: bool = True,
    goal_detectors: dict | None = None,
) -> PolicyEvaluation:
    """``n`` nominal and ``n`` perturbed executions on held-out seeds."""
    from manigraph.policies.replay import task_judge

    case = failures.failure_case(config, failure_case)
    ev = PolicyEvaluation(name, Rate(0, 0), Rate(0, 0))
    runs = [(True, k) for k in range(n)] + [(False, k) for k in range(n)]
    for nominal, k in progress(runs, f"evaluating {name}", enabled=show):
        rng = np.random.default_rng([seed, 17, int(nominal), k])
        p = failures.nominal(config, rng) if nominal else case.draw(rng)
        ep = Episode(config, p, int(rng.integers(2**31)))
        try:
            replay = policy_replay(
                name, plan, graph, rl_policy, seed + k, goal_detectors, task_judge(config)
            )
            result, _ = replay.run(ep)
        finally:
            ep.close()
        rate = ev.nominal if nominal else ev.perturbed
        rate.trials += 1
        rate.successes += int(result.success)
        ev.oracle_verdicts.append((result.oracle_goal, result.success))
        if not nominal and result.failure_detected:
            ev.failure_starts += 1
            ev.recovered += int(any(r.recovered for r in result.runs))
        ev.untrained_failures += int(any(r.untrained for r in result.runs))
    return ev


def oracle_agreement(pairs: list[tuple[bool, bool]]) -> dict:
    """How often the oracle's verdict (first) matches ground truth (second)."""
    agree = sum(int(o == t) for o, t in pairs)
    tp = sum(int(o and t) for o, t in pairs)
    fp = sum(int(o and not t) for o, t in pairs)
    fn = sum(int(t and not o) for o, t in pairs)
    return {
        "agreement": agree / len(pairs) if pairs else 0.0,
        "episodes": len(pairs),
        "true_positives": tp,
        "false_positives": fp,
        "false_negatives": fn,
    }


#: Weight of the Hamming back-off (002's next step) for patterns no training exploration
#: showed; 0 would leave them "not recognized".
TEMPLATE_SMOOTHING = 0.1


def _judged(graph: ManipulationGraph, skill: int, x: np.ndarray) -> tuple[int | None, bool]:
    """The mode the replay reads an exploration after ``skill`` as (not after a recovery),
    and whether that reading is the skill's success."""
    from manigraph.policies.replay import judge_exploration

    success, _, verdict = judge_exploration(graph, skill, x, False)[1]
    return verdict.mode, bool(success)


def mode_detection(graph: ManipulationGraph, train, train_labels, held_out):
    """Per-mode detection rates on held-out explorations (METHODS §5).

    Each held-out exploration is expected in the mode most training explorations of its kind
    fell into: the same skill before it, the same step of its execution and the same
    ground-truth state (``learn.exploration_state``: the contact at rest and the first change
    the exploratory movements brought about; evaluation only). The step counts because the
    state before the first skill is explored too and counts as that skill's: the grasp's empty
    hand up high before the reach and at the table after a reach whose thumb missed share
    skill and state, and mode discovery tells them apart. A kind no training exploration
    showed is expected in the first mode of its state's name (the state most of a mode's
    training explorations probed) that lists its skill. A kind whose training explorations
    split evenly between modes is expected in the mode of the first of them (the curved
    groove's peg resting in the hole's mouth at the papers' sizes, 1:1 between the hole top's
    success and failure).

    Per mode:

    - ``detection_rate``: the verdict graph traversal reaches is that mode (METHODS §5: each
      end-of-skill signal read against the success and failure modes of the skill just run,
      ``ManipulationGraph.judge``, on the features the replay judges an exploration on,
      ``replay.judge_exploration``: one that matches no mode on all its features is read by
      the world contact);
    - ``outcome_rate``: that verdict's outcome is the expected mode's, the skill's success
      read as success and a failure mode as anything else (another failure mode, or novel),
      whichever mode it names: what the oracle's reward and termination rest on. A failure
      state split over two failure modes of one skill (the grasp's missed pinch at the
      papers' sizes, seed 1) misses the mode, not the failure;
    - ``detection_rate_all_modes``: the same detector among all the graph's modes, which
      traversal never weighs against each other (unscrewing's twists with seed 2 explored
      nearer other skills' modes than their own success);
    - ``template_detection_rate``: the contact-state templates of 002, learned by counting
      the 15-region level patterns of each discovered mode's training explorations (the
      modes' own labels, no ground truth), each held-out exploration given the template of
      maximum posterior.
    """
    feats, skills, _, _ = held_out.per_exploration()
    states, steps = held_out.exploration_states(), held_out.plan_steps()
    train_states, train_skills = train.exploration_states(), train.per_exploration()[1]
    labels = [int(x) for x in train_labels]
    votes: dict[tuple[int, int, str], Counter] = {}
    for k, step, st, lab in zip(
        train_skills, train.plan_steps(), train_states, labels, strict=True
    ):
        votes.setdefault((int(k), int(step), st), Counter())[lab] += 1
    names = {}
    for m in range(graph.num_modes):
        members = [st for st, lab in zip(train_states, labels, strict=True) if lab == m]
        names[m] = Counter(members).most_common(1)[0][0] if members else "?"

    def expected_mode(skill: int, step: int, state: str) -> int | None:
        if (skill, step, state) in votes:
            return votes[(skill, step, state)].most_common(1)[0][0]
        # A kind no training exploration showed: the first mode of its state that lists its
        # skill, as before (a miss when the detector says otherwise).
        named = [m["id"] for m in graph.modes if names[m["id"]] == state and skill in m["skills"]]
        return named[0] if named else None

    expected = [
        expected_mode(int(k), int(step), st)
        for k, step, st in zip(skills, steps, states, strict=True)
    ]
    templates = None
    if train.regions is not None and held_out.regions is not None:
        templates = _mode_templates(train, labels)
        held_patterns = slot_patterns(held_out.exploration_regions(), slot_len=1)
    out = []
    for mode in graph.modes:
        m = mode["id"]
        idx = [i for i, e in enumerate(expected) if e == m]
        said = [_judged(graph, int(skills[i]), feats[i]) for i in idx]
        judged = sum(int(said_mode == m) for said_mode, _ in said)
        outcome = sum(
            int(success == (graph.success_mode(int(skills[i])) == m))
            for i, (_, success) in zip(idx, said, strict=True)
        )
        among_all = sum(int(graph.classify(feats[i]).mode == m) for i in idx)
        row = {
            "id": m,
            "kind": mode["kind"],
            "state": names[m],
            "skills": mode["skills"],
            "detection_rate": judged / len(idx) if idx else None,
            "detection_rate_all_modes": among_all / len(idx) if idx else None,
            "outcome_rate": outcome / len(idx) if idx else None,
            "explorations": len(idx),
        }
        if templates is not None:
            said = [templates.classify(held_patterns[i], TEMPLATE_SMOOTHING) for i in idx]
            row["template_detection_rate"] = (
                sum(x == f"M{m}" for x in said) / len(idx) if idx else None
            )
        out.append(row)
    return out


def _mode_templates(train, train_labels) -> ContactTemplates:
    patterns = slot_patterns(train.exploration_regions(), slot_len=1)
    labels = [f"M{int(m)}" for m in train_labels]
    return ContactTemplates().fit(patterns, labels)
