//! The finished runs as the report reads them — each run's analysis and its validated curve
//! (for the figures) — grouped by (task, algorithm).

use super::analysis::RunAnalysis;
use super::grid::{RunSpec, Variant, TASKS};
pub use super::inputs::CurveRow;
use anyhow::Result;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// One finished run as the report reads it.
pub struct RunData {
    pub spec: RunSpec,
    pub curve: Vec<CurveRow>,
    pub analysis: RunAnalysis,
}

impl RunData {
    /// The finished run `spec` in `dir`: its analysis, and its curve checked against the
    /// digests the analysis recorded (an analysis without them is refused).
    pub fn load(spec: RunSpec, dir: PathBuf) -> Result<RunData> {
        let analysis = super::runner::read_analysis(&dir)?;
        if analysis.digests.is_empty() {
            anyhow::bail!(
                "{} records no digests of the files the report reads (analysed by an older \
                 vigil): re-run `vigil reproduce --resume` on its grid to analyse the run again",
                dir.join(super::analysis::FILE).display()
            );
        }
        if analysis.version != super::analysis::VERSION {
            anyhow::bail!(
                "{} was written by analysis version {} and this vigil's is {}: re-run `vigil \
                 reproduce --resume` on its grid to analyse the run again",
                dir.join(super::analysis::FILE).display(),
                analysis.version,
                super::analysis::VERSION
            );
        }
        let curve = super::inputs::verified_curve(&spec, &dir, &analysis.digests)?;
        Ok(RunData { spec, curve, analysis })
    }

    /// The run's budget of environment steps.
    pub fn steps(&self) -> f64 {
        self.spec.config.steps as f64
    }
}

/// Runs grouped by (task index in [`TASKS`], variant), seeds in order.
pub type Cells<'a> = BTreeMap<(usize, Variant), Vec<&'a RunData>>;

pub fn cells(runs: &[RunData]) -> Cells<'_> {
    let mut cells: Cells = BTreeMap::new();
    for r in runs {
        let task = TASKS.iter().position(|t| *t == r.spec.task).unwrap_or(0);
        cells.entry((task, r.spec.variant)).or_default().push(r);
    }
    for runs in cells.values_mut() {
        runs.sort_by_key(|r| r.spec.seed);
    }
    cells
}
