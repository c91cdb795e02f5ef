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
    message(vigil_nn::text::describe(&e))
}

/// A `VigilError` with this message, its control characters escaped (`\0`, `\n`, ...: a
/// message quoting input cannot hide or break text).
pub fn message(text: impl Into<String>) -> PyErr {
    let text = text.into();
    VigilError::new_err(vigil_nn::text::printable(&text).into_owned())
}
