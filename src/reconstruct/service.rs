//! The reconstruction service that the CLI (`printmesh reconstruct`) and the page share: pick
//! the model (the shipped one of an organ, or the user's weights), check that it is the organ
//! asked for and that it fits the device, run the pipeline, and gather the report (mesh
//! quality, Dice against known labels, the segmentation on the scan's grid, per-step timings).
//!
//! One rule for both front ends: a weights file for another organ than the one asked for is
//! an error naming both, never a silent reconstruction of the wrong template.

use std::borrow::Cow;

use burn::tensor::Device;

use super::defaults::{default_localiser, default_weights};
use super::fit::FitReport;
use super::{
    Model, PartDice, Progress, ReconstructError, Reconstruction, Region, Timing, part_dice,
};
use crate::mesh::LabeledMesh;
use crate::mesh::quality::QualityReport;
use crate::mesh::untangle::UntangleReport;
use crate::template::Organ;
use crate::volume::{ImageVolume, LabelVolume};

/// Largest weights file accepted (bytes): [`crate::limits::MAX_WEIGHTS_BYTES`].
pub const MAX_WEIGHTS_BYTES: usize = crate::limits::MAX_WEIGHTS_BYTES.usize();

/// Everything the service can refuse, each naming what was wrong.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// The weights file could not be read from disk.
    #[error("cannot read the weights file {path}: {message}")]
    ReadWeights {
        /// The path as the user gave it.
        path: String,
        /// The operating system's reason.
        message: String,
    },
    /// The weights file is larger than [`MAX_WEIGHTS_BYTES`].
    #[error(
        "{origin} is {} MB; printmesh models are at most {} MB (printmesh::limits::MAX_WEIGHTS_BYTES)",
        .bytes >> 20,
        MAX_WEIGHTS_BYTES >> 20
    )]
    WeightsTooLarge {
        /// Where the weights came from.
        origin: String,
        /// The file's size.
        bytes: usize,
    },
    /// This build embeds no model for the organ.
    #[error("no shipped {0} model in this build: give a weights file")]
    NoShippedModel(&'static str),
    /// The weights do not parse, or describe a network or template that does not build.
    #[error("{origin}: {error}")]
    BadWeights {
        /// Where the weights came from.
        origin: String,
        /// What was wrong with them.
        error: ReconstructError,
    },
    /// The weights are for another organ than the one asked for.
    #[error(
        "{origin} is a {model} model, but {asked} was asked for: choose the organ it was \
         trained for, or other weights"
    )]
    WrongOrgan {
        /// Where the weights came from.
        origin: String,
        /// The organ of the weights' template.
        model: String,
        /// The organ the user asked for.
        asked: &'static str,
    },
    /// The model's largest tensor does not fit one buffer of the device.
    #[error(
        "{origin} runs on a {grid:?} grid whose largest tensor needs {} MB, more than this \
         device's {} MB per buffer; use a model with a smaller grid, or the command-line printmesh",
        .needed >> 20, .limit >> 20
    )]
    TooLargeForDevice {
        /// Where the weights came from.
        origin: String,
        /// The model's network grid (voxels per axis).
        grid: [usize; 3],
        /// Bytes of the model's largest tensor.
        needed: u64,
        /// The device's largest buffer (bytes).
        limit: u64,
    },
    /// The pipeline itself failed (scan unusable, nothing found, device error, ...).
    #[error(transparent)]
    Reconstruct(#[from] ReconstructError),
}

/// The bytes of a weights file and where they came from (for messages).
pub struct Weights<'a> {
    /// The safetensors file (weights_format/).
    pub bytes: Cow<'a, [u8]>,
    /// "shipped heart model", a path, or "the weights file".
    pub source: String,
}

impl Weights<'static> {
    /// The model that ships for `organ`.
    pub fn shipped(organ: Organ) -> Result<Self, ServiceError> {
        let bytes = default_weights(organ).ok_or(ServiceError::NoShippedModel(organ.name()))?;
        Ok(Self {
            bytes: bytes.into(),
            source: format!("the shipped {} model", organ.name()),
        })
    }

    /// Weights handed over as bytes (a dropped file in the page), refused above
    /// [`MAX_WEIGHTS_BYTES`].
    pub fn from_bytes(bytes: Vec<u8>, source: impl Into<String>) -> Result<Self, ServiceError> {
        let source = source.into();
        if bytes.len() > MAX_WEIGHTS_BYTES {
            return Err(ServiceError::WeightsTooLarge {
                origin: source,
                bytes: bytes.len(),
            });
        }
        Ok(Self {
            bytes: bytes.into(),
            source,
        })
    }

    /// The weights file at `path`; its size is checked before it is read.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn read(path: &std::path::Path) -> Result<Self, ServiceError> {
        use std::io::Read;
        let source = path.display().to_string();
        let fail = |e: std::io::Error| ServiceError::ReadWeights {
            path: source.clone(),
            message: e.to_string(),
        };
        let file = std::fs::File::open(path).map_err(fail)?;
        let mut bytes = Vec::new();
        // Read one byte past the limit, so a file that grows (or a pipe) cannot slip through.
        file.take(MAX_WEIGHTS_BYTES as u64 + 1)
            .read_to_end(&mut bytes)
            .map_err(fail)?;
        Self::from_bytes(bytes, source)
    }

    /// The weights file at `path`, or without one the shipped model of `organ`.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn read_or_shipped(
        path: Option<&std::path::Path>,
        organ: Organ,
    ) -> Result<Self, ServiceError> {
        match path {
            Some(path) => Self::read(path),
            None => Self::shipped(organ),
        }
    }
}

/// The shipped model of `organ` with its shipped localiser, if one ships
/// ([`crate::reconstruct::Model::localiser`]): what `printmesh reconstruct --organ ORGAN`
/// and the page run.
///
/// # Errors
///
/// `NoShippedModel` when none ships; `BadWeights` for a shipped file that does not load (a
/// broken build).
pub fn shipped_model(organ: Organ, device: &Device) -> Result<Model, ServiceError> {
    load_model(Some(organ), None, device, None).map(|loaded| loaded.model)
}

/// `model` with the shipped localiser of its organ attached, when one ships.
pub(crate) fn with_shipped_localiser(
    model: Model,
    device: &Device,
) -> Result<Model, ReconstructError> {
    let organ: Option<Organ> = model.name().parse().ok();
    match organ.and_then(default_localiser) {
        Some(bytes) => model.with_localiser(Model::from_bytes(bytes, device)?),
        None => Ok(model),
    }
}

/// A model loaded for a request, with where it came from.
pub struct LoadedModel {
    /// The network, template and decoder topology.
    pub model: Model,
    /// Where the weights came from (for messages).
    pub source: String,
}

/// Loads `weights` (or, without, the shipped model of `organ`, the heart when neither is
/// given) on `device`, and checks that it is a model of `organ` when one was asked for and
/// that its largest tensor fits `max_buffer_bytes` when the device has such a limit.
pub fn load_model(
    organ: Option<Organ>,
    weights: Option<Weights<'_>>,
    device: &Device,
    max_buffer_bytes: Option<u64>,
) -> Result<LoadedModel, ServiceError> {
    let shipped = weights.is_none();
    let weights = match weights {
        Some(w) => w,
        None => Weights::shipped(organ.unwrap_or(Organ::Heart))?,
    };
    let source = weights.source;
    let model =
        Model::from_bytes(&weights.bytes, device).map_err(|error| ServiceError::BadWeights {
            origin: source.clone(),
            error,
        })?;
    let model = if shipped {
        with_shipped_localiser(model, device).map_err(|error| ServiceError::BadWeights {
            origin: source.clone(),
            error,
        })?
    } else {
        model
    };
    if let Some(organ) = organ
        && model.name() != organ.name()
    {
        return Err(ServiceError::WrongOrgan {
            origin: source,
            model: model.name().to_string(),
            asked: organ.name(),
        });
    }
    if let Some(limit) = max_buffer_bytes {
        let grid = model.meta.preprocessing.grid;
        let needed = model.meta.model.unet.largest_tensor_bytes(grid);
        if needed > limit {
            return Err(ServiceError::TooLargeForDevice {
                origin: source,
                grid,
                needed,
                limit,
            });
        }
    }
    Ok(LoadedModel { model, source })
}

/// What to do with a loaded model.
pub struct Request<'a> {
    /// The scan, in its own world (RAS mm).
    pub scan: &'a ImageVolume,
    /// Where to look for the organ: the whole scan, a box (world mm, RAS: the organ's
    /// neighbourhood in a full-field scan) or, for an organ of a pair, the patient's side.
    pub region: Region,
    /// Ground-truth labels on the scan's grid (label k = the model's k-th part), for Dice.
    pub truth: Option<&'a LabelVolume>,
    /// A whole-organ mask on the scan's grid (any non-zero voxel is the organ), for a scan
    /// whose parts are not labelled: reports how well the union of the parts covers it.
    pub organ_mask: Option<&'a LabelVolume>,
    /// Fit the decoder's mesh to the U-Net's probabilities ([`Reconstruction::fit`]), as the
    /// command line and the page do unless told not to.
    pub fit: bool,
    /// Smooth self-intersections away after the decoder (and the fit, when asked for;
    /// [`Reconstruction::untangle`]).
    pub untangle: bool,
}

/// How the union of the mesh's parts sits in a whole-organ mask (all on the mask's grid).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct OrganOverlap {
    /// Dice of the union of the parts (closed surfaces voxelised) against the mask.
    pub dice: f64,
    /// Fraction of the union's voxels inside the mask: 1 when no part pokes out of the organ.
    pub inside: f64,
    /// The union's volume (mL).
    pub mesh_ml: f64,
    /// The mask's volume (mL).
    pub mask_ml: f64,
}

/// [`OrganOverlap`] of `mesh` against `mask`.
pub fn organ_overlap(
    mesh: &LabeledMesh,
    mask: &LabelVolume,
) -> Result<OrganOverlap, ReconstructError> {
    let mut union = vec![false; mask.data.len()];
    for part in mesh.classes.parts() {
        let inside = crate::surface::voxelise_part(mesh, part, mask.dims, mask.affine)
            .map_err(|e| ReconstructError::Truth(e.to_string()))?;
        for (u, i) in union.iter_mut().zip(inside) {
            *u |= i;
        }
    }
    let (mut ours, mut theirs, mut both) = (0usize, 0usize, 0usize);
    for (&u, &m) in union.iter().zip(&mask.data) {
        ours += u as usize;
        theirs += (m != 0) as usize;
        both += (u && m != 0) as usize;
    }
    let ml = mask.voxel_volume_mm3() / 1000.0;
    Ok(OrganOverlap {
        dice: if ours + theirs > 0 {
            2.0 * both as f64 / (ours + theirs) as f64
        } else {
            0.0
        },
        inside: if ours > 0 {
            both as f64 / ours as f64
        } else {
            0.0
        },
        mesh_ml: ours as f64 * ml,
        mask_ml: theirs as f64 * ml,
    })
}

/// A reconstruction and its report.
pub struct Outcome {
    /// The meshes, the grid segmentation and where the grid sat.
    pub reconstruction: Reconstruction,
    /// The predicted segmentation on the scan's own grid.
    pub segmentation: LabelVolume,
    /// Mesh quality and validity checks of the final mesh.
    pub quality: QualityReport,
    /// Dice per part against [`Request::truth`], when given.
    pub dice: Option<Vec<PartDice>>,
    /// The parts' union against [`Request::organ_mask`], when given.
    pub organ: Option<OrganOverlap>,
    /// What fitting the mesh to the probabilities did, when asked for.
    pub fit: Option<FitReport>,
    /// What smoothing the self-intersections away did, when asked for.
    pub untangle: Option<UntangleReport>,
    /// Every step's time: the pipeline's steps, `fit` and `untangle` when run, then `checks`.
    pub timings: Vec<Timing>,
    /// Where the scan does not look like the model's training data
    /// ([`super::scan_fit::scan_warnings`]), for the user to see beside the result.
    pub warnings: Vec<String>,
}

/// Runs `model` on the request's scan and gathers the report. `clock` gives seconds since
/// any fixed instant (the page's `performance.now()`, the CLI's `Instant`).
pub async fn run(
    model: &Model,
    request: Request<'_>,
    device: &Device,
    clock: &dyn Fn() -> f64,
    progress: &mut impl Progress,
) -> Result<Outcome, ServiceError> {
    let scan = request.scan;
    for (what, labels) in [
        ("ground truth", request.truth),
        ("organ mask", request.organ_mask),
    ] {
        if let Some(labels) = labels
            && labels.dims != scan.dims
        {
            return Err(ReconstructError::Truth(format!(
                "the {what} is {:?} voxels, but the scan has {:?}",
                labels.dims, scan.dims
            ))
            .into());
        }
    }
    let warnings = super::scan_fit::scan_warnings(scan, model.training_range());
    let mut reconstruction =
        super::reconstruct_async(model, scan, request.region, device, clock, progress).await?;
    let fit = if request.fit {
        progress.step("fit").await;
        Some(reconstruction.fit(clock))
    } else {
        None
    };
    let untangle = if request.untangle {
        progress.step("untangle").await;
        Some(reconstruction.untangle(clock))
    } else {
        None
    };
    progress.step("checks").await;
    let t_checks = clock();
    let segmentation = reconstruction.segmentation_on_scan(scan);
    let quality = reconstruction.mesh.quality();
    let dice = match request.truth {
        Some(truth) => Some(part_dice(&reconstruction.mesh, &segmentation, truth)?),
        None => None,
    };
    let organ = match request.organ_mask {
        Some(mask) => Some(organ_overlap(&reconstruction.mesh, mask)?),
        None => None,
    };
    let mut timings = reconstruction.timings.clone();
    timings.push(Timing {
        step: "checks",
        seconds: clock() - t_checks,
    });
    Ok(Outcome {
        reconstruction,
        segmentation,
        quality,
        dice,
        organ,
        fit,
        untangle,
        timings,
        warnings,
    })
}
