//! Conversions between Python objects (numpy array-likes, JSON-like values) and Rust data.
//!
//! Every input goes through `numpy.ascontiguousarray` with an explicit dtype, so any array-like
//! (lists, tuples, arrays of another dtype, non-contiguous views) is accepted; shape errors raise
//! `sthr.InvalidSceneError` naming the owner (object or light) and the argument.

use numpy::prelude::*;
use numpy::{PyArrayDyn, PyUntypedArray};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use pyo3::IntoPyObjectExt;

use crate::errors::invalid_scene;

/// A converted array: its shape and its data in C order.
pub(crate) struct Array<T> {
    pub shape: Vec<usize>,
    pub data: Vec<T>,
}

fn shape_text(shape: &[usize]) -> String {
    match shape.len() {
        0 => "() (a scalar)".to_string(),
        1 => format!("({},)", shape[0]),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// `value` as a C-contiguous float64 array.
pub(crate) fn f64_array(value: &Bound<'_, PyAny>, owner: &str, arg: &str) -> PyResult<Array<f64>> {
    let py = value.py();
    let np = py.import("numpy")?;
    let arr = np
        .getattr("ascontiguousarray")?
        .call1((value, np.getattr("float64")?))
        .map_err(|e| {
            PyTypeError::new_err(format!(
                "{owner}: argument '{arg}' cannot be converted to a float64 array: {e}"
            ))
        })?;
    let arr = arr.cast_into::<PyArrayDyn<f64>>().map_err(|_| {
        PyTypeError::new_err(format!("{owner}: argument '{arg}' is not a numeric array"))
    })?;
    let ro = arr.readonly();
    let data = ro
        .as_slice()
        .map(<[f64]>::to_vec)
        .map_err(|e| PyTypeError::new_err(format!("{owner}: argument '{arg}': {e}")))?;
    Ok(Array {
        shape: arr.shape().to_vec(),
        data,
    })
}

/// `value` as a 1-D array of indices or counts that fit in u32 (any integer dtype).
pub(crate) fn u32_array(value: &Bound<'_, PyAny>, owner: &str, arg: &str) -> PyResult<Vec<u32>> {
    let py = value.py();
    let np = py.import("numpy")?;
    let arr = np.getattr("asarray")?.call1((value,)).map_err(|e| {
        PyTypeError::new_err(format!("{owner}: argument '{arg}' is not array-like: {e}"))
    })?;
    let untyped = arr.cast::<PyUntypedArray>().map_err(|_| {
        PyTypeError::new_err(format!("{owner}: argument '{arg}' is not array-like"))
    })?;
    let shape = untyped.shape().to_vec();
    if shape.len() != 1 {
        return Err(invalid_scene(
            py,
            format!(
                "{owner}: argument '{arg}' must be a 1-D integer array, got shape {}",
                shape_text(&shape)
            ),
        ));
    }
    if shape[0] == 0 {
        return Ok(Vec::new());
    }
    let kind: String = untyped.dtype().getattr("kind")?.extract()?;
    if kind != "i" && kind != "u" {
        let dtype = untyped.dtype().str()?.to_string();
        return Err(PyTypeError::new_err(format!(
            "{owner}: argument '{arg}' must hold integers, got dtype {dtype}"
        )));
    }
    let ints = np
        .getattr("ascontiguousarray")?
        .call1((arr, np.getattr("int64")?))?;
    let ints = ints.cast_into::<PyArrayDyn<i64>>()?;
    let ro = ints.readonly();
    let slice = ro
        .as_slice()
        .map_err(|e| PyTypeError::new_err(format!("{owner}: argument '{arg}': {e}")))?;
    let mut out = Vec::with_capacity(slice.len());
    for (i, &v) in slice.iter().enumerate() {
        match u32::try_from(v) {
            Ok(v) => out.push(v),
            Err(_) => {
                return Err(invalid_scene(
                    py,
                    format!("{owner}: argument '{arg}'[{i}] = {v} is outside 0..=4294967295"),
                ))
            }
        }
    }
    Ok(out)
}

fn bad_shape(py: Python<'_>, owner: &str, arg: &str, want: &str, got: &[usize]) -> PyErr {
    invalid_scene(
        py,
        format!(
            "{owner}: argument '{arg}' must have shape {want}, got {}",
            shape_text(got)
        ),
    )
}

/// An (N, 3) array (or a single (3,) vector when `allow_single`) as rows.
pub(crate) fn rows3(
    value: &Bound<'_, PyAny>,
    owner: &str,
    arg: &str,
    allow_single: bool,
) -> PyResult<Vec<[f64; 3]>> {
    let a = f64_array(value, owner, arg)?;
    let rows = match a.shape.as_slice() {
        [n, 3] => *n,
        [3] if allow_single => 1,
        _ => {
            let want = if allow_single {
                "(N, 3) or (3,)"
            } else {
                "(N, 3)"
            };
            return Err(bad_shape(value.py(), owner, arg, want, &a.shape));
        }
    };
    let mut out = Vec::with_capacity(rows);
    for c in a.data.chunks_exact(3) {
        out.push([c[0], c[1], c[2]]);
    }
    Ok(out)
}

/// Per-face RGB values: (F, 3), or one (3,) colour repeated on every face.
pub(crate) fn face_rgb(
    value: &Bound<'_, PyAny>,
    owner: &str,
    arg: &str,
    faces: usize,
) -> PyResult<Vec<[f64; 3]>> {
    let a = f64_array(value, owner, arg)?;
    match a.shape.as_slice() {
        [n, 3] if *n == faces => Ok(a.data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()),
        [3] => Ok(vec![[a.data[0], a.data[1], a.data[2]]; faces]),
        _ => Err(bad_shape(
            value.py(),
            owner,
            arg,
            &format!("({faces}, 3) (one RGB per face) or (3,)"),
            &a.shape,
        )),
    }
}

/// A (4, 4) matrix or an (N, 4, 4) stack, row-major.
pub(crate) fn matrices(
    value: &Bound<'_, PyAny>,
    owner: &str,
    arg: &str,
) -> PyResult<Vec<[[f64; 4]; 4]>> {
    let a = f64_array(value, owner, arg)?;
    let n = match a.shape.as_slice() {
        [4, 4] => 1,
        [n, 4, 4] => *n,
        _ => {
            return Err(bad_shape(
                value.py(),
                owner,
                arg,
                "(4, 4) or (N, 4, 4)",
                &a.shape,
            ))
        }
    };
    let mut out = Vec::with_capacity(n);
    for m in a.data.chunks_exact(16) {
        let mut r = [[0.0; 4]; 4];
        for (i, row) in r.iter_mut().enumerate() {
            row.copy_from_slice(&m[4 * i..4 * i + 4]);
        }
        out.push(r);
    }
    Ok(out)
}

/// A scalar or a 1-D (N,) track.
pub(crate) fn scalar_track(value: &Bound<'_, PyAny>, owner: &str, arg: &str) -> PyResult<Vec<f64>> {
    let a = f64_array(value, owner, arg)?;
    match a.shape.len() {
        0 | 1 => Ok(a.data),
        _ => Err(bad_shape(
            value.py(),
            owner,
            arg,
            "(N,) or a scalar",
            &a.shape,
        )),
    }
}

/// A JSON value as the equivalent Python object (dict, list, str, int, float, bool, None).
pub(crate) fn json_to_py<'py>(
    py: Python<'py>,
    v: &serde_json::Value,
) -> PyResult<Bound<'py, PyAny>> {
    use serde_json::Value;
    match v {
        Value::Null => Ok(py.None().into_bound(py)),
        Value::Bool(b) => b.into_bound_py_any(py),
        Value::Number(n) => {
            if let Some(i) = n.as_i64() {
                i.into_bound_py_any(py)
            } else if let Some(u) = n.as_u64() {
                u.into_bound_py_any(py)
            } else {
                n.as_f64().unwrap_or(f64::NAN).into_bound_py_any(py)
            }
        }
        Value::String(s) => s.into_bound_py_any(py),
        Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(json_to_py(py, item)?)?;
            }
            Ok(list.into_any())
        }
        Value::Object(map) => {
            let dict = PyDict::new(py);
            for (k, item) in map {
                dict.set_item(k, json_to_py(py, item)?)?;
            }
            Ok(dict.into_any())
        }
    }
}
