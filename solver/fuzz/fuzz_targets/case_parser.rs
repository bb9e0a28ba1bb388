//! The case-file parser, validator and model builder on arbitrary text: Ok or a clean error.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let path = std::path::Path::new("/fuzz/case.toml");
        for scene in [None, Some("compression")] {
            if let Err(e) = tled::case::load_str(text, path, scene) {
                assert!(!e.diagnostics.is_empty());
            }
        }
    }
});
