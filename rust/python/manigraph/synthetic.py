"""A seeded, synthetic multimodal grasp-lift-place demonstration.

This stands in for recorded data until the MuJoCo task suite produces demonstrations from
physics. Its signals follow the papers' sensor set (METHODS §1) at 100 Hz:

- ``pose`` (6): end-effector position in metres and Euler angles in radians; minimum-jerk moves
  between waypoints, still in between.
- ``ft`` (6): wrist force/torque in N and N m; the object's weight loads the wrist at lift-off
  and unloads it when the object touches the table again.
- ``electrodes`` (19): BioTac-like impedance counts of one fingertip; each electrode falls with
  the grip force by its own sensitivity, as the fluid layer thins over it.
- ``vibration`` (22): the 22 PAC samples of each 10 ms frame (2200 Hz); decaying ringing after
  contact, lift-off and placing, on top of sensor noise.

Ground-truth event frames come with it, for evaluation only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

RATE_HZ = 100
PAC_PER_FRAME = 22

MODALITY_DIMS = {"pose": 6, "ft": 6, "electrodes": 19, "vibration": PAC_PER_FRAME}


@dataclass
class Demonstration:
    """One demonstration: named signal arrays of shape (T, d) and labelled events."""

    signals: dict[str, np.ndarray]
    events: list[tuple[str, int]] = field(default_factory=list)
    rate_hz: int = RATE_HZ

    @property
    def num_frames(self) -> int:
        return next(iter(self.signals.values())).shape[0]


def _min_jerk(n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def grasp_demonstration(seed: int = 0) -> Demonstration:
    """Generates one grasp-lift-place demonstration; the same seed gives the same data."""
    rng = np.random.default_rng(seed)

    def dur(nominal: int) -> int:
        return int(round(nominal * rng.uniform(0.85, 1.15)))

    phases = [
        ("reach", dur(180)),
        ("close", dur(70)),
        ("pinch", dur(90)),
        ("lift", dur(150)),
        ("hold", dur(70)),
        ("place", dur(150)),
        ("release", dur(80)),
        ("retreat", dur(130)),
    ]
    total = sum(n for _, n in phases)
    starts = np.cumsum([0] + [n for _, n in phases])[:-1]
    start_of = {name: int(s) for (name, _), s in zip(phases, starts, strict=True)}
    len_of = dict(phases)

    object_xy = np.array([0.45, 0.05]) + rng.normal(0, 0.01, 2)
    home = np.array([0.30, -0.10, 0.30])
    pregrasp = np.array([object_xy[0], object_xy[1], 0.12])
    lifted = pregrasp + np.array([0.0, 0.0, 0.15])

    # Pose: waypoints joined by minimum-jerk moves, still while the hand works.
    pos = np.empty((total, 3))
    moves = {"reach": (home, pregrasp), "lift": (pregrasp, lifted), "place": (lifted, pregrasp)}
    current = home
    for name, n in phases:
        s = start_of[name]
        if name in moves:
            a, b = moves[name]
            pos[s : s + n] = a + _min_jerk(n)[:, None] * (b - a)
            current = b
        elif name == "retreat":
            b = current + np.array([-0.10, 0.0, 0.10])
            pos[s : s + n] = current + _min_jerk(n)[:, None] * (b - current)
            current = b
        else:
            pos[s : s + n] = current
    euler = np.tile([np.pi, 0.0, rng.uniform(-0.2, 0.2)], (total, 1))
    pose = np.hstack([pos, euler]) + rng.normal(0, [2e-4] * 3 + [1e-3] * 3, (total, 6))

    # Grip force: rises at contact (close), to the pinch force, held, released.
    grip = np.zeros(total)
    contact = start_of["close"] + len_of["close"] // 2
    pinch_force = rng.uniform(4.0, 6.0)
    grip[contact : start_of["pinch"]] = 1.0
    ramp = _min_jerk(len_of["pinch"] // 3)
    p0 = start_of["pinch"]
    grip[p0 : p0 + ramp.size] = 1.0 + (pinch_force - 1.0) * ramp
    release = start_of["release"] + len_of["release"] // 3
    grip[p0 + ramp.size : release] = pinch_force

    # Wrist load: the object's weight while it is off the table.
    weight = rng.uniform(2.5, 3.5)
    load = np.zeros(total)
    lift_off = start_of["lift"] + 8
    touch_down = start_of["place"] + len_of["place"] - 6
    load[lift_off:touch_down] = weight
    ft = rng.normal(0, 0.04, (total, 6))
    ft[:, 2] -= load
    ft[:, 0] += 0.05 * grip
    ft[:, 4] += 0.02 * load

    # Electrodes: baseline counts, each falling with the grip force by its own sensitivity.
    baseline = rng.uniform(2500, 3500, 19)
    sensitivity = rng.uniform(20, 120, 19)
    electrodes = baseline - grip[:, None] * sensitivity + rng.normal(0, 4.0, (total, 19))

    # Vibration: decaying 2200 Hz ringing after each contact transient.
    t_sub = np.arange(total * PAC_PER_FRAME) / (RATE_HZ * PAC_PER_FRAME)
    vib = rng.normal(0, 1.0, t_sub.size)
    for frame, amp in ((contact, 25.0), (lift_off, 15.0), (touch_down, 30.0)):
        t0 = frame / RATE_HZ
        dt = t_sub - t0
        on = dt >= 0
        freq = rng.uniform(150, 400)
        vib[on] += amp * np.exp(-dt[on] / 0.04) * np.sin(2 * np.pi * freq * dt[on])
    vibration = vib.reshape(total, PAC_PER_FRAME)

    events = [
        ("reach_end", start_of["close"]),
        ("contact", contact),
        ("pinch_grasp", p0 + ramp.size),
        ("lift_off", lift_off),
        ("lift_end", start_of["hold"]),
        ("place_start", start_of["place"]),
        ("touch_down", touch_down),
        ("release", release),
        ("retreat_start", start_of["retreat"]),
    ]
    signals = {"pose": pose, "ft": ft, "electrodes": electrodes, "vibration": vibration}
    return Demonstration(signals=signals, events=events)
