//! Convex polyhedral cells — the building blocks a template is glued from: the
//! rhombicuboctahedron of the paper and its halves cut by a plane.

use glam::DVec3;

/// `1 + √2`: the distance from the rhombicuboctahedron's centre to each of its 18 squares
/// for edge length 2 (coordinates are the permutations of (±1, ±1, ±(1 + √2))).
pub const SQUARE_DISTANCE: f64 = 1.0 + std::f64::consts::SQRT_2;

/// A convex polyhedron: vertices and polygon faces, each listed counter-clockwise seen from
/// outside.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ConvexCell {
    /// Vertex positions, in the template's construction frame (edge length 2).
    pub vertices: Vec<DVec3>,
    /// Each face's vertex loop (indices into `vertices`).
    pub faces: Vec<Vec<usize>>,
}

impl ConvexCell {
    /// The rhombicuboctahedron with edge length 2 centred at `centre`: 24 vertices, 8
    /// triangles and 18 squares. Each face is the set of vertices maximising `v · n` for one
    /// of the 26 face normals (6 axes, 12 edge diagonals, 8 corner diagonals).
    pub fn rhombicuboctahedron(centre: DVec3) -> Self {
        let d = SQUARE_DISTANCE;
        let mut vertices = Vec::with_capacity(24);
        for axis in 0..3 {
            for signs in 0..8 {
                let s = |k: usize| if signs >> k & 1 == 0 { 1.0 } else { -1.0 };
                let mut v = [s(0), s(1), s(2)];
                v[axis] *= d;
                vertices.push(DVec3::from(v));
            }
        }
        let faces = square_normals()
            .into_iter()
            .chain(corner_normals())
            .map(|n| {
                let best = vertices.iter().map(|v| v.dot(n)).fold(f64::MIN, f64::max);
                let members: Vec<usize> = (0..vertices.len())
                    .filter(|&i| vertices[i].dot(n) > best - 1e-9)
                    .collect();
                order_ccw(&vertices, members, n)
            })
            .collect();
        let mut cell = Self { vertices, faces };
        cell.translate(centre);
        cell
    }

    /// Moves every vertex by `by`.
    pub fn translate(&mut self, by: DVec3) {
        for v in &mut self.vertices {
            *v += by;
        }
    }

    /// Mean of the vertices (the centre of a symmetric cell).
    pub fn vertex_centroid(&self) -> DVec3 {
        self.vertices.iter().sum::<DVec3>() / self.vertices.len().max(1) as f64
    }

    /// Cuts the cell by the plane `normal · x = offset` into the part on the positive side
    /// and the part on the negative side; each gets the cut polygon as a new face. Returns
    /// `None` when the plane misses the interior.
    pub fn split(&self, normal: DVec3, offset: f64) -> Option<(ConvexCell, ConvexCell)> {
        let side = |p: DVec3| p.dot(normal) - offset;
        if self.vertices.iter().all(|&v| side(v) >= -EPS)
            || self.vertices.iter().all(|&v| side(v) <= EPS)
        {
            return None;
        }
        let mut positive = CellBuilder::default();
        let mut negative = CellBuilder::default();
        let mut cut_points = Vec::new();
        for face in &self.faces {
            let loop_points: Vec<DVec3> = face.iter().map(|&i| self.vertices[i]).collect();
            let (pos, neg) = clip_polygon(&loop_points, side);
            cut_points.extend(pos.iter().filter(|&&p| side(p).abs() <= EPS));
            if pos.len() >= 3 {
                positive.add_face(&pos);
            }
            if neg.len() >= 3 {
                negative.add_face(&neg);
            }
        }
        let cut = dedupe_points(cut_points);
        positive.add_face(&order_points_ccw(cut.clone(), -normal));
        negative.add_face(&order_points_ccw(cut, normal));
        Some((positive.finish(), negative.finish()))
    }

    /// The faces as loops of points.
    pub fn face_loops(&self) -> Vec<Vec<DVec3>> {
        self.faces
            .iter()
            .map(|f| f.iter().map(|&i| self.vertices[i]).collect())
            .collect()
    }

    /// Splits, by the plane `normal · x = offset`, every face of this cell that coincides with
    /// one of `glued` (faces of a neighbour that was split by that plane), so that the two
    /// cells stay conforming along the glued face.
    pub fn split_glued_faces(&mut self, glued: &[Vec<DVec3>], normal: DVec3, offset: f64) {
        let side = |p: DVec3| p.dot(normal) - offset;
        let mut builder = CellBuilder::default();
        for face in self.face_loops() {
            let (pos, neg) = clip_polygon(&face, side);
            if glued.iter().any(|g| same_point_set(g, &face)) && pos.len() >= 3 && neg.len() >= 3 {
                builder.add_face(&pos);
                builder.add_face(&neg);
            } else {
                builder.add_face(&face);
            }
        }
        *self = builder.finish();
    }
}

const EPS: f64 = 1e-9;

/// Sutherland–Hodgman against both half-spaces of `side(p) = 0`: the parts of a convex loop
/// with `side ≥ 0` and `side ≤ 0`, orientation kept; crossing points are shared by both.
fn clip_polygon(points: &[DVec3], side: impl Fn(DVec3) -> f64) -> (Vec<DVec3>, Vec<DVec3>) {
    let mut pos = Vec::new();
    let mut neg = Vec::new();
    for k in 0..points.len() {
        let (a, b) = (points[k], points[(k + 1) % points.len()]);
        let (sa, sb) = (side(a), side(b));
        if sa >= -EPS {
            pos.push(a);
        }
        if sa <= EPS {
            neg.push(a);
        }
        if (sa > EPS && sb < -EPS) || (sa < -EPS && sb > EPS) {
            let x = edge_crossing(a, sa, b, sb);
            pos.push(x);
            neg.push(x);
        }
    }
    (pos, neg)
}

fn same_point_set(a: &[DVec3], b: &[DVec3]) -> bool {
    a.len() == b.len() && a.iter().all(|p| b.iter().any(|q| q.distance(*p) < EPS))
}

/// The 18 square normals (unnormalised): 6 axis directions and 12 of the form (±1, ±1, 0).
pub fn square_normals() -> Vec<DVec3> {
    let mut normals = Vec::with_capacity(18);
    for axis in 0..3 {
        for s in [1.0, -1.0] {
            let mut n = DVec3::ZERO;
            n[axis] = s;
            normals.push(n);
        }
    }
    for (i, j) in [(0, 1), (0, 2), (1, 2)] {
        for (si, sj) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
            let mut n = DVec3::ZERO;
            n[i] = si;
            n[j] = sj;
            normals.push(n);
        }
    }
    normals
}

fn corner_normals() -> Vec<DVec3> {
    (0..8)
        .map(|s| {
            let sign = |k: usize| if s >> k & 1 == 0 { 1.0 } else { -1.0 };
            DVec3::new(sign(0), sign(1), sign(2))
        })
        .collect()
}

/// The point where edge (a, b) crosses the plane, given the signed distances of its ends;
/// computed from the lexicographically smaller end so both faces on the edge get the very
/// same coordinates.
fn edge_crossing(a: DVec3, sa: f64, b: DVec3, sb: f64) -> DVec3 {
    let (p, sp, q, sq) = if a.to_array() < b.to_array() {
        (a, sa, b, sb)
    } else {
        (b, sb, a, sa)
    };
    p + (q - p) * (sp / (sp - sq))
}

fn dedupe_points(points: Vec<DVec3>) -> Vec<DVec3> {
    let mut out: Vec<DVec3> = Vec::new();
    for p in points {
        if !out.iter().any(|q| q.distance(p) < EPS) {
            out.push(p);
        }
    }
    out
}

fn order_ccw(vertices: &[DVec3], members: Vec<usize>, normal: DVec3) -> Vec<usize> {
    let centre = members.iter().map(|&i| vertices[i]).sum::<DVec3>() / members.len() as f64;
    let (u, v) = normal.normalize().any_orthonormal_pair();
    let mut keyed: Vec<(f64, usize)> = members
        .into_iter()
        .map(|i| {
            let r = vertices[i] - centre;
            (r.dot(v).atan2(r.dot(u)), i)
        })
        .collect();
    keyed.sort_by(|a, b| a.0.total_cmp(&b.0));
    keyed.into_iter().map(|(_, i)| i).collect()
}

fn order_points_ccw(points: Vec<DVec3>, normal: DVec3) -> Vec<DVec3> {
    let order = order_ccw(&points, (0..points.len()).collect(), normal);
    order.into_iter().map(|i| points[i]).collect()
}

/// Collects faces given as point loops, merging coincident points into shared vertices.
#[derive(Default)]
struct CellBuilder {
    cell: ConvexCell,
}

impl CellBuilder {
    fn add_face(&mut self, loop_points: &[DVec3]) {
        let face = loop_points
            .iter()
            .map(
                |&p| match self.cell.vertices.iter().position(|q| q.distance(p) < EPS) {
                    Some(i) => i,
                    None => {
                        self.cell.vertices.push(p);
                        self.cell.vertices.len() - 1
                    }
                },
            )
            .collect();
        self.cell.faces.push(face);
    }

    fn finish(self) -> ConvexCell {
        self.cell
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn volume(cell: &ConvexCell) -> f64 {
        // Fan each face from its first vertex; divergence theorem.
        cell.faces
            .iter()
            .flat_map(|f| (1..f.len() - 1).map(move |k| [f[0], f[k], f[k + 1]]))
            .map(|[a, b, c]| {
                let [a, b, c] = [a, b, c].map(|i| cell.vertices[i]);
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }

    #[test]
    fn rhombicuboctahedron_has_the_right_faces_and_volume() {
        let r = ConvexCell::rhombicuboctahedron(DVec3::ZERO);
        assert_eq!(r.vertices.len(), 24);
        let mut sizes: Vec<usize> = r.faces.iter().map(|f| f.len()).collect();
        sizes.sort();
        assert_eq!(sizes, [vec![3; 8], vec![4; 18]].concat());
        // Euler: V - E + F = 24 - 48 + 26.
        let edges: usize = r.faces.iter().map(|f| f.len()).sum::<usize>() / 2;
        assert_eq!(edges, 48);
        // Known volume for edge a: (12 + 10√2)/3 a³, a = 2.
        let expected = (12.0 + 10.0 * std::f64::consts::SQRT_2) / 3.0 * 8.0;
        assert!((volume(&r) - expected).abs() < 1e-9, "{}", volume(&r));
        // Every square lies at distance 1 + √2 along its normal.
        for n in square_normals() {
            let n = n.normalize();
            let on_plane = |i: &usize| (r.vertices[*i].dot(n) - SQUARE_DISTANCE).abs() < 1e-9;
            assert!(
                r.faces
                    .iter()
                    .any(|f| f.len() == 4 && f.iter().all(on_plane)),
                "no square at {n}"
            );
            // ... and nothing of the cell lies beyond it.
            assert!(r.vertices.iter().all(|v| v.dot(n) < SQUARE_DISTANCE + 1e-9));
        }
    }

    #[test]
    fn splitting_through_the_centre_halves_the_volume() {
        let r = ConvexCell::rhombicuboctahedron(DVec3::new(3.0, 0.0, 0.0));
        let (pos, neg) = r.split(DVec3::Y, 0.0).unwrap();
        assert!((volume(&pos) - volume(&r) / 2.0).abs() < 1e-9);
        assert!((volume(&neg) - volume(&r) / 2.0).abs() < 1e-9);
        // The cut is an octagon through the 8 edges crossing y = 0.
        assert_eq!(pos.faces.last().unwrap().len(), 8);
        assert!(r.split(DVec3::Y, 10.0).is_none());
    }
}
