"""The ``manigraph`` command line.

``manigraph run TASK`` is the main job: demonstrations, segmentation, skill graph, replays with
exploration and failures, modes and the manipulation graph, scripted baselines, a recovery
policy trained against the graph's oracle, and its evaluation against simulator ground truth,
written to a run folder with figures, ``report.md`` and ``report.json``. Each stage is also a
subcommand (``manigraph graph peg`` runs up to the manipulation graph); a run resumes from what
its folder already holds. ``manigraph segment`` segments one demonstration file (the bundled
grasp demonstration by default) and compares the modalities. ``manigraph video TASK`` renders
one scripted demonstration to a GIF or MP4.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from manigraph import __version__
from manigraph._core import ManigraphError
from manigraph.io import bundled_demonstration, load_demonstration, write_json
from manigraph.plotting import plot_segmentation
from manigraph.segmentation import SegmentationConfig, score_events, segment


def _stage(msg: str) -> float:
    print(f"[manigraph] {msg}", file=sys.stderr, flush=True)
    return time.perf_counter()


def segment_demo(args: argparse.Namespace) -> int:
    out = Path(args.out)
    t0 = _stage(f"loading {'bundled demonstration' if args.input is None else args.input}")
    demo = bundled_demonstration() if args.input is None else load_demonstration(args.input)
    config = (
        SegmentationConfig() if args.config is None else SegmentationConfig.from_toml(args.config)
    )
    available = [m for m in config.modalities if m in demo.signals]
    if not available:
        raise ManigraphError(
            f"none of the config's modalities {list(config.modalities)} is in the demonstration "
            f"(it holds {sorted(demo.signals)})"
        )
    config = config.with_modalities(available)

    _stage(f"segmenting {demo.num_frames} frames, modalities {available} (joint BOCPD)")
    result = segment(demo.signals, config)
    posterior = result.run_length_posterior()

    _stage("comparing the joint model with each single modality")
    comparisons = []
    for mods in [available] + [[m] for m in available]:
        res = result if mods == available else segment(demo.signals, config.with_modalities(mods))
        score = score_events(res.changepoints, demo.events, window=args.window)
        comparisons.append((mods, res, score))

    joint_score = comparisons[0][2]
    plot_segmentation(
        out / "segmentation.png",
        result.signal,
        result.columns,
        result.changepoints,
        posterior=posterior,
        map_run_length=result.segmentation.map_run_length,
        events=demo.events,
        rate_hz=demo.rate_hz,
        title=(
            f"Joint BOCPD over {'+'.join(available)}: {len(result.changepoints)} changepoints, "
            f"{joint_score.success_rate:.0%} of events segmented"
        ),
    )
    report = {
        "manigraph_version": __version__,
        "task": "grasp",
        "input": "bundled:grasp_demo" if args.input is None else str(args.input),
        "frames": demo.num_frames,
        "segmentation": {
            "modalities": available,
            "changepoints": [int(c) for c in result.changepoints],
            "events": [
                {
                    "name": e.name,
                    "frame": e.frame,
                    "detected": e.detected,
                    "success_rate": float(e.detected),
                    # False positives in the gap after this event (one demonstration: a count).
                    "false_positive_rate": float(e.false_positives),
                }
                for e in joint_score.events
            ],
            "success_rate": joint_score.success_rate,
            "false_positive_rate": joint_score.false_positive_rate,
            "window_frames": args.window,
            "by_modality_set": [
                {
                    "modalities": mods,
                    "changepoints": int(len(res.changepoints)),
                    "success_rate": score.success_rate,
                    "false_positive_rate": score.false_positive_rate,
                }
                for mods, res, score in comparisons
            ],
        },
    }
    write_json(out / "report.json", report)

    print(f"\n{'modalities':<36} {'changepoints':>12} {'events found':>13} {'FP per gap':>11}")
    for mods, res, score in comparisons:
        print(
            f"{'+'.join(mods):<36} {len(res.changepoints):>12} "
            f"{score.success_rate:>12.0%} {score.false_positive_rate:>11.2f}"
        )
    print(f"\nwrote {out / 'segmentation.png'} and {out / 'report.json'}")
    _stage(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


def pipeline(args: argparse.Namespace) -> int:
    from manigraph.pipeline.stages import Run, RunOptions

    options = RunOptions.quick(args.seed, args.task) if args.quick else RunOptions(seed=args.seed)
    if args.timesteps is not None:
        from manigraph.envs.tasks import make_task
        from manigraph.pipeline.stages import task_config

        # The steps of the task's recovery kind (2 mm steps, or corrective retries).
        kind = make_task(task_config(args.task)).recovery_kind
        options = options.with_training_steps(kind, args.timesteps)
    options = dataclasses.replace(options, algo=args.algo)
    out = args.out or f"runs/{args.task}{'-quick' if args.quick else ''}"
    t0 = time.perf_counter()
    stage = "report" if args.command == "run" else args.command
    run = Run(out, args.task, options)
    result = run.run_until(stage)
    if stage == "report":
        p = result["policies"]
        print(
            f"\n{args.task}: {result['skill_graph']['nodes']} skills, {len(result['modes'])} modes"
        )
        print(f"oracle agreement with ground truth {result['oracle']['agreement']:.0%}")
        for name, r in p.items():
            print(
                f"  {name:<10} success nominal {r['nominal']['success_rate']:>4.0%}, "
                f"perturbed {r['perturbed']['success_rate']:>4.0%}"
            )
        print(f"\nwrote {Path(out) / 'report.md'} and {Path(out) / 'report.json'}")
    _stage(f"{stage} done in {time.perf_counter() - t0:.1f} s ({out})")
    return 0


def video(args: argparse.Namespace) -> int:
    import os

    # MuJoCo picks its GL backend when it is first imported: off-screen EGL unless told otherwise
    os.environ.setdefault("MUJOCO_GL", "egl")
    from manigraph.envs.video import save_demonstration_video
    from manigraph.pipeline.stages import task_config

    config = task_config(args.task)
    what = f"{args.task} demonstration (seed {args.seed})"
    if args.failure:
        what += f" under failure case {args.failure}"
    t0 = _stage(f"rendering a {what}")
    path = save_demonstration_video(
        config, args.out, seed=args.seed, failure=args.failure, fps=args.fps, camera=args.camera
    )
    _stage(f"wrote {path} in {time.perf_counter() - t0:.1f} s")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from manigraph.pipeline.stages import STAGES, TASK_NAMES

    parser = argparse.ArgumentParser(prog="manigraph", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"manigraph {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("run", *STAGES[:-1]):
        what = "the whole pipeline" if name == "run" else f"the pipeline up to {name}"
        p = sub.add_parser(name, help=f"run {what} for a task")
        p.add_argument(
            "task",
            nargs="?",
            default="peg",
            choices=TASK_NAMES,
            help="task (default: peg, the straight groove)",
        )
        p.add_argument("--out", default=None, help="run folder (default: runs/TASK[-quick])")
        p.add_argument("--quick", action="store_true", help="small sizes: ~8 min on 2 cores")
        p.add_argument("--seed", type=int, default=0)
        p.add_argument(
            "--timesteps",
            type=int,
            default=None,
            help="RL training steps (for the grasp and unscrewing: corrective retries)",
        )
        p.add_argument(
            "--algo", choices=("ppo", "sac"), default="ppo", help="recovery learner (default: ppo)"
        )
        p.set_defaults(func=pipeline)
    p = sub.add_parser("segment", help="segment one demonstration file and compare modalities")
    p.add_argument("--out", default="runs/segment", help="run folder (default: runs/segment)")
    p.add_argument("--input", default=None, help="a demonstration .npz (default: bundled)")
    p.add_argument("--config", default=None, help="a segmentation TOML config")
    p.add_argument("--window", type=int, default=10, help="event tolerance in frames (default: 10)")
    p.set_defaults(func=segment_demo)
    p = sub.add_parser("video", help="render one scripted demonstration to a GIF or MP4")
    p.add_argument("task", nargs="?", default="peg", choices=TASK_NAMES)
    p.add_argument("--out", default="runs/demo.gif", help="a .gif or .mp4 (default: runs/demo.gif)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--failure", default=None, help="a failure case of the task (e.g. miss_groove)")
    p.add_argument("--fps", type=float, default=25.0, help="pictures per second (default: 25)")
    p.add_argument("--camera", default="side", help="a camera of the scene (default: side)")
    p.set_defaults(func=video)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    np.seterr(all="ignore")
    try:
        return args.func(args)
    except (ManigraphError, ValueError, OSError) as e:
        print(f"manigraph: error: {e}", file=sys.stderr)
        return 2
