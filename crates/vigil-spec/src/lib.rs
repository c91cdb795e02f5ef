//! # vigil-spec
//!
//! Task-level properties and their sampled violation.
//!
//! - [`Property`]: an [`InputRegion`] (a [`BoxRegion`], optionally cut by linear constraints
//!   over the inputs: a polytope) and the [`OutputRegion`] that is unsafe inside it (a
//!   disjunction of conjunctions of linear inequalities over the outputs: VNN-LIB semantics),
//!   with constructors for "arg-max is k", "arg-max in a set" and "output near a point".
//! - [`vnnlib`]: reader and writer for the VNN-LIB subset VNN-COMP uses; [`toml_format`]: a
//!   hand-writable TOML format; [`load_properties`] picks by file extension.
//! - [`ViolationEstimator`] and [`BatchEstimator`]: the paper's Algorithm 1 — uniform samples
//!   from every property whose input set contains the current state, a few batched forward
//!   passes for all of them, the violating fraction with an exact Clopper–Pearson interval
//!   ([`clopper_pearson`]). Polytopes are sampled exactly, by rejection from a cover of cells
//!   built once per property. [`estimate_at`] runs it at a state given in f64 and
//!   [`Estimate::report`] gives the [`EstimateReport`] the command line and Python print.

mod cover;
mod estimator;
mod property;
mod report;
mod stats;
pub mod toml_format;
pub mod vnnlib;

pub use estimator::{
    chunk_rows, sample_region, BatchEstimator, Estimate, PropertyEstimate, ViolationEstimator,
    CHUNK, PARALLEL_FROM,
};
pub use property::{
    BoxRegion, Conjunction, Halfspace, InputRegion, OutputRegion, Place, Property,
    MAX_COEFFICIENTS, MAX_DIMS, MAX_INPUT_CONSTRAINTS, MAX_ROWS,
};
pub use report::{estimate_at, EstimateReport, PropertyReport, MAX_ESTIMATE_SAMPLES};
pub use stats::{clopper_pearson, mean_std};

use std::path::{Path, PathBuf};

/// Everything that can go wrong building or reading a property.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// A property that breaks a rule of its type (an empty interval, a row of the wrong
    /// length, a non-finite number, a size limit).
    #[error("invalid property: {0}")]
    Invalid(String),
    /// A bad argument that is not part of a property: a sample count of 0, a state of the
    /// wrong length or with a non-finite value.
    #[error("invalid argument: {0}")]
    Argument(String),
    /// A syntax or semantic error at a place of a property file.
    #[error("{}:{line}:{column}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line of the offending token.
        line: usize,
        /// 1-based column, in characters.
        column: usize,
        /// What is wrong and what was expected.
        message: String,
    },
    /// A property file that cannot be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why reading it failed.
        source: std::io::Error,
    },
    /// An error about a whole property file (its extension, no property in it, a property
    /// that does not fit the network).
    #[error("{}: {message}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// Reads the properties of a `.vnnlib` or `.toml` file.
pub fn load_properties(path: &Path) -> Result<Vec<Property>, SpecError> {
    read_properties(path, None)
}

/// [`load_properties`] for a network with `inputs` inputs and `outputs` outputs: a property of
/// other dimensions is an error, found as early as the format allows (before its box and
/// region are built).
pub fn load_properties_for(
    path: &Path,
    inputs: usize,
    outputs: usize,
) -> Result<Vec<Property>, SpecError> {
    let properties = read_properties(path, Some((inputs, outputs)))?;
    properties.iter().try_for_each(|p| p.check_dims(inputs, outputs)).map_err(|e| {
        let message = match e {
            SpecError::Invalid(m) => m,
            other => other.to_string(),
        };
        SpecError::File { path: path.to_path_buf(), message }
    })?;
    Ok(properties)
}

/// The largest property file read: 2²⁴ numbers (the readers' cap) at up to 32 bytes of text each.
pub const PROPERTY_FILE_LIMIT: u64 = 1 << 29;

fn read_properties(
    path: &Path,
    network: Option<(usize, usize)>,
) -> Result<Vec<Property>, SpecError> {
    let parse = match path.extension().and_then(|e| e.to_str()) {
        Some("vnnlib") => vnnlib::parse_for,
        Some("toml") => toml_format::parse_for,
        _ => {
            return Err(SpecError::File {
                path: path.to_path_buf(),
                message: "unknown property format: expected a .vnnlib or .toml file".into(),
            })
        }
    };
    let text = vigil_nn::read_text_limited(path, PROPERTY_FILE_LIMIT)
        .map_err(|source| SpecError::Io { path: path.to_path_buf(), source })?;
    parse(&text, path, network)
}
