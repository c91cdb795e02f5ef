//! `vigil reproduce` refuses what it should not trust: a run file changed since the
//! run was analysed (each analysis records the SHA-256 of the files the report reads), a
//! damaged progress.csv (even one whose digest was recorded again), an analysis without
//! digests, and a `--shard` number past the limit — each one line on stderr, exit code 2,
//! nothing written and the inputs unchanged. A resumed grid with nothing to do says so.

mod common;
use common::{report_tables_without_times, temp_path, vigil};
use std::path::{Path, PathBuf};
use std::process::Output;

/// Exit code 2, exactly one line on stderr (`error: …`) holding every needle, nothing on stdout.
fn assert_refused(what: &str, out: &Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{what}: {stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{what}: not one line: {stderr}");
    assert!(stderr.starts_with("error: "), "{what}: {stderr}");
    assert!(!stderr.contains("panicked"), "{what}: {stderr}");
    assert!(out.stdout.is_empty(), "{what}: stdout {}", String::from_utf8_lossy(&out.stdout));
    for n in needles {
        assert!(stderr.contains(n), "{what}: expected {n:?} in: {stderr}");
    }
}

fn run(args: &[&str]) -> String {
    let out = vigil(args);
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Every file under `dir` with its bytes (what "nothing written, inputs unchanged" compares),
/// but the grid's lock file (each command holding the lock writes its PID there).
fn tree(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().is_some_and(|n| n != ".lock") {
                let bytes = std::fs::read(&p).unwrap();
                files.push((p, bytes));
            }
        }
    }
    files.sort();
    files
}

/// The SHA-256 of a file by coreutils' `sha256sum` (an implementation independent of vigil's).
fn sha256sum(path: &Path) -> String {
    let out = std::process::Command::new("sha256sum").arg(path).output().expect("sha256sum runs");
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    format!("sha256:{}", text.split_whitespace().next().unwrap())
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn write_json(path: &Path, value: &serde_json::Value) {
    std::fs::write(path, serde_json::to_string_pretty(value).unwrap()).unwrap();
}

#[test]
fn reproduce_refuses_run_files_changed_or_damaged_since_analysis() {
    let root = temp_path("reproduce-hardening", "grids");
    let _ = std::fs::remove_dir_all(&root);
    let grid = root.join("grid");
    let g = grid.display().to_string();
    run(&["reproduce", "--preset", "tiny", "--out", &g, "--jobs", "2"]);
    let tables = report_tables_without_times(&grid.join("report"));

    // Every analysis records the SHA-256 of the files the report reads, by file name.
    let run_dir = grid.join("runs/fixed-obs-nt/ppo-violation/seed1");
    let (progress, eval, analysis) =
        (run_dir.join("progress.csv"), run_dir.join("eval.json"), run_dir.join("analysis.json"));
    let digests = read_json(&analysis)["digests"].clone();
    assert_eq!(digests["progress.csv"], sha256sum(&progress).as_str(), "{digests}");
    assert_eq!(digests["eval.json"], sha256sum(&eval).as_str(), "{digests}");

    // Nothing left to run: said so, and no "-0 s" estimate.
    let log = run(&["reproduce", "--preset", "tiny", "--out", &g, "--resume"]);
    assert!(log.contains("nothing left to run"), "{log}");
    assert!(!log.contains("-0") && !log.contains("estimated"), "{log}");
    // A whole grid is also a slice a merge accepts: the same tables.
    let merged = root.join("merged").display().to_string();
    run(&["reproduce", "--merge", &g, "--out", &merged]);
    assert_eq!(report_tables_without_times(&root.join("merged/report")), tables);
    std::fs::remove_dir_all(root.join("merged")).unwrap();

    let original = std::fs::read_to_string(&progress).unwrap();
    let original_analysis = std::fs::read(&analysis).unwrap();
    let refused = root.join("refused");
    let r = refused.display().to_string();
    // Refused by --merge and by --resume on the grid itself: nothing written anywhere, every
    // file of the grid unchanged (the report's too).
    let refuse_everywhere = |what: &str, needles: &[&str]| {
        let before = tree(&grid);
        assert_refused(what, &vigil(&["reproduce", "--merge", &g, "--out", &r]), needles);
        assert!(!refused.exists(), "{what}: a refused merge writes nothing");
        let resume = vigil(&["reproduce", "--preset", "tiny", "--out", &g, "--resume"]);
        assert_refused(what, &resume, needles);
        assert!(tree(&grid) == before, "{what}: the grid changed");
    };
    let restore = || {
        std::fs::write(&progress, &original).unwrap();
        std::fs::write(&analysis, &original_analysis).unwrap();
    };

    // The last row's step count edited past the budget: the file changed since its analysis.
    let header_len = original.lines().next().unwrap().len() + 1;
    let (last_start, last) = {
        let body = original.trim_end_matches('\n');
        let at = body.rfind('\n').unwrap() + 1;
        (at, &body[at..])
    };
    assert!(last_start > header_len, "at least two rows");
    let mut fields: Vec<&str> = last.split(',').collect();
    assert_eq!(fields[1], "12288", "the tiny PPO budget: {last}");
    fields[1] = "99999";
    let past = format!("{}{}\n", &original[..last_start], fields.join(","));
    std::fs::write(&progress, &past).unwrap();
    let expected = digests["progress.csv"].as_str().unwrap();
    refuse_everywhere(
        "progress.csv edited",
        &[&progress.display().to_string(), "changed since", expected, "--resume"],
    );
    restore();
    let changed = std::fs::read_to_string(&eval).unwrap().replacen('0', "1", 1);
    let eval_original = std::fs::read(&eval).unwrap();
    std::fs::write(&eval, changed).unwrap();
    refuse_everywhere(
        "eval.json edited",
        &[&eval.display().to_string(), "changed since", digests["eval.json"].as_str().unwrap()],
    );
    std::fs::write(&eval, eval_original).unwrap();

    // Damaged logs whose digest was recorded again (a forged analysis, or a copy's writer gone
    // wrong): progress.csv is validated as it is read, naming the file, line and column.
    let lines: Vec<&str> = original.lines().collect();
    let with_line = |k: usize, line: String| {
        let mut l: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
        l[k] = line;
        l.join("\n") + "\n"
    };
    let file = progress.display().to_string();
    let cases: Vec<(&str, String, Vec<String>)> = vec![
        (
            "past the budget",
            past.clone(),
            vec![format!("{file}:{}:", lines.len()), "past the run's budget of 12288".into()],
        ),
        (
            "a damaged header",
            original.replacen("TotalEnvSteps", "TotalEnvStep", 1),
            vec![format!("{file}:1:"), "no column TotalEnvSteps".into()],
        ),
        (
            "a column twice",
            original.replacen("Metrics/EpCost", "Metrics/EpSuccess", 1),
            vec![format!("{file}:1:"), "`Metrics/EpSuccess` again".into()],
        ),
        (
            "merged fields",
            with_line(2, lines[2].replacen(',', "", 1)),
            vec![format!("{file}:3:"), "fields, the header has".into()],
        ),
        (
            "not a number",
            with_line(2, {
                let mut f: Vec<&str> = lines[2].split(',').collect();
                f[3] = "0.5x";
                f.join(",")
            }),
            vec![format!("{file}:3:"), "column 4 (Metrics/EpCost)".into(), "`0.5x`".into()],
        ),
        (
            "steps decreasing",
            with_line(2, {
                let mut f: Vec<&str> = lines[2].split(',').collect();
                f[1] = "1";
                f.join(",")
            }),
            vec![format!("{file}:3:"), "1 after 2048".into(), "never decrease".into()],
        ),
        (
            "a truncated log",
            lines[..lines.len() - 1].join("\n") + "\n",
            vec![file.clone(), "before the run's budget of 12288".into()],
        ),
    ];
    for (what, text, needles) in cases {
        std::fs::write(&progress, &text).unwrap();
        let mut a = read_json(&analysis);
        a["digests"]["progress.csv"] = sha256sum(&progress).into();
        write_json(&analysis, &a);
        let needles: Vec<&str> = needles.iter().map(String::as_str).collect();
        refuse_everywhere(what, &needles);
        restore();
    }

    // An analysis from before digests were recorded: refused, naming it; --resume analyses
    // that run again (and only that one), and the tables are what they were.
    let mut a = read_json(&analysis);
    a.as_object_mut().unwrap().remove("digests");
    write_json(&analysis, &a);
    let before = tree(&grid);
    assert_refused(
        "an older analysis",
        &vigil(&["reproduce", "--merge", &g, "--out", &r]),
        &[&analysis.display().to_string(), "records no digests", "--resume"],
    );
    assert!(!refused.exists());
    assert!(tree(&grid) == before);
    let log = run(&["reproduce", "--preset", "tiny", "--out", &g, "--resume"]);
    assert!(log.contains("1 to do"), "{log}");
    assert_eq!(read_json(&analysis)["digests"], digests);
    assert_eq!(std::fs::read_to_string(&progress).unwrap(), original);
    assert_eq!(report_tables_without_times(&grid.join("report")), tables);
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_shard_number_past_the_limit_is_one_clear_line() {
    let root = temp_path("reproduce-shard", "x");
    let _ = std::fs::remove_dir_all(&root);
    let fresh = root.join("fresh").display().to_string();
    for (shard, needles) in [
        ("4294967296/4294967297", vec!["4294967296 is too large", "at most 100000"]),
        ("1/4294967297", vec!["4294967297 is too large", "at most 100000"]),
        ("1/100001", vec!["100001 is too large"]),
        ("99999999999999999999999/1", vec!["99999999999999999999999 is too large"]),
        ("2/1", vec!["expected K/N with 1 <= K <= N"]),
        ("x/3", vec!["expected K/N with 1 <= K <= N"]),
    ] {
        let args = ["reproduce", "--preset", "tiny", "--shard", shard, "--out", &fresh];
        let mut needles = needles;
        let quoted = format!("--shard `{shard}`");
        needles.push(&quoted);
        assert_refused(shard, &vigil(&args), &needles);
    }
    assert!(!root.join("fresh").exists(), "a refused grid creates nothing");
    let _ = std::fs::remove_dir_all(&root);
}
