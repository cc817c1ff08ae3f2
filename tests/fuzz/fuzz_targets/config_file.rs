//! Any text as a complete `config.toml` and as a `--config` file over a preset
//! ([`properties::config_text`]).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        properties::config_text(text);
    }
});
