//! Per-face geometry: normals, areas, signed volume, edge lengths and angles.

use super::LabeledMesh;
use glam::{DMat3, DVec3, Vec3};

/// Unnormalised normal of triangle (a, b, c): its length is twice the area.
pub fn triangle_cross(a: Vec3, b: Vec3, c: Vec3) -> Vec3 {
    (b - a).cross(c - a)
}

impl LabeledMesh {
    /// Unit normal of every face (zero for a degenerate face), right-hand rule on the winding.
    pub fn face_normals(&self) -> Vec<Vec3> {
        (0..self.num_faces())
            .map(|f| {
                let [a, b, c] = self.corners(f);
                triangle_cross(a, b, c).normalize_or_zero()
            })
            .collect()
    }

    /// Per-axis min and max of the positions (both zero for a mesh without vertices).
    pub fn bounds(&self) -> (Vec3, Vec3) {
        let first = self.positions.first().copied().unwrap_or_default();
        self.positions
            .iter()
            .fold((first, first), |(lo, hi), &p| (lo.min(p), hi.max(p)))
    }

    /// Area of every face, in the mesh's units squared.
    pub fn face_areas(&self) -> Vec<f32> {
        (0..self.num_faces())
            .map(|f| {
                let [a, b, c] = self.corners(f);
                0.5 * triangle_cross(a, b, c).length()
            })
            .collect()
    }
}

/// Signed volume enclosed by the triangles (divergence theorem, in f64): positive when a
/// closed surface is oriented outward.
pub fn enclosed_volume(positions: &[Vec3], triangles: &[[u32; 3]]) -> f64 {
    triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|v| positions[v as usize].as_dvec3());
            a.dot(b.cross(c)) / 6.0
        })
        .sum()
}

/// Volume, centroid and covariance of a solid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolidMoments {
    /// Enclosed volume, in the mesh's units cubed.
    pub volume: f64,
    /// Centre of mass of the (uniform) solid.
    pub centroid: DVec3,
    /// Second central moment divided by the volume: the covariance of a point uniform in the
    /// solid (its eigenvectors are the solid's principal axes).
    pub covariance: DMat3,
}

/// Exact moments of the solid a closed, outward surface encloses (divergence theorem over the
/// tetrahedra from the origin, in f64); `None` when it encloses no volume.
pub fn solid_moments(positions: &[Vec3], triangles: &[[u32; 3]]) -> Option<SolidMoments> {
    let outer = |a: DVec3, b: DVec3| DMat3::from_cols(a * b.x, a * b.y, a * b.z);
    let mut volume = 0.0;
    let mut m1 = DVec3::ZERO;
    let mut m2 = DMat3::ZERO;
    for t in triangles {
        let [a, b, c] = t.map(|i| positions[i as usize].as_dvec3());
        // Tetrahedron (0, a, b, c).
        let v = a.dot(b.cross(c)) / 6.0;
        let s = a + b + c;
        volume += v;
        m1 += v * s / 4.0;
        m2 += (outer(a, a) + outer(b, b) + outer(c, c) + outer(s, s)) * (v / 20.0);
    }
    (volume > 1e-12).then(|| {
        let centroid = m1 / volume;
        SolidMoments {
            volume,
            centroid,
            covariance: m2 * (1.0 / volume) - outer(centroid, centroid),
        }
    })
}

/// Smallest interior angle of a triangle, in degrees.
pub fn min_angle_deg(a: Vec3, b: Vec3, c: Vec3) -> f64 {
    let [a, b, c] = [a, b, c].map(|p| p.as_dvec3());
    let angle = |p: DVec3, q: DVec3, r: DVec3| (q - p).angle_between(r - p).to_degrees();
    angle(a, b, c).min(angle(b, c, a)).min(angle(c, a, b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::two_tets;

    #[test]
    fn unit_right_triangle_area_normal_and_angle() {
        let (a, b, c) = (Vec3::ZERO, Vec3::X, Vec3::Y);
        assert_eq!(triangle_cross(a, b, c), Vec3::Z);
        assert!((min_angle_deg(a, b, c) - 45.0).abs() < 1e-9);
    }

    #[test]
    fn volume_of_a_tetrahedron_is_a_sixth_of_the_box_product() {
        let m = two_tets();
        // Part A = wall (0,1,2) + its three faces, apex (0.2,0.2,-1): volume = base 0.5 * h 1 / 3.
        let tris: Vec<[u32; 3]> = [0, 1, 2, 3].iter().map(|&f| m.triangles[f]).collect();
        assert!((enclosed_volume(&m.positions, &tris) - 0.5 / 3.0).abs() < 1e-7);
        let areas = m.face_areas();
        assert!((areas[0] - 0.5).abs() < 1e-7);
        assert!((m.face_normals()[0] - Vec3::Z).length() < 1e-7);
    }
}
