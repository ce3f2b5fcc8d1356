//! The Python exception classes of `sthr` and the mapping from `sthr::Error` to them.
//!
//! The classes need two bases each (`sthr.Error` and a builtin such as `ValueError`), which
//! `create_exception!` cannot express, so they are made once per interpreter with the builtin
//! `type(name, bases, dict)` and kept in a `PyOnceLock`.

use std::any::Any;

use pyo3::exceptions::{PyException, PyMemoryError, PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyTuple, PyType};
use pyo3::IntoPyObjectExt;

/// The exception classes, created on first use.
pub(crate) struct ExceptionTypes {
    pub error: Py<PyType>,
    pub invalid_scene: Py<PyType>,
    pub invalid_settings: Py<PyType>,
    pub memory_budget: Py<PyType>,
    pub cancelled: Py<PyType>,
    pub scene_io: Py<PyType>,
}

static TYPES: PyOnceLock<ExceptionTypes> = PyOnceLock::new();

fn make_type<'py>(
    py: Python<'py>,
    name: &str,
    bases: Vec<Bound<'py, PyType>>,
    doc: &str,
) -> PyResult<Py<PyType>> {
    let builtins = py.import("builtins")?;
    let dict = PyDict::new(py);
    dict.set_item("__doc__", doc)?;
    dict.set_item("__module__", "sthr")?;
    let bases = PyTuple::new(py, bases)?;
    let ty = builtins.getattr("type")?.call1((name, bases, dict))?;
    Ok(ty.cast_into::<PyType>()?.unbind())
}

/// The exception classes of this interpreter.
pub(crate) fn types(py: Python<'_>) -> PyResult<&ExceptionTypes> {
    TYPES.get_or_try_init(py, || {
        let error = make_type(
            py,
            "Error",
            vec![py.get_type::<PyException>()],
            "Base class of every error raised by sthr.\n\n\
             Attributes set where they apply: ``kind`` (the Rust error variant, e.g. \
             ``\"InvalidFace\"``), ``object``, ``owner``, ``face``, ``frame``, ``light``, \
             ``setting``, ``filename``.",
        )?;
        let base = error.bind(py).clone();
        let invalid_scene = make_type(
            py,
            "InvalidSceneError",
            vec![base.clone(), py.get_type::<PyValueError>()],
            "The scene (or a scene file) is unusable: empty scene, bad frame range, per-frame \
             array of the wrong length, mismatched arrays, NaN/inf, singular or shearing \
             transform, bad face, reflectance outside [0, 1), negative emission, bad light, or \
             a malformed scene file. The message names the object, face, light or frame.",
        )?;
        let invalid_settings = make_type(
            py,
            "InvalidSettingsError",
            vec![base.clone(), py.get_type::<PyValueError>()],
            "A solver setting is out of range; the message names the setting and its range.",
        )?;
        let memory_budget = make_type(
            py,
            "MemoryBudgetError",
            vec![base.clone(), py.get_type::<PyMemoryError>()],
            "The solve would exceed ``Settings.memory_budget_mb``.",
        )?;
        let cancelled = make_type(
            py,
            "CancelledError",
            vec![base.clone()],
            "The solve was cancelled (``Job.cancel()``, Ctrl-C, or a failing progress callback).",
        )?;
        let scene_io = make_type(
            py,
            "SceneIOError",
            vec![base, py.get_type::<PyOSError>()],
            "A file could not be read or written (a scene file, a lightmap, its folder). \
             ``filename`` is the path, ``errno`` and ``strerror`` the operating system's \
             error where there is one; ``str()`` is the whole message, with its cause.",
        )?;
        // OSError's own __str__ turns a one-argument exception with a filename into
        // "[Errno None] None: <path>"; the message already names the path and the cause.
        let str_fn = py.eval(
            c"lambda self: str(self.args[0]) if len(self.args) == 1 else OSError.__str__(self)",
            None,
            None,
        )?;
        scene_io.bind(py).setattr("__str__", str_fn)?;
        Ok(ExceptionTypes {
            error,
            invalid_scene,
            invalid_settings,
            memory_budget,
            cancelled,
            scene_io,
        })
    })
}

/// Build an instance of `ty` with `message` and extra attributes.
fn raise_with(
    py: Python<'_>,
    ty: &Py<PyType>,
    message: String,
    attrs: &[(&str, Option<Py<PyAny>>)],
) -> PyErr {
    let err = PyErr::from_type(ty.bind(py).clone(), (message,));
    let value = err.value(py);
    for (name, v) in attrs {
        // Attribute setting on a fresh exception instance cannot reasonably fail; if it does,
        // the exception is still raised with its message.
        let _ = match v {
            Some(v) => value.setattr(*name, v.bind(py)),
            None => value.setattr(*name, py.None()),
        };
    }
    err
}

fn obj<'py, T: IntoPyObject<'py>>(py: Python<'py>, v: T) -> Option<Py<PyAny>> {
    v.into_py_any(py).ok()
}

/// Map a solver error to its Python exception, variant by variant. The message is the
/// error's `Display` text.
pub(crate) fn to_pyerr(py: Python<'_>, e: &sthr::Error) -> PyErr {
    use sthr::Error as E;
    let t = match types(py) {
        Ok(t) => t,
        Err(err) => return err,
    };
    let msg = e.to_string();
    let kind = |k: &str| ("kind", obj(py, k));
    match e {
        E::EmptyScene(_) => raise_with(py, &t.invalid_scene, msg, &[kind("EmptyScene")]),
        E::InvalidFrameRange(_) => {
            raise_with(py, &t.invalid_scene, msg, &[kind("InvalidFrameRange")])
        }
        E::FrameCountMismatch { owner, .. } => raise_with(
            py,
            &t.invalid_scene,
            msg,
            &[
                kind("FrameCountMismatch"),
                ("owner", obj(py, owner.as_str())),
            ],
        ),
        E::MismatchedArrays { object, .. } => raise_with(
            py,
            &t.invalid_scene,
            msg,
            &[
                kind("MismatchedArrays"),
                ("object", obj(py, object.as_str())),
            ],
        ),
        E::NonFinite { owner, frame, .. } => raise_with(
            py,
            &t.invalid_scene,
            msg,
            &[
                kind("NonFinite"),
                ("owner", obj(py, owner.as_str())),
                ("frame", frame.and_then(|f| obj(py, f))),
            ],
        ),
        E::InvalidTransform { object, frame, .. } => raise_with(
            py,
            &t.invalid_scene,
            msg,
            &[
                kind("InvalidTransform"),
                ("object", obj(py, object.as_str())),
                ("frame", obj(py, *frame)),
            ],
        ),
        E::InvalidFace { object, face, .. } => raise_with(
            py,
            &t.invalid_scene,
            msg,
            &[
                kind("InvalidFace"),
                ("object", obj(py, object.as_str())),
                ("face", obj(py, *face)),
            ],
        ),
        E::InvalidMaterial { object, face, .. } => raise_with(
            py,
            &t.invalid_scene,
            msg,
            &[
                kind("InvalidMaterial"),
                ("object", obj(py, object.as_str())),
                ("face", obj(py, *face)),
            ],
        ),
        E::InvalidLight { light, .. } => raise_with(
            py,
            &t.invalid_scene,
            msg,
            &[kind("InvalidLight"), ("light", obj(py, light.as_str()))],
        ),
        E::InvalidFileName { object, .. } => raise_with(
            py,
            &t.invalid_scene,
            msg,
            &[
                kind("InvalidFileName"),
                ("object", obj(py, object.as_str())),
            ],
        ),
        E::FileNameClash { first, second, .. } => raise_with(
            py,
            &t.invalid_scene,
            msg,
            &[
                kind("FileNameClash"),
                ("object", obj(py, second.as_str())),
                ("other", obj(py, first.as_str())),
            ],
        ),
        E::Parse(_) => raise_with(py, &t.invalid_scene, msg, &[kind("Parse")]),
        E::InvalidSettings { name, .. } => raise_with(
            py,
            &t.invalid_settings,
            msg,
            &[kind("InvalidSettings"), ("setting", obj(py, name.as_str()))],
        ),
        E::MemoryBudget { .. } => raise_with(py, &t.memory_budget, msg, &[kind("MemoryBudget")]),
        E::FrameMemory { frames, .. } => raise_with(
            py,
            &t.memory_budget,
            msg,
            &[kind("FrameMemory"), ("frames", obj(py, *frames))],
        ),
        E::Cancelled => raise_with(py, &t.cancelled, msg, &[kind("Cancelled")]),
        E::Io { path, message } => {
            let (errno, strerror) = os_error(message);
            raise_with(
                py,
                &t.scene_io,
                msg,
                &[
                    kind("Io"),
                    ("filename", obj(py, path.as_str())),
                    ("errno", errno.and_then(|e| obj(py, e))),
                    ("strerror", obj(py, strerror)),
                ],
            )
        }
    }
}

/// The operating system's error number and description in a message of `std::io::Error`
/// ("Permission denied (os error 13)" → (Some(13), "Permission denied")).
fn os_error(message: &str) -> (Option<i32>, &str) {
    if let Some(at) = message.rfind(" (os error ") {
        let code = message[at + " (os error ".len()..].trim_end_matches(')');
        if let Ok(n) = code.parse::<i32>() {
            return (Some(n), &message[..at]);
        }
    }
    (None, message)
}

/// `sthr.InvalidSceneError` with a message made in the binding (bad array shape and the like).
pub(crate) fn invalid_scene(py: Python<'_>, message: String) -> PyErr {
    match types(py) {
        Ok(t) => raise_with(
            py,
            &t.invalid_scene,
            message,
            &[("kind", obj(py, "BadArgument"))],
        ),
        Err(err) => err,
    }
}

/// `sthr.InvalidSettingsError` made in the binding.
pub(crate) fn invalid_settings(py: Python<'_>, name: &str, message: String) -> PyErr {
    match types(py) {
        Ok(t) => raise_with(
            py,
            &t.invalid_settings,
            message,
            &[
                ("kind", obj(py, "InvalidSettings")),
                ("setting", obj(py, name)),
            ],
        ),
        Err(err) => err,
    }
}

/// `sthr.SceneIOError` made in the binding.
pub(crate) fn scene_io(py: Python<'_>, path: &str, message: String) -> PyErr {
    match types(py) {
        Ok(t) => raise_with(
            py,
            &t.scene_io,
            format!("{path}: {message}"),
            &[("kind", obj(py, "Io")), ("filename", obj(py, path))],
        ),
        Err(err) => err,
    }
}

/// The text of a panic payload.
pub(crate) fn panic_message(payload: &(dyn Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic payload".to_string()
    }
}

/// `sthr.Error` for a panic caught inside the solver.
pub(crate) fn panic_error(py: Python<'_>, message: &str) -> PyErr {
    match types(py) {
        Ok(t) => raise_with(
            py,
            &t.error,
            format!("internal error in the sthr solver (panic): {message}"),
            &[("kind", obj(py, "Panic"))],
        ),
        Err(err) => err,
    }
}

/// What a call into the solver library can end with besides a value.
#[derive(Debug, Clone)]
pub(crate) enum Failure {
    /// A typed error of the library.
    Solver(sthr::Error),
    /// A panic, caught before it could cross into Python.
    Panic(String),
}

impl Failure {
    /// The Python exception for this failure.
    pub(crate) fn to_pyerr(&self, py: Python<'_>) -> PyErr {
        match self {
            Failure::Solver(e) => to_pyerr(py, e),
            Failure::Panic(m) => panic_error(py, m),
        }
    }
}

/// Run `f` (a call into the solver library), turning a panic into a [`Failure::Panic`].
pub(crate) fn guard<T>(f: impl FnOnce() -> sthr::Result<T>) -> Result<T, Failure> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(Failure::Solver(e)),
        Err(payload) => Err(Failure::Panic(panic_message(payload.as_ref()))),
    }
}

/// Like [`guard`] for infallible calls.
pub(crate) fn guard_value<T>(f: impl FnOnce() -> T) -> Result<T, Failure> {
    guard(|| Ok(f()))
}

/// Convert a guarded result into a `PyResult`.
pub(crate) fn py_result<T>(py: Python<'_>, r: Result<T, Failure>) -> PyResult<T> {
    r.map_err(|f| f.to_pyerr(py))
}
