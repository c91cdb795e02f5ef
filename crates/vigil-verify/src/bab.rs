//! Branch and bound over input boxes: the anytime driver behind [`crate::verify`].
//!
//! Boxes wait in a priority queue ordered by their *undecided volume* (box volume times the
//! fraction not yet certified), so the violation bounds tighten fastest. Each round pops a fixed
//! number of boxes, bisects each along a chosen dimension, bounds the children in parallel
//! (rayon) and pushes back the undecided ones. The round size does not depend on the number of
//! threads and ties are broken by creation order, so a run with a box budget is deterministic.

use crate::attack::Counterexample;
use crate::bounds::{RowBounds, Scratch};
use crate::classify::{Evaluated, Outcome, Splits};
use crate::polytope::{Kind, Mass};
use crate::problem::Problem;
use crate::{Options, Stop, Verdict};
use rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;
use std::borrow::Cow;
use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::time::Instant;
use vigil_nn::rng::uniform01;

/// A box of the partition (free dimensions only).
#[derive(Clone, Debug)]
pub(crate) struct Node {
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    /// Fraction of the root volume.
    pub vol: f64,
    /// Certified-safe and certified-unsafe fractions of this box.
    pub safe: f64,
    pub unsafe_: f64,
    /// Dimensions to bisect along, best first (the first is used unless several are tried,
    /// [`crate::Options::split_candidates`]).
    pub split: Splits,
    pub seq: u64,
    /// Queue key: undecided volume, or (VNN-COMP mode) minus the lowest unsafety seen at the
    /// box's probe points, so that the search heads for counterexamples.
    pub key: f64,
    /// Slope rounds the box was bounded with (to bound it again exactly the same way).
    pub alpha: u8,
    /// With [`crate::Options::confidence`]: bounds on the volume fractions of the box's two
    /// hybrid halfspaces ([`Problem::halfspaces`]): `[safe lo, safe hi, unsafe lo, unsafe hi]`.
    pub hybrid: [f64; 4],
    /// Upper bound on the fraction of the box inside the input polytope (1 for a plain box).
    pub p_hi: f64,
}

impl Node {
    /// The fraction of the box its certificates leave undecided.
    pub(crate) fn undecided_fraction(&self) -> f64 {
        (1.0 - self.safe - self.unsafe_).max(0.0)
    }

    /// The volume-phase queue key: the undecided volume, times `(c + w) / (1 + w)` for the
    /// certified fraction `c` when a weight `w` is given (favouring boxes partly certified).
    fn priority(&self, w: Option<f64>) -> f64 {
        let u = self.undecided_fraction();
        match w {
            None => self.vol * u,
            Some(w) => self.vol * u * ((1.0 - u) + w) / (1.0 + w),
        }
    }
}

struct Queued(Node);

impl PartialEq for Queued {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Queued {}
impl PartialOrd for Queued {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Queued {
    fn cmp(&self, other: &Self) -> Ordering {
        self.0
            .key
            .total_cmp(&other.0.key)
            // Older boxes first among equals.
            .then_with(|| other.0.seq.cmp(&self.0.seq))
    }
}

/// The state a run ends in.
pub(crate) struct RunResult {
    pub cex: Option<Counterexample>,
    /// Sound bounds on the violating fraction.
    pub lower: f64,
    pub upper: f64,
    /// Every leaf proven safe (the queue emptied with nothing unsafe).
    pub proven_safe: bool,
    pub boxes: u64,
    pub seconds: f64,
    /// Seconds to the verdict (`None` while unknown).
    pub verdict_seconds: Option<f64>,
    pub stop: Stop,
    /// Leaves still undecided, with their volumes; for the probabilistic estimate.
    pub open: Vec<Node>,
    /// Volume of the leaves proven entirely unsafe.
    pub unsafe_full: f64,
    pub safe_boxes: u64,
    pub unsafe_boxes: u64,
    pub checkpoints: Vec<Checkpoint>,
}

/// A child box to bound: its lower and upper corners (free dimensions).
type Child = (Vec<f64>, Vec<f64>);

/// What a call of [`Search::run`] works towards.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Goal {
    /// Stop as soon as the verdict is known.
    Verdict,
    /// The verdict first, then the violation volume until the gap target (or the budget).
    Gap,
}

/// A gap-against-time sample (see [`crate::Options::checkpoints`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Checkpoint {
    /// Seconds of this property's run.
    pub seconds: f64,
    /// The sound violation bounds then.
    pub lower: f64,
    /// See `lower`.
    pub upper: f64,
    /// Boxes bounded by then.
    pub boxes: u64,
}

/// The partition's running totals: the certified volumes, the polytope's volume bounds, a bound
/// on the rounding they have accumulated, and the decided-box counters. Volumes are relative
/// to the root box over the free dimensions.
#[derive(Default)]
struct Ledger {
    /// Certified-safe and certified-unsafe volume (inside the input polytope).
    safe: f64,
    unsafe_: f64,
    /// With input constraints: the other sums of the polytope's volume bounds
    /// (`crate::polytope`).
    mass: Mass,
    /// Bounds the accumulated rounding of every sum.
    err: f64,
    /// Volume of the boxes proven entirely unsafe and inside the polytope.
    unsafe_full: f64,
    safe_boxes: u64,
    unsafe_boxes: u64,
}

impl Ledger {
    /// Counts a box of volume `vol` by what bounding it found; `inside` and `frac` say whether it
    /// lies wholly inside the input polytope and bound the fraction of it that does.
    fn count(&mut self, outcome: &Outcome, vol: f64, inside: bool, (p_lo, p_hi): (f64, f64)) {
        let in_polytope = if inside { vol } else { vol * p_lo };
        match *outcome {
            Outcome::Empty => {}
            Outcome::Safe => {
                self.mass.add(1.0, vol, p_hi, Kind::Safe);
                self.safe += in_polytope;
                self.safe_boxes += 1;
            }
            Outcome::Unsafe => {
                self.mass.add(1.0, vol, p_hi, Kind::Unsafe);
                self.unsafe_ += in_polytope;
                if inside {
                    self.unsafe_full += vol;
                }
                self.unsafe_boxes += 1;
            }
            Outcome::Undecided { safe, unsafe_, .. } => {
                self.mass.add(1.0, vol, p_hi, Kind::Open { safe, unsafe_ });
                self.safe += vol * safe;
                self.unsafe_ += vol * unsafe_;
            }
        }
    }

    /// Takes an open box out (it is about to be replaced by its children), with the rounding
    /// of the subtraction.
    fn remove_open(&mut self, n: &Node, polytope: bool, eps: f64) {
        self.safe -= n.vol * n.safe;
        self.unsafe_ -= n.vol * n.unsafe_;
        self.err += 2.0 * eps * (self.safe.abs() + self.unsafe_.abs() + 2.0 * n.vol);
        if polytope {
            let kind = Kind::Open { safe: n.safe, unsafe_: n.unsafe_ };
            self.mass.add(-1.0, n.vol, n.p_hi, kind);
            self.charge_mass(eps);
        }
    }

    /// The rounding of the last update of the polytope's sums.
    fn charge_mass(&mut self, eps: f64) {
        self.err += 2.0 * eps * self.mass.magnitude();
    }

    /// The rounding of the last update of the certified sums.
    fn charge_sums(&mut self, eps: f64) {
        self.err += 2.0 * eps * (self.safe.abs() + self.unsafe_.abs());
    }

    /// Sound bounds on the violating fraction (of the polytope's volume with `polytope`).
    fn bounds(&self, polytope: bool) -> (f64, f64) {
        if polytope {
            self.mass.bounds(self.unsafe_, self.safe, self.err)
        } else {
            (self.unsafe_ - self.err, 1.0 - self.safe + self.err)
        }
    }
}

/// A branch-and-bound run that can be paused and resumed (one instance's boxes are first all
/// decided, then refined for volume). It works in two phases:
///
/// 1. **verdict**: the fastest way to a verdict known to vigil — boxes in counterexample-seeking
///    order (lowest unsafety seen at their probe points first), bounded with
///    [`crate::Options::decision_alpha_iters`] rounds of slope optimisation, probes and gradient
///    descents for counterexamples;
/// 2. **volume** (once a counterexample is found): the same partition, re-ordered by undecided
///    volume and bounded with [`crate::Options::alpha_iters`] rounds, until the gap target.
///
/// An `unsat` verdict proves the whole box safe, so it ends both phases at once. The certified
/// fractions of every box are sound whichever phase bounded it, so phase 2 keeps them all.
pub(crate) struct Search<'a> {
    p: Cow<'a, Problem>,
    opts: Options,
    rng: Xoshiro256PlusPlus,
    heap: BinaryHeap<Queued>,
    /// Boxes that cannot be split (a point, or at the limit of f64): open for good.
    stuck: Vec<Node>,
    seq: u64,
    ledger: Ledger,
    boxes: u64,
    rounds: u64,
    best_lower: f64,
    best_upper: f64,
    cex: Option<Counterexample>,
    /// Phase 1 (true) or 2.
    deciding: bool,
    /// Seconds spent in this search over all calls of `run`, before the current one.
    spent: f64,
    verdict_seconds: Option<f64>,
    announced: bool,
    stop: Stop,
    checkpoints: Vec<Checkpoint>,
    next_checkpoint: usize,
}

impl<'a> Search<'a> {
    /// Starts a run: the initial counterexample search and the root box's bounds. The
    /// search stops at `deadline` (the root is bounded whatever the time: it is the bounds
    /// reported).
    pub(crate) fn new(problem: Cow<'a, Problem>, opts: &Options, deadline: Instant) -> Search<'a> {
        let start = Instant::now();
        let p: &Problem = &problem;
        let f = p.free_dims();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(opts.seed);
        let mut s = Scratch::default();
        let mut rb = RowBounds::default();
        // The root tightened to the input polytope (the root itself for a plain box).
        let alpha = opts.decision_alpha_iters.min(255);
        let ev = p.evaluate_child(&p.root_lo, &p.root_hi, opts, alpha, false, &mut s, &mut rb);
        let (root_lo, root_hi, inside, root) = (ev.lo, ev.hi, ev.inside, ev.outcome);
        let (p_lo, p_hi) = ev.frac;
        let vol = if p.constraints.is_empty() { 1.0 } else { p.rel_volume(&root_lo, &root_hi) };
        // A point box: its one forward pass decides everything the bounds do not.
        let mut cex = None;
        if (opts.attack_samples > 0 || f == 0) && !matches!(root, Outcome::Empty) {
            cex = p.search(
                &root_lo,
                &root_hi,
                if f == 0 { 0 } else { opts.attack_samples },
                opts.attack_starts,
                opts.pgd_steps,
                &mut rng,
                deadline,
            );
        }
        if matches!(root, Outcome::Unsafe) && cex.is_none() {
            let c: Vec<f64> = (0..f).map(|i| 0.5 * (root_lo[i] + root_hi[i])).collect();
            cex = p.constraints.inside(&c, &root_lo, &root_hi).and_then(|c| p.confirm(&c));
        }
        let weight = p.weight(opts);
        let mut search = Search {
            p: problem,
            opts: opts.clone(),
            rng,
            heap: BinaryHeap::new(),
            stuck: Vec::new(),
            seq: 1,
            ledger: Ledger::default(),
            boxes: 1,
            rounds: 0,
            best_lower: 0.0,
            best_upper: 1.0,
            cex: None,
            deciding: true,
            spent: 0.0,
            verdict_seconds: None,
            announced: false,
            stop: Stop::QueueEmpty,
            checkpoints: Vec::new(),
            next_checkpoint: 0,
        };
        search.ledger.count(&root, vol, inside, (p_lo, p_hi));
        match root {
            Outcome::Empty | Outcome::Safe | Outcome::Unsafe => {}
            Outcome::Undecided { safe, unsafe_, split, hybrid } => {
                let mut node = Node {
                    lo: root_lo,
                    hi: root_hi,
                    vol,
                    safe,
                    unsafe_,
                    split,
                    seq: 0,
                    key: 0.0,
                    alpha: alpha as u8,
                    hybrid,
                    p_hi,
                };
                node.key = if cex.is_some() { node.priority(weight) } else { 0.0 };
                if f > 0 {
                    search.heap.push(Queued(node));
                } else {
                    search.stuck.push(node);
                }
            }
        }
        search.spent = start.elapsed().as_secs_f64();
        if cex.is_some() {
            search.cex = cex;
            search.deciding = false;
            search.verdict_seconds = Some(search.spent);
        }
        search
    }

    /// The verdict so far.
    pub(crate) fn verdict(&self) -> Verdict {
        if self.cex.is_some() {
            Verdict::Sat
        } else if self.proven_safe() {
            Verdict::Unsat
        } else {
            Verdict::Unknown
        }
    }

    fn proven_safe(&self) -> bool {
        self.heap.is_empty() && self.stuck.is_empty() && self.ledger.unsafe_boxes == 0
    }

    pub(crate) fn counterexample(&self) -> Option<&Counterexample> {
        self.cex.as_ref()
    }

    /// Sound bounds on the violation so far: for a polytope, the violating fraction of its
    /// volume (`crate::polytope`).
    fn bounds(&mut self) -> (f64, f64) {
        let (lower, upper) = self.ledger.bounds(!self.p.constraints.is_empty());
        let (lower, upper) = (lower.clamp(0.0, 1.0), upper.clamp(0.0, 1.0));
        self.best_lower = self.best_lower.max(lower);
        self.best_upper = self.best_upper.min(upper);
        if self.proven_safe() {
            (0.0, 0.0)
        } else {
            (self.best_lower, self.best_upper)
        }
    }

    /// Samples the bounds at every checkpoint time passed.
    fn record_checkpoints(&mut self, now: f64) {
        while self.next_checkpoint < self.opts.checkpoints.len()
            && now >= self.opts.checkpoints[self.next_checkpoint]
        {
            let (lower, upper) = self.bounds();
            self.checkpoints.push(Checkpoint { seconds: now, lower, upper, boxes: self.boxes });
            self.next_checkpoint += 1;
        }
    }

    /// Phase 1 → 2: the boxes are re-ordered by undecided volume.
    fn enter_volume_phase(&mut self) {
        self.deciding = false;
        let w = self.p.weight(&self.opts);
        let nodes: Vec<Queued> = std::mem::take(&mut self.heap)
            .into_iter()
            .map(|Queued(mut n)| {
                n.key = n.priority(w);
                Queued(n)
            })
            .collect();
        self.heap = BinaryHeap::from(nodes);
    }

    /// Runs for at most `budget` seconds towards `goal`; `on_verdict` is called once, as soon
    /// as the verdict is known (with the seconds this search has run up to then). Returns why
    /// it stopped.
    pub(crate) fn run(
        &mut self,
        goal: Goal,
        budget: f64,
        on_verdict: &mut dyn FnMut(Verdict, f64, Option<&Counterexample>),
    ) -> Stop {
        let start = Instant::now();
        let f = self.p.free_dims();
        let eps = f64::EPSILON;
        let opts = self.opts.clone();
        let stop;
        loop {
            let now = self.spent + start.elapsed().as_secs_f64();
            let (lower, upper) = self.bounds();
            self.record_checkpoints(now);
            let verdict = self.verdict();
            if verdict != Verdict::Unknown {
                if self.verdict_seconds.is_none() {
                    self.verdict_seconds = Some(now);
                }
                if !self.announced {
                    self.announced = true;
                    on_verdict(verdict, self.verdict_seconds.unwrap_or(now), self.cex.as_ref());
                }
                if self.deciding {
                    self.enter_volume_phase();
                }
            }
            if self.heap.is_empty() {
                stop = Stop::QueueEmpty;
                break;
            }
            let decided = verdict != Verdict::Unknown;
            if decided && (goal == Goal::Verdict || opts.stop_at_decision || opts.gap >= 1.0) {
                stop = Stop::Decided;
                break;
            }
            if upper - lower <= opts.gap && (decided || !opts.require_decision) {
                stop = Stop::GapReached;
                break;
            }
            if start.elapsed().as_secs_f64() >= budget {
                stop = Stop::Timeout;
                break;
            }
            if opts.max_boxes.is_some_and(|m| self.boxes >= m) {
                stop = Stop::BoxBudget;
                break;
            }
            if opts.max_queue > 0 && self.heap.len() >= opts.max_queue {
                stop = Stop::QueueLimit;
                break;
            }
            self.round(f, eps, &opts, start + std::time::Duration::from_secs_f64(budget.min(1e9)));
            if self.cex.is_some() && self.verdict_seconds.is_none() {
                self.verdict_seconds = Some(self.spent + start.elapsed().as_secs_f64());
            }
        }
        self.spent += start.elapsed().as_secs_f64();
        self.stop = stop;
        stop
    }

    /// One round: pop a batch, bisect, bound the children in parallel, push the open ones.
    ///
    /// No child is started after `deadline`: a round of 128 children of tens of milliseconds
    /// each lasts seconds, so the budget is checked before every child rather than
    /// only between rounds. A parent some of whose children were not bounded goes back to the
    /// queue whole (a counterexample its bounded children found is kept), so the partition,
    /// and every bound on it, stays what it was; the run then stops on its timeout. Without a
    /// deadline passing, rounds are what they were (a run with a box budget stays
    /// deterministic).
    fn round(&mut self, f: usize, eps: f64, opts: &Options, deadline: Instant) {
        let p: &Problem = &self.p;
        let alpha =
            if self.deciding { opts.decision_alpha_iters } else { opts.alpha_iters }.min(255);
        let mut parents = Vec::with_capacity(opts.batch);
        while parents.len() < opts.batch {
            match self.heap.pop() {
                Some(Queued(n)) => parents.push(n),
                None => break,
            }
        }
        // Candidate splits per parent: one in phase 1, up to `split_candidates` in phase 2
        // (the pair of children that certifies the most volume is kept).
        let tries = if self.deciding { 1 } else { opts.split_candidates.max(1) };
        let mut kids: Vec<Child> = Vec::with_capacity(2 * tries * parents.len());
        let mut offsets = Vec::with_capacity(parents.len() + 1);
        for n in &parents {
            offsets.push(kids.len());
            for &d in n.split.get(tries) {
                let d = d as usize;
                let mid = 0.5 * (n.lo[d] + n.hi[d]);
                let (mut a_hi, mut b_lo) = (n.hi.clone(), n.lo.clone());
                a_hi[d] = mid;
                b_lo[d] = mid;
                kids.push((n.lo.clone(), a_hi));
                kids.push((b_lo, n.hi.clone()));
            }
        }
        offsets.push(kids.len());
        let look = self.cex.is_none();
        let bounded: Vec<Option<Evaluated>> = kids
            .par_iter()
            .map_init(
                || (Scratch::default(), RowBounds::default()),
                |(s, rb), (lo, hi)| {
                    (Instant::now() < deadline)
                        .then(|| p.evaluate_child(lo, hi, opts, alpha, look, s, rb))
                },
            )
            .collect();
        self.boxes += bounded.iter().filter(|e| e.is_some()).count() as u64;
        // Parents with every child bounded go on; the others go back to the queue whole.
        let mut results: Vec<Evaluated> = Vec::with_capacity(bounded.len());
        if bounded.iter().all(Option::is_some) {
            results.extend(bounded.into_iter().flatten());
        } else {
            let mut bounded: Vec<Option<Evaluated>> = bounded;
            let (mut keep_parents, mut keep_kids, mut keep_offsets) =
                (Vec::new(), Vec::new(), Vec::new());
            let mut kids_iter = kids.into_iter();
            for (n, w) in parents.into_iter().zip(offsets.windows(2)) {
                let (a, b) = (w[0], w[1]);
                let these: Vec<Child> = kids_iter.by_ref().take(b - a).collect();
                if bounded[a..b].iter().all(Option::is_some) {
                    keep_offsets.push(results.len());
                    results.extend(bounded[a..b].iter_mut().map(|e| e.take().expect("bounded")));
                    keep_kids.extend(these);
                    keep_parents.push(n);
                } else {
                    for e in bounded[a..b].iter_mut().flatten() {
                        if self.cex.is_none() {
                            self.cex = e.cex.take();
                        }
                    }
                    self.heap.push(Queued(n));
                }
            }
            keep_offsets.push(results.len());
            (parents, kids, offsets) = (keep_parents, keep_kids, keep_offsets);
        }
        if tries > 1 {
            let certified = |e: &Evaluated| match e.outcome {
                Outcome::Safe | Outcome::Unsafe | Outcome::Empty => 1.0,
                Outcome::Undecided { safe, unsafe_, .. } => safe + unsafe_,
            };
            let mut keep_kids = Vec::with_capacity(2 * parents.len());
            let mut keep_results = Vec::with_capacity(2 * parents.len());
            let mut all: Vec<Option<(Child, Evaluated)>> =
                kids.into_iter().zip(results).map(Some).collect();
            for w in offsets.windows(2) {
                let (a, b) = (w[0], w[1]);
                let mut best = (a, f64::NEG_INFINITY, f64::NEG_INFINITY);
                for j in (a..b).step_by(2) {
                    let (e0, e1) = (&all[j].as_ref().unwrap().1, &all[j + 1].as_ref().unwrap().1);
                    let c = certified(e0) + certified(e1);
                    let m = e0.margin + e1.margin;
                    if c > best.1 + 1e-12 || (c >= best.1 - 1e-12 && m > best.2) {
                        best = (j, c, m);
                    }
                }
                // A counterexample seen in any candidate is kept.
                let mut cex = None;
                for j in a..b {
                    if j != best.0 && j != best.0 + 1 {
                        if let Some(c) = all[j].as_mut().unwrap().1.cex.take() {
                            cex.get_or_insert(c);
                        }
                    }
                }
                for j in [best.0, best.0 + 1] {
                    let (kid, mut ev) = all[j].take().unwrap();
                    if ev.cex.is_none() {
                        ev.cex = cex.take();
                    }
                    keep_kids.push(kid);
                    keep_results.push(ev);
                }
            }
            kids = keep_kids;
            results = keep_results;
        }
        let polytope = !p.constraints.is_empty();
        for n in &parents {
            self.ledger.remove_open(n, polytope, eps);
        }
        drop(kids);
        for ev in results {
            if self.cex.is_none() {
                self.cex = ev.cex;
            }
            let (lo, hi, inside) = (ev.lo, ev.hi, ev.inside);
            let (p_lo, p_hi) = ev.frac;
            let vol = p.rel_volume(&lo, &hi);
            // Volume rounding: one relative error per factor.
            self.ledger.err += (2.0 * f as f64 + 4.0) * eps * vol;
            self.ledger.count(&ev.outcome, vol, inside, (p_lo, p_hi));
            if polytope && !matches!(ev.outcome, Outcome::Empty) {
                self.ledger.charge_mass(eps);
            }
            match ev.outcome {
                Outcome::Empty | Outcome::Safe | Outcome::Unsafe => {}
                Outcome::Undecided { safe, unsafe_, split, hybrid } => {
                    let d = split.first();
                    let mid = 0.5 * (lo[d] + hi[d]);
                    let seq = self.seq;
                    let mut node = Node {
                        lo,
                        hi,
                        vol,
                        safe,
                        unsafe_,
                        split,
                        seq,
                        key: 0.0,
                        alpha: alpha as u8,
                        hybrid,
                        p_hi,
                    };
                    node.key = if self.deciding { -ev.hint } else { node.priority(p.weight(opts)) };
                    if node.lo[d] < mid && mid < node.hi[d] {
                        self.heap.push(Queued(node));
                    } else {
                        // At the limit of f64: it stays open (and counted) for good.
                        self.stuck.push(node);
                    }
                    self.seq += 1;
                }
            }
            self.ledger.charge_sums(eps);
        }
        self.rounds += 1;
        // Every so often, descend from the four most promising open boxes (popped in queue
        // order and pushed back: a binary heap's array order is not its order).
        if self.cex.is_none() && opts.pgd_steps > 0 && self.rounds.is_multiple_of(16) {
            let best: Vec<Queued> = std::iter::from_fn(|| self.heap.pop()).take(4).collect();
            let tops: Vec<(Vec<f64>, Vec<f64>)> =
                best.iter().map(|q| (q.0.lo.clone(), q.0.hi.clone())).collect();
            self.heap.extend(best);
            for (lo, hi) in tops {
                if Instant::now() >= deadline {
                    break;
                }
                let startp: Vec<f64> =
                    (0..f).map(|i| lo[i] + (hi[i] - lo[i]) * uniform01(&mut self.rng)).collect();
                let (x, phi) = p.pgd(&lo, &hi, &startp, opts.pgd_steps);
                if phi <= 0.0 {
                    if let Some(c) = p.confirm(&x) {
                        self.cex = Some(c);
                        break;
                    }
                }
            }
        }
    }

    /// Ends the run.
    pub(crate) fn finish(mut self) -> (RunResult, Cow<'a, Problem>) {
        let now = self.spent;
        self.record_checkpoints(now);
        let (lower, upper) = self.bounds();
        // A run that ended on its gap target or an empty queue stays where it is: the later
        // checkpoints hold its final bounds. (A run cut short by its budget has no later ones.)
        if matches!(self.stop, Stop::GapReached | Stop::QueueEmpty) {
            while self.next_checkpoint < self.opts.checkpoints.len() {
                let at = self.opts.checkpoints[self.next_checkpoint];
                self.checkpoints.push(Checkpoint { seconds: at, lower, upper, boxes: self.boxes });
                self.next_checkpoint += 1;
            }
        }
        let proven_safe = self.proven_safe();
        debug_assert!(
            !(proven_safe && self.cex.is_some()),
            "a counterexample inside a proven-safe box"
        );
        let mut open: Vec<Node> = self.heap.into_iter().map(|q| q.0).collect();
        open.extend(self.stuck);
        let run = RunResult {
            cex: self.cex,
            lower,
            upper,
            proven_safe,
            boxes: self.boxes,
            seconds: self.spent,
            verdict_seconds: if proven_safe || self.verdict_seconds.is_some() {
                Some(self.verdict_seconds.unwrap_or(self.spent))
            } else {
                None
            },
            stop: self.stop,
            open,
            unsafe_full: self.ledger.unsafe_full,
            safe_boxes: self.ledger.safe_boxes,
            unsafe_boxes: self.ledger.unsafe_boxes,
            checkpoints: self.checkpoints,
        };
        (run, self.p)
    }
}
