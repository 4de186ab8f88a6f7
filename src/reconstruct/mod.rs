//! Inference: a scan in, a labelled mesh in the scan's world out.
//!
//! [`Model`] is a loaded weights file with everything rebuilt from its metadata (network,
//! template at its subdivision level, decoder topology, template moments). [`reconstruct`]
//! runs the pipeline step by step: place the network grid (the whole scan, or — for a model
//! trained on label crops — the foreground box found by a first pass on the whole scan, grown
//! by the training margin), resample and normalise, U-Net, argmax segmentation, affine
//! alignment of the template from the predicted class moments, the decoder stages, and the
//! mapping of every stage's mesh from network coordinates to world millimetres.
//!
//! The pipeline is one async function, [`reconstruct_async`]: in the browser every read back
//! from WebGPU must be awaited. Natively, [`reconstruct`] blocks on it. The clock is passed in
//! (`std::time::Instant` does not exist on wasm32-unknown-unknown), so the same code reports
//! per-step timings natively and in the browser.

pub mod defaults;
pub mod fit;
pub mod scan_fit;
pub mod service;
pub mod side;

use burn::tensor::{Device, Tensor, TensorData};
use glam::{DMat4, DVec3, Vec3};

use self::side::Side;
use crate::mesh::LabeledMesh;
use crate::mesh::geometry::enclosed_volume;
use crate::mesh::untangle::{UNTANGLE_PASSES, UntangleReport, untangle};
use crate::model::DecoderTopology;
use crate::model::align::{
    AffineFit, AlignConfig, TemplateMoments, apply_affine, class_moments, fit_affine_host,
};
use crate::surface::{Connectivity, components};
use crate::template::{Template, TemplateError};
use crate::volume::orientation::{OrientationError, WorldBox};
use crate::volume::physical::Resampling;
use crate::volume::preprocess::{
    Crop, GridMapping, VoxelBox, labels_to_scan, normalise, probabilities_to_scan,
};
use crate::volume::{ImageVolume, LabelVolume};
use crate::weights::{self, Network, WeightsError, WeightsMeta};

/// Everything that can stop a reconstruction, each saying what was wrong.
#[derive(Debug, thiserror::Error)]
pub enum ReconstructError {
    /// The weights file does not parse or does not describe a network.
    #[error("weights: {0}")]
    Weights(#[from] WeightsError),
    /// The weights' template spec does not build a valid template.
    #[error("the weights' template does not build: {0}")]
    Template(#[from] TemplateError),
    /// The scan cannot be placed on the network grid (too small, NaN voxels, ...).
    #[error("the scan cannot be used: {0}")]
    Scan(String),
    /// The U-Net labelled no voxel as the organ (the organ's name).
    #[error("the network found no {0} in the scan: nothing to reconstruct")]
    NothingFound(String),
    /// The region the first pass found is far smaller or larger than the organ ever was in
    /// training: the organ is probably not in the scan, or the scan does not look like the
    /// training data.
    #[error(
        "the {organ} was not found: the {what} is {size_mm:.0} mm across, the {organ} \
         measured {:.0}–{:.0} mm in training; give the organ's box with --roi (in the page: \
         the Region field)",
        trained_mm[0],
        trained_mm[1]
    )]
    RegionImplausible {
        /// The model's organ.
        organ: String,
        /// What was measured: "region the network marked", or "mesh" when the template came
        /// out far from the organ's size (deformed into noise).
        what: &'static str,
        /// Largest side of the found region (mm).
        size_mm: f64,
        /// Smallest and largest organ size in training (mm).
        trained_mm: [f64; 2],
        /// What the pass marked, on the scan's voxel grid (each scan voxel takes its grid
        /// voxel's label), so the user can see where the network looked; `None` where no
        /// segmentation was at hand.
        marked: Option<Box<LabelVolume>>,
    },
    /// The weights were trained for voxels only ([`crate::weights::ModelMeta::mesh_trained`]):
    /// their decoder is untrained, so they give no mesh (the organ's name).
    #[error(
        "these {0} weights were trained for voxels only (their mesh decoder is untrained): use them as a localiser (--localiser), not as the model"
    )]
    VoxelsOnly(String),
    /// NaN or infinity came out of the named step.
    #[error("the network produced non-finite values in step {0}")]
    NonFinite(&'static str),
    /// A read back from the GPU failed (device lost, out of memory).
    #[error("reading results back from the device failed: {0}")]
    Device(String),
    /// Ground-truth labels that cannot be compared with the reconstruction.
    #[error("ground truth: {0}")]
    Truth(String),
    /// A side asked of an organ that is not one of a pair (the organ's name).
    #[error(
        "the {0} is not one organ of a left-right pair: a side is for the hippocampus; give \
         the organ's box instead"
    )]
    NotPaired(String),
}

/// Where in the scan to look for the organ.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Region {
    /// The whole scan.
    #[default]
    Whole,
    /// Only inside this box (world mm, RAS), as `--roi` gives it.
    Box(WorldBox),
    /// The patient's side of the scan's midline, the other side hidden ([`side::one_side`]),
    /// for an organ of a pair ([`crate::template::Organ::one_of_a_pair`]), as `--side` gives
    /// it.
    Side(Side),
}

impl Region {
    /// The region of a box or a side, as the command line and the page take them (neither:
    /// the whole scan).
    ///
    /// # Errors
    ///
    /// [`BoxAndSide`] for both: the box already says where to look.
    pub fn of(roi: Option<WorldBox>, side: Option<Side>) -> Result<Self, BoxAndSide> {
        match (roi, side) {
            (Some(_), Some(_)) => Err(BoxAndSide),
            (Some(roi), None) => Ok(Region::Box(roi)),
            (None, Some(side)) => Ok(Region::Side(side)),
            (None, None) => Ok(Region::Whole),
        }
    }
}

/// A box and a side given together ([`Region::of`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("give a region or a side, not both: the region already says where to look")]
pub struct BoxAndSide;

impl ReconstructError {
    /// The segmentation a "not found" pass marked ([`ReconstructError::RegionImplausible`]),
    /// on the scan's voxel grid: where the network looked instead of the organ.
    pub fn marked(&self) -> Option<&LabelVolume> {
        match self {
            Self::RegionImplausible { marked, .. } => marked.as_deref(),
            _ => None,
        }
    }

    /// This error with `seg` (on the grid `map` of `scan`) as what the pass marked, if it is
    /// a [`ReconstructError::RegionImplausible`]; any other error is returned as it is.
    fn marking(mut self, seg: &LabelVolume, map: &GridMapping, scan: &ImageVolume) -> Self {
        if let Self::RegionImplausible { marked, .. } = &mut self {
            *marked = Some(Box::new(labels_to_scan(seg, map, scan.dims, scan.affine)));
        }
        self
    }
}

/// A loaded model, ready to reconstruct.
pub struct Model {
    /// The weights file's metadata: preprocessing, network and template configuration.
    pub meta: WeightsMeta,
    /// The U-Net and the mesh decoder with their trained parameters.
    pub net: Network,
    /// The unified template at the subdivision level the decoder starts from.
    pub template: Template,
    /// The mesh of every decoder stage (subdivided between stages) on the device.
    pub topology: DecoderTopology,
    /// The template's class moments, which the alignment matches to the predicted ones.
    pub moments: TemplateMoments,
    /// How the template is aligned (affine from class moments).
    pub align: AlignConfig,
    /// For a model trained on the organ's box (`crop: labels`): another model of the same
    /// organ, trained on whole fields of view, that finds where the organ is when no box is
    /// given; a box of the organ's size in training is put there, and this model's own first
    /// pass finds the organ inside it, as it does inside a box the user gives. `None`: this
    /// model's first pass looks at the whole scan.
    pub localiser: Option<Box<Model>>,
}

impl Model {
    /// Parses a weights file and builds the network and template it describes on `device`.
    pub fn from_bytes(bytes: &[u8], device: &Device) -> Result<Self, ReconstructError> {
        let (meta, net) = weights::load_network(bytes, device)?;
        let template = Template::from_meta(
            meta.template.spec.clone(),
            meta.template.subdivision_level,
            meta.template.mesh.as_ref(),
        )?;
        let topology = DecoderTopology::new(&template.mesh, meta.model.decoder.stages, device)
            .map_err(TemplateError::Limit)?;
        Ok(Self {
            moments: TemplateMoments::from_template(&template),
            align: AlignConfig::default(),
            meta,
            net,
            template,
            topology,
            localiser: None,
        })
    }

    /// This model with `localiser` running its first pass ([`Model::localiser`]).
    ///
    /// # Errors
    ///
    /// `Weights` when the localiser is of another organ or predicts other parts.
    pub fn with_localiser(mut self, localiser: Model) -> Result<Self, ReconstructError> {
        let parts = |m: &Model| {
            m.template
                .spec
                .parts
                .iter()
                .map(|p| p.name.clone())
                .collect::<Vec<_>>()
        };
        if localiser.name() != self.name() || parts(&localiser) != parts(&self) {
            return Err(ReconstructError::Weights(
                WeightsError::MetadataOutOfRange {
                    field: "template.spec",
                    reason: format!(
                        "the localiser is a {} model with parts {:?}, the model a {} one with parts {:?}",
                        localiser.name(),
                        parts(&localiser),
                        self.name(),
                        parts(&self)
                    ),
                },
            ));
        }
        self.localiser = Some(Box::new(localiser));
        Ok(self)
    }

    /// The network grid of this model's first look at `scan`: the whole scan or `roi`.
    fn first_mapping(
        &self,
        scan: &ImageVolume,
        roi: Option<WorldBox>,
    ) -> Result<GridMapping, ReconstructError> {
        let pre = &self.meta.preprocessing;
        let whole = VoxelBox::all(scan.dims);
        match (pre.resampling, roi) {
            // Stretched over the whole scan, a canonically stored scan keeps the voxel-box
            // mapping (bit-identical results for the models trained that way).
            (Resampling::Stretch, None) => GridMapping::world_aligned(scan, whole, pre.grid),
            (resampling, roi) => resampling.mapping(
                scan,
                roi.unwrap_or_else(|| WorldBox::of_voxels(scan, whole)),
                pre.grid,
            ),
        }
        .map_err(scan_error)
    }

    /// What this model was trained on, for [`scan_fit::scan_warnings`].
    pub fn training_range(&self) -> scan_fit::TrainingRange<'_> {
        scan_fit::TrainingRange {
            preprocessing: &self.meta.preprocessing,
            has_localiser: self.localiser.is_some(),
        }
    }

    /// Name of the template (the organ), as its spec says.
    pub fn name(&self) -> &str {
        &self.template.spec.organ
    }

    /// Whether the template is one organ of a left-right pair
    /// ([`crate::template::Organ::one_of_a_pair`]), so that a side of the scan can be asked for.
    pub fn one_of_a_pair(&self) -> bool {
        self.name()
            .parse::<crate::template::Organ>()
            .is_ok_and(|o| o.one_of_a_pair())
    }
}

/// Dice of one part against ground truth, for the mesh and for the U-Net's segmentation.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PartDice {
    /// The part's class name.
    pub name: String,
    /// The part's closed surface voxelised on the truth's grid (what the mesh delivers).
    pub mesh: Option<f64>,
    /// The U-Net's argmax segmentation (the voxel result the mesh was deformed towards).
    pub segmentation: Option<f64>,
}

/// Dice of every part of `mesh` (label k + 1 of `truth` = the mesh's part k) against
/// ground-truth labels, both for the mesh and for the predicted segmentation on the same
/// grid; `None` where both sides are empty.
pub fn part_dice(
    mesh: &LabeledMesh,
    predicted: &LabelVolume,
    truth: &LabelVolume,
) -> Result<Vec<PartDice>, ReconstructError> {
    if predicted.dims != truth.dims {
        return Err(ReconstructError::Truth(format!(
            "the segmentation is {:?} voxels and the ground truth {:?}: Dice needs one grid",
            predicted.dims, truth.dims
        )));
    }
    let classes = &mesh.classes;
    classes
        .parts()
        .enumerate()
        .map(|(k, part)| {
            let label = k as u16 + 1;
            let inside = crate::surface::voxelise_part(mesh, part, truth.dims, truth.affine)
                .map_err(|e| ReconstructError::Truth(e.to_string()))?;
            let segmentation: Vec<bool> = predicted.data.iter().map(|&v| v == label).collect();
            Ok(PartDice {
                name: classes.classes[part as usize].name.clone(),
                mesh: crate::metrics::mask_dice(&inside, &truth.data, label),
                segmentation: crate::metrics::mask_dice(&segmentation, &truth.data, label),
            })
        })
        .collect()
}

/// One named step of the pipeline and how long it took.
#[derive(Clone, Debug, PartialEq)]
pub struct Timing {
    /// The step's name, as [`Progress::step`] announced it.
    pub step: &'static str,
    /// Wall-clock seconds the step took.
    pub seconds: f64,
}

/// A mesh of the teaching view: the template, the aligned template, each decoder stage.
#[derive(Clone, Debug)]
pub struct StageMesh {
    /// "template", "aligned template", "stage 1", ...
    pub name: String,
    /// World (RAS mm) positions; the bare template sits at the scan's grid centre, scaled to
    /// the grid.
    pub mesh: LabeledMesh,
}

/// What a reconstruction gives.
#[derive(Clone, Debug)]
pub struct Reconstruction {
    /// The final labelled mesh, world (RAS mm) positions of the scan.
    pub mesh: LabeledMesh,
    /// Template, aligned template, then every decoder stage (the last is `mesh`).
    pub stages: Vec<StageMesh>,
    /// The predicted segmentation on the network grid (its affine places it in the world).
    pub segmentation: LabelVolume,
    /// The U-Net's class probabilities (softmax) on the network grid, one volume per class
    /// (0 = background): what [`Reconstruction::segmentation_on_scan`] resamples.
    pub probabilities: Vec<ImageVolume>,
    /// Where the network grid sat in the scan.
    pub mapping: GridMapping,
    /// The template's alignment (network coordinates), as fitted from the class moments.
    pub alignment: AffineFit,
    /// Seconds per pipeline step, in order.
    pub timings: Vec<Timing>,
}

impl Reconstruction {
    /// Fits the final mesh to the U-Net's class probabilities ([`fit::fit_to_probabilities`],
    /// walls stay shared), adds it as the last teaching stage, and times the step with
    /// `clock` (seconds since any fixed instant).
    pub fn fit(&mut self, clock: &dyn Fn() -> f64) -> fit::FitReport {
        let t0 = clock();
        let report =
            fit::fit_to_probabilities(&mut self.mesh, &self.probabilities, fit::FIT_PASSES);
        self.stages.push(StageMesh {
            name: "fitted to probabilities".into(),
            mesh: self.mesh.clone(),
        });
        self.timings.push(Timing {
            step: "fit",
            seconds: clock() - t0,
        });
        report
    }

    /// Smooths the final mesh's self-intersections away ([`untangle`], walls stay shared),
    /// shows the same mesh as the last teaching stage, and times the step with `clock`
    /// (seconds since any fixed instant).
    pub fn untangle(&mut self, clock: &dyn Fn() -> f64) -> UntangleReport {
        let t0 = clock();
        let report = untangle(&mut self.mesh, UNTANGLE_PASSES);
        if let Some(last) = self.stages.last_mut() {
            last.mesh.positions.clone_from(&self.mesh.positions);
        }
        self.timings.push(Timing {
            step: "untangle",
            seconds: clock() - t0,
        });
        report
    }

    /// The predicted segmentation on the scan's own voxel grid, ready to overlay on the scan
    /// or to save as NIfTI next to it: the class probabilities resampled trilinearly onto the
    /// scan's grid, then the argmax — the strongest voxel result the U-Net gives, smoother
    /// and closer to the truth than its grid labels mapped back by nearest neighbour
    /// (`results/README.md`; it is `printmesh eval`'s voxel baseline).
    pub fn segmentation_on_scan(&self, scan: &ImageVolume) -> LabelVolume {
        probabilities_to_scan(&self.probabilities, &self.mapping, scan.dims, scan.affine)
    }

    /// The grid segmentation mapped onto the scan's grid by nearest neighbour (each scan voxel
    /// takes its grid voxel's label): the network's own argmax, blocky at the grid's
    /// resolution.
    pub fn grid_segmentation_on_scan(&self, scan: &ImageVolume) -> LabelVolume {
        labels_to_scan(&self.segmentation, &self.mapping, scan.dims, scan.affine)
    }
}

/// Progress reports: a step is about to start. The step waits for the returned future, which
/// lets a browser page repaint its progress display before a long step blocks it.
pub trait Progress {
    /// Step `name` is about to start; the default does nothing.
    fn step(&mut self, _name: &'static str) -> impl Future<Output = ()> {
        std::future::ready(())
    }
}

impl Progress for () {}

/// [`reconstruct_async`], blocking, with the native clock and no progress reports.
#[cfg(not(target_arch = "wasm32"))]
pub fn reconstruct(
    model: &Model,
    scan: &ImageVolume,
    device: &Device,
) -> Result<Reconstruction, ReconstructError> {
    let start = std::time::Instant::now();
    let clock = || start.elapsed().as_secs_f64();
    burn::tensor::read_sync(reconstruct_async(
        model,
        scan,
        Region::Whole,
        device,
        &clock,
        &mut (),
    ))
}

/// Runs the whole pipeline on `scan`, looking for the organ in `region`. `clock` gives
/// seconds since any fixed instant.
///
/// The network grid's axes are the world's RAS axes whatever the scan's storage order
/// ([`GridMapping::world_aligned`]), so an LPS, permuted or oblique scan gives the same mesh
/// as the same anatomy stored RAS.
pub async fn reconstruct_async(
    model: &Model,
    scan: &ImageVolume,
    region: Region,
    device: &Device,
    clock: &dyn Fn() -> f64,
    progress: &mut impl Progress,
) -> Result<Reconstruction, ReconstructError> {
    if !model.meta.model.mesh_trained {
        return Err(ReconstructError::VoxelsOnly(model.name().to_string()));
    }
    let mut timer = Timer::new(clock);
    let (mapping, segmentation, logits_features) =
        network_pass(model, scan, region, device, &mut timer, progress).await?;
    let (logits, features) = logits_features;
    let probabilities = class_probabilities(logits.clone(), &mapping).await?;

    progress.step("alignment").await;
    let moments = class_moments(logits);
    let moments_on_host = moments
        .to_host_async()
        .await
        .map_err(|e| ReconstructError::Device(e.to_string()))?;
    let affine = fit_affine_host(
        &moments_on_host,
        &model.moments,
        &model.align,
        device,
        moments.mass.dtype(),
    );
    let v0 = apply_affine(
        affine.linear.clone(),
        affine.translation.clone(),
        model.topology.initial_vertices(device),
    );
    timer.lap("alignment");

    progress.step("decoder").await;
    let out = model
        .net
        .decoder
        .forward(&features, v0.clone(), &model.topology);
    let mut host = Vec::with_capacity(out.vertices.len() + 1);
    for v in std::iter::once(&v0).chain(&out.vertices) {
        host.push(read_positions(v.clone()).await?);
    }
    timer.lap("decoder");

    progress.step("mesh").await;
    let to_world = mapping.normalised_to_world_matrix();
    let alignment = affine
        .fits
        .first()
        .copied()
        .unwrap_or_else(AffineFit::identity);
    let linear_det = alignment.linear.determinant();
    // A mirroring map turns outward normals inward: restore the winding.
    let mirrored = (to_world.determinant() * linear_det) < 0.0;
    let place = |base: &LabeledMesh, positions: &[Vec3], map: DMat4, mirror: bool| {
        let mut mesh = base.clone();
        mesh.positions = positions
            .iter()
            .map(|p| map.transform_point3(p.as_dvec3()).as_vec3())
            .collect();
        if mirror {
            mesh.flip_orientation();
        }
        mesh
    };
    let template_mesh = &model.topology.stages[0].mesh;
    let mut stages = vec![StageMesh {
        name: "template".into(),
        mesh: place(
            template_mesh,
            &template_mesh.positions,
            to_world,
            to_world.determinant() < 0.0,
        ),
    }];
    stages.push(StageMesh {
        name: "aligned template".into(),
        mesh: place(template_mesh, &host[0], to_world, mirrored),
    });
    for (s, positions) in host[1..].iter().enumerate() {
        stages.push(StageMesh {
            name: format!("stage {}", s + 1),
            mesh: outward(place(
                &model.topology.stages[s].mesh,
                positions,
                to_world,
                mirrored,
            )),
        });
    }
    let mesh = stages.last().expect("at least one stage").mesh.clone();
    check_organ_size(model, extent_mm(&mesh.positions), "mesh")
        .map_err(|e| e.marking(&segmentation, &mapping, scan))?;
    timer.lap("mesh");
    Ok(Reconstruction {
        mesh,
        stages,
        segmentation,
        probabilities,
        mapping,
        alignment,
        timings: timer.laps,
    })
}

/// The network's pass over `scan` that both the mesh and the voxel segmentation start from:
/// the scan's checks, the grid (for a crop model: the localiser's search or the model's own
/// first pass, then the organ's box), the U-Net on it, and the checks that it found an organ
/// of the organ's size. Returns the grid, its segmentation and the U-Net's (logits, features).
async fn network_pass(
    model: &Model,
    scan: &ImageVolume,
    region: Region,
    device: &Device,
    timer: &mut Timer<'_>,
    progress: &mut impl Progress,
) -> Result<(GridMapping, LabelVolume, LogitsAndFeatures), ReconstructError> {
    if scan.dims.iter().any(|&n| n < 2) {
        return Err(ReconstructError::Scan(format!(
            "dimensions {:?}: a volume needs at least 2 voxels along every axis",
            scan.dims
        )));
    }
    if let Some(i) = scan.data.iter().position(|v| !v.is_finite()) {
        return Err(ReconstructError::Scan(format!(
            "voxel {i} is {} (NaN or infinite)",
            scan.data[i]
        )));
    }
    // A side hides the other half of the head from every pass, and the first look covers the
    // side kept: as if the scan had been cropped to that side.
    let one_side;
    let (scan, roi, kept) = match region {
        Region::Whole => (scan, None, None),
        Region::Box(user) => (scan, Some(user), None),
        Region::Side(side) => {
            if !model.one_of_a_pair() {
                return Err(ReconstructError::NotPaired(model.name().to_string()));
            }
            one_side = side::one_side(scan, side)?;
            (&one_side.scan, None, Some(one_side.kept))
        }
    };
    let pre = &model.meta.preprocessing;
    let mapping = match pre.crop {
        Crop::Full => model.first_mapping(scan, roi.or(kept))?,
        Crop::Labels => {
            progress.step("find region").await;
            // Without a box from the user, the localiser (if any) says where to look; inside
            // that box, or the user's, the model's own first pass finds the organ (the box is
            // the neighbourhood it was trained on).
            let (roi, first, seg) = match (&model.localiser, roi) {
                (Some(localiser), None) => {
                    let guess = localise(model, localiser, scan, kept, device).await?;
                    let (roi, first, seg) = recentre(model, scan, guess, device).await?;
                    (Some(roi), first, seg)
                }
                _ => {
                    let roi = roi.or(kept);
                    let first = model.first_mapping(scan, roi)?;
                    let (seg, _) = segment(model, scan, &first, device).await?;
                    match roi {
                        // A box larger than any the model was trained on (drawn loosely)
                        // makes its first pass mark too much, and a crop around those marks
                        // frames more than the organ: the marks only say where to look, and
                        // the model's own passes search there with a box of the organ's size,
                        // as after a localiser.
                        Some(user) if too_loose(model, &user) => {
                            let found = organ_box(&seg, scan).ok_or_else(|| not_found(model))?;
                            let guess = organ_sized(model, found);
                            let (roi, first, seg) = recentre(model, scan, guess, device).await?;
                            (Some(roi), first, seg)
                        }
                        _ => (roi, first, seg),
                    }
                }
            };
            timer.lap("find region");
            crop_mapping(model, scan, &seg, &first, roi)?
        }
    };
    progress.step("preprocess + u-net").await;
    let (segmentation, logits_features) = segment(model, scan, &mapping, device).await?;
    timer.lap("preprocess + u-net");
    if segmentation.data.iter().all(|&l| l == 0) {
        return Err(not_found(model));
    }
    // A whole-view model has had no first pass to check: what it marks must still be the
    // organ's size, or the template would be deformed into scattered noise.
    if pre.crop == Crop::Full {
        let found = organ_box(&segmentation, scan).ok_or_else(|| not_found(model))?;
        check_organ_size(model, found.extent().max_element(), MARKED)
            .map_err(|e| e.marking(&segmentation, &mapping, scan))?;
    }
    Ok((mapping, segmentation, logits_features))
}

/// The U-Net's segmentation of `scan` (looking in `region`) on the scan's own grid, with
/// no mesh: the grid found as [`reconstruct_async`] finds it, the class probabilities
/// resampled trilinearly onto the scan, then the argmax ([`Reconstruction::segmentation_on_scan`]).
/// It runs voxels-only weights too (every mesh loss weight 0 in training): a plain U-Net,
/// `printmesh eval`'s second voxel baseline.
pub async fn voxel_segmentation_async(
    model: &Model,
    scan: &ImageVolume,
    region: Region,
    device: &Device,
) -> Result<LabelVolume, ReconstructError> {
    let clock = || 0.0;
    let mut timer = Timer::new(&clock);
    let (mapping, _, (logits, _)) =
        network_pass(model, scan, region, device, &mut timer, &mut ()).await?;
    let probabilities = class_probabilities(logits, &mapping).await?;
    Ok(probabilities_to_scan(
        &probabilities,
        &mapping,
        scan.dims,
        scan.affine,
    ))
}

/// [`voxel_segmentation_async`] of the whole scan, blocking.
#[cfg(not(target_arch = "wasm32"))]
pub fn voxel_segmentation(
    model: &Model,
    scan: &ImageVolume,
    device: &Device,
) -> Result<LabelVolume, ReconstructError> {
    burn::tensor::read_sync(voxel_segmentation_async(model, scan, Region::Whole, device))
}

/// `mesh` with outward normals. The losses do not see the winding (Chamfer, and normal
/// consistency by |cos|), so a decoder may learn to carry the template through itself — the
/// hippocampus model trained on organ boxes moves each part across the other — and deliver
/// the right shape with every part turned inside out (all part volumes negative). Reversing
/// the winding of such a mesh restores it; a mesh with only some parts inverted is left as it
/// is, for the validity check to report.
fn outward(mut mesh: LabeledMesh) -> LabeledMesh {
    let volumes: Vec<f64> = mesh
        .classes
        .parts()
        .map(|p| enclosed_volume(&mesh.positions, &mesh.closed_surface_triangles(p)))
        .collect();
    if !volumes.is_empty() && volumes.iter().all(|&v| v < 0.0) {
        mesh.flip_orientation();
    }
    mesh
}

type LogitsAndFeatures = (Tensor<5>, Vec<Tensor<5>>);

/// Resamples and normalises the scan onto `mapping`'s grid and runs the U-Net: the argmax
/// labels on the grid, the logits and the decoder features.
async fn segment(
    model: &Model,
    scan: &ImageVolume,
    mapping: &GridMapping,
    device: &Device,
) -> Result<(LabelVolume, LogitsAndFeatures), ReconstructError> {
    let mut image = model
        .meta
        .preprocessing
        .resampling
        .resample(scan, mapping)
        .map_err(|e| ReconstructError::Scan(e.to_string()))?;
    normalise(&mut image, model.meta.preprocessing.normalisation);
    let [nx, ny, nz] = mapping.grid;
    let input: Tensor<5> =
        Tensor::from_data(TensorData::new(image.data, [1, 1, nz, ny, nx]), device);
    let out = model.net.unet.forward(input);
    let labels = out
        .logits
        .clone()
        .argmax(1)
        .into_data_async()
        .await
        .map_err(|e| ReconstructError::Device(e.to_string()))?;
    let labels: Vec<u16> = labels
        .iter::<i64>()
        .map(|l| l.clamp(0, u16::MAX as i64) as u16)
        .collect();
    let seg = LabelVolume::new(mapping.grid, labels, mapping.grid_to_world)
        .map_err(|e| ReconstructError::Scan(e.to_string()))?;
    Ok((seg, (out.logits, out.features)))
}

/// The softmax of the U-Net's logits `[1, C, z, y, x]` as one volume per class on
/// `mapping`'s grid (one read-back).
async fn class_probabilities(
    logits: Tensor<5>,
    mapping: &GridMapping,
) -> Result<Vec<ImageVolume>, ReconstructError> {
    let [_, classes, ..] = logits.dims();
    let data = burn::tensor::activation::softmax(logits, 1)
        .into_data_async()
        .await
        .map_err(|e| ReconstructError::Device(e.to_string()))?;
    let values: Vec<f32> = data
        .try_to_vec::<f32>()
        .map_err(|e| ReconstructError::Device(format!("{e:?}")))?;
    let voxels = mapping.grid.iter().product::<usize>();
    values
        .chunks_exact(voxels)
        .take(classes)
        .map(|p| {
            ImageVolume::new(mapping.grid, p.to_vec(), mapping.grid_to_world)
                .map_err(|e| ReconstructError::Scan(e.to_string()))
        })
        .collect()
}

fn scan_error(e: OrientationError) -> ReconstructError {
    ReconstructError::Scan(e.to_string())
}

fn not_found(model: &Model) -> ReconstructError {
    ReconstructError::NothingFound(model.name().to_string())
}

/// Where `localiser` (trained on whole fields of view) finds `model`'s organ in `scan` (its
/// field of view, or `field` when given: one side's): a box of the organ's mean size in
/// training (+ the crop margin) centred on the region it marks — the centre of a coarse pass's
/// marks is more reliable than their extent. Marks spanning a region far from the organ's size
/// are "not found".
async fn localise(
    model: &Model,
    localiser: &Model,
    scan: &ImageVolume,
    field: Option<WorldBox>,
    device: &Device,
) -> Result<WorldBox, ReconstructError> {
    let first = localiser.first_mapping(scan, field)?;
    let (seg, _) = segment(localiser, scan, &first, device).await?;
    let found = organ_box(&seg, scan).ok_or_else(|| not_found(model))?;
    check_organ_size(model, found.extent().max_element(), MARKED)
        .map_err(|e| e.marking(&seg, &first, scan))?;
    Ok(organ_sized(model, found))
}

/// A box of the organ's mean size in training (+ the crop margin) centred on `found`, or
/// `found` with the margin when the model records no sizes.
fn organ_sized(model: &Model, found: WorldBox) -> WorldBox {
    let pre = &model.meta.preprocessing;
    let sized = match pre.organ_size_mm {
        Some([lo, hi]) => {
            let (centre, half) = ((found.lo + found.hi) * 0.5, DVec3::splat((lo + hi) * 0.25));
            WorldBox {
                lo: centre - half,
                hi: centre + half,
            }
        }
        None => found,
    };
    sized.with_margin(pre.crop_margin)
}

/// How much larger than the largest box of its training a user's box may be before a
/// `crop: labels` model searches it as a region instead of framing the organ in it.
const LOOSE_BOX: f64 = 1.1;

/// Whether `roi` is larger than any box the model saw in training (the largest organ with the
/// crop margin on both sides, [`LOOSE_BOX`] times): only for isotropic crops of models that
/// record their organ sizes.
fn too_loose(model: &Model, roi: &WorldBox) -> bool {
    let pre = &model.meta.preprocessing;
    match (pre.resampling, pre.organ_size_mm) {
        (Resampling::Isotropic, Some([_, largest])) => {
            roi.extent().max_element() > LOOSE_BOX * largest * (1.0 + 2.0 * pre.crop_margin)
        }
        _ => false,
    }
}

/// Most first passes of [`recentre`]: a bound on its cost, each pass being one resampling and
/// one U-Net pass on the model's grid.
const MAX_RECENTRE_PASSES: usize = 6;

/// [`recentre`] stops when the centre moves less than this fraction of the box's largest
/// side (about one grid voxel at 32³).
const RECENTRE_TOLERANCE: f64 = 0.03;

/// The fine model's own search around the localiser's `guess`: its first pass runs in the
/// box, the box (size kept) moves to the centre of what it marked, until the centre stays put
/// ([`RECENTRE_TOLERANCE`]) or [`MAX_RECENTRE_PASSES`] have run. A coarse localiser lands near
/// the organ, not on it, and the fine model marks only what its box shows: on a box that cuts
/// the heart it marks the part inside, so one pass cannot recover the rest, while each
/// recentred pass shows more of it. Returns the last box, its grid and the segmentation on it.
async fn recentre(
    model: &Model,
    scan: &ImageVolume,
    guess: WorldBox,
    device: &Device,
) -> Result<(WorldBox, GridMapping, LabelVolume), ReconstructError> {
    let mut roi = guess;
    let half = roi.extent() * 0.5;
    let mut pass = 1;
    loop {
        let first = model.first_mapping(scan, Some(roi))?;
        let (seg, _) = segment(model, scan, &first, device).await?;
        let Some(found) = organ_box(&seg, scan) else {
            return Err(not_found(model));
        };
        let centre = (found.lo + found.hi) * 0.5;
        let moved = (centre - (roi.lo + roi.hi) * 0.5).length();
        if pass == MAX_RECENTRE_PASSES || moved < RECENTRE_TOLERANCE * roi.extent().max_element() {
            return Ok((roi, first, seg));
        }
        roi = WorldBox {
            lo: centre - half,
            hi: centre + half,
        };
        pass += 1;
    }
}

/// The grid of a `crop: labels` model's final pass: the organ its first pass (`seg` on
/// `first`, inside `roi` when given) found, with the crop margin.
fn crop_mapping(
    model: &Model,
    scan: &ImageVolume,
    seg: &LabelVolume,
    first: &GridMapping,
    roi: Option<WorldBox>,
) -> Result<GridMapping, ReconstructError> {
    let pre = &model.meta.preprocessing;
    match (pre.resampling, roi) {
        (Resampling::Isotropic, _) => {
            let found = organ_box(seg, scan).ok_or_else(|| not_found(model))?;
            check_organ_size(model, found.extent().max_element(), MARKED)
                .map_err(|e| e.marking(seg, first, scan))?;
            pre.resampling
                .mapping(scan, found.with_margin(pre.crop_margin), pre.grid)
        }
        // Inside a given box, the margin stays in world millimetres and may reach out of the
        // box (the organ's wall may touch it).
        (Resampling::Stretch, Some(_)) => {
            let region = foreground_box(seg, first, scan.dims).ok_or_else(|| not_found(model))?;
            GridMapping::of_world_box(
                scan,
                WorldBox::of_voxels(scan, region).with_margin(pre.crop_margin),
                pre.grid,
            )
        }
        (Resampling::Stretch, None) => {
            let region = foreground_box(seg, first, scan.dims).ok_or_else(|| not_found(model))?;
            GridMapping::world_aligned(
                scan,
                region.with_margin(pre.crop_margin, scan.dims),
                pre.grid,
            )
        }
    }
    .map_err(scan_error)
}

/// The world box (RAS mm, voxel edges) of the largest 26-connected component of the
/// predicted organ (every part together) on a world-aligned grid: a coarse first pass marks
/// stray voxels elsewhere too, and a box around all of them would frame half the body. The
/// box is cut to the scan's own: marks in the padding around a field of view that cuts the
/// organ off (a slab) say nothing about where it is.
fn organ_box(seg: &LabelVolume, scan: &ImageVolume) -> Option<WorldBox> {
    let organ: Vec<bool> = seg.data.iter().map(|&l| l != 0).collect();
    let c = components(seg.dims, &organ, Connectivity::TwentySix).ok()?;
    let largest = (0..c.sizes.len()).max_by_key(|&i| (c.sizes[i], std::cmp::Reverse(i)))?;
    let [nx, ny, _] = seg.dims;
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for (idx, _) in c
        .ids
        .iter()
        .enumerate()
        .filter(|&(_, &id)| id == largest as u32)
    {
        let g = DVec3::new(
            (idx % nx) as f64,
            ((idx / nx) % ny) as f64,
            (idx / (nx * ny)) as f64,
        );
        for corner in [g - DVec3::splat(0.5), g + DVec3::splat(0.5)] {
            let w = seg.affine.transform_point3(corner);
            lo = lo.min(w);
            hi = hi.max(w);
        }
    }
    WorldBox { lo, hi }.intersect(&WorldBox::of_voxels(scan, VoxelBox::all(scan.dims)))
}

/// What [`check_organ_size`] measures on a segmentation.
const MARKED: &str = "region the network marked";

/// A found region (or the mesh made of it) is the organ only if its largest side, `size_mm`,
/// lies within half to twice the sizes seen in training
/// ([`crate::weights::PreprocessingMeta::organ_size_mm`]); otherwise the network latched onto
/// something else and the template was, or would be, deformed into noise.
fn check_organ_size(
    model: &Model,
    size_mm: f64,
    what: &'static str,
) -> Result<(), ReconstructError> {
    let Some([lo, hi]) = model.meta.preprocessing.organ_size_mm else {
        return Ok(());
    };
    if !(0.5 * lo..=2.0 * hi).contains(&size_mm) {
        return Err(ReconstructError::RegionImplausible {
            organ: model.name().to_string(),
            what,
            size_mm,
            trained_mm: [lo, hi],
            marked: None,
        });
    }
    Ok(())
}

/// The largest side of the box around `positions` (mm).
fn extent_mm(positions: &[Vec3]) -> f64 {
    let (lo, hi) = positions.iter().fold(
        (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
        |(lo, hi), &p| (lo.min(p), hi.max(p)),
    );
    f64::from((hi - lo).max_element())
}

/// The scan-voxel box covering every foreground voxel of a grid segmentation.
fn foreground_box(seg: &LabelVolume, map: &GridMapping, dims: [usize; 3]) -> Option<VoxelBox> {
    let grid_box = VoxelBox::of_labels(seg)?;
    let corner = |c: [usize; 3], side: f64| DVec3::from_array(c.map(|v| v as f64 + side));
    // The grid box's voxel edges mapped into scan voxel coordinates (not the world).
    let WorldBox { lo, hi } = WorldBox::spanned(
        map.grid_to_scan_voxel,
        corner(grid_box.lo, -0.5),
        corner(grid_box.hi, 0.5),
    );
    let clip = |x: f64, a: usize| (x.round().max(0.0) as usize).min(dims[a] - 1);
    Some(VoxelBox {
        lo: std::array::from_fn(|a| clip(lo[a], a)),
        hi: std::array::from_fn(|a| clip(hi[a], a)),
    })
}

/// `[1, V, 3]` tensor → host positions, refusing non-finite values.
async fn read_positions(t: Tensor<3>) -> Result<Vec<Vec3>, ReconstructError> {
    let data = t
        .into_data_async()
        .await
        .map_err(|e| ReconstructError::Device(e.to_string()))?;
    let flat: Vec<f32> = data.iter::<f32>().collect();
    if flat.iter().any(|v| !v.is_finite()) {
        return Err(ReconstructError::NonFinite("decoder"));
    }
    Ok(flat.chunks_exact(3).map(Vec3::from_slice).collect())
}

struct Timer<'a> {
    clock: &'a dyn Fn() -> f64,
    last: f64,
    laps: Vec<Timing>,
}

impl<'a> Timer<'a> {
    fn new(clock: &'a dyn Fn() -> f64) -> Self {
        Self {
            last: clock(),
            clock,
            laps: Vec::new(),
        }
    }

    fn lap(&mut self, step: &'static str) {
        let now = (self.clock)();
        self.laps.push(Timing {
            step,
            seconds: now - self.last,
        });
        self.last = now;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::template::Organ;

    fn part_volumes(mesh: &LabeledMesh) -> Vec<f64> {
        mesh.quality().parts.iter().map(|p| p.volume).collect()
    }

    #[test]
    fn a_region_is_a_box_or_a_side_never_both() {
        let b = WorldBox::parse("0,0,0,1,2,3").unwrap();
        assert_eq!(Region::of(None, None), Ok(Region::Whole));
        assert_eq!(Region::of(Some(b), None), Ok(Region::Box(b)));
        assert_eq!(
            Region::of(None, Some(Side::Left)),
            Ok(Region::Side(Side::Left))
        );
        let e = Region::of(Some(b), Some(Side::Right)).unwrap_err();
        assert!(e.to_string().contains("not both"), "{e}");
    }

    #[test]
    fn an_everted_mesh_is_turned_outward_and_a_partly_inverted_one_is_left_alone() {
        let template = Template::preset(Organ::Hippocampus, 1).unwrap().mesh;
        let before = part_volumes(&template);
        assert!(before.iter().all(|&v| v > 0.0), "{before:?}");

        // Every face wound inwards: the same shape with every volume negative.
        let mut everted = template.clone();
        everted.flip_orientation();
        assert!(part_volumes(&everted).iter().all(|&v| v < 0.0));
        let fixed = outward(everted);
        assert_eq!(fixed.triangles, template.triangles);
        assert!(fixed.quality().is_valid(), "{:?}", fixed.quality());

        // Only the anterior part's own faces reversed: not an eversion, so not touched.
        let mut partial = template.clone();
        let anterior = partial.classes.parts().next().unwrap();
        for (t, c) in partial.triangles.iter_mut().zip(&partial.face_class) {
            if *c == anterior {
                t.swap(1, 2);
            }
        }
        let kept = outward(partial.clone());
        assert_eq!(kept.triangles, partial.triangles);
        // A correct mesh is returned as it is.
        assert_eq!(outward(template.clone()).triangles, template.triangles);
    }
}
