//! Decoding ONNX constants (initializers and `Constant` nodes) into floats and integers, and
//! reading node attributes; every malformed tensor is an [`NnError::Format`] naming it.

use super::import::{Importer, NodeCtx};
use super::proto::{data_type, AttributeProto, NodeProto, TensorProto};
use crate::text::excerpt;
use crate::NnError;

/// A constant value: an initializer, or the value of a `Constant` node.
#[derive(Clone)]
pub(super) enum Constant<'m> {
    Tensor(&'m TensorProto),
    Floats { dims: Vec<usize>, data: Vec<f32> },
    Ints(Vec<i64>),
}

/// A decoded float constant.
pub(super) struct Floats {
    pub(super) dims: Vec<usize>,
    pub(super) data: Vec<f32>,
}

/// Drops leading 1s, which do not change how a tensor broadcasts against features.
pub(super) fn strip_ones(dims: &[usize]) -> &[usize] {
    let first = dims.iter().position(|&d| d != 1).unwrap_or(dims.len());
    &dims[first..]
}

pub(super) fn attribute<'n>(node: &'n NodeProto, name: &str) -> Option<&'n AttributeProto> {
    node.attribute.iter().find(|a| a.name == name)
}

pub(super) fn attr_int(node: &NodeProto, name: &str, default: i64) -> i64 {
    attribute(node, name).map_or(default, |a| a.i)
}

pub(super) fn attr_float(node: &NodeProto, name: &str, default: f32) -> f32 {
    attribute(node, name).map_or(default, |a| a.f)
}

pub(super) fn dims_string(dims: &[usize]) -> String {
    let parts: Vec<String> = dims.iter().map(|d| d.to_string()).collect();
    format!("[{}]", parts.join(", "))
}

pub(super) fn type_name(t: i32) -> String {
    let name = match t {
        0 => "undefined",
        1 => "float",
        2 => "uint8",
        3 => "int8",
        4 => "uint16",
        5 => "int16",
        6 => "int32",
        7 => "int64",
        8 => "string",
        9 => "bool",
        10 => "float16",
        11 => "double",
        12 => "uint32",
        13 => "uint64",
        16 => "bfloat16",
        _ => return format!("type {t}"),
    };
    name.to_string()
}

impl<'m> Importer<'m> {
    pub(super) fn constant_node(
        &self,
        node: &'m NodeProto,
        ctx: &NodeCtx,
    ) -> Result<Constant<'m>, NnError> {
        for attr in &node.attribute {
            match attr.name.as_str() {
                "value" => {
                    return attr
                        .t
                        .as_ref()
                        .map(Constant::Tensor)
                        .ok_or_else(|| ctx.error("attribute `value` holds no tensor"))
                }
                "value_float" => return Ok(Constant::Floats { dims: vec![], data: vec![attr.f] }),
                "value_floats" => {
                    return Ok(Constant::Floats {
                        dims: vec![attr.floats.len()],
                        data: attr.floats.clone(),
                    })
                }
                "value_int" => return Ok(Constant::Ints(vec![attr.i])),
                "value_ints" => return Ok(Constant::Ints(attr.ints.clone())),
                _ => {}
            }
        }
        Err(ctx.error("expected a `value`, `value_float(s)` or `value_int(s)` attribute"))
    }

    /// Shape of a tensor, with the element count (checked against overflow).
    fn tensor_dims(&self, t: &TensorProto, ctx: &NodeCtx) -> Result<(Vec<usize>, usize), NnError> {
        let bad = || ctx.error(format!("tensor `{}` has invalid dimensions {:?}", t.name, t.dims));
        let mut dims = Vec::with_capacity(t.dims.len());
        let mut count = 1usize;
        for &d in &t.dims {
            let d = usize::try_from(d).map_err(|_| bad())?;
            count = count.checked_mul(d).ok_or_else(bad)?;
            dims.push(d);
        }
        if t.data_location == 1 || !t.external_data.is_empty() {
            return Err(ctx.error(format!(
                "tensor `{}` keeps its data in an external file, which vigil does not read",
                t.name
            )));
        }
        Ok((dims, count))
    }

    pub(super) fn floats(&self, name: &str, ctx: &NodeCtx) -> Result<Floats, NnError> {
        let t = match &self.constants[name] {
            Constant::Tensor(t) => *t,
            Constant::Floats { dims, data } => {
                return Ok(Floats { dims: dims.clone(), data: data.clone() })
            }
            Constant::Ints(_) => {
                return Err(ctx.error(format!(
                    "constant `{name}` holds integers; vigil reads float and double tensors"
                )))
            }
        };
        let (dims, count) = self.tensor_dims(t, ctx)?;
        let count_error = |found: usize| {
            ctx.error(format!(
                "tensor `{name}` of shape {} should hold {count} values but holds {found}",
                dims_string(&dims)
            ))
        };
        let raw_error = |width: usize| {
            let expected = count.checked_mul(width).map_or("more".to_string(), |b| b.to_string());
            ctx.error(format!(
                "tensor `{}` of shape {} should hold {expected} bytes of raw data ({count} values \
                 of {width} bytes) but holds {} bytes",
                excerpt(name),
                dims_string(&dims),
                t.raw_data.len()
            ))
        };
        let data: Vec<f32> = match t.data_type {
            data_type::FLOAT if !t.raw_data.is_empty() => {
                if count.checked_mul(4) != Some(t.raw_data.len()) {
                    return Err(raw_error(4));
                }
                t.raw_data
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect()
            }
            data_type::FLOAT => {
                if t.float_data.len() != count {
                    return Err(count_error(t.float_data.len()));
                }
                t.float_data.clone()
            }
            data_type::DOUBLE if !t.raw_data.is_empty() => {
                if count.checked_mul(8) != Some(t.raw_data.len()) {
                    return Err(raw_error(8));
                }
                t.raw_data
                    .chunks_exact(8)
                    .map(|b| {
                        f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32
                    })
                    .collect()
            }
            data_type::DOUBLE => {
                if t.double_data.len() != count {
                    return Err(count_error(t.double_data.len()));
                }
                t.double_data.iter().map(|&v| v as f32).collect()
            }
            other => {
                return Err(ctx.error(format!(
                    "tensor `{name}` has data type {}; vigil reads float and double tensors",
                    type_name(other)
                )))
            }
        };
        Ok(Floats { dims, data })
    }

    pub(super) fn ints(&self, name: &str, ctx: &NodeCtx) -> Result<Vec<i64>, NnError> {
        let t = match &self.constants[name] {
            Constant::Tensor(t) => *t,
            Constant::Ints(v) => return Ok(v.clone()),
            Constant::Floats { .. } => {
                return Err(ctx.error(format!("constant `{name}` should hold int64 values")))
            }
        };
        let (dims, count) = self.tensor_dims(t, ctx)?;
        if t.data_type != data_type::INT64 || dims.len() != 1 {
            return Err(ctx.error(format!(
                "tensor `{name}` should be a 1-D int64 tensor, found {} of shape {}",
                type_name(t.data_type),
                dims_string(&dims)
            )));
        }
        let values: Vec<i64> = if t.raw_data.is_empty() {
            t.int64_data.clone()
        } else {
            t.raw_data
                .chunks_exact(8)
                .map(|b| i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
                .collect()
        };
        if values.len() != count || t.raw_data.len() % 8 != 0 {
            return Err(ctx.error(format!(
                "tensor `{}` should hold {count} int64 values ({} bytes of raw data), found {} \
                 values in {} bytes",
                excerpt(name),
                count.saturating_mul(8),
                values.len(),
                t.raw_data.len()
            )));
        }
        Ok(values)
    }
}
