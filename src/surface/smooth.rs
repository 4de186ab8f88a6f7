//! Constrained smoothing of a Surface Net: iterative relaxation in which each vertex moves
//! towards the mean of its neighbours *in the same stratum*, then is clamped to its
//! voxel-corner cell, so the surface never leaves the band the voxels allow.
//!
//! Strata, from the mesh edges of the quads (a mesh edge is a *junction* when 3+ labels meet
//! on it):
//! - surface vertices (no junction edge): all edge neighbours;
//! - junction-line vertices (exactly two junction edges, both between the same labels): only
//!   their two neighbours along the line, so the line stays a line;
//! - corners (where junction lines meet or end) and the vertices [`super::nets::build`]
//!   inserts on doubled edges: fixed; face centres follow their polygon.
//!
//! Each pass is a step towards the stratum mean followed, by default, by a slightly larger
//! step away from it (Taubin's λ|μ scheme: Taubin 1995, "A signal processing approach to fair
//! surface design", SIGGRAPH): the staircase of the voxels is removed while the low
//! frequencies of the shape, and so its volume, are kept. Plain Laplacian relaxation
//! (`inflation: 0`) shrinks a radius-10 ball by about 5 % in 16 passes; λ|μ leaves it within
//! 1.5 % of 4/3·πr³. Walls stay identical for both parts because they are one set of faces.
//! Averaging commutes with affine maps, so smoothing in voxel coordinates equals smoothing in
//! world coordinates (anisotropic or oblique grids included) except for the clamp, which is a
//! box in voxels.
//!
//! Smoothing can fold sheets into each other where they meet at sharp angles (a wall meeting
//! an outer surface at the volume border). Untangling then moves the vertices of every
//! intersecting triangle pair back towards their unsmoothed positions (the voxel surface)
//! until the exact check of `mesh::intersect` finds nothing.

use super::nets::Net;
use crate::mesh::intersect::self_intersections;
use glam::{DMat4, DVec3};
use serde::{Deserialize, Serialize};

/// Settings of the constrained smoothing; missing JSON fields take the defaults.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SmoothOptions {
    /// Relaxation passes (0 keeps the voxel-corner surface). Default 16.
    pub iterations: u32,
    /// Taubin's λ: fraction of the way to the neighbour mean moved per pass, in (0, 1].
    /// Default 0.5.
    pub relaxation: f64,
    /// Taubin's μ: after each relaxation step, a step of this fraction *away* from the
    /// neighbour mean, which undoes the shrinking of plain Laplacian smoothing (a sphere of
    /// radius 10 voxels loses about 5 % of its volume in 16 Laplacian passes). 0 gives plain
    /// Laplacian relaxation; use a value slightly above `relaxation`. Default 0.53.
    pub inflation: f64,
    /// After smoothing, move the vertices of self-intersecting triangles back towards their
    /// unsmoothed positions until no triangles intersect (costs one exact BVH check per
    /// round; usually one round). Default true.
    pub untangle: bool,
    /// Half-width of the box around the cell centre a vertex may occupy, in voxels. The cell
    /// itself is ±0.5; the default keeps 0.05 voxel from its faces so that the two sides of a
    /// one-voxel-thin structure never meet. Default 0.45.
    pub constraint: f64,
}

impl Default for SmoothOptions {
    fn default() -> Self {
        Self {
            iterations: 16,
            relaxation: 0.5,
            inflation: 0.53,
            constraint: 0.45,
            untangle: true,
        }
    }
}

/// Vertex counts per stratum, and what untangling did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct SmoothStats {
    /// Vertices averaged over all their neighbours.
    pub surface: usize,
    /// Vertices on junction lines, averaged along the line.
    pub junction: usize,
    /// Vertices that do not move (corners, inserted and centre vertices).
    pub fixed: usize,
    /// Vertices moved back towards their unsmoothed position to undo self-intersections.
    pub untangled: usize,
    /// Self-intersecting triangle pairs left after untangling (0 unless the unsmoothed
    /// surface itself intersects).
    pub intersections_left: usize,
}

/// Neighbours each vertex averages over (empty for fixed vertices), in compressed rows.
struct Stencils {
    offsets: Vec<u32>,
    items: Vec<u32>,
    stats: SmoothStats,
}

/// Labels meeting on each mesh edge decide its kind; see the module docs.
fn stencils(net: &Net) -> Stencils {
    let (num_vertices, quad_slots) = (net.positions.len(), &net.quad_slots);
    // (edge key, polygon) sorted by key groups every polygon of an edge.
    let mut edge_quads: Vec<(u64, u32)> = Vec::with_capacity(net.quads.len() * 4);
    for q in 0..net.quads.len() {
        let (poly, len) = net.polygon(q);
        for k in 0..len {
            let (a, b) = (poly[k], poly[(k + 1) % len]);
            edge_quads.push(((a.min(b) as u64) << 32 | a.max(b) as u64, q as u32));
        }
    }
    edge_quads.sort_unstable();
    let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); num_vertices];
    // Junction edges per vertex: (other end, sorted labels on the edge).
    let mut junctions: Vec<Vec<(u32, Vec<u16>)>> = vec![Vec::new(); num_vertices];
    let mut i = 0;
    while i < edge_quads.len() {
        let key = edge_quads[i].0;
        let mut j = i;
        let mut labels: Vec<u16> = Vec::new();
        while j < edge_quads.len() && edge_quads[j].0 == key {
            labels.extend(quad_slots[edge_quads[j].1 as usize]);
            j += 1;
        }
        labels.sort_unstable();
        labels.dedup();
        let (a, b) = ((key >> 32) as u32, key as u32);
        neighbours[a as usize].push(b);
        neighbours[b as usize].push(a);
        if labels.len() >= 3 {
            junctions[a as usize].push((b, labels.clone()));
            junctions[b as usize].push((a, labels));
        }
        i = j;
    }
    let mut offsets = Vec::with_capacity(num_vertices + 1);
    offsets.push(0);
    let mut items = Vec::new();
    let mut stats = SmoothStats::default();
    for v in 0..num_vertices {
        if net.pinned[v] {
            stats.fixed += 1;
            offsets.push(items.len() as u32);
            continue;
        }
        match junctions[v].as_slice() {
            [] => {
                stats.surface += 1;
                items.extend(&neighbours[v]);
            }
            [(a, la), (b, lb)] if la == lb => {
                stats.junction += 1;
                items.extend([*a, *b]);
            }
            _ => stats.fixed += 1,
        }
        offsets.push(items.len() as u32);
    }
    Stencils {
        offsets,
        items,
        stats,
    }
}

/// Smooths `net.positions` in place (see the module docs), then untangles if asked
/// (`affine`: voxel → world, for the exact intersection test on the final coordinates).
pub fn smooth(net: &mut Net, options: &SmoothOptions, affine: DMat4) -> SmoothStats {
    let mut stats = relax(net, options);
    net.update_centres();
    if options.untangle && options.iterations > 0 {
        (stats.untangled, stats.intersections_left) = untangle(net, affine);
    }
    stats
}

/// Rounds of halving the way back before snapping the remaining culprits to their start.
const UNTANGLE_ROUNDS: usize = 6;

/// Moves the vertices of intersecting triangles halfway back to their unsmoothed positions
/// (`net.start`, which nothing here changes: no copy of it is needed), repeatedly, and
/// finally all the way. Returns (vertices moved, pairs still intersecting).
fn untangle(net: &mut Net, affine: DMat4) -> (usize, usize) {
    let mut moved = vec![false; net.positions.len()];
    let mut left = 0;
    for round in 0..=UNTANGLE_ROUNDS + 1 {
        net.update_centres();
        let tris: Vec<[u32; 3]> = net.triangles(affine).into_iter().map(|(t, _)| t).collect();
        let world: Vec<glam::Vec3> = net
            .positions
            .iter()
            .map(|&p| affine.transform_point3(p).as_vec3())
            .collect();
        let pairs = self_intersections(&world, &tris);
        left = pairs.len();
        if pairs.is_empty() || round > UNTANGLE_ROUNDS {
            break;
        }
        let mut culprits: Vec<u32> = pairs
            .iter()
            .flat_map(|&(f, g)| tris[f as usize].into_iter().chain(tris[g as usize]))
            .collect();
        culprits.sort_unstable();
        culprits.dedup();
        for v in culprits {
            let (p, o) = (net.positions[v as usize], net.start[v as usize]);
            net.positions[v as usize] = if round < UNTANGLE_ROUNDS {
                0.5 * (p + o)
            } else {
                o
            };
            moved[v as usize] = true;
        }
    }
    (moved.iter().filter(|&&m| m).count(), left)
}

/// The relaxation passes; returns the strata counts.
fn relax(net: &mut Net, options: &SmoothOptions) -> SmoothStats {
    let s = stencils(net);
    let relax = if options.relaxation.is_finite() {
        options.relaxation.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let half = if options.constraint.is_finite() {
        options.constraint.clamp(0.0, 0.5)
    } else {
        0.0
    };
    let inflate = if options.inflation.is_finite() {
        options.inflation.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut next = net.positions.clone();
    let steps: &[f64] = if inflate > 0.0 {
        &[relax, -inflate]
    } else {
        &[relax]
    };
    for _ in 0..options.iterations {
        for &factor in steps {
            for (v, out) in next.iter_mut().enumerate() {
                let row = &s.items[s.offsets[v] as usize..s.offsets[v + 1] as usize];
                if row.is_empty() {
                    continue;
                }
                let mean = row
                    .iter()
                    .map(|&u| net.positions[u as usize])
                    .sum::<DVec3>()
                    / row.len() as f64;
                let p = net.positions[v];
                let centre = DVec3::new(
                    net.cell[v][0] as f64,
                    net.cell[v][1] as f64,
                    net.cell[v][2] as f64,
                ) + 0.5;
                *out = (p + factor * (mean - p)).clamp(centre - half, centre + half);
            }
            std::mem::swap(&mut net.positions, &mut next);
            next.copy_from_slice(&net.positions);
        }
    }
    s.stats
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::surface::nets::build;

    #[test]
    fn strata_of_two_boxes_and_clamping() {
        // Two 2×2×2 boxes side by side along x: the wall's rim is a junction line.
        let dims = [4, 2, 2];
        let slots: Vec<u16> = (0..16).map(|i| if i % 4 < 2 { 1 } else { 2 }).collect();
        let mut net = build(dims, &slots).unwrap();
        let before = net.positions.clone();
        let stats = smooth(
            &mut net,
            &SmoothOptions {
                iterations: 50,
                relaxation: 1.0,
                inflation: 0.0,
                constraint: 0.3,
                untangle: false,
            },
            DMat4::IDENTITY,
        );
        // The wall rim at x = 1.5 is a loop of 8 vertices around the 3×3 wall grid; its
        // corners still have two junction edges with the same labels: all on the line.
        assert_eq!(stats.junction, 8);
        assert_eq!(stats.fixed, 0);
        assert_eq!(stats.surface, net.positions.len() - 8);
        for (p, q) in net.positions.iter().zip(&before) {
            assert!((*p - *q).abs().max_element() <= 0.3 + 1e-12);
        }
        // The junction line stays in its plane x = 1.5 (neighbours on the line share it).
        for (v, q) in before.iter().enumerate() {
            if q.x == 1.5 && (q.y != 0.5 || q.z != 0.5) {
                assert!((net.positions[v].x - 1.5).abs() < 1e-12);
            }
        }
    }
}
