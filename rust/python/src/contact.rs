//! Python classes for contact-state templates and the task grammar (002).

use manigraph_core::contact::{self as core, Level, Pattern, TaskGrammar, Thresholds, Violation};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString, PyTuple};

use crate::arrays::matrix;
use crate::errors::{InvalidParameterError, guarded};

/// A pattern from a string such as "HLN..." or a sequence of symbols ("H", "L", "N").
fn pattern(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Pattern> {
    let symbols: Vec<String> = if let Ok(s) = obj.cast::<PyString>() {
        s.to_str()?.chars().map(|c| c.to_string()).collect()
    } else {
        obj.try_iter()
            .map_err(|_| {
                InvalidParameterError::new_err(format!(
                    "{name}: expected a sequence of level symbols (\"N\", \"L\", \"H\")"
                ))
            })?
            .map(|item| item.and_then(|i| i.str()?.extract::<String>()))
            .collect::<PyResult<_>>()?
    };
    symbols
        .iter()
        .enumerate()
        .map(|(i, s)| {
            Level::from_symbol(s.trim()).ok_or_else(|| {
                InvalidParameterError::new_err(format!(
                    "{name}[{i}] = {s:?}: unknown level symbol (use \"N\", \"L\" or \"H\")"
                ))
            })
        })
        .collect()
}

fn as_tuple<'py>(py: Python<'py>, p: &[Level]) -> PyResult<Bound<'py, PyTuple>> {
    PyTuple::new(py, p.iter().map(|l| l.symbol().to_string()))
}

/// Contact-state templates: `P(T | E)` by counting, maximum-posterior classification.
#[pyclass(module = "manigraph", name = "ContactTemplates")]
pub struct PyContactTemplates {
    inner: Option<core::ContactTemplates>,
}

impl PyContactTemplates {
    fn fitted(&self) -> PyResult<&core::ContactTemplates> {
        self.inner
            .as_ref()
            .ok_or_else(|| InvalidParameterError::new_err("ContactTemplates: call fit() first"))
    }
}

#[pymethods]
impl PyContactTemplates {
    #[new]
    fn new() -> Self {
        Self { inner: None }
    }

    /// Counts `patterns` (sequences of "N"/"L"/"H") per label; `prior` maps labels to
    /// probabilities (default uniform).
    #[pyo3(signature = (patterns, labels, prior=None))]
    fn fit<'py>(
        mut slf: PyRefMut<'py, Self>,
        patterns: &Bound<'py, PyAny>,
        labels: Vec<String>,
        prior: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<PyRefMut<'py, Self>> {
        let pats: Vec<Pattern> = patterns
            .try_iter()?
            .enumerate()
            .map(|(i, p)| pattern(&p?, &format!("patterns[{i}]")))
            .collect::<PyResult<_>>()?;
        let mut order: Vec<String> = Vec::new();
        for l in &labels {
            if !order.contains(l) {
                order.push(l.clone());
            }
        }
        let prior: Option<Vec<f64>> = match prior {
            None => None,
            Some(d) => {
                let unknown: Vec<String> = d
                    .keys()
                    .iter()
                    .map(|k| k.str().map(|s| s.to_string()))
                    .collect::<PyResult<Vec<_>>>()?
                    .into_iter()
                    .filter(|k| !order.contains(k))
                    .collect();
                if !unknown.is_empty() {
                    return Err(InvalidParameterError::new_err(format!(
                        "prior: labels {unknown:?} have no patterns"
                    )));
                }
                Some(
                    order
                        .iter()
                        .map(|l| {
                            d.get_item(l)?
                                .ok_or_else(|| {
                                    InvalidParameterError::new_err(format!(
                                        "prior: no entry for label {l:?}"
                                    ))
                                })?
                                .extract::<f64>()
                        })
                        .collect::<PyResult<_>>()?,
                )
            }
        };
        slf.inner = Some(guarded(|| {
            core::ContactTemplates::fit(&pats, &labels, prior.as_deref())
        })?);
        Ok(slf)
    }

    #[getter]
    fn labels(&self) -> PyResult<Vec<String>> {
        Ok(self.fitted()?.labels().to_vec())
    }
    #[getter]
    fn regions(&self) -> PyResult<usize> {
        Ok(self.fitted()?.regions())
    }

    /// `{pattern tuple: P(T = pattern | E = label)}` over the patterns seen with `label`.
    fn distribution<'py>(&self, py: Python<'py>, label: &str) -> PyResult<Bound<'py, PyDict>> {
        let t = self.fitted()?;
        let d = guarded(|| t.distribution(label))?;
        let out = PyDict::new(py);
        for (p, v) in d {
            out.set_item(as_tuple(py, &p)?, v)?;
        }
        Ok(out)
    }

    /// `{label: P(E = label | T = pattern)}`; empty when every likelihood is zero.
    fn posterior<'py>(
        &self,
        py: Python<'py>,
        pattern: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let t = self.fitted()?;
        let p = self::pattern(pattern, "pattern")?;
        let out = PyDict::new(py);
        if let Some(post) = guarded(|| t.posterior(&p))? {
            for (l, v) in post {
                out.set_item(l, v)?;
            }
        }
        Ok(out)
    }

    /// The label of maximum posterior, or None for "not recognized". With `smoothing = lambda`
    /// in (0, 1), unseen patterns are classified by the Hamming back-off instead.
    #[pyo3(signature = (pattern, smoothing=None))]
    fn classify(
        &self,
        pattern: &Bound<'_, PyAny>,
        smoothing: Option<f64>,
    ) -> PyResult<Option<String>> {
        let t = self.fitted()?;
        let p = self::pattern(pattern, "pattern")?;
        match smoothing {
            None => guarded(|| t.classify(&p)),
            Some(lambda) => {
                let post = guarded(|| t.smoothed_posterior(&p, lambda))?;
                Ok(post
                    .into_iter()
                    .max_by(|a, b| a.1.total_cmp(&b.1))
                    .map(|(l, _)| l))
            }
        }
    }

    /// `{label: probability}` under the Hamming back-off with factor `lam` per differing region.
    #[pyo3(signature = (pattern, lam=0.1))]
    fn smoothed_posterior<'py>(
        &self,
        py: Python<'py>,
        pattern: &Bound<'py, PyAny>,
        lam: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let t = self.fitted()?;
        let p = self::pattern(pattern, "pattern")?;
        let out = PyDict::new(py);
        for (l, v) in guarded(|| t.smoothed_posterior(&p, lam))? {
            out.set_item(l, v)?;
        }
        Ok(out)
    }
}

/// Region activation patterns of fixed-length slots of a (samples, regions) recording of 8-bit
/// tactile outputs (default 250 samples = 500 ms at 500 Hz), as tuples of "N"/"L"/"H".
#[pyfunction]
#[pyo3(signature = (tactile, slot_len=250))]
fn slot_patterns<'py>(
    py: Python<'py>,
    tactile: &Bound<'_, PyAny>,
    slot_len: usize,
) -> PyResult<Vec<Bound<'py, PyTuple>>> {
    let (data, _, regions) = matrix(py, "tactile", tactile)?;
    let pats = guarded(|| core::slot_patterns(&data, regions, slot_len, &Thresholds::default()))?;
    pats.iter().map(|p| as_tuple(py, p)).collect()
}

/// The allowed primitive sequences of a task.
#[pyclass(module = "manigraph", name = "TaskGrammar", frozen)]
pub struct PyTaskGrammar {
    inner: TaskGrammar,
}

#[pymethods]
impl PyTaskGrammar {
    /// Learns from classified slot sequences (labels, None for "not recognized").
    #[staticmethod]
    fn learn(sequences: Vec<Vec<Option<String>>>) -> PyResult<Self> {
        Ok(Self {
            inner: guarded(|| TaskGrammar::learn(&sequences))?,
        })
    }
    #[getter]
    fn starts(&self) -> Vec<String> {
        self.inner.starts.iter().cloned().collect()
    }
    #[getter]
    fn ends(&self) -> Vec<String> {
        self.inner.ends.iter().cloned().collect()
    }
    #[getter]
    fn transitions(&self) -> Vec<(String, String)> {
        self.inner.transitions.iter().cloned().collect()
    }
    /// None when the sequence is allowed, else a sentence that says where it leaves the grammar.
    fn check(&self, sequence: Vec<Option<String>>) -> Option<String> {
        self.inner.check(&sequence).map(|v| match v {
            Violation::Start(s) => {
                format!("starts with {s:?}, which no demonstration started with")
            }
            Violation::Transition { at, from, to } => {
                format!("step {at}: {from:?} -> {to:?} never followed one another")
            }
            Violation::End(s) => format!("ends with {s:?}, which no demonstration ended with"),
        })
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyContactTemplates>()?;
    m.add_class::<PyTaskGrammar>()?;
    m.add_function(wrap_pyfunction!(slot_patterns, m)?)?;
    Ok(())
}
