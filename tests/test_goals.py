"""Goal detection (001 §4.2, METHODS §6): samples cut at changepoints, ST-HMP / HMP detectors,
the cross-validation protocol, on synthetic tactile arrays and on simulated peg demonstrations."""

import numpy as np
import pytest

import manigraph as mg
from manigraph.goals import WINDOW, GoalDetector, GoalSamples, cross_validate, goal_samples


def _pressing_demo(seed: int, t: int = 200, events=(60, 120, 170)):
    """A 7 x 3 'electrode' array and a 22 x 3 'vibration' array: a contact that presses a new
    patch of the array at each event, with a burst of vibration at the event."""
    rng = np.random.default_rng(seed)
    el = 0.05 * rng.standard_normal((t, 7, 3))
    vib = 0.05 * rng.standard_normal((t, 22, 3))
    level = np.zeros((7, 3))
    for k, e in enumerate(events):
        e = e + int(rng.integers(-3, 4))
        level = level.copy()
        level[2 * k : 2 * k + 3, :] += 1.0
        el[e:] += level
        vib[e : e + 4] += 2.0 * rng.standard_normal((min(4, t - e), 22, 3))
    return [el, vib], list(events)


def _synthetic_samples(n: int = 10) -> GoalSamples:
    demos, cps, prims = [], [], []
    for s in range(n):
        arrays, events = _pressing_demo(s)
        demos.append(arrays)
        cps.append([10, *events])
        prims.append([-1, 0, 1, 2])
    return goal_samples(demos, cps, prims, seed=0)


def test_samples_follow_the_protocol():
    s = _synthetic_samples(4)
    # every changepoint but the first gives one positive and one negative window
    assert len(s) == 4 * 3 * 2 and s.label.sum() == 12
    assert [a.shape[1:] for a in s.arrays] == [(WINDOW, 7, 3), (WINDOW, 22, 3)]
    pos, neg = s.label == 1, s.label == 0
    assert np.all(s.start[pos] == s.changepoint[pos] - WINDOW // 2)  # centred on it
    assert np.all(s.start[neg] + WINDOW <= s.changepoint[neg] - WINDOW // 2)  # wholly before
    assert set(s.primitive) == {0, 1, 2}
    again = _synthetic_samples(4)
    assert np.array_equal(again.start, s.start)  # seeded


def test_detector_learns_the_events_and_beats_nothing_by_chance():
    samples = _synthetic_samples(10)
    for features in ("st-hmp", "hmp"):
        cv = cross_validate(samples, features, folds=5, n_atoms=20, dictionary_patches=2000)
        assert cv.accuracy >= 0.9, (features, cv)
        assert set(cv.by_primitive) == {0, 1, 2} and len(cv.fold_accuracy) == 5
    # Shuffled labels carry no event: the same protocol must then fail.
    rng = np.random.default_rng(1)
    shuffled = samples.subset(np.arange(len(samples)))
    shuffled.label = rng.permutation(shuffled.label)
    cv = cross_validate(shuffled, "st-hmp", folds=5, n_atoms=20, dictionary_patches=2000)
    assert cv.accuracy < 0.75


def test_per_primitive_detectors_and_determinism():
    samples = _synthetic_samples(10)
    kw = dict(folds=5, n_atoms=20, dictionary_patches=2000)
    per = cross_validate(samples, "st-hmp", per_primitive=True, **kw)
    assert per.per_primitive and set(per.by_primitive) == {0, 1, 2}
    assert per.accuracy >= 0.9
    a = GoalDetector(n_atoms=20, dictionary_patches=2000, seed=3).fit(samples.arrays, samples.label)
    b = GoalDetector(n_atoms=20, dictionary_patches=2000, seed=3).fit(samples.arrays, samples.label)
    np.testing.assert_array_equal(
        a.decision_function(samples.arrays), b.decision_function(samples.arrays)
    )
    x = a.transform(samples.arrays)
    assert x.shape == (len(samples), 2 * 14 * 15 * 20 * 2)  # two arrays of ST-HMP features
    one = [arr[samples.label == 1][0] for arr in samples.arrays]
    assert a.detects(one)


def test_bad_input_is_named():
    samples = _synthetic_samples(3)
    det = GoalDetector(n_atoms=20, dictionary_patches=2000)
    with pytest.raises(mg.InvalidParameterError, match="not fitted"):
        det.predict(samples.arrays)
    with pytest.raises(mg.InvalidParameterError, match="positive and negative"):
        det.fit(samples.arrays, np.ones(len(samples)))
    with pytest.raises(mg.ShapeError, match="labels"):
        det.fit(samples.arrays, samples.label[:-1])
    det.fit(samples.arrays, samples.label)
    bad = [a.copy() for a in samples.arrays]
    bad[1][2, 5, 3, 1] = np.nan
    with pytest.raises(
        mg.NonFiniteError, match=r"arrays\[1\].*sample 2, frame 5, element \(3, 1\)"
    ):
        det.predict(bad)
    with pytest.raises(mg.ShapeError, match="fitted on"):
        det.predict([samples.arrays[0], samples.arrays[0]])
    with pytest.raises(mg.ShapeError, match="expected"):
        det.predict([a[0] for a in samples.arrays])
    with pytest.raises(mg.InvalidParameterError, match="features"):
        GoalDetector("sift")
    arrays, events = _pressing_demo(0)
    with pytest.raises(mg.InvalidParameterError, match="increasing"):
        goal_samples([arrays], [[120, 60]])
    with pytest.raises(mg.InvalidParameterError, match="increasing"):
        goal_samples([arrays], [[60, 900]])
    with pytest.raises(mg.ShapeError, match="primitives"):
        goal_samples([arrays], [events], [[0]])
    with pytest.raises(mg.EmptyInputError, match="no samples"):
        goal_samples([arrays], [[60]])
    with pytest.raises(mg.ShapeError, match="frames"):
        goal_samples([[arrays[0], arrays[1][:50]]], [events])
    nan = [arrays[0].copy(), arrays[1]]
    nan[0][7, 1, 2] = np.inf
    with pytest.raises(mg.NonFiniteError, match=r"demonstrations\[0\]\[0\].*frame 7"):
        goal_samples([nan], [events])
    with pytest.raises(mg.EmptyInputError, match="folds"):
        cross_validate(samples.subset(np.arange(4)), folds=5)


def test_simulated_peg_events_are_detected(tiny_peg_run):
    """On the simulated straight-groove peg: windows at the BOCPD changepoints (not at the
    ground-truth events) are told from the windows before them."""
    from manigraph.pipeline.learn import goal_samples_from, record_demonstrations

    run = tiny_peg_run
    recs = run.demonstrations() + record_demonstrations(run.config, 5, seed=100, show=False)
    from manigraph.segmentation import SegmentationConfig, segment

    cps = [segment(r.signals(), SegmentationConfig()).changepoints for r in recs]
    from manigraph.pipeline.learn import skill_graph_from

    graph, _ = skill_graph_from(recs, cps, run.task)
    with pytest.raises(mg.ShapeError, match="other data"):
        goal_samples_from(recs, cps, run.skill_graph())  # learned from 3 of these 8 demos
    samples = goal_samples_from(recs, cps, graph)
    assert len(samples) >= 30 and [a.shape[2:] for a in samples.arrays] == [(7, 3)] * 3 + [(22, 3)]
    cv = cross_validate(samples, "st-hmp", folds=4, n_atoms=50, dictionary_patches=4000)
    assert cv.accuracy >= 0.85, cv


def test_stream_fires_after_the_event_not_before():
    """Online: frame by frame, the detector fires within a window after an event, and not in
    the quiet stretch before the first one."""
    from manigraph.goals import GoalStream

    samples = _synthetic_samples(10)
    det = GoalDetector(n_atoms=20, dictionary_patches=2000).fit(samples.arrays, samples.label)
    arrays, events = _pressing_demo(99)
    stream = GoalStream(det)
    fired = [stream.feed([a[t] for a in arrays]) for t in range(arrays[0].shape[0])]
    assert not any(fired[: events[0] - 12])
    for e in events:
        assert any(fired[e - 3 : e + WINDOW]), e
    with pytest.raises(mg.InvalidParameterError, match="window"):
        GoalStream(det, window=1)


def test_skill_execution_with_tactile_goal_detectors(tiny_peg_run):
    """001's execution: each skill ends when its tactile goal detector fires; in the
    demonstrated world the replayed graph still inserts the peg."""
    from manigraph.envs.episodes import Episode
    from manigraph.envs.tasks import NOMINAL
    from manigraph.pipeline.learn import goal_detectors_from
    from manigraph.policies.evaluation import policy_replay

    run = tiny_peg_run
    cps = [np.asarray(c, dtype=int) for c in run.segmentation()["changepoints"]]
    detectors = goal_detectors_from(run.demonstrations(), cps, run.skill_graph())
    assert detectors and set(detectors) <= {p.skill for p in run.plan()}
    ep = Episode(run.config, NOMINAL, seed=4242)
    try:
        replay = policy_replay("retry_tactile", run.plan(), run.graph(), goal_detectors=detectors)
        result, _ = replay.run(ep)
    finally:
        ep.close()
    assert result.success
    tactile = [r for r in result.runs if r.skill in detectors]
    assert tactile and any(r.goal_detected for r in tactile)
    with pytest.raises(ValueError, match="goal detectors"):
        policy_replay("retry_tactile", run.plan(), run.graph())
