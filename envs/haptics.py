"""Simulated haptic sensors: wrist F/T, BioTac-like electrodes and vibration, from MuJoCo physics.

Every 100 Hz frame is built from the frame's 22 physics sub-steps (dt = 1/2200 s), read from
MuJoCo's sensor history buffers in one gather:

- **Wrist F/T** (6): the sub-step mean of the wrist force and torque, tared at the start (a real
  sensor is zeroed with the hand empty). Averaging matters: a sliding contact in MuJoCo opens for
  one step in every few (SIMULATION-NOTES), so single samples swing by +-1.5 N.
- **Electrodes** (19 per finger, plus V1, V2): a BioTac electrode's impedance rises when the skin
  over it is pressed toward the core (the conductive fluid thins there). The model: each
  electrode's touch region measures the normal contact force over its area; a fixed Gaussian
  spread over the pad (the fluid and skin carry pressure to neighbours, width
  :data:`SPREAD_RAD`) and a saturating gain turn region forces into impedance changes; shear,
  measured as the pad's tangential deflection on its springs (the skin stretching), raises the
  electrodes it pushes toward and lowers the others. Output in BioTac-like raw counts around a
  per-electrode baseline (2000-3000 of 4095).
- **Vibration** (22 per frame per finger, 2200 Hz): the fingertip accelerometer's component along
  a fixed oblique direction (a hydrophone hears all directions), high-passed at
  :data:`PAC_HIGHPASS_HZ` with a first-order filter kept across frames (the BioTac's PAC channel
  is AC coupled), in m/s^2.

Noise models (Gaussian, seeded; sd in output units, all configurable, all >= 0): F/T 0.02 N and
0.0005 N m, electrodes 3 counts, vibration 0.01 m/s^2, pose 0.1 mm and 0.001 rad. The clean values
stay available to tests through ``noise=0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from manigraph._core import HapticReadout, NonFiniteError, ShapeError
from manigraph.envs.hand import (
    ELECTRODE_GRID,
    ELECTRODES,
    FINGERS,
    V1_SOURCES,
    V2_SOURCES,
    electrode_directions,
)

SUBSTEPS = 22
FRAME_HZ = 100
PAC_HIGHPASS_HZ = 10.0
SPREAD_RAD = 0.45  # angular width of the pressure spread over the pad
ELECTRODE_GAIN = 260.0  # counts per N of spread pressure at low force
ELECTRODE_SATURATION = 1200.0  # counts: electrodes saturate as the fluid layer closes
SHEAR_GAIN = 2.0e5  # counts per m of pad deflection per unit alignment
PAC_DIRECTION = np.array([0.8, 0.36, 0.48])  # unit vector in the pad frame


@dataclass(frozen=True)
class NoiseModel:
    """Gaussian sensor noise, standard deviations in output units."""

    force: float = 0.02
    torque: float = 0.0005
    electrodes: float = 3.0
    vibration: float = 0.01
    position: float = 1e-4
    angle: float = 1e-3

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"noise.{name} must be a finite value >= 0, got {value!r}")

    @classmethod
    def none(cls) -> NoiseModel:
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def electrode_spread_matrix() -> np.ndarray:
    """(19, 19): how the force on each touch region reaches each electrode (rows: electrodes)."""
    dirs = electrode_directions()
    d = np.stack([dirs[e] for e in ELECTRODES])
    angle = np.arccos(np.clip(d @ d.T, -1.0, 1.0))
    return np.exp(-0.5 * (angle / SPREAD_RAD) ** 2)


def electrode_baselines(seed: int = 7) -> np.ndarray:
    """Per-electrode resting impedances (counts); fixed, as a sensor's calibration would be."""
    return np.random.default_rng(seed).uniform(2000.0, 3000.0, size=(len(FINGERS), 19))


def haptic_readout(
    noise: NoiseModel, slots: np.ndarray, cursor: int, tcp_pos: int, tcp_quat: int
) -> HapticReadout:
    """The per-frame read-out of this model (in manigraph's Rust core: numpy's per-call cost on
    arrays this small was ~50 us a frame), for a scene whose sensor samples lie in MuJoCo's
    history buffer at ``slots`` (22 x 81 indices: physical ring slot by block column: wrist
    force 3, torque 3, pad deflections 3 per finger, touch regions 19 per finger,
    accelerometers 3 per finger) with the rings' shared cursor at ``cursor``, and whose tcp
    position and quaternion are at ``tcp_pos`` and ``tcp_quat`` in ``sensordata``.

    Per frame and finger, with the sub-step means of the touch forces ``t`` (19) and pad
    deflection ``s`` (shear 1, shear 2): pressure ``p = spread @ t``; counts ``baseline +
    SAT (1 - exp(-GAIN p / SAT)) + SHEAR_GAIN (shear_dirs @ s) tanh(sum t)`` plus noise, and V1,
    V2 the means of :data:`V1_SOURCES`, :data:`V2_SOURCES`. PAC: the accelerometer along
    :data:`PAC_DIRECTION`, high-passed ``y[k] = a (y[k-1] + x[k] - x[k-1])`` sample by sample
    across frames (after a tare it starts from the next sample: no step into the filter).
    ``read`` takes the frame's ``HapticReadout.NOISE_DRAWS`` standard normals (wrist 6,
    electrodes 57, vibration 66, tcp position 3, angles 3); ``tare`` zeroes the wrist on the
    present frame."""
    dirs = electrode_directions()
    rc = 1.0 / (2.0 * np.pi * PAC_HIGHPASS_HZ)
    dt = 1.0 / (FRAME_HZ * SUBSTEPS)
    return HapticReadout(
        spread=electrode_spread_matrix(),
        # shear pushes the skin toward electrodes whose tangential direction matches it
        shear_dirs=np.stack([dirs[e][:2] for e in ELECTRODES]),
        baselines=electrode_baselines(),
        gain=ELECTRODE_GAIN,
        saturation=ELECTRODE_SATURATION,
        shear_gain=SHEAR_GAIN,
        pac=PAC_DIRECTION / np.linalg.norm(PAC_DIRECTION),
        highpass=rc / (rc + dt),
        v1=[ELECTRODES.index(e) for e in V1_SOURCES],
        v2=[ELECTRODES.index(e) for e in V2_SOURCES],
        noise=[
            noise.force,
            noise.torque,
            noise.electrodes,
            noise.vibration,
            noise.position,
            noise.angle,
        ],
        slots=slots,
        cursor=cursor,
        tcp_pos=tcp_pos,
        tcp_quat=tcp_quat,
    )


def electrode_array(electrodes: np.ndarray) -> np.ndarray:
    """(T, 3, 21) electrodes with V1, V2 -> (T, 3, 7, 3): the ST-HMP layout of each finger."""
    names = list(ELECTRODES) + ["V1", "V2"]
    idx = np.array([[names.index(n) for n in row] for row in ELECTRODE_GRID])
    return electrodes[:, :, idx]


def tactile_arrays(electrodes: np.ndarray, vibration: np.ndarray) -> list[np.ndarray]:
    """The four tactile arrays that ST-HMP reads (METHODS §1), from (T, 3, 21) electrodes and
    (T, 3, 22) vibration: the 7 x 3 electrode array of each finger, (T, 7, 3) each, and the
    22 x 3 vibration array of the three fingers, (T, 22, 3)."""
    electrodes, vibration = np.asarray(electrodes), np.asarray(vibration)
    fingers = len(FINGERS)
    if electrodes.ndim != 3 or electrodes.shape[1:] != (fingers, len(ELECTRODES) + 2):
        raise ShapeError(f"electrodes: expected (T, {fingers}, 21), got {electrodes.shape}")
    if vibration.shape != (len(electrodes), fingers, 22):
        raise ShapeError(
            f"vibration: expected ({len(electrodes)}, {fingers}, 22), got {vibration.shape}"
        )
    grid = electrode_array(electrodes)
    return [grid[:, f] for f in range(grid.shape[1])] + [vibration_array(vibration)]


def frame_arrays(electrodes: np.ndarray, vibration: np.ndarray) -> list[np.ndarray]:
    """One frame's tactile arrays, (3, 21) electrodes and (3, 22) vibration in."""
    return [a[0] for a in tactile_arrays(electrodes[None], vibration[None])]


#: The 15 hand regions of the contact-state templates (002 §III, METHODS §7): five per
#: fingertip over :data:`ELECTRODE_GRID` (V1, V2 left out: they only average the others).
REGION_PARTS = {
    "base": ("E1", "E7", "E11", "E2", "E12"),
    "left": ("E3", "E4", "E5"),
    "centre": ("E8", "E9"),
    "right": ("E13", "E14", "E15"),
    "tip": ("E6", "E10", "E16", "E17", "E18", "E19"),
}
REGIONS = tuple(f"{f}.{part}" for f in FINGERS for part in REGION_PARTS)


def region_activation(electrodes: np.ndarray) -> np.ndarray:
    """(T, 3, 19 or 21) electrode counts -> (T, 15) region activations on the 8-bit scale the
    templates read (0 at rest, 255 where the electrodes saturate): the mean rise over the
    region's electrodes above the sensor's resting values (its calibration, not task data),
    in units of :data:`ELECTRODE_SATURATION`."""
    e = np.asarray(electrodes, dtype=float)
    if e.ndim != 3 or e.shape[1] != len(FINGERS) or e.shape[2] < len(ELECTRODES):
        raise ShapeError(f"electrodes: expected (T, {len(FINGERS)}, 19 or 21), got {e.shape}")
    e = e[:, :, : len(ELECTRODES)]
    if not np.isfinite(e).all():
        t, f, k = np.argwhere(~np.isfinite(e))[0]
        raise NonFiniteError(f"electrodes: non-finite value at frame {t}, finger {f}, E{k + 1}")
    rise = (e - electrode_baselines()[None]) / ELECTRODE_SATURATION * 255.0
    names = list(ELECTRODES)
    cols = [
        rise[:, f, [names.index(n) for n in REGION_PARTS[part]]].mean(axis=1)
        for f in range(len(FINGERS))
        for part in REGION_PARTS
    ]
    return np.clip(np.stack(cols, axis=1), 0.0, 255.0)


def vibration_array(vibration: np.ndarray) -> np.ndarray:
    """(T, 3, 22) vibration -> (T, 22, 3): the 22 x 3 array of the three fingers (METHODS §1)."""
    return np.transpose(vibration, (0, 2, 1))
