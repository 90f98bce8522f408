"""Peg-in-hole guided by a groove (METHODS §3, 000 Fig. 8), version 0."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from manigraph.envs.oracle_env import OracleEnv
from manigraph.envs.tasks import TaskConfig


class PegInHoleEnv(OracleEnv):
    """## Description
    The hand holds a peg in a pinch, puts it down on a board, slides it into a groove (straight;
    square, a leg into a corner and one to the hole; or curved, an S bend into such a corner)
    that leads to a hole with 0.5-1 mm clearance, and inserts it. The failure case
    ``miss_groove`` moves the board 7-11 mm across the groove: the peg slides over the surface
    beside it; recovery has to find the groove.

    ## Action Space
    ``Box(-1, 1, (6,), float32)``: per step (50 ms, 5 frames) the tcp moves by up to 2 mm in
    x, y, z and 0.02 rad in yaw, the desired contact force along -z changes by up to 0.5 N (kept
    in [0, 10] N) and the fingers close or open by up to 0.5 mm (within 5 mm of the skill's
    grip). ``kind="retry"`` (``manigraph/<Task>Retry-v0``): one step is a corrective retry of
    the failed skill (``manigraph.envs.retry``): the hand lets go (the fingers the skill
    closes), moves over the skill's start displaced by up to 30 mm in x and y, 10 mm in z and
    0.3 rad in yaw, and runs the skill again with up to 2 N more force and 5 mm more or less
    grip. An action outside the space raises :class:`~manigraph.envs.ActionError`.

    ## Observation Space
    ``Box(-10, 10, (18 + n_modes + n_skills,), float32)``: commanded displacement (x, y, z per
    cm, yaw per 0.1 rad), desired force (per 5 N), grip change (per 2 mm), wrist force (per
    10 N) and torque (per N m), per finger the mean and peak electrode change (per 100
    counts), then the oracle's belief over the graph's modes and its current skill, one-hot
    (for a retry: its displacement, force and grip change, and the signals at its end, the
    electrodes relative to the episode's first frames).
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
    confirm, hazard, force_limit, termination, advance, skip_ahead, verify, weights),
    ``render_mode`` ("rgb_array"), ``groove`` ("straight", "square", "curved"), ``clearance``
    (m, 0.5e-3 to 2e-3).

    ## Version History
    - v0: initial release; the retry kind added (same version: the other kinds unchanged); the
      retry's electrodes relative to the episode's first frames, no longer to the failure;
      the curved board an S bend into a corner (was a quarter circle into the hole), and on
      the square and curved boards the demonstrations push on into the corner's and the
      groove's end (the straight groove unchanged).
    """

    def __init__(
        self,
        kind: str = "recovery",
        groove: str = "straight",
        clearance: float = 0.001,
        graph: str | Path | None = None,
        failure_case: str | None = None,
        oracle: dict[str, Any] | None = None,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(
            TaskConfig(task="peg", groove=groove, clearance=clearance),
            kind,
            graph,
            failure_case,
            oracle,
            render_mode,
        )
