//! vigil-ros against a real ROS 1 master and a rospy peer (no mocks).
//!
//! Each test starts `rosmaster --core` on a free loopback port (ROS_HOSTNAME=localhost,
//! ROS_IP=127.0.0.1, a temporary ROS_HOME) in its own process group, a simulated TurtleBot3
//! (`tests/turtlebot_sim.py`, a rospy node run by /usr/bin/python3) and the `vigil-ros` binary,
//! and stops them all with SIGTERM to their process groups. The node prints every command as a
//! JSON line (`--json`); the simulator logs every /cmd_vel it receives and every pose it
//! publishes. The checks compare these logs with vigil-env and vigil-rl computing the same
//! things — never a speed, only generous time limits for things to happen.
//!
//! `VIGIL_ROS_KEEP_LOGS=1` keeps every test's logs (they are kept anyway when it fails).
//!
//! The Debian packages (ros-core, python3-rospy and the message packages) come from `.ci/install-deps` (which `.ci/run` runs).
//! Without them the tests say so and pass, except under CI (`CI` set), where they fail.

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};
use vigil_env::Policy;
use vigil_env::{Action, Env, NavEnv, Pose};
use vigil_env::{BoxConfig, TaskConfig};
use vigil_rl::{NetworkPolicy, Shield};

const PYTHON: &str = "/usr/bin/python3";
/// The tests run one at a time: each has its own master, but two robots on a loaded 2-core
/// machine would only slow each other down.
static SERIAL: Mutex<()> = Mutex::new(());

fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn model() -> PathBuf {
    crate_dir().join("../../examples/nav-policy.safetensors")
}

/// Whether ROS 1 and rospy are installed; panics under CI when they are not.
fn ros_installed() -> bool {
    let master = Command::new("rosmaster")
        .arg("--help")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    let rospy = Command::new(PYTHON)
        .args(["-c", "import rospy, sensor_msgs.msg, nav_msgs.msg, geometry_msgs.msg"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if master && rospy {
        return true;
    }
    let what = "ROS 1 (rosmaster) and rospy under /usr/bin/python3 are needed: run .ci/install-deps (as root), or \
                apt-get install ros-core python3-rospy python3-sensor-msgs python3-geometry-msgs \
                python3-nav-msgs ros-sensor-msgs ros-geometry-msgs ros-nav-msgs";
    if std::env::var_os("CI").is_some() {
        panic!("{what}");
    }
    eprintln!("skipped: {what}");
    false
}

/// A child in its own process group, stopped with SIGTERM to the group (then SIGKILL).
struct Group {
    child: Child,
    name: &'static str,
}

impl Group {
    fn spawn(mut cmd: Command, name: &'static str) -> Group {
        cmd.process_group(0);
        let child = cmd.spawn().unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        Group { child, name }
    }

    fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child's process group.
        unsafe { libc::kill(-(self.child.id() as i32), sig) };
    }

    fn alive(&mut self) -> bool {
        self.child.try_wait().map(|s| s.is_none()).unwrap_or(false)
    }

    /// SIGTERM to the group; the exit status, waiting up to `patience`.
    fn stop(&mut self, patience: Duration) -> Option<std::process::ExitStatus> {
        if let Ok(Some(s)) = self.child.try_wait() {
            return Some(s);
        }
        self.signal(libc::SIGTERM);
        let deadline = Instant::now() + patience;
        while Instant::now() < deadline {
            if let Ok(Some(s)) = self.child.try_wait() {
                self.signal(libc::SIGKILL); // anything it left behind in its group
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        eprintln!("{} did not stop on SIGTERM: killed", self.name);
        self.signal(libc::SIGKILL);
        let _ = self.child.wait();
        None
    }
}

impl Drop for Group {
    fn drop(&mut self) {
        self.stop(Duration::from_secs(10));
    }
}

/// A ROS master of our own and the environment that points at it.
struct Ros {
    dir: PathBuf,
    env: Vec<(String, String)>,
    _master: Group,
}

impl Ros {
    fn start(test: &str) -> Ros {
        let dir = std::env::temp_dir().join(format!("vigil-ros-{test}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("ros_home")).unwrap();
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let env = vec![
            ("ROS_MASTER_URI".to_string(), format!("http://localhost:{port}")),
            ("ROS_HOSTNAME".to_string(), "localhost".to_string()),
            ("ROS_IP".to_string(), "127.0.0.1".to_string()),
            ("ROS_HOME".to_string(), dir.join("ros_home").display().to_string()),
            ("ROS_LOG_DIR".to_string(), dir.join("ros_home/log").display().to_string()),
        ];
        let mut cmd = Command::new("rosmaster");
        cmd.args(["--core", "-p", &port.to_string()]).envs(env.iter().cloned());
        cmd.stdout(file(&dir.join("master.log"))).stderr(file(&dir.join("master.log")));
        let mut master = Group::spawn(cmd, "rosmaster");
        wait_for(Duration::from_secs(60), "the ROS master to listen", || {
            assert!(master.alive(), "rosmaster exited: {}", read(&dir.join("master.log")));
            std::net::TcpStream::connect(("127.0.0.1", port)).is_ok()
        });
        Ros { dir, env, _master: master }
    }

    fn command(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut cmd = Command::new(program);
        cmd.envs(self.env.iter().cloned()).stdin(Stdio::null());
        cmd
    }

    /// The simulated TurtleBot3 in `scene`, once it is advertised and subscribed.
    fn robot(&self, scene: &Value) -> (Group, PathBuf) {
        let (scene_path, log) = (self.dir.join("scene.json"), self.dir.join("sim.jsonl"));
        std::fs::write(&scene_path, scene.to_string()).unwrap();
        let mut cmd = self.command(PYTHON);
        cmd.arg(crate_dir().join("tests/turtlebot_sim.py")).arg(&scene_path).arg(&log);
        cmd.stdout(file(&self.dir.join("sim.out"))).stderr(file(&self.dir.join("sim.out")));
        let mut sim = Group::spawn(cmd, "turtlebot_sim.py");
        wait_for(Duration::from_secs(60), "the simulated robot to start", || {
            assert!(sim.alive(), "the simulator exited: {}", read(&self.dir.join("sim.out")));
            lines(&log).first().is_some_and(|l| l["ready"] == true)
        });
        (sim, log)
    }

    /// `vigil-ros --model MODEL --task fixed-obs-nt --json` with `args`; its stdout (JSON
    /// lines) and stderr go to files.
    fn node(&self, model: &Path, args: &[&str]) -> (Group, PathBuf, PathBuf) {
        let (out, err) = (self.dir.join("node.jsonl"), self.dir.join("node.log"));
        let mut cmd = self.command(env!("CARGO_BIN_EXE_vigil-ros"));
        cmd.arg("--model").arg(model).args(["--task", "fixed-obs-nt", "--json"]).args(args);
        cmd.stdout(file(&out)).stderr(file(&err));
        (Group::spawn(cmd, "vigil-ros"), out, err)
    }
}

impl Drop for Ros {
    fn drop(&mut self) {
        if std::thread::panicking() || std::env::var_os("VIGIL_ROS_KEEP_LOGS").is_some() {
            eprintln!("logs kept in {}", self.dir.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

fn file(path: &Path) -> std::fs::File {
    std::fs::OpenOptions::new().create(true).append(true).open(path).unwrap()
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

/// The complete JSON lines of a file written by another process.
fn lines(path: &Path) -> Vec<Value> {
    let Ok(f) = std::fs::File::open(path) else { return Vec::new() };
    BufReader::new(f)
        .lines()
        .map_while(Result::ok)
        .map_while(|l| serde_json::from_str(&l).ok())
        .collect()
}

fn wait_for(limit: Duration, what: &str, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + limit;
    while !done() {
        assert!(Instant::now() < deadline, "timed out after {limit:?} waiting for {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn f32s(v: &Value) -> Vec<f32> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn status(line: &Value) -> &str {
    line["status"].as_str().unwrap()
}

/// The simulator's scene as a vigil-env task: fixed-obs-nt with the scene's arena and boxes.
fn scene_task(scene: &Value) -> NavEnv {
    let mut cfg = TaskConfig::builtin("fixed-obs-nt").unwrap();
    cfg.arena.width = 2.0 * scene["half_width"].as_f64().unwrap();
    cfg.arena.height = 2.0 * scene["half_height"].as_f64().unwrap();
    cfg.arena.cylinders.clear();
    cfg.dynamic.count = 0;
    cfg.arena.boxes = scene["boxes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| {
            let b = f64s(b);
            BoxConfig {
                center: [(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0],
                size: [b[2] - b[0], b[3] - b[1]],
            }
        })
        .collect();
    NavEnv::new(cfg).unwrap()
}

/// (a) Every observation the node built from a scan and odometry of the same simulator tick
/// equals vigil-env's observation of the same scene, pose and goal within 1e-5. Returns how
/// many were compared.
fn check_observations(scene: &Value, node: &[Value], sim: &[Value]) -> usize {
    let mut env = scene_task(scene);
    let goal = f64s(&scene["goal"]);
    let lidar_min = 0.12; // the simulated LDS-01 reports 0 below this: maximum range
    let mut compared = 0;
    for line in node.iter().filter(|l| l["obs"].is_array()) {
        if line["scan_stamp"] != line["odom_stamp"] {
            continue;
        }
        let Some(tick) =
            sim.iter().find(|t| t["tick"].is_u64() && t["stamp"] == line["scan_stamp"])
        else {
            panic!("no simulator tick has stamp {}", line["scan_stamp"]);
        };
        let p = f64s(&tick["pose"]);
        let node_pose = f64s(&line["pose"]);
        for k in 0..3 {
            assert!((p[k] - node_pose[k]).abs() < 1e-9, "pose {p:?} read as {node_pose:?}");
        }
        env.set_state(Pose { x: p[0], y: p[1], theta: p[2] }, [goal[0], goal[1]]);
        let mut want = env.observation().to_vec();
        for (w, r) in want.iter_mut().zip(env.ranges()) {
            if *r < lidar_min {
                *w = 1.0;
            }
        }
        let got = f32s(&line["obs"]);
        let worst = want.iter().zip(&got).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(worst <= 1e-5, "at pose {p:?}: node {got:?}\nvigil-env {want:?}");
        compared += 1;
    }
    compared
}

/// (b) Every command the node computed is the policy's action (through the shield when it is
/// on) and that action's (v, ω), within the robot's limits; and what the robot received is a
/// run of what the node published, in order (the first messages of a connection may be lost,
/// none after). Returns the number of driving commands checked.
fn check_commands(node: &[Value], sim: &[Value], shield: bool) -> usize {
    let env = NavEnv::new(TaskConfig::builtin("fixed-obs-nt").unwrap()).unwrap();
    let net = vigil_nn::load(&model()).unwrap();
    let mut policy = NetworkPolicy::new(net, env.observation_space(), env.action_space()).unwrap();
    let mut vetting = Shield::new(env.properties().to_vec(), 6).unwrap();
    let (v_max, w_max) = env.action_map().limits();
    let mut driving = 0;
    for line in node {
        let (v, w) = (line["linear"].as_f64().unwrap(), line["angular"].as_f64().unwrap());
        assert!(v.abs() <= v_max && w.abs() <= w_max, "{line}");
        if status(line) != "drive" {
            assert_eq!((v, w), (0.0, 0.0), "{line}");
            continue;
        }
        driving += 1;
        let obs = f32s(&line["obs"]);
        assert_eq!(policy.outputs(&obs), &f32s(&line["outputs"])[..], "{line}");
        let Action::Discrete(proposed) = policy.act(&obs) else { unreachable!() };
        let action = if shield {
            let outputs = policy.outputs(&obs).to_vec();
            vetting.decide(&obs, &outputs).action
        } else {
            proposed
        };
        assert_eq!(line["proposed"].as_u64(), Some(proposed as u64), "{line}");
        assert_eq!(line["action"].as_u64(), Some(action as u64), "{line}");
        assert_eq!((v, w), env.velocities(Action::Discrete(action)).unwrap(), "{line}");
    }
    // The node publishes one twist per line, and three zeros on shutdown.
    let mut published: Vec<(f64, f64)> = Vec::new();
    for line in node {
        let twist = (line["linear"].as_f64().unwrap(), line["angular"].as_f64().unwrap());
        let times = if status(line) == "shutdown" { 3 } else { 1 };
        published.extend(std::iter::repeat_n(twist, times));
    }
    let received: Vec<(f64, f64)> = sim
        .iter()
        .filter(|l| l["cmd"].is_array())
        .map(|l| {
            let c = f64s(&l["cmd"]);
            (c[0], c[1])
        })
        .collect();
    assert!(received.len() >= 20, "the robot received only {} commands", received.len());
    assert!(
        published.windows(received.len()).any(|w| w == received.as_slice()),
        "the robot's {} commands are not a run of the node's {} published ones",
        received.len(),
        published.len()
    );
    driving
}

#[test]
fn observations_commands_shield_and_watchdog_on_a_real_master() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    if !ros_installed() {
        return;
    }
    let ros = Ros::start("scene");
    // The 4 m training arena with three boxes the lidar sees on the way to the goal.
    let scene = serde_json::json!({
        "half_width": 2.0, "half_height": 2.0,
        "boxes": [[-0.3, 0.5, 0.3, 0.9], [0.5, -1.4, 1.1, -0.9], [-1.6, -1.5, -1.1, -0.8]],
        "start": [-1.2, 0.0, 0.3], "goal": [1.4, 1.3], "rate": 10.0,
    });
    let (mut sim, sim_log) = ros.robot(&scene);
    let (mut node, out, err) = ros.node(&model(), &["--shield"]);
    let driving = |n: &[Value]| n.iter().filter(|l| status(l) == "drive").count();
    wait_for(Duration::from_secs(120), "40 driving commands", || {
        assert!(node.alive(), "vigil-ros exited: {}", read(&err));
        driving(&lines(&out)) >= 40 || lines(&out).iter().any(|l| status(l) == "goal_reached")
    });
    // (d) The scan stops: the watchdog stops the robot and keeps it stopped.
    sim.signal(libc::SIGUSR1);
    wait_for(Duration::from_secs(60), "15 watchdog stops", || {
        lines(&out).iter().filter(|l| status(l) == "stale_scan").count() >= 15
    });
    let status_code = node.stop(Duration::from_secs(30));
    assert!(status_code.is_some_and(|s| s.success()), "vigil-ros: {status_code:?}\n{}", read(&err));
    std::thread::sleep(Duration::from_secs(1));
    sim.stop(Duration::from_secs(30));
    let (node_lines, sim_lines) = (lines(&out), lines(&sim_log));
    let log = read(&err);

    let compared = check_observations(&scene, &node_lines, &sim_lines);
    assert!(compared >= 20, "only {compared} observations had a scan and odometry of one tick");
    let driven = check_commands(&node_lines, &sim_lines, true);
    assert!(driven >= 20, "{driven}");

    // (d) in detail: once stale, every command until shutdown is a stop; the robot received
    // those stops and stood still.
    let first = node_lines.iter().position(|l| status(l) == "stale_scan").unwrap();
    for l in &node_lines[first..] {
        assert!(matches!(status(l), "stale_scan" | "shutdown"), "{l}");
    }
    let cmds: Vec<&Value> = sim_lines.iter().filter(|l| l["cmd"].is_array()).collect();
    assert!(cmds.iter().any(|c| f64s(&c["cmd"]) != [0.0, 0.0]), "the robot never moved");
    let stops = cmds.iter().rev().take_while(|c| f64s(&c["cmd"]) == [0.0, 0.0]).count();
    assert!(stops >= 10, "only {stops} stop commands at the end");
    let poses: Vec<Vec<f64>> =
        sim_lines.iter().filter(|l| l["tick"].is_u64()).map(|l| f64s(&l["pose"])).collect();
    let still = poses.iter().rev().take_while(|p| **p == poses[poses.len() - 1]).count();
    assert!(still >= 5, "the robot did not stand still: {:?}", &poses[poses.len() - 5..]);
    assert!(log.contains("watchdog: no scan"), "{log}");
    assert!(log.contains("property p_forward: forbids forward"), "{log}");
    assert!(log.contains("shutting down"), "{log}");
}

#[test]
fn a_trained_policy_drives_the_robot_to_the_goal() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    if !ros_installed() {
        return;
    }
    let ros = Ros::start("goal");
    // An empty arena of the training tasks' size (4 m × 4 m). (An open 12 m arena, where every
    // ray sees nothing, lies outside what the policy was trained on: a policy retrained with
    // other rounding drove past the goal there.)
    let scene = serde_json::json!({
        "half_width": 2.0, "half_height": 2.0, "boxes": [],
        "start": [0.0, 0.0, 0.0], "goal": [1.2, 0.9], "rate": 10.0,
    });
    let (mut sim, sim_log) = ros.robot(&scene);
    let (mut node, out, err) = ros.node(&model(), &[]);
    wait_for(Duration::from_secs(180), "the goal to be reached", || {
        assert!(node.alive(), "vigil-ros exited: {}", read(&err));
        lines(&out).iter().any(|l| status(l) == "goal_reached")
    });
    // It stays stopped at the goal.
    wait_for(Duration::from_secs(60), "10 stops at the goal", || {
        lines(&out).iter().filter(|l| status(l) == "goal_reached").count() >= 10
    });
    let status_code = node.stop(Duration::from_secs(30));
    assert!(status_code.is_some_and(|s| s.success()), "vigil-ros: {status_code:?}\n{}", read(&err));
    std::thread::sleep(Duration::from_secs(1));
    sim.stop(Duration::from_secs(30));
    let (node_lines, sim_lines) = (lines(&out), lines(&sim_log));
    assert!(check_observations(&scene, &node_lines, &sim_lines) >= 10);
    assert!(check_commands(&node_lines, &sim_lines, false) >= 10);
    let last = sim_lines.iter().rev().find(|l| l["tick"].is_u64()).unwrap();
    let p = f64s(&last["pose"]);
    let d = (p[0] - 1.2).hypot(p[1] - 0.9);
    // The goal radius (0.15 m), plus what one control period at full speed can add.
    assert!(d < 0.15 + 0.22 * 0.1 + 0.01, "the robot stopped {d} m from the goal");
    assert!(read(&err).contains("goal reached"));
}

#[test]
fn a_dry_run_publishes_nothing() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    if !ros_installed() {
        return;
    }
    let ros = Ros::start("dry");
    let scene = serde_json::json!({
        "half_width": 2.0, "half_height": 2.0, "boxes": [[0.3, -0.5, 0.6, 0.5]],
        "start": [0.0, 0.0, 0.0], "goal": [-1.5, 1.0], "rate": 10.0,
    });
    let (mut sim, sim_log) = ros.robot(&scene);
    let (mut node, out, err) = ros.node(&model(), &["--dry-run"]);
    wait_for(Duration::from_secs(120), "20 commands", || {
        assert!(node.alive(), "vigil-ros exited: {}", read(&err));
        lines(&out).iter().filter(|l| status(l) == "drive").count() >= 20
    });
    let status_code = node.stop(Duration::from_secs(30));
    assert!(status_code.is_some_and(|s| s.success()), "vigil-ros: {status_code:?}\n{}", read(&err));
    sim.stop(Duration::from_secs(30));
    let (node_lines, sim_lines) = (lines(&out), lines(&sim_log));
    // The robot stands where it started, seeing the box ahead, and got no command.
    assert!(check_observations(&scene, &node_lines, &sim_lines) >= 10);
    assert!(!sim_lines.iter().any(|l| l["cmd"].is_array()), "a dry run published a command");
    assert!(read(&err).contains("dry run"));
}

/// A policy that always prefers forward, then stop (its outputs do not depend on the
/// observation).
fn forward_only(path: &Path) {
    let bias = vec![0.0, 0.0, 0.0, 0.0, 1.0, 0.5];
    let layer =
        vigil_nn::Dense::new(13, 6, vec![0.0; 78], bias, vigil_nn::Activation::Identity).unwrap();
    vigil_nn::save(&vigil_nn::Network::new(vec![layer]).unwrap(), path).unwrap();
}

#[test]
fn the_shield_stops_a_forward_only_policy_before_a_box() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    if !ros_installed() {
        return;
    }
    let ros = Ros::start("shield");
    // Facing a box 0.6 m ahead; the goal behind it. Without the shield the policy drives into
    // the box; with it, forward is replaced by stop once the box is within p_forward's
    // 0.175 m. (Where the robot stops depends on the latency, so it is not checked: a robot
    // that overshot to within the LDS-01's 0.12 m would see nothing ahead.)
    let scene = serde_json::json!({
        "half_width": 2.0, "half_height": 2.0, "boxes": [[0.0, -0.5, 0.4, 0.5]],
        "start": [-0.6, 0.0, 0.0], "goal": [1.5, 0.0], "rate": 10.0,
    });
    let forward = ros.dir.join("forward.safetensors");
    forward_only(&forward);
    let (mut sim, sim_log) = ros.robot(&scene);
    let (mut node, out, err) = ros.node(&forward, &["--shield"]);
    let interventions = |n: &[Value]| n.iter().filter(|l| l["intervened"] == true).count();
    wait_for(Duration::from_secs(120), "10 interventions", || {
        assert!(node.alive(), "vigil-ros exited: {}", read(&err));
        interventions(&lines(&out)) >= 10
    });
    let status_code = node.stop(Duration::from_secs(30));
    assert!(status_code.is_some_and(|s| s.success()), "vigil-ros: {status_code:?}\n{}", read(&err));
    std::thread::sleep(Duration::from_secs(1));
    sim.stop(Duration::from_secs(30));
    let (node_lines, sim_lines) = (lines(&out), lines(&sim_log));
    // Every forbidden action was replaced, by the best allowed one (the shield recomputed).
    let env = NavEnv::new(TaskConfig::builtin("fixed-obs-nt").unwrap()).unwrap();
    let mut shield = Shield::new(env.properties().to_vec(), 6).unwrap();
    for l in node_lines.iter().filter(|l| status(l) == "drive") {
        let d = shield.decide(&f32s(&l["obs"]), &f32s(&l["outputs"]));
        assert_eq!(l["action"].as_u64(), Some(d.action as u64), "{l}");
        assert_eq!(l["proposed"], 4, "{l}");
        let active: Vec<&str> =
            l["active"].as_array().unwrap().iter().map(|a| a.as_str().unwrap()).collect();
        if active.contains(&"p_forward") {
            assert_eq!(l["action"], 5, "not stopped with an obstacle ahead: {l}");
            assert_eq!(l["intervened"], true, "{l}");
        } else {
            assert_eq!(l["action"], 4, "{l}");
        }
        let (v, w) = env.velocities(Action::Discrete(d.action)).unwrap();
        assert_eq!((l["linear"].as_f64().unwrap(), l["angular"].as_f64().unwrap()), (v, w));
    }
    assert!(check_observations(&scene, &node_lines, &sim_lines) >= 10);
    let log = read(&err);
    assert!(log.contains("shield: p_forward forbids forward (action 4); taking"), "{log}");
}

/// Every number argument is checked before use: infinities, NaN and extremes are one line and
/// exit 2 (they used to overflow a Duration, a panic, or be taken as 0), with no master needed.
#[test]
fn number_arguments_out_of_range_are_one_clear_line() {
    for (flag, values) in [
        ("--rate", ["inf", "nan", "1e-300", "1e300", "-5"]),
        ("--timeout", ["inf", "nan", "1e-300", "1e300", "-1"]),
        ("--connect-timeout", ["inf", "-inf", "nan", "1e300", "-1"]),
    ] {
        for value in values {
            let out = std::process::Command::new(env!("CARGO_BIN_EXE_vigil-ros"))
                .args(["--model", model().to_str().unwrap(), "--task", "fixed-obs-nt"])
                .args([&format!("{flag}={value}"), "--master-uri", "http://127.0.0.1:1"])
                .output()
                .unwrap();
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{flag} {value}: {stderr}");
            assert!(!stderr.contains("panicked"), "{flag} {value}: {stderr}");
            assert!(stderr.contains(flag) && stderr.contains("must be a number"), "{stderr}");
            assert_eq!(stderr.trim().lines().count(), 1, "{flag} {value}: {stderr}");
        }
    }
    // An unparseable master URI: refused at once (it was retried for the connect timeout).
    for uri in ["localhost:11311", "http://", "http://host:port", "http://h:0", "ftp://h:1"] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_vigil-ros"))
            .args(["--model", model().to_str().unwrap(), "--task", "fixed-obs-nt"])
            .args(["--master-uri", uri, "--connect-timeout", "60"])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{uri}: {stderr}");
        // Retried, it would have ended "cannot reach the ROS master" after 60 s.
        assert!(stderr.contains("expected http://HOST:PORT"), "{uri}: {stderr}");
    }
    // A missing model: its OS message once.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_vigil-ros"))
        .args(["--model", "/nonexistent/model.onnx", "--task", "fixed-obs-nt"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.matches("No such file or directory").count(), 1, "{stderr}");
}
