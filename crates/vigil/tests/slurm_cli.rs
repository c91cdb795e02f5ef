//! `vigil reproduce` on a real Slurm: a single-node slurmctld + slurmd (Debian's slurm-wlm and
//! munge, installed by `.ci/install-deps`) in a private network namespace runs the shipped job
//! array script on the tiny grid; the merged slices give the tables of an unsharded run. The
//! daemons are started and stopped by PID in `tests/slurm/single-node.sh`.

mod common;
use common::{report_tables_without_times, temp_path, vigil};
use std::path::Path;
use std::process::Command;

fn installed(program: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {program}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

#[test]
fn a_slurm_job_array_runs_the_shards_and_their_merge_is_the_unsharded_report() {
    for program in ["slurmctld", "slurmd", "sbatch", "munged", "unshare", "ip"] {
        assert!(installed(program), "{program} is missing: run .ci/install-deps (as root)");
    }
    let root = temp_path("slurm", "cluster");
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let repo = common::repo();
    let out = Command::new("unshare")
        .arg("--net")
        .arg("bash")
        .arg(repo.join("crates/vigil/tests/slurm/single-node.sh"))
        .arg(&root)
        .arg(env!("CARGO_BIN_EXE_vigil"))
        .arg("2")
        .arg("tiny")
        .arg(repo.join("scripts/slurm/reproduce.sbatch"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "the Slurm array failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let shards: Vec<String> =
        (1..=2).map(|k| root.join(format!("grid/shard-{k}")).display().to_string()).collect();
    for s in &shards {
        assert!(Path::new(s).join("grid.json").is_file(), "{s} was not written by its task");
    }
    let merged = root.join("merged").display().to_string();
    let m = vigil(&["reproduce", "--merge", &shards[0], &shards[1], "--out", &merged]);
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    let whole = root.join("whole").display().to_string();
    let w = vigil(&["reproduce", "--preset", "tiny", "--out", &whole]);
    assert!(w.status.success(), "{}", String::from_utf8_lossy(&w.stderr));
    assert_eq!(
        report_tables_without_times(&root.join("merged/report")),
        report_tables_without_times(&root.join("whole/report"))
    );
    std::fs::remove_dir_all(&root).unwrap();
}
