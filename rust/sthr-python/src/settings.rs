//! `sthr.Settings`: every field of `sthr::Settings` as a keyword argument and an attribute.

use pyo3::exceptions::{PyAttributeError, PyTypeError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

use crate::convert::json_to_py;
use crate::errors::{guard, invalid_settings, py_result};

/// The names of the settings, in the order of the Rust struct.
pub(crate) const FIELDS: [&str; 21] = [
    "method",
    "order",
    "threshold",
    "min_area_fraction",
    "transfer_cutoff",
    "max_iterations",
    "tolerance",
    "space_points",
    "time_points",
    "visibility_points",
    "threads",
    "smoothing_angle",
    "max_time_level",
    "memory_budget_mb",
    "clustering",
    "clustering_min_faces",
    "skip_constant_kernels",
    "shaft_culling",
    "final_gather",
    "gather_tolerance",
    "leaf_shapes",
];

/// Solver settings. ``Settings(**kwargs)`` starts from the default-quality preset and sets each
/// keyword (unknown keywords raise ``TypeError``, out-of-range values
/// ``InvalidSettingsError``). Every setting is also an attribute; assigning an out-of-range
/// value raises ``InvalidSettingsError`` and leaves the settings unchanged.
///
/// Settings: ``method`` ("space_time" or "frame_by_frame"), ``order`` (time basis order 1–3),
/// ``threshold`` (refinement ε, relative), ``min_area_fraction``, ``transfer_cutoff``,
/// ``max_iterations``, ``tolerance``, ``space_points``, ``time_points`` (0 = 2·order),
/// ``visibility_points``, ``threads`` (0 = all cores), ``smoothing_angle`` (radians),
/// ``max_time_level`` (None = automatic), ``memory_budget_mb`` (None = unlimited).
#[pyclass(name = "Settings", module = "sthr", eq)]
#[derive(Clone, PartialEq)]
pub(crate) struct PySettings {
    pub(crate) inner: sthr::Settings,
}

fn method_name(m: sthr::Method) -> &'static str {
    match m {
        sthr::Method::SpaceTime => "space_time",
        sthr::Method::FrameByFrame => "frame_by_frame",
    }
}

fn count(py: Python<'_>, name: &str, value: &Bound<'_, PyAny>) -> PyResult<usize> {
    let v: i64 = value.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "setting '{name}' must be an integer, got {}",
            type_name(value)
        ))
    })?;
    usize::try_from(v)
        .map_err(|_| invalid_settings(py, name, format!("setting '{name}' = {v}: must be ≥ 0")))
}

fn real(name: &str, value: &Bound<'_, PyAny>) -> PyResult<f64> {
    value.extract::<f64>().map_err(|_| {
        PyTypeError::new_err(format!(
            "setting '{name}' must be a number, got {}",
            type_name(value)
        ))
    })
}

fn type_name(value: &Bound<'_, PyAny>) -> String {
    value
        .get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".to_string())
}

/// Set one field of `s` from a Python value (no range check beyond the type's).
fn set_field(s: &mut sthr::Settings, name: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
    let py = value.py();
    match name {
        "method" => {
            let text: String = value.extract().map_err(|_| {
                PyTypeError::new_err(
                    "setting 'method' must be a string: 'space_time' or 'frame_by_frame'",
                )
            })?;
            s.method = match text.as_str() {
                "space_time" => sthr::Method::SpaceTime,
                "frame_by_frame" => sthr::Method::FrameByFrame,
                other => {
                    return Err(invalid_settings(
                        py,
                        "method",
                        format!(
                        "setting 'method' = {other:?}: must be 'space_time' or 'frame_by_frame'"
                    ),
                    ))
                }
            };
        }
        "order" => s.order = count(py, name, value)?,
        "threshold" => s.threshold = real(name, value)?,
        "min_area_fraction" => s.min_area_fraction = real(name, value)?,
        "transfer_cutoff" => s.transfer_cutoff = real(name, value)?,
        "gather_tolerance" => s.gather_tolerance = real(name, value)?,
        "max_iterations" => s.max_iterations = count(py, name, value)?,
        "tolerance" => s.tolerance = real(name, value)?,
        "space_points" => s.space_points = count(py, name, value)?,
        "time_points" => s.time_points = count(py, name, value)?,
        "visibility_points" => s.visibility_points = count(py, name, value)?,
        "threads" => s.threads = count(py, name, value)?,
        "clustering_min_faces" => s.clustering_min_faces = count(py, name, value)?,
        "smoothing_angle" => s.smoothing_angle = real(name, value)?,
        "max_time_level" => {
            s.max_time_level = if value.is_none() {
                None
            } else {
                let v = count(py, name, value)?;
                Some(u8::try_from(v).map_err(|_| {
                    invalid_settings(
                        py,
                        name,
                        format!("setting '{name}' = {v}: must be at most 24"),
                    )
                })?)
            };
        }
        "skip_constant_kernels" => {
            s.skip_constant_kernels = value.extract::<bool>().map_err(|_| {
                PyTypeError::new_err("setting 'skip_constant_kernels' must be a bool")
            })?
        }
        "shaft_culling" => {
            s.shaft_culling = value
                .extract::<bool>()
                .map_err(|_| PyTypeError::new_err("setting 'shaft_culling' must be a bool"))?
        }
        "leaf_shapes" => {
            s.leaf_shapes = value
                .extract::<bool>()
                .map_err(|_| PyTypeError::new_err("setting 'leaf_shapes' must be a bool"))?
        }
        "final_gather" => {
            s.final_gather = value
                .extract::<bool>()
                .map_err(|_| PyTypeError::new_err("setting 'final_gather' must be a bool"))?
        }
        "clustering" => {
            s.clustering = value
                .extract::<bool>()
                .map_err(|_| PyTypeError::new_err("setting 'clustering' must be a bool"))?
        }
        "memory_budget_mb" => {
            s.memory_budget_mb = if value.is_none() {
                None
            } else {
                Some(real(name, value)?)
            };
        }
        other => {
            return Err(PyAttributeError::new_err(format!(
                "Settings has no setting '{other}'"
            )));
        }
    }
    Ok(())
}

fn get_field<'py>(s: &sthr::Settings, py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    let v = serde_json::to_value(s)
        .map_err(|e| PyTypeError::new_err(format!("settings cannot be serialised: {e}")))?;
    match v.get(name) {
        Some(v) => json_to_py(py, v),
        None => Err(PyAttributeError::new_err(format!(
            "Settings has no setting '{name}'"
        ))),
    }
}

impl PySettings {
    /// Change one field, keeping the old value if the result does not validate.
    fn update(&mut self, py: Python<'_>, name: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut next = self.inner.clone();
        set_field(&mut next, name, value)?;
        py_result(py, guard(|| next.validate()))?;
        self.inner = next;
        Ok(())
    }
}

#[pymethods]
impl PySettings {
    /// Make settings: the default preset with the given keywords changed.
    #[new]
    #[pyo3(signature = (**kwargs))]
    fn new(py: Python<'_>, kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut s = sthr::Settings::default();
        if let Some(kwargs) = kwargs {
            for (k, v) in kwargs.iter() {
                let key = k.cast::<PyString>()?.to_string();
                if !FIELDS.contains(&key.as_str()) {
                    return Err(PyTypeError::new_err(format!(
                        "Settings() got an unexpected keyword argument '{key}' (settings: {})",
                        FIELDS.join(", ")
                    )));
                }
                set_field(&mut s, &key, &v)?;
            }
        }
        py_result(py, guard(|| s.validate()))?;
        Ok(PySettings { inner: s })
    }

    /// The quick-look preset (coarse threshold and element floors).
    #[staticmethod]
    fn preview() -> Self {
        PySettings {
            inner: sthr::Settings::preview(),
        }
    }

    /// The final-quality preset (fine threshold and element floors).
    #[staticmethod]
    fn production() -> Self {
        PySettings {
            inner: sthr::Settings::production(),
        }
    }

    /// All settings as a dict (``Settings(**s.to_dict()) == s``).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v = serde_json::to_value(&self.inner)
            .map_err(|e| PyTypeError::new_err(format!("settings cannot be serialised: {e}")))?;
        json_to_py(py, &v)
    }

    /// A copy of these settings.
    fn copy(&self) -> Self {
        self.clone()
    }

    fn __copy__(&self) -> Self {
        self.clone()
    }

    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> Self {
        self.clone()
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let mut parts = Vec::with_capacity(FIELDS.len());
        for f in FIELDS {
            parts.push(format!("{f}={}", get_field(&self.inner, py, f)?.repr()?));
        }
        Ok(format!("sthr.Settings({})", parts.join(", ")))
    }

    /// "space_time" (the space-time hierarchical method) or "frame_by_frame" (the baseline).
    #[getter]
    fn method(&self) -> &'static str {
        method_name(self.inner.method)
    }
    #[setter]
    fn set_method(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "method", v)
    }

    /// Order of the time basis: 1 (box), 2 (linear, default) or 3 (quadratic).
    #[getter]
    fn order(&self) -> usize {
        self.inner.order
    }
    #[setter]
    fn set_order(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "order", v)
    }

    /// Refinement threshold ε, relative to the scene's radiance scale.
    #[getter]
    fn threshold(&self) -> f64 {
        self.inner.threshold
    }
    #[setter]
    fn set_threshold(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "threshold", v)
    }

    /// Smallest element area as a fraction of the scene's total area.
    #[getter]
    fn min_area_fraction(&self) -> f64 {
        self.inner.min_area_fraction
    }
    #[setter]
    fn set_min_area_fraction(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "min_area_fraction", v)
    }

    /// Links predicting less than this fraction of ε·scale are never refined.
    #[getter]
    fn transfer_cutoff(&self) -> f64 {
        self.inner.transfer_cutoff
    }
    #[setter]
    fn set_transfer_cutoff(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "transfer_cutoff", v)
    }

    /// Largest number of refine–gather–push-pull iterations.
    #[getter]
    fn max_iterations(&self) -> usize {
        self.inner.max_iterations
    }
    #[setter]
    fn set_max_iterations(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "max_iterations", v)
    }

    /// Convergence tolerance, relative to the radiance scale.
    #[getter]
    fn tolerance(&self) -> f64 {
        self.inner.tolerance
    }
    #[setter]
    fn set_tolerance(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "tolerance", v)
    }

    /// Gauss points per side on the receiver for interaction matrices.
    #[getter]
    fn space_points(&self) -> usize {
        self.inner.space_points
    }
    #[setter]
    fn set_space_points(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "space_points", v)
    }

    /// Gauss points in time per interaction (0 = 2·order).
    #[getter]
    fn time_points(&self) -> usize {
        self.inner.time_points
    }
    #[setter]
    fn set_time_points(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "time_points", v)
    }

    /// Shadow-ray sample points per side on the emitter.
    #[getter]
    fn visibility_points(&self) -> usize {
        self.inner.visibility_points
    }
    #[setter]
    fn set_visibility_points(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "visibility_points", v)
    }

    /// Worker threads (0 = all cores).
    #[getter]
    fn threads(&self) -> usize {
        self.inner.threads
    }
    #[setter]
    fn set_threads(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "threads", v)
    }

    /// Vertices average faces whose normals are within this angle (radians).
    #[getter]
    fn smoothing_angle(&self) -> f64 {
        self.inner.smoothing_angle
    }
    #[setter]
    fn set_smoothing_angle(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "smoothing_angle", v)
    }

    /// Deepest time level, or None for intervals of about one frame.
    #[getter]
    fn max_time_level(&self) -> Option<u8> {
        self.inner.max_time_level
    }
    #[setter]
    fn set_max_time_level(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "max_time_level", v)
    }

    /// Memory budget in MB, or None for no limit.
    #[getter]
    fn memory_budget_mb(&self) -> Option<f64> {
        self.inner.memory_budget_mb
    }
    #[setter]
    fn set_memory_budget_mb(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "memory_budget_mb", v)
    }

    /// Compute time-constant links once (default on; off only to measure what it saves).
    #[getter]
    fn skip_constant_kernels(&self) -> bool {
        self.inner.skip_constant_kernels
    }
    #[setter]
    fn set_skip_constant_kernels(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "skip_constant_kernels", v)
    }

    /// With the final gather, read a leaf emitter close to a corner with its shape (the
    /// radiance its links deliver over its quarters) rather than its mean (default off: right
    /// corners and contact edges at a high cost in output time; see docs/algorithm.md).
    #[getter]
    fn leaf_shapes(&self) -> bool {
        self.inner.leaf_shapes
    }
    #[setter]
    fn set_leaf_shapes(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "leaf_shapes", v)
    }

    /// Skip shadow rays that no geometry can block (shaft culling; default on, identical
    /// results; off only to measure what it saves).
    #[getter]
    fn shaft_culling(&self) -> bool {
        self.inner.shaft_culling
    }
    #[setter]
    fn set_shaft_culling(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "shaft_culling", v)
    }

    /// Corner radiance by final gather at each corner (point values with sharp shadow and light
    /// edges, like a Cycles vertex bake; slower, keeps the links; default off).
    #[getter]
    fn final_gather(&self) -> bool {
        self.inner.final_gather
    }
    #[setter]
    fn set_final_gather(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "final_gather", v)
    }

    /// How far the final gather reads refined emitters below their mean, as a fraction of
    /// ε·scale (0 = down to their leaves; default 0.01).
    #[getter]
    fn gather_tolerance(&self) -> f64 {
        self.inner.gather_tolerance
    }
    #[setter]
    fn set_gather_tolerance(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "gather_tolerance", v)
    }

    /// Lazy clustering (seed §3.3, §3.5; default on).
    #[getter]
    fn clustering(&self) -> bool {
        self.inner.clustering
    }
    #[setter]
    fn set_clustering(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "clustering", v)
    }

    /// Clustering applies from this many faces up (default 1000; 0 = always).
    #[getter]
    fn clustering_min_faces(&self) -> usize {
        self.inner.clustering_min_faces
    }
    #[setter]
    fn set_clustering_min_faces(&mut self, py: Python<'_>, v: &Bound<'_, PyAny>) -> PyResult<()> {
        self.update(py, "clustering_min_faces", v)
    }
}
