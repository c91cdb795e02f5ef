//! Reader and writer for the subset of VNN-LIB that VNN-COMP benchmarks use: tokens and
//! s-expressions (`sexpr`), linear terms and the normal form (`linear`), the parser (`read`)
//! and the writer (`write`).
//!
//! # What is read
//!
//! - Comments from `;` to the end of the line.
//! - `(declare-const X_i Real)` for the inputs and `(declare-const Y_j Real)` for the outputs,
//!   or their SMT-LIB spelling as functions of no arguments, `(declare-fun X_i () Real)`.
//!   Indices must run from 0 without gaps; the number of outputs is the number of declared `Y`.
//!   A variable must be declared before it is used. Functions with arguments and sorts other
//!   than `Real` are errors.
//! - `(assert F)` where `F` is built from `and`, `or` and comparisons `(op t1 t2 ...)` with `op`
//!   one of `<=`, `>=`, `<`, `>`, `=`. **Strict comparisons are read as their non-strict
//!   versions**: the sets differ only on their boundary, which has measure zero for the sampled
//!   estimator and which sound verifiers treat the same way. A chain `(<= a b c)` means
//!   `a <= b` and `b <= c`. `(and)` with no arguments is true.
//! - Terms are linear: numbers (decimal or scientific, negative literals such as `-0.5`
//!   allowed), variables, `(+ a b ...)`, `(- a b ...)`, `(- a)` and `(* c t)` where all factors
//!   but at most one are constants.
//!
//! A comparison over inputs only that bounds a single `X_i` by a constant (on either side; `=`
//! fixes it) is a bound of the input box; one over several inputs is a linear input constraint
//! `Σ a_i x_i <= b` (the input set is then a polytope, [`InputRegion`](crate::InputRegion)); one whose inputs
//! cancel out is true (and dropped) or false (and its term of the normal form with it). A
//! comparison over outputs only becomes one or more rows `Σ c_j y_j <= rhs`. A comparison that
//! mixes inputs and outputs is an error, and so is a product of two variables.
//!
//! # Meaning
//!
//! The file states the conjunction of its assertions, which is brought into disjunctive normal
//! form (at most [`MAX_DNF_TERMS`] terms). In every term the input bounds are intersected into a
//! box (every input must end up bounded on both sides by bounds alone: the box is what is
//! sampled and split), the input constraints cut it, and the output comparisons form one
//! [`Conjunction`](crate::Conjunction); a term without output comparisons is a conjunction of zero rows (every output
//! is unsafe). Terms whose input bounds contradict each other are dropped. Terms with identical
//! input sets (box and constraints, in the order written) become one [`Property`] whose unsafe
//! region is the disjunction of their conjunctions,
//! so ACAS Xu's `prop_6` (a union of two boxes) yields two properties. Properties are named after
//! the file stem, with `#k` appended when there are several.
//!
//! Sizes are bounded before anything is built: at most [`MAX_DNF_TERMS`] terms and
//! [`MAX_DNF_ENTRIES`] entries in the normal form, and the properties of one file at most
//! [`MAX_COEFFICIENTS`](crate::MAX_COEFFICIENTS) numbers (box bounds and dense row coefficients) and
//! [`MAX_ROWS`](crate::MAX_ROWS) rows. A leading UTF-8 byte-order mark is skipped.
//!
//! Errors are [`SpecError::Parse`] with the 1-based line and column (in characters) of the
//! offending token; semantic errors point at the comparison, or for an unbounded input at its
//! declaration. No input makes the parser panic.
//!
//! # Writing
//!
//! [`write()`] emits one property per file — the box as bounds, each input constraint as
//! `(assert (<= (+ (* a X_i) ...) b))` — with every number in shortest round-trip form, so
//! that `parse(write(p))` gives back `p` exactly (named after the file stem).

use std::path::Path;

use crate::{Property, SpecError};

mod linear;
mod read;
mod sexpr;
mod write;

pub use write::write;

/// The largest disjunctive normal form accepted (guards against exponential blow-up).
pub const MAX_DNF_TERMS: usize = 10_000;

/// The most entries (input bounds, and output rows counted as one plus their non-zero
/// coefficients) the disjunctive normal form may hold over all its terms. Each assertion is
/// added to every term, so an `or` of 10⁴ boxes followed by 10⁵ output assertions would copy
/// 10⁹ rows; the size is computed before the copy is made, and past this limit the assertion
/// that would cross it is an error.
pub const MAX_DNF_ENTRIES: usize = 1 << 21;

/// Deepest parenthesis nesting accepted (keeps the recursive evaluation off the stack limit).
const MAX_DEPTH: usize = 200;

/// Parses a VNN-LIB file into one property per distinct input box. `path` names the file in
/// errors and gives the properties their names.
pub fn parse(text: &str, path: &Path) -> Result<Vec<Property>, SpecError> {
    parse_for(text, path, None)
}

/// [`parse`], checking the declared inputs and outputs against a network's `(inputs,
/// outputs)` before the properties are built.
pub fn parse_for(
    text: &str,
    path: &Path,
    network: Option<(usize, usize)>,
) -> Result<Vec<Property>, SpecError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    read::Parser { path }.run(text, network)
}
