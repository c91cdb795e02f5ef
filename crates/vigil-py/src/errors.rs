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

/// The error and its causes joined by ": ", leaving out a cause the text already ends with
/// (vigil's errors print their source themselves), as the command line prints them.
pub fn describe(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(cause) = source {
        let cause_text = cause.to_string();
        if !text.ends_with(&cause_text) {
            text.push_str(": ");
            text.push_str(&cause_text);
        }
        source = cause.source();
    }
    text
}

/// A `VigilError` from any of vigil's errors.
pub fn vigil_error(e: impl std::error::Error) -> PyErr {
    VigilError::new_err(describe(&e))
}

/// A `VigilError` with this message.
pub fn message(text: impl Into<String>) -> PyErr {
    VigilError::new_err(text.into())
}
