//! The repository stands alone: no tracked file points outside it at the project's shared
//! folder (test data and documents live in `data/` and `docs/`). `.ci/run` checks the same
//! thing the way a user would, by running the test suite in a fresh clone.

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
