"""The per-frame sensor read-out (Rust) against the haptic model of ``manigraph.envs.haptics``
written out in numpy, on frames of a real grasp with the fingertips loaded."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import manigraph as mg
from manigraph._core import HapticReadout
from manigraph.envs import haptics as hp
from manigraph.envs.episodes import Episode
from manigraph.envs.hand import ELECTRODES, V1_SOURCES, V2_SOURCES, electrode_directions
from manigraph.envs.simulation import quat_to_euler
from manigraph.envs.tasks import TaskConfig


def model_in_numpy(block, prev, noise, z, tare, sensordata, tcp):
    """One frame of the documented model from the frame's (22, 81) samples, oldest first.
    ``prev``: the PAC filter's (last input, last output) of the frame before."""
    mean = block[:, :72].mean(axis=0)
    ft = mean[:6] - tare + np.repeat([noise.force, noise.torque], 3) * z[:6]
    touch, pad = mean[15:72].reshape(3, 19), mean[6:15].reshape(3, 3)[:, 1:]
    dirs = electrode_directions()
    shear_dirs = np.stack([dirs[e][:2] for e in ELECTRODES])
    pressure = touch @ hp.electrode_spread_matrix().T
    sat = hp.ELECTRODE_SATURATION * (
        1 - np.exp(-hp.ELECTRODE_GAIN * pressure / hp.ELECTRODE_SATURATION)
    )
    stretch = hp.SHEAR_GAIN * (pad @ shear_dirs.T) * np.tanh(touch.sum(axis=1, keepdims=True))
    e = hp.electrode_baselines() + sat + stretch + noise.electrodes * z[6:63].reshape(3, 19)
    v1 = e[:, [ELECTRODES.index(n) for n in V1_SOURCES]].mean(axis=1)
    v2 = e[:, [ELECTRODES.index(n) for n in V2_SOURCES]].mean(axis=1)
    electrodes = np.concatenate([e, v1[:, None], v2[:, None]], axis=1)
    x = block[:, 72:].reshape(22, 3, 3) @ (hp.PAC_DIRECTION / np.linalg.norm(hp.PAC_DIRECTION))
    rc, dt = 1 / (2 * np.pi * hp.PAC_HIGHPASS_HZ), 1 / 2200
    a = rc / (rc + dt)
    prev_in, y = prev
    vib = np.empty((22, 3))
    for k in range(22):
        y = a * (y + x[k] - prev_in)
        prev_in, vib[k] = x[k], y
    vibration = vib.T + noise.vibration * z[63:129].reshape(3, 22)
    pos, quat = sensordata[tcp[0] : tcp[0] + 3], sensordata[tcp[1] : tcp[1] + 4]
    angles = quat_to_euler(quat) + noise.angle * z[132:]
    pose = np.concatenate([pos + noise.position * z[129:132], angles])
    return (pose, ft, electrodes, vibration), (x[-1], y)


@pytest.fixture(scope="module")
def grasping():
    """An episode holding the cylinder between the fingertips (shear and load on the pads)."""
    ep = Episode(TaskConfig("grasp"), seed=3)
    motions = ep.task.demonstration(ep.sim, ep.scene, np.random.default_rng(3))
    for m in motions[:4]:
        ep.run(m)
    return ep


def test_the_rust_read_out_is_the_documented_model(grasping):
    sim = grasping.sim
    noise = hp.NoiseModel()
    layout = sim.sensor_layout()
    slots, cursor_at = layout["slots"], layout["cursor"]
    tcp = (layout["tcp_pos"], layout["tcp_quat"])
    readout = hp.haptic_readout(noise, **layout)

    def samples():
        cursor = int(sim.data.history[cursor_at])
        return sim.data.history[slots[(cursor + 1 + np.arange(22)) % 22]]

    readout.tare(sim.data.history)
    tare = samples()[:, :6].mean(axis=0)
    rng = np.random.default_rng(0)
    prev = None
    for _ in range(5):  # the episode's last command held
        mujoco.mj_step(sim.model, sim.data, nstep=22)
        block = samples()
        z = rng.standard_normal(HapticReadout.NOISE_DRAWS)
        x0 = block[0, 72:].reshape(3, 3) @ (hp.PAC_DIRECTION / np.linalg.norm(hp.PAC_DIRECTION))
        prev = prev if prev is not None else (x0, np.zeros(3))
        expected, prev = model_in_numpy(block, prev, noise, z, tare, sim.data.sensordata, tcp)
        got = readout.read(sim.data.history, sim.data.sensordata, z)
        names = ("pose", "ft", "electrodes", "vibration")
        for name, g, e in zip(names, got, expected, strict=True):
            assert g.shape == e.shape, name
            np.testing.assert_allclose(g, e, rtol=1e-12, atol=1e-9, err_msg=name)
    # the fingertips are loaded: the electrodes read well above their baselines
    assert (got[2][:, :19] - hp.electrode_baselines()).max() > 100.0


def test_tare_zeroes_the_wrist_on_the_frame_it_reads(grasping):
    sim = grasping.sim
    readout = hp.haptic_readout(hp.NoiseModel.none(), **sim.sensor_layout())
    z = np.zeros(HapticReadout.NOISE_DRAWS)
    before = readout.read(sim.data.history, sim.data.sensordata, z)[1]
    assert np.abs(before).max() > 0.1  # holding the cylinder loads the wrist
    readout.tare(sim.data.history)
    after = readout.read(sim.data.history, sim.data.sensordata, z)[1]
    np.testing.assert_allclose(after, 0.0, atol=1e-12)


def test_bad_read_out_input_is_rejected_by_name(grasping):
    sim = grasping.sim
    layout = sim.sensor_layout()
    slots, cursor_at = layout["slots"], layout["cursor"]
    with pytest.raises(mg.ShapeError, match="slots"):
        hp.haptic_readout(hp.NoiseModel(), **{**layout, "slots": slots[:, :80]})
    with pytest.raises(mg.InvalidParameterError, match="slots"):
        hp.haptic_readout(hp.NoiseModel(), **{**layout, "slots": slots - 10**6})
    readout = hp.haptic_readout(hp.NoiseModel(), **layout)
    h, s = sim.data.history, sim.data.sensordata
    with pytest.raises(mg.ShapeError, match="z"):
        readout.read(h, s, np.zeros(10))
    with pytest.raises(mg.ShapeError, match="history"):
        readout.read(h[:50], s, np.zeros(HapticReadout.NOISE_DRAWS))
    with pytest.raises(mg.ShapeError, match="history: expected a contiguous"):
        readout.read(np.repeat(h, 2)[::2], s, np.zeros(HapticReadout.NOISE_DRAWS))
    broken = h.copy()
    broken[cursor_at] = 30.0
    with pytest.raises(mg.InvalidParameterError, match="cursor"):
        readout.read(broken, s, np.zeros(HapticReadout.NOISE_DRAWS))
    diverged = h.copy()
    diverged[slots[(int(h[cursor_at]) + 1 + 3) % 22, 40]] = np.nan  # sub-step 3, a touch region
    with pytest.raises(mg.NonFiniteError, match="history.*row 3, column 40"):
        readout.read(diverged, s, np.zeros(HapticReadout.NOISE_DRAWS))
    z = np.zeros(HapticReadout.NOISE_DRAWS)
    z[7] = np.inf
    with pytest.raises(mg.NonFiniteError, match="z"):
        readout.read(h, s, z)
