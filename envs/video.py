"""Videos of simulated demonstrations, rendered off-screen.

Rendering needs an OpenGL context: on a machine without a display, set ``MUJOCO_GL=egl`` (Mesa's
EGL, as Debian packages it) before MuJoCo is imported; ``manigraph video`` does so itself. Render
in a process that has not imported torch, or import ``triton`` first: PyPI's torch with a Mesa
context can crash (DEVELOPERS.md's known traps); the command runs in its own process.

GIFs are written with Pillow (a matplotlib dependency, so always there); MP4 needs the
``imageio-ffmpeg`` package. A file is written whole or not at all: frames go to a temporary file
beside it, renamed over the target once complete.
"""

from __future__ import annotations

import importlib.util
import os
import tempfile
from pathlib import Path

import numpy as np

from manigraph.envs.episodes import Episode, demonstrate
from manigraph.envs.failures import failure_case
from manigraph.envs.haptics import FRAME_HZ
from manigraph.envs.tasks import TaskConfig, TaskConfigError

FORMATS = (".gif", ".mp4")


def demonstration_frames(
    config: TaskConfig,
    seed: int = 0,
    failure: str | None = None,
    fps: float = 25.0,
    camera: str = "side",
) -> list[np.ndarray]:
    """The pictures (H, W, 3 uint8) of one seeded demonstration, ``fps`` per simulated second,
    as ``demonstrate(config, seed)`` records it; with ``failure``, in the world of that failure
    case (drawn from the same seed), which the teacher sees and the replays would not."""
    if not (np.isfinite(fps) and 0 < fps <= FRAME_HZ):
        raise ValueError(f"fps = {fps!r}: must lie in (0, {FRAME_HZ}] (the frame rate)")
    every = max(1, round(FRAME_HZ / fps))
    perturbation = None
    if failure is not None:
        perturbation = failure_case(config, failure).draw(np.random.default_rng(seed))
    pictures: list[np.ndarray] = []

    def grab(ep: Episode) -> None:
        if (ep.frames - 1) % every == 0:
            if not pictures:  # the scene is the same for every picture: check its cameras once
                names = [ep.sim.model.camera(i).name for i in range(ep.sim.model.ncam)]
                if camera not in names:
                    raise TaskConfigError(f"camera {camera!r}: the scene has {names}")
            pictures.append(render(ep, camera))

    demonstrate(config, seed, perturbation, on_frame=grab)
    return pictures


def render(ep: Episode, camera: str) -> np.ndarray:
    try:
        return ep.sim.render(camera)
    except Exception as e:  # MuJoCo raises several kinds when no GL context can be made
        raise RuntimeError(
            f"rendering failed ({e}); on a machine without a display set MUJOCO_GL=egl "
            "before importing MuJoCo"
        ) from e


def _check_format(path: Path) -> str:
    """The path's video format, if it is one this module writes with what is installed."""
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"{path}: unknown video format {suffix!r}; use one of {FORMATS}")
    if suffix == ".mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise ValueError(
            f"{path}: MP4 needs the imageio-ffmpeg package (pip install imageio-ffmpeg); "
            "or write a .gif"
        )
    return suffix


def write_video(pictures: list[np.ndarray], path: str | os.PathLike, fps: float) -> Path:
    """Writes ``pictures`` to ``path`` (.gif or .mp4) at ``fps``; returns the path."""
    path = Path(path)
    suffix = _check_format(path)
    if not pictures:
        raise ValueError(f"{path}: no pictures to write")
    shapes = {p.shape for p in pictures}
    if len(shapes) != 1 or len(next(iter(shapes))) != 3:
        raise ValueError(f"{path}: pictures must all be (H, W, 3), got shapes {sorted(shapes)}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would outlive the rename
    try:
        if suffix == ".gif":
            from PIL import Image

            images = [Image.fromarray(np.asarray(p, dtype=np.uint8)) for p in pictures]
            images[0].save(
                tmp,
                save_all=True,
                append_images=images[1:],
                duration=round(1000 / fps),
                loop=0,
            )
        else:
            import imageio_ffmpeg

            h, w = pictures[0].shape[:2]
            writer = imageio_ffmpeg.write_frames(tmp, (w, h), fps=fps, macro_block_size=1)
            writer.send(None)
            for p in pictures:
                writer.send(np.ascontiguousarray(p, dtype=np.uint8))
            writer.close()
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def save_demonstration_video(
    config: TaskConfig,
    path: str | os.PathLike,
    seed: int = 0,
    failure: str | None = None,
    fps: float = 25.0,
    camera: str = "side",
) -> Path:
    """Renders one seeded demonstration (see :func:`demonstration_frames`) to ``path``."""
    _check_format(Path(path))  # before minutes of rendering, not after
    return write_video(demonstration_frames(config, seed, failure, fps, camera), path, fps)


__all__ = ["FORMATS", "demonstration_frames", "save_demonstration_video", "write_video"]
