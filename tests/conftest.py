"""Shared fixtures: seeded piecewise-constant series with known changepoints."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import settings

# The test script selects "ci": the same examples every run. Without it, fresh draws.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("HYPOTHESIS_PROFILE"):
    settings.load_profile(os.environ["HYPOTHESIS_PROFILE"])


def piecewise(d: int, lengths, jump: float, noise: float, seed: int):
    """A series whose mean jumps by +-jump per channel at each segment start."""
    rng = np.random.default_rng(seed)
    level = rng.normal(0, 1, d)
    parts, starts, t = [], [], 0
    for i, n in enumerate(lengths):
        if i:
            starts.append(t)
            level = level + jump * rng.choice([-1.0, 1.0], d)
        parts.append(level + noise * rng.normal(0, 1, (n, d)))
        t += n
    return np.vstack(parts), starts


@pytest.fixture
def make_piecewise():
    return piecewise


@pytest.fixture(scope="session")
def tiny_peg_run(tmp_path_factory):
    """A small but real pipeline run of the straight-groove peg task, learned up to its
    manipulation graph (shared by the environment and pipeline tests)."""
    from manigraph.pipeline.stages import Run

    out = tmp_path_factory.mktemp("tiny_peg")
    run = Run(out, "peg", TINY, show=False)
    run.run_until("graph")
    return run


def _tiny():
    from manigraph.pipeline.stages import RunOptions

    return RunOptions(demonstrations=3, explorations=2, held_out=1, evaluations=1, timesteps=256)


TINY = _tiny()
