"""stable-baselines3 training of recovery policies on the oracle environments.

Hyperparameters come from one TOML file per algorithm (``configs/rl/ppo.toml``,
``configs/rl/sac.toml``), keyed by environment id, validated here: an unknown key, a wrong type
or an out-of-range value raises :class:`TrainingConfigError` naming it. A run folder holds the
policy (``model.zip``: the best by the oracle's judgement of deterministic episodes, see
``SELECTION_EVERY``), the latest training state (``last.zip``, saved between updates every
20th of the run and at its end, SAC's replay buffer beside it in ``replay_buffer.pkl``;
training again into the same folder resumes from it, so a run cut short loses at most a 20th),
periodic checkpoints, TensorBoard logs (when ``tensorboard`` is installed) and
``progress.json``. Each policy file also records how many of its training episodes started at
each skill's failure (``TRAINED_AT``): evaluation lets it recover only those skills' failures
(``trained_skills``), and retries others with +1 N.

A policy file that is not one (cut short, another algorithm's or environment's) raises
:class:`PolicyFileError` naming it.

A config may name ``strict_probe_timesteps``: the chosen policy then trains on for that many
steps rewarded with the probe judged by the graph's exploration detector (``STRICT_PROBE``; the
evaluation's replay judged the unscrew's so until session 33), in ``strict/`` (its own
``last.zip``, ``best.json`` and checkpoints; the policy it started from is
``strict/start.zip``); its best becomes ``model.zip``.
"""

from __future__ import annotations

import json
import sys
import time
import zipfile
from collections import Counter
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np

from manigraph._core import ManigraphError
from manigraph.envs.tasks import TaskConfig

ALGOS = ("ppo", "sac")

_COMMON = {
    "n_envs": int,
    "learning_rate": float,
    "gamma": float,
    "batch_size": int,
    "strict_probe_timesteps": int,
}
_KEYS: dict[str, dict[str, type]] = {
    "ppo": {
        **_COMMON,
        "n_steps": int,
        "n_epochs": int,
        "gae_lambda": float,
        "ent_coef": float,
        "clip_range": float,
        "net_arch": list,
        "log_std_init": float,
    },
    "sac": {
        **_COMMON,
        "buffer_size": int,
        "learning_starts": int,
        "tau": float,
        "train_freq": int,
        "gradient_steps": int,
        "net_arch": list,
    },
}
_POSITIVE = {"n_envs", "learning_rate", "batch_size", "n_steps", "n_epochs", "buffer_size", "tau"}
_UNIT = {"gamma", "gae_lambda", "tau"}
_NON_NEGATIVE = {"strict_probe_timesteps"}

#: The oracle settings of a strict-probe phase (see the module's docstring).
STRICT_PROBE = {"probe_detector": "exploration"}
#: A strict-probe phase's subfolder of the run folder.
STRICT_DIR = "strict"
#: An off-policy model's replay buffer, beside its ``last.zip``.
REPLAY_BUFFER = "replay_buffer.pkl"


def progress_every(total_timesteps: int) -> int:
    """How many steps apart training shows its progress and saves its state: a 20th of the
    run, 1,000 at most."""
    return min(1000, max(total_timesteps // 20, 1))


class TrainingConfigError(ValueError):
    """A training configuration that cannot be used; the message names the key."""


class PolicyFileError(ManigraphError):
    """A policy file (``model.zip``, ``last.zip``, ...) that is not a saved policy of this
    algorithm for this environment; the message names the file."""


def _load_model(cls, path: Path, **kwargs):
    """``cls.load``, with a file that is not such a policy as a :class:`PolicyFileError`."""
    try:
        return cls.load(path, device="cpu", **kwargs)
    # What SB3 raises for them: a truncated zip fails an assertion, another algorithm's policy
    # lacks attributes, another environment's spaces do not match.
    except (AssertionError, AttributeError, KeyError, EOFError, zipfile.BadZipFile) as e:
        reason = f"{type(e).__name__}: {e}"
    except ValueError as e:
        reason = str(e)
    # Loaded without an environment (``load_policy``) only the file itself can be wrong.
    what = "for this environment" if kwargs.get("env") is not None else "file"
    raise PolicyFileError(
        f"{path}: not a {cls.__name__} policy {what} ({reason}); "
        "delete it, or the run folder's rl/, to train again"
    )


def _load_replay_buffer(model, path: Path) -> None:
    """An off-policy model's saved replay buffer, where there is one; one that is not a
    replay buffer is a :class:`PolicyFileError` naming it."""
    if not (hasattr(model, "load_replay_buffer") and path.exists()):
        return
    try:
        model.load_replay_buffer(path)
    except Exception as e:  # SB3 unpickles it: a corrupt file can raise almost anything
        raise PolicyFileError(
            f"{path}: not a replay buffer ({type(e).__name__}: {e}); "
            "delete it to resume without it, or the run folder's rl/ to train again"
        ) from None


def config_path(algo: str) -> Path:
    return Path(str(files("manigraph.configs") / "rl" / f"{algo}.toml"))


def load_algo_config(algo: str, env_id: str, path: str | Path | None = None) -> dict[str, Any]:
    """The validated hyperparameters of ``algo`` for ``env_id``."""
    if algo not in ALGOS:
        raise TrainingConfigError(f"unknown algorithm {algo!r}; known: {list(ALGOS)}")
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    path = Path(path) if path is not None else config_path(algo)
    try:
        table = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise TrainingConfigError(f"{path}: cannot be read ({e})") from None
    if env_id not in table:
        raise TrainingConfigError(f"{path}: no section for {env_id!r}; it has {sorted(table)}")
    cfg = dict(table[env_id])
    known = _KEYS[algo]
    bad = sorted(set(cfg) - set(known))
    if bad:
        raise TrainingConfigError(
            f"{path} [{env_id}]: unknown key(s) {bad}; allowed for {algo}: {sorted(known)}"
        )
    for k, v in cfg.items():
        t = known[k]
        ok = isinstance(v, t) or (t is float and isinstance(v, int) and not isinstance(v, bool))
        if not ok or isinstance(v, bool):
            raise TrainingConfigError(f"{path} [{env_id}]: {k} = {v!r} must be {t.__name__}")
        if k in _POSITIVE and not v > 0:
            raise TrainingConfigError(f"{path} [{env_id}]: {k} = {v} must be > 0")
        if k in _NON_NEGATIVE and v < 0:
            raise TrainingConfigError(f"{path} [{env_id}]: {k} = {v} must be >= 0")
        if k in _UNIT and not 0 < v <= 1:
            raise TrainingConfigError(f"{path} [{env_id}]: {k} = {v} must be in (0, 1]")
        if k == "net_arch" and not (v and all(isinstance(x, int) and x > 0 for x in v)):
            raise TrainingConfigError(f"{path} [{env_id}]: net_arch must list positive ints")
    return cfg


def make_env(task: TaskConfig, graph: str | Path, kind: str = "recovery", oracle=None):
    """One environment of the task (with its time limit); ``oracle``: oracle settings."""
    import gymnasium as gym

    from manigraph.envs.registration import env_id

    kwargs: dict[str, Any] = {"kind": kind, "graph": str(graph)}
    if oracle is not None:
        kwargs["oracle"] = oracle  # the environment copies it
    if task.task == "peg":
        kwargs.update(groove=task.groove, clearance=task.clearance)
    return gym.make(env_id(task.task, kind), **kwargs)


def make_vec_env(
    task: TaskConfig, graph: str | Path, n_envs: int, seed: int, kind="recovery", oracle=None
):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    from manigraph.envs.registration import max_episode_steps
    from manigraph.envs.vector import OracleVecEnv

    if kind == "retry":
        # A retry's frames are as long as its skill: environments retrying different skills
        # cannot share one batched oracle call; each judges its own (the simulation dominates).
        venv = DummyVecEnv([lambda: make_env(task, graph, kind, oracle)] * n_envs)
    else:
        venv = OracleVecEnv(
            [lambda: make_env(task, graph, kind, oracle).unwrapped] * n_envs,
            max_episode_steps=max_episode_steps(kind),
        )
    venv.seed(seed)
    return VecMonitor(venv)


#: Every this many steps (per recovery kind) the policy, deterministic, runs
#: ``SELECTION_EPISODES`` recovery episodes (fixed seeds) judged by the oracle alone; the best
#: policy so far is kept. PPO's policy is not monotone in training: on the peg, 20,000 steps
#: recovered 10 of 10 failure starts and 30,000 steps of the same run 2 of 10.
SELECTION_EVERY = {"recovery": 4096, "retry": 256}
SELECTION_EPISODES = 5
SELECTION_SEED = 10_000
#: The attribute saved with every policy: how many of its training episodes started at each
#: skill's failure, ``{"skill": count}``, over all its phases (``OracleEnv.failure_starts``).
TRAINED_AT = "failure_starts"
#: Evaluation lets a policy recover the failures of skills at least this share of its
#: training episodes started at; elsewhere the papers' +1 N retries run. Training starts at
#: the first failure: a later one (the grasp's place, failing after some recovered pinches)
#: is a state the policy never trained on, and its retries there moved the cylinder 27.6 mm
#: along, confirmed by the oracle.
MIN_START_SHARE = 0.05


def oracle_recoveries(model, env, episodes: int | None = None) -> int:
    """Episodes of ``env`` (a recovery environment with a time limit) the deterministic
    ``model`` ends with an oracle-confirmed success; the seeds are fixed. ``episodes``:
    ``SELECTION_EPISODES`` by default."""
    wins = 0
    for k in range(SELECTION_EPISODES if episodes is None else episodes):
        obs, _ = env.reset(seed=SELECTION_SEED + k)
        for _ in range(env.spec.max_episode_steps if env.spec else 80):
            obs, _, terminated, truncated, info = env.step(
                model.predict(obs, deterministic=True)[0]
            )
            if terminated or truncated:
                break
        wins += int(bool(info.get("oracle_success", False)) and terminated)
    return wins


class _KeepBest:
    """A callback that scores the policy by :func:`oracle_recoveries` every
    ``SELECTION_EVERY`` steps and saves the best so far to ``best.zip`` (SB3's ``BaseCallback``;
    ties go to the later policy), ``stamp``-ed with the failure starts it trained on."""

    def __new__(cls, env, out: Path, every: int, stamp):
        from stable_baselines3.common.callbacks import BaseCallback

        class KeepBest(BaseCallback):
            def _on_training_start(self) -> None:
                state = out / "best.json"
                self.best = json.loads(state.read_text())["score"] if state.exists() else -1
                # Resumed: on the schedule of a run that was not cut short.
                self.next = (self.num_timesteps // every + 1) * every
                self.scored = -1

            def _on_step(self) -> bool:
                if self.num_timesteps >= self.next:
                    self.next += every
                    self.score()
                return True

            def _on_training_end(self) -> None:
                self.score()

            def score(self) -> None:
                if self.num_timesteps == self.scored:
                    return  # the end of training fell on a periodic score
                self.scored = self.num_timesteps
                wins = oracle_recoveries(self.model, env)
                if wins >= self.best:
                    from manigraph.io import atomic_path, write_json

                    self.best = wins
                    # The policy first, then its score: an interrupted save leaves the old pair.
                    with atomic_path(out / "best.zip") as tmp:
                        stamp(self.model)
                        self.model.save(tmp)
                    record = {"score": wins, "of": SELECTION_EPISODES, "at": self.num_timesteps}
                    write_json(out / "best.json", record)

        return KeepBest()


class _Progress:
    """A callback printing progress and keeping episode statistics (SB3's ``BaseCallback``)."""

    def __new__(cls, total: int, log: Path, show: bool):
        from stable_baselines3.common.callbacks import BaseCallback

        class Progress(BaseCallback):
            def _on_training_start(self) -> None:
                self.successes, self.every = [], progress_every(total)
                self.last = n = self.num_timesteps
                # Resumed: the rows up to where it resumes, counted on from there.
                try:
                    old = json.loads(log.read_text()) if n and log.exists() else []
                    self.rows = [r for r in old if r["timesteps"] <= n]
                except (ValueError, KeyError, TypeError):
                    self.rows = []  # not this module's log: it starts again
                done = self.rows[-1] if self.rows else {"episodes": 0, "seconds": 0.0}
                self.episodes0 = done["episodes"]
                self.t0 = time.perf_counter() - done["seconds"]

            def _on_step(self) -> bool:
                for info in self.locals.get("infos", []):
                    if "episode" in info:
                        self.successes.append(bool(info.get("is_success", False)))
                n = self.num_timesteps
                if n - self.last >= self.every:
                    self.last = n
                    rate = float(np.mean(self.successes[-50:])) if self.successes else 0.0
                    row = {
                        "timesteps": n,
                        "episodes": self.episodes0 + len(self.successes),
                        "recent_success_rate": rate,
                        "seconds": time.perf_counter() - self.t0,
                    }
                    self.rows.append(row)
                    from manigraph.io import write_json

                    write_json(log, self.rows)  # as it goes: a run cut short keeps its log
                    if show:
                        print(
                            f"\r  training {n}/{total} steps, {row['episodes']} episodes, "
                            f"oracle success (last 50) {rate:.0%}, {row['seconds']:.0f} s",
                            end="",
                            file=sys.stderr,
                            flush=True,
                        )
                return True

            def _on_training_end(self) -> None:
                if not self.rows or self.rows[-1]["timesteps"] != self.num_timesteps:
                    self.last = -(10**9)
                    self._on_step()  # the final row, written
                if show:
                    print(file=sys.stderr)

        return Progress()


def training_seconds(out: str | Path) -> float:
    """Seconds a run folder's training took, both phases, summed over every process that
    trained it: the last row of each progress log (a resumed run counts on from its save)."""
    total = 0.0
    for log in (Path(out) / "progress.json", Path(out) / STRICT_DIR / "progress.json"):
        try:
            total += float(json.loads(log.read_text())[-1]["seconds"])
        except (OSError, ValueError, LookupError, TypeError):
            pass  # no such phase, or not this module's log
    return total


def _save_training_state(model, last: Path) -> None:
    """``model`` to ``last`` (``last.zip``), where training resumes; an off-policy model's replay
    buffer first, beside it: a save cut short between the two leaves the previous model with a
    newer buffer, which SAC trains on as well."""
    from manigraph.io import atomic_path

    if hasattr(model, "save_replay_buffer"):
        with atomic_path(last.with_name(REPLAY_BUFFER)) as tmp:
            model.save_replay_buffer(tmp)
    with atomic_path(last) as tmp:
        model.save(tmp)


class _SaveForResume:
    """A callback saving the training state (``stamp``-ed, :func:`_save_training_state`) at
    the first rollout start after every ``every`` steps: between updates, where a resumed run
    goes on as this one would have (less the random state, which SB3 does not save)."""

    def __new__(cls, last: Path, every: int, stamp):
        from stable_baselines3.common.callbacks import BaseCallback

        class SaveForResume(BaseCallback):
            def _on_training_start(self) -> None:
                self.saved = self.num_timesteps

            def _on_rollout_start(self) -> None:
                if self.num_timesteps - self.saved >= every:
                    self.saved = self.num_timesteps
                    stamp(self.model)
                    _save_training_state(self.model, last)

            def _on_step(self) -> bool:
                return True

        return SaveForResume()


def train(
    task: TaskConfig,
    graph: str | Path,
    out: str | Path,
    total_timesteps: int,
    algo: str = "ppo",
    seed: int = 0,
    config: str | Path | None = None,
    show: bool = True,
):
    """Trains (or resumes) a recovery policy of the task's recovery kind (2 mm steps, or
    corrective retries: ``Task.recovery_kind``), then its strict-probe phase when the config
    names one (the module's docstring); returns the model (saved as ``out/model.zip``)."""
    from stable_baselines3 import PPO, SAC

    from manigraph.envs.registration import env_id
    from manigraph.envs.tasks import make_task

    out = Path(out)
    kind = make_task(task).recovery_kind
    cfg = load_algo_config(algo, env_id(task.task, kind), config)
    strict_steps = cfg.pop("strict_probe_timesteps", 0)
    n_envs = cfg.pop("n_envs")
    policy_kwargs: dict[str, Any] = {"net_arch": cfg.pop("net_arch")}
    if "log_std_init" in cfg:
        policy_kwargs["log_std_init"] = cfg.pop("log_std_init")
    phase = _Phase(
        {"ppo": PPO, "sac": SAC}[algo], task, graph, kind, n_envs, algo, cfg, policy_kwargs, show
    )
    model, trained = phase.run(out, total_timesteps, seed)
    if strict_steps > 0:
        import shutil

        from manigraph.io import atomic_path

        strict = out / STRICT_DIR
        if trained and strict.exists():
            shutil.rmtree(strict)  # it started from a policy that has now trained on
        start = strict / "start.zip"
        if not start.exists():
            with atomic_path(start) as tmp:
                model.save(tmp)
        # Fresh failure starts (seed + 1); the strict oracle also chooses the best.
        model, _ = phase.run(strict, strict_steps, seed + 1, STRICT_PROBE, start)
        with atomic_path(out / "model.zip") as tmp:
            model.save(tmp)  # the policy to use is the strict phase's
    return model


class _Phase:
    """One training phase of a run folder: from scratch or from ``start``, resumed from the
    folder's ``last.zip``, the best policy by the oracle's judgement kept as ``model.zip``."""

    def __init__(self, cls, task, graph, kind, n_envs, algo, cfg, policy_kwargs, show) -> None:
        self.cls, self.task, self.graph, self.kind = cls, task, graph, kind
        self.n_envs, self.algo, self.cfg, self.policy_kwargs = n_envs, algo, cfg, policy_kwargs
        self.show = show

    def run(self, out: Path, total_timesteps: int, seed: int, oracle=None, start=None):
        """Returns the model to use and whether it trained now (else it was loaded); the
        phase's environments are closed however it ends."""
        out.mkdir(parents=True, exist_ok=True)
        env = make_vec_env(self.task, self.graph, self.n_envs, seed, self.kind, oracle)
        judge = make_env(self.task, self.graph, self.kind, oracle)
        try:
            return self._train_or_load(env, judge, out, total_timesteps, seed, start)
        finally:
            env.close()
            judge.close()

    def _train_or_load(self, env, judge, out: Path, total_timesteps: int, seed: int, start):
        from manigraph.io import atomic_path

        cls = self.cls
        try:
            import tensorboard  # noqa: F401

            tb = str(out / "tensorboard")
        except ImportError:
            tb = None
        model_path, last_path = out / "model.zip", out / "last.zip"
        resume = last_path.exists()
        if resume:
            model = _load_model(cls, last_path, env=env)
            _load_replay_buffer(model, last_path.with_name(REPLAY_BUFFER))
            remaining = total_timesteps - model.num_timesteps
        elif start is not None:
            model = _load_model(cls, start, env=env, tensorboard_log=tb)
            model.set_random_seed(seed)  # loading restores no random state
            remaining = total_timesteps
        else:
            model = cls(
                "MlpPolicy",
                env,
                seed=seed,
                device="cpu",
                tensorboard_log=tb,
                policy_kwargs=self.policy_kwargs,
                verbose=0,
                **self.cfg,
            )
            remaining = total_timesteps
        if tb is None:
            # Without tensorboard SB3 would configure a logger in a fresh SB3-<date> folder
            # under the system's temporary directory at every learn() and leave it there;
            # progress.json is this run's log.
            from stable_baselines3.common.logger import Logger

            model.set_logger(Logger(folder=None, output_formats=[]))
        trained = remaining > 0
        if trained:
            from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback

            checkpoints = CheckpointCallback(
                max(1000 // self.n_envs, 1), str(out / "checkpoints"), name_prefix=self.algo
            )
            progress = _Progress(total_timesteps, out / "progress.json", self.show)
            starts = _StartCounts(model, env)
            keep = _KeepBest(judge, out, SELECTION_EVERY[self.kind], starts.stamp)
            saves = _SaveForResume(last_path, progress_every(total_timesteps), starts.stamp)
            model.learn(
                remaining,
                callback=CallbackList([checkpoints, progress, keep, saves]),
                reset_num_timesteps=not resume,
            )
            starts.stamp(model)
            _save_training_state(model, last_path)
        # The policy to use: the best by the oracle's own judgement, not the last one; trained
        # before, too (a strict phase after this one replaces model.zip, not best.zip).
        if (out / "best.zip").exists():
            model = _load_model(cls, out / "best.zip", env=env)
        elif not trained and model_path.exists():
            model = _load_model(cls, model_path, env=env)
        if trained:
            with atomic_path(model_path) as tmp:
                model.save(tmp)
        return model, trained


class RecoveryPolicy:
    """A trained model as a policy ``obs -> action`` (deterministic), with the skills whose
    failures it trained on (:func:`trained_skills`)."""

    def __init__(self, model) -> None:
        self.model = model
        self.trained_skills = trained_skills(model)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.model.predict(obs, deterministic=True)[0]


def load_policy(path: str | Path, algo: str = "ppo") -> RecoveryPolicy:
    """A trained model as a :class:`RecoveryPolicy`."""
    from stable_baselines3 import PPO, SAC

    return RecoveryPolicy(_load_model({"ppo": PPO, "sac": SAC}[algo], Path(path)))


def trained_skills(model) -> frozenset[int] | None:
    """The skills at least ``MIN_START_SHARE`` of ``model``'s training episodes started at
    the failure of; None for a policy saved before manigraph kept them (any skill)."""
    if getattr(model, TRAINED_AT, None) is None:
        return None
    starts = _recorded_starts(model)
    total = sum(starts.values())
    return frozenset(k for k, v in starts.items() if v >= MIN_START_SHARE * total)


def _recorded_starts(model) -> Counter[int]:
    """The failure starts per skill stamped on ``model`` (none where it has no record)."""
    counts = getattr(model, TRAINED_AT, None) or {}
    try:
        return Counter({int(k): int(v) for k, v in counts.items()})
    except (AttributeError, TypeError, ValueError):
        raise PolicyFileError(
            f"the policy's {TRAINED_AT} is {counts!r}, not episodes per skill; "
            "delete the run folder's rl/ to train again"
        ) from None


class _StartCounts:
    """The failure starts a phase's model trained on, those of the policy it started from
    (or resumed) plus those of this phase's environments; stamped on the model before each
    save, as SB3 saves a model's attributes with it."""

    def __init__(self, model, env) -> None:
        self.prior = _recorded_starts(model)
        self.env = env

    def stamp(self, model) -> None:
        total = self.prior.copy()
        for counts in self.env.get_attr("failure_starts"):
            total.update(counts)
        # JSON keys are strings: SB3 stores the attribute as JSON.
        setattr(model, TRAINED_AT, {str(k): int(v) for k, v in sorted(total.items())})
