//! Multi-label Surface Nets (after VTK's vtkSurfaceNets3D, written from its description).
//!
//! Surface Nets: S. F. F. Gibson, "Constrained elastic surface nets: generating smooth
//! surfaces from binary segmented data", MICCAI 1998. Several labels in one net, sharing
//! their interfaces: S. F. Frisken, "SurfaceNets for multi-label segmentations with
//! preservation of sharp boundaries", JCGT 11(1), 2022, which vtkSurfaceNets3D implements.
//!
//! Voxel values are *slots* (0 = background, `i + 1` = part `i`); the grid is padded with
//! background so that parts touching the border close. A *cell* is the cube spanned by 2×2×2
//! voxel centres; its vertex starts at the shared voxel corner. For every pair of
//! face-adjacent voxels with different slots there is one quad, joining the vertices of the
//! four cells around the voxel-centre segment of that pair (the cube edge). A vertex used by
//! several label pairs is one vertex, so walls and outer faces share it exactly.
//!
//! # Non-manifold configurations
//!
//! With one vertex per cell, a label can pinch: two voxels of one label touching across a
//! face diagonal (4 quads on one mesh edge), or across the body diagonal of a cell (two cones
//! on one vertex). They are resolved per cube face, identically for the two cells sharing it:
//!
//! - a face whose diagonal has one label X and whose other two corners are not X: X connects
//!   across the face, the two other corners are cut off, and the 4 quads form two mesh edges
//!   (one around each cut-off corner). When both diagonals are such pairs (a 2-label
//!   checkerboard), the label with the higher slot connects (a part connects over background).
//!   When the other two corners have two different labels, X must connect, or those labels'
//!   surfaces would not close.
//! - otherwise all the face's quads meet on one mesh edge (2 quads, or 3–4 at a junction where
//!   3–4 labels meet).
//!
//! Inside a cell, the quads that share a mesh edge must share the cell's vertex; the
//! connected groups of quads (through shared mesh edges) each get their own vertex. Body
//! diagonals are therefore never connected through a cell (like marching cubes without
//! tunnels).
//!
//! A face whose diagonal connects carries two mesh edges between the same two cells. When
//! both cells give them the same vertex (the label is connected across the diagonal *and*
//! the other label around it on both sides: an 18-connected neck), the two edges would
//! collapse into one edge with four faces. Each then gets a vertex inserted on the face (the
//! quads become polygons fanned around a centre vertex), so the neck is a thin tube; see
//! [`build`]. With this, every label's surface is closed and consistently oriented, for any
//! input.
//!
//! Each label's sheet at a vertex is also a single disk in every 2-label configuration
//! (checked exhaustively in the tests). With 3+ labels in one cell it can be two disks on one
//! vertex (a pinch), when two separate regions of one label are both reached through junction
//! lines of the same group. The simplest case: a 2-label checkerboard face above a floor of a
//! third label; whichever label connects across the diagonal, the other one's two voxels both
//! touch the floor at the cell's vertex. Such a vertex is split into 2 (or 3) vertices joined
//! by new edges inside the cell: every mesh edge of the vertex goes to one of them, and the
//! quads whose two mesh edges go to different ones run along the new edge (their corner
//! becomes a chain of two vertices). The split is found by exhaustive search over the
//! partitions of the vertex's (at most 12) mesh edges, memoised per cell pattern: the fewest
//! vertices, then the fewest quads along new edges, such that every part's sheet is one disk
//! at each new vertex (oriented: a part's two quads along a new edge must run opposite ways).
//! This resolves every 3-label pattern and all but 89 of the 8280 ordered cell patterns (those
//! have 4–6 labels in one cell). The rest are counted in [`Net::non_manifold`]
//! (background pinches harm no part and are not counted): the surface is still closed and
//! oriented there, only not vertex-manifold.

use super::SurfaceError;
use glam::DVec3;
use std::collections::HashMap;

/// A cube edge with equal labels at its ends (no quad), or a side with no mesh edge.
pub const NONE: u8 = u8::MAX;

/// How one cell's active cube edges are grouped into vertices.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CellTopology {
    /// Group of each of the 12 cube edges (`NONE` where the labels agree): quads connected
    /// through shared mesh edges.
    pub edge_group: [u8; 12],
    /// Number of groups (one vertex each before splits).
    pub groups: u8,
    /// The two mesh-edge nodes (`face·2 + index`, see [`resolve_face`]) each active cube edge
    /// joins: its quad crosses those two cube faces.
    pub edge_nodes: [[u8; 2]; 12],
    /// The cell's vertex (local index) at each of the two nodes of each active cube edge: the
    /// same for both unless the edge's group was split and its quad crosses the split.
    pub edge_vertex: [[u8; 2]; 12],
    /// The cell's vertices, after splits.
    pub vertices: u8,
    /// Groups split into 2–3 vertices joined by new edges, to un-pinch a part.
    pub split_groups: u8,
    /// (group, part) pairs still pinched: no split into ≤ 3 vertices un-pinches them.
    pub non_manifold: u8,
}

/// Corner bit `a` of corner `c` (bit 0 = +x, 1 = +y, 2 = +z).
fn bit(c: usize, a: usize) -> usize {
    (c >> a) & 1
}

/// Cube edge id `4d + b_u + 2 b_w` of the edge between corners `a` and `b` (which differ in
/// exactly one bit, axis `d`), with `u = d+1`, `w = d+2` (mod 3) and `b_*` the start corner's bits.
pub fn edge_id(a: usize, b: usize) -> usize {
    let d = (a ^ b).trailing_zeros() as usize;
    let s = a.min(b);
    4 * d + bit(s, (d + 1) % 3) + 2 * bit(s, (d + 2) % 3)
}

/// The two corners of cube edge `e`, the start (lower) one first.
pub fn edge_corners(e: usize) -> (usize, usize) {
    let (d, m) = (e / 4, e % 4);
    let s = ((m & 1) << ((d + 1) % 3)) | ((m >> 1) << ((d + 2) % 3));
    (s, s | (1 << d))
}

/// Corners of cube face `f` (axis `f / 2`, side `f % 2`) in cyclic order.
fn face_corners(f: usize) -> [usize; 4] {
    let (d, side) = (f / 2, f % 2);
    let (u, w) = ((d + 1) % 3, (d + 2) % 3);
    [(0, 0), (1, 0), (1, 1), (0, 1)].map(|(a, b)| (side << d) | (a << u) | (b << w))
}

/// Mesh edge (0 or 1) of each side `k` (joining corners `k`, `k+1`) of a face with corner
/// labels `l` in cyclic order, `NONE` for sides with equal labels. See the module docs.
pub fn resolve_face(l: [u16; 4]) -> [u8; 4] {
    let diag0 = l[0] == l[2] && l[1] != l[0] && l[3] != l[0];
    let diag1 = l[1] == l[3] && l[0] != l[1] && l[2] != l[1];
    let cut = match (diag0, diag1) {
        (true, true) if l[0] > l[1] => Some([1, 3]),
        (true, true) => Some([0, 2]),
        (true, false) => Some([1, 3]),
        (false, true) => Some([0, 2]),
        (false, false) => None,
    };
    let mut out = [NONE; 4];
    match cut {
        // A cut-off corner c's two sides are c-1 and c; all four sides are active here.
        Some([c1, c2]) => {
            out[(c1 + 3) % 4] = 0;
            out[c1] = 0;
            out[(c2 + 3) % 4] = 1;
            out[c2] = 1;
        }
        None => {
            for (k, o) in out.iter_mut().enumerate() {
                if l[k] != l[(k + 1) % 4] {
                    *o = 0;
                }
            }
        }
    }
    out
}

fn find(parent: &mut [u8], mut x: u8) -> u8 {
    while parent[x as usize] != x {
        parent[x as usize] = parent[parent[x as usize] as usize];
        x = parent[x as usize];
    }
    x
}

fn union(parent: &mut [u8], a: u8, b: u8) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        parent[ra.max(rb) as usize] = ra.min(rb);
    }
}

/// Groups the active cube edges of a cell with corner slots `l` into vertices, splitting
/// groups where a part would pinch (see the module docs).
pub fn analyse_cell(l: [u16; 8]) -> CellTopology {
    let mut parent: [u8; 12] = std::array::from_fn(|i| i as u8);
    let mut nodes = [[NONE; 2]; 12];
    for f in 0..6 {
        let c = face_corners(f);
        let sides: [usize; 4] = std::array::from_fn(|k| edge_id(c[k], c[(k + 1) % 4]));
        let r = resolve_face(c.map(|i| l[i]));
        for node in 0..2u8 {
            let members: Vec<usize> = (0..4).filter(|&k| r[k] == node).map(|k| sides[k]).collect();
            for w in members.windows(2) {
                union(&mut parent, w[0] as u8, w[1] as u8);
            }
            for &e in &members {
                let slot = if nodes[e][0] == NONE { 0 } else { 1 };
                nodes[e][slot] = f as u8 * 2 + node;
            }
        }
    }
    let active = |e: usize| {
        let (a, b) = edge_corners(e);
        l[a] != l[b]
    };
    let mut edge_group = [NONE; 12];
    let mut roots: Vec<u8> = Vec::new();
    for e in (0..12).filter(|&e| active(e)) {
        let r = find(&mut parent, e as u8);
        let g = roots.iter().position(|&x| x == r).unwrap_or_else(|| {
            roots.push(r);
            roots.len() - 1
        });
        edge_group[e] = g as u8;
    }
    let mut t = CellTopology {
        edge_group,
        groups: roots.len() as u8,
        edge_nodes: nodes,
        edge_vertex: [[NONE; 2]; 12],
        vertices: 0,
        split_groups: 0,
        non_manifold: 0,
    };
    for g in 0..t.groups {
        let edges: Vec<usize> = (0..12).filter(|&e| edge_group[e] == g).collect();
        let arcs: Vec<Arc> = edges.iter().map(|&e| arc(e, &nodes, &l)).collect();
        let pinched = pinched_parts(&arcs);
        let split = if pinched > 0 { find_split(&arcs) } else { None };
        let base = t.vertices;
        match split {
            Some(s) => {
                for &e in &edges {
                    t.edge_vertex[e] = nodes[e].map(|n| base + s.cluster[n as usize]);
                }
                t.vertices += s.k;
                t.split_groups += 1;
            }
            None => {
                for &e in &edges {
                    t.edge_vertex[e] = [base; 2];
                }
                t.vertices += 1;
                t.non_manifold += pinched;
            }
        }
    }
    t
}

/// One quad at a vertex: the mesh-edge node it comes from and the one it goes to, in the
/// quad's winding (normal from the voxel with the first slot into the one with the second),
/// and those two slots. A part on the second side sees the arc reversed.
type Arc = (u8, u8, u16, u16);

/// The arc of cube edge `e` (axis d, start-corner bits a along u = d+1 and b along w = d+2).
/// Around the cube edge the quad visits the four cells counter-clockwise about +d; at this
/// cell it comes from the neighbour across the w face and goes to the one across the u face
/// when a = b, and the other way round when a ≠ b.
fn arc(e: usize, nodes: &[[u8; 2]; 12], l: &[u16; 8]) -> Arc {
    let d = e / 4;
    let (u, w) = ((d + 1) % 3, (d + 2) % 3);
    let (a, b) = (e % 2, (e / 2) % 2);
    let on = |face: usize| {
        nodes[e]
            .into_iter()
            .find(|&n| n != NONE && n as usize / 2 == face)
            .unwrap_or(NONE)
    };
    let (nu, nw) = (on(2 * u + a), on(2 * w + b));
    let (start, end) = edge_corners(e);
    let (from, to) = if a == b { (nw, nu) } else { (nu, nw) };
    (from, to, l[start], l[end])
}

/// The arcs of part `x`, oriented outward of it.
fn part_arcs(arcs: &[Arc], x: u16) -> impl Iterator<Item = (u8, u8)> + '_ {
    arcs.iter()
        .filter_map(move |&(p, q, s, t)| match (s == x, t == x) {
            (true, _) => Some((p, q)),
            (false, true) => Some((q, p)),
            _ => None,
        })
}

/// Parts (slot ≠ 0) whose quads at a vertex do not form one directed cycle of mesh-edge
/// nodes. The background is no part: its sheet may pinch without harming any part.
fn pinched_parts(arcs: &[Arc]) -> u8 {
    part_labels(arcs)
        .iter()
        .filter(|&&x| !single_cycle(part_arcs(arcs, x)))
        .count() as u8
}

/// The part slots (≠ 0) on either side of the arcs, sorted.
fn part_labels(arcs: &[Arc]) -> Vec<u16> {
    let mut labels: Vec<u16> = arcs
        .iter()
        .flat_map(|a| [a.2, a.3])
        .filter(|&x| x != 0)
        .collect();
    labels.sort_unstable();
    labels.dedup();
    labels
}

/// Whether the directed links (node pairs, nodes < 16) form exactly one directed cycle, or
/// nothing.
fn single_cycle(links: impl Iterator<Item = (u8, u8)>) -> bool {
    let mut parent: [u8; 16] = std::array::from_fn(|i| i as u8);
    let (mut out_degree, mut in_degree) = ([0u8; 16], [0u8; 16]);
    for (p, q) in links {
        if p as usize >= 16 || q as usize >= 16 {
            return false;
        }
        out_degree[p as usize] += 1;
        in_degree[q as usize] += 1;
        union(&mut parent, p, q);
    }
    let touched: Vec<u8> = (0..16u8)
        .filter(|&n| out_degree[n as usize] + in_degree[n as usize] > 0)
        .collect();
    if touched
        .iter()
        .any(|&n| out_degree[n as usize] != 1 || in_degree[n as usize] != 1)
    {
        return false;
    }
    let mut roots: Vec<u8> = touched.iter().map(|&n| find(&mut parent, n)).collect();
    roots.sort_unstable();
    roots.dedup();
    roots.len() <= 1
}

/// A split of one vertex into `k` vertices: the cluster of every mesh-edge node.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Split {
    /// Number of vertices the one becomes (1 to 3).
    pub k: u8,
    /// New vertex (0..k) of each mesh-edge node.
    pub cluster: [u8; 12],
}

/// Whether assigning the nodes to `k` clusters makes every part's quads, oriented outward of
/// it, form one directed cycle at each new vertex. A quad whose two nodes lie in clusters
/// A ≠ B runs along the new edge A–B, which A's link sees as node `12 + B`; a part's two
/// quads along it must run in opposite directions, or the part would not be oriented.
fn split_is_manifold(arcs: &[Arc], cluster: &[u8; 12], k: u8) -> bool {
    let labels = part_labels(arcs);
    (0..k).all(|a| {
        labels.iter().all(|&x| {
            single_cycle(part_arcs(arcs, x).filter_map(|(n0, n1)| {
                let (c0, c1) = (cluster[n0 as usize % 12], cluster[n1 as usize % 12]);
                match (c0 == a, c1 == a) {
                    (true, true) => Some((n0, n1)),
                    (true, false) => Some((n0, 12 + c1)),
                    (false, true) => Some((12 + c0, n1)),
                    (false, false) => None,
                }
            }))
        })
    })
}

/// The split of a pinched vertex into the fewest vertices (2, else 3), with the fewest quads
/// along new edges, that leaves no part pinched; `None` when there is none. Exhaustive over
/// the node partitions (at most 12 nodes); cheap because results are memoised per pattern.
pub fn find_split(arcs: &[Arc]) -> Option<Split> {
    let mut nodes: Vec<u8> = arcs
        .iter()
        .flat_map(|a| [a.0, a.1])
        .filter(|&n| n < 12)
        .collect();
    nodes.sort_unstable();
    nodes.dedup();
    for k in 2..=3u8 {
        let mut best: Option<(usize, Split)> = None;
        // Restricted growth strings: node i's cluster is at most 1 + the earlier maximum.
        let mut assign = vec![0u8; nodes.len()];
        loop {
            if assign.iter().copied().max().unwrap_or(0) + 1 == k {
                let mut cluster = [0u8; 12];
                for (i, &n) in nodes.iter().enumerate() {
                    cluster[n as usize] = assign[i];
                }
                if split_is_manifold(arcs, &cluster, k) {
                    let crossing = arcs
                        .iter()
                        .filter(|a| cluster[a.0 as usize % 12] != cluster[a.1 as usize % 12])
                        .count();
                    if best.is_none_or(|(c, _)| crossing < c) {
                        best = Some((crossing, Split { k, cluster }));
                    }
                }
            }
            if !next_growth_string(&mut assign, k) {
                break;
            }
        }
        if let Some((_, split)) = best {
            return Some(split);
        }
    }
    None
}

/// Advances a restricted growth string with values below `k`; false after the last one.
fn next_growth_string(assign: &mut [u8], k: u8) -> bool {
    for i in (1..assign.len()).rev() {
        let max_before = assign[..i].iter().copied().max().unwrap_or(0);
        if assign[i] + 1 < k && assign[i] <= max_before {
            assign[i] += 1;
            for a in &mut assign[i + 1..] {
                *a = 0;
            }
            return true;
        }
    }
    false
}

/// Starting position of the cell's local vertex `v`, in cell-local coordinates ([0,1]³
/// between the corner voxel centres): the shared voxel corner (the centre) when the cell has
/// one vertex, else the mean of the midpoints of the cube edges whose quads use it (half
/// weight for a quad along a split) and of the points where its mesh edges cross the cube
/// faces, so the vertices of one cell start apart. Vertices that a symmetric configuration
/// would still put together are then pushed apart along a fixed direction.
fn vertex_starts(t: &CellTopology, l: &[u16; 8]) -> Vec<DVec3> {
    if t.vertices <= 1 {
        return vec![DVec3::splat(0.5)];
    }
    let corner = |c: usize| DVec3::new(bit(c, 0) as f64, bit(c, 1) as f64, bit(c, 2) as f64);
    let mut sum = vec![DVec3::ZERO; t.vertices as usize];
    let mut weight = vec![0.0; t.vertices as usize];
    for e in (0..12).filter(|&e| t.edge_group[e] != NONE) {
        let (a, b) = edge_corners(e);
        let mid = 0.5 * (corner(a) + corner(b));
        for i in 0..2 {
            let v = t.edge_vertex[e][i] as usize;
            let node = t.edge_nodes[e][i];
            if v >= sum.len() || node == NONE {
                continue;
            }
            // Where this quad's mesh edge crosses the face: near the cut-off corner on a
            // face whose diagonal connects, else the face centre.
            let f = node as usize / 2;
            let fc = face_corners(f);
            let centre = fc.iter().map(|&c| corner(c)).sum::<DVec3>() / 4.0;
            let r = resolve_face(fc.map(|c| l[c]));
            let cut = (0..4).find(|&k| r[k] == node % 2 && r[(k + 3) % 4] == node % 2);
            let cross = match cut {
                Some(k) if r.contains(&1) => centre + 0.25 * (corner(fc[k]) - centre),
                _ => centre,
            };
            sum[v] += 0.5 * (mid + cross);
            weight[v] += 1.0;
        }
    }
    let mut starts: Vec<DVec3> = sum
        .iter()
        .zip(&weight)
        .map(|(s, &w)| if w > 0.0 { *s / w } else { DVec3::splat(0.5) })
        .collect();
    for j in 1..starts.len() {
        for i in 0..j {
            if starts[i].distance(starts[j]) < 0.05 {
                let dir = [
                    DVec3::new(0.3, 0.2, 0.1),
                    DVec3::new(-0.1, 0.3, -0.2),
                    DVec3::new(0.2, -0.1, 0.3),
                ][j % 3];
                starts[j] += 0.5 * dir;
            }
        }
    }
    starts
}

/// Marks a quad corner or edge without an extra vertex.
pub const NO_VERTEX: u32 = u32::MAX;

/// The polygon mesh of a slot volume, in voxel coordinates (voxel centres at integers).
///
/// Each face is a quad (one per voxel pair) whose corners may each be a *chain* of two
/// vertices of one cell (the quad runs along an edge that splits a pinched vertex) and whose
/// edges may each carry an inserted vertex (a doubled edge); such faces are polygons of up to
/// 12 vertices, triangulated as a fan around an added centre vertex.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Net {
    /// Vertex positions, voxel coordinates.
    pub positions: Vec<DVec3>,
    /// Lowest voxel corner of each vertex's cell (may be -1: the padding); for an inserted
    /// or centre vertex, that of a nearby cell (unused: such vertices are pinned).
    pub cell: Vec<[i32; 3]>,
    /// Vertices that smoothing leaves alone: inserted edge vertices (where they are) and face
    /// centres (moved with their polygon by [`Net::update_centres`]).
    pub pinned: Vec<bool>,
    /// First vertex of each corner, counter-clockwise seen from the side of
    /// `quad_slots[q][1]`: the quad's normal points from the voxel with slot `[0]` into the one
    /// with slot `[1]`.
    pub quads: Vec<[u32; 4]>,
    /// Second vertex of each corner's chain, or [`NO_VERTEX`].
    pub quad_chain: Vec<[u32; 4]>,
    /// Vertex inserted on quad edge k (corner k → k+1), or [`NO_VERTEX`].
    pub quad_mid: Vec<[u32; 4]>,
    /// Centre vertex of each face that is not a plain quad, or [`NO_VERTEX`].
    pub quad_centre: Vec<u32>,
    /// Slots of the two voxels each quad separates: `[0]` the voxel below along the quad's
    /// axis, `[1]` the one above.
    pub quad_slots: Vec<[u16; 2]>,
    /// Positions as built, before smoothing.
    pub start: Vec<DVec3>,
    /// Cells with more than one vertex.
    pub split_cells: usize,
    /// Vertex groups split into several vertices joined by new edges, to un-pinch a part.
    pub split_pinches: usize,
    /// (vertex, part) pairs whose sheet is still not a single disk.
    pub non_manifold: usize,
    /// Mesh edges that got an inserted vertex because another mesh edge joins the same two
    /// vertices.
    pub doubled_edges: usize,
}

impl Net {
    /// The boundary of face `q`: corners (chains included) and inserted vertices in order;
    /// returns the vertex list and its length (4 to 12).
    pub fn polygon(&self, q: usize) -> ([u32; 12], usize) {
        let mut out = [0u32; 12];
        let mut n = 0;
        for k in 0..4 {
            for v in [self.quads[q][k], self.quad_chain[q][k], self.quad_mid[q][k]] {
                if v != NO_VERTEX {
                    out[n] = v;
                    n += 1;
                }
            }
        }
        (out, n)
    }

    /// Triangles of every face, each with its quad's index, wound like the quad. A plain quad
    /// is split along its shorter diagonal in world space (`affine`: voxel → world); any other
    /// polygon is fanned around its centre vertex, whose edges are new, so no edge is ever
    /// created twice.
    pub fn triangles(&self, affine: glam::DMat4) -> Vec<([u32; 3], u32)> {
        let pw = |v: u32| affine.transform_point3(self.positions[v as usize]);
        let mut out = Vec::with_capacity(self.quads.len() * 2);
        for q in 0..self.quads.len() {
            let qi = q as u32;
            let centre = self.quad_centre[q];
            if centre == NO_VERTEX {
                let [a, b, c, d] = self.quads[q];
                if pw(a).distance_squared(pw(c)) <= pw(b).distance_squared(pw(d)) {
                    out.extend([([a, b, c], qi), ([a, c, d], qi)]);
                } else {
                    out.extend([([a, b, d], qi), ([b, c, d], qi)]);
                }
            } else {
                let (poly, len) = self.polygon(q);
                for k in 0..len {
                    out.push(([centre, poly[k], poly[(k + 1) % len]], qi));
                }
            }
        }
        out
    }

    /// Moves every face centre with its polygon: from its start (the centre of the voxel face
    /// the quad is dual to, where the fan of the unsmoothed polygon is nearly flat and far from
    /// its neighbours') by the mean displacement of the polygon's vertices.
    pub fn update_centres(&mut self) {
        for q in 0..self.quads.len() {
            let centre = self.quad_centre[q];
            if centre != NO_VERTEX {
                let (poly, len) = self.polygon(q);
                let shift: DVec3 = poly[..len]
                    .iter()
                    .map(|&v| self.positions[v as usize] - self.start[v as usize])
                    .sum();
                self.positions[centre as usize] = self.start[centre as usize] + shift / len as f64;
            }
        }
    }

    fn push_vertex(&mut self, p: DVec3, cell: [i32; 3], pinned: bool) -> Result<u32, SurfaceError> {
        let v = self.positions.len();
        if v >= u32::MAX as usize / 2 {
            return Err(SurfaceError::TooLarge(v));
        }
        self.positions.push(p);
        self.cell.push(cell);
        self.pinned.push(pinned);
        Ok(v as u32)
    }
}

/// Centre of the cell with lowest voxel corner `c`: the voxel corner its vertex starts at.
pub fn cell_centre(c: [i32; 3]) -> DVec3 {
    DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64) + 0.5
}

/// Slots with background padding outside the grid.
struct Padded<'a> {
    n: [i64; 3],
    slots: &'a [u16],
}

impl Padded<'_> {
    fn get(&self, p: [i64; 3]) -> u16 {
        if (0..3).any(|a| p[a] < 0 || p[a] >= self.n[a]) {
            return 0;
        }
        self.slots[(p[0] + self.n[0] * (p[1] + self.n[1] * p[2])) as usize]
    }
}

/// Key of a cell pattern that keeps what [`analyse_cell`] depends on: which corners are equal
/// and the order of their slots.
fn pattern_key(l: [u16; 8]) -> u32 {
    let mut distinct = l;
    distinct.sort_unstable();
    let mut key = 0u32;
    for (i, v) in l.iter().enumerate() {
        let rank = distinct.partition_point(|x| x < v) as u32;
        key |= rank << (3 * i);
    }
    key
}

/// One quad edge, for finding mesh edges that join the same two vertices.
///
/// Four per quad, so kept small (28 bytes): the two vertices as a pair (ordered as their
/// `lo << 32 | hi` key), corner coordinates as `i32` ([`super::check_grid`] keeps every
/// dimension under `i32::MAX / 2`); the order of (pair, face, index) is that of the wide
/// fields.
struct QuadEdge {
    pair: [u32; 2],
    /// The abstract mesh edge: its cube face (axis, lowest voxel corner) and index on it.
    face: (u8, [i32; 3]),
    index: u8,
    quad: u32,
    k: u8,
}

/// Builds the net of `slots` (x fastest, `dims`). Cost: one pass over the (n+1)³ cells and one
/// over the voxel faces; memory proportional to the surface.
///
/// A face whose diagonal connects (see the module docs) carries two mesh edges between the
/// same two cells. When both cells give them the same vertex (a label's region is connected
/// across the face diagonal on one side of it and around it on both), the two edges would be
/// one edge with four faces. Each then gets its own vertex inserted on the face, near its
/// cut-off corner, which keeps the two apart: the surface is a thin tube around the shared
/// voxel edge instead of a pinched double edge.
pub fn build(dims: [usize; 3], slots: &[u16]) -> Result<Net, SurfaceError> {
    let n = dims.map(|d| d as i64);
    let grid = Padded { n, slots };
    let cn = n.map(|d| d + 1);
    let mut patterns: HashMap<u32, u32> = HashMap::new();
    let mut topologies: Vec<CellTopology> = Vec::new();
    let mut starts: Vec<Vec<DVec3>> = Vec::new();
    // Active cells in linear order: key = linear index of (c + 1) in the (n+1)³ grid.
    let mut cell_keys: Vec<u64> = Vec::new();
    let mut cell_info: Vec<(u32, u32)> = Vec::new();
    let mut net = Net::default();
    for cz in -1..n[2] {
        for cy in -1..n[1] {
            for cx in -1..n[0] {
                let l: [u16; 8] = std::array::from_fn(|c| {
                    grid.get([
                        cx + bit(c, 0) as i64,
                        cy + bit(c, 1) as i64,
                        cz + bit(c, 2) as i64,
                    ])
                });
                if l.iter().all(|&v| v == l[0]) {
                    continue;
                }
                let key = pattern_key(l);
                let t = match patterns.get(&key) {
                    Some(&t) => t,
                    None => {
                        let topo = analyse_cell(l);
                        starts.push(vertex_starts(&topo, &l));
                        topologies.push(topo);
                        let t = topologies.len() as u32 - 1;
                        patterns.insert(key, t);
                        t
                    }
                };
                let topo = topologies[t as usize];
                let base = net.positions.len() as u32;
                let lo = DVec3::new(cx as f64, cy as f64, cz as f64);
                for start in starts[t as usize].clone() {
                    net.push_vertex(lo + start, [cx as i32, cy as i32, cz as i32], false)?;
                }
                net.split_cells += (topo.vertices > 1) as usize;
                net.split_pinches += topo.split_groups as usize;
                net.non_manifold += topo.non_manifold as usize;
                cell_keys.push(((cx + 1) + cn[0] * ((cy + 1) + cn[1] * (cz + 1))) as u64);
                cell_info.push((base, t));
            }
        }
    }
    let lookup = |c: [i64; 3]| -> Option<(u32, &CellTopology)> {
        let key = ((c[0] + 1) + cn[0] * ((c[1] + 1) + cn[1] * (c[2] + 1))) as u64;
        let i = cell_keys.binary_search(&key).ok()?;
        let (base, t) = cell_info[i];
        Some((base, &topologies[t as usize]))
    };
    let missing = |c: [i64; 3], e: usize| {
        SurfaceError::Internal(format!("no vertex for cell {c:?} edge {e}"))
    };
    // The vertex of cell `c` for cube edge `e` at the face towards neighbour `other`, and
    // that face's node.
    let at_face = |c: [i64; 3], e: usize, other: [i64; 3]| -> Result<(u32, u8), SurfaceError> {
        let (base, topo) = lookup(c).ok_or_else(|| missing(c, e))?;
        let axis = (0..3).find(|&a| c[a] != other[a]).unwrap_or(0);
        let face = (2 * axis + (other[axis] > c[axis]) as usize) as u8;
        let slot = (0..2)
            .find(|&i| topo.edge_nodes[e][i] != NONE && topo.edge_nodes[e][i] / 2 == face)
            .ok_or_else(|| missing(c, e))?;
        let v = topo.edge_vertex[e][slot];
        if v == NONE {
            return Err(missing(c, e));
        }
        Ok((base + v as u32, topo.edge_nodes[e][slot]))
    };
    // The quads' number first (one cheap pass over the voxel faces), so that the lists of
    // quads and their edges are allocated once at their size rather than grown by doubling.
    let mut faces = 0usize;
    for d in 0..3 {
        let mut lo = [0i64; 3];
        lo[d] = -1;
        for z in lo[2]..n[2] {
            for y in lo[1]..n[1] {
                for x in lo[0]..n[0] {
                    let mut q = [x, y, z];
                    q[d] += 1;
                    faces += usize::from(grid.get([x, y, z]) != grid.get(q));
                }
            }
        }
    }
    let mut quad_edges: Vec<QuadEdge> = Vec::with_capacity(4 * faces);
    net.quads.reserve_exact(faces);
    net.quad_chain.reserve_exact(faces);
    net.quad_slots.reserve_exact(faces);
    for d in 0..3 {
        let (u, w) = ((d + 1) % 3, (d + 2) % 3);
        let mut lo = [0i64; 3];
        lo[d] = -1;
        for z in lo[2]..n[2] {
            for y in lo[1]..n[1] {
                for x in lo[0]..n[0] {
                    let p = [x, y, z];
                    let mut q = p;
                    q[d] += 1;
                    let (s, t) = (grid.get(p), grid.get(q));
                    if s == t {
                        continue;
                    }
                    // Cells around the segment p–q, counter-clockwise about +d.
                    let ab = [(1, 1), (0, 1), (0, 0), (1, 0)];
                    let e: [usize; 4] = ab.map(|(a, b)| 4 * d + a + 2 * b);
                    let cells: [[i64; 3]; 4] = ab.map(|(a, b)| {
                        let mut c = p;
                        c[u] -= a as i64;
                        c[w] -= b as i64;
                        c
                    });
                    let mut first = [0u32; 4];
                    let mut chain = [NO_VERTEX; 4];
                    let mut out = [(0u32, 0u8); 4];
                    for k in 0..4 {
                        let (prev, next) = (cells[(k + 3) % 4], cells[(k + 1) % 4]);
                        let (v_in, _) = at_face(cells[k], e[k], prev)?;
                        out[k] = at_face(cells[k], e[k], next)?;
                        first[k] = v_in;
                        if out[k].0 != v_in {
                            chain[k] = out[k].0;
                        }
                    }
                    let qi = net.quads.len() as u32;
                    for k in 0..4 {
                        let k1 = (k + 1) % 4;
                        let (c0, c1) = (cells[k], cells[k1]);
                        let axis = (0..3).find(|&a| c0[a] != c1[a]).unwrap_or(0);
                        // Identify the face and node from the lower cell, which holds the face
                        // on its + side (both cells number the face's nodes alike).
                        let (low, node) = if c0[axis] < c1[axis] {
                            (c0, out[k].1)
                        } else {
                            (c1, at_face(c1, e[k1], c0)?.1)
                        };
                        let mut corner = low;
                        corner[axis] += 1;
                        let (a, b) = (out[k].0.min(first[k1]), out[k].0.max(first[k1]));
                        quad_edges.push(QuadEdge {
                            pair: [a, b],
                            face: (axis as u8, corner.map(|c| c as i32)),
                            index: node % 2,
                            quad: qi,
                            k: k as u8,
                        });
                    }
                    net.quads.push(first);
                    net.quad_chain.push(chain);
                    net.quad_slots.push([s, t]);
                }
            }
        }
    }
    net.quad_mid = vec![[NO_VERTEX; 4]; net.quads.len()];
    insert_edge_vertices(&mut net, &grid, quad_edges)?;
    net.quad_centre = vec![NO_VERTEX; net.quads.len()];
    for q in 0..net.quads.len() {
        if net.quad_chain[q]
            .iter()
            .chain(&net.quad_mid[q])
            .any(|&v| v != NO_VERTEX)
        {
            // The voxel face's centre: the mean of the centres of the four cells around it.
            let face: DVec3 = net.quads[q]
                .iter()
                .map(|&v| cell_centre(net.cell[v as usize]))
                .sum::<DVec3>()
                / 4.0;
            let cell = net.cell[net.quads[q][0] as usize];
            net.quad_centre[q] = net.push_vertex(face, cell, true)?;
        }
    }
    // The lists grew by doubling: give back what they do not hold (up to half of them)
    // before the net is smoothed and meshed.
    net.positions.shrink_to_fit();
    net.cell.shrink_to_fit();
    net.pinned.shrink_to_fit();
    net.quads.shrink_to_fit();
    net.quad_chain.shrink_to_fit();
    net.quad_slots.shrink_to_fit();
    net.start = net.positions.clone();
    if net.quads.len() >= (u32::MAX / 16) as usize {
        return Err(SurfaceError::TooLarge(net.quads.len()));
    }
    Ok(net)
}

/// Gives every mesh edge that shares its two vertices with another mesh edge its own vertex
/// on its face (see [`build`]).
fn insert_edge_vertices(
    net: &mut Net,
    grid: &Padded,
    mut edges: Vec<QuadEdge>,
) -> Result<(), SurfaceError> {
    edges.sort_unstable_by_key(|e| (e.pair, e.face, e.index));
    let mut i = 0;
    while i < edges.len() {
        let mut j = i;
        while j < edges.len() && edges[j].pair == edges[i].pair {
            j += 1;
        }
        let group = &edges[i..j];
        if group
            .iter()
            .any(|e| (e.face, e.index) != (group[0].face, group[0].index))
        {
            let mut start = 0;
            while start < group.len() {
                let mut end = start;
                while end < group.len()
                    && (group[end].face, group[end].index)
                        == (group[start].face, group[start].index)
                {
                    end += 1;
                }
                let (axis, corner) = group[start].face;
                let (axis, corner) = (axis as usize, corner.map(i64::from));
                let mut cell = corner.map(|x| x as i32);
                cell[axis] -= 1;
                let v = net.push_vertex(
                    edge_vertex_position(grid, axis, corner, group[start].index),
                    cell,
                    true,
                )?;
                for e in &group[start..end] {
                    net.quad_mid[e.quad as usize][e.k as usize] = v;
                }
                net.doubled_edges += 1;
                start = end;
            }
        }
        i = j;
    }
    Ok(())
}

/// Position of the vertex inserted on mesh edge `index` of the cube face normal to `axis`
/// with lowest voxel corner `corner`: a quarter of the way from the face centre to the
/// corner that edge cuts off.
fn edge_vertex_position(grid: &Padded, axis: usize, corner: [i64; 3], index: u8) -> DVec3 {
    let (u, w) = ((axis + 1) % 3, (axis + 2) % 3);
    let corners: [[i64; 3]; 4] = [(0, 0), (1, 0), (1, 1), (0, 1)].map(|(a, b)| {
        let mut c = corner;
        c[u] += a;
        c[w] += b;
        c
    });
    let r = resolve_face(corners.map(|c| grid.get(c)));
    let as_point = |c: [i64; 3]| DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64);
    let centre = corners.iter().map(|&c| as_point(c)).sum::<DVec3>() / 4.0;
    // The cut-off corner is the one both of whose sides belong to this edge.
    let cut = (0..4)
        .find(|&k| r[k] == index && r[(k + 3) % 4] == index)
        .unwrap_or(0);
    centre + 0.25 * (as_point(corners[cut]) - centre)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edge_and_face_tables_are_consistent() {
        for e in 0..12 {
            let (a, b) = edge_corners(e);
            assert_eq!((a ^ b).count_ones(), 1);
            assert_eq!(edge_id(a, b), e);
            assert_eq!(edge_id(b, a), e);
        }
        // Every cube edge lies on exactly two faces.
        let mut count = [0; 12];
        for f in 0..6 {
            let c = face_corners(f);
            for k in 0..4 {
                count[edge_id(c[k], c[(k + 1) % 4])] += 1;
            }
        }
        assert_eq!(count, [2; 12]);
    }

    #[test]
    fn face_resolution_cases() {
        // Two labels side by side: one mesh edge with two quads.
        assert_eq!(resolve_face([1, 1, 2, 2]), [NONE, 0, NONE, 0]);
        // Three labels: one junction edge with three quads.
        assert_eq!(resolve_face([1, 1, 2, 3]), [NONE, 0, 0, 0]);
        // Four labels: one junction edge with four quads.
        assert_eq!(resolve_face([1, 2, 3, 4]), [0; 4]);
        // Checkerboard: the higher label (2) connects, corners 0 and 2 (label 1) are cut off.
        assert_eq!(resolve_face([1, 2, 1, 2]), [0, 1, 1, 0]);
        assert_eq!(resolve_face([2, 1, 2, 1]), [0, 0, 1, 1]);
        // Diagonal label with two different others: it must connect.
        assert_eq!(resolve_face([5, 1, 5, 2]), [0, 0, 1, 1]);
        assert_eq!(resolve_face([1, 5, 2, 5]), [0, 1, 1, 0]);
    }

    /// All set partitions of 8 corners, as restricted growth strings.
    fn partitions() -> Vec<[u16; 8]> {
        let mut out = Vec::new();
        let mut cur = [0u16; 8];
        fn rec(i: usize, max: u16, cur: &mut [u16; 8], out: &mut Vec<[u16; 8]>) {
            if i == 8 {
                out.push(*cur);
                return;
            }
            for v in 0..=max + 1 {
                cur[i] = v;
                rec(i + 1, max.max(v), cur, out);
            }
        }
        cur[0] = 0;
        rec(1, 0, &mut cur, &mut out);
        out
    }

    /// Exhaustively over the 4140 partitions of a cell's corners (two slot orders each):
    /// exactly the active edges get vertices, a cell's vertices start apart, two or three
    /// labels never leave a part pinched, and the rest is counted.
    #[test]
    fn every_cell_configuration_groups_consistently() {
        let parts = partitions();
        assert_eq!(parts.len(), 4140); // Bell number B8
        let mut split = [0usize; 9];
        let mut pinched = [0usize; 9];
        for p in &parts {
            // Two slot orders: the checkerboard rule depends on it.
            for flip in [false, true] {
                let l = p.map(|v| if flip { 7 - v } else { v });
                let t = analyse_cell(l);
                let mut d = l.to_vec();
                d.sort_unstable();
                d.dedup();
                let distinct = d.len();
                for e in 0..12 {
                    let (a, b) = edge_corners(e);
                    assert_eq!(t.edge_group[e] != NONE, l[a] != l[b]);
                    if l[a] != l[b] {
                        assert!(t.edge_vertex[e].iter().all(|&v| v < t.vertices), "{l:?}");
                    }
                }
                let starts = vertex_starts(&t, &l);
                assert_eq!(starts.len(), t.vertices.max(1) as usize);
                for i in 0..starts.len() {
                    for j in i + 1..starts.len() {
                        assert!(starts[i].distance(starts[j]) > 0.04, "{l:?}");
                        assert!(
                            starts[i].cmpge(DVec3::splat(0.05)).all()
                                && starts[i].cmple(DVec3::splat(0.95)).all(),
                            "{l:?}"
                        );
                    }
                }
                if distinct <= 2 {
                    assert_eq!(t.split_groups, 0, "{l:?}");
                }
                if distinct <= 3 {
                    assert_eq!(t.non_manifold, 0, "{l:?}");
                }
                split[distinct] += (t.split_groups > 0) as usize;
                pinched[distinct] += (t.non_manifold > 0) as usize;
            }
        }
        // Patterns by label count with a split vertex, and still pinched.
        let counts = format!("split {split:?}, pinched {pinched:?}");
        assert_eq!(pinched[..4], [0, 0, 0, 0], "{counts}");
        assert_eq!(
            pinched.iter().sum::<usize>(),
            89,
            "the module docs quote this; {counts}"
        );
        assert!(split[3] > 0, "{counts}");
    }

    #[test]
    fn body_diagonal_splits_into_two_vertices() {
        let mut l = [0u16; 8];
        l[0] = 1;
        l[7] = 1;
        let t = analyse_cell(l);
        assert_eq!(t.groups, 2);
        assert_eq!(t.non_manifold, 0);
        // A 2-label checkerboard face (2 connects) above a floor of 0: label 1's two voxels
        // both touch the floor at the vertex; split in two joined by a new edge.
        let t = analyse_cell([0, 0, 0, 0, 1, 2, 2, 1]);
        assert_eq!(
            (t.groups, t.vertices, t.split_groups, t.non_manifold),
            (1, 2, 1, 0)
        );
        // Four labels on the four body diagonals: every face a 4-label junction.
        let t = analyse_cell([1, 2, 3, 4, 4, 3, 2, 1]);
        // All 12 quads form one group; three vertices joined by new edges un-pinch it.
        assert_eq!(
            (t.groups, t.vertices, t.split_groups, t.non_manifold),
            (1, 3, 1, 0)
        );
    }

    #[test]
    fn single_voxel_net_is_a_cube() {
        let net = build([1, 1, 1], &[1]).unwrap();
        assert_eq!(net.positions.len(), 8);
        assert_eq!(net.quads.len(), 6);
        assert_eq!(net.split_cells, 0);
        // Vertices at the voxel's corners.
        for p in &net.positions {
            assert!(p.abs().cmpeq(DVec3::splat(0.5)).all(), "{p}");
        }
    }
}
