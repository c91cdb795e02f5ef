//! Exact uniform sampling from a polytope (a box cut by linear input constraints).
//!
//! **Why rejection, and from what.** Rejection sampling — draw uniformly from a set that
//! contains the polytope, keep the draws inside it — gives exact, independent uniform samples,
//! so the Clopper–Pearson intervals of the estimator stay valid. (Hit-and-run and other Markov
//! chain samplers are cheaper for thin polytopes in many dimensions, but their samples are
//! correlated and only asymptotically uniform, so a binomial interval over them would not hold.)
//! Rejection from the bounding box is enough while the polytope fills a fair part of it;
//! task-level constraints such as `x3 − x7 <= 0` cut a box in half. For thinner polytopes the
//! draws come from a finer **cover**: a partition of the box into cells, built once per property
//! by bisecting the cells that straddle a constraint, where a cell that violates some constraint
//! everywhere is dropped. A cell is chosen with probability proportional to its volume and a
//! point is drawn uniformly in it: that is a uniform draw from the union of the cells, which
//! contains the polytope, so rejection from it is still exact.
//!
//! The cover is refined until the cells proven wholly inside the polytope make up at least
//! [`TARGET`] of its volume (so the acceptance rate is at least that), or it has
//! [`MAX_CELLS`] cells. Every accepted point is tested against every constraint, in cells
//! proven inside too: the classification only steers the refinement, it never decides a
//! sample, so rounding in it cannot bias the samples. Cells are dropped only with a margin for
//! rounding, so no part of the polytope is ever dropped.
//!
//! Each cell keeps the constraints that straddle it: a child is tested only against its
//! parent's (the others hold over the parent, so over the child), and a draw is tested against
//! its cell's first, where a rejection is decided. Acceptance still needs every constraint.
//!
//! **Too thin to sample.** Once built, a pilot of at most [`PILOT_DRAWS`] draws (seeded by a
//! constant, so the verdict is the property's, not the call's) counts how many land in the
//! polytope. Fewer than [`PILOT_HITS`] means an acceptance below about 2.4·10⁻⁴ — more than
//! ~4,000 draws per sample — and the polytope is refused as too thin at once, after a bounded
//! number of rejections, instead of after minutes of sampling.
//!
//! Volumes are over the box's free dimensions (fixed inputs stay fixed).

use crate::property::{BoxRegion, Halfspace, Place};
use rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::cmp::Ordering;
use std::collections::BinaryHeap;
use vigil_nn::rng::uniform01;

/// The acceptance rate (proven-inside volume over cover volume) the cover is refined to.
pub const TARGET: f64 = 0.5;
/// Most cells of one cover.
pub const MAX_CELLS: usize = 4096;
/// Consecutive rejections after which a sample is given up (the polytope is empty or has
/// volume far below what the cover can resolve).
pub const MAX_REJECTIONS: u64 = 1 << 20;
/// Most draws of the pilot that decides whether a polytope can be sampled.
pub const PILOT_DRAWS: u64 = 1 << 16;
/// Pilot draws that must land in the polytope for it to be sampled (the pilot stops there).
pub const PILOT_HITS: u64 = 16;
/// Seed of the pilot's draws.
const PILOT_SEED: u64 = 0x7069_6C6F_7420_6472;

/// A partition of (a superset of the polytope within) the box, with cumulative cell volumes.
#[derive(Clone, Debug)]
pub(crate) struct Cover {
    dims: usize,
    /// Lower corners and widths of the cells, `dims` values each.
    lo: Vec<f64>,
    width: Vec<f64>,
    /// Running sum of the cells' (free-dimension) volumes.
    cum: Vec<f64>,
    /// The constraints straddling cell `k`: `straddling[starts[k]..starts[k + 1]]`.
    straddling: Vec<u32>,
    starts: Vec<usize>,
    /// Proven-inside volume over cover volume: a lower bound on the acceptance rate.
    acceptance: f64,
    /// The pilot's draws and how many of them landed in the polytope.
    pilot: (u64, u64),
}

/// A cell being refined: its box, volume (a fraction of the box's), creation order and the
/// constraints that straddle it.
struct Cell {
    lo: Vec<f64>,
    hi: Vec<f64>,
    vol: f64,
    seq: usize,
    rows: Vec<u32>,
}

/// The cells of a cover being built: finished ones, straddling ones to refine, and the
/// proven-inside and total volumes.
struct Builder<'a> {
    rows: &'a [Halfspace],
    done: Vec<Cell>,
    open: BinaryHeap<ByVolume>,
    inside: f64,
    total: f64,
}

impl Builder<'_> {
    /// Files a new cell, whose constraints other than `parent_rows` are known to hold over it:
    /// dropped when outside, finished when inside, to refine otherwise.
    fn admit(&mut self, mut cell: Cell, parent_rows: &[u32]) {
        match place(self.rows, parent_rows, &cell.lo, &cell.hi, &mut cell.rows) {
            Place::Empty => {}
            Place::Inside => {
                self.inside += cell.vol;
                self.total += cell.vol;
                self.done.push(cell);
            }
            Place::Straddles => {
                self.total += cell.vol;
                self.open.push(ByVolume(cell));
            }
        }
    }
}

/// Straddling cells, largest first (then oldest).
struct ByVolume(Cell);

impl PartialEq for ByVolume {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for ByVolume {}
impl PartialOrd for ByVolume {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for ByVolume {
    fn cmp(&self, other: &Self) -> Ordering {
        self.0.vol.total_cmp(&other.0.vol).then_with(|| other.0.seq.cmp(&self.0.seq))
    }
}

/// [`Halfspace::place`] over the rows `among` of `rows`, writing the straddling ones to
/// `straddling`.
fn place(
    rows: &[Halfspace],
    among: &[u32],
    lo: &[f64],
    hi: &[f64],
    straddling: &mut Vec<u32>,
) -> Place {
    straddling.clear();
    for &k in among {
        let row = &rows[k as usize];
        let (min, max, err) = row.range_over(lo, hi);
        if min - err > row.rhs {
            return Place::Empty;
        }
        if max + err > row.rhs {
            straddling.push(k);
        }
    }
    if straddling.is_empty() {
        Place::Inside
    } else {
        Place::Straddles
    }
}

/// Volume of a cell over the free dimensions of the box (`full` holds the box's widths).
fn volume(lo: &[f64], hi: &[f64], full: &[f64]) -> f64 {
    lo.iter().zip(hi).zip(full).filter(|(_, w)| **w > 0.0).map(|((l, h), w)| (h - l) / w).product()
}

impl Cover {
    /// The cover of `bounds` cut by `rows` (module docs).
    pub(crate) fn build(bounds: &BoxRegion, rows: &[Halfspace]) -> Cover {
        let dims = bounds.dim();
        let full: Vec<f64> = bounds.lo().iter().zip(bounds.hi()).map(|(l, h)| h - l).collect();
        let mut b =
            Builder { rows, done: Vec::new(), open: BinaryHeap::new(), inside: 0.0, total: 0.0 };
        let all: Vec<u32> = (0..rows.len() as u32).collect();
        let root = Cell {
            lo: bounds.lo().to_vec(),
            hi: bounds.hi().to_vec(),
            vol: 1.0,
            seq: 0,
            rows: Vec::new(),
        };
        b.admit(root, &all);
        let mut seq = 1;
        while let Some(ByVolume(cell)) = b.open.pop() {
            let cells = b.done.len() + b.open.len() + 1;
            if b.inside >= TARGET * b.total || cells + 1 > MAX_CELLS {
                b.open.push(ByVolume(cell));
                break;
            }
            // Bisect along the dimension the constraints vary most over.
            let mut best = (usize::MAX, 0.0);
            for i in 0..dims {
                let w = cell.hi[i] - cell.lo[i];
                let score: f64 =
                    cell.rows.iter().map(|&k| rows[k as usize].coeffs[i].abs() * w).sum();
                if score > best.1 && cell.lo[i] < 0.5 * (cell.lo[i] + cell.hi[i]) {
                    best = (i, score);
                }
            }
            if best.0 == usize::MAX {
                // Nothing left to split at f64 precision: keep the cell as it is.
                b.done.push(cell);
                continue;
            }
            let d = best.0;
            let mid = 0.5 * (cell.lo[d] + cell.hi[d]);
            b.total -= cell.vol;
            let (mut a_hi, mut b_lo) = (cell.hi.clone(), cell.lo.clone());
            a_hi[d] = mid;
            b_lo[d] = mid;
            let vol_a = volume(&cell.lo, &a_hi, &full);
            let vol_b = volume(&b_lo, &cell.hi, &full);
            let parent = cell.rows;
            b.admit(Cell { lo: cell.lo, hi: a_hi, vol: vol_a, seq, rows: Vec::new() }, &parent);
            let second = Cell { lo: b_lo, hi: cell.hi, vol: vol_b, seq: seq + 1, rows: Vec::new() };
            b.admit(second, &parent);
            seq += 2;
        }
        let Builder { mut done, open, inside, total, .. } = b;
        done.extend(open.into_iter().map(|c| c.0));
        // Cells in creation order, so the cover does not depend on the heap's layout.
        done.sort_by_key(|c| c.seq);
        let mut cover = Cover {
            dims,
            lo: Vec::with_capacity(done.len() * dims),
            width: Vec::with_capacity(done.len() * dims),
            cum: Vec::with_capacity(done.len()),
            straddling: Vec::new(),
            starts: vec![0],
            acceptance: if total > 0.0 { inside / total } else { 0.0 },
            pilot: (0, 0),
        };
        let mut acc = 0.0;
        for c in &done {
            cover.lo.extend_from_slice(&c.lo);
            cover.width.extend(c.lo.iter().zip(&c.hi).map(|(l, h)| h - l));
            acc += c.vol;
            cover.cum.push(acc);
            cover.straddling.extend_from_slice(&c.rows);
            cover.starts.push(cover.straddling.len());
        }
        if !cover.is_empty() {
            cover.pilot = cover.run_pilot(rows);
        }
        cover
    }

    /// Draws from the cover until [`PILOT_HITS`] land in the polytope or [`PILOT_DRAWS`] are
    /// spent: (draws, hits).
    fn run_pilot(&self, rows: &[Halfspace]) -> (u64, u64) {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(PILOT_SEED);
        let mut x = vec![0.0f32; self.dims];
        let (mut draws, mut hits) = (0, 0);
        while draws < PILOT_DRAWS && hits < PILOT_HITS {
            let k = self.draw(&mut rng, &mut x);
            draws += 1;
            hits += u64::from(self.holds(rows, k, &x));
        }
        (draws, hits)
    }

    /// Why the polytope cannot be sampled (empty, or too thin by the pilot), if it cannot.
    pub(crate) fn obstacle(&self) -> Option<String> {
        let (draws, hits) = self.pilot;
        if self.is_empty() {
            Some(
                "no point of the input box satisfies the input constraints (the polytope is \
                 empty)"
                    .into(),
            )
        } else if hits < PILOT_HITS {
            Some(format!(
                "the input polytope is too thin to sample exactly: {hits} of {draws} uniform \
                 draws from its cover of {} cells satisfy every constraint (at least \
                 {PILOT_HITS} needed, an acceptance of about {:.1e}; it may be empty)",
                self.cells(),
                PILOT_HITS as f64 / PILOT_DRAWS as f64
            ))
        } else {
            None
        }
    }

    /// Whether the point `x`, drawn in cell `k`, satisfies every row: the cell's straddling
    /// rows first (where a rejection is decided), then all of them.
    pub(crate) fn holds(&self, rows: &[Halfspace], k: usize, x: &[f32]) -> bool {
        let inside = |r: &Halfspace| r.value(x) <= r.rhs;
        let straddling = &self.straddling[self.starts[k]..self.starts[k + 1]];
        straddling.iter().all(|&i| inside(&rows[i as usize])) && rows.iter().all(inside)
    }

    /// Whether no cell is left: the constraints are contradictory over the box.
    pub(crate) fn is_empty(&self) -> bool {
        self.cum.is_empty()
    }

    /// Number of cells.
    pub(crate) fn cells(&self) -> usize {
        self.cum.len()
    }

    /// The proven lower bound on the acceptance rate.
    pub(crate) fn acceptance(&self) -> f64 {
        self.acceptance
    }

    /// Writes one uniform point of the cover, rounded to f32, into `x` (the cover must not be
    /// empty), and returns its cell.
    pub(crate) fn draw(&self, rng: &mut Xoshiro256PlusPlus, x: &mut [f32]) -> usize {
        let total = *self.cum.last().expect("a non-empty cover");
        let pick = uniform01(rng) * total;
        let k = self.cum.partition_point(|&c| c <= pick).min(self.cum.len() - 1);
        let (lo, w) = (&self.lo[k * self.dims..], &self.width[k * self.dims..]);
        for ((v, l), w) in x.iter_mut().zip(lo).zip(w) {
            *v = (l + uniform01(rng) * w) as f32;
        }
        k
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(coeffs: &[f64], rhs: f64) -> Halfspace {
        Halfspace { coeffs: coeffs.to_vec(), rhs }
    }

    #[test]
    fn a_half_square_is_refined_to_the_target_acceptance() {
        let b = BoxRegion::new(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap();
        let c = Cover::build(&b, &[row(&[1.0, -1.0], 0.0)]);
        assert!(c.acceptance() >= TARGET && c.cells() > 1, "{} {}", c.acceptance(), c.cells());
        // The cells cover at least the half square and at most the square.
        let total = *c.cum.last().unwrap();
        assert!((0.5..=1.0).contains(&total), "{total}");
    }

    #[test]
    fn a_thin_sliver_gets_many_cells_and_an_empty_one_none() {
        let b = BoxRegion::new(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap();
        // x0 + x1 <= 0.02: a triangle of area 2e-4.
        let c = Cover::build(&b, &[row(&[1.0, 1.0], 0.02)]);
        let total = *c.cum.last().unwrap();
        assert!(total < 0.01, "cover volume {total}");
        let empty = Cover::build(&b, &[row(&[1.0, 1.0], -0.5)]);
        assert!(empty.is_empty());
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let mut x = [0.0f32; 2];
        for _ in 0..1000 {
            c.draw(&mut rng, &mut x);
            assert!(x.iter().all(|v| (0.0..=1.0).contains(v)));
        }
    }

    #[test]
    fn the_pilot_passes_a_resolved_sliver_and_refuses_a_slab_the_cells_cannot_follow() {
        let b = BoxRegion::new(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap();
        let sliver = Cover::build(&b, &[row(&[1.0, 1.0], 0.02)]);
        assert_eq!(sliver.obstacle(), None);
        assert_eq!(sliver.pilot.1, PILOT_HITS);
        // A diagonal slab 1e-5 wide in ten dimensions: ~1e-5 of the box, far below what 4096
        // axis-aligned cells can follow.
        let b = BoxRegion::new(vec![0.0; 10], vec![1.0; 10]).unwrap();
        let slab = [row(&[1.0; 10], 5.00001), row(&[-1.0; 10], -5.0)];
        let thin = Cover::build(&b, &slab);
        let message = thin.obstacle().expect("too thin");
        assert!(message.contains("too thin") && message.contains("of 65536"), "{message}");
        assert_eq!(thin.pilot.0, PILOT_DRAWS);
    }
}
