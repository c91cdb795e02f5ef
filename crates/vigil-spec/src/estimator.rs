//! The sampled violation estimator: the paper's Algorithm 1.
//!
//! Given a network, the current state `s`, properties and a sample count `m`: take the
//! properties whose input set contains `s` (P′), draw `m` uniform samples from each set, count
//! the samples whose output lies in the unsafe region (ties count, as
//! [`OutputRegion::contains`](crate::OutputRegion::contains) says). The violation is
//! `count / (m · |P′|)`; no property contains `s` → 0.
//!
//! Two front ends share one sampling engine:
//! - [`ViolationEstimator`]: one state (or none: every property's whole box), with per-property
//!   counts and Clopper–Pearson intervals — what `vigil estimate` and `vigil check` print.
//! - [`BatchEstimator`]: a batch of states — one call per vectorised environment step, the
//!   learners' penalty. Prepared once for the network's shape; its buffers are reused.
//!
//! **How samples are packed.** A call lists its active (state, property) pairs — for one
//! state, its active properties — and gives pair `j` the rows `j·m .. (j+1)·m` of one sample
//! matrix. That matrix is cut into chunks of [`CHUNK`] rows (fewer for networks wider than 64,
//! [`chunk_rows`]); each chunk is one generator (seeded from the call's draw of the stream and
//! the chunk's index), one fill of uniforms, one [`Network::forward_batch`] and one pass of
//! unsafe-region checks, and may hold rows of several pairs. So all the samples of a call go
//! through the same few batched forward passes, not one pass per property, and results depend
//! only on the seed and the call order — not on the number of threads. From
//! [`PARALLEL_FROM`] samples in a call on, chunks are spread over rayon's threads (each matrix
//! product stays on one thread); below that, the call runs on the calling thread.
//!
//! **Polytopes.** A property whose input set is cut by linear constraints is active when the
//! state lies in the box *and* satisfies them ([`InputRegion::contains`]), and its samples are
//! exact uniform draws from the polytope: rejection from a cover of cells built once per
//! property ([`crate::cover`] says why rejection and not a Markov chain). Those rows draw from
//! a second generator per chunk (seeded from the chunk's index like the first), so results
//! still depend only on the seed and the call order, and a call over boxes only draws exactly
//! what it drew before polytopes existed. An empty polytope is never active for a state (no
//! state lies in it); sampled without a state, it is an error naming the property.
//!
//! **Precision.** Each sample is `lo + u·(hi − lo)` computed in f64 (the precision the bounds
//! are stored in) and then rounded to the network's f32, so a box as wide as the whole f32
//! range is sampled without overflow. A network output that is NaN or infinite is an error
//! ([`SpecError::Argument`]): it is neither safe nor unsafe, and every comparison with NaN is
//! false, so counting it would silently call it safe.
//!
//! **First call.** Constructing an estimator runs, once per process, a tiny forward pass, so
//! that `gemm`'s start-up (it reads every CPU's cache sizes from sysfs: about 1 ms here) is
//! not paid inside the first estimate; [`BatchEstimator::new`] also allocates and writes the
//! calling thread's sample buffer.

use crate::property::{InputRegion, Property};
use crate::stats::clopper_pearson;
use crate::SpecError;
use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;
use std::borrow::Borrow;
use std::sync::atomic::{AtomicUsize, Ordering};
use vigil_nn::rng::{mix64, GOLDEN_GAMMA};
use vigil_nn::{Network, Workspace};

/// Rows per chunk: one generator, one forward pass and one round of checks each. Small enough
/// that a chunk's samples and outputs stay in L2 cache (2,048 × 13 inputs = 104 KiB) and a
/// first call faults in few fresh pages; large enough to amortise the per-call work of the
/// GEMMs (four 512-row blocks per chunk). Networks wider than 64 inputs or outputs get
/// proportionally fewer rows per chunk ([`chunk_rows`]), so a chunk's buffers stay bounded.
pub const CHUNK: usize = 2048;
/// Values (rows × the wider of inputs and outputs) a chunk holds at most.
const CHUNK_VALUES: usize = CHUNK * 64;
/// From this many samples in one call on, chunks run on rayon's threads.
pub const PARALLEL_FROM: usize = 4 * 8192;

/// The estimate for one property.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PropertyEstimate {
    /// Position of the property in the list given to the estimator.
    pub index: usize,
    /// The property's name.
    pub name: String,
    /// Samples drawn from its input set (m).
    pub samples: u64,
    /// Samples whose output lies in the unsafe region.
    pub violations: u64,
    /// `violations / samples`.
    pub violation: f64,
}

impl PropertyEstimate {
    /// Exact (Clopper–Pearson) interval of the violation at `confidence`, e.g. 0.95; a
    /// confidence outside (0, 1) is an error.
    pub fn interval(&self, confidence: f64) -> Result<(f64, f64), SpecError> {
        clopper_pearson(self.violations, self.samples, confidence)
    }
}

/// The estimate over all properties whose box contains the state. Intervals are computed on
/// request, so that the training loop, which needs only the violation, does not pay for them.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Estimate {
    /// `Σ violations / (m · |P′|)`; 0 when no property is active.
    pub violation: f64,
    /// Samples over all active properties (`m · |P′|`).
    pub samples: u64,
    /// Unsafe samples over all active properties.
    pub violations: u64,
    /// One entry per active property (P′), in the order given.
    pub active: Vec<PropertyEstimate>,
}

impl Estimate {
    /// Clopper–Pearson interval of the pooled violation at `confidence`. With equal samples
    /// per property the pooled count is a sum of binomials whose variance is at most that of
    /// one binomial in the mean violation, so the interval is exact for one property and
    /// conservative for several. A confidence outside (0, 1) is an error.
    pub fn interval(&self, confidence: f64) -> Result<(f64, f64), SpecError> {
        clopper_pearson(self.violations, self.samples, confidence)
    }
}

// ---------------------------------------------------------------------------------------------
// The sampling engine.

/// One active (state, property) pair of a call; pair `j` owns rows `j·m .. (j+1)·m`.
#[derive(Clone, Copy, Debug)]
struct Pair {
    state: usize,
    property: usize,
}

/// The unsafe regions of a call's active properties, compiled: the tests `Σⱼ cⱼ·yⱼ <= rhs`
/// of [`OutputRegion::contains`](crate::OutputRegion::contains), with the same verdict on
/// every finite output.
/// - Zero coefficients are left out: for a finite output a zero term changes no sum (at most
///   the sign of a zero, which `<=` ignores).
/// - A row `yₐ − y_b <= 0` (every row of an arg-max region) is the f32 comparison
///   `yₐ <= y_b`: the f64 difference of two f32 numbers is rounded but keeps its sign, and is
///   zero only when they are equal.
#[derive(Default)]
struct Regions {
    /// (output, coefficient) of every non-zero coefficient of the `Linear` rows.
    terms: Vec<(usize, f64)>,
    rows: Vec<Test>,
    /// Per conjunction: its range of `rows`.
    conjunctions: Vec<(usize, usize)>,
    /// Per compiled region: its range of `conjunctions`.
    regions: Vec<(usize, usize)>,
    /// Per property of the call: its index in `regions`, or [`Regions::NONE`].
    of_property: Vec<usize>,
}

#[derive(Clone, Copy, Debug)]
enum Test {
    /// `y[a] <= y[b]`.
    AtMost(usize, usize),
    /// `Σ terms <= rhs` over a range of `Regions::terms`.
    Linear(usize, usize, f64),
}

impl Regions {
    const NONE: usize = usize::MAX;

    /// Compiles the regions of the properties that some pair samples.
    fn prepare<P: Borrow<Property>>(&mut self, properties: &[P], pairs: &[Pair]) {
        self.terms.clear();
        self.rows.clear();
        self.conjunctions.clear();
        self.regions.clear();
        self.of_property.clear();
        self.of_property.resize(properties.len(), Self::NONE);
        for pair in pairs {
            if self.of_property[pair.property] != Self::NONE {
                continue;
            }
            let region = &properties[pair.property].borrow().unsafe_region;
            let first = self.conjunctions.len();
            for conjunction in region.disjuncts() {
                let first_row = self.rows.len();
                for row in &conjunction.rows {
                    let first_term = self.terms.len();
                    // `zip` in `Halfspace::value` reads at most `outputs` coefficients.
                    let coeffs = row.coeffs.iter().take(region.outputs()).enumerate();
                    self.terms.extend(coeffs.filter(|(_, c)| **c != 0.0).map(|(j, c)| (j, *c)));
                    let test = match self.terms[first_term..] {
                        [(a, 1.0), (b, -1.0)] | [(b, -1.0), (a, 1.0)] if row.rhs == 0.0 => {
                            self.terms.truncate(first_term);
                            Test::AtMost(a, b)
                        }
                        _ => Test::Linear(first_term, self.terms.len(), row.rhs),
                    };
                    self.rows.push(test);
                }
                self.conjunctions.push((first_row, self.rows.len()));
            }
            self.of_property[pair.property] = self.regions.len();
            self.regions.push((first, self.conjunctions.len()));
        }
    }

    /// Is the finite output `y` in the unsafe region of `property`?
    #[inline]
    fn contains(&self, property: usize, y: &[f32]) -> bool {
        let (c0, c1) = self.regions[self.of_property[property]];
        // Every row of a conjunction is evaluated (no short cut): which row fails first is
        // data-dependent, and a mispredicted branch costs more than the few rows left.
        self.conjunctions[c0..c1].iter().any(|&(r0, r1)| {
            self.rows[r0..r1].iter().fold(true, |holds, test| {
                holds
                    & match *test {
                        Test::AtMost(a, b) => y[a] <= y[b],
                        Test::Linear(t0, t1, rhs) => {
                            let value: f64 =
                                self.terms[t0..t1].iter().map(|&(j, c)| c * y[j] as f64).sum();
                            value <= rhs
                        }
                    }
            })
        })
    }
}

/// The buffers of one thread of a call.
#[derive(Default)]
struct Slot {
    /// `chunk_rows × inputs` samples.
    x: Vec<f32>,
    /// The f64 lower corner and widths of the box being mapped, [`TILE_ROWS`] times over.
    lo: Vec<f64>,
    width: Vec<f64>,
    workspace: Workspace,
    /// Unsafe samples per pair.
    counts: Vec<u64>,
    /// The first error of this slot, with its chunk index.
    error: Option<(usize, SpecError)>,
}

impl Slot {
    /// A slot whose sample buffer is allocated and written for `rows × inputs` values, so
    /// that the first call does not pay the page faults.
    fn with_rows(rows: usize, inputs: usize) -> Result<Slot, SpecError> {
        let mut slot = Slot::default();
        slot.reserve(rows, inputs)?;
        Ok(slot)
    }

    /// Allocates (fallibly: sizes come from the network) and writes the sample buffer for
    /// `rows × inputs` values, and the box tiles.
    fn reserve(&mut self, rows: usize, inputs: usize) -> Result<(), SpecError> {
        let len = rows.saturating_mul(inputs);
        let tile = TILE_ROWS.saturating_mul(inputs);
        grow_samples(&mut self.x, len)?;
        let tiles = [&mut self.lo, &mut self.width];
        for buf in tiles {
            buf.try_reserve(tile.saturating_sub(buf.len())).map_err(|_| out_of_memory(2 * tile))?;
        }
        Ok(())
    }
}

/// The error of a work buffer of `values` values that could not be allocated.
#[cold]
fn out_of_memory(values: usize) -> SpecError {
    SpecError::Argument(format!(
        "out of memory: the estimator's work buffers ({values} more values) could not be \
         allocated"
    ))
}

/// Grows `x` to at least `len` values, fallibly; `resize` writes every value (unlike a zeroed
/// allocation, which maps pages lazily).
fn grow_samples(x: &mut Vec<f32>, len: usize) -> Result<(), SpecError> {
    if x.len() < len {
        x.try_reserve_exact(len - x.len()).map_err(|_| out_of_memory(len))?;
        x.resize(len, 0.0);
    }
    Ok(())
}

/// The random stream, the pair list and the per-thread buffers shared by both estimators.
struct Sampler {
    /// m: samples per pair.
    samples: usize,
    rng: Xoshiro256PlusPlus,
    pairs: Vec<Pair>,
    /// Unsafe samples per pair after [`Sampler::run`].
    counts: Vec<u64>,
    regions: Regions,
    /// Slot 0 serves the calling thread; the parallel path uses one per rayon thread.
    slots: Vec<Slot>,
    /// Name the state in error messages (the batch estimator).
    name_states: bool,
}

/// Uniform floats in [0, 1) on a 2⁻²⁴ grid, two per 64-bit draw.
fn fill_unit(rng: &mut Xoshiro256PlusPlus, out: &mut [f32]) {
    const SCALE: f32 = 1.0 / (1u32 << 24) as f32;
    let mut pairs = out.chunks_exact_mut(2);
    for pair in &mut pairs {
        let r = rng.next_u64();
        pair[0] = (r >> 40) as f32 * SCALE;
        pair[1] = ((r >> 8) & 0xFF_FFFF) as f32 * SCALE;
    }
    if let [last] = pairs.into_remainder() {
        *last = (rng.next_u64() >> 40) as f32 * SCALE;
    }
}

/// Rows of the box's corner and widths laid end to end, so that mapping a block of samples is
/// one flat loop over equal-length slices (which the compiler vectorises; a loop per row of
/// 13 inputs it does not).
const TILE_ROWS: usize = 8;

/// Maps uniforms in [0, 1) to the box: `lo + u·width` in f64, rounded to f32. `lo` and
/// `width` hold the box's corner and widths repeated for [`TILE_ROWS`] rows, and `x` starts at
/// a row boundary.
fn map_to_box(x: &mut [f32], lo: &[f64], width: &[f64]) {
    for block in x.chunks_mut(lo.len()) {
        for ((v, l), w) in block.iter_mut().zip(lo).zip(width) {
            *v = (l + *v as f64 * w) as f32;
        }
    }
}

/// Unsafe outputs among the rows of `y`.
fn count_unsafe(regions: &Regions, property: usize, y: &[f32], n_out: usize) -> u64 {
    y.chunks_exact(n_out).filter(|y| regions.contains(property, y)).count() as u64
}

/// Rows per chunk for a network with `inputs` inputs and `outputs` outputs: [`CHUNK`] up to
/// 64 of either, fewer beyond (at least one).
pub fn chunk_rows(inputs: usize, outputs: usize) -> usize {
    (CHUNK_VALUES / inputs.max(outputs).max(1)).clamp(1, CHUNK)
}

/// A well-mixed seed for chunk `chunk` of a call seeded with `base` (the SplitMix64
/// finaliser of `base` xor the spread chunk counter).
fn chunk_seed(base: u64, chunk: u64) -> u64 {
    mix64(base ^ chunk.wrapping_add(1).wrapping_mul(GOLDEN_GAMMA))
}

/// Mixed into a call's seed for the generators of polytope samples.
const POLYTOPE_STREAM: u64 = 0x706F_6C79_746F_7065;

/// Fills the rows of `x` with exact uniform samples of the polytope `input` (rejection from
/// its cover, [`crate::cover`]): each row is drawn until it satisfies every constraint. Errors
/// when the cover says the polytope cannot be sampled (empty, or too thin by its pilot) or a
/// row is rejected [`MAX_REJECTIONS`](crate::cover::MAX_REJECTIONS) times in a row.
fn draw_polytope(
    input: &InputRegion,
    rng: &mut Xoshiro256PlusPlus,
    x: &mut [f32],
) -> Result<(), String> {
    let cover = input.cover();
    if let Some(obstacle) = cover.obstacle() {
        return Err(obstacle);
    }
    for row in x.chunks_exact_mut(input.dim()) {
        let mut tries = 0u64;
        loop {
            let cell = cover.draw(rng, row);
            if cover.holds(input.constraints(), cell, row) {
                break;
            }
            tries += 1;
            if tries >= crate::cover::MAX_REJECTIONS {
                return Err(format!(
                    "{tries} draws in a row missed the input polytope (it is too thin to \
                     sample: {} cells, proven acceptance {:.3e})",
                    cover.cells(),
                    cover.acceptance()
                ));
            }
        }
    }
    Ok(())
}

/// Fills the rows of `x` with uniform samples of the input set `region`, drawn from `rng`: the
/// box mapped as the estimator maps it, a polytope by exact rejection from its cover. What the
/// learners' property loss trains on.
pub fn sample_region(
    region: &InputRegion,
    rng: &mut Xoshiro256PlusPlus,
    x: &mut [f32],
) -> Result<(), SpecError> {
    let d = region.dim();
    if !x.len().is_multiple_of(d) {
        return Err(SpecError::Invalid(format!(
            "{} values are not whole rows of {d} inputs",
            x.len()
        )));
    }
    if region.is_box() {
        let b = region.bounds();
        fill_unit(rng, x);
        for row in x.chunks_exact_mut(d) {
            for ((v, l), h) in row.iter_mut().zip(b.lo()).zip(b.hi()) {
                *v = (l + *v as f64 * (h - l)) as f32;
            }
        }
        Ok(())
    } else {
        draw_polytope(region, rng, x).map_err(SpecError::Invalid)
    }
}

/// What every chunk of one call shares.
struct Call<'a, P> {
    net: &'a Network,
    properties: &'a [P],
    regions: &'a Regions,
    pairs: &'a [Pair],
    /// m: rows per pair.
    m: usize,
    /// The call's draw of the stream: chunk `c` is seeded with `chunk_seed(base, c)`.
    base: u64,
    chunk_rows: usize,
    /// Name the state in error messages (the batch estimator).
    name_states: bool,
}

impl<P: Borrow<Property>> Call<'_, P> {
    /// `message` about the property of `pair`, naming it (and the state, for the batch
    /// estimator).
    fn name_error(&self, message: String, pair: Pair) -> SpecError {
        SpecError::Argument(format!(
            "property `{}`{}: {message}",
            self.properties[pair.property].borrow().name,
            if self.name_states { format!(" (state {})", pair.state) } else { String::new() },
        ))
    }

    /// Chunk `chunk`: rows `chunk·chunk_rows ..` of the call's samples, counted into
    /// `slot.counts`.
    fn run_chunk(&self, chunk: usize, slot: &mut Slot) -> Result<(), SpecError> {
        let Call { net, properties, regions, pairs, m, base, chunk_rows, .. } = *self;
        let (n_in, n_out) = (net.inputs(), net.outputs());
        let start = chunk * chunk_rows;
        let rows = chunk_rows.min(pairs.len() * m - start);
        let Slot { x, lo, width, workspace, counts, .. } = slot;
        grow_samples(x, rows * n_in)?;
        workspace.try_reserve(net, rows).map_err(|_| {
            SpecError::Argument(format!(
                "out of memory: a chunk of {rows} samples through the {} network needs {} work \
                 values, which could not be allocated",
                net.shape_string(),
                net.work_values(rows)
            ))
        })?;
        let x = &mut x[..rows * n_in];
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(chunk_seed(base, chunk as u64));
        fill_unit(&mut rng, x);

        // (pair, first row, end row) of the chunk's rows, pair by pair.
        let segments = || {
            let mut row = 0;
            std::iter::from_fn(move || {
                (row < rows).then(|| {
                    let pair = (start + row) / m;
                    let end = ((pair + 1) * m - start).min(rows);
                    let segment = (pair, row, end);
                    row = end;
                    segment
                })
            })
        };

        let mut polytope_rng = None;
        for (pair, begin, end) in segments() {
            let input = &properties[pairs[pair].property].borrow().input;
            if !input.is_box() {
                // Polytopes draw from their own generator (seeded by the chunk, like the
                // chunk's), so that box-only calls use the stream exactly as before.
                let rng = polytope_rng.get_or_insert_with(|| {
                    Xoshiro256PlusPlus::seed_from_u64(chunk_seed(
                        base ^ POLYTOPE_STREAM,
                        chunk as u64,
                    ))
                });
                draw_polytope(input, rng, &mut x[begin * n_in..end * n_in])
                    .map_err(|e| self.name_error(e, pairs[pair]))?;
                continue;
            }
            let b = input.bounds();
            lo.clear();
            width.clear();
            for _ in 0..TILE_ROWS {
                lo.extend_from_slice(b.lo());
                width.extend(b.lo().iter().zip(b.hi()).map(|(l, h)| h - l));
            }
            map_to_box(&mut x[begin * n_in..end * n_in], lo, width);
        }

        let y = net.forward_batch(x, rows, workspace).map_err(|e| {
            SpecError::Argument(format!("the forward pass of the samples failed: {e}"))
        })?;
        if let Some(i) = y.iter().position(|v| !v.is_finite()) {
            let pair = pairs[(start + i / n_out) / m];
            return Err(SpecError::Argument(format!(
                "the network's output {} is {} at a sample of property `{}`{}: a non-finite \
                 output is neither safe nor unsafe (are the network's weights and the box's \
                 bounds finite and moderate?)",
                i % n_out,
                y[i],
                properties[pair.property].borrow().name,
                if self.name_states { format!(" (state {})", pair.state) } else { String::new() },
            )));
        }
        for (pair, begin, end) in segments() {
            let property = pairs[pair].property;
            counts[pair] += count_unsafe(regions, property, &y[begin * n_out..end * n_out], n_out);
        }
        Ok(())
    }
}

impl Sampler {
    fn new(samples: usize, seed: u64) -> Result<Self, SpecError> {
        if samples == 0 {
            return Err(SpecError::Argument("the sample count must be at least 1".into()));
        }
        Ok(Sampler {
            samples,
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
            pairs: Vec::new(),
            counts: Vec::new(),
            regions: Regions::default(),
            slots: vec![Slot::default()],
            name_states: false,
        })
    }

    /// Samples every pair of `self.pairs` (`m` rows each) and leaves the unsafe counts in
    /// `self.counts`. Draws one value of the stream per call, whatever the pairs.
    fn run<P: Borrow<Property> + Sync>(
        &mut self,
        net: &Network,
        properties: &[P],
    ) -> Result<(), SpecError> {
        let base = self.rng.next_u64();
        let Sampler { samples: m, pairs, counts, regions, slots, name_states, .. } = self;
        let m = *m;
        let total = pairs.len().checked_mul(m).ok_or_else(|| {
            SpecError::Argument(format!(
                "{} (state, property) pairs of {m} samples each are more samples than can be \
                 counted",
                pairs.len()
            ))
        })?;
        counts.clear();
        counts.resize(pairs.len(), 0);
        if total == 0 {
            return Ok(());
        }
        regions.prepare(properties, pairs);
        let rows = chunk_rows(net.inputs(), net.outputs());
        let chunks = total.div_ceil(rows);
        let threads =
            if total < PARALLEL_FROM { 1 } else { rayon::current_num_threads().clamp(1, chunks) };
        while slots.len() < threads {
            slots.push(Slot::with_rows(rows, net.inputs())?);
        }
        for slot in &mut slots[..threads] {
            slot.counts.clear();
            slot.counts.resize(pairs.len(), 0);
            slot.error = None;
        }
        let call = Call {
            net,
            properties,
            regions,
            pairs,
            m,
            base,
            chunk_rows: rows,
            name_states: *name_states,
        };
        if threads == 1 {
            let slot = &mut slots[0];
            for c in 0..chunks {
                call.run_chunk(c, slot)?;
            }
        } else {
            // Each thread claims the next chunk until none is left. A chunk's samples depend
            // only on its index and the counts are integer sums, so who runs which chunk does
            // not change the result; every chunk runs, so the reported error (that of the
            // lowest chunk) does not depend on timing either.
            let next = AtomicUsize::new(0);
            slots[..threads].par_iter_mut().for_each(|slot| loop {
                let c = next.fetch_add(1, Ordering::Relaxed);
                if c >= chunks {
                    break;
                }
                if let Err(e) = call.run_chunk(c, slot) {
                    slot.error.get_or_insert((c, e));
                }
            });
            let first =
                slots[..threads].iter_mut().filter_map(|s| s.error.take()).min_by_key(|(c, _)| *c);
            if let Some((_, e)) = first {
                return Err(e);
            }
        }
        for slot in &slots[..threads] {
            for (total, c) in counts.iter_mut().zip(&slot.counts) {
                *total += c;
            }
        }
        Ok(())
    }
}

/// Errors unless `property` fits a network with `inputs` inputs and `outputs` outputs and its
/// bounds are numbers the network's f32 inputs can hold.
fn check_property(property: &Property, inputs: usize, outputs: usize) -> Result<(), SpecError> {
    property.check_dims(inputs, outputs)?;
    let range = f32::MAX as f64;
    let input = property.input.bounds();
    let bounds = input.lo().iter().zip(input.hi());
    if let Some((i, (l, h))) =
        bounds.enumerate().find(|(_, (l, h))| !(-range <= **l && **h <= range))
    {
        return Err(SpecError::Invalid(format!(
            "property `{}`: input {i} has bounds [{l}, {h}], beyond the range of the network's \
             f32 inputs (±{range:e})",
            property.name
        )));
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// One state.

/// Reusable estimator for one state at a time: owns its sample buffers, network workspace and
/// random stream, so that [`ViolationEstimator::penalty`] allocates no buffer after the first
/// call (`gemm` still allocates and frees small packing buffers inside each product of a
/// policy-sized layer). Every call draws one value of the stream, so [`ViolationEstimator::estimate`] and
/// [`ViolationEstimator::penalty`] give the same violation from the same stream position.
pub struct ViolationEstimator {
    sampler: Sampler,
}

/// Errors unless the state and every property fit the network.
fn check_inputs(
    net: &Network,
    state: Option<&[f32]>,
    properties: &[Property],
) -> Result<(), SpecError> {
    if let Some(s) = state {
        if s.len() != net.inputs() {
            return Err(SpecError::Argument(format!(
                "the state has {} values but the network has {} inputs",
                s.len(),
                net.inputs()
            )));
        }
        if let Some(i) = s.iter().position(|v| !v.is_finite()) {
            return Err(SpecError::Argument(format!(
                "state value {i} is {}, expected a finite number",
                s[i]
            )));
        }
    }
    properties.iter().try_for_each(|p| check_property(p, net.inputs(), net.outputs()))
}

impl ViolationEstimator {
    /// An estimator drawing `samples` points per active property, its stream seeded by `seed`.
    pub fn new(samples: usize, seed: u64) -> Result<Self, SpecError> {
        Ok(ViolationEstimator { sampler: Sampler::new(samples, seed)? })
    }

    /// m: samples per active property.
    pub fn samples(&self) -> usize {
        self.sampler.samples
    }

    /// Lists the properties active at `state` (all of them when `state` is `None`) and
    /// samples them, leaving one count per active property in `self.sampler.counts`.
    fn sample(
        &mut self,
        net: &Network,
        state: Option<&[f32]>,
        properties: &[Property],
    ) -> Result<(), SpecError> {
        check_inputs(net, state, properties)?;
        let pairs = &mut self.sampler.pairs;
        pairs.clear();
        pairs.extend(
            (0..properties.len())
                .filter(|&k| state.is_none_or(|s| properties[k].input.contains(s)))
                .map(|property| Pair { state: 0, property }),
        );
        self.sampler.run(net, properties)
    }

    /// Algorithm 1: the properties whose box contains `state` (all of them when `state` is
    /// `None`, the verifier's setting) are sampled over their whole box.
    pub fn estimate(
        &mut self,
        net: &Network,
        state: Option<&[f32]>,
        properties: &[Property],
    ) -> Result<Estimate, SpecError> {
        self.sample(net, state, properties)?;
        let m = self.sampler.samples as u64;
        let active: Vec<PropertyEstimate> = self
            .sampler
            .pairs
            .iter()
            .zip(&self.sampler.counts)
            .map(|(pair, &violations)| PropertyEstimate {
                index: pair.property,
                name: properties[pair.property].name.clone(),
                samples: m,
                violations,
                violation: violations as f64 / m as f64,
            })
            .collect();
        let samples = m * active.len() as u64;
        let violations: u64 = self.sampler.counts.iter().sum();
        Ok(Estimate {
            violation: if samples == 0 { 0.0 } else { violations as f64 / samples as f64 },
            samples,
            violations,
            active,
        })
    }

    /// The violation alone — the reward penalty of a training step — without building an
    /// [`Estimate`]: the same number as `estimate(..).violation` for the same stream position.
    pub fn penalty(
        &mut self,
        net: &Network,
        state: &[f32],
        properties: &[Property],
    ) -> Result<f64, SpecError> {
        self.sample(net, Some(state), properties)?;
        let samples = (self.sampler.samples * self.sampler.pairs.len()) as f64;
        let violations: u64 = self.sampler.counts.iter().sum();
        Ok(if samples == 0.0 { 0.0 } else { violations as f64 / samples })
    }
}

// ---------------------------------------------------------------------------------------------
// A batch of states.

/// Algorithm 1 for a batch of states: prepared once for a network shape (dimension checks,
/// buffers), then one [`BatchEstimator::penalties`] call per vectorised step. Its buffers are
/// allocated once: a call allocates only when it has more active pairs or rayon threads than
/// every call before (and `gemm` allocates and frees small packing buffers inside each
/// product of a policy-sized layer, which `vigil-nn` does not control).
///
/// ```
/// use vigil_nn::{Activation, Init, Network};
/// use vigil_spec::{BatchEstimator, BoxRegion, OutputRegion, Property};
///
/// let net = Network::random(&[2, 8, 2], Activation::Relu, Activation::Identity,
///                           Init::Orthogonal { gain: 1.0 }, 1);
/// let left = Property::new("left", BoxRegion::new(vec![0.0, 0.0], vec![0.5, 1.0])?,
///                          OutputRegion::argmax_is(2, 0)?);
/// let mut est = BatchEstimator::new(2, 2, 100, 7)?;
/// est.check(&left)?;
/// let states = [0.25, 0.5, /* */ 0.75, 0.5]; // two states, the first inside `left`
/// let (mut violation, mut active) = ([0.0f32; 2], [0u32; 2]);
/// est.penalties(&net, &states, &[left], &mut violation, &mut active)?;
/// assert_eq!(active, [1, 0]);
/// assert_eq!(violation[1], 0.0);
/// # Ok::<(), vigil_spec::SpecError>(())
/// ```
pub struct BatchEstimator {
    inputs: usize,
    outputs: usize,
    sampler: Sampler,
}

impl BatchEstimator {
    /// An estimator for networks with `inputs` inputs and `outputs` outputs, drawing `samples`
    /// uniform points per active (state, property) pair from a stream seeded by `seed`.
    ///
    /// Also pays the one-off costs a first call would otherwise pay: the calling thread's
    /// sample buffer for a full chunk is allocated and written, and `gemm`'s process-wide
    /// start-up is run once per process.
    pub fn new(
        inputs: usize,
        outputs: usize,
        samples: usize,
        seed: u64,
    ) -> Result<Self, SpecError> {
        if inputs == 0 || outputs == 0 {
            return Err(SpecError::Argument(format!(
                "a batch estimator needs at least one input and one output, got {inputs} and \
                 {outputs}"
            )));
        }
        let mut sampler = Sampler::new(samples, seed)?;
        sampler.name_states = true;
        sampler.slots[0].reserve(chunk_rows(inputs, outputs), inputs)?;
        Ok(BatchEstimator { inputs, outputs, sampler })
    }

    /// Inputs of the networks this estimator is prepared for.
    pub fn inputs(&self) -> usize {
        self.inputs
    }

    /// Outputs of the networks this estimator is prepared for.
    pub fn outputs(&self) -> usize {
        self.outputs
    }

    /// m: samples per active (state, property) pair.
    pub fn samples(&self) -> usize {
        self.sampler.samples
    }

    /// Errors unless `property` fits this estimator: its box has `inputs` dimensions with
    /// bounds inside the f32 range, its unsafe region constrains `outputs` outputs. Call it
    /// once when a property is created or loaded; [`BatchEstimator::penalties`] then only
    /// re-checks the two dimensions (so a property never checked is an error, never a panic).
    pub fn check(&self, property: &Property) -> Result<(), SpecError> {
        check_property(property, self.inputs, self.outputs)
    }

    /// For each of the `n = states.len() / inputs` states (row-major): the mean sampled
    /// violation over the properties whose box contains it (0 when none) to `violation[i]`,
    /// and the number of those properties to `active[i]`.
    ///
    /// `properties` is the current list (`&[Property]`, `&[&Property]`, …): it may change
    /// from call to call, as an online-property store adds and evicts. All samples of all
    /// active pairs of the call go through one chunked batched forward pass (module docs).
    ///
    /// Errors if the network or a property does not fit the estimator, a state value is not
    /// finite, `violation`/`active` do not hold `n` values, or the network's output is not
    /// finite at some sample. On error `violation` and `active` are left unspecified.
    pub fn penalties<P: Borrow<Property> + Sync>(
        &mut self,
        net: &Network,
        states: &[f32],
        properties: &[P],
        violation: &mut [f32],
        active: &mut [u32],
    ) -> Result<(), SpecError> {
        let (inputs, outputs) = (self.inputs, self.outputs);
        if net.inputs() != inputs || net.outputs() != outputs {
            return Err(SpecError::Argument(format!(
                "the network has {} inputs and {} outputs but the estimator was prepared for {} \
                 and {}",
                net.inputs(),
                net.outputs(),
                inputs,
                outputs
            )));
        }
        if !states.len().is_multiple_of(inputs) {
            return Err(SpecError::Argument(format!(
                "the states hold {} values, not a multiple of the network's {inputs} inputs",
                states.len()
            )));
        }
        let n = states.len() / inputs;
        if violation.len() != n || active.len() != n {
            return Err(SpecError::Argument(format!(
                "{n} states but room for {} violations and {} active counts",
                violation.len(),
                active.len()
            )));
        }
        if let Some(i) = states.iter().position(|v| !v.is_finite()) {
            return Err(SpecError::Argument(format!(
                "state {} value {} is {}, expected a finite number",
                i / inputs,
                i % inputs,
                states[i]
            )));
        }
        for p in properties {
            p.borrow().check_dims(inputs, outputs)?;
        }

        let pairs = &mut self.sampler.pairs;
        pairs.clear();
        for (state, s) in states.chunks_exact(inputs).enumerate() {
            for (property, p) in properties.iter().enumerate() {
                if p.borrow().input.contains(s) {
                    pairs.push(Pair { state, property });
                }
            }
        }
        self.sampler.run(net, properties)?;
        self.means_over_first(usize::MAX, violation, Some(active));
        Ok(())
    }

    /// After [`BatchEstimator::penalties`]: the same mean violation of each state over the first
    /// `k` properties of that call only (0 where none of them is active), from the same samples.
    /// A run whose penalty counts more properties than the task's hard-coded ones (the first `k`)
    /// logs this beside its own, so its violation compares with every other run's.
    pub fn violation_over_first(&self, k: usize, violation: &mut [f32]) {
        self.means_over_first(k, violation, None);
    }

    /// Per state of the last call: the mean violation over its active pairs whose property is
    /// among the first `k`, and (when asked) how many those are.
    fn means_over_first(&self, k: usize, violation: &mut [f32], mut active: Option<&mut [u32]>) {
        violation.fill(0.0);
        if let Some(active) = active.as_deref_mut() {
            active.fill(0);
        }
        let m = self.sampler.samples as f64;
        let (pairs, counts) = (&self.sampler.pairs, &self.sampler.counts);
        let mut j = 0;
        while j < pairs.len() {
            let state = pairs[j].state;
            let end = j + pairs[j..].iter().take_while(|p| p.state == state).count();
            // Within a state the pairs are in property order.
            let n = pairs[j..end].iter().take_while(|p| p.property < k).count();
            if n > 0 && state < violation.len() {
                let unsafe_samples: u64 = counts[j..j + n].iter().sum();
                violation[state] = (unsafe_samples as f64 / (m * n as f64)) as f32;
                if let Some(active) = active.as_deref_mut() {
                    active[state] = u32::try_from(n).unwrap_or(u32::MAX);
                }
            }
            j = end;
        }
    }
}

impl std::fmt::Debug for BatchEstimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BatchEstimator")
            .field("inputs", &self.inputs)
            .field("outputs", &self.outputs)
            .field("samples", &self.sampler.samples)
            .finish_non_exhaustive()
    }
}

impl std::fmt::Debug for ViolationEstimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ViolationEstimator")
            .field("samples", &self.sampler.samples)
            .finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{BoxRegion, Conjunction, Halfspace, OutputRegion};

    #[test]
    fn wide_networks_get_shorter_chunks() {
        assert_eq!(chunk_rows(13, 6), CHUNK);
        assert_eq!(chunk_rows(64, 64), CHUNK);
        assert_eq!(chunk_rows(4096, 6), 32);
        assert_eq!(chunk_rows(1 << 20, 2), 1);
    }

    /// The sparse regions give `OutputRegion::contains`'s verdict on every output, ties,
    /// zeros and extreme magnitudes included.
    #[test]
    fn sparse_regions_agree_with_contains() {
        let custom = OutputRegion::new(
            3,
            vec![
                Conjunction {
                    rows: vec![
                        Halfspace { coeffs: vec![0.5, 0.0, -2.0], rhs: 0.25 },
                        Halfspace { coeffs: vec![0.0, 0.0, 0.0], rhs: 0.0 },
                    ],
                },
                Conjunction { rows: vec![Halfspace { coeffs: vec![0.0, 1.0, 0.0], rhs: -1.0 }] },
            ],
        )
        .unwrap();
        let regions = [
            OutputRegion::argmax_is(3, 1).unwrap(),
            OutputRegion::argmax_in(3, &[0, 2]).unwrap(),
            OutputRegion::near(&[0.5, -0.5, 0.0], 0.25).unwrap(),
            custom,
        ];
        let unit = BoxRegion::new(vec![0.0], vec![1.0]).unwrap();
        let props: Vec<Property> =
            regions.iter().map(|r| Property::new("p", unit.clone(), r.clone())).collect();
        let pairs: Vec<Pair> =
            (0..props.len()).map(|property| Pair { state: 0, property }).collect();
        let mut sparse = Regions::default();
        sparse.prepare(&props, &pairs);

        let values = [0.0f32, -0.0, 0.25, 0.5, -0.5, 1.0, -1.0, 1e-40, 3e38, -3e38, 0.125];
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        for i in 0..40_000 {
            // Half from a set rich in ties and extremes, half random finite f32 bit patterns.
            let y: Vec<f32> = (0..3)
                .map(|_| loop {
                    let r = rng.next_u64();
                    let v = if i % 2 == 0 {
                        values[(r % values.len() as u64) as usize]
                    } else {
                        f32::from_bits(r as u32)
                    };
                    if v.is_finite() {
                        break v;
                    }
                })
                .collect();
            for (k, p) in props.iter().enumerate() {
                assert_eq!(sparse.contains(k, &y), p.unsafe_region.contains(&y), "{k} {y:?}");
            }
        }
    }
}
