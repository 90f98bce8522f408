"""``manigraph run``: the whole pipeline on a tiny budget, its report, resuming and bad input."""

import json
import re
from pathlib import Path

import pytest

from manigraph.pipeline.stages import STAGES, Run, RunFolderError, RunOptions
from manigraph.policies.training import TrainingConfigError, load_algo_config


def test_whole_pipeline_writes_the_report(tiny_peg_run):
    report = tiny_peg_run.run_until("report")
    out = tiny_peg_run.out
    for f in (
        "graph.json",
        "report.md",
        "report.json",
        "rl/model.zip",
        "rl/last.zip",
        "segmentation.png",
        "skill_graph.png",
        "similarity.png",
        "manipulation_graph.png",
        "rates.png",
        "goal_detection.png",
    ):
        assert (out / f).exists(), f
    best = json.loads((out / "rl" / "best.json").read_text())
    assert 0 <= best["score"] <= best["of"] and best["at"] > 0  # the policy kept, by the oracle
    r = json.loads((out / "report.json").read_text())
    assert r == json.loads(json.dumps(report))
    assert r["task"] == "peg-straight"
    assert r["skill_graph"]["nodes"] >= 2
    names = [e["name"] for e in r["segmentation"]["events"]]
    assert names[0] == "surface_contact" and "hole_bottom" in names
    for e in r["segmentation"]["events"]:
        assert 0 <= e["success_rate"] <= 1 and e["false_positive_rate"] >= 0
    goals = r["goal_detection"]
    assert goals["samples"] >= 10 and goals["window_frames"] == 16
    for name in ("st_hmp", "hmp"):
        assert 0 <= goals[name]["accuracy"] <= 1 and len(goals[name]["fold_accuracy"]) == 5
    kinds = {m["kind"] for m in r["modes"]}
    assert kinds == {"success", "failure"}
    assert 0 <= r["oracle"]["agreement"] <= 1
    for p in ("open_loop", "retry", "rl"):
        assert 0 <= r["policies"][p]["success_rate"] <= 1
    # The demonstrated world: the replayed graph inserts the peg.
    assert r["policies"]["open_loop"]["nominal"]["success_rate"] == 1.0


def test_stages_resume_and_refuse_other_settings(tiny_peg_run):
    out = tiny_peg_run.out
    before = (out / "graph.json").read_bytes()
    again = Run(out, "peg", tiny_peg_run.options, show=False)
    again.run_until("graph")  # nothing to redo: the files stay as they were
    assert (out / "graph.json").read_bytes() == before
    with pytest.raises(RunFolderError, match="pick another --out"):
        Run(out, "peg", RunOptions.quick(seed=1), show=False)
    with pytest.raises(RunFolderError, match="task"):
        Run(out, "grasp", tiny_peg_run.options, show=False)
    with pytest.raises(ValueError, match="unknown stage"):
        again.run_until("dance")
    assert STAGES[-1] == "report"


def test_baselines_cut_short_resume_with_the_policies_left(tiny_peg_run, tmp_path, monkeypatch):
    """Each baseline's evaluation is kept as it finishes: a run cut short after the first
    evaluates only the others, and an unreadable partial file is named."""
    import shutil

    out = tmp_path / "run"
    shutil.copytree(tiny_peg_run.out, out)
    (out / "baselines.json").unlink(missing_ok=True)
    run = Run(out, "peg", tiny_peg_run.options, show=False)
    evaluate, seen = Run._evaluate, []

    def cut_after_one(self, name, rl_policy=None):
        if seen:
            raise RuntimeError("cut short")
        seen.append(name)
        return evaluate(self, name, rl_policy)

    monkeypatch.setattr(Run, "_evaluate", cut_after_one)
    with pytest.raises(RuntimeError, match="cut short"):
        run.baselines()
    assert not (out / "baselines.json").exists()
    kept = json.loads((out / "baselines.partial.json").read_text())
    assert list(kept) == ["open_loop"] and seen == ["open_loop"]

    def spy(self, name, rl_policy=None):
        seen.append(name)
        return evaluate(self, name, rl_policy)

    monkeypatch.setattr(Run, "_evaluate", spy)
    done = run.baselines()
    assert seen == ["open_loop", "retry", "random"]  # open loop was not evaluated again
    assert done["open_loop"] == kept["open_loop"] and list(done) == ["open_loop", "retry", "random"]
    assert json.loads((out / "baselines.json").read_text()) == done
    assert not (out / "baselines.partial.json").exists()
    (out / "baselines.json").unlink()
    (out / "baselines.partial.json").write_text("{not json")
    with pytest.raises(RunFolderError, match=r"baselines\.partial\.json: unreadable"):
        run.baselines()
    assert (out / "baselines.partial.json").read_text() == "{not json"


def test_a_finished_stages_unreadable_file_is_named_and_kept(tiny_peg_run, tmp_path):
    """A finished stage's file that does not parse (or has the wrong shape) is a RunFolderError
    naming the file and how to redo the stage; the file is left as it was."""
    import shutil

    out = tmp_path / "run"
    shutil.copytree(tiny_peg_run.out, out)
    run = Run(out, "peg", tiny_peg_run.options, show=False)
    cases = [
        ("segmentation.json", "{truncated", run.segmentation, "segmentation stage"),
        ("goal_detection.json", "[1, 2]", run.goals, "goals stage"),
        ("baselines.json", "", run.baselines, "baselines stage"),
        ("evaluation.json", "null", run.evaluate, "evaluate stage"),
        ("mode_labels.json", '{"a": 1}', run.report, "graph stage"),
    ]
    for name, text, stage, redo in cases:
        if name == "mode_labels.json":  # the report reads it after the policies' results
            (out / "baselines.json").write_text("{}")
            (out / "evaluation.json").write_text('{"rl": {}, "oracle": {}}')
        kept = (out / name).read_bytes() if (out / name).exists() else None
        (out / name).write_text(text)
        with pytest.raises(RunFolderError, match=rf"{re.escape(name)}: unreadable.*{redo}"):
            stage()
        assert (out / name).read_text() == text
        if kept is None:
            (out / name).unlink()
        else:
            (out / name).write_bytes(kept)


def test_training_configs_are_validated(tmp_path):
    cfg = load_algo_config("ppo", "manigraph/PegInHoleRecovery-v0")
    assert cfg["n_steps"] > 0
    assert load_algo_config("sac", "manigraph/GraspRecovery-v0")["buffer_size"] > 0
    bad = tmp_path / "ppo.toml"
    bad.write_text('["manigraph/PegInHoleRecovery-v0"]\nn_stepz = 3\n')
    with pytest.raises(TrainingConfigError, match="n_stepz"):
        load_algo_config("ppo", "manigraph/PegInHoleRecovery-v0", bad)
    bad.write_text('["manigraph/PegInHoleRecovery-v0"]\ngamma = 2.0\n')
    with pytest.raises(TrainingConfigError, match="gamma"):
        load_algo_config("ppo", "manigraph/PegInHoleRecovery-v0", bad)
    bad.write_text('["manigraph/PegInHoleRecovery-v0"]\nn_steps = "many"\n')
    with pytest.raises(TrainingConfigError, match="n_steps"):
        load_algo_config("ppo", "manigraph/PegInHoleRecovery-v0", bad)
    bad.write_text('["manigraph/PegInHoleRecovery-v0"]\nstrict_probe_timesteps = -1\n')
    with pytest.raises(TrainingConfigError, match="strict_probe_timesteps = -1 must be >= 0"):
        load_algo_config("ppo", "manigraph/PegInHoleRecovery-v0", bad)
    bad.write_text('["manigraph/PegInHoleRecovery-v0"]\nstrict_probe_timesteps = 0\n')
    assert load_algo_config("ppo", "manigraph/PegInHoleRecovery-v0", bad) == {
        "strict_probe_timesteps": 0
    }  # no strict phase (as unscrewing's config has it)
    with pytest.raises(TrainingConfigError, match="no section"):
        load_algo_config("ppo", "manigraph/Nothing-v0")
    with pytest.raises(TrainingConfigError, match="unknown algorithm"):
        load_algo_config("dqn", "manigraph/PegInHoleRecovery-v0")


def test_modes_are_discovered_from_an_explorations_rest_beside_its_movements():
    import numpy as np

    from manigraph.pipeline.learn import (
        EXPLORATION_REST,
        MODE_STRIDE,
        MODE_WINDOW,
        ExplorationSet,
        ShapeError,
    )

    # Windows end at MODE_WINDOW + k MODE_STRIDE: those ending within the rest are its view.
    n_rest = (EXPLORATION_REST - MODE_WINDOW) // MODE_STRIDE + 1
    n = n_rest + 4
    rows = np.ones((2 * n, 11))
    rows[n_rest:n] = 5.0  # exploration 0 answers the movements with 5
    rows[n:] = 2.0  # exploration 1: 2 throughout
    ex = ExplorationSet(
        rows, np.zeros(2 * n, int), np.ones(2 * n, bool), np.zeros(2 * n, int),
        np.repeat([0, 1], n), ["a"] * (2 * n),
    )  # fmt: skip
    views = ex.discovery_features()
    np.testing.assert_array_equal(views[0], np.r_[np.ones(11), np.full(11, 5.0)])
    np.testing.assert_array_equal(views[1], np.full(22, 2.0))
    # The whole-exploration mean, which the detectors read, is unchanged.
    np.testing.assert_allclose(ex.per_exploration()[0][0], (n_rest + 20) / n)
    with pytest.raises(ShapeError, match="at rest"):
        ex.subset(np.arange(2 * n) < n_rest).discovery_features()


def test_mode_detection_expects_each_step_of_an_execution_in_its_own_mode():
    """The state before the first skill counts as that skill's: two explorations of one skill
    in one state (the empty hand up high before the reach, at the table after a missed one)
    that the detector tells apart are each expected where their own step's training went."""
    import numpy as np

    from manigraph.pipeline.learn import ExplorationSet
    from manigraph.policies.evaluation import mode_detection

    def explorations(executions: int) -> ExplorationSet:
        # Per execution: step 0 and step 1 both follow skill 0 in state "a"; their one window
        # carries the mode a detector reads (0 up high, 1 at the table).
        n = 2 * executions
        return ExplorationSet(
            np.tile([[0.0], [1.0]], (executions, 1)), np.zeros(n, int), np.zeros(n, bool),
            np.repeat(np.arange(executions), 2), np.arange(n), ["a"] * n,
        )  # fmt: skip

    class Verdict:
        def __init__(self, mode):
            self.mode, self.novel = mode, mode is None

    class TwoModes:  # the detector's verdict is the window's value
        num_modes = 2
        modes = [
            {"id": 0, "kind": "success", "skills": [0]},
            {"id": 1, "kind": "success", "skills": [0]},
        ]

        def classify(self, feature):
            return Verdict(int(feature[0]))

        def judge(self, skill, feature, features=None, detector="exploration"):
            return True, False, self.classify(feature)

        def success_mode(self, skill):
            return 0

    train, held = explorations(3), explorations(2)
    np.testing.assert_array_equal(held.plan_steps(), [0, 1, 0, 1])
    rows = mode_detection(TwoModes(), train, [0, 1, 0, 1, 0, 1], held)
    assert [(r["detection_rate"], r["explorations"]) for r in rows] == [(1.0, 2), (1.0, 2)]

    class NearerAnotherSkills(TwoModes):
        """Among all modes the up-high exploration reads as a mode of skill 1 (2); judged
        against skill 0's own modes, as graph traversal judges it, it is mode 0."""

        num_modes = 3
        modes = [*TwoModes.modes, {"id": 2, "kind": "failure", "skills": [1]}]

        def classify(self, feature):
            return Verdict(2 if feature[0] == 0.0 else 1)

        def judge(self, skill, feature, features=None, detector="exploration"):
            assert skill == 0
            return True, False, Verdict(int(feature[0]))

    rows = mode_detection(NearerAnotherSkills(), train, [0, 1, 0, 1, 0, 1], held)
    assert [(r["detection_rate"], r["detection_rate_all_modes"]) for r in rows[:2]] == [
        (1.0, 0.0),
        (1.0, 1.0),
    ]
    assert rows[2]["detection_rate"] is None  # no held-out exploration expected there

    class NovelByTheElectrodes(TwoModes):
        """The table's exploration matches no mode on all its features; on the world contact
        (``replay.exploration_features``) it is mode 1, as the replay reads it."""

        def judge(self, skill, feature, features=None, detector="exploration"):
            if feature[0] == 1.0 and features is None:
                return False, False, Verdict(None)
            return True, False, self.classify(feature)

    rows = mode_detection(NovelByTheElectrodes(), train, [0, 1, 0, 1, 0, 1], held)
    assert [r["detection_rate"] for r in rows] == [1.0, 1.0]


def test_outcome_rate_counts_a_sibling_failure_mode_as_the_failure_it_is():
    """A failure state split over two failure modes of one skill: a held-out exploration read
    in the sibling mode, or as novel, misses the expected mode but not the failure."""
    import numpy as np

    from manigraph.pipeline.learn import ExplorationSet
    from manigraph.policies.evaluation import mode_detection

    def explorations(values, states) -> ExplorationSet:
        # One single-window exploration per execution, all after skill 0; its value is the
        # mode the detector reads it as (-1: novel).
        n = len(values)
        return ExplorationSet(
            np.array(values, float)[:, None], np.zeros(n, int), np.zeros(n, bool),
            np.arange(n), np.arange(n), states,
        )  # fmt: skip

    class Verdict:
        def __init__(self, mode):
            self.mode, self.novel = mode, mode is None

    class SplitFailure:  # skill 0 succeeds in mode 0 and fails in modes 1 and 2
        num_modes = 3
        modes = [
            {"id": 0, "kind": "success", "skills": [0]},
            {"id": 1, "kind": "failure", "skills": [0]},
            {"id": 2, "kind": "failure", "skills": [0]},
        ]

        def success_mode(self, skill):
            return 0

        def classify(self, feature):
            return Verdict(None if feature[0] < 0 else int(feature[0]))

        def judge(self, skill, feature, features=None, detector="exploration"):
            v = self.classify(feature)
            return v.mode == 0, v.mode not in (None, 0), v

    ok, missed = ["ok"] * 3, ["missed"] * 4
    train = explorations([0, 0, 0, 1, 1, 1, 2], ok + missed)
    # Held out: one success read as a failure; the misses read in the sibling mode and novel.
    held = explorations([0, 1, 2, 2, -1], ok[:2] + missed[:3])
    rows = mode_detection(SplitFailure(), train, [0, 0, 0, 1, 1, 1, 2], held)
    assert [(r["detection_rate"], r["outcome_rate"], r["explorations"]) for r in rows] == [
        (0.5, 0.5, 2),
        (0.0, 1.0, 3),
        (None, None, 0),
    ]


def test_exploration_state_names_the_contact_at_rest_and_what_the_movements_reached():
    from manigraph.pipeline.learn import EXPLORATION_HOLD, exploration_state

    rest = 20
    on_surface = {"surface_contact": True, "groove_entry": False, "over_groove": False}
    slid_in = {**on_surface, "over_groove": True}
    at_rest = [on_surface] * rest
    assert exploration_state(at_rest + [on_surface] * 50, rest) == "surface_contact"
    reached = at_rest + [on_surface] * 5 + [slid_in] * EXPLORATION_HOLD
    assert exploration_state(reached, rest) == "surface_contact then over_groove"
    # Only the first change names it: sliding further in, to groove_entry's depth, is the same.
    deeper = reached + [{**slid_in, "groove_entry": True}] * EXPLORATION_HOLD
    assert exploration_state(deeper, rest) == "surface_contact then over_groove"
    # Held for less than EXPLORATION_HOLD frames, or flickering, a flag is not reached ...
    flicker = [slid_in if k % 2 else on_surface for k in range(4 * EXPLORATION_HOLD)]
    assert exploration_state(at_rest + flicker, rest) == "surface_contact"
    # ... and one frame without contact at rest does not change the state at rest.
    lost = {**on_surface, "surface_contact": False}
    assert exploration_state([lost] + at_rest[1:] + [on_surface] * 30, rest) == "surface_contact"
    free = {"surface_contact": False, "groove_entry": False, "over_groove": False}
    assert exploration_state([free] * 40, rest) == "free"
    with pytest.raises(ValueError, match="without frames"):
        exploration_state([], rest)


def test_the_recovery_learner_is_a_run_option(tiny_peg_run, tmp_path):
    from dataclasses import replace

    out = tiny_peg_run.out
    with pytest.raises(RunFolderError, match="options"):
        Run(out, "peg", replace(tiny_peg_run.options, algo="sac"), show=False)
    with pytest.raises(ValueError, match="algo"):
        Run(tmp_path / "bad", "peg", replace(tiny_peg_run.options, algo="dqn"), show=False)
    # A folder written before the learner was an option trained PPO, and still resumes.
    old = tmp_path / "old"
    Run(old, "peg", tiny_peg_run.options, show=False)
    manifest = json.loads((old / "run.json").read_text())
    del manifest["options"]["algo"]
    (old / "run.json").write_text(json.dumps(manifest))
    Run(old, "peg", tiny_peg_run.options, show=False)


def test_sac_trains_a_recovery_policy_against_the_oracle(tiny_peg_run, tmp_path):
    import tempfile

    import numpy as np

    from manigraph.policies.training import load_policy, make_env, train

    graph = tiny_peg_run.path("graph.json")
    before = set(Path(tempfile.gettempdir()).glob("SB3-*"))
    # Past SAC's 500 warm-up steps, so that gradient steps run too.
    model = train(tiny_peg_run.config, graph, tmp_path / "rl", 700, algo="sac", show=False)
    assert model.num_timesteps >= 700 and model._n_updates > 0
    # Training leaves nothing behind outside its run folder (SB3's default logger would).
    assert set(Path(tempfile.gettempdir()).glob("SB3-*")) == before
    policy = load_policy(tmp_path / "rl" / "model.zip", "sac")
    env = make_env(tiny_peg_run.config, graph)
    try:
        obs, _ = env.reset(seed=0)
        action = policy(obs)
        assert action.shape == env.action_space.shape and np.all(np.isfinite(action))
    finally:
        env.close()


def test_training_cut_short_resumes_from_its_last_save(tiny_peg_run, tmp_path, monkeypatch):
    """Training saves its state between updates every 20th of the run (``last.zip``, SAC's
    replay buffer beside it, the progress log as it goes): a run cut short, here by an error
    at step 40 of 60, resumes from its last save and keeps what it had collected."""
    import pickle
    import shutil

    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    from manigraph.policies import training

    class CutShort(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps >= 40:
                raise RuntimeError("cut short")
            return True

    graph, rl = tiny_peg_run.path("graph.json"), tmp_path / "rl"
    keep_best = training._KeepBest
    monkeypatch.setattr(training, "_KeepBest", lambda *args: CutShort())
    with pytest.raises(RuntimeError, match="cut short"):
        training.train(tiny_peg_run.config, graph, rl, 60, algo="sac", show=False)
    monkeypatch.setattr(training, "_KeepBest", keep_best)
    assert training.progress_every(60) == 3
    assert SAC.load(rl / "last.zip").num_timesteps == 39  # saved at 3, 6, ..., 39
    assert pickle.loads((rl / "replay_buffer.pkl").read_bytes()).size() == 39
    assert json.loads((rl / "progress.json").read_text())[-1]["timesteps"] == 39
    cut = training.training_seconds(rl)
    assert cut > 0
    # A replay buffer that is not one is named, and left as it was.
    junk = tmp_path / "junk"
    shutil.copytree(rl, junk)
    (junk / "replay_buffer.pkl").write_bytes(b"not a buffer")
    with pytest.raises(training.PolicyFileError, match=r"replay_buffer\.pkl: not a replay buf"):
        training.train(tiny_peg_run.config, graph, junk, 60, algo="sac", show=False)
    assert (junk / "replay_buffer.pkl").read_bytes() == b"not a buffer"
    training.train(tiny_peg_run.config, graph, rl, 60, algo="sac", show=False)
    assert SAC.load(rl / "last.zip").num_timesteps == 60
    # The transitions of both parts, not only the 21 after the resume.
    assert pickle.loads((rl / "replay_buffer.pkl").read_bytes()).size() == 60
    steps = [row["timesteps"] for row in json.loads((rl / "progress.json").read_text())]
    assert steps == sorted(set(steps)) and steps[0] == 3 and steps[-1] == 60
    # Its time counts both parts: the resumed log counts on from the save at 39.
    assert training.training_seconds(rl) > cut
    assert training.training_seconds(tmp_path / "no such run") == 0.0


def test_a_policy_file_that_is_not_one_is_a_typed_error(tiny_peg_run, tmp_path):
    import zipfile

    from manigraph import ManigraphError
    from manigraph.policies.training import PolicyFileError, load_policy, train

    rl = tmp_path / "rl"
    rl.mkdir()
    junk = rl / "last.zip"
    junk.write_bytes(b"not a policy")
    # Training resumes from last.zip: the file is named, and left as it was.
    with pytest.raises(PolicyFileError, match=r"last\.zip: not a PPO policy for this env"):
        train(tiny_peg_run.config, tiny_peg_run.path("graph.json"), rl, 256, show=False)
    assert junk.read_bytes() == b"not a policy"
    # A zip that holds no policy (SB3 fails an assertion on it), and an empty file.
    other = tmp_path / "other.zip"
    with zipfile.ZipFile(other, "w") as z:
        z.writestr("notes.txt", "no policy here")
    (tmp_path / "empty.zip").write_bytes(b"")
    for bad in (other, tmp_path / "empty.zip"):
        with pytest.raises(PolicyFileError, match=rf"{bad.name}: not a PPO policy file") as e:
            load_policy(bad)
        assert isinstance(e.value, ManigraphError)


def test_the_grasp_trains_corrective_retries_and_keeps_the_best(tmp_path):
    """The grasp's recovery kind is the retry: training runs on GraspRetry-v0 (environments
    stepped one by one: a retry's frames are as long as its skill), scores the policy on
    selection episodes at the end and keeps it; the policy acts on retry observations."""
    import numpy as np

    from manigraph.envs.oracle_env import bundled_graph_path
    from manigraph.envs.tasks import TaskConfig, make_task
    from manigraph.policies.training import load_policy, make_env, train

    cfg = TaskConfig("grasp")
    assert make_task(cfg).recovery_kind == "retry"
    graph = bundled_graph_path(cfg)
    model = train(cfg, graph, tmp_path / "rl", 8, algo="sac", show=False)
    assert model.num_timesteps >= 8
    best = json.loads((tmp_path / "rl" / "best.json").read_text())
    assert best["of"] == 5 and 0 <= best["score"] <= 5
    # The policy file records where its training episodes started: at the pinch's failure
    # (the off-centre cylinder), at least at the first reset of each environment.
    policy = load_policy(tmp_path / "rl" / "model.zip", "sac")
    starts = policy.model.failure_starts
    assert set(starts) == {"1"} and starts["1"] >= 1 and policy.trained_skills == {1}
    env = make_env(cfg, graph, "retry")
    try:
        obs, _ = env.reset(seed=3)
        action = policy(obs)
        assert action.shape == env.action_space.shape and np.all(np.abs(action) <= 1)
        assert env.spec.id == "manigraph/GraspRetry-v0"
    finally:
        env.close()


def test_a_policy_recovers_the_skills_a_share_of_its_training_started_at():
    """``trained_skills`` reads the failure starts a policy file records: a skill met in
    fewer than ``MIN_START_SHARE`` of its training episodes is not one it recovers; a file
    saved before they were kept recovers every skill (None), as it did then; counts that are
    not numbers per skill are a PolicyFileError."""
    from types import SimpleNamespace

    from manigraph.policies.training import MIN_START_SHARE, PolicyFileError, trained_skills

    assert MIN_START_SHARE == 0.05
    assert trained_skills(SimpleNamespace(failure_starts={"1": 91, "3": 4, "2": 5})) == {1, 2}
    assert trained_skills(SimpleNamespace(failure_starts={})) == frozenset()
    assert trained_skills(SimpleNamespace()) is None
    for bad in ({"pinch": 3}, [1, 2], {"1": None}):
        with pytest.raises(PolicyFileError, match="not episodes per skill"):
            trained_skills(SimpleNamespace(failure_starts=bad))


def test_a_strict_probe_phase_trains_on_from_the_chosen_policy(tmp_path, monkeypatch):
    """With ``strict_probe_timesteps`` the chosen policy trains on in ``strict/`` with the probe
    judged by the exploration detector (its environments and its judge); its best becomes
    ``model.zip``; training again resumes both phases and changes nothing."""
    import numpy as np
    from stable_baselines3 import PPO

    from manigraph.envs.oracle_env import bundled_graph_path
    from manigraph.envs.tasks import TaskConfig
    from manigraph.policies import training

    monkeypatch.setattr(training, "SELECTION_EPISODES", 1)
    oracles = []
    make_env = training.make_env

    def recording(task, graph, kind="recovery", oracle=None):
        oracles.append(oracle)
        return make_env(task, graph, kind, oracle)

    monkeypatch.setattr(training, "make_env", recording)
    config = tmp_path / "ppo.toml"
    config.write_text(
        '["manigraph/UnscrewRetry-v0"]\nn_envs = 1\nn_steps = 2\nbatch_size = 2\n'
        "n_epochs = 1\nnet_arch = [8]\nstrict_probe_timesteps = 2\n"
    )
    cfg, out = TaskConfig("unscrew"), tmp_path / "rl"
    graph = bundled_graph_path(cfg)
    model = training.train(cfg, graph, out, 2, config=config, show=False)
    strict = out / training.STRICT_DIR
    assert oracles == [None, None, training.STRICT_PROBE, training.STRICT_PROBE]

    def weights(path):
        return [p.detach().numpy() for p in PPO.load(path, device="cpu").policy.parameters()]

    # The strict phase started from the first phase's choice and chose by the strict oracle.
    for a, b in zip(weights(out / "best.zip"), weights(strict / "start.zip"), strict=True):
        np.testing.assert_array_equal(a, b)
    # The failure starts it trained on add up over the phases.
    start = sum(PPO.load(strict / "start.zip", device="cpu").failure_starts.values())
    chosen = sum(PPO.load(strict / "model.zip", device="cpu").failure_starts.values())
    assert 1 <= start < chosen
    assert json.loads((strict / "best.json").read_text())["of"] == 1
    assert model.num_timesteps >= 2
    for a, b in zip(weights(strict / "model.zip"), weights(out / "model.zip"), strict=True):
        np.testing.assert_array_equal(a, b)
    lasts = [(out / "last.zip").stat().st_mtime_ns, (strict / "last.zip").stat().st_mtime_ns]
    oracles.clear()
    again = training.train(cfg, graph, out, 2, config=config, show=False)
    assert oracles == [None, None, training.STRICT_PROBE, training.STRICT_PROBE]
    assert [
        (out / "last.zip").stat().st_mtime_ns,
        (strict / "last.zip").stat().st_mtime_ns,
    ] == lasts
    for a, b in zip(weights(strict / "model.zip"), weights(out / "model.zip"), strict=True):
        np.testing.assert_array_equal(a, b)
    assert again.num_timesteps == model.num_timesteps


def _resume_without(key: str, cases, options, tmp_path) -> None:
    """Writes a folder per task, drops ``key`` from its manifest as a folder from before it
    was recorded, and resumes it: refused with the ``match`` given (or None: resumed)."""
    for task, match in cases:
        out = tmp_path / task
        Run(out, task, options, show=False)
        manifest = json.loads((out / "run.json").read_text())
        del manifest[key]
        (out / "run.json").write_text(json.dumps(manifest))
        if match is not None:
            with pytest.raises(RunFolderError, match=match):
                Run(out, task, options, show=False)
        else:
            Run(out, task, options, show=False)


def test_a_run_folder_records_its_failure_case(tiny_peg_run, tmp_path):
    """The failure case is part of a run folder's manifest: a grasp folder from before it was
    recorded ran under `slip` (the grasp's first case then) and is refused now that
    `off_centre` is; a peg folder from then resumes (its case is unchanged)."""
    assert json.loads((tiny_peg_run.path("run.json")).read_text())["failure_case"] == "miss_groove"
    cases = (("peg", None), ("grasp", "failure_case = 'slip'"))
    _resume_without("failure_case", cases, tiny_peg_run.options, tmp_path)


def test_a_run_folder_records_how_its_recovery_acts(tiny_peg_run, tmp_path):
    """A policy trained in 2 mm steps does not drive corrective retries: an unscrew folder
    from before the recovery kind was recorded moved in steps and is refused now that
    unscrewing retries; peg and grasp folders from then resume (their kinds are unchanged)."""
    assert json.loads((tiny_peg_run.path("run.json")).read_text())["recovery_kind"] == "recovery"
    cases = (("peg", None), ("grasp", None), ("unscrew", "recovery_kind = 'recovery'"))
    _resume_without("recovery_kind", cases, tiny_peg_run.options, tmp_path)
