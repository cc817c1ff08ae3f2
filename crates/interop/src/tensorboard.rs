//! TensorBoard event files: what `tensorboard --logdir` reads.
//!
//! A file is a sequence of records, each `u64` length (little-endian), the masked CRC-32C of
//! those 8 bytes, the data, and the masked CRC-32C of the data; the data is a serialized
//! `tensorflow.Event` (`wall_time` = 1, `step` = 2, `file_version` = 3, `summary` = 5), whose
//! `Summary` holds `Value`s (`tag` = 1, `simple_value` = 2). The first record names the format
//! version (`brain.Event:2`). A file's name must contain `tfevents` for TensorBoard to read it.
//! Every record is flushed as it is written, so TensorBoard shows a run while it goes on.

use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::proto::Message;

/// The version TensorBoard's reader expects in the first event.
pub const FILE_VERSION: &str = "brain.Event:2";

/// The masked CRC-32C TFRecord framing uses (a CRC of data that holds CRCs is weak, so it is
/// rotated and offset).
pub fn masked_crc32c(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// One record's bytes: framing around `data`.
pub fn record(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
    out
}

/// An `Event` holding one scalar.
pub fn scalar_event(tag: &str, step: i64, value: f32, wall_time: f64) -> Vec<u8> {
    let mut value_msg = Message::new();
    value_msg.string(1, tag).float(2, value);
    let mut summary = Message::new();
    summary.message(1, &value_msg);
    let mut event = Message::new();
    event
        .double(1, wall_time)
        .int64(2, step)
        .message(5, &summary);
    event.into_bytes()
}

/// Seconds since the Unix epoch, as TensorBoard's `wall_time`.
pub fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Writes one event file.
#[derive(Debug)]
pub struct EventWriter {
    path: PathBuf,
    out: BufWriter<File>,
}

impl EventWriter {
    /// Creates a new event file in `dir` (created if needed), named
    /// `events.out.tfevents.<seconds>.<suffix>` (a file that exists is never reused: a second
    /// writer in the same second counts the suffix up), and writes the version event.
    pub fn create(dir: &Path, suffix: &str) -> io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let secs = now() as u64;
        let mut n = 0u32;
        let (path, file) = loop {
            let name = if n == 0 {
                format!("events.out.tfevents.{secs}.{suffix}")
            } else {
                format!("events.out.tfevents.{secs}.{suffix}.{n}")
            };
            let path = dir.join(name);
            match OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(file) => break (path, file),
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists && n < 1000 => n += 1,
                Err(e) => return Err(e),
            }
        };
        let mut writer = Self {
            path,
            out: BufWriter::new(file),
        };
        let mut event = Message::new();
        event.double(1, now()).string(3, FILE_VERSION);
        writer.write_event(event.bytes())?;
        Ok(writer)
    }

    /// The file written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes one scalar at `step` (and flushes it).
    pub fn scalar(&mut self, tag: &str, step: u64, value: f32) -> io::Result<()> {
        let step = i64::try_from(step).unwrap_or(i64::MAX);
        self.write_event(&scalar_event(tag, step, value, now()))
    }

    /// Writes several scalars at one `step`, flushed once.
    pub fn scalars(&mut self, step: u64, values: &[(&str, f32)]) -> io::Result<()> {
        let step = i64::try_from(step).unwrap_or(i64::MAX);
        let wall_time = now();
        for (tag, value) in values {
            self.out
                .write_all(&record(&scalar_event(tag, step, *value, wall_time)))?;
        }
        self.out.flush()
    }

    fn write_event(&mut self, data: &[u8]) -> io::Result<()> {
        self.out.write_all(&record(data))?;
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_and_its_mask_match_the_references() {
        // The CRC-32C check value (RFC 3720's polynomial): "123456789" gives 0xe3069283.
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        // TFRecord's mask, worked out by hand: 0xe3069283 rotated right by 15 is 0x2507c60d,
        // plus 0xa282ead8 (mod 2^32) is 0xc78ab0e5.
        assert_eq!(masked_crc32c(b"123456789"), 0xc78a_b0e5);
    }

    /// Reads records back as TensorBoard's reader does, checking both CRCs.
    fn read_records(bytes: &[u8]) -> Vec<&[u8]> {
        let mut out = Vec::new();
        let mut at = 0;
        while at < bytes.len() {
            let len_bytes = &bytes[at..at + 8];
            let len = u64::from_le_bytes(len_bytes.try_into().expect("8 bytes")) as usize;
            let len_crc = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().expect("4"));
            assert_eq!(len_crc, masked_crc32c(len_bytes));
            let data = &bytes[at + 12..at + 12 + len];
            let crc = u32::from_le_bytes(
                bytes[at + 12 + len..at + 16 + len]
                    .try_into()
                    .expect("4 bytes"),
            );
            assert_eq!(crc, masked_crc32c(data));
            out.push(data);
            at += 16 + len;
        }
        out
    }

    #[test]
    fn a_file_is_the_version_event_then_scalars_each_whole_on_disk() {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut w = EventWriter::create(dir.path(), "test").expect("create");
        let second = EventWriter::create(dir.path(), "test").expect("a second file");
        assert_ne!(w.path(), second.path(), "never the same file");
        w.scalar("episode/return", 42, 17.5).expect("write");
        w.scalars(43, &[("a", 1.0), ("b", 2.0)]).expect("write");
        let name = w
            .path()
            .file_name()
            .expect("name")
            .to_string_lossy()
            .into_owned();
        assert!(name.starts_with("events.out.tfevents."), "{name}");
        // Read while the writer is still open: everything written is there.
        let bytes = std::fs::read(w.path()).expect("read");
        let records = read_records(&bytes);
        assert_eq!(records.len(), 4);
        assert!(
            records[0]
                .windows(FILE_VERSION.len())
                .any(|w| w == FILE_VERSION.as_bytes())
        );
        let expected = scalar_event("episode/return", 42, 17.5, 0.0);
        // Everything after the wall time (key byte + 8 bytes) is the same event.
        assert_eq!(records[1][9..], expected[9..]);
        assert_eq!(records[1][0], 0x09, "wall_time, a double, first");
    }
}
