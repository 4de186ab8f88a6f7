//! Uniform 1→4 subdivision that keeps labels: each triangle gets its three edge midpoints;
//! a midpoint is made once per edge, so every face on that edge (both sides of a wall, and
//! the 3+ faces of a junction edge) shares it and walls stay shared.

use super::LabeledMesh;
use super::topology::Topology;

impl LabeledMesh {
    /// One level of midpoint subdivision. Original vertices keep their indices; edge `e`'s
    /// midpoint gets index `num_vertices + e` (edges in `Topology` order). Children inherit
    /// their parent's class and winding; child `4f + k` comes from face `f`.
    pub fn subdivide(&self) -> LabeledMesh {
        let topo = Topology::new(self.num_vertices(), &self.triangles);
        let base = self.num_vertices() as u32;
        let mut positions = self.positions.clone();
        positions.extend(
            topo.edges
                .iter()
                .map(|&[a, b]| 0.5 * (self.positions[a as usize] + self.positions[b as usize])),
        );
        let mut triangles = Vec::with_capacity(self.triangles.len() * 4);
        let mut face_class = Vec::with_capacity(self.triangles.len() * 4);
        for (f, &[a, b, c]) in self.triangles.iter().enumerate() {
            // Edge k of face f joins corners k and k+1: ab, bc, ca.
            let [ab, bc, ca] = topo.face_edges[f].map(|e| base + e);
            triangles.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
            face_class.extend([self.face_class[f]; 4]);
        }
        LabeledMesh {
            positions,
            triangles,
            face_class,
            classes: self.classes.clone(),
        }
    }

    /// `levels` successive subdivisions.
    pub fn subdivided(&self, levels: u32) -> LabeledMesh {
        (0..levels).fold(self.clone(), |m, _| m.subdivide())
    }
}

#[cfg(test)]
mod tests {
    use crate::mesh::test_meshes::two_tets;
    use crate::mesh::topology::Topology;

    #[test]
    fn counts_follow_euler_and_labels_are_inherited() {
        let m = two_tets();
        let s = m.subdivide();
        // V' = V + E, F' = 4F.
        assert_eq!(s.num_vertices(), 5 + 9);
        assert_eq!(s.num_faces(), 28);
        assert_eq!(s.faces_per_class(), vec![12, 12, 4]);
        s.validate().unwrap();
        // Area is preserved by midpoint subdivision of flat triangles.
        let area = |m: &crate::mesh::LabeledMesh| m.face_areas().iter().sum::<f32>();
        assert!((area(&m) - area(&s)).abs() < 1e-5);
        // The junction edges still carry 3 faces each after two levels: 3 edges, each split 4x.
        let s2 = s.subdivide();
        let t = Topology::new(s2.num_vertices(), &s2.triangles);
        let junctions = (0..t.edges.len())
            .filter(|&e| t.edge_faces.row(e).len() == 3)
            .count();
        assert_eq!(junctions, 12);
        assert!((0..t.edges.len()).all(|e| matches!(t.edge_faces.row(e).len(), 2 | 3)));
    }

    #[test]
    fn wall_children_are_shared_by_both_closed_surfaces() {
        let s = two_tets().subdivided(2);
        let wall = s.classes.id_of("A_B").unwrap();
        let mut a: Vec<[u32; 3]> = s.closed_surface_triangles(0);
        let b: Vec<[u32; 3]> = s.closed_surface_triangles(1);
        for f in s.faces_of_class(wall) {
            let t = s.triangles[f as usize];
            assert!(a.contains(&t) && b.contains(&[t[0], t[2], t[1]]));
        }
        a.retain(|t| b.contains(&[t[0], t[2], t[1]]));
        assert_eq!(a.len(), 16);
    }
}
