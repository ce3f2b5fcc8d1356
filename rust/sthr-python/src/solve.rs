//! `sthr.solve`, `sthr.solve_async`, `sthr.Job` and `sthr.Solution`.
//!
//! Every solve runs on its own Rust thread (the library then uses its own rayon pool), with
//! panics caught there, so nothing but a typed result ever comes back. The Python side only
//! waits, with the GIL released, in slices of [`POLL`] so that Ctrl-C and progress callbacks
//! are served from the caller's thread.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use numpy::prelude::*;
use numpy::{PyArray3, PyArrayMethods};
use pyo3::exceptions::{PyIndexError, PyTimeoutError, PyTypeError, PyValueError};
use pyo3::prelude::*;

use crate::convert::json_to_py;
use crate::errors::{guard, guard_value, panic_error, py_result, Failure};
use crate::scene::PyScene;
use crate::settings::PySettings;

/// How often a waiting caller wakes up to check signals and call the progress callback.
const POLL: Duration = Duration::from_millis(50);

type Outcome = Result<Arc<sthr::Solution>, Failure>;

/// The result slot of a solve thread.
#[derive(Default)]
struct Shared {
    outcome: Mutex<Option<Outcome>>,
    finished: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Option<Outcome>> {
        self.outcome
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn is_done(&self) -> bool {
        self.lock().is_some()
    }

    /// Wait at most `timeout` for the solve to finish; whether it has.
    fn wait(&self, timeout: Duration) -> bool {
        let guard = self.lock();
        if guard.is_some() {
            return true;
        }
        let (guard, _) = self
            .finished
            .wait_timeout_while(guard, timeout, |o| o.is_none())
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        guard.is_some()
    }

    /// Wait for the solve to finish, however long (used after a cancel, which is prompt).
    fn wait_forever(&self) {
        while !self.wait(Duration::from_secs(3600)) {}
    }

    fn outcome(&self) -> Option<Outcome> {
        self.lock().clone()
    }
}

/// Run `work` on a new thread, with panics caught, storing its outcome in the returned slot.
fn spawn_work(
    work: impl FnOnce() -> sthr::Result<sthr::Solution> + Send + 'static,
) -> Result<Arc<Shared>, Failure> {
    let shared = Arc::new(Shared::default());
    let slot = Arc::clone(&shared);
    std::thread::Builder::new()
        .name("sthr-solve".to_string())
        .spawn(move || {
            let outcome = guard(work).map(Arc::new);
            *slot.lock() = Some(outcome);
            slot.finished.notify_all();
        })
        .map_err(|e| Failure::Panic(format!("cannot start the solve thread: {e}")))?;
    Ok(shared)
}

/// Start a solve on a new thread.
fn spawn(
    scene: Arc<sthr::Scene>,
    settings: sthr::Settings,
    progress: Arc<sthr::Progress>,
) -> Result<Arc<Shared>, Failure> {
    spawn_work(move || sthr::solve(&scene, &settings, &progress))
}

/// Test hook: a ``Job`` whose solve thread panics with ``message`` after ``delay`` seconds,
/// to check that panics come back as ``sthr.Error`` and never cross into Python.
#[pyfunction]
#[pyo3(signature = (message, delay = 0.0))]
pub(crate) fn _panicking_job(py: Python<'_>, message: String, delay: f64) -> PyResult<PyJob> {
    let progress = Arc::new(sthr::Progress::new());
    let delay = Duration::from_secs_f64(delay.clamp(0.0, 60.0));
    let shared = py_result(
        py,
        spawn_work(move || {
            std::thread::sleep(delay);
            panic!("{message}")
        }),
    )?;
    Ok(PyJob {
        progress,
        shared,
        scene: Arc::new(sthr::Scene::new(1, 1, 24.0)),
    })
}

fn settings_of(settings: Option<&Bound<'_, PySettings>>) -> sthr::Settings {
    settings.map_or_else(sthr::Settings::default, |s| s.borrow().inner.clone())
}

/// Refuse ``frames`` × ``bytes_per_frame`` bytes of per-frame arrays before they are
/// allocated: raises ``MemoryBudgetError`` (kind ``"FrameMemory"``) when that exceeds
/// ``memory_budget_mb`` (when given) or this machine's memory. ``what`` names the arrays in
/// the message. The solver makes the same check for its own per-frame memory at the start of
/// every solve; this is for callers that build per-frame arrays of their own (an exporter).
#[pyfunction]
#[pyo3(signature = (frames, bytes_per_frame, what, memory_budget_mb = None))]
pub(crate) fn check_frame_memory(
    py: Python<'_>,
    frames: u64,
    bytes_per_frame: u64,
    what: &str,
    memory_budget_mb: Option<f64>,
) -> PyResult<()> {
    py_result(
        py,
        guard(|| sthr::budget::check_bytes(frames, bytes_per_frame, what, memory_budget_mb)),
    )
}

/// Solve the radiosity of ``scene`` over all its frames and return the ``Solution``.
///
/// Blocking; the GIL is released while the solver works on its own threads. Every ~50 ms the
/// call checks for Ctrl-C (``KeyboardInterrupt`` cancels the solve and is re-raised) and, if
/// given, calls ``progress(fraction, message)`` on the calling thread; an exception raised by
/// the callback cancels the solve and is re-raised. ``settings`` defaults to ``Settings()``.
/// Raises ``InvalidSceneError``, ``InvalidSettingsError``, ``MemoryBudgetError``,
/// ``CancelledError`` or ``sthr.Error``.
#[pyfunction]
#[pyo3(signature = (scene, settings = None, progress = None))]
pub(crate) fn solve(
    py: Python<'_>,
    scene: &Bound<'_, PyScene>,
    settings: Option<&Bound<'_, PySettings>>,
    progress: Option<Bound<'_, PyAny>>,
) -> PyResult<PySolution> {
    let progress_cb = progress.filter(|p| !p.is_none());
    if let Some(cb) = &progress_cb {
        if !cb.is_callable() {
            return Err(PyTypeError::new_err(
                "progress must be a callable progress(fraction: float, message: str) or None",
            ));
        }
    }
    let scene = scene.get().snapshot();
    let settings = settings_of(settings);
    let prog = Arc::new(sthr::Progress::new());
    let shared = py_result(py, spawn(Arc::clone(&scene), settings, Arc::clone(&prog)))?;
    let stop = |err: PyErr| -> PyErr {
        prog.cancel();
        py.detach(|| shared.wait_forever());
        err
    };
    loop {
        if py.detach(|| shared.wait(POLL)) {
            break;
        }
        if let Err(e) = py.check_signals() {
            return Err(stop(e));
        }
        if let Some(cb) = &progress_cb {
            if let Err(e) = cb.call1((prog.fraction(), prog.message())) {
                return Err(stop(e));
            }
        }
    }
    match shared.outcome() {
        Some(Ok(solution)) => {
            if let Some(cb) = &progress_cb {
                cb.call1((1.0, prog.message()))?;
            }
            Ok(PySolution { solution, scene })
        }
        Some(Err(f)) => Err(f.to_pyerr(py)),
        None => Err(panic_error(py, "the solve thread ended without a result")),
    }
}

/// Start solving ``scene`` on a background thread and return a ``Job`` at once.
///
/// Poll ``job.progress`` / ``job.done`` (e.g. from a Blender modal operator's timer), call
/// ``job.cancel()`` to stop, and ``job.result()`` to get the ``Solution``. The scene may be
/// edited or dropped meanwhile: the job works on a snapshot.
#[pyfunction]
#[pyo3(signature = (scene, settings = None))]
pub(crate) fn solve_async(
    py: Python<'_>,
    scene: &Bound<'_, PyScene>,
    settings: Option<&Bound<'_, PySettings>>,
) -> PyResult<PyJob> {
    let scene = scene.get().snapshot();
    let settings = settings_of(settings);
    let progress = Arc::new(sthr::Progress::new());
    let shared = py_result(
        py,
        spawn(Arc::clone(&scene), settings, Arc::clone(&progress)),
    )?;
    Ok(PyJob {
        progress,
        shared,
        scene,
    })
}

/// A solve running on a background thread (made by ``sthr.solve_async``).
///
/// Dropping the last reference to a running job cancels it.
#[pyclass(frozen, name = "Job", module = "sthr")]
pub(crate) struct PyJob {
    progress: Arc<sthr::Progress>,
    shared: Arc<Shared>,
    scene: Arc<sthr::Scene>,
}

impl Drop for PyJob {
    fn drop(&mut self) {
        if !self.shared.is_done() {
            self.progress.cancel();
        }
    }
}

#[pymethods]
impl PyJob {
    /// Fraction of the work done, in [0, 1]; 1.0 once the solve has succeeded.
    #[getter]
    fn progress(&self) -> f64 {
        match &*self.shared.lock() {
            Some(Ok(_)) => 1.0,
            _ => self.progress.fraction(),
        }
    }

    /// What the solver is doing now ("refine, iteration 3", ...).
    #[getter]
    fn message(&self) -> String {
        self.progress.message()
    }

    /// Whether the solve has finished (successfully, with an error, or cancelled).
    #[getter]
    fn done(&self) -> bool {
        self.shared.is_done()
    }

    /// Whether ``cancel()`` has been called.
    #[getter]
    fn cancelled(&self) -> bool {
        self.progress.is_cancelled()
    }

    /// Ask the solve to stop; it returns promptly and ``result()`` then raises
    /// ``CancelledError`` (unless it had already finished).
    fn cancel(&self) {
        self.progress.cancel();
    }

    /// Wait for the solve and return its ``Solution``, or re-raise its error
    /// (``CancelledError`` if it was cancelled). ``timeout`` in seconds (None = no limit);
    /// raises ``TimeoutError`` if the solve is still running then. The GIL is released while
    /// waiting; Ctrl-C while waiting cancels the job and raises ``KeyboardInterrupt``.
    #[pyo3(signature = (timeout = None))]
    fn result(&self, py: Python<'_>, timeout: Option<f64>) -> PyResult<PySolution> {
        let deadline = match timeout {
            None => None,
            Some(t) if t.is_finite() && t >= 0.0 => {
                Some(Instant::now() + Duration::from_secs_f64(t.min(1e9)))
            }
            Some(t) => {
                return Err(PyValueError::new_err(format!(
                    "timeout must be ≥ 0 seconds, got {t}"
                )))
            }
        };
        loop {
            let slice = match deadline {
                None => POLL,
                Some(d) => d.saturating_duration_since(Instant::now()).min(POLL),
            };
            if py.detach(|| self.shared.wait(slice)) {
                break;
            }
            if let Err(e) = py.check_signals() {
                self.progress.cancel();
                return Err(e);
            }
            if deadline.is_some_and(|d| Instant::now() >= d) {
                return Err(PyTimeoutError::new_err(format!(
                    "the solve is still running after {} s ({:.0}% done)",
                    timeout.unwrap_or(0.0),
                    100.0 * self.progress.fraction()
                )));
            }
        }
        match self.shared.outcome() {
            Some(Ok(solution)) => Ok(PySolution {
                solution,
                scene: Arc::clone(&self.scene),
            }),
            Some(Err(f)) => Err(f.to_pyerr(py)),
            None => Err(panic_error(py, "the solve thread ended without a result")),
        }
    }

    fn __repr__(&self) -> String {
        let state = match &*self.shared.lock() {
            None if self.progress.is_cancelled() => "cancelling".to_string(),
            None => format!("running, {:.0}%", 100.0 * self.progress.fraction()),
            Some(Ok(_)) => "done".to_string(),
            Some(Err(Failure::Solver(sthr::Error::Cancelled))) => "cancelled".to_string(),
            Some(Err(_)) => "failed".to_string(),
        };
        format!("<sthr.Job {state}>")
    }
}

/// The radiosity of a scene over all its frames: radiance per face corner and frame, point
/// queries, and the solve's statistics.
#[pyclass(frozen, name = "Solution", module = "sthr")]
pub(crate) struct PySolution {
    solution: Arc<sthr::Solution>,
    scene: Arc<sthr::Scene>,
}

impl PySolution {
    fn check_object(&self, object: usize) -> PyResult<()> {
        let n = self.solution.object_count();
        if object < n {
            Ok(())
        } else {
            Err(PyIndexError::new_err(format!(
                "object index {object} out of range ({n} objects)"
            )))
        }
    }
}

#[pymethods]
impl PySolution {
    /// Number of frames.
    #[getter]
    fn frame_count(&self) -> usize {
        self.solution.frames().count
    }

    /// Number of the first frame.
    #[getter]
    fn frame_start(&self) -> i64 {
        self.solution.frames().start
    }

    /// Frames per second.
    #[getter]
    fn fps(&self) -> f64 {
        self.solution.frames().fps
    }

    /// Number of objects (same order as in the scene).
    #[getter]
    fn object_count(&self) -> usize {
        self.solution.object_count()
    }

    /// Name of object ``i``.
    fn object_name(&self, i: usize) -> PyResult<String> {
        self.check_object(i)?;
        Ok(self.solution.object_name(i).to_string())
    }

    /// Number of face corners (Blender loops) of object ``i``.
    fn corner_count(&self, i: usize) -> PyResult<usize> {
        self.check_object(i)?;
        Ok(self.solution.corner_count(i))
    }

    /// Outgoing radiance of object ``i`` at every face corner and frame, as a float32 array
    /// of shape (frame_count, corner_count, 3); corners in ``face_indices`` order (Blender's
    /// loop order). The array is a fresh, writable copy owned by numpy.
    fn corner_radiance<'py>(
        &self,
        py: Python<'py>,
        i: usize,
    ) -> PyResult<Bound<'py, PyArray3<f32>>> {
        self.check_object(i)?;
        let frames = self.solution.frames().count;
        let corners = self.solution.corner_count(i);
        let solution = Arc::clone(&self.solution);
        let data = py_result(
            py,
            py.detach(move || guard_value(|| solution.corner_radiance(i).to_vec())),
        )?;
        if data.len() != frames * corners * 3 {
            return Err(panic_error(
                py,
                &format!(
                    "corner radiance of object {i} has {} values, expected {frames} × {corners} × 3",
                    data.len()
                ),
            ));
        }
        data.into_pyarray(py).reshape([frames, corners, 3])
    }

    /// Radiance (r, g, b) of object ``object``, face ``face`` at the face's parametric
    /// coordinates (u, v) in [0, 1]² and frame index ``frame`` (0-based, like the first axis of
    /// ``corner_radiance``).
    fn radiance_at(
        &self,
        py: Python<'_>,
        object: usize,
        face: usize,
        u: f64,
        v: f64,
        frame: usize,
    ) -> PyResult<(f64, f64, f64)> {
        self.check_object(object)?;
        let faces = self
            .scene
            .objects
            .get(object)
            .map_or(0, |o| o.mesh.face_sizes.len());
        if face >= faces {
            return Err(PyIndexError::new_err(format!(
                "face index {face} out of range (object {object} has {faces} faces)"
            )));
        }
        let frames = self.solution.frames().count;
        if frame >= frames {
            return Err(PyIndexError::new_err(format!(
                "frame index {frame} out of range ({frames} frames; indices are 0-based)"
            )));
        }
        if !(u.is_finite() && v.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "(u, v) = ({u}, {v}) must be finite"
            )));
        }
        let r = py_result(
            py,
            guard_value(|| self.solution.radiance_at(object, face, [u, v], frame)),
        )?;
        Ok((r[0], r[1], r[2]))
    }

    /// Lightmap side (texels) for ``texel_density`` texels per metre: the smallest multiple
    /// of 4 in [min_resolution, max_resolution] giving each m² of the object (world size at
    /// the first frame) ``texel_density²`` texels with its lightmap UV layout ``uvs``
    /// ((corner_count, 2), one UV per face corner in ``face_indices`` order).
    #[pyo3(signature = (object, uvs, texel_density, min_resolution = 16, max_resolution = 2048))]
    fn lightmap_resolution(
        &self,
        py: Python<'_>,
        object: usize,
        uvs: &Bound<'_, PyAny>,
        texel_density: f64,
        min_resolution: usize,
        max_resolution: usize,
    ) -> PyResult<usize> {
        self.check_object(object)?;
        let uvs = crate::lightmap::corner_uvs(&self.scene, object, uvs)?;
        crate::lightmap::resolution(
            py,
            &self.scene,
            object,
            &uvs,
            texel_density,
            min_resolution,
            max_resolution,
        )
    }

    /// Rasterise object ``object``'s radiance at frame index ``frame`` into a
    /// ``width`` × ``height`` lightmap with UVs ``uvs`` ((corner_count, 2)) and ``margin``
    /// gutter rings. Returns ``(rgb, kind)``: float32 (height, width, 3) radiance and uint8
    /// (height, width) texel kinds (0 empty, 1 centre inside a face, 2 read by bilinear
    /// filtering from inside a face, 3 gutter); row 0 is v = 0 (Blender's pixel order).
    #[pyo3(signature = (object, uvs, width, height, frame, margin = 2))]
    fn rasterize_lightmap<'py>(
        &self,
        py: Python<'py>,
        object: usize,
        uvs: &Bound<'_, PyAny>,
        width: usize,
        height: usize,
        frame: usize,
        margin: usize,
    ) -> PyResult<crate::lightmap::Raster<'py>> {
        self.check_object(object)?;
        let frames = self.solution.frames().count;
        if frame >= frames {
            return Err(PyIndexError::new_err(format!(
                "frame index {frame} out of range ({frames} frames; indices are 0-based)"
            )));
        }
        let uvs = crate::lightmap::corner_uvs(&self.scene, object, uvs)?;
        let plan = crate::lightmap::plan(py, &self.scene, object, uvs, width, height, margin)?;
        crate::lightmap::rasterize(py, &self.solution, plan, object, frame)
    }

    /// Write object ``object``'s lightmap sequence: one half-float RGB EXR (ZIP) per frame,
    /// ``<folder>/<object>.<frame:04>.exr`` with the Blender frame number, written atomically
    /// and in parallel over frames. Give ``resolution`` (an int or (width, height)) or
    /// ``texel_density`` (texels per metre, see ``lightmap_resolution``). ``frames``: frame
    /// indices (0-based) to write, default all; ``header``: extra text attributes written as
    /// ``sthr:<key>`` (e.g. ``{"settings": json.dumps(settings.to_dict())}``). Returns
    /// ``{"files": [...], "width", "height", "texels": {"empty", "inside", "footprint",
    /// "gutter"}}``. The object's name cannot make a path leave ``folder``.
    #[pyo3(signature = (object, uvs, folder, *, resolution = None, texel_density = None,
                        min_resolution = 16, max_resolution = 2048, margin = 2, frames = None,
                        header = None))]
    fn write_lightmaps<'py>(
        &self,
        py: Python<'py>,
        object: usize,
        uvs: &Bound<'_, PyAny>,
        folder: std::path::PathBuf,
        resolution: Option<&Bound<'_, PyAny>>,
        texel_density: Option<f64>,
        min_resolution: usize,
        max_resolution: usize,
        margin: usize,
        frames: Option<Vec<usize>>,
        header: Option<std::collections::BTreeMap<String, String>>,
    ) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        self.check_object(object)?;
        let uvs = crate::lightmap::corner_uvs(&self.scene, object, uvs)?;
        let (w, h) = match (resolution, texel_density) {
            (Some(r), None) => {
                if let Ok(n) = r.extract::<usize>() {
                    (n, n)
                } else {
                    r.extract::<(usize, usize)>().map_err(|_| {
                        PyTypeError::new_err("resolution must be an int or a (width, height) pair")
                    })?
                }
            }
            (None, Some(d)) => {
                let n = crate::lightmap::resolution(
                    py,
                    &self.scene,
                    object,
                    &uvs,
                    d,
                    min_resolution,
                    max_resolution,
                )?;
                (n, n)
            }
            _ => {
                return Err(PyValueError::new_err(
                    "give exactly one of resolution and texel_density",
                ))
            }
        };
        let plan = crate::lightmap::plan(py, &self.scene, object, uvs, w, h, margin)?;
        let header: Vec<(String, String)> = header.unwrap_or_default().into_iter().collect();
        crate::lightmap::write(py, &self.solution, plan, object, folder, frames, header)
    }

    /// Statistics of the solve (counts of elements, links, rays, splits, iterations,
    /// convergence, seconds per phase, memory) as a dict.
    #[getter]
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v = serde_json::to_value(self.solution.stats())
            .map_err(|e| PyTypeError::new_err(format!("stats cannot be serialised: {e}")))?;
        json_to_py(py, &v)
    }

    fn __repr__(&self) -> String {
        format!(
            "<sthr.Solution frames={} objects={}>",
            self.solution.frames().count,
            self.solution.object_count()
        )
    }
}
