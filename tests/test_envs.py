"""Gymnasium environments over the MuJoCo tasks with the learned graph's oracle."""

import gymnasium as gym
import numpy as np
import pytest

import manigraph.envs
from manigraph import GraphFileError
from manigraph.envs import ENV_IDS, ActionError, OracleVecEnv
from manigraph.envs.driver import FRAMES_PER_STEP
from manigraph.envs.tasks import TaskConfigError


@pytest.fixture(scope="module")
def graph_file(tiny_peg_run):
    return str(tiny_peg_run.path("graph.json"))


def make(graph_file, **kw):
    return gym.make("manigraph/PegInHoleRecovery-v0", graph=graph_file, **kw)


def test_ids_are_registered():
    assert "manigraph/PegInHoleRecovery-v0" in ENV_IDS and len(ENV_IDS) == 9
    for i in ENV_IDS:
        assert i in gym.registry
    assert manigraph.envs.__name__ == "manigraph.envs"


def test_recovery_env_starts_in_a_failure_and_passes_both_checkers(graph_file):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make(graph_file)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert info["failure_start"], "the miss_groove perturbation must make the replay fail"
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    for k in ("reward_success", "reward_failure", "reward_time", "mode", "skill"):
        assert k in info
    assert r == pytest.approx(sum(v for k, v in info.items() if k.startswith("reward_")))
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)
    env.close()


def test_reset_with_a_seed_is_deterministic(graph_file):
    def rollout(seed):
        env = make(graph_file)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in np.linspace(-1, 1, 8 * 6).reshape(8, 6).astype(np.float32):
            out.append(env.step(a)[0])
        env.close()
        return np.array(out)

    a, b = rollout(11), rollout(11)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, rollout(12))


def test_bad_actions_graphs_and_arguments_are_specific_errors(graph_file, tmp_path):
    env = make(graph_file)
    env.reset(seed=0)
    with pytest.raises(ActionError, match="outside the action space"):
        env.step(np.full(6, 2.0, np.float32))
    with pytest.raises(ActionError, match="shape"):
        env.step(np.zeros(3, np.float32))
    env.close()
    with pytest.raises(GraphFileError, match="not of 'grasp'"):
        gym.make("manigraph/GraspRecovery-v0", graph=graph_file)
    with pytest.raises(GraphFileError, match="no such graph file"):
        make(str(tmp_path / "missing.json"))
    with pytest.raises(TaskConfigError, match="kind"):
        make(graph_file, kind="sometimes")
    with pytest.raises(TaskConfigError, match="failure case"):
        make(graph_file, failure_case="earthquake")
    with pytest.raises(ValueError, match="unknown field"):
        make(graph_file, oracle={"windw": 3})


def test_batched_vec_env_steps_and_auto_resets(graph_file):
    from manigraph.envs.tasks import TaskConfig
    from manigraph.policies.training import make_vec_env

    venv = make_vec_env(TaskConfig(task="peg"), graph_file, n_envs=2, seed=5)
    assert isinstance(venv.venv, OracleVecEnv)
    obs = venv.reset()
    assert obs.shape == (2, venv.observation_space.shape[0])
    done_seen = False
    for _ in range(85):  # past max_episode_steps: every env must have been reset once
        obs, rew, done, infos = venv.step(np.zeros((2, 6), np.float32))
        assert rew.shape == (2,)
        if done.any():
            done_seen = True
            i = int(np.flatnonzero(done)[0])
            assert "terminal_observation" in infos[i]
    assert done_seen
    venv.close()


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [
        ("manigraph/PegInHole-v0", {"groove": "straight"}),
        ("manigraph/PegInHole-v0", {"groove": "square"}),
        ("manigraph/PegInHole-v0", {"groove": "curved"}),
        ("manigraph/Grasp-v0", {}),
        ("manigraph/Unscrew-v0", {}),
    ],
)
def test_bundled_graphs_make_the_environments_work_out_of_the_box(env_id, kwargs):
    env = gym.make(env_id, **kwargs)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    env.step(env.action_space.sample())
    env.close()


def test_the_recovery_kind_ends_only_on_a_success_an_exploration_confirmed(graph_file):
    """In the recovery kind the oracle asks for an exploration before it pays a success:
    when the window verdict names the success mode, the step runs the exploratory movements
    (several hundred frames) and ends the episode only if they show that mode. (The oracle's
    own tests drive the confirmation both ways; random actions rarely reach the hole.)"""
    env = make(graph_file).unwrapped
    assert env.oracle_config["verify"] is True
    rng = np.random.default_rng(0)
    for seed in range(4):
        env.reset(seed=seed)
        for _ in range(80):
            before = env.episode.frames
            _, r, terminated, _, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
            if env.episode.frames - before > 100:
                assert info["oracle_success"] == terminated
            else:
                assert not terminated, "a success without an exploration"
            if terminated:
                break
    env.close()


def scripted_groove_run(env, seed: int, along: float, release: bool):
    """Steered by ground truth (test harness only): across the board until the peg drops into
    the groove, then ``along`` it (+: toward the hole), releasing the force if ``release``."""
    env.reset(seed=seed)
    ep, in_groove, probes = env.episode, False, 0
    y0 = ep.sim.data.site_xpos[ep.task.tip][1]
    for _ in range(80):
        if ep.contact_state()["groove_entry"] and not in_groove:
            in_groove = True  # stop pulling across: command the hand back over the peg
            env.driver.offset[1] = ep.sim.data.site_xpos[ep.task.tip][1] - y0
        a = [along, 0, 0, 0, -1.0 if release else 0, 0] if in_groove else [0, 0.5, 0, 0, 0.2, 0]
        before = ep.frames
        _, _, terminated, _, info = env.step(np.array(a, np.float32))
        probes += int(ep.frames - before > 100)
        if terminated:
            break
    return terminated, info, probes


def test_a_true_recovery_is_confirmed_and_ends_with_the_peg_in_the_hole():
    """Across into the groove and along it to the hole: the oracle's probe (the insert skill,
    then explorations) confirms it, and the peg ends at the hole's bottom."""
    env = gym.make("manigraph/PegInHoleRecovery-v0").unwrapped  # the bundled graph
    for seed in (2000, 2001):
        terminated, info, _ = scripted_groove_run(env, seed, along=0.15, release=False)
        assert terminated and info["oracle_success"], f"seed {seed}: not confirmed"
        assert info["ground_truth_task_success"], f"seed {seed}: the peg is not in the hole"
    env.close()


def test_resting_in_the_groove_away_from_the_hole_is_not_a_recovery():
    """Into the groove, then away from the hole with the force released: signals much like the
    hole's mouth (no force, the tool low); the probe's insert is blocked and the oracle must
    not end the episode."""
    env = gym.make("manigraph/PegInHoleRecovery-v0").unwrapped
    for seed in (2000, 2001):
        terminated, info, probes = scripted_groove_run(env, seed, along=-0.15, release=True)
        assert not terminated and not info["ground_truth_task_success"]
    env.close()


class _Frame:
    def __init__(self, fz: float):
        self.ft = np.array([0.0, 0.0, fz, 0.0, 0.0, 0.0])


class _Hand:
    """Just what a probe's press reads and drives: the last frame's wrist force, the pose, and
    motions, each run until its stop condition fires on the forces ``ahead``."""

    def __init__(self, fz_now: float, ahead: list[float]):
        self.frames, self.ahead, self.motions = 1, ahead, []
        self.fz_now = fz_now
        self.controller = type("C", (), {"pose": np.array([0.0, 0.0, 0.053, 0.0, 0.0, 0.0])})()

    def oracle_frames(self, first):
        row = np.zeros((1, 64))
        row[0, 2] = self.fz_now
        return row

    def run(self, motion, stop):
        self.motions.append(motion)
        self.stopped_at = next((fz for fz in self.ahead if stop(_Frame(fz))), None)
        return self.stopped_at is not None


def test_a_probe_presses_as_hard_as_the_demonstrations_did():
    """The insert ended pressing 2.8 N down: a probe whose move ended feeling 0.2 N goes on, at
    most 5 mm, until the wrist reads 2.8 N; one that already presses goes no further, nor does
    a lift (its wrist carries the weight it demonstrated), nor a turn in place."""
    from manigraph.envs.exploration import PROBE_OVERREACH, _press_as_demonstrated
    from manigraph.skills import PlannedSkill

    insert = PlannedSkill(2, np.zeros(6), np.zeros(3), 1.0, np.array([0.02, -0.19, -2.8]))
    down = np.array([0.0, 0.0, -0.015])
    hand = _Hand(-0.2, ahead=[-0.5, -1.5, -2.7, -2.85, -3.5])
    _press_as_demonstrated(hand, insert, down)
    (press,) = hand.motions
    assert np.allclose(press.target[:3], [0.0, 0.0, 0.053 - PROBE_OVERREACH])
    assert hand.stopped_at == -2.85  # the first force at least as hard as demonstrated

    pressing = _Hand(-2.5, ahead=[])
    _press_as_demonstrated(pressing, insert, down)
    lift = PlannedSkill(3, np.zeros(6), np.zeros(3), 1.0, np.array([0.0, 0.0, 1.47]))
    carrying = _Hand(1.45, ahead=[])
    _press_as_demonstrated(carrying, lift, np.array([0.0, 0.0, 0.15]))
    turning = _Hand(-0.2, ahead=[])
    _press_as_demonstrated(turning, insert, np.zeros(3))
    assert pressing.motions == carrying.motions == turning.motions == []


def test_a_corrective_retry_displaced_along_the_pinch_recovers_an_off_centre_pinch():
    """The retry kind: one step lets go, moves over the pinch's start displaced by the action
    and pinches again. Displaced ~2 cm along the pinch (the cylinder is 19-24 mm off) the lift's
    probe confirms it with the cylinder up; the undisplaced retry (the papers' retry, without
    its +1 N) fails at every one of its four attempts, then the episode is truncated. The first
    observation shows the failed pinch: one finger missed, the other two press the edge."""
    from manigraph.envs.registration import RETRY_ATTEMPTS

    env = gym.make("manigraph/GraspRetry-v0", failure_case="off_centre")
    assert env.spec.max_episode_steps == RETRY_ATTEMPTS
    along = np.array([0.7, 0, 0, 0, 0, 0], np.float32)  # 21 mm
    for seed in (0, 1):
        obs, info = env.reset(seed=seed)
        assert info["failure_start"] and info["skill"] == 1  # the pinch failed
        mean_electrodes = np.sort(obs[12:15])  # per finger, per 100 counts from the free hand
        assert abs(mean_electrodes[0]) < 0.2 and mean_electrodes[1] > 1.0, obs[12:18]
        _, reward, terminated, truncated, info = env.step(along)
        state = env.unwrapped.episode.contact_state()
        assert terminated and info["oracle_success"] and reward > 4, f"seed {seed}"
        assert info["skill"] == 2 and state["grasp"] and state["lift_off"], f"seed {seed}"
    env.reset(seed=0)
    for k in range(RETRY_ATTEMPTS):
        _, _, terminated, truncated, info = env.step(np.zeros(6, np.float32))
        assert not terminated and not info["oracle_success"]
        assert truncated == (k == RETRY_ATTEMPTS - 1)
    env.close()


def test_an_unscrew_retry_by_the_screws_offset_is_probed_from_the_turn_on():
    """The blade landed beside the head; a retry displaced by the screw's offset (ground
    truth, test harness only) lands it across the slot. Its probe runs the turn, then the
    insert: it may not skip the turn (a landing passes through states that read like the
    turn's success), and it is confirmed with the blade in the slot. The failure start is the
    one the learned recovery meets in evaluation: the first skill run once, no +1 N retries."""
    env = gym.make("manigraph/UnscrewRetry-v0")
    u = env.unwrapped
    first, turn, insert = (p.skill for p in u.plan[:3])
    for seed in (1000, 1003):
        obs, info = env.reset(seed=seed)
        ep = u.episode
        assert info["failure_start"] and info["skill"] == first
        assert [name for name, _ in ep.motions].count(f"skill_{first}") == 1
        # The wrist in the task's units: the blade's push on the head's side, inputs of order
        # one (per 10 N and N m they were ~0.02).
        units = np.repeat(ep.task.wrist_units, 3)
        wrist = ep.oracle_frames(ep.frames - FRAMES_PER_STEP)[:, :6].mean(axis=0) / units
        assert np.allclose(obs[6:12], wrist, atol=1e-5) and np.abs(wrist).max() > 0.3
        action = np.zeros(6, np.float32)
        action[0] = ep.perturbation.object_offset[0] / ep.task.retry_extents.displacement[0]
        _, _, terminated, _, info = env.step(action)
        names = [name for name, _ in ep.motions]
        probe = [name for name in names if name.startswith("confirm_")]
        assert probe[:2] == [f"confirm_{turn}", f"confirm_{insert}"], f"seed {seed}: {probe}"
        assert terminated and info["oracle_success"], f"seed {seed}"
        k = names.index(f"confirm_{insert}")
        inserting = ep.contact_states(ep.motions[k][1], ep.motions[k + 1][1])
        assert inserting[-1]["insertion"], f"seed {seed}"  # the blade in the slot
    env.close()


def test_an_unscrew_probe_runs_through_the_rest_of_the_plan_whatever_the_graph(monkeypatch):
    """Seed 1's graph told the turn's success from a failed insert, so the probe stopped after
    the turn, and a blade resting at the head's far end read like the turn's success (4 of 5
    learned recoveries confirmed so; the twists then failed); with seed 2's, a probe through
    the first twist confirmed landings from which a later twist failed. The probe runs the
    rest of the plan (``UnscrewTask.probe_length``): with no skill's success taken for
    another's failure, as in that graph, it still runs every skill after the landing, and the
    last one's verdict counts."""
    from manigraph.envs import exploration

    monkeypatch.setattr(exploration, "_success_fails", lambda graph, skill, other: False)
    env = gym.make("manigraph/UnscrewRetry-v0")
    u = env.unwrapped
    rest = [p.skill for p in u.plan[1:]]
    _, info = env.reset(seed=1003)
    ep = u.episode
    assert info["failure_start"] and len(rest) >= 4
    action = np.zeros(6, np.float32)
    action[0] = ep.perturbation.object_offset[0] / ep.task.retry_extents.displacement[0]
    _, _, terminated, _, info = env.step(action)
    probe = [name for name, _ in ep.motions if name.startswith("confirm_")]
    assert probe == [f"confirm_{skill}" for skill in rest]
    assert terminated and info["oracle_success"] and info["skill"] == rest[-1]
    env.close()


def test_peg_and_unscrew_probe_the_rest_of_the_plan_and_the_grasp_one_skill():
    """How many next skills a recovery's probe runs at least (``Task.probe_length``): the
    straight groove's graph at the papers' sizes has the hole's top and its bottom as two
    skills, and recoveries of the groove entry probed by the top alone were seldom confirmed;
    the grasp's probe stays one skill (its place and release have their own rule,
    ``exploration.confirm_by_probe``)."""
    from manigraph.envs.tasks import TaskConfig, make_task

    plan = list(range(4))
    for task, least in (("peg", [3, 2, 1, 0]), ("unscrew", [3, 2, 1, 0]), ("grasp", [1] * 4)):
        probe = make_task(TaskConfig(task))
        assert [probe.probe_length(plan, at) for at in range(4)] == least, task


def _rest_of_plan_succeeds(env) -> bool:
    """Ground truth (test harness only): the plan's skills after the failed one, run open loop
    from here with the explorations after each, as the open-loop replay does, loosen the
    screw."""
    from manigraph.envs.control import Motion
    from manigraph.envs.exploration import explore

    ep, plan = env.episode, env.plan
    for this, after in zip(plan, plan[1:], strict=False):
        travel = after.target - this.target
        ep.run(Motion("rest", ep.controller.pose + travel, after.duration, after.grip))
        explore(ep, rotations=True)
    return bool(ep.recording().success)


def test_an_unscrew_landing_2_mm_past_the_head_centre_is_refused_by_the_probe():
    """A retry that lands the blade 2.3 mm past the head's centre along the slot passes the
    turn and the insert (their explorations end in the insert's success mode; a probe of those
    two confirmed it), but the twists after them show the blade off the head: refused.
    Ground truth agrees: the rest of the plan, run open loop from that landing, leaves the
    screw tight, and from the centred landing loosens it."""
    env = gym.make("manigraph/UnscrewRetry-v0")
    u = env.unwrapped
    twist = u.plan[3].skill
    for past, succeeds in ((0.002, False), (0.0, True)):
        _, info = env.reset(seed=1003)
        ep = u.episode
        assert info["failure_start"]
        action = np.zeros(6, np.float32)
        along = ep.perturbation.object_offset[0] + past
        action[0] = along / ep.task.retry_extents.displacement[0]
        _, _, terminated, _, info = env.step(action)
        assert terminated == info["oracle_success"] == succeeds, f"{past}"
        assert f"confirm_{twist}" in [name for name, _ in ep.motions], f"{past}"
        env.reset(seed=1003)
        u.apply(action)
        assert _rest_of_plan_succeeds(u) == succeeds, f"{past}"
    env.close()


def test_an_unscrew_retry_asked_lower_and_looser_only_presses_and_passes_the_strict_probe():
    """The blade lands on the head's hard top: a retry has no displacement up or down
    (``UnscrewTask.retry_extents``), pressing harder is the force's part of the action, and
    the tool stays held as it was (a looser hold let it shift). Asked for the lowest landing,
    the most force and the loosest grip by the screw's offset (ground truth, test harness
    only), it is confirmed by the strict probe (the exploration detector, ``STRICT_PROBE``).
    When a retry could land 1 mm low, the probe's turn and insert kept that press, its
    exploration pressed harder than mode discovery's did and read novel: refused."""
    from manigraph.policies.training import STRICT_PROBE

    env = gym.make("manigraph/UnscrewRetry-v0", oracle=STRICT_PROBE)
    _, info = env.reset(seed=1003)
    ep = env.unwrapped.episode
    assert info["failure_start"]
    action = np.zeros(6, np.float32)
    action[0] = ep.perturbation.object_offset[0] / ep.task.retry_extents.displacement[0]
    action[2], action[4], action[5] = -1.0, 1.0, -1.0
    obs, _, terminated, _, info = env.step(action)
    assert obs[2] == 0.0 and np.isclose(obs[4], ep.task.retry_extents.force / 5.0)
    assert obs[5] == 0.0
    assert terminated and info["oracle_success"] and info["mode"] >= 0
    env.close()


def test_a_retry_keeps_a_held_tool_in_the_hand_and_reports_its_choice():
    """Only the fingers the failed skill closes let go: the peg's skills hold the peg all
    along, so a retry moves it, held, over the displaced start. The observation reports the
    retry's displacement (per cm), force (per 5 N) and grip change (per 2 mm); an action of
    the wrong shape or outside the space is refused, as in the other kinds."""
    env = gym.make("manigraph/PegInHoleRetry-v0")
    env.reset(seed=0)
    ep = env.unwrapped.episode
    extents = ep.task.retry_extents
    grip = ep.controller.fingers.copy()
    action = np.array([0.1, 0.2, 0.0, 0.0, 0.5, -0.4], np.float32)
    obs, *_ = env.step(action)
    names = [name for name, _ in ep.motions]
    assert "retry_let_go" in names and names.index("retry_let_go") < names.index("retry_lower")
    let_go = ep.motions[names.index("retry_let_go")][1]
    assert np.allclose(ep._rows["actions"][let_go + 1][6:], grip)  # the peg stays held
    assert np.allclose(obs[:3], extents.pose_scale()[:3] * action[:3] / 0.01, atol=1e-5)
    assert np.isclose(obs[4], extents.force * 0.5 / 5.0) and np.isclose(
        obs[5], -0.4 * extents.grip / 0.002
    )
    for bad in (np.zeros(5, np.float32), np.full(6, np.nan, np.float32), np.full(6, 2, np.float32)):
        with pytest.raises(ActionError):
            env.step(bad)
    env.close()
