//! Any text as a complete `config.toml` (what `--resume` and the roles read) and as a `--config`
//! file over a preset: an error or a valid config, never a panic, and a config that parses
//! round-trips through its own TOML.
#![no_main]

use libfuzzer_sys::fuzz_target;
use roles::config_file::{self, Overrides};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(config) = config_file::parse_complete(text) {
        let again = config_file::to_toml(&config).expect("a valid config serialises");
        let back = config_file::parse_complete(&again).expect("its TOML parses");
        assert_eq!(back.config_hash(), config.config_hash());
    }
    let _ = config_file::resolve_text(text, &Overrides::default());
});
