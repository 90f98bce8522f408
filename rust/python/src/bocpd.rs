//! Python classes for BOCPD: the two priors, the detector, its step and its segmentation.

use manigraph_core::Error;
use manigraph_core::bocpd::{self as core, BocpdOptions, DecisionRule, NiwModel, NormalGammaModel};
use manigraph_core::standardize;
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;

use crate::arrays::{matrix, vector, with_matrix};
use crate::errors::{InvalidParameterError, guarded, to_py};

/// Normal-Inverse-Wishart prior of the joint multivariate Student-t model.
#[pyclass(module = "manigraph", name = "NiwPrior", frozen, from_py_object)]
#[derive(Clone)]
pub struct PyNiwPrior {
    inner: core::NiwPrior,
}

#[pymethods]
impl PyNiwPrior {
    #[new]
    #[pyo3(signature = (*, mean, kappa, dof, scale))]
    fn new(
        py: Python<'_>,
        mean: &Bound<'_, PyAny>,
        kappa: f64,
        dof: f64,
        scale: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let mean = vector(py, "mean", mean)?;
        let (scale, rows, cols) = matrix(py, "scale", scale)?;
        let d = mean.len();
        if rows != d || cols != d {
            return Err(to_py(Error::Shape {
                name: "scale".into(),
                expected: format!("a {d} x {d} matrix (d = len(mean))"),
                found: format!("{rows} x {cols}"),
            }));
        }
        let inner = guarded(|| core::NiwPrior::new(mean, kappa, dof, scale))?;
        Ok(Self { inner })
    }

    /// The default prior for standardised signals of dimension d.
    #[staticmethod]
    fn default(d: usize) -> PyResult<Self> {
        Ok(Self {
            inner: guarded(|| core::NiwPrior::default_for(d))?,
        })
    }

    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    #[getter]
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.mean().to_vec().into_pyarray(py)
    }
    #[getter]
    fn kappa(&self) -> f64 {
        self.inner.kappa()
    }
    #[getter]
    fn dof(&self) -> f64 {
        self.inner.dof()
    }
    #[getter]
    fn scale<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let d = self.inner.dim();
        let rows: Vec<Vec<f64>> = self.inner.scale().chunks(d).map(|r| r.to_vec()).collect();
        Ok(PyArray2::from_vec2(py, &rows).expect("square by construction"))
    }

    fn __repr__(&self) -> String {
        format!(
            "NiwPrior(d={}, kappa={}, dof={})",
            self.inner.dim(),
            self.inner.kappa(),
            self.inner.dof()
        )
    }
}

/// Independent Normal-Gamma prior per channel (the diagonal model).
#[pyclass(
    module = "manigraph",
    name = "NormalGammaPrior",
    frozen,
    from_py_object
)]
#[derive(Clone)]
pub struct PyNormalGammaPrior {
    inner: core::NormalGammaPrior,
}

#[pymethods]
impl PyNormalGammaPrior {
    #[new]
    #[pyo3(signature = (*, mean, kappa, alpha, beta))]
    fn new(
        py: Python<'_>,
        mean: &Bound<'_, PyAny>,
        kappa: f64,
        alpha: f64,
        beta: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let mean = vector(py, "mean", mean)?;
        let beta = vector(py, "beta", beta)?;
        Ok(Self {
            inner: guarded(|| core::NormalGammaPrior::new(mean, kappa, alpha, beta))?,
        })
    }

    #[staticmethod]
    fn default(d: usize) -> PyResult<Self> {
        Ok(Self {
            inner: guarded(|| core::NormalGammaPrior::default_for(d))?,
        })
    }

    /// The per-channel marginals of a NIW prior.
    #[staticmethod]
    fn from_niw(prior: &PyNiwPrior) -> Self {
        Self {
            inner: core::NormalGammaPrior::from_niw(&prior.inner),
        }
    }

    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    #[getter]
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.mean().to_vec().into_pyarray(py)
    }
    #[getter]
    fn kappa(&self) -> f64 {
        self.inner.kappa()
    }
    #[getter]
    fn alpha(&self) -> f64 {
        self.inner.alpha()
    }
    #[getter]
    fn beta<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.beta().to_vec().into_pyarray(py)
    }

    fn __repr__(&self) -> String {
        format!(
            "NormalGammaPrior(d={}, kappa={}, alpha={})",
            self.inner.dim(),
            self.inner.kappa(),
            self.inner.alpha()
        )
    }
}

/// What one online step reports.
#[pyclass(module = "manigraph", name = "BocpdStep", frozen)]
pub struct PyStep {
    /// Probability that frame `frame` (= t - lag) started a segment.
    #[pyo3(get)]
    changepoint_probability: f64,
    /// The most probable run length after this frame.
    #[pyo3(get)]
    map_run_length: usize,
    /// The frame judged at this step, or None during the first `lag` frames.
    #[pyo3(get)]
    frame: Option<usize>,
    /// A changepoint this step declared, or None.
    #[pyo3(get)]
    changepoint: Option<usize>,
}

#[pymethods]
impl PyStep {
    fn __repr__(&self) -> String {
        format!(
            "BocpdStep(changepoint_probability={:.6}, map_run_length={}, frame={:?}, changepoint={:?})",
            self.changepoint_probability, self.map_run_length, self.frame, self.changepoint
        )
    }
}

/// The segmentation of a whole series.
#[pyclass(module = "manigraph", name = "Segmentation", frozen)]
pub struct PySegmentation {
    inner: core::Segmentation,
}

#[pymethods]
impl PySegmentation {
    /// Frames that start a segment (frame 0 excluded), ascending.
    #[getter]
    fn changepoints<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        let v: Vec<i64> = self.inner.changepoints.iter().map(|&c| c as i64).collect();
        v.into_pyarray(py)
    }
    /// Per frame, the probability that it started a segment (judged `lag` frames later).
    #[getter]
    fn changepoint_probability<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.changepoint_probability.clone().into_pyarray(py)
    }
    /// Per frame, the most probable run length.
    #[getter]
    fn map_run_length<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        let v: Vec<i64> = self
            .inner
            .map_run_length
            .iter()
            .map(|&c| c as i64)
            .collect();
        v.into_pyarray(py)
    }
    /// Posterior mass discarded by pruning over the series.
    #[getter]
    fn discarded_mass(&self) -> f64 {
        self.inner.discarded_mass
    }
    /// Mean number of run lengths kept per step.
    #[getter]
    fn mean_run_lengths(&self) -> f64 {
        self.inner.mean_run_lengths
    }
    /// `(start, stop)` frame ranges of the segments, stop exclusive.
    fn segments(&self) -> Vec<(usize, usize)> {
        let n = self.inner.map_run_length.len();
        let mut bounds = vec![0];
        bounds.extend(&self.inner.changepoints);
        bounds.push(n);
        bounds.windows(2).map(|w| (w[0], w[1])).collect()
    }
    fn __len__(&self) -> usize {
        self.inner.changepoints.len() + 1
    }
    fn __repr__(&self) -> String {
        format!(
            "Segmentation(frames={}, changepoints={:?})",
            self.inner.map_run_length.len(),
            self.inner.changepoints
        )
    }
}

enum Detector {
    Niw(core::Bocpd<NiwModel>),
    Diagonal(core::Bocpd<NormalGammaModel>),
}

macro_rules! with_detector {
    ($det:expr, $d:ident => $body:expr) => {
        match $det {
            Detector::Niw($d) => $body,
            Detector::Diagonal($d) => $body,
        }
    };
}

/// Bayesian online changepoint detector (Adams & MacKay) over a conjugate prior.
#[pyclass(module = "manigraph", name = "Bocpd")]
pub struct PyBocpd {
    detector: Detector,
}

fn parse_rule(rule: &str, threshold: f64) -> PyResult<DecisionRule> {
    match rule {
        "threshold" => Ok(DecisionRule::Threshold(threshold)),
        "map" => Ok(DecisionRule::MapRunLength),
        other => Err(InvalidParameterError::new_err(format!(
            "rule = {other:?}: must be \"threshold\" or \"map\""
        ))),
    }
}

#[pymethods]
impl PyBocpd {
    #[new]
    #[pyo3(signature = (prior, hazard=1.0/250.0, exact=false, prune_below=1e-8,
                        max_run_lengths=None, rule="threshold", threshold=0.5, lag=5,
                        min_separation=1))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        prior: &Bound<'_, PyAny>,
        hazard: f64,
        exact: bool,
        prune_below: f64,
        max_run_lengths: Option<usize>,
        rule: &str,
        threshold: f64,
        lag: usize,
        min_separation: usize,
    ) -> PyResult<Self> {
        let options = BocpdOptions {
            hazard,
            exact,
            prune_below,
            max_run_lengths,
            rule: parse_rule(rule, threshold)?,
            lag,
            min_separation,
        };
        let detector = if let Ok(p) = prior.extract::<PyNiwPrior>() {
            Detector::Niw(guarded(|| {
                core::Bocpd::new(NiwModel::new(p.inner.clone()), options)
            })?)
        } else if let Ok(p) = prior.extract::<PyNormalGammaPrior>() {
            Detector::Diagonal(guarded(|| {
                core::Bocpd::new(NormalGammaModel::new(p.inner.clone()), options)
            })?)
        } else {
            return Err(InvalidParameterError::new_err(format!(
                "prior: expected a NiwPrior or a NormalGammaPrior, got {}",
                prior.get_type().name()?
            )));
        };
        Ok(Self { detector })
    }

    /// Dimension of one frame.
    #[getter]
    fn dim(&self) -> usize {
        with_detector!(&self.detector, d => d.dim())
    }
    /// Frames absorbed since the last reset.
    #[getter]
    fn time(&self) -> usize {
        with_detector!(&self.detector, d => d.time())
    }
    /// Run lengths currently kept.
    #[getter]
    fn num_run_lengths(&self) -> usize {
        with_detector!(&self.detector, d => d.num_run_lengths())
    }
    /// Posterior mass discarded by pruning since the last reset.
    #[getter]
    fn discarded_mass(&self) -> f64 {
        with_detector!(&self.detector, d => d.discarded_mass())
    }
    #[getter]
    fn hazard(&self) -> f64 {
        with_detector!(&self.detector, d => d.options().hazard)
    }
    #[getter]
    fn lag(&self) -> usize {
        with_detector!(&self.detector, d => d.options().lag)
    }
    #[getter]
    fn exact(&self) -> bool {
        with_detector!(&self.detector, d => d.options().exact)
    }

    /// Absorbs one frame (shape (d,)) and returns the step's readout.
    fn update(&mut self, py: Python<'_>, x: &Bound<'_, PyAny>) -> PyResult<PyStep> {
        let x = vector(py, "x", x)?;
        let step = with_detector!(&mut self.detector, d => guarded(|| d.update(&x)))?;
        Ok(PyStep {
            changepoint_probability: step.changepoint_probability,
            map_run_length: step.map_run_length,
            frame: step.frame,
            changepoint: step.changepoint,
        })
    }

    /// Forgets all frames.
    fn reset(&mut self) {
        with_detector!(&mut self.detector, d => d.reset())
    }

    /// The current run-length posterior as (run length, probability) pairs, shortest first.
    fn run_length_distribution(&self) -> Vec<(usize, f64)> {
        with_detector!(&self.detector, d => d.run_length_distribution())
    }

    /// Segments a (T, d) series from a fresh state (the GIL is released meanwhile).
    #[pyo3(name = "run")]
    fn run_series(&mut self, py: Python<'_>, x: &Bound<'_, PyAny>) -> PyResult<PySegmentation> {
        // Read in place: the series is not copied (a long one would cost ~10% of the run). It
        // must not be written from another thread meanwhile.
        let dim = self.dim();
        let detector = &mut self.detector;
        let inner = with_matrix(py, "X", x, |data, rows, cols| {
            check_dim(dim, rows, cols)?;
            with_detector!(detector, d => py.detach(|| guarded(|| d.run(&data))))
        })?;
        Ok(PySegmentation { inner })
    }

    /// The exact (T, T) run-length posterior, `post[t-1, r] = P(r_t = r | x_1..t)`.
    fn run_length_posterior<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'_, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let dim = self.dim();
        let (post, rows) = with_matrix(py, "X", x, |data, rows, cols| {
            check_dim(dim, rows, cols)?;
            let post = with_detector!(&self.detector, d => py.detach(|| guarded(|| d.run_length_posterior(&data))))?;
            Ok((post, rows))
        })?;
        let arr = numpy::ndarray::Array2::from_shape_vec((rows, rows), post)
            .expect("T x T by construction");
        Ok(arr.into_pyarray(py))
    }

    fn __repr__(&self) -> String {
        with_detector!(&self.detector, d => format!(
            "Bocpd(d={}, hazard={}, exact={}, lag={})",
            d.dim(), d.options().hazard, d.options().exact, d.options().lag
        ))
    }
}

/// A series of `cols` channels for a detector of dimension `d`.
fn check_dim(d: usize, rows: usize, cols: usize) -> PyResult<()> {
    if cols != d {
        return Err(to_py(Error::Shape {
            name: "X".into(),
            expected: format!("shape (T, {d})"),
            found: format!("shape ({rows}, {cols})"),
        }));
    }
    Ok(())
}

/// Per-channel standardisation fitted on a series.
#[pyclass(module = "manigraph", name = "Standardizer", frozen)]
pub struct PyStandardizer {
    inner: standardize::Standardizer,
}

#[pymethods]
impl PyStandardizer {
    /// Fits channel means and standard deviations on a (T, d) series.
    #[staticmethod]
    fn fit(py: Python<'_>, x: &Bound<'_, PyAny>) -> PyResult<Self> {
        let (data, rows, cols) = matrix(py, "X", x)?;
        if rows == 0 {
            return Err(to_py(Error::Empty {
                name: "X".into(),
                what: "the series (no frames)".into(),
            }));
        }
        Ok(Self {
            inner: guarded(|| standardize::Standardizer::fit(&data, cols))?,
        })
    }

    #[getter]
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.mean().to_vec().into_pyarray(py)
    }
    #[getter]
    fn std<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.std().to_vec().into_pyarray(py)
    }

    /// `(X - mean) / std`, as a new (T, d) array.
    fn transform<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'_, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (mut data, rows, cols) = matrix(py, "X", x)?;
        let d = self.inner.mean().len();
        if cols != d {
            return Err(to_py(Error::Shape {
                name: "X".into(),
                expected: format!("shape (T, {d})"),
                found: format!("shape ({rows}, {cols})"),
            }));
        }
        guarded(|| self.inner.transform(&mut data))?;
        let arr = numpy::ndarray::Array2::from_shape_vec((rows, cols), data)
            .expect("rows x cols by construction");
        Ok(arr.into_pyarray(py))
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyNiwPrior>()?;
    m.add_class::<PyNormalGammaPrior>()?;
    m.add_class::<PyBocpd>()?;
    m.add_class::<PyStep>()?;
    m.add_class::<PySegmentation>()?;
    m.add_class::<PyStandardizer>()?;
    Ok(())
}
