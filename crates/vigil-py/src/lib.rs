//! # vigil-py
//!
//! The extension module `vigil._vigil` behind the Python package `vigil` (in `python/vigil`,
//! which wraps it for Gymnasium): vigil's navigation tasks, one at a time (`Task`) or batched
//! with the GIL released while they step (`VecTask`); networks and properties with the
//! sampled estimator and the sound verifier (`spec`); vigil's learners driving any Gymnasium
//! environment (`train`). The command line is not here: `python -m vigil` and the `vigil`
//! script execute the `vigil` binary (`python/vigil/__main__.py`).
//!
//! Every error vigil reports is a `vigil.VigilError` (a `ValueError`) carrying the message
//! the command line prints; a panic becomes Python's `PanicException`, never a crash of the
//! interpreter.

mod errors;
mod nav;
mod spec;
mod train;
mod value;

use pyo3::prelude::*;

/// The module `vigil._vigil`.
#[pymodule]
fn _vigil(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("VigilError", m.py().get_type::<errors::VigilError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<nav::Task>()?;
    m.add_class::<nav::VecTask>()?;
    m.add_class::<spec::Network>()?;
    m.add_class::<spec::Property>()?;
    m.add_function(wrap_pyfunction!(nav::builtin_tasks, m)?)?;
    m.add_function(wrap_pyfunction!(nav::episode_seed, m)?)?;
    m.add_function(wrap_pyfunction!(nav::evaluation_seed, m)?)?;
    m.add_function(wrap_pyfunction!(spec::load_properties, m)?)?;
    m.add_function(wrap_pyfunction!(spec::estimate, m)?)?;
    m.add_function(wrap_pyfunction!(spec::verify, m)?)?;
    m.add_function(wrap_pyfunction!(train::train, m)?)?;
    m.add_function(wrap_pyfunction!(train::resume, m)?)?;
    m.add_function(wrap_pyfunction!(train::train_task, m)?)?;
    m.add_function(wrap_pyfunction!(train::resume_task, m)?)?;
    m.add_function(wrap_pyfunction!(train::algorithms, m)?)?;
    m.add_function(wrap_pyfunction!(train::read_progress, m)?)?;
    Ok(())
}
