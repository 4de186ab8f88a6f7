#![no_main]
//! Training config from the bytes of its file, exactly as `printmesh train --config` reads it
//! ([`TrainConfig::from_bytes`]: size cap, UTF-8, JSON, validation): on any input it must
//! return an error, never panic. What it accepts must then survive what a run does with it
//! before training: written as the run's `config.json` and read back (a resume compares the
//! two), a synthetic dataset's cases listed, and its template (the organ's preset or the
//! config's own spec, the cases of the template-spec target) built or refused without a panic.
//!
//! Unlike the other targets this one links the printmesh crate itself (the config's types
//! live beside burn), so it is behind the `train` feature: build and run it with
//! `--features train` (the first build compiles burn, instrumented, once).

use libfuzzer_sys::fuzz_target;
use printmesh::dataset::Layout;
use printmesh::template::Template;
use printmesh::train::TrainConfig;

fuzz_target!(|data: &[u8]| {
    let Ok(config) = TrainConfig::from_bytes(data) else {
        return;
    };
    let json = config.to_json();
    let back = TrainConfig::from_bytes(json.as_bytes()).expect("a run's config.json reads back");
    // Floats may come back one ulp off (serde_json's parser), so the JSON of the copy read
    // back is compared with itself written once more, not with the first.
    let again = TrainConfig::from_json(&back.to_json()).expect("and again");
    assert_eq!(again.to_json(), back.to_json(), "config.json is not stable");
    // A synthetic dataset's cases are listed before training (a file layout would read
    // folders: not here).
    let dataset = config.dataset();
    if matches!(dataset.layout, Layout::Synthetic { .. }) {
        let _ = dataset.cases();
    }
    // A data-based template meshes a phantom and higher levels subdivide for seconds: build
    // only the cheap ones (the limits on levels and faces are the template target's cases).
    if config.data_template.is_none() && config.template_level <= 1 {
        let spec = config.template_spec().expect("the spec of a valid config");
        if let Ok(t) = Template::build(spec, config.template_level) {
            t.mesh.validate().expect("a built template is a valid mesh");
        }
    }
});
