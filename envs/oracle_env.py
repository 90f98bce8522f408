"""The machinery shared by manigraph's Gymnasium environments: a MuJoCo task, the agent's
:class:`~manigraph.envs.driver.Driver`, and the learned graph's oracle as reward and termination.

Three kinds per task:

``"recovery"``
    Reset replays the skill graph, with the oracle as goal detector (for unscrewing, the
    explorations after each skill: ``replay.task_judge``), under a perturbation of the
    task's failure case until a skill's goal is not detected: the episode starts there, in a
    discovered failure mode, and terminates when the oracle sees that skill's success mode and
    a probe confirms it (the oracle's ``verify``: within that step the hand runs the graph's
    next skill and the exploratory movements of mode discovery, which the oracle classifies; a
    state that only looks like success, such as the peg hovering above the board or resting in
    the groove beside the hole, ends in a failure mode of that next skill and is rejected).
``"retry"``
    Starts as ``"recovery"`` does; one step is a corrective retry of the failed skill, the
    hand let go, moved over the skill's start displaced by the action, and the skill run again
    (:mod:`manigraph.envs.retry`), judged and confirmed as above; four at most.
``"task"``
    The whole task from the start, under a nominal or a perturbed world (half each); the oracle
    follows the graph and terminates at the goal skill's success mode.

The oracle reads only the robot's signals; simulator ground truth goes into ``info`` under
``ground_truth_*`` keys for evaluation and is never part of the observation or the reward.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from manigraph._core import REWARD_TERMS, GraphFileError, ManipulationGraph, Oracle
from manigraph.envs import failures
from manigraph.envs.driver import ACTION_DIM, FRAMES_PER_STEP, OBS_CLIP, Driver, obs_dim
from manigraph.envs.episodes import Episode, oracle_frame
from manigraph.envs.exploration import confirm_by_probe
from manigraph.envs.tasks import TaskConfig, TaskConfigError, make_task

KINDS = ("task", "recovery", "retry")
#: The kinds that start at a failure and end at the failed skill's success: 2 mm steps, or
#: corrective retries of the skill (``envs.retry``).
RECOVERY_KINDS = ("recovery", "retry")
#: Tries to draw a perturbation that makes the replay fail before giving up on a failure start.
FAILURE_TRIES = 5
#: Reward weights of the recovery kind that differ from the oracle's defaults.
RECOVERY_WEIGHTS = {"failure": 0.0, "novel": 0.0}
#: Actions may stray this far outside [-1, 1] (float32 rounding) before they are refused.
ACTION_TOLERANCE = 1e-5


class ActionError(ValueError):
    """An action that is not in the environment's action space."""


def bundled_graph_path(config: TaskConfig) -> Path:
    from importlib.resources import files

    return Path(str(files("manigraph") / "data" / "graphs" / f"{config.name}.json"))


def load_task_graph(config: TaskConfig, graph: str | Path | None) -> ManipulationGraph:
    """The graph file named (default: the bundled one), checked to be of this task."""
    path = Path(graph) if graph is not None else bundled_graph_path(config)
    if not path.exists():
        hint = (
            "learn one with `manigraph run " + config.name + "` and pass its graph.json"
            if graph is None
            else "check the path, or leave `graph` out for the bundled graph"
        )
        raise GraphFileError(f"{path}: no such graph file; {hint}")
    g = ManipulationGraph.load(path)
    if g.task != config.name:
        raise GraphFileError(
            f"{path}: a graph of task {g.task!r}, not of {config.name!r}; "
            f"learn one with `manigraph run {config.name}`"
        )
    return g


class OracleEnv(gym.Env):
    """Base of the task environments; see the module documentation. Subclasses set the task."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100 // FRAMES_PER_STEP}

    def __init__(
        self,
        task: TaskConfig,
        kind: str = "recovery",
        graph: str | Path | None = None,
        failure_case: str | None = None,
        oracle: dict[str, Any] | None = None,
        render_mode: str | None = None,
    ) -> None:
        if kind not in KINDS:
            raise TaskConfigError(f"kind = {kind!r}: must be one of {list(KINDS)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise TaskConfigError(f"render_mode = {render_mode!r}: only 'rgb_array' is supported")
        from manigraph.skills import replay_plan

        self.config, self.kind, self.render_mode = task, kind, render_mode
        self.graph = load_task_graph(task, graph)
        self.plan = replay_plan(self.graph.skill_graph)
        self.case = failures.failure_case(task, failure_case)
        self.n_skills = self.graph.skill_graph.num_skills
        self.n_modes = self.graph.num_modes
        cfg = dict(oracle or {})
        recovery = kind in RECOVERY_KINDS
        cfg.setdefault("termination", "skill_success" if recovery else "goal")
        cfg.setdefault("advance", kind == "task")
        # A recovery may land in a later skill's success state (the peg found the groove and
        # dropped straight into the hole): that is a recovery too, where the task allows it.
        cfg.setdefault("skip_ahead", recovery and make_task(task).recovery_skips_ahead)
        cfg.setdefault("verify", recovery)
        if recovery:
            # A recovery starts in a failure mode and passes through states no exploration saw
            # (the groove's edge, the hole's rim): paying for entering them taught PPO to stay
            # put (oracle successes fell from 4-5% of episodes to 0% within 15k steps).
            cfg["weights"] = {**RECOVERY_WEIGHTS, **cfg.get("weights", {})}
        self.oracle_config = cfg
        self.oracle = Oracle(self.graph, 1, cfg)  # validates the config (ConfigError)
        self.observation_space = spaces.Box(
            -OBS_CLIP, OBS_CLIP, (obs_dim(self.n_skills, self.n_modes),), np.float32
        )
        self.action_space = spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        self.episode: Episode | None = None
        self.driver: Driver | None = None
        self._belief = np.zeros(self.n_modes)
        self.start_skill = 0
        self.failure_start = False
        # The skills this environment's episodes started at (failure starts only): training
        # saves them with the policy, which evaluation lets recover only those.
        self.failure_starts: Counter[int] = Counter()

    # -- the two halves of a step, so a batched VecEnv can judge many environments at once --
    def start_episode(self, seed: int | None) -> int:
        """Builds the episode (replaying to a failure for the recovery kind); returns the skill
        the oracle starts at."""
        from manigraph.policies.replay import GraphReplay, recovery_driver, task_judge

        if self.episode is not None:
            self.episode.close()
        rng = self.np_random
        self.failure_start = False
        failed = None
        if self.kind == "task":
            perturbed = bool(rng.random() < 0.5)
            p = self.case.draw(rng) if perturbed else failures.nominal(self.config, rng)
            self.episode = Episode(self.config, p, int(rng.integers(2**31)))
            self.start_skill = self.plan[0].skill
        else:
            for _ in range(FAILURE_TRIES):
                ep = Episode(self.config, self.case.draw(rng), int(rng.integers(2**31)))
                # The graph runs with goal detection until a goal is not seen, without the +1 N
                # retries: in evaluation the learned recovery takes over there. (With two,
                # unscrewing's starts had the blade pressed against the head's side until the
                # tool stayed turned in the grasp, its tip 1.7-3 mm back once lifted.)
                replay = GraphReplay(
                    self.plan,
                    self.graph,
                    stop_at_failure=True,
                    judge=task_judge(self.config),
                )
                result, _ = replay.run(ep)
                self.episode = ep
                if result.failure_detected:
                    self.failure_start = True
                    failed = result.runs[-1]
                    self.start_skill = failed.skill
                    self.failure_starts[failed.skill] += 1
                    break
                ep.close()
            else:
                self.start_skill = self.plan[-1].skill  # no failure: a start at the last skill
                failed = result.runs[-1]
        self.driver = recovery_driver(self.episode, failed, self.plan, kind=self.kind)
        self._belief = np.full(self.n_modes, 1.0 / self.n_modes)
        return self.start_skill

    def first_observation(self) -> np.ndarray:
        ep = self.episode
        if ep.frames == 0:  # the task kind starts before any frame was recorded
            frames = oracle_frame(ep.sim.read())[None]
        else:
            frames = ep.oracle_frames(max(0, ep.frames - FRAMES_PER_STEP))
        return self.driver.observation(frames, self._belief, self._onehot(self.start_skill))

    def apply(self, action) -> np.ndarray:
        """Checks and applies an action; returns the step's raw frames for the oracle."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (ACTION_DIM,):
            raise ActionError(
                f"action of shape {a.shape}: expected ({ACTION_DIM},) = (dx, dy, dz, dyaw, "
                "dforce, dgrip), each in [-1, 1]"
            )
        if not np.all(np.isfinite(a)) or np.any(np.abs(a) > 1.0 + ACTION_TOLERANCE):
            raise ActionError(
                f"action {a.tolist()} is outside the action space [-1, 1]^{ACTION_DIM}: "
                "clip it (SB3 does with a Box space) or rescale the policy's output"
            )
        if self.episode is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        return self.driver.act(a)

    def judge(self, oracle: Oracle, frames: np.ndarray, j: dict[str, np.ndarray], i: int = 0):
        """Turns ``oracle``'s judgement of this environment (index ``i`` of a batch), once a
        probe confirmed or rejected a success it asked about, into (observation, reward,
        terminated, info)."""
        if j["verify"][i]:
            posture = self.driver.skill_posture()
            confirm_by_probe(oracle, i, self.episode, j, posture, self.plan, self.graph)
            frames = self.episode.oracle_frames(self.episode.frames - FRAMES_PER_STEP)
        frames = frames[-FRAMES_PER_STEP:]  # the state the step ended in (a retry's is long)
        self._belief = j["belief"][i]
        obs = self.driver.observation(frames, self._belief, self._onehot(int(j["skill"][i])))
        info = {f"reward_{n}": float(v) for n, v in zip(REWARD_TERMS, j["terms"][i], strict=True)}
        info.update(
            changepoint_probability=float(j["changepoint_probability"][i]),
            mode=int(j["mode"][i]),
            mode_confidence=float(j["confidence"][i]),
            novel=bool(j["novel"][i]),
            oracle_success=bool(j["success"][i]),
            oracle_failure=bool(j["failure"][i]),
            skill=int(j["skill"][i]),
            distance_to_goal=int(j["distance_to_goal"][i]),
            failure_start=self.failure_start,
            ground_truth_task_success=bool(self.episode.recording_success()),
        )
        terminated = bool(j["terminated"][i])
        info["is_success"] = terminated  # SB3's success-rate logging reads this
        return obs, float(j["reward"][i]), terminated, info

    def _onehot(self, skill: int) -> np.ndarray:
        v = np.zeros(self.n_skills)
        v[skill] = 1.0
        return v

    # -- Gymnasium API --
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        skill = self.start_episode(seed)
        self.oracle.reset(0, skill)
        return self.first_observation(), {"skill": skill, "failure_start": self.failure_start}

    def step(self, action):
        frames = self.apply(action)
        j = self.oracle.step(frames[None])
        obs, reward, terminated, info = self.judge(self.oracle, frames, j)
        return obs, reward, terminated, False, info

    def render(self):
        if self.render_mode == "rgb_array" and self.episode is not None:
            return self.episode.sim.render()
        return None

    def close(self) -> None:
        if self.episode is not None:
            self.episode.close()
            self.episode = None
