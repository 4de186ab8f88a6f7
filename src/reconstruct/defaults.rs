//! The models that ship with printmesh (trained by `models/train.sh` from the configs in
//! `models/`), embedded in the binary so that reconstruction works out of the box.

use crate::template::Organ;

/// The shipped weights file of `organ`, if one ships.
pub fn default_weights(organ: Organ) -> Option<&'static [u8]> {
    match organ {
        Organ::Heart | Organ::Hippocampus | Organ::Lungs => None,
    }
}
