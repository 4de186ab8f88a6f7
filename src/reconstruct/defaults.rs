//! The models that ship with printmesh (trained by `models/train.sh` from the configs in
//! `models/`, see models/README.md). Natively they are embedded in the binary (about 1.9 MB
//! each, f32), so that reconstruction works out of the box. The wasm build embeds none: the
//! page fetches them (`www/models/NAME.safetensors`, f16, made by `www/build.sh`) and hands
//! them over with [`set_shipped`] before the first reconstruction that needs them.

use crate::template::Organ;

#[cfg(not(target_arch = "wasm32"))]
static HEART: &[u8] = include_bytes!("../../models/heart.safetensors");
#[cfg(not(target_arch = "wasm32"))]
static HIPPOCAMPUS: &[u8] = include_bytes!("../../models/hippocampus.safetensors");
#[cfg(not(target_arch = "wasm32"))]
static LUNGS: &[u8] = include_bytes!("../../models/lungs.safetensors");
#[cfg(not(target_arch = "wasm32"))]
static HEART_LOCALISER: &[u8] = include_bytes!("../../models/heart_localiser.safetensors");
#[cfg(not(target_arch = "wasm32"))]
static HIPPOCAMPUS_LOCALISER: &[u8] =
    include_bytes!("../../models/hippocampus_localiser.safetensors");

/// The shipped weights file of `organ`, if one ships.
#[cfg(not(target_arch = "wasm32"))]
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
#[cfg(not(target_arch = "wasm32"))]
pub fn default_localiser(organ: Organ) -> Option<&'static [u8]> {
    match organ {
        Organ::Heart => Some(HEART_LOCALISER),
        Organ::Hippocampus => Some(HIPPOCAMPUS_LOCALISER),
        Organ::Lungs => None,
    }
}

/// The names of the shipped model files `organ` needs (`models/NAME.safetensors`): its model,
/// then its localiser when one ships.
pub fn shipped_files(organ: Organ) -> &'static [&'static str] {
    match organ {
        Organ::Heart => &["heart", "heart_localiser"],
        Organ::Hippocampus => &["hippocampus", "hippocampus_localiser"],
        Organ::Lungs => &["lungs"],
    }
}

#[cfg(target_arch = "wasm32")]
mod fetched {
    use std::collections::BTreeMap;
    use std::sync::Mutex;

    /// The files handed over by the page, by name; leaked so they are `'static` like the
    /// native build's embedded ones (each is set once per wasm instance).
    pub(super) static SHIPPED: Mutex<BTreeMap<&'static str, &'static [u8]>> =
        Mutex::new(BTreeMap::new());

    pub(super) fn get(name: &str) -> Option<&'static [u8]> {
        SHIPPED.lock().ok()?.get(name).copied()
    }
}

/// Hands over the shipped model file `name` (one of [`shipped_files`]' names) in the wasm
/// build, where none is embedded. Setting a name again replaces it. Errors for an unknown
/// name; the bytes are checked when a reconstruction loads them.
#[cfg(target_arch = "wasm32")]
pub fn set_shipped(name: &str, bytes: Vec<u8>) -> Result<(), String> {
    let name: &'static str = Organ::ALL
        .iter()
        .flat_map(|o| shipped_files(*o).iter().copied())
        .find(|n| *n == name)
        .ok_or_else(|| format!("{name:?} is not a shipped model"))?;
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    fetched::SHIPPED
        .lock()
        .map_err(|e| e.to_string())?
        .insert(name, bytes);
    Ok(())
}

/// The shipped files of `organ` not handed over yet (wasm build; empty when it can run).
#[cfg(target_arch = "wasm32")]
pub fn missing_shipped(organ: Organ) -> Vec<&'static str> {
    shipped_files(organ)
        .iter()
        .copied()
        .filter(|n| fetched::get(n).is_none())
        .collect()
}

/// The shipped weights file of `organ`, once the page has handed it over ([`set_shipped`]).
#[cfg(target_arch = "wasm32")]
pub fn default_weights(organ: Organ) -> Option<&'static [u8]> {
    fetched::get(shipped_files(organ)[0])
}

/// The shipped localiser of `organ`, once handed over; see the native build's doc.
#[cfg(target_arch = "wasm32")]
pub fn default_localiser(organ: Organ) -> Option<&'static [u8]> {
    shipped_files(organ).get(1).and_then(|n| fetched::get(n))
}
