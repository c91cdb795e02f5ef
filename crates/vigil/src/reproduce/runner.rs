//! Runs a slice of the grid: one run per worker thread, each run's learner single-threaded,
//! PPO_cost before the LPPO run that takes its cost as the limit; every run is trained (or
//! resumed, or skipped when finished) and then analysed. A killed grid is continued by running
//! it again: finished runs are skipped, killed ones resume from their last checkpoint.

use super::analysis::{self, RunAnalysis};
use super::grid::{Preset, RunSpec};
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::{HashSet, VecDeque};
use std::io::IsTerminal;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::{Condvar, Mutex};
use std::time::Instant;

/// Boxes per second of the verifier on one thread on trained navigation policies (measured
/// on the reference machine: 1–2.5 k), for the time estimate printed before a grid starts.
const BOXES_PER_SECOND: f64 = 1_500.0;

/// The estimated wall-clock seconds of `runs` on `jobs` workers: training, Table 3's sound
/// bounds, and on the runs with Table 1 rows ProVe's two modes and vigil within ProVe's time,
/// each at most the preset's cap per property (taken as reached).
pub fn estimate_seconds(runs: &[RunSpec], preset: &Preset, jobs: usize) -> f64 {
    let table1_snapshots = table1_snapshots(preset) as f64;
    let cpu: f64 = runs
        .iter()
        .map(|r| {
            let bounds = 3.0 * preset.verify_boxes as f64 / BOXES_PER_SECOND;
            let table1 = if analysis::has_table1(r) {
                table1_snapshots * 3.0 * (3.0 * preset.prove_seconds + bounds / 3.0)
            } else {
                0.0
            };
            crate::train::cpu_seconds(&r.config) + bounds + table1
        })
        .sum();
    cpu / jobs.max(1) as f64
}

/// Snapshots of each Table 1 run: ten in all over the seeds, as the paper.
fn table1_snapshots(preset: &Preset) -> usize {
    10usize.div_ceil(preset.seeds.max(1) as usize)
}

/// The directory of a run of the grid in `out`.
pub fn run_dir(out: &Path, spec: &RunSpec) -> PathBuf {
    out.join("runs").join(spec.dir())
}

/// Is the run trained and analysed?
pub fn is_complete(out: &Path, spec: &RunSpec) -> bool {
    let dir = run_dir(out, spec);
    dir.join("final.safetensors").is_file() && dir.join(analysis::FILE).is_file()
}

/// Is the run trained and analysed, by this version of the analysis, with the digests the
/// report checks? A run analysed by an older vigil is analysed again, not trained again.
pub fn is_done(out: &Path, spec: &RunSpec) -> bool {
    is_complete(out, spec)
        && read_analysis(&run_dir(out, spec))
            .is_ok_and(|a| !a.digests.is_empty() && a.version == analysis::VERSION)
}

struct Queue {
    pending: VecDeque<RunSpec>,
    done: HashSet<String>,
    failed: Option<anyhow::Error>,
    running: Vec<String>,
}

/// Trains and analyses `runs` (skipping finished ones) with `jobs` workers.
pub fn execute(out: &Path, preset: &Preset, runs: &[RunSpec], jobs: usize) -> Result<()> {
    let total = runs.len() as u64;
    let finished: HashSet<String> =
        runs.iter().filter(|r| is_done(out, r)).map(RunSpec::dir).collect();
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} runs  ETA {eta}  {msg}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    bar.set_position(finished.len() as u64);
    let plain_log = !std::io::stderr().is_terminal();
    let table1_snapshots = table1_snapshots(preset);
    let queue = Mutex::new(Queue {
        pending: runs.iter().filter(|r| !finished.contains(&r.dir())).cloned().collect(),
        done: finished,
        failed: None,
        running: Vec::new(),
    });
    let wake = Condvar::new();
    let started = Instant::now();
    std::thread::scope(|scope| {
        for _ in 0..jobs.max(1) {
            // Runs at once are the parallelism: each worker's learners, estimators and verifier
            // run in a one-thread pool of its own (rayon's global pool would be shared).
            let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build();
            let (queue, wake, bar) = (&queue, &wake, &bar);
            scope.spawn(move || loop {
                let spec = {
                    let mut q = queue.lock().expect("no worker panics holding the queue");
                    loop {
                        if q.failed.is_some() || q.pending.is_empty() {
                            return;
                        }
                        let ready = q.pending.iter().position(|r| {
                            r.cost_limit_from().is_none_or(|dep| q.done.contains(&dep))
                        });
                        if let Some(k) = ready {
                            let spec = q.pending.remove(k).expect("an index into the queue");
                            q.running.push(spec.dir());
                            bar.set_message(q.running.join(", "));
                            break spec;
                        }
                        q = wake.wait(q).expect("no worker panics holding the queue");
                    }
                };
                let run_started = Instant::now();
                let result = match &pool {
                    Ok(pool) => pool.install(|| run_one(out, preset, &spec, table1_snapshots)),
                    Err(e) => Err(anyhow::anyhow!("cannot start a worker thread pool: {e}")),
                };
                let mut q = queue.lock().expect("no worker panics holding the queue");
                q.running.retain(|d| *d != spec.dir());
                match result {
                    Ok(()) => {
                        q.done.insert(spec.dir());
                        bar.inc(1);
                        bar.set_message(q.running.join(", "));
                        if plain_log {
                            eprintln!(
                                "[{}/{total}] {} done in {:.0} s ({:.0} s elapsed)",
                                bar.position(),
                                spec.dir(),
                                run_started.elapsed().as_secs_f64(),
                                started.elapsed().as_secs_f64()
                            );
                        }
                    }
                    Err(e) => q.failed = Some(e.context(format!("run {}", spec.dir()))),
                }
                wake.notify_all();
            });
        }
    });
    bar.finish_and_clear();
    match queue.into_inner().expect("the workers have finished").failed {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// Trains (or resumes) one run, then analyses it.
fn run_one(out: &Path, preset: &Preset, spec: &RunSpec, table1_snapshots: usize) -> Result<()> {
    let dir = run_dir(out, spec);
    let mut go = |_: &vigil_rl::Progress| ControlFlow::Continue(());
    if !dir.join("final.safetensors").is_file() {
        if dir.join("config.toml").is_file() {
            vigil_rl::resume(&dir, &mut go)?;
        } else {
            let mut config = spec.config.clone();
            if let Some(dep) = spec.cost_limit_from() {
                let ppo_cost = super::grid::run_spec(
                    preset,
                    &spec.task,
                    super::grid::Variant::PpoCost,
                    spec.seed,
                )?;
                let cost = training_cost_limit(&out.join("runs").join(&dep), &ppo_cost)?;
                if let Some(lagrange) = &mut config.lagrange {
                    lagrange.cost_limit = cost;
                }
            }
            vigil_rl::train(&config, &dir, &mut go)?;
        }
    }
    let analysis = analysis::analyse(spec, &dir, preset, table1_snapshots)?;
    let json = serde_json::to_string_pretty(&analysis).expect("an analysis serialises");
    vigil_nn::write_atomic(&dir.join(analysis::FILE), json.as_bytes())?;
    Ok(())
}

/// LPPO's cost limit: the mean over the logged rows in the last 10 % of the PPO_cost run in
/// `dir` of its recent training episodes' mean cost (what LPPO's constraint sees: stochastic
/// training episodes, not a greedy evaluation).
fn training_cost_limit(dir: &Path, ppo_cost: &RunSpec) -> Result<f64> {
    let curve = super::inputs::curve(ppo_cost, dir)?;
    let steps = curve.last().map_or(0.0, |r| r.steps);
    let limit = super::curve::level_at(&curve, steps, |r| r.cost);
    if !limit.is_finite() {
        anyhow::bail!(
            "{}: no episode cost logged in its last 10 % of steps",
            dir.join(super::inputs::PROGRESS).display()
        );
    }
    Ok(limit)
}

/// The analysis of a finished run.
pub fn read_analysis(dir: &Path) -> Result<RunAnalysis> {
    let path = dir.join(analysis::FILE);
    let text =
        vigil_nn::read_text_limited(&path, 1 << 26).with_context(|| path.display().to_string())?;
    serde_json::from_str(&text).with_context(|| path.display().to_string())
}
