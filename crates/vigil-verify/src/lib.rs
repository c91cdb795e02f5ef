//! # vigil-verify
//!
//! Sound verification of task-level properties on vigil's networks (ReLU, Tanh and Sigmoid
//! hidden layers): for a network `N` and a property (input box `R`, unsafe output region `U`)
//! it decides
//!
//! - **`unsat`**: no input of `R` has its output in `U` (proven safe);
//! - **`sat`**: here is an input `x ∈ R` with `N(x) ∈ U`, re-checked by a plain float32
//!   forward pass of the original network before it is reported;
//! - **`unknown`**: the budget ran out first;
//!
//! and bounds the **violation** `vol{x ∈ R : N(x) ∈ U} / vol(R)` soundly from both sides,
//! anytime (volumes are over the free dimensions of `R`; fixed dimensions are never split).
//! `R` may be a box cut by linear input constraints (a polytope): boxes of the partition are
//! then tightened to it, dropped when they miss it, and the volume bounds are fractions of the
//! polytope's volume (`polytope`).
//!
//! How: the property's constraint rows are appended to the network as a last linear layer
//! ([`Problem`]); boxes are bounded by interval arithmetic, forward symbolic intervals and
//! CROWN-style back-substitution with optimisable ReLU slopes (`bounds`, one file per pass and
//! the activations' relaxations in `bounds/relax.rs`), with rounding error bounded and added at
//! every step (`rounding`); what one box proves is decided in `classify` (and exposed as
//! [`BoxCertificate`] by `certificate`); boxes are split in a priority queue (`bab`), in parallel
//! with rayon and deterministically for a given box budget; a disjunct is refuted on a box also
//! when its rows' lower bounds are positive only together (`cover`); the linear bounds of a box
//! that is not decided as a whole still certify the part of it where they are conclusive
//! (`volume`); counterexamples are searched by sampling and projected gradient descent
//! (`attack`).
//!
//! Every run has **two phases**: first the verdict, the fastest way vigil knows
//! (counterexample-seeking box order, [`Options::decision_alpha_iters`] rounds of slope
//! optimisation, attacks) — announced through the `*_with` functions' callbacks and timed in
//! [`Report::verdict_seconds`] — then the violation volume on the same partition (boxes by
//! undecided volume) until the sound gap is at most [`Options::gap`] or the budget ends; `gap:
//! 1.0` (or [`Options::stop_at_decision`], VNN-COMP mode) is the verdict only. With
//! [`Options::confidence`] a hybrid, clearly probabilistic interval is added: the sound
//! certificates, plus a Clopper–Pearson interval from samples of the parts of the open boxes
//! that no linear bound certifies.
//!
//! ```no_run
//! use vigil_verify::{verify, Options};
//! # fn demo(net: &vigil_nn::Network, prop: &vigil_spec::Property) -> Result<(), vigil_verify::VerifyError> {
//! let report = verify(net, prop, &Options { timeout: 10.0, ..Options::default() })?;
//! println!("{:?}: violation in [{}, {}]", report.verdict, report.violation.lower, report.violation.upper);
//! # Ok(()) }
//! ```

// Index loops over several parallel arrays read more plainly than zipped iterators in the
// numeric kernels.
#![allow(clippy::needless_range_loop)]

mod attack;
mod bab;
mod bounds;
mod certificate;
mod classify;
mod cover;
mod open;
mod polytope;
mod problem;
mod rounding;
pub mod vnncomp;
mod volume;

pub use attack::Counterexample;
pub use bab::Checkpoint;
pub use bounds::Method;
pub use certificate::{BoxCertificate, Decision};
pub use open::OpenBoxes;
pub use problem::Problem;

/// An open box's hybrid halfspaces and the centre and radius of its t-cube.
type OpenCertificate = (classify::Halfspaces, Vec<f64>, Vec<f64>);

use rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::borrow::Cow;
use vigil_nn::rng::uniform01;
use vigil_nn::Network;
use vigil_spec::Property;

/// Everything that can go wrong setting up a verification.
#[derive(Debug, thiserror::Error)]
pub enum VerifyError {
    /// A layer's activation has no relaxation in the verifier. No activation of `vigil_nn`
    /// is refused today (ReLU, Tanh, Sigmoid and the identity all have one); the variant stays
    /// for activations added later.
    #[error(
        "layer {layer} uses the `{activation}` activation, which the verifier cannot relax yet"
    )]
    UnsupportedActivation {
        /// The layer's index (0 = the first).
        layer: usize,
        /// The activation's name.
        activation: &'static str,
    },
    /// The property could not be read or does not fit the network.
    #[error(transparent)]
    Spec(#[from] vigil_spec::SpecError),
    /// The property is not one the verifier can take (e.g. dimensions that do not match).
    #[error("property `{name}`: {message}")]
    Property {
        /// The property's name.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// An [`Options`] value out of range.
    #[error("invalid verifier option: {0}")]
    Options(String),
}

/// How to choose the dimension a box is bisected along.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// The dimension the undecided rows' linear bounds depend on most (gradient × width).
    Influence,
    /// The widest dimension relative to the root box (ProVe's choice).
    Widest,
}

/// Free inputs from which [`Options::priority_weight`] applies.
pub const PRIORITY_MIN_DIMS: usize = 8;

/// Budget and method of a verification run.
///
/// Every run has two phases: it first decides the verdict the fastest way vigil knows
/// (counterexample-seeking box order, [`Options::decision_alpha_iters`] rounds of slope
/// optimisation, sampling and gradient attacks), then spends the rest of its budget on the
/// violation volume (boxes by undecided volume, [`Options::alpha_iters`] rounds) until the
/// sound gap is at most [`Options::gap`] or the budget ends. `gap: 1.0` (or
/// [`Options::stop_at_decision`]) means "the verdict only".
#[derive(Clone, Debug)]
pub struct Options {
    /// Wall-clock budget per property, seconds.
    pub timeout: f64,
    /// Stop refining once `upper − lower ≤ gap` (and the verdict is known, see
    /// [`Options::require_decision`]). `1.0`: stop at the verdict.
    pub gap: f64,
    /// Box budget: with it (and no timeout hit) a run is deterministic.
    pub max_boxes: Option<u64>,
    /// Stop as soon as the verdict is known (VNN-COMP mode), whatever the gap: the same as
    /// `gap: 1.0`.
    pub stop_at_decision: bool,
    /// Keep refining past the gap until the verdict is known.
    pub require_decision: bool,
    /// How boxes are bounded.
    pub method: Method,
    /// How the split dimension is chosen.
    pub split: Split,
    /// Rounds of ReLU-slope optimisation for rows the first back-substitution leaves open, in
    /// the volume phase.
    pub alpha_iters: usize,
    /// The same in the verdict phase. A decision needs every box proven, and tighter bounds on
    /// fewer boxes pay there (ACAS Xu props 1–4: 221 s with one timeout → see BENCHMARKS.md);
    /// volume runs gain more from many cheap boxes (the nav slice's 1.5 s gap: 0.036 without,
    /// 0.115 with 2 rounds).
    pub decision_alpha_iters: usize,
    /// Split dimensions tried per box in the volume phase (the best few by influence): both
    /// children are bounded for each, and the pair certifying the most volume is kept. 1 = the
    /// best by influence only.
    pub split_candidates: usize,
    /// Partial certificates also from one linear function combining the rows (below the
    /// minimum over disjuncts of their best rows, above the maximum of a disjunct's rows),
    /// beside the Bonferroni bounds.
    pub combine: bool,
    /// Optimise ReLU slopes for the rows' values at the box centre (a volume objective) rather
    /// than their minima.
    pub alpha_centre: bool,
    /// Volume-phase queue order for problems of at least [`PRIORITY_MIN_DIMS`] free inputs:
    /// `None` = by undecided volume; `Some(w)` = undecided volume times `(c + w) / (1 + w)`,
    /// `c` the box's certified fraction, so that boxes already partly certified go first (in
    /// 13 dimensions most boxes are far from any certificate). Measured at equal box budgets
    /// (BENCHMARKS.md): `w = 0.03` narrows the trained nav policy's gaps by 0.05–0.06 and
    /// widens 5-input ones by up to 6%, hence the dimension threshold.
    pub priority_weight: Option<f64>,
    /// Boxes popped per round (fixed, so results do not depend on the thread count).
    pub batch: usize,
    /// Stop when this many boxes are open (memory guard; 0 = no limit).
    pub max_queue: usize,
    /// Uniform samples for the initial counterexample search (0 = none).
    pub attack_samples: usize,
    /// Gradient descents started from the best samples.
    pub attack_starts: usize,
    /// Steps per gradient descent (0 = none).
    pub pgd_steps: usize,
    /// With a confidence level in (0, 1): add the hybrid probabilistic interval (for properties
    /// whose input set is a box; left out for polytopes, whose open boxes it cannot sample).
    pub confidence: Option<f64>,
    /// Samples of the undecided boxes for the probabilistic interval.
    pub prob_samples: u64,
    /// Seed of the counterexample search and the hybrid's samples.
    pub seed: u64,
    /// Times (seconds of the run, ascending) at which to record the sound bounds into
    /// [`Report::checkpoints`]: the gap against time in one run.
    pub checkpoints: Vec<f64>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            timeout: 60.0,
            gap: 0.01,
            max_boxes: None,
            stop_at_decision: false,
            require_decision: true,
            method: Method::Linear,
            split: Split::Influence,
            alpha_iters: 0,
            decision_alpha_iters: 2,
            split_candidates: 1,
            combine: true,
            alpha_centre: false,
            priority_weight: Some(0.03),
            batch: 64,
            max_queue: 5_000_000,
            attack_samples: 1000,
            attack_starts: 8,
            pgd_steps: 30,
            confidence: None,
            prob_samples: 20_000,
            seed: 0,
            checkpoints: Vec::new(),
        }
    }
}

impl Options {
    fn check(&self) -> Result<(), VerifyError> {
        if self.timeout.is_nan() || self.timeout <= 0.0 {
            return Err(VerifyError::Options(format!(
                "timeout must be positive, got {}",
                self.timeout
            )));
        }
        if !(0.0..=1.0).contains(&self.gap) {
            return Err(VerifyError::Options(format!("gap must lie in [0, 1], got {}", self.gap)));
        }
        if let Some(c) = self.confidence {
            if !(c > 0.0 && c < 1.0) {
                return Err(VerifyError::Options(format!(
                    "confidence must lie in (0, 1), got {c}"
                )));
            }
        }
        if self.batch == 0 {
            return Err(VerifyError::Options("batch must be at least 1".into()));
        }
        // Not ascending, or NaN.
        if self.checkpoints.windows(2).any(|w| w[0].partial_cmp(&w[1]).is_none_or(|o| o.is_gt())) {
            return Err(VerifyError::Options("checkpoints must be ascending".into()));
        }
        Ok(())
    }
}

/// The decision.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    /// A counterexample was found (and re-checked): the property is violated.
    Sat,
    /// No input of the property's input set is unsafe: proven.
    Unsat,
    /// Neither, within the budget.
    Unknown,
}

impl Verdict {
    /// The VNN-COMP spelling: `sat`, `unsat`, `unknown`.
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Sat => "sat",
            Verdict::Unsat => "unsat",
            Verdict::Unknown => "unknown",
        }
    }
}

/// Why a run ended (written in reports as the quoted spellings).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Stop {
    /// `"decided"`: the verdict is known and the run was asked for the verdict only.
    #[serde(rename = "decided")]
    Decided,
    /// `"gap reached"`: the sound gap is at most [`Options::gap`].
    #[serde(rename = "gap reached")]
    GapReached,
    /// `"queue empty"`: every box is decided; the bounds are exact up to rounding.
    #[serde(rename = "queue empty")]
    QueueEmpty,
    /// `"timeout"`: the time budget ran out.
    #[serde(rename = "timeout")]
    Timeout,
    /// `"box budget"`: [`Options::max_boxes`] boxes were bounded.
    #[serde(rename = "box budget")]
    BoxBudget,
    /// `"queue limit"`: [`Options::max_queue`] boxes were open at once.
    #[serde(rename = "queue limit")]
    QueueLimit,
}

impl Stop {
    /// The spelling used in reports and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Stop::Decided => "decided",
            Stop::GapReached => "gap reached",
            Stop::QueueEmpty => "queue empty",
            Stop::Timeout => "timeout",
            Stop::BoxBudget => "box budget",
            Stop::QueueLimit => "queue limit",
        }
    }
}

impl std::fmt::Display for Stop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Sound bounds on the violating fraction of the box.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Violation {
    /// Certified-unsafe volume fraction: never above the truth.
    pub lower: f64,
    /// One minus the certified-safe volume fraction: never below the truth.
    pub upper: f64,
    /// `upper − lower`.
    pub gap: f64,
    /// The midpoint `(lower + upper) / 2`: a point estimate of the kind ProVe reports, NOT a
    /// bound.
    pub midpoint_estimate: f64,
}

/// The hybrid interval of `--confidence`: sound where the verifier decided, a Clopper–Pearson
/// interval from samples of the undecided boxes elsewhere. It holds with probability ≥
/// `confidence`, not always.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Probabilistic {
    /// The interval's lower end.
    pub lower: f64,
    /// The interval's upper end.
    pub upper: f64,
    /// The probability with which it holds.
    pub confidence: f64,
    /// Samples drawn from the undecided parts of the open boxes, and how many of them were
    /// unsafe.
    pub samples: u64,
    /// How many of `samples` were unsafe.
    pub unsafe_samples: u64,
    /// Volume fraction of the region the samples were drawn from: the undecided parts of the
    /// open boxes (midpoint of its bounds), or the open boxes whole when their certified parts
    /// are known too loosely to pay.
    pub undecided_volume: f64,
    /// Volume fraction of the open boxes (the undecided parts plus the certified halfspaces
    /// inside them).
    pub open_volume: f64,
    /// Points drawn from the open boxes, those in a certified halfspace rejected included.
    pub draws: u64,
}

/// The result of verifying one property.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Report {
    /// The property's name.
    pub property: String,
    /// The decision.
    pub verdict: Verdict,
    /// With `sat`: the counterexample.
    pub counterexample: Option<Counterexample>,
    /// Sound bounds on the violating fraction.
    pub violation: Violation,
    /// With [`Options::confidence`]: the hybrid interval.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub probabilistic: Option<Probabilistic>,
    /// Boxes bounded (the root counts as one).
    pub boxes: u64,
    /// Boxes proven entirely safe.
    pub safe_boxes: u64,
    /// Boxes proven entirely unsafe.
    pub unsafe_boxes: u64,
    /// Boxes still open at the end.
    pub open_boxes: u64,
    /// Where the undecided volume lies when boxes are still open: what holds the gap open.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub open: Option<OpenBoxes>,
    /// Seconds of the whole run (both phases).
    pub seconds: f64,
    /// Seconds to the verdict (the end of phase 1), `null` when it stayed unknown.
    pub verdict_seconds: Option<f64>,
    /// Why the run ended.
    pub stop: Stop,
    /// The bounds at the times of [`Options::checkpoints`] that the run reached.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub checkpoints: Vec<Checkpoint>,
}

/// What a verdict callback is told, as soon as a verdict is known (before the volume phase).
#[derive(Clone, Copy, Debug)]
pub struct VerdictNotice<'a> {
    /// The property (in [`verify_all_with`]) or the instance's box that decided it.
    pub index: usize,
    /// `sat` or `unsat` (an unknown verdict is never announced).
    pub verdict: Verdict,
    /// Seconds since the start of the property's run ([`verify_all_with`]) or of the instance
    /// ([`verify_instance_with`]).
    pub seconds: f64,
    /// With `sat`: the counterexample.
    pub counterexample: Option<&'a Counterexample>,
}

/// Verifies one property of `network`.
pub fn verify(
    network: &Network,
    property: &Property,
    opts: &Options,
) -> Result<Report, VerifyError> {
    Problem::new(network, property)?.verify(opts)
}

/// Verifies each property in turn (each gets the full budget). Every property is checked
/// ([`Problem::check`]) before any is run; each is compiled only when its turn comes, so that
/// memory does not grow with the number of properties.
pub fn verify_all(
    network: &Network,
    properties: &[Property],
    opts: &Options,
) -> Result<Vec<Report>, VerifyError> {
    verify_all_with(network, properties, opts, &mut |_| {})
}

/// [`verify_all`], calling `on_verdict` for each property as soon as its verdict is known
/// (sat or unsat; never for one that stays unknown), before its volume phase.
pub fn verify_all_with(
    network: &Network,
    properties: &[Property],
    opts: &Options,
    on_verdict: &mut dyn FnMut(&VerdictNotice),
) -> Result<Vec<Report>, VerifyError> {
    opts.check()?;
    properties.iter().try_for_each(|p| Problem::check(network, p))?;
    properties
        .iter()
        .enumerate()
        .map(|(index, p)| {
            Problem::new(network, p)?
                .verify_with(opts, &mut |n| on_verdict(&VerdictNotice { index, ..*n }))
        })
        .collect()
}

/// Verifies `properties` as **one instance** (a VNN-LIB file whose input region is a union of
/// boxes, as VNN-COMP times it): `opts.timeout` is the budget of the whole instance, shared
/// over the boxes in order — each box gets what is left — and once it has run out the
/// remaining boxes are not started (their reports say `unknown`, stopped by `timeout`, with no
/// boxes bounded and the trivial bounds [0, 1]).
///
/// The instance's verdict comes first: phase 1 runs box after box until one is `sat` (which
/// decides the instance) or all are `unsat`; then, unless only the verdict was asked for
/// ([`Options::stop_at_decision`] or `gap ≥ 1`), every box is refined for volume in order
/// (boxes phase 1 did not reach start then). With `stop_at_decision` the reports end at the
/// deciding `sat` box. Every property is checked before any is run, and each is compiled only
/// when its turn comes.
pub fn verify_instance(
    network: &Network,
    properties: &[Property],
    opts: &Options,
) -> Result<Vec<Report>, VerifyError> {
    verify_instance_with(network, properties, opts, &mut |_| {})
}

/// [`verify_instance`], calling `on_verdict` once, as soon as the instance's verdict is known
/// (sat or unsat), with the seconds since the instance's start.
pub fn verify_instance_with(
    network: &Network,
    properties: &[Property],
    opts: &Options,
    on_verdict: &mut dyn FnMut(&VerdictNotice),
) -> Result<Vec<Report>, VerifyError> {
    opts.check()?;
    properties.iter().try_for_each(|p| Problem::check(network, p))?;
    let start = std::time::Instant::now();
    // The hybrid interval's sampling comes out of the same budget: the searches leave it its
    // share, and it stops at the deadline.
    let deadline = start + std::time::Duration::from_secs_f64(opts.timeout.min(1e9));
    let left = || opts.timeout - hybrid_share(opts) - start.elapsed().as_secs_f64();
    let search_end =
        start + std::time::Duration::from_secs_f64((opts.timeout - hybrid_share(opts)).min(1e9));
    let verdict_only = opts.stop_at_decision || opts.gap >= 1.0;
    let mut searches: Vec<Option<bab::Search<'static>>> =
        (0..properties.len()).map(|_| None).collect();
    let mut announced = false;
    let mut notify = |index: usize, verdict: Verdict, cex: Option<&Counterexample>| {
        if !announced && verdict != Verdict::Unknown {
            announced = true;
            let seconds = start.elapsed().as_secs_f64();
            on_verdict(&VerdictNotice { index, verdict, seconds, counterexample: cex });
        }
    };
    // Phase 1, box after box, until one is sat or all are unsat.
    let mut decided_at = None;
    for (i, property) in properties.iter().enumerate() {
        if left() <= 0.0 {
            break;
        }
        let mut search =
            bab::Search::new(Cow::Owned(Problem::new(network, property)?), opts, search_end);
        // The budget once the root is bounded (a non-positive one stops at once).
        search.run(bab::Goal::Verdict, left(), &mut |_, _, _| {});
        let verdict = search.verdict();
        searches[i] = Some(search);
        match verdict {
            Verdict::Sat => {
                decided_at = Some(i);
                break;
            }
            Verdict::Unsat => {}
            Verdict::Unknown => break, // out of budget (or of boxes): the rest waits
        }
    }
    let all_unsat =
        searches.iter().all(|s| s.as_ref().is_some_and(|s| s.verdict() == Verdict::Unsat));
    if let Some(i) = decided_at {
        let s = searches[i].as_ref().expect("ran");
        notify(i, Verdict::Sat, s.counterexample());
    } else if all_unsat && !properties.is_empty() {
        notify(properties.len() - 1, Verdict::Unsat, None);
    }
    let mut reports = Vec::with_capacity(properties.len());
    for (i, property) in properties.iter().enumerate() {
        if verdict_only && decided_at.is_some_and(|d| i > d) {
            break; // one counterexample decides the instance
        }
        let search = match searches[i].take() {
            Some(mut search) => {
                // Phase 2 for a box phase 1 ran (a no-op once it is unsat or verdict-only).
                let budget = left();
                if budget > 0.0 && !verdict_only && search.verdict() != Verdict::Unsat {
                    search.run(bab::Goal::Gap, budget, &mut |_, _, _| {});
                }
                search
            }
            None => {
                let budget = left();
                if budget <= 0.0 || verdict_only {
                    reports.push(Report::not_started(property, Stop::Timeout));
                    continue;
                }
                let mut search = bab::Search::new(
                    Cow::Owned(Problem::new(network, property)?),
                    opts,
                    search_end,
                );
                search.run(bab::Goal::Gap, left(), &mut |_, _, _| {});
                search
            }
        };
        reports.push(search.report(opts, deadline));
    }
    Ok(reports)
}

/// The part of the time budget kept for the hybrid interval's sampling (a tenth, with
/// `confidence`; none without).
fn hybrid_share(opts: &Options) -> f64 {
    if opts.confidence.is_some() {
        0.1 * opts.timeout
    } else {
        0.0
    }
}

impl bab::Search<'_> {
    /// Ends the run and reports it; the hybrid interval's sampling stops at `deadline`.
    pub(crate) fn report(self, opts: &Options, deadline: std::time::Instant) -> Report {
        let (run, problem) = self.finish();
        problem.report_of(run, opts, deadline)
    }
}

impl Report {
    /// The report of a property the budget ran out before: `unknown`, nothing bounded, the
    /// trivial sound bounds [0, 1].
    pub fn not_started(property: &Property, stop: Stop) -> Report {
        Report {
            property: property.name.clone(),
            verdict: Verdict::Unknown,
            counterexample: None,
            violation: Violation { lower: 0.0, upper: 1.0, gap: 1.0, midpoint_estimate: 0.5 },
            probabilistic: None,
            boxes: 0,
            safe_boxes: 0,
            unsafe_boxes: 0,
            open_boxes: 0,
            open: None,
            seconds: 0.0,
            verdict_seconds: None,
            stop,
            checkpoints: Vec::new(),
        }
    }
}

/// The verdict of a list of properties that together form one instance (a VNN-LIB file whose
/// input region is a union of boxes): `sat` if any is, `unsat` if all are, else `unknown`.
pub fn combined_verdict(reports: &[Report]) -> Verdict {
    if reports.iter().any(|r| r.verdict == Verdict::Sat) {
        Verdict::Sat
    } else if !reports.is_empty() && reports.iter().all(|r| r.verdict == Verdict::Unsat) {
        Verdict::Unsat
    } else {
        Verdict::Unknown
    }
}

impl Problem {
    /// Runs both phases (and the probabilistic estimate when asked) on this problem.
    pub fn verify(&self, opts: &Options) -> Result<Report, VerifyError> {
        self.verify_with(opts, &mut |_| {})
    }

    /// [`Problem::verify`], calling `on_verdict` as soon as the verdict is known (sat or
    /// unsat; never when it stays unknown), before the volume phase.
    pub fn verify_with(
        &self,
        opts: &Options,
        on_verdict: &mut dyn FnMut(&VerdictNotice),
    ) -> Result<Report, VerifyError> {
        opts.check()?;
        let start = std::time::Instant::now();
        let deadline = start + std::time::Duration::from_secs_f64(opts.timeout.min(1e9));
        let search_end = start
            + std::time::Duration::from_secs_f64((opts.timeout - hybrid_share(opts)).min(1e9));
        let mut search = bab::Search::new(Cow::Borrowed(self), opts, search_end);
        // What is left once the root is bounded and the first attack is done.
        let budget = opts.timeout - hybrid_share(opts) - start.elapsed().as_secs_f64();
        search.run(bab::Goal::Gap, budget, &mut |verdict, seconds, cex| {
            on_verdict(&VerdictNotice { index: 0, verdict, seconds, counterexample: cex })
        });
        Ok(search.report(opts, deadline))
    }

    /// The report of a finished search.
    fn report_of(
        &self,
        run: bab::RunResult,
        opts: &Options,
        deadline: std::time::Instant,
    ) -> Report {
        let verdict = if run.cex.is_some() {
            Verdict::Sat
        } else if run.proven_safe {
            Verdict::Unsat
        } else {
            Verdict::Unknown
        };
        let (lower, upper) = (run.lower, run.upper);
        // The hybrid samples the open boxes whole, not their part in an input polytope.
        let sampling = std::time::Instant::now();
        let probabilistic = opts
            .confidence
            .filter(|_| self.constraints.is_empty())
            .map(|c| self.probabilistic(&run, c, opts, deadline));
        let sampling = sampling.elapsed().as_secs_f64();
        Report {
            property: self.property.name.clone(),
            verdict,
            counterexample: run.cex.clone(),
            violation: Violation {
                lower,
                upper,
                gap: upper - lower,
                midpoint_estimate: 0.5 * (lower + upper),
            },
            probabilistic,
            boxes: run.boxes,
            safe_boxes: run.safe_boxes,
            unsafe_boxes: run.unsafe_boxes,
            open_boxes: run.open.len() as u64,
            open: self.open_boxes(&run.open, opts.method),
            seconds: run.seconds + sampling, // the hybrid's sampling included
            verdict_seconds: run.verdict_seconds,
            stop: run.stop,
            checkpoints: run.checkpoints,
        }
    }

    /// The hybrid interval: uniform samples of the **undecided parts** of the open boxes.
    ///
    /// Each open box `B` comes with two halfspaces of its own, one proven safe and one proven
    /// unsafe (`classify::Halfspaces`), whose volumes `cs_B`, `cu_B` are bounded from both sides. A
    /// box is picked by volume, a point uniformly in it, and the point is kept only when it lies
    /// in neither halfspace: the kept points are uniform on the undecided rest `R`, and an
    /// exact Clopper–Pearson interval `[pl, pu]` (at `confidence`) covers the unsafe fraction
    /// `p` of `R`. Then, with `V` the open volume and `uf` the volume of boxes proven wholly
    /// unsafe, the violation is `uf + cu + p (V − cs − cu)` (`cs`, `cu` summed over the open
    /// boxes), and its extremes over `p ∈ [pl, pu]` and the two-sided bounds of `cs`, `cu` give
    /// the interval — which holds whenever `[pl, pu]` covers `p`, so with probability ≥
    /// `confidence`. When the certified volumes are known too loosely for this to pay (decided
    /// before sampling, from the volume bounds alone), the open boxes are sampled whole
    /// instead. It is intersected with the sound bounds. Boxes are bounded again (the
    /// same way, so with the same halfspaces) only where a sample lands. Without linear bounds
    /// (the interval method) the halfspaces are empty and this is plain sampling of the open
    /// boxes.
    fn probabilistic(
        &self,
        run: &bab::RunResult,
        confidence: f64,
        opts: &Options,
        deadline: std::time::Instant,
    ) -> Probabilistic {
        use rayon::prelude::*;
        // fold from +0.0: an empty float `sum()` is -0.0, which would print as such.
        let open_vol = run.open.iter().fold(0.0, |acc, n| acc + n.vol);
        let (mut cs_lo, mut cs_hi, mut cu_lo, mut cu_hi) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for n in &run.open {
            cs_lo += n.vol * n.hybrid[0];
            cs_hi += n.vol * n.hybrid[1];
            cu_lo += n.vol * n.hybrid[2];
            cu_hi += n.vol * n.hybrid[3];
        }
        // Summation rounding, charged outward.
        let e = 4.0 * f64::EPSILON * (run.open.len() as f64 + 2.0) * open_vol;
        let (cs_lo, cs_hi) = ((cs_lo - e).max(0.0), (cs_hi + e).min(open_vol));
        let (cu_lo, cu_hi) = ((cu_lo - e).max(0.0), (cu_hi + e).min(open_vol));
        // Sampling only the undecided parts narrows the sampled term by about the certified
        // volume times the interval's width, and widens the result by the uncertainty of the
        // certified volumes (the volume closed form is conservative in many dimensions). The
        // choice is made before any sample is drawn — from the volume bounds and the width of
        // a worst-case (p = 1/2) interval — so the coverage stays what `confidence` says.
        let width = {
            let n = opts.prob_samples.max(1);
            // `Options::check` has validated the confidence; the vacuous interval otherwise.
            let (a, b) = vigil_spec::clopper_pearson(n / 2, n, confidence).unwrap_or((0.0, 1.0));
            b - a
        };
        let parts = opts.method == Method::Linear
            && (cs_hi - cs_lo) + (cu_hi - cu_lo) < width * (cs_lo + cu_lo);
        let (cs_lo, cs_hi, cu_lo, cu_hi) =
            if parts { (cs_lo, cs_hi, cu_lo, cu_hi) } else { (0.0, 0.0, 0.0, 0.0) };
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(opts.seed ^ 0x5EED_CAFE_F00D_D00D);
        let (mut k, mut n, mut drawn) = (0u64, 0u64, 0u64);
        if !run.open.is_empty() && open_vol > 0.0 {
            let mut cum = Vec::with_capacity(run.open.len());
            let mut acc = 0.0;
            for node in &run.open {
                acc += node.vol;
                cum.push(acc);
            }
            let f = self.free_dims();
            let linear = parts && f > 0;
            let mut certs: std::collections::HashMap<usize, OpenCertificate> = Default::default();
            // Draw in batches; give up on a region too small to hit (at most 64× the samples).
            let max_draws = opts.prob_samples.saturating_mul(64);
            // Stopping at the deadline depends on time, not on what the samples showed, so the
            // interval of the samples drawn keeps its coverage (it is only wider).
            while n < opts.prob_samples && drawn < max_draws && std::time::Instant::now() < deadline
            {
                let want = (opts.prob_samples - n).clamp(256, 4096).min(max_draws - drawn);
                let batch: Vec<(usize, Vec<f64>)> = (0..want)
                    .map(|_| {
                        let pick = uniform01(&mut rng) * acc;
                        let idx = cum.partition_point(|&c| c <= pick).min(run.open.len() - 1);
                        let node = &run.open[idx];
                        let x = (0..f)
                            .map(|i| node.lo[i] + (node.hi[i] - node.lo[i]) * uniform01(&mut rng))
                            .collect();
                        (idx, x)
                    })
                    .collect();
                drawn += want;
                if linear {
                    let mut fresh: Vec<usize> =
                        batch.iter().map(|b| b.0).filter(|i| !certs.contains_key(i)).collect();
                    fresh.sort_unstable();
                    fresh.dedup();
                    // Bounding a box again can take tens of milliseconds: none is
                    // started after the deadline, and a batch that misses one is dropped
                    // whole — a choice made by the clock, not by what the samples showed.
                    let made: Vec<Option<(usize, OpenCertificate)>> = fresh
                        .par_iter()
                        .map(|&i| {
                            (std::time::Instant::now() < deadline)
                                .then(|| (i, self.open_certificate(&run.open[i], opts)))
                        })
                        .collect();
                    if made.iter().any(Option::is_none) {
                        drawn -= want;
                        break;
                    }
                    certs.extend(made.into_iter().flatten());
                }
                for (j, (idx, x)) in batch.iter().enumerate() {
                    if n >= opts.prob_samples {
                        break;
                    }
                    // A forward pass of a wide network is not free either: the clock is read
                    // every 64 samples (the points not looked at are not counted as drawn).
                    if j % 64 == 63 && std::time::Instant::now() >= deadline {
                        drawn -= (batch.len() - j) as u64;
                        break;
                    }
                    if let Some((hs, ctr, rad)) = certs.get(idx) {
                        let at = |fun: &[f64]| {
                            let mut v = fun[f];
                            for i in 0..f {
                                v += fun[i] * (x[i] - ctr[i]) / rad[i];
                            }
                            v
                        };
                        if hs.g.as_deref().is_some_and(|g| at(g) > 0.0)
                            || hs.h.as_deref().is_some_and(|h| at(h) < 0.0)
                        {
                            continue; // certified: not in the undecided part
                        }
                    }
                    if self.phi(x) <= 0.0 {
                        k += 1;
                    }
                    n += 1;
                }
            }
        }
        let (pl, pu) = vigil_spec::clopper_pearson(k, n, confidence).unwrap_or((0.0, 1.0));
        // truth = uf + cu + p (V − cs − cu): linear in each of p, cs, cu, so its extremes are
        // at corners.
        let uf = run.unsafe_full;
        let t = |p: f64, cs: f64, cu: f64| uf + cu + p * (open_vol - cs - cu);
        let corners = [
            t(pl, cs_hi, cu_lo),
            t(pu, cs_hi, cu_lo),
            t(pl, cs_lo, cu_hi),
            t(pu, cs_lo, cu_hi),
            t(pl, cs_lo, cu_lo),
            t(pu, cs_hi, cu_hi),
            t(pl, cs_hi, cu_hi),
            t(pu, cs_lo, cu_lo),
        ];
        let pl = corners.iter().cloned().fold(f64::INFINITY, f64::min);
        let pu = corners.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        // Intersected with the sound bounds, which always hold; when the two do not meet, the
        // sampled interval has missed and the sound one is the answer.
        let (mut lo, mut hi) = (pl.max(run.lower), pu.min(run.upper));
        if lo > hi {
            (lo, hi) = (run.lower, run.upper);
        }
        Probabilistic {
            lower: lo,
            upper: hi,
            confidence,
            samples: n,
            unsafe_samples: k,
            undecided_volume: (open_vol - 0.5 * (cs_lo + cs_hi) - 0.5 * (cu_lo + cu_hi)).max(0.0),
            open_volume: open_vol,
            draws: drawn,
        }
    }

    /// An open box bounded again the way the search bounded it.
    fn open_certificate(&self, node: &bab::Node, opts: &Options) -> OpenCertificate {
        let mut s = bounds::Scratch::default();
        let mut rb = bounds::RowBounds::default();
        // Exactly as `bab::Problem::evaluate` bounded it.
        s.centre = opts.alpha_centre && node.alpha > 0;
        self.bound_box(&node.lo, &node.hi, opts.method, node.alpha as usize, &mut s, &mut rb);
        let hs = self.halfspaces(node.lo.len(), &rb);
        debug_assert_eq!(hs.vols, node.hybrid, "bounding a box again gave other bounds");
        let (ctr, rad) = bounds::cube(&node.lo, &node.hi);
        (hs, ctr, rad)
    }
}

/// Measurements behind design decisions (BENCHMARKS.md), run by hand:
/// `cargo test --release -p vigil-verify --lib measure -- --ignored --nocapture`.
#[cfg(test)]
mod measurements {
    use super::*;
    use crate::bounds::{RowBounds, Scratch};

    fn load(model: &str, prop: &str) -> Problem {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let net = vigil_nn::load(&root.join(model)).unwrap();
        let props =
            vigil_spec::load_properties_for(&root.join(prop), net.inputs(), net.outputs()).unwrap();
        Problem::new(&net, &props[0]).unwrap()
    }

    /// Would a child gain from its parent's pre-activation bounds (intersected with its own)?
    /// Counts the bounds where the parent's is tighter and the unstable units left after the
    /// intersection, for random boxes at several widths and one random bisection each.
    #[test]
    #[ignore]
    fn measure_parent_bound_reuse() {
        for (model, prop) in [
            ("examples/nav-policy.safetensors", "examples/properties/p_right.vnnlib"),
            ("data/nav/random-13-64-64-6.onnx", "data/nav/p_forward.vnnlib"),
        ] {
            let p = load(model, prop);
            let (lo, hi) = p.root_box();
            let f = lo.len();
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
            for scale in [1.0, 0.5, 0.25, 0.125] {
                let (mut tighter, mut total, mut unst_child, mut unst_inter) = (0, 0, 0, 0);
                for _ in 0..100 {
                    let (mut a, mut b) = (vec![0.0; f], vec![0.0; f]);
                    for i in 0..f {
                        let w = (hi[i] - lo[i]) * scale;
                        let l = lo[i] + (hi[i] - lo[i] - w) * uniform01(&mut rng);
                        a[i] = l;
                        b[i] = l + w;
                    }
                    let mut s = Scratch::default();
                    let mut rb = RowBounds::default();
                    p.bound_box(&a, &b, Method::Linear, 0, &mut s, &mut rb);
                    let (plo, phi) = (s.pre_lo.clone(), s.pre_hi.clone());
                    let d = (uniform01(&mut rng) * f as f64) as usize;
                    let mid = 0.5 * (a[d] + b[d]);
                    let mut b2 = b.clone();
                    b2[d] = mid;
                    p.bound_box(&a, &b2, Method::Linear, 0, &mut s, &mut rb);
                    for k in 0..plo.len() {
                        for j in 0..plo[k].len() {
                            total += 1;
                            let (cl, ch) = (s.pre_lo[k][j], s.pre_hi[k][j]);
                            if plo[k][j] > cl || phi[k][j] < ch {
                                tighter += 1;
                            }
                            if cl < 0.0 && ch > 0.0 {
                                unst_child += 1;
                                if plo[k][j].max(cl) < 0.0 && phi[k][j].min(ch) > 0.0 {
                                    unst_inter += 1;
                                }
                            }
                        }
                    }
                }
                println!(
                    "{prop} scale {scale}: parent tighter on {tighter}/{total} bounds; unstable in child {unst_child}, after intersection {unst_inter}"
                );
            }
        }
    }
}
