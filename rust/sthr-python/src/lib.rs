//! Python bindings of the `sthr` space-time hierarchical radiosity solver.
//!
//! The extension module is `sthr._sthr`; the Python package `sthr` (python/sthr/__init__.py)
//! re-exports everything. The binding is thin: numpy arrays in, validated `sthr::Scene` and
//! `sthr::Settings`, a solve on a Rust thread with the GIL released, numpy arrays out, and one
//! Python exception class per kind of `sthr::Error`. No panic crosses into Python: calls into
//! the library are wrapped in `catch_unwind` and a panic becomes `sthr.Error`.

use pyo3::prelude::*;

mod convert;
mod errors;
mod lightmap;
mod scene;
mod settings;
mod solve;

/// Space-time hierarchical radiosity: bake diffuse global illumination for a whole animation.
#[pymodule]
fn _sthr(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<scene::PyScene>()?;
    m.add_class::<settings::PySettings>()?;
    m.add_class::<solve::PySolution>()?;
    m.add_class::<solve::PyJob>()?;
    m.add_function(wrap_pyfunction!(solve::solve, m)?)?;
    m.add_function(wrap_pyfunction!(solve::solve_async, m)?)?;
    m.add_function(wrap_pyfunction!(solve::check_frame_memory, m)?)?;
    m.add_function(wrap_pyfunction!(solve::_panicking_job, m)?)?;
    m.add_function(wrap_pyfunction!(lightmap::read_lightmap, m)?)?;
    let t = errors::types(py)?;
    m.add("Error", t.error.bind(py))?;
    m.add("InvalidSceneError", t.invalid_scene.bind(py))?;
    m.add("InvalidSettingsError", t.invalid_settings.bind(py))?;
    m.add("MemoryBudgetError", t.memory_budget.bind(py))?;
    m.add("CancelledError", t.cancelled.bind(py))?;
    m.add("SceneIOError", t.scene_io.bind(py))?;
    Ok(())
}
