//! `vigil.VigilError`: every error vigil reports, with the command line's message.

use pyo3::exceptions::PyValueError;
use pyo3::PyErr;

pyo3::create_exception!(
    vigil,
    VigilError,
    PyValueError,
    "An error vigil reports: bad input (a file, a property, an argument, an action) or a run \
     that cannot go on. The message is the one the command line prints."
);

/// A `VigilError` from any of vigil's errors.
pub fn vigil_error(e: impl std::error::Error + 'static) -> PyErr {
    VigilError::new_err(vigil::describe(&e))
}

/// A `VigilError` with this message.
pub fn message(text: impl Into<String>) -> PyErr {
    VigilError::new_err(text.into())
}
