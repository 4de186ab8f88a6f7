//! Removing self-intersections after the fact: local smoothing where the mesh folds.
//!
//! A deformed template can fold where the decoder pushed neighbouring vertices past each other
//! (a few face pairs on some cases, see `results/`). A mesh meant for printing or simulation
//! must not intersect itself, so [`untangle`] relaxes just those places: each pass finds the
//! intersecting face pairs (exact predicates, [`super::intersect`]), takes their vertices and
//! the rings around them, and moves each of those vertices halfway to the mean of its
//! neighbours (uniform Laplacian, Jacobi update). The region grows by one ring whenever a
//! pass does not reduce the count. Vertices are shared by index, so walls stay shared and
//! every class keeps its faces; nothing outside the smoothed regions moves.

use super::LabeledMesh;
use super::intersect::self_intersections;
use super::topology::Topology;
use glam::Vec3;

/// The pass budget the CLI and the evaluation use: the folds the shipped models make need a
/// few passes each; a mesh still folded after these is reported as such.
pub const UNTANGLE_PASSES: usize = 30;

/// What [`untangle`] did.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct UntangleReport {
    /// Self-intersecting face pairs before.
    pub before: usize,
    /// Self-intersecting face pairs after (0 unless the pass budget ran out).
    pub after: usize,
    /// Smoothing passes run.
    pub passes: usize,
    /// Distinct vertices whose position changed.
    pub moved_vertices: usize,
}

/// Smooths the folds of `mesh` away, at most `max_passes` passes (`after` > 0 when that was
/// not enough). A mesh without self-intersections is left exactly as it is.
pub fn untangle(mesh: &mut LabeledMesh, max_passes: usize) -> UntangleReport {
    let mut pairs = self_intersections(&mesh.positions, &mesh.triangles);
    let before = pairs.len();
    let topology = Topology::new(mesh.positions.len(), &mesh.triangles);
    let neighbours = &topology.vertex_neighbors;
    let mut moved = vec![false; mesh.positions.len()];
    let (mut passes, mut rings, mut last) = (0, 1, before);
    while !pairs.is_empty() && passes < max_passes {
        // The folded faces' vertices, grown by `rings` rings.
        let mut region = vec![false; mesh.positions.len()];
        for &(a, b) in &pairs {
            for f in [a, b] {
                for &v in &mesh.triangles[f as usize] {
                    region[v as usize] = true;
                }
            }
        }
        for _ in 0..rings {
            let frontier: Vec<usize> = (0..region.len()).filter(|&v| region[v]).collect();
            for v in frontier {
                for &n in neighbours.row(v) {
                    region[n as usize] = true;
                }
            }
        }
        let updated: Vec<(usize, Vec3)> = (0..region.len())
            .filter(|&v| region[v] && !neighbours.row(v).is_empty())
            .map(|v| {
                let row = neighbours.row(v);
                let mean = row
                    .iter()
                    .map(|&n| mesh.positions[n as usize])
                    .sum::<Vec3>()
                    / row.len() as f32;
                (v, mesh.positions[v].lerp(mean, 0.5))
            })
            .collect();
        for (v, p) in updated {
            moved[v] |= mesh.positions[v] != p;
            mesh.positions[v] = p;
        }
        passes += 1;
        pairs = self_intersections(&mesh.positions, &mesh.triangles);
        if pairs.len() >= last {
            rings += 1;
        }
        last = pairs.len();
    }
    UntangleReport {
        before,
        after: pairs.len(),
        passes,
        moved_vertices: moved.iter().filter(|&&m| m).count(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::template::{Organ, Template};

    /// The heart template with one LV vertex pushed through the part to the far side: a fold
    /// that the exact check sees.
    fn folded_heart() -> (LabeledMesh, usize) {
        let mut mesh = Template::preset(Organ::Heart, 2).unwrap().mesh;
        let lv = mesh.classes.id_of("LV").unwrap();
        let f = mesh.faces_of_class(lv)[0] as usize;
        let v = mesh.triangles[f][0] as usize;
        let centre = mesh.positions.iter().copied().sum::<Vec3>() / mesh.positions.len() as f32;
        let p = mesh.positions[v];
        mesh.positions[v] = p + 1.6 * (centre - p);
        (mesh, v)
    }

    #[test]
    fn a_fold_is_smoothed_away_locally_and_walls_stay_shared() {
        let (mut mesh, pushed) = folded_heart();
        let original = mesh.clone();
        let report = untangle(&mut mesh, 30);
        assert!(report.before > 0, "the fold intersects: {report:?}");
        assert_eq!(report.after, 0, "{report:?}");
        assert_eq!(
            report.after,
            self_intersections(&mesh.positions, &mesh.triangles).len()
        );
        // Same topology and labels; the quality checks (walls shared, parts closed) hold.
        assert_eq!(mesh.triangles, original.triangles);
        assert_eq!(mesh.face_class, original.face_class);
        let q = mesh.quality();
        assert!(q.is_valid(), "{:?}", q.problems());
        // Only a neighbourhood of the fold moved, the pushed vertex among it.
        let moved: Vec<usize> = (0..mesh.positions.len())
            .filter(|&v| mesh.positions[v] != original.positions[v])
            .collect();
        assert!(moved.contains(&pushed));
        assert_eq!(moved.len(), report.moved_vertices);
        assert!(
            moved.len() < mesh.positions.len() / 4,
            "{} of {}",
            moved.len(),
            mesh.positions.len()
        );
    }

    #[test]
    fn a_clean_mesh_is_untouched() {
        let mut mesh = Template::preset(Organ::Lungs, 2).unwrap().mesh;
        let original = mesh.clone();
        let report = untangle(&mut mesh, 30);
        assert_eq!(
            report,
            UntangleReport {
                before: 0,
                after: 0,
                passes: 0,
                moved_vertices: 0
            }
        );
        assert_eq!(mesh, original);
    }

    #[test]
    fn zero_passes_only_counts() {
        let (mut mesh, _) = folded_heart();
        let original = mesh.clone();
        let report = untangle(&mut mesh, 0);
        assert!(report.before > 0 && report.after == report.before && report.passes == 0);
        assert_eq!(mesh, original);
    }
}
