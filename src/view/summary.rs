//! What the page's legend and metrics panel show about a mesh: per class its kind, colour and
//! size; watertightness, self-intersections, regularity and the volume of every part.

use super::colour::linear_to_srgb;
use crate::mesh::quality::QualityReport;
use crate::mesh::{ClassKind, LabeledMesh};
use serde::Serialize;

/// One legend entry.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClassSummary {
    /// Class id.
    pub id: u32,
    /// Class name.
    pub name: String,
    /// "part" or "wall".
    pub kind: &'static str,
    /// The two parts of a wall.
    pub parts: Option<[String; 2]>,
    /// Whether losses and metrics use the class.
    pub supervised: bool,
    /// sRGB in [0, 1], for the legend.
    pub colour: [f32; 3],
    /// Triangles of the class.
    pub faces: usize,
    /// Vertices used by this class's faces (wall vertices count for the wall and its parts).
    pub vertices: usize,
}

/// One part's row of the metrics panel.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PartSummary {
    /// Part name.
    pub name: String,
    /// Enclosed volume of its closed surface, mL (for a mesh in mm).
    pub volume_ml: f64,
    /// The part's closed surface is a closed, oriented, manifold sphere with positive volume.
    pub watertight: bool,
}

/// What the page shows about a mesh (serialised to JSON for it).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MeshSummary {
    /// Every class, in id order.
    pub classes: Vec<ClassSummary>,
    /// Number of vertices.
    pub vertices: usize,
    /// Number of triangles.
    pub faces: usize,
    /// Edge-connected pieces of the mesh.
    pub components: usize,
    /// Every part is watertight.
    pub watertight: bool,
    /// Self-intersecting face pairs.
    pub self_intersections: usize,
    /// Coefficient of variation of the edge lengths (0 = perfectly uniform).
    pub edge_length_cv: f64,
    /// Smallest triangle angle, degrees.
    pub min_angle_deg: f64,
    /// Every part, in id order.
    pub parts: Vec<PartSummary>,
}

/// The summary of `mesh` (positions in mm, so volumes come out in mL) from its quality report.
pub fn summarise(mesh: &LabeledMesh, report: &QualityReport) -> MeshSummary {
    let n = mesh.classes.len();
    let mut used = vec![vec![false; mesh.num_vertices()]; n];
    for (tri, &c) in mesh.triangles.iter().zip(&mesh.face_class) {
        for &v in tri {
            used[c as usize][v as usize] = true;
        }
    }
    let classes = mesh
        .classes
        .classes
        .iter()
        .enumerate()
        .map(|(id, c)| ClassSummary {
            id: id as u32,
            name: c.name.clone(),
            kind: match c.kind {
                ClassKind::Part => "part",
                ClassKind::Wall { .. } => "wall",
            },
            parts: mesh
                .classes
                .wall_parts(id as u32)
                .map(|p| p.map(str::to_string)),
            supervised: c.supervised,
            colour: c.colour.map(linear_to_srgb),
            faces: report.faces_per_class[id],
            vertices: used[id].iter().filter(|&&u| u).count(),
        })
        .collect();
    let parts: Vec<PartSummary> = report
        .parts
        .iter()
        .map(|p| PartSummary {
            name: p.name.clone(),
            volume_ml: p.volume / 1000.0,
            watertight: p.is_valid_sphere(),
        })
        .collect();
    MeshSummary {
        classes,
        vertices: report.vertices,
        faces: report.faces,
        components: report.components,
        watertight: parts.iter().all(|p| p.watertight),
        self_intersections: report.self_intersecting_pairs,
        edge_length_cv: report.edge_length_cv,
        min_angle_deg: report.min_angle_deg,
        parts,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::template::{Organ, Template};

    #[test]
    fn heart_template_summary_counts_match_the_mesh() {
        let mut mesh = Template::preset(Organ::Heart, 1).unwrap().mesh;
        // Scale to 10 mm units so volumes are in a realistic mL range.
        mesh.map_positions(|p| p * 10.0);
        let report = mesh.quality();
        let s = summarise(&mesh, &report);
        assert_eq!(s.classes.len(), mesh.classes.len());
        assert_eq!(s.faces, mesh.num_faces());
        assert_eq!(s.classes.iter().map(|c| c.faces).sum::<usize>(), s.faces);
        assert!(s.watertight && s.self_intersections == 0);
        let lv_rv = s.classes.iter().find(|c| c.name == "LV_RV").unwrap();
        assert_eq!(lv_rv.kind, "wall");
        assert_eq!(lv_rv.parts, Some(["LV".to_string(), "RV".to_string()]));
        // Counted independently: the distinct vertex indices of the wall's triangles.
        let mut wall_vertices: Vec<u32> = mesh
            .faces_of_class(lv_rv.id)
            .iter()
            .flat_map(|&f| mesh.triangles[f as usize])
            .collect();
        wall_vertices.sort_unstable();
        wall_vertices.dedup();
        assert_eq!(lv_rv.vertices, wall_vertices.len());
        // Part volumes: the enclosed volume of the closed surfaces, in mL (1000 mm³).
        for p in &s.parts {
            let exact = report
                .parts
                .iter()
                .find(|q| q.name == p.name)
                .unwrap()
                .volume;
            assert!((p.volume_ml * 1000.0 - exact).abs() < 1e-9 && p.volume_ml > 0.0);
        }
    }
}
