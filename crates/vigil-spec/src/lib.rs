//! # vigil-spec
//!
//! Task-level properties and their sampled violation.
//!
//! - [`Property`]: an input [`BoxRegion`] and the [`OutputRegion`] that is unsafe inside it (a
//!   disjunction of conjunctions of linear inequalities over the outputs: VNN-LIB semantics),
//!   with constructors for "arg-max is k", "arg-max in a set" and "output near a point".
//! - [`vnnlib`]: reader and writer for the VNN-LIB subset VNN-COMP uses; [`toml_format`]: a
//!   hand-writable TOML format; [`load_properties`] picks by file extension.
//! - [`estimator`]: the paper's Algorithm 1 — uniform samples from every property whose box
//!   contains the current state, one batched forward pass, the violating fraction with an exact
//!   Clopper–Pearson interval ([`stats`]).

pub mod estimator;
pub mod property;
pub mod stats;
pub mod toml_format;
pub mod vnnlib;

pub use estimator::{Estimate, PropertyEstimate, ViolationEstimator};
pub use property::{BoxRegion, Conjunction, Halfspace, OutputRegion, Property};

use std::path::{Path, PathBuf};

/// Everything that can go wrong building or reading a property.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    #[error("invalid property: {0}")]
    Invalid(String),
    #[error("{}:{line}:{column}: {message}", path.display())]
    Parse { path: PathBuf, line: usize, column: usize, message: String },
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: {message}", path.display())]
    File { path: PathBuf, message: String },
}

/// Reads the properties of a `.vnnlib` or `.toml` file.
pub fn load_properties(path: &Path) -> Result<Vec<Property>, SpecError> {
    let parse = match path.extension().and_then(|e| e.to_str()) {
        Some("vnnlib") => vnnlib::parse,
        Some("toml") => toml_format::parse,
        _ => {
            return Err(SpecError::File {
                path: path.to_path_buf(),
                message: "unknown property format: expected a .vnnlib or .toml file".into(),
            })
        }
    };
    let text = std::fs::read_to_string(path)
        .map_err(|source| SpecError::Io { path: path.to_path_buf(), source })?;
    parse(&text, path)
}
