//! Exact detection of self-intersecting triangle pairs.
//!
//! Triangles are closed sets: touching counts as intersecting, except along what two triangles
//! legitimately share by vertex index (one vertex, or one edge). Non-manifold edges (a wall meeting
//! two outer surfaces, 3+ triangles on one edge) are therefore fine and never reported.
//!
//! All decisions use the exact `orient3d` / `orient2d` predicates of the `robust` crate on f64
//! copies of the f32 positions, so the answer does not depend on rounding. A BVH over triangle
//! bounding boxes keeps the candidate set near-linear for large meshes.
//!
//! Sharing is decided by index only: two triangles with distinct but coincident vertices (an
//! unwelded mesh) touch there and are reported.

use glam::Vec3;
use robust::{Coord, Coord3D, orient2d, orient3d};

type P3 = [f64; 3];

/// What two triangles share, given by corner position (0, 1 or 2) in each triangle.
///
/// Corner positions are taken modulo 3, so any value is accepted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shared {
    /// No common vertex: any common point is an intersection.
    None,
    /// `t1[in_t1]` and `t2[in_t2]` are the same vertex; touching there is legal.
    Vertex {
        /// The shared corner's position in `t1`.
        in_t1: usize,
        /// The shared corner's position in `t2`.
        in_t2: usize,
    },
    /// The triangles share the edge made of their two corners *other than* `t1[opposite_in_t1]`
    /// and `t2[opposite_in_t2]`. Only overlapping interiors (a coplanar fold) count.
    Edge {
        /// The corner of `t1` off the shared edge.
        opposite_in_t1: usize,
        /// The corner of `t2` off the shared edge.
        opposite_in_t2: usize,
    },
}

/// All pairs `(i, j)`, `i < j`, of triangles that intersect beyond a shared vertex or shared
/// edge, sorted ascending.
///
/// Triangles are skipped (never reported) when they reference a vertex out of range, have a
/// non-finite coordinate, or are degenerate (collinear or repeated vertices): those are other
/// checks' business and have no well-defined plane here. Two triangles on the same three vertex
/// indices (a duplicated face) overlap completely and are reported.
pub fn self_intersections(positions: &[Vec3], triangles: &[[u32; 3]]) -> Vec<(u32, u32)> {
    let tris = prepare_all(positions, triangles);
    let bvh = Bvh::build(&tris, positions);
    let mut out = Vec::new();
    bvh.for_each_candidate(|a, b| {
        let (ta, tb) = (
            tris[a as usize].tri(positions),
            tris[b as usize].tri(positions),
        );
        if pair_intersects(&ta, &tb) {
            out.push((ta.id.min(tb.id), ta.id.max(tb.id)));
        }
    });
    out.sort_unstable();
    out.dedup();
    out
}

/// True when triangles `t1` and `t2` (closed) have a common point other than the vertex or edge
/// described by `shared`.
///
/// Degenerate (collinear) or non-finite triangles never intersect here. Exact for any finite
/// input whose orientation determinants neither overflow nor underflow f64 (always the case for
/// f32-derived coordinates).
pub fn triangles_intersect(t1: [[f64; 3]; 3], t2: [[f64; 3]; 3], shared: Shared) -> bool {
    match (Tri::new(t1, [0; 3], 0), Tri::new(t2, [0; 3], 0)) {
        (Some(a), Some(b)) => intersect(&a, &b, shared),
        _ => false,
    }
}

/// A valid (finite, non-degenerate) triangle ready for the predicates.
#[derive(Clone, Debug)]
struct Tri {
    p: [P3; 3],
    /// Coordinate axis dropped for 2D tests: one along which the normal is exactly non-zero.
    axis: usize,
    /// Vertex indices, for sharing.
    idx: [u32; 3],
    /// Index in the caller's triangle list.
    id: u32,
}

impl Tri {
    fn new(p: [P3; 3], idx: [u32; 3], id: u32) -> Option<Tri> {
        if !p.iter().flatten().all(|c| c.is_finite()) {
            return None;
        }
        let axis = projection_axis(&p)?;
        Some(Tri { p, axis, idx, id })
    }
}

/// A valid triangle of a mesh as [`prepare_all`] keeps it: its indices and projection axis,
/// 20 bytes instead of the 96 of a [`Tri`] (a mesh's triangles are many, and this list is
/// the largest thing the check holds). The coordinates are read again from the f32
/// positions when a pair is tested, f32 → f64 being exact: the same [`Tri`] as before.
#[derive(Clone, Copy, Debug)]
struct Valid {
    idx: [u32; 3],
    id: u32,
    axis: u8,
}

impl Valid {
    /// The triangle with its coordinates (`positions` as given to [`prepare_all`]).
    fn tri(&self, positions: &[Vec3]) -> Tri {
        Tri {
            p: self.idx.map(|i| f64_point(positions[i as usize])),
            axis: self.axis as usize,
            idx: self.idx,
            id: self.id,
        }
    }

    /// Its f32 bounds (only the BVH uses them); f64 -> f32 rounding, for coordinates that
    /// came in as arbitrary f64, is compensated there by widening.
    fn bounds(&self, positions: &[Vec3]) -> ([f32; 3], [f32; 3]) {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for &i in &self.idx {
            let v = f64_point(positions[i as usize]);
            for k in 0..3 {
                lo[k] = lo[k].min(v[k] as f32);
                hi[k] = hi[k].max(v[k] as f32);
            }
        }
        (lo, hi)
    }
}

fn f64_point(v: Vec3) -> P3 {
    [f64::from(v.x), f64::from(v.y), f64::from(v.z)]
}

/// Valid triangles of a mesh, in input order.
fn prepare_all(positions: &[Vec3], triangles: &[[u32; 3]]) -> Vec<Valid> {
    // Output ids are u32; anything past u32::MAX could not be reported anyway.
    let valid = triangles
        .iter()
        .take(u32::MAX as usize)
        .enumerate()
        .filter_map(|(id, t)| {
            let mut p = [[0.0; 3]; 3];
            for (dst, &i) in p.iter_mut().zip(t) {
                *dst = f64_point(*positions.get(i as usize)?);
            }
            let tri = Tri::new(p, *t, id as u32)?;
            Some(Valid {
                idx: tri.idx,
                id: tri.id,
                axis: tri.axis as u8,
            })
        });
    // Sized once (nearly every triangle is valid): collecting a filter would grow by
    // doubling, up to twice the memory of what it holds, at the largest allocation here.
    let mut tris = Vec::with_capacity(triangles.len().min(u32::MAX as usize));
    tris.extend(valid);
    tris
}

/// Pair test for two mesh triangles, with sharing derived from their indices.
fn pair_intersects(a: &Tri, b: &Tri) -> bool {
    // Valid triangles have three distinct indices, so each corner matches at most once.
    let mut count = 0;
    let mut last = (0, 0);
    for (i, v) in a.idx.iter().enumerate() {
        if let Some(j) = b.idx.iter().position(|w| w == v) {
            count += 1;
            last = (i, j);
        }
    }
    let opposite = |t: &Tri, other: &Tri| {
        t.idx
            .iter()
            .position(|v| !other.idx.contains(v))
            .unwrap_or(0)
    };
    match count {
        0 => intersect(a, b, Shared::None),
        1 => intersect(
            a,
            b,
            Shared::Vertex {
                in_t1: last.0,
                in_t2: last.1,
            },
        ),
        2 => intersect(
            a,
            b,
            Shared::Edge {
                opposite_in_t1: opposite(a, b),
                opposite_in_t2: opposite(b, a),
            },
        ),
        // Same three vertices (valid triangles have distinct indices): a duplicated face.
        _ => true,
    }
}

fn intersect(t1: &Tri, t2: &Tri, shared: Shared) -> bool {
    match shared {
        Shared::None => {
            if plane_separates(t1, t2) || plane_separates(t2, t1) {
                return false;
            }
            // Two closed triangles meet iff an edge of one meets the other; this also covers the
            // coplanar case (crossing edges, or containment of a whole edge).
            (0..3).any(|i| seg_tri(t1.p[i], t1.p[(i + 1) % 3], t2))
                || (0..3).any(|i| seg_tri(t2.p[i], t2.p[(i + 1) % 3], t1))
        }
        Shared::Vertex { in_t1, in_t2 } => {
            // T1 = (v, a, b), T2 = (v, c, d): any common point besides v lies on ab or cd, since
            // the intersection is a convex set through v bounded by those opposite edges.
            let (a, b) = (t1.p[(in_t1 + 1) % 3], t1.p[(in_t1 + 2) % 3]);
            let (c, d) = (t2.p[(in_t2 + 1) % 3], t2.p[(in_t2 + 2) % 3]);
            seg_tri(a, b, t2) || seg_tri(c, d, t1)
        }
        Shared::Edge {
            opposite_in_t1,
            opposite_in_t2,
        } => {
            // Non-coplanar triangles on one edge meet only along it; coplanar ones overlap iff
            // their third vertices are on the same side of the edge (folded over).
            let c = t1.p[opposite_in_t1 % 3];
            let (a, b) = (
                t1.p[(opposite_in_t1 + 1) % 3],
                t1.p[(opposite_in_t1 + 2) % 3],
            );
            let d = t2.p[opposite_in_t2 % 3];
            if o3(a, b, c, d) != 0.0 {
                return false;
            }
            let sc = sign(o2(a, b, c, t1.axis));
            let sd = sign(o2(a, b, d, t1.axis));
            sc != 0 && sc == sd
        }
    }
}

/// True when all of `t`'s vertices are strictly on one side of `plane`'s plane: a cheap reject.
fn plane_separates(plane: &Tri, t: &Tri) -> bool {
    let [a, b, c] = plane.p;
    let s = t.p.map(|p| sign(o3(a, b, c, p)));
    s[0] != 0 && s[0] == s[1] && s[1] == s[2]
}

/// Closed segment `pq` meets closed triangle `t`.
fn seg_tri(p: P3, q: P3, t: &Tri) -> bool {
    let [a, b, c] = t.p;
    let sp = sign(o3(a, b, c, p));
    let sq = sign(o3(a, b, c, q));
    if sp != 0 && sp == sq {
        return false;
    }
    if sp == 0 && sq == 0 {
        return seg_tri_2d(p, q, t);
    }
    // The segment crosses (or ends on) the plane at one point; it lies in the closed triangle
    // iff the line pq does not pass strictly outside any edge.
    !mixed([o3(p, q, a, b), o3(p, q, b, c), o3(p, q, c, a)])
}

/// Coplanar closed segment `pq` meets closed triangle `t`, in `t`'s projection.
fn seg_tri_2d(p: P3, q: P3, t: &Tri) -> bool {
    let [a, b, c] = t.p;
    let k = t.axis;
    point_in_tri_2d(p, t)
        || point_in_tri_2d(q, t)
        || seg_seg_2d(p, q, a, b, k)
        || seg_seg_2d(p, q, b, c, k)
        || seg_seg_2d(p, q, c, a, k)
}

fn point_in_tri_2d(p: P3, t: &Tri) -> bool {
    let [a, b, c] = t.p;
    let k = t.axis;
    !mixed([o2(a, b, p, k), o2(b, c, p, k), o2(c, a, p, k)])
}

/// Closed segments `p1p2` and `q1q2` meet (all four points coplanar, projected along `k`).
fn seg_seg_2d(p1: P3, p2: P3, q1: P3, q2: P3, k: usize) -> bool {
    let d1 = sign(o2(q1, q2, p1, k));
    let d2 = sign(o2(q1, q2, p2, k));
    let d3 = sign(o2(p1, p2, q1, k));
    let d4 = sign(o2(p1, p2, q2, k));
    if d1 * d2 < 0 && d3 * d4 < 0 {
        return true;
    }
    (d1 == 0 && on_segment(q1, q2, p1, k))
        || (d2 == 0 && on_segment(q1, q2, p2, k))
        || (d3 == 0 && on_segment(p1, p2, q1, k))
        || (d4 == 0 && on_segment(p1, p2, q2, k))
}

/// For `p` collinear with `a`, `b`: whether it lies on the closed segment (exact box test).
fn on_segment(a: P3, b: P3, p: P3, k: usize) -> bool {
    let (a, b, p) = (proj(a, k), proj(b, k), proj(p, k));
    a.x.min(b.x) <= p.x && p.x <= a.x.max(b.x) && a.y.min(b.y) <= p.y && p.y <= a.y.max(b.y)
}

/// The axis whose 2D projection of the triangle has the largest (exactly non-zero) signed area;
/// `None` when the triangle is degenerate, i.e. collinear in every projection.
fn projection_axis(p: &[P3; 3]) -> Option<usize> {
    let mut best = None;
    let mut best_abs = 0.0;
    for k in 0..3 {
        let area = o2(p[0], p[1], p[2], k).abs();
        if area > best_abs {
            best_abs = area;
            best = Some(k);
        }
    }
    best
}

/// Drops axis `k`, keeping the cyclic order of the other two so handedness is preserved.
fn proj(p: P3, k: usize) -> Coord<f64> {
    let (i, j) = ((k + 1) % 3, (k + 2) % 3);
    Coord { x: p[i], y: p[j] }
}

fn o2(a: P3, b: P3, c: P3, k: usize) -> f64 {
    orient2d(proj(a, k), proj(b, k), proj(c, k))
}

fn o3(a: P3, b: P3, c: P3, d: P3) -> f64 {
    let c3 = |p: P3| Coord3D {
        x: p[0],
        y: p[1],
        z: p[2],
    };
    orient3d(c3(a), c3(b), c3(c), c3(d))
}

fn sign(x: f64) -> i8 {
    if x > 0.0 {
        1
    } else if x < 0.0 {
        -1
    } else {
        0
    }
}

/// Some strictly positive and some strictly negative value.
fn mixed(v: [f64; 3]) -> bool {
    v.iter().any(|&x| x > 0.0) && v.iter().any(|&x| x < 0.0)
}

/// Leaves hold at most this many triangles.
const LEAF_SIZE: usize = 4;

#[derive(Clone, Copy, Debug)]
enum NodeKind {
    /// Triangles `order[start..end]`.
    Leaf {
        start: usize,
        end: usize,
    },
    Inner {
        left: usize,
        right: usize,
    },
}

#[derive(Clone, Debug)]
struct Node {
    lo: [f32; 3],
    hi: [f32; 3],
    kind: NodeKind,
}

/// Bounding-volume hierarchy over triangle boxes, in a flat node vector (root at 0).
struct Bvh {
    nodes: Vec<Node>,
    /// Positions into the triangle slice, grouped by leaf.
    order: Vec<u32>,
}

impl Bvh {
    fn build(tris: &[Valid], positions: &[Vec3]) -> Bvh {
        // f32 boxes from f32-exact coordinates are exact; the one-ulp widening only guards
        // against rounding when coordinates came in as arbitrary f64.
        let boxes: Vec<([f32; 3], [f32; 3])> = tris
            .iter()
            .map(|t| {
                let (lo, hi) = t.bounds(positions);
                (lo.map(|x| x.next_down()), hi.map(|x| x.next_up()))
            })
            .collect();
        let mut bvh = Bvh {
            nodes: Vec::new(),
            order: (0..tris.len() as u32).collect(),
        };
        if !tris.is_empty() {
            let mut order = std::mem::take(&mut bvh.order);
            bvh.build_node(&mut order, 0, &boxes);
            bvh.order = order;
        }
        bvh
    }

    /// Builds the subtree over `items` (which start at `offset` in `order`); returns its index.
    /// Median splits keep the depth at about log2(n / LEAF_SIZE), so recursion is shallow.
    fn build_node(
        &mut self,
        items: &mut [u32],
        offset: usize,
        boxes: &[([f32; 3], [f32; 3])],
    ) -> usize {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for &i in items.iter() {
            let (blo, bhi) = &boxes[i as usize];
            for k in 0..3 {
                lo[k] = lo[k].min(blo[k]);
                hi[k] = hi[k].max(bhi[k]);
            }
        }
        let id = self.nodes.len();
        self.nodes.push(Node {
            lo,
            hi,
            kind: NodeKind::Leaf {
                start: offset,
                end: offset + items.len(),
            },
        });
        if items.len() <= LEAF_SIZE {
            return id;
        }
        let extent = [0, 1, 2].map(|k| hi[k] - lo[k]);
        let axis = if extent[0] >= extent[1] && extent[0] >= extent[2] {
            0
        } else if extent[1] >= extent[2] {
            1
        } else {
            2
        };
        let mid = items.len() / 2;
        // The boxes' centres along `axis`, computed where compared (not stored per triangle).
        let centre = |i: u32| {
            let (lo, hi) = &boxes[i as usize];
            lo[axis] * 0.5 + hi[axis] * 0.5
        };
        items.select_nth_unstable_by(mid, |&a, &b| centre(a).total_cmp(&centre(b)));
        let (left_items, right_items) = items.split_at_mut(mid);
        let left = self.build_node(left_items, offset, boxes);
        let right = self.build_node(right_items, offset + mid, boxes);
        self.nodes[id].kind = NodeKind::Inner { left, right };
        id
    }

    fn overlap(&self, a: usize, b: usize) -> bool {
        let (a, b) = (&self.nodes[a], &self.nodes[b]);
        (0..3).all(|k| a.lo[k] <= b.hi[k] && b.lo[k] <= a.hi[k])
    }

    /// Calls `f` once for every unordered pair of distinct triangles whose boxes overlap
    /// (closed boxes, so touching boxes are candidates).
    fn for_each_candidate(&self, mut f: impl FnMut(u32, u32)) {
        if self.nodes.is_empty() {
            return;
        }
        // (a, a): pairs within subtree a; (a, b): pairs across two disjoint subtrees.
        let mut stack = vec![(0usize, 0usize)];
        while let Some((a, b)) = stack.pop() {
            let (ka, kb) = (self.nodes[a].kind, self.nodes[b].kind);
            if a == b {
                match ka {
                    NodeKind::Leaf { start, end } => {
                        for i in start..end {
                            for j in i + 1..end {
                                f(self.order[i], self.order[j]);
                            }
                        }
                    }
                    NodeKind::Inner { left, right } => {
                        stack.push((left, left));
                        stack.push((right, right));
                        stack.push((left, right));
                    }
                }
                continue;
            }
            if !self.overlap(a, b) {
                continue;
            }
            match (ka, kb) {
                (NodeKind::Leaf { start: s1, end: e1 }, NodeKind::Leaf { start: s2, end: e2 }) => {
                    for i in s1..e1 {
                        for j in s2..e2 {
                            f(self.order[i], self.order[j]);
                        }
                    }
                }
                (NodeKind::Leaf { .. }, NodeKind::Inner { left, right }) => {
                    stack.push((a, left));
                    stack.push((a, right));
                }
                (NodeKind::Inner { left, right }, _) => {
                    stack.push((left, b));
                    stack.push((right, b));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    type T = [[f64; 3]; 3];

    /// Tiny deterministic generator (64-bit LCG, high bits) so tests need no extra deps.
    struct Lcg(u64);
    impl Lcg {
        fn next_f64(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn below(&mut self, n: usize) -> usize {
            ((self.next_f64() * n as f64) as usize).min(n - 1)
        }
        fn point(&mut self, scale: f64) -> [f64; 3] {
            // Round through f32 so points match what a mesh would hold.
            [0; 3].map(|_| (self.next_f64() * scale) as f32 as f64)
        }
    }

    fn no_share(t1: T, t2: T) -> bool {
        triangles_intersect(t1, t2, Shared::None)
    }

    fn vec3s(p: &[[f64; 3]]) -> Vec<Vec3> {
        p.iter()
            .map(|v| Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32))
            .collect()
    }

    fn brute_force(positions: &[Vec3], triangles: &[[u32; 3]]) -> Vec<(u32, u32)> {
        let tris = prepare_all(positions, triangles);
        let mut out = Vec::new();
        for i in 0..tris.len() {
            for j in i + 1..tris.len() {
                if pair_intersects(&tris[i].tri(positions), &tris[j].tri(positions)) {
                    out.push((tris[i].id, tris[j].id));
                }
            }
        }
        out.sort_unstable();
        out
    }

    fn icosphere(subdivisions: u32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
        let t = (1.0 + 5f32.sqrt()) / 2.0;
        let mut pos: Vec<Vec3> = [
            [-1.0, t, 0.0],
            [1.0, t, 0.0],
            [-1.0, -t, 0.0],
            [1.0, -t, 0.0],
            [0.0, -1.0, t],
            [0.0, 1.0, t],
            [0.0, -1.0, -t],
            [0.0, 1.0, -t],
            [t, 0.0, -1.0],
            [t, 0.0, 1.0],
            [-t, 0.0, -1.0],
            [-t, 0.0, 1.0],
        ]
        .iter()
        .map(|&v| Vec3::from_array(v).normalize())
        .collect();
        let mut tris: Vec<[u32; 3]> = vec![
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ];
        for _ in 0..subdivisions {
            let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
            let mut midpoint = |a: u32, b: u32, pos: &mut Vec<Vec3>| {
                *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    pos.push(((pos[a as usize] + pos[b as usize]) * 0.5).normalize());
                    (pos.len() - 1) as u32
                })
            };
            let mut next = Vec::with_capacity(tris.len() * 4);
            for &[a, b, c] in &tris {
                let ab = midpoint(a, b, &mut pos);
                let bc = midpoint(b, c, &mut pos);
                let ca = midpoint(c, a, &mut pos);
                next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
            }
            tris = next;
        }
        (pos, tris)
    }

    /// Möller–Trumbore in plain floats: an independent reference for generic (non-degenerate,
    /// non-touching) random data.
    fn float_seg_hits(p: [f64; 3], q: [f64; 3], t: T) -> bool {
        let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        let cross = |a: [f64; 3], b: [f64; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let dir = sub(q, p);
        let (e1, e2) = (sub(t[1], t[0]), sub(t[2], t[0]));
        let h = cross(dir, e2);
        let det = dot(e1, h);
        if det.abs() < 1e-15 {
            return false;
        }
        let s = sub(p, t[0]);
        let u = dot(s, h) / det;
        let qv = cross(s, e1);
        let v = dot(dir, qv) / det;
        let w = dot(e2, qv) / det;
        u >= 0.0 && v >= 0.0 && u + v <= 1.0 && (0.0..=1.0).contains(&w)
    }

    fn float_tri_tri(a: T, b: T) -> bool {
        (0..3).any(|i| float_seg_hits(a[i], a[(i + 1) % 3], b))
            || (0..3).any(|i| float_seg_hits(b[i], b[(i + 1) % 3], a))
    }

    #[test]
    fn crossing_triangles_intersect() {
        let t1 = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]];
        let t2 = [[0.5, 0.5, -1.0], [0.5, 0.5, 1.0], [3.0, 3.0, 0.5]];
        assert!(no_share(t1, t2));
        assert!(no_share(t2, t1));
    }

    #[test]
    fn parallel_disjoint_do_not_intersect() {
        let t1 = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let t2 = [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]];
        assert!(!no_share(t1, t2));
        // Non-parallel but separated: the line of planes crosses neither.
        let t3 = [[5.0, 5.0, -1.0], [5.0, 5.0, 1.0], [6.0, 5.0, 0.0]];
        assert!(!no_share(t1, t3));
    }

    #[test]
    fn touching_counts_as_intersecting() {
        let t1 = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]];
        // A vertex exactly on the interior of t1, the rest above it.
        let t2 = [[0.5, 0.5, 0.0], [0.5, 0.5, 1.0], [1.0, 0.0, 1.0]];
        assert!(no_share(t1, t2));
        // A vertex exactly on an edge of t1 (a T-junction).
        let t3 = [[1.0, 0.0, 0.0], [1.0, -1.0, 1.0], [1.0, 1.0, 1.0]];
        assert!(no_share(t1, t3));
        // Same position as a vertex of t1 but not the same index.
        let t4 = [[0.0, 0.0, 0.0], [-1.0, 0.0, 1.0], [0.0, -1.0, 1.0]];
        assert!(no_share(t1, t4));
        // ...while the same vertex shared by index is legal.
        let shared = Shared::Vertex { in_t1: 0, in_t2: 0 };
        assert!(!triangles_intersect(t1, t4, shared));
        // Just off the plane: no contact.
        let t5 = [[0.5, 0.5, 1e-9], [0.5, 0.5, 1.0], [1.0, 0.0, 1.0]];
        assert!(!no_share(t1, t5));
    }

    #[test]
    fn coplanar_overlap_and_disjoint() {
        let t1 = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]];
        let overlapping = [[1.0, 1.0, 0.0], [-1.0, 0.5, 0.0], [1.0, -1.0, 0.0]];
        assert!(no_share(t1, overlapping));
        let inside = [[0.2, 0.2, 0.0], [0.5, 0.2, 0.0], [0.2, 0.5, 0.0]];
        assert!(no_share(t1, inside));
        assert!(no_share(inside, t1));
        let disjoint = [[1.5, 1.5, 0.0], [3.0, 1.5, 0.0], [1.5, 3.0, 0.0]];
        assert!(!no_share(t1, disjoint));
        // Tilted plane x + y + z = 3, exact integer coordinates: exercises a projection other
        // than dropping z.
        let a = [[3.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.0, 0.0, 3.0]];
        let b = [[1.0, 1.0, 1.0], [2.0, 2.0, -1.0], [2.0, -1.0, 2.0]];
        assert!(no_share(a, b));
        let c = [[4.0, 4.0, -5.0], [5.0, 4.0, -6.0], [4.0, 5.0, -6.0]];
        assert!(!no_share(a, c));
    }

    #[test]
    fn shared_edge_hinge_flat_and_fold() {
        let (a, b, c) = ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
        let edge = Shared::Edge {
            opposite_in_t1: 2,
            opposite_in_t2: 2,
        };
        let hinge = [a, b, [0.3, 0.0, 1.0]];
        assert!(!triangles_intersect([a, b, c], hinge, edge));
        let hinge_sharp = [a, b, [0.5, 0.1, 0.01]];
        assert!(!triangles_intersect([a, b, c], hinge_sharp, edge));
        let flat = [a, b, [0.5, -1.0, 0.0]];
        assert!(!triangles_intersect([a, b, c], flat, edge));
        let folded = [a, b, [0.5, 0.5, 0.0]];
        assert!(triangles_intersect([a, b, c], folded, edge));
        // Same fold with a different vertex order in each triangle.
        let edge2 = Shared::Edge {
            opposite_in_t1: 0,
            opposite_in_t2: 1,
        };
        assert!(triangles_intersect(
            [c, b, a],
            [b, [0.5, 0.5, 0.0], a],
            edge2
        ));
    }

    #[test]
    fn shared_vertex_piercing_and_fan() {
        let v = [0.0, 0.0, 0.0];
        let t1 = [v, [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]];
        let sv = Shared::Vertex { in_t1: 0, in_t2: 0 };
        // Opposite edge cd pierces t1's interior at (0.5, 0.5, 0).
        let pierce = [v, [0.5, 0.5, 1.0], [0.5, 0.5, -1.0]];
        assert!(triangles_intersect(t1, pierce, sv));
        // Standing on v only, leaning away.
        let apart = [v, [-1.0, 0.0, 1.0], [0.0, -1.0, 1.0]];
        assert!(!triangles_intersect(t1, apart, sv));
        // Coplanar wedges that overlap beyond v.
        let wedge = [v, [1.0, 0.2, 0.0], [0.2, 1.0, 0.0]];
        assert!(triangles_intersect(t1, wedge, sv));
        // Coplanar wedge on the other side of v.
        let opposite = [v, [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]];
        assert!(!triangles_intersect(t1, opposite, sv));
        // Shared vertex given at another corner.
        let sv2 = Shared::Vertex { in_t1: 0, in_t2: 2 };
        assert!(triangles_intersect(t1, [pierce[1], pierce[2], v], sv2));

        // Fans around one vertex, flat and as a cone: legal everywhere.
        for apex_z in [0.0, 0.3] {
            let mut p = vec![[0.0, 0.0, apex_z]];
            for i in 0..7 {
                let ang = i as f64 * std::f64::consts::TAU / 7.0;
                p.push([ang.cos(), ang.sin(), 0.0]);
            }
            let tris: Vec<[u32; 3]> = (0..7).map(|i| [0, 1 + i, 1 + (i + 1) % 7]).collect();
            assert_eq!(self_intersections(&vec3s(&p), &tris), vec![]);
        }
    }

    #[test]
    fn mesh_level_cases_use_index_sharing() {
        let p = vec3s(&[
            [0.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [0.5, 0.5, 1.0],
            [0.5, 0.5, -1.0],
            [0.5, 0.5, 0.0],
        ]);
        // Shared vertex 0, opposite edge (3, 4) pierces triangle 0.
        assert_eq!(
            self_intersections(&p, &[[0, 1, 2], [3, 0, 4]]),
            vec![(0, 1)]
        );
        // Shared edge (0, 1) folded coplanar onto triangle 0.
        assert_eq!(
            self_intersections(&p, &[[0, 1, 2], [1, 0, 5]]),
            vec![(0, 1)]
        );
        // Duplicated face, any orientation.
        assert_eq!(
            self_intersections(&p, &[[0, 1, 2], [2, 1, 0]]),
            vec![(0, 1)]
        );
    }

    #[test]
    fn book_pages_and_wall_are_legal() {
        // Three pages on the spine (0, 1).
        let mut p = vec![[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        for ang in [0.0f64, 2.1, 4.2] {
            p.push([ang.cos(), ang.sin(), 0.5]);
        }
        let pages = [[0, 1, 2], [1, 0, 3], [0, 1, 4]];
        assert_eq!(self_intersections(&vec3s(&p), &pages), vec![]);
        // A fourth page folded onto the first (coplanar, same side) is reported, alone.
        p.push([0.5, 0.0, 0.9]);
        let with_fold = [[0, 1, 2], [1, 0, 3], [0, 1, 4], [0, 1, 5]];
        assert_eq!(self_intersections(&vec3s(&p), &with_fold), vec![(0, 3)]);

        // Two tetrahedra glued on a wall triangle: every wall edge has three triangles.
        let q = vec3s(&[
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.3, 0.3, 1.0],
            [0.3, 0.3, -1.0],
        ]);
        let tris = [
            [0, 1, 2],
            [0, 1, 3],
            [1, 2, 3],
            [2, 0, 3],
            [1, 0, 4],
            [2, 1, 4],
            [0, 2, 4],
        ];
        assert_eq!(self_intersections(&q, &tris), vec![]);
    }

    #[test]
    fn icosphere_is_clean_and_pushed_vertex_is_caught() {
        let (mut pos, tris) = icosphere(3);
        assert_eq!(tris.len(), 1280);
        // Closed 2-manifold: every undirected edge used exactly twice.
        let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
        for t in &tris {
            for i in 0..3 {
                let (a, b) = (t[i], t[(i + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        assert!(edges.values().all(|&n| n == 2));
        assert_eq!(self_intersections(&pos, &tris), vec![]);

        pos[0] = -1.5 * pos[0];
        let hits = self_intersections(&pos, &tris);
        assert!(!hits.is_empty());
        // Only triangles around the moved vertex changed, so every pair involves one.
        let moved = |i: u32| tris[i as usize].contains(&0);
        assert!(hits.iter().all(|&(i, j)| moved(i) || moved(j)));
        assert!(hits.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn bvh_matches_brute_force() {
        let mut rng = Lcg(0x5eed_1234);
        let mut pts: Vec<[f64; 3]> = (0..120).map(|_| rng.point(4.0)).collect();
        let mut tris: Vec<[u32; 3]> = Vec::new();
        // Triangles over a shared point pool: plenty of shared vertices and edges.
        while tris.len() < 150 {
            let t = [0; 3].map(|_| rng.below(pts.len()) as u32);
            if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
                tris.push(t);
            }
        }
        // Small independent triangles.
        for _ in 0..200 {
            let base = rng.point(4.0);
            let n = pts.len() as u32;
            for _ in 0..3 {
                let d = rng.point(0.6);
                pts.push([base[0] + d[0], base[1] + d[1], base[2] + d[2]]);
            }
            tris.push([n, n + 1, n + 2]);
        }
        let positions = vec3s(&pts);
        let mut positions_with_junk = positions.clone();
        positions_with_junk.push(Vec3::new(f32::NAN, 0.0, 0.0));
        let nan = (positions_with_junk.len() - 1) as u32;
        tris.push([0, 1, nan]);
        tris.push([0, 1, 99_999]);
        tris.push([2, 2, 3]);

        let fast = self_intersections(&positions_with_junk, &tris);
        let slow = brute_force(&positions_with_junk, &tris);
        assert_eq!(fast, slow);
        let n = tris.len();
        assert!(!fast.is_empty() && fast.len() < n * (n - 1) / 2);
        assert!(fast.iter().all(|&(i, j)| i < j && (j as usize) < n - 3));

        // A pushed sphere has dense shared-index adjacency: compare there too.
        let (mut pos, stris) = icosphere(2);
        pos[5] = -1.3 * pos[5];
        assert_eq!(self_intersections(&pos, &stris), brute_force(&pos, &stris));
    }

    #[test]
    fn exact_test_agrees_with_float_reference_on_generic_pairs() {
        let mut rng = Lcg(42);
        let (mut yes, mut no) = (0, 0);
        for _ in 0..3000 {
            let t1: T = [0; 3].map(|_| rng.point(1.0));
            let t2: T = [0; 3].map(|_| rng.point(1.0));
            let exact = no_share(t1, t2);
            assert_eq!(exact, float_tri_tri(t1, t2), "{t1:?} {t2:?}");
            // Symmetric and independent of vertex order.
            assert_eq!(exact, no_share(t2, t1));
            assert_eq!(
                exact,
                no_share([t1[1], t1[2], t1[0]], [t2[2], t2[1], t2[0]])
            );
            if exact {
                yes += 1;
            } else {
                no += 1;
            }
        }
        assert!(yes > 300 && no > 300, "{yes} {no}");
    }

    #[test]
    fn bad_input_never_panics() {
        assert_eq!(self_intersections(&[], &[]), vec![]);
        assert_eq!(self_intersections(&[], &[[0, 1, 2]]), vec![]);
        let p = vec3s(&[
            [0.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [0.5, 0.5, -1.0],
            [0.5, 0.5, 1.0],
        ]);
        // A collinear triangle right through triangle 0 is skipped, not reported.
        let mut q = p.clone();
        q.push(Vec3::new(0.5, 0.5, 0.0));
        assert_eq!(self_intersections(&q, &[[0, 1, 2], [3, 4, 5]]), vec![]);
        let mut r = p.clone();
        r.push(Vec3::new(f32::INFINITY, 0.0, 0.0));
        assert_eq!(self_intersections(&r, &[[0, 1, 2], [3, 4, 5]]), vec![]);
        let deg = [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]];
        let ok = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]];
        assert!(!no_share(deg, ok));
        assert!(!no_share([[f64::NAN; 3]; 3], ok));
        let odd = Shared::Edge {
            opposite_in_t1: 7,
            opposite_in_t2: usize::MAX,
        };
        let _ = triangles_intersect(ok, ok, odd);
        // Many identical boxes still split and terminate.
        let tris: Vec<[u32; 3]> = vec![[0, 1, 2]; 50];
        assert_eq!(self_intersections(&p, &tris).len(), 50 * 49 / 2);
    }
}
