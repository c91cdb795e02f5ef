//! A hand-writable TOML format for properties.
//!
//! A file holds one or more `[[property]]` tables. Each names the property, gives the number of
//! inputs and outputs, the input box, and exactly one description of the **unsafe** outputs
//! (outputs that are violations when the input lies in the box — VNN-LIB's meaning).
//!
//! ```toml
//! [[property]]
//! name = "p_forward"
//! inputs = 13
//! outputs = 6
//! # The box: `input.default` bounds every input that `input.bounds` does not list
//! # (keys are 0-based input indices). Without a default every input must be listed.
//! input.default = [0.0, 1.0]
//! input.bounds = { 5 = [0.0, 0.05], 11 = [-1.0, 1.0], 12 = [-1.0, 1.0] }
//! # Unsafe when output 4 is an arg-max (ties count as unsafe).
//! unsafe.argmax = 4
//!
//! [[property]]
//! name = "p_left"
//! inputs = 13
//! outputs = 6
//! # Alternatively the whole box as two arrays (cannot be mixed with default/bounds).
//! input.lo = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, -1.0]
//! input.hi = [1.0, 1.0, 1.0, 0.05, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
//! # Unsafe when the arg-max is any of these outputs.
//! unsafe.argmax_in = [0, 1]
//!
//! [[property]]
//! name = "hold_still"
//! inputs = 2
//! outputs = 2
//! input.default = [-1.0, 1.0]
//! # Unsafe when every output lies within `radius` of `point` (continuous actions).
//! unsafe.near = { point = [0.0, 0.5], radius = 0.05 }
//!
//! [[property]]
//! name = "general"
//! inputs = 2
//! outputs = 3
//! input.lo = [0.0, 0.0]
//! input.hi = [1.0, 0.5]
//! # The general form: unsafe when the outputs satisfy every row of at least one entry, a row
//! # meaning `Σ coeffs[j]·y[j] <= rhs`. Here: y0 <= y1 and y0 <= y2, or y2 >= 3.5.
//! # (An entry with `rows = []` makes every output unsafe.)
//! [[property.unsafe.any]]
//! rows = [
//!     { coeffs = [1.0, -1.0, 0.0], rhs = 0.0 },
//!     { coeffs = [1.0, 0.0, -1.0], rhs = 0.0 },
//! ]
//! [[property.unsafe.any]]
//! rows = [{ coeffs = [0.0, 0.0, -1.0], rhs = -3.5 }]
//! ```
//!
//! A box may be cut by linear constraints over the inputs (the input set is then a polytope
//! whose bounds are the box), each `Σ coeffs[i]·x[i] <= rhs` with the coefficients keyed by
//! input index like `input.bounds` (inputs not listed have coefficient 0). They go with either
//! way of giving the box:
//!
//! ```toml
//! [[property]]
//! name = "closer_left_no_left_turn"
//! inputs = 13
//! outputs = 6
//! input.default = [0.0, 1.0]
//! input.bounds = { 11 = [-1.0, 1.0], 12 = [-1.0, 1.0] }
//! # x3 − x7 <= 0: the ray on the left is shorter than the ray on the right.
//! input.constraints = [{ coeffs = { 3 = 1.0, 7 = -1.0 }, rhs = 0.0 }]
//! unsafe.argmax = 0
//! ```
//!
//! A constraint on one input only is folded into that input's bounds
//! ([`InputRegion::new`]); the box must bound every input on its own. A constraint needs at
//! least one coefficient, finite numbers, and lists an input at most once.
//!
//! The unsafe forms are `unsafe.argmax = k`, `unsafe.argmax_in = [k, ...]`,
//! `unsafe.near = { point = [...], radius = r }` and `unsafe.any = [{ rows = [...] }, ...]`
//! (written inline or, as above, as `[[property.unsafe.any]]` tables); exactly one must be given.
//! Unknown keys are errors, and so are duplicate property names and an input listed twice in
//! `input.bounds` (`1` and `"01"`). Integers are accepted where numbers are expected (`[0, 1]`).
//! `inputs` and `outputs` are at most [`MAX_DIMS`](crate::MAX_DIMS), and a file expands
//! to at most [`MAX_COEFFICIENTS`](crate::MAX_COEFFICIENTS) numbers (box bounds and row
//! coefficients), both checked before anything is allocated. A leading UTF-8 byte-order mark
//! is skipped.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::Deserialize;
use toml::Spanned;

use crate::property::{check_dim, SizeBudget, MAX_INPUT_CONSTRAINTS};
use crate::{BoxRegion, Conjunction, Halfspace, InputRegion, OutputRegion, Property, SpecError};
use vigil_nn::text::{excerpt, line_column, one_line};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    #[serde(default)]
    property: Vec<Spanned<RawProperty>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawProperty {
    name: String,
    inputs: usize,
    outputs: usize,
    input: RawInput,
    #[serde(rename = "unsafe")]
    unsafe_region: RawUnsafe,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInput {
    // Vec rather than [f64; 2]: the toml crate silently drops extra elements of a fixed-size
    // array, and `[0.0, 1.0, 2.0]` must be an error.
    default: Option<Vec<f64>>,
    bounds: Option<BTreeMap<String, Vec<f64>>>,
    lo: Option<Vec<f64>>,
    hi: Option<Vec<f64>>,
    constraints: Option<Vec<RawConstraint>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConstraint {
    /// Input index → coefficient; inputs not listed have coefficient 0.
    coeffs: BTreeMap<String, f64>,
    rhs: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawUnsafe {
    argmax: Option<usize>,
    argmax_in: Option<Vec<usize>>,
    near: Option<RawNear>,
    any: Option<Vec<RawConjunction>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNear {
    point: Vec<f64>,
    radius: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConjunction {
    rows: Vec<RawRow>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRow {
    coeffs: Vec<f64>,
    rhs: f64,
}

/// Parses every `[[property]]` of a TOML file. `path` names the file in errors.
pub fn parse(text: &str, path: &Path) -> Result<Vec<Property>, SpecError> {
    parse_for(text, path, None)
}

/// [`parse`], checking each property against a network's `(inputs, outputs)` before its box
/// and region are built, so that a mismatch is reported as one and costs nothing.
pub fn parse_for(
    text: &str,
    path: &Path,
    network: Option<(usize, usize)>,
) -> Result<Vec<Property>, SpecError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let at = |offset: usize, message: String| {
        let (line, column) = line_column(text, offset);
        SpecError::Parse { path: path.to_path_buf(), line, column, message }
    };
    let raw: RawFile = toml::from_str(text).map_err(|e| {
        let message = one_line(e.message().trim(), 300);
        match e.span() {
            Some(span) => at(span.start, message),
            None => SpecError::File { path: path.to_path_buf(), message },
        }
    })?;
    if raw.property.is_empty() {
        return Err(SpecError::File {
            path: path.to_path_buf(),
            message: "no [[property]] table in the file".into(),
        });
    }
    let mut out: Vec<Property> = Vec::with_capacity(raw.property.len());
    let mut budget = SizeBudget::default();
    for spanned in raw.property {
        let start = spanned.span().start;
        let raw = spanned.into_inner();
        let name = excerpt(&raw.name);
        if out.iter().any(|q| q.name == raw.name) {
            return Err(at(start, format!("property name `{name}` is used twice")));
        }
        if let Some((n, m)) = network {
            if raw.inputs != n {
                let message =
                    format!("property `{name}` has {} inputs but the network has {n}", raw.inputs);
                return Err(at(start, message));
            }
            if raw.outputs != m {
                let message = format!(
                    "property `{name}` constrains {} outputs but the network has {m}",
                    raw.outputs
                );
                return Err(at(start, message));
            }
        }
        let p =
            build(&raw, &mut budget).map_err(|m| at(start, format!("property `{name}`: {m}")))?;
        out.push(p);
    }
    Ok(out)
}

/// The message of an error, without the `invalid property: ` prefix (the caller names the
/// property).
fn message(e: SpecError) -> String {
    match e {
        SpecError::Invalid(m) => m,
        other => other.to_string(),
    }
}

/// Rows the unsafe region will have (saturating), before it is built.
fn region_rows(raw: &RawUnsafe, m: usize) -> usize {
    if raw.argmax.is_some() {
        m - 1
    } else if let Some(set) = &raw.argmax_in {
        set.len().saturating_mul(m - 1)
    } else if let Some(near) = &raw.near {
        near.point.len().saturating_mul(2)
    } else {
        raw.any.iter().flatten().map(|c| c.rows.len()).fold(0, usize::saturating_add)
    }
}

fn invalid(field: &str) -> impl Fn(SpecError) -> String + '_ {
    move |e| match e {
        SpecError::Invalid(m) => format!("{field}: {m}"),
        other => format!("{field}: {other}"),
    }
}

fn build(raw: &RawProperty, budget: &mut SizeBudget) -> Result<Property, String> {
    if raw.name.trim().is_empty() {
        return Err("name is empty".into());
    }
    let (n, m) = (raw.inputs, raw.outputs);
    check_dim("inputs", n).map_err(message)?;
    check_dim("outputs", m).map_err(message)?;
    budget.take(n.checked_mul(2), &format!("a box of {n} inputs")).map_err(message)?;
    let constraints = raw.input.constraints.as_deref().unwrap_or_default();
    let k = constraints.len();
    budget
        .take(k.checked_mul(n), &format!("{k} input constraints over {n} inputs"))
        .map_err(message)?;
    let bounds = build_box(&raw.input, n)?;
    let input = build_constraints(constraints, bounds)?;
    let rows = region_rows(&raw.unsafe_region, m);
    budget.take(rows.checked_mul(m), &format!("{rows} rows over {m} outputs")).map_err(message)?;
    let region = build_region(&raw.unsafe_region, m)?;
    Ok(Property::new(raw.name.clone(), input, region))
}

fn build_box(raw: &RawInput, n: usize) -> Result<BoxRegion, String> {
    let (lo, hi) =
        match (&raw.lo, &raw.hi, &raw.default, &raw.bounds) {
            (Some(lo), Some(hi), None, None) => {
                for (field, v) in [("input.lo", lo), ("input.hi", hi)] {
                    if v.len() != n {
                        return Err(format!("{field} has {} values for {n} inputs", v.len()));
                    }
                }
                (lo.clone(), hi.clone())
            }
            (Some(_), None, _, _) => return Err("input.lo is given without input.hi".into()),
            (None, Some(_), _, _) => return Err("input.hi is given without input.lo".into()),
            (Some(_), Some(_), _, _) => {
                return Err(
                    "input.lo/input.hi cannot be combined with input.default/input.bounds".into()
                )
            }
            (None, None, None, None) => return Err(
                "input needs either input.lo and input.hi, or input.default and/or input.bounds"
                    .into(),
            ),
            (None, None, default, bounds) => {
                let pair = |field: &str, v: &[f64]| match v {
                    [l, h] => Ok((*l, *h)),
                    _ => Err(format!("{field} must be [lower, upper], got {} values", v.len())),
                };
                let default = default.as_deref().map(|d| pair("input.default", d)).transpose()?;
                let mut set: Vec<Option<(f64, f64)>> = vec![default; n];
                let mut keys: BTreeMap<usize, &str> = BTreeMap::new();
                for (key, b) in bounds.iter().flatten() {
                    let i = input_index(key, n, "input.bounds")?;
                    if let Some(first) = keys.insert(i, key) {
                        return Err(format!(
                            "input.bounds lists input {i} twice (keys `{}` and `{}`)",
                            excerpt(first),
                            excerpt(key)
                        ));
                    }
                    set[i] = Some(pair(&format!("input.bounds key {i}"), b)?);
                }
                if let Some(i) = set.iter().position(Option::is_none) {
                    return Err(format!(
                        "input {i} has no bounds: list it in input.bounds or give input.default"
                    ));
                }
                set.into_iter().flatten().unzip()
            }
        };
    BoxRegion::new(lo, hi).map_err(invalid("input"))
}

/// The box cut by `input.constraints` (sparse rows keyed by input index, like
/// `input.bounds`).
fn build_constraints(raw: &[RawConstraint], bounds: BoxRegion) -> Result<InputRegion, String> {
    let n = bounds.dim();
    if raw.len() > MAX_INPUT_CONSTRAINTS {
        return Err(format!(
            "input.constraints has {} rows (at most {MAX_INPUT_CONSTRAINTS} supported)",
            raw.len()
        ));
    }
    let mut rows = Vec::with_capacity(raw.len());
    for (k, c) in raw.iter().enumerate() {
        let field = format!("input.constraints[{k}]");
        if c.coeffs.is_empty() {
            return Err(format!(
                "{field}.coeffs is empty: give at least one `index = coefficient`"
            ));
        }
        let mut coeffs = vec![0.0; n];
        let mut keys: BTreeMap<usize, &str> = BTreeMap::new();
        for (key, &v) in &c.coeffs {
            let i = input_index(key, n, &format!("{field}.coeffs"))?;
            if let Some(first) = keys.insert(i, key) {
                return Err(format!(
                    "{field}.coeffs lists input {i} twice (keys `{}` and `{}`)",
                    excerpt(first),
                    excerpt(key)
                ));
            }
            if !v.is_finite() {
                return Err(format!("{field}.coeffs key {i} is {v}, expected a finite number"));
            }
            coeffs[i] = v;
        }
        if !c.rhs.is_finite() {
            return Err(format!("{field}.rhs is {}, expected a finite number", c.rhs));
        }
        rows.push(Halfspace { coeffs, rhs: c.rhs });
    }
    InputRegion::new(bounds, rows).map_err(invalid("input.constraints"))
}

/// The input index a table key names (`"3"`), checked against `n` inputs.
fn input_index(key: &str, n: usize, field: &str) -> Result<usize, String> {
    let i: usize = key
        .trim()
        .parse()
        .map_err(|_| format!("{field} key `{}` is not an input index", excerpt(key)))?;
    if i >= n {
        return Err(format!("{field} key {i} is out of range for {n} inputs"));
    }
    Ok(i)
}

fn build_region(raw: &RawUnsafe, m: usize) -> Result<OutputRegion, String> {
    let given: Vec<&str> = [
        ("argmax", raw.argmax.is_some()),
        ("argmax_in", raw.argmax_in.is_some()),
        ("near", raw.near.is_some()),
        ("any", raw.any.is_some()),
    ]
    .into_iter()
    .filter_map(|(k, on)| on.then_some(k))
    .collect();
    if given.len() != 1 {
        let found = if given.is_empty() { "none".to_string() } else { given.join(", ") };
        return Err(format!(
            "unsafe needs exactly one of argmax, argmax_in, near, any (found: {found})"
        ));
    }
    if let Some(k) = raw.argmax {
        return OutputRegion::argmax_is(m, k).map_err(invalid("unsafe.argmax"));
    }
    if let Some(set) = &raw.argmax_in {
        return OutputRegion::argmax_in(m, set).map_err(invalid("unsafe.argmax_in"));
    }
    if let Some(near) = &raw.near {
        if near.point.len() != m {
            return Err(format!(
                "unsafe.near.point has {} values for {m} outputs",
                near.point.len()
            ));
        }
        return OutputRegion::near(&near.point, near.radius).map_err(invalid("unsafe.near"));
    }
    let any = raw.any.as_deref().unwrap_or_default();
    if any.is_empty() {
        return Err("unsafe.any is empty: give at least one { rows = [...] }".into());
    }
    let mut disjuncts = Vec::with_capacity(any.len());
    for (d, conj) in any.iter().enumerate() {
        let mut rows = Vec::with_capacity(conj.rows.len());
        for (r, row) in conj.rows.iter().enumerate() {
            if row.coeffs.len() != m {
                return Err(format!(
                    "unsafe.any[{d}].rows[{r}].coeffs has {} values for {m} outputs",
                    row.coeffs.len()
                ));
            }
            if !row.rhs.is_finite() || row.coeffs.iter().any(|c| !c.is_finite()) {
                return Err(format!("unsafe.any[{d}].rows[{r}] has a non-finite number"));
            }
            rows.push(Halfspace { coeffs: row.coeffs.clone(), rhs: row.rhs });
        }
        disjuncts.push(Conjunction { rows });
    }
    OutputRegion::new(m, disjuncts).map_err(invalid("unsafe.any"))
}

// ---------------------------------------------------------------------------------------------
// Writer

/// A TOML float that reads back as the same f64 (`{:?}` is shortest round-trip and always has a
/// `.` or an exponent, both valid TOML floats).
fn num(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else if v.is_infinite() {
        if v > 0.0 { "inf" } else { "-inf" }.into()
    } else {
        format!("{v:?}")
    }
}

fn nums(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| num(*x)).collect();
    format!("[{}]", parts.join(", "))
}

/// The arg-max set whose [`OutputRegion::argmax_in`] is exactly `region`, if there is one.
fn argmax_set(region: &OutputRegion) -> Option<Vec<usize>> {
    let m = region.outputs();
    let set: Vec<usize> = region
        .disjuncts()
        .iter()
        .map(|c| {
            // In argmax_in's rows the arg-max output k has coefficient -1.
            c.rows.first().and_then(|r| r.coeffs.iter().position(|&x| x == -1.0))
        })
        .collect::<Option<_>>()?;
    match OutputRegion::argmax_in(m, &set) {
        Ok(r) if r == *region => Some(set),
        _ => None,
    }
}

/// Writes properties in this module's format: the box as `input.lo`/`input.hi`, its
/// constraints as `input.constraints` (non-zero coefficients only), the unsafe
/// region as `unsafe.argmax`/`unsafe.argmax_in` when it is exactly what
/// [`OutputRegion::argmax_is`]/[`OutputRegion::argmax_in`] build, and as
/// `[[property.unsafe.any]]` tables otherwise. [`parse`] reads the text back to equal
/// properties.
pub fn to_string(properties: &[Property]) -> String {
    let mut s = String::new();
    for (k, p) in properties.iter().enumerate() {
        if k > 0 {
            s.push('\n');
        }
        s.push_str("[[property]]\n");
        let _ = writeln!(s, "name = {}", toml::Value::String(p.name.clone()));
        let _ = writeln!(s, "inputs = {}", p.input.dim());
        let _ = writeln!(s, "outputs = {}", p.unsafe_region.outputs());
        let b = p.input.bounds();
        let _ = writeln!(s, "input.lo = {}", nums(b.lo()));
        let _ = writeln!(s, "input.hi = {}", nums(b.hi()));
        if !p.input.is_box() {
            s.push_str("input.constraints = [\n");
            for c in p.input.constraints() {
                let terms: Vec<String> = c
                    .coeffs
                    .iter()
                    .enumerate()
                    .filter(|(_, v)| **v != 0.0)
                    .map(|(i, v)| format!("{i} = {}", num(*v)))
                    .collect();
                let _ = writeln!(
                    s,
                    "    {{ coeffs = {{ {} }}, rhs = {} }},",
                    terms.join(", "),
                    num(c.rhs)
                );
            }
            s.push_str("]\n");
        }
        match argmax_set(&p.unsafe_region) {
            Some(set) if set.len() == 1 => {
                let _ = writeln!(s, "unsafe.argmax = {}", set[0]);
            }
            Some(set) => {
                let parts: Vec<String> = set.iter().map(|k| k.to_string()).collect();
                let _ = writeln!(s, "unsafe.argmax_in = [{}]", parts.join(", "));
            }
            None => {
                for conj in p.unsafe_region.disjuncts() {
                    s.push_str("[[property.unsafe.any]]\n");
                    if conj.rows.is_empty() {
                        s.push_str("rows = []\n");
                        continue;
                    }
                    s.push_str("rows = [\n");
                    for row in &conj.rows {
                        let _ = writeln!(
                            s,
                            "    {{ coeffs = {}, rhs = {} }},",
                            nums(&row.coeffs),
                            num(row.rhs)
                        );
                    }
                    s.push_str("]\n");
                }
            }
        }
    }
    s
}
