//! # vigil-nn
//!
//! Dense feed-forward networks for vigil: the one network type that the learner trains, the
//! violation estimator samples and the verifier bounds.
//!
//! - [`Network`]: dense layers with ReLU, Tanh, Sigmoid or identity activations, f32, an optional input
//!   normalisation; forward for one input without allocating ([`Network::forward_one`]) and for
//!   row-major batches ([`Network::forward_batch`]), on matrix kernels whose bits do not depend on the CPU
//!   ([`KernelLevel`]).
//! - [`Network::forward_train`] and [`Network::backward`]: parameter and input gradients
//!   ([`Tape`], [`Gradients`]); [`Adam`] with global gradient-norm clipping; [`Init`]:
//!   orthogonal and Xavier initialisation ([`Network::random`]).
//! - Model files: [`safetensors_io`] (native: safetensors with a JSON metadata header) and
//!   [`onnx`] (import and export of the MatMul/Gemm/Add/Relu/Tanh/Sigmoid subset); both loaders reject
//!   non-finite parameters ([`Network::new`] does); [`load`] and [`save`] pick the format by
//!   extension. [`write_output`] writes a file atomically unless it is a device, FIFO or other
//!   special file; [`write_atomic`] always replaces it.
//! - [`text`]: names and quoted input made safe to print (escaped, bounded), an error and its
//!   causes as one message ([`text::describe`]); [`rng`]: the SplitMix64 seed mixer and
//!   uniform draw every vigil crate shares.
//!
//! The format- and helper-specific functions live in their modules ([`onnx::load`],
//! [`safetensors_io::to_bytes`], [`text::excerpt`], [`rng::split_mix64`]); everything else is
//! at the crate root, one path per item.
//!
//! ```
//! use vigil_nn::{Activation, Network, Init, Workspace};
//! let net = Network::random(&[13, 64, 64, 6], Activation::Relu, Activation::Identity,
//!                           Init::Orthogonal { gain: 2f32.sqrt() }, 7);
//! let mut ws = Workspace::default();
//! let logits = net.forward_one(&[0.5; 13], &mut ws).unwrap();
//! assert_eq!(logits.len(), 6);
//! ```

mod backward;
mod init;
mod input;
mod interval;
mod linalg;
mod model;
mod network;
pub mod onnx;
mod optim;
mod output;
pub mod rng;
pub mod safetensors_io;
pub mod text;

pub use backward::{Gradients, Tape};
pub use init::Init;
pub use input::{read_limited, read_text_limited, CONFIG_LIMIT, MODEL_LIMIT};
pub use interval::{IntervalTape, SpecBound};
pub use linalg::{KernelLevel, KERNEL_ENV};
pub use model::{load, save};
pub use network::{Activation, Dense, Metadata, Network, Normalization, Workspace};
pub use optim::Adam;
pub use output::{write_atomic, write_output, write_output_with};

use std::path::PathBuf;

/// Everything that can go wrong building, loading or saving a network.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    /// Sizes that do not fit together (layers that do not chain, a batch of the wrong length).
    #[error("shape mismatch: {0}")]
    Shape(String),
    /// A parameter that is NaN or infinite (or a normalisation that divides by zero).
    #[error("invalid parameter: {0}")]
    Parameter(String),
    /// Reading or writing a model file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system reported.
        source: std::io::Error,
    },
    /// A model file that is not what its format says it should be.
    #[error("{}: {message}", path.display())]
    Format {
        /// The file (or the name given to bytes read from memory).
        path: PathBuf,
        /// What is wrong and what was expected.
        message: String,
    },
    /// An ONNX graph with an operator outside the dense subset vigil reads.
    #[error("{}: unsupported ONNX operator `{op}` in node `{node}` (vigil reads MatMul, Gemm, Add, Sub, Div, Relu, Tanh, Sigmoid, Flatten, Reshape to [batch, features], Identity, Constant)", path.display())]
    UnsupportedOnnx {
        /// The model file.
        path: PathBuf,
        /// The operator, with its domain when not the default one.
        op: String,
        /// The node's name (or its output's, or its index).
        node: String,
    },
}
