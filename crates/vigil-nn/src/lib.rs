//! # vigil-nn
//!
//! Dense feed-forward networks for vigil: the one network type that the learner trains, the
//! violation estimator samples and the verifier bounds.
//!
//! - [`Network`]: dense layers with ReLU, Tanh or identity activations, f32, an optional input
//!   normalisation; forward for one input without allocating ([`Network::forward_one`]) and for
//!   row-major batches ([`Network::forward_batch`], GEMM-based).
//! - [`backward`]: parameter and input gradients; [`Adam`] with global gradient-norm clipping;
//!   [`init`]: orthogonal and Xavier initialisation.
//! - Model files: [`safetensors_io`] (native: safetensors with a JSON metadata header) and
//!   [`onnx`] (import and export of the MatMul/Gemm/Add/Relu/Tanh subset); both loaders reject
//!   non-finite parameters ([`Network::new`] does). [`model::write_output`] writes a file
//!   atomically unless it is a device, FIFO or other special file.
//! - [`text`]: names and quoted input made safe to print (escaped, bounded).
//!
//! ```
//! use vigil_nn::{Activation, Network, Init, Workspace};
//! let net = Network::random(&[13, 64, 64, 6], Activation::Relu, Activation::Identity,
//!                           Init::Orthogonal { gain: 2f32.sqrt() }, 7);
//! let mut ws = Workspace::default();
//! let logits = net.forward_one(&[0.5; 13], &mut ws).unwrap();
//! assert_eq!(logits.len(), 6);
//! ```

pub mod backward;
pub mod init;
mod linalg;
pub mod model;
pub mod network;
pub mod onnx;
pub mod optim;
pub mod rng;
pub mod safetensors_io;
pub mod text;

pub use backward::{Gradients, Tape};
pub use init::Init;
pub use model::{load, save};
pub use network::{Activation, Dense, Metadata, Network, Normalization, Workspace};
pub use optim::Adam;

use std::path::PathBuf;

/// Everything that can go wrong building, loading or saving a network.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    #[error("shape mismatch: {0}")]
    Shape(String),
    /// A parameter that is NaN or infinite (or a normalisation that divides by zero).
    #[error("invalid parameter: {0}")]
    Parameter(String),
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: {message}", path.display())]
    Format { path: PathBuf, message: String },
    #[error("{}: unsupported ONNX operator `{op}` in node `{node}` (vigil reads MatMul, Gemm, Add, Sub, Div, Relu, Tanh, Flatten, Reshape to [batch, features], Identity, Constant)", path.display())]
    UnsupportedOnnx { path: PathBuf, op: String, node: String },
}
