#![no_main]
//! NRRD bytes reader (attached raw / gzip data) on arbitrary input.

use libfuzzer_sys::fuzz_target;
use printmesh_fuzz::{exercise, options, volume::nrrd::read_nrrd};

fuzz_target!(|data: &[u8]| {
    if let Ok(scan) = read_nrrd(data, &options(data)) {
        exercise(&scan);
    }
});
