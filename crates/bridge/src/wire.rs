//! A message as it crosses: the header's bytes, then the records' bytes, exactly as iceoryx2 holds
//! them (`#[repr(C)]`, little-endian: [`crate::keys::WIRE_VERSION`] names this layout).
//!
//! Nothing is serialised: a sent message is the bytes of the shared-memory sample it was read
//! from, and a received one becomes a header and records again by copying (headers and records
//! are `Pod`, so any bytes of the right length are values), then goes through its channel's own
//! check ([`ipc::channel::Channel::validate`]) before it is published on this host.

use ipc::channel::{Channel, Rejection};

/// The bytes of a message of channel `C`.
pub fn encode<C: Channel>(header: &C::Header, records: &[C::Record]) -> Vec<u8> {
    let head = bytemuck::bytes_of(header);
    let body: &[u8] = bytemuck::cast_slice(records);
    let mut out = Vec::with_capacity(head.len() + body.len());
    out.extend_from_slice(head);
    out.extend_from_slice(body);
    out
}

/// The header of the message in `bytes`, its records copied into `records` (cleared first).
/// Bytes that are not a header and a whole number of records are a [`Rejection::Size`].
pub fn decode<C: Channel>(
    bytes: &[u8],
    records: &mut Vec<C::Record>,
) -> Result<C::Header, Rejection> {
    let head = size_of::<C::Header>();
    let width = size_of::<C::Record>();
    if bytes.len() < head || (width > 0 && !(bytes.len() - head).is_multiple_of(width)) {
        return Err(Rejection::Size);
    }
    let header: C::Header = bytemuck::pod_read_unaligned(&bytes[..head]);
    records.clear();
    if width > 0 {
        records.extend(
            bytes[head..]
                .chunks_exact(width)
                .map(bytemuck::pod_read_unaligned::<C::Record>),
        );
    }
    Ok(header)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc::rollouts::{Layout, RolloutHeader, RolloutsChannel};

    #[test]
    fn a_message_decodes_to_what_was_encoded_and_odd_lengths_are_refused() {
        let header = RolloutHeader {
            config_hash: 0x1234_5678_9abc_def0,
            params_version: 7,
            seq: 3,
            incarnation: 1,
            actor_idx: 1,
            n_envs: 2,
            n_records: 3,
            layout: Layout::TimeMajor as u32,
        };
        // Three records' words (the bridge sees words, whatever they hold).
        let records: Vec<u32> = (0..39).map(|i| 0x3f80_0000 ^ (i * 0x0101_0101)).collect();
        let bytes = encode::<RolloutsChannel>(&header, &records);
        assert_eq!(bytes.len(), size_of::<RolloutHeader>() + 39 * 4);
        let mut out = Vec::new();
        assert_eq!(decode::<RolloutsChannel>(&bytes, &mut out), Ok(header));
        assert_eq!(out, records);
        // Any offset in the buffer (Zenoh's bytes need not be aligned).
        let mut shifted = vec![0u8];
        shifted.extend_from_slice(&bytes);
        assert_eq!(
            decode::<RolloutsChannel>(&shifted[1..], &mut out),
            Ok(header)
        );
        assert_eq!(out, records);
        // A record's width is the run's, which its channel's check knows: here only bytes that
        // are no whole number of words are refused.
        for len in [
            0,
            10,
            size_of::<RolloutHeader>() - 1,
            bytes.len() - 1,
            bytes.len() + 1,
        ] {
            let mut long = bytes.clone();
            long.resize(len, 0);
            assert_eq!(
                decode::<RolloutsChannel>(&long, &mut out),
                Err(Rejection::Size),
                "{len}"
            );
        }
    }
}
