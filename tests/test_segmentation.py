"""Multimodal segmentation: configs, per-modality priors, event scores and the bundled demo."""

from __future__ import annotations

import numpy as np
import pytest

import manigraph as mg
from manigraph.io import bundled_demonstration, load_demonstration, save_demonstration
from manigraph.segmentation import (
    MODALITIES,
    SegmentationConfig,
    build_prior,
    joint_signal,
    noise_variance,
    score_events,
    segment,
)
from manigraph.synthetic import grasp_demonstration


def test_bundled_demo_is_the_seeded_generator_output():
    bundled = bundled_demonstration()
    fresh = grasp_demonstration(seed=0)
    assert bundled.events == fresh.events
    for name in MODALITIES:
        # Up to the last bit: numpy's vectorised float kernels round differently between
        # releases (numpy 2.4.6 differs from the one that wrote the file by up to 3e-16 in 2%
        # of the pose's values); bit-identical reruns are the next test's.
        np.testing.assert_allclose(
            bundled.signals[name], fresh.signals[name], rtol=1e-12, atol=1e-12
        )


def test_generator_is_deterministic_and_seed_dependent():
    a, b, c = grasp_demonstration(3), grasp_demonstration(3), grasp_demonstration(4)
    np.testing.assert_array_equal(a.signals["ft"], b.signals["ft"])
    assert a.events != c.events or not np.array_equal(a.signals["ft"], c.signals["ft"])


def test_joint_segmentation_finds_contact_events_without_false_positives():
    demo = bundled_demonstration()
    result = segment(demo.signals)
    score = score_events(result.changepoints, demo.events)
    found = {e.name for e in score.events if e.detected}
    assert {"contact", "lift_off", "touch_down", "release"} <= found
    assert score.false_positives == 0


def test_per_modality_standardisation_and_prior_blocks():
    demo = bundled_demonstration()
    config = SegmentationConfig().with_modalities(["ft", "electrodes"])
    signal, columns = joint_signal(demo.signals, config)
    assert signal.shape == (demo.num_frames, 6 + 19)
    assert columns == {"ft": slice(0, 6), "electrodes": slice(6, 25)}
    np.testing.assert_allclose(signal.mean(axis=0), 0.0, atol=1e-9)
    prior = build_prior(config, columns, signal)
    scale = prior.scale
    assert np.count_nonzero(scale - np.diag(np.diag(scale))) == 0
    np.testing.assert_allclose(
        np.diag(scale)[6:], noise_variance(signal[:, 6:]) * (prior.dof - 25 - 1)
    )


def test_fixed_variances_and_the_diagonal_model():
    config = SegmentationConfig.from_mapping(
        {
            "model": "diagonal",
            "modalities": {"ft": {"variance": 0.2, "mean": 0.5}},
        }
    )
    demo = bundled_demonstration()
    signal, columns = joint_signal(demo.signals, config)
    prior = build_prior(config, columns, signal)
    assert isinstance(prior, mg.NormalGammaPrior)
    np.testing.assert_allclose(prior.beta, 0.2 * (prior.alpha - 1))
    np.testing.assert_allclose(prior.mean, 0.5)
    assert len(segment(demo.signals, config).changepoints) >= 1


def test_config_rejects_unknown_keys_and_bad_values(tmp_path):
    with pytest.raises(mg.ConfigError, match="unknown key"):
        SegmentationConfig.from_mapping({"hazrd": 0.1})
    with pytest.raises(mg.ConfigError, match="unknown modality"):
        SegmentationConfig.from_mapping({"modalities": {"smell": {}}})
    with pytest.raises(mg.ConfigError, match=r"modalities.ft: unknown key"):
        SegmentationConfig.from_mapping({"modalities": {"ft": {"sigma": 1}}})
    with pytest.raises(mg.ConfigError, match="hazard"):
        SegmentationConfig.from_mapping({"hazard": 2.0})
    with pytest.raises(mg.ConfigError, match="variance"):
        SegmentationConfig.from_mapping({"modalities": {"ft": {"variance": -1}}})
    with pytest.raises(mg.ConfigError, match="model"):
        SegmentationConfig.from_mapping({"model": "gp"})
    bad = tmp_path / "bad.toml"
    bad.write_text("hazard = = 3")
    with pytest.raises(mg.ConfigError, match="not valid TOML"):
        SegmentationConfig.from_toml(bad)
    with pytest.raises(mg.ConfigError, match="no such config"):
        SegmentationConfig.from_toml(tmp_path / "missing.toml")
    with pytest.raises(mg.ConfigError, match="not in the signals"):
        segment({"ft": np.zeros((10, 6))})


def test_repository_configs_parse():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "configs"
    default = SegmentationConfig.from_toml(root / "segmentation.toml")
    assert default == SegmentationConfig()
    paper = SegmentationConfig.from_toml(root / "segmentation-paper.toml")
    assert paper.modalities["vibration"].mean == 1000.0


def test_score_events_counts_hits_and_false_positives():
    events = [("a", 100), ("b", 200), ("c", 300)]
    score = score_events([98, 150, 205, 400], events, window=10)
    assert [e.detected for e in score.events] == [True, True, False]
    assert score.false_positives == 1  # 150 lies between events; 400 is after the last window
    assert [e.false_positives for e in score.events] == [1, 0, 0]
    assert score.success_rate == pytest.approx(2 / 3)
    assert score.false_positive_rate == pytest.approx(0.5)


def test_modalities_with_different_lengths_are_rejected():
    with pytest.raises(mg.ShapeError, match="frames"):
        segment(
            {"ft": np.zeros((10, 6)), "electrodes": np.zeros((9, 19))},
            SegmentationConfig().with_modalities(["ft", "electrodes"]),
        )


def test_demonstration_files_round_trip(tmp_path):
    demo = grasp_demonstration(1)
    path = tmp_path / "demo.npz"
    save_demonstration(path, demo)
    back = load_demonstration(path)
    assert back.events == demo.events
    for k, v in demo.signals.items():
        np.testing.assert_array_equal(back.signals[k], v)
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(path.read_bytes()[:100])
    with pytest.raises(mg.ConfigError, match="corrupt.npz"):
        load_demonstration(corrupt)
