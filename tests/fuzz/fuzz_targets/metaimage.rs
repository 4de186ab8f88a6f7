#![no_main]
//! MetaImage bytes reader on arbitrary input; an .mhd's data file is served from the input
//! itself so the sidecar path (HeaderSize, raw and zlib) is fuzzed as well.

use libfuzzer_sys::fuzz_target;
use printmesh_fuzz::{exercise, options, volume::metaimage::read_metaimage_with};

fuzz_target!(|data: &[u8]| {
    let mut sidecar = |_: &str| Ok(Some(data.to_vec()));
    if let Ok(scan) = read_metaimage_with(data, &options(data), &mut sidecar) {
        exercise(&scan);
    }
});
