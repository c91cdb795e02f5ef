//! `vigil-ros`: runs a trained vigil policy on a TurtleBot3 over ROS 1.
//!
//! Subscribes to a `sensor_msgs/LaserScan` (`/scan`), a `nav_msgs/Odometry` (`/odom`) and a
//! `geometry_msgs/PoseStamped` goal (`/move_base_simple/goal`, in the odometry frame), and
//! publishes a `geometry_msgs/Twist` (`/cmd_vel`) every control period. Progress goes to stderr;
//! `--json` (and `--dry-run`, which publishes nothing) print each period's command as a JSON line
//! on stdout.

use anyhow::{bail, Context, Result};
use clap::{Parser, ValueEnum};
use roslibrust::ros1::NodeHandle;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use vigil_env::Pose;
use vigil_env::{LaserScan, RobotProfile, TaskConfig};
use vigil_ros::msg::{geometry_msgs, nav_msgs, sensor_msgs};
use vigil_ros::{yaw, Command, Controller, Status};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Robot {
    Burger,
    #[value(name = "waffle_pi")]
    WafflePi,
}

/// Runs a trained vigil policy on a TurtleBot3 over ROS 1.
#[derive(Parser)]
#[command(name = "vigil-ros", version)]
struct Args {
    /// Policy network (.safetensors or .onnx).
    #[arg(long)]
    model: PathBuf,
    /// The task the policy was trained on (a built-in name or a task .toml file): its lidar
    /// rays, goal scale, action table, control period, goal radius and properties.
    #[arg(long)]
    task: String,
    /// The robot (default: the task's profile): its speed limits, the forward action's speed
    /// and the properties' lidar threshold.
    #[arg(long, value_enum)]
    robot: Option<Robot>,
    /// Pass every action through the property shield (the task's hard-coded properties).
    #[arg(long)]
    shield: bool,
    /// Compute and print the commands (JSON lines on stdout) without publishing them.
    #[arg(long)]
    dry_run: bool,
    /// Print every control period's command as a JSON line on stdout.
    #[arg(long)]
    json: bool,
    /// The ROS master (default: $ROS_MASTER_URI, else http://localhost:11311).
    #[arg(long)]
    master_uri: Option<String>,
    /// The node's name.
    #[arg(long, default_value = "vigil_ros")]
    name: String,
    #[arg(long, default_value = "/scan")]
    scan_topic: String,
    #[arg(long, default_value = "/odom")]
    odom_topic: String,
    #[arg(long, default_value = "/move_base_simple/goal")]
    goal_topic: String,
    #[arg(long, default_value = "/cmd_vel")]
    cmd_vel_topic: String,
    /// Control rate in Hz (default: the task's, 1 / robot.dt = 10 Hz).
    #[arg(long)]
    rate: Option<f64>,
    /// Watchdog: stop when no scan or no odometry arrived for this many seconds.
    #[arg(long, default_value_t = 0.5)]
    timeout: f64,
    /// Give up when the master cannot be reached for this many seconds.
    #[arg(long, default_value_t = 30.0)]
    connect_timeout: f64,
}

/// Errors unless `uri` reads `http://HOST:PORT` (a trailing `/` allowed): a typo is one line at
/// once, not retried for the whole connect timeout.
fn check_master_uri(uri: &str) -> Result<()> {
    let bad = || {
        anyhow::anyhow!(
            "master URI `{uri}`: expected http://HOST:PORT, e.g. http://localhost:11311"
        )
    };
    let rest = uri.strip_prefix("http://").ok_or_else(bad)?;
    let rest = rest.strip_suffix('/').unwrap_or(rest);
    let (host, port) = rest.rsplit_once(':').ok_or_else(bad)?;
    let host_ok = !host.is_empty() && !host.contains(['/', ' ', '@', '?', '#']);
    match port.parse::<u16>() {
        Ok(p) if p > 0 && host_ok => Ok(()),
        _ => Err(bad()),
    }
}

/// Errors unless `value` is a finite number in [lo, hi] (checked before any use, so that no
/// argument can overflow a `Duration` or spin a loop).
fn within(name: &str, value: f64, lo: f64, hi: f64, unit: &str) -> Result<()> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        Ok(())
    } else {
        bail!("{name} must be a number from {lo} to {hi} {unit}, got {value}")
    }
}

/// Messages to stderr, prefixed with the node's clock.
fn say(start: Instant, message: &str) {
    eprintln!("[vigil-ros {:8.3}] {message}", start.elapsed().as_secs_f64());
}

/// roslibrust's warnings and errors, on stderr.
struct StderrLog;

impl log::Log for StderrLog {
    fn enabled(&self, m: &log::Metadata) -> bool {
        m.level() <= log::Level::Warn
    }
    fn log(&self, r: &log::Record) {
        if self.enabled(r.metadata()) {
            eprintln!("[vigil-ros] {} {}: {}", r.level(), r.target(), r.args());
        }
    }
    fn flush(&self) {}
}

fn stamp(t: &roslibrust::codegen::integral_types::Time) -> [i64; 2] {
    [t.secs as i64, t.nsecs as i64]
}

fn twist(linear: f64, angular: f64) -> geometry_msgs::Twist {
    let mut t = geometry_msgs::Twist::default();
    t.linear.x = linear;
    t.angular.z = angular;
    t
}

fn main() {
    let args = Args::parse();
    if let Err(e) = run(args) {
        eprintln!("vigil-ros: error: {}", vigil_nn::text::describe(e.as_ref()));
        std::process::exit(2);
    }
}

fn run(args: Args) -> Result<()> {
    let start = Instant::now();
    let _ = log::set_logger(&StderrLog).map(|()| log::set_max_level(log::LevelFilter::Warn));
    let mut task = TaskConfig::load(&args.task)?;
    if let Some(robot) = args.robot {
        task.robot.profile = match robot {
            Robot::Burger => RobotProfile::Burger,
            Robot::WafflePi => RobotProfile::WafflePi,
        };
        task.validate()?;
    }
    let rate = args.rate.unwrap_or(1.0 / task.robot.dt);
    within("--rate", rate, 0.1, 1000.0, "Hz")?;
    within("--timeout", args.timeout, 0.01, 3600.0, "seconds")?;
    within("--connect-timeout", args.connect_timeout, 0.0, 3600.0, "seconds")?;
    let net = vigil_nn::load(&args.model)
        .with_context(|| format!("cannot load model {}", args.model.display()))?;
    let task_name = task.name.clone();
    let controller = Controller::new(task, net, args.shield, args.timeout)
        .with_context(|| format!("model {} on task {task_name}", args.model.display()))?;
    let (v_max, w_max) = controller.action_map().limits();
    say(
        start,
        &format!(
            "model {} on task {task_name}: {rate} Hz, |v| <= {v_max} m/s, |w| <= {w_max} rad/s, watchdog {} s, shield {}{}",
            args.model.display(),
            args.timeout,
            if args.shield { "on" } else { "off" },
            if args.dry_run { ", dry run (nothing published)" } else { "" }
        ),
    );
    for p in controller.properties() {
        let forbidden: Vec<&str> = (0..controller.action_names().len())
            .filter(|&a| {
                let mut e = vec![0.0f32; controller.action_names().len()];
                e[a] = 1.0;
                p.unsafe_region.contains(&e)
            })
            .map(|a| controller.action_names()[a].as_str())
            .collect();
        say(start, &format!("property {}: forbids {}", p.name, forbidden.join(", ")));
    }
    let master = args
        .master_uri
        .clone()
        .or_else(|| std::env::var("ROS_MASTER_URI").ok())
        .unwrap_or_else(|| "http://localhost:11311".into());
    check_master_uri(&master)?;
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(node(args, master, controller, rate, start))
}

async fn connect(master: &str, name: &str, timeout: f64, start: Instant) -> Result<NodeHandle> {
    let deadline = Instant::now() + Duration::from_secs_f64(timeout.max(0.0));
    let mut told = false;
    loop {
        match NodeHandle::new(master, name).await {
            Ok(nh) => return Ok(nh),
            Err(e) if Instant::now() < deadline => {
                if !told {
                    say(start, &format!("waiting for the ROS master at {master}: {e}"));
                    told = true;
                }
                tokio::time::sleep(Duration::from_millis(500)).await;
            }
            Err(e) => bail!("cannot reach the ROS master at {master}: {e}"),
        }
    }
}

async fn node(
    args: Args,
    master: String,
    controller: Controller,
    rate: f64,
    start: Instant,
) -> Result<()> {
    let nh = connect(&master, &args.name, args.connect_timeout, start).await?;
    say(start, &format!("connected to {master} as /{}", args.name.trim_start_matches('/')));
    let ctl = Arc::new(Mutex::new(controller));
    let now = move || start.elapsed().as_secs_f64();

    let mut scans = nh
        .subscribe::<sensor_msgs::LaserScan>(&args.scan_topic, 4)
        .await
        .with_context(|| format!("subscribing to {}", args.scan_topic))?;
    let mut odoms = nh
        .subscribe::<nav_msgs::Odometry>(&args.odom_topic, 4)
        .await
        .with_context(|| format!("subscribing to {}", args.odom_topic))?;
    let mut goals = nh
        .subscribe::<geometry_msgs::PoseStamped>(&args.goal_topic, 4)
        .await
        .with_context(|| format!("subscribing to {}", args.goal_topic))?;
    let publisher = if args.dry_run {
        None
    } else {
        Some(
            nh.advertise::<geometry_msgs::Twist>(&args.cmd_vel_topic, 4, false)
                .await
                .with_context(|| format!("advertising {}", args.cmd_vel_topic))?,
        )
    };

    let c = ctl.clone();
    let scan_task = tokio::spawn(async move {
        let mut last_error: Option<String> = None;
        while let Some(msg) = scans.next().await {
            let Ok(msg) = msg else { continue };
            let scan = LaserScan {
                angle_min: msg.angle_min as f64,
                angle_increment: msg.angle_increment as f64,
                range_min: msg.range_min as f64,
                range_max: msg.range_max as f64,
                ranges: &msg.ranges,
            };
            let error = c.lock().unwrap().on_scan(now(), stamp(&msg.header.stamp), &scan);
            if error != last_error {
                if let Some(e) = &error {
                    say(start, &format!("cannot use the scan: {e}"));
                }
                last_error = error;
            }
        }
    });
    let c = ctl.clone();
    let odom_task = tokio::spawn(async move {
        while let Some(msg) = odoms.next().await {
            let Ok(msg) = msg else { continue };
            let (p, q) = (&msg.pose.pose.position, &msg.pose.pose.orientation);
            let pose = Pose { x: p.x, y: p.y, theta: yaw(q.x, q.y, q.z, q.w) };
            c.lock().unwrap().on_odom(now(), stamp(&msg.header.stamp), pose);
        }
    });
    let c = ctl.clone();
    let goal_task = tokio::spawn(async move {
        while let Some(msg) = goals.next().await {
            let Ok(msg) = msg else { continue };
            let p = [msg.pose.position.x, msg.pose.position.y];
            if c.lock().unwrap().on_goal(stamp(&msg.header.stamp), p) {
                say(
                    start,
                    &format!(
                        "new goal ({:.3}, {:.3}) in frame `{}`",
                        p[0], p[1], msg.header.frame_id
                    ),
                );
            }
        }
    });

    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    let mut interval = tokio::time::interval(Duration::from_secs_f64(1.0 / rate));
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let print = args.json || args.dry_run;
    let (mut status, mut active) = (None::<Status>, Vec::<String>::new());
    let mut steps = 0u64;
    let mut intervention = None::<(Option<usize>, Option<usize>, Vec<String>)>;
    let mut repeats = 0u64;
    let publish = |cmd: &Command| {
        let publisher = &publisher;
        let msg = twist(cmd.linear, cmd.angular);
        async move {
            if let Some(p) = publisher {
                if let Err(e) = p.publish(&msg).await {
                    eprintln!("[vigil-ros] cannot publish the command: {e}");
                }
            }
        }
    };
    loop {
        tokio::select! {
            _ = interval.tick() => {}
            _ = tokio::signal::ctrl_c() => break,
            _ = sigterm.recv() => break,
        }
        let cmd = ctl.lock().unwrap().step(now());
        steps += 1;
        if status != Some(cmd.status) {
            say(start, cmd.status.describe());
            status = Some(cmd.status);
        }
        if cmd.active != active && cmd.obs.is_some() {
            let names = if cmd.active.is_empty() { "none".into() } else { cmd.active.join(", ") };
            say(start, &format!("active properties: {names}"));
            active = cmd.active.clone();
        }
        // Each intervention is logged; a run of identical ones once, with its length.
        let this = cmd.intervened.then(|| (cmd.proposed, cmd.action, cmd.active.clone()));
        if this != intervention {
            if repeats > 1 {
                say(start, &format!("shield: the same intervention {repeats} times in a row"));
            }
            if let Some((Some(p), Some(a), names)) = &this {
                let c = ctl.lock().unwrap();
                let actions = c.action_names();
                say(
                    start,
                    &format!(
                        "shield: {} forbid{} {} (action {p}); taking {} (action {a})",
                        names.join(", "),
                        if names.len() == 1 { "s" } else { "" },
                        actions[*p],
                        actions[*a]
                    ),
                );
            }
            intervention = this;
            repeats = 1;
        } else if intervention.is_some() {
            repeats += 1;
        }
        publish(&cmd).await;
        if print {
            println!("{}", serde_json::to_string(&cmd)?);
        }
    }
    // Shutdown: stand still. A few zero commands, in case the first is lost in flight.
    let stop = Command::stop(now(), Status::Shutdown);
    for _ in 0..3 {
        publish(&stop).await;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    say(start, Status::Shutdown.describe());
    if print {
        println!("{}", serde_json::to_string(&stop)?);
    }
    let summary = match ctl.lock().unwrap().shield() {
        Some(s) => {
            let st = s.stats();
            format!(
                ", shield: {} interventions in {} steps with an active property ({} unresolved)",
                st.interventions, st.active_steps, st.unresolved
            )
        }
        None => String::new(),
    };
    say(start, &format!("stopped after {steps} control periods{summary}"));
    scan_task.abort();
    odom_task.abort();
    goal_task.abort();
    Ok(())
}
