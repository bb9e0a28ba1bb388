//! The msh reader on arbitrary bytes (ASCII or binary MSH): a mesh or a clean error, never a
//! panic or a hang.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(e) = tled::mesh::msh::parse_msh(data, std::path::Path::new("/fuzz/mesh.msh")) {
        assert!(!e.diagnostics.is_empty());
    }
});
