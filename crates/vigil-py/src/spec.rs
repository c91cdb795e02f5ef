//! Networks, properties, the sampled estimator and the sound verifier for Python. Results are
//! plain Python objects with the keys `vigil estimate --json` and `vigil verify --json` print.

use crate::errors::{message, vigil_error};
use crate::value::to_python;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray2, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyMemoryError;
use pyo3::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use vigil_nn::{Activation, Dense};

/// Errors unless `samples` lies in 1..=[`vigil_spec::MAX_ESTIMATE_SAMPLES`], as the command
/// line allows.
fn check_samples(samples: u64) -> PyResult<()> {
    use vigil_spec::MAX_ESTIMATE_SAMPLES as MAX;
    if samples == 0 || samples > MAX {
        return Err(message(format!(
            "samples = {samples}: the sample count must lie in 1..={MAX}"
        )));
    }
    Ok(())
}

/// One layer for Python: `(W, b, activation)`.
type Layer<'py> = (Bound<'py, PyArray2<f32>>, Bound<'py, numpy::PyArray1<f32>>, String);

/// A feed-forward network (dense layers), as vigil's models hold it. Shared, never copied:
/// `estimate` and `verify` read the weights the object holds (a network can be gigabytes).
#[pyclass(module = "vigil._vigil", frozen)]
#[derive(Clone)]
pub struct Network {
    pub net: Arc<vigil_nn::Network>,
}

/// `MemoryError` for `len` values of `T` that could not be allocated, with what they were for.
fn memory_error<T>(len: usize, what: impl std::fmt::Display) -> PyErr {
    let bytes = len.saturating_mul(std::mem::size_of::<T>());
    PyMemoryError::new_err(format!("{what}: {len} values ({bytes} bytes) do not fit in memory"))
}

/// A copy of `values` in a vector allocated fallibly (a failure is `MemoryError`).
fn try_collect<'a, T: Copy + 'a>(
    len: usize,
    values: impl Iterator<Item = &'a T>,
    what: impl std::fmt::Display,
) -> PyResult<Vec<T>> {
    let mut out = Vec::new();
    out.try_reserve_exact(len).map_err(|_| memory_error::<T>(len, what))?;
    out.extend(values.copied());
    Ok(out)
}

/// The type of a Python value for messages: `the string '4'`, `None`, `2.5 (float)`, with
/// non-printable characters escaped and long values cut.
pub fn describe_value(value: &Bound<'_, PyAny>) -> String {
    let repr = value.repr().map_or_else(|_| "?".to_string(), |r| r.to_string());
    let repr = vigil_nn::text::excerpt(&repr);
    if value.is_none() {
        "None".into()
    } else if value.is_instance_of::<pyo3::types::PyString>() {
        format!("the string {repr}")
    } else {
        let kind = value.get_type().name().map_or_else(|_| "?".to_string(), |n| n.to_string());
        format!("{repr} ({})", vigil_nn::text::excerpt(&kind))
    }
}

/// The values of layer `k`'s `what` (`weight`, 2-D, or `bias`, 1-D) as row-major f32 and the
/// array's shape. Any real numeric array (or nested list) is taken and rounded to f32 as numpy
/// does; complex, boolean and non-numeric arrays and other dimensions are refused, naming the
/// layer. The values are copied once, into memory allocated fallibly (`MemoryError`).
fn layer_values(
    py: Python<'_>,
    value: &Bound<'_, PyAny>,
    k: usize,
    what: &str,
) -> PyResult<(Vec<f32>, Vec<usize>)> {
    let np = py.import("numpy")?;
    let expected = if what == "weight" {
        "a 2-D array of shape (outputs, inputs)"
    } else {
        "a 1-D array of shape (outputs,)"
    };
    let array = np.call_method1("asarray", (value,)).map_err(|e| {
        if e.is_instance_of::<PyMemoryError>(py) {
            return e;
        }
        message(format!(
            "model layer {k}: {what} {}: expected {expected} of real numbers ({})",
            describe_value(value),
            vigil_nn::text::excerpt(&e.value(py).to_string())
        ))
    })?;
    let dtype = array.getattr("dtype")?;
    let kind: String = dtype.getattr("kind")?.extract()?;
    let dtype_name = vigil_nn::text::excerpt(&dtype.str()?.to_string());
    if kind == "c" {
        return Err(message(format!(
            "model layer {k}: {what} has the complex dtype {dtype_name}: expected real numbers \
             (pass its .real part if the imaginary part is meant to be dropped)"
        )));
    }
    if !matches!(kind.as_str(), "i" | "u" | "f") {
        return Err(message(format!(
            "model layer {k}: {what} has dtype {dtype_name}: expected {expected} of real numbers"
        )));
    }
    let shape: Vec<usize> = array.getattr("shape")?.extract()?;
    let ndim = if what == "weight" { 2 } else { 1 };
    if shape.len() != ndim {
        let shape_text = match shape.as_slice() {
            [one] => format!("({one},)"),
            dims => {
                format!("({})", dims.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", "))
            }
        };
        return Err(message(format!(
            "model layer {k}: {what} has shape {shape_text} ({}-D), expected {expected}",
            shape.len()
        )));
    }
    let array = if dtype.getattr("name")?.extract::<String>()? == "float32" {
        array
    } else {
        array.call_method1("astype", ("float32",))? // the rounding numpy does; MemoryError as is
    };
    let array: PyReadonlyArrayDyn<'_, f32> = array.extract()?;
    let len = array.len();
    let what = format!("model layer {k}: {what}");
    // `as_slice` is memory order, which is row-major only for a C-contiguous array.
    let values = match array.as_slice() {
        Ok(slice) if array.is_c_contiguous() => try_collect(len, slice.iter(), what)?,
        _ => try_collect(len, array.as_array().iter(), what)?,
    };
    Ok((values, shape))
}

fn activation(name: &str) -> PyResult<Activation> {
    match name {
        "relu" => Ok(Activation::Relu),
        "tanh" => Ok(Activation::Tanh),
        "sigmoid" => Ok(Activation::Sigmoid),
        "identity" | "linear" => Ok(Activation::Identity),
        other => {
            Err(message(format!("activation `{other}`: expected relu, tanh, sigmoid or identity")))
        }
    }
}

#[pymethods]
impl Network {
    /// Reads a `.safetensors` or `.onnx` model.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Network> {
        Ok(Network { net: Arc::new(vigil_nn::load(&path).map_err(vigil_error)?) })
    }

    /// A network from numpy weights: `layers` is a list of `(W, b)` with `W` of shape
    /// `outputs × inputs` (PyTorch's layout); `activation` follows every layer but the last,
    /// which is linear; `normalization = (mean, std)` is applied to the inputs first
    /// (`(x − mean) / std`, as a policy trained with observation normalisation holds it).
    /// `W` is a 2-D and `b` a 1-D array of real numbers (any integer or float dtype, rounded
    /// to float32 as numpy rounds; complex and boolean arrays are refused), copied once; a
    /// copy that does not fit in memory raises `MemoryError`.
    #[staticmethod]
    #[pyo3(signature = (layers, activation = "relu", normalization = None))]
    fn from_layers(
        py: Python<'_>,
        layers: &Bound<'_, PyAny>,
        activation: &str,
        normalization: Option<(Vec<f32>, Vec<f32>)>,
    ) -> PyResult<Network> {
        let hidden = self::activation(activation)?;
        let layers: Vec<Bound<'_, PyAny>> =
            layers.try_iter().and_then(|items| items.collect()).map_err(|_| {
                message(format!(
                    "layers: expected a list of (W, b) pairs, got {}",
                    describe_value(layers)
                ))
            })?;
        let count = layers.len();
        if count == 0 {
            return Err(message("a network needs at least one layer"));
        }
        let mut dense = Vec::with_capacity(count);
        for (k, layer) in layers.iter().enumerate() {
            let pair = layer
                .extract::<(Bound<'_, PyAny>, Bound<'_, PyAny>)>()
                .map_err(|_| message(format!("model layer {k}: expected a (W, b) pair")))?;
            let (weight, shape) = layer_values(py, &pair.0, k, "weight")?;
            let (bias, _) = layer_values(py, &pair.1, k, "bias")?;
            let (outputs, inputs) = (shape[0], shape[1]);
            let act = if k + 1 == count { Activation::Identity } else { hidden };
            let layer = Dense::new(inputs, outputs, weight, bias, act)
                .map_err(|e| message(format!("layer {k}: {}", vigil_nn::text::describe(&e))))?;
            dense.push(layer);
        }
        let normalization = normalization.map(|(mean, std)| vigil_nn::Normalization { mean, std });
        let net = vigil_nn::Network::with_normalization(dense, normalization);
        Ok(Network { net: Arc::new(net.map_err(vigil_error)?) })
    }

    /// The input normalisation `(mean, std)`, or None.
    fn normalization(&self) -> Option<(Vec<f32>, Vec<f32>)> {
        self.net.normalization().map(|n| (n.mean.clone(), n.std.clone()))
    }

    /// Writes the network as `.safetensors` or `.onnx` (by the extension), atomically.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        vigil_nn::save(&self.net, &path).map_err(vigil_error)
    }

    /// Number of inputs.
    #[getter]
    fn inputs(&self) -> usize {
        self.net.inputs()
    }

    /// Number of outputs.
    #[getter]
    fn outputs(&self) -> usize {
        self.net.outputs()
    }

    /// `(W, b, activation)` per layer, `W` of shape `outputs × inputs`.
    fn layers<'py>(&self, py: Python<'py>) -> PyResult<Vec<Layer<'py>>> {
        self.net
            .layers()
            .iter()
            .map(|l| {
                let w = Array2::from_shape_vec((l.outputs, l.inputs), l.weight.clone())
                    .map_err(|e| message(e.to_string()))?;
                Ok((
                    w.into_pyarray(py),
                    l.bias.clone().into_pyarray(py),
                    l.activation.name().into(),
                ))
            })
            .collect()
    }

    /// The outputs for a batch of inputs (`rows × inputs`, float32), `rows × outputs`.
    fn forward<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let rows = x.shape()[0];
        let values = match x.as_slice() {
            Ok(slice) if x.is_c_contiguous() => std::borrow::Cow::Borrowed(slice),
            _ => std::borrow::Cow::Owned(try_collect(x.len(), x.as_array().iter(), "x")?),
        };
        let mut ws = vigil_nn::Workspace::default();
        ws.try_reserve(&self.net, rows).map_err(|_| {
            memory_error::<f32>(self.net.work_values(rows), "the forward pass's work buffers")
        })?;
        let out = self.net.forward_batch(&values, rows, &mut ws).map_err(vigil_error)?;
        let out = try_collect(out.len(), out.iter(), "the outputs")?;
        let out = Array2::from_shape_vec((rows, self.net.outputs()), out)
            .map_err(|e| message(e.to_string()))?;
        Ok(out.into_pyarray(py))
    }

    fn __repr__(&self) -> String {
        format!("Network({})", self.net.shape_string())
    }
}

/// A task-level property: an input set (a box, maybe cut by linear constraints) and the
/// outputs that are violations in it.
#[pyclass(module = "vigil._vigil")]
#[derive(Clone)]
pub struct Property {
    pub property: vigil_spec::Property,
}

impl From<vigil_spec::Property> for Property {
    fn from(property: vigil_spec::Property) -> Self {
        Property { property }
    }
}

#[pymethods]
impl Property {
    /// The property's name.
    #[getter]
    fn name(&self) -> &str {
        &self.property.name
    }

    /// Number of inputs.
    #[getter]
    fn inputs(&self) -> usize {
        self.property.input.dim()
    }

    /// Number of outputs.
    #[getter]
    fn outputs(&self) -> usize {
        self.property.unsafe_region.outputs()
    }

    /// The input box's lower bounds.
    #[getter]
    fn low(&self) -> Vec<f64> {
        self.property.input.bounds().lo().to_vec()
    }

    /// The input box's upper bounds.
    #[getter]
    fn high(&self) -> Vec<f64> {
        self.property.input.bounds().hi().to_vec()
    }

    /// Whether the input `x` lies in the property's input set (box and constraints).
    fn contains(&self, x: Vec<f64>) -> bool {
        x.len() == self.property.input.dim() && self.property.input.contains_f64(&x)
    }

    /// The property in vigil's TOML format.
    fn to_toml(&self) -> String {
        vigil_spec::toml_format::to_string(std::slice::from_ref(&self.property))
    }

    /// The property in VNN-LIB.
    fn to_vnnlib(&self) -> String {
        vigil_spec::vnnlib::write(&self.property)
    }

    fn __repr__(&self) -> String {
        format!(
            "Property({:?}, {} inputs, {} outputs)",
            self.property.name,
            self.property.input.dim(),
            self.property.unsafe_region.outputs()
        )
    }
}

/// Properties from a source: a `Property`, a list of them, a path to a `.toml` / `.vnnlib`
/// file, or the text of one (a string holding `[[property]]` is TOML, one holding `(assert`
/// or `(declare-const` VNN-LIB). Checked against `(inputs, outputs)` when given. Also says
/// whether the source is one VNN-LIB instance.
pub fn properties_of(
    source: &Bound<'_, PyAny>,
    network: Option<(usize, usize)>,
) -> PyResult<(Vec<vigil_spec::Property>, bool)> {
    let check = |props: Vec<vigil_spec::Property>, origin: &str| -> PyResult<_> {
        if let Some((inputs, outputs)) = network {
            for p in &props {
                p.check_dims(inputs, outputs)
                    .map_err(|e| message(format!("{origin}: {}", vigil_nn::text::describe(&e))))?;
            }
        }
        Ok(props)
    };
    if let Ok(p) = source.extract::<PyRef<'_, Property>>() {
        return Ok((check(vec![p.property.clone()], "the property")?, false));
    }
    if let Ok(text) = source.extract::<String>() {
        if text.chars().any(char::is_control)
            && !text.contains("[[property]]")
            && !text.contains("(assert")
            && !text.contains("(declare-const")
        {
            // Not a path (no file name holds a NUL or a line break), nor property text.
            return Err(message(format!(
                "properties: the string {} is neither a path nor property text (TOML with \
                 [[property]] tables, or VNN-LIB with (declare-const and (assert)",
                vigil_nn::text::excerpt(&format!("{text:?}"))
            )));
        }
        if text.contains("[[property]]") {
            let origin = Path::new("<TOML string>");
            let props =
                vigil_spec::toml_format::parse_for(&text, origin, network).map_err(vigil_error)?;
            return Ok((check(props, "<TOML string>")?, false));
        }
        if text.contains("(assert") || text.contains("(declare-const") {
            let origin = Path::new("<VNN-LIB string>");
            let props =
                vigil_spec::vnnlib::parse_for(&text, origin, network).map_err(vigil_error)?;
            return Ok((check(props, "<VNN-LIB string>")?, true));
        }
    }
    if let Ok(path) = source.extract::<PathBuf>() {
        let props = match network {
            Some((inputs, outputs)) => vigil_spec::load_properties_for(&path, inputs, outputs),
            None => vigil_spec::load_properties(&path),
        }
        .map_err(vigil_error)?;
        let instance = path.extension().is_some_and(|e| e == "vnnlib");
        return Ok((props, instance));
    }
    if let Ok(items) = source.try_iter() {
        let mut props = Vec::new();
        for item in items {
            let item = item?;
            let p = item.extract::<PyRef<'_, Property>>().map_err(|_| {
                message(format!(
                    "expected a vigil.Property in the list, got {}",
                    item.repr().map_or_else(|_| "?".into(), |r| r.to_string())
                ))
            })?;
            props.push(p.property.clone());
        }
        return Ok((check(props, "the properties")?, false));
    }
    Err(message(format!(
        "properties: expected a path, TOML or VNN-LIB text, a vigil.Property or a list of them, \
         got {}",
        source.get_type().name()?
    )))
}

/// The network of a model argument: a `Network` (shared, not copied) or a path to a model
/// file.
pub fn network_of(model: &Bound<'_, PyAny>) -> PyResult<Arc<vigil_nn::Network>> {
    if let Ok(n) = model.cast::<Network>() {
        return Ok(n.get().net.clone());
    }
    let path: PathBuf = model.extract().map_err(|_| {
        message("model: expected a path to a .safetensors or .onnx file, or a vigil.Network")
    })?;
    Ok(Arc::new(vigil_nn::load(&path).map_err(vigil_error)?))
}

/// The properties of `source` (see the package's `load_properties`).
#[pyfunction]
#[pyo3(signature = (source, inputs = None, outputs = None))]
pub fn load_properties(
    source: &Bound<'_, PyAny>,
    inputs: Option<usize>,
    outputs: Option<usize>,
) -> PyResult<Vec<Property>> {
    let network = match (inputs, outputs) {
        (Some(i), Some(o)) => Some((i, o)),
        (None, None) => None,
        _ => return Err(message("give both inputs and outputs, or neither")),
    };
    Ok(properties_of(source, network)?.0.into_iter().map(Property::from).collect())
}

/// The sampled violation of properties (see the package's `estimate`).
#[pyfunction]
#[pyo3(signature = (model, properties, samples = 10_000, seed = 0, state = None))]
pub fn estimate<'py>(
    py: Python<'py>,
    model: &Bound<'py, PyAny>,
    properties: &Bound<'py, PyAny>,
    samples: usize,
    seed: u64,
    state: Option<Vec<f64>>,
) -> PyResult<Bound<'py, PyAny>> {
    check_samples(samples as u64)?;
    let net = network_of(model)?;
    if let Some(state) = &state {
        if state.len() != net.inputs() {
            return Err(message(format!(
                "state has {} values but the network has {} inputs",
                state.len(),
                net.inputs()
            )));
        }
        if let Some(i) = state.iter().position(|v| !v.is_finite()) {
            return Err(message(format!(
                "state value {i} is {}, expected a finite number",
                state[i]
            )));
        }
    }
    let (props, _) = properties_of(properties, Some((net.inputs(), net.outputs())))?;
    let report = py.detach(|| {
        vigil_spec::estimate_at(&net, &props, state.as_deref(), samples, seed)?.report(&props)
    });
    let mut out = serde_json::to_value(report.map_err(vigil_error)?).map_err(vigil_error)?;
    out["seed"] = serde_json::json!(seed);
    out["state"] = serde_json::json!(state);
    to_python(py, &out)
}

/// Sound bounds on the violation of properties (see the package's `verify`).
#[pyfunction]
#[pyo3(signature = (
    model, properties, timeout = 60.0, gap = 0.01, confidence = None, samples = 20_000,
    max_boxes = None, method = "linear", split = "influence", seed = 0, instance = None
))]
#[allow(clippy::too_many_arguments)]
pub fn verify<'py>(
    py: Python<'py>,
    model: &Bound<'py, PyAny>,
    properties: &Bound<'py, PyAny>,
    timeout: f64,
    gap: f64,
    confidence: Option<f64>,
    samples: u64,
    max_boxes: Option<u64>,
    method: &str,
    split: &str,
    seed: u64,
    instance: Option<bool>,
) -> PyResult<Bound<'py, PyAny>> {
    if !(timeout > 0.0 && timeout.is_finite()) {
        return Err(message(format!("timeout = {timeout}: must be a positive number of seconds")));
    }
    check_samples(samples)?;
    let method = match method {
        "linear" => vigil_verify::Method::Linear,
        "interval" => vigil_verify::Method::Interval,
        other => return Err(message(format!("method `{other}`: expected linear or interval"))),
    };
    let split = match split {
        "influence" => vigil_verify::Split::Influence,
        "widest" => vigil_verify::Split::Widest,
        other => return Err(message(format!("split `{other}`: expected influence or widest"))),
    };
    let net = network_of(model)?;
    let (props, vnnlib) = properties_of(properties, Some((net.inputs(), net.outputs())))?;
    if props.is_empty() {
        return Err(message("the properties hold no property"));
    }
    let opts = vigil_verify::Options {
        timeout,
        gap,
        max_boxes,
        method,
        split,
        confidence,
        prob_samples: samples,
        seed,
        ..vigil_verify::Options::default()
    };
    let one_instance = instance.unwrap_or(vnnlib);
    let start = std::time::Instant::now();
    let result = py.detach(|| -> Result<serde_json::Value, vigil_verify::VerifyError> {
        let reports = if one_instance {
            vigil_verify::verify_instance(&net, &props, &opts)?
        } else {
            vigil_verify::verify_all(&net, &props, &opts)?
        };
        let verdict = vigil_verify::combined_verdict(&reports);
        let cex = reports.iter().find_map(|r| r.counterexample.clone());
        Ok(serde_json::json!({
            "verdict": verdict,
            "counterexample": cex,
            "boxes": reports.iter().map(|r| r.boxes).sum::<u64>(),
            "seconds": start.elapsed().as_secs_f64(),
            "properties": reports,
        }))
    });
    to_python(py, &result.map_err(vigil_error)?)
}
