//! The paper-scale results committed under `results/paper/` stay readable by this build: the
//! grid they belong to is still this vigil's `paper` grid, every run's files match the digests
//! its analysis recorded, and the report rebuilds from them (partially while slices are still
//! missing). The rebuilt tables equal the committed report's (the partial one's until every
//! slice is in).

mod common;
use common::{report_tables_without_times, temp_path, vigil};
use std::path::Path;

#[test]
fn the_committed_paper_results_rebuild_their_report() {
    let results = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../results/paper");
    let out = temp_path("committed-paper", "report-dir");
    let o = out.display().to_string();
    let args = ["reproduce", "--merge", &results.display().to_string(), "--out", &o, "--partial"];
    let run = vigil(&args);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    let md = std::fs::read_to_string(out.join("report/report.md")).unwrap();
    assert!(md.contains("preset `paper`"), "{md}");
    let committed = results.join("report");
    if committed.is_dir() {
        assert!(!md.contains("partial report: "), "a committed report needs every run:\n{md}");
        assert_eq!(
            report_tables_without_times(&out.join("report")),
            report_tables_without_times(&committed)
        );
    } else {
        assert!(md.contains("partial report: "), "{md}");
        // The committed partial report is the one these runs give (rebuild it after adding a
        // slice: `vigil reproduce --merge results/paper --partial --out
        // results/paper/partial-report`).
        let partial = results.join("partial-report/report");
        if partial.is_dir() {
            assert_eq!(
                report_tables_without_times(&out.join("report")),
                report_tables_without_times(&partial),
                "results/paper/partial-report is stale"
            );
        }
    }
    std::fs::remove_dir_all(out.parent().unwrap()).unwrap();
}
