//! `LabeledMesh`: one vertex buffer, triangles, one class per face, and the class table.
//!
//! Parts and walls live in the same mesh: a wall's triangles index the same vertices as the
//! outer faces of both parts it separates, so nothing is ever duplicated.

pub mod classes;
pub mod export;
pub mod geometry;
pub mod intersect;
pub mod quality;
pub mod sampling;
pub mod subdivide;
pub mod surfaces;
pub mod topology;
pub mod untangle;

pub use classes::{ClassInfo, ClassKind, ClassTable, ClassTableError};
use glam::Vec3;

/// The multi-part surface: one vertex buffer shared by every class, triangles, and the class
/// of each triangle. A part's closed surface is its own faces plus its walls (flipped where
/// it is the wall's part `b`, see [`LabeledMesh::closed_surface_triangles`]); because walls
/// index the same vertices as both parts, the parts cannot drift apart or overlap there.
///
/// Units are those of the frame it lives in: the template frame (centred, the largest
/// half-extent 1) or a scan's world (RAS millimetres). Faces are wound counter-clockwise seen
/// from outside the part they bound (walls: from outside part `a`).
#[derive(Clone, Debug, PartialEq)]
pub struct LabeledMesh {
    /// Vertex positions, shared by all classes.
    pub positions: Vec<Vec3>,
    /// Vertex indices of each triangle.
    pub triangles: Vec<[u32; 3]>,
    /// Class id of each triangle, an index into `classes`.
    pub face_class: Vec<u32>,
    /// What each class id is.
    pub classes: ClassTable,
}

/// Why a [`LabeledMesh`] is malformed (what [`LabeledMesh::validate`] checks).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MeshError {
    /// `face_class` and `triangles` differ in length.
    #[error("mesh has {faces} triangles but {labels} face labels")]
    LabelCount {
        /// Number of triangles.
        faces: usize,
        /// Number of face labels.
        labels: usize,
    },
    /// A triangle indexes a vertex that does not exist.
    #[error("triangle {face} uses vertex {vertex}, but the mesh has only {count} vertices")]
    VertexOutOfRange {
        /// The triangle.
        face: usize,
        /// The index it uses.
        vertex: u32,
        /// Number of vertices.
        count: usize,
    },
    /// A triangle uses one vertex twice (it has no area and no normal).
    #[error("triangle {face} repeats a vertex: {tri:?}")]
    DegenerateIndices {
        /// The triangle.
        face: usize,
        /// Its vertex indices.
        tri: [u32; 3],
    },
    /// A face label is not a class of the table.
    #[error("triangle {face} has class {class}, but the class table has {count} classes")]
    ClassOutOfRange {
        /// The triangle.
        face: usize,
        /// Its class id.
        class: u32,
        /// Number of classes.
        count: usize,
    },
    /// A vertex has a NaN or infinite coordinate.
    #[error("vertex {vertex} has a non-finite coordinate")]
    NonFinite {
        /// The vertex.
        vertex: usize,
    },
    /// The class table itself is inconsistent.
    #[error("invalid class table: {0}")]
    Classes(#[from] ClassTableError),
}

impl LabeledMesh {
    /// Builds a mesh, checking every index, label and coordinate.
    pub fn new(
        positions: Vec<Vec3>,
        triangles: Vec<[u32; 3]>,
        face_class: Vec<u32>,
        classes: ClassTable,
    ) -> Result<Self, MeshError> {
        let mesh = Self {
            positions,
            triangles,
            face_class,
            classes,
        };
        mesh.validate()?;
        Ok(mesh)
    }

    /// Checks what [`LabeledMesh::new`] checks: the class table, one label per face, indices
    /// in range and distinct, classes in range, finite coordinates.
    pub fn validate(&self) -> Result<(), MeshError> {
        self.classes.validate()?;
        if self.face_class.len() != self.triangles.len() {
            return Err(MeshError::LabelCount {
                faces: self.triangles.len(),
                labels: self.face_class.len(),
            });
        }
        let count = self.positions.len();
        if let Some(vertex) = self.positions.iter().position(|p| !p.is_finite()) {
            return Err(MeshError::NonFinite { vertex });
        }
        for (face, (&tri, &class)) in self.triangles.iter().zip(&self.face_class).enumerate() {
            if let Some(&vertex) = tri.iter().find(|&&v| v as usize >= count) {
                return Err(MeshError::VertexOutOfRange {
                    face,
                    vertex,
                    count,
                });
            }
            if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
                return Err(MeshError::DegenerateIndices { face, tri });
            }
            if class as usize >= self.classes.len() {
                return Err(MeshError::ClassOutOfRange {
                    face,
                    class,
                    count: self.classes.len(),
                });
            }
        }
        Ok(())
    }

    /// Number of vertices.
    pub fn num_vertices(&self) -> usize {
        self.positions.len()
    }

    /// Number of triangles.
    pub fn num_faces(&self) -> usize {
        self.triangles.len()
    }

    /// Indices of the faces of class `class`.
    pub fn faces_of_class(&self, class: u32) -> Vec<u32> {
        (0..self.triangles.len() as u32)
            .filter(|&f| self.face_class[f as usize] == class)
            .collect()
    }

    /// Number of faces per class, indexed by class id.
    pub fn faces_per_class(&self) -> Vec<usize> {
        let mut counts = vec![0; self.classes.len()];
        for &c in &self.face_class {
            counts[c as usize] += 1;
        }
        counts
    }

    /// The three corner positions of face `f`.
    pub fn corners(&self, f: usize) -> [Vec3; 3] {
        self.triangles[f].map(|v| self.positions[v as usize])
    }

    /// Applies `map` to every vertex position (e.g. template frame → scan world).
    /// A map with negative determinant must be followed by [`LabeledMesh::flip_orientation`].
    pub fn map_positions(&mut self, map: impl Fn(Vec3) -> Vec3) {
        for p in &mut self.positions {
            *p = map(*p);
        }
    }

    /// Reverses the winding of every face (keeps "outward" outward after a mirroring map).
    pub fn flip_orientation(&mut self) {
        for t in &mut self.triangles {
            t.swap(1, 2);
        }
    }
}

#[cfg(test)]
pub(crate) mod test_meshes {
    use super::*;

    /// Two unit tetrahedra-like parts glued along one shared triangle: the smallest mesh with
    /// a wall. Part 0 = {0,1,2,3}, part 1 = {0,1,2,4}; wall = (0,1,2) oriented out of part 0.
    pub fn two_tets() -> LabeledMesh {
        let positions = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(0.2, 0.2, -1.0),
            Vec3::new(0.2, 0.2, 1.0),
        ];
        let classes = ClassTable {
            classes: vec![
                ClassInfo {
                    name: "A".into(),
                    colour: [1.0, 0.0, 0.0],
                    kind: ClassKind::Part,
                    supervised: true,
                },
                ClassInfo {
                    name: "B".into(),
                    colour: [0.0, 0.0, 1.0],
                    kind: ClassKind::Part,
                    supervised: true,
                },
                ClassInfo {
                    name: "A_B".into(),
                    colour: [1.0, 1.0, 0.0],
                    kind: ClassKind::Wall { a: 0, b: 1 },
                    supervised: true,
                },
            ],
        };
        // Part A lies below z=0, so its outward normal on the wall is +z: (0,1,2) is CCW from +z.
        let triangles = vec![
            [0, 1, 2], // wall
            [0, 3, 1],
            [1, 3, 2],
            [2, 3, 0],
            [0, 4, 2],
            [2, 4, 1],
            [1, 4, 0],
        ];
        let face_class = vec![2, 0, 0, 0, 1, 1, 1];
        LabeledMesh::new(positions, triangles, face_class, classes).unwrap()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_indices_labels_and_coordinates() {
        let m = test_meshes::two_tets();
        let mut bad = m.clone();
        bad.triangles[3] = [0, 9, 1];
        assert_eq!(
            bad.validate(),
            Err(MeshError::VertexOutOfRange {
                face: 3,
                vertex: 9,
                count: 5
            })
        );
        let mut bad = m.clone();
        bad.face_class.pop();
        assert!(matches!(bad.validate(), Err(MeshError::LabelCount { .. })));
        let mut bad = m.clone();
        bad.positions[2].y = f32::NAN;
        assert_eq!(bad.validate(), Err(MeshError::NonFinite { vertex: 2 }));
        let mut bad = m.clone();
        bad.face_class[0] = 7;
        assert!(matches!(
            bad.validate(),
            Err(MeshError::ClassOutOfRange { class: 7, .. })
        ));
        let mut bad = m;
        bad.triangles[1] = [1, 1, 2];
        assert!(matches!(
            bad.validate(),
            Err(MeshError::DegenerateIndices { .. })
        ));
    }

    #[test]
    fn counts_faces_per_class() {
        let m = test_meshes::two_tets();
        assert_eq!(m.faces_per_class(), vec![3, 3, 1]);
        assert_eq!(m.faces_of_class(2), vec![0]);
    }
}
