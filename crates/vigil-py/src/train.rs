//! vigil's learners on any Gymnasium environment: [`GymEnv`] is a [`vigil_env::Env`] whose
//! `reset` and `step` call a Python adapter (`vigil._adapter.GymAdapter`, which flattens
//! observations to float32, reads the cost and clips continuous actions), and [`train`] runs
//! `vigil_rl::train_env` on them with the GIL released between calls.
//!
//! A Python exception raised by the environment stops the run and is re-raised as it was
//! (with its traceback); Ctrl-C stops it as `vigil train` does (the run can be resumed).

use crate::errors::{message, vigil_error};
use crate::spec::properties_of;
use crate::value::to_python;
use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use vigil_env::{Action, Env, EnvError, Info, Space, Step};
use vigil_spec::Property;

/// The first Python exception any environment of a run raised.
type Failure = Arc<Mutex<Option<PyErr>>>;

/// A Gymnasium environment seen through its adapter.
pub struct GymEnv {
    adapter: Py<PyAny>,
    observation_space: Space,
    action_space: Space,
    obs: Vec<f32>,
    properties: Vec<Property>,
    steps: u32,
    /// Goals the environment reported so far in the episode (`info["goals"]`, else 0).
    goals: u32,
    /// A reset failed: the next step reports it (reset cannot fail in the trait).
    broken: bool,
    failure: Failure,
}

/// A space from its Python tuple: `("discrete", n)` or `("box", low, high)`.
fn space_of(tuple: &Bound<'_, PyAny>) -> PyResult<Space> {
    let kind: String = tuple.get_item(0)?.extract()?;
    match kind.as_str() {
        "discrete" => Ok(Space::Discrete { n: tuple.get_item(1)?.extract()? }),
        "box" => {
            Ok(Space::Box { lo: tuple.get_item(1)?.extract()?, hi: tuple.get_item(2)?.extract()? })
        }
        other => Err(message(format!("unknown space kind `{other}`"))),
    }
}

impl GymEnv {
    fn new(adapter: Py<PyAny>, properties: Vec<Property>, failure: Failure) -> PyResult<Self> {
        Python::attach(|py| {
            let a = adapter.bind(py);
            let observation_space = space_of(&a.getattr("observation_space")?)?;
            let action_space = space_of(&a.getattr("action_space")?)?;
            let obs = vec![0.0; observation_space.dim()];
            Ok(GymEnv {
                adapter,
                observation_space,
                action_space,
                obs,
                properties,
                steps: 0,
                goals: 0,
                broken: false,
                failure,
            })
        })
    }

    /// Keeps the first Python exception of the run and returns the error the learner sees.
    fn fail(&self, e: PyErr) -> EnvError {
        let text = Python::attach(|py| e.value(py).to_string());
        let mut failure = self.failure.lock().unwrap_or_else(|p| p.into_inner());
        failure.get_or_insert(e);
        EnvError::External(format!("the environment raised an exception: {text}"))
    }

    /// Copies an observation array into `obs`, checking its length.
    fn take_obs(&mut self, obs: &Bound<'_, PyAny>) -> PyResult<()> {
        let obs: PyReadonlyArray1<f32> = obs.extract()?;
        let obs = obs.as_slice()?;
        if obs.len() != self.obs.len() {
            return Err(message(format!(
                "the environment returned an observation of {} values, its space has {}",
                obs.len(),
                self.obs.len()
            )));
        }
        self.obs.copy_from_slice(obs);
        Ok(())
    }
}

impl Env for GymEnv {
    fn observation_space(&self) -> &Space {
        &self.observation_space
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn reset(&mut self, seed: u64) -> &[f32] {
        (self.steps, self.goals) = (0, 0);
        let result = Python::attach(|py| -> PyResult<()> {
            let obs = self.adapter.bind(py).call_method1("reset", (seed,))?;
            self.take_obs(&obs)
        });
        if let Err(e) = result {
            self.fail(e);
            self.broken = true;
        }
        &self.obs
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        if self.broken {
            return Err(EnvError::External("the environment failed to reset".into()));
        }
        self.action_space.check_action(action)?;
        let result = Python::attach(|py| -> PyResult<(f32, f32, bool, bool, u32)> {
            let a = self.adapter.bind(py);
            let out = match action {
                Action::Discrete(i) => a.call_method1("step", (i,))?,
                Action::Continuous(v) => a.call_method1("step", (PyArray1::from_slice(py, v),))?,
            };
            type Out<'py> = (Bound<'py, PyAny>, f64, f64, bool, bool, u32);
            let (obs, reward, cost, terminated, truncated, goals): Out<'_> = out.extract()?;
            self.take_obs(&obs)?;
            Ok((reward as f32, cost as f32, terminated, truncated, goals))
        });
        let (reward, cost, terminated, truncated, goals) = result.map_err(|e| self.fail(e))?;
        self.steps += 1;
        let goal_reached = goals > self.goals;
        self.goals = goals;
        let info = Info {
            steps: self.steps,
            goals,
            goal_reached,
            collision: cost > 0.0,
            ..Info::default()
        };
        Ok(Step { obs: &self.obs, reward, cost, terminated, truncated, info })
    }

    fn observation(&self) -> &[f32] {
        &self.obs
    }

    fn properties(&self) -> &[Property] {
        &self.properties
    }
}

/// The file of a run directory holding the run's hard-coded properties (`vigil.train`'s
/// `properties`, none included), which `vigil.resume` reuses.
const PROPERTIES_FILE: &str = "properties.toml";

/// The text of [`PROPERTIES_FILE`] for `properties`.
fn properties_text(properties: &[Property]) -> String {
    let mut text = String::from(
        "# The hard-coded properties this run trains with (vigil.train's `properties`);\n\
         # vigil.resume reuses them and refuses others.\n",
    );
    if properties.is_empty() {
        text.push_str("# (none)\n");
    } else {
        text.push_str(&vigil_spec::toml_format::to_string(properties));
    }
    text
}

/// The properties a run directory stores, or None for a run that stores none (one started
/// before runs stored them).
fn stored_properties(dir: &Path) -> PyResult<Option<Vec<Property>>> {
    let path = dir.join(PROPERTIES_FILE);
    let text = match std::fs::read_to_string(&path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(message(format!("{}: {e}", path.display()))),
        Ok(text) => text,
    };
    if !text.lines().any(|l| l.trim_start().starts_with("[[property]]")) {
        return Ok(Some(Vec::new()));
    }
    Ok(Some(vigil_spec::toml_format::parse(&text, &path).map_err(vigil_error)?))
}

/// `the properties `a`, `b`` or `no hard-coded properties`, for messages.
fn names_of(properties: &[Property]) -> String {
    if properties.is_empty() {
        return "no hard-coded properties".into();
    }
    let names: Vec<String> =
        properties.iter().map(|p| format!("`{}`", vigil_nn::text::excerpt(&p.name))).collect();
    format!("the {} {}", if names.len() == 1 { "property" } else { "properties" }, names.join(", "))
}

/// Environments from adapters, all with the same hard-coded properties: those of `properties`
/// (any source `load_properties` takes) when given, else `stored` (a run's), else none —
/// checked against the first environment's spaces. Also the names saved with the policy, and
/// the properties.
fn gym_envs(
    adapters: Vec<Py<PyAny>>,
    properties: Option<&Bound<'_, PyAny>>,
    stored: Option<&[Property]>,
    failure: &Failure,
) -> PyResult<(Vec<GymEnv>, vigil_nn::Metadata, Vec<Property>)> {
    let mut envs = Vec::with_capacity(adapters.len());
    for adapter in adapters {
        envs.push(GymEnv::new(adapter, Vec::new(), failure.clone())?);
    }
    let first = envs.first().ok_or_else(|| message("no environment to train on"))?;
    let (inputs, outputs) = (first.observation_space.dim(), first.action_space.n());
    let outputs = outputs.unwrap_or(first.action_space.dim());
    let props = match (properties, stored) {
        (Some(source), _) => properties_of(source, Some((inputs, outputs)))?.0,
        (None, Some(stored)) => {
            for p in stored {
                p.check_dims(inputs, outputs).map_err(|e| {
                    message(format!(
                        "the run's {PROPERTIES_FILE}: {}",
                        vigil_nn::text::describe(&e)
                    ))
                })?;
            }
            stored.to_vec()
        }
        (None, None) => Vec::new(),
    };
    let names = vigil_nn::Metadata {
        input_names: (0..inputs).map(|i| format!("obs{i}")).collect(),
        output_names: (0..outputs).map(|i| format!("action{i}")).collect(),
        description: String::new(),
    };
    for env in &mut envs {
        env.properties = props.clone();
    }
    Ok((envs, names, props))
}

/// The run's observer: Ctrl-C and the progress callback (returning True stops the run); an
/// exception either raises is kept in `failure` and stops the run.
fn observer<'a>(
    progress: &'a Option<Py<PyAny>>,
    failure: &'a Failure,
) -> impl FnMut(&vigil_rl::Progress) -> ControlFlow<()> + Send + 'a {
    move |p: &vigil_rl::Progress| {
        Python::attach(|py| {
            let keep = |e: PyErr| {
                failure.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert(e);
                ControlFlow::Break(())
            };
            if let Err(e) = py.check_signals() {
                return keep(e);
            }
            let Some(callback) = progress else { return ControlFlow::Continue(()) };
            let report = || -> PyResult<bool> {
                let d = PyDict::new(py);
                d.set_item("env_steps", p.env_steps)?;
                d.set_item("total_steps", p.total_steps)?;
                d.set_item("fps", p.fps)?;
                d.set_item("ep_return", p.ep_return)?;
                d.set_item("ep_cost", p.ep_cost)?;
                d.set_item("ep_violation", p.ep_violation)?;
                callback.bind(py).call1((d,))?.is_truthy()
            };
            match report() {
                Ok(false) => ControlFlow::Continue(()),
                Ok(true) => ControlFlow::Break(()),
                Err(e) => keep(e),
            }
        })
    }
}

/// The summary of a finished run as a dict; the environments' first exception (or Ctrl-C) is
/// raised instead when there was one.
fn finish<'py>(
    py: Python<'py>,
    result: Result<vigil_rl::Summary, vigil_rl::RlError>,
    failure: &Failure,
) -> PyResult<Bound<'py, PyAny>> {
    if let Some(e) = failure.lock().unwrap_or_else(|p| p.into_inner()).take() {
        return Err(e);
    }
    let summary = result.map_err(|e| match e {
        vigil_rl::RlError::Interrupted { dir, env_steps } => message(format!(
            "{}: stopped after {env_steps} environment steps; continue it with vigil.resume",
            dir.display()
        )),
        e => vigil_error(e),
    })?;
    let value = serde_json::json!({
        "dir": summary.dir,
        "env_steps": summary.env_steps,
        "seconds": summary.seconds,
        "eval": summary.eval,
    });
    to_python(py, &value)
}

/// Starts a run of vigil's learner on Gymnasium environments in the new directory `out` (see
/// the package's `vigil.train`): `config` is the configuration as JSON, `adapters` one adapter
/// per parallel environment, `properties` the hard-coded properties (any source
/// `load_properties` takes). Returns the summary as a dict.
#[pyfunction]
#[pyo3(signature = (config, adapters, out, properties = None, progress = None))]
pub fn train<'py>(
    py: Python<'py>,
    config: &str,
    adapters: Vec<Py<PyAny>>,
    out: PathBuf,
    properties: Option<&Bound<'py, PyAny>>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let config = vigil_rl::Config::from_json_str(config, "config").map_err(vigil_error)?;
    if adapters.len() != config.envs {
        return Err(message(format!(
            "{} environments for a configuration of envs = {}",
            adapters.len(),
            config.envs
        )));
    }
    let failure = Failure::default();
    let (envs, names, props) = gym_envs(adapters, properties, None, &failure)?;
    // The properties are part of the run: stored beside its config.toml (before it, so that a
    // run killed at any point has them), unless the directory holds a run, which train_env
    // refuses without touching it. A run that fails before it exists takes the file with it.
    let holds_run = vigil_rl::holds_run(&out);
    let created = !out.exists();
    let stored = !holds_run && (created || out.is_dir());
    if stored {
        std::fs::create_dir_all(&out).map_err(|e| message(format!("{}: {e}", out.display())))?;
        vigil_nn::write_atomic(&out.join(PROPERTIES_FILE), properties_text(&props).as_bytes())
            .map_err(vigil_error)?;
    }
    let mut observe = observer(&progress, &failure);
    let result = py.detach(|| vigil_rl::train_env(&config, envs, &out, names, &mut observe));
    if stored && result.is_err() && !out.join("config.toml").exists() {
        let _ = std::fs::remove_file(out.join(PROPERTIES_FILE));
        if created {
            let _ = std::fs::remove_dir(&out); // only if empty
        }
    }
    finish(py, result, &failure)
}

/// Starts a run of one of vigil's own navigation tasks in the new directory `out`: `config`
/// (JSON) names the task as `env` (a built-in name or a task file). The native loop of `vigil
/// train` runs it, with no Python per step, so it gives the CLI's bits at the CLI's speed.
#[pyfunction]
#[pyo3(signature = (config, out, progress = None))]
pub fn train_task<'py>(
    py: Python<'py>,
    config: &str,
    out: PathBuf,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let config = vigil_rl::Config::from_json_str(config, "config").map_err(vigil_error)?;
    let failure = Failure::default();
    let mut observe = observer(&progress, &failure);
    let result = py.detach(|| vigil_rl::train(&config, &out, &mut observe));
    finish(py, result, &failure)
}

/// Continues a run of one of vigil's own tasks ([`train_task`]'s, or `vigil train`'s) from
/// its last checkpoint, natively.
#[pyfunction]
#[pyo3(signature = (dir, progress = None))]
pub fn resume_task<'py>(
    py: Python<'py>,
    dir: PathBuf,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let failure = Failure::default();
    let mut observe = observer(&progress, &failure);
    let result = py.detach(|| vigil_rl::resume(&dir, &mut observe));
    finish(py, result, &failure)
}

/// Continues the run in `dir` from its last checkpoint: `factory(config)` gets the run's
/// configuration as a dict and returns its `config["envs"]` adapters. The run's stored
/// properties are reused when `properties` is None; given ones must equal them.
#[pyfunction]
#[pyo3(signature = (dir, factory, properties = None, progress = None))]
pub fn resume<'py>(
    py: Python<'py>,
    dir: PathBuf,
    factory: Py<PyAny>,
    properties: Option<Py<PyAny>>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let failure = Failure::default();
    let mut observe = observer(&progress, &failure);
    let make = |config: &vigil_rl::Config| {
        Python::attach(|py| -> PyResult<_> {
            let config = serde_json::to_value(config).map_err(|e| message(e.to_string()))?;
            let adapters: Vec<Py<PyAny>> =
                factory.bind(py).call1((to_python(py, &config)?,))?.extract()?;
            let stored = stored_properties(&dir)?;
            let given = properties.as_ref().map(|p| p.bind(py));
            let (envs, names, props) = gym_envs(adapters, given, stored.as_deref(), &failure)?;
            if let (Some(_), Some(stored)) = (given, &stored) {
                if &props != stored {
                    let (ours, theirs) = (names_of(stored), names_of(&props));
                    let theirs = if ours == theirs {
                        format!("{theirs} with other input sets or unsafe outputs")
                    } else {
                        theirs
                    };
                    return Err(message(format!(
                        "{}: the run trains with {} (its {PROPERTIES_FILE}) but vigil.resume was \
                         given {}: resume without `properties` to continue with the run's, or \
                         start a new run",
                        dir.display(),
                        ours,
                        theirs
                    )));
                }
            }
            Ok((envs, names))
        })
        .map_err(|e| {
            let text = Python::attach(|py| e.value(py).to_string());
            failure.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert(e);
            vigil_rl::RlError::Env(EnvError::External(text))
        })
    };
    let result = py.detach(|| vigil_rl::resume_env(&dir, make, &mut observe));
    finish(py, result, &failure)
}

/// The algorithm registry (`vigil_rl::ALGORITHMS`): one dict per algorithm vigil ships a
/// configuration for, in the reproduction's order — `name` (`"PPO_violation"`), `algorithm`
/// and `penalty` (the configuration's values, `"ppo"`, `"violation"`), `property_loss` (its
/// mode or None), `shielded`, `config` (the shipped file's stem), `paper` (one of the paper's
/// algorithms: no property loss, no shield) and `continuous` (trains on continuous actions).
#[pyfunction]
pub fn algorithms(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    let entries: Vec<serde_json::Value> = vigil_rl::ALGORITHMS
        .iter()
        .map(|a| {
            serde_json::json!({
                "name": a.name,
                "algorithm": a.algorithm,
                "penalty": a.penalty,
                "property_loss": a.property_loss,
                "shielded": a.shielded,
                "config": a.config,
                "paper": a.is_paper(),
                "continuous": a.trains_continuous(),
            })
        })
        .collect();
    to_python(py, &serde_json::Value::Array(entries))
}

/// A run's `progress.csv` read by vigil's one reader (`vigil_rl::ProgressLog`): a dict of
/// column name → list of floats (NaN where a row has no value), in the file's column order. A
/// damaged file raises `VigilError` naming its line and column.
#[pyfunction]
pub fn read_progress(py: Python<'_>, path: std::path::PathBuf) -> PyResult<Bound<'_, PyAny>> {
    let log = py
        .detach(|| vigil_rl::ProgressLog::read(&path, 1 << 30))
        .map_err(crate::errors::vigil_error)?;
    let dict = pyo3::types::PyDict::new(py);
    for name in &log.columns {
        dict.set_item(name, log.values(name))?;
    }
    Ok(dict.into_any())
}
