//! Fitting the decoder's mesh to the U-Net's own class probabilities, after the decoder.
//!
//! The decoder places the template's surfaces from sampled U-Net features in a few stages,
//! and on the held-out phantoms its surfaces lie farther from the truth than the boundaries
//! of the same U-Net's probabilities (`results/*/tables.md`: the voxel baseline's Chamfer is
//! lower on most classes). [`fit_to_probabilities`] closes that gap without giving up what the
//! template guarantees: every vertex moves, the connectivity does not, so walls stay shared,
//! every part stays closed and no gap or overlap can appear.
//!
//! Each pass moves every vertex inside one surface — a part's outer surface (part against
//! background) or a wall (part `a` against part `b`) — along its normal to where the inside
//! class stops being the most probable, searched within a few grid voxels. A vertex on a seam,
//! where three classes meet (a wall and the background, or three parts), moves across the seam
//! to the nearest point where those three are equally probable, so a wall smaller than the
//! parts' real contact grows towards it. A part's outer surface that runs into another part
//! stops a quarter voxel short: two outer sheets fitted to one boundary would pinch off
//! background between them. The steps are damped and bounded by the local edge length; a
//! tangential Laplacian step keeps the triangles regular (surface vertices move within their
//! surface, seam vertices along their seam); and the folds left in thin places are smoothed
//! away at the end ([`untangle`]). A vertex that sees no boundary stays where the decoder put
//! it, and a fit that leaves more folds than the decoder's mesh had is not kept.
//!
//! Hand-written: no crate fits a multi-part mesh with shared walls to a probability field.

use glam::{DMat4, DVec3, Vec3};

use crate::mesh::intersect::self_intersections;
use crate::mesh::topology::Topology;
use crate::mesh::untangle::{UNTANGLE_PASSES, UntangleReport, untangle};
use crate::mesh::{ClassKind, LabeledMesh};
use crate::model::parallel::for_each_chunk;
use crate::volume::ImageVolume;
use crate::volume::preprocess::trilinear_each;

/// Passes [`fit_to_probabilities`] runs in the CLI, the page and the evaluation.
pub const FIT_PASSES: usize = 20;

/// The smoothing budget for the folds a fit makes: more than for the decoder's own few
/// folds, as a fit on a noisy real scan makes far more ([`UNTANGLE_PASSES`]).
const FIT_UNTANGLE_PASSES: usize = 3 * UNTANGLE_PASSES;

/// How far a vertex looks for its boundary along its normal, in grid voxels.
const SEARCH_VOXELS: f64 = 2.0;

/// Samples per side of the search along the normal.
const SEARCH_STEPS: usize = 8;

/// The share of the found move a pass takes (the rest comes in later passes, once the
/// neighbours have moved too): damps the oscillation of a vertex between two boundaries.
const STEP: f64 = 0.5;

/// The share of the tangential Laplacian move per pass.
const SMOOTH: f32 = 0.3;

/// How far (grid voxels) a part's outer surface stops short of another part it meets.
const SEPARATION: f64 = 0.25;

/// Vertices per parallel task of a pass.
const MOVES_PER_TASK: usize = 256;

/// The largest move of a vertex in one pass, as a share of its mean edge length.
const MAX_MOVE: f64 = 0.2;

/// The same for a seam vertex: a wall may have to grow by several edges to the parts' real
/// contact (the heart template's septum covers half the phantoms' in the decoder's mesh), and
/// the drag ([`drag_along_seams`]) keeps the surfaces around it from folding as it does.
/// Larger steps (0.4–0.5) grew the walls further on the tuning phantoms but left one-voxel
/// gaps and floaters where the seams overshot.
const SEAM_MAX_MOVE: f64 = 0.3;

/// Rings of surface vertices a seam's move drags along ([`drag_along_seams`]).
const DRAG_RINGS: usize = 20;

/// The share of the drag a surface vertex passes on to the next ring.
const DRAG_DECAY: f64 = 0.95;

/// What [`fit_to_probabilities`] did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FitReport {
    /// Passes run.
    pub passes: usize,
    /// Mean distance (mm) between each vertex's position before and after the fit (before the
    /// folds were smoothed).
    pub mean_move_mm: f64,
    /// Largest such distance (mm).
    pub max_move_mm: f64,
    /// The self-intersections of the fitted mesh (mostly made by the fit in thin places, the
    /// decoder's own among them), smoothed away after it.
    pub untangle: UntangleReport,
    /// Whether the fitted mesh was kept: `false` when folds were left after smoothing, more
    /// than the mesh had before the fit, and the mesh was given back as it came.
    pub kept: bool,
}

/// Moves the vertices of `mesh` (world mm) onto the boundaries of `probabilities` (one volume
/// per class on the network grid, background first, then the parts in the order of
/// `mesh.classes.parts()`) in `passes` passes (see the module doc).
///
/// # Panics
///
/// If `probabilities` does not hold one volume per part plus background, all on one grid.
pub fn fit_to_probabilities(
    mesh: &mut LabeledMesh,
    probabilities: &[ImageVolume],
    passes: usize,
) -> FitReport {
    let parts: Vec<u32> = mesh.classes.parts().collect();
    assert_eq!(
        probabilities.len(),
        parts.len() + 1,
        "one probability volume per part plus background"
    );
    let grid = &probabilities[0];
    assert!(probabilities.iter().all(|p| p.dims == grid.dims));
    let channel = |part: u32| 1 + parts.iter().position(|&p| p == part).expect("a part");
    // (inside, outside) probability channels of each face: its normal points from one to the
    // other (a part's faces out of the part, a wall's out of part `a`).
    let sides: Vec<(usize, usize)> = mesh
        .face_class
        .iter()
        .map(|&c| match mesh.classes.classes[c as usize].kind {
            ClassKind::Part => (channel(c), 0),
            ClassKind::Wall { a, b } => (channel(a), channel(b)),
        })
        .collect();
    let (to_voxel, voxel_mm) = (grid.affine.inverse(), grid.spacing().min_element());
    let topology = Topology::new(mesh.positions.len(), &mesh.triangles);
    let start = mesh.positions.clone();
    let folds_before = self_intersections(&mesh.positions, &mesh.triangles).len();
    let places = places(mesh, &topology);

    let field = Field {
        probabilities,
        to_voxel,
        voxel_mm,
    };
    for _ in 0..passes {
        let surfaces = surface_normals(mesh, &sides);
        let move_of = |v: usize| {
            let x = mesh.positions[v].as_dvec3();
            // No vertex moves farther than a share of its mean edge length in one pass, so
            // neighbours cannot pass each other.
            let ring = topology.vertex_neighbors.row(v);
            let edge = ring
                .iter()
                .map(|&n| x.distance(mesh.positions[n as usize].as_dvec3()))
                .sum::<f64>()
                / ring.len().max(1) as f64;
            let (seam, cap) = match places[v] {
                Place::Seam([a, b]) => (
                    (mesh.positions[a as usize] - mesh.positions[b as usize])
                        .as_dvec3()
                        .try_normalize(),
                    SEAM_MAX_MOVE,
                ),
                _ => (None, MAX_MOVE),
            };
            (field
                .vertex_move(x, &surfaces.of_vertex[v], seam)
                .unwrap_or(DVec3::ZERO)
                * STEP)
                .clamp_length_max(cap * edge)
        };
        // Each vertex's move reads only the positions before the pass: any order, any thread.
        let mut moves = vec![DVec3::ZERO; start.len()];
        for_each_chunk(&mut moves, MOVES_PER_TASK, |i, chunk| {
            for (k, m) in chunk.iter_mut().enumerate() {
                *m = move_of(i * MOVES_PER_TASK + k);
            }
        });
        drag_along_seams(&mut moves, &topology, &places, &surfaces.vertex_normal);
        for (p, m) in mesh.positions.iter_mut().zip(&moves) {
            *p += m.as_vec3();
        }
        smooth_tangentially(mesh, &topology, &places, &surfaces.vertex_normal);
    }
    let moved: Vec<f64> = start
        .iter()
        .zip(&mesh.positions)
        .map(|(a, b)| f64::from(a.distance(*b)))
        .collect();
    let untangle = untangle(mesh, FIT_UNTANGLE_PASSES);
    // The fit never hands back a mesh that folds more than the one it was given.
    let kept = untangle.after <= folds_before;
    if !kept {
        mesh.positions = start;
    }
    FitReport {
        passes,
        mean_move_mm: moved.iter().sum::<f64>() / moved.len().max(1) as f64,
        max_move_mm: moved.iter().copied().fold(0.0, f64::max),
        untangle,
        kept,
    }
}

/// The surfaces each vertex lies on, as (inside, outside) probability channels with their
/// area-weighted normal (pointing from inside to outside), and each vertex's mean normal.
struct SurfaceNormals {
    of_vertex: Vec<Vec<((usize, usize), DVec3)>>,
    vertex_normal: Vec<DVec3>,
}

fn surface_normals(mesh: &LabeledMesh, sides: &[(usize, usize)]) -> SurfaceNormals {
    let n = mesh.positions.len();
    let mut out = SurfaceNormals {
        of_vertex: vec![Vec::new(); n],
        vertex_normal: vec![DVec3::ZERO; n],
    };
    for (t, &side) in mesh.triangles.iter().zip(sides) {
        let [a, b, c] = t.map(|v| mesh.positions[v as usize].as_dvec3());
        let normal = (b - a).cross(c - a);
        for &v in t {
            let entries = &mut out.of_vertex[v as usize];
            match entries.iter_mut().find(|(s, _)| *s == side) {
                Some((_, acc)) => *acc += normal,
                None => entries.push((side, normal)),
            }
            out.vertex_normal[v as usize] += normal;
        }
    }
    out
}

/// The class probabilities, sampled in world millimetres.
struct Field<'a> {
    probabilities: &'a [ImageVolume],
    to_voxel: DMat4,
    voxel_mm: f64,
}

impl Field<'_> {
    /// Every class's probability at world point `x`, into `out` (one value per class).
    fn values(&self, x: DVec3, out: &mut [f32]) {
        trilinear_each(self.probabilities, self.to_voxel.transform_point3(x), out);
    }

    /// The most probable class at world point `x`.
    fn winner(&self, x: DVec3) -> usize {
        let mut values = vec![0.0; self.probabilities.len()];
        self.values(x, &mut values);
        (0..values.len())
            .max_by(|&a, &b| values[a].total_cmp(&values[b]))
            .unwrap_or(0)
    }

    /// The move from `x` along `dir` to where the classes `inside` stop being more probable
    /// than every other class (within [`SEARCH_VOXELS`]); `None` where they do not stop there.
    fn probe(&self, x: DVec3, dir: DVec3, inside: &[usize]) -> Option<DVec3> {
        let mut values = vec![0.0; self.probabilities.len()];
        let g = |t: f64| {
            self.values(x + dir * t, &mut values);
            let (mut ours, mut rival) = (f32::MIN, f32::MIN);
            for (c, &value) in values.iter().enumerate() {
                if inside.contains(&c) {
                    ours = ours.max(value);
                } else {
                    rival = rival.max(value);
                }
            }
            ours - rival
        };
        boundary_offset(g, SEARCH_VOXELS * self.voxel_mm).map(|t| dir * t)
    }

    /// The move from `x` within the plane across `tangent` (a seam's direction) to the
    /// nearest sampled point within [`SEARCH_VOXELS`] where the classes `meeting` are most
    /// nearly equally probable and no other class beats them; `None` when `x` itself is best.
    fn triple_point(&self, x: DVec3, tangent: DVec3, meeting: &[usize]) -> Option<DVec3> {
        let u = tangent.any_orthonormal_vector();
        let w = tangent.cross(u);
        let mut values = vec![0.0; self.probabilities.len()];
        let mut cost = |y: DVec3| {
            self.values(y, &mut values);
            let ours = meeting.iter().map(|&c| values[c]);
            let low = ours.clone().fold(f32::MAX, f32::min);
            let spread = ours.fold(f32::MIN, f32::max) - low;
            let beaten = (0..values.len())
                .filter(|c| !meeting.contains(c))
                .map(|c| (values[c] - low).max(0.0))
                .fold(0.0, f32::max);
            spread + beaten
        };
        let reach = SEARCH_VOXELS * self.voxel_mm;
        let h = reach / SEARCH_STEPS as f64;
        let n = SEARCH_STEPS as i64;
        let mut best = (cost(x), DVec3::ZERO);
        for i in -n..=n {
            for j in -n..=n {
                let m = (u * i as f64 + w * j as f64) * h;
                if m.length() > reach {
                    continue;
                }
                let c = cost(x + m);
                // Ties go to the nearer point, so a seam already in place stays.
                if c < best.0 || (c == best.0 && m.length() < best.1.length()) {
                    best = (c, m);
                }
            }
        }
        (best.1 != DVec3::ZERO).then_some(best.1)
    }

    /// The move of a vertex at `x` on `surfaces` ((inside, outside) channels and normal);
    /// `seam` is the seam's direction there, for a vertex on one. `None`: it stays.
    fn vertex_move(
        &self,
        x: DVec3,
        surfaces: &[((usize, usize), DVec3)],
        seam: Option<DVec3>,
    ) -> Option<DVec3> {
        let mut meeting: Vec<usize> = surfaces.iter().flat_map(|&((a, b), _)| [a, b]).collect();
        meeting.sort_unstable();
        meeting.dedup();
        if meeting.len() >= 3 {
            // On a seam, where three classes meet (a wall and the background, or three
            // parts): the seam moves, across itself, to the nearest point where the three are
            // equally probable, so a wall smaller than the parts' contact grows to it.
            return self.triple_point(x, seam?, &meeting);
        }
        // Fewer than three classes meet only inside one surface.
        let &[((inside, outside), n)] = surfaces else {
            return None;
        };
        let n = n.try_normalize()?;
        let m = self.probe(x, n, &[inside])?;
        // A part's outer surface that meets another part there (where their wall is smaller
        // than their contact) stops short of it: two outer sheets fitted to one boundary would
        // pinch off background between them.
        let beyond = self.winner(x + m + n * (0.5 * self.voxel_mm));
        Some(if outside == 0 && beyond != 0 {
            m - n * (SEPARATION * self.voxel_mm)
        } else {
            m
        })
    }
}

/// Where along the normal, within ±`reach`, `g` (inside minus outside probability) crosses
/// from positive to negative, nearest to 0 (linear between samples); `None` when it does not
/// cross there, so a vertex that sees no boundary stays where the decoder put it.
fn boundary_offset(mut g: impl FnMut(f64) -> f32, reach: f64) -> Option<f64> {
    let h = reach / SEARCH_STEPS as f64;
    let n = SEARCH_STEPS as i64;
    let samples: Vec<(f64, f32)> = (-n..=n).map(|i| (i as f64 * h, g(i as f64 * h))).collect();
    samples
        .windows(2)
        .filter(|w| w[0].1 > 0.0 && w[1].1 <= 0.0)
        .map(|w| {
            let ((t0, g0), (t1, g1)) = (w[0], w[1]);
            t0 + (t1 - t0) * f64::from(g0 / (g0 - g1))
        })
        .min_by(|a, b| a.abs().total_cmp(&b.abs()))
}

/// Where a vertex lies, which decides how it moves and how it is smoothed.
#[derive(Clone, Copy)]
enum Place {
    /// Inside one surface: all its faces have one class.
    Surface,
    /// On a seam (where a wall meets outer surfaces, or walls meet), between its two
    /// neighbours along the seam (those whose faces have every class its faces have).
    Seam([u32; 2]),
    /// Where seams meet (or a seam ends): it is not smoothed and finds no seam direction.
    Corner,
}

/// The [`Place`] of every vertex; the connectivity never changes, so neither do they.
fn places(mesh: &LabeledMesh, topology: &Topology) -> Vec<Place> {
    // The classes of the faces around each vertex, sorted.
    let mut classes = vec![Vec::new(); mesh.positions.len()];
    for (t, &c) in mesh.triangles.iter().zip(&mesh.face_class) {
        for &v in t {
            let list: &mut Vec<u32> = &mut classes[v as usize];
            if let Err(at) = list.binary_search(&c) {
                list.insert(at, c);
            }
        }
    }
    (0..classes.len())
        .map(|v| {
            if classes[v].len() == 1 {
                return Place::Surface;
            }
            let along: Vec<u32> = topology
                .vertex_neighbors
                .row(v)
                .iter()
                .copied()
                .filter(|&n| {
                    classes[v]
                        .iter()
                        .all(|c| classes[n as usize].binary_search(c).is_ok())
                })
                .collect();
            match along[..] {
                [a, b] => Place::Seam([a, b]),
                _ => Place::Corner,
            }
        })
        .collect()
}

/// Adds to each surface vertex's move the seams' moves around it, carried over the surface
/// ring by ring ([`DRAG_RINGS`], each passing on [`DRAG_DECAY`] of the mean of its
/// neighbours') and kept within the vertex's tangent plane. A wall growing to the parts' real
/// contact moves its seam several edges across the outer surfaces ahead of it; moved alone,
/// the seam would run over their vertices and fold them, and the folds smoothed away at the
/// end would pull the wall back. Dragged along, the surfaces make room as a sheet does.
fn drag_along_seams(moves: &mut [DVec3], topology: &Topology, places: &[Place], normals: &[DVec3]) {
    let mut drag: Vec<DVec3> = moves
        .iter()
        .zip(places)
        .map(|(&m, place)| match place {
            Place::Seam(_) => m,
            _ => DVec3::ZERO,
        })
        .collect();
    for _ in 0..DRAG_RINGS {
        let old = drag.clone();
        for (v, d) in drag.iter_mut().enumerate() {
            let Place::Surface = places[v] else {
                continue;
            };
            let ring = topology.vertex_neighbors.row(v);
            if ring.is_empty() {
                continue;
            }
            let mean = ring.iter().map(|&n| old[n as usize]).sum::<DVec3>() / ring.len() as f64;
            let n = normals[v].normalize_or_zero();
            *d = (mean - n * mean.dot(n)) * DRAG_DECAY;
        }
    }
    for ((m, d), place) in moves.iter_mut().zip(&drag).zip(places) {
        if let Place::Surface = place {
            *m += *d;
        }
    }
}

/// One damped Laplacian step that keeps the surfaces where the fit put them: a vertex inside
/// a surface moves only within it (the component along its normal removed), a vertex on a
/// seam only along the seam (towards the mean of its neighbours on the same seam), and a
/// vertex where seams meet not at all.
fn smooth_tangentially(
    mesh: &mut LabeledMesh,
    topology: &Topology,
    places: &[Place],
    normals: &[DVec3],
) {
    let old = mesh.positions.clone();
    for (v, p) in mesh.positions.iter_mut().enumerate() {
        let lap = match places[v] {
            Place::Surface => {
                let ring = topology.vertex_neighbors.row(v);
                if ring.is_empty() {
                    continue;
                }
                let mean = ring.iter().map(|&n| old[n as usize]).sum::<Vec3>() / ring.len() as f32;
                let lap = mean - old[v];
                let n = normals[v].as_vec3().normalize_or_zero();
                lap - n * lap.dot(n)
            }
            Place::Seam([a, b]) => (old[a as usize] + old[b as usize]) * 0.5 - old[v],
            Place::Corner => continue,
        };
        *p = old[v] + lap * SMOOTH;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::geometry::enclosed_volume;
    use crate::surface::voxelise_part;
    use crate::template::{Organ, Template};
    use glam::DMat4;

    #[test]
    fn the_boundary_is_the_sign_change_nearest_zero_interpolated_linearly() {
        // A linear g crosses exactly where it is zero, also between samples.
        let t = boundary_offset(|t| (0.7 - t) as f32, 2.0).unwrap();
        assert!((t - 0.7).abs() < 1e-6, "{t}");
        let t = boundary_offset(|t| (-1.3 - t) as f32, 2.0).unwrap();
        assert!((t + 1.3).abs() < 1e-6, "{t}");
        // Two crossings from inside to outside: the nearer one.
        let g = |t: f64| {
            if t < 0.0 {
                (-1.5 - t) as f32
            } else {
                (0.5 - t) as f32
            }
        };
        assert!((boundary_offset(g, 2.0).unwrap() - 0.5).abs() < 1e-6);
        // Outside to inside is not a boundary of the inside class; nor is no crossing.
        assert_eq!(boundary_offset(|t| (t - 0.5) as f32, 2.0), None);
        assert_eq!(boundary_offset(|_| 1.0, 2.0), None);
    }

    /// The heart template at `scale` mm per template unit, and one-hot probabilities of the
    /// same template at `truth_scale` on a 3.5 mm grid around it.
    fn heart_and_probabilities(scale: f32, truth_scale: f32) -> (LabeledMesh, Vec<ImageVolume>) {
        let template = Template::preset(Organ::Heart, 2).unwrap().mesh;
        let scaled = |s: f32| {
            let mut m = template.clone();
            m.map_positions(|p| p * s);
            m
        };
        let truth = scaled(truth_scale);
        let dims = [36; 3];
        let h = 3.5;
        let affine = DMat4::from_scale_rotation_translation(
            DVec3::splat(h),
            glam::DQuat::IDENTITY,
            DVec3::splat(-17.5 * h),
        );
        let inside: Vec<Vec<bool>> = truth
            .classes
            .parts()
            .map(|p| voxelise_part(&truth, p, dims, affine).unwrap())
            .collect();
        let n = dims.iter().product::<usize>();
        let background = (0..n)
            .map(|i| f32::from(!inside.iter().any(|m| m[i])))
            .collect();
        let mut probabilities = vec![ImageVolume::new(dims, background, affine).unwrap()];
        for m in &inside {
            let data = m.iter().map(|&b| f32::from(b)).collect();
            probabilities.push(ImageVolume::new(dims, data, affine).unwrap());
        }
        (scaled(scale), probabilities)
    }

    fn part_volumes(mesh: &LabeledMesh) -> Vec<f64> {
        mesh.classes
            .parts()
            .map(|p| enclosed_volume(&mesh.positions, &mesh.closed_surface_triangles(p)))
            .collect()
    }

    #[test]
    fn a_mesh_too_small_grows_to_the_parts_the_probabilities_show_walls_with_them() {
        // The truth is the template 15 % larger: every part 52 % larger in volume.
        let (mut mesh, probabilities) = heart_and_probabilities(40.0, 46.0);
        let (truth, _) = heart_and_probabilities(46.0, 46.0);
        let before = mesh.clone();
        let report = fit_to_probabilities(&mut mesh, &probabilities, FIT_PASSES);
        assert!(report.kept, "{report:?}");
        assert_eq!(
            mesh.triangles, before.triangles,
            "the connectivity is the template's"
        );
        assert_eq!(mesh.face_class, before.face_class);
        mesh.validate().unwrap();
        assert!(self_intersections(&mesh.positions, &mesh.triangles).is_empty());
        let parts = [&before, &mesh, &truth].map(part_volumes);
        assert_grew_to("part, mm³", &parts, 0.7, 0.12);
        // Every wall starts 24 % short of the truth's area: the seams must travel across the
        // outer surfaces for the walls to reach it. They end within a voxel of the truth's
        // seams, which on this 3.5 mm grid is 20 % of a wall's area.
        let walls = [&before, &mesh, &truth].map(wall_areas);
        assert_grew_to("wall, mm²", &walls, 0.8, 0.2);
    }

    /// Each of the `[start, fitted, wanted]` values started below `short` × wanted and was
    /// fitted to within `tolerance` of it.
    fn assert_grew_to(
        what: &str,
        [start, fitted, wanted]: &[Vec<f64>; 3],
        short: f64,
        tolerance: f64,
    ) {
        for ((s, f), w) in start.iter().zip(fitted).zip(wanted) {
            assert!(
                *s < short * w,
                "{what}: started at {s:.0}, the truth {w:.0}"
            );
            assert!(
                (f / w - 1.0).abs() < tolerance,
                "{what}: fitted {f:.0} against {w:.0} (started at {s:.0})"
            );
        }
    }

    #[test]
    fn a_mesh_on_the_boundaries_stays_within_a_voxel() {
        let (mut mesh, probabilities) = heart_and_probabilities(46.0, 46.0);
        let before = part_volumes(&mesh);
        let report = fit_to_probabilities(&mut mesh, &probabilities, FIT_PASSES);
        // The one-hot boundary lies within half a voxel (1.75 mm) of the surface it came from,
        // and the parts keep their volumes.
        assert!(report.mean_move_mm < 1.75, "{report:?}");
        assert_eq!(report.untangle.before, 0, "{report:?}");
        for (a, b) in before.iter().zip(part_volumes(&mesh)) {
            assert!((b / a - 1.0).abs() < 0.05, "{a} -> {b}");
        }
    }

    #[test]
    fn probabilities_without_the_organ_leave_the_parts_as_they_were() {
        // All background: no part is more probable anywhere, so no vertex finds a boundary;
        // only the tangential smoothing moves vertices, within their surfaces.
        let (mut mesh, mut probabilities) = heart_and_probabilities(40.0, 40.0);
        for (c, p) in probabilities.iter_mut().enumerate() {
            p.data.fill(if c == 0 { 1.0 } else { 0.0 });
        }
        let before = part_volumes(&mesh);
        let report = fit_to_probabilities(&mut mesh, &probabilities, FIT_PASSES);
        for (a, b) in before.iter().zip(part_volumes(&mesh)) {
            assert!((b / a - 1.0).abs() < 0.02, "{a} -> {b} ({report:?})");
        }
    }

    fn wall_areas(mesh: &LabeledMesh) -> Vec<f64> {
        let areas = mesh.face_areas();
        mesh.classes
            .walls()
            .map(|w| {
                mesh.faces_of_class(w)
                    .iter()
                    .map(|&f| f64::from(areas[f as usize]))
                    .sum()
            })
            .collect()
    }

    #[test]
    fn a_seam_drags_the_surfaces_beside_it_within_their_tangent_planes() {
        let mesh = Template::preset(Organ::Heart, 2).unwrap().mesh;
        let topology = Topology::new(mesh.positions.len(), &mesh.triangles);
        let places = places(&mesh, &topology);
        let sides = vec![(0, 0); mesh.triangles.len()];
        let normals = surface_normals(&mesh, &sides).vertex_normal;
        // Every seam vertex moves 1 mm along x; nothing else moves of its own.
        let push = DVec3::X;
        let mut moves: Vec<DVec3> = places
            .iter()
            .map(|p| match p {
                Place::Seam(_) => push,
                _ => DVec3::ZERO,
            })
            .collect();
        drag_along_seams(&mut moves, &topology, &places, &normals);
        // Rings of surface vertices around the seams, by graph distance.
        let mut ring = vec![usize::MAX; moves.len()];
        let mut frontier: Vec<usize> = (0..moves.len())
            .filter(|&v| matches!(places[v], Place::Seam(_)))
            .collect();
        for &v in &frontier {
            ring[v] = 0;
        }
        for k in 1..=4 {
            let mut next = Vec::new();
            for &v in &frontier {
                for &n in topology.vertex_neighbors.row(v) {
                    if ring[n as usize] == usize::MAX
                        && matches!(places[n as usize], Place::Surface)
                    {
                        ring[n as usize] = k;
                        next.push(n as usize);
                    }
                }
            }
            frontier = next;
        }
        let mut mean_by_ring = [(0.0, 0usize); 5];
        for (v, m) in moves.iter().enumerate() {
            match places[v] {
                Place::Seam(_) => assert_eq!(*m, push, "a seam's own move is kept"),
                Place::Corner => assert_eq!(*m, DVec3::ZERO, "corners are not dragged"),
                Place::Surface => {
                    let n = normals[v].normalize();
                    assert!(
                        m.dot(n).abs() < 1e-9,
                        "off its surface: {m} against normal {n}"
                    );
                    assert!(m.length() < 1.0);
                    if ring[v] <= 4 {
                        mean_by_ring[ring[v]].0 += m.length();
                        mean_by_ring[ring[v]].1 += 1;
                    }
                }
            }
        }
        let means: Vec<f64> = mean_by_ring[1..]
            .iter()
            .map(|&(sum, count)| sum / count as f64)
            .collect();
        assert!(means[0] > 0.3, "the first ring follows the seam: {means:?}");
        assert!(
            means.windows(2).all(|w| w[1] < w[0]),
            "the drag fades with the distance from the seam: {means:?}"
        );
    }
}
