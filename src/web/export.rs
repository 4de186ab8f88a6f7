//! The exports, run in the worker on what the page sends it (transfer objects,
//! [`super::transfer`]): a stage's mesh as GLB / OBJ / PLY / VTK / STL, the segmentation as
//! NIfTI. The page keeps the reconstruction; the worker keeps nothing of an export.

use super::transfer::{labels_from_js, mesh_from_js};
use super::{ErrorKind, js_error};
use crate::mesh::export::{MeshFormat, export};
use crate::volume::{WriteOptions, write_nifti};
use wasm_bindgen::prelude::*;

/// The files of a mesh (`Reconstruction.stage_transfer`) in `format` ("glb", "obj", "ply",
/// "vtk", "stl"): `[suffix, bytes]` each, one file (suffix "") except STL, one per part.
#[wasm_bindgen]
pub fn export_mesh(mesh: JsValue, format: &str) -> Result<js_sys::Array, JsValue> {
    let format = MeshFormat::from_extension(format).ok_or_else(|| {
        js_error(
            ErrorKind::Argument,
            format!(
                "unknown mesh format {format:?}: use one of {}",
                MeshFormat::supported_list()
            ),
        )
    })?;
    let files =
        export(&mesh_from_js(&mesh)?, format).map_err(|e| js_error(ErrorKind::Export, e))?;
    let out = js_sys::Array::new();
    for f in files {
        let pair = js_sys::Array::new();
        pair.push(&JsValue::from_str(&f.suffix));
        pair.push(&js_sys::Uint8Array::from(&f.bytes[..]));
        out.push(&pair);
    }
    Ok(out)
}

/// A segmentation (`Reconstruction.segmentation_transfer`) as `.nii.gz` bytes.
#[wasm_bindgen]
pub fn segmentation_nifti(labels: JsValue) -> Result<Vec<u8>, JsValue> {
    write_nifti(&labels_from_js(&labels)?, &WriteOptions { gzip: true })
        .map_err(|e| js_error(ErrorKind::Export, e))
}
