"""MJCF scenes of the three tasks: grasp a cylinder, unscrew a screw, peg-in-hole with grooves.

Contact settings follow SIMULATION-NOTES (they held up for tight insertion in MuJoCo 4.0):
implicitfast, Newton, elliptic cones with impratio 10, solref 0.004 1, solimp 0.95 0.99 0.001,
no margin, and 3 noslip iterations so that a held peg or tool neither creeps nor pivots in the
grip. The timestep is 1/2200 s: one physics step per vibration sample, 22 per 10 ms frame.
Holes and grooves are built from boxes (a mesh with a hole collides as its convex hull) with
exactly coplanar floors (a 10 um step makes a flat peg hop).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from manigraph.envs.hand import (
    FINGER_BASE_Y,
    FINGER_KP,
    FINGER_LENGTH,
    FINGER_OPEN,
    FINGER_SPREAD,
    PAD_RADIUS,
    hand_actuators_xml,
    hand_sensors_xml,
    hand_xml,
)
from manigraph.envs.haptics import SUBSTEPS

TIMESTEP = 1.0 / 2200.0
#: How far the pads' inner surfaces sit from the centre line at zero closing: a pad touches a
#: held box of half-width ``w`` at closing position ``PAD_GAP - w``.
PAD_GAP = FINGER_BASE_Y - PAD_RADIUS
#: Hole width minus peg diameter that the board can be built with (m).
CLEARANCE_RANGE = (0.0002, 0.003)


@dataclass
class Scene:
    """A compiled-ready scene: MJCF, the hand's base position at joint zero, its start state."""

    xml: str
    hand_origin: np.ndarray
    fingers: np.ndarray = field(default_factory=lambda: np.full(3, FINGER_OPEN))  # start positions
    grip: np.ndarray = field(default_factory=lambda: np.full(3, FINGER_OPEN))  # closing targets
    flags: dict = field(default_factory=dict)


def _scene(name: str, hand_pos, body: str, extra_option: str = "", extra: str = "") -> str:
    return f"""
<mujoco model="manigraph_{name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP!r}" integrator="implicitfast" solver="Newton" cone="elliptic"
          impratio="10" noslip_iterations="3" {extra_option}/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <default>
    <geom solref="0.004 1" solimp="0.95 0.99 0.001" friction="0.3 0.005 0.0001" condim="3"
          contype="1" conaffinity="3"/>
    <site group="3"/>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.55 0.5 0.45" rgb2="0.5 0.45 0.4"
             width="256" height="256"/>
    <material name="table" texture="grid" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <light pos="0.3 -0.3 0.8" dir="-0.4 0.4 -1" diffuse="0.8 0.8 0.8"/>
    <light pos="-0.3 0.3 0.8" dir="0.4 -0.4 -1" diffuse="0.4 0.4 0.4"/>
    <camera name="side" pos="0.35 -0.45 0.3" xyaxes="0.79 0.61 0 -0.22 0.28 0.93"/>
    <geom name="table" type="box" size="0.4 0.4 0.02" pos="0 0 -0.02" material="table"/>
    {body}
    {hand_xml(hand_pos)}
  </worldbody>
  {extra}
  <actuator>
    {hand_actuators_xml()}
  </actuator>
  <sensor>
    {hand_sensors_xml(SUBSTEPS)}
    <framepos name="object_pos" objtype="body" objname="object"/>
    <framequat name="object_quat" objtype="body" objname="object"/>
  </sensor>
</mujoco>
"""


def quat_yaw(q: np.ndarray) -> float:
    w, x, y, z = q
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


# -- grasp -------------------------------------------------------------------------------------
CYLINDER_RADIUS = 0.025
CYLINDER_HALF_HEIGHT = 0.05


def cylinder_touch() -> np.ndarray:
    """Closing positions at which each fingertip touches the centred cylinder: the two fingers
    sit at x = +-FINGER_SPREAD, so they meet its curved side later than the thumb."""
    reach = CYLINDER_RADIUS + PAD_RADIUS
    side = np.sqrt(reach**2 - FINGER_SPREAD**2)
    return FINGER_BASE_Y - np.array([reach, side, side])


#: Friction between the cylinder and the table (the cylinder's nominal friction).
TABLE_FRICTION = 0.8


def grasp_scene(object_xy=(0.0, 0.0), friction: float = 0.8, mass: float = 0.15) -> Scene:
    x, y = object_xy
    body = f"""
    <!-- priority 2: the cylinder's surface sets the friction of its contacts with the pads. -->
    <body name="object" pos="{x:.5f} {y:.5f} {CYLINDER_HALF_HEIGHT}">
      <freejoint name="object"/>
      <geom name="cylinder" type="cylinder" size="{CYLINDER_RADIUS} {CYLINDER_HALF_HEIGHT}"
            mass="{mass}" friction="{friction} 0.005 0.0001" priority="2" rgba="0.2 0.5 0.8 1"/>
    </body>"""
    # The cylinder stands on the table with the demonstrated friction whatever its sides' is
    # (a slippery surface where it is held, not a slippery base): an explicit pair replaces
    # the dynamic contact, with the geoms' contact parameters.
    table = f"""
  <contact>
    <pair geom1="cylinder" geom2="table" condim="3" solref="0.004 1" solimp="0.95 0.99 0.001"
          friction="{TABLE_FRICTION} {TABLE_FRICTION} 0.005 0.0001 0.0001"/>
  </contact>"""
    # The hand starts 12 cm above the table, fingertips clear of the cylinder.
    origin = np.array([-0.12, 0.0, 0.12 + FINGER_LENGTH])
    return Scene(_scene("grasp", origin, body, extra=table), origin)


# -- boxes ---------------------------------------------------------------------------------------
Rect = tuple[float, float, float, float]  # x0, x1, y0, y1


def rect_minus(outer: Rect, holes: list[Rect]) -> list[Rect]:
    """Axis-aligned rectangles covering ``outer`` minus ``holes``, merged along x per y band.

    Built on the grid of every hole edge, so the pieces meet exactly: their top faces are one
    plane (a 10 um step between floor boxes makes a sliding peg hop).
    """
    xs = sorted({outer[0], outer[1], *(v for h in holes for v in h[:2])})
    ys = sorted({outer[2], outer[3], *(v for h in holes for v in h[2:])})
    xs = [x for x in xs if outer[0] <= x <= outer[1]]
    ys = [y for y in ys if outer[2] <= y <= outer[3]]
    out = []
    for y0, y1 in zip(ys[:-1], ys[1:], strict=True):
        ym = 0.5 * (y0 + y1)
        run = None
        for x0, x1 in zip(xs[:-1], xs[1:], strict=True):
            xm = 0.5 * (x0 + x1)
            solid = not any(h[0] < xm < h[1] and h[2] < ym < h[3] for h in holes)
            if solid and run is None:
                run = x0
            if not solid and run is not None:
                out.append((run, x0, y0, y1))
                run = None
        if run is not None:
            out.append((run, xs[-1], y0, y1))
    return out


def _boxes(prefix: str, rects: list[Rect], z0: float, z1: float, rgba: str) -> str:
    rows = []
    for i, (x0, x1, y0, y1) in enumerate(rects):
        rows.append(
            f'<geom name="{prefix}{i}" type="box" size="{(x1 - x0) / 2:.6f} {(y1 - y0) / 2:.6f} '
            f'{(z1 - z0) / 2:.6f}" pos="{(x0 + x1) / 2:.6f} {(y0 + y1) / 2:.6f} {(z0 + z1) / 2:.6f}" '
            f'rgba="{rgba}"/>'
        )
    return "\n      ".join(rows)


# -- peg-in-hole -------------------------------------------------------------------------------
GROOVES = ("straight", "square", "curved")
BOARD_TOP = 0.03
GROOVE_DEPTH = 0.003
GROOVE_WIDTH = 0.0095  # for a 8 mm peg: 0.75 mm of play each side
PEG_RADIUS = 0.004
PEG_PLAY = GROOVE_WIDTH / 2 - PEG_RADIUS  # the peg's centre off the groove's, at most (m)
PEG_SHAFT = 0.035  # shaft length below the handle
HANDLE_HALF = (0.03, 0.012, 0.008)
HOLE_DEPTH = 0.015
GROOVE_LEAD = 0.035  # the corner (square and curved grooves), this far before the hole
BOARD_RECT: Rect = (-0.09, 0.04, -0.07, 0.04)
#: The curved groove's S bend: it runs from x = S_BEND[0] to S_BEND[1], level at both ends,
#: and moves the groove S_BEND[2] across (its mouth at y = -GROOVE_LEAD + S_BEND[2]).
S_BEND = (-0.044, -0.008, 0.012)


def groove_path(shape: str) -> np.ndarray:
    """Groove centre line (N, 2) from its start to the hole at the origin.

    The square and curved grooves end in a corner (001 §4.1 labels "reaching the corner of the
    groove" on the curved one too): the first leg runs in +x into an end wall, the second in +y
    to the hole. The curved groove's first leg is an S bend between two level stubs.
    """
    if shape == "straight":
        return np.array([[-0.06, 0.0], [0.0, 0.0]])
    if shape == "square":
        return np.array([[-0.05, -GROOVE_LEAD], [0.0, -GROOVE_LEAD], [0.0, 0.0]])
    if shape == "curved":
        return np.concatenate(
            [[[-0.05, -GROOVE_LEAD + S_BEND[2]]], s_bend(), [[0.0, -GROOVE_LEAD], [0.0, 0.0]]]
        )
    raise ValueError(f"unknown groove shape {shape!r}; known: {list(GROOVES)}")


def groove_bend(shape: str) -> np.ndarray | None:
    """The points of ``groove_path`` between the groove's mouth and its corner (the curved
    groove's S bend, which its walls and a demonstrator's slide follow); None for a groove
    whose first leg is straight."""
    return s_bend() if shape == "curved" else None


def s_bend(n: int = 61) -> np.ndarray:
    """(n, 2) points of the curved groove's S bend: a smoothstep, level at both ends."""
    x0, x1, rise = S_BEND
    u = np.linspace(0.0, 1.0, n)
    y = -GROOVE_LEAD + rise * (1.0 - (3 * u**2 - 2 * u**3))
    return np.stack([x0 + (x1 - x0) * u, y], axis=1)


def corner_point(shape: str) -> np.ndarray | None:
    """Where the groove turns (the 'corner' event; its end wall is at +x); None if straight."""
    return None if shape == "straight" else np.array([0.0, -GROOVE_LEAD])


def _bend_walls(centre: np.ndarray, hw: float, thickness: float, z0: float) -> list[str]:
    """Box chains along both sides of a bent groove centre line (N, 2), ``hw`` from it."""
    d = np.gradient(centre, axis=0)
    normal = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.linalg.norm(d, axis=1)[:, None]
    heading = np.arctan2(d[:, 1], d[:, 0])
    # Lengthen each box by what the sharpest turn between neighbours opens at the far face.
    extra = thickness * np.tan(np.max(np.abs(np.diff(heading))) / 2) + 0.0001
    walls = []
    for side, sign in (("left", 1.0), ("right", -1.0)):
        edge = centre + sign * (hw + thickness / 2) * normal
        for i, (a, b) in enumerate(zip(edge[:-1], edge[1:], strict=True)):
            mid, step = (a + b) / 2, b - a
            walls.append(
                f'<geom name="wall_{side}{i}" type="box" size="{np.linalg.norm(step) / 2 + extra:.6f} '
                f'{thickness / 2:.6f} {GROOVE_DEPTH / 2:.6f}" pos="{mid[0]:.6f} {mid[1]:.6f} '
                f'{z0 + GROOVE_DEPTH / 2:.6f}" euler="0 0 {np.arctan2(step[1], step[0]):.6f}" '
                'rgba="0.7 0.55 0.35 1"/>'
            )
    return walls


def check_clearance(clearance: float) -> None:
    """Raises ValueError for a clearance the board cannot be built with."""
    lo, hi = CLEARANCE_RANGE
    if not (np.isfinite(clearance) and lo <= clearance <= hi):
        raise ValueError(
            f"clearance {clearance * 1000:.2f} mm is impossible: the hole must be {lo * 1000:.1f} "
            f"to {hi * 1000:.0f} mm wider than the 8 mm peg (the papers used 0.5 to 1 mm)"
        )


def hole_half_width(clearance: float) -> float:
    """Half the width of the peg board's square hole (m) for a clearance."""
    return PEG_RADIUS + clearance / 2


def peg_scene(shape: str, clearance: float, board_xy=(0.0, 0.0), friction: float = 0.3) -> Scene:
    check_clearance(clearance)
    half_hole = hole_half_width(clearance)
    hw = GROOVE_WIDTH / 2
    z_floor = BOARD_TOP - GROOVE_DEPTH
    hole: Rect = (-half_hole, half_hole, -half_hole, half_hole)
    path = groove_path(shape)
    board = BOARD_RECT
    # Floor: solid below the hole, a ring around the hole above it, the hole's bottom is the
    # solid part. Top layer: the board minus the groove.
    parts = [
        _boxes("floor_base", [board], 0.0, z_floor - HOLE_DEPTH, "0.55 0.4 0.25 1"),
        _boxes("floor", rect_minus(board, [hole]), z_floor - HOLE_DEPTH, z_floor, "0.6 0.45 0.3 1"),
    ]
    if shape == "curved":
        # Level stubs before and after the S bend. The bend's bounding box is left at floor
        # level and filled beside the groove by chains of rotated boxes (axis-aligned steps
        # would catch the peg), thick enough to cover it.
        x0, x1, rise = S_BEND
        mouth, corner = path[0], path[-2]
        legs = [(mouth, (x0, mouth[1])), ((x1, corner[1]), corner), (corner, path[-1])]
        bend = [(x0, x1, -GROOVE_LEAD - hw - 0.001, -GROOVE_LEAD + rise + hw + 0.001)]
        walls = _bend_walls(groove_bend(shape), hw, thickness=rise + 0.002, z0=z_floor)
    else:
        legs, bend, walls = list(zip(path[:-1], path[1:], strict=True)), [], []
    groove = [
        (min(a[0], b[0]) - hw, max(a[0], b[0]) + hw, min(a[1], b[1]) - hw, max(a[1], b[1]) + hw)
        for a, b in legs
    ] + bend
    parts.append(_boxes("top", rect_minus(board, groove), z_floor, BOARD_TOP, "0.7 0.55 0.35 1"))
    parts.extend(walls)
    bx, by = board_xy
    board_body = f"""
    <body name="board" pos="{bx:.5f} {by:.5f} 0">
      {"".join(p + chr(10) + "      " for p in parts)}
    </body>"""
    start = path[0] + np.array(board_xy)
    handle = HANDLE_HALF
    peg_z = BOARD_TOP + 0.05 + PEG_SHAFT + handle[2]
    peg = f"""
    <body name="object" pos="{start[0] - 0.012:.5f} {start[1]:.5f} {peg_z:.5f}">
      <freejoint name="object"/>
      <geom name="peg_handle" type="box" size="{handle[0]} {handle[1]} {handle[2]}" mass="0.03"
            friction="{max(friction, 0.8)} 0.005 0.0001" rgba="0.8 0.8 0.85 1"/>
      <geom name="peg_shaft" type="capsule" fromto="0 0 {-handle[2]} 0 0 {-handle[2] - PEG_SHAFT + PEG_RADIUS}"
            size="{PEG_RADIUS}" mass="0.02" friction="{friction} 0.005 0.0001" rgba="0.75 0.75 0.8 1"/>
      <site name="peg_tip" pos="0 0 {-handle[2] - PEG_SHAFT:.5f}" size="0.001"/>
    </body>"""
    origin = np.array([start[0] - 0.012, start[1], peg_z + FINGER_LENGTH])
    touch = PAD_GAP - handle[1]
    grip = touch + np.array([6.0, 3.0, 3.0]) / FINGER_KP
    return Scene(_scene(f"peg_{shape}", origin, board_body + peg), origin, np.full(3, touch), grip)


# -- unscrew -----------------------------------------------------------------------------------
SCREW_PITCH = 0.0005  # m per turn
BLOCK_TOP = 0.03
HEAD_HALF = 0.005  # square head, 10 mm across
HEAD_HEIGHT = 0.003
SLOT_WIDTH = 0.0012
SLOT_DEPTH = 0.0012
BLADE = (0.003, 0.0003, 0.002)  # half sizes: 6 mm x 0.6 mm blade, 4 mm tall
DRIVER_HANDLE = (0.03, 0.011, 0.01)
DRIVER_SHAFT = 0.04
SCREW_BREAKAWAY = 0.03  # N m of thread friction while tight (stiction)
SCREW_RUNNING = 0.004  # N m once it has loosened


def unscrew_scene(screw_xy=(0.0, 0.0), slot_yaw: float = 0.0, friction: float = 0.6) -> Scene:
    sx, sy = screw_xy
    hh, sw, sd = HEAD_HALF, SLOT_WIDTH / 2, SLOT_DEPTH
    z_head = BLOCK_TOP + HEAD_HEIGHT
    # The head: two jaws either side of the slot and the slot's floor, all boxes.
    head = f"""
      <geom name="head_a" type="box" size="{hh} {(hh - sw) / 2:.6f} {HEAD_HEIGHT / 2}"
            pos="0 {(hh + sw) / 2:.6f} {-HEAD_HEIGHT / 2}" rgba="0.7 0.7 0.72 1" friction="{friction} 0.005 0.0001"/>
      <geom name="head_b" type="box" size="{hh} {(hh - sw) / 2:.6f} {HEAD_HEIGHT / 2}"
            pos="0 {-(hh + sw) / 2:.6f} {-HEAD_HEIGHT / 2}" rgba="0.7 0.7 0.72 1" friction="{friction} 0.005 0.0001"/>
      <geom name="head_floor" type="box" size="{hh} {sw:.6f} {(HEAD_HEIGHT - sd) / 2:.6f}"
            pos="0 0 {-sd - (HEAD_HEIGHT - sd) / 2:.6f}" rgba="0.6 0.6 0.62 1" friction="{friction} 0.005 0.0001"/>"""
    body = f"""
    <body name="block" pos="{sx:.5f} {sy:.5f} 0">
      <geom name="block" type="box" size="0.04 0.04 {BLOCK_TOP / 2}" pos="0 0 {BLOCK_TOP / 2}" rgba="0.5 0.45 0.4 1"/>
      <body name="screw" pos="0 0 {z_head:.5f}" euler="0 0 {slot_yaw:.6f}">
        <joint name="screw_turn" type="hinge" axis="0 0 1" frictionloss="{SCREW_BREAKAWAY}" damping="0.0005" armature="0.0001"/>
        <joint name="screw_rise" type="slide" axis="0 0 1" range="0 0.004" solreflimit="0.002 1" armature="0.001"/>
        <inertial pos="0 0 -0.005" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        {head}
      </body>
    </body>"""
    # Unscrewing (counter-clockwise seen from above, positive yaw) raises the screw by the pitch.
    equality = f"""
  <equality>
    <joint joint1="screw_rise" joint2="screw_turn" polycoef="0 {SCREW_PITCH / (2 * np.pi):.10f} 0 0 0"
           solref="0.002 1"/>
  </equality>"""
    handle, bl = DRIVER_HANDLE, BLADE
    driver_z = z_head + 0.03 + bl[2] * 2 + DRIVER_SHAFT + handle[2]
    driver = f"""
    <body name="object" pos="{sx:.5f} {sy:.5f} {driver_z:.5f}">
      <freejoint name="object"/>
      <geom name="driver_handle" type="box" size="{handle[0]} {handle[1]} {handle[2]}" mass="0.04"
            friction="1.0 0.005 0.0001" rgba="0.85 0.2 0.15 1"/>
      <geom name="driver_shaft" type="cylinder" fromto="0 0 {-handle[2]} 0 0 {-handle[2] - DRIVER_SHAFT}"
            size="0.0025" mass="0.01" rgba="0.75 0.75 0.8 1"/>
      <geom name="driver_blade" type="box" size="{bl[0]} {bl[1]} {bl[2]}"
            pos="0 0 {-handle[2] - DRIVER_SHAFT - bl[2]:.5f}" mass="0.002" friction="{friction} 0.005 0.0001" rgba="0.6 0.6 0.65 1"/>
      <site name="driver_tip" pos="0 0 {-handle[2] - DRIVER_SHAFT - 2 * bl[2]:.5f}" size="0.001"/>
    </body>"""
    origin = np.array([sx, sy, driver_z + FINGER_LENGTH])
    touch = PAD_GAP - handle[1]
    grip = touch + np.array([8.0, 4.0, 4.0]) / FINGER_KP
    xml = _scene("unscrew", origin, body + driver, 'jacobian="dense"', equality)
    xml = xml.replace("<compiler", '<option><flag diagexact="enable"/></option>\n  <compiler', 1)
    return Scene(xml, origin, np.full(3, touch), grip)
