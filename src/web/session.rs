//! One reconstruction: runs the pipeline (in the worker) and keeps what the page reads from it
//! (statistics, stages, slices); it crosses to the page as a transfer object
//! ([`super::transfer`]).

use super::engine::{Engine, backend_error};
use super::input::{Volume, VolumeData};
use super::{ErrorKind, js_error, now_seconds};
use crate::mesh::LabeledMesh;
use crate::model::conv3::kernel_isa;
use crate::reconstruct::scan_fit::scan_warnings;
use crate::reconstruct::service::{self, Request, ServiceError, Weights, load_model};
use crate::reconstruct::side::Side;
use crate::reconstruct::{self, Progress, ReconstructError, Region};
use crate::template::Organ;
use crate::view::colour::srgb8;
use crate::view::slices::{self, Outline, Overlay, render_slice};
use crate::view::summary::{MeshSummary, summarise};
use crate::volume::LabelVolume;
use crate::volume::orientation::WorldBox;
use serde::Serialize;
use std::rc::Rc;
use wasm_bindgen::prelude::*;
use wasm_bindgen_futures::JsFuture;

pub(crate) struct SessionData {
    /// The final mesh.
    pub mesh: LabeledMesh,
    /// Template, aligned template, then every decoder stage (the last shows `mesh`).
    pub stages: Vec<reconstruct::StageMesh>,
    pub volume: Rc<VolumeData>,
    pub segmentation: LabelVolume,
    pub stats_json: String,
}

/// A finished reconstruction as the page sees it: statistics, stages, slices.
#[wasm_bindgen]
pub struct Reconstruction {
    pub(crate) data: Rc<SessionData>,
}

#[derive(Serialize)]
struct ScanSummary<'a> {
    name: &'a str,
    dims: [usize; 3],
    spacing: [f64; 3],
}

#[derive(Serialize)]
struct StepTime {
    step: &'static str,
    seconds: f64,
}

#[derive(Serialize)]
struct Stats<'a> {
    organ: &'a str,
    backend: &'a str,
    /// On the CPU backend, the convolution kernels that ran: "Simd128" (ours, in WebAssembly
    /// SIMD) or "None" (flex's own); absent on WebGPU.
    cpu_kernels: Option<String>,
    scan: ScanSummary<'a>,
    #[serde(flatten)]
    mesh: MeshSummary,
    dice: Option<Vec<reconstruct::PartDice>>,
    /// What fitting the mesh to the probabilities did, when asked for.
    fit: Option<reconstruct::fit::FitReport>,
    /// What smoothing the self-intersections away did, when asked for.
    untangle: Option<crate::mesh::untangle::UntangleReport>,
    timings: Vec<StepTime>,
    total_seconds: f64,
    /// Where the scan does not look like the model's training data (thick slices, a cut-off
    /// field of view, ...): the CLI's `warning:` lines.
    warnings: &'a [String],
}

/// Calls the page's progress callback and waits for the promise it returns, if any.
struct JsProgress(Option<js_sys::Function>);

impl JsProgress {
    async fn report(&self, step: &'static str) {
        let Some(f) = &self.0 else { return };
        if let Ok(ret) = f.call1(&JsValue::NULL, &JsValue::from_str(step))
            && let Ok(promise) = ret.dyn_into::<js_sys::Promise>()
        {
            let _ = JsFuture::from(promise).await;
        }
    }
}

impl Progress for JsProgress {
    fn step(&mut self, name: &'static str) -> impl Future<Output = ()> {
        self.report(name)
    }
}

/// Runs the whole pipeline on `volume` with the shipped model of `organ`, or `weights`; with
/// `roi` ("x0,y0,z0,x1,y1,z1", world mm, RAS, as the command line's `--roi`) only inside that
/// box; the mesh fitted to the U-Net's probabilities unless `fit` is false (the command line's
/// `--no-fit`); with `side` ("left" or "right", the command line's `--side`; not with a box)
/// the organ of a pair on the patient's side.
/// Resolves to a [`Reconstruction`]; rejects with a typed error.
#[wasm_bindgen]
// The page's options are positional JavaScript arguments, optional ones last, so that older
// calls without the newer ones keep working.
#[allow(clippy::too_many_arguments)]
pub fn reconstruct(
    engine: &Engine,
    volume: &Volume,
    organ: &str,
    weights: Option<Vec<u8>>,
    on_progress: Option<js_sys::Function>,
    untangle: Option<bool>,
    roi: Option<String>,
    fit: Option<bool>,
    side: Option<String>,
) -> js_sys::Promise {
    let device = engine.device.clone();
    let backend = engine.backend();
    let max_buffer_bytes = engine.max_buffer_bytes;
    let volume = volume.data.clone();
    let organ = organ.to_string();
    wasm_bindgen_futures::future_to_promise(async move {
        let engine = (&device, backend.as_str(), max_buffer_bytes);
        let (untangle, fit) = (untangle.unwrap_or(false), fit.unwrap_or(true));
        let roi = match roi.as_deref().map(str::trim).filter(|t| !t.is_empty()) {
            Some(text) => Some(
                WorldBox::parse(text)
                    .map_err(|e| js_error(ErrorKind::Argument, format!("region: {e}")))?,
            ),
            None => None,
        };
        let side = match side.as_deref().map(str::trim).filter(|t| !t.is_empty()) {
            Some(text) => Some(
                text.parse::<Side>()
                    .map_err(|e| js_error(ErrorKind::Argument, e))?,
            ),
            None => None,
        };
        let region = Region::of(roi, side).map_err(|e| js_error(ErrorKind::Argument, e))?;
        run(
            engine,
            volume,
            &organ,
            weights,
            Options {
                untangle,
                fit,
                region,
            },
            JsProgress(on_progress),
        )
        .await
        .map(|data| {
            Reconstruction {
                data: Rc::new(data),
            }
            .into()
        })
    })
}

/// What the page asked for besides the scan and the model.
struct Options {
    untangle: bool,
    fit: bool,
    region: Region,
}

async fn run(
    (device, backend, max_buffer_bytes): (&burn::tensor::Device, &str, u64),
    volume: Rc<VolumeData>,
    organ: &str,
    weights: Option<Vec<u8>>,
    Options {
        untangle,
        fit,
        region,
    }: Options,
    mut progress: JsProgress,
) -> Result<SessionData, JsValue> {
    let start = now_seconds();
    let organ: Organ = organ
        .parse()
        .map_err(|e: crate::template::UnknownOrgan| js_error(ErrorKind::Argument, e))?;
    progress.report("load model").await;
    let t_load = now_seconds();
    let missing = crate::reconstruct::defaults::missing_shipped(organ);
    if weights.is_none() && !missing.is_empty() {
        return Err(js_error(
            ErrorKind::Weights,
            format!(
                "the shipped {} model is not loaded: fetch www/models/{}.safetensors and hand it over with set_shipped_model first",
                organ.name(),
                missing.join(".safetensors, www/models/")
            ),
        ));
    }
    let weights = weights
        .map(|w| Weights::from_bytes(w, "the weights file"))
        .transpose()
        .map_err(service_error)?;
    let loaded =
        load_model(Some(organ), weights, device, Some(max_buffer_bytes)).map_err(service_error)?;
    let load_seconds = now_seconds() - t_load;
    let request = Request {
        scan: &volume.image,
        region,
        truth: volume.truth.as_ref(),
        organ_mask: None,
        fit,
        untangle,
    };
    let outcome =
        match service::run(&loaded.model, request, device, &now_seconds, &mut progress).await {
            Ok(outcome) => outcome,
            // A failed run (the organ not found, most often) tells why the scan may not suit
            // the model too: the warnings a finished run would show beside its mesh.
            Err(e) => {
                let warnings = scan_warnings(&volume.image, loaded.model.training_range());
                // "Not found": what the network marked instead, one label per scan voxel,
                // for the page to show over the scan (`Volume::with_marks`).
                let marks = match &e {
                    ServiceError::Reconstruct(r) => {
                        r.marked().map(|m| js_sys::Uint16Array::from(&m.data[..]))
                    }
                    _ => None,
                };
                let error = with_warnings(service_error(e), &warnings);
                if let Some(marks) = marks {
                    // Setting a property of a fresh Error object cannot fail.
                    let _ = js_sys::Reflect::set(&error, &"marks".into(), &marks);
                }
                return Err(error);
            }
        };

    let mut timings = vec![StepTime {
        step: "load model",
        seconds: load_seconds,
    }];
    timings.extend(outcome.timings.iter().map(|t| StepTime {
        step: t.step,
        seconds: t.seconds,
    }));
    let stats = Stats {
        organ: organ.name(),
        backend,
        cpu_kernels: (backend == "cpu").then(|| format!("{:?}", kernel_isa())),
        scan: ScanSummary {
            name: &volume.name,
            dims: volume.image.dims,
            spacing: volume.image.spacing().to_array(),
        },
        mesh: summarise(&outcome.reconstruction.mesh, &outcome.quality),
        dice: outcome.dice,
        fit: outcome.fit,
        untangle: outcome.untangle,
        timings,
        total_seconds: now_seconds() - start,
        warnings: &outcome.warnings,
    };
    let stats_json = serde_json::to_string(&stats)
        .map_err(|e| js_error(ErrorKind::Reconstruct, format!("statistics: {e}")))?;
    Ok(SessionData {
        mesh: outcome.reconstruction.mesh,
        stages: outcome.reconstruction.stages,
        volume,
        segmentation: outcome.segmentation,
        stats_json,
    })
}

/// The page's error kind for a service error.
/// `error` with a `warnings` property: the scan warnings, one string each (none: unchanged).
fn with_warnings(error: JsValue, warnings: &[String]) -> JsValue {
    if !warnings.is_empty() {
        let list: js_sys::Array = warnings.iter().map(|w| JsValue::from(w.as_str())).collect();
        // Setting a property of a fresh Error object cannot fail.
        let _ = js_sys::Reflect::set(&error, &"warnings".into(), &list);
    }
    error
}

fn service_error(e: ServiceError) -> JsValue {
    let kind = match &e {
        ServiceError::WeightsTooLarge { .. } | ServiceError::TooLargeForDevice { .. } => {
            ErrorKind::InputTooLarge
        }
        ServiceError::Reconstruct(ReconstructError::Device(_)) => return backend_error(e),
        ServiceError::Reconstruct(ReconstructError::Weights(_) | ReconstructError::Template(_))
        | ServiceError::ReadWeights { .. }
        | ServiceError::NoShippedModel(_)
        | ServiceError::BadWeights { .. }
        | ServiceError::WrongOrgan { .. } => ErrorKind::Weights,
        ServiceError::Reconstruct(ReconstructError::NotPaired(_)) => ErrorKind::Argument,
        ServiceError::Reconstruct(_) => ErrorKind::Reconstruct,
    };
    js_error(kind, e)
}

/// One slice of the scan rendered for the page, with the segmentation and the mesh outline.
#[wasm_bindgen]
pub struct SliceImage {
    /// Pixels per row.
    #[wasm_bindgen(readonly)]
    pub width: u32,
    /// Rows.
    #[wasm_bindgen(readonly)]
    pub height: u32,
    /// Height / width of one pixel in mm (the scan's spacing), for drawing it undistorted.
    #[wasm_bindgen(readonly)]
    pub pixel_aspect: f64,
    rgba: Vec<u8>,
}

impl From<slices::SliceImage> for SliceImage {
    fn from(img: slices::SliceImage) -> Self {
        Self {
            width: img.width as u32,
            height: img.height as u32,
            pixel_aspect: img.pixel_aspect,
            rgba: img.rgba,
        }
    }
}

#[wasm_bindgen]
impl SliceImage {
    /// RGBA, row 0 at the top.
    pub fn rgba(&self) -> js_sys::Uint8ClampedArray {
        js_sys::Uint8ClampedArray::from(&self.rgba[..])
    }
}

#[wasm_bindgen]
impl Reconstruction {
    /// Scan, mesh quality, Dice and timings as JSON (www/API.md has the fields).
    pub fn stats_json(&self) -> String {
        self.data.stats_json.clone()
    }

    /// Template, aligned template, then one per decoder stage.
    pub fn stage_count(&self) -> usize {
        self.data.stages.len()
    }

    /// "template", "aligned template", "stage 1", ...
    pub fn stage_name(&self, stage: usize) -> Result<String, JsValue> {
        Ok(self.stage(stage)?.name.clone())
    }

    /// Number of slices along voxel axis `axis` (0, 1, 2) of the scan.
    pub fn slice_count(&self, axis: usize) -> Result<usize, JsValue> {
        super::scan_view::slice_count(&self.data.volume, axis)
    }

    /// Where the slices along voxel axis `axis` lie in the patient: the nearest anatomical
    /// plane and the direction at each edge, as JSON (www/API.md).
    pub fn slice_orientation(&self, axis: usize) -> Result<String, JsValue> {
        super::scan_view::slice_orientation(&self.data.volume, axis)
    }

    /// Slice `index` along voxel axis `axis`, with the segmentation overlay and the mesh's
    /// outline where asked for.
    pub fn slice(
        &self,
        axis: usize,
        index: usize,
        show_segmentation: bool,
        show_outline: bool,
    ) -> Result<SliceImage, JsValue> {
        let d = &self.data;
        let mesh = &d.mesh;
        let class_colours: Vec<[u8; 3]> = mesh
            .classes
            .classes
            .iter()
            .map(|c| srgb8(c.colour))
            .collect();
        // Label k (1-based) is the k-th part class.
        let mut label_colours = vec![[0u8; 3]];
        label_colours.extend(mesh.classes.parts().map(|c| class_colours[c as usize]));
        let overlay = Overlay {
            labels: &d.segmentation,
            colours: &label_colours,
            opacity: 0.45,
        };
        let outline = Outline {
            mesh,
            colours: &class_colours,
        };
        let img = render_slice(
            &d.volume.image,
            d.volume.window(),
            axis,
            index,
            show_segmentation.then_some(&overlay),
            show_outline.then_some(&outline),
        )
        .map_err(|e| js_error(ErrorKind::Argument, e))?;
        Ok(img.into())
    }
}

impl Reconstruction {
    pub(crate) fn stage(&self, stage: usize) -> Result<&reconstruct::StageMesh, JsValue> {
        let stages = &self.data.stages;
        stages.get(stage).ok_or_else(|| {
            js_error(
                ErrorKind::Argument,
                format!("stage {stage}: there are {} stages", stages.len()),
            )
        })
    }

    pub(crate) fn stage_mesh(&self, stage: usize) -> Result<&LabeledMesh, JsValue> {
        Ok(&self.stage(stage)?.mesh)
    }
}
