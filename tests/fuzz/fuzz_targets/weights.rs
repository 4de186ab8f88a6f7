#![no_main]
//! The weights-file container parser (`src/weights/container.rs`) on arbitrary input: it
//! must never panic, and whatever it accepts must write back to a file that parses to the
//! same tensors and metadata. The container and its error type are compiled here directly
//! (no burn), see Cargo.toml.

use libfuzzer_sys::fuzz_target;

// At the crate root, so `super::error` in container.rs resolves as it does in printmesh.
#[allow(dead_code)]
#[path = "../../../src/weights/container.rs"]
mod container;
#[allow(dead_code)]
#[path = "../../../src/weights/error.rs"]
mod error;
// The caps container.rs reads (`crate::limits`).
#[allow(dead_code)]
#[path = "../../../src/limits.rs"]
mod limits;

use container::{Dtype, parse, write};

fuzz_target!(|data: &[u8]| {
    let Ok(file) = parse(data) else {
        return;
    };
    let tensors = file.to_tensor_map();
    let bytes = write(&tensors, &file.metadata, Dtype::F32).expect("an accepted file writes back");
    let back = parse(&bytes).expect("a written file parses");
    assert_eq!(back.metadata, file.metadata);
    let again = back.to_tensor_map();
    assert_eq!(again.len(), tensors.len());
    for ((n1, a), (n2, b)) in tensors.iter().zip(&again) {
        assert_eq!(n1, n2);
        assert_eq!(a.shape, b.shape);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.values), bits(&b.values), "{n1}");
    }
});
