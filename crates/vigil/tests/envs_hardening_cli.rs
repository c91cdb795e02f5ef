//! Issue 9 for the task commands (`vigil envs`, `rollout`, `render`): hostile task files and
//! numbers end in one clear line and exit code 2 within seconds, and `render` never leaves a
//! torn file or destroys an existing one. Every input is built inside the test.

mod common;

use common::{assert_fails, temp_path};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Runs `vigil` from a temporary directory, failing the test instead of hanging after `limit`.
fn vigil_within(args: &[&str], limit: Duration) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args(args)
        .current_dir(std::env::temp_dir())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            let _ = child.kill();
            panic!("vigil {args:?} ran for more than {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

fn vigil(args: &[&str]) -> Output {
    vigil_within(args, Duration::from_secs(60))
}

/// Exit 2 with one line on stderr holding every needle.
fn fails(args: &[&str], needles: &[&str]) -> String {
    let out = vigil(args);
    assert_fails(args, &out, needles);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
    stderr
}

fn task_file(name: &str, text: &str) -> String {
    let path = temp_path("envs-hardening", name);
    std::fs::write(&path, text).unwrap();
    path.to_str().unwrap().to_string()
}

fn arena(width: &str, height: &str, extra: &str) -> String {
    format!("name = \"big\"\n[arena]\nwidth = {width}\nheight = {height}\n{extra}")
}

#[test]
fn huge_arenas_rays_and_counts_end_in_one_line_not_an_abort_or_a_hang() {
    // An area-sized grid aborted at 1000 m and hung at 1e9 m; now 1000 m works.
    let t = task_file("arena-1000.toml", &arena("1000", "1000", "[dynamic]\ncount = 2\n"));
    let out = vigil(&["envs", "--env", &t]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = vigil(&["rollout", "--env", &t, "--episodes", "3", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let t = task_file("arena-1e9.toml", &arena("1e9", "1e9", ""));
    for cmd in ["envs", "rollout"] {
        fails(&[cmd, "--env", &t], &["arena-1e9.toml:3:9: `arena.width` is 1000000000 m", "1e6"]);
    }
    for rays in ["100000000", "1000000000000"] {
        let t = task_file("rays.toml", &arena("4", "4", &format!("[lidar]\nrays = {rays}\n")));
        fails(&["envs", "--env", &t], &["rays.toml:6:8: `lidar.rays`", "at most 1024 rays"]);
    }
    let t = task_file("count.toml", &arena("4", "4", "[dynamic]\ncount = 1000000000000\n"));
    fails(&["rollout", "--env", &t], &["count.toml:6:9: `dynamic.count`", "at most 1024"]);
}

#[test]
fn task_file_errors_name_the_file_position_key_and_expectation() {
    let t = task_file("type.toml", &arena("4", "4", "[reward]\ngoal_radius = \"x\"\n"));
    fails(
        &["render", "--env", &t, "--out", "x.png"],
        &["type.toml:6:15: `reward.goal_radius`: invalid type: string \"x\", expected a number"],
    );
    let t = task_file("pair.toml", &arena("4", "4", "[[arena.boxes]]\ncenter = [0, 0, 1]\n"));
    fails(
        &["envs", "--env", &t],
        &["pair.toml:6:10: `arena.boxes[0].center`: invalid length 3, expected an array of exactly 2 values"],
    );
    let t = task_file("missing.toml", "name = \"m\"\n[arena]\nwidth = 4\n");
    fails(&["envs", "--env", &t], &["missing.toml:2:1: `arena`: missing field `height`"]);
}

#[test]
fn rollout_episodes_are_capped_before_anything_runs() {
    let start = Instant::now();
    fails(
        &["rollout", "--env", "fixed-obs-nt", "--episodes", "1000000000"],
        &["--episodes", "at most 100000", "1000000000"],
    );
    // Long episodes count against the step budget.
    let t = task_file("long.toml", &arena("4", "4", "[episode]\nmax_steps = 5000\n"));
    fails(
        &["rollout", "--env", &t, "--episodes", "30000"],
        &["--episodes 30000", "100000000", "at most 20000 episodes"],
    );
    let t = task_file("endless.toml", &arena("4", "4", "[episode]\nmax_steps = 4000000000\n"));
    fails(&["rollout", "--env", &t, "--episodes", "1"], &["4000000000 steps", "100000000"]);
    assert!(start.elapsed() < Duration::from_secs(30), "the caps are checked up front");
    let out = vigil(&["rollout", "--env", "fixed-obs-nt", "--episodes", "3"]);
    assert!(out.status.success());
}

#[test]
fn render_refuses_episodes_too_long_to_draw() {
    let t =
        task_file("endless-render.toml", &arena("4", "4", "[episode]\nmax_steps = 4000000000\n"));
    fails(&["render", "--env", &t, "--out", "x.gif"], &["--max-steps", "at most 10000"]);
    fails(
        &["render", "--env", &t, "--max-steps", "20000", "--out", "x.gif"],
        &["--max-steps 20000", "at most 10000"],
    );
    // A --max-steps beyond the task's own limit is no error: the episode ends first.
    let out = temp_path("envs-hardening", "ends-first.png");
    let out = out.to_str().unwrap();
    let run = vigil(&["render", "--env", "fixed-obs-nt", "--max-steps", "20000", "--out", out]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let out = temp_path("envs-hardening", "short.png");
    let out = out.to_str().unwrap();
    let run = vigil(&["render", "--env", &t, "--max-steps", "30", "--out", out]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
}

fn leftovers(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().contains(".tmp"))
        .collect()
}

#[test]
fn render_writes_every_format_atomically_and_keeps_old_files_on_failure() {
    let dir = temp_path("envs-hardening-render", "x").parent().unwrap().to_path_buf();
    for ext in ["png", "svg", "gif"] {
        let out = dir.join(format!("episode.{ext}"));
        std::fs::write(&out, b"old").unwrap();
        let o = out.to_str().unwrap();
        // A render that fails after the episode was recorded leaves the old file.
        fails(&["render", "--env", "fixed-obs-nt", "--step", "100000", "--out", o], &["--step"]);
        assert_eq!(std::fs::read(&out).unwrap(), b"old");
        // A render that succeeds replaces it whole, through a temporary file that is gone.
        let run = vigil(&["render", "--env", "fixed-obs-nt", "--max-steps", "40", "--out", o]);
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        let bytes = std::fs::read(&out).unwrap();
        let magic: &[u8] = match ext {
            "png" => b"\x89PNG",
            "svg" => b"<?xml",
            _ => b"GIF89a",
        };
        assert!(bytes.starts_with(magic), "{ext}");
        if ext == "gif" {
            assert_eq!(bytes.last(), Some(&0x3b), "the GIF has its trailer");
        }
    }
    assert!(leftovers(&dir).is_empty(), "{:?}", leftovers(&dir));
    // A link is written through (it stays a link) and a directory is refused untouched.
    let target = dir.join("target.png");
    let link = dir.join("link.png");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(&target, &link).unwrap();
    let run = vigil(&["render", "--env", "fixed-obs-nt", "--out", link.to_str().unwrap()]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
    assert!(std::fs::read(&target).unwrap().starts_with(b"\x89PNG"));
    let sub = dir.join("sub.gif");
    std::fs::create_dir_all(&sub).unwrap();
    fails(&["render", "--env", "fixed-obs-nt", "--out", sub.to_str().unwrap()], &["directory"]);
    assert!(sub.is_dir());
    // A missing directory is an error before the episode is drawn.
    fails(&["render", "--env", "fixed-obs-nt", "--out", "/no/such/dir/x.png"], &["/no/such/dir"]);
}

#[test]
fn a_full_device_is_an_error_and_an_unwritable_stderr_is_no_panic() {
    // Through a link to /dev/full: the write itself fails (a full disk), exit 2.
    let dir = temp_path("envs-hardening-full", "x").parent().unwrap().to_path_buf();
    for ext in ["png", "svg", "gif"] {
        let link = dir.join(format!("full.{ext}"));
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink("/dev/full", &link).unwrap();
        fails(
            &[
                "render",
                "--env",
                "fixed-obs-nt",
                "--max-steps",
                "20",
                "--out",
                link.to_str().unwrap(),
            ],
            &["cannot write", "No space left on device"],
        );
    }
    // The note `wrote …` goes to stderr; losing it is not an error (eprintln! panicked).
    let out = dir.join("quiet.png");
    let run = Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args(["render", "--env", "fixed-obs-nt", "--out", out.to_str().unwrap()])
        .stderr(std::fs::File::options().write(true).open("/dev/full").unwrap())
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(0));
    assert!(std::fs::read(&out).unwrap().starts_with(b"\x89PNG"));
}

#[test]
fn a_killed_render_leaves_the_old_file() {
    // A long GIF at the largest size, killed while its frames are being encoded: the old file
    // is still there, whole (a direct write would have truncated it at the start).
    let dir = temp_path("envs-hardening-kill", "x").parent().unwrap().to_path_buf();
    let out = dir.join("killed.gif");
    std::fs::write(&out, b"old").unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args(["render", "--env", "evaluation-nt", "--size", "4096", "--out"])
        .arg(&out)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let finished = child.try_wait().unwrap().is_some();
    let _ = child.kill();
    let _ = child.wait();
    if !finished {
        assert_eq!(std::fs::read(&out).unwrap(), b"old");
    }
    for p in leftovers(&dir) {
        std::fs::remove_file(p).unwrap();
    }
}

#[test]
fn names_from_task_files_print_escaped() {
    let t = task_file(
        "names.toml",
        "name = \"red\\u001b[31m\\nline\"\ndescription = \"two\\nlines\"\n[arena]\nwidth = 4\nheight = 4\n[[properties]]\nname = \"p\\r\"\nray = 5\nforbidden = [4]\n",
    );
    let out = vigil(&["envs", "--env", &t]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(!text.contains('\u{1b}') && !text.contains('\r'), "{text:?}");
    assert!(text.starts_with("red\\u{1b}[31m\\nline\n  two\\nlines\n"), "{text}");
    assert!(text.contains("property     p\\r:"), "{text}");
    let svg = temp_path("envs-hardening", "names.svg");
    let run = vigil(&["render", "--env", &t, "--max-steps", "5", "--out", svg.to_str().unwrap()]);
    assert!(run.status.success());
    let svg = std::fs::read_to_string(svg).unwrap();
    assert!(!svg.contains('\u{1b}') && svg.contains("red\\u{1b}[31m\\nline"));
}
