//! Any bytes as `checkpoint.bin` and `snapshot.bin`, raw and framed
//! ([`properties::checkpoint_bytes`]).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    properties::checkpoint_bytes(data);
});
