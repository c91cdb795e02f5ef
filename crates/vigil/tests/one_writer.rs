//! One writer per run directory: of two `vigil train` processes writing the same run, one is
//! refused at once (exit 2, one line naming the directory and the PID holding it) and the run
//! ends exactly as if it had had one writer; a SIGKILLed holder leaves no stale lock.

mod common;

use common::temp_path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const CONFIG: &str = "algorithm = \"ppo\"\nenv = \"fixed-obs-nt\"\nsteps = 300000\nenvs = 4\n\
                      checkpoint_every = 2\n[penalty]\nkind = \"violation\"\n[eval]\nepisodes = 2\n";

fn spawn(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args(args)
        .current_dir(common::repo())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Of two finished writers, exactly one succeeded; the other was refused cleanly with one of
/// `reasons`. Returns the refusal's stderr.
fn one_refused(a: Output, b: Output, reasons: &[&str]) -> String {
    let (won, lost) = match (a.status.success(), b.status.success()) {
        (true, false) => (a, b),
        (false, true) => (b, a),
        _ => panic!(
            "expected one writer to be refused: exit {:?} ({}) and {:?} ({})",
            a.status.code(),
            String::from_utf8_lossy(&a.stderr),
            b.status.code(),
            String::from_utf8_lossy(&b.stderr)
        ),
    };
    assert!(won.status.success());
    let stderr = String::from_utf8_lossy(&lost.stderr).to_string();
    assert_eq!(lost.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "one line: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(reasons.iter().any(|r| stderr.contains(r)), "expected one of {reasons:?}: {stderr}");
    stderr
}

#[test]
fn two_resumes_after_a_kill_leave_the_run_of_one_writer() {
    let config = temp_path("writer", "config.toml");
    std::fs::write(&config, CONFIG).unwrap();
    let config = config.display().to_string();
    let (reference, run) = (temp_path("writer", "reference"), temp_path("writer", "run"));
    for dir in [&reference, &run] {
        let _ = std::fs::remove_dir_all(dir);
    }
    let (reference_arg, run_arg) = (reference.display().to_string(), run.display().to_string());
    let done = spawn(&["train", "--config", &config, "--out", &reference_arg]).wait_with_output();
    assert!(done.unwrap().status.success());

    // Kill a run once it has a checkpoint; the kernel drops its lock with it.
    let mut killed = spawn(&["train", "--config", &config, "--out", &run_arg]);
    let checkpoint = run.join("checkpoints/last.safetensors");
    let start = Instant::now();
    while !checkpoint.exists() {
        assert!(start.elapsed() < Duration::from_secs(120), "no checkpoint appeared");
        std::thread::sleep(Duration::from_millis(5));
    }
    killed.kill().unwrap();
    killed.wait().unwrap();
    assert!(!run.join("final.safetensors").exists(), "the run ended before it was killed");

    // Two resumes at once: the one that takes the lock resumes, the other is refused.
    let a = spawn(&["train", "--resume", &run_arg]);
    let b = spawn(&["train", "--resume", &run_arg]);
    let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
    let refusal = one_refused(a, b, &["another vigil process (PID "]);
    assert!(refusal.contains(&run_arg), "names the directory: {refusal}");
    assert_eq!(
        common::progress_without_time(&run),
        common::progress_without_time(&reference),
        "progress.csv is a single writer's"
    );
    for file in ["final.safetensors", "eval.json"] {
        let same =
            std::fs::read(run.join(file)).unwrap() == std::fs::read(reference.join(file)).unwrap();
        assert!(same, "{file} differs from the uninterrupted run's");
    }
    for dir in [&reference, &run] {
        std::fs::remove_dir_all(dir).unwrap();
    }
}

#[test]
fn two_new_runs_into_one_directory_leave_one_run() {
    let config = temp_path("writer-new", "config.toml");
    std::fs::write(&config, CONFIG.replace("300000", "60000")).unwrap();
    let config = config.display().to_string();
    let run = temp_path("writer-new", "run");
    let _ = std::fs::remove_dir_all(&run);
    let run_arg = run.display().to_string();
    let a = spawn(&["train", "--config", &config, "--out", &run_arg]);
    let b = spawn(&["train", "--config", &config, "--out", &run_arg]);
    let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
    // The loser either found the lock held or, when it came late, the run already claimed.
    one_refused(a, b, &["another vigil process (PID ", "already holds a run"]);
    let rows = common::progress_without_time(&run);
    let epochs: Vec<&str> = rows[1..].iter().map(|r| r.split(',').next().unwrap()).collect();
    let mut unique = epochs.clone();
    unique.dedup();
    assert_eq!(epochs, unique, "every iteration logged once");
    assert!(run.join("final.safetensors").exists());
    std::fs::remove_dir_all(&run).unwrap();
}
