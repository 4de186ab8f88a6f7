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
