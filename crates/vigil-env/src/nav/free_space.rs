//! The free space where starts and goals are drawn: a grid of cells that may hold a point with
//! the spawn clearance, built once per task. A sample picks a kept cell uniformly, a uniform
//! point inside it, and rejects the point unless it has the clearance — a uniform point of
//! the free space (the grid only saves rejections, it does not change the distribution).
//!
//! Cells are [`FREE_CELL`] = 0.05 m squares while the arena needs at most [`MAX_FREE_CELLS`] of
//! them (arenas up to 12.8 m a side); a larger arena gets larger cells (a side doubled, the
//! longer axis first, until the grid fits), so that building the grid costs the same for any
//! area and a reset keeps its speed.

use super::config::TaskConfig;
use super::geometry::{clearance, Obstacles};
use crate::EnvError;
use std::sync::Arc;

/// Side of the cells of the free-space grid in metres, in arenas small enough for
/// [`MAX_FREE_CELLS`] of them.
pub const FREE_CELL: f64 = 0.05;

/// Most cells of the free-space grid: 2¹⁶ (1 MB), whatever the arena's area.
pub const MAX_FREE_CELLS: usize = 1 << 16;

/// The grid: kept cells (lower-left corners) of `cell[0]` × `cell[1]` metres, and a point with
/// the clearance from every static obstacle (the last-resort sample).
#[derive(Clone, Debug)]
pub(super) struct FreeSpace {
    pub cell: [f64; 2],
    pub cells: Arc<[[f64; 2]]>,
    pub fallback: [f64; 2],
}

/// Cell sides for a `width` × `height` arena: [`FREE_CELL`] squares when at most
/// [`MAX_FREE_CELLS`] cover it, otherwise doubled until they do.
pub fn cell_sides(width: f64, height: f64) -> [f64; 2] {
    let mut cell = [FREE_CELL; 2];
    let count = |c: &[f64; 2]| (width / c[0]).ceil() * (height / c[1]).ceil();
    while count(&cell) > MAX_FREE_CELLS as f64 {
        let (nx, ny) = ((width / cell[0]).ceil(), (height / cell[1]).ceil());
        if nx >= ny {
            cell[0] *= 2.0;
        } else {
            cell[1] *= 2.0;
        }
    }
    cell
}

/// Half the diagonal of a cell: the farthest a point of the cell lies from its centre.
fn half_diagonal(cell: [f64; 2]) -> f64 {
    if cell[0] == cell[1] {
        cell[0] * std::f64::consts::FRAC_1_SQRT_2
    } else {
        0.5 * libm::hypot(cell[0], cell[1])
    }
}

/// The grid of a validated task with static obstacles `statics`.
///
/// # Errors
/// [`EnvError::Config`] on `arena` when no point of the arena has the spawn clearance.
pub(super) fn build(cfg: &TaskConfig, statics: &Obstacles) -> Result<FreeSpace, EnvError> {
    let (hw, hh) = (cfg.arena.width / 2.0, cfg.arena.height / 2.0);
    let clear = cfg.episode.spawn_clearance;
    let cell = cell_sides(cfg.arena.width, cfg.arena.height);
    let half_diag = half_diagonal(cell);
    let (nx, ny) =
        ((cfg.arena.width / cell[0]).ceil() as usize, (cfg.arena.height / cell[1]).ceil() as usize);
    // Keep every cell that may contain a point with the clearance (the clearance changes by at
    // most the distance moved).
    let mut cells = Vec::new();
    let mut fallback = None;
    for i in 0..nx {
        for j in 0..ny {
            let x0 = -hw + i as f64 * cell[0];
            let y0 = -hh + j as f64 * cell[1];
            let (cx, cy) = (x0 + cell[0] / 2.0, y0 + cell[1] / 2.0);
            let d = clearance(cx, cy, hw, hh, statics);
            if d >= clear - half_diag {
                cells.push([x0, y0]);
            }
            if d >= clear && fallback.is_none() {
                fallback = Some([cx, cy]);
            }
        }
    }
    let fallback = fallback.or_else(|| refine(&cells, cell, clear, hw, hh, statics));
    let Some(fallback) = fallback else {
        return Err(EnvError::Config {
            origin: cfg.origin.clone(),
            line: 0,
            column: 0,
            field: "arena".into(),
            message: format!(
                "leaves no free space for the start and goal with episode.spawn_clearance = {} m: the {} × {} m arena is too small for its obstacles",
                clear, cfg.arena.width, cfg.arena.height
            ),
        });
    };
    Ok(FreeSpace { cell, cells: cells.into(), fallback })
}

/// A point with the clearance when no cell centre has it: the kept cells are split into
/// quarters, depth first, skipping the quarters that cannot hold such a point, for at most
/// [`MAX_FREE_CELLS`] clearance tests and down to 1/64 of [`FREE_CELL`].
fn refine(
    cells: &[[f64; 2]],
    cell: [f64; 2],
    clear: f64,
    hw: f64,
    hh: f64,
    statics: &Obstacles,
) -> Option<[f64; 2]> {
    let mut stack: Vec<([f64; 2], [f64; 2])> = cells.iter().rev().map(|&c| (c, cell)).collect();
    let mut budget = MAX_FREE_CELLS;
    while let Some((corner, side)) = stack.pop() {
        let half = [side[0] / 2.0, side[1] / 2.0];
        if half[0].max(half[1]) < FREE_CELL / 64.0 {
            continue;
        }
        for (dx, dy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
            if budget == 0 {
                return None;
            }
            budget -= 1;
            let x0 = corner[0] + dx * half[0];
            let y0 = corner[1] + dy * half[1];
            let (cx, cy) = (x0 + half[0] / 2.0, y0 + half[1] / 2.0);
            let d = clearance(cx, cy, hw, hh, statics);
            if d >= clear {
                return Some([cx, cy]);
            }
            if d >= clear - half_diagonal(half) {
                stack.push(([x0, y0], half));
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_arenas_keep_the_fine_grid_and_large_ones_stay_bounded() {
        assert_eq!(cell_sides(4.0, 4.0), [FREE_CELL; 2]);
        assert_eq!(cell_sides(6.0, 6.0), [FREE_CELL; 2]);
        assert_eq!(cell_sides(12.8, 12.8), [FREE_CELL; 2]);
        for (w, h) in [(1000.0, 1000.0), (1e6, 1e6), (1e6, 0.7), (0.7, 1e6), (13.0, 13.0)] {
            let c = cell_sides(w, h);
            let n = (w / c[0]).ceil() * (h / c[1]).ceil();
            assert!(n <= MAX_FREE_CELLS as f64, "{w} × {h}: {n} cells");
        }
        // A thin arena keeps thin cells across it: samples are not wasted outside the walls.
        assert_eq!(cell_sides(1e6, 0.7)[1], FREE_CELL);
        assert_eq!(cell_sides(0.7, 1e6)[0], FREE_CELL);
    }
}
