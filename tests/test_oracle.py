"""The oracle (Rust core, batched) and the window features modes are learned from."""

from pathlib import Path

import numpy as np
import pytest

from manigraph import ConfigError, ManipulationGraph, ShapeError, SkillGraph
from manigraph._core import (
    FEATURE_DIM,
    FRAME_DIM,
    REWARD_TERMS,
    WORLD_CONTACT_FEATURES,
    EmptyInputError,
    InvalidParameterError,
    NonFiniteError,
    Oracle,
    window_features,
)


def frames_of(level: float, n: int, rng) -> np.ndarray:
    """Raw frames of a contact state: 0 free, 1 light contact, 2 pressed."""
    f = np.zeros((n, FRAME_DIM))
    f[:, 2] = -4.0 * level + 0.05 * rng.standard_normal(n)
    f[:, 6:-1] = 20.0 * level + rng.standard_normal((n, FRAME_DIM - 7))
    f[:, -1] = 0.1 - 0.01 * level  # the tool's height
    return f


@pytest.fixture(scope="module")
def graph():
    """Two skills (reach -> contact, press -> pressed); a perturbed press stays light."""
    rng = np.random.default_rng(0)
    poses, demo = [], []
    for d in range(6):
        poses += [[0, 0, 0.1 + 0.001 * d, 0, 0, 0], [0, 0, 0.001 * d, 0, 0, 0]]
        demo += [d, d]
    sg = SkillGraph.build(np.array(poses), np.array(demo), n_skills=2, task="toy")
    reach, press = (int(a) for a in sg.assignments[:2])
    rows, skills, nominal, windows, owner = [], [], [], [], []
    for skill, level, nom in [(reach, 1, True), (press, 2, True), (press, 1, False)]:
        for _ in range(8):
            w = window_features(frames_of(level, 60, rng), 20, 10)
            owner += [len(rows)] * len(w)
            windows.append(w)
            rows.append(w.mean(axis=0))
            skills.append(skill)
            nominal.append(nom)
    g = ManipulationGraph.build(
        sg,
        np.array(rows),
        np.array(skills),
        np.array(nominal),
        detector_features=np.concatenate(windows),
        detector_rows=np.array(owner),
    )
    return g, reach, press


def test_window_features_shape_and_errors():
    rng = np.random.default_rng(1)
    f = window_features(frames_of(1, 100, rng), 20, 10)
    assert f.shape == (9, FEATURE_DIM)
    with pytest.raises(ShapeError):
        window_features(np.zeros((100, 10)))
    bad = frames_of(1, 30, rng)
    bad[3, 7] = np.nan
    with pytest.raises(NonFiniteError):
        window_features(bad)


def test_batched_oracle_rewards_success_and_terminates_at_the_goal(graph):
    g, reach, press = graph
    assert g.goal_skill == press
    oracle = Oracle(g, 2)
    rng = np.random.default_rng(2)
    total, seen_skill = np.zeros(2), []
    for step in range(40):
        level0 = 1.0 if step < 10 else 2.0  # env 0 touches, then presses; env 1 only touches
        out = oracle.step(np.stack([frames_of(level0, 5, rng), frames_of(1.0, 5, rng)]))
        assert out["terms"].shape == (2, len(REWARD_TERMS))
        assert np.allclose(out["terms"].sum(axis=1), out["reward"])
        assert out["belief"].shape == (2, g.num_modes)
        total += out["reward"]
        seen_skill.append(int(out["skill"][0]))
        if out["terminated"][0]:
            break
    assert out["terminated"][0] and not out["terminated"][1]
    assert seen_skill[0] == reach and press in seen_skill
    assert total[0] > total[1]


def test_oracle_bad_input_is_specific(graph):
    g, reach, _ = graph
    oracle = Oracle(g, 2)
    with pytest.raises(ShapeError, match="2, frames_per_env"):
        oracle.step(np.zeros((3, 5, FRAME_DIM)))
    x = np.zeros((2, 5, FRAME_DIM))
    x[1, 2, 4] = np.inf
    with pytest.raises(NonFiniteError):
        oracle.step(x)
    with pytest.raises(ConfigError, match="unknown field"):
        Oracle(g, 1, {"windw": 10})
    with pytest.raises(ConfigError):
        Oracle(g, 1, {"termination": "sometimes"})
    with pytest.raises(ConfigError, match="probe_detector|unknown variant"):
        Oracle(g, 1, {"probe_detector": "tactile"})
    Oracle(g, 1, {"probe_detector": "exploration"})
    with pytest.raises(ValueError, match="confirm"):
        Oracle(g, 1, {"confirm": 0})
    with pytest.raises(ValueError, match="skill"):
        oracle.reset(0, 99)
    assert Oracle(g, 1, {"weights": {"time": -0.5}}).config["weights"]["time"] == -0.5


def test_graph_with_other_features_is_refused():
    sg = SkillGraph.build(
        np.array([[0, 0, z, 0, 0, 0] for z in (0.0, 0.1, 0.0, 0.1, 0.0, 0.1)]),
        np.array([0, 0, 1, 1, 2, 2]),
        n_skills=2,
    )
    rng = np.random.default_rng(3)
    feats = np.concatenate([rng.normal(0, 0.1, (3, 5)), rng.normal(3, 0.1, (3, 5))])
    g = ManipulationGraph.build(
        sg, feats, np.array([0, 0, 0, 1, 1, 1]), np.ones(6, bool), n_modes=2
    )
    with pytest.raises(ConfigError, match="window features"):
        Oracle(g, 1)


def test_verify_pays_a_success_only_when_the_exploration_confirms_it(graph):
    g, _, press = graph
    cfg = {"termination": "skill_success", "verify": True}
    oracle = Oracle(g, 1, cfg)
    oracle.reset(0, press)
    rng = np.random.default_rng(4)
    with pytest.raises(ValueError, match="no success awaiting confirmation"):
        oracle.confirm(0, frames_of(2.0, 40, rng))

    def press_until_asked():
        for _ in range(20):
            out = oracle.step(frames_of(2.0, 5, rng)[None])
            assert not out["terminated"][0] and out["terms"][0, 0] == 0.0
            if out["verify"][0]:
                return True
        return False

    assert press_until_asked() and oracle.pending_skill(0) == press
    with pytest.raises(ShapeError, match="at least 20 frames"):
        oracle.confirm(0, frames_of(2.0, 5, rng))
    # The exploration shows light contact: the press skill's failure, no success paid.
    out = oracle.confirm(0, frames_of(1.0, 60, rng))
    assert out["failure"][0] and not out["success"][0] and not out["terminated"][0]
    assert out["reward"].shape == (1,) and out["reward"][0] < 0
    assert oracle.pending_skill(0) is None
    for _ in range(10):  # another mode in between, then the success state again
        oracle.step(frames_of(1.0, 5, rng)[None])
    assert press_until_asked()
    out = oracle.confirm(0, frames_of(2.0, 60, rng))
    assert out["success"][0] and out["terminated"][0]
    assert out["terms"][0, REWARD_TERMS.index("success")] > 0


DATA = Path(__file__).parent / "data"


def test_a_probe_is_judged_among_the_modes_of_the_skill_it_showed():
    """Recorded at the papers' sizes (``manigraph run unscrew``, seed 0, its graph in
    ``data/``): a retried landing on the screw head, then the probe through the rest of the
    plan, whose last twist loosened the screw. That skill's success mode pools the insert's
    and the twists' ends (their downward force -1.0 to -2.9 N); on the world contact alone,
    among all modes, the twist's end (-3.0 N) read as the landing's success (-2.7 N), another
    skill's mode, and every probe was refused. Among the twist's own modes it is its success.
    How they were recorded: ``data/README.md``."""
    g = ManipulationGraph.load(DATA / "unscrew_full.graph.json")
    rec = np.load(DATA / "unscrew_full_probe.npz")
    landing, twist = 1, g.goal_skill
    config = {"termination": "skill_success", "verify": True, "weights": {"failure": 0.0}}
    oracle = Oracle(g, 1, config)
    oracle.reset(0, landing)
    assert oracle.step(rec["landing"][None].astype(float))["verify"][0]
    assert oracle.pending_skill(0) == landing
    out = oracle.confirm(0, rec["probe"].astype(float), shown=twist)
    assert out["mode"][0] == g.success_mode(twist) != g.success_mode(landing)
    assert out["success"][0] and out["terminated"][0] and out["skill"][0] == twist


def test_a_probe_beside_the_head_is_not_the_twists_success():
    """Recorded on the same graph: a learned retry (session 41's policy) left the blade on
    the block beside the screw head, 8.8 mm along and 3.3 mm across from its axis, and the
    probe through the rest of the plan pressed there; the screw never turned. Its world
    contact lies in the pooled success mode of the insert and the twists (the pooled height
    spread is 10 mm, the free hand's), but 2 mm below where the last twist's own explorations
    ended: outside that skill's success envelope, so novel, not a success."""
    g = ManipulationGraph.load(DATA / "unscrew_full.graph.json")
    rec = np.load(DATA / "unscrew_full_probe.npz")
    block = np.load(DATA / "unscrew_full_block_probe.npz")
    landing, twist = 1, g.goal_skill
    assert int(block["shown"]) == twist
    oracle = Oracle(g, 1, {"termination": "skill_success", "verify": True})
    oracle.reset(0, landing)
    assert oracle.step(rec["landing"][None].astype(float))["verify"][0]
    out = oracle.confirm(0, block["probe"].astype(float), shown=twist)
    assert not out["success"][0] and not out["terminated"][0]
    assert out["novel"][0] and out["mode"][0] == -1
    assert out["terms"][0, REWARD_TERMS.index("novel")] < 0
    # The graph's own query: the block's world contact lies outside the twist's success
    # envelope (the height), the loosened screw's inside; a skill with no success mode has
    # no envelope to leave.
    world = list(WORLD_CONTACT_FEATURES)
    on_block = window_features(block["probe"].astype(float), 20, 10).mean(axis=0)
    loosened = window_features(rec["probe"].astype(float), 20, 10).mean(axis=0)
    assert not g.within_success_envelope(twist, on_block, world)
    assert g.within_success_envelope(twist, on_block, world[:4]), "the wrench alone agrees"
    assert g.within_success_envelope(twist, loosened, world)
    # The replay's judge of the twist's end after a recovery holds it there too.
    success, failure, verdict = g.judge(twist, on_block, world)
    assert not success and not failure and verdict.novel and verdict.mode is None
    assert g.judge(twist, loosened, world)[0]
    no_success = next(s for s in range(g.skill_graph.num_skills) if g.success_mode(s) is None)
    assert g.within_success_envelope(no_success, on_block)
    with pytest.raises(ShapeError):
        g.within_success_envelope(twist, on_block[:5])
    with pytest.raises(NonFiniteError):
        g.within_success_envelope(twist, np.full_like(on_block, np.nan))
    with pytest.raises(InvalidParameterError, match="unknown skill"):
        g.within_success_envelope(99, on_block)
    with pytest.raises(InvalidParameterError, match="mode features"):
        g.within_success_envelope(twist, on_block, [11])
    with pytest.raises(EmptyInputError):
        g.within_success_envelope(twist, on_block, [])


def test_a_success_can_be_confirmed_by_the_next_skill(graph):
    g, reach, press = graph
    oracle = Oracle(g, 1, {"termination": "skill_success", "verify": True})
    oracle.reset(0, reach)
    rng = np.random.default_rng(5)
    assert oracle.pending_skill(0) is None
    for _ in range(20):
        if oracle.step(frames_of(1.0, 5, rng)[None])["verify"][0]:
            break
    assert oracle.pending_skill(0) == reach
    with pytest.raises(ValueError, match="unknown skill"):
        oracle.confirm(0, frames_of(2.0, 60, rng), shown=reach + press + 5)
    # The environment ran the press skill and explored: its success mode shows.
    out = oracle.confirm(0, frames_of(2.0, 60, rng), shown=press)
    assert out["success"][0] and out["terminated"][0] and out["skill"][0] == press
