//! The models that ship with printmesh (trained by `models/train.sh` from the configs in
//! `models/`, see models/README.md), embedded in the binary so that reconstruction works out
//! of the box. Each is about 1.9 MB (f32).

use crate::template::Organ;

static HEART: &[u8] = include_bytes!("../../models/heart.safetensors");
static HIPPOCAMPUS: &[u8] = include_bytes!("../../models/hippocampus.safetensors");
static LUNGS: &[u8] = include_bytes!("../../models/lungs.safetensors");

/// The shipped weights file of `organ`, if one ships.
pub fn default_weights(organ: Organ) -> Option<&'static [u8]> {
    Some(match organ {
        Organ::Heart => HEART,
        Organ::Hippocampus => HIPPOCAMPUS,
        Organ::Lungs => LUNGS,
    })
}

/// The bytes of the weights file at `path`, or of the shipped model of `organ` without one,
/// with a description of where they came from (for messages).
#[cfg(not(target_arch = "wasm32"))]
pub fn weights_or_default(
    path: Option<&std::path::Path>,
    organ: Organ,
) -> Result<(std::borrow::Cow<'static, [u8]>, String), String> {
    match path {
        Some(path) => std::fs::read(path)
            .map(|b| (b.into(), path.display().to_string()))
            .map_err(|e| format!("cannot read {}: {e}", path.display())),
        None => default_weights(organ)
            .map(|b| (b.into(), format!("shipped {} model", organ.name())))
            .ok_or_else(|| {
                format!(
                    "no shipped {} model in this build: give a weights file",
                    organ.name()
                )
            }),
    }
}
