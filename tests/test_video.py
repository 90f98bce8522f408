"""Videos of demonstrations: rendered off-screen with EGL in a fresh process (MuJoCo picks its GL
backend on import, and PyPI's torch, which this test process has imported, can crash a Mesa
context), written whole or not at all."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from manigraph.envs.tasks import TaskConfig
from manigraph.envs.video import demonstration_frames, write_video


def test_a_demonstration_renders_headless_to_a_gif(tmp_path):
    out = tmp_path / "peg.gif"
    env = {**os.environ, "MUJOCO_GL": "egl"}
    cmd = [sys.executable, "-m", "manigraph", "video", "peg", "--out", str(out), "--fps", "5"]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    from PIL import Image

    gif = Image.open(out)
    assert gif.size == (640, 480)
    # the straight-groove demonstration runs ~5.7 s: one picture every 20 frames
    assert 20 <= gif.n_frames <= 40
    pictures = []
    for i in (0, gif.n_frames // 2):
        gif.seek(i)
        pictures.append(np.asarray(gif.convert("RGB"), dtype=float))
    assert pictures[0].std() > 10.0, "a scene, not a blank picture"
    assert np.abs(pictures[1] - pictures[0]).mean() > 0.5, "the hand moves"
    assert [p.name for p in tmp_path.iterdir()] == ["peg.gif"], "no temporary file left"


def test_bad_video_requests_are_refused_before_anything_is_written(tmp_path):
    target = tmp_path / "kept.gif"
    target.write_bytes(b"an earlier video")
    picture = np.zeros((4, 6, 3), dtype=np.uint8)
    with pytest.raises(ValueError, match="unknown video format"):
        write_video([picture], tmp_path / "x.avi", fps=10)
    with pytest.raises(ValueError, match="no pictures"):
        write_video([], target, fps=10)
    with pytest.raises(ValueError, match="must all be"):
        write_video([picture, np.zeros((5, 6, 3), dtype=np.uint8)], target, fps=10)
    with pytest.raises(ValueError, match="fps"):
        demonstration_frames(TaskConfig("peg"), fps=0)
    assert target.read_bytes() == b"an earlier video"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.gif"]
    write_video([picture, picture + 50], target, fps=10)
    from PIL import Image

    assert Image.open(target).n_frames == 2


def test_environments_render_rgb_arrays_headless():
    script = (
        "import json, gymnasium as gym, manigraph.envs\n"
        "env = gym.make('manigraph/PegInHole-v0', render_mode='rgb_array')\n"
        "env.reset(seed=0)\n"
        "a = env.render()\n"
        "env.step(env.action_space.sample())\n"
        "b = env.render()\n"
        "env.close()\n"
        "print(json.dumps([list(a.shape), str(a.dtype), float(a.std()), bool((a != b).any())]))\n"
    )
    env = {**os.environ, "MUJOCO_GL": "egl"}
    done = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    shape, dtype, std, changed = json.loads(done.stdout.strip().splitlines()[-1])
    assert shape == [480, 640, 3] and dtype == "uint8"
    assert std > 10.0, "a scene, not a blank picture"
    assert changed, "a step moves the hand"
