//! The browser build's JavaScript API (wasm-bindgen); www/API.md documents it for the page.
//! The same module runs twice: in the page's compute worker (www/worker.js: engine, reading
//! scans, reconstruction, exports) and on the page itself (slices, region, viewer).
//!
//! - [`engine`]: the compute device: burn's WebGPU backend on a real GPU, or its CPU backend
//!   where the browser has no WebGPU adapter or only a software rasteriser.
//! - [`input`]: volumes from dropped files or built-in phantoms.
//! - [`scan_view`]: a scan's slices before reconstruction and the region drawn on them.
//! - [`session`]: a reconstruction and what the page reads from it (statistics, stages,
//!   slices).
//! - [`transfer`]: scans and reconstructions as objects of typed arrays, between the worker
//!   and the page.
//! - [`export`]: the mesh and segmentation files.
//! - [`viewer`]: the wgpu renderer of the labelled mesh, WGSL from shaders/.
//!
//! Every error reaches JS as an `Error` whose `name` is one of [`ErrorKind`]'s names.

pub mod engine;
pub mod export;
pub mod input;
pub mod scan_view;
pub mod session;
pub mod transfer;
pub mod viewer;

use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;

/// Largest scan file the page reads (bytes); the decoded volume has its own limit below:
/// [`crate::limits::MAX_WEB_FILE_BYTES`].
pub const MAX_FILE_BYTES: u64 = crate::limits::MAX_WEB_FILE_BYTES.max;
/// Largest decoded volume (f32 bytes plus the stored voxels), within wasm32's 4 GiB:
/// [`crate::limits::MAX_WEB_VOLUME_BYTES`].
pub const MAX_VOLUME_BYTES: u64 = crate::limits::MAX_WEB_VOLUME_BYTES.max;

/// What went wrong, as the page tells it (`err.name`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorKind {
    /// The scan file cannot be read.
    Volume,
    /// A file or a model beyond what the page (or the device) handles.
    InputTooLarge,
    /// The weights file is unusable or for another organ.
    Weights,
    /// The pipeline failed on this scan (nothing found, non-finite values, ...).
    Reconstruct,
    /// The compute device failed (WebGPU device lost, out of memory).
    Backend,
    /// The mesh viewer could not draw.
    Viewer,
    /// An export could not be written.
    Export,
    /// A call from the page with an invalid argument.
    Argument,
}

impl ErrorKind {
    /// The JS `Error.name` of this kind.
    pub fn name(self) -> &'static str {
        match self {
            Self::Volume => "VolumeError",
            Self::InputTooLarge => "InputTooLarge",
            Self::Weights => "WeightsError",
            Self::Reconstruct => "ReconstructError",
            Self::Backend => "BackendError",
            Self::Viewer => "ViewerError",
            Self::Export => "ExportError",
            Self::Argument => "ArgumentError",
        }
    }
}

/// A JS `Error` with `name` = the kind and a readable message.
pub fn js_error(kind: ErrorKind, message: impl std::fmt::Display) -> JsValue {
    let e = js_sys::Error::new(&message.to_string());
    e.set_name(kind.name());
    e.into()
}

unsafe extern "C" {
    /// The static constructors, synthesised by the linker (burn's kernels register themselves
    /// with `inventory` constructors).
    fn __wasm_call_ctors();
}

/// Runs when the module loads: the static constructors, once; panics reach the console with
/// their message.
#[wasm_bindgen(start)]
pub fn start() {
    // Called here, the constructors run once per instance. Without a call the linker takes the
    // module for a command and runs them again at the start of every export, which made each
    // call from JS cost about 0.5 ms (and each JS value passed into Rust as much again).
    // SAFETY: the linker's constructors, run before anything of this module is used.
    unsafe { __wasm_call_ctors() };
    console_error_panic_hook::set_once();
}

/// The crate version the bundle was built from.
#[wasm_bindgen]
pub fn version() -> String {
    env!("CARGO_PKG_VERSION").to_string()
}

/// The organs with a shipped model and a phantom.
#[wasm_bindgen]
pub fn organs() -> Vec<String> {
    crate::template::Organ::ALL
        .iter()
        .map(|o| o.name().to_string())
        .collect()
}

/// The organs whose template is one of a left-right pair (the hippocampus), for which
/// [`crate::web::session::reconstruct`] takes a side.
#[wasm_bindgen]
pub fn paired_organs() -> Vec<String> {
    crate::template::Organ::ALL
        .iter()
        .filter(|o| o.one_of_a_pair())
        .map(|o| o.name().to_string())
        .collect()
}

/// The shipped model files `organ` needs (`["heart", "heart_localiser"]`, ...): the page
/// fetches each from `www/models/NAME.safetensors` and hands it over with
/// [`set_shipped_model`] before reconstructing with the shipped model (the wasm build embeds
/// none).
#[wasm_bindgen]
pub fn shipped_model_files(organ: &str) -> Result<Vec<String>, JsValue> {
    let organ: crate::template::Organ = organ
        .parse()
        .map_err(|e: crate::template::UnknownOrgan| js_error(ErrorKind::Argument, e))?;
    Ok(crate::reconstruct::defaults::shipped_files(organ)
        .iter()
        .map(|n| n.to_string())
        .collect())
}

/// Hands over the shipped model file `name` (one of [`shipped_model_files`]): checked as a
/// printmesh weights file of the right organ (`WeightsError` otherwise), then kept for this
/// instance's reconstructions.
#[wasm_bindgen]
pub fn set_shipped_model(name: &str, bytes: Vec<u8>) -> Result<(), JsValue> {
    let organ = name.split('_').next().unwrap_or(name);
    let meta = crate::weights::load(&bytes)
        .map(|(meta, _)| meta)
        .map_err(|e| js_error(ErrorKind::Weights, format!("the shipped model {name}: {e}")))?;
    if meta.template.spec.organ != organ {
        return Err(js_error(
            ErrorKind::Weights,
            format!(
                "the shipped model {name}: a model of {}",
                meta.template.spec.organ
            ),
        ));
    }
    crate::reconstruct::defaults::set_shipped(name, bytes)
        .map_err(|e| js_error(ErrorKind::Argument, e))
}

/// `{ max_voxels, max_file_bytes }`: what the page accepts.
#[wasm_bindgen]
pub fn limits() -> JsValue {
    let o = js_sys::Object::new();
    let set = |k: &str, v: f64| js_sys::Reflect::set(&o, &k.into(), &v.into());
    let _ = set("max_voxels", (MAX_VOLUME_BYTES / 4) as f64);
    let _ = set("max_file_bytes", MAX_FILE_BYTES as f64);
    o.into()
}

/// Seconds since the page or worker started (`performance.now()` of the global object, a
/// window or a worker), for per-step timings.
pub fn now_seconds() -> f64 {
    js_sys::Reflect::get(&js_sys::global(), &"performance".into())
        .ok()
        .and_then(|p| p.dyn_into::<web_sys::Performance>().ok())
        .map(|p| p.now() / 1000.0)
        .unwrap_or_else(|| js_sys::Date::now() / 1000.0)
}
