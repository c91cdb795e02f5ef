//! `vigil reproduce` end to end on the tiny preset: the report's tables are filled and its
//! figures decode, a second run resumes instead of recomputing, two shards merged give the
//! unsharded report, so do their compact results, and bad input is one clear line.

mod common;
use common::{assert_fails, report_tables_without_times, temp_path, vigil};

fn table<'a>(tables: &'a serde_json::Value, id: &str) -> &'a serde_json::Value {
    tables.as_array().unwrap().iter().find(|t| t["id"] == id).unwrap_or_else(|| panic!("{id}"))
}

/// Every cell of a table holds a number (a cell may hold several, e.g. "[0.1, 0.3]").
fn assert_numbers(tables: &serde_json::Value, id: &str, text_columns: usize) {
    let t = table(tables, id);
    let rows = t["rows"].as_array().unwrap();
    assert!(!rows.is_empty(), "{id} has no rows");
    for row in rows {
        for cell in &row.as_array().unwrap()[text_columns..] {
            let Some(cell) = cell.as_str() else { continue }; // a time, left out
            let number = cell
                .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == 'e'))
                .any(|part| part.parse::<f64>().is_ok());
            assert!(number, "{id}: `{cell}` in {row:?} is not a number");
        }
    }
}

fn run(args: &[&str]) -> String {
    let out = vigil(args);
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn the_tiny_grid_reports_resumes_and_merges_its_shards() {
    let root = temp_path("reproduce", "grids");
    let _ = std::fs::remove_dir_all(&root);
    let whole = root.join("whole");
    let w = whole.display().to_string();
    run(&["reproduce", "--preset", "tiny", "--out", &w, "--jobs", "2"]);
    let report = whole.join("report");
    let tables = report_tables_without_times(&report);
    assert_numbers(&tables, "table1", 2);
    assert_numbers(&tables, "table2", 2);
    assert_numbers(&tables, "table3", 2);
    // Beside each PPO_violation and DuelDDQN_violation row, its models with the shield folded
    // in: every property proven (sound bounds [0, 0]), and a row in the arena's table.
    let rows = |id| table(&tables, id)["rows"].as_array().unwrap().clone();
    let folded = |row: &serde_json::Value| row[1].as_str().unwrap().ends_with("+ folded shield");
    let table3: Vec<_> = rows("table3").into_iter().filter(folded).collect();
    assert!(table3.iter().any(|r| r[1] == "PPO_violation + folded shield"), "{table3:?}");
    for row in &table3 {
        for k in 0..3 {
            assert_eq!(row[3 + 3 * k], "[0.000, 0.000]", "{row:?}");
        }
    }
    assert!(rows("table2").iter().any(folded));
    let claims = table(&tables, "claims")["rows"].as_array().unwrap().clone();
    for row in &claims {
        let verdict = row[9].as_str().unwrap();
        assert!(["holds", "does not hold", "inconclusive"].contains(&verdict), "{row:?}");
    }
    // Every figure the page shows exists and decodes as a PNG with pixels (its SVG too).
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    let images: Vec<&str> =
        html.split("src=\"").skip(1).map(|s| s.split('"').next().unwrap()).collect();
    assert!(images.len() >= 5, "{images:?}");
    for src in images {
        let file = std::fs::File::open(report.join(src)).unwrap();
        let reader = png::Decoder::new(std::io::BufReader::new(file)).read_info().unwrap();
        assert!(reader.info().width > 100 && reader.info().height > 100, "{src}");
        let svg = std::fs::read_to_string(report.join(src.replace(".png", ".svg"))).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("</svg>"), "{src}");
    }
    assert!(!html.contains("http://") && !html.contains("https://"), "the page is offline");
    // What a reader sees in a real browser: no console error, every image drawn, the tables.
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/check_report.py");
    let out = std::process::Command::new("python3")
        .arg(script)
        .arg(report.join("index.html"))
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "headless Chromium: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );

    // Again: refused without --resume; with it, nothing is recomputed.
    assert_fails(
        &["reproduce", "--preset", "tiny", "--out", &w],
        &vigil(&["reproduce", "--preset", "tiny", "--out", &w]),
        &["already holds this grid", "--resume"],
    );
    let analysis = whole.join("runs/fixed-obs-nt/ppo-violation/seed1/analysis.json");
    let before = std::fs::metadata(&analysis).unwrap().modified().unwrap();
    let log = run(&["reproduce", "--preset", "tiny", "--out", &w, "--resume"]);
    assert!(log.contains("nothing left to run") && !log.contains("-0"), "{log}");
    assert_eq!(std::fs::metadata(&analysis).unwrap().modified().unwrap(), before);
    assert_eq!(report_tables_without_times(&report), tables);

    // Two shards, merged: the unsharded tables.
    let shards: Vec<String> =
        (1..=2).map(|k| root.join(format!("shard{k}")).display().to_string()).collect();
    for (k, dir) in shards.iter().enumerate() {
        let log = run(&[
            "reproduce",
            "--preset",
            "tiny",
            "--out",
            dir,
            "--shard",
            &format!("{}/2", k + 1),
        ]);
        assert!(log.contains("shard") && log.contains("--merge"), "{log}");
    }
    let merged = root.join("merged").display().to_string();
    run(&["reproduce", "--merge", &shards[0], &shards[1], "--out", &merged]);
    assert_eq!(report_tables_without_times(&root.join("merged/report")), tables);
    // Compact results, a shard at a time: no training state, progress.csv cut to the report's
    // columns; once both are in, the report is the unsharded one — and so is a merge of them.
    let compact = root.join("compact");
    let c = compact.display().to_string();
    let log = run(&["reproduce", "--compact", &shards[0], "--out", &c]);
    assert!(log.contains("the report is written once every slice is in"), "{log}");
    assert!(!compact.join("report").exists());
    run(&["reproduce", "--compact", &shards[1], "--out", &c]);
    assert_eq!(report_tables_without_times(&compact.join("report")), tables);
    let run_dir = compact.join("runs/fixed-obs-nt/ppo-violation/seed1");
    assert!(run_dir.join("final.safetensors").is_file() && run_dir.join("config.toml").is_file());
    assert!(!run_dir.join("checkpoints").exists());
    let header = std::fs::read_to_string(run_dir.join("progress.csv")).unwrap();
    assert_eq!(header.lines().next().unwrap().split(',').count(), 6, "{header}");
    let rebuilt = root.join("rebuilt").display().to_string();
    run(&["reproduce", "--merge", &c, "--out", &rebuilt]);
    assert_eq!(report_tables_without_times(&root.join("rebuilt/report")), tables);
    // Slices of another grid (here: another vigil version) are refused, nothing written.
    let foreign = root.join("foreign");
    std::fs::create_dir_all(&foreign).unwrap();
    let grid = std::fs::read_to_string(root.join("shard2/grid.json")).unwrap();
    let version = format!("\"vigil\": \"{}\"", env!("CARGO_PKG_VERSION"));
    assert!(grid.contains(&version), "{grid}");
    std::fs::write(foreign.join("grid.json"), grid.replace(&version, "\"vigil\": \"0.0.1\""))
        .unwrap();
    let refused = root.join("refused").display().to_string();
    let f = foreign.display().to_string();
    assert_fails(
        &["merge another version"],
        &vigil(&["reproduce", "--merge", &shards[0], &f, "--out", &refused]),
        &["holds another grid", "vigil 0.0.1"],
    );
    assert!(!root.join("refused").exists());
    // A merge that misses a shard names the run it lacks.
    let partial = root.join("partial").display().to_string();
    assert_fails(
        &["merge one shard"],
        &vigil(&["reproduce", "--merge", &shards[0], "--out", &partial]),
        &["no shard holds the finished run"],
    );
    assert!(!root.join("partial").exists(), "a refused merge writes nothing");
    // With --partial it reports on the runs there are, and says which are missing.
    run(&["reproduce", "--merge", &shards[0], "--out", &partial, "--partial"]);
    let md = std::fs::read_to_string(root.join("partial/report/report.md")).unwrap();
    assert!(md.contains("partial report: ") && md.contains("seeds 2 missing"), "{md}");
    let partial_tables = report_tables_without_times(&root.join("partial/report"));
    assert_ne!(partial_tables, tables);
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn bad_reproduce_input_is_one_clear_line() {
    let root = temp_path("reproduce-bad", "x");
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(root.join("other")).unwrap();
    std::fs::write(root.join("other/notes.txt"), "mine").unwrap();
    let other = root.join("other").display().to_string();
    let fresh = root.join("fresh").display().to_string();
    for (args, needles) in [
        (
            vec!["reproduce", "--preset", "huge", "--out", &fresh],
            vec!["unknown preset `huge`", "quick"],
        ),
        (
            vec!["reproduce", "--preset", "tiny", "--shard", "0/3", "--out", &fresh],
            vec!["--shard `0/3`"],
        ),
        (
            vec!["reproduce", "--preset", "tiny", "--shard", "4/3", "--out", &fresh],
            vec!["1 <= K <= N"],
        ),
        (vec!["reproduce", "--preset", "tiny", "--out", &other], vec!["holds something else"]),
        (vec!["reproduce", "--merge", &other, "--out", &fresh], vec!["grid.json"]),
    ] {
        assert_fails(&args, &vigil(&args), &needles);
    }
    assert_eq!(std::fs::read_to_string(root.join("other/notes.txt")).unwrap(), "mine");
    assert!(!root.join("fresh").exists(), "a refused grid creates nothing");
    std::fs::remove_dir_all(&root).unwrap();
}
