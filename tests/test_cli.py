"""``manigraph run``: the main job on built-in defaults, end to end."""

from __future__ import annotations

import json
import subprocess
import sys

from manigraph.cli import main


def test_run_writes_figure_and_report(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "--out", str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["task"] == "grasp"
    seg = report["segmentation"]
    assert seg["success_rate"] >= 0.4
    assert {e["name"] for e in seg["events"]} >= {"contact", "lift_off"}
    assert all(0.0 <= e["false_positive_rate"] for e in seg["events"])
    joint, *singles = seg["by_modality_set"]
    assert len(joint["modalities"]) == 4 and len(singles) == 4
    png = (out / "segmentation.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 20_000
    assert not list(out.glob(".*")), "no temporary files left behind"


def test_bad_input_file_gives_a_clear_error(tmp_path, capsys):
    assert main(["run", "--out", str(tmp_path), "--input", str(tmp_path / "nope.npz")]) == 2
    assert "no such demonstration file" in capsys.readouterr().err


def test_python_dash_m_entry_point():
    proc = subprocess.run(
        [sys.executable, "-m", "manigraph", "--version"], capture_output=True, text=True
    )
    assert proc.returncode == 0 and proc.stdout.startswith("manigraph ")
