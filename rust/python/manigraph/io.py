"""Atomic file writes and the demonstration file format.

Every file manigraph writes goes through a temporary file in the same folder and
``os.replace``, so a crash leaves either the old file or the new one, never half of one.

Demonstration files (``.npz``) hold one (T, d) float array per modality, named as in
:data:`manigraph.segmentation.MODALITIES`, and optionally ``event_names`` (strings) with
``event_frames`` (ints) for evaluation.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import zipfile
from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from manigraph._core import ConfigError, EmptyInputError
from manigraph.synthetic import Demonstration

BUNDLED_DEMO = "grasp_demo.npz"


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yields a temporary path beside ``path``; moves it into place only if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would make results unreadable to others
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_json(path: str | Path, data: Any) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")


def save_demonstration(path: str | Path, demo: Demonstration) -> None:
    arrays: dict[str, np.ndarray] = dict(demo.signals)
    arrays["event_names"] = np.array([n for n, _ in demo.events], dtype=str)
    arrays["event_frames"] = np.array([f for _, f in demo.events], dtype=np.int64)
    arrays["rate_hz"] = np.array(demo.rate_hz)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)


def load_demonstration(path: str | Path) -> Demonstration:
    """Loads a demonstration file, with errors that say which file and what is wrong."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such demonstration file") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise ConfigError(f"{path}: not a readable .npz demonstration ({e})") from None
    names = arrays.pop("event_names", np.array([], dtype=str))
    frames = arrays.pop("event_frames", np.array([], dtype=np.int64))
    rate = int(arrays.pop("rate_hz", np.array(100)))
    if len(names) != len(frames):
        raise ConfigError(f"{path}: {len(names)} event_names but {len(frames)} event_frames")
    if not arrays:
        raise EmptyInputError(f"{path}: holds no signal arrays")
    events = [(str(n), int(f)) for n, f in zip(names, frames, strict=True)]
    return Demonstration(signals=arrays, events=events, rate_hz=rate)


def bundled_demonstration() -> Demonstration:
    """The grasp-lift-place demonstration shipped with manigraph (synthetic, seed 0)."""
    ref = resources.files("manigraph") / "data" / BUNDLED_DEMO
    with resources.as_file(ref) as p:
        return load_demonstration(p)
