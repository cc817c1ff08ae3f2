//! Any bytes as `checkpoint.bin` and `snapshot.bin` — raw, and framed with a valid header and
//! checksum so that the bincode body and the checks behind it are reached: an error, never a
//! panic or an allocation beyond the input.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use roles::{binfile, checkpoint, snapshot};

/// The main job's config (`fulcrum train` with its defaults: a seed checkpoint of it passes the
/// config check) and an A2C one.
fn configs() -> &'static [rl::Config] {
    static CONFIGS: OnceLock<Vec<rl::Config>> = OnceLock::new();
    CONFIGS.get_or_init(|| {
        [rl::Algo::Ddqn, rl::Algo::A2c]
            .into_iter()
            .map(|algo| {
                let overrides = roles::config_file::Overrides {
                    algo: Some(algo),
                    default_actors: Some(2),
                    ..Default::default()
                };
                roles::config_file::resolve(None, &overrides).expect("a preset resolves")
            })
            .collect()
    })
}

fuzz_target!(|data: &[u8]| {
    let framed_checkpoint = binfile::frame(checkpoint::MAGIC, checkpoint::FORMAT_VERSION, data);
    for config in configs() {
        let _ = checkpoint::decode_for(data, config);
        let _ = checkpoint::decode_for(&framed_checkpoint, config);
    }
    let _ = snapshot::decode(data);
    let _ = snapshot::decode(&binfile::frame(
        snapshot::MAGIC,
        snapshot::FORMAT_VERSION,
        data,
    ));
});
