#![no_main]
//! NIfTI-1/2 bytes reader (raw and gzip) on arbitrary input.

use libfuzzer_sys::fuzz_target;
use printmesh_fuzz::{exercise, options, volume::read_nifti};

fuzz_target!(|data: &[u8]| {
    if let Ok(scan) = read_nifti(data, &options(data)) {
        exercise(&scan);
    }
});
