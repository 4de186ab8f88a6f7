#![no_main]
//! MetaImage bytes reader on arbitrary input; an .mhd's data file is served from the input
//! itself so the sidecar path (HeaderSize, raw and zlib) is fuzzed as well, checking that
//! names leaving the header's folder are refused before reaching the callback.

use libfuzzer_sys::fuzz_target;
use printmesh_fuzz::{exercise, options, served, volume::metaimage::read_metaimage_with};

fuzz_target!(|data: &[u8]| {
    if let Ok(scan) = read_metaimage_with(data, &options(data), &mut served(data)) {
        exercise(&scan);
    }
});
