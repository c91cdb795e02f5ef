//! Properties: an input box and the region of outputs that is unsafe inside it.
//!
//! This module is the one place that fixes the meaning of an output region: it lists the
//! **unsafe** outputs, exactly as a VNN-LIB output assertion does (a point of the box whose
//! outputs satisfy it is a counterexample).

use crate::SpecError;
use vigil_nn::text::excerpt;

/// Most inputs of a box and outputs of an unsafe region. Far above any policy vigil checks, and
/// checked before anything of that size is allocated (a property file's `inputs = 10^19` is an
/// error, not an abort).
pub const MAX_DIMS: usize = 1 << 20;
/// Most constraint rows of one file's unsafe regions, all disjuncts together.
pub const MAX_ROWS: usize = 1 << 20;
/// Most row coefficients (rows × outputs) of one file's unsafe regions: 2^24 f64, 128 MiB.
/// "arg-max is k" over `m` outputs takes `(m − 1) · m`, so arg-max properties work up to 4096
/// outputs.
pub const MAX_COEFFICIENTS: usize = 1 << 24;

/// Errors unless `rows` rows over `outputs` outputs fit [`MAX_ROWS`] and [`MAX_COEFFICIENTS`].
/// Called before such rows are built.
pub(crate) fn check_region_size(rows: usize, outputs: usize) -> Result<(), SpecError> {
    if rows > MAX_ROWS {
        return Err(SpecError::Invalid(format!(
            "the unsafe region would have {rows} rows (at most {MAX_ROWS} supported)"
        )));
    }
    match rows.checked_mul(outputs) {
        Some(n) if n <= MAX_COEFFICIENTS => Ok(()),
        _ => Err(SpecError::Invalid(format!(
            "the unsafe region would have {rows} rows × {outputs} outputs of coefficients (at \
             most {MAX_COEFFICIENTS} supported)"
        ))),
    }
}

/// The numbers a property file may still expand to: [`MAX_COEFFICIENTS`] in all, counting
/// two per box input and one per row coefficient, over every property of the file. Parsers
/// take from it before they allocate, so that a small file repeating a large property cannot
/// take gigabytes.
#[derive(Debug)]
pub(crate) struct SizeBudget {
    left: usize,
}

impl Default for SizeBudget {
    fn default() -> Self {
        SizeBudget { left: MAX_COEFFICIENTS }
    }
}

impl SizeBudget {
    /// Takes `count` numbers (`None`: more than fit in a `usize`) for `what`.
    pub fn take(&mut self, count: Option<usize>, what: &str) -> Result<(), SpecError> {
        match count {
            Some(n) if n <= self.left => {
                self.left -= n;
                Ok(())
            }
            _ => Err(SpecError::Invalid(format!(
                "{what} would take the file past {MAX_COEFFICIENTS} numbers (box bounds and row \
                 coefficients of all its properties), the most supported"
            ))),
        }
    }
}

/// Errors unless `n` inputs or outputs (`what`) is between 1 and [`MAX_DIMS`].
pub(crate) fn check_dim(what: &str, n: usize) -> Result<(), SpecError> {
    if n == 0 {
        return Err(SpecError::Invalid(format!("{what} must be at least 1")));
    }
    if n > MAX_DIMS {
        return Err(SpecError::Invalid(format!(
            "{what} = {n} is more than the {MAX_DIMS} supported"
        )));
    }
    Ok(())
}

/// An axis-aligned box `lo[i] <= x[i] <= hi[i]`. Bounds are f64 so that decimal bounds read
/// from a file are kept as written; zero-width intervals fix an input. Networks compute in f32
/// and the estimator samples in f32, so every bound and every width `hi − lo` must be finite
/// in f32 too (at most 3.4e38): a box of ±3e38 would have an infinite f32 width. The fields
/// are private so that every box went through [`BoxRegion::new`]'s checks.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxRegion {
    lo: Vec<f64>,
    hi: Vec<f64>,
}

impl BoxRegion {
    /// The box `[lo, hi]`: errors unless both have the same length (1 to [`MAX_DIMS`]) and
    /// every interval is non-empty with bounds and width finite in f32.
    pub fn new(lo: Vec<f64>, hi: Vec<f64>) -> Result<Self, SpecError> {
        if lo.len() != hi.len() {
            return Err(SpecError::Invalid(format!(
                "box has {} lower and {} upper bounds",
                lo.len(),
                hi.len()
            )));
        }
        if lo.is_empty() {
            return Err(SpecError::Invalid("box has no dimensions".into()));
        }
        if lo.len() > MAX_DIMS {
            return Err(SpecError::Invalid(format!(
                "box has {} dimensions (at most {MAX_DIMS} supported)",
                lo.len()
            )));
        }
        for (i, (l, h)) in lo.iter().zip(&hi).enumerate() {
            if !(l.is_finite() && h.is_finite()) {
                return Err(SpecError::Invalid(format!(
                    "input {i} has a non-finite bound [{l}, {h}]"
                )));
            }
            if l > h {
                return Err(SpecError::Invalid(format!(
                    "input {i} has an empty interval: lower bound {l} > upper bound {h}"
                )));
            }
            let (l32, h32) = (*l as f32, *h as f32);
            if !(l32.is_finite() && h32.is_finite()) {
                return Err(SpecError::Invalid(format!(
                    "input {i} has a bound beyond the f32 range [{l:e}, {h:e}] (networks take \
                     f32 inputs: bounds must lie within ±{:e})",
                    f32::MAX
                )));
            }
            if !((h - l) as f32).is_finite() || !(h32 - l32).is_finite() {
                return Err(SpecError::Invalid(format!(
                    "input {i} spans [{l:e}, {h:e}], whose width {:e} overflows f32 (the \
                     estimator samples in f32: widths must be at most {:e})",
                    h - l,
                    f32::MAX
                )));
            }
        }
        Ok(BoxRegion { lo, hi })
    }

    /// Lower bounds, one per input.
    pub fn lo(&self) -> &[f64] {
        &self.lo
    }

    /// Upper bounds, one per input.
    pub fn hi(&self) -> &[f64] {
        &self.hi
    }

    /// Number of inputs.
    pub fn dim(&self) -> usize {
        self.lo.len()
    }

    /// Whether the f32 point `x` lies in the box as f32 inputs see it: each value is compared
    /// with the bounds rounded to the nearest f32. Rounding is monotone, so every f32 point of
    /// the exact box is inside, and so is an f32 state typed as a bound (`0.05f32` in
    /// `[0, 0.05]`, although `0.05f32 as f64 > 0.05`); the box grows by at most half an f32
    /// step at each edge. For a state read as f64, [`BoxRegion::contains_f64`] is exact.
    pub fn contains(&self, x: &[f32]) -> bool {
        x.len() == self.dim()
            && x.iter()
                .zip(self.lo.iter().zip(&self.hi))
                .all(|(v, (l, h))| (*l as f32) <= *v && *v <= (*h as f32))
    }

    /// Whether `x` lies in the box, compared exactly in f64 (the precision the bounds are
    /// stored in): a state typed exactly on an edge is inside.
    pub fn contains_f64(&self, x: &[f64]) -> bool {
        x.len() == self.dim()
            && x.iter().zip(self.lo.iter().zip(&self.hi)).all(|(v, (l, h))| *l <= *v && *v <= *h)
    }

    /// Product of the non-zero widths: the volume of the box over its free dimensions.
    pub fn free_volume(&self) -> f64 {
        self.lo.iter().zip(&self.hi).map(|(l, h)| h - l).filter(|w| *w > 0.0).product()
    }

    /// Indices of the inputs whose interval has non-zero width.
    pub fn free_dims(&self) -> Vec<usize> {
        (0..self.dim()).filter(|&i| self.hi[i] > self.lo[i]).collect()
    }
}

/// Most linear input constraints of one property (each is a dense row over the inputs, counted
/// against the file's budget of [`MAX_COEFFICIENTS`] as well).
pub const MAX_INPUT_CONSTRAINTS: usize = 1 << 16;

/// A property's input set: a box, optionally cut by linear constraints `Σ a_i·x_i <= b` over
/// the inputs — a polytope whose bounds are the box.
///
/// The box is what is sampled and split, so every input must be bounded on both sides by the
/// box alone; the constraints only cut it. [`InputRegion::new`] folds a constraint on a single
/// input into that input's bounds (and drops one with no non-zero coefficient that every input
/// satisfies), so the constraints left each mention at least two inputs, and a region whose
/// constraints all fold is exactly a box (`is_box`): box-only properties behave exactly as
/// before constraints existed.
///
/// [`InputRegion::contains`] and [`InputRegion::contains_f64`] test the box and the
/// constraints: the one membership test every consumer (the estimator's active properties, the
/// learners' and the shield's, the CLI's `--state`) goes through.
#[derive(Clone)]
pub struct InputRegion {
    bounds: BoxRegion,
    constraints: Vec<Halfspace>,
    /// The sampling cover, built on first use (see [`crate::estimator`]).
    cover: std::sync::OnceLock<crate::cover::Cover>,
}

impl std::fmt::Debug for InputRegion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InputRegion")
            .field("bounds", &self.bounds)
            .field("constraints", &self.constraints)
            .finish()
    }
}

impl PartialEq for InputRegion {
    fn eq(&self, other: &Self) -> bool {
        self.bounds == other.bounds && self.constraints == other.constraints
    }
}

impl From<BoxRegion> for InputRegion {
    fn from(bounds: BoxRegion) -> Self {
        InputRegion { bounds, constraints: Vec::new(), cover: Default::default() }
    }
}

impl InputRegion {
    /// The box `bounds` cut by `constraints` (`Σ coeffs[i]·x[i] <= rhs`, one coefficient per
    /// input). Errors on a row of the wrong length or with a non-finite number, on more than
    /// [`MAX_INPUT_CONSTRAINTS`] rows, and when folding a one-input constraint into the bounds
    /// (or an all-zero row `0 <= rhs` with `rhs < 0`) leaves the region empty.
    pub fn new(bounds: BoxRegion, constraints: Vec<Halfspace>) -> Result<Self, SpecError> {
        let n = bounds.dim();
        if constraints.len() > MAX_INPUT_CONSTRAINTS {
            return Err(SpecError::Invalid(format!(
                "{} input constraints (at most {MAX_INPUT_CONSTRAINTS} supported)",
                constraints.len()
            )));
        }
        let (mut lo, mut hi) = (bounds.lo.clone(), bounds.hi.clone());
        let mut kept = Vec::with_capacity(constraints.len());
        for (k, row) in constraints.into_iter().enumerate() {
            if row.coeffs.len() != n {
                return Err(SpecError::Invalid(format!(
                    "input constraint {k} has {} coefficients for {n} inputs",
                    row.coeffs.len()
                )));
            }
            if !row.rhs.is_finite() || row.coeffs.iter().any(|c| !c.is_finite()) {
                return Err(SpecError::Invalid(format!(
                    "input constraint {k} has a non-finite number"
                )));
            }
            let mut nz = row.coeffs.iter().enumerate().filter(|(_, c)| **c != 0.0);
            match (nz.next(), nz.next()) {
                (None, _) if row.rhs >= 0.0 => {}
                (None, _) => {
                    return Err(SpecError::Invalid(format!(
                        "input constraint {k} reads 0 <= {}, which no input satisfies",
                        row.rhs
                    )))
                }
                (Some((i, &c)), None) => {
                    // c·x_i <= rhs  ⇔  x_i <= rhs/c (c > 0) or x_i >= rhs/c (c < 0).
                    let v = row.rhs / c;
                    if !v.is_finite() {
                        return Err(SpecError::Invalid(format!(
                            "input constraint {k} bounds input {i} by {}/{c}, which overflows",
                            row.rhs
                        )));
                    }
                    if c > 0.0 {
                        hi[i] = hi[i].min(v);
                    } else {
                        lo[i] = lo[i].max(v);
                    }
                }
                _ => kept.push(row),
            }
        }
        let bounds = if lo == bounds.lo && hi == bounds.hi {
            bounds
        } else {
            BoxRegion::new(lo, hi).map_err(|e| match e {
                SpecError::Invalid(m) => {
                    SpecError::Invalid(format!("after folding one-input constraints: {m}"))
                }
                other => other,
            })?
        };
        Ok(InputRegion { bounds, constraints: kept, cover: Default::default() })
    }

    /// The bounding box (what is sampled and split).
    pub fn bounds(&self) -> &BoxRegion {
        &self.bounds
    }

    /// The linear constraints over the inputs, each `Σ coeffs[i]·x[i] <= rhs` with at least two
    /// non-zero coefficients.
    pub fn constraints(&self) -> &[Halfspace] {
        &self.constraints
    }

    /// Whether the region is a plain box (no constraint cuts it).
    pub fn is_box(&self) -> bool {
        self.constraints.is_empty()
    }

    /// Number of inputs.
    pub fn dim(&self) -> usize {
        self.bounds.dim()
    }

    /// Whether the f32 point `x` lies in the region: in the box as [`BoxRegion::contains`]
    /// says (bounds rounded to f32), and on the allowed side of every constraint, evaluated in
    /// f64 on the f32 values.
    pub fn contains(&self, x: &[f32]) -> bool {
        self.bounds.contains(x) && self.constraints.iter().all(|c| c.value(x) <= c.rhs)
    }

    /// Whether `x` lies in the region, the box compared exactly in f64 and every constraint
    /// evaluated in f64.
    pub fn contains_f64(&self, x: &[f64]) -> bool {
        self.bounds.contains_f64(x)
            && self
                .constraints
                .iter()
                .all(|c| c.coeffs.iter().zip(x).map(|(a, v)| a * v).sum::<f64>() <= c.rhs)
    }

    /// Whether the constraints are proven to leave no point of the box (interval constraint
    /// propagation over the box, as the sampling cover is built): a property over such a set
    /// has no violation to estimate or bound, and every whole-box command refuses it.
    pub fn is_proven_empty(&self) -> bool {
        !self.constraints.is_empty() && self.cover().is_empty()
    }

    /// The sampling cover of the region, built on the first call.
    pub(crate) fn cover(&self) -> &crate::cover::Cover {
        self.cover.get_or_init(|| crate::cover::Cover::build(&self.bounds, &self.constraints))
    }
}

/// One linear inequality `Σ coeffs[j] · v[j] <= rhs`: over the outputs in an unsafe region,
/// over the inputs as an input constraint.
#[derive(Clone, Debug, PartialEq)]
pub struct Halfspace {
    /// One coefficient per variable.
    pub coeffs: Vec<f64>,
    /// The right-hand side.
    pub rhs: f64,
}

/// Where a box lies with respect to a set of linear constraints ([`Halfspace::place`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Place {
    /// No point of the box satisfies every constraint.
    Empty,
    /// Every point of the box satisfies every constraint.
    Inside,
    /// Neither is proven.
    Straddles,
}

impl Halfspace {
    /// The minimum and maximum of `Σ coeffs[i]·x[i]` over the box `[lo, hi]`, and a bound on
    /// the rounding of either and of its comparison with `rhs` (`γ`-style, with room to spare).
    pub fn range_over(&self, lo: &[f64], hi: &[f64]) -> (f64, f64, f64) {
        let (mut min, mut max, mut mag) = (0.0, 0.0, self.rhs.abs());
        for ((a, l), h) in self.coeffs.iter().zip(lo).zip(hi) {
            let (p, q) = (a * l, a * h);
            min += p.min(q);
            max += p.max(q);
            mag += p.abs().max(q.abs());
        }
        let n = self.coeffs.len() as f64;
        (min, max, 4.0 * f64::EPSILON * (n + 2.0) * mag + f64::MIN_POSITIVE)
    }

    /// Where the box `[lo, hi]` lies with respect to all of `rows`, with margins for rounding
    /// that make both calls conservative: empty when some row's minimum exceeds its
    /// right-hand side, inside when every row's maximum is at most its right-hand side.
    pub fn place(rows: &[Halfspace], lo: &[f64], hi: &[f64]) -> Place {
        let mut inside = true;
        for row in rows {
            let (min, max, err) = row.range_over(lo, hi);
            if min - err > row.rhs {
                return Place::Empty;
            }
            if max + err > row.rhs {
                inside = false;
            }
        }
        if inside {
            Place::Inside
        } else {
            Place::Straddles
        }
    }

    /// Whether `Σ coeffs[j]·y[j] <= rhs` (in f64).
    #[inline]
    pub fn holds(&self, y: &[f32]) -> bool {
        self.value(y) <= self.rhs
    }

    /// The inequality as text over variables `{var}{j}`, zero coefficients left out:
    /// `x3 - x7 <= 0`, `1.5*x1 - x2 <= -5`.
    pub fn to_text(&self, var: &str) -> String {
        let mut s = String::new();
        for (j, &c) in self.coeffs.iter().enumerate().filter(|(_, c)| **c != 0.0) {
            let sign = if c < 0.0 { "-" } else { "+" };
            match (s.is_empty(), c.abs() == 1.0) {
                (true, true) => s.push_str(if c < 0.0 { "-" } else { "" }),
                (true, false) => s.push_str(&format!("{c}*")),
                (false, true) => s.push_str(&format!(" {sign} ")),
                (false, false) => s.push_str(&format!(" {sign} {}*", c.abs())),
            }
            s.push_str(&format!("{var}{j}"));
        }
        if s.is_empty() {
            s.push('0');
        }
        // `+ 0.0` prints −0 (a negated 0 read from `(<= (- X_0) 0)`) as 0.
        format!("{s} <= {}", self.rhs + 0.0)
    }

    /// `Σ coeffs[j] · y[j]`, in f64.
    #[inline]
    pub fn value(&self, y: &[f32]) -> f64 {
        self.coeffs.iter().zip(y).map(|(c, v)| c * *v as f64).sum()
    }
}

/// A conjunction of half-spaces (a polyhedron of outputs).
#[derive(Clone, Debug, PartialEq)]
pub struct Conjunction {
    /// The inequalities, all of which must hold.
    pub rows: Vec<Halfspace>,
}

impl Conjunction {
    /// Whether every row holds (true for no rows).
    pub fn holds(&self, y: &[f32]) -> bool {
        self.rows.iter().all(|r| r.holds(y))
    }
}

/// The unsafe outputs: a disjunction of conjunctions of linear inequalities (VNN-LIB's output
/// semantics). An output is unsafe when it satisfies any of the conjunctions. The fields are
/// private so that every region went through [`OutputRegion::new`]'s checks.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputRegion {
    outputs: usize,
    disjuncts: Vec<Conjunction>,
}

impl OutputRegion {
    /// Checks that every row has one coefficient per output and that there is something to
    /// satisfy.
    pub fn new(outputs: usize, disjuncts: Vec<Conjunction>) -> Result<Self, SpecError> {
        if disjuncts.is_empty() {
            return Err(SpecError::Invalid("unsafe region has no disjuncts".into()));
        }
        check_dim("outputs", outputs)?;
        check_region_size(disjuncts.iter().map(|c| c.rows.len()).sum(), outputs)?;
        for (d, conj) in disjuncts.iter().enumerate() {
            for (r, row) in conj.rows.iter().enumerate() {
                if row.coeffs.len() != outputs {
                    return Err(SpecError::Invalid(format!(
                        "unsafe region disjunct {d} row {r} has {} coefficients for {outputs} outputs",
                        row.coeffs.len()
                    )));
                }
                if !row.rhs.is_finite() || row.coeffs.iter().any(|c| !c.is_finite()) {
                    return Err(SpecError::Invalid(format!(
                        "unsafe region disjunct {d} row {r} has a non-finite number"
                    )));
                }
            }
        }
        Ok(OutputRegion { outputs, disjuncts })
    }

    /// Number of outputs every row has a coefficient for.
    pub fn outputs(&self) -> usize {
        self.outputs
    }

    /// The conjunctions, any of which makes an output unsafe.
    pub fn disjuncts(&self) -> &[Conjunction] {
        &self.disjuncts
    }

    /// Unsafe when output `k` is an arg-max: `y[k] >= y[j]` for every `j`. Ties count as
    /// unsafe, as in the paper's Algorithm 1.
    pub fn argmax_is(outputs: usize, k: usize) -> Result<Self, SpecError> {
        Self::argmax_in(outputs, &[k])
    }

    /// Unsafe when the arg-max lies in `set` (one conjunction per member, ties unsafe).
    pub fn argmax_in(outputs: usize, set: &[usize]) -> Result<Self, SpecError> {
        if set.is_empty() {
            return Err(SpecError::Invalid("arg-max set is empty".into()));
        }
        check_dim("outputs", outputs)?;
        check_region_size(set.len().saturating_mul(outputs - 1), outputs)?;
        let mut disjuncts = Vec::with_capacity(set.len());
        for &k in set {
            if k >= outputs {
                return Err(SpecError::Invalid(format!(
                    "arg-max index {k} is out of range for {outputs} outputs"
                )));
            }
            let rows = (0..outputs)
                .filter(|&j| j != k)
                .map(|j| {
                    // y[j] - y[k] <= 0
                    let mut coeffs = vec![0.0; outputs];
                    coeffs[j] = 1.0;
                    coeffs[k] = -1.0;
                    Halfspace { coeffs, rhs: 0.0 }
                })
                .collect();
            disjuncts.push(Conjunction { rows });
        }
        Self::new(outputs, disjuncts)
    }

    /// Unsafe when every output lies within `radius` of `point` (continuous actions: "the
    /// policy outputs this action again").
    pub fn near(point: &[f64], radius: f64) -> Result<Self, SpecError> {
        let unbounded = vec![f64::NEG_INFINITY; point.len()];
        let above = vec![f64::INFINITY; point.len()];
        Self::near_clamped(point, radius, &unbounded, &above)
    }

    /// Unsafe when the outputs *clamped to the action box* `[lo, hi]` lie within `radius` of
    /// `point` — what a continuous policy whose output is clipped before it acts does. A side
    /// of the radius box that reaches the action box's edge is left open: every output beyond
    /// the edge clamps onto it (a saturated output repeats the action as surely as one inside).
    pub fn near_clamped(
        point: &[f64],
        radius: f64,
        lo: &[f64],
        hi: &[f64],
    ) -> Result<Self, SpecError> {
        if !(radius >= 0.0 && radius.is_finite()) {
            return Err(SpecError::Invalid(format!(
                "radius must be a finite non-negative number, got {radius}"
            )));
        }
        let n = point.len();
        check_dim("the number of outputs near the point", n)?;
        check_region_size(2 * n, n)?;
        if lo.len() != n || hi.len() != n {
            return Err(SpecError::Invalid(format!(
                "a point of {n} outputs needs an action box of {n} bounds, got {} and {}",
                lo.len(),
                hi.len()
            )));
        }
        let mut rows = Vec::with_capacity(2 * n);
        for (j, &p) in point.iter().enumerate() {
            if p + radius < hi[j] {
                let mut up = vec![0.0; n];
                up[j] = 1.0;
                rows.push(Halfspace { coeffs: up, rhs: p + radius });
            }
            if p - radius > lo[j] {
                let mut down = vec![0.0; n];
                down[j] = -1.0;
                rows.push(Halfspace { coeffs: down, rhs: -(p - radius) });
            }
        }
        Self::new(n, vec![Conjunction { rows }])
    }

    /// Is this output unsafe? Defined for **finite** outputs only. A NaN coordinate makes
    /// every comparison false, so a row over it never holds and a NaN output is *not* in a
    /// region with rows (while a conjunction of zero rows holds for any output): a caller that
    /// counts `!contains(y)` as safe must first reject non-finite outputs as an error — a
    /// network that outputs NaN is broken, not safe. [`OutputRegion::contains_finite`] does
    /// both in one call.
    #[inline]
    pub fn contains(&self, y: &[f32]) -> bool {
        self.disjuncts.iter().any(|c| c.holds(y))
    }
}

impl OutputRegion {
    /// `Some(contains(y))` when every output is finite, `None` otherwise (a non-finite output
    /// is an error for the caller, never "safe").
    #[inline]
    pub fn contains_finite(&self, y: &[f32]) -> Option<bool> {
        y.iter().all(|v| v.is_finite()).then(|| self.contains(y))
    }
}

/// A task-level property: inside `input`, outputs in `unsafe_region` are violations.
#[derive(Clone, Debug, PartialEq)]
pub struct Property {
    /// The name reports and errors use.
    pub name: String,
    /// The input set: a box, or a box cut by linear constraints.
    pub input: InputRegion,
    /// The outputs that are violations inside `input`.
    pub unsafe_region: OutputRegion,
}

impl Property {
    /// A property over `input`: a [`BoxRegion`] or an [`InputRegion`].
    pub fn new(
        name: impl Into<String>,
        input: impl Into<InputRegion>,
        unsafe_region: OutputRegion,
    ) -> Property {
        Property { name: name.into(), input: input.into(), unsafe_region }
    }

    /// Errors unless the property's dimensions match a network with `inputs` inputs and
    /// `outputs` outputs.
    pub fn check_dims(&self, inputs: usize, outputs: usize) -> Result<(), SpecError> {
        if self.input.dim() != inputs {
            return Err(SpecError::Invalid(format!(
                "property `{}` has {} inputs but the network has {inputs}",
                excerpt(&self.name),
                self.input.dim()
            )));
        }
        if self.unsafe_region.outputs != outputs {
            return Err(SpecError::Invalid(format!(
                "property `{}` constrains {} outputs but the network has {outputs}",
                excerpt(&self.name),
                self.unsafe_region.outputs
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn argmax_ties_are_unsafe() {
        let r = OutputRegion::argmax_is(3, 1).unwrap();
        assert!(r.contains(&[0.0, 1.0, 0.5]));
        assert!(r.contains(&[1.0, 1.0, 0.5]), "a tie counts as a violation");
        assert!(!r.contains(&[1.5, 1.0, 0.5]));
    }

    #[test]
    fn argmax_in_set_is_a_disjunction() {
        let r = OutputRegion::argmax_in(4, &[0, 1]).unwrap();
        assert!(r.contains(&[2.0, 0.0, 1.0, 1.0]));
        assert!(r.contains(&[0.0, 2.0, 1.0, 1.0]));
        assert!(!r.contains(&[0.0, 1.0, 2.0, 1.0]));
        assert!(OutputRegion::argmax_in(4, &[4]).is_err());
    }

    #[test]
    fn near_is_a_box_around_the_point() {
        let r = OutputRegion::near(&[0.5, -0.5], 0.1).unwrap();
        assert!(r.contains(&[0.55, -0.45]));
        assert!(!r.contains(&[0.65, -0.5]));
        assert!(!r.contains(&[0.5, -0.7]));
    }

    #[test]
    fn near_clamped_counts_saturated_outputs() {
        // Action box [-1, 1]²; the action taken was clipped to 1 on the first axis.
        let r = OutputRegion::near_clamped(&[1.0, 0.0], 0.05, &[-1.0; 2], &[1.0; 2]).unwrap();
        assert!(r.contains(&[3.0, 0.0]), "a saturated mean acts like the action taken");
        assert!(r.contains(&[0.97, 0.04]));
        assert!(!r.contains(&[0.9, 0.0]));
        assert!(!r.contains(&[3.0, 0.2]));
        // Inside the box it is the plain radius box; a radius that covers the box leaves no row.
        let inner = OutputRegion::near_clamped(&[0.5], 0.1, &[-1.0], &[1.0]).unwrap();
        assert_eq!(inner, OutputRegion::near(&[0.5], 0.1).unwrap());
        let all = OutputRegion::near_clamped(&[0.0], 2.0, &[-1.0], &[1.0]).unwrap();
        assert!(all.contains(&[-7.0]) && all.contains(&[7.0]));
        assert!(OutputRegion::near_clamped(&[0.0], 0.1, &[-1.0; 2], &[1.0]).is_err());
    }

    #[test]
    fn halfspaces_print_readably() {
        let h = |coeffs: &[f64], rhs| Halfspace { coeffs: coeffs.to_vec(), rhs };
        assert_eq!(h(&[0.0, 0.0, 0.0, 1.0, 0.0, -1.0], 0.0).to_text("x"), "x3 - x5 <= 0");
        assert_eq!(h(&[0.0, 1.5, -1.0], -5.0).to_text("x"), "1.5*x1 - x2 <= -5");
        assert_eq!(h(&[-1.0, -0.25], 2.5).to_text("y"), "-y0 - 0.25*y1 <= 2.5");
        assert_eq!(h(&[0.0], 1.0).to_text("x"), "0 <= 1");
    }

    #[test]
    fn boxes_validate_and_contain() {
        assert!(BoxRegion::new(vec![0.0, 1.0], vec![1.0, 0.5]).is_err());
        assert!(BoxRegion::new(vec![], vec![]).is_err());
        let b = BoxRegion::new(vec![0.0, 1.0], vec![1.0, 1.0]).unwrap();
        assert!(b.contains(&[0.5, 1.0]));
        assert!(!b.contains(&[0.5, 1.01]));
        assert_eq!(b.free_dims(), vec![0]);
        assert_eq!(b.free_volume(), 1.0);
    }
}
