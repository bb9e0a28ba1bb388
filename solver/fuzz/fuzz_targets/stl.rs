//! The STL reader (ASCII and binary) on arbitrary bytes: a surface or a clean error.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(e) = tled::mesh::stl::parse_stl(data, std::path::Path::new("/fuzz/skull.stl")) {
        assert!(!e.diagnostics.is_empty());
    }
});
