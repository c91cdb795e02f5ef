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
//! Volumes are over the box's free dimensions (fixed inputs stay fixed).

use crate::property::{BoxRegion, Halfspace, Place};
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

/// A partition of (a superset of the polytope within) the box, with cumulative cell volumes.
#[derive(Clone, Debug)]
pub(crate) struct Cover {
    dims: usize,
    /// Lower corners and widths of the cells, `dims` values each.
    lo: Vec<f64>,
    width: Vec<f64>,
    /// Running sum of the cells' (free-dimension) volumes.
    cum: Vec<f64>,
    /// Proven-inside volume over cover volume: a lower bound on the acceptance rate.
    acceptance: f64,
}

/// A cell being refined: its box, volume (a fraction of the box's) and creation order.
struct Cell {
    lo: Vec<f64>,
    hi: Vec<f64>,
    vol: f64,
    seq: usize,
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
    /// Files a new cell: dropped when outside, finished when inside, to refine otherwise.
    fn admit(&mut self, cell: Cell) {
        match Halfspace::place(self.rows, &cell.lo, &cell.hi) {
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
        b.admit(Cell { lo: bounds.lo().to_vec(), hi: bounds.hi().to_vec(), vol: 1.0, seq: 0 });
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
                let score: f64 = rows.iter().map(|r| r.coeffs[i].abs() * w).sum();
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
            b.admit(Cell { lo: cell.lo, hi: a_hi, vol: vol_a, seq });
            b.admit(Cell { lo: b_lo, hi: cell.hi, vol: vol_b, seq: seq + 1 });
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
            acceptance: if total > 0.0 { inside / total } else { 0.0 },
        };
        let mut acc = 0.0;
        for c in &done {
            cover.lo.extend_from_slice(&c.lo);
            cover.width.extend(c.lo.iter().zip(&c.hi).map(|(l, h)| h - l));
            acc += c.vol;
            cover.cum.push(acc);
        }
        cover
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
    /// empty).
    pub(crate) fn draw(&self, rng: &mut Xoshiro256PlusPlus, x: &mut [f32]) {
        let total = *self.cum.last().expect("a non-empty cover");
        let pick = uniform01(rng) * total;
        let k = self.cum.partition_point(|&c| c <= pick).min(self.cum.len() - 1);
        let (lo, w) = (&self.lo[k * self.dims..], &self.width[k * self.dims..]);
        for ((v, l), w) in x.iter_mut().zip(lo).zip(w) {
            *v = (l + uniform01(rng) * w) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::SeedableRng;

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
}
