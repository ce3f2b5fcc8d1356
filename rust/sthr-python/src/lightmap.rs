//! Lightmap bindings: `Solution.write_lightmaps`, `Solution.rasterize_lightmap`,
//! `Solution.lightmap_resolution` and `sthr.read_lightmap` (see `sthr::lightmap`).

use std::path::PathBuf;
use std::sync::Arc;

use numpy::prelude::*;
use numpy::{PyArray2, PyArray3};
use pyo3::exceptions::{PyIndexError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::f64_array;
use crate::errors::{guard, py_result};

/// Per-corner lightmap UVs of `object` as (corners, 2) pairs.
pub(crate) fn corner_uvs(
    scene: &sthr::Scene,
    object: usize,
    uvs: &Bound<'_, PyAny>,
) -> PyResult<Vec<[f64; 2]>> {
    let obj = scene
        .objects
        .get(object)
        .ok_or_else(|| PyIndexError::new_err(format!("object index {object} out of range")))?;
    let arr = f64_array(uvs, &format!("object '{}'", obj.name), "uvs")?;
    let corners = obj.mesh.face_indices.len();
    if arr.shape != [corners, 2] {
        return Err(PyValueError::new_err(format!(
            "object '{}': uvs must have shape ({corners}, 2) (one UV per face corner), got {:?}",
            obj.name, arr.shape
        )));
    }
    Ok(arr.data.chunks_exact(2).map(|c| [c[0], c[1]]).collect())
}

/// Build a plan, releasing the GIL.
pub(crate) fn plan(
    py: Python<'_>,
    scene: &Arc<sthr::Scene>,
    object: usize,
    uvs: Vec<[f64; 2]>,
    width: usize,
    height: usize,
    margin: usize,
) -> PyResult<sthr::lightmap::Plan> {
    let scene = Arc::clone(scene);
    py_result(
        py,
        py.detach(move || {
            guard(|| {
                let obj = &scene.objects[object];
                sthr::lightmap::Plan::new(&obj.name, &obj.mesh, &uvs, width, height, margin)
            })
        }),
    )
}

/// Resolution for a texel density (world area at the first frame).
pub(crate) fn resolution(
    py: Python<'_>,
    scene: &sthr::Scene,
    object: usize,
    uvs: &[[f64; 2]],
    density: f64,
    min: usize,
    max: usize,
) -> PyResult<usize> {
    let obj = &scene.objects[object];
    let m = obj
        .world_from_object
        .first()
        .copied()
        .unwrap_or(sthr::scene::IDENTITY);
    py_result(
        py,
        guard(|| {
            sthr::lightmap::resolution_for_density(&obj.name, &obj.mesh, &m, uvs, density, min, max)
        }),
    )
}

/// A rasterised lightmap for Python: (rgb (H, W, 3) float32, kind (H, W) uint8).
pub(crate) type Raster<'py> = (Bound<'py, PyArray3<f32>>, Bound<'py, PyArray2<u8>>);

/// (rgb (H, W, 3) float32, kind (H, W) uint8), row 0 at v = 0.
pub(crate) fn rasterize<'py>(
    py: Python<'py>,
    solution: &Arc<sthr::Solution>,
    plan: sthr::lightmap::Plan,
    object: usize,
    frame: usize,
) -> PyResult<Raster<'py>> {
    let (w, h) = (plan.width(), plan.height());
    let sol = Arc::clone(solution);
    let (rgb, kinds) = py_result(
        py,
        py.detach(move || {
            guard(|| {
                let rgb = plan.evaluate(&sol, object, frame);
                let kinds: Vec<u8> = plan.kinds().iter().map(|k| *k as u8).collect();
                Ok((rgb, kinds))
            })
        }),
    )?;
    Ok((
        rgb.into_pyarray(py).reshape([h, w, 3])?,
        kinds.into_pyarray(py).reshape([h, w])?,
    ))
}

/// Write the sequence; returns the summary dict.
#[allow(clippy::too_many_arguments)]
pub(crate) fn write<'py>(
    py: Python<'py>,
    solution: &Arc<sthr::Solution>,
    plan: sthr::lightmap::Plan,
    object: usize,
    folder: PathBuf,
    frames: Option<Vec<usize>>,
    header: Vec<(String, String)>,
) -> PyResult<Bound<'py, PyDict>> {
    let counts = plan.counts();
    let (w, h) = (plan.width(), plan.height());
    let sol = Arc::clone(solution);
    let opts = sthr::lightmap::SequenceOptions { frames, header };
    let files = py_result(
        py,
        py.detach(move || {
            guard(|| sthr::lightmap::write_sequence(&sol, object, &plan, &folder, &opts))
        }),
    )?;
    let d = PyDict::new(py);
    let names: Vec<String> = files
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    d.set_item("files", names)?;
    d.set_item("width", w)?;
    d.set_item("height", h)?;
    let texels = PyDict::new(py);
    texels.set_item("empty", counts[0])?;
    texels.set_item("inside", counts[1])?;
    texels.set_item("footprint", counts[2])?;
    texels.set_item("gutter", counts[3])?;
    d.set_item("texels", texels)?;
    Ok(d)
}

/// Read an EXR written by ``write_lightmaps`` (or any RGB EXR).
///
/// Returns ``(rgb, header)``: a float32 array of shape (height, width, 3) with row 0 at
/// v = 0 (the bottom row, Blender's pixel order) and a dict of the ``sthr:`` header
/// attributes as strings (``sthr:frame``, ``sthr:object``, ``sthr:settings``, ...).
#[pyfunction]
pub(crate) fn read_lightmap<'py>(
    py: Python<'py>,
    path: PathBuf,
) -> PyResult<(Bound<'py, PyArray3<f32>>, Bound<'py, PyDict>)> {
    let img = py_result(
        py,
        py.detach(move || guard(|| sthr::lightmap::read_exr(&path))),
    )?;
    let d = PyDict::new(py);
    for (k, v) in img.attributes {
        d.set_item(k, v)?;
    }
    let (w, h) = (img.width, img.height);
    Ok((img.rgb.into_pyarray(py).reshape([h, w, 3])?, d))
}
