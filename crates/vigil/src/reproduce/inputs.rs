//! The files the report reads from a run directory, checked as the checkpoints are: when a run
//! is analysed, its `analysis.json` records a SHA-256 digest of each of them by file name
//! ([`READ`]); the report (`vigil reproduce` and `--merge`) recomputes them and refuses a file
//! that changed since, naming it. `progress.csv` is validated besides, when analysed and when
//! reported: its header has the columns the report reads, once each; every row has the header's
//! field count; every cell is empty or a number; `TotalEnvSteps` never decreases and ends at
//! the run's budget (rounded up to whole logged rows, as the trainer stops).
//!
//! The digests are per file name, so a copy of a run directory that replaces a file (a
//! downsampled `progress.csv`) carries its own digest by recording it under the same name.
//! An analysis without digests (written by an older vigil) is refused; `vigil reproduce
//! --resume` analyses such runs again.

use super::grid::RunSpec;
use anyhow::{bail, Context, Result};
use sha2::Digest as _;
use std::collections::BTreeMap;
use std::path::Path;

pub const PROGRESS: &str = "progress.csv";
pub const EVAL: &str = "eval.json";
/// Every file of a run directory the report reads (besides `analysis.json`) or its analysis
/// copied from: each one's digest is recorded.
pub const READ: [&str; 2] = [PROGRESS, EVAL];

/// A run's log: a row per iteration, far below this for any budget vigil accepts.
const PROGRESS_LIMIT: u64 = 1 << 30;

/// One row of a run's progress.csv.
#[derive(Clone, Copy, Debug)]
pub struct CurveRow {
    pub steps: f64,
    pub success: f64,
    pub cost: f64,
    pub violation: f64,
    pub active: f64,
    /// Mean episode length of the row's recent episodes.
    pub length: f64,
}

/// The columns the report reads, in [`CurveRow`]'s order.
pub const COLUMNS: [&str; 6] = [
    "TotalEnvSteps",
    "Metrics/EpSuccess",
    "Metrics/EpCost",
    "Metrics/EpViolation",
    "Metrics/PropertiesActive",
    "Metrics/EpLen",
];

/// `sha256:` and the hex SHA-256 of `bytes`.
pub fn digest(bytes: &[u8]) -> String {
    let mut text = String::with_capacity(7 + 64);
    text.push_str("sha256:");
    for b in sha2::Sha256::digest(bytes) {
        text.push_str(&format!("{b:02x}"));
    }
    text
}

/// A file of the run directory `dir`, as text.
fn read(dir: &Path, name: &str) -> Result<String> {
    let path = dir.join(name);
    let limit = if name == PROGRESS { PROGRESS_LIMIT } else { vigil_nn::CONFIG_LIMIT };
    vigil_nn::read_text_limited(&path, limit).with_context(|| path.display().to_string())
}

/// At analysis time: the digest of each file of [`READ`] (progress.csv validated first, so a
/// digest never vouches for a file the report would refuse), and eval.json's text (the same
/// bytes as its digest).
pub fn record(spec: &RunSpec, dir: &Path) -> Result<(BTreeMap<String, String>, String)> {
    let mut digests = BTreeMap::new();
    let mut eval = String::new();
    for name in READ {
        let text = read(dir, name)?;
        if name == PROGRESS {
            parse_curve(&dir.join(name), &text, spec)?;
        }
        digests.insert(name.to_string(), digest(text.as_bytes()));
        if name == EVAL {
            eval = text;
        }
    }
    Ok((digests, eval))
}

/// The validated rows of the progress.csv of `spec`'s run in `dir` (unchecked against a
/// digest: for the analysis, and for LPPO's limit from its PPO_cost run).
pub fn curve(spec: &RunSpec, dir: &Path) -> Result<Vec<CurveRow>> {
    parse_curve(&dir.join(PROGRESS), &read(dir, PROGRESS)?, spec)
}

/// At report time: checks each file of [`READ`] against the digest its analysis recorded, and
/// returns the validated curve of progress.csv.
pub fn verified_curve(
    spec: &RunSpec,
    dir: &Path,
    digests: &BTreeMap<String, String>,
) -> Result<Vec<CurveRow>> {
    let analysis = dir.join(super::analysis::FILE);
    let mut curve = Vec::new();
    for name in READ {
        let Some(recorded) = digests.get(name) else {
            bail!(
                "{} records no digest of {name} (analysed by an older vigil): re-run `vigil \
                 reproduce --resume` on its grid to analyse the run again",
                analysis.display()
            );
        };
        let text = read(dir, name)?;
        let now = digest(text.as_bytes());
        if now != *recorded {
            bail!(
                "{} changed since its run was analysed (now {now}, analysed {recorded}): restore \
                 it, or delete {} and re-run `vigil reproduce --resume` on its grid directory to \
                 train the run again",
                dir.join(name).display(),
                dir.display()
            );
        }
        if name == PROGRESS {
            curve = parse_curve(&dir.join(name), &text, spec)?;
        }
    }
    Ok(curve)
}

/// The rows of progress.csv (`text`, read from `path`), validated.
pub fn parse_curve(path: &Path, text: &str, spec: &RunSpec) -> Result<Vec<CurveRow>> {
    let file = path.display();
    let progress = vigil_rl::ProgressLog::parse(path, text)?;
    let mut at = [0usize; COLUMNS.len()];
    for (slot, name) in at.iter_mut().zip(COLUMNS) {
        *slot = progress.column(name).with_context(|| {
            format!(
                "{file}:1: a damaged header: no column {name} (the header has {})",
                progress.columns.len()
            )
        })?;
    }
    let budget = spec.config.steps;
    // A PPO iteration's rollout or a DQN block (the config's sections are filled in).
    let per_row = spec.config.steps_per_row().max(1);
    let cap = budget.div_ceil(per_row).saturating_mul(per_row);
    let mut rows = Vec::with_capacity(progress.rows.len());
    for (k, values) in progress.rows.iter().enumerate() {
        let steps = values[at[0]];
        if steps as u64 > cap {
            bail!(
                "{file}:{}: column {} (TotalEnvSteps): {} is past the run's budget of {budget} \
                 steps ({cap} in whole rows of {per_row})",
                k + 2,
                at[0] + 1,
                steps as u64
            );
        }
        rows.push(CurveRow {
            steps,
            success: values[at[1]],
            cost: values[at[2]],
            violation: values[at[3]],
            active: values[at[4]],
            length: values[at[5]],
        });
    }
    match rows.last() {
        None => bail!("{file}: no rows; the run did not log its training"),
        Some(last) if (last.steps as u64) < budget => bail!(
            "{file}: ends at {} steps, before the run's budget of {budget} (a truncated log)",
            last.steps as u64
        ),
        Some(_) => Ok(rows),
    }
}

#[cfg(test)]
mod tests {
    use super::digest;

    /// The digest's text form on FIPS 180-4's examples.
    #[test]
    fn sha256_matches_the_fips_examples() {
        let hex = |s: &str| digest(s.as_bytes());
        assert_eq!(
            hex(""),
            "sha256:e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
        );
        assert_eq!(
            hex("abc"),
            "sha256:ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert_eq!(
            hex("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"),
            "sha256:248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1"
        );
        let million = "a".repeat(1_000_000);
        assert_eq!(
            hex(&million),
            "sha256:cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0"
        );
    }
}
