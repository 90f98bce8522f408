"""Demonstration datasets in HDF5, in a robomimic-like layout so users can bring their own robot's.

Layout (every array float64, T frames at 100 Hz)::

    /                      attrs: manigraph_format = "demonstrations", schema_version = 1
    data/                  attrs: total (frames), env_args (JSON: task config)
    data/demo_<i>/         attrs: num_samples, seed, success, perturbation (JSON),
                                  events (JSON [[name, frame], ...]; ground truth),
                                  motions (JSON [[name, start frame], ...])
        obs/pose           (T, 6)   tcp position (m), roll, pitch, yaw (rad)
        obs/ft             (T, 6)   wrist force (N), torque (N m), tared
        obs/electrodes     (T, 3, 21)  E1..E19, V1, V2 per finger (thumb, finger1, finger2)
        obs/vibration      (T, 3, 22)  PAC samples per finger, 2200 Hz (m/s^2, high-passed)
        obs/fingers        (T, 3)   finger closing positions (m)
        actions            (T, 9)   commanded tcp pose (6) and finger closing targets (3)
        states/object_pose (T, 6)   ground truth, for evaluation only

Files are written to a temporary file and moved into place, so a crash never leaves half of one.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from manigraph.envs.episodes import Recording
from manigraph.envs.tasks import Perturbation, TaskConfig

FORMAT = "demonstrations"
SCHEMA_VERSION = 1
OBS = ("pose", "ft", "electrodes", "vibration", "fingers")


class DatasetError(ValueError):
    """A dataset file that is not a manigraph demonstration file, or of another version."""


def save(path: str | Path, recordings: list[Recording]) -> None:
    import h5py

    from manigraph.io import atomic_path

    if not recordings:
        raise DatasetError("no recordings to save")
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["manigraph_format"] = FORMAT
        f.attrs["schema_version"] = SCHEMA_VERSION
        data = f.create_group("data")
        data.attrs["total"] = int(sum(r.num_frames for r in recordings))
        data.attrs["env_args"] = json.dumps(recordings[0].config.to_mapping())
        for i, r in enumerate(recordings):
            g = data.create_group(f"demo_{i}")
            g.attrs["num_samples"] = r.num_frames
            g.attrs["seed"] = r.seed
            g.attrs["success"] = bool(r.success)
            g.attrs["task"] = r.task
            g.attrs["config"] = json.dumps(r.config.to_mapping())
            p = r.perturbation
            g.attrs["perturbation"] = json.dumps(
                {
                    "object_offset": list(p.object_offset),
                    "object_yaw": p.object_yaw,
                    "friction_scale": p.friction_scale,
                }
            )
            g.attrs["events"] = json.dumps([[n, int(k)] for n, k in r.events])
            g.attrs["motions"] = json.dumps([[n, int(k)] for n, k in r.motions])
            obs = g.create_group("obs")
            for key in OBS:
                obs.create_dataset(key, data=getattr(r, key), compression="gzip")
            g.create_dataset("actions", data=r.actions, compression="gzip")
            g.create_group("states").create_dataset("object_pose", data=r.object_pose)


def load(path: str | Path) -> list[Recording]:
    import h5py

    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such dataset file")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise DatasetError(f"{path}: not an HDF5 file ({e})") from None
    with f:
        if f.attrs.get("manigraph_format") != FORMAT:
            raise DatasetError(f"{path}: not a manigraph demonstration file")
        version = int(f.attrs.get("schema_version", -1))
        if version != SCHEMA_VERSION:
            raise DatasetError(
                f"{path}: schema version {version}, this manigraph reads {SCHEMA_VERSION}; "
                "regenerate it with `manigraph demonstrations`"
            )
        out = []
        names = sorted(f["data"], key=lambda k: int(k.split("_")[1]))
        for name in names:
            g = f["data"][name]
            where = f"{path}:/data/{name}"
            try:
                t = int(g.attrs["num_samples"])
                arrays = {k: np.asarray(g["obs"][k], dtype=np.float64) for k in OBS}
                for k, a in arrays.items():
                    if a.shape[0] != t or not np.isfinite(a).all():
                        raise DatasetError(
                            f"{where}/obs/{k}: {a.shape[0]} rows or non-finite values"
                        )
                pert = json.loads(g.attrs["perturbation"])
                out.append(
                    Recording(
                        task=str(g.attrs["task"]),
                        config=TaskConfig.from_mapping(json.loads(g.attrs["config"]), where),
                        perturbation=Perturbation(
                            tuple(pert["object_offset"]), pert["object_yaw"], pert["friction_scale"]
                        ),
                        seed=int(g.attrs["seed"]),
                        actions=np.asarray(g["actions"], dtype=np.float64),
                        object_pose=np.asarray(g["states"]["object_pose"], dtype=np.float64),
                        events=[(n, int(k)) for n, k in json.loads(g.attrs["events"])],
                        motions=[(n, int(k)) for n, k in json.loads(g.attrs["motions"])],
                        success=bool(g.attrs["success"]),
                        **arrays,
                    )
                )
            except KeyError as e:
                raise DatasetError(f"{where}: missing {e}") from None
        return out
