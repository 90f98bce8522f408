"""Replaying a learned graph with the oracle's goal detection (the papers' execution)."""

import numpy as np

import manigraph.policies.replay as replay
from manigraph.envs import failures
from manigraph.envs.episodes import Episode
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
