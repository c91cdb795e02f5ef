//! ProVe's violation rate, reimplemented: the baseline of the paper's Table 1 ("formal
//! violation" by ProVe, Marchesini et al., AAMAS 2023, after Corsi et al., UAI 2021).
//!
//! The reference is the Python of `d-corsi/NetworkVerifier`: `netver/backend/ProVe.py` (the
//! iterative refinement: areas, `_split`, `_chose_node`, `_update_unchecked_area`,
//! `time_out_cycle`, `time_out_checked`, `semi_formal`), `netver/backend/CompelteProve.py`
//! (*sic*; the class `CompleteProVe(ProVe)`, which is what returns a `violation_rate`: plain
//! `ProVe.verify` stops at the first counterexample and reports no rate),
//! `netver/utils/propagation_utilities.py` (the bounds), `netver/utils/dual_net_gen.py` and
//! `netver/main.py` (how a "decision" property becomes a network whose outputs are checked).
//! What follows is a reading of that code, reimplemented here; nothing is copied.
//!
//! # What ProVe does
//!
//! * **Areas and levels.** The input box is the one area of level 0. Each cycle evaluates
//!   every area of the current level at once, keeps only the *unknown* ones, and bisects
//!   every one of them on the same input, so that level `d` holds areas of volume `2^-d` of
//!   the box (a binary tree, of which only the unknown frontier is ever stored).
//! * **Split rule** (`_chose_node`): the widths `hi − lo` of the **first** unknown area are
//!   compared and the first input of largest width is cut (ties go to the lowest index);
//!   every area of the level is then cut on that input at `0.5·lo + 0.5·hi` (the split
//!   matrix's dot product), each parent giving its lower half, then its upper half.
//! * **Bounds** (`multi_area_propagation_cpu`/`_gpu`): naive interval arithmetic, layer by
//!   layer — `l' = W⁺l + W⁻u + b`, `u' = W⁺u + W⁻l + b`, then the (monotone) activation applied
//!   to both ends. No symbolic intervals, no linear relaxation.
//! * **Property** (`NetVer._create_net_decision`): "action `A` is never the arg-max" becomes
//!   one more linear layer appended to the network, with outputs `o_i = y_i − y_A` (i ≠ A),
//!   checked in *reversed* mode: the area is **proved** (safe) when some `lower(o_i) > 0`. The
//!   *dual* network (`create_dual_net_positive`) appends `−I` again, and the area is
//!   **violated** when every `lower(−o_i) ≥ 0`, i.e. every `upper(o_i) ≤ 0` (A is an arg-max,
//!   ties included, everywhere in the area). Both layers are interval-propagated like any
//!   other, so `o_i` is bounded by `[l_i − u_A, u_i − l_A]` from the output intervals: the
//!   correlation between `y_i` and `y_A` is lost. Neither → unknown.
//! * **Violation rate** (`CompleteProVe.verify`): with `n_d` the violated areas of level `d`
//!   and `L` the number of cycles run, `rate = Σ_d n_d · 2^(L−1−d) / 2^(L−1) · 100` percent,
//!   i.e. `Σ_d n_d · 2^−d` of the box.
//! * **`unchecked_area`**: a percentage that starts at 100 and loses `100 / 2^d` per area of
//!   level `d` that is proved *or* violated.
//! * **`time_out_checked`** (percent, default 0): after a level, if unknown areas remain and
//!   `unchecked_area < time_out_checked`, ProVe stops and adds **all the remaining unknown
//!   areas to the violated count** of that level ("considering all the remaining domain as a
//!   violation").
//! * **`time_out_cycle`** (default 40): at most that many levels. When the cycles run out the
//!   Python falls through to the rate formula with the unknown areas of the last level simply
//!   dropped: they are counted **neither** as violation nor as safe (the check
//!   `if cycle >= self.time_out_cycle` that precedes it can never be true inside
//!   `for cycle in range(self.time_out_cycle)`, and a later version removed it). The rate ProVe
//!   reports after running out of cycles is thus the proven-violated volume alone, a lower
//!   bound. This module does the same ([`ProveStop::Cycles`]); the dropped volume is returned
//!   as [`ProveResult::unknown`] for a caller that wants the upper end.
//! * **`semi_formal`** (`multi_area_estimator`): instead of interval bounds, each area's
//!   output bounds are the minimum and maximum over a point cloud sampled uniformly in the
//!   area (`semi_formal_precision`, 100 points). The primal and the dual bounds are
//!   propagated separately, so each draws **its own cloud**: "proved" uses the minimum of
//!   `o_i` over one cloud, "violated" the maximum of `o_i` over another. An area can thus be
//!   both proved and violated (one cloud all safe, the other all unsafe); ProVe then counts
//!   it in both (it leaves the unknown set, its volume is subtracted twice from
//!   `unchecked_area`, and it adds to the violation rate), and so does this module
//!   ([`ProveResult::proven_safe`] + [`ProveResult::proven_unsafe`] may exceed 1 in that
//!   mode). Semi-formal bounds under-approximate: its verdicts are estimates, not proofs.
//!
//! # Where this module differs from the Python, and why
//!
//! * **Arithmetic.** f64 throughout, round to nearest, like the CPU path (`cpu_only=True`:
//!   numpy float64 bounds over the float32 Keras weights, widened exactly to f64 here). The
//!   default GPU path (`cuda_code.py`) is float32 with `pow(2.71828f, x)` for tanh and
//!   sigmoid; here tanh and sigmoid are `libm`'s ([`vigil_nn::Activation::apply_f64`]). Sums
//!   run in input order and the bias is added last (the CUDA kernel's order; numpy's
//!   pairwise sum may round differently in the last bit). Like ProVe, nothing is rounded
//!   outwards: the bounds are not sound against floating-point rounding (vigil's own
//!   verifier is).
//! * **Normalisation.** A vigil network may normalise its inputs, `x' = (x − mean) / std`
//!   (f32 constants). ProVe takes a Keras model of Dense layers only, so a normalisation
//!   would be folded into the first layer; here it is applied as its own interval step (a
//!   diagonal affine map, exact in interval arithmetic), which is the same bounds up to the
//!   rounding of the folded weights. The semi-formal mode runs the network itself
//!   ([`Network::forward_batch`], f32, normalisation included), as ProVe runs the Keras
//!   model.
//! * **Properties.** vigil's unsafe region is a disjunction of conjunctions of rows
//!   `c·y ≤ rhs`. Each conjunction is mapped as ProVe maps a decision property: its rows
//!   become the appended layer `o_j = c_j·y − rhs_j` (an arg-max row `y_j − y_A ≤ 0` gives
//!   exactly ProVe's `o_j = y_j − y_A`), proved when some `lower(o_j) > 0`, violated when every
//!   `upper(o_j) ≤ 0`. ProVe has no disjunctions (its "decision" forbids one action); for
//!   several conjunctions (e.g. `p_left`: arg-max in {hard left, left}) an area is proved when
//!   every conjunction is proved and violated when some conjunction is — one run over the
//!   union, which up to ties gives the sum of one ProVe run per action. The rows' `rhs` stay
//!   f64 (Keras would store the appended layer's bias in f32; for arg-max rows it is 0).
//! * **Inputs.** Only boxes: a property whose input set is cut by linear constraints (a
//!   polytope) is refused — ProVe splits boxes and has no notion of constraints.
//! * **Counterexamples.** Plain `ProVe.verify` first evaluates every area's midpoint and
//!   returns at the first unsafe one; `CompleteProVe`, which computes the rate, does not,
//!   and neither does this module.
//! * **Point clouds.** The Python draws `np.random.uniform(lo, hi, (precision, 2))`: the
//!   hard-coded 2 makes it fail for any network with other than 2 (or 1) inputs, and ProVe
//!   never passes `semi_formal_precision` on, so the cloud is always 100 points. Here the
//!   cloud has [`ProveMode::SemiFormal::points`] points of the network's input width, drawn
//!   from a seeded SplitMix64 stream (not numpy's global Mersenne Twister), primal cloud then
//!   dual cloud per area rather than per level: the same distribution, other draws.
//! * **Rounding** (`rounding=None` by default) is not offered.
//! * **Budgets ProVe does not have.** A wall-clock cap ([`ProveConfig::time_cap`], checked
//!   before every parent area) and a cap on the number of areas held
//!   ([`ProveConfig::max_areas`], checked before a level is split: a level whose children
//!   could exceed it is not split). ProVe would run its 40 cycles however long they take
//!   and hold `2^d` areas if it must; here either cap stops the run like `time_out_checked`
//!   does: every area not yet decided — the unknown ones kept so far and the ones not yet
//!   evaluated, at the current level — is **counted as violation** ([`ProveStop::TimeCap`],
//!   [`ProveStop::AreaCap`]). Only unknown areas are stored, as in ProVe, and children are
//!   made one parent at a time, so at most `1.5 × max_areas` areas of `2 × inputs` f64 are
//!   held (a level's unknown parents and their unknown children).
//! * **Cycles** must be 1 to [`MAX_CYCLES`]: with 0 the Python computes a rate from no level
//!   (or fails on an undefined `cycle`), and the exact integer weights of the rate formula
//!   are kept in a `u128`.

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::time::Instant;
use vigil_nn::{Network, Workspace};
use vigil_spec::Property;

/// ProVe's default `time_out_cycle`: at most 40 levels.
pub const CYCLES: usize = 40;

/// The size of ProVe's point clouds in semi-formal mode: `multi_area_estimator`'s default,
/// the only one it ever uses (ProVe does not pass `semi_formal_precision` on).
pub const SEMI_FORMAL_POINTS: usize = 100;

/// Most cycles (tree levels) a run may take; the rate's integer weights `2^(L−1−d)` fit a
/// `u128` with room to spare.
pub const MAX_CYCLES: usize = 120;

/// How an area's output bounds are obtained.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ProveMode {
    /// Interval arithmetic through every layer (ProVe's default): sound up to rounding.
    Formal,
    /// Minimum and maximum over `points` uniform points per area, one cloud for the primal
    /// bounds and another for the dual ones (ProVe's `semi_formal`, 100 points there).
    SemiFormal {
        /// Points per cloud.
        points: usize,
    },
}

/// ProVe's parameters, and the two budgets this module adds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProveConfig {
    /// Interval bounds or point clouds.
    pub mode: ProveMode,
    /// `time_out_cycle`: at most this many levels (ProVe's default 40).
    pub cycles: usize,
    /// `time_out_checked`, in percent of the box: stop, counting the rest as violation, once
    /// the volume neither proved nor violated falls below it (ProVe's default 0: never).
    pub time_out_checked: f64,
    /// Wall-clock seconds before the run stops, counting the rest as violation (not in
    /// ProVe); `f64::INFINITY` for none.
    pub time_cap: f64,
    /// Most areas held at once (not in ProVe); a level whose split could exceed it stops the
    /// run, counting the rest as violation.
    pub max_areas: usize,
    /// Seed of the point clouds (semi-formal mode only).
    pub seed: u64,
}

impl Default for ProveConfig {
    fn default() -> Self {
        ProveConfig {
            mode: ProveMode::Formal,
            cycles: CYCLES,
            time_out_checked: 0.0,
            time_cap: f64::INFINITY,
            max_areas: 1 << 18,
            seed: 0,
        }
    }
}

/// Why a run stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProveStop {
    /// Every area was proved or violated (ProVe's "completed").
    Complete,
    /// The cycles ran out with unknown areas left; those count neither way (as in ProVe).
    Cycles,
    /// `time_out_checked` fired: the unknown rest counts as violation (ProVe's
    /// "exploration_timeout").
    Checked,
    /// The wall-clock cap (not in ProVe): the rest counts as violation.
    TimeCap,
    /// The area cap (not in ProVe): the rest counts as violation.
    AreaCap,
}

impl std::fmt::Display for ProveStop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ProveStop::Complete => "completed",
            ProveStop::Cycles => "cycle limit",
            ProveStop::Checked => "time_out_checked",
            ProveStop::TimeCap => "time cap",
            ProveStop::AreaCap => "area cap",
        })
    }
}

/// What one level (cycle) of the tree did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ProveLevel {
    /// Areas evaluated at this level (each `2^-depth` of the box).
    pub areas: u64,
    /// Areas proved safe.
    pub safe: u64,
    /// Areas proved violated (before any rest counted as violation).
    pub violated: u64,
    /// Areas neither proved nor violated, plus those not evaluated when a cap stopped the
    /// level: what was split further, or left undecided at the stop.
    pub unknown: u64,
}

/// A run's result. Volumes are fractions of the input box (ProVe prints percentages).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProveResult {
    /// The violation rate with ProVe's accounting: the violated volume, plus the undecided
    /// rest when `time_out_checked` or a cap stopped the run, but not when the cycles ran out.
    pub violation: f64,
    /// Volume of the areas proved violated.
    pub proven_unsafe: f64,
    /// Volume of the areas proved safe.
    pub proven_safe: f64,
    /// Volume left undecided when the run stopped (counted in `violation` or not, see
    /// `stop`).
    pub unknown: f64,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Levels run (ProVe's cycles, the `L` of its rate formula).
    pub cycles: usize,
    /// Areas evaluated in all.
    pub areas: u64,
    /// Why the run stopped.
    pub stop: ProveStop,
    /// Per level, from the box (level 0) down.
    pub levels: Vec<ProveLevel>,
}

/// ProVe's violation rate of `property` on `net` (see the module documentation). Errors on a
/// property whose dimensions do not match the network, on a polytope input set, on
/// parameters out of range, and on a network output that is not finite in semi-formal mode.
pub fn prove(net: &Network, property: &Property, config: &ProveConfig) -> Result<ProveResult> {
    let started = Instant::now();
    property
        .check_dims(net.inputs(), net.outputs())
        .with_context(|| format!("ProVe on property `{}`", property.name))?;
    if !property.input.is_box() {
        bail!(
            "ProVe on property `{}`: its input set is a polytope (a box cut by {} linear \
             constraints); ProVe splits boxes only",
            property.name,
            property.input.constraints().len()
        );
    }
    check_config(config)?;

    let clauses: Vec<Vec<Row>> = property
        .unsafe_region
        .disjuncts()
        .iter()
        .map(|c| c.rows.iter().map(|r| Row { coeffs: r.coeffs.clone(), rhs: r.rhs }).collect())
        .collect();
    let mut judge = Judge::new(net, clauses, config.mode, config.seed);

    let n = net.inputs();
    let width = 2 * n; // an area: n lower bounds, then n upper bounds
    let bounds = property.input.bounds();
    let mut parents: Vec<f64> = bounds.lo().iter().chain(bounds.hi()).copied().collect();
    // The input every parent of the current level is cut on; none for level 0 (the box).
    let mut cut: Option<usize> = None;
    let mut levels: Vec<ProveLevel> = Vec::new();
    // ProVe's `unchecked_area`, in percent, updated as it updates it.
    let mut unchecked = 100.0f64;
    let mut areas_total = 0u64;
    let mut child = vec![0.0f64; width];
    let stop = 'run: loop {
        let depth = levels.len();
        let mut level = ProveLevel::default();
        let count = parents.len() / width;
        let halves = if cut.is_some() { 2 } else { 1 };
        // At most every child is unknown; the area cap bounds that.
        let mut unknown: Vec<f64> = Vec::new();
        unknown.try_reserve_exact(count * halves * width).map_err(|_| {
            anyhow::anyhow!("ProVe: no memory for {} areas of {n} inputs", count * halves)
        })?;
        for p in 0..count {
            if started.elapsed().as_secs_f64() >= config.time_cap {
                let left = ((count - p) * halves) as u64;
                level.unknown = (unknown.len() / width) as u64 + left;
                levels.push(level);
                break 'run ProveStop::TimeCap;
            }
            let parent = &parents[p * width..(p + 1) * width];
            for half in 0..halves {
                child.copy_from_slice(parent);
                if let Some(i) = cut {
                    let mid = 0.5 * parent[i] + 0.5 * parent[n + i];
                    if half == 0 {
                        child[n + i] = mid;
                    } else {
                        child[i] = mid;
                    }
                }
                let verdict = judge.area(&child[..n], &child[n..])?;
                level.areas += 1;
                level.safe += verdict.safe as u64;
                level.violated += verdict.violated as u64;
                if !verdict.safe && !verdict.violated {
                    unknown.extend_from_slice(&child);
                }
            }
        }
        areas_total += level.areas;
        level.unknown = (unknown.len() / width) as u64;
        // `_update_unchecked_area`: 100 / 2^depth per proved or violated area.
        unchecked -= 100.0 / 2f64.powi(depth as i32) * (level.safe + level.violated) as f64;
        levels.push(level);
        if unknown.is_empty() {
            break ProveStop::Complete;
        }
        if unchecked < config.time_out_checked {
            break ProveStop::Checked;
        }
        if levels.len() == config.cycles {
            break ProveStop::Cycles;
        }
        if unknown.len() / width > config.max_areas / 2 {
            break ProveStop::AreaCap;
        }
        // `_chose_node`: the first unknown area's widest input, the first of equal widths.
        let (first_lo, first_hi) = unknown[..width].split_at(n);
        let mut best = (0, f64::NEG_INFINITY);
        for (i, (l, h)) in first_lo.iter().zip(first_hi).enumerate() {
            if h - l > best.1 {
                best = (i, h - l);
            }
        }
        cut = Some(best.0);
        parents = unknown;
    };

    // ProVe's accounting: the rest counts as violation except when the cycles ran out.
    let rest_is_violation =
        matches!(stop, ProveStop::Checked | ProveStop::TimeCap | ProveStop::AreaCap);
    let rest = if stop == ProveStop::Complete { 0 } else { levels.last().map_or(0, |l| l.unknown) };
    let last = levels.len() - 1;
    let violated: Vec<u64> = levels
        .iter()
        .enumerate()
        .map(|(d, l)| l.violated + if d == last && rest_is_violation { rest } else { 0 })
        .collect();
    let safe: Vec<u64> = levels.iter().map(|l| l.safe).collect();
    let mut undecided = vec![0u64; levels.len()];
    undecided[last] = rest;
    Ok(ProveResult {
        violation: volume(&violated),
        proven_unsafe: volume(&levels.iter().map(|l| l.violated).collect::<Vec<_>>()),
        proven_safe: volume(&safe),
        unknown: volume(&undecided),
        seconds: started.elapsed().as_secs_f64(),
        cycles: levels.len(),
        areas: areas_total,
        stop,
        levels,
    })
}

fn check_config(config: &ProveConfig) -> Result<()> {
    if config.cycles == 0 || config.cycles > MAX_CYCLES {
        bail!("ProVe: cycles must be 1 to {MAX_CYCLES}, got {}", config.cycles);
    }
    if !(config.time_out_checked.is_finite() && config.time_out_checked >= 0.0) {
        bail!(
            "ProVe: time_out_checked must be a non-negative percentage, got {}",
            config.time_out_checked
        );
    }
    if config.time_cap.is_nan() || config.time_cap < 0.0 {
        bail!("ProVe: time_cap must be non-negative seconds, got {}", config.time_cap);
    }
    if config.max_areas < 2 {
        bail!(
            "ProVe: max_areas must be at least 2 (one area and its halves), got {}",
            config.max_areas
        );
    }
    if let ProveMode::SemiFormal { points } = config.mode {
        if points == 0 {
            bail!("ProVe: semi-formal mode needs at least one point per area");
        }
    }
    Ok(())
}

/// `Σ_d counts[d] · 2^-d` as ProVe computes it: the integer `Σ_d counts[d] · 2^(L−1−d)`
/// divided by `2^(L−1)` (one rounding, in the conversion to f64; the division is exact).
fn volume(counts: &[u64]) -> f64 {
    let l = counts.len();
    if l == 0 {
        return 0.0;
    }
    let sum: u128 = counts.iter().enumerate().map(|(d, &c)| (c as u128) << (l - 1 - d)).sum();
    sum as f64 * 2f64.powi(-((l - 1) as i32))
}

/// One row `c·y ≤ rhs` of a conjunction of the unsafe region.
struct Row {
    coeffs: Vec<f64>,
    rhs: f64,
}

/// An area's two flags, as ProVe computes them independently.
#[derive(Clone, Copy, Debug)]
struct Verdict {
    safe: bool,
    violated: bool,
}

/// Evaluates areas: interval bounds or point clouds, then the property's check.
struct Judge<'a> {
    net: &'a Network,
    clauses: Vec<Vec<Row>>,
    mode: ProveMode,
    rng: SplitMix,
    // Interval buffers.
    lo: Vec<f64>,
    hi: Vec<f64>,
    next_lo: Vec<f64>,
    next_hi: Vec<f64>,
    // Point-cloud buffers.
    points: Vec<f32>,
    ws: Workspace,
    /// Per clause and row: the minimum (primal cloud) or maximum (dual cloud) of `o_j`.
    extreme: Vec<Vec<f64>>,
}

impl<'a> Judge<'a> {
    fn new(net: &'a Network, clauses: Vec<Vec<Row>>, mode: ProveMode, seed: u64) -> Self {
        let extreme = clauses.iter().map(|c| vec![0.0; c.len()]).collect();
        Judge {
            net,
            clauses,
            mode,
            rng: SplitMix::new(seed),
            lo: Vec::new(),
            hi: Vec::new(),
            next_lo: Vec::new(),
            next_hi: Vec::new(),
            points: Vec::new(),
            ws: Workspace::default(),
            extreme,
        }
    }

    fn area(&mut self, lo: &[f64], hi: &[f64]) -> Result<Verdict> {
        match self.mode {
            ProveMode::Formal => Ok(self.formal(lo, hi)),
            ProveMode::SemiFormal { points } => self.semi_formal(lo, hi, points),
        }
    }

    /// Interval arithmetic through the network, then through the appended property layer
    /// `o_j = c_j·y − rhs_j` and its negation (the dual network).
    fn formal(&mut self, lo: &[f64], hi: &[f64]) -> Verdict {
        self.lo.clear();
        self.hi.clear();
        match self.net.normalization() {
            Some(norm) => {
                for ((&l, &h), (&m, &s)) in lo.iter().zip(hi).zip(norm.mean.iter().zip(&norm.std)) {
                    let (m, s) = (m as f64, s as f64);
                    let (a, b) = ((l - m) / s, (h - m) / s);
                    self.lo.push(a.min(b));
                    self.hi.push(a.max(b));
                }
            }
            None => {
                self.lo.extend_from_slice(lo);
                self.hi.extend_from_slice(hi);
            }
        }
        for layer in self.net.layers() {
            self.next_lo.clear();
            self.next_hi.clear();
            for o in 0..layer.outputs {
                let (mut l, mut u) = (0.0f64, 0.0f64);
                for ((&w, &a), &b) in layer.row(o).iter().zip(&self.lo).zip(&self.hi) {
                    let w = w as f64;
                    if w > 0.0 {
                        l += w * a;
                        u += w * b;
                    } else {
                        l += w * b;
                        u += w * a;
                    }
                }
                let bias = layer.bias[o] as f64;
                self.next_lo.push(layer.activation.apply_f64(l + bias));
                self.next_hi.push(layer.activation.apply_f64(u + bias));
            }
            std::mem::swap(&mut self.lo, &mut self.next_lo);
            std::mem::swap(&mut self.hi, &mut self.next_hi);
        }
        let (ylo, yhi) = (&self.lo, &self.hi);
        let mut all_safe = true;
        let mut any_violated = false;
        for clause in &self.clauses {
            // Reversed mode: proved when some lower(o_j) > 0; violated when every lower of the
            // dual, −upper(o_j), is ≥ 0.
            let mut proved = false;
            let mut violated = true;
            for row in clause {
                let (mut l, mut u) = (0.0f64, 0.0f64);
                for ((&c, &a), &b) in row.coeffs.iter().zip(ylo).zip(yhi) {
                    if c > 0.0 {
                        l += c * a;
                        u += c * b;
                    } else {
                        l += c * b;
                        u += c * a;
                    }
                }
                let (l, u) = (l - row.rhs, u - row.rhs);
                proved |= l > 0.0;
                violated &= -u >= 0.0;
            }
            all_safe &= proved;
            any_violated |= violated;
        }
        Verdict { safe: all_safe, violated: any_violated }
    }

    /// Point-cloud bounds: one cloud for the primal check, another for the dual one.
    fn semi_formal(&mut self, lo: &[f64], hi: &[f64], points: usize) -> Result<Verdict> {
        self.cloud(lo, hi, points, false)?;
        let all_safe = self.extreme.iter().all(|mins| mins.iter().any(|&m| m > 0.0));
        self.cloud(lo, hi, points, true)?;
        let any_violated = self.extreme.iter().any(|maxs| maxs.iter().all(|&m| -m >= 0.0));
        Ok(Verdict { safe: all_safe, violated: any_violated })
    }

    /// Samples `points` uniform points of the area, runs the network, and leaves in
    /// `self.extreme` the minimum (or, with `max`, the maximum) of every `o_j` over them.
    fn cloud(&mut self, lo: &[f64], hi: &[f64], points: usize, max: bool) -> Result<()> {
        let n = lo.len();
        self.points.clear();
        for _ in 0..points {
            for i in 0..n {
                // numpy's uniform(low, high): low + (high − low) · U[0, 1).
                let x = lo[i] + (hi[i] - lo[i]) * self.rng.uniform();
                self.points.push(x as f32);
            }
        }
        let start = if max { f64::NEG_INFINITY } else { f64::INFINITY };
        self.extreme.iter_mut().for_each(|e| e.fill(start));
        let ys = self.net.forward_batch(&self.points, points, &mut self.ws)?;
        for y in ys.chunks_exact(self.net.outputs()) {
            if y.iter().any(|v| !v.is_finite()) {
                bail!("ProVe semi-formal: the network's output {y:?} is not finite");
            }
            for (clause, ext) in self.clauses.iter().zip(self.extreme.iter_mut()) {
                for (row, e) in clause.iter().zip(ext.iter_mut()) {
                    let o: f64 =
                        row.coeffs.iter().zip(y).map(|(c, &v)| c * v as f64).sum::<f64>() - row.rhs;
                    *e = if max { e.max(o) } else { e.min(o) };
                }
            }
        }
        Ok(())
    }
}

/// The SplitMix64 stream (Steele, Lea & Flood 2014), seeded: small, fast, reproducible.
struct SplitMix {
    state: u64,
}

impl SplitMix {
    fn new(seed: u64) -> Self {
        SplitMix { state: vigil_nn::rng::split_mix64(seed) }
    }

    fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(vigil_nn::rng::GOLDEN_GAMMA);
        vigil_nn::rng::mix64(self.state)
    }

    /// Uniform in [0, 1) from the top 53 bits.
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_nn::{Activation, Dense, Normalization};
    use vigil_spec::{BoxRegion, Conjunction, Halfspace, InputRegion, OutputRegion};

    /// 2 → 2, identity: y0 = x0, y1 = 0.6 (bias). Unsafe: arg-max 0, i.e. x0 ≥ 0.6 (ties
    /// unsafe): 40% of the unit square, with a boundary no bisection ever lands on.
    fn half_plane_net() -> Network {
        let layer =
            Dense::new(2, 2, vec![1.0, 0.0, 0.0, 0.0], vec![0.0, 0.6], Activation::Identity)
                .unwrap();
        Network::new(vec![layer]).unwrap()
    }

    fn unit_square(unsafe_region: OutputRegion) -> Property {
        let b = BoxRegion::new(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap();
        Property::new("test", b, unsafe_region)
    }

    fn formal(cycles: usize) -> ProveConfig {
        ProveConfig { cycles, ..ProveConfig::default() }
    }

    fn lv(areas: u64, safe: u64, violated: u64, unknown: u64) -> ProveLevel {
        ProveLevel { areas, safe, violated, unknown }
    }

    /// The split sequence, by hand (o = y1 − y0 = 0.6 − x0; safe when lower(o) > 0, i.e.
    /// x0 < 0.6 on the whole area; violated when upper(o) ≤ 0, x0 ≥ 0.6 on it):
    /// L0 [0,1]²: o ∈ [−0.4, 0.6], unknown. Widths (1, 1): cut x0.
    /// L1 [0,.5]×[0,1]: o ∈ [0.1, 0.6] safe; [.5,1]×[0,1]: unknown. Widths (.5, 1): cut x1.
    /// L2 [.5,1]×[0,.5], [.5,1]×[.5,1]: both unknown. Widths (.5, .5): cut x0 (first).
    /// L3 each gives [.5,.75] (o ∈ [−.15, .1], unknown) and [.75,1] (o ≤ −.15, violated).
    /// L4 widths (.25, .5): cut x1, four unknown areas with x0 ∈ [.5, .75].
    /// L5 cut x0: [.5,.625] unknown (o up to .1, down to −.025), [.625,.75] violated, ×4.
    #[test]
    fn formal_split_sequence_by_hand() {
        let p = unit_square(OutputRegion::argmax_is(2, 0).unwrap());
        let r = prove(&half_plane_net(), &p, &formal(6)).unwrap();
        assert_eq!(
            r.levels,
            vec![
                lv(1, 0, 0, 1),
                lv(2, 1, 0, 1),
                lv(2, 0, 0, 2),
                lv(4, 0, 2, 2),
                lv(4, 0, 0, 4),
                lv(8, 0, 4, 4)
            ]
        );
        assert_eq!(r.stop, ProveStop::Cycles);
        assert_eq!(r.cycles, 6);
        assert_eq!(r.areas, 21);
        // Violated: 2 · 2^-3 + 4 · 2^-5 = 0.375; safe 0.5; unknown 4 · 2^-5 = 0.125.
        assert_eq!(r.proven_unsafe, 0.375);
        assert_eq!(r.proven_safe, 0.5);
        assert_eq!(r.unknown, 0.125);
        // Out of cycles, ProVe drops the unknown rest: its rate is the violated volume alone.
        assert_eq!(r.violation, 0.375);
        // More cycles close in on the true 40% from below.
        let deep = prove(&half_plane_net(), &p, &formal(20)).unwrap();
        assert!(deep.violation > 0.375 && deep.violation <= 0.4, "{}", deep.violation);
        assert!(deep.proven_safe > 0.59 && deep.proven_safe <= 0.6, "{}", deep.proven_safe);
        assert!(deep.unknown < 0.01, "{}", deep.unknown);
        assert_eq!(deep.proven_safe + deep.proven_unsafe + deep.unknown, 1.0);
    }

    /// With two cycles nothing is violated yet: the unknown half is not counted (ProVe's
    /// fall-through at the cycle limit), so its rate is 0.
    #[test]
    fn cycle_limit_leaves_the_rest_uncounted() {
        let p = unit_square(OutputRegion::argmax_is(2, 0).unwrap());
        let r = prove(&half_plane_net(), &p, &formal(2)).unwrap();
        assert_eq!(r.levels, vec![lv(1, 0, 0, 1), lv(2, 1, 0, 1)]);
        assert_eq!(
            (r.stop, r.violation, r.proven_safe, r.unknown),
            (ProveStop::Cycles, 0.0, 0.5, 0.5)
        );
        let one = prove(&half_plane_net(), &p, &formal(1)).unwrap();
        assert_eq!(
            (one.stop, one.violation, one.unknown, one.areas),
            (ProveStop::Cycles, 0.0, 1.0, 1)
        );
    }

    /// `time_out_checked` in percent: `unchecked_area` is 50 after L1, 25 after L3 (L2 decides
    /// nothing); a threshold of 30 stops after L3 with the two unknown areas of L3 (2 · 2^-3)
    /// counted as violation: 0.25 + 0.25.
    #[test]
    fn time_out_checked_counts_the_rest_as_violation() {
        let p = unit_square(OutputRegion::argmax_is(2, 0).unwrap());
        let config = ProveConfig { time_out_checked: 30.0, ..formal(40) };
        let r = prove(&half_plane_net(), &p, &config).unwrap();
        assert_eq!(r.stop, ProveStop::Checked);
        assert_eq!(r.cycles, 4);
        assert_eq!((r.proven_unsafe, r.unknown, r.violation), (0.25, 0.25, 0.5));
        // 60 fires after L1 (50 < 60): the unknown half is all violation.
        let early = ProveConfig { time_out_checked: 60.0, ..formal(40) };
        let r = prove(&half_plane_net(), &p, &early).unwrap();
        assert_eq!(
            (r.stop, r.cycles, r.violation, r.proven_safe),
            (ProveStop::Checked, 2, 0.5, 0.5)
        );
        // It is checked on the last cycle too, before the cycle limit.
        let last = ProveConfig { time_out_checked: 60.0, ..formal(2) };
        assert_eq!(prove(&half_plane_net(), &p, &last).unwrap().stop, ProveStop::Checked);
    }

    /// The caps are not ProVe's; they stop like `time_out_checked`, the rest as violation. A
    /// zero time cap stops before the box is evaluated: all of it counts.
    #[test]
    fn caps_count_the_rest_as_violation() {
        let p = unit_square(OutputRegion::argmax_is(2, 0).unwrap());
        let now = ProveConfig { time_cap: 0.0, ..formal(40) };
        let r = prove(&half_plane_net(), &p, &now).unwrap();
        assert_eq!(
            (r.stop, r.areas, r.cycles, r.violation, r.proven_unsafe),
            (ProveStop::TimeCap, 0, 1, 1.0, 0.0)
        );
        // Three areas held at most: after L2 the two unknown areas would split into four.
        let small = ProveConfig { max_areas: 3, ..formal(40) };
        let r = prove(&half_plane_net(), &p, &small).unwrap();
        assert_eq!(r.stop, ProveStop::AreaCap);
        assert_eq!(r.levels, vec![lv(1, 0, 0, 1), lv(2, 1, 0, 1), lv(2, 0, 0, 2)]);
        assert_eq!((r.violation, r.proven_safe, r.proven_unsafe), (0.5, 0.5, 0.0));
    }

    /// The decision layer is interval-propagated on its own: y0 = y1 = x0 makes arg-max 0 a
    /// tie everywhere (all unsafe), but o = y1 − y0 ∈ [l − u, u − l] straddles 0 on every area
    /// of positive width, so formal ProVe decides nothing. The point clouds see o = 0 at every
    /// point: violated at once.
    #[test]
    fn naive_intervals_lose_the_output_correlation() {
        let layer =
            Dense::new(2, 2, vec![1.0, 0.0, 1.0, 0.0], vec![0.0, 0.0], Activation::Identity)
                .unwrap();
        let net = Network::new(vec![layer]).unwrap();
        let p = unit_square(OutputRegion::argmax_is(2, 0).unwrap());
        let r = prove(&net, &p, &formal(3)).unwrap();
        assert_eq!(r.levels, vec![lv(1, 0, 0, 1), lv(2, 0, 0, 2), lv(4, 0, 0, 4)]);
        assert_eq!((r.violation, r.unknown), (0.0, 1.0));
        let semi = ProveConfig { mode: ProveMode::SemiFormal { points: 100 }, ..formal(3) };
        let r = prove(&net, &p, &semi).unwrap();
        assert_eq!(
            (r.stop, r.cycles, r.violation, r.proven_safe),
            (ProveStop::Complete, 1, 1.0, 0.0)
        );
    }

    /// Semi-formal on the half-plane: with 100 points per cloud every boundary area of the
    /// first levels has points on both sides of x0 = 0.6 (a miss has probability ≤ 0.9^100),
    /// so the verdicts are the formal ones; and it is reproducible from its seed.
    #[test]
    fn semi_formal_matches_on_the_half_plane() {
        let p = unit_square(OutputRegion::argmax_is(2, 0).unwrap());
        let config =
            ProveConfig { mode: ProveMode::SemiFormal { points: 100 }, seed: 7, ..formal(4) };
        let r = prove(&half_plane_net(), &p, &config).unwrap();
        assert_eq!(r.levels, vec![lv(1, 0, 0, 1), lv(2, 1, 0, 1), lv(2, 0, 0, 2), lv(4, 0, 2, 2)]);
        assert_eq!((r.violation, r.proven_safe), (0.25, 0.5));
        let again = prove(&half_plane_net(), &p, &config).unwrap();
        assert_eq!(again.levels, r.levels);
    }

    /// Semi-formal draws separate clouds for the primal (proved) and the dual (violated)
    /// bounds: with one point each, the box is both proved (a point with x0 < 0.6) and
    /// violated (another with x0 ≥ 0.6) with probability 0.24, and ProVe counts it both ways.
    #[test]
    fn semi_formal_clouds_are_independent() {
        let p = unit_square(OutputRegion::argmax_is(2, 0).unwrap());
        let both = (0..200u64).any(|seed| {
            let config =
                ProveConfig { mode: ProveMode::SemiFormal { points: 1 }, seed, ..formal(1) };
            let r = prove(&half_plane_net(), &p, &config).unwrap();
            r.levels[0] == lv(1, 1, 1, 0) && r.proven_safe == 1.0 && r.violation == 1.0
        });
        assert!(both, "no seed of 200 gave an area both proved and violated");
    }

    /// Normalisation is applied as the network applies it: (x0 − 0.5) / 0.5 then 0.5·x' + 0.5
    /// is x0 again, and the run is the same as on the plain net.
    #[test]
    fn normalisation_is_applied_first() {
        let layer =
            Dense::new(2, 2, vec![0.5, 0.0, 0.0, 0.0], vec![0.5, 0.6], Activation::Identity)
                .unwrap();
        let norm = Normalization { mean: vec![0.5, 0.0], std: vec![0.5, 1.0] };
        let net = Network::with_normalization(vec![layer], Some(norm)).unwrap();
        let p = unit_square(OutputRegion::argmax_is(2, 0).unwrap());
        let plain = prove(&half_plane_net(), &p, &formal(6)).unwrap();
        let r = prove(&net, &p, &formal(6)).unwrap();
        assert_eq!(r.levels, plain.levels);
        assert_eq!(r.violation, plain.violation);
    }

    /// A ReLU layer: h = relu(x0 − 0.5), y0 = 4h, y1 = 0.4: unsafe x0 ≥ 0.6 again. L1: on
    /// [0, .5] h ∈ [0, 0] and o = 0.4 − 4h > 0: safe.
    #[test]
    fn relu_layers_clamp_both_ends() {
        let hidden = Dense::new(2, 1, vec![1.0, 0.0], vec![-0.5], Activation::Relu).unwrap();
        let out = Dense::new(1, 2, vec![4.0, 0.0], vec![0.0, 0.4], Activation::Identity).unwrap();
        let net = Network::new(vec![hidden, out]).unwrap();
        let p = unit_square(OutputRegion::argmax_is(2, 0).unwrap());
        let r = prove(&net, &p, &formal(4)).unwrap();
        assert_eq!(r.levels, vec![lv(1, 0, 0, 1), lv(2, 1, 0, 1), lv(2, 0, 0, 2), lv(4, 0, 2, 2)]);
    }

    /// Several conjunctions (arg-max in {0, 1}, with y = (x0, x1, 0.6)): an area is proved
    /// when every conjunction is, violated when one is. By hand, L2: [0,.5]² is proved (both
    /// x0 and x1 < 0.6 there), the other three are unknown.
    #[test]
    fn disjunctions_need_every_clause_proved() {
        let layer = Dense::new(
            2,
            3,
            vec![1.0, 0.0, 0.0, 1.0, 0.0, 0.0],
            vec![0.0, 0.0, 0.6],
            Activation::Identity,
        )
        .unwrap();
        let net = Network::new(vec![layer]).unwrap();
        let p = unit_square(OutputRegion::argmax_in(3, &[0, 1]).unwrap());
        let r = prove(&net, &p, &formal(3)).unwrap();
        assert_eq!(r.levels, vec![lv(1, 0, 0, 1), lv(2, 0, 0, 2), lv(4, 1, 0, 3)]);
        assert_eq!((r.proven_safe, r.violation), (0.25, 0.0));
    }

    #[test]
    fn polytope_inputs_and_bad_parameters_are_refused() {
        let b = BoxRegion::new(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap();
        let cut = Halfspace { coeffs: vec![1.0, 1.0], rhs: 1.0 };
        let input = InputRegion::new(b, vec![cut]).unwrap();
        let p = Property::new("cut", input, OutputRegion::argmax_is(2, 0).unwrap());
        let e = prove(&half_plane_net(), &p, &formal(4)).unwrap_err().to_string();
        assert!(e.contains("polytope") && e.contains("boxes only"), "{e}");

        let p = unit_square(OutputRegion::argmax_is(2, 0).unwrap());
        for bad in [
            formal(0),
            formal(MAX_CYCLES + 1),
            ProveConfig { time_out_checked: f64::NAN, ..formal(4) },
            ProveConfig { time_cap: -1.0, ..formal(4) },
            ProveConfig { max_areas: 1, ..formal(4) },
            ProveConfig { mode: ProveMode::SemiFormal { points: 0 }, ..formal(4) },
        ] {
            assert!(prove(&half_plane_net(), &p, &bad).is_err(), "{bad:?}");
        }
        // A property for another network's shape.
        let wide = unit_square(OutputRegion::argmax_is(3, 0).unwrap());
        assert!(prove(&half_plane_net(), &wide, &formal(4)).is_err());
        // An empty conjunction is unsafe everywhere: violated at once.
        let always = OutputRegion::new(2, vec![Conjunction { rows: vec![] }]).unwrap();
        let r = prove(&half_plane_net(), &unit_square(always), &formal(4)).unwrap();
        assert_eq!((r.stop, r.violation), (ProveStop::Complete, 1.0));
    }

    #[test]
    fn the_rate_is_exact_in_binary() {
        assert_eq!(volume(&[]), 0.0);
        assert_eq!(volume(&[1]), 1.0);
        assert_eq!(volume(&[0, 1, 1, 1]), 0.875);
        assert_eq!(
            volume(&[0; 40].iter().chain(&[1]).copied().collect::<Vec<_>>()),
            2f64.powi(-40)
        );
    }
}
