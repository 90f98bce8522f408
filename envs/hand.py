"""The simulated hand: a three-finger gripper on a 6-DOF Cartesian base, with BioTac-like fingertips.

It stands in for the papers' Barrett WAM with a BarrettHand and BioTacs. The base is six joints
(x, y, z slides, then yaw, pitch, roll hinges) driven by position servos, which act as a
Cartesian impedance: the force toward a target is ``kp * (target - q) - kv * qdot``, so a desired
contact force is commanded by setting the target ``F / kp`` beyond the surface (the
force-position control of METHODS §4). The hand is gravity compensated; the wrist force/torque
sensor sits between the last base joint and the palm, so it sees the weight of what the hand
holds and every contact of the fingers or a held tool.

Fingers: a thumb on the palm's -y side and two fingers at x = +-FINGER_SPREAD on the +y side,
each a slide joint closing toward the palm's centre line, driven by a stiff position servo with a
force limit (as a BarrettHand finger is): the grip force is set by how far the closing target
lies past the contact, ``FINGER_KP`` N per metre. (Force-controlled fingers make a grasp with no
stiffness along the pinch: a held peg floats sideways whenever the groove resists it.) Each fingertip is a
pad body on three stiff slide joints (normal and two shear directions): the pad's deflection is
the skin stretch that BioTac electrodes feel under shear. 19 touch regions on the pad (sites) in
the layout of :data:`ELECTRODE_GRID` measure the normal contact force over each electrode's area.

Every length is in metres, every mass in kilograms.
"""

from __future__ import annotations

import numpy as np

#: Finger names, in the order of every per-finger array (thumb first).
FINGERS = ("thumb", "finger1", "finger2")

#: Base joints, in the order of the pose target (x, y, z, yaw, pitch, roll).
BASE_JOINTS = ("base_x", "base_y", "base_z", "base_yaw", "base_pitch", "base_roll")

#: Translational / rotational servo stiffness of the base (N/m, N m/rad).
BASE_KP_LINEAR = 2000.0
BASE_KP_ANGULAR = 40.0

FINGER_SPREAD = 0.022  # x offset of the two fingers on the +y side
FINGER_BASE_Y = 0.045  # |y| of each finger's slide at zero closing
FINGER_LENGTH = 0.07  # palm to fingertip centre
PAD_RADIUS = 0.009  # BioTac-sized fingertip
FINGER_TRAVEL = (-0.03, 0.08)  # closing slide range from the open position
MAX_GRIP_FORCE = 15.0  # N per finger
FINGER_KP = 1000.0  # N/m
FINGER_OPEN = -0.02  # closing target that holds a finger open

#: The 7 x 3 array of one fingertip that ST-HMP reads (METHODS §1): rows run from the finger's
#: base toward its tip, columns across the pad (left, centre, right). The 19 electrodes keep
#: their neighbours adjacent; V1 and V2 are the virtual electrodes of METHODS §1 and sit between
#: the electrodes they average (V1 between E2/E3 and E12/E13, V2 between E3/E5 and E13/E15).
ELECTRODE_GRID = (
    ("E1", "E7", "E11"),
    ("E2", "V1", "E12"),
    ("E3", "E8", "E13"),
    ("E4", "V2", "E14"),
    ("E5", "E9", "E15"),
    ("E6", "E10", "E16"),
    ("E17", "E18", "E19"),
)
ELECTRODES = tuple(f"E{i}" for i in range(1, 20))
V1_SOURCES = ("E17", "E18", "E12", "E2", "E13", "E3")
V2_SOURCES = ("E17", "E18", "E15", "E5", "E13", "E3")

# Where each electrode sits on the pad: grid row -> polar angle from the pad's contact normal
# along the finger, column -> angle across it. Rows span +-54 degrees, columns +-40 degrees.
_ROW_ANGLES = np.deg2rad(np.linspace(-54.0, 54.0, 7))
_COL_ANGLES = np.deg2rad(np.array([-40.0, 0.0, 40.0]))


def electrode_directions() -> dict[str, np.ndarray]:
    """Unit vectors, in the pad frame (+z = contact normal, +x = toward the tip), per electrode."""
    out = {}
    for r, row in enumerate(ELECTRODE_GRID):
        for c, name in enumerate(row):
            if not name.startswith("E"):
                continue
            a, b = _ROW_ANGLES[r], _COL_ANGLES[c]
            v = np.array([np.sin(a) * np.cos(b), np.sin(b), np.cos(a) * np.cos(b)])
            out[name] = v / np.linalg.norm(v)
    return out


def _finger_xml(name: str, x: float, side: float) -> str:
    """One finger: ``side`` = -1 for the thumb (on -y, closing toward +y), +1 for the others."""
    y0 = side * FINGER_BASE_Y
    # The pad frame: +z points toward the palm's centre line (the contact normal when closed),
    # +x down the finger toward its tip, +y = z cross x.
    xyaxes = "0 0 -1 -1 0 0" if side < 0 else "0 0 -1 1 0 0"
    sites = []
    for e, d in electrode_directions().items():
        p = d * PAD_RADIUS
        sites.append(
            f'<site name="{name}_{e}" type="ellipsoid" size="0.0045 0.0045 0.004" '
            f'pos="{p[0]:.6f} {p[1]:.6f} {p[2]:.6f}" zaxis="{d[0]:.6f} {d[1]:.6f} {d[2]:.6f}" '
            'group="4" rgba="1 0.6 0 0.3"/>'
        )
    sites_xml = "\n            ".join(sites)
    return f"""
      <body name="{name}" pos="{x:.4f} {y0:.4f} 0" gravcomp="1">
        <joint name="{name}_close" type="slide" axis="0 {-side:.0f} 0" range="{FINGER_TRAVEL[0]} {FINGER_TRAVEL[1]}"
               damping="6" armature="0.02"/>
        <geom name="{name}_link" type="capsule" fromto="0 0 -0.005 0 0 {-(FINGER_LENGTH - 0.012):.4f}"
              size="0.007" mass="0.05" rgba="0.25 0.25 0.3 1" contype="2" conaffinity="1"/>
        <body name="{name}_pad" pos="0 0 {-FINGER_LENGTH:.4f}" xyaxes="{xyaxes}" gravcomp="1">
          <joint name="{name}_pad_n" type="slide" axis="0 0 1" stiffness="3000" damping="4" range="-0.002 0.002" armature="0.002"/>
          <joint name="{name}_pad_s1" type="slide" axis="1 0 0" stiffness="1500" damping="3" range="-0.002 0.002" armature="0.002"/>
          <joint name="{name}_pad_s2" type="slide" axis="0 1 0" stiffness="1500" damping="3" range="-0.002 0.002" armature="0.002"/>
          <geom name="{name}_tip" type="sphere" size="{PAD_RADIUS}" mass="0.01" rgba="0.9 0.75 0.5 1"
                friction="1.0 0.01 0.0001" condim="4" contype="2" conaffinity="1" priority="1"/>
          <site name="{name}_accel" pos="0 0 0" size="0.002"/>
            {sites_xml}
        </body>
      </body>"""


def hand_xml(base_pos: tuple[float, float, float]) -> str:
    """The hand's bodies (for ``<worldbody>``); joints start at zero = ``base_pos``, palm down."""
    fingers = "".join(
        [
            _finger_xml("thumb", 0.0, -1.0),
            _finger_xml("finger1", -FINGER_SPREAD, 1.0),
            _finger_xml("finger2", FINGER_SPREAD, 1.0),
        ]
    )
    bx, by, bz = base_pos
    return f"""
    <body name="base" pos="{bx} {by} {bz}" gravcomp="1">
      <joint name="base_x" type="slide" axis="1 0 0" range="-0.4 0.4" damping="1"/>
      <joint name="base_y" type="slide" axis="0 1 0" range="-0.4 0.4" damping="1"/>
      <joint name="base_z" type="slide" axis="0 0 1" range="-0.3 0.3" damping="1"/>
      <joint name="base_yaw" type="hinge" axis="0 0 1" range="-3.2 3.2" damping="0.05"/>
      <joint name="base_pitch" type="hinge" axis="0 1 0" range="-1.0 1.0" damping="0.05"/>
      <joint name="base_roll" type="hinge" axis="1 0 0" range="-1.0 1.0" damping="0.05"/>
      <geom type="box" size="0.02 0.02 0.01" pos="0 0 0.04" mass="0.8" rgba="0.4 0.4 0.45 1" contype="0" conaffinity="0"/>
      <inertial pos="0 0 0.04" mass="0.8" diaginertia="0.002 0.002 0.002"/>
      <body name="palm" pos="0 0 0" gravcomp="1">
        <site name="wrist" pos="0 0 0.02" size="0.004"/>
        <site name="tcp" pos="0 0 {-FINGER_LENGTH:.4f}" size="0.003" rgba="1 0 0 0.5" group="3"/>
        <geom name="palm" type="box" size="0.035 0.055 0.012" pos="0 0 0.005" mass="0.3" rgba="0.35 0.35 0.4 1" contype="2" conaffinity="1"/>
        {fingers}
      </body>
    </body>"""


def hand_actuators_xml() -> str:
    lin, ang = BASE_KP_LINEAR, BASE_KP_ANGULAR
    # Critically damped for the ~1.3 kg the base carries; the rotations for ~0.01 kg m^2.
    kv_lin, kv_ang = 2.0 * np.sqrt(lin * 1.3), 2.0 * np.sqrt(ang * 0.01)
    rows = []
    for j in BASE_JOINTS:
        kp, kv = (lin, kv_lin) if j in ("base_x", "base_y", "base_z") else (ang, kv_ang)
        rows.append(f'<position name="{j}" joint="{j}" kp="{kp}" kv="{kv:.3f}"/>')
    for f in FINGERS:
        rows.append(
            f'<position name="{f}" joint="{f}_close" kp="{FINGER_KP}" kv="8" '
            f'forcerange="{-MAX_GRIP_FORCE} {MAX_GRIP_FORCE}" ctrlrange="{FINGER_TRAVEL[0]} '
            f'{FINGER_TRAVEL[1]}"/>'
        )
    return "\n    ".join(rows)


def hand_sensors_xml(substeps: int) -> str:
    """Sensors; the multi-rate ones keep ``substeps`` samples of history (one frame)."""
    h = f'nsample="{substeps}"'
    rows = [
        f'<force name="wrist_force" site="wrist" {h}/>',
        f'<torque name="wrist_torque" site="wrist" {h}/>',
        '<framepos name="tcp_pos" objtype="site" objname="tcp"/>',
        '<framequat name="tcp_quat" objtype="site" objname="tcp"/>',
    ]
    for f in FINGERS:
        rows.append(f'<accelerometer name="{f}_accel" site="{f}_accel" {h}/>')
        for j in ("n", "s1", "s2"):
            rows.append(f'<jointpos name="{f}_pad_{j}" joint="{f}_pad_{j}" {h}/>')
        for e in ELECTRODES:
            rows.append(f'<touch name="{f}_{e}" site="{f}_{e}" {h}/>')
    return "\n    ".join(rows)
