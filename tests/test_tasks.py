"""The MuJoCo task suite: physics events, sensors, failures, determinism, datasets, bad input."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from manigraph.envs import dataset
from manigraph.envs.control import Motion, rotation
from manigraph.envs.episodes import Episode, demonstrate, extract_events
from manigraph.envs.exploration import Skill, execute, explore
from manigraph.envs.haptics import NoiseModel, electrode_array, vibration_array
from manigraph.envs.scenes import (
    BOARD_TOP,
    GROOVE_DEPTH,
    GROOVE_WIDTH,
    HANDLE_HALF,
    PEG_RADIUS,
    PEG_SHAFT,
    groove_path,
    rect_minus,
)
from manigraph.envs.tasks import Perturbation, Polyline, TaskConfig, TaskConfigError

NOMINAL = {
    "grasp": ("finger_contact", "grasp", "lift_off", "squeeze", "touch_down", "release"),
    "unscrew": ("tip_contact", "insertion", "loosen"),
    "peg-straight": ("surface_contact", "groove_entry", "hole_top", "hole_bottom"),
    "peg-square": ("surface_contact", "groove_entry", "corner", "hole_top", "hole_bottom"),
    "peg-curved": ("surface_contact", "groove_entry", "corner", "hole_top", "hole_bottom"),
}


def config_for(name: str) -> TaskConfig:
    if name.startswith("peg-"):
        return TaskConfig("peg", groove=name.split("-")[1])
    return TaskConfig(name)


@pytest.fixture(scope="module")
def nominal():
    return {name: demonstrate(config_for(name), seed=1) for name in NOMINAL}


@pytest.mark.parametrize("name", list(NOMINAL))
def test_nominal_demonstration_has_every_event_in_order_and_succeeds(nominal, name):
    rec = nominal[name]
    assert rec.success
    assert [e for e, _ in rec.events] == list(NOMINAL[name])
    frames = [f for _, f in rec.events]
    assert frames == sorted(frames) and len(set(frames)) == len(frames)


def test_signal_shapes_and_rates(nominal):
    rec = nominal["grasp"]
    t = rec.num_frames
    assert rec.pose.shape == (t, 6) and rec.ft.shape == (t, 6)
    assert rec.electrodes.shape == (t, 3, 21) and rec.vibration.shape == (t, 3, 22)
    assert rec.actions.shape == (t, 9) and rec.object_pose.shape == (t, 6)
    assert electrode_array(rec.electrodes).shape == (t, 3, 7, 3)
    assert vibration_array(rec.vibration).shape == (t, 22, 3)
    sig = rec.signals()
    assert {k: v.shape[1] for k, v in sig.items()} == {
        "pose": 6,
        "ft": 6,
        "electrodes": 57,
        "vibration": 66,
    }
    # 100 Hz frames: the commanded lift of ~15 cm over ~2 s shows up at the right pace.
    lift = dict(rec.motions)["lift"]
    assert 0.10 < rec.pose[lift + 250, 2] - rec.pose[lift, 2] < 0.2


def _window_change(x: np.ndarray, frame: int, width: int = 15) -> float:
    # The ground-truth edge may trail the physical event by a few frames (debouncing).
    before = x[frame - width - 10 : frame - 10].mean(axis=0)
    after = x[frame + 3 : frame + 3 + width].mean(axis=0)
    return float(np.abs(after - before).max())


#: Events the electrodes barely see (~3x their noise): the screw breaking loose changes the
#: torque the blade transmits, not how hard it presses; the BioTac's PAC channel hears the
#: stick-slip and the wrist the torque drop.
NOT_IN_ELECTRODES = {("unscrew", "loosen")}


@pytest.mark.parametrize("name", list(NOMINAL))
def test_events_are_visible_in_the_electrodes(nominal, name):
    """Each event moves the electrodes well past their noise (measured before the event), but
    for the ones in NOT_IN_ELECTRODES, which show in the vibration and the wrist F/T."""
    rec = nominal[name]
    elec = rec.electrodes[:, :, :19].reshape(rec.num_frames, -1)
    for event, frame in rec.events:
        # Frame-to-frame noise before the event (differences ignore slow ramps of a motion).
        noise_e = np.diff(elec[frame - 50 : frame - 20], axis=0).std(axis=0).max() + 1.0
        if (name, event) not in NOT_IN_ELECTRODES:
            change = _window_change(elec, frame) / noise_e
            assert change > 5, f"{name}: {event} at frame {frame}: electrodes {change:.1f}x noise"
            continue
        noise_f = np.diff(rec.ft[frame - 50 : frame - 20], axis=0).std(axis=0).max() + 0.01
        vib = np.abs(rec.vibration[frame - 10 : frame + 6]).max()
        quiet = np.abs(rec.vibration[frame - 50 : frame - 20]).max() + 0.05
        assert vib > 5 * quiet, f"{name}: {event} at frame {frame} not heard in the vibration"
        assert _window_change(rec.ft, frame) > 5 * noise_f, f"{name}: {event} not in the F/T"


def test_grasp_contact_events_show_in_the_electrodes(nominal):
    rec = nominal["grasp"]
    ev = dict(rec.events)
    thumb = rec.electrodes[:, 0, :19].mean(axis=1)
    fingers = rec.electrodes[:, 1:, :19].mean(axis=(1, 2))
    assert thumb[ev["finger_contact"] + 10] - thumb[ev["finger_contact"] - 10] > 30
    assert fingers[ev["grasp"] + 10] - fingers[ev["grasp"] - 10] > 30
    # The squeeze at the top, the lift's end, presses every pad harder.
    assert thumb[ev["squeeze"] + 10] - thumb[ev["squeeze"] - 10] > 30
    assert fingers[ev["squeeze"] + 10] - fingers[ev["squeeze"] - 10] > 30
    assert thumb[ev["release"] + 20] - thumb[ev["release"] - 10] < -30


def test_a_slippery_pinch_is_a_weak_grasp_in_ground_truth():
    """The slip failure's pinch touches like a firm one; ground truth tells them apart by
    whether its friction can carry the cylinder (evaluation only, not an event)."""
    cfg = TaskConfig("grasp")
    for scale, weak in ((1.0, False), (0.08, True)):
        ep = Episode(cfg, Perturbation(friction_scale=scale), seed=0)
        try:
            motions = ep.task.demonstration(ep.sim, ep.scene, np.random.default_rng(0))
            for m in motions[:3]:  # reach, close one finger, pinch
                ep.run(m)
            state = ep.task.contact_state(ep.sim)
        finally:
            ep.close()
        assert state["grasp"] and state["weak_grasp"] is weak, (scale, state)


def test_a_cylinder_lifted_by_its_edge_is_tilted_in_ground_truth():
    """The off-centre pinch (the grasp's failure case) holds the cylinder by its edge, and
    lifting tips it over: ground truth says ``tilted`` (evaluation only, not an event), which
    the demonstrated pinch and lift never are."""
    cfg = TaskConfig("grasp")
    nominal = Episode(cfg, seed=0)
    try:
        # Motions for the cylinder where it stands nominally, as the learned graph replays them.
        motions = nominal.task.demonstration(nominal.sim, nominal.scene, np.random.default_rng(0))
        for m in motions[:4]:  # reach, close one finger, pinch, lift
            nominal.run(m)
        assert nominal.contact_state()["lift_off"]
        assert not any(s["tilted"] for s in nominal.contact_states())
    finally:
        nominal.close()
    off = Episode(cfg, Perturbation(object_offset=(0.021, 0.0)), seed=0)
    try:
        for m in motions[:4]:
            off.run(m)
        assert not off.contact_states()[0]["tilted"]  # it stood upright before the pinch
        assert off.contact_state()["tilted"]
        assert not off.recording_success()
    finally:
        off.close()


def test_peg_enters_the_hole_and_never_the_surface(nominal):
    rec = nominal["peg-straight"]
    ev = dict(rec.events)
    tip_drop = rec.object_pose[:, 2]
    # Before the groove the peg rests on the surface, at most 0.1 mm into it.
    on_surface = tip_drop[ev["surface_contact"] + 5 : ev["groove_entry"] - 5]
    handle_to_tip = 0.008 + 0.035
    assert on_surface.min() - handle_to_tip > BOARD_TOP - 1e-4
    # and at the end it sits ~15 mm below the groove floor, in the hole.
    assert tip_drop[-1] - handle_to_tip < BOARD_TOP - GROOVE_DEPTH - 0.014


@pytest.mark.parametrize("name", ["peg-square", "peg-curved"])
def test_the_peg_follows_a_cornered_groove_and_presses_into_its_end_wall(nominal, name):
    """The demonstrator traces the groove (the curved one's S bend in one motion) with the tip
    inside the groove's width, and pushes into the corner's end wall: the wall pushing back is
    the corner's event, the wrist's Fx steps up there (before this, a demonstration stopped short
    of the corner and the only change was the slide's vibration ending, 0.2 s early)."""
    rec = nominal[name]
    ev = dict(rec.events)
    board = np.asarray(rec.perturbation.object_offset)
    path = Polyline(groove_path(name.split("-")[1]) + board)
    down = np.array([0.0, 0.0, -(HANDLE_HALF[2] + PEG_SHAFT)])  # the body's origin to the tip
    tips = [p[:3] + rotation(*p[3:]) @ down for p in rec.object_pose]
    # From just past the groove's mouth (the path starts a half width inside it) to the hole.
    off_path = [path.distance(t) for t in tips[ev["groove_entry"] + 20 : ev["hole_top"]]]
    assert max(off_path) < GROOVE_WIDTH / 2 - PEG_RADIUS + 0.00075
    fx, k = rec.ft[:, 0], ev["corner"]
    assert fx[k + 2 : k + 12].mean() > fx[k - 15 : k - 5].mean() + 0.5


def test_cornered_grooves_recover_by_retries_the_straight_one_in_steps():
    """A peg beside a cornered groove's first leg is recovered by a retry of the failed slide,
    displaced (``PegTask.CORNERED_RETRY``): along and across, the peg held as it is, not turned,
    not up or down."""
    from manigraph.envs.tasks import make_task

    assert make_task(config_for("peg-straight")).recovery_kind == "recovery"
    for name in ("peg-square", "peg-curved"):
        task = make_task(config_for(name))
        assert task.recovery_kind == "retry"
        extents = task.retry_extents
        assert extents.grip == 0.0 and extents.yaw == 0.0 and extents.displacement[2] == 0.0
        assert extents.displacement[1] >= 0.011  # across: the board moves up to 11 mm


def test_a_motion_through_waypoints_passes_them_without_stopping():
    ep = Episode(config_for("peg-straight"), seed=0)
    try:
        start = ep.controller.pose.copy()
        target = start + np.array([0.03, 0.0, 0.0, 0, 0, 0])
        waypoint = start[:2] + np.array([0.015, 0.01])
        ep.run(Motion("trace", target, 1.0, ep.scene.grip, waypoints=waypoint[None]))
        xy = np.array(ep.recording().actions)[:, :2]  # the commanded tcp positions
    finally:
        ep.close()
    nearest = int(np.argmin(np.linalg.norm(xy - waypoint, axis=1)))
    assert np.linalg.norm(xy[nearest] - waypoint) < 0.0005
    speed = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    assert speed[nearest] > 0.5 * speed.max()  # it passes the waypoint at speed
    assert np.allclose(xy[-1], target[:2])


def test_bad_waypoints_are_rejected_when_the_motion_is_made():
    from manigraph import NonFiniteError, ShapeError

    target = np.zeros(6)
    with pytest.raises(ShapeError, match=r"waypoints of shape \(2, 3\)"):
        Motion("trace", target, 1.0, waypoints=np.zeros((2, 3)))
    with pytest.raises(NonFiniteError, match="non-finite waypoint"):
        Motion("trace", target, 1.0, waypoints=np.array([[0.0, np.nan]]))


@pytest.mark.parametrize(
    ("name", "perturbation", "missing"),
    [
        ("grasp", Perturbation(friction_scale=0.08), "squeeze"),  # slips out: never up there
        ("grasp", Perturbation(object_offset=(0.021, 0.0)), "grasp"),  # one finger misses
        ("peg-straight", Perturbation(object_offset=(0.0, 0.009)), "groove_entry"),  # misses it
        ("peg-square", Perturbation((0.004, 0.0), friction_scale=3.0), "corner"),  # jams
        ("unscrew", Perturbation(object_offset=(0.008, 0.0)), "insertion"),  # misses the head
        ("unscrew", Perturbation(object_yaw=np.pi / 2), "insertion"),  # twists without insertion
    ],
)
def test_perturbations_unknown_to_the_replay_produce_the_papers_failures(
    name, perturbation, missing
):
    cfg = config_for(name)
    nominal = Episode(cfg, seed=0)
    motions = nominal.task.demonstration(nominal.sim, nominal.scene, np.random.default_rng(0))
    nominal.close()
    ep = Episode(cfg, perturbation, seed=0)
    for m in motions:
        ep.run(m)
    rec = ep.recording()
    assert not rec.success
    assert missing not in dict(rec.events)


def test_over_groove_says_whether_the_peg_is_inside_the_grooves_width():
    path = Polyline(np.array([[-0.06, 0.0], [0.0, 0.0], [0.0, 0.03]]))
    assert path.distance((-0.03, 0.002)) == pytest.approx(0.002)
    assert path.distance((0.003, -0.004)) == pytest.approx(0.005)
    assert path.distance((0.001, 0.02)) == pytest.approx(0.001)
    cfg = config_for("peg-straight")
    ep = Episode(cfg, seed=0)
    try:
        motions = ep.task.demonstration(ep.sim, ep.scene, np.random.default_rng(0))
        seen = []
        for m in motions:
            ep.run(m)
            seen.append((m.name, ep.contact_state()["over_groove"]))
        rec = ep.recording()
    finally:
        ep.close()
    assert rec.success
    # On the surface before the groove it is not over the groove; sliding in it and in the hole
    # it is.
    assert dict(seen)["touch"] is False
    assert seen[-1] == ("insert", True) and seen[-2][1] is True


def test_at_hole_says_the_tip_is_over_the_holes_mouth_not_short_of_it_in_the_groove():
    cfg = config_for("peg-straight")
    planned = Episode(cfg, seed=0)  # the teacher aims where the board was demonstrated
    motions = planned.task.demonstration(planned.sim, planned.scene, np.random.default_rng(0))
    planned.close()
    seen = {}
    # The board 8 mm further along the groove: the slide stops in the groove short of the hole.
    for offset in (0.0, 0.008):
        ep = Episode(cfg, Perturbation(object_offset=(offset, 0.0)), seed=0)
        try:
            for m in motions[:-1]:  # up to the end of the slide, before the insert
                ep.run(m)
                seen.setdefault(offset, []).append((m.name, ep.contact_state()))
        finally:
            ep.close()
    touched, slid = seen[0.0][1][1], seen[0.0][-1][1]
    assert not touched["at_hole"]  # on the surface before the groove
    assert slid["at_hole"] and slid["hole_top"]
    short = seen[0.008][-1][1]
    assert short["over_groove"] and not short["at_hole"] and not short["hole_top"]


def test_head_edge_says_the_blade_rests_on_the_heads_end_not_across_its_top():
    cfg = config_for("unscrew")
    planned = Episode(cfg, seed=0)  # the teacher aims where the screw was demonstrated
    approach, touch = planned.task.demonstration(
        planned.sim, planned.scene, np.random.default_rng(0)
    )[:2]
    planned.close()
    seen = {}
    for offset in (0.0, 0.007):
        ep = Episode(cfg, Perturbation(object_offset=(offset, 0.0)), seed=0)
        try:
            ep.run(approach)
            ep.run(touch)
            seen[offset] = (ep.contact_state(), ep.contact_states())
        finally:
            ep.close()
    (nominal, nominal_all), (missed, missed_all) = seen[0.0], seen[0.007]
    assert nominal["tip_contact"] and not nominal["head_edge"]
    assert missed["tip_contact"] and missed["head_edge"]  # touch alone reads the same
    assert not any(s["head_edge"] for s in nominal_all)
    assert not any(s["head_edge"] and not s["tip_contact"] for s in missed_all)


def test_a_screw_is_loosened_only_when_turned_the_unscrewing_way():
    """A blade walked off the slot turns the screw back, rubbing the head's side like a gear:
    that screw is tighter, not loose, however far it turned."""
    ep = Episode(config_for("unscrew"), seed=0)
    try:
        turn = ep.sim.model.joint("screw_turn").qposadr[0]
        for angle, loose in ((0.9, True), (0.3, False), (-0.9, False)):
            ep.sim.data.qpos[turn] = angle
            assert ep.task.success(ep.sim, {}) == loose
            assert ep.task.contact_state(ep.sim)["loosen"] == (angle > 0)
    finally:
        ep.close()


def test_same_seed_same_signals_other_seed_other_signals():
    cfg = TaskConfig("peg", groove="straight")

    def short(seed):
        ep = Episode(cfg, seed=seed)
        for m in ep.task.demonstration(ep.sim, ep.scene, np.random.default_rng(seed))[:2]:
            ep.run(m)
        return ep.recording()

    a, b, c = short(3), short(3), short(4)
    for key in ("pose", "ft", "electrodes", "vibration"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    assert not np.array_equal(a.ft, c.ft)


def test_skill_retry_raises_the_force_until_the_goal_fires():
    ep = Episode(TaskConfig("peg", groove="straight"), seed=0)
    motions = ep.task.demonstration(ep.sim, ep.scene, np.random.default_rng(0))
    ep.run(motions[0])
    skill = Skill.from_motion(motions[1], ep.controller.pose)
    skill.offset[2] += 0.0021  # aim 0.1 mm above the surface: the push is the force alone
    skill.force = np.array([0.0, 0.0, -0.5])
    skill.duration = 0.3
    # The goal: a press of more than 2 N on the wrist, which needs more than the skill's 0.5 N.
    outcome = execute(ep, skill, goal=lambda f: f.ft[2] < -2.0, max_retries=4)
    assert outcome.goal_reached and outcome.attempts >= 2


def test_exploration_rests_then_moves_5_mm_along_the_tangential_axes_and_returns():
    from manigraph.envs.exploration import AXES, REST

    ep = Episode(TaskConfig("grasp"), seed=0)
    start = ep.controller.pose.copy()
    first, last = explore(ep)
    rec = ep.recording()
    rest = int(round(REST * 100))
    assert last - first == rest + 4 * len(AXES) * 25
    assert np.abs(rec.pose[first : first + rest, :3] - start[:3]).max() < 0.0015
    moved = np.abs(rec.pose[first + rest : last, :3] - start[:3]).max(axis=0)
    np.testing.assert_allclose(
        moved[list(AXES)], 0.005, atol=0.0015
    )  # the tcp frame is the world's
    assert moved[2] < 0.0015
    np.testing.assert_allclose(rec.pose[last - 1, :3], start[:3], atol=0.001)


def test_hdf5_round_trip_and_layout(tmp_path, nominal):
    recs = [nominal["grasp"], nominal["unscrew"]]
    path = tmp_path / "demos.h5"
    dataset.save(path, recs)
    with h5py.File(path) as f:
        assert f.attrs["manigraph_format"] == "demonstrations"
        assert f["data/demo_0/obs/electrodes"].shape == recs[0].electrodes.shape
        assert json.loads(f["data/demo_1/"].attrs["events"])[0][0] == "tip_contact"
    back = dataset.load(path)
    for r, b in zip(recs, back, strict=True):
        assert b.events == r.events and b.success == r.success and b.task == r.task
        for key in ("pose", "ft", "electrodes", "vibration", "fingers", "actions"):
            np.testing.assert_array_equal(getattr(b, key), getattr(r, key))


def test_bad_dataset_files_are_rejected_clearly(tmp_path):
    with pytest.raises(dataset.DatasetError, match="no such"):
        dataset.load(tmp_path / "missing.h5")
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5")
    with pytest.raises(dataset.DatasetError, match="not an HDF5"):
        dataset.load(junk)
    old = tmp_path / "old.h5"
    with h5py.File(old, "w") as f:
        f.attrs["manigraph_format"] = "demonstrations"
        f.attrs["schema_version"] = 0
    with pytest.raises(dataset.DatasetError, match="schema version 0"):
        dataset.load(old)


def test_bad_configs_are_rejected_with_clear_errors():
    with pytest.raises(TaskConfigError, match="unknown task 'juggle'"):
        TaskConfig("juggle")
    with pytest.raises(TaskConfigError, match="clearance .* impossible"):
        TaskConfig("peg", clearance=0.0)
    with pytest.raises(TaskConfigError, match="unknown groove"):
        TaskConfig("peg", groove="spiral")
    with pytest.raises(TaskConfigError, match="noise.force must be a finite value >= 0"):
        TaskConfig.from_mapping({"task": "grasp", "noise": {"force": -1.0}})
    with pytest.raises(TaskConfigError, match="unknown key"):
        TaskConfig.from_mapping({"task": "grasp", "speed": 2})
    with pytest.raises(ValueError, match="noise"):
        NoiseModel(electrodes=float("nan"))


def test_event_extraction_debounces_single_frame_flicker():
    states = [{"a": v} for v in [0, 0, 1, 0, 0, 1, 1, 1, 1, 0]]
    assert extract_events(states, ("a",)) == [("a", 5)]


def test_board_boxes_tile_the_board_exactly():
    outer = (-1.0, 1.0, -1.0, 1.0)
    holes = [(-0.2, 0.2, -0.2, 0.2), (0.1, 0.6, -0.5, -0.1)]
    rects = rect_minus(outer, holes)
    area = sum((x1 - x0) * (y1 - y0) for x0, x1, y0, y1 in rects)
    union_holes = 0.4 * 0.4 + 0.5 * 0.4 - 0.1 * 0.1  # they overlap on [0.1,0.2] x [-0.2,-0.1]
    assert area == pytest.approx(4.0 - union_holes)


def test_grasp_contact_states_show_in_the_template_regions(nominal):
    """The 15 template regions (5 per fingertip) read the hand's contact states: nothing
    before the fingers touch, Low/High activity on every finger while the cylinder is held."""
    from manigraph import slot_patterns
    from manigraph.envs.haptics import REGIONS, region_activation

    rec = nominal["grasp"]
    act = region_activation(rec.electrodes)
    assert act.shape == (rec.num_frames, len(REGIONS)) == (rec.num_frames, 15)
    events = dict(rec.events)
    before = slot_patterns(act[: events["finger_contact"] - 5], slot_len=50)
    held = slot_patterns(act[events["lift_off"] + 10 : events["touch_down"] - 10], slot_len=50)
    assert before and all(set(p) == {"N"} for p in before)
    for p in held:
        for f in range(3):  # every finger has an active region
            assert set(p[5 * f : 5 * f + 5]) & {"L", "H"}, p
    import manigraph as mg
    from manigraph.envs.haptics import tactile_arrays

    with pytest.raises(mg.ShapeError, match="electrodes"):
        region_activation(rec.electrodes[:, :, :5])
    bad = rec.electrodes.copy()
    bad[3, 1, 4] = np.nan
    with pytest.raises(mg.NonFiniteError, match="frame 3, finger 1, E5"):
        region_activation(bad)
    with pytest.raises(mg.ShapeError, match="vibration"):
        tactile_arrays(rec.electrodes, rec.vibration[:-1])
