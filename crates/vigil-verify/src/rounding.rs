//! The rounding margins that keep every bound sound in floating point.
//!
//! All arithmetic is f64 on weights converted exactly from f32. Every step that rounds adds a
//! bound on its own rounding error to the result: for a computed sum of products the error is
//! at most `γ_n · Σ|terms|` with `γ_n = n·2⁻⁵³/(1 − n·2⁻⁵³)`; we add `REL · Σ|terms| + ABS`,
//! and `REL = 2⁻³⁰ ≈ 9.3e−10` exceeds `γ_n` by a factor above 10⁴ for layers up to 50 000
//! inputs. `Σ|terms|` is bounded from magnitudes the code already has (`|W|·max|h|`, the L1
//! norms of the symbolic functions). Bounds are therefore sound for the real-arithmetic network
//! with the file's f32 weights (the usual semantics of VNN-COMP); a float32 forward pass
//! differs from that by ~1e−6 relative, which counterexample checking handles separately.

/// Relative safety margin added to every rounded quantity.
pub(crate) const REL: f64 = 1.0 / (1u64 << 30) as f64;
/// Absolute margin per step, for underflow.
pub(crate) const ABS: f64 = 1e-300;
