//! Per-face geometry: normals, areas, signed volume, edge lengths and angles.

use super::LabeledMesh;
use glam::{DVec3, Vec3};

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
