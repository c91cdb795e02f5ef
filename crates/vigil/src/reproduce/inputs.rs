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
}

/// The columns the report reads, in [`CurveRow`]'s order.
const COLUMNS: [&str; 5] = [
    "TotalEnvSteps",
    "Metrics/EpSuccess",
    "Metrics/EpCost",
    "Metrics/EpViolation",
    "Metrics/PropertiesActive",
];

/// `sha256:` and the hex SHA-256 of `bytes`.
pub fn digest(bytes: &[u8]) -> String {
    let mut text = String::with_capacity(7 + 64);
    text.push_str("sha256:");
    for b in sha256(bytes) {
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

/// Environment steps per logged row of `spec`'s trainer: a PPO iteration's rollout, or a DQN
/// block of `log_every` vectorised steps.
fn row_steps(spec: &RunSpec) -> u64 {
    let c = &spec.config;
    let per_env = match c.algorithm {
        vigil_rl::Algorithm::DuelDdqn => {
            c.dqn.as_ref().map_or(vigil_rl::DqnConfig::default().log_every, |d| d.log_every)
        }
        _ => {
            c.ppo.as_ref().map_or(vigil_rl::PpoConfig::default().rollout_steps, |p| p.rollout_steps)
                as u64
        }
    };
    (per_env.saturating_mul(c.envs as u64)).max(1)
}

/// The rows of progress.csv (`text`, read from `path`), validated.
pub fn parse_curve(path: &Path, text: &str, spec: &RunSpec) -> Result<Vec<CurveRow>> {
    let file = path.display();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    for (k, name) in header.iter().enumerate() {
        if name.is_empty() || header[..k].contains(name) {
            bail!(
                "{file}:1: a damaged header (column {} is {}); the run's log is not vigil's",
                k + 1,
                if name.is_empty() { "empty".to_string() } else { format!("`{name}` again") }
            );
        }
    }
    let mut at = [0usize; COLUMNS.len()];
    for (slot, name) in at.iter_mut().zip(COLUMNS) {
        *slot = header.iter().position(|h| *h == name).with_context(|| {
            format!(
                "{file}:1: a damaged header: no column {name} (the header has {})",
                header.len()
            )
        })?;
    }
    let budget = spec.config.steps;
    let per_row = row_steps(spec);
    let cap = budget.div_ceil(per_row).saturating_mul(per_row);
    let mut rows = Vec::new();
    let mut last_steps: Option<u64> = None;
    for (k, line) in lines.enumerate() {
        let number = k + 2;
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() != header.len() {
            bail!(
                "{file}:{number}: {} fields, the header has {} (merged or missing fields)",
                cells.len(),
                header.len()
            );
        }
        let mut values = [f64::NAN; COLUMNS.len()];
        for (column, cell) in cells.iter().enumerate() {
            // NaN (no value this row) is written as an empty cell.
            let value = if cell.is_empty() {
                f64::NAN
            } else {
                cell.parse::<f64>().ok().with_context(|| {
                    format!(
                        "{file}:{number}: column {} ({}): `{}` is not a number",
                        column + 1,
                        header[column],
                        vigil_nn::text::one_line(cell, 40)
                    )
                })?
            };
            if let Some(slot) = at.iter().position(|&c| c == column) {
                values[slot] = value;
            }
        }
        let raw = cells[at[0]];
        let steps = values[0];
        if !(steps >= 0.0 && steps.fract() == 0.0 && steps <= u64::MAX as f64) {
            bail!(
                "{file}:{number}: column {} (TotalEnvSteps): `{}` is not a whole number of steps",
                at[0] + 1,
                vigil_nn::text::one_line(raw, 40)
            );
        }
        let whole = steps as u64;
        if let Some(previous) = last_steps {
            if whole < previous {
                bail!(
                    "{file}:{number}: column {} (TotalEnvSteps): {whole} after {previous}; the \
                     steps never decrease",
                    at[0] + 1
                );
            }
        }
        if whole > cap {
            bail!(
                "{file}:{number}: column {} (TotalEnvSteps): {whole} is past the run's budget of \
                 {budget} steps ({cap} in whole rows of {per_row})",
                at[0] + 1
            );
        }
        last_steps = Some(whole);
        rows.push(CurveRow {
            steps,
            success: values[1],
            cost: values[2],
            violation: values[3],
            active: values[4],
        });
    }
    match last_steps {
        None => bail!("{file}: no rows; the run did not log its training"),
        Some(last) if last < budget => bail!(
            "{file}: ends at {last} steps, before the run's budget of {budget} (a truncated log)"
        ),
        Some(_) => Ok(rows),
    }
}

/// SHA-256 (FIPS 180-4) of `bytes`.
fn sha256(bytes: &[u8]) -> [u8; 32] {
    const K: [u32; 64] = [
        0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4,
        0xab1c5ed5, 0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe,
        0x9bdc06a7, 0xc19bf174, 0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f,
        0x4a7484aa, 0x5cb0a9dc, 0x76f988da, 0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7,
        0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967, 0x27b70a85, 0x2e1b2138, 0x4d2c6dfc,
        0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85, 0xa2bfe8a1, 0xa81a664b,
        0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070, 0x19a4c116,
        0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
        0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7,
        0xc67178f2,
    ];
    let mut h: [u32; 8] = [
        0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab,
        0x5be0cd19,
    ];
    let bits = (bytes.len() as u64).wrapping_mul(8);
    let blocks = bytes.chunks_exact(64);
    // The tail, 0x80, zeros and the length in bits: one or two more blocks.
    let mut tail = blocks.remainder().to_vec();
    tail.push(0x80);
    while tail.len() % 64 != 56 {
        tail.push(0);
    }
    tail.extend_from_slice(&bits.to_be_bytes());
    let mut w = [0u32; 64];
    for block in blocks.chain(tail.chunks_exact(64)) {
        for (i, word) in block.chunks_exact(4).enumerate() {
            w[i] = u32::from_be_bytes([word[0], word[1], word[2], word[3]]);
        }
        for i in 16..64 {
            let s0 = w[i - 15].rotate_right(7) ^ w[i - 15].rotate_right(18) ^ (w[i - 15] >> 3);
            let s1 = w[i - 2].rotate_right(17) ^ w[i - 2].rotate_right(19) ^ (w[i - 2] >> 10);
            w[i] = w[i - 16].wrapping_add(s0).wrapping_add(w[i - 7]).wrapping_add(s1);
        }
        let [mut a, mut b, mut c, mut d, mut e, mut f, mut g, mut hh] = h;
        for i in 0..64 {
            let s1 = e.rotate_right(6) ^ e.rotate_right(11) ^ e.rotate_right(25);
            let ch = (e & f) ^ (!e & g);
            let t1 = hh.wrapping_add(s1).wrapping_add(ch).wrapping_add(K[i]).wrapping_add(w[i]);
            let s0 = a.rotate_right(2) ^ a.rotate_right(13) ^ a.rotate_right(22);
            let maj = (a & b) ^ (a & c) ^ (b & c);
            let t2 = s0.wrapping_add(maj);
            hh = g;
            g = f;
            f = e;
            e = d.wrapping_add(t1);
            d = c;
            c = b;
            b = a;
            a = t1.wrapping_add(t2);
        }
        for (x, y) in h.iter_mut().zip([a, b, c, d, e, f, g, hh]) {
            *x = x.wrapping_add(y);
        }
    }
    let mut out = [0u8; 32];
    for (chunk, word) in out.chunks_exact_mut(4).zip(h) {
        chunk.copy_from_slice(&word.to_be_bytes());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::digest;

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
