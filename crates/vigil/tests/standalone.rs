//! The repository stands alone: no tracked file points outside it at the project's shared
//! folder (test data and documents live in `data/` and `docs/`). `.ci/run` checks the same
//! thing the way a user would, by running the test suite in a fresh clone — the README's test
//! command, which the last test here holds it to.

mod common;

use common::repo;
use std::process::Command;

#[test]
fn no_tracked_file_refers_to_the_shared_folder_beside_the_repository() {
    let root = repo();
    let out = Command::new("git")
        .args(["ls-files", "-z"])
        .current_dir(&root)
        .output()
        .unwrap_or_else(|e| panic!("cannot run `git ls-files` in {}: {e}", root.display()));
    assert!(
        out.status.success(),
        "`git ls-files` failed in {} (this test needs a git checkout): {}",
        root.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let files: Vec<&str> = std::str::from_utf8(&out.stdout)
        .expect("file names are UTF-8")
        .split('\0')
        .filter(|f| !f.is_empty())
        .collect();
    assert!(files.contains(&"data/README.md"), "data/README.md must be tracked");
    // Built from two pieces so that this file does not match itself.
    let needle = ["..", "/shared"].concat();
    let mut offenders = Vec::new();
    for f in files {
        // A tracked file deleted in the working tree is not part of the checkout.
        let Ok(bytes) = std::fs::read(root.join(f)) else { continue };
        let text = String::from_utf8_lossy(&bytes);
        for (i, line) in text.lines().enumerate() {
            if line.contains(&needle) {
                offenders.push(format!("{f}:{}: {}", i + 1, line.trim()));
            }
        }
    }
    assert!(
        offenders.is_empty(),
        "these tracked files refer to `{needle}` outside the repository (use data/ or docs/):\n{}",
        offenders.join("\n")
    );
}

/// CI runs the README's test command: the command in `.ci/run` is the README's, up to pip's
/// quiet flags.
#[test]
fn ci_runs_the_readme_test_command() {
    let root = repo();
    let read = |p: &str| std::fs::read_to_string(root.join(p)).unwrap();
    let (readme, ci) = (read("README.md"), read(".ci/run"));
    let is_command = |l: &&str| l.starts_with(".ci/install-deps && ");
    let readme_cmd = readme.lines().find(is_command).expect("the README gives the test command");
    let ci_cmd = ci.lines().find(is_command).expect(".ci/run runs a test command");
    assert_eq!(ci_cmd.replace(" --quiet --disable-pip-version-check", ""), readme_cmd);
}
