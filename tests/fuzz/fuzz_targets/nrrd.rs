#![no_main]
//! NRRD bytes reader on arbitrary input: attached raw / gzip data, and detached headers whose
//! `data file` is served the input itself (so the data paths of both get fuzzed), checking
//! that names leaving the header's folder are refused before reaching the callback.

use libfuzzer_sys::fuzz_target;
use printmesh_fuzz::{exercise, options, served, volume::nrrd::read_nrrd_with};

fuzz_target!(|data: &[u8]| {
    if let Ok(scan) = read_nrrd_with(data, &options(data), &mut served(data)) {
        exercise(&scan);
    }
});
