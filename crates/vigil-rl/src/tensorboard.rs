//! TensorBoard event files, written by hand: the format is a few prost messages in CRC-framed
//! records, too small to justify a TensorFlow or TensorBoard-writer dependency.
//!
//! An event file is a sequence of TFRecords, each
//! `u64 length (LE) | u32 masked_crc32c(length bytes) | data | u32 masked_crc32c(data)`, where the
//! data is a serialized `tensorflow.Event`. The first record carries the file version
//! `"brain.Event:2"`; every later one a `Summary` of scalar values at one step.

use prost::Message;

/// The file version TensorBoard expects in the first record. Version 2 also tells the reader to
/// purge "orphaned" steps only on an explicit restart marker, never because steps go backwards.
pub const FILE_VERSION: &str = "brain.Event:2";

/// `tensorflow.Event` (tensorboard/compat/proto/event.proto), the fields vigil writes.
#[derive(Clone, PartialEq, prost::Message)]
struct Event {
    #[prost(double, tag = "1")]
    wall_time: f64,
    #[prost(int64, tag = "2")]
    step: i64,
    // `file_version` and `summary` are members of the oneof `what`; an optional field has the same
    // wire form, and only one of them is ever set.
    #[prost(string, optional, tag = "3")]
    file_version: Option<String>,
    #[prost(message, optional, tag = "5")]
    summary: Option<Summary>,
}

/// `tensorflow.Summary`.
#[derive(Clone, PartialEq, prost::Message)]
struct Summary {
    #[prost(message, repeated, tag = "1")]
    value: Vec<Value>,
}

/// `tensorflow.Summary.Value`, scalars only.
#[derive(Clone, PartialEq, prost::Message)]
struct Value {
    #[prost(string, tag = "1")]
    tag: String,
    // A member of the oneof `value`, so it must be written even when 0.0: a plain proto3 float
    // would be omitted at zero, and the reader would then see a value of no type and drop it.
    #[prost(float, optional, tag = "2")]
    simple_value: Option<f32>,
}

/// TFRecord's masked CRC-32C: rotating and offsetting the CRC keeps a record that contains its
/// own CRC from checksumming to a fixed pattern.
///
/// CRC-32C comes from the `crc32c` crate, which uses the SSE 4.2 / ARMv8 instruction when present
/// and builds in seconds with no system dependency.
pub fn masked_crc32c(data: &[u8]) -> u32 {
    let crc = crc32c::crc32c(data);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// The first record of an event file: the file version, at `wall_time` (Unix seconds).
pub fn file_version_record(wall_time: f64) -> Vec<u8> {
    record(&Event { wall_time, file_version: Some(FILE_VERSION.to_owned()), ..Event::default() })
}

/// One record holding one `Summary` of scalars `(tag, value)` at `step`, at `wall_time`.
pub fn scalars_record<'a>(
    wall_time: f64,
    step: i64,
    scalars: impl IntoIterator<Item = (&'a str, f32)>,
) -> Vec<u8> {
    let value = scalars
        .into_iter()
        .map(|(tag, v)| Value { tag: tag.to_owned(), simple_value: Some(v) })
        .collect();
    record(&Event { wall_time, step, summary: Some(Summary { value }), ..Event::default() })
}

fn record(event: &Event) -> Vec<u8> {
    let data = event.encode_to_vec();
    let length = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&length);
    out.extend_from_slice(&masked_crc32c(&length).to_le_bytes());
    out.extend_from_slice(&data);
    out.extend_from_slice(&masked_crc32c(&data).to_le_bytes());
    out
}

/// Checks that `bytes` is a whole number of records with correct CRCs and returns how many there
/// are. Resuming truncates an event file to a recorded size; this makes sure the size falls on a
/// record boundary of an intact file, so the records appended after it are readable.
pub(crate) fn count_records(bytes: &[u8]) -> Result<usize, String> {
    let mut rest = bytes;
    let mut count = 0;
    while !rest.is_empty() {
        let at = bytes.len() - rest.len();
        if rest.len() < 12 {
            return Err(format!("{} bytes at offset {at} are not a whole record", rest.len()));
        }
        let (length, crc) = (&rest[..8], u32::from_le_bytes(rest[8..12].try_into().unwrap()));
        if masked_crc32c(length) != crc {
            return Err(format!("the record at offset {at} fails its length CRC check"));
        }
        let length = u64::from_le_bytes(length.try_into().unwrap());
        let data_end = usize::try_from(length)
            .ok()
            .and_then(|n| n.checked_add(12))
            .filter(|&end| end <= rest.len() - 4)
            .ok_or_else(|| format!("the record at offset {at} runs past the recorded size"))?;
        let crc = u32::from_le_bytes(rest[data_end..data_end + 4].try_into().unwrap());
        if masked_crc32c(&rest[12..data_end]) != crc {
            return Err(format!("the record at offset {at} fails its data CRC check"));
        }
        rest = &rest[data_end + 4..];
        count += 1;
    }
    Ok(count)
}
