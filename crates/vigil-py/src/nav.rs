//! vigil's navigation tasks for Python: [`Task`] (one environment, what the Gymnasium
//! environment wraps) and [`VecTask`] (a native batch: numpy arrays in and out, automatic
//! reset, the GIL released while the environments step).

use crate::errors::{message, vigil_error};
use crate::spec::{describe_value, Property};
use numpy::ndarray::Array2;
use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyTuple};
use vigil_env::{Action, Actions, Env, NavEnv, Space, VecEnv};

/// The names of the built-in tasks.
#[pyfunction]
pub fn builtin_tasks() -> Vec<String> {
    vigil_env::builtin_names()
}

/// The reset seed of episode `episode` of environment `env` in a batch seeded with `seed`.
#[pyfunction]
pub fn episode_seed(#[pyo3(from_py_with = seed_arg)] seed: u64, env: usize, episode: u64) -> u64 {
    vigil_env::episode_seed(seed, env, episode)
}

/// The reset seed of episode `episode` of an evaluation seeded with `seed` (what `vigil
/// rollout --seed` resets episode `episode` with).
#[pyfunction]
pub fn evaluation_seed(#[pyo3(from_py_with = seed_arg)] seed: u64, episode: u64) -> u64 {
    vigil_env::evaluation_seed(seed, episode)
}

/// Builds a task by built-in name or `.toml` path, its continuous variant when asked.
fn make(task: &str, continuous: bool) -> PyResult<NavEnv> {
    vigil_env::make_task(task, continuous).map_err(vigil_error)
}

/// A space as a tuple: `("discrete", n)` or `("box", low, high)` with float32 arrays.
fn space<'py>(py: Python<'py>, space: &Space) -> PyResult<Bound<'py, PyTuple>> {
    match space {
        Space::Discrete { n } => ("discrete", *n).into_pyobject(py),
        Space::Box { lo, hi } => {
            ("box", PyArray1::from_slice(py, lo), PyArray1::from_slice(py, hi)).into_pyobject(py)
        }
    }
}

/// The task information of a step as a dict (the cost too, as Safety-Gymnasium puts it).
fn info<'py>(py: Python<'py>, cost: f32, info: &vigil_env::Info) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("cost", cost as f64)?;
    d.set_item("goal_reached", info.goal_reached)?;
    d.set_item("goals", info.goals)?;
    d.set_item("collision", info.collision)?;
    d.set_item("wall_contact", info.wall_contact)?;
    d.set_item("collisions", info.collisions)?;
    d.set_item("steps", info.steps)?;
    d.set_item("pose", (info.pose.x, info.pose.y, info.pose.theta))?;
    Ok(d)
}

/// One navigation task: `reset(seed)` then `step(action)`, as vigil's learners see it.
#[pyclass(module = "vigil._vigil")]
pub struct Task {
    env: NavEnv,
}

#[pymethods]
impl Task {
    /// A built-in task by name (`fixed-obs-nt`, ...) or a task `.toml` file; `continuous`
    /// gives its continuous-action variant.
    #[new]
    #[pyo3(signature = (task, continuous = false))]
    fn new(task: &str, continuous: bool) -> PyResult<Self> {
        Ok(Task { env: make(task, continuous)? })
    }

    /// The task's name.
    #[getter]
    fn name(&self) -> &str {
        self.env.name()
    }

    /// `("box", low, high)`.
    #[getter]
    fn observation_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        space(py, self.env.observation_space())
    }

    /// `("discrete", n)` or `("box", low, high)`.
    #[getter]
    fn action_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        space(py, self.env.action_space())
    }

    /// Steps after which an episode is truncated.
    #[getter]
    fn max_steps(&self) -> u32 {
        self.env.config().episode.max_steps
    }

    /// Whether a collision ends the episode.
    #[getter]
    fn terminal(&self) -> bool {
        self.env.config().episode.terminal
    }

    /// The names of the observation values.
    #[getter]
    fn observation_names(&self) -> Vec<String> {
        self.env.observation_names()
    }

    /// The names of the actions (or action dimensions).
    #[getter]
    fn action_names(&self) -> Vec<String> {
        self.env.action_names()
    }

    /// Starts an episode from `seed` (every random choice of the episode derives from it) and
    /// returns the first observation.
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        #[pyo3(from_py_with = seed_arg)] seed: u64,
    ) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_slice(py, self.env.reset(seed))
    }

    /// One step: `(observation, reward, cost, terminated, truncated, info)`. The action is an
    /// index (discrete) or a float sequence (continuous); one outside the action space raises
    /// `VigilError` and changes nothing.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let values: Vec<f32>;
        let action = match self.env.action_space() {
            Space::Discrete { n } => Action::Discrete(action_index(action, *n)?),
            Space::Box { lo, .. } => {
                values = real_array(py, action, &[lo.len()], "invalid action", "")?;
                Action::Continuous(&values)
            }
        };
        let s = self.env.step(action).map_err(vigil_error)?;
        let obs = PyArray1::from_slice(py, s.obs);
        let info = info(py, s.cost, &s.info)?;
        (obs, s.reward as f64, s.cost as f64, s.terminated, s.truncated, info).into_pyobject(py)
    }

    /// The current observation.
    fn observation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_slice(py, self.env.observation())
    }

    /// The task's hard-coded properties (p_forward, p_left, p_right), over its observations
    /// and actions.
    fn properties(&self) -> Vec<Property> {
        self.env.properties().iter().cloned().map(Property::from).collect()
    }

    /// The current state drawn as `vigil render` draws it: an `H × W × 3` uint8 RGB image
    /// whose longer side is `size` pixels (16 to 4096).
    #[pyo3(signature = (size = 480))]
    fn render<'py>(&self, py: Python<'py>, size: usize) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let image = vigil_env::render::rgb_array(&self.env, size).map_err(vigil_error)?;
        let shape = image.shape();
        let pixels = Array3::from_shape_vec((shape[0], shape[1], shape[2]), image.into_bytes())
            .map_err(|e| message(e.to_string()))?;
        Ok(pixels.into_pyarray(py))
    }
}

/// `n` copies of a task stepped together: actions and results are numpy arrays (row `i` is
/// environment `i`), an episode that ends is reset at once to the environment's next
/// episode (episode `k` of environment `i` from `episode_seed(seed, i, k)`), and the GIL is
/// released while the environments step.
#[pyclass(module = "vigil._vigil")]
pub struct VecTask {
    envs: VecEnv<NavEnv>,
    seed: u64,
}

#[pymethods]
impl VecTask {
    /// `n` environments of `task` (a built-in name or a `.toml` path) seeded with `seed`;
    /// `next_step` restarts ended episodes in the following step (Gymnasium 1.x's default:
    /// that step ignores the action and returns the new first observation, reward 0) instead
    /// of in the same step.
    #[new]
    #[pyo3(signature = (task, n, seed = 0, continuous = false, next_step = false))]
    fn new(
        task: &str,
        n: &Bound<'_, PyAny>,
        #[pyo3(from_py_with = seed_arg)] seed: u64,
        continuous: bool,
        next_step: bool,
    ) -> PyResult<Self> {
        let n = strict_int(n, "n", 1, 4096, "4096")? as usize;
        let env = make(task, continuous)?;
        let mut envs = VecEnv::from_template(env, n, seed).map_err(vigil_error)?;
        if next_step {
            envs.set_autoreset(vigil_env::Autoreset::NextStep);
        }
        Ok(VecTask { envs, seed })
    }

    /// The number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// The seed of the episode streams (the last `reset` seed).
    #[getter]
    fn seed(&self) -> u64 {
        self.seed
    }

    /// One environment's observation space, as [`Task::observation_space`].
    #[getter]
    fn observation_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        space(py, self.envs.envs()[0].observation_space())
    }

    /// One environment's action space, as [`Task::action_space`].
    #[getter]
    fn action_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        space(py, self.envs.envs()[0].action_space())
    }

    /// Restarts every environment at episode 0 (of `seed`'s streams when given) and returns
    /// the `n × obs_dim` observations.
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        if let Some(seed) = seed.filter(|s| !s.is_none()) {
            self.seed = seed_arg(seed)?;
        }
        let (n, d, seed) = (self.envs.len(), self.envs.obs_dim(), self.seed);
        let envs = &mut self.envs;
        let obs = py.detach(|| envs.reset_with_seed(seed).to_vec());
        matrix(py, obs, n, d)
    }

    /// Steps every environment with `actions` (`n` indices, or an `n × action_dim` float
    /// array): `(observations, rewards, costs, terminated, truncated, final_observations,
    /// info)`, where `observations` already start the next episode of environments whose
    /// episode ended, `final_observations` hold those episodes' last observations (the
    /// others: `observations`), and `info` is a dict of arrays (`goal_reached`, `goals`,
    /// `collision`, `collisions`, `steps`, `pose` as `n × 3`). A batch with an action outside
    /// the action space raises `VigilError` and steps nothing.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let (n, d) = (self.envs.len(), self.envs.obs_dim());
        let space = self.envs.envs()[0].action_space();
        let discrete = space.is_discrete();
        let (indices, values): (Vec<usize>, Vec<f32>) = match space {
            Space::Discrete { n: actions_n } => {
                (action_indices(py, actions, n, *actions_n)?, Vec::new())
            }
            Space::Box { lo, .. } => {
                let k = lo.len();
                let what = format!(" (one row of {k} values per environment)");
                (Vec::new(), real_array(py, actions, &[n, k], "invalid actions", &what)?)
            }
        };
        let envs = &mut self.envs;
        let out = py.detach(|| {
            let batch =
                if discrete { Actions::Discrete(&indices) } else { Actions::Continuous(&values) };
            envs.step(batch).map(|s| {
                let infos = s.infos;
                (
                    s.obs.to_vec(),
                    s.rewards.to_vec(),
                    s.costs.to_vec(),
                    s.terminated.to_vec(),
                    s.truncated.to_vec(),
                    s.final_obs.to_vec(),
                    (
                        infos.iter().map(|i| i.goal_reached).collect::<Vec<_>>(),
                        infos.iter().map(|i| i.goals).collect::<Vec<_>>(),
                        infos.iter().map(|i| i.collision).collect::<Vec<_>>(),
                        infos.iter().map(|i| i.collisions).collect::<Vec<_>>(),
                        infos.iter().map(|i| i.steps).collect::<Vec<_>>(),
                        infos.iter().flat_map(|i| [i.pose.x, i.pose.y, i.pose.theta]).collect(),
                    ),
                )
            })
        });
        let (obs, rewards, costs, terminated, truncated, final_obs, i) =
            out.map_err(vigil_error)?;
        let info = PyDict::new(py);
        info.set_item("cost", costs.clone().into_pyarray(py))?;
        info.set_item("goal_reached", i.0.into_pyarray(py))?;
        info.set_item("goals", i.1.into_pyarray(py))?;
        info.set_item("collision", i.2.into_pyarray(py))?;
        info.set_item("collisions", i.3.into_pyarray(py))?;
        info.set_item("steps", i.4.into_pyarray(py))?;
        let pose: Vec<f64> = i.5;
        let pose = Array2::from_shape_vec((n, 3), pose).map_err(|e| message(e.to_string()))?;
        info.set_item("pose", pose.into_pyarray(py))?;
        (
            matrix(py, obs, n, d)?,
            rewards.into_pyarray(py),
            costs.into_pyarray(py),
            terminated.into_pyarray(py),
            truncated.into_pyarray(py),
            matrix(py, final_obs, n, d)?,
            info,
        )
            .into_pyobject(py)
    }
}

/// `value` when it is a Python or numpy integer from `lo` to `hi` (`hi_text`); a bool, a
/// float, a string or an integer out of range is refused, never converted.
fn strict_int(
    value: &Bound<'_, PyAny>,
    name: &str,
    lo: u64,
    hi: u64,
    hi_text: &str,
) -> PyResult<u64> {
    let bounds = format!("an integer from {lo} to {hi_text}");
    let refuse = || message(format!("{name} = {}: expected {bounds}", describe_value(value)));
    let index = integer(value, refuse)?;
    match index.extract::<u64>() {
        Ok(v) if (lo..=hi).contains(&v) => Ok(v),
        _ => Err(message(format!(
            "{name} = {}: expected {bounds}",
            vigil_nn::text::excerpt(&index.to_string())
        ))),
    }
}

/// `value` as a Python int (`__index__`) when it is an integer — a Python int or a numpy
/// integer scalar — and not a bool; `refuse()` otherwise.
fn integer<'py>(
    value: &Bound<'py, PyAny>,
    refuse: impl Fn() -> PyErr,
) -> PyResult<Bound<'py, PyAny>> {
    if value.is_instance_of::<PyBool>() {
        return Err(refuse());
    }
    if let Ok(dtype) = value.getattr("dtype") {
        let kind: String = dtype.getattr("kind").and_then(|k| k.extract()).map_err(|_| refuse())?;
        if !matches!(kind.as_str(), "i" | "u") {
            return Err(refuse());
        }
    }
    value.call_method0("__index__").map_err(|_| refuse())
}

/// A seed: an integer from 0 to 2**64 − 1 (Gymnasium's non-negative integers, bounded by
/// vigil's 64-bit seeds, so that no two seeds give the same streams).
fn seed_arg(value: &Bound<'_, PyAny>) -> PyResult<u64> {
    strict_int(value, "seed", 0, u64::MAX, "2**64 - 1")
}

/// A shape as Python writes it: `(3,)`, `(3, 2)`.
fn shape_text(shape: &[usize]) -> String {
    match shape {
        [one] => format!("({one},)"),
        dims => format!("({})", dims.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")),
    }
}

/// `"Discrete(6) (actions 0 to 5)"`.
fn discrete_text(n: usize) -> String {
    format!("Discrete({n}) (actions 0 to {})", n.saturating_sub(1))
}

/// The index of a discrete action: a Python int or a numpy integer scalar (or 0-D array), as
/// Gymnasium's `Discrete.contains` takes it; bools, floats and strings are refused, and so is
/// an index outside `0..n`.
fn action_index(action: &Bound<'_, PyAny>, n: usize) -> PyResult<usize> {
    let refuse = || {
        message(format!(
            "invalid action: expected an action index (an integer from 0 to {}), got {}",
            n.saturating_sub(1),
            describe_value(action)
        ))
    };
    let index = integer(action, refuse)?;
    match index.extract::<i64>() {
        Ok(i) if i >= 0 && (i as u64) < n as u64 => Ok(i as usize),
        _ => Err(message(format!(
            "invalid action: {} is out of range for {}",
            vigil_nn::text::excerpt(&index.to_string()),
            discrete_text(n)
        ))),
    }
}

/// The actions of a batch of `count` environments of `Discrete(n)`: an integer array of shape
/// `(count,)`, every index in `0..n`.
fn action_indices(
    py: Python<'_>,
    actions: &Bound<'_, PyAny>,
    count: usize,
    n: usize,
) -> PyResult<Vec<usize>> {
    let array = numeric_array(py, actions, "invalid actions")?;
    let (kind, shape) = array_kind_shape(&array)?;
    if shape != [count] {
        return Err(message(format!(
            "invalid actions: expected shape ({count},) (one action index per environment), got \
             shape {}",
            shape_text(&shape)
        )));
    }
    if !matches!(kind.as_str(), "i" | "u") {
        return Err(message(format!(
            "invalid actions: expected action indices (integers from 0 to {}), got an array of \
             dtype {}",
            n.saturating_sub(1),
            vigil_nn::text::excerpt(&array.getattr("dtype")?.str()?.to_string())
        )));
    }
    let values: Vec<i64> = array
        .call_method1("astype", ("int64",))?
        .extract::<PyReadonlyArray1<i64>>()?
        .as_array()
        .to_vec();
    let mut out = Vec::with_capacity(count);
    for (i, &a) in values.iter().enumerate() {
        if a < 0 || a as u64 >= n as u64 {
            return Err(message(format!(
                "invalid actions: action {a} of environment {i} is out of range for {}",
                discrete_text(n)
            )));
        }
        out.push(a as usize);
    }
    Ok(out)
}

/// `value` as a numpy array (`numpy.asarray`), or a `VigilError` saying what it is.
fn numeric_array<'py>(
    py: Python<'py>,
    value: &Bound<'py, PyAny>,
    context: &str,
) -> PyResult<Bound<'py, PyAny>> {
    py.import("numpy")?
        .call_method1("asarray", (value,))
        .map_err(|_| message(format!("{context}: expected numbers, got {}", describe_value(value))))
}

/// A numpy array's dtype kind (`i`, `u`, `f`, `c`, `b`, ...) and shape.
fn array_kind_shape(array: &Bound<'_, PyAny>) -> PyResult<(String, Vec<usize>)> {
    let kind: String = array.getattr("dtype")?.getattr("kind")?.extract()?;
    let shape: Vec<usize> = array.getattr("shape")?.extract()?;
    Ok((kind, shape))
}

/// Real numbers of exactly `shape` (row-major f32, rounded as numpy rounds): complex, boolean
/// and non-numeric values and any other shape are refused (never reshaped or truncated).
/// `context` starts the message, `what` explains the shape.
fn real_array(
    py: Python<'_>,
    value: &Bound<'_, PyAny>,
    shape: &[usize],
    context: &str,
    what: &str,
) -> PyResult<Vec<f32>> {
    let array = numeric_array(py, value, context)?;
    let (kind, got) = array_kind_shape(&array)?;
    if !matches!(kind.as_str(), "i" | "u" | "f") {
        let dtype = vigil_nn::text::excerpt(&array.getattr("dtype")?.str()?.to_string());
        let complex = if kind == "c" { " (complex values are refused, not truncated)" } else { "" };
        let got = if got.is_empty() {
            describe_value(value)
        } else {
            format!("an array of dtype {dtype}{complex}")
        };
        return Err(message(format!(
            "{context}: expected real numbers of shape {}{what}, got {got}",
            shape_text(shape)
        )));
    }
    if got != shape {
        return Err(message(format!(
            "{context}: expected shape {}{what}, got shape {}",
            shape_text(shape),
            shape_text(&got)
        )));
    }
    let array: PyReadonlyArrayDyn<'_, f32> =
        array.call_method1("astype", ("float32",))?.extract()?;
    Ok(array.as_array().iter().copied().collect())
}

/// An `n × d` float32 array from row-major values.
fn matrix<'py>(
    py: Python<'py>,
    values: Vec<f32>,
    n: usize,
    d: usize,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let a = Array2::from_shape_vec((n, d), values).map_err(|e| message(e.to_string()))?;
    Ok(a.into_pyarray(py))
}
