//! Checkpoints: everything a learner needs to continue exactly where it stopped, in one
//! safetensors file (tensors: network parameters, optimiser moments, replay buffers; metadata
//! key `vigil-checkpoint`: a JSON object of counters, statistics and the online properties).
//! Written atomically, so a killed run keeps the last complete checkpoint, and with a CRC-32C
//! of everything in it (metadata key `vigil-checksum`): a flipped byte or an edited counter is
//! refused on load, naming the file.

use crate::RlError;
use safetensors::{Dtype, SafeTensors};
use serde_json::{Map, Value};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use vigil_nn::{Adam, Network};

const METADATA_KEY: &str = "vigil-checkpoint";
const CHECKSUM_KEY: &str = "vigil-checksum";

/// CRC-32C of the metadata text and every tensor (name, then its little-endian bytes), in name
/// order: what the checksum covers.
fn checksum<'a>(json: &str, tensors: impl Iterator<Item = (&'a str, &'a [u8])>) -> String {
    let mut crc = crc32c::crc32c(json.as_bytes());
    for (name, data) in tensors {
        crc = crc32c::crc32c_append(crc, name.as_bytes());
        crc = crc32c::crc32c_append(crc, data);
    }
    format!("{crc:08x}")
}

/// Tensors by name and a JSON object of scalars.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Checkpoint {
    tensors: BTreeMap<String, Vec<f32>>,
    pub meta: Map<String, Value>,
    /// The file it was read from, for messages.
    origin: PathBuf,
}

impl Checkpoint {
    pub fn put(&mut self, name: &str, values: &[f32]) {
        self.tensors.insert(name.to_string(), values.to_vec());
    }

    fn error(&self, message: String) -> RlError {
        RlError::Format { path: self.origin.clone(), message }
    }

    /// A tensor of exactly `len` values.
    pub fn get(&self, name: &str, len: usize) -> Result<&[f32], RlError> {
        let t =
            self.tensors.get(name).ok_or_else(|| self.error(format!("missing tensor `{name}`")))?;
        if t.len() != len {
            return Err(self.error(format!(
                "tensor `{name}` holds {} values, expected {len} for this configuration",
                t.len()
            )));
        }
        Ok(t)
    }

    /// A tensor of any length.
    pub fn get_any(&self, name: &str) -> Result<&[f32], RlError> {
        self.tensors
            .get(name)
            .map(Vec::as_slice)
            .ok_or_else(|| self.error(format!("missing tensor `{name}`")))
    }

    pub fn set(&mut self, key: &str, value: impl Into<Value>) {
        self.meta.insert(key.to_string(), value.into());
    }

    pub fn u64(&self, key: &str) -> Result<u64, RlError> {
        self.meta
            .get(key)
            .and_then(Value::as_u64)
            .ok_or_else(|| self.error(format!("metadata `{key}` is missing or not a count")))
    }

    pub fn f64(&self, key: &str) -> Result<f64, RlError> {
        match self.meta.get(key) {
            Some(Value::Null) => Some(f64::NAN),
            Some(v) => v.as_f64(),
            None => None,
        }
        .ok_or_else(|| self.error(format!("metadata `{key}` is missing or not a number")))
    }

    pub fn f64s(&self, key: &str) -> Result<Vec<f64>, RlError> {
        let bad = || self.error(format!("metadata `{key}` is missing or not a list of numbers"));
        let list = self.meta.get(key).and_then(Value::as_array).ok_or_else(bad)?;
        list.iter()
            .map(|v| if v.is_null() { Some(f64::NAN) } else { v.as_f64() })
            .collect::<Option<Vec<f64>>>()
            .ok_or_else(bad)
    }

    pub fn str(&self, key: &str) -> Result<&str, RlError> {
        self.meta
            .get(key)
            .and_then(Value::as_str)
            .ok_or_else(|| self.error(format!("metadata `{key}` is missing or not text")))
    }

    /// A network's parameters under `prefix.` (its shape comes from the configuration).
    pub fn put_network(&mut self, prefix: &str, net: &Network) {
        for (i, l) in net.layers().iter().enumerate() {
            self.put(&format!("{prefix}.layers.{i}.weight"), &l.weight);
            self.put(&format!("{prefix}.layers.{i}.bias"), &l.bias);
        }
    }

    pub fn get_network(&self, prefix: &str, net: &mut Network) -> Result<(), RlError> {
        for (i, (w, b)) in net.layers_mut().enumerate() {
            w.copy_from_slice(self.get(&format!("{prefix}.layers.{i}.weight"), w.len())?);
            b.copy_from_slice(self.get(&format!("{prefix}.layers.{i}.bias"), b.len())?);
        }
        Ok(())
    }

    pub fn put_adam(&mut self, prefix: &str, adam: &Adam) {
        let (steps, m, v) = adam.state();
        self.put(&format!("{prefix}.m"), m);
        self.put(&format!("{prefix}.v"), v);
        self.set(&format!("{prefix}.steps"), steps);
    }

    pub fn get_adam(&self, prefix: &str, adam: &mut Adam) -> Result<(), RlError> {
        let n = adam.state().1.len();
        let m = self.get(&format!("{prefix}.m"), n)?;
        let v = self.get(&format!("{prefix}.v"), n)?;
        let steps = self.u64(&format!("{prefix}.steps"))?;
        adam.restore_state(steps as u32, m, v)?;
        Ok(())
    }

    /// Writes the checkpoint atomically.
    pub fn save(&self, path: &Path) -> Result<(), RlError> {
        let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = self
            .tensors
            .iter()
            .map(|(name, v)| {
                (name.clone(), vec![v.len()], v.iter().flat_map(|x| x.to_le_bytes()).collect())
            })
            .collect();
        let views = bytes.iter().map(|(name, shape, data)| {
            let view = safetensors::tensor::TensorView::new(Dtype::F32, shape.clone(), data)
                .expect("shape and byte count agree by construction");
            (name.clone(), view)
        });
        let json = Value::Object(self.meta.clone()).to_string();
        let sum = checksum(&json, bytes.iter().map(|(n, _, d)| (n.as_str(), d.as_slice())));
        let info =
            HashMap::from([(METADATA_KEY.to_string(), json), (CHECKSUM_KEY.to_string(), sum)]);
        let file = safetensors::serialize(views, Some(info)).map_err(|e| RlError::Format {
            path: path.to_path_buf(),
            message: format!("cannot serialise the checkpoint: {e}"),
        })?;
        vigil_nn::write_atomic(path, &file)?;
        Ok(())
    }

    pub fn load(path: &Path) -> Result<Checkpoint, RlError> {
        // A checkpoint is a regular file the run wrote; its own length is the limit.
        let length = match std::fs::metadata(path) {
            Ok(m) if m.is_file() => m.len(),
            Ok(_) => {
                return Err(RlError::Format {
                    path: path.to_path_buf(),
                    message: "is not a regular file".into(),
                })
            }
            Err(source) => return Err(RlError::Io { path: path.to_path_buf(), source }),
        };
        let bytes = vigil_nn::read_limited(path, length)
            .map_err(|source| RlError::Io { path: path.to_path_buf(), source })?;
        let format = |message: String| RlError::Format { path: path.to_path_buf(), message };
        let file = SafeTensors::deserialize(&bytes)
            .map_err(|e| format(format!("not a valid safetensors file: {e}")))?;
        let (_, raw) = SafeTensors::read_metadata(&bytes)
            .map_err(|e| format(format!("not a valid safetensors file: {e}")))?;
        let json = raw.metadata().as_ref().and_then(|m| m.get(METADATA_KEY)).ok_or_else(|| {
            format(format!("no `{METADATA_KEY}` metadata: not a vigil checkpoint"))
        })?;
        let stored = raw.metadata().as_ref().and_then(|m| m.get(CHECKSUM_KEY));
        let mut named: Vec<(String, safetensors::tensor::TensorView<'_>)> = file.tensors();
        named.sort_by(|a, b| a.0.cmp(&b.0));
        let computed = checksum(json, named.iter().map(|(n, t)| (n.as_str(), t.data())));
        if stored != Some(&computed) {
            return Err(format(format!(
                "its checksum does not match its contents (stored {}, computed {computed}): the \
                 file was changed or damaged after it was written",
                stored.map_or("none", String::as_str)
            )));
        }
        let meta = match serde_json::from_str(json) {
            Ok(Value::Object(map)) => map,
            _ => return Err(format(format!("metadata `{METADATA_KEY}` is not a JSON object"))),
        };
        let mut tensors = BTreeMap::new();
        for (name, t) in file.tensors() {
            if t.dtype() != Dtype::F32 {
                return Err(format(format!("tensor `{name}` is not F32")));
            }
            let values = t
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            tensors.insert(name, values);
        }
        Ok(Checkpoint { tensors, meta, origin: path.to_path_buf() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_nn::{Activation, Init};

    #[test]
    fn round_trips_networks_optimisers_and_metadata() {
        let net =
            Network::random(&[3, 4, 2], Activation::Relu, Activation::Identity, Init::Xavier, 1);
        let mut adam = Adam::new(&net, 1e-3);
        let mut grads = vigil_nn::Gradients::zeros_like(&net);
        grads.layers[0].0[0] = 1.0;
        let mut trained = net.clone();
        adam.step(&mut trained, &grads);
        let mut ck = Checkpoint::default();
        ck.put_network("actor", &trained);
        ck.put_adam("actor.adam", &adam);
        ck.set("iteration", 7u64);
        ck.set("lambda", 0.25);
        ck.set("nan", f64::NAN);
        let dir = std::env::temp_dir().join(format!("vigil-ck-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("c.safetensors");
        ck.save(&path).unwrap();
        let back = Checkpoint::load(&path).unwrap();
        let mut restored = net.clone();
        back.get_network("actor", &mut restored).unwrap();
        assert_eq!(restored, trained);
        let mut adam2 = Adam::new(&net, 1e-3);
        back.get_adam("actor.adam", &mut adam2).unwrap();
        assert_eq!(adam2.state(), adam.state());
        assert_eq!(back.u64("iteration").unwrap(), 7);
        assert_eq!(back.f64("lambda").unwrap(), 0.25);
        assert!(back.f64("nan").unwrap().is_nan());
        // Every finite f64 comes back with its bits (shortest round-trip text, parsed exactly).
        let mut bits = 0x9E37_79B9_7F4A_7C15u64;
        let values: Vec<f64> = std::iter::repeat_with(|| {
            bits = bits.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            f64::from_bits(bits)
        })
        .filter(|v| v.is_finite())
        .take(20_000)
        .chain([f64::MIN_POSITIVE, 5e-324, f64::MAX, -0.0, 0.1 + 0.2])
        .collect();
        let mut many = Checkpoint::default();
        many.set("values", values.clone());
        many.save(&path).unwrap();
        let got = Checkpoint::load(&path).unwrap().f64s("values").unwrap();
        assert!(values.iter().zip(&got).all(|(a, b)| a.to_bits() == b.to_bits()));
        let e = back.get("actor.layers.0.weight", 5).unwrap_err().to_string();
        assert!(e.contains("expected 5"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
