"""BOCPD against the NumPy reference, and its behaviour on signals with known changepoints."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import manigraph as mg

from bocpd_reference import (
    exact_posterior,
    niw_log_predictive,
    normal_gamma_log_predictive,
)
from conftest import piecewise


def niw_reference(prior: mg.NiwPrior, data: np.ndarray, hazard: float) -> np.ndarray:
    def lp(window, x):
        return niw_log_predictive(window, x, prior.mean, prior.kappa, prior.dof, prior.scale)

    return exact_posterior(data, lp, hazard)


@pytest.mark.parametrize("d", [1, 3])
def test_exact_posterior_matches_numpy_reference(d):
    data, _ = piecewise(d, [25, 20], 2.0, 0.5, seed=d)
    scale = np.eye(d) * 0.8 + 0.1
    prior = mg.NiwPrior(mean=np.full(d, 0.2), kappa=0.5, dof=d + 2.5, scale=scale)
    det = mg.Bocpd(prior, hazard=0.02)
    ours = det.run_length_posterior(data)
    ref = niw_reference(prior, data, 0.02)
    np.testing.assert_allclose(ours, ref, atol=1e-10, rtol=1e-8)


def test_diagonal_model_matches_numpy_reference():
    d = 3
    data, _ = piecewise(d, [20, 20], 2.0, 0.5, seed=4)
    prior = mg.NormalGammaPrior(
        mean=np.zeros(d), kappa=0.3, alpha=2.0, beta=np.array([0.5, 1.0, 2.0])
    )
    ours = mg.Bocpd(prior, hazard=0.05).run_length_posterior(data)

    def lp(window, x):
        return normal_gamma_log_predictive(
            window, x, prior.mean, prior.kappa, prior.alpha, prior.beta
        )

    np.testing.assert_allclose(ours, exact_posterior(data, lp, 0.05), atol=1e-10, rtol=1e-8)


def test_posterior_layout_and_convention():
    data, _ = piecewise(2, [15, 15], 3.0, 0.3, seed=1)
    post = mg.Bocpd(mg.NiwPrior.default(2)).run_length_posterior(data)
    T = data.shape[0]
    assert post.shape == (T, T)
    assert post[0, 0] == 1.0  # r_1 = 0: the first frame starts the first segment
    for t in range(T):
        assert np.isclose(post[t].sum(), 1.0)
        assert np.all(post[t, t + 1 :] == 0.0)


def test_changepoint_probability_is_the_confirmed_peak_of_the_posterior():
    data, _ = piecewise(3, [40, 40], 2.0, 0.3, seed=2)
    det = mg.Bocpd(mg.NiwPrior.default(3), exact=True, lag=4)
    seg = det.run(data)
    post = det.run_length_posterior(data)
    T = data.shape[0]
    for s in range(1, T - 4):
        peak = max(post[t, t - s] for t in range(s + 4, T))
        assert seg.changepoint_probability[s] == pytest.approx(peak, abs=1e-12)
    for s in range(T - 4, T):
        assert seg.changepoint_probability[s] == pytest.approx(post[T - 1, T - 1 - s], abs=1e-12)
    assert seg.changepoint_probability[0] == 1.0
    np.testing.assert_array_equal(seg.map_run_length, post.argmax(axis=1))


def test_online_update_matches_run():
    data, truth = piecewise(4, [60, 60], 2.0, 0.3, seed=3)
    det = mg.Bocpd(mg.NiwPrior.default(4))
    steps = [det.update(x) for x in data]
    seg = mg.Bocpd(mg.NiwPrior.default(4)).run(data)
    assert [s.map_run_length for s in steps] == list(seg.map_run_length)
    online = [s.changepoint for s in steps if s.changepoint is not None]
    assert online == list(seg.changepoints)
    assert steps[10].frame == 10 - det.lag
    assert steps[0].frame is None
    assert abs(online[0] - truth[0]) <= 5
    det.reset()
    assert det.time == 0


@pytest.mark.parametrize("d", [1, 6, 26, 50])
def test_pruned_finds_the_same_changepoints_as_exact(d):
    data, truth = piecewise(d, [80, 60, 90, 70], 1.5 if d > 1 else 3.0, 0.3, seed=10 + d)
    prior = mg.NiwPrior.default(d)
    exact = mg.Bocpd(prior, exact=True).run(data)
    pruned = mg.Bocpd(prior).run(data)
    capped = mg.Bocpd(prior, prune_below=0.0, max_run_lengths=50).run(data)
    assert list(pruned.changepoints) == list(exact.changepoints)
    assert list(capped.changepoints) == list(exact.changepoints)
    assert len(exact.changepoints) == len(truth)
    assert all(abs(c - t) <= 5 for c, t in zip(exact.changepoints, truth, strict=True))
    # Univariate posteriors stay diffuse; in several dimensions pruning keeps a handful.
    assert pruned.mean_run_lengths < exact.mean_run_lengths / (2 if d == 1 else 10)
    assert pruned.discarded_mass < 1e-4


def test_default_prior_at_d50_detects_mean_changes_without_false_positives():
    prior = mg.NiwPrior.default(50)
    stationary, _ = piecewise(50, [1000], 0.0, 0.3, seed=5)
    assert len(mg.Bocpd(prior).run(stationary).changepoints) == 0
    data, truth = piecewise(50, [150, 100, 200, 120], 0.3, 0.3, seed=6)
    found = mg.Bocpd(prior).run(data).changepoints
    assert len(found) == len(truth)
    assert all(abs(c - t) <= 5 for c, t in zip(found, truth, strict=True))


def test_extreme_spike_does_not_produce_nan():
    data, _ = piecewise(50, [300], 0.0, 1.0, seed=7)
    data[150] += 100.0  # a 100-sigma spike on all 50 channels
    det = mg.Bocpd(mg.NiwPrior.default(50))
    seg = det.run(data)
    assert np.all(np.isfinite(seg.changepoint_probability))
    post = det.run_length_posterior(data)
    assert np.all(np.isfinite(post))
    np.testing.assert_allclose(post.sum(axis=1), 1.0, atol=1e-9)


def test_map_rule_and_min_separation():
    data, truth = piecewise(6, [80, 80, 80], 1.5, 0.3, seed=8)
    seg = mg.Bocpd(mg.NiwPrior.default(6), rule="map").run(data)
    assert len(seg.changepoints) == 2
    assert all(abs(c - t) <= 5 for c, t in zip(seg.changepoints, truth, strict=True))
    sparse = mg.Bocpd(mg.NiwPrior.default(6), min_separation=100).run(data)
    assert len(sparse.changepoints) == 1


def test_segments_cover_the_series():
    data, _ = piecewise(2, [30, 30, 30], 3.0, 0.2, seed=9)
    seg = mg.Bocpd(mg.NiwPrior.default(2)).run(data)
    segments = seg.segments()
    assert segments[0][0] == 0 and segments[-1][1] == len(data)
    assert all(a[1] == b[0] for a, b in zip(segments, segments[1:], strict=False))
    assert len(seg) == len(segments)


def test_gil_is_released_during_run():
    # Long enough (tens of ms) that a loaded CI machine still ticks often while it runs.
    data, _ = piecewise(26, [16000], 0.0, 0.3, seed=11)
    det = mg.Bocpd(mg.NiwPrior.default(26), exact=False)
    done = threading.Event()
    ticks = 0

    def work():
        det.run(data)
        done.set()

    start = time.perf_counter()
    thread = threading.Thread(target=work)
    thread.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0)
    thread.join()
    elapsed = time.perf_counter() - start
    # With the GIL held for the whole run, this loop would hardly tick at all.
    assert ticks > 50 or elapsed < 0.01


@settings(max_examples=25, deadline=None)
@given(
    d=st.integers(1, 6),
    lengths=st.lists(st.integers(5, 40), min_size=1, max_size=3),
    seed=st.integers(0, 10_000),
)
def test_rows_sum_to_one_and_pruning_agrees(d, lengths, seed):
    data, _ = piecewise(d, lengths, 2.0, 0.4, seed)
    prior = mg.NiwPrior.default(d)
    post = mg.Bocpd(prior).run_length_posterior(data)
    np.testing.assert_allclose(post.sum(axis=1), 1.0, atol=1e-9)
    exact = mg.Bocpd(prior, exact=True).run(data)
    pruned = mg.Bocpd(prior).run(data)
    assert list(exact.changepoints) == list(pruned.changepoints)
