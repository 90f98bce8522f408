//! Python classes for skill graphs, mode detectors and manipulation graphs.

use std::path::PathBuf;

use manigraph_core::Error;
use manigraph_core::error::check_finite;
use manigraph_core::graph::{
    self as core, Document, Exploration, ModeOptions, Segment, SkillGraphOptions,
};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;

use crate::arrays::{matrix, vector};
use crate::errors::{InvalidParameterError, guarded, to_py};

/// Plain Python data (dicts, lists) from any serialisable core value, via its JSON form: the
/// same field names as in graph files.
fn to_python<'py, T: serde::Serialize>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value).map_err(|e| {
        to_py(Error::Config {
            name: "value".into(),
            reason: format!("cannot be converted: {e}"),
        })
    })?;
    py.import("json")?.call_method1("loads", (text,))
}

fn check_rows(name: &str, rows: usize, expected: usize) -> PyResult<()> {
    if rows != expected {
        return Err(to_py(Error::Shape {
            name: name.into(),
            expected: format!("{expected} entries (one per row of the features)"),
            found: format!("{rows}"),
        }));
    }
    Ok(())
}

fn indices(py: Python<'_>, name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<usize>> {
    let v = vector(py, name, obj)?;
    v.iter()
        .enumerate()
        .map(|(i, x)| {
            if *x >= 0.0 && x.fract() == 0.0 {
                Ok(*x as usize)
            } else {
                Err(InvalidParameterError::new_err(format!(
                    "{name}[{i}] = {x}: must be a non-negative integer"
                )))
            }
        })
        .collect()
}

fn load_document(path: PathBuf) -> PyResult<(String, Document)> {
    guarded(|| core::load(&path))
}

fn wrong_kind(path: &std::path::Path, found: &Document, wanted: &str) -> PyErr {
    to_py(Error::File {
        path: path.display().to_string(),
        reason: format!("holds a {}, not a {wanted}", found.kind()),
    })
}

/// The skill graph of a task (000 §III-C).
#[pyclass(module = "manigraph", name = "SkillGraph", frozen)]
pub struct PySkillGraph {
    pub(crate) inner: core::SkillGraph,
    #[pyo3(get)]
    task: String,
}

#[pymethods]
impl PySkillGraph {
    /// Builds a skill graph from segment ends: `final_poses` (N, 6) as position + Euler angles,
    /// `demo` (N,) the demonstration of each segment, `start` (N,) its first frame (order within
    /// a demonstration; default: the given order), optional `target_poses` / `target_forces`
    /// (N, 6) for the controller targets, `target_grips` (N, g) for gripper targets and `end`
    /// (N,) each segment's end frame (exclusive; gives the skills' durations).
    #[staticmethod]
    #[pyo3(signature = (final_poses, demo, start=None, target_poses=None, target_forces=None, *,
                        target_grips=None, end=None,
                        task="task", angle_weight=0.05, n_skills=None, max_skills=12, seed=0))]
    #[allow(clippy::too_many_arguments)]
    fn build(
        py: Python<'_>,
        final_poses: &Bound<'_, PyAny>,
        demo: &Bound<'_, PyAny>,
        start: Option<&Bound<'_, PyAny>>,
        target_poses: Option<&Bound<'_, PyAny>>,
        target_forces: Option<&Bound<'_, PyAny>>,
        target_grips: Option<&Bound<'_, PyAny>>,
        end: Option<&Bound<'_, PyAny>>,
        task: &str,
        angle_weight: f64,
        n_skills: Option<usize>,
        max_skills: usize,
        seed: u64,
    ) -> PyResult<Self> {
        let (poses, n, cols) = matrix(py, "final_poses", final_poses)?;
        if cols != 6 {
            return Err(to_py(Error::shape(
                "final_poses",
                "shape (N, 6): position and Euler angles",
                format!("shape ({n}, {cols})"),
            )));
        }
        let demo = indices(py, "demo", demo)?;
        check_rows("demo", demo.len(), n)?;
        let start = match start {
            Some(s) => indices(py, "start", s)?,
            None => (0..n).collect(),
        };
        check_rows("start", start.len(), n)?;
        let end = match end {
            Some(e) => {
                let e = indices(py, "end", e)?;
                check_rows("end", e.len(), n)?;
                if let Some(i) = (0..n).find(|&i| e[i] <= start[i]) {
                    return Err(to_py(Error::invalid(
                        format!("end[{i}]"),
                        e[i],
                        format!("must be after start[{i}] = {}", start[i]),
                    )));
                }
                e
            }
            None => start.iter().map(|s| s + 1).collect(),
        };
        let grips = match target_grips {
            Some(g) => {
                let (v, r, c) = matrix(py, "target_grips", g)?;
                check_rows("target_grips", r, n)?;
                Some((v, c))
            }
            None => None,
        };
        let six = |name: &str, obj: Option<&Bound<'_, PyAny>>| -> PyResult<Option<Vec<f64>>> {
            obj.map(|o| {
                let (v, r, c) = matrix(py, name, o)?;
                if r != n || c != 6 {
                    return Err(to_py(Error::shape(
                        name,
                        format!("shape ({n}, 6)"),
                        format!("shape ({r}, {c})"),
                    )));
                }
                Ok(v)
            })
            .transpose()
        };
        let tp = six("target_poses", target_poses)?;
        let tf = six("target_forces", target_forces)?;
        let row = |v: &[f64], i: usize| -> [f64; 6] {
            let mut r = [0.0; 6];
            r.copy_from_slice(&v[i * 6..i * 6 + 6]);
            r
        };
        let segments: Vec<Segment> = (0..n)
            .map(|i| Segment {
                demo: demo[i],
                start: start[i],
                end: end[i],
                final_pose: row(&poses, i),
                target_pose: tp.as_ref().map(|v| row(v, i)),
                target_force: tf.as_ref().map(|v| row(v, i)),
                target_grip: grips.as_ref().map(|(v, c)| v[i * c..(i + 1) * c].to_vec()),
            })
            .collect();
        let options = SkillGraphOptions {
            angle_weight,
            n_skills,
            max_skills,
            seed,
        };
        let inner = py.detach(|| guarded(|| core::SkillGraph::build(&segments, &options)))?;
        Ok(Self {
            inner,
            task: task.into(),
        })
    }

    #[getter]
    fn num_skills(&self) -> usize {
        self.inner.num_skills()
    }
    /// Nodes as dicts: id, goal_pose, target_pose, target_force, support.
    #[getter]
    fn nodes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.inner.nodes)
    }
    /// Edges as dicts: from, to, count, probability.
    #[getter]
    fn edges<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.inner.edges)
    }
    #[getter]
    fn start_probability<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.start_probability.clone().into_pyarray(py)
    }
    #[getter]
    fn end_probability<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.end_probability.clone().into_pyarray(py)
    }
    /// Per input segment its skill, -1 where removed as an oversegmentation.
    #[getter]
    fn assignments<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        let v: Vec<i64> = self
            .inner
            .assignments
            .iter()
            .map(|a| a.map_or(-1, |s| s as i64))
            .collect();
        v.into_pyarray(py)
    }
    #[getter]
    fn eigenvalues<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.eigenvalues.clone().into_pyarray(py)
    }
    /// (k, k) transition probabilities; each row plus end_probability sums to 1.
    #[getter]
    fn transition_matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let k = self.inner.num_skills();
        let mut m = numpy::ndarray::Array2::<f64>::zeros((k, k));
        for e in &self.inner.edges {
            m[(e.from, e.to)] = e.probability;
        }
        m.into_pyarray(py)
    }
    fn next_skills(&self, skill: usize) -> PyResult<Vec<(usize, f64)>> {
        guarded(|| self.inner.next_skills(skill))
    }
    /// The skills a replay runs: the most probable path, taken greedily (its last skill is
    /// the manipulation graph's goal).
    #[pyo3(signature = (max_len=core::REPLAY_MAX_SKILLS))]
    fn replay_path(&self, max_len: usize) -> Vec<usize> {
        self.inner.replay_path(max_len)
    }
    #[pyo3(signature = (seed=0, max_len=32))]
    fn sample_traversal(&self, seed: u64, max_len: usize) -> Vec<usize> {
        self.inner.sample_traversal(seed, max_len)
    }
    fn traversal_probability(&self, path: Vec<usize>) -> f64 {
        self.inner.traversal_probability(&path)
    }
    /// Writes the graph file atomically (see `manigraph.load_graph`).
    fn save(&self, path: PathBuf) -> PyResult<()> {
        guarded(|| core::save(&path, &self.task, &Document::SkillGraph(self.inner.clone())))
    }
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        match load_document(path.clone())? {
            (task, Document::SkillGraph(inner)) => Ok(Self { inner, task }),
            (_, other) => Err(wrong_kind(&path, &other, "skill_graph")),
        }
    }
    fn to_dot(&self) -> String {
        let mut out = String::from("digraph skill_graph {\n  rankdir=LR;\n");
        for n in &self.inner.nodes {
            out += &format!(
                "  skill_{0} [label=\"skill {0}\\n{1} segments\"];\n",
                n.id, n.support
            );
        }
        for e in &self.inner.edges {
            out += &format!(
                "  skill_{} -> skill_{} [label=\"{:.2}\"];\n",
                e.from, e.to, e.probability
            );
        }
        out + "}\n"
    }
    fn __repr__(&self) -> String {
        format!(
            "SkillGraph(task={:?}, skills={}, edges={})",
            self.task,
            self.inner.num_skills(),
            self.inner.edges.len()
        )
    }
}

/// A verdict of the mode detector.
#[pyclass(module = "manigraph", name = "ModeVerdict", frozen)]
pub struct PyVerdict {
    /// The recognised mode, or None when the signal is novel.
    #[pyo3(get)]
    mode: Option<usize>,
    #[pyo3(get)]
    nearest: usize,
    #[pyo3(get)]
    confidence: f64,
    #[pyo3(get)]
    novel: bool,
    #[pyo3(get)]
    distance: f64,
}

impl From<core::Verdict> for PyVerdict {
    fn from(v: core::Verdict) -> Self {
        Self {
            mode: v.mode,
            nearest: v.nearest,
            confidence: v.confidence,
            novel: v.novel,
            distance: v.distance,
        }
    }
}

#[pymethods]
impl PyVerdict {
    fn __repr__(&self) -> String {
        format!(
            "ModeVerdict(mode={:?}, confidence={:.3}, novel={}, distance={:.3})",
            self.mode, self.confidence, self.novel, self.distance
        )
    }
}

/// Recognises modes from exploration signals, and flags signals that resemble none.
#[pyclass(module = "manigraph", name = "ModeDetector", frozen)]
pub struct PyModeDetector {
    inner: core::ModeDetector,
}

#[pymethods]
impl PyModeDetector {
    /// Fits on (N, F) features with their modes (N,), numbered 0..k.
    #[staticmethod]
    fn fit(
        py: Python<'_>,
        features: &Bound<'_, PyAny>,
        labels: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let (f, rows, dim) = matrix(py, "features", features)?;
        let labels = indices(py, "labels", labels)?;
        check_rows("labels", labels.len(), rows)?;
        Ok(Self {
            inner: guarded(|| core::ModeDetector::fit(&f, dim, &labels))?,
        })
    }
    #[getter]
    fn num_modes(&self) -> usize {
        self.inner.models.len()
    }
    #[getter]
    fn novelty_thresholds(&self) -> Vec<f64> {
        self.inner
            .models
            .iter()
            .map(|m| m.novelty_threshold)
            .collect()
    }
    fn classify(&self, py: Python<'_>, x: &Bound<'_, PyAny>) -> PyResult<PyVerdict> {
        let x = vector(py, "x", x)?;
        Ok(guarded(|| self.inner.classify(&x))?.into())
    }
    #[pyo3(signature = (path, task="task"))]
    fn save(&self, path: PathBuf, task: &str) -> PyResult<()> {
        guarded(|| core::save(&path, task, &Document::ModeDetector(self.inner.clone())))
    }
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        match load_document(path.clone())? {
            (_, Document::ModeDetector(inner)) => Ok(Self { inner }),
            (_, other) => Err(wrong_kind(&path, &other, "mode_detector")),
        }
    }
}

/// The manipulation graph of a task (000 §III-E).
#[pyclass(module = "manigraph", name = "ManipulationGraph", frozen)]
pub struct PyManipulationGraph {
    pub(crate) inner: core::ManipulationGraph,
    #[pyo3(get)]
    task: String,
    labels: Vec<usize>,
}

#[pymethods]
impl PyManipulationGraph {
    /// Discovers modes from exploration features (N, F) after skill replays, given per
    /// exploration the skill it followed (N,) and whether that execution was nominal (N,).
    /// With `detector_features` (M, F) and `detector_rows` (M,) naming each row's exploration,
    /// the mode detector is fitted on those rows (e.g. the short windows the oracle judges)
    /// instead of on `features`. With `discovery_features` (N, G), one row per exploration
    /// like `features`, modes are clustered from those rows instead (the detectors still
    /// read `features`).
    #[staticmethod]
    #[pyo3(signature = (skill_graph, features, skills, nominal, *, detector_features=None,
                        detector_rows=None, discovery_features=None, n_modes=None, max_modes=12,
                        seed=0))]
    #[allow(clippy::too_many_arguments)]
    fn build(
        py: Python<'_>,
        skill_graph: &PySkillGraph,
        features: &Bound<'_, PyAny>,
        skills: &Bound<'_, PyAny>,
        nominal: &Bound<'_, PyAny>,
        detector_features: Option<&Bound<'_, PyAny>>,
        detector_rows: Option<&Bound<'_, PyAny>>,
        discovery_features: Option<&Bound<'_, PyAny>>,
        n_modes: Option<usize>,
        max_modes: usize,
        seed: u64,
    ) -> PyResult<Self> {
        let (f, rows, dim) = matrix(py, "features", features)?;
        let discovery = match discovery_features {
            None => None,
            Some(d) => {
                let (d, n, ddim) = matrix(py, "discovery_features", d)?;
                check_rows("discovery_features", n, rows)?;
                // Checked here, under its own name: mode discovery would call it "features".
                if ddim == 0 {
                    return Err(to_py(Error::invalid(
                        "discovery_features",
                        "0 columns",
                        "needs at least one feature per exploration",
                    )));
                }
                check_finite("discovery_features", &d, ddim, 0).map_err(to_py)?;
                Some((d, ddim))
            }
        };
        let detector = match (detector_features, detector_rows) {
            (None, None) => None,
            (Some(df), Some(dr)) => {
                let (df, m, ddim) = matrix(py, "detector_features", df)?;
                if ddim != dim {
                    return Err(to_py(Error::shape(
                        "detector_features",
                        format!("{dim} columns, like features"),
                        format!("{ddim} columns"),
                    )));
                }
                let dr = indices(py, "detector_rows", dr)?;
                check_rows("detector_rows", dr.len(), m)?;
                Some((df, dr))
            }
            _ => {
                return Err(InvalidParameterError::new_err(
                    "detector_features and detector_rows go together: give both or neither",
                ));
            }
        };
        let skills = indices(py, "skills", skills)?;
        check_rows("skills", skills.len(), rows)?;
        let nominal: Vec<bool> = vector(py, "nominal", nominal)?
            .iter()
            .map(|v| *v != 0.0)
            .collect();
        check_rows("nominal", nominal.len(), rows)?;
        let explorations: Vec<Exploration> = skills
            .iter()
            .zip(&nominal)
            .map(|(&skill, &nominal)| Exploration { skill, nominal })
            .collect();
        let options = ModeOptions {
            n_modes,
            max_modes,
            seed,
        };
        let sg = skill_graph.inner.clone();
        let (inner, labels) = py.detach(|| {
            guarded(|| {
                let (df, ddim) = discovery.as_ref().map_or((&f, dim), |(d, k)| (d, *k));
                let set = core::discover_modes(df, ddim, &explorations, sg.num_skills(), &options)?;
                let labels = set.labels.clone();
                let graph = match &detector {
                    None => core::ManipulationGraph::new(sg, set, &f, dim)?,
                    Some((df, dr)) => {
                        core::ManipulationGraph::with_detector_rows(sg, set, &f, df, dim, dr)?
                    }
                };
                Ok((graph, labels))
            })
        })?;
        Ok(Self {
            inner,
            task: skill_graph.task.clone(),
            labels,
        })
    }

    #[getter]
    fn skill_graph(&self) -> PySkillGraph {
        PySkillGraph {
            inner: self.inner.skills.clone(),
            task: self.task.clone(),
        }
    }
    /// Modes as dicts: id, kind ("success" or "failure"), skills, support.
    #[getter]
    fn modes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.inner.modes)
    }
    /// The mode of each training exploration (empty after loading from a file).
    #[getter]
    fn labels<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        let v: Vec<i64> = self.labels.iter().map(|&l| l as i64).collect();
        v.into_pyarray(py)
    }
    #[getter]
    fn goal_skill(&self) -> usize {
        self.inner.goal_skill
    }
    #[getter]
    fn num_modes(&self) -> usize {
        self.inner.modes.len()
    }
    fn success_mode(&self, skill: usize) -> PyResult<Option<usize>> {
        guarded(|| self.inner.success_mode(skill))
    }
    fn failure_modes(&self, skill: usize) -> PyResult<Vec<usize>> {
        guarded(|| {
            self.inner.success_mode(skill)?;
            Ok(self.inner.failure_modes[skill].clone())
        })
    }
    fn is_failure(&self, skill: usize, mode: usize) -> PyResult<bool> {
        guarded(|| self.inner.is_failure(skill, mode))
    }
    fn next_skills(&self, skill: usize) -> PyResult<Vec<(usize, f64)>> {
        guarded(|| self.inner.next_skills(skill))
    }
    fn distance_to_goal(&self, skill: usize) -> PyResult<Option<usize>> {
        guarded(|| self.inner.distance_to_goal(skill))
    }
    /// The verdict on an exploration signal (one per exploration, as modes were discovered
    /// from), by the exploration detector.
    fn classify(&self, py: Python<'_>, x: &Bound<'_, PyAny>) -> PyResult<PyVerdict> {
        let x = vector(py, "x", x)?;
        Ok(guarded(|| self.inner.exploration_detector.classify(&x))?.into())
    }
    /// The verdict on one window of the signals, as the oracle judges online, by the window
    /// detector (fitted on `detector_features` when the graph was built with them).
    fn classify_window(&self, py: Python<'_>, x: &Bound<'_, PyAny>) -> PyResult<PyVerdict> {
        let x = vector(py, "x", x)?;
        Ok(guarded(|| self.inner.detector.classify(&x))?.into())
    }
    /// Whether an end-of-skill signal shows success, a known failure, or a novel state, read
    /// against the skill's own modes (its success and failure modes): returns (success,
    /// failure, verdict). ``features`` (indices into the mode features, e.g.
    /// ``WORLD_CONTACT_FEATURES``) judges on those (where they leave the skill's modes open,
    /// posterior below 0.6, on all features among the modes they leave); by the exploration
    /// detector a reading of the skill's success mode outside its success envelope on them
    /// is novel (as an oracle's probe is). ``detector``: ``"exploration"`` (an
    /// exploration's mean window) or ``"window"`` (one online window, as the oracle reads it;
    /// with ``features`` only).
    #[pyo3(signature = (skill, x, features=None, detector="exploration"))]
    fn judge(
        &self,
        py: Python<'_>,
        skill: usize,
        x: &Bound<'_, PyAny>,
        features: Option<&Bound<'_, PyAny>>,
        detector: &str,
    ) -> PyResult<(bool, bool, PyVerdict)> {
        let x = vector(py, "x", x)?;
        let subset = features.map(|f| indices(py, "features", f)).transpose()?;
        let o = guarded(|| match (&subset, detector) {
            (Some(subset), "exploration") => self.inner.judge_on(skill, &x, subset),
            (None, "exploration") => self.inner.judge(skill, &x),
            (Some(subset), "window") => self.inner.judge_window_on(skill, &x, subset),
            _ => Err(Error::invalid(
                "detector",
                detector,
                "must be \"exploration\", or \"window\" with features",
            )),
        })?;
        Ok((o.success, o.failure, o.verdict.into()))
    }
    /// Whether mode features ``x`` lie where ``skill``'s own explorations of its success mode
    /// did (its success envelope), on ``features`` only (default: all); True for a skill
    /// without a success mode. An oracle confirms a probe of ``skill`` only inside it, on
    /// ``WORLD_CONTACT_FEATURES``.
    #[pyo3(signature = (skill, x, features=None))]
    fn within_success_envelope(
        &self,
        py: Python<'_>,
        skill: usize,
        x: &Bound<'_, PyAny>,
        features: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<bool> {
        let x = vector(py, "x", x)?;
        let subset = match features {
            Some(f) => indices(py, "features", f)?,
            None => (0..self.inner.detector.dim).collect(),
        };
        guarded(|| self.inner.within_success_envelope(skill, &x, &subset))
    }
    fn to_dot(&self) -> String {
        self.inner.to_dot()
    }
    fn save(&self, path: PathBuf) -> PyResult<()> {
        guarded(|| {
            core::save(
                &path,
                &self.task,
                &Document::ManipulationGraph(self.inner.clone()),
            )
        })
    }
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        match load_document(path.clone())? {
            (task, Document::ManipulationGraph(inner)) => Ok(Self {
                inner,
                task,
                labels: Vec::new(),
            }),
            (_, other) => Err(wrong_kind(&path, &other, "manipulation_graph")),
        }
    }
    fn __repr__(&self) -> String {
        format!(
            "ManipulationGraph(task={:?}, skills={}, modes={})",
            self.task,
            self.inner.skills.num_skills(),
            self.inner.modes.len()
        )
    }
}

/// Cuts one demonstration at its changepoints into segments: a dict of arrays `demo`,
/// `start`, `end` (frames, end exclusive), `final_pose` (N, 6), and the controller targets
/// `target_pose` / `target_force` (N, 6) read `target_delay` frames after each segment's last
/// frame (10 frames = 100 ms at 100 Hz, as in the papers; `target_force` is None without
/// `force`). The arrays feed `SkillGraph.build`.
#[pyfunction]
#[pyo3(signature = (changepoints, pose, force=None, *, target_delay=10, demo=0))]
fn segments_from_changepoints<'py>(
    py: Python<'py>,
    changepoints: &Bound<'_, PyAny>,
    pose: &Bound<'_, PyAny>,
    force: Option<&Bound<'_, PyAny>>,
    target_delay: usize,
    demo: usize,
) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
    let cps = indices(py, "changepoints", changepoints)?;
    let (pose, rows, cols) = matrix(py, "pose", pose)?;
    if cols != 6 {
        return Err(to_py(Error::shape(
            "pose",
            "shape (T, 6)",
            format!("shape ({rows}, {cols})"),
        )));
    }
    let force = force
        .map(|f| matrix(py, "force", f).map(|m| m.0))
        .transpose()?;
    let segs = guarded(|| {
        core::segments_from_changepoints(demo, &cps, &pose, force.as_deref(), target_delay)
    })?;
    let n = segs.len();
    let table = |f: &dyn Fn(&Segment) -> Option<[f64; 6]>| -> Option<Vec<f64>> {
        segs.iter()
            .map(f)
            .collect::<Option<Vec<_>>>()
            .map(|v| v.concat())
    };
    let arr = |v: Vec<f64>| {
        numpy::ndarray::Array2::from_shape_vec((n, 6), v)
            .expect("n x 6 by construction")
            .into_pyarray(py)
    };
    let out = pyo3::types::PyDict::new(py);
    out.set_item("demo", vec![demo as i64; n].into_pyarray(py))?;
    out.set_item(
        "start",
        segs.iter()
            .map(|s| s.start as i64)
            .collect::<Vec<_>>()
            .into_pyarray(py),
    )?;
    out.set_item(
        "end",
        segs.iter()
            .map(|s| s.end as i64)
            .collect::<Vec<_>>()
            .into_pyarray(py),
    )?;
    out.set_item(
        "final_pose",
        arr(table(&|s| Some(s.final_pose)).expect("always present")),
    )?;
    out.set_item("target_pose", table(&|s| s.target_pose).map(arr))?;
    out.set_item("target_force", table(&|s| s.target_force).map(arr))?;
    Ok(out)
}

/// The kind a graph file holds: "skill_graph", "manipulation_graph" or "mode_detector".
#[pyfunction]
fn graph_file_kind(path: PathBuf) -> PyResult<(String, String)> {
    let (task, doc) = load_document(path)?;
    Ok((doc.kind().to_string(), task))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySkillGraph>()?;
    m.add_class::<PyModeDetector>()?;
    m.add_class::<PyVerdict>()?;
    m.add_class::<PyManipulationGraph>()?;
    m.add_function(wrap_pyfunction!(graph_file_kind, m)?)?;
    m.add_function(wrap_pyfunction!(segments_from_changepoints, m)?)?;
    m.add("GRAPH_SCHEMA_VERSION", core::SCHEMA_VERSION)?;
    m.add("REPLAY_MAX_SKILLS", core::REPLAY_MAX_SKILLS)?;
    Ok(())
}
