"""A batched stable-baselines3 ``VecEnv``: several simulations stepped in turn, one oracle call
for all of them (the oracle's batch API; SB3 cannot drive ``gymnasium.vector`` environments).

Auto-reset follows SB3: when an environment's episode ends, ``infos[i]["terminal_observation"]``
holds its last observation and the returned observation is the first of the next episode.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from manigraph._core import Oracle
from manigraph.envs.oracle_env import OracleEnv


class OracleVecEnv(VecEnv):
    def __init__(self, env_fns: Sequence[Callable[[], OracleEnv]], max_episode_steps: int = 80):
        self.envs = [f() for f in env_fns]
        first = self.envs[0]
        if any(e.graph.task != first.graph.task or e.kind != first.kind for e in self.envs):
            raise ValueError("every environment of one OracleVecEnv must share task and kind")
        super().__init__(len(self.envs), first.observation_space, first.action_space)
        self.oracle = Oracle(first.graph, len(self.envs), first.oracle_config)
        self.max_episode_steps = max_episode_steps
        self._steps = np.zeros(len(self.envs), dtype=int)
        self._actions: np.ndarray | None = None
        self._seeds: list[int | None] = [None] * len(self.envs)

    def _reset_one(self, i: int, seed: int | None) -> np.ndarray:
        env = self.envs[i]
        if seed is not None or env._np_random is None:
            env.reset(seed=seed)  # seeds its generator (and builds a first episode)
        else:
            env.start_episode(None)
        self.oracle.reset(i, env.start_skill)
        self._steps[i] = 0
        return env.first_observation()

    def reset(self):
        seeds = self._seeds
        obs = np.stack([self._reset_one(i, seeds[i]) for i in range(self.num_envs)])
        self._seeds = [None] * self.num_envs
        return obs

    def seed(self, seed: int | None = None):
        self._seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        return self._seeds

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        frames = np.stack([e.apply(a) for e, a in zip(self.envs, self._actions, strict=True)])
        j = self.oracle.step(frames)
        obs, rewards, dones, infos = [], np.zeros(self.num_envs), np.zeros(self.num_envs, bool), []
        for i, env in enumerate(self.envs):
            o, r, terminated, info = env.judge(self.oracle, frames[i], j, i)
            self._steps[i] += 1
            truncated = self._steps[i] >= self.max_episode_steps and not terminated
            info["TimeLimit.truncated"] = bool(truncated)
            if terminated or truncated:
                info["terminal_observation"] = o
                o = self._reset_one(i, None)
            obs.append(o)
            rewards[i], dones[i] = r, terminated or truncated
            infos.append(info)
        return np.stack(obs), rewards, dones, infos

    def close(self) -> None:
        for e in self.envs:
            e.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.envs[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for i in self._get_indices(indices):
            setattr(self.envs[i], attr_name, value)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list[Any]:
        return [
            getattr(self.envs[i], method_name)(*args, **kwargs) for i in self._get_indices(indices)
        ]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self):
        return [e.render() for e in self.envs]
