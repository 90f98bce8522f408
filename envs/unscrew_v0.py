"""Unscrew a screw with a held screwdriver (METHODS §3), version 0."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from manigraph.envs.oracle_env import OracleEnv
from manigraph.envs.tasks import TaskConfig


class UnscrewEnv(OracleEnv):
    """## Description
    The hand holds a screwdriver, brings its blade to a slotted screw head, inserts it and
    twists until the screw turns. Failure cases: ``miss_head`` (the screw 6-9 mm off, the blade
    lands beside the head) and ``slot_turned`` (the slot turned ~90 degrees, the blade twists on
    the head without entering the slot).

    ## Action Space
    ``Box(-1, 1, (6,), float32)``: per step (50 ms, 5 frames) the tcp moves by up to 2 mm in
    x, y, z and 0.02 rad in yaw, the desired contact force along -z changes by up to 0.5 N (kept
    in [0, 10] N) and the fingers close or open by up to 0.5 mm (within 5 mm of the skill's
    grip). ``kind="retry"`` (``manigraph/<Task>Retry-v0``): one step is a corrective retry of
    the failed skill (``manigraph.envs.retry``): the hand, the screwdriver held, moves over the
    skill's start displaced by up to 12 mm in x (along the slot), 0.2 mm in y, none in z (the
    blade lands on the head's top) and 0.02 rad in yaw (the blade has 0.3 mm across the slot;
    ``UnscrewTask.retry_extents``), and runs the skill again with up to 2 N more force; the
    grip stays the skill's (``[5]`` has no effect: a looser hold lets the tool shift). An
    action outside the space raises :class:`~manigraph.envs.ActionError`.

    ## Observation Space
    ``Box(-10, 10, (18 + n_modes + n_skills,), float32)``: commanded displacement (x, y, z per
    cm, yaw per 0.1 rad), desired force (per 5 N), grip change (per 2 mm), wrist force (per
    0.25 N) and torque (per 0.025 N m: ``UnscrewTask.wrist_units``), per finger the mean and
    peak electrode change (per 100 counts), then the oracle's belief over the graph's modes and
    its current skill, one-hot (for a retry: its displacement, force and grip change, and the
    signals at its end, the electrodes relative to the hand's first frames).
    ``n_modes`` and ``n_skills`` come from the graph file.

    ## Rewards
    From the oracle (weights configurable through ``oracle={"weights": {...}}``): ``success``
    (+5) when the skill's success mode is entered, ``goal`` (+10) at the goal skill's,
    ``progress`` (+1 per graph step toward the goal), ``failure`` (-1; 0 in recovery) when
    another known mode is entered, ``novel`` (-0.5; 0 in recovery) for a state like no known
    mode, ``force`` (-0.05 per N of wrist force above 25 N), ``time`` (-0.01 per step). Each
    term is in ``info["reward_<term>"]``.

    ## Starting State
    ``kind="recovery"`` and ``"retry"``: the skill graph is replayed with the oracle as goal
    detector (no +1 N retries, as in evaluation) under a perturbation of the failure case
    (``failure_case``) until a skill's goal is not detected; the episode starts there
    (``info["failure_start"]`` says whether a failure was reached within 5 draws).
    ``kind="task"``: the hand at its start pose, the world nominal or perturbed (half each).

    ## Episode End
    Terminated when the oracle sees the start skill's success mode (recovery; confirmed by
    a probe the step then runs, see ``OracleEnv``) or the goal skill's (task).
    Truncated at ``max_episode_steps`` (80 for recovery, 4 retries, 400 for the task).
    ``info["ground_truth_task_success"]`` is the simulator's verdict, for evaluation only.

    ## Arguments
    ``kind`` ("recovery", "retry" or "task"), ``graph`` (a manipulation graph file of this task;
    default the bundled one), ``failure_case``, ``oracle`` (a dict of oracle settings: window,
    confirm, hazard, force_limit, termination, advance, skip_ahead, verify, probe_detector,
    weights),
    ``render_mode`` ("rgb_array").

    ## Version History
    - v0: initial release; the retry kind added (same version: the other kinds unchanged),
      with unscrewing's narrower extents; the learned recovery of ``manigraph run unscrew`` acts
      on it. Nominal worlds (``kind="task"``) place the screw within +-1 mm along its slot.
      Failure starts without +1 N retries (all tasks); a recovery may not skip ahead here.
      The wrist observed per 0.25 N and 0.025 N m (was 10 N, 1 N m); a retry's extents other
      than along the slot within the slot's play (were 1 mm across, 3 mm in z, 0.03 rad, 1 mm
      of grip). Ground truth counts the screw loose only turned the unscrewing way (by
      more than 0.5 rad; it took either way before). A retry's electrodes relative to the
      episode's first frames, no longer to the failure. A retry's grip no longer changes
      (it could loosen the hold by 0.5 mm).
    """

    def __init__(
        self,
        kind: str = "recovery",
        graph: str | Path | None = None,
        failure_case: str | None = None,
        oracle: dict[str, Any] | None = None,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(TaskConfig(task="unscrew"), kind, graph, failure_case, oracle, render_mode)
