#![no_main]
//! A .zip of scan files on arbitrary input: the archive reader, then the reading of the
//! members it gives (a DICOM series, a header with its data file, or one scan).

use libfuzzer_sys::fuzz_target;
use printmesh_fuzz::{exercise, options, volume};

fuzz_target!(|data: &[u8]| {
    let opts = options(data);
    if let Ok(files) = volume::archive::unzip("fuzz.zip", data, opts.max_bytes)
        && let Ok(scan) = volume::read_volume_files("fuzz.zip", files, &opts)
    {
        exercise(&scan);
    }
});
