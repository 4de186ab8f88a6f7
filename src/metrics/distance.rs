//! Surface-to-surface metrics between point samples of a predicted and a true class surface:
//! squared-distance Chamfer (PyTorch3D's: mean over each set of the squared distance to the
//! other set, the two directions summed) and normal consistency (mean |n_p · n_q| between each
//! point's normal and the normal at its nearest point of the other set, both directions
//! averaged; 1 = parallel everywhere), the two surface metrics of Mesh R-CNN's evaluation
//! (Gkioxari et al., ICCV 2019) that the paper reports. Absolute values: a wall has no inside.

use super::nearest::NearestIndex;
use crate::mesh::LabeledMesh;
use crate::mesh::geometry::triangle_cross;
use glam::Vec3;

/// Points sampled on some faces, with the unit normal of each point's face.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OrientedPoints {
    /// The sample points.
    pub points: Vec<Vec3>,
    /// Unit normal of each point's face (zero for a degenerate face).
    pub normals: Vec<Vec3>,
}

impl OrientedPoints {
    /// `count` area-weighted samples of the faces of `class` (positions as the mesh has
    /// them: map the mesh into the evaluation frame first).
    pub fn of_class(mesh: &LabeledMesh, class: u32, count: usize, seed: u64) -> Self {
        Self::of_faces(mesh, &mesh.faces_of_class(class), count, seed)
    }

    /// [`of_class`](Self::of_class) for any set of face indices.
    pub fn of_faces(mesh: &LabeledMesh, faces: &[u32], count: usize, seed: u64) -> Self {
        let samples = mesh.sample_points(faces, count, seed);
        let normals = samples
            .faces
            .iter()
            .map(|&f| {
                let [a, b, c] = mesh.corners(f as usize);
                triangle_cross(a, b, c).normalize_or_zero()
            })
            .collect();
        Self {
            points: samples.points,
            normals,
        }
    }

    /// Whether there are no points (the faces were absent or had no area).
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// Chamfer and normal consistency of one class.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceAgreement {
    /// Squared-distance Chamfer, in the points' units squared (0 = identical samples).
    pub chamfer: f64,
    /// Mean |cos| between nearest points' normals, in [0, 1].
    pub normal_consistency: f64,
}

/// Chamfer and normal consistency of `predicted` against `truth` (symmetric, see the module
/// docs); `None` when either side has no points (the class is missing from one surface).
pub fn compare(predicted: &OrientedPoints, truth: &OrientedPoints) -> Option<SurfaceAgreement> {
    if predicted.is_empty() || truth.is_empty() {
        return None;
    }
    let one_way = |from: &OrientedPoints, to: &OrientedPoints| {
        let index = NearestIndex::new(&to.points);
        let (mut d2, mut nc) = (0f64, 0f64);
        for (p, n) in from.points.iter().zip(&from.normals) {
            let (j, d) = index.nearest(*p);
            d2 += d as f64;
            nc += n.dot(to.normals[j as usize]).abs() as f64;
        }
        let k = from.points.len() as f64;
        (d2 / k, nc / k)
    };
    let (d_pt, n_pt) = one_way(predicted, truth);
    let (d_tp, n_tp) = one_way(truth, predicted);
    Some(SurfaceAgreement {
        chamfer: d_pt + d_tp,
        normal_consistency: 0.5 * (n_pt + n_tp),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane(z: f32, tilt: f32) -> OrientedPoints {
        let mut o = OrientedPoints::default();
        let n = Vec3::new(tilt.sin(), 0.0, tilt.cos());
        for i in 0..20 {
            for j in 0..20 {
                let p = Vec3::new(i as f32 * 0.05, j as f32 * 0.05, z);
                o.points.push(p);
                o.normals.push(n);
            }
        }
        o
    }

    #[test]
    fn parallel_planes() {
        // Two coincident grids 0.1 apart: every nearest point is straight across.
        let a = plane(0.0, 0.0);
        let b = plane(0.1, 0.0);
        let r = compare(&a, &b).unwrap();
        assert!((r.chamfer - 2.0 * 0.01).abs() < 1e-6, "{r:?}");
        assert!((r.normal_consistency - 1.0).abs() < 1e-6);
        // Normals at 60°: |cos| = 0.5.
        let c = plane(0.0, std::f32::consts::FRAC_PI_3);
        let r = compare(&a, &c).unwrap();
        assert!(r.chamfer.abs() < 1e-9);
        assert!((r.normal_consistency - 0.5).abs() < 1e-5);
        assert!(compare(&a, &OrientedPoints::default()).is_none());
    }
}
