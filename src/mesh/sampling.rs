//! Area-weighted random points on a set of faces, with the face and barycentric coordinates
//! of each point (so losses can differentiate through the corner positions). Seeded, and the
//! same on every platform (ChaCha8).

use super::LabeledMesh;
use super::geometry::triangle_cross;
use glam::Vec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Points sampled on a mesh's faces, and where each came from.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceSamples {
    /// The points, in the mesh's frame.
    pub points: Vec<Vec3>,
    /// Face index (into the mesh) of each point.
    pub faces: Vec<u32>,
    /// Weights of the face's three corners, summing to 1.
    pub barycentric: Vec<[f32; 3]>,
}

impl LabeledMesh {
    /// `count` points sampled uniformly by area over `faces` (face indices of this mesh),
    /// as PyTorch3D's `sample_points_from_meshes` does: a face by area, then
    /// (1 - √u, √u (1 - v), √u v) as barycentric weights. Empty when the faces have no area.
    pub fn sample_points(&self, faces: &[u32], count: usize, seed: u64) -> SurfaceSamples {
        let mut cumulative = Vec::with_capacity(faces.len());
        let mut total = 0.0f64;
        for &f in faces {
            let [a, b, c] = self.corners(f as usize);
            total += 0.5 * triangle_cross(a, b, c).length() as f64;
            cumulative.push(total);
        }
        let mut out = SurfaceSamples {
            points: Vec::new(),
            faces: Vec::new(),
            barycentric: Vec::new(),
        };
        if total.is_nan() || total <= 0.0 {
            return out;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for _ in 0..count {
            let target = rng.random::<f64>() * total;
            let k = cumulative
                .partition_point(|&c| c <= target)
                .min(faces.len() - 1);
            let f = faces[k];
            let su = rng.random::<f32>().sqrt();
            let v = rng.random::<f32>();
            let w = [1.0 - su, su * (1.0 - v), su * v];
            let [a, b, c] = self.corners(f as usize);
            out.points.push(w[0] * a + w[1] * b + w[2] * c);
            out.faces.push(f);
            out.barycentric.push(w);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use crate::mesh::test_meshes::two_tets;

    #[test]
    fn points_lie_on_their_faces_and_follow_area() {
        let m = two_tets();
        let all: Vec<u32> = (0..m.num_faces() as u32).collect();
        let s = m.sample_points(&all, 20_000, 7);
        assert_eq!(s.points.len(), 20_000);
        let areas = m.face_areas();
        let total: f32 = areas.iter().sum();
        let mut hits = vec![0usize; m.num_faces()];
        for ((p, &f), w) in s.points.iter().zip(&s.faces).zip(&s.barycentric) {
            assert!(w.iter().all(|&x| (0.0..=1.0).contains(&x)));
            assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            let [a, b, c] = m.corners(f as usize);
            // On the face's plane.
            let n = (b - a).cross(c - a).normalize();
            assert!((*p - a).dot(n).abs() < 1e-5);
            hits[f as usize] += 1;
        }
        for (f, &h) in hits.iter().enumerate() {
            let expected = 20_000.0 * areas[f] / total;
            // Binomial std ≤ √(n p) ≈ 50: 5 sigma.
            assert!(
                (h as f32 - expected).abs() < 5.0 * expected.sqrt() + 1.0,
                "face {f}: {h} vs {expected}"
            );
        }
    }

    #[test]
    fn seeded_and_empty_safe() {
        let m = two_tets();
        assert_eq!(
            m.sample_points(&[0, 1], 50, 3),
            m.sample_points(&[0, 1], 50, 3)
        );
        assert_ne!(
            m.sample_points(&[0, 1], 50, 3),
            m.sample_points(&[0, 1], 50, 4)
        );
        assert!(m.sample_points(&[], 50, 3).points.is_empty());
    }
}
