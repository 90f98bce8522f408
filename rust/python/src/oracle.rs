//! The batched oracle and the window features that modes are learned from.

use manigraph_core::Error;
use manigraph_core::oracle::{self as core, OracleConfig, RewardTerms, features};
use numpy::{IntoPyArray, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{matrix, tensor3};
use crate::errors::{guarded, to_py};
use crate::graph::PyManipulationGraph;

fn config_from(py: Python<'_>, config: Option<&Bound<'_, PyDict>>) -> PyResult<OracleConfig> {
    let Some(config) = config else {
        return Ok(OracleConfig::default());
    };
    let text: String = py
        .import("json")?
        .call_method1("dumps", (config,))?
        .extract()?;
    serde_json::from_str(&text).map_err(|e| {
        to_py(Error::Config {
            name: "oracle config".into(),
            reason: e.to_string(),
        })
    })
}

#[pyclass(module = "manigraph", name = "Oracle")]
pub struct PyOracle {
    inner: core::Oracle,
}

#[pymethods]
impl PyOracle {
    /// An oracle over `graph` for `num_envs` environments; `config` holds any of
    /// `OracleConfig`'s fields (window, confirm, min_confidence, hazard, force_limit,
    /// termination, advance, skip_ahead, verify, probe_detector ("window" or "exploration"),
    /// weights={success, goal, progress, failure, novel, force, time}).
    #[new]
    #[pyo3(signature = (graph, num_envs=1, config=None))]
    fn new(
        py: Python<'_>,
        graph: &PyManipulationGraph,
        num_envs: usize,
        config: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let config = config_from(py, config)?;
        let g = graph.inner.clone();
        Ok(Self {
            inner: guarded(|| core::Oracle::new(g, config, num_envs))?,
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }
    #[getter]
    fn num_modes(&self) -> usize {
        self.inner.graph().modes.len()
    }
    #[getter]
    fn goal_skill(&self) -> usize {
        self.inner.graph().goal_skill
    }
    /// The configuration in use, as a dict.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = serde_json::to_string(self.inner.config()).map_err(|e| {
            to_py(Error::Config {
                name: "oracle config".into(),
                reason: e.to_string(),
            })
        })?;
        py.import("json")?.call_method1("loads", (text,))
    }

    /// Starts a new episode of `env` at `skill` (default: the graph's start skill).
    #[pyo3(signature = (env, skill=None))]
    fn reset(&mut self, env: usize, skill: Option<usize>) -> PyResult<()> {
        guarded(|| self.inner.reset(env, skill))
    }
    fn set_skill(&mut self, env: usize, skill: usize) -> PyResult<()> {
        guarded(|| self.inner.set_skill(env, skill))
    }
    fn skill(&self, env: usize) -> PyResult<usize> {
        guarded(|| self.inner.skill(env))
    }

    /// Consumes raw frames `(num_envs, frames_per_env, FRAME_DIM)` and returns, per
    /// environment, arrays: reward, terms (N, 7; order `REWARD_TERMS`), terminated,
    /// changepoint_probability, changepoint, mode (-1: none or novel), confidence, novel,
    /// success, failure, verify (a success awaits `confirm`), skill, distance_to_goal
    /// (-1: unreachable), belief (N, num_modes).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        frames: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (data, [n, k, d]) = tensor3(py, "frames", frames)?;
        if n != self.inner.num_envs() || d != features::FRAME_DIM {
            return Err(to_py(Error::shape(
                "frames",
                format!(
                    "({}, frames_per_env, {}) (F/T 6, 19 electrodes per finger, tool height)",
                    self.inner.num_envs(),
                    features::FRAME_DIM
                ),
                format!("({n}, {k}, {d})"),
            )));
        }
        let inner = &mut self.inner;
        let out = py.detach(|| guarded(|| inner.step(&data, k)))?;
        judgements(py, &out, self.inner.graph().modes.len())
    }

    /// The skill whose success `env` awaits confirmation of (None: nothing pending).
    fn pending_skill(&self, env: usize) -> PyResult<Option<usize>> {
        guarded(|| self.inner.pending_skill(env))
    }

    /// Judges the exploration frames `(T, FRAME_DIM)` that `env` ran after a step whose
    /// `verify` was set (config `verify=True`): the success is paid only when the exploration
    /// shows the success mode of `shown` (default: the pending skill; or a skill the graph
    /// leads to from it, the skills up to it run before exploring). Returns the keys of
    /// `step`, for that one environment (arrays of length 1).
    #[pyo3(signature = (env, frames, shown=None))]
    fn confirm<'py>(
        &mut self,
        py: Python<'py>,
        env: usize,
        frames: &Bound<'py, PyAny>,
        shown: Option<usize>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (data, _rows, cols) = matrix(py, "frames", frames)?;
        check_frame_width(cols)?;
        let inner = &mut self.inner;
        let out = py.detach(|| guarded(|| inner.confirm(env, &data, shown)))?;
        judgements(py, &[out], self.inner.graph().modes.len())
    }
}

fn check_frame_width(cols: usize) -> PyResult<()> {
    if cols != features::FRAME_DIM {
        return Err(to_py(Error::shape(
            "frames",
            format!(
                "(T, {}) (F/T 6, 19 electrodes per finger, tool height)",
                features::FRAME_DIM
            ),
            format!("(T, {cols})"),
        )));
    }
    Ok(())
}

/// The judgements of `n` environments as a dict of arrays (leading dimension `n`).
fn judgements<'py>(
    py: Python<'py>,
    out: &[core::Judgement],
    num_modes: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let n = out.len();
    let f64s = |f: &dyn Fn(&core::Judgement) -> f64| out.iter().map(f).collect::<Vec<f64>>();
    let bools = |f: &dyn Fn(&core::Judgement) -> bool| out.iter().map(f).collect::<Vec<bool>>();
    let ints = |f: &dyn Fn(&core::Judgement) -> i64| out.iter().map(f).collect::<Vec<i64>>();
    let dict = PyDict::new(py);
    dict.set_item("reward", f64s(&|j| j.reward()).into_pyarray(py))?;
    let terms: Vec<f64> = out.iter().flat_map(|j| j.terms.as_array()).collect();
    let terms = numpy::PyArray1::from_vec(py, terms).reshape([n, RewardTerms::NAMES.len()])?;
    dict.set_item("terms", terms)?;
    dict.set_item("terminated", bools(&|j| j.terminated).into_pyarray(py))?;
    dict.set_item(
        "changepoint_probability",
        f64s(&|j| j.changepoint_probability).into_pyarray(py),
    )?;
    dict.set_item("changepoint", bools(&|j| j.changepoint).into_pyarray(py))?;
    dict.set_item(
        "mode",
        ints(&|j| j.mode.map_or(-1, |v| v as i64)).into_pyarray(py),
    )?;
    dict.set_item("confidence", f64s(&|j| j.confidence).into_pyarray(py))?;
    dict.set_item("novel", bools(&|j| j.novel).into_pyarray(py))?;
    dict.set_item("success", bools(&|j| j.success).into_pyarray(py))?;
    dict.set_item("failure", bools(&|j| j.failure).into_pyarray(py))?;
    dict.set_item("verify", bools(&|j| j.verify).into_pyarray(py))?;
    dict.set_item("skill", ints(&|j| j.skill as i64).into_pyarray(py))?;
    dict.set_item(
        "distance_to_goal",
        ints(&|j| j.distance_to_goal.map_or(-1, |v| v as i64)).into_pyarray(py),
    )?;
    let belief: Vec<f64> = out.iter().flat_map(|j| j.belief.iter().copied()).collect();
    dict.set_item(
        "belief",
        numpy::PyArray1::from_vec(py, belief).reshape([n, num_modes])?,
    )?;
    Ok(dict)
}

/// Mode features (rows of FEATURE_DIM) of windows of `window` frames, `stride` apart, over raw
/// frames `(T, FRAME_DIM)`.
#[pyfunction]
#[pyo3(signature = (frames, window=20, stride=10))]
fn window_features<'py>(
    py: Python<'py>,
    frames: &Bound<'py, PyAny>,
    window: usize,
    stride: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (data, _rows, cols) = matrix(py, "frames", frames)?;
    check_frame_width(cols)?;
    let out = py.detach(|| guarded(|| features::window_features(&data, window, stride)))?;
    let rows = out.len() / features::FEATURE_DIM;
    numpy::PyArray1::from_vec(py, out).reshape([rows, features::FEATURE_DIM])
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyOracle>()?;
    m.add_function(wrap_pyfunction!(window_features, m)?)?;
    m.add("FRAME_DIM", features::FRAME_DIM)?;
    m.add("FEATURE_DIM", features::FEATURE_DIM)?;
    m.add(
        "WORLD_CONTACT_FEATURES",
        features::WORLD_CONTACT_FEATURES.to_vec(),
    )?;
    m.add("REWARD_TERMS", RewardTerms::NAMES.to_vec())?;
    Ok(())
}
