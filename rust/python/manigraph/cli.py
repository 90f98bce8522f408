"""The ``manigraph`` command line.

``manigraph run`` is the main job. For now it segments a multimodal demonstration (the bundled
grasp-lift-place demonstration unless ``--input`` names another) with joint BOCPD, compares the
joint model with each single modality by the papers' event scores (001 §4.1), and writes a run
folder with ``segmentation.png`` and ``report.json``. Later stages of the pipeline (skill graph,
modes, oracle, policies) join it as they land.
"""

from __future__ import annotations

import argparse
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


def run(args: argparse.Namespace) -> int:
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="manigraph", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"manigraph {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run", help="run the main job on built-in defaults")
    p.add_argument("--out", default="runs/demo", help="run folder (default: runs/demo)")
    p.add_argument("--input", default=None, help="a demonstration .npz (default: bundled)")
    p.add_argument("--config", default=None, help="a segmentation TOML config")
    p.add_argument("--window", type=int, default=10, help="event tolerance in frames (default: 10)")
    p.set_defaults(func=run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    np.seterr(all="ignore")
    try:
        return args.func(args)
    except ManigraphError as e:
        print(f"manigraph: error: {e}", file=sys.stderr)
        return 2
