//! The models that ship with printmesh (trained by `models/train.sh` from the configs in
//! `models/`, see models/README.md), embedded in the binary so that reconstruction works out
//! of the box. Each is about 1.9 MB (f32).

use crate::template::Organ;

static HEART: &[u8] = include_bytes!("../../models/heart.safetensors");
static HIPPOCAMPUS: &[u8] = include_bytes!("../../models/hippocampus.safetensors");
static LUNGS: &[u8] = include_bytes!("../../models/lungs.safetensors");
static HEART_LOCALISER: &[u8] = include_bytes!("../../models/heart_localiser.safetensors");

/// The shipped weights file of `organ`, if one ships.
pub fn default_weights(organ: Organ) -> Option<&'static [u8]> {
    Some(match organ {
        Organ::Heart => HEART,
        Organ::Hippocampus => HIPPOCAMPUS,
        Organ::Lungs => LUNGS,
    })
}

/// The shipped localiser of `organ`, if one ships: a model trained on whole fields of view
/// that finds the organ's box for the first pass of [`default_weights`]' model, which was
/// trained on the organ's box only (`crate::reconstruct::Model::localiser`).
pub fn default_localiser(organ: Organ) -> Option<&'static [u8]> {
    match organ {
        Organ::Heart => Some(HEART_LOCALISER),
        Organ::Hippocampus | Organ::Lungs => None,
    }
}
