//! The vtu reader on arbitrary bytes (XML with raw appended or compressed data): a mesh or a
//! clean error, never a panic or a hang.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(e) = tled::mesh::vtu::parse_vtu(data, std::path::Path::new("/fuzz/mesh.vtu")) {
        assert!(!e.diagnostics.is_empty());
    }
});
