//! The framing of fulcrum's binary files (`snapshot.bin`, `checkpoint.bin`): the one place that
//! knows the encoding.
//!
//! ```text
//! magic (8 bytes) | format version (u32 LE) | body length (u64 LE) | FNV-1a 64 of body (u64 LE) | body
//! ```
//!
//! The body is bincode 2 (serde, standard config) of the file's struct. The length and checksum
//! make a truncated or bit-flipped file an error before any decoding, and the decoder runs with a
//! byte limit, so even a file crafted with a valid checksum cannot make it allocate more than the
//! file holds. Swapping bincode out is a change to this file.

use anyhow::{Context, bail};
use serde::Serialize;
use serde::de::DeserializeOwned;

/// Bytes before the body.
const HEADER_LEN: usize = 8 + 4 + 8 + 8;

/// The most any body may claim (a checkpoint of the largest network is a few MB).
const MAX_BODY: usize = 1 << 28;

fn bincode_config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_BODY>()
}

/// FNV-1a, 64 bit: enough to tell a damaged file from a good one (not a defence against an
/// attacker, who can recompute it), and a name stable across builds and platforms, which `std`'s
/// hasher does not promise (a sweep point's long label, a venv's pins).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    use std::hash::Hasher as _;
    let mut hasher = fnv::FnvHasher::default();
    hasher.write(bytes);
    hasher.finish()
}

/// Encodes `value` behind `magic` and `version`.
pub fn encode(magic: &[u8; 8], version: u32, value: &impl Serialize) -> anyhow::Result<Vec<u8>> {
    let body =
        bincode::serde::encode_to_vec(value, bincode_config()).context("encoding the file")?;
    Ok(frame(magic, version, &body))
}

/// `body` behind `magic`, `version`, its length and checksum (what [`encode`] writes; the fuzz
/// target frames arbitrary bodies with it to reach the decoder).
pub fn frame(magic: &[u8; 8], version: u32, body: &[u8]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(HEADER_LEN + body.len());
    bytes.extend_from_slice(magic);
    bytes.extend_from_slice(&version.to_le_bytes());
    bytes.extend_from_slice(&(body.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&fnv1a(body).to_le_bytes());
    bytes.extend_from_slice(body);
    bytes
}

/// The format version in the header of a file with `magic` (`None`: not such a file, or too
/// short to say), for a reader of more than one version.
pub fn format_version(bytes: &[u8], magic: &[u8; 8]) -> Option<u32> {
    let version = bytes.strip_prefix(magic)?.get(..4)?;
    Some(u32::from_le_bytes([
        version[0], version[1], version[2], version[3],
    ]))
}

/// Decodes a file written by [`encode`] with the same `magic` and `version`; `what` names the
/// kind of file in errors ("snapshot", "checkpoint").
pub fn decode<T: DeserializeOwned>(
    bytes: &[u8],
    magic: &[u8; 8],
    version: u32,
    what: &str,
) -> anyhow::Result<T> {
    if bytes.len() < 8 || &bytes[..8] != magic {
        bail!("not a fulcrum {what} (wrong magic bytes)");
    }
    if bytes.len() < HEADER_LEN {
        bail!(
            "truncated {what}: {} bytes, shorter than its header",
            bytes.len()
        );
    }
    let field = |at: usize| -> [u8; 8] {
        let mut b = [0u8; 8];
        b.copy_from_slice(&bytes[at..at + 8]);
        b
    };
    // The magic and a whole header are there (checked above), so the version is.
    let found = format_version(bytes, magic).unwrap_or_default();
    if found != version {
        bail!("{what} format version {found}, this build reads version {version}");
    }
    let body = &bytes[HEADER_LEN..];
    let claimed = u64::from_le_bytes(field(12));
    if claimed != body.len() as u64 {
        bail!(
            "truncated or corrupt {what}: its header announces {claimed} bytes of body, the file has {}",
            body.len()
        );
    }
    if fnv1a(body) != u64::from_le_bytes(field(20)) {
        bail!("corrupt {what}: the checksum of its body does not match");
    }
    let (value, used): (T, usize) = bincode::serde::decode_from_slice(body, bincode_config())
        .with_context(|| format!("corrupt {what}: its body does not decode"))?;
    if used != body.len() {
        bail!(
            "corrupt {what}: {} bytes left after its body",
            body.len() - used
        );
    }
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, Serialize, serde::Deserialize)]
    struct Sample {
        n: u64,
        values: Vec<f32>,
    }

    const MAGIC: &[u8; 8] = b"FULCRUMT";

    fn message(bytes: &[u8]) -> String {
        format!(
            "{:#}",
            decode::<Sample>(bytes, MAGIC, 3, "test file").expect_err("must be refused")
        )
    }

    #[test]
    fn the_checksum_is_fnv1a_64() {
        // The published FNV-1a 64-bit test vectors (the offset basis for no input).
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn round_trip_and_every_kind_of_damage_is_named() {
        let sample = Sample {
            n: 7,
            values: vec![1.0, -2.5, 3.25],
        };
        let good = encode(MAGIC, 3, &sample).expect("encode");
        assert_eq!(
            decode::<Sample>(&good, MAGIC, 3, "test file").expect("decode"),
            sample
        );
        assert!(message(b"FULCRUMX....").contains("wrong magic"));
        assert!(message(&good[..10]).contains("shorter than its header"));
        assert!(message(&good[..good.len() - 1]).contains("announces"));
        assert!(message(&[&good[..], b"x"].concat()).contains("announces"));
        let other_version = encode(MAGIC, 4, &sample).expect("encode");
        assert!(message(&other_version).contains("version 4"));
        let mut flipped = good.clone();
        *flipped.last_mut().expect("non-empty") ^= 0x10;
        assert!(message(&flipped).contains("checksum"));
    }

    #[test]
    fn a_crafted_length_with_a_valid_checksum_does_not_allocate_it() {
        // A body that claims 2^40 floats, framed with a correct length and checksum.
        let mut body = Vec::new();
        body.push(7u8);
        body.extend_from_slice(&[253]); // varint marker of a u64 length
        body.extend_from_slice(&(1u64 << 40).to_le_bytes());
        let mut bytes = MAGIC.to_vec();
        bytes.extend_from_slice(&3u32.to_le_bytes());
        bytes.extend_from_slice(&(body.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&fnv1a(&body).to_le_bytes());
        bytes.extend_from_slice(&body);
        assert!(message(&bytes).contains("does not decode"));
    }
}
