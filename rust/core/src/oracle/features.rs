//! What the oracle and mode discovery read of a frame: a small contact descriptor per frame, and
//! window statistics of it as mode features.
//!
//! A raw frame is the signals a real robot has at 100 Hz: the wrist force/torque (6), the 19
//! electrodes of each of the three fingertips (57) and the tool's height (1, m), in that order
//! ([`FRAME_DIM`] values). The
//! descriptor keeps what tells contact states apart, independent of the direction the hand
//! happens to move in (an exploration pushes +x, then -x: a signed lateral force would average
//! away): the normal force Fz, the lateral force |Fxy|, the tilting torque |Txy|, the twisting
//! torque |Tz|, and per finger the mean and the largest electrode response (how hard, and how
//! concentrated, the contact is), and the tool's height. The height is there because touch
//! alone is ambiguous while the hand moves: a peg sliding over the board presses like a peg at
//! the bottom of the hole, and a reinforcement learner found and exploited exactly that. Mode
//! features are the mean of the descriptor over a window of frames: the
//! same function computes them from the explorations that modes are learned from and, online, from
//! the last frames of an episode, so what the oracle judges is what the modes were learned on.

use std::collections::VecDeque;

use crate::error::{Error, Result, check_finite};

pub const FT_DIM: usize = 6;
pub const FINGERS: usize = 3;
pub const ELECTRODES_PER_FINGER: usize = 19;
/// Values in one raw frame: F/T, E1..E19 of each finger, then the tool's height.
pub const FRAME_DIM: usize = FT_DIM + FINGERS * ELECTRODES_PER_FINGER + 1;
/// Wrench values in the descriptor: Fz, |Fxy|, |Txy|, |Tz|.
pub const WRENCH_DIM: usize = 4;
/// Values in one frame's descriptor: the wrench part, mean and peak electrode per finger,
/// the height.
pub const DESCRIPTOR_DIM: usize = WRENCH_DIM + 2 * FINGERS + 1;
/// Values in one window's mode features: the descriptor's mean. (Its spread was tried too: it
/// measures how the hand moves more than what it touches, and a resting hand pressing on the
/// board then read as the peg at the bottom of the hole, which a policy learned to exploit.)
pub const FEATURE_DIM: usize = DESCRIPTOR_DIM;
/// The features of the held object's contact with the world, which exploratory movements probe:
/// the wrench (`0..WRENCH_DIM`) and the tool height (last). The electrodes mostly read the
/// grasp, which a recovery policy's own grip and pushing change.
pub const WORLD_CONTACT_FEATURES: [usize; WRENCH_DIM + 1] = [0, 1, 2, 3, FEATURE_DIM - 1];

/// The descriptor of one raw frame (`FRAME_DIM` values).
pub fn descriptor(frame: &[f64]) -> [f64; DESCRIPTOR_DIM] {
    let mut d = [0.0; DESCRIPTOR_DIM];
    d[0] = frame[2];
    d[1] = frame[0].hypot(frame[1]);
    d[2] = frame[3].hypot(frame[4]);
    d[3] = frame[5].abs();
    for f in 0..FINGERS {
        let e =
            &frame[FT_DIM + f * ELECTRODES_PER_FINGER..FT_DIM + (f + 1) * ELECTRODES_PER_FINGER];
        d[WRENCH_DIM + f] = e.iter().sum::<f64>() / ELECTRODES_PER_FINGER as f64;
        d[WRENCH_DIM + FINGERS + f] = e.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    }
    d[DESCRIPTOR_DIM - 1] = frame[FRAME_DIM - 1];
    d
}

/// A running window of descriptors with its mode features.
#[derive(Debug, Clone)]
pub struct Window {
    capacity: usize,
    rows: VecDeque<[f64; DESCRIPTOR_DIM]>,
}

impl Window {
    pub fn new(capacity: usize) -> Result<Self> {
        if capacity < 2 {
            return Err(Error::invalid("window", capacity, "must be >= 2 frames"));
        }
        Ok(Self {
            capacity,
            rows: VecDeque::with_capacity(capacity),
        })
    }

    pub fn push(&mut self, d: [f64; DESCRIPTOR_DIM]) {
        if self.rows.len() == self.capacity {
            self.rows.pop_front();
        }
        self.rows.push_back(d);
    }

    pub fn clear(&mut self) {
        self.rows.clear();
    }

    /// Drops all but the `n` newest descriptors.
    pub fn keep_last(&mut self, n: usize) {
        while self.rows.len() > n {
            self.rows.pop_front();
        }
    }

    pub fn is_full(&self) -> bool {
        self.rows.len() == self.capacity
    }

    /// Mean of the descriptors held (None while empty).
    pub fn features(&self) -> Option<[f64; FEATURE_DIM]> {
        let n = self.rows.len();
        if n == 0 {
            return None;
        }
        let mut out = [0.0; FEATURE_DIM];
        for r in &self.rows {
            for j in 0..DESCRIPTOR_DIM {
                out[j] += r[j];
            }
        }
        out.iter_mut().for_each(|m| *m /= n as f64);
        Some(out)
    }
}

/// Checks a row-major block of raw frames.
pub fn check_frames(name: &str, frames: &[f64]) -> Result<usize> {
    if !frames.len().is_multiple_of(FRAME_DIM) {
        return Err(Error::shape(
            name,
            format!("rows of {FRAME_DIM} values (F/T 6, 19 electrodes per finger, tool height)"),
            format!("{} values", frames.len()),
        ));
    }
    check_finite(name, frames, FRAME_DIM, 0)?;
    Ok(frames.len() / FRAME_DIM)
}

/// Mode features of consecutive windows of `window` frames, `stride` apart, over a series of raw
/// frames (row-major `T x FRAME_DIM`); one row per window that fits.
pub fn window_features(frames: &[f64], window: usize, stride: usize) -> Result<Vec<f64>> {
    let t = check_frames("frames", frames)?;
    if stride == 0 {
        return Err(Error::invalid("stride", stride, "must be >= 1"));
    }
    let mut w = Window::new(window)?;
    if t < window {
        return Err(Error::Empty {
            name: "frames".into(),
            what: format!("a full window ({t} frames, the window needs {window})"),
        });
    }
    let mut out = Vec::new();
    for (i, frame) in frames.chunks_exact(FRAME_DIM).enumerate() {
        w.push(descriptor(frame));
        if i + 1 >= window && (i + 1 - window).is_multiple_of(stride) {
            out.extend_from_slice(&w.features().expect("window is full"));
        }
    }
    Ok(out)
}

/// An exploration's mode features as mode discovery saw explorations: the mean of
/// half-overlapping windows of `window` frames over its raw frames (row-major `T x FRAME_DIM`).
pub fn exploration_features(frames: &[f64], window: usize) -> Result<[f64; FEATURE_DIM]> {
    let windows = window_features(frames, window, (window / 2).max(1))?;
    let n = (windows.len() / FEATURE_DIM) as f64;
    let mut x = [0.0; FEATURE_DIM];
    for row in windows.chunks_exact(FEATURE_DIM) {
        for (xj, v) in x.iter_mut().zip(row) {
            *xj += v / n;
        }
    }
    Ok(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(ft: f64, e: [f64; FINGERS]) -> Vec<f64> {
        let mut f = vec![ft; FT_DIM];
        for v in e {
            f.extend(std::iter::repeat_n(v, ELECTRODES_PER_FINGER));
        }
        f.push(0.1);
        f
    }

    #[test]
    fn descriptor_reads_mean_and_peak_per_finger() {
        let mut f = frame(1.0, [0.0, 2.0, 4.0]);
        f[0] = 3.0; // Fx
        f[1] = -4.0; // Fy
        f[5] = -0.5; // Tz
        f[FT_DIM + 3] = 10.0; // one electrode of the thumb pressed
        let d = descriptor(&f);
        assert_eq!(&d[..WRENCH_DIM], &[1.0, 5.0, 2f64.sqrt(), 0.5]);
        assert!((d[WRENCH_DIM] - 10.0 / 19.0).abs() < 1e-12);
        assert_eq!(d[WRENCH_DIM + FINGERS], 10.0);
        assert_eq!(d[WRENCH_DIM + 2], 4.0);
        assert_eq!(d[DESCRIPTOR_DIM - 1], 0.1);
    }

    #[test]
    fn window_features_match_running_window() {
        let mut frames = Vec::new();
        for t in 0..10 {
            frames.extend(frame(t as f64, [t as f64; 3]));
        }
        let rows = window_features(&frames, 4, 3).unwrap();
        assert_eq!(rows.len(), 3 * FEATURE_DIM); // windows ending at frames 3, 6, 9
        // the last window holds frames 6..=9: a mean of 7.5
        let last = &rows[2 * FEATURE_DIM..];
        assert!((last[0] - 7.5).abs() < 1e-12);
        assert!((last[WRENCH_DIM] - 7.5).abs() < 1e-12);
        assert!(matches!(
            window_features(&frames[..5], 4, 1),
            Err(Error::Shape { .. })
        ));
        assert!(matches!(
            window_features(&frames[..2 * FRAME_DIM], 4, 1),
            Err(Error::Empty { .. })
        ));
        let mut bad = frames.clone();
        bad[7] = f64::NAN;
        assert!(matches!(
            window_features(&bad, 4, 1),
            Err(Error::NonFinite { .. })
        ));
    }
}
