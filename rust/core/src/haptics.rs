//! The simulated hand's per-frame sensor read-out: one 100 Hz frame of wrist F/T, BioTac-like
//! electrodes, vibration (PAC) and end-effector pose from the frame's 22 physics sub-steps.
//!
//! The model and its parameters are documented in `manigraph.envs.haptics`, which builds them
//! (the spread of pressure over the pad, the electrodes' baselines, the noise) and hands them
//! here: this module only does the frame's arithmetic, once per frame, which in numpy cost
//! ~50 us of calls on arrays of a few dozen values (issue 4's overhead budget is ~80 us).
//!
//! Input is MuJoCo's sensor history buffer as it is (`MjData.history`): the sensors keep one
//! ring of [`SUBSTEPS`] samples each, all with the same cursor, and `slots` maps each physical
//! ring slot and block column to its place in the buffer.

use crate::error::{Error, Result, check_finite};

/// Physics sub-steps per frame (dt = 1/2200 s).
pub const SUBSTEPS: usize = 22;
pub const FINGERS: usize = 3;
/// Electrodes per fingertip (E1..E19); V1 and V2 follow them in a frame's rows.
pub const ELECTRODES: usize = 19;

/// Columns of a frame's sample block: wrist force 3, torque 3, each finger's pad deflection
/// (normal, shear 1, shear 2), each finger's 19 touch regions, each finger's accelerometer.
const FORCE: usize = 0;
const PAD: usize = 6;
const TOUCH: usize = PAD + 3 * FINGERS;
const ACCEL: usize = TOUCH + ELECTRODES * FINGERS;
/// Every column before the accelerometers is averaged over the frame.
const MEANS: usize = ACCEL;
pub const COLUMNS: usize = ACCEL + 3 * FINGERS;

/// Standard normals one frame's noise draws, in this order: wrist 6, electrodes 3 x 19,
/// vibration 3 x 22, tcp position 3, tcp angles 3.
pub const NOISE_DRAWS: usize = 6 + FINGERS * ELECTRODES + FINGERS * SUBSTEPS + 6;
const Z_ELECTRODES: usize = 6;
const Z_VIBRATION: usize = Z_ELECTRODES + FINGERS * ELECTRODES;
const Z_POSE: usize = Z_VIBRATION + FINGERS * SUBSTEPS;

/// Gaussian noise standard deviations, in output units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorNoise {
    pub force: f64,
    pub torque: f64,
    pub electrodes: f64,
    pub vibration: f64,
    pub position: f64,
    pub angle: f64,
}

/// The electrode and vibration model's parameters (see `manigraph.envs.haptics`).
#[derive(Debug, Clone, PartialEq)]
pub struct HapticModel {
    /// 19 x 19, row-major: how the force on touch region `r` reaches electrode `e` at `[e][r]`.
    pub spread: Vec<f64>,
    /// 19 x 2: each electrode's tangential direction in the pad frame.
    pub shear_dirs: Vec<f64>,
    /// 3 x 19: resting impedances (counts).
    pub baselines: Vec<f64>,
    /// Counts per N of spread pressure at low force.
    pub gain: f64,
    /// Counts at which the electrodes saturate.
    pub saturation: f64,
    /// Counts per m of pad deflection per unit alignment.
    pub shear_gain: f64,
    /// Unit vector, pad frame: the accelerometer component the PAC channel hears.
    pub pac: [f64; 3],
    /// `a` of the first-order high-pass `y[k] = a (y[k-1] + x[k] - x[k-1])`.
    pub highpass: f64,
    /// Electrodes (0-based) averaged into V1 and into V2.
    pub v1: Vec<usize>,
    pub v2: Vec<usize>,
    pub noise: SensorNoise,
}

impl HapticModel {
    fn validate(&self) -> Result<()> {
        let sizes = [
            ("spread", self.spread.len(), ELECTRODES * ELECTRODES),
            ("shear_dirs", self.shear_dirs.len(), ELECTRODES * 2),
            ("baselines", self.baselines.len(), FINGERS * ELECTRODES),
        ];
        for (name, found, expected) in sizes {
            if found != expected {
                return Err(Error::shape(name, format!("{expected} values"), found));
            }
        }
        let arrays = [
            ("spread", &self.spread),
            ("shear_dirs", &self.shear_dirs),
            ("baselines", &self.baselines),
        ];
        for (name, values) in arrays {
            check_finite(name, values, values.len(), 0)?;
        }
        let n = &self.noise;
        let scalars = [
            ("gain", self.gain),
            ("saturation", self.saturation),
            ("shear_gain", self.shear_gain),
            ("noise.force", n.force),
            ("noise.torque", n.torque),
            ("noise.electrodes", n.electrodes),
            ("noise.vibration", n.vibration),
            ("noise.position", n.position),
            ("noise.angle", n.angle),
        ];
        for (name, v) in scalars {
            if !v.is_finite() || v < 0.0 {
                return Err(Error::invalid(name, v, "must be finite and >= 0"));
            }
        }
        if self.saturation <= 0.0 {
            return Err(Error::invalid("saturation", self.saturation, "must be > 0"));
        }
        if !(self.highpass > 0.0 && self.highpass < 1.0) {
            return Err(Error::invalid(
                "highpass",
                self.highpass,
                "must lie in (0, 1)",
            ));
        }
        if self.pac.iter().any(|v| !v.is_finite()) {
            return Err(Error::invalid(
                "pac",
                format!("{:?}", self.pac),
                "must be finite",
            ));
        }
        for (name, idx) in [("v1", &self.v1), ("v2", &self.v2)] {
            if idx.is_empty() {
                return Err(Error::Empty {
                    name: name.into(),
                    what: "the list of electrodes averaged".into(),
                });
            }
            if let Some(&i) = idx.iter().find(|&&i| i >= ELECTRODES) {
                return Err(Error::invalid(
                    name,
                    i,
                    "electrode indices must be below 19",
                ));
            }
        }
        Ok(())
    }
}

/// One frame's signals.
#[derive(Debug, Clone, PartialEq)]
pub struct HapticFrame {
    /// tcp position (m) and Euler angles roll, pitch, yaw (rad).
    pub pose: [f64; 6],
    /// Wrist force (N) and torque (N m), tared.
    pub ft: [f64; 6],
    /// Per finger E1..E19, V1, V2 (counts).
    pub electrodes: [[f64; ELECTRODES + 2]; FINGERS],
    /// Per finger the frame's 22 high-passed PAC samples (m/s^2).
    pub vibration: [[f64; SUBSTEPS]; FINGERS],
}

/// Where one scene's sensors live in MuJoCo's buffers.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorLayout {
    /// SUBSTEPS x COLUMNS, row-major: the `history` index of column `j` in physical ring slot
    /// `k` at `[k][j]`.
    pub slots: Vec<usize>,
    /// The `history` index of the rings' shared cursor (the slot written last).
    pub cursor: usize,
    /// `sensordata` indices of the tcp position (3) and orientation quaternion (w, x, y, z).
    pub tcp_pos: usize,
    pub tcp_quat: usize,
}

/// The read-out with its state across frames: the wrist's tare and the high-pass filter.
#[derive(Debug, Clone)]
pub struct HapticReadout {
    model: HapticModel,
    layout: SensorLayout,
    /// Smallest `history` and `sensordata` lengths the layout reads within.
    history_len: usize,
    sensordata_len: usize,
    tare: [f64; 6],
    /// The last PAC input of the previous frame; `None` after a tare (the filter starts at
    /// rest on the first sample).
    hp_prev_in: Option<[f64; FINGERS]>,
    hp_prev_out: [f64; FINGERS],
}

/// The (w, x, y, z) quaternion's roll, pitch, yaw (intrinsic z-y-x).
pub fn quat_to_euler(q: [f64; 4]) -> [f64; 3] {
    let [w, x, y, z] = q;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll, pitch, yaw]
}

impl HapticReadout {
    pub fn new(model: HapticModel, layout: SensorLayout) -> Result<Self> {
        model.validate()?;
        if layout.slots.len() != SUBSTEPS * COLUMNS {
            return Err(Error::shape(
                "slots",
                format!("{SUBSTEPS} x {COLUMNS} history indices"),
                layout.slots.len(),
            ));
        }
        let history_len = layout
            .slots
            .iter()
            .max()
            .copied()
            .unwrap_or(0)
            .max(layout.cursor)
            + 1;
        let sensordata_len = (layout.tcp_pos + 3).max(layout.tcp_quat + 4);
        Ok(Self {
            model,
            layout,
            history_len,
            sensordata_len,
            tare: [0.0; 6],
            hp_prev_in: None,
            hp_prev_out: [0.0; FINGERS],
        })
    }

    /// The frame's samples, oldest first: row `k` of the block is the ring slot written `k + 1`
    /// sub-steps after the cursor's.
    fn ordered_rows(&self, history: &[f64]) -> Result<[usize; SUBSTEPS]> {
        if history.len() < self.history_len {
            return Err(Error::shape(
                "history",
                format!("at least {} values", self.history_len),
                history.len(),
            ));
        }
        let c = history[self.layout.cursor];
        if !(c >= 0.0 && c < SUBSTEPS as f64 && c.fract() == 0.0) {
            return Err(Error::invalid(
                "history cursor",
                c,
                format!("must be an integer slot in [0, {SUBSTEPS})"),
            ));
        }
        let cursor = c as usize;
        Ok(std::array::from_fn(|k| (cursor + 1 + k) % SUBSTEPS))
    }

    /// Column means over the frame's sub-steps, summed slot by slot in time order.
    fn means(&self, history: &[f64], rows: &[usize; SUBSTEPS], cols: usize) -> [f64; MEANS] {
        let mut sum = [0.0; MEANS];
        for &slot in rows {
            let idx = &self.layout.slots[slot * COLUMNS..slot * COLUMNS + cols];
            for (s, &i) in sum.iter_mut().zip(idx) {
                *s += history[i];
            }
        }
        sum.map(|s| s / SUBSTEPS as f64)
    }

    /// The first sample of the frame that is not finite (a diverged simulation), named by its
    /// sub-step and block column; or, if every sample is finite, the overflow of their sums.
    fn non_finite_sample(&self, history: &[f64], rows: &[usize; SUBSTEPS]) -> Error {
        for (k, &slot) in rows.iter().enumerate() {
            let idx = &self.layout.slots[slot * COLUMNS..(slot + 1) * COLUMNS];
            if let Some(j) = idx.iter().position(|&i| !history[i].is_finite()) {
                return Error::NonFinite {
                    name: "history (the frame's sub-step samples)".into(),
                    row: k,
                    col: j,
                    value: history[idx[j]],
                };
            }
        }
        Error::invalid(
            "history",
            "samples too large",
            "the frame's sums over its sub-steps must stay finite",
        )
    }

    /// Zeroes the wrist F/T on the present frame's mean (a real sensor is tared with the hand
    /// at rest) and restarts the PAC filter's input from the next frame's first sample.
    pub fn tare(&mut self, history: &[f64]) -> Result<()> {
        let rows = self.ordered_rows(history)?;
        let mean = self.means(history, &rows, PAD);
        if !mean[FORCE..PAD].iter().all(|v| v.is_finite()) {
            return Err(self.non_finite_sample(history, &rows));
        }
        self.tare.copy_from_slice(&mean[FORCE..PAD]);
        self.hp_prev_in = None;
        Ok(())
    }

    /// One frame from the sub-steps just run; `z` holds the frame's [`NOISE_DRAWS`] standard
    /// normals.
    pub fn read(&mut self, history: &[f64], sensordata: &[f64], z: &[f64]) -> Result<HapticFrame> {
        if z.len() != NOISE_DRAWS {
            return Err(Error::shape("z", format!("{NOISE_DRAWS} values"), z.len()));
        }
        if sensordata.len() < self.sensordata_len {
            return Err(Error::shape(
                "sensordata",
                format!("at least {} values", self.sensordata_len),
                sensordata.len(),
            ));
        }
        let rows = self.ordered_rows(history)?;
        let mean = self.means(history, &rows, MEANS);
        let m = &self.model;
        // PAC input: the accelerometer along `pac`, per sample.
        let xs: [[f64; FINGERS]; SUBSTEPS] = std::array::from_fn(|k| {
            let slot = rows[k] * COLUMNS;
            let idx = &self.layout.slots[slot + ACCEL..slot + COLUMNS];
            std::array::from_fn(|f| (0..3).map(|j| history[idx[3 * f + j]] * m.pac[j]).sum())
        });
        // Everything checked before the filter's state moves: a bad frame changes nothing.
        if !(mean.iter().all(|v| v.is_finite()) && xs.iter().flatten().all(|v| v.is_finite())) {
            return Err(self.non_finite_sample(history, &rows));
        }
        let (p, q) = (self.layout.tcp_pos, self.layout.tcp_quat);
        check_finite("sensordata (tcp position)", &sensordata[p..p + 3], 3, 0)?;
        check_finite("sensordata (tcp quaternion)", &sensordata[q..q + 4], 4, 0)?;
        check_finite("z", z, NOISE_DRAWS, 0)?;
        let n = m.noise;

        let sd = [n.force, n.force, n.force, n.torque, n.torque, n.torque];
        let ft = std::array::from_fn(|j| mean[FORCE + j] - self.tare[j] + sd[j] * z[j]);

        let mut electrodes = [[0.0; ELECTRODES + 2]; FINGERS];
        for (f, out) in electrodes.iter_mut().enumerate() {
            let touch = &mean[TOUCH + f * ELECTRODES..TOUCH + (f + 1) * ELECTRODES];
            let shear = [mean[PAD + 3 * f + 1], mean[PAD + 3 * f + 2]];
            // shear only shows where the skin is loaded
            let load_factor = touch.iter().sum::<f64>().tanh();
            let z = &z[Z_ELECTRODES + f * ELECTRODES..];
            for e in 0..ELECTRODES {
                let spread = &m.spread[e * ELECTRODES..(e + 1) * ELECTRODES];
                let pressure: f64 = touch.iter().zip(spread).map(|(t, s)| t * s).sum();
                let sat = m.saturation * (1.0 - (-m.gain * pressure / m.saturation).exp());
                let along = shear[0] * m.shear_dirs[2 * e] + shear[1] * m.shear_dirs[2 * e + 1];
                let stretch = m.shear_gain * along * load_factor;
                out[e] = m.baselines[f * ELECTRODES + e] + sat + stretch + n.electrodes * z[e];
            }
            let average = |row: &[f64], idx: &[usize]| {
                idx.iter().map(|&i| row[i]).sum::<f64>() / idx.len() as f64
            };
            out[ELECTRODES] = average(out, &m.v1);
            out[ELECTRODES + 1] = average(out, &m.v2);
        }

        // PAC: high-passed sample by sample across frames.
        let mut vibration = [[0.0; SUBSTEPS]; FINGERS];
        let a = m.highpass;
        for (k, &x) in xs.iter().enumerate() {
            // after a tare the filter starts from the first sample: no step into it
            let prev_in = self.hp_prev_in.unwrap_or(x);
            for f in 0..FINGERS {
                self.hp_prev_out[f] = a * (self.hp_prev_out[f] + x[f] - prev_in[f]);
                vibration[f][k] = self.hp_prev_out[f];
            }
            self.hp_prev_in = Some(x);
        }
        for (f, row) in vibration.iter_mut().enumerate() {
            for (k, v) in row.iter_mut().enumerate() {
                *v += n.vibration * z[Z_VIBRATION + f * SUBSTEPS + k];
            }
        }

        let euler = quat_to_euler([
            sensordata[q],
            sensordata[q + 1],
            sensordata[q + 2],
            sensordata[q + 3],
        ]);
        let pose = std::array::from_fn(|j| {
            if j < 3 {
                sensordata[p + j] + n.position * z[Z_POSE + j]
            } else {
                euler[j - 3] + n.angle * z[Z_POSE + j]
            }
        });
        Ok(HapticFrame {
            pose,
            ft,
            electrodes,
            vibration,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A model whose electrodes each hear only their own region, with unit gains.
    fn model(noise: f64) -> HapticModel {
        let mut spread = vec![0.0; ELECTRODES * ELECTRODES];
        for e in 0..ELECTRODES {
            spread[e * ELECTRODES + e] = 1.0;
        }
        HapticModel {
            spread,
            shear_dirs: (0..ELECTRODES)
                .flat_map(|e| [(e as f64).cos(), (e as f64).sin()])
                .collect(),
            baselines: (0..FINGERS * ELECTRODES)
                .map(|i| 2000.0 + i as f64)
                .collect(),
            gain: 260.0,
            saturation: 1200.0,
            shear_gain: 2.0e5,
            pac: [1.0, 0.0, 0.0],
            highpass: 0.9,
            v1: vec![0, 1],
            v2: vec![2],
            noise: SensorNoise {
                force: noise,
                torque: noise,
                electrodes: noise,
                vibration: noise,
                position: noise,
                angle: noise,
            },
        }
    }

    /// History laid out slot-major after a cursor at index 0; sensordata holds the tcp pose.
    fn layout() -> SensorLayout {
        SensorLayout {
            slots: (0..SUBSTEPS * COLUMNS).map(|i| 1 + i).collect(),
            cursor: 0,
            tcp_pos: 0,
            tcp_quat: 3,
        }
    }

    /// A history in which column `j` of the sample written `k` sub-steps after the cursor's
    /// slot holds `value(k, j)`; the cursor sits at `cursor`.
    fn history(cursor: usize, value: impl Fn(usize, usize) -> f64) -> Vec<f64> {
        let mut h = vec![0.0; 1 + SUBSTEPS * COLUMNS];
        h[0] = cursor as f64;
        for k in 0..SUBSTEPS {
            let slot = (cursor + 1 + k) % SUBSTEPS;
            for j in 0..COLUMNS {
                h[1 + slot * COLUMNS + j] = value(k, j);
            }
        }
        h
    }

    const SENSORDATA: [f64; 7] = [0.1, 0.2, 0.3, 1.0, 0.0, 0.0, 0.0];

    #[test]
    fn clean_frame_reads_the_means_the_baselines_and_the_pose() {
        let mut r = HapticReadout::new(model(0.0), layout()).unwrap();
        // the wrist force ramps over the frame; its mean is what the frame reports
        let h = history(5, |k, j| if j == 0 { k as f64 } else { 0.0 });
        let f = r.read(&h, &SENSORDATA, &[0.0; NOISE_DRAWS]).unwrap();
        assert_eq!(f.ft[0], 10.5);
        assert_eq!(&f.ft[1..], &[0.0; 5]);
        for (fi, row) in f.electrodes.iter().enumerate() {
            let base = &model(0.0).baselines[fi * ELECTRODES..(fi + 1) * ELECTRODES];
            assert_eq!(&row[..ELECTRODES], base);
            assert_eq!(row[ELECTRODES], (base[0] + base[1]) / 2.0);
            assert_eq!(row[ELECTRODES + 1], base[2]);
        }
        assert_eq!(f.pose, [0.1, 0.2, 0.3, 0.0, 0.0, 0.0]);
        assert_eq!(f.vibration, [[0.0; SUBSTEPS]; FINGERS]);
    }

    #[test]
    fn tare_zeroes_the_wrist_on_the_present_frame() {
        let mut r = HapticReadout::new(model(0.0), layout()).unwrap();
        let h = history(0, |_, j| if j < 6 { 1.0 + j as f64 } else { 0.0 });
        r.tare(&h).unwrap();
        let f = r.read(&h, &SENSORDATA, &[0.0; NOISE_DRAWS]).unwrap();
        assert_eq!(f.ft, [0.0; 6]);
    }

    #[test]
    fn pressure_raises_its_electrode_and_saturates() {
        let mut r = HapticReadout::new(model(0.0), layout()).unwrap();
        let mut rise = Vec::new();
        for force in [0.5, 1.0, 2.0, 40.0] {
            let h = history(0, |_, j| if j == TOUCH + 4 { force } else { 0.0 });
            let f = r.read(&h, &SENSORDATA, &[0.0; NOISE_DRAWS]).unwrap();
            rise.push(f.electrodes[0][4] - 2004.0);
            assert_eq!(
                f.electrodes[0][3], 2003.0,
                "a neighbour without spread stays at rest"
            );
            assert_eq!(f.electrodes[1][4], 2023.0, "another finger stays at rest");
        }
        assert!(rise.windows(2).all(|w| w[1] > w[0]), "{rise:?}");
        assert!(
            rise[3] > 0.99 * 1200.0 && rise[3] <= 1200.0,
            "saturates: {rise:?}"
        );
        assert!(rise[0] > 0.9 * 260.0 * 0.5, "linear at low force: {rise:?}");
    }

    #[test]
    fn shear_stretches_only_a_loaded_skin() {
        let mut r = HapticReadout::new(model(0.0), layout()).unwrap();
        let shear = |_: usize, j: usize| if j == PAD + 1 { 1e-3 } else { 0.0 };
        let f = r
            .read(&history(0, shear), &SENSORDATA, &[0.0; NOISE_DRAWS])
            .unwrap();
        assert_eq!(f.electrodes[0][0], 2000.0);
        let loaded = |_: usize, j: usize| match j {
            j if j == PAD + 1 => 1e-3,
            j if j == TOUCH + 18 => 5.0,
            _ => 0.0,
        };
        let f = r
            .read(&history(0, loaded), &SENSORDATA, &[0.0; NOISE_DRAWS])
            .unwrap();
        // electrode 0's direction is +x: stretched by the gain x deflection x tanh(5)
        let expected = 2000.0 + 2.0e5 * 1e-3 * 5f64.tanh();
        assert!(
            (f.electrodes[0][0] - expected).abs() < 1e-9,
            "{}",
            f.electrodes[0][0]
        );
    }

    #[test]
    fn the_pac_channel_high_passes_a_step_across_frames() {
        let mut r = HapticReadout::new(model(0.0), layout()).unwrap();
        let rest = history(3, |_, _| 0.0);
        r.read(&rest, &SENSORDATA, &[0.0; NOISE_DRAWS]).unwrap();
        // finger 1's accelerometer x steps to 1 at the frame's first sample
        let step = history(3, |_, j| if j == ACCEL + 3 { 1.0 } else { 0.0 });
        let f = r.read(&step, &SENSORDATA, &[0.0; NOISE_DRAWS]).unwrap();
        for k in 0..SUBSTEPS {
            let expected = 0.9f64.powi(k as i32 + 1);
            assert!((f.vibration[1][k] - expected).abs() < 1e-12, "k {k}");
        }
        assert_eq!(f.vibration[0], [0.0; SUBSTEPS]);
        // held: the output keeps decaying in the next frame
        let g = r.read(&step, &SENSORDATA, &[0.0; NOISE_DRAWS]).unwrap();
        assert!((g.vibration[1][0] - 0.9f64.powi(23)).abs() < 1e-12);
    }

    #[test]
    fn noise_adds_its_standard_normals_times_the_sd() {
        let mut clean = HapticReadout::new(model(0.0), layout()).unwrap();
        let mut noisy = HapticReadout::new(model(0.5), layout()).unwrap();
        let h = history(7, |k, j| (k * 31 + j) as f64 * 1e-3);
        let z: Vec<f64> = (0..NOISE_DRAWS).map(|i| (i as f64 * 0.37).sin()).collect();
        let a = clean.read(&h, &SENSORDATA, &[0.0; NOISE_DRAWS]).unwrap();
        let b = noisy.read(&h, &SENSORDATA, &z).unwrap();
        let close = |x: f64, y: f64| assert!((x - y).abs() < 1e-9, "{x} vs {y}");
        close(b.ft[4] - a.ft[4], 0.5 * z[4]);
        close(
            b.electrodes[2][5] - a.electrodes[2][5],
            0.5 * z[Z_ELECTRODES + 2 * 19 + 5],
        );
        close(
            b.vibration[1][7] - a.vibration[1][7],
            0.5 * z[Z_VIBRATION + 22 + 7],
        );
        close(b.pose[5] - a.pose[5], 0.5 * z[Z_POSE + 5]);
    }

    #[test]
    fn the_cursor_orders_the_samples_oldest_first() {
        // the same sample values written from two cursors read the same
        let value = |k: usize, j: usize| if j == ACCEL { (k * k) as f64 } else { 0.0 };
        let frames: Vec<_> = [0, 11, 21]
            .iter()
            .map(|&c| {
                let mut r = HapticReadout::new(model(0.0), layout()).unwrap();
                r.read(&history(c, value), &SENSORDATA, &[0.0; NOISE_DRAWS])
                    .unwrap()
            })
            .collect();
        assert_eq!(frames[0], frames[1]);
        assert_eq!(frames[0], frames[2]);
        assert!(frames[0].vibration[0][21] > frames[0].vibration[0][1]);
    }

    #[test]
    fn euler_angles_of_known_rotations() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let close = |a: [f64; 3], b: [f64; 3]| {
            assert!(
                a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-12),
                "{a:?} vs {b:?}"
            )
        };
        close(
            quat_to_euler([h, h, 0.0, 0.0]),
            [std::f64::consts::FRAC_PI_2, 0.0, 0.0],
        );
        close(
            quat_to_euler([h, 0.0, 0.0, h]),
            [0.0, 0.0, std::f64::consts::FRAC_PI_2],
        );
        // a slightly unnormalised quaternion at gimbal lock stays finite
        let p = quat_to_euler([h * 1.000001, 0.0, h * 1.000001, 0.0]);
        assert!((p[1] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn bad_input_is_named() {
        let err = |e: Error| e.to_string();
        let mut bad = model(0.0);
        bad.spread.pop();
        assert!(err(HapticReadout::new(bad, layout()).unwrap_err()).starts_with("spread"));
        let mut bad = model(0.0);
        bad.noise.vibration = -1.0;
        assert!(err(HapticReadout::new(bad, layout()).unwrap_err()).contains("noise.vibration"));
        let mut bad = model(0.0);
        bad.v2 = vec![19];
        assert!(err(HapticReadout::new(bad, layout()).unwrap_err()).starts_with("v2"));
        let mut short = layout();
        short.slots.pop();
        assert!(err(HapticReadout::new(model(0.0), short).unwrap_err()).starts_with("slots"));

        let mut r = HapticReadout::new(model(0.0), layout()).unwrap();
        let h = history(0, |_, _| 0.0);
        let z = [0.0; NOISE_DRAWS];
        assert!(err(r.read(&h[..100], &SENSORDATA, &z).unwrap_err()).starts_with("history"));
        assert!(err(r.read(&h, &SENSORDATA[..5], &z).unwrap_err()).starts_with("sensordata"));
        assert!(err(r.read(&h, &SENSORDATA, &z[1..]).unwrap_err()).starts_with("z"));
        let mut h2 = h.clone();
        h2[0] = 22.0;
        assert!(err(r.read(&h2, &SENSORDATA, &z).unwrap_err()).contains("cursor"));
        h2[0] = f64::NAN;
        assert!(err(r.tare(&h2).unwrap_err()).contains("cursor"));

        // a diverged simulation: named by sub-step and column, and the filter's state kept
        let ramp = history(4, |k, j| if j == ACCEL { k as f64 } else { 0.0 });
        let mut good = HapticReadout::new(model(0.0), layout()).unwrap();
        good.read(&ramp, &SENSORDATA, &z).unwrap();
        let mut same = good.clone();
        let mut bad = ramp.clone();
        bad[1 + ((4 + 1 + 6) % SUBSTEPS) * COLUMNS + ACCEL + 4] = f64::INFINITY;
        match same.read(&bad, &SENSORDATA, &z) {
            Err(Error::NonFinite { row: 6, col, .. }) if col == ACCEL + 4 => {}
            other => panic!("expected sub-step 6, column {}: {other:?}", ACCEL + 4),
        }
        bad = ramp.clone();
        bad[1 + ((4 + 1 + 2) % SUBSTEPS) * COLUMNS + TOUCH] = f64::NAN;
        assert!(matches!(
            same.read(&bad, &SENSORDATA, &z),
            Err(Error::NonFinite { row: 2, .. })
        ));
        let mut other = same.clone(); // a tare that succeeds restarts the filter's input
        assert!(
            matches!(other.tare(&bad), Ok(())),
            "the wrist columns are finite"
        );
        bad[1 + ((4 + 1 + 2) % SUBSTEPS) * COLUMNS + 1] = f64::NAN;
        assert!(matches!(
            same.tare(&bad),
            Err(Error::NonFinite { row: 2, col: 1, .. })
        ));
        assert_eq!(
            same.read(&ramp, &SENSORDATA, &z).unwrap(),
            good.read(&ramp, &SENSORDATA, &z).unwrap(),
            "refused frames left the state as it was"
        );
        let mut zn = z;
        zn[40] = f64::NAN;
        assert!(err(same.read(&ramp, &SENSORDATA, &zn).unwrap_err()).starts_with("z"));
        let mut sd = SENSORDATA;
        sd[4] = f64::NAN;
        assert!(err(same.read(&ramp, &sd, &z).unwrap_err()).contains("quaternion"));
    }
}
