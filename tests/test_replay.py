"""Replaying a learned graph with the oracle's goal detection (the papers' execution)."""

import numpy as np
import pytest

import manigraph.policies.replay as replay
from manigraph.envs import failures
from manigraph.envs.episodes import Episode
from manigraph.envs.scenes import GROOVE_LEAD
from manigraph.envs.tasks import NOMINAL


def _run(run, perturbation, seed):
    ep = Episode(run.config, perturbation, seed=seed)
    try:
        result, _ = replay.GraphReplay(run.plan(), run.graph()).run(ep)
    finally:
        ep.close()
    return result


def test_a_success_reached_early_and_held_counts(tiny_peg_run, monkeypatch):
    """A skill may enter its success mode early in its motion and hold it (the peg drops into
    the groove at the start of the slide): the goal check over the motion's end must count it,
    not only a success entered inside the check window. With the window shrunk to the last 1%
    of each motion every success is entered before the window opens."""
    monkeypatch.setattr(replay, "GOAL_WINDOW_SHARE", 0.99)
    result = _run(tiny_peg_run, NOMINAL, seed=77)
    assert result.success
    assert [r.goal_detected for r in result.runs] == [True] * len(tiny_peg_run.plan())
    assert result.first_failure is None and result.oracle_goal


def test_the_failure_case_is_reported_where_it_happens(tiny_peg_run):
    case = failures.failure_case(tiny_peg_run.config, None)
    result = _run(tiny_peg_run, case.draw(np.random.default_rng(3)), seed=78)
    assert not result.success  # ground truth: the board moved, the open-loop plan misses
    assert result.first_failure is not None and not result.oracle_goal


def test_the_judge_is_checked():
    with pytest.raises(ValueError, match="judge"):
        replay.GraphReplay([], None, goal_detection=False, judge="windows")


def test_unscrewing_is_judged_by_the_explorations_after_each_skill():
    """The twisting skills end while the screw turns: the bundled unscrew graph's online
    windows match no mode there, the explorations of 000's execution do. Nominal, every goal
    is seen and the oracle's verdict on the task is success; with the screw 6-9 mm off, the
    miss is seen after the first skill, open loop or not, and the verdict is failure."""
    from manigraph.envs.oracle_env import load_task_graph
    from manigraph.envs.tasks import TaskConfig
    from manigraph.skills import replay_plan

    cfg = TaskConfig("unscrew")
    assert replay.task_judge(cfg) == "exploration"
    graph = load_task_graph(cfg, None)
    plan = replay_plan(graph.skill_graph)
    case = failures.failure_case(cfg, "miss_head")
    for perturbation, goal_detection in [
        (NOMINAL, True),
        (case.draw(np.random.default_rng(0)), True),
        (case.draw(np.random.default_rng(1)), False),
    ]:
        ep = Episode(cfg, perturbation, seed=5)
        try:
            result, _ = replay.GraphReplay(
                plan, graph, goal_detection=goal_detection, judge="exploration"
            ).run(ep)
        finally:
            ep.close()
        detected = [r.goal_detected for r in result.runs]
        if perturbation is NOMINAL:
            assert result.success and result.oracle_goal and all(detected)
        else:
            assert not result.success and not result.oracle_goal and not detected[0]
            assert (result.first_failure == 0) is goal_detection


def test_a_grasp_succeeds_only_when_every_skill_did():
    """The grasp ends as it began, the hand empty beside the cylinder on the table: the
    oracle's verdict on the task needs every skill's success on the way, the lift's above
    all. Nominal, every goal is seen; off centre, the pinch's failure is; with slippery
    sides the cylinder slips out of the lift, and though the last skill's success holds at
    the end, the verdict is failure."""
    from manigraph.envs.oracle_env import load_task_graph
    from manigraph.envs.tasks import TaskConfig
    from manigraph.skills import replay_plan

    cfg = TaskConfig("grasp")
    assert replay.task_judge(cfg) == "online"
    graph = load_task_graph(cfg, None)
    plan = replay_plan(graph.skill_graph)
    assert len(plan) == 6  # reach (closing one finger), pinch, lift, place, release, retreat
    rng = np.random.default_rng(0)
    cases = {
        "nominal": NOMINAL,
        "off_centre": failures.failure_case(cfg, "off_centre").draw(rng),
        "slip": failures.failure_case(cfg, "slip").draw(rng),
    }
    for name, perturbation in cases.items():
        ep = Episode(cfg, perturbation, seed=6)
        try:
            result, watch = replay.GraphReplay(plan, graph, goal_detection=name != "slip").run(ep)
        finally:
            ep.close()
        detected = [r.goal_detected for r in result.runs]
        if name == "nominal":
            assert result.success and result.oracle_goal and all(detected), detected
            continue
        assert not result.success and not result.oracle_goal, (name, detected)
        if name == "off_centre":
            assert result.first_failure == 1 and detected[:1] == [True], detected
        else:
            assert watch.goal_held and not detected[2], detected  # the lift's verdict


def test_the_plan_carries_the_force_each_skill_ended_with(tiny_peg_run):
    """The insert ends pressing the peg into the hole's bottom: its planned force (the
    demonstrations' wrist force at its end) points down and holds a few newtons, what a probe
    presses with; every skill's is its graph node's target force."""
    plan, nodes = tiny_peg_run.plan(), tiny_peg_run.skill_graph().nodes
    for ps in plan:
        assert np.allclose(ps.force, nodes[ps.skill]["target_force"][:3])
    assert plan[-1].force[2] < -1.0


def test_a_retry_policy_takes_over_where_the_pinch_failed_and_the_task_goes_on():
    """Evaluation acts as the grasp's retry environment does: where the oracle sees the pinch
    fail, the recovery policy's actions are corrective retries (at most four). Displaced along
    the pinch by the cylinder's offset (ground truth, test harness only), the first is
    confirmed and the rest of the graph places the cylinder; the undisplaced retry fails four
    times and so does the task."""
    from manigraph.envs.oracle_env import load_task_graph
    from manigraph.envs.registration import RETRY_ATTEMPTS
    from manigraph.envs.tasks import TaskConfig, make_task
    from manigraph.skills import replay_plan

    cfg = TaskConfig("grasp")
    graph = load_task_graph(cfg, None)
    plan = replay_plan(graph.skill_graph)
    perturbation = failures.failure_case(cfg, "off_centre").draw(np.random.default_rng(0))
    along = perturbation.object_offset[0] / make_task(cfg).retry_extents.displacement[0]
    for shift, recovered in ((along, True), (0.0, False)):
        action = np.array([shift, 0, 0, 0, 0, 0], np.float32)
        ep = Episode(cfg, perturbation, seed=6)
        try:
            policy = lambda obs, a=action: a  # noqa: E731
            result, _ = replay.GraphReplay(plan, graph, recovery=policy).run(ep)
            retries = sum(name == "retry_1" for name, _ in ep.motions)  # the pinch's
        finally:
            ep.close()
        assert result.first_failure == 1 and result.runs[1].recovered is recovered
        assert result.success is recovered and result.oracle_goal is recovered
        assert retries == (1 if recovered else RETRY_ATTEMPTS)


def test_a_policy_recovers_only_the_failures_of_skills_it_trained_at():
    """A trained policy records the skills its training episodes started at the failure of
    (``training.trained_skills``); evaluation's replay lets it act only there, at once, and
    elsewhere retries with +1 N. Trained at the lift's failures only, it leaves the pinch
    that failed to the two +1 N retries (in vain: the cylinder is 2 cm off) and the replay
    goes on, the run marked untrained; the lift, holding the cylinder by its edge, fails
    next, and there the policy's corrective retries run, without +1 N ones first."""
    from manigraph.envs.oracle_env import load_task_graph
    from manigraph.envs.tasks import TaskConfig
    from manigraph.policies.evaluation import RETRIES, policy_replay
    from manigraph.skills import replay_plan

    cfg = TaskConfig("grasp")
    graph = load_task_graph(cfg, None)
    plan = replay_plan(graph.skill_graph)
    perturbation = failures.failure_case(cfg, "off_centre").draw(np.random.default_rng(0))
    asked, lift = [], plan[2].skill

    def policy(obs):
        asked.append(obs)
        return np.zeros(6, np.float32)

    policy.trained_skills = frozenset({lift})  # as a RecoveryPolicy from load_policy has them
    rl = policy_replay("rl", plan, graph, policy)
    assert rl.recovery_skills == {lift} and rl.max_retries == RETRIES == 2
    ep = Episode(cfg, perturbation, seed=6)
    try:
        result, _ = rl.run(ep)
        names = [n for n, _ in ep.motions]
        retried = {n for n in names if n.startswith("retry_") and n[6:].isdigit()}
    finally:
        ep.close()
    pinch = result.runs[1]
    assert result.first_failure == 1 and pinch.untrained and not pinch.recovered
    assert pinch.attempts == 3 and names.count(f"skill_{plan[1].skill}") == 3
    assert retried == {f"retry_{lift}"} and names.count(f"skill_{lift}") == 1
    assert result.runs[2].attempts == 1 and not result.runs[2].untrained
    n_skills = graph.skill_graph.num_skills
    assert asked and all(np.argmax(obs[-n_skills:]) == lift for obs in asked)


def _record_judgements(monkeypatch) -> list:
    """Records each ``GraphReplay._judge`` call as (skill, features or None, detector)."""
    judged = []
    judge = replay.GraphReplay._judge

    def spy(self, watch, ps, x, features, detector):
        judged.append((ps.skill, None if features is None else list(features), detector))
        return judge(self, watch, ps, x, features, detector)

    monkeypatch.setattr(replay.GraphReplay, "_judge", spy)
    return judged


def test_after_a_grasp_recovery_each_skill_is_judged_on_the_contact_with_the_world(
    monkeypatch,
):
    """Judged online, a skill after a confirmed recovery is judged by its last window on the
    held object's contact with the world, as the probe is: the retried pinch holds the cylinder
    elsewhere in the hand, which the electrodes read (with seed 1's graph the placed cylinder
    read novel after 3 of 10 recoveries that ground truth had succeed)."""
    from manigraph._core import WORLD_CONTACT_FEATURES
    from manigraph.envs.oracle_env import load_task_graph
    from manigraph.envs.tasks import TaskConfig, make_task
    from manigraph.skills import replay_plan

    cfg = TaskConfig("grasp")
    graph = load_task_graph(cfg, None)
    plan = replay_plan(graph.skill_graph)
    perturbation = failures.failure_case(cfg, "off_centre").draw(np.random.default_rng(0))
    action = np.zeros(6, np.float32)
    action[0] = perturbation.object_offset[0] / make_task(cfg).retry_extents.displacement[0]
    judged = _record_judgements(monkeypatch)
    ep = Episode(cfg, perturbation, seed=6)
    try:
        result, _ = replay.GraphReplay(plan, graph, recovery=lambda obs: action).run(ep)
    finally:
        ep.close()
    assert result.first_failure == 1 and result.runs[1].recovered
    later = result.runs[2:]
    assert later and judged == [(r.skill, list(WORLD_CONTACT_FEATURES), "window") for r in later]
    assert all(r.goal_detected and not r.novel for r in later)
    assert result.success and result.oracle_goal


def test_a_retry_lands_the_blade_again_along_the_slot_and_the_screw_comes_loose():
    """Unscrewing recovers by retries too: with the screw off along its slot, the blade lands
    beside the head and the oracle sees the first skill fail. A retry displaced by the screw's
    offset (ground truth, test harness only) lands it on the head, is confirmed, and the rest of
    the graph turns the screw loose. The probe of a landing runs the rest of the plan
    (``UnscrewTask.probe_length``) and is judged by the window detector
    (``replay.PROBE_DETECTOR``): 2 mm further the twists walk the blade out of the slot and it
    is not confirmed (when the probe ended at the turn and insert, only the exploration
    detector refused it, on the twisting exploration's torque)."""
    from manigraph.envs.oracle_env import load_task_graph
    from manigraph.envs.tasks import TaskConfig, make_task
    from manigraph.skills import replay_plan

    cfg = TaskConfig("unscrew")
    graph = load_task_graph(cfg, None)
    plan = replay_plan(graph.skill_graph)
    along_slot = make_task(cfg).retry_extents.displacement[0]
    perturbation = failures.failure_case(cfg, "miss_head").draw(np.random.default_rng(3))
    offset = perturbation.object_offset[0]
    for shift, confirmed, recovered in (
        (offset, True, True),
        (offset + 0.002, False, False),
    ):
        action = np.array([shift / along_slot, 0, 0, 0, 0, 0], np.float32)
        ep = Episode(cfg, perturbation, seed=6)
        try:
            policy = lambda obs, a=action: a  # noqa: E731
            result, _ = replay.GraphReplay(plan, graph, recovery=policy, judge="exploration").run(
                ep
            )
        finally:
            ep.close()
        assert result.first_failure == 0 and result.runs[0].recovered is confirmed
        assert result.success is recovered and result.oracle_goal is recovered


def test_a_confirmed_unscrew_retry_has_run_the_rest_of_the_plan():
    """A corrective retry lands the blade in the slot; its probe runs the rest of the plan,
    twists and all, with the explorations after each, and the window detector (as training's
    reward) confirms it at the first retry: the replay has nothing left to run, the oracle
    judges the task done and the screw is loose. (Judged by the exploration detector, four
    such retries were refused, and the screw was loose.)"""
    from manigraph.envs.oracle_env import load_task_graph
    from manigraph.envs.tasks import Perturbation, TaskConfig, make_task
    from manigraph.skills import replay_plan

    cfg = TaskConfig("unscrew")
    graph = load_task_graph(cfg, None)
    plan = replay_plan(graph.skill_graph)
    offset = 0.007950076990583829  # an evaluation failure start: the screw far along the slot
    retry = np.zeros(6, np.float32)
    retry[0] = 0.008 / make_task(cfg).retry_extents.displacement[0]
    asked = []

    def policy(obs):
        asked.append(int(np.argmax(obs[-graph.skill_graph.num_skills :])))
        return retry

    ep = Episode(cfg, Perturbation(object_offset=(offset, 0.0)), seed=1318714985)
    try:
        result, _ = replay.GraphReplay(plan, graph, recovery=policy, judge="exploration").run(ep)
        probe = [name for name, _ in ep.motions if name.startswith("confirm_")]
    finally:
        ep.close()
    assert asked == [plan[0].skill] and len(result.runs) == 1 and result.runs[0].recovered
    assert probe == [f"confirm_{p.skill}" for p in plan[1:]]
    assert plan[-1].skill == graph.goal_skill
    assert result.success and result.oracle_goal


def test_a_skill_supersedes_earlier_verdicts_only_in_a_state_of_progress():
    """A skill seen to succeed, or a confirmed recovery, in a success mode that no earlier
    skill ends in (the lift's: the cylinder up in the hand) shows that the skills before it
    did their part, though its failure (the cylinder dropped, the hand empty above the table)
    is also how a reach fails; a skill whose success mode an earlier one ends in too (the
    empty hand on the table: the reach's and the release's; the hand empty above it: a failed
    reach's and the retreat's), or that fails into an earlier skill's success (the place,
    into the reach's empty hand on the table: the cylinder standing in the fingers is
    reached again without a lift), shows nothing of them."""
    from manigraph.envs.oracle_env import load_task_graph
    from manigraph.envs.tasks import TaskConfig
    from manigraph.skills import replay_plan

    cfg = TaskConfig("grasp")
    graph = load_task_graph(cfg, None)
    plan = replay_plan(graph.skill_graph)
    replayer = replay.GraphReplay(plan, graph)
    reach, pinch, lift, place, release, retreat = (p.skill for p in plan)
    assert graph.success_mode(release) == graph.success_mode(reach)

    def run(skill, recovered):
        return replay.SkillRun(skill, 0, 1, not recovered, attempts=1, recovered=recovered)

    assert graph.success_mode(lift) not in graph.failure_modes(reach)
    assert any(m in graph.failure_modes(reach) for m in graph.failure_modes(lift))
    assert graph.success_mode(reach) in graph.failure_modes(place)
    for recovered in (True, False):
        for skill in (pinch, lift):
            assert replayer._new(run(skill, recovered)), skill
        for skill in (place, release, retreat):
            assert not replayer._new(run(skill, recovered)), skill


def test_a_pinch_by_the_edge_that_lifts_the_cylinder_is_judged_by_the_lift(monkeypatch):
    """Off centre by 19 mm, the pinch holds the cylinder by its edge, which mode discovery saw
    miss: its verdict is a failure. The lift is seen to hold the cylinder up, which only a
    pinch that worked leads to, and the place, whose window matches no mode on all its
    features (the cylinder sits elsewhere in the hand), is judged on the contact with the
    world, as after a recovery: the task's verdict is the success ground truth has (grasp seed
    0's evaluation, open loop, perturbed execution 4; a false negative before)."""
    from manigraph._core import WORLD_CONTACT_FEATURES
    from manigraph.envs.oracle_env import load_task_graph
    from manigraph.envs.tasks import Perturbation, TaskConfig
    from manigraph.skills import replay_plan

    cfg = TaskConfig("grasp")
    graph = load_task_graph(cfg, None)
    plan = replay_plan(graph.skill_graph)
    judged = _record_judgements(monkeypatch)
    ep = Episode(cfg, Perturbation(object_offset=(0.019285, 0.0)), seed=1393748600)
    try:
        result, _ = replay.GraphReplay(plan, graph, goal_detection=False).run(ep)
    finally:
        ep.close()
    place = plan[3].skill
    detected = [r.goal_detected for r in result.runs]
    assert detected == [True, False, True, True, True, True], detected
    assert (place, list(WORLD_CONTACT_FEATURES), "window") in judged
    assert result.success and result.oracle_goal


@pytest.mark.parametrize("task", ["peg-square", "peg-curved"])
def test_a_cornered_grooves_learned_plan_replays_into_the_hole(tmp_path, task):
    """Skills move straight to their learned targets. The plan learned as at ``--quick`` (6
    demonstrations, the curved board 8) has the five skills (the surface contact, the groove
    entry, the corner, the hole's top and bottom: with 6 the curved board's groove entry
    merged into the contact's cluster), a skill ending where the peg meets the corner's end
    wall (BOCPD finds that contact), the curved groove's S bend guides the straight move
    there, and the skill ending at the hole's top carries the peg past the hole's near edge
    (the demonstrator pushed on into the groove's end; aimed at the hole, the peg had stopped
    ~6 mm short). Open loop, it succeeds in nominal worlds."""
    from manigraph.envs.tasks import END_PUSH
    from manigraph.pipeline.stages import Run, RunOptions

    run = Run(tmp_path, task, RunOptions.quick(0, task), show=False)
    plan = run.plan()
    assert len(plan) == 5, [s.skill for s in plan]
    into_corner = np.array([END_PUSH, -GROOVE_LEAD])
    assert min(np.linalg.norm(s.target[:2] - into_corner) for s in plan) < 0.0015
    for k in range(3):
        rng = np.random.default_rng([0, 17, 1, k])
        p = failures.nominal(run.config, rng)
        ep = Episode(run.config, p, seed=int(rng.integers(2**31)))
        try:
            replay.GraphReplay(plan, None, goal_detection=False).run(ep)
            assert ep.recording().success, k
        finally:
            ep.close()
