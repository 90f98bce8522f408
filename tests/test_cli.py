"""The command line: ``manigraph segment`` on the bundled demonstration, errors, ``-m``.

``manigraph run`` (the whole pipeline) is exercised by test_pipeline.py on a tiny budget.
"""

from __future__ import annotations

import json
import subprocess
import sys

from manigraph.cli import main


def test_segment_writes_figure_and_report(tmp_path):
    out = tmp_path / "run"
    assert main(["segment", "--out", str(out)]) == 0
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
    assert main(["segment", "--out", str(tmp_path), "--input", str(tmp_path / "nope.npz")]) == 2
    assert "no such demonstration file" in capsys.readouterr().err


def test_python_dash_m_entry_point():
    proc = subprocess.run(
        [sys.executable, "-m", "manigraph", "--version"], capture_output=True, text=True
    )
    assert proc.returncode == 0 and proc.stdout.startswith("manigraph ")


def test_run_refuses_an_unknown_task(capsys):
    import pytest

    with pytest.raises(SystemExit):
        main(["run", "kitchen"])
    assert "invalid choice" in capsys.readouterr().err


def test_run_in_a_folder_of_other_settings_says_what_to_do(tmp_path, capsys):
    (tmp_path / "run.json").write_text('{"manigraph_version": "0.0.1", "task": "peg-straight"}')
    assert main(["run", "peg", "--quick", "--out", str(tmp_path)]) == 2
    assert "pick another --out" in capsys.readouterr().err
