"""Skill graphs, modes and manipulation graphs on segment sets with a known answer, and the
graph file format."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import manigraph as mg

GOALS = np.array(
    [
        [0.00, 0.00, 0.20, np.pi, 0.0, 0.0],  # reach
        [0.30, 0.00, 0.20, np.pi, 0.0, 0.0],  # close
        [0.30, 0.00, 0.05, np.pi, 0.0, 0.0],  # pinch
        [0.30, 0.00, 0.35, np.pi, 0.0, 0.5],  # lift
        [0.30, 0.30, 0.05, np.pi, 0.0, 0.0],  # place
    ]
)


def segment_set(sequences, seed=0, noise=0.004, overseg_every=0):
    """Segments whose final poses sit near GOALS[skill], demonstration by demonstration."""
    rng = np.random.default_rng(seed)
    poses, demo, start = [], [], []
    for d, seq in enumerate(sequences):
        t = 0
        for i, skill in enumerate(seq):
            reps = 2 if overseg_every and (d + i) % overseg_every == 0 else 1
            for _ in range(reps):
                p = GOALS[skill].copy()
                p[:3] += rng.normal(0, noise, 3)
                p[3:] += rng.normal(0, 0.02, 3)
                p[3:] = (p[3:] + np.pi) % (2 * np.pi) - np.pi  # roll near +-pi wraps
                poses.append(p)
                demo.append(d)
                start.append(t)
                t += 50
    return np.array(poses), np.array(demo), np.array(start)


def edge_map(g):
    return {(e["from"], e["to"]): e["probability"] for e in g.edges}


def relabel(g, sequences):
    """Map of graph skill ids to GOALS indices, from the first demonstration."""
    nodes = g.nodes
    return {
        n["id"]: int(np.argmin(np.linalg.norm(GOALS[:, :3] - np.array(n["goal_pose"])[:3], axis=1)))
        for n in nodes
    }


def test_chain_of_three_with_oversegmentation():
    seqs = [[0, 1, 2]] * 10
    poses, demo, start = segment_set(seqs, overseg_every=4)
    g = mg.SkillGraph.build(poses, demo, start, task="unscrew")
    assert g.num_skills == 3
    assert (g.assignments == -1).sum() == len(poses) - 30
    m = relabel(g, seqs)
    edges = {(m[a], m[b]): p for (a, b), p in edge_map(g).items()}
    assert edges == {(0, 1): 1.0, (1, 2): 1.0}
    assert g.end_probability[[k for k, v in m.items() if v == 2][0]] == 1.0
    path = g.sample_traversal(seed=3)
    assert [m[s] for s in path] == [0, 1, 2]


def test_graph_of_five_with_an_optional_detour():
    seqs = [[0, 1, 2, 3, 4]] * 8 + [[0, 1, 2, 4]] * 2
    poses, demo, start = segment_set(seqs, seed=1)
    g = mg.SkillGraph.build(poses, demo, start, task="grasp")
    assert g.num_skills == 5
    m = relabel(g, seqs)
    edges = {(m[a], m[b]): p for (a, b), p in edge_map(g).items()}
    assert edges == pytest.approx({(0, 1): 1.0, (1, 2): 1.0, (2, 3): 0.8, (2, 4): 0.2, (3, 4): 1.0})
    inv = {v: k for k, v in m.items()}
    main = [inv[s] for s in [0, 1, 2, 3, 4]]
    detour = [inv[s] for s in [0, 1, 2, 4]]
    assert g.traversal_probability(main) == pytest.approx(0.8)
    assert g.traversal_probability(detour) == pytest.approx(0.2)
    counts = {}
    for seed in range(400):
        key = tuple(m[s] for s in g.sample_traversal(seed=seed))
        counts[key] = counts.get(key, 0) + 1
    assert set(counts) == {(0, 1, 2, 3, 4), (0, 1, 2, 4)}
    assert 0.7 < counts[(0, 1, 2, 3, 4)] / 400 < 0.9
    T = g.transition_matrix
    np.testing.assert_allclose(T.sum(axis=1) + g.end_probability, 1.0)


def test_goal_poses_average_wrapped_angles():
    seqs = [[0, 1]] * 12
    poses, demo, start = segment_set(seqs, seed=2)
    assert np.any(poses[:, 3] > 3.0) and np.any(poses[:, 3] < -3.0)
    g = mg.SkillGraph.build(poses, demo, start)
    assert g.num_skills == 2
    for node in g.nodes:
        assert abs(abs(node["goal_pose"][3]) - np.pi) < 0.05


@settings(max_examples=15, deadline=None)
@given(
    n_demos=st.integers(2, 8),
    detour=st.integers(0, 3),
    seed=st.integers(0, 1000),
)
def test_assignments_partition_and_probabilities_sum_to_one(n_demos, detour, seed):
    seqs = [[0, 1, 2, 3]] * n_demos + [[0, 2, 3]] * detour
    poses, demo, start = segment_set(seqs, seed=seed)
    g = mg.SkillGraph.build(poses, demo, start)
    kept = g.assignments[g.assignments >= 0]
    assert set(kept) == set(range(g.num_skills))
    np.testing.assert_allclose(g.transition_matrix.sum(axis=1) + g.end_probability, 1.0)
    assert g.start_probability.sum() == pytest.approx(1.0)


def exploration_set(seed=0):
    """Tactile features after 3 skills: each skill's nominal runs in its own contact state,
    skill 2's perturbed runs (the object slipped) in a failure state."""
    rng = np.random.default_rng(seed)
    centres = {
        "free": np.zeros(8),
        "pinch": np.r_[np.full(4, 3.0), np.zeros(4)],
        "lifted": np.r_[np.full(4, 3.0), np.full(4, 2.0)],
        "slipped": np.r_[np.full(4, 0.5), np.full(4, -2.5)],
    }
    rows, skills, nominal = [], [], []
    for skill, state, is_nominal, n in [
        (0, "free", True, 10),
        (1, "pinch", True, 10),
        (2, "lifted", True, 10),
        (2, "slipped", False, 10),
    ]:
        rows.append(centres[state] + rng.normal(0, 0.15, (n, 8)))
        skills += [skill] * n
        nominal += [is_nominal] * n
    return np.vstack(rows), np.array(skills), np.array(nominal), centres


@pytest.fixture
def manipulation():
    poses, demo, start = segment_set([[0, 1, 2]] * 8, seed=5)
    sg = mg.SkillGraph.build(poses, demo, start, task="grasp")
    feats, skills, nominal, centres = exploration_set()
    m = {
        n["id"]: int(np.argmin(np.linalg.norm(GOALS[:, :3] - np.array(n["goal_pose"])[:3], axis=1)))
        for n in sg.nodes
    }
    inv = {v: k for k, v in m.items()}
    skills = np.array([inv[s] for s in skills])
    graph = mg.ManipulationGraph.build(sg, feats, skills, nominal)
    return graph, feats, skills, nominal, centres, inv


def test_modes_success_and_failure(manipulation):
    graph, feats, skills, nominal, centres, inv = manipulation
    assert graph.num_modes == 4
    kinds = sorted(m["kind"] for m in graph.modes)
    assert kinds == ["failure", "success", "success", "success"]
    s2 = inv[2]
    ok = graph.success_mode(s2)
    (fail,) = graph.failure_modes(s2)
    assert graph.modes[ok]["kind"] == "success" and graph.modes[fail]["kind"] == "failure"
    assert graph.is_failure(s2, fail) and not graph.is_failure(s2, ok)
    assert graph.goal_skill == s2
    assert graph.distance_to_goal(inv[0]) == 2 and graph.distance_to_goal(s2) == 0
    assert graph.next_skills(inv[1]) == [(s2, 1.0)]
    success, failure, verdict = graph.judge(s2, centres["lifted"] + 0.05)
    assert success and not failure and verdict.confidence > 0.99
    success, failure, verdict = graph.judge(s2, centres["slipped"])
    assert failure and not success and verdict.mode == fail


def test_modes_can_be_discovered_from_other_features_than_the_detectors_read(manipulation):
    """Two states alike in the detector's features but apart in the discovery features (an
    exploration's rest beside its movements) are two modes; the detector then tells them
    apart by what it reads."""
    graph, feats, skills, nominal, centres, inv = manipulation
    s2 = inv[2]
    # Blur skill 2's failure into its success in the discovery features only: one mode.
    blurred = feats.copy()
    slipped = (skills == s2) & ~nominal
    blurred[slipped] = centres["lifted"] + (feats[slipped] - centres["slipped"])
    one = mg.ManipulationGraph.build(
        graph.skill_graph, feats, skills, nominal, discovery_features=blurred
    )
    assert one.num_modes == 3 and one.failure_modes(s2) == []
    # Discovery features that keep them apart, wider than the detector's: the failure is back.
    wide = np.hstack([feats, 2.0 * feats[:, :3]])
    two = mg.ManipulationGraph.build(
        graph.skill_graph, feats, skills, nominal, discovery_features=wide
    )
    assert two.num_modes == 4 and len(two.failure_modes(s2)) == 1
    _, failure, verdict = two.judge(s2, centres["slipped"])
    assert failure and verdict.mode == two.failure_modes(s2)[0]
    with pytest.raises(mg.ShapeError, match="discovery_features"):
        mg.ManipulationGraph.build(
            graph.skill_graph, feats, skills, nominal, discovery_features=wide[:-1]
        )
    wide[3, 5] = np.nan
    with pytest.raises(mg.NonFiniteError, match=r"discovery_features.*row 3, column 5"):
        mg.ManipulationGraph.build(
            graph.skill_graph, feats, skills, nominal, discovery_features=wide
        )
    with pytest.raises(mg.InvalidParameterError, match="discovery_features"):
        mg.ManipulationGraph.build(
            graph.skill_graph, feats, skills, nominal, discovery_features=wide[:, :0]
        )


def test_novel_states_are_flagged_not_forced(manipulation):
    graph, *_ = manipulation
    verdict = graph.classify(np.full(8, -6.0))
    assert verdict.novel and verdict.mode is None
    success, failure, _ = graph.judge(graph.goal_skill, np.full(8, -6.0))
    assert not success and not failure


def test_a_skill_can_be_judged_on_some_features_only(manipulation):
    """The lift's success with the second half of the features far off (a grasp the policy
    changed, say) is novel on all features and the lift's success on the first half."""
    graph, *_, centres, inv = manipulation
    s2 = inv[2]
    x = centres["lifted"].copy()
    x[4:] = -6.0
    success, failure, verdict = graph.judge(s2, x)
    assert verdict.novel and not success and not failure
    success, failure, verdict = graph.judge(s2, x, features=[0, 1, 2, 3])
    assert success and not failure and verdict.mode == graph.success_mode(s2)
    success, failure, verdict = graph.judge(s2, centres["slipped"], features=[0, 1, 2, 3])
    assert failure and verdict.mode == graph.failure_modes(s2)[0]
    with pytest.raises(mg.InvalidParameterError, match=r"features = 8: not one of the 8 mode"):
        graph.judge(s2, x, features=[0, 8])
    with pytest.raises(mg.InvalidParameterError, match=r"features\[0\]"):
        graph.judge(s2, x, features=[-1])
    with pytest.raises(mg.EmptyInputError, match="features"):
        graph.judge(s2, x, features=[])
    # By the window detector too (an online window after a recovery).
    success, _, verdict = graph.judge(s2, x, features=[0, 1, 2, 3], detector="window")
    assert success and verdict.mode == graph.success_mode(s2)
    with pytest.raises(mg.InvalidParameterError, match="detector"):
        graph.judge(s2, x, detector="window")
    with pytest.raises(mg.InvalidParameterError, match="detector"):
        graph.judge(s2, x, features=[0], detector="online")


def test_an_exploration_novel_only_in_the_grasp_is_judged_on_the_world_contact(manipulation):
    """The replay's rule (``exploration_features``): an exploration matching no mode on all its
    features is judged again on the world contact (here the first half), where its skill's
    success shows; one in a known mode on all features stands, a failure too."""
    from manigraph.policies.replay import exploration_features

    graph, *_, centres, inv = manipulation
    s2, world = inv[2], [0, 1, 2, 3]
    gripped_anew = centres["lifted"].copy()
    gripped_anew[4:] = -6.0  # far from every mode in the second half only
    assert exploration_features(graph, s2, gripped_anew, False, world) == world
    success, _, verdict = graph.judge(s2, gripped_anew, world)
    assert success and verdict.mode == graph.success_mode(s2)
    # Known on all features: judged on all of them, the failure stays a failure.
    assert exploration_features(graph, s2, centres["slipped"], False, world) is None
    assert exploration_features(graph, s2, centres["lifted"], False, world) is None
    # A failure on the world contact stays one when the rest is novel.
    slipped_anew = centres["slipped"].copy()
    slipped_anew[4:] = 6.0
    features = exploration_features(graph, s2, slipped_anew, False, world)
    _, failure, verdict = graph.judge(s2, slipped_anew, features)
    assert features == world and failure and verdict.mode == graph.failure_modes(s2)[0]
    # After a confirmed recovery: always the world contact.
    assert exploration_features(graph, s2, centres["lifted"], True, world) == world


def test_unknown_skill_or_mode_and_bad_features(manipulation):
    graph, *_ = manipulation
    with pytest.raises(mg.InvalidParameterError, match="unknown mode"):
        graph.is_failure(0, 17)
    with pytest.raises(mg.InvalidParameterError, match="unknown skill"):
        graph.success_mode(9)
    with pytest.raises(mg.ShapeError):
        graph.classify(np.zeros(3))
    with pytest.raises(mg.NonFiniteError):
        graph.classify(np.r_[np.zeros(7), np.nan])


def test_mode_detector_alone():
    feats, _, _, _ = exploration_set(1)
    labels = np.repeat(np.arange(4), 10)
    det = mg.ModeDetector.fit(feats, labels)
    assert det.num_modes == 4
    assert [det.classify(f).mode for f in feats[::10]] == [0, 1, 2, 3]
    with pytest.raises(mg.InvalidParameterError, match="every mode"):
        mg.ModeDetector.fit(feats, np.where(labels == 1, 5, labels))
    with pytest.raises(mg.ShapeError):
        mg.ModeDetector.fit(feats, labels[:-1])


def test_files_round_trip(tmp_path, manipulation):
    graph, feats, *_ = manipulation
    path = tmp_path / "grasp.graph.json"
    graph.save(path)
    back = mg.load_graph(path)
    assert isinstance(back, mg.ManipulationGraph) and back.task == "grasp"
    assert back.modes == graph.modes and back.skill_graph.edges == graph.skill_graph.edges
    for f in feats[::7]:
        assert back.classify(f).mode == graph.classify(f).mode
    sg_path = tmp_path / "skills.json"
    graph.skill_graph.save(sg_path)
    sg = mg.SkillGraph.load(sg_path)
    assert sg.nodes == graph.skill_graph.nodes
    # Skill graphs are as schema 2 wrote them (schema 3 changed manipulation graphs only).
    doc = json.loads(sg_path.read_text())
    doc["schema_version"] = 2
    sg_path.write_text(json.dumps(doc))
    assert mg.SkillGraph.load(sg_path).nodes == graph.skill_graph.nodes
    det_path = tmp_path / "det.json"
    mg.ModeDetector.fit(feats, graph.labels).save(det_path)
    assert isinstance(mg.load_graph(det_path), mg.ModeDetector)
    assert not list(tmp_path.glob(".*")), "no temporary files left"
    dot = graph.to_dot()
    assert dot.startswith("digraph") and "failure mode" in dot and "->" in dot
    nx_graph = mg.to_networkx(graph)
    assert nx_graph.number_of_nodes() == 3 and nx_graph.number_of_edges() == 2
    assert nx_graph.graph["goal_skill"] == graph.goal_skill
    assert graph.goal_skill == graph.skill_graph.replay_path()[-1] != 0


def test_bad_files(tmp_path, manipulation):
    graph, *_ = manipulation
    path = tmp_path / "g.json"
    graph.save(path)
    text = path.read_text()
    cases = {
        "truncated": (text[: len(text) // 2], "truncated"),
        "garbage": ("not json at all", "not a manigraph file"),
        "other": (json.dumps({"format": "other"}), "not a manigraph file"),
    }
    doc = json.loads(text)
    doc["schema_version"] = 99
    cases["newer"] = (json.dumps(doc), "newer manigraph")
    doc["schema_version"] = 2  # before the skills' success envelopes
    cases["older"] = (json.dumps(doc), "learn the graph again")
    doc = json.loads(text)
    doc["data"]["success_envelopes"].pop()
    cases["envelopes"] = (json.dumps(doc), "success envelopes for 3 skills")
    doc = json.loads(text)
    doc["data"]["success_envelopes"][graph.goal_skill]["limit"][0] = 0.0
    cases["envelope limit"] = (json.dumps(doc), "not finite and positive")
    doc = json.loads(text)
    doc["data"]["skills"]["edges"][0]["to"] = 42
    cases["inconsistent"] = (json.dumps(doc), "missing skill")
    doc = json.loads(text)
    doc["data"]["goal_skill"] = 0  # a skill the replay plan passes, not where it ends
    cases["goal off the plan"] = (json.dumps(doc), "not where the replay plan ends")
    doc = json.loads(text)
    del doc["data"]["goal_skill"]
    cases["malformed"] = (json.dumps(doc), "malformed")
    for name, (content, pattern) in cases.items():
        bad = tmp_path / f"{name}.json"
        bad.write_text(content)
        with pytest.raises(mg.GraphFileError, match=pattern):
            mg.ManipulationGraph.load(bad)
    with pytest.raises(mg.GraphFileError, match="holds a manipulation_graph"):
        mg.SkillGraph.load(path)
    with pytest.raises(mg.GraphFileError, match="cannot be read"):
        mg.load_graph(tmp_path / "missing.json")
    with pytest.raises(mg.GraphFileError, match="cannot be written"):
        graph.save(tmp_path / "no" / "such" / "dir.json")
    assert path.read_text() == text, "a failed save leaves the existing file alone"


def test_bad_segment_input():
    with pytest.raises(mg.EmptyInputError):
        mg.SkillGraph.build(np.zeros((0, 6)), np.zeros(0))
    with pytest.raises(mg.ShapeError, match=r"\(N, 6\)"):
        mg.SkillGraph.build(np.zeros((4, 3)), np.zeros(4))
    with pytest.raises(mg.ShapeError, match="demo"):
        mg.SkillGraph.build(np.zeros((4, 6)), np.zeros(3))
    poses = np.zeros((4, 6))
    poses[1, 2] = np.nan
    with pytest.raises(mg.NonFiniteError):
        mg.SkillGraph.build(poses, np.arange(4))
    with pytest.raises(mg.InvalidParameterError, match="demo"):
        mg.SkillGraph.build(np.zeros((2, 6)), np.array([0.5, 1]))
    one = mg.SkillGraph.build(np.zeros((1, 6)), np.zeros(1))
    assert one.num_skills == 1 and one.end_probability[0] == 1.0


def test_segments_from_bocpd_output_feed_the_skill_graph():
    rng = np.random.default_rng(0)
    tables = []
    for d in range(6):
        # Three still phases at three goal poses, so BOCPD-style changepoints at 40 and 80.
        pose = np.vstack([np.tile(GOALS[s], (40, 1)) for s in (0, 1, 2)])
        pose[:, :3] += rng.normal(0, 0.002, (120, 3))
        force = np.zeros((120, 6))
        force[80:, 2] = -3.0
        tables.append(mg.segments_from_changepoints([40, 80], pose, force, demo=d))
    t = tables[0]
    assert list(t["start"]) == [0, 40, 80] and list(t["end"]) == [40, 80, 120]
    assert t["target_force"][1, 2] == -3.0  # 10 frames after the end of segment 1
    cat = {k: np.concatenate([tb[k] for tb in tables]) for k in ("final_pose", "demo", "start")}
    g = mg.SkillGraph.build(
        cat["final_pose"],
        cat["demo"],
        cat["start"],
        np.concatenate([tb["target_pose"] for tb in tables]),
        np.concatenate([tb["target_force"] for tb in tables]),
    )
    assert g.num_skills == 3 and len(g.edges) == 2
    with pytest.raises(mg.InvalidParameterError, match="changepoints"):
        mg.segments_from_changepoints([80, 40], np.zeros((120, 6)))
