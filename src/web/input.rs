//! Volumes for the page: a file the user dropped (read in memory, never uploaded) or a
//! built-in phantom with its exact labels.

use super::{ErrorKind, MAX_FILE_BYTES, MAX_VOLUME_BYTES, js_error};
use crate::phantom::{PhantomOptions, generate};
use crate::template::Organ;
use crate::volume::{ImageVolume, LabelVolume, ReadOptions, VolumeError, read_volume};
use std::rc::Rc;
use wasm_bindgen::prelude::*;

pub(crate) struct VolumeData {
    pub name: String,
    pub image: ImageVolume,
    /// Exact labels (phantoms), in the organ's part order.
    pub truth: Option<LabelVolume>,
    pub organ: Option<Organ>,
    pub description: String,
}

#[wasm_bindgen]
pub struct Volume {
    pub(crate) data: Rc<VolumeData>,
}

#[wasm_bindgen]
impl Volume {
    pub fn name(&self) -> String {
        self.data.name.clone()
    }

    /// `[nx, ny, nz]`.
    pub fn dims(&self) -> Vec<u32> {
        self.data.image.dims.iter().map(|&n| n as u32).collect()
    }

    /// Voxel spacing in mm.
    pub fn spacing(&self) -> Vec<f64> {
        self.data.image.spacing().to_array().to_vec()
    }

    /// A phantom's organ.
    pub fn organ(&self) -> Option<String> {
        self.data.organ.map(|o| o.name().to_string())
    }

    pub fn has_truth(&self) -> bool {
        self.data.truth.is_some()
    }

    pub fn describe(&self) -> String {
        self.data.description.clone()
    }
}

fn describe(image: &ImageVolume, what: &str) -> String {
    let (lo, hi) = image
        .data
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let s = image.spacing();
    let [nx, ny, nz] = image.dims;
    format!(
        "{what}: {nx}×{ny}×{nz} voxels, spacing {:.2}×{:.2}×{:.2} mm, {}, values {lo:.4}…{hi:.4}",
        s.x,
        s.y,
        s.z,
        image.orientation_code()
    )
}

/// Reads a dropped file: NIfTI-1/2 (.nii, .nii.gz), NRRD with attached data, MetaImage .mha.
#[wasm_bindgen]
pub fn load_volume(file_name: &str, bytes: &[u8]) -> Result<Volume, JsValue> {
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(js_error(
            ErrorKind::InputTooLarge,
            format!(
                "{file_name} is {:.0} MB; the page reads files up to {} MB (use the command-line printmesh for larger scans)",
                bytes.len() as f64 / 1e6,
                MAX_FILE_BYTES >> 20
            ),
        ));
    }
    let opts = ReadOptions {
        frame: None,
        max_bytes: MAX_VOLUME_BYTES,
    };
    let scan = read_volume(file_name, bytes, &opts).map_err(|e| match e {
        // The reader's own message addresses programmers (which option to raise).
        VolumeError::TooLarge {
            format,
            what,
            needed,
            ..
        } => js_error(
            ErrorKind::InputTooLarge,
            format!(
                "{file_name} ({format}): {what} is {}, more than the {} MB the page handles; \
                 downsample or crop the scan first, or use the command-line printmesh",
                // No size: the voxel count overflows wasm32's 32-bit sizes.
                needed.map_or("over 4 GiB".to_string(), |n| format!("{} MB", n >> 20)),
                MAX_VOLUME_BYTES >> 20
            ),
        ),
        _ => js_error(ErrorKind::Volume, format!("{file_name}: {e}")),
    })?;
    let image = scan.volume;
    Ok(Volume {
        data: Rc::new(VolumeData {
            description: describe(&image, &format!("{file_name} ({})", scan.format)),
            name: file_name.to_string(),
            image,
            truth: None,
            organ: None,
        }),
    })
}

/// A synthetic phantom of `organ` (seed 1000 and above are never used in training).
#[wasm_bindgen]
pub fn phantom_volume(organ: &str, seed: u32) -> Result<Volume, JsValue> {
    let organ: Organ = organ
        .parse()
        .map_err(|e: String| js_error(ErrorKind::Argument, e))?;
    let p = generate(organ, seed as u64, &PhantomOptions::default())
        .map_err(|e| js_error(ErrorKind::Argument, e))?;
    let name = format!("{}_phantom_{seed}", organ.name());
    Ok(Volume {
        data: Rc::new(VolumeData {
            description: describe(&p.image, &format!("{} phantom, seed {seed}", organ.name())),
            name,
            image: p.image,
            truth: Some(p.labels),
            organ: Some(organ),
        }),
    })
}
