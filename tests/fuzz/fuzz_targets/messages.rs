//! Any bytes as an IPC message of each kind (a kind byte, a header, then records: a rollout's
//! and a replay answer's are 32-bit words), through the
//! receiving channel's check and, when it passes, through what the receiving role does with it
//! ([`properties::receive`]). No panic, whatever the bytes.
#![no_main]

use ipc::control::ControlHeader;
use ipc::episodes::{EpisodeEntry, EpisodesHeader};
use ipc::gradients::GradientHeader;
use ipc::params::ParamsHeader;
use ipc::replay::{PrioritiesHeader, PriorityRecord, SampleRequest, SampleResponseHeader};
use ipc::rollouts::RolloutHeader;
use libfuzzer_sys::fuzz_target;
use properties::Message;

/// Reads `T` from the front of `bytes` (zero-filled when short) and returns the rest.
///
/// Only for the plain `#[repr(C)]` message types above: integers and floats, for which every bit
/// pattern is a value.
fn take<T: Copy + Default>(bytes: &[u8]) -> (T, &[u8]) {
    let n = size_of::<T>();
    let mut buf = vec![0u8; n];
    let k = n.min(bytes.len());
    buf[..k].copy_from_slice(&bytes[..k]);
    // SAFETY: `buf` holds `size_of::<T>()` initialised bytes; `T` is one of this file's POD
    // message types (every bit pattern valid); the read is unaligned-safe.
    let value = unsafe { std::ptr::read_unaligned(buf.as_ptr().cast::<T>()) };
    (value, &bytes[k..])
}

/// As many `T` as `bytes` holds whole.
fn records<T: Copy + Default>(bytes: &[u8]) -> Vec<T> {
    bytes
        .chunks_exact(size_of::<T>())
        .map(|c| take::<T>(c).0)
        .collect()
}

/// A header, then records.
fn message<H: Copy + Default, R: Copy + Default>(bytes: &[u8]) -> (H, Vec<R>) {
    let (h, body) = take::<H>(bytes);
    (h, records::<R>(body))
}

fuzz_target!(|data: &[u8]| {
    let Some((&kind, rest)) = data.split_first() else {
        return;
    };
    let message = match kind % 8 {
        0 => {
            let (h, r) = message::<RolloutHeader, u32>(rest);
            Message::Rollout(h, r)
        }
        1 => {
            let (h, r) = message::<EpisodesHeader, EpisodeEntry>(rest);
            Message::Episodes(h, r)
        }
        2 => {
            let (h, r) = message::<GradientHeader, f32>(rest);
            Message::Gradient(h, r)
        }
        3 => {
            let (h, r) = message::<ParamsHeader, f32>(rest);
            Message::Params(h, r)
        }
        4 => Message::Request(take::<SampleRequest>(rest).0),
        5 => {
            let (h, r) = message::<SampleResponseHeader, u32>(rest);
            Message::Answer(h, r)
        }
        6 => {
            let (h, r) = message::<PrioritiesHeader, PriorityRecord>(rest);
            Message::Priorities(h, r)
        }
        _ => {
            let (h, r) = message::<ControlHeader, u64>(rest);
            Message::Control(h, r)
        }
    };
    properties::receive(&message);
});
