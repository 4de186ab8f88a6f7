//! Synthetic phantoms: procedural heart, hippocampus and lung volumes with exact part labels
//! and a CT- or MRI-like image: the project's default training and test data.
//!
//! A phantom is built in four steps, each from its own random stream of the seed:
//! 1. anatomy — the organ's parts as implicit shapes in a canonical frame (mm, patient axes),
//!    with random sizes (`heart.rs`, `hippocampus.rs`, `lungs.rs`);
//! 2. pose and scan geometry — a random rotation and translation, a random anisotropic voxel
//!    spacing whose field of view holds the organ, optional axis flips in the affine;
//! 3. shape variation — a smooth low-frequency random displacement (B-spline, a few mm) applied
//!    to every sample point, so parts deform together and their shared walls stay shared;
//! 4. image — tissue classes → intensities, blur, bias, noise (`image.rs`), or, with
//!    `random_appearance`, a SynthSeg-style random contrast (also `image.rs`).
//!
//! With `context` > 1 the field of view is larger than the organ, the organ sits at a random
//! place in it, and a body outline (torso or head, `body.rs`) closes the organ's surroundings
//! with skin, fat, muscle, ribs or skull and air outside.
//!
//! World coordinates are RAS+ millimetres as NIfTI/nibabel define them: +x is the patient's
//! RIGHT, +y anterior, +z superior (so the left lung and the left ventricle lie at smaller x).
//! Labels are 1..=P in the order of the template preset's parts, 0 is background.
//!
//! Everything is deterministic: ChaCha8 streams and only IEEE-exact f64 arithmetic in a fixed
//! order (see `shape.rs`), so a seed gives the same bytes on every platform.

mod body;
mod distractors;
mod heart;
mod hippocampus;
mod image;
mod lungs;
mod shape;

use glam::{DMat3, DMat4, DVec3, DVec4};
use serde::{Deserialize, Serialize};

use crate::surface::{Connectivity, components};
use crate::template::Organ;
use crate::volume::preprocess::VoxelBox;
use crate::volume::{ImageVolume, LabelVolume, Volume};
pub use image::{Modality, Tissue};
use shape::{Aabb, Rng, SplineField};

/// (label value, part name) of the heart phantom: left and right ventricle and atrium.
pub const HEART_PARTS: [(u16, &str); 4] = [(1, "LV"), (2, "RV"), (3, "LA"), (4, "RA")];
/// (label value, part name) of the hippocampus phantom: head, and body with tail.
pub const HIPPOCAMPUS_PARTS: [(u16, &str); 2] = [(1, "anterior"), (2, "posterior")];
/// (label value, part name) of the lungs phantom: right lower, middle, upper lobe; left lower,
/// upper lobe.
pub const LUNG_PARTS: [(u16, &str); 5] = [(1, "LR"), (2, "MR"), (3, "UR"), (4, "LL"), (5, "UL")];

/// What each organ's phantom is: its parts (label values in the template preset's order) and
/// its defaults.
pub trait OrganPhantom {
    /// Label value and name of every part, in the template preset's order.
    fn parts(self) -> &'static [(u16, &'static str)];
    /// Grid used when `PhantomOptions::grid` is `None`.
    fn default_grid(self) -> [usize; 3];
    /// Modality used when `PhantomOptions::modality` is `None`.
    fn default_modality(self) -> Modality;
}

impl OrganPhantom for Organ {
    fn parts(self) -> &'static [(u16, &'static str)] {
        match self {
            Organ::Heart => &HEART_PARTS,
            Organ::Hippocampus => &HIPPOCAMPUS_PARTS,
            Organ::Lungs => &LUNG_PARTS,
        }
    }

    fn default_grid(self) -> [usize; 3] {
        organ_spec(self).grid
    }

    fn default_modality(self) -> Modality {
        organ_spec(self).modality
    }
}

fn organ_spec(organ: Organ) -> &'static Spec {
    match organ {
        Organ::Heart => &heart::SPEC,
        Organ::Hippocampus => &hippocampus::SPEC,
        Organ::Lungs => &lungs::SPEC,
    }
}

/// Options of [`generate`]. `None` fields take the organ's defaults (documented on each field);
/// missing JSON fields take [`PhantomOptions::default`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PhantomOptions {
    /// Voxels per axis; default 96³ for heart and lungs, 48³ for the hippocampus. Each axis
    /// must lie in 16..=1024 and the total at most 2²⁶ voxels.
    pub grid: Option<[usize; 3]>,
    /// Voxel size (mm) per voxel axis. Default: random, in-plane chosen so the organ (plus
    /// margins for pose and deformation) fills 87–100 % of the field of view, so it scales as
    /// 1/grid (at 96³: heart ~1.9–2.1 mm, lungs ~3.7–4.1 mm; at 48³ hippocampus ~1.1–1.4 mm),
    /// and slices (third axis) thicker by a random factor: heart 1.2–2×, lungs 1–1.5×,
    /// hippocampus 1–1.4×; with `context` > 1 the field of view is that much larger and the
    /// voxels with it. The anatomy in world space does not depend on the grid.
    pub spacing: Option<[f64; 3]>,
    /// The image's modality. Default: CT for heart and lungs, MRI for the hippocampus.
    pub modality: Option<Modality>,
    /// Standard deviation of the added noise in image units (HU for CT); default 20 HU for CT,
    /// 16 for MRI (2 % of white matter). 0 disables noise.
    pub noise: Option<f64>,
    /// Partial-volume blur: Gaussian σ in voxels along each voxel axis (so thick slices blur
    /// more in mm, as they do in a scanner). Default 0.8; 0 disables it; at most 8.
    pub blur: f64,
    /// Multiplicative bias field: approximate standard deviation of its log gain; default 0.1
    /// for MRI, 0 for CT.
    pub bias: Option<f64>,
    /// Relative per-case jitter of tissue intensities (contrast timing, calibration). Default
    /// 0.08; at most 0.5.
    pub intensity_jitter: f64,
    /// Scale of the random shape deformation (1 = the organ's default of a few mm, 0 = none).
    /// Default 1; at most 3.
    pub deformation: f64,
    /// Largest random rotation (degrees) about a random axis; default 15 (lungs 5: patients lie
    /// straight, the heart and the head vary more).
    pub max_rotation_deg: Option<f64>,
    /// Largest random translation per axis (mm); default 10 (hippocampus 4, lungs 15).
    pub max_translation_mm: Option<f64>,
    /// Store voxel axis a reversed (negative affine column), as scanners that write LPS do.
    /// The anatomy in world coordinates is unchanged; only the voxel order and affine are.
    /// Default: no flips.
    pub flip_axes: [bool; 3],
    /// How much body to show around the organ: 1 (the default) gives a field of view that the
    /// organ fills (see `spacing`) and surroundings that go on to its edges; above 1, the case
    /// is a piece of a body, as a real scan is. Per axis the field of view is then the organ's
    /// (with its margins for pose and deformation) times a factor drawn uniformly in
    /// [1, context], the organ lies at a uniformly random place in it, and a body outline
    /// closes its surroundings, with air outside:
    /// - heart: a torso, an elliptic cylinder with subcutaneous fat (8–25 mm), muscle
    ///   (thicker behind the spine) and a rib cage (12 oblique ribs ~9 mm thick, 20–28 mm
    ///   apart, cortical bone around marrow; sternum in front) around the thoracic cavity,
    ///   which keeps the phantom's lung, spine, aorta and liver. Its back lies behind the
    ///   spine and its front before the chest wall line, so the antero-posterior semi-axis
    ///   follows from the heart phantom (~130–150 mm); left-right 130–180 mm, at least 1.15×
    ///   that, widened where the heart needs room;
    /// - hippocampus: a head, an ellipsoid (~70–80 × 85–100 × 65–75 mm semi-axes) of scalp
    ///   (4–8 mm, fat over muscle), skull (5–8 mm, tables around marrow diploe), CSF and a
    ///   cortical grey ribbon over the brain, placed so the hippocampus lies in the medial
    ///   temporal lobe (25–30 mm from the midline, 15–22 mm below and a little in front of the
    ///   head's centre);
    /// - lungs: the phantom already has a body outline, chest wall, ribs and sternum; only the
    ///   field of view and the placement change.
    ///
    /// The labels are the same shapes as with context 1 (only background tissue changes); with
    /// `spacing` given, the field of view is what the grid gives (it must still hold the
    /// organ) and the organ lies at a random place in it. Range [1, 4].
    pub context: f64,
    /// Probability that a case's image is drawn with a random appearance instead of the
    /// modality's scanner model, as SynthSeg does (Billot et al. 2023): every tissue class a
    /// mean intensity uniform in [0, 1000] and a per-voxel Gaussian texture of standard
    /// deviation uniform in [0, 25]; blur σ uniform in [0.3, 2] voxels per axis; a bias field
    /// of strength uniform in [0, 0.3]; Gaussian noise of standard deviation uniform in
    /// [0, 25]; then the image is rescaled to [0, 1] by its minimum and maximum, raised to the
    /// power exp(N(0, 0.25²)) and scaled to [0, 1000]. `noise`, `blur`, `bias` and
    /// `intensity_jitter` do not apply to such a case; labels and tissues are unchanged.
    /// [`Phantom::random_appearance`] tells which a case got. Default 0 (never); range [0, 1].
    pub random_appearance: f64,
    /// How much wider than the organ's default the anatomy varies between cases: the
    /// half-widths of the shape draws around their centres are multiplied by it. Heart: the
    /// overall size (default ±8 %), the long axis's elevation and azimuth (±6°), the chambers'
    /// relative sizes (±5–7 %) and the tilt of the base plane; real hearts vary more than
    /// that (dilated atria, a horizontal or vertical heart), so a model meant for real scans is
    /// trained wider. 1 (the default) keeps every case's bytes; range [1, 2.5] (wider, the
    /// smallest right atria stop reaching the tilted base plane and the tricuspid wall
    /// vanishes; a case that loses a template wall is refused, `PhantomError::WallMissing`);
    /// only the heart implements it (other organs refuse a value above 1).
    pub anatomy_variation: f64,
    /// Probability that a case is drawn with the other modality's scanner model (CT ↔ MRI)
    /// instead of `modality`'s: a heart model trained on CT angiograms then also sees
    /// bright-blood MR, where fat is nearly as bright as blood and the myocardium dark. Noise
    /// and bias take that modality's defaults unless given. [`Phantom::modality`] tells which
    /// a case got. Default 0 (never, and no draw: every case keeps its bytes); range [0, 1].
    pub other_modality: f64,
    /// Probability that a case gets distractors: 8–24 blobs (ellipsoids, 10–50 mm semi-axes)
    /// and tubes (4–15 mm radius, 40–150 mm long) of blood, myocardium, fat, liver, muscle,
    /// marrow or fluid, placed at random in the body (never in the air around it) and clear of the
    /// organ's box, as a real field of view holds vessels, bowel and other organs that look like
    /// the organ at a coarse resolution (`distractors.rs`). Labels and the organ's
    /// neighbourhood are unchanged. Default 0 (never, and no draw: every case keeps its bytes);
    /// range [0, 1].
    pub distractors: f64,
    /// Probability that a case's field of view is a slab: along one voxel axis, drawn at
    /// random, it ends one voxel plus 0–4 mm past the organ's labels on either side (never
    /// beyond the field of view it had), as a slab acquisition does. The sagittal cardiac MR
    /// of `results/real/` is 91 mm wide with the heart touching both faces, so the organ's box
    /// with its margin, and most of a whole-field view, lie outside the scan. The other axes
    /// and every voxel kept are unchanged. Default 0 (never, and no draw: every case keeps its
    /// bytes); range [0, 1].
    pub slab: f64,
}

impl Default for PhantomOptions {
    fn default() -> Self {
        Self {
            grid: None,
            spacing: None,
            modality: None,
            noise: None,
            blur: 0.8,
            bias: None,
            intensity_jitter: 0.08,
            deformation: 1.0,
            max_rotation_deg: None,
            max_translation_mm: None,
            flip_axes: [false; 3],
            context: 1.0,
            random_appearance: 0.0,
            anatomy_variation: 1.0,
            other_modality: 0.0,
            distractors: 0.0,
            slab: 0.0,
        }
    }
}

/// A generated case: image and labels on the same grid (same affine), plus the tissue class of
/// every voxel (`Tissue as u8`), which tells what the image shows where.
#[derive(Clone, Debug, PartialEq)]
pub struct Phantom {
    /// The synthetic scan (HU for CT, arbitrary units for MRI), world in RAS mm.
    pub image: ImageVolume,
    /// Exact part labels: 0 background, `k + 1` the preset's part `k`.
    pub labels: LabelVolume,
    /// Tissue class of every voxel ([`Tissue`] as `u8`).
    pub tissue: Volume<u8>,
    /// (label value, part name) in the template preset's order.
    pub parts: Vec<(u16, &'static str)>,
    /// The image's modality.
    pub modality: Modality,
    /// Whether the image was drawn with a random (SynthSeg-style) appearance, see
    /// [`PhantomOptions::random_appearance`]; then its values lie in [0, 1000] whatever the
    /// modality.
    pub random_appearance: bool,
}

/// What was wrong with a request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PhantomError {
    /// An axis outside [`MIN_GRID`]..=[`MAX_GRID`], or more than [`MAX_VOXELS`] voxels.
    #[error("invalid grid {grid:?}: {reason}")]
    InvalidGrid {
        /// The grid asked for.
        grid: [usize; 3],
        /// Which limit it breaks.
        reason: String,
    },
    /// An option outside its range (ranges on [`PhantomOptions`]' fields).
    #[error("invalid option `{name}`: {reason}")]
    InvalidOption {
        /// The option's field name.
        name: &'static str,
        /// The value and its allowed range.
        reason: String,
    },
    /// The `spacing` given makes a field of view too small for the organ.
    #[error(
        "the field of view {fov:?} mm is too small for the {organ} (needs at least {needed:?} mm): enlarge `grid` or `spacing`, or leave `spacing` unset"
    )]
    FieldOfView {
        /// The organ's name.
        organ: &'static str,
        /// The field of view per axis, mm.
        fov: [f64; 3],
        /// What the organ, its pose and deformation need, mm.
        needed: [f64; 3],
    },
    /// A part has no voxel left on this grid.
    #[error(
        "the grid is too coarse for the {organ}: part {part} vanished; use more voxels per axis"
    )]
    TooCoarse {
        /// The organ's name.
        organ: &'static str,
        /// The part that vanished.
        part: &'static str,
    },
    /// Two parts that share a wall in the organ's template do not touch in this case (a draw
    /// at the edge of a widened `anatomy_variation`, or a grid too coarse for a thin contact):
    /// a case that would teach, or test, a topology the template does not have.
    #[error(
        "the {organ} phantom of seed {seed} has no {wall} wall, which its template has: use another seed, a smaller anatomy_variation or a finer grid"
    )]
    WallMissing {
        /// The organ's name.
        organ: &'static str,
        /// The seed of the case.
        seed: u64,
        /// The wall, as `A|B` (part names).
        wall: String,
    },
    /// The generated volumes are inconsistent (a bug).
    #[error("internal error: {0}")]
    Internal(String),
}

/// Fewest voxels per axis of a phantom grid.
pub const MIN_GRID: usize = 16;
/// Most voxels per axis: [`crate::limits::MAX_PHANTOM_GRID_SIDE`].
pub const MAX_GRID: usize = crate::limits::MAX_PHANTOM_GRID_SIDE.usize();
/// Most voxels in all (2²⁶, 256 MiB of f32 image), so a request cannot exhaust memory:
/// [`crate::limits::MAX_PHANTOM_VOXELS`].
pub const MAX_VOXELS: usize = crate::limits::MAX_PHANTOM_VOXELS.usize();

/// Synthesises one case of `organ` from `seed`.
pub fn generate(
    organ: Organ,
    seed: u64,
    options: &PhantomOptions,
) -> Result<Phantom, PhantomError> {
    generate_with_stats(organ, seed, options).map(|(p, _)| p)
}

/// Per-organ constants.
pub(crate) struct Spec {
    pub grid: [usize; 3],
    pub modality: Modality,
    /// B-spline knot spacing (mm) and control-point σ (mm) of the shape deformation.
    pub deform_step: f64,
    pub deform_sigma: f64,
    /// Slice spacing / in-plane spacing range.
    pub slice_ratio: (f64, f64),
    pub max_rotation_deg: f64,
    pub max_translation_mm: f64,
    /// Empty margin (mm) between the labelled parts and the edge of the field of view.
    pub margin_mm: f64,
}

/// An organ model: implicit parts in a canonical frame.
pub(crate) trait OrganModel {
    /// Canonical-frame box that holds every labelled part.
    fn bounds(&self) -> Aabb;
    /// Canonical axes → patient (RAS) axes before the random pose.
    fn orientation(&self) -> DMat3;
    /// World-axis box of the labelled parts after rotating the canonical frame by `rot` about
    /// its origin (sizes the field of view). The default rotates the `bounds` box, which can
    /// be loose; organs override it with their primitives.
    fn extent(&self, rot: &DMat3) -> Aabb {
        self.bounds().rotated(rot)
    }
    /// Label and tissue at canonical point `q`; `w` is the same point in patient axes, from
    /// the canonical origin, with the random pose's translation but not its rotation (for
    /// surroundings that do not turn with the organ, like the spine).
    fn classify(&self, q: DVec3, w: DVec3) -> (u16, Tissue);
    /// `classify` when a body outline surrounds the organ: the same labels and, near the organ,
    /// the same tissue; surroundings that are only modelled near the organ (the hippocampus'
    /// cortical folding) may be extended further. Default: `classify`.
    fn classify_in_body(&self, q: DVec3, w: DVec3) -> (u16, Tissue) {
        self.classify(q, w)
    }
    /// The body outline around the organ (`PhantomOptions::context` > 1), drawn from `rng`;
    /// `extent` is the box of the labelled parts in patient axes (as `extent` gives it for the
    /// pose). Default: none (the organ's surroundings already end in a body, or go on).
    fn body(&self, _rng: &mut Rng, _extent: &Aabb) -> Option<body::Body> {
        None
    }
    /// Voxel-level fix-ups (enforced gaps, fissure lines); returns voxels relabelled.
    fn finish(&self, _grid: &Grid, _labels: &mut [u16], _tissue: &mut [u8]) -> usize {
        0
    }
}

/// The sampling grid: dimensions and the world coordinate of every voxel centre along each
/// axis (the affine is diagonal up to flips).
pub(crate) struct Grid {
    pub dims: [usize; 3],
    pub axes: [Vec<f64>; 3],
}

impl Grid {
    pub fn len(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    /// Offsets of the 6 face neighbours of voxel `idx` that lie inside the grid.
    pub fn face_neighbours(&self, idx: usize) -> impl Iterator<Item = usize> + use<> {
        let [nx, ny, nz] = self.dims;
        let (i, j, k) = (idx % nx, (idx / nx) % ny, idx / (nx * ny));
        let plane = nx * ny;
        let cand = [
            (i > 0).then(|| idx - 1),
            (i + 1 < nx).then(|| idx + 1),
            (j > 0).then(|| idx - nx),
            (j + 1 < ny).then(|| idx + nx),
            (k > 0).then(|| idx - plane),
            (k + 1 < nz).then(|| idx + plane),
        ];
        cand.into_iter().flatten()
    }

    /// The up-to-26 neighbours of voxel `idx` (faces, edges, corners).
    pub fn all_neighbours(&self, idx: usize) -> impl Iterator<Item = usize> + use<> {
        let [nx, ny, nz] = self.dims;
        let (i, j, k) = (idx % nx, (idx / nx) % ny, idx / (nx * ny));
        (0..27usize).filter_map(move |c| {
            let (di, dj, dk) = (
                (c % 3) as isize - 1,
                ((c / 3) % 3) as isize - 1,
                (c / 9) as isize - 1,
            );
            if c == 13 {
                return None;
            }
            let (a, b, e) = (i as isize + di, j as isize + dj, k as isize + dk);
            if a < 0 || b < 0 || e < 0 || a >= nx as isize || b >= ny as isize || e >= nz as isize {
                return None;
            }
            Some(a as usize + nx * (b as usize + ny * e as usize))
        })
    }
}

/// Counters a test can check: how much the voxel-level fix-ups had to change.
#[derive(Clone, Copy, Debug, Default)]
#[cfg_attr(not(test), allow(dead_code))]
pub(crate) struct Stats {
    /// Voxels relabelled by the organ's `finish` (enforced gaps).
    pub fixed: usize,
    /// Voxels dropped because they were not in their part's largest 6-connected component.
    pub islands: usize,
}

fn invalid(name: &'static str, reason: impl Into<String>) -> PhantomError {
    PhantomError::InvalidOption {
        name,
        reason: reason.into(),
    }
}

fn check_range(name: &'static str, v: f64, lo: f64, hi: f64) -> Result<f64, PhantomError> {
    if !v.is_finite() || v < lo || v > hi {
        return Err(invalid(
            name,
            format!("{v} is not a finite number in [{lo}, {hi}]"),
        ));
    }
    Ok(v)
}

pub(crate) fn generate_with_stats(
    organ: Organ,
    seed: u64,
    options: &PhantomOptions,
) -> Result<(Phantom, Stats), PhantomError> {
    let spec = organ_spec(organ);
    let dims = options.grid.unwrap_or(spec.grid);
    for &d in &dims {
        if !(MIN_GRID..=MAX_GRID).contains(&d) {
            return Err(PhantomError::InvalidGrid {
                grid: dims,
                reason: format!(
                    "each axis needs {MIN_GRID}..={MAX_GRID} voxels (printmesh::limits::{})",
                    crate::limits::MAX_PHANTOM_GRID_SIDE.name
                ),
            });
        }
    }
    let total = dims[0] * dims[1] * dims[2];
    if total > MAX_VOXELS {
        return Err(PhantomError::InvalidGrid {
            grid: dims,
            reason: format!(
                "{total} voxels exceed the limit of {MAX_VOXELS} (printmesh::limits::{})",
                crate::limits::MAX_PHANTOM_VOXELS.name
            ),
        });
    }
    let modality = options.modality.unwrap_or(spec.modality);
    // Given noise and bias are checked here; their defaults follow each case's modality.
    let noise = options
        .noise
        .map(|v| check_range("noise", v, 0.0, 1e4))
        .transpose()?;
    let blur = check_range("blur", options.blur, 0.0, 8.0)?;
    let bias = options
        .bias
        .map(|v| check_range("bias", v, 0.0, 1.0))
        .transpose()?;
    let jitter = check_range("intensity_jitter", options.intensity_jitter, 0.0, 0.5)?;
    let deformation = check_range("deformation", options.deformation, 0.0, 3.0)?;
    let max_rot = check_range(
        "max_rotation_deg",
        options.max_rotation_deg.unwrap_or(spec.max_rotation_deg),
        0.0,
        180.0,
    )?;
    let max_trans = check_range(
        "max_translation_mm",
        options
            .max_translation_mm
            .unwrap_or(spec.max_translation_mm),
        0.0,
        500.0,
    )?;
    if let Some(s) = options.spacing {
        for v in s {
            check_range("spacing", v, 0.01, 100.0)?;
        }
    }
    let context = check_range("context", options.context, 1.0, 4.0)?;
    let random_appearance = check_range("random_appearance", options.random_appearance, 0.0, 1.0)?;
    let other_modality = check_range("other_modality", options.other_modality, 0.0, 1.0)?;
    let distractors = check_range("distractors", options.distractors, 0.0, 1.0)?;
    let slab = check_range("slab", options.slab, 0.0, 1.0)?;
    let variation = check_range("anatomy_variation", options.anatomy_variation, 1.0, 2.5)?;
    if variation > 1.0 && organ != Organ::Heart {
        return Err(invalid(
            "anatomy_variation",
            format!(
                "{variation} asks for wider anatomy, which only the heart phantom implements, not the {}",
                organ.name()
            ),
        ));
    }

    let r = Resolved {
        modality,
        noise,
        blur,
        bias,
        jitter,
        deformation,
        max_rot,
        max_trans,
        context,
        random_appearance,
        other_modality,
        distractors,
        slab,
    };
    // Anatomy has stream 0; pose, deformation, contrast, bias and noise have their own (1–5);
    // context placement (6), the body outline (7), the random appearance (8–11), the other
    // modality (12), the distractors (13) and the slab (14) are drawn only when asked for, so
    // that cases without them keep their bytes.
    let mut rng = Rng::new(seed, 0);
    match organ {
        Organ::Heart => build(
            &heart::Heart::sample(&mut rng, variation),
            organ,
            seed,
            dims,
            options,
            r,
        ),
        Organ::Hippocampus => build(
            &hippocampus::Hippocampus::sample(&mut rng),
            organ,
            seed,
            dims,
            options,
            r,
        ),
        Organ::Lungs => build(
            &lungs::Lungs::sample(&mut rng),
            organ,
            seed,
            dims,
            options,
            r,
        ),
    }
}

/// Validated option values.
#[derive(Clone, Copy)]
struct Resolved {
    modality: Modality,
    /// As given (checked); `None` takes the case's modality's default.
    noise: Option<f64>,
    blur: f64,
    /// As given (checked); `None` takes the case's modality's default.
    bias: Option<f64>,
    jitter: f64,
    deformation: f64,
    max_rot: f64,
    max_trans: f64,
    context: f64,
    random_appearance: f64,
    other_modality: f64,
    distractors: f64,
    slab: f64,
}

impl Resolved {
    /// This case's scanner model: stream 12 decides whether it takes the other modality
    /// (drawn only when `other_modality` asks for it); noise and bias not given take that
    /// modality's defaults.
    fn case_image(&self, seed: u64) -> image::ImageParams {
        let other = self.other_modality > 0.0 && Rng::new(seed, 12).unit() < self.other_modality;
        let modality = if other {
            self.modality.other()
        } else {
            self.modality
        };
        image::ImageParams {
            modality,
            noise: self.noise.unwrap_or(modality.default_noise()),
            blur_voxels: self.blur,
            bias: self.bias.unwrap_or(modality.default_bias()),
            jitter: self.jitter,
        }
    }
}

fn build<O: OrganModel>(
    anatomy: &O,
    organ: Organ,
    seed: u64,
    dims: [usize; 3],
    options: &PhantomOptions,
    r: Resolved,
) -> Result<(Phantom, Stats), PhantomError> {
    let spec = organ_spec(organ);
    // Pose: canonical → world rotation (random pose × the organ's anatomical orientation).
    let mut rng_pose = Rng::new(seed, 1);
    let rot = shape::random_rotation(&mut rng_pose, r.max_rot) * anatomy.orientation();
    // The organ centre (placed at organ_centre in world) is the centre of its rotated extent.
    let extent = anatomy.extent(&rot);
    let pivot = extent.centre();
    let half = (extent.max - extent.min) * 0.5;
    let t = DVec3::new(
        rng_pose.around(0.0, r.max_trans),
        rng_pose.around(0.0, r.max_trans),
        rng_pose.around(0.0, r.max_trans),
    );
    let organ_centre = DVec3::new(
        rng_pose.around(0.0, 40.0),
        rng_pose.around(0.0, 40.0),
        rng_pose.around(0.0, 40.0),
    );
    let zoom = rng_pose.range(1.0, 1.15);
    let ratio = rng_pose.range(spec.slice_ratio.0, spec.slice_ratio.1);

    // Displacements never exceed 3σ (clamped controls, partition of unity).
    let sigma = spec.deform_sigma * r.deformation;
    let needed = (half + t.abs() + DVec3::splat(3.0 * sigma + spec.margin_mm)) * 2.0;
    let n = DVec3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64);
    // Context: a larger field of view (when the spacing is not given) and a random place in it.
    let mut rng_context = (r.context > 1.0).then(|| Rng::new(seed, 6));
    let wanted = match rng_context.as_mut() {
        Some(rng) => DVec3::new(
            needed.x * rng.range(1.0, r.context),
            needed.y * rng.range(1.0, r.context),
            needed.z * rng.range(1.0, r.context),
        ),
        None => needed,
    };
    let spacing = match options.spacing {
        Some(s) => {
            let s = DVec3::from_array(s);
            let fov = s * n;
            if fov.x < needed.x || fov.y < needed.y || fov.z < needed.z {
                return Err(PhantomError::FieldOfView {
                    organ: organ.name(),
                    fov: fov.to_array(),
                    needed: needed.to_array(),
                });
            }
            s
        }
        None => {
            let in_plane = (wanted.x / n.x).max(wanted.y / n.y) * zoom;
            DVec3::new(in_plane, in_plane, (in_plane * ratio).max(wanted.z / n.z))
        }
    };

    // Voxel centres: the volume is centred at organ_centre − t, moved with context so that the
    // organ's `needed` box lies anywhere in the field of view.
    let vol_centre = match rng_context.as_mut() {
        Some(rng) => {
            let slack = (spacing * n - needed).max(DVec3::ZERO) * 0.5;
            let offset = DVec3::new(
                rng.around(0.0, slack.x),
                rng.around(0.0, slack.y),
                rng.around(0.0, slack.z),
            );
            organ_centre - t - offset
        }
        None => organ_centre - t,
    };
    let sign = options.flip_axes.map(|f| if f { -1.0 } else { 1.0 });
    let axes: [Vec<f64>; 3] = [0, 1, 2].map(|a| {
        (0..dims[a])
            .map(|i| {
                vol_centre[a] + (i as f64 - (dims[a] as f64 - 1.0) * 0.5) * spacing[a] * sign[a]
            })
            .collect()
    });
    let affine = DMat4::from_cols(
        DVec4::new(spacing.x * sign[0], 0.0, 0.0, 0.0),
        DVec4::new(0.0, spacing.y * sign[1], 0.0, 0.0),
        DVec4::new(0.0, 0.0, spacing.z * sign[2], 0.0),
        DVec4::new(axes[0][0], axes[1][0], axes[2][0], 1.0),
    );
    let grid = Grid { dims, axes };

    // Shape variation: the lattice covers the organ's box (not the field of view), so the
    // anatomy in world space is the same whatever the grid or spacing; beyond it the field
    // extends smoothly.
    let organ_box = Aabb {
        min: organ_centre - needed * 0.5,
        max: organ_centre + needed * 0.5,
    };
    let mut rng_def = Rng::new(seed, 2);
    let field = SplineField::random(&mut rng_def, organ_box, spec.deform_step, sigma);
    let body = (r.context > 1.0)
        .then(|| anatomy.body(&mut Rng::new(seed, 7), &extent))
        .flatten();
    // Distractors: stream 13 decides, then draws them in the field of view.
    let distractors = (r.distractors > 0.0)
        .then(|| {
            let mut rng = Rng::new(seed, 13);
            // The voxel centres' box (an axis may run downwards when flipped).
            let (first, last) = (
                DVec3::from_array(grid.axes.each_ref().map(|a| a[0])),
                DVec3::from_array(grid.axes.each_ref().map(|a| a[a.len() - 1])),
            );
            let fov = Aabb {
                min: first.min(last),
                max: first.max(last),
            };
            (rng.unit() < r.distractors)
                .then(|| distractors::Distractors::sample(&mut rng, &fov, &organ_box))
        })
        .flatten();
    let total = grid.len();
    let mut labels = vec![0u16; total];
    let mut tissue = vec![0u8; total];
    let rt = rot.transpose();
    let plane = dims[0] * dims[1];
    let (ax, ay, az) = (&grid.axes[0], &grid.axes[1], &grid.axes[2]);
    field.for_each_slice([ax, ay, az], |k, slice| {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let p = DVec3::new(ax[i], ay[j], az[k]);
                let w = p + slice[i + dims[0] * j] - organ_centre + pivot;
                let q = rt * w;
                let (l, ts) = match &body {
                    None => anatomy.classify(q, w),
                    Some(b) => match anatomy.classify_in_body(q, w) {
                        (0, ts) => (0, b.tissue(q, w, ts)),
                        hit => hit,
                    },
                };
                let ts = match &distractors {
                    Some(d) if l == 0 && ts != Tissue::Air => d.tissue(p).unwrap_or(ts),
                    _ => ts,
                };
                let idx = i + dims[0] * j + plane * k;
                labels[idx] = l;
                tissue[idx] = ts as u8;
            }
        }
    });
    let fixed = anatomy.finish(&grid, &mut labels, &mut tissue);
    let islands = keep_largest_components(&grid, &mut labels, organ.parts().len());
    let fixed = fixed + fill_enclosed_background(&grid, &mut labels);
    let mut present = vec![false; organ.parts().len() + 1];
    for &l in &labels {
        if let Some(p) = present.get_mut(l as usize) {
            *p = true;
        }
    }
    if let Some(&(_, part)) = organ.parts().iter().find(|(l, _)| !present[*l as usize]) {
        return Err(PhantomError::TooCoarse {
            organ: organ.name(),
            part,
        });
    }
    if let Some(wall) = missing_wall(&grid, &labels, organ)? {
        return Err(PhantomError::WallMissing {
            organ: organ.name(),
            seed,
            wall,
        });
    }

    let params = r.case_image(seed);
    // Random appearance: stream 8 decides, then draws the parameters; 9–11 are its layers.
    let appearance = (r.random_appearance > 0.0)
        .then(|| {
            let mut rng = Rng::new(seed, 8);
            (rng.unit() < r.random_appearance).then(|| image::RandomAppearance::sample(&mut rng))
        })
        .flatten();
    let img = if let Some(app) = &appearance {
        let (mut c1, mut c2, mut c3) = (Rng::new(seed, 9), Rng::new(seed, 10), Rng::new(seed, 11));
        image::synthesize_random(
            &tissue,
            dims,
            [ax, ay, az],
            app,
            (&mut c1, &mut c2, &mut c3),
        )
    } else {
        let (mut c1, mut c2, mut c3) = (Rng::new(seed, 3), Rng::new(seed, 4), Rng::new(seed, 5));
        image::synthesize(
            &tissue,
            dims,
            [ax, ay, az],
            &params,
            (&mut c1, &mut c2, &mut c3),
        )
    };

    let image =
        Volume::new(dims, img, affine).map_err(|e| PhantomError::Internal(e.to_string()))?;
    let labels =
        Volume::new(dims, labels, affine).map_err(|e| PhantomError::Internal(e.to_string()))?;
    let tissue =
        Volume::new(dims, tissue, affine).map_err(|e| PhantomError::Internal(e.to_string()))?;
    let (image, labels, tissue) = match slab_region(seed, r.slab, &labels) {
        Some(region) => {
            let cut = |what: &str| PhantomError::Internal(format!("slab of the {what}"));
            (
                image.sub_volume(&region).ok_or_else(|| cut("image"))?,
                labels.sub_volume(&region).ok_or_else(|| cut("labels"))?,
                tissue.sub_volume(&region).ok_or_else(|| cut("tissues"))?,
            )
        }
        None => (image, labels, tissue),
    };
    Ok((
        Phantom {
            image,
            labels,
            tissue,
            parts: organ.parts().to_vec(),
            modality: params.modality,
            random_appearance: appearance.is_some(),
        },
        Stats { fixed, islands },
    ))
}

/// The voxels a slab case keeps (`PhantomOptions::slab`): stream 14 decides, then draws the
/// axis and the margin on each side. `None`: the whole field of view.
fn slab_region(seed: u64, slab: f64, labels: &LabelVolume) -> Option<VoxelBox> {
    if slab <= 0.0 {
        return None;
    }
    let mut rng = Rng::new(seed, 14);
    if rng.unit() >= slab {
        return None;
    }
    let axis = ((rng.unit() * 3.0) as usize).min(2);
    let margins = [rng.range(0.0, 4.0), rng.range(0.0, 4.0)];
    let organ = VoxelBox::of_labels(labels)?;
    let voxels = |mm: f64| 1 + (mm / labels.spacing()[axis]) as usize;
    let mut region = VoxelBox::all(labels.dims);
    region.lo[axis] = organ.lo[axis].saturating_sub(voxels(margins[0]));
    region.hi[axis] = (organ.hi[axis] + voxels(margins[1])).min(region.hi[axis]);
    Some(region)
}

/// Background pockets that do not reach the grid border would be unwanted gaps in the ground
/// truth: each of their voxels takes the label most of its labelled face neighbours have,
/// layer by layer from the pocket's rim. Returns the voxels filled.
pub(crate) fn fill_enclosed_background(grid: &Grid, labels: &mut [u16]) -> usize {
    let background: Vec<bool> = labels.iter().map(|&l| l == 0).collect();
    let Ok(c) = components(grid.dims, &background, Connectivity::Six) else {
        return 0;
    };
    let mut pending: Vec<usize> = (0..labels.len())
        .filter(|&i| c.ids[i] != u32::MAX && !c.touches_border[c.ids[i] as usize])
        .collect();
    let filled = pending.len();
    while !pending.is_empty() {
        let updates: Vec<(usize, u16)> = pending
            .iter()
            .filter_map(|&i| {
                let mut counts: Vec<(u16, usize)> = Vec::new();
                for n in grid.face_neighbours(i) {
                    let l = labels[n];
                    if l != 0 {
                        match counts.iter_mut().find(|(v, _)| *v == l) {
                            Some(entry) => entry.1 += 1,
                            None => counts.push((l, 1)),
                        }
                    }
                }
                // Most neighbours; ties go to the lower label, so the result is deterministic.
                counts
                    .into_iter()
                    .max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(&a.0)))
                    .map(|(l, _)| (i, l))
            })
            .collect();
        if updates.is_empty() {
            break;
        }
        for &(i, l) in &updates {
            labels[i] = l;
        }
        pending.retain(|&i| labels[i] == 0);
    }
    filled
}

/// Keeps, for each label 1..=parts, only its largest 6-connected component (ties: the one
/// met first in voxel order); the rest, and any label above `parts`, become background.
/// Returns voxels dropped.
pub(crate) fn keep_largest_components(grid: &Grid, labels: &mut [u16], parts: usize) -> usize {
    let Ok(c) = components(grid.dims, labels, Connectivity::Six) else {
        return 0;
    };
    // Components are numbered in voxel order, so the strict `>` keeps the first of a tie.
    let mut best: Vec<Option<u32>> = vec![None; parts + 1];
    for (&l, &id) in labels.iter().zip(&c.ids) {
        if let Some(slot) = best.get_mut(l as usize)
            && id != u32::MAX
            && slot.is_none_or(|b| c.sizes[id as usize] > c.sizes[b as usize])
        {
            *slot = Some(id);
        }
    }
    let mut dropped = 0;
    for (l, &id) in labels.iter_mut().zip(&c.ids) {
        if *l != 0 && best.get(*l as usize).copied().flatten() != Some(id) {
            *l = 0;
            dropped += 1;
        }
    }
    dropped
}

/// The first wall of `organ`'s template (`A|B`) whose two parts share no voxel face in
/// `labels`, if any.
fn missing_wall(grid: &Grid, labels: &[u16], organ: Organ) -> Result<Option<String>, PhantomError> {
    let spec = crate::template::TemplateSpec::from_json(organ.spec_json())
        .map_err(|e| PhantomError::Internal(format!("the {} template: {e}", organ.name())))?;
    let parts = organ.parts();
    let label_of = |name: &str| parts.iter().find(|p| p.1 == name).map(|p| p.0);
    let n = parts.len() + 1;
    let mut touch = vec![false; n * n];
    for (v, &a) in labels.iter().enumerate().filter(|&(_, &a)| a != 0) {
        for b in grid.face_neighbours(v).map(|u| labels[u]) {
            if b != 0 && b != a {
                touch[a as usize * n + b as usize] = true;
            }
        }
    }
    for wall in &spec.walls {
        let [a, b] = &wall.parts;
        let (Some(la), Some(lb)) = (label_of(a), label_of(b)) else {
            return Err(PhantomError::Internal(format!(
                "the {} template's wall {a}|{b} names a part the phantom lacks",
                organ.name()
            )));
        };
        if !touch[la as usize * n + lb as usize] {
            return Ok(Some(format!("{a}|{b}")));
        }
    }
    Ok(None)
}

/// Relabels to background (tissue `fill`) every voxel labelled `remove` that has a voxel
/// labelled `keep` among its 26 neighbours: a one-voxel gap that also keeps diagonal
/// neighbours apart, so surface extraction never joins the two parts. Returns voxels changed.
pub(crate) fn separate(
    grid: &Grid,
    labels: &mut [u16],
    tissue: &mut [u8],
    keep: u16,
    remove: u16,
    fill: Tissue,
) -> usize {
    let hits: Vec<usize> = (0..labels.len())
        .filter(|&v| labels[v] == remove && grid.all_neighbours(v).any(|n| labels[n] == keep))
        .collect();
    for &v in &hits {
        labels[v] = 0;
        tissue[v] = fill as u8;
    }
    hits.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wall_is_missing_only_where_its_parts_share_no_face() {
        // Heart labels on a 4 × 1 × 1 row of voxels: LV RV | RA LA, then with a gap.
        let grid = |nx: usize| Grid {
            dims: [nx, 1, 1],
            axes: [vec![0.0; nx], vec![0.0], vec![0.0]],
        };
        // LV|RV, RV|RA and RA|LA touch, LV|LA does not: the first missing wall is LV|LA.
        let row = [1u16, 2, 4, 3];
        assert_eq!(
            missing_wall(&grid(4), &row, Organ::Heart)
                .unwrap()
                .as_deref(),
            Some("LV|LA")
        );
        // A diagonal or a gap is no wall; the hippocampus' two parts face to face are.
        assert_eq!(
            missing_wall(&grid(3), &[1, 0, 2], Organ::Hippocampus)
                .unwrap()
                .as_deref(),
            Some("anterior|posterior")
        );
        assert_eq!(
            missing_wall(&grid(2), &[1, 2], Organ::Hippocampus).unwrap(),
            None
        );
    }

    #[test]
    fn parts_match_the_template_presets() {
        for (organ, json) in [
            (Organ::Heart, include_str!("../template/presets/heart.json")),
            (
                Organ::Hippocampus,
                include_str!("../template/presets/hippocampus.json"),
            ),
            (Organ::Lungs, include_str!("../template/presets/lungs.json")),
        ] {
            let v: serde_json::Value = serde_json::from_str(json).unwrap();
            assert_eq!(v["organ"], organ.name());
            let names: Vec<&str> = v["parts"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| p["name"].as_str().unwrap())
                .collect();
            let ours: Vec<&str> = organ.parts().iter().map(|p| p.1).collect();
            assert_eq!(names, ours, "{}", organ.name());
            assert!(
                organ
                    .parts()
                    .iter()
                    .enumerate()
                    .all(|(i, p)| p.0 as usize == i + 1)
            );
        }
    }

    #[test]
    fn each_label_keeps_its_first_largest_piece() {
        let grid = Grid {
            dims: [10, 1, 1],
            axes: Default::default(),
        };
        // Label 1: two pieces of 2 (the first stays); label 2: pieces of 1 and 2 (the larger
        // stays); label 3 is above `parts` and goes.
        let mut labels = vec![1, 1, 0, 1, 1, 2, 0, 2, 2, 3];
        assert_eq!(keep_largest_components(&grid, &mut labels, 2), 4);
        assert_eq!(labels, [1, 1, 0, 0, 0, 0, 0, 2, 2, 0]);
    }

    #[test]
    fn fix_ups_change_little() {
        // The implicit anatomy is designed so that the voxel-level repairs are small.
        for organ in Organ::ALL {
            for seed in 0..3 {
                let opts = PhantomOptions {
                    grid: Some([48, 48, 48]),
                    ..Default::default()
                };
                let (p, stats) = generate_with_stats(organ, seed, &opts).unwrap();
                let labelled = p.labels.data.iter().filter(|&&l| l != 0).count();
                assert!(
                    stats.islands * 200 < labelled,
                    "{organ:?} seed {seed}: {stats:?} of {labelled}"
                );
                assert!(
                    stats.fixed * 20 < labelled,
                    "{organ:?} seed {seed}: {stats:?} of {labelled}"
                );
            }
        }
    }
}
