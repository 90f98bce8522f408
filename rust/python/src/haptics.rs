//! The simulated hand's per-frame sensor read-out; `manigraph.envs.haptics` builds it from its
//! documented model and `manigraph.envs.simulation` calls it once per frame.

use manigraph_core::Error;
use manigraph_core::haptics::{
    self as core, ELECTRODES, FINGERS, HapticModel, SensorLayout, SensorNoise,
};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1};
use pyo3::prelude::*;

use crate::arrays::{matrix, vector};
use crate::errors::{InternalError, guarded, to_py};

/// Non-negative integers from a float array (indices given once, at construction).
fn indices(values: Vec<f64>, name: &str) -> PyResult<Vec<usize>> {
    values
        .into_iter()
        .map(|v| {
            if v >= 0.0 && v.fract() == 0.0 && v < u32::MAX as f64 {
                Ok(v as usize)
            } else {
                Err(to_py(Error::invalid(
                    name,
                    v,
                    "must hold non-negative integers",
                )))
            }
        })
        .collect()
}

fn contiguous<'a>(name: &str, a: &'a PyReadonlyArray1<'_, f64>) -> PyResult<&'a [f64]> {
    a.as_slice()
        .map_err(|_| to_py(Error::shape(name, "a contiguous array", "a strided one")))
}

/// One frame's wrist F/T, electrodes, vibration and pose from MuJoCo's sensor history.
#[pyclass(module = "manigraph", name = "HapticReadout")]
pub struct PyHapticReadout {
    inner: core::HapticReadout,
}

#[pymethods]
impl PyHapticReadout {
    /// `spread` (19, 19), `shear_dirs` (19, 2), `baselines` (3, 19), `pac` (3,), `noise` (6,):
    /// force, torque, electrodes, vibration, position, angle sds; `slots` (22, 81): the
    /// `history` index of each physical ring slot's block column; `cursor`: the rings' cursor
    /// in `history`; `tcp_pos`, `tcp_quat`: `sensordata` addresses.
    #[new]
    #[pyo3(signature = (*, spread, shear_dirs, baselines, gain, saturation, shear_gain, pac,
        highpass, v1, v2, noise, slots, cursor, tcp_pos, tcp_quat))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        spread: &Bound<'_, PyAny>,
        shear_dirs: &Bound<'_, PyAny>,
        baselines: &Bound<'_, PyAny>,
        gain: f64,
        saturation: f64,
        shear_gain: f64,
        pac: &Bound<'_, PyAny>,
        highpass: f64,
        v1: Vec<usize>,
        v2: Vec<usize>,
        noise: &Bound<'_, PyAny>,
        slots: &Bound<'_, PyAny>,
        cursor: usize,
        tcp_pos: usize,
        tcp_quat: usize,
    ) -> PyResult<Self> {
        let fixed = |name: &str, obj: &Bound<'_, PyAny>, shape: (usize, usize)| {
            let (data, rows, cols) = matrix(py, name, obj)?;
            if (rows, cols) != shape {
                return Err(to_py(Error::shape(
                    name,
                    format!("{} x {}", shape.0, shape.1),
                    format!("{rows} x {cols}"),
                )));
            }
            Ok(data)
        };
        let pac = vector(py, "pac", pac)?;
        let noise = vector(py, "noise", noise)?;
        let pac: [f64; 3] = pac
            .try_into()
            .map_err(|v: Vec<f64>| to_py(Error::shape("pac", "3 values", v.len())))?;
        let [force, torque, electrodes, vibration, position, angle]: [f64; 6] = noise
            .try_into()
            .map_err(|v: Vec<f64>| to_py(Error::shape("noise", "6 values", v.len())))?;
        let model = HapticModel {
            spread: fixed("spread", spread, (ELECTRODES, ELECTRODES))?,
            shear_dirs: fixed("shear_dirs", shear_dirs, (ELECTRODES, 2))?,
            baselines: fixed("baselines", baselines, (FINGERS, ELECTRODES))?,
            gain,
            saturation,
            shear_gain,
            pac,
            highpass,
            v1,
            v2,
            noise: SensorNoise {
                force,
                torque,
                electrodes,
                vibration,
                position,
                angle,
            },
        };
        let slots = fixed("slots", slots, (core::SUBSTEPS, core::COLUMNS))?;
        let layout = SensorLayout {
            slots: indices(slots, "slots")?,
            cursor,
            tcp_pos,
            tcp_quat,
        };
        Ok(Self {
            inner: guarded(|| core::HapticReadout::new(model, layout))?,
        })
    }

    /// Standard normals one frame's noise draws (wrist 6, electrodes 57, vibration 66, tcp
    /// position 3 and angles 3).
    #[classattr]
    const NOISE_DRAWS: usize = core::NOISE_DRAWS;

    /// The frame just stepped: `(pose (6,), ft (6,), electrodes (3, 21), vibration (3, 22))`;
    /// `z`: the frame's standard normals.
    #[allow(clippy::type_complexity)]
    fn read<'py>(
        &mut self,
        py: Python<'py>,
        history: PyReadonlyArray1<'py, f64>,
        sensordata: PyReadonlyArray1<'py, f64>,
        z: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
    )> {
        let (h, s, z) = (
            contiguous("history", &history)?,
            contiguous("sensordata", &sensordata)?,
            contiguous("z", &z)?,
        );
        let f = guarded(|| self.inner.read(h, s, z))?;
        let rows = |flat: Vec<f64>, cols: usize| -> PyResult<_> {
            let a = Array2::from_shape_vec((FINGERS, cols), flat)
                .map_err(|e| InternalError::new_err(format!("internal error: {e}")))?;
            Ok(a.into_pyarray(py))
        };
        Ok((
            PyArray1::from_slice(py, &f.pose),
            PyArray1::from_slice(py, &f.ft),
            rows(f.electrodes.concat(), ELECTRODES + 2)?,
            rows(f.vibration.concat(), core::SUBSTEPS)?,
        ))
    }

    /// Zeroes the wrist F/T on the present frame's mean and restarts the PAC filter.
    fn tare(&mut self, history: PyReadonlyArray1<'_, f64>) -> PyResult<()> {
        let h = contiguous("history", &history)?;
        guarded(|| self.inner.tare(h))
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyHapticReadout>()
}
