//! One predicted labelled mesh against one case's ground truth: the numbers of the paper's
//! tables. Classes are matched by name (walls by the names of their two parts), so any
//! method's mesh — ours, the voxel baseline's extracted surface, independent templates — is
//! measured by the same code. A mesh without a wall class gets it by proximity
//! ([`proximity_wall`]), as the paper does for its baselines.

use super::MetricsError;
use super::distance::{OrientedPoints, SurfaceAgreement, compare};
use super::nearest::NearestIndex;
use super::overlap::mask_dice;
use crate::mesh::{ClassKind, LabeledMesh};
use crate::surface::components::{Connectivity, components, gaps};
use crate::surface::voxelise_part;
use crate::volume::LabelVolume;
use glam::{DMat4, Vec3};

/// A case's ground truth.
pub struct EvalCase<'a> {
    /// Part labels on the scan grid: value `k + 1` is part class `k` of `surface`.
    pub labels: &'a LabelVolume,
    /// The true multi-label surface (parts and walls), world coordinates.
    pub surface: &'a LabeledMesh,
    /// World → the evaluation frame (the scan's extent mapped onto [-1, 1]³).
    pub normalise: DMat4,
    /// For meshes without wall classes: faces of a part whose centre lies within this
    /// distance (world mm) of another part's faces form the wall between them.
    pub wall_tolerance: f32,
}

/// Surface agreement of one ground-truth class.
#[derive(Clone, Debug, PartialEq)]
pub struct ClassMetrics {
    /// The class's name in the ground truth.
    pub name: String,
    /// Whether it is a wall class.
    pub is_wall: bool,
    /// `None` when the predicted mesh lacks the class.
    pub agreement: Option<SurfaceAgreement>,
}

/// Every number of one method on one case (a row of the paper's tables).
#[derive(Clone, Debug, PartialEq)]
pub struct CaseMetrics {
    /// Every class of the ground-truth surface, in its order.
    pub classes: Vec<ClassMetrics>,
    /// Dice per ground-truth part (the predicted part's closed surface filled on the scan grid).
    pub dice: Vec<Option<f64>>,
    /// Voxels inside two or more parts, as a percentage of the voxels inside any part.
    pub intersection_percent: f64,
    /// Background cavities enclosed by the parts: 26-connected background components not
    /// touching the border. 26 is the dual of the parts' 6-connectivity (digital topology): a
    /// groove between parts that opens to the outside through a voxel edge or corner is not
    /// enclosed, only a cavity the parts' voxels seal off is an unwanted gap.
    pub gaps: usize,
    /// Voxels in those cavities, as a percentage of the voxels inside any part.
    pub gap_percent: f64,
    /// Enclosed components of the 6-connected background: the gaps plus the narrow grooves
    /// and slits between parts that open to the outside only through a voxel edge or corner.
    pub pockets: usize,
    /// Self-intersecting face pairs of the predicted mesh.
    pub self_intersections: usize,
    /// Parts whose closed surface is a closed, oriented, vertex-manifold surface.
    pub watertight_parts: usize,
    /// Part classes of the predicted mesh.
    pub parts: usize,
    /// Pieces of parts beyond each part's largest (6-connected, on the scan grid).
    pub floaters: usize,
}

/// The faces of parts `a` and `b` (their own faces) whose centre lies within `tolerance` of
/// a face centre of the other part: the wall between two parts that were meshed apart.
pub fn proximity_wall(mesh: &LabeledMesh, a: u32, b: u32, tolerance: f32) -> Vec<u32> {
    let centre = |f: u32| {
        let [p, q, r] = mesh.corners(f as usize);
        (p + q + r) / 3.0
    };
    let (fa, fb) = (mesh.faces_of_class(a), mesh.faces_of_class(b));
    if fa.is_empty() || fb.is_empty() {
        return Vec::new();
    }
    let ca: Vec<Vec3> = fa.iter().map(|&f| centre(f)).collect();
    let cb: Vec<Vec3> = fb.iter().map(|&f| centre(f)).collect();
    let (ia, ib) = (NearestIndex::new(&ca), NearestIndex::new(&cb));
    let t2 = tolerance * tolerance;
    let near = |faces: &[u32], centres: &[Vec3], other: &NearestIndex| -> Vec<u32> {
        faces
            .iter()
            .zip(centres)
            .filter(|(_, c)| other.nearest(**c).1 <= t2)
            .map(|(f, _)| *f)
            .collect()
    };
    let mut wall = near(&fa, &ca, &ib);
    wall.extend(near(&fb, &cb, &ia));
    wall
}

/// Measures `predicted` (world coordinates) against `case`, sampling `points` per class.
pub fn evaluate_mesh(
    predicted: &LabeledMesh,
    case: &EvalCase,
    points: usize,
    seed: u64,
) -> Result<CaseMetrics, MetricsError> {
    let truth = case.surface;
    // Both surfaces in the evaluation frame once; walls by proximity use world distances.
    let frame = |mesh: &LabeledMesh| {
        let mut m = mesh.clone();
        m.map_positions(|p| case.normalise.transform_point3(p.as_dvec3()).as_vec3());
        m
    };
    let (predicted_n, truth_n) = (frame(predicted), frame(truth));
    let matched = truth.classes.matching(&predicted.classes);
    let mut classes = Vec::with_capacity(truth.classes.len());
    for (t, info) in truth.classes.classes.iter().enumerate() {
        let seed = seed ^ (t as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let faces = match (matched[t], truth.classes.wall_parts(t as u32)) {
            (Some(p), _) => Some(predicted.faces_of_class(p)),
            (None, Some([a, b])) => {
                let (a, b) = (predicted.classes.id_of(a), predicted.classes.id_of(b));
                a.zip(b)
                    .map(|(a, b)| proximity_wall(predicted, a, b, case.wall_tolerance))
            }
            (None, None) => None,
        };
        let agreement = faces.and_then(|faces| {
            let pred = OrientedPoints::of_faces(&predicted_n, &faces, points, seed);
            let gt = OrientedPoints::of_class(&truth_n, t as u32, points, seed ^ 1);
            compare(&pred, &gt)
        });
        classes.push(ClassMetrics {
            name: info.name.clone(),
            is_wall: matches!(info.kind, ClassKind::Wall { .. }),
            agreement,
        });
    }

    let labels = case.labels;
    let n = labels.data.len();
    let truth_parts: Vec<u32> = truth.classes.parts().collect();
    let mut inside_count = vec![0u8; n];
    let mut filled = vec![0u16; n];
    let mut dice = Vec::with_capacity(truth_parts.len());
    let mut floaters = 0;
    for (k, &t) in truth_parts.iter().enumerate() {
        let label = k as u16 + 1;
        let Some(p) = matched[t as usize] else {
            dice.push(None);
            continue;
        };
        let mask = voxelise_part(predicted, p, labels.dims, labels.affine)?;
        dice.push(mask_dice(&mask, &labels.data, label));
        for (i, &m) in mask.iter().enumerate() {
            if m {
                inside_count[i] = inside_count[i].saturating_add(1);
                if filled[i] == 0 {
                    filled[i] = label;
                }
            }
        }
        let pieces = components(labels.dims, &mask, Connectivity::Six)?;
        floaters += pieces.sizes.len().saturating_sub(1);
    }
    let any = inside_count.iter().filter(|&&c| c >= 1).count();
    let several = inside_count.iter().filter(|&&c| c >= 2).count();
    // The case's own, already valid, grid: nothing to check again.
    let union = LabelVolume {
        dims: labels.dims,
        data: filled,
        affine: labels.affine,
    };
    let cavities = gaps(&union, |v| v == 0, Connectivity::TwentySix)?;
    let pockets = gaps(&union, |v| v == 0, Connectivity::Six)?;
    let quality = predicted.quality();
    Ok(CaseMetrics {
        classes,
        dice,
        intersection_percent: if any > 0 {
            100.0 * several as f64 / any as f64
        } else {
            0.0
        },
        gaps: cavities.count,
        pockets: pockets.count,
        gap_percent: if any > 0 {
            100.0 * cavities.sizes.iter().sum::<usize>() as f64 / any as f64
        } else {
            0.0
        },
        self_intersections: quality.self_intersecting_pairs,
        watertight_parts: quality
            .parts
            .iter()
            .filter(|p| p.faces > 0 && p.closed_and_oriented && p.vertex_manifold)
            .count(),
        parts: quality.parts.len(),
        floaters,
    })
}
