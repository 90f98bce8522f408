"""``manigraph run``: the whole pipeline as resumable stages writing one run folder.

Each stage writes its outputs atomically and is skipped when they exist, so an interrupted run
loses nothing already finished and resumes where it stopped. ``run.json`` records the version,
task and options; a folder written by another manigraph version or with other options is
refused with what to do.

Stages (each also a subcommand): ``demonstrations`` -> ``segmentation`` -> ``skill_graph`` ->
``goals`` (ST-HMP and HMP goal detectors per primitive, 5-fold cross-validation) -> ``explorations``
(replays with exploration and failures) -> ``graph`` (modes and the manipulation graph) ->
``baselines`` (open loop, retry, random recovery) -> ``train`` (PPO or SAC
recovery policy) -> ``evaluate`` (the learned policy, oracle agreement, mode detection) ->
``report`` (figures, ``report.md``, ``report.json``).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from manigraph import __version__
from manigraph._core import ConfigError, EmptyInputError, ManipulationGraph, SkillGraph
from manigraph.io import atomic_path, write_json
from manigraph.progress import progress

STAGES = (
    "demonstrations",
    "segmentation",
    "skill_graph",
    "goals",
    "explorations",
    "graph",
    "baselines",
    "train",
    "evaluate",
    "report",
)
TASK_NAMES = ("grasp", "unscrew", "peg", "peg-straight", "peg-square", "peg-curved")


#: Folds of the goal detectors' cross-validation (001 §4.2).
GOAL_FOLDS = 5

#: Demonstrations at ``--quick`` where six do not give a task's graph its skills. The curved
#: groove's entry ends 11 mm from the surface contact's end: with six demonstrations the
#: eigengap merged them with seeds 0-2 (4 clusters, 0.313 against 0.304 for 5 with seed 0),
#: and the failure then showed only at the corner, after a drag beside the groove that no
#: retry recovered from. With eight, 5 skills with seeds 0-2 (0.331 against 0.232; seven:
#: seeds 0 and 1 only).
QUICK_DEMONSTRATIONS = {"peg-curved": 8}


class RunFolderError(ConfigError):
    """A run folder that cannot be resumed with these settings."""


@dataclass(frozen=True)
class RunOptions:
    demonstrations: int = 10
    explorations: int = 20  # nominal and as many perturbed (METHODS §5: 20 + 20)
    held_out: int = 20  # explorations per condition for mode detection
    evaluations: int = 20  # executions per condition per policy
    timesteps: int = 30000  # training steps of a recovery in 2 mm steps (peg)
    seed: int = 0
    algo: str = "ppo"  # the recovery learner: "ppo" or "sac" (configs/rl/ALGO.toml)
    retry_timesteps: int = 1500  # training steps of a recovery by retries (grasp, unscrew)

    @classmethod
    def quick(cls, seed: int = 0, task: str | None = None) -> RunOptions:
        """A few minutes on 2 cores; ``task`` (a ``TASK_NAMES`` name) may need more
        demonstrations for its graph (``QUICK_DEMONSTRATIONS``)."""
        demonstrations = QUICK_DEMONSTRATIONS.get(task, 6)
        return cls(demonstrations, 6, 4, 10, 20000, seed, retry_timesteps=1000)

    def training_steps(self, kind: str) -> int:
        """The training steps of a recovery of ``kind`` (``Task.recovery_kind``)."""
        return getattr(self, self._steps_field(kind))

    def with_training_steps(self, kind: str, steps: int) -> RunOptions:
        """These options with ``steps`` training steps for a recovery of ``kind``."""
        return replace(self, **{self._steps_field(kind): steps})

    @staticmethod
    def _steps_field(kind: str) -> str:
        return "retry_timesteps" if kind == "retry" else "timesteps"

    def validate(self) -> None:
        from manigraph.policies.training import ALGOS

        if self.algo not in ALGOS:
            raise ConfigError(f"algo = {self.algo!r}: must be one of {list(ALGOS)}")
        for k, v in asdict(self).items():
            if k == "algo":
                continue
            lo = 0 if k == "seed" else (3 if k == "demonstrations" else 1)
            if not isinstance(v, int) or v < lo:
                raise ConfigError(f"{k} = {v!r}: must be an integer >= {lo}")


def task_config(name: str):
    from manigraph.envs.tasks import TaskConfig

    if name not in TASK_NAMES:
        raise ConfigError(f"unknown task {name!r}; known: {list(TASK_NAMES)}")
    if name.startswith("peg"):
        return TaskConfig(task="peg", groove=name.split("-")[1] if "-" in name else "straight")
    return TaskConfig(task=name)


def _say(msg: str) -> None:
    print(f"[manigraph] {msg}", file=sys.stderr, flush=True)


def _read_folder_json(path: Path, remedy: str, kind: type | None = None):
    """A run folder's JSON file, or a RunFolderError naming it and what to do (``kind``: the
    type its top level must have)."""
    try:
        data = json.loads(path.read_text())
        if kind is not None and not isinstance(data, kind):
            raise ValueError(f"not a {kind.__name__}")
    except (OSError, ValueError) as e:
        raise RunFolderError(f"{path}: unreadable ({e}); {remedy}") from None
    return data


# What to do about a finished stage's unreadable file: write it again.
_REDO = "remove {} to run the {} stage again"


class Run:
    """A run folder for one task."""

    def __init__(self, out: str | Path, task: str, options: RunOptions, show: bool = True):
        options.validate()
        self.out, self.options, self.show = Path(out), options, show
        self._plan = None
        self.config = task_config(task)
        self.task = self.config.name
        self.out.mkdir(parents=True, exist_ok=True)
        self._check_or_write_manifest()

    def path(self, name: str) -> Path:
        return self.out / name

    def _check_or_write_manifest(self) -> None:
        from manigraph.envs import failures
        from manigraph.envs.tasks import make_task

        manifest = {
            "manigraph_version": __version__,
            "task": self.task,
            "task_config": self.config.to_mapping(),
            "options": asdict(self.options),
            # The perturbation mode discovery, the baselines and training run under.
            "failure_case": failures.failure_case(self.config).name,
            # How the recovery acts (``Task.recovery_kind``): a policy trained on one kind
            # does not drive the other.
            "recovery_kind": make_task(self.config).recovery_kind,
        }
        p = self.path("run.json")
        if p.exists():
            old = _read_folder_json(p, "remove the folder or pick another --out")
            # Folders written before the learner was an option trained PPO.
            if isinstance(old.get("options"), dict):
                old["options"].setdefault("algo", "ppo")
                old["options"].setdefault("retry_timesteps", self.options.retry_timesteps)
            # Folders written before the failure case was recorded ran each task's first case
            # then: the grasp's was `slip` (now `off_centre`), the others' are unchanged.
            if "failure_case" not in old:
                old["failure_case"] = (
                    "slip" if self.config.task == "grasp" else manifest["failure_case"]
                )
            # Folders written before the recovery kind was recorded: the grasp's retried
            # already, unscrewing moved in 2 mm steps (and its nominal screw sat exactly).
            if "recovery_kind" not in old:
                old["recovery_kind"] = "retry" if self.config.task == "grasp" else "recovery"
            for key in ("manigraph_version", "task", "options", "failure_case", "recovery_kind"):
                if old.get(key) != manifest[key]:
                    raise RunFolderError(
                        f"{self.out} was written with {key} = {old.get(key)!r}, this run has "
                        f"{manifest[key]!r}: pick another --out, or remove the folder to start over"
                    )
        else:
            write_json(p, manifest)

    # -- stages ----------------------------------------------------------------------------
    def demonstrations(self):
        from manigraph.envs import dataset
        from manigraph.pipeline.learn import record_demonstrations

        p = self.path("demonstrations.h5")
        if not p.exists():
            _say(f"recording {self.options.demonstrations} demonstrations of {self.task}")
            recs = record_demonstrations(
                self.config, self.options.demonstrations, self.options.seed, self.show
            )
            dataset.save(p, recs)
        return dataset.load(p)

    def segmentation(self):
        from manigraph.pipeline.learn import segment_recordings
        from manigraph.segmentation import SegmentationConfig, score_events, segment

        p = self.path("segmentation.json")
        if p.exists():
            return _read_folder_json(p, _REDO.format(p.name, "segmentation"), dict)
        recs = self.demonstrations()
        _say("segmenting with joint BOCPD (and each modality alone, for the comparison)")
        cfg = SegmentationConfig()
        cps = segment_recordings(recs, cfg, self.show)
        sets = [
            ("pose", "ft", "electrodes", "vibration"),
            ("pose",),
            ("ft",),
            ("electrodes",),
            ("vibration",),
        ]
        by_set = []
        for mods in sets:
            scores = []
            for r, c in zip(recs, cps, strict=True):
                cc = (
                    c
                    if len(mods) == 4
                    else segment(r.signals(), cfg.with_modalities(mods)).changepoints
                )
                scores.append(score_events(cc, r.events, window=10))
            events = []
            for name in dict.fromkeys(n for s in scores for n in (e.name for e in s.events)):
                hits = [e for s in scores for e in s.events if e.name == name]
                events.append(
                    {
                        "name": name,
                        "success_rate": float(np.mean([e.detected for e in hits])),
                        "false_positive_rate": float(np.mean([e.false_positives for e in hits])),
                        "demonstrations": len(hits),
                    }
                )
            by_set.append(
                {
                    "modalities": list(mods),
                    "events": events,
                    "success_rate": float(np.mean([s.success_rate for s in scores])),
                    "false_positive_rate": float(np.mean([s.false_positive_rate for s in scores])),
                }
            )
        out = {
            "changepoints": [[int(x) for x in c] for c in cps],
            "by_modality_set": by_set,
            "window_frames": 10,
        }
        write_json(p, out)
        from manigraph.plotting import plot_segmentation

        r = recs[0]
        res = segment(r.signals(), cfg)
        plot_segmentation(
            self.path("segmentation.png"),
            res.signal,
            res.columns,
            res.changepoints,
            posterior=res.run_length_posterior(),
            map_run_length=res.segmentation.map_run_length,
            events=r.events,
            title=f"{self.task}, demonstration 0: joint BOCPD, "
            f"{len(res.changepoints)} changepoints",
        )
        return out

    def skill_graph(self) -> SkillGraph:
        from manigraph.pipeline.learn import skill_graph_from

        p = self.path("skill_graph.json")
        if p.exists():
            return SkillGraph.load(p)
        recs = self.demonstrations()
        cps = [np.asarray(c, dtype=int) for c in self.segmentation()["changepoints"]]
        _say("clustering segment ends into a skill graph")
        graph, table = skill_graph_from(recs, cps, self.task, seed=self.options.seed)
        graph.save(p)
        from manigraph.pipeline.figures import plot_skill_graph

        plot_skill_graph(self.path("skill_graph.png"), graph, table)
        return graph

    def goals(self) -> dict:
        from manigraph.goals import cross_validate
        from manigraph.pipeline.figures import plot_goal_detection
        from manigraph.pipeline.learn import goal_samples_from

        p = self.path("goal_detection.json")
        if p.exists():
            return _read_folder_json(p, _REDO.format(p.name, "goals"), dict)
        recs = self.demonstrations()
        cps = [np.asarray(c, dtype=int) for c in self.segmentation()["changepoints"]]
        try:
            samples = goal_samples_from(recs, cps, self.skill_graph(), seed=self.options.seed)
            _say(f"goal detection: {len(samples)} windows, {GOAL_FOLDS}-fold cross-validation")
            out: dict[str, Any] = {
                "samples": len(samples),
                "window_frames": samples.arrays[0].shape[1],
            }
            for name in progress(("st-hmp", "hmp"), "goal detectors", enabled=self.show):
                cv = cross_validate(
                    samples, name, folds=GOAL_FOLDS, seed=self.options.seed, per_primitive=True
                )
                out[name.replace("-", "_")] = cv.to_mapping()
        except EmptyInputError as e:  # too few changepoints to cross-validate: say so, go on
            out = {"samples": 0, "skipped": str(e)}
            write_json(p, out)
            return out
        # Which demonstrated event each primitive's changepoints fall nearest to: ground truth,
        # for naming the bars only.
        out["primitive_events"] = _nearest_events(recs, samples)
        write_json(p, out)
        plot_goal_detection(self.path("goal_detection.png"), out, self.task)
        return out

    def plan(self):
        from manigraph.skills import replay_plan

        if self._plan is None:  # read on every evaluation: from the file once
            self._plan = replay_plan(self.skill_graph())
        return self._plan

    def explorations(self):
        from manigraph.pipeline.learn import ExplorationSet, explore_replays

        p, q = self.path("explorations.npz"), self.path("explorations_held_out.npz")
        if not p.exists():
            _say("replaying the skill graph with exploration, nominal and perturbed")
            ex = explore_replays(
                self.config,
                self.plan(),
                self.options.explorations,
                self.options.explorations,
                self.options.seed + 1000,
                show=self.show,
            )
            with atomic_path(p) as tmp, open(tmp, "wb") as f:
                np.savez_compressed(f, **ex.to_arrays())
        if not q.exists():
            _say("held-out replays for mode detection")
            ex = explore_replays(
                self.config,
                self.plan(),
                self.options.held_out,
                self.options.held_out,
                self.options.seed + 5000,
                show=self.show,
            )
            with atomic_path(q) as tmp, open(tmp, "wb") as f:
                np.savez_compressed(f, **ex.to_arrays())
        return ExplorationSet.from_arrays(np.load(p)), ExplorationSet.from_arrays(np.load(q))

    def graph(self) -> ManipulationGraph:
        from manigraph.pipeline.learn import manipulation_graph_from

        p = self.path("graph.json")
        if p.exists():
            return ManipulationGraph.load(p)
        train, _ = self.explorations()
        _say("discovering modes and building the manipulation graph")
        sg = self.skill_graph()
        g = manipulation_graph_from(sg, train, seed=self.options.seed)
        g.save(p)
        write_json(self.path("mode_labels.json"), [int(x) for x in g.labels])
        return g

    def _evaluate(self, name: str, rl_policy=None):
        from manigraph.policies.evaluation import evaluate_policy

        return evaluate_policy(
            name,
            self.config,
            self.plan(),
            self.graph(),
            self.options.evaluations,
            self.options.seed + 9000,
            rl_policy=rl_policy,
            show=self.show,
        )

    def baselines(self) -> dict:
        p = self.path("baselines.json")
        if p.exists():
            return _read_folder_json(p, _REDO.format(p.name, "baselines"), dict)
        # Each policy's evaluation kept as it finishes (an unscrewing baseline takes up to 20
        # minutes): a run cut short resumes with the policies still to evaluate.
        part = self.path("baselines.partial.json")
        out = {}
        if part.exists():
            out = _read_folder_json(part, "remove it to evaluate the baselines again", dict)
        for name in ("open_loop", "retry", "random"):
            if name not in out:
                ev = self._evaluate(name)
                # Lists, as a resumed run reads them back.
                verdicts = [list(v) for v in ev.oracle_verdicts]
                out[name] = {**ev.to_mapping(), "oracle_verdicts": verdicts}
                write_json(part, out)
        write_json(p, out)
        part.unlink(missing_ok=True)
        return out

    def train(self) -> Path:
        from manigraph.policies.training import load_algo_config, train, training_seconds

        model = self.path("rl") / "model.zip"
        done = self.path("rl") / "done.json"
        if not done.exists():
            from manigraph.envs.registration import env_id
            from manigraph.envs.tasks import make_task

            algo = self.options.algo
            kind = make_task(self.config).recovery_kind
            steps = self.options.training_steps(kind)
            what = "corrective retries" if kind == "retry" else "steps"
            cfg = load_algo_config(algo, env_id(self.config.task, kind))
            strict = cfg.get("strict_probe_timesteps", 0)
            then = f", then {strict} rewarded by the strict probe" if strict else ""
            _say(f"training a {algo.upper()} recovery policy for {steps} {what}{then}")
            self.graph()
            t0 = time.perf_counter()
            train(
                self.config,
                self.path("graph.json"),
                self.path("rl"),
                steps,
                algo=algo,
                seed=self.options.seed,
                show=self.show,
            )
            # A resumed run's own time is only the rest; the logs count every part.
            seconds = max(time.perf_counter() - t0, training_seconds(self.path("rl")))
            write_json(
                done, {"timesteps": steps, "strict_probe_timesteps": strict, "seconds": seconds}
            )
        return model

    def evaluate(self) -> dict:
        from manigraph.policies.evaluation import oracle_agreement
        from manigraph.policies.training import load_policy

        p = self.path("evaluation.json")
        if p.exists():
            return _read_folder_json(p, _REDO.format(p.name, "evaluate"), dict)
        policy = load_policy(self.train(), self.options.algo)
        ev = self._evaluate("rl", policy)
        base = self.baselines()
        # Lists, as a resumed run reads them back.
        rl = {**ev.to_mapping(), "oracle_verdicts": [list(v) for v in ev.oracle_verdicts]}
        # Every policy's executions, the random recovery's too: its odd states test the oracle.
        pairs = [tuple(v) for b in base.values() for v in b["oracle_verdicts"]]
        pairs += ev.oracle_verdicts
        out = {"rl": rl, "oracle": oracle_agreement(pairs)}
        write_json(p, out)
        return out

    def report(self) -> dict:
        from manigraph.pipeline.figures import plot_manipulation_graph, plot_rates, plot_similarity
        from manigraph.policies.evaluation import mode_detection

        seg = self.segmentation()
        sg = self.skill_graph()
        g = self.graph()
        base, ev = self.baselines(), self.evaluate()
        policies = {
            n: {k: v for k, v in b.items() if k != "oracle_verdicts"} for n, b in base.items()
        }
        policies["rl"] = {k: v for k, v in ev["rl"].items() if k != "oracle_verdicts"}
        policies["rl"]["algo"] = self.options.algo
        # Mode detection is computed afresh for each report (no simulation, under a second):
        # a report shows what this version's detectors make of the folder's graph.
        train, held = self.explorations()
        p = self.path("mode_labels.json")
        labels = _read_folder_json(p, _REDO.format(p.name + " and graph.json", "graph"), list)
        modes = mode_detection(g, train, labels, held)
        joint = seg["by_modality_set"][0]
        report = {
            "manigraph_version": __version__,
            "task": self.task,
            "options": asdict(self.options),
            "segmentation": {
                "modalities": joint["modalities"],
                "events": joint["events"],
                "success_rate": joint["success_rate"],
                "false_positive_rate": joint["false_positive_rate"],
                "by_modality_set": seg["by_modality_set"],
            },
            "skill_graph": {"nodes": sg.num_skills, "edges": len(sg.edges)},
            "goal_detection": self.goals(),
            "modes": modes,
            "manipulation_graph": {"modes": g.num_modes, "goal_skill": g.goal_skill},
            "oracle": ev["oracle"],
            "policies": policies,
            "files": {"graph": "graph.json", "model": "rl/model.zip"},
        }
        write_json(self.path("report.json"), report)
        feats = train.discovery_features()  # what the modes were clustered from
        names = {m["id"]: f"M{m['id']} {m['state'][:18]}" for m in modes}
        plot_similarity(self.path("similarity.png"), feats, np.array(labels), names)
        plot_manipulation_graph(self.path("manipulation_graph.png"), g)
        plot_rates(self.path("rates.png"), policies, modes, joint["events"])
        with atomic_path(self.path("report.md")) as tmp:
            tmp.write_text(render_markdown(report))
        return report

    def run_until(self, stage: str) -> Any:
        if stage not in STAGES:
            raise ConfigError(f"unknown stage {stage!r}; known: {list(STAGES)}")
        result = None
        for s in STAGES[: STAGES.index(stage) + 1]:
            result = getattr(self, s)()
        return result


def _nearest_events(recordings, samples) -> dict[str, str]:
    """Primitive -> the ground-truth event most of its changepoints lie nearest to."""
    votes: dict[int, dict[str, int]] = {}
    for d, cp, k in zip(samples.demo, samples.changepoint, samples.primitive, strict=True):
        events = recordings[int(d)].events
        if k < 0 or not events:
            continue
        name = min(events, key=lambda e: abs(e[1] - int(cp)))[0]
        votes.setdefault(int(k), {}).setdefault(name, 0)
        votes[int(k)][name] += 1
    return {str(k): max(v, key=v.get) for k, v in sorted(votes.items())}


def render_markdown(r: dict) -> str:
    lines = [
        f"# manigraph run: {r['task']}",
        "",
        f"manigraph {r['manigraph_version']}, options {r['options']}.",
        "",
        "## Segmentation (joint BOCPD, ground-truth events +-10 frames)",
        "",
        "| event | segmented | false positives per gap |",
        "|---|---|---|",
    ]
    for e in r["segmentation"]["events"]:
        lines.append(f"| {e['name']} | {e['success_rate']:.0%} | {e['false_positive_rate']:.2f} |")
    lines += ["", "| modalities | events segmented | false positives per gap |", "|---|---|---|"]
    for s in r["segmentation"]["by_modality_set"]:
        lines.append(
            f"| {'+'.join(s['modalities'])} | {s['success_rate']:.0%} "
            f"| {s['false_positive_rate']:.2f} |"
        )
    lines += [
        "",
        f"## Skill graph: {r['skill_graph']['nodes']} skills, {r['skill_graph']['edges']} edges",
        "",
        "![skill graph](skill_graph.png)",
        "",
        *_goal_lines(r["goal_detection"]),
        f"## Modes: {len(r['modes'])} ({sum(m['kind'] == 'success' for m in r['modes'])} success)",
        "",
        "Held-out detection by the manipulation graph's (spectral) mode detector as graph",
        "traversal judges (against the success and failure modes of the skill just run); how",
        "often that verdict's outcome (success or failure, whichever mode) was the expected",
        "mode's; the same detector among all modes; and contact-state templates (002) learned",
        "from the same modes' region patterns.",
        "",
        "| mode | kind | skills | ground-truth state | held-out detection | outcome right "
        "| among all modes | templates |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m in r["modes"]:
        d = (
            "n/a"
            if m["detection_rate"] is None
            else f"{m['detection_rate']:.0%} of {m['explorations']}"
        )
        o, a, t = (
            "n/a" if m.get(k) is None else f"{m[k]:.0%}"
            for k in ("outcome_rate", "detection_rate_all_modes", "template_detection_rate")
        )
        lines.append(
            f"| M{m['id']} | {m['kind']} | {m['skills']} | {m['state']} | {d} | {o} | {a} | {t} |"
        )
    o = r["oracle"]
    lines += [
        "",
        "![similarity](similarity.png) ![manipulation graph](manipulation_graph.png)",
        "",
        f"## Oracle agreement with ground truth: {o['agreement']:.0%} of {o['episodes']} episodes",
        f"(false positives {o['false_positives']}, false negatives {o['false_negatives']})",
        "",
        "## Policies (task success, ground truth, 95% Wilson intervals)",
        "",
        "The last column is the oracle's own count: recoveries it confirmed by a probe (the",
        "next skill, then explorations) after a failure start; the perturbed column is what",
        "ground truth says of the task.",
        "",
        "| policy | nominal | perturbed | oracle: recovered from failure starts |",
        "|---|---|---|---|",
    ]
    for n, p in r["policies"].items():

        def f(x):
            lo, hi = x["ci95"]
            return f"{x['success_rate']:.0%} [{lo:.0%}, {hi:.0%}] (n={x['trials']})"

        rec = f(p["recovery"]) if "recovery" in p else "-"
        name = f"{n} ({p['algo'].upper()})" if "algo" in p else n
        lines.append(f"| {name} | {f(p['nominal'])} | {f(p['perturbed'])} | {rec} |")
    untrained = r["policies"].get("rl", {}).get("untrained_failures", 0)
    if untrained:
        lines += [
            "",
            f"In {untrained} executions the learned policy met a failure of a skill its "
            "training never started at (a later one, after a recovery): the papers' +1 N "
            "retries ran there instead.",
        ]
    lines += ["", "![rates](rates.png)", ""]
    return "\n".join(lines)


def _goal_lines(g: dict) -> list[str]:
    if "skipped" in g:
        return ["## Goal detection: not cross-validated", "", g["skipped"], ""]
    st, hmp = g["st_hmp"], g["hmp"]
    kind = "a detector per primitive" if st.get("per_primitive") else "one detector"
    lines = [
        f"## Goal detection ({kind}, {g['samples']} windows of {g['window_frames']} frames, "
        f"{len(st['fold_accuracy'])}-fold cross-validation; the paper: 77.5% to 100%)",
        "",
        "| primitive | ST-HMP | HMP |",
        "|---|---|---|",
    ]
    hmp_of = {p["primitive"]: p for p in hmp["by_primitive"]}
    for p in st["by_primitive"]:
        k = p["primitive"]
        name = "unclustered" if k < 0 else f"skill {k} ({g['primitive_events'].get(str(k), '?')})"
        h = hmp_of.get(k)
        hcell = f"{h['accuracy']:.1%} +- {h['accuracy_sd']:.1%}" if h else "-"
        lines.append(f"| {name} | {p['accuracy']:.1%} +- {p['accuracy_sd']:.1%} | {hcell} |")
    lines += [
        f"| all | {st['accuracy']:.1%} +- {st['accuracy_sd']:.1%} "
        f"| {hmp['accuracy']:.1%} +- {hmp['accuracy_sd']:.1%} |",
        "",
        "![goal detection](goal_detection.png)",
        "",
    ]
    return lines
