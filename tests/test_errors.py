"""Bad input raises a specific manigraph exception that names what was wrong and where."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import manigraph as mg


@pytest.fixture
def det():
    return mg.Bocpd(mg.NiwPrior.default(3))


def test_exceptions_are_value_errors_defined_in_manigraph():
    for exc in (
        mg.ShapeError,
        mg.NonFiniteError,
        mg.EmptyInputError,
        mg.InvalidParameterError,
        mg.NotPositiveDefiniteError,
        mg.ConfigError,
        mg.InternalError,
    ):
        assert issubclass(exc, mg.ManigraphError)
        assert issubclass(exc, ValueError)
        assert exc.__module__ == "manigraph"
        err = pickle.loads(pickle.dumps(exc("message")))
        assert type(err) is exc and str(err) == "message"
    assert issubclass(mg.NotPositiveDefiniteError, mg.InvalidParameterError)


def test_nan_names_row_and_column(det):
    x = np.zeros((10, 3))
    x[7, 2] = np.nan
    with pytest.raises(mg.NonFiniteError, match=r"row 7, column 2"):
        det.run(x)
    x[7, 2] = np.inf
    with pytest.raises(mg.NonFiniteError, match=r"row 7, column 2"):
        det.run(x)


def test_online_nan_names_the_frame(det):
    det.update([0.0, 0.0, 0.0])
    with pytest.raises(mg.NonFiniteError, match=r"row 1, column 1"):
        det.update([0.0, np.nan, 0.0])
    # The failed frame was not absorbed.
    assert det.time == 1


def test_wrong_dimensions(det):
    with pytest.raises(mg.ShapeError, match=r"3 values.*got 2"):
        det.update([0.0, 1.0])
    with pytest.raises(mg.ShapeError, match=r"\(T, 3\)"):
        det.run(np.zeros((5, 4)))
    with pytest.raises(mg.ShapeError, match="2-D"):
        det.run(np.zeros(5))
    with pytest.raises(mg.ShapeError, match="1-D"):
        det.update(np.zeros((1, 3)))
    with pytest.raises(mg.ShapeError):
        det.run([["a", "b", "c"]])


def test_empty_series(det):
    with pytest.raises(mg.EmptyInputError, match="X"):
        det.run(np.zeros((0, 3)))
    with pytest.raises(mg.EmptyInputError):
        det.run_length_posterior(np.zeros((0, 3)))
    with pytest.raises(mg.EmptyInputError):
        mg.Standardizer.fit(np.zeros((0, 3)))


@pytest.mark.parametrize(
    ("kwargs", "exc", "pattern"),
    [
        (dict(kappa=0.0), mg.InvalidParameterError, "kappa"),
        (dict(kappa=-1.0), mg.InvalidParameterError, "kappa"),
        (dict(kappa=np.nan), mg.InvalidParameterError, "kappa"),
        (dict(dof=1.0), mg.InvalidParameterError, r"dof.*d - 1 = 2"),
        (dict(dof=2.0), mg.InvalidParameterError, "dof"),
        (
            dict(scale=np.array([[1, 2, 0], [2, 1, 0], [0, 0, 1.0]])),
            mg.NotPositiveDefiniteError,
            "positive definite",
        ),
        (
            dict(scale=np.array([[1, 0.5, 0], [0, 1, 0], [0, 0, 1.0]])),
            mg.NotPositiveDefiniteError,
            "symmetric",
        ),
        (dict(scale=np.eye(2)), mg.ShapeError, "scale"),
        (dict(scale=np.zeros((3, 3))), mg.NotPositiveDefiniteError, "scale"),
        (dict(mean=[0.0, np.nan, 0.0]), mg.NonFiniteError, "mean"),
    ],
)
def test_invalid_priors(kwargs, exc, pattern):
    args = dict(mean=np.zeros(3), kappa=1.0, dof=5.0, scale=np.eye(3))
    args.update(kwargs)
    with pytest.raises(exc, match=pattern):
        mg.NiwPrior(**args)


@pytest.mark.parametrize("hazard", [0.0, 1.0, -0.1, 1.5, np.nan])
def test_hazard_outside_unit_interval(hazard):
    with pytest.raises(mg.InvalidParameterError, match="hazard"):
        mg.Bocpd(mg.NiwPrior.default(2), hazard=hazard)


def test_other_invalid_options():
    prior = mg.NiwPrior.default(2)
    with pytest.raises(mg.InvalidParameterError, match="prune_below"):
        mg.Bocpd(prior, prune_below=1.0)
    with pytest.raises(mg.InvalidParameterError, match="max_run_lengths"):
        mg.Bocpd(prior, max_run_lengths=0)
    with pytest.raises(mg.InvalidParameterError, match="rule"):
        mg.Bocpd(prior, rule="magic")
    with pytest.raises(mg.InvalidParameterError, match="threshold"):
        mg.Bocpd(prior, threshold=0.0)
    with pytest.raises(mg.InvalidParameterError, match="prior"):
        mg.Bocpd("not a prior")
    with pytest.raises(mg.InvalidParameterError, match="d"):
        mg.NiwPrior.default(0)
    with pytest.raises(mg.InvalidParameterError, match=r"beta\[1\]"):
        mg.NormalGammaPrior(mean=[0, 0], kappa=1.0, alpha=1.0, beta=[1.0, -1.0])


def test_overflowing_values_are_rejected_not_nan(det):
    x = np.zeros((4, 3))
    x[2, 0] = 1e200
    with pytest.raises(mg.InvalidParameterError, match=r"X\[2, 0\].*rescale"):
        det.run(x)


def test_a_failed_run_keeps_the_previous_state(det):
    det.update([0.0, 0.0, 0.0])
    bad = np.zeros((3, 3))
    bad[1, 1] = np.nan
    with pytest.raises(mg.NonFiniteError):
        det.run(bad)
    assert det.time == 1  # validated before anything was reset
