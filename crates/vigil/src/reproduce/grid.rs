//! The experiment grid of `vigil reproduce`: which runs, with which configuration, in which
//! directory, in which slice. Everything here is a pure function of the preset, so every shard
//! of a grid (and the merge of the shards) agrees on the plan.

use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};
use vigil_rl::Config;

/// The paper's four training tasks.
pub const TASKS: [&str; 4] = ["fixed-obs-t", "fixed-obs-nt", "dynamic-obs-t", "dynamic-obs-nt"];
/// The unseen arena of Table 2.
pub const EVALUATION_TASK: &str = "evaluation-nt";
/// The task of the ablations and of Table 1.
pub const ABLATION_TASK: &str = "fixed-obs-nt";

/// Every algorithm and ablation variant of the grid. The order is the report's.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Variant {
    Ppo,
    PpoCost,
    PpoViolation,
    Lppo,
    /// Beyond the paper: PPO_violation with certified training of the properties.
    PpoViolationCertified,
    /// Beyond the paper: PPO_violation acting and learning under the property shield, its
    /// policy saved with the shield folded in.
    PpoViolationShielded,
    DuelDdqn,
    DuelDdqnCost,
    DuelDdqnViolation,
    /// Ablation: PPO_violation without online properties.
    PpoViolationNoOnline,
    /// Ablation: PPO_violation with the penalty weight ramped up over the first half.
    PpoViolationSchedule,
    /// Ablation: PPO_violation whose vₜ samples each active property cut to sₜ ± ε.
    PpoViolationAroundState,
}

impl Variant {
    /// The registry's algorithms (`vigil_rl::ALGORITHMS`), one each, in its order.
    pub const ALGORITHMS: [Variant; vigil_rl::ALGORITHMS.len()] = [
        Variant::Ppo,
        Variant::PpoCost,
        Variant::PpoViolation,
        Variant::Lppo,
        Variant::PpoViolationCertified,
        Variant::PpoViolationShielded,
        Variant::DuelDdqn,
        Variant::DuelDdqnCost,
        Variant::DuelDdqnViolation,
    ];
    pub const ABLATIONS: [Variant; 3] = [
        Variant::PpoViolationNoOnline,
        Variant::PpoViolationSchedule,
        Variant::PpoViolationAroundState,
    ];

    /// The registered algorithm it trains: its own, or PPO_violation for an ablation.
    fn registered(self) -> &'static vigil_rl::Registered {
        let algorithm =
            if Variant::ABLATIONS.contains(&self) { Variant::PpoViolation } else { self };
        let k = Variant::ALGORITHMS.iter().position(|v| *v == algorithm);
        &vigil_rl::ALGORITHMS[k.expect("an algorithm of the grid")]
    }

    /// The name in tables and legends (the paper's).
    pub fn label(self) -> &'static str {
        match self {
            Variant::PpoViolationNoOnline => "PPO_violation, no online properties",
            Variant::PpoViolationSchedule => "PPO_violation, weight schedule",
            Variant::PpoViolationAroundState => "PPO_violation, preconditions s_t ± 0.05",
            v => v.registered().name,
        }
    }

    /// The directory name of its runs.
    pub fn slug(self) -> &'static str {
        match self {
            Variant::PpoViolationNoOnline => "ppo-violation-no-online",
            Variant::PpoViolationSchedule => "ppo-violation-schedule",
            Variant::PpoViolationAroundState => "ppo-violation-around-state",
            v => v.config_stem(),
        }
    }

    /// The shipped configuration it starts from (`configs/<task>/<stem>.toml`).
    fn config_stem(self) -> &'static str {
        self.registered().config
    }

    pub fn is_dqn(self) -> bool {
        self.registered().algorithm == vigil_rl::Algorithm::DuelDdqn
    }

    /// Runs on `task`: value-based methods only on the terminal tasks (as the paper), the
    /// ablations only on the ablation task.
    fn runs_on(self, task: &str) -> Result<bool> {
        Ok(if Variant::ABLATIONS.contains(&self) {
            task == ABLATION_TASK
        } else {
            !self.is_dqn() || terminal(task)?
        })
    }
}

/// Whether collisions end the episodes of `task` (a built-in task's `episode.terminal`).
pub fn terminal(task: &str) -> Result<bool> {
    Ok(vigil_env::TaskConfig::load(task)?.episode.terminal)
}

macro_rules! shipped_configs {
    ([$($task:literal),*] x $stems:tt) => {
        &[$(($task, shipped_configs!(@task $task $stems))),*]
    };
    (@task $task:literal [$($stem:literal),*]) => {
        &[$(($stem, include_str!(concat!(
            env!("CARGO_MANIFEST_DIR"), "/../../configs/", $task, "/", $stem, ".toml"
        )))),*]
    };
}

/// The shipped configurations of each task by stem, compiled in: a grid is the same wherever
/// the binary runs. The stems are the registry's (`vigil_rl::ALGORITHMS`, a test checks).
const SHIPPED: &[(&str, &[(&str, &str)])] = shipped_configs! {
    ["fixed-obs-t", "fixed-obs-nt", "dynamic-obs-t", "dynamic-obs-nt"] x
    ["ppo", "ppo-cost", "ppo-violation", "lppo", "ppo-violation-certified",
     "ppo-violation-shielded", "duel-ddqn", "duel-ddqn-cost", "duel-ddqn-violation"]
};

/// A preset: the budgets of one grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Preset {
    pub name: String,
    /// Seeds 1 ..= seeds of every (task, variant).
    pub seeds: u64,
    /// Environment steps of PPO-family runs without a penalty (PPO), with one (the rest), and
    /// of DQN runs.
    pub steps_ppo: u64,
    pub steps_penalised: u64,
    pub steps_dqn: u64,
    /// Episodes of each run's final evaluation and of each snapshot's "best model" evaluation.
    pub eval_episodes: usize,
    /// Episodes of Table 2's evaluation in the unseen arena.
    pub arena_episodes: usize,
    /// Policy snapshots kept by each run.
    pub snapshots: usize,
    /// Box budget of each sound bound (Tables 1 and 3); deterministic, unlike a time budget.
    pub verify_boxes: u64,
    /// Samples of Table 3's whole-box estimate.
    pub estimate_samples: usize,
    /// Repeats of each of Table 1's sampled estimates.
    pub estimate_repeats: usize,
    /// Samples of Table 1's reference violation.
    pub reference_samples: usize,
    /// ProVe's time cap per property in Table 1 (the paper's mean time, 157 s, at `paper`).
    pub prove_seconds: f64,
}

impl Preset {
    pub const NAMES: [&'static str; 3] = ["tiny", "quick", "paper"];

    /// `tiny` (a smoke test in seconds), `quick` (every table and figure in ≤ 20 minutes on
    /// 2 cores) or `paper` (the full budget).
    pub fn named(name: &str) -> Result<Preset> {
        let p =
            |seeds, ppo, penalised, dqn, eval, arena, boxes, samples, repeats, reference, prove| {
                Preset {
                    name: name.to_string(),
                    seeds,
                    steps_ppo: ppo,
                    steps_penalised: penalised,
                    steps_dqn: dqn,
                    eval_episodes: eval,
                    arena_episodes: arena,
                    snapshots: 10,
                    verify_boxes: boxes,
                    estimate_samples: samples,
                    estimate_repeats: repeats,
                    reference_samples: reference,
                    prove_seconds: prove,
                }
            };
        Ok(match name {
            "tiny" => p(2, 12_288, 12_288, 10_000, 2, 2, 200, 2000, 2, 100_000, 0.5),
            "quick" => p(5, 600_000, 600_000, 300_000, 10, 10, 2_000, 100_000, 5, 1_000_000, 5.0),
            "paper" => p(
                10, 2_000_000, 6_000_000, 6_000_000, 50, 100, 20_000, 1_000_000, 20, 10_000_000,
                157.0,
            ),
            other => {
                bail!("unknown preset `{other}`; expected one of {}", Preset::NAMES.join(", "))
            }
        })
    }

    fn steps(&self, variant: Variant) -> u64 {
        match variant {
            Variant::Ppo => self.steps_ppo,
            v if v.is_dqn() => self.steps_dqn,
            _ => self.steps_penalised,
        }
    }
}

/// One training run of the grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSpec {
    pub task: String,
    pub variant: Variant,
    pub seed: u64,
    /// The run's configuration without LPPO's cost limit, which comes from the PPO_cost run
    /// of the same task and seed once it has finished ([`RunSpec::cost_limit_from`]).
    pub config: Config,
}

impl RunSpec {
    /// The run's directory under the grid's `runs/`.
    pub fn dir(&self) -> String {
        format!("{}/{}/seed{}", self.task, self.variant.slug(), self.seed)
    }

    /// The directory of the run this one waits for: LPPO's cost limit is PPO_cost's mean
    /// training episode cost over its last 10 % of steps on the same task (the paper takes
    /// PPO_cost's cost; training episodes are what the constraint sees), paired by seed so that
    /// a shard holds both.
    pub fn cost_limit_from(&self) -> Option<String> {
        (self.variant == Variant::Lppo)
            .then(|| format!("{}/{}/seed{}", self.task, Variant::PpoCost.slug(), self.seed))
    }

    /// The slice a run belongs to: runs of one (task, seed) stay together (LPPO needs its
    /// PPO_cost).
    fn unit(&self) -> (usize, u64) {
        (TASKS.iter().position(|t| *t == self.task).unwrap_or(0), self.seed)
    }
}

/// The whole grid of a preset, in a fixed order (units of (task, seed), PPO_cost before LPPO).
pub fn plan(preset: &Preset) -> Result<Vec<RunSpec>> {
    let mut runs = Vec::new();
    for seed in 1..=preset.seeds {
        for task in TASKS {
            for variant in Variant::ALGORITHMS.iter().chain(&Variant::ABLATIONS) {
                if !variant.runs_on(task)? {
                    continue;
                }
                runs.push(run_spec(preset, task, *variant, seed)?);
            }
        }
    }
    Ok(runs)
}

/// The run of `variant` on `task` with `seed` in `preset`'s grid.
pub fn run_spec(preset: &Preset, task: &str, variant: Variant, seed: u64) -> Result<RunSpec> {
    let config = run_config(preset, task, variant, seed)?;
    Ok(RunSpec { task: task.to_string(), variant, seed, config })
}

/// The configuration of one run: the shipped one with the preset's budget and the variant's
/// change.
fn run_config(preset: &Preset, task: &str, variant: Variant, seed: u64) -> Result<Config> {
    let stem = variant.config_stem();
    let configs = SHIPPED.iter().find(|(t, _)| *t == task).map_or(&[][..], |(_, c)| *c);
    let Some((_, text)) = configs.iter().find(|(s, _)| *s == stem) else {
        bail!("no shipped configuration configs/{task}/{stem}.toml");
    };
    let origin = format!("configs/{task}/{stem}.toml");
    let mut config = Config::from_toml_str(text, &origin)?;
    // The certified warm-up is written for the shipped budget; it keeps its share of any other.
    let shipped_steps = config.steps;
    config.seed = seed;
    config.steps = preset.steps(variant);
    if let Some(loss) = &mut config.property_loss {
        let scale = |s: u64| (s as u128 * config.steps as u128 / shipped_steps as u128) as u64;
        loss.start = scale(loss.start);
        loss.warmup_start = scale(loss.warmup_start);
        loss.warmup_steps = scale(loss.warmup_steps);
    }
    config.snapshots = preset.snapshots;
    config.eval.episodes = preset.eval_episodes;
    match variant {
        Variant::PpoViolationNoOnline => config.penalty.online = false,
        Variant::PpoViolationSchedule => config.penalty.warmup_steps = config.steps / 2,
        Variant::PpoViolationAroundState => {
            config.penalty.precondition = vigil_rl::Precondition::AroundState;
            config.penalty.precondition_eps = 0.05;
        }
        _ => {}
    }
    config.validate().map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
    Ok(config)
}

/// A slice `K/N` of a grid (1 ≤ K ≤ N).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    pub const WHOLE: Shard = Shard { index: 1, count: 1 };

    /// At most this many slices (far more than any grid's units: the rest would be empty).
    pub const MAX_COUNT: usize = 100_000;

    pub fn parse(text: &str) -> Result<Shard> {
        let bad = || anyhow::anyhow!("--shard `{text}`: expected K/N with 1 <= K <= N (e.g. 3/8)");
        let (k, n) = text.split_once('/').ok_or_else(bad)?;
        let number = |part: &str| -> Result<usize> {
            let part = part.trim();
            if !part.is_empty() && part.bytes().all(|b| b.is_ascii_digit()) {
                // Digits only: a failure to parse is an overflow, as is a count past the limit.
                match part.parse::<usize>() {
                    Ok(v) if v <= Self::MAX_COUNT => return Ok(v),
                    _ => anyhow::bail!(
                        "--shard `{text}`: {part} is too large (K and N are at most {})",
                        Self::MAX_COUNT
                    ),
                }
            }
            Err(bad())
        };
        let (index, count) = (number(k)?, number(n)?);
        if index == 0 || count == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// This slice's runs: the (task, seed) units are dealt out round-robin.
    pub fn select(&self, runs: &[RunSpec]) -> Vec<RunSpec> {
        let mut units: Vec<(usize, u64)> = runs.iter().map(RunSpec::unit).collect();
        units.sort();
        units.dedup();
        runs.iter()
            .filter(|r| {
                let k = units.binary_search(&r.unit()).unwrap_or(0);
                k % self.count == self.index - 1
            })
            .cloned()
            .collect()
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// A short hash of text (FNV-1a, 64 bits, hex): the identity of configurations and grids.
pub fn hash(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The identity of a grid: its preset and every run's configuration.
pub fn grid_hash(preset: &Preset, runs: &[RunSpec]) -> String {
    let mut text = serde_json::to_string(preset).unwrap_or_default();
    for r in runs {
        text.push_str(&r.dir());
        text.push_str(&r.config.to_toml());
    }
    hash(&text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_has_the_papers_cells() {
        let preset = Preset::named("tiny").unwrap();
        let runs = plan(&preset).unwrap();
        // Per seed: 6 PPO-family methods on 4 tasks, 3 DQN ones on 2, 3 ablations.
        assert_eq!(runs.len() as u64, preset.seeds * (24 + 6 + 3));
        // The certified warm-up keeps its share of the budget.
        let certified = runs.iter().find(|r| r.variant == Variant::PpoViolationCertified).unwrap();
        let loss = certified.config.property_loss.as_ref().unwrap();
        assert_eq!(loss.start, preset.steps_penalised / 4);
        assert_eq!(loss.warmup_start, preset.steps_penalised / 4);
        assert_eq!(loss.warmup_steps, preset.steps_penalised / 2);
        assert!(runs.iter().all(|r| !r.variant.is_dqn() || r.task.ends_with("-t")));
        let lppo = runs.iter().position(|r| r.variant == Variant::Lppo).unwrap();
        let cost = runs.iter().position(|r| Some(r.dir()) == runs[lppo].cost_limit_from());
        assert!(cost.is_some_and(|c| c < lppo), "PPO_cost is planned before its LPPO");
        assert!(Preset::named("huge").is_err());
    }

    #[test]
    fn the_grid_ships_the_registrys_algorithms_in_its_order() {
        let labels: Vec<&str> = Variant::ALGORITHMS.iter().map(|v| v.label()).collect();
        let names: Vec<&str> = vigil_rl::ALGORITHMS.iter().map(|a| a.name).collect();
        assert_eq!(labels, names);
        let stems: Vec<&str> = vigil_rl::ALGORITHMS.iter().map(|a| a.config).collect();
        let tasks: Vec<&str> = SHIPPED.iter().map(|(t, _)| *t).collect();
        assert_eq!(tasks, TASKS);
        for (_, configs) in SHIPPED {
            assert_eq!(configs.iter().map(|(s, _)| *s).collect::<Vec<_>>(), stems);
        }
        let terminal: Vec<bool> = TASKS.iter().map(|t| terminal(t).unwrap()).collect();
        assert_eq!(terminal, TASKS.map(|t| t.ends_with("-t")));
    }

    #[test]
    fn shards_partition_the_grid_and_keep_units_together() {
        let runs = plan(&Preset::named("tiny").unwrap()).unwrap();
        let n = 5;
        let mut seen = Vec::new();
        for k in 1..=n {
            let slice = Shard { index: k, count: n }.select(&runs);
            for r in &slice {
                if let Some(dep) = r.cost_limit_from() {
                    assert!(slice.iter().any(|s| s.dir() == dep), "{} without {dep}", r.dir());
                }
            }
            seen.extend(slice.into_iter().map(|r| r.dir()));
        }
        seen.sort();
        let mut all: Vec<String> = runs.iter().map(RunSpec::dir).collect();
        all.sort();
        assert_eq!(seen, all);
        for bad in ["0/3", "4/3", "1", "a/b", "1/0", "+1/2", "1/100001"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
        let overflow = Shard::parse("4294967296/4294967297").unwrap_err().to_string();
        assert!(overflow.contains("4294967296 is too large") && overflow.contains("100000"));
        assert_eq!(Shard::parse("100000/100000").unwrap().count, Shard::MAX_COUNT);
        assert_eq!(Shard::parse("2/3").unwrap(), Shard { index: 2, count: 3 });
    }
}
