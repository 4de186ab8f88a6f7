//! Mesh regularisers on the whole predicted mesh: edge length, edge-length uniformity,
//! normal consistency and the uniform Laplacian, following PyTorch3D for a batch of one mesh,
//! and our junction-angle term for the edges where three or more faces meet (a shared wall
//! meeting an outer surface), which PyTorch3D has no counterpart of.
//!
//! Their index tensors depend only on the template topology, which the network never changes
//! (subdivision makes a new topology per stage): build a [`MeshIndex`] once per stage topology
//! and reuse it every iteration.

use crate::mesh::LabeledMesh;
use crate::mesh::topology::Topology;
use burn::tensor::IndexingUpdateOp;
use burn::tensor::{Device, Int, Tensor, TensorData};

/// Epsilon of the normal norms in [`normal_consistency`], as `torch.cosine_similarity`.
pub const COSINE_EPS: f64 = 1e-6;

/// Lower clamp of a squared norm before its square root: `sqrt(max(x, TINY))`. It changes a value
/// by at most 1e-15 and makes the gradient at `x = 0` zero (as PyTorch's norms give) instead of
/// NaN (`∞ · 0`). Needed in practice: after uniform subdivision of a flat region, new vertices
/// sit exactly at their neighbours' centroid, and a regular template has equal edge lengths.
const TINY: f64 = 1e-30;

/// `sqrt(max(x, TINY))`, with zero gradient below `TINY`.
fn safe_sqrt<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    x.clamp_min(TINY).sqrt()
}

/// Index tensors of one mesh topology for the regularisers.
#[derive(Clone, Debug)]
pub struct MeshIndex {
    num_vertices: usize,
    /// Edge endpoints `[E]` each (Topology's unique sorted edges, `lo < hi`).
    edge_lo: Tensor<1, Int>,
    edge_hi: Tensor<1, Int>,
    /// Per face pair sharing an edge: the edge's endpoints and the two opposite vertices, `[P]`.
    pair_v0: Tensor<1, Int>,
    pair_v1: Tensor<1, Int>,
    pair_a: Tensor<1, Int>,
    pair_b: Tensor<1, Int>,
    num_pairs: usize,
    /// The face pairs (indices into the `pair_*` tensors) of edges with three or more faces.
    junction_pairs: Tensor<1, Int>,
    /// Laplacian scatter: `sum[dst] += verts[src]` over every (vertex, neighbour), `[2E]`.
    lap_dst: Tensor<1, Int>,
    lap_src: Tensor<1, Int>,
    /// `1/deg` per vertex (0 for an isolated vertex), `[V, 1]`, created in the vertices' dtype.
    inv_degree: TensorData,
}

fn int_tensor(v: Vec<i64>, device: &Device) -> Tensor<1, Int> {
    let n = v.len();
    Tensor::from_data(TensorData::new(v, [n]), device)
}

impl MeshIndex {
    /// Index tensors of the mesh `triangles` over `num_vertices` vertices, whose
    /// [`Topology`] is `topology`.
    pub fn new(
        num_vertices: usize,
        triangles: &[[u32; 3]],
        topology: &Topology,
        device: &Device,
    ) -> Self {
        let (mut lo, mut hi) = (Vec::new(), Vec::new());
        let (mut v0, mut v1, mut a, mut b) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut junction = Vec::new();
        for (e, &[p, q]) in topology.edges.iter().enumerate() {
            lo.push(p as i64);
            hi.push(q as i64);
            // The vertex of each face of this edge opposite to it (PyTorch3D's `vert_idx`).
            let opposite: Vec<u32> = topology
                .edge_faces
                .row(e)
                .iter()
                .map(|&f| {
                    let t = triangles[f as usize];
                    t.into_iter().find(|&v| v != p && v != q).unwrap_or(t[0])
                })
                .collect();
            for i in 0..opposite.len() {
                for j in i + 1..opposite.len() {
                    if opposite.len() > 2 {
                        junction.push(v0.len() as i64);
                    }
                    v0.push(p as i64);
                    v1.push(q as i64);
                    a.push(opposite[i] as i64);
                    b.push(opposite[j] as i64);
                }
            }
        }
        let (mut dst, mut src) = (Vec::new(), Vec::new());
        let mut inv_degree = Vec::with_capacity(num_vertices);
        for i in 0..num_vertices {
            let row = if i < topology.vertex_neighbors.len() {
                topology.vertex_neighbors.row(i)
            } else {
                &[]
            };
            for &j in row {
                dst.push(i as i64);
                src.push(j as i64);
            }
            inv_degree.push(if row.is_empty() {
                0.0f32
            } else {
                1.0 / row.len() as f32
            });
        }
        let num_pairs = v0.len();
        Self {
            num_vertices,
            edge_lo: int_tensor(lo, device),
            edge_hi: int_tensor(hi, device),
            pair_v0: int_tensor(v0, device),
            pair_v1: int_tensor(v1, device),
            pair_a: int_tensor(a, device),
            pair_b: int_tensor(b, device),
            num_pairs,
            junction_pairs: int_tensor(junction, device),
            lap_dst: int_tensor(dst, device),
            lap_src: int_tensor(src, device),
            inv_degree: TensorData::new(inv_degree, [num_vertices, 1]),
        }
    }

    /// Index tensors of `mesh`'s topology.
    pub fn from_mesh(mesh: &LabeledMesh, device: &Device) -> Self {
        let topology = Topology::new(mesh.num_vertices(), &mesh.triangles);
        Self::new(mesh.num_vertices(), &mesh.triangles, &topology, device)
    }

    /// Number of unique edges.
    pub fn num_edges(&self) -> usize {
        self.edge_lo.dims()[0]
    }

    /// Number of face pairs that share an edge (normal consistency terms).
    pub fn num_face_pairs(&self) -> usize {
        self.num_pairs
    }

    /// Number of face pairs on edges where three or more faces meet ([`junction_angle`] terms).
    pub fn num_junction_pairs(&self) -> usize {
        self.junction_pairs.dims()[0]
    }

    /// Number of vertices of the topology.
    pub fn num_vertices(&self) -> usize {
        self.num_vertices
    }
}

/// Edge vectors `verts[hi] − verts[lo]`, `[E, 3]`.
fn edge_vectors(verts: &Tensor<2>, index: &MeshIndex) -> Tensor<2> {
    verts.clone().select(0, index.edge_hi.clone()) - verts.clone().select(0, index.edge_lo.clone())
}

/// Mean squared edge length, PyTorch3D's `mesh_edge_loss(meshes, target_length=0)` for one
/// mesh:
///
/// `(1/E) Σ_(i,j) ‖v_i − v_j‖²`
///
/// over the `E` unique undirected edges of the topology. The edge-length regulariser of
/// Pixel2Mesh (Wang et al., ECCV 2018): it keeps vertices from flying apart.
///
/// # Shapes
///
/// - `verts`: `[V, 3]`, `V` = [`MeshIndex::num_vertices`]
/// - output: `[1]`
pub fn edge_length(verts: &Tensor<2>, index: &MeshIndex) -> Tensor<1> {
    edge_vectors(verts, index).powi_scalar(2).sum_dim(1).mean()
}

/// Edge-length uniformity: the population standard deviation of the (unsquared) edge lengths
/// `l_e = ‖v_i − v_j‖` over the `E` unique edges,
///
/// `sqrt((1/E) Σ_e (l_e − l̄)²)`, `l̄ = (1/E) Σ_e l_e`
///
/// (population, divisor `E`, not the sample std's `E − 1`; for template meshes with
/// thousands of edges the two differ by a factor `sqrt(E/(E−1))`). Where every edge has the
/// same length (the undeformed rhombicuboctahedron) or an edge has length zero, the square
/// roots are taken of `max(x, 1e-30)`: the value moves by ≤ 1e-15 and the gradient there is 0,
/// not NaN.
///
/// # Shapes
///
/// - `verts`: `[V, 3]`
/// - output: `[1]`
pub fn edge_uniformity(verts: &Tensor<2>, index: &MeshIndex) -> Tensor<1> {
    let lengths = safe_sqrt(edge_vectors(verts, index).powi_scalar(2).sum_dim(1)); // [E, 1]
    let mean = lengths.clone().mean();
    let centred = lengths - mean.unsqueeze_dim::<2>(0);
    safe_sqrt(centred.powi_scalar(2).mean())
}

/// Normal consistency, PyTorch3D's `mesh_normal_consistency` for one mesh:
///
/// `(1/P) Σ_(edge (v0,v1), faces f≠g of the edge) [1 − cos(n_f, n_g)]`
///
/// over every unordered pair of faces sharing an edge, non-manifold edges included (an edge
/// with `k` faces gives `k(k−1)/2` pairs: a wall edge where three faces meet gives 3). As in
/// PyTorch3D the normals come from the edge and the faces' opposite vertices `a` (of `f`) and
/// `b` (of `g`), not from the face winding: `n_f = (v1 − v0) × (a − v0)`,
/// `n_g = −(v1 − v0) × (b − v0)`, so two coplanar faces on either side of the edge score 0.
/// `cos(x, y) = x·y / (max(‖x‖, ε) max(‖y‖, ε))`, ε = [`COSINE_EPS`] (`torch.cosine_similarity`).
/// Voxel2Mesh (Wickramasinghe et al., MICCAI 2020) regularises its meshes with it.
///
/// # Shapes
///
/// - `verts`: `[V, 3]`
/// - output: `[1]`
pub fn normal_consistency(verts: &Tensor<2>, index: &MeshIndex) -> Tensor<1> {
    pair_cosines(verts, index).neg().add_scalar(1.0).mean()
}

/// `cos(n_f, n_g)` of every face pair sharing an edge, `[P, 1]`, with PyTorch3D's normals (see
/// [`normal_consistency`]).
fn pair_cosines(verts: &Tensor<2>, index: &MeshIndex) -> Tensor<2> {
    let v0 = verts.clone().select(0, index.pair_v0.clone());
    let v1 = verts.clone().select(0, index.pair_v1.clone());
    let a = verts.clone().select(0, index.pair_a.clone());
    let b = verts.clone().select(0, index.pair_b.clone());
    let e = v1 - v0.clone();
    let n0 = e.clone().cross(a - v0.clone(), 1);
    let n1 = e.cross(b - v0, 1).neg();
    // max(‖n‖, ε) = sqrt(max(‖n‖², ε²)), with a zero (not NaN) gradient for degenerate faces.
    let eps2 = COSINE_EPS * COSINE_EPS;
    let norm0 = n0.clone().powi_scalar(2).sum_dim(1).clamp_min(eps2).sqrt();
    let norm1 = n1.clone().powi_scalar(2).sum_dim(1).clamp_min(eps2).sqrt();
    (n0 * n1).sum_dim(1) / (norm0 * norm1)
}

/// The cosine of [`junction_angle`]'s limit: `cos(n_f, n_g) = −cos θ` for two faces that open
/// by θ about their edge, so −0.85 is θ ≈ 32°. The ground-truth surface of a lungs phantom
/// (fissures meeting the pleura; seed 3000, `printmesh surface`) stays above it (its sharpest
/// junction pair is at −0.83, the 1st percentile at −0.55), while the shipped lungs model's
/// self-intersections sit where a wall lies flat on an outer sheet (−1).
pub const JUNCTION_MIN_COS: f64 = -0.85;

/// Junction angle: on the edges where three or more faces meet (a shared wall meeting the
/// surfaces it divides), the mean over their face pairs of how far two sheets close in on
/// each other beyond [`JUNCTION_MIN_COS`],
///
/// `(1/J) Σ_(junction pairs) max(0, JUNCTION_MIN_COS − cos(n_f, n_g))`
///
/// with the normals of [`normal_consistency`] (two faces folded onto each other score −1).
/// Normal consistency cannot tell this from a sharp but legitimate junction, where one pair
/// of every edge of three faces is far from coplanar: it pulls every junction towards flat,
/// and smooths the whole mesh to get there. This term is zero until two sheets at a junction
/// come within θ ≈ 32° of each other, and a wall folded onto a part's surface is where the
/// network's own meshes intersect themselves. 0 on a mesh without such edges.
///
/// # Shapes
///
/// - `verts`: `[V, 3]`
/// - output: `[1]`
pub fn junction_angle(verts: &Tensor<2>, index: &MeshIndex) -> Tensor<1> {
    if index.num_junction_pairs() == 0 {
        return Tensor::<1>::zeros([1], (&verts.device(), verts.dtype()));
    }
    let cos = pair_cosines(verts, index).select(0, index.junction_pairs.clone());
    cos.neg().add_scalar(JUNCTION_MIN_COS).clamp_min(0.0).mean()
}

/// Uniform Laplacian smoothing, PyTorch3D's `mesh_laplacian_smoothing(method="uniform")` for
/// one mesh:
///
/// `(1/V) Σ_i ‖(1/deg_i) Σ_(j ∈ N(i)) v_j − v_i‖`
///
/// with the Euclidean norm, unsquared, over all `V` vertices (`N(i)`: the edge neighbours of
/// vertex `i`, `deg_i = |N(i)|`). As in PyTorch3D an isolated vertex (`deg = 0`) contributes
/// `‖v_i‖`. Where a vertex sits exactly at its neighbours' centroid (every new vertex of a
/// flat, uniformly subdivided region) the norm is taken as `sqrt(max(‖·‖², 1e-30))`: value
/// 1e-15 instead of 0, gradient 0 as in PyTorch instead of NaN.
///
/// PyTorch3D cites Desbrun et al., "Implicit fairing of irregular meshes using diffusion and
/// curvature flow" (SIGGRAPH 1999) and Nealen et al., "Laplacian mesh optimization"
/// (GRAPHITE 2006).
///
/// # Shapes
///
/// - `verts`: `[V, 3]`
/// - output: `[1]`
pub fn laplacian(verts: &Tensor<2>, index: &MeshIndex) -> Tensor<1> {
    let device = verts.device();
    let dtype = verts.dtype();
    let sums = Tensor::<2>::zeros([index.num_vertices, 3], (&device, dtype)).select_assign(
        0,
        index.lap_dst.clone(),
        verts.clone().select(0, index.lap_src.clone()),
        IndexingUpdateOp::Add,
    );
    let inv_degree = Tensor::<2>::from_data(index.inv_degree.clone(), (&device, dtype));
    let delta = sums * inv_degree - verts.clone();
    safe_sqrt(delta.powi_scalar(2).sum_dim(1)).mean()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::two_tets;

    fn verts(points: &[[f32; 3]], device: &Device) -> Tensor<2> {
        let flat: Vec<f32> = points.iter().flatten().copied().collect();
        Tensor::from_data(TensorData::new(flat, [points.len(), 3]), device)
    }

    fn value(t: Tensor<1>) -> f64 {
        t.into_data().iter::<f64>().next().unwrap()
    }

    #[test]
    fn glued_tets_count_every_pair_of_a_non_manifold_edge() {
        let device = Device::flex();
        let mesh = two_tets();
        let index = MeshIndex::from_mesh(&mesh, &device);
        let topology = Topology::new(mesh.num_vertices(), &mesh.triangles);
        assert_eq!(index.num_face_pairs(), topology.face_pairs().len());
        // 3 wall edges with 3 faces (3 pairs each) + 6 apex edges with 2 faces.
        assert_eq!(index.num_face_pairs(), 15);
        assert_eq!(index.num_edges(), 9);
    }

    #[test]
    fn flat_fan_scores_zero_whatever_the_winding() {
        let device = Device::flex();
        let p = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, -1.0, 0.0],
        ];
        // Inconsistent winding on purpose: PyTorch3D's normals ignore it.
        let tris = [[0, 1, 2], [0, 3, 2], [0, 3, 4], [4, 1, 0]];
        let index = MeshIndex::new(5, &tris, &Topology::new(5, &tris), &device);
        let v = verts(&p, &device);
        assert!(value(normal_consistency(&v, &index)).abs() < 1e-6);
        // The centre sits at its neighbours' centroid; rim vertices do not.
        let lap = value(laplacian(&v, &index));
        // Every rim vertex's neighbours (the centre and its two rim neighbours) average to the
        // origin, at distance 1.
        assert!((lap - 4.0 / 5.0).abs() < 1e-6, "{lap}");
        assert!((value(edge_length(&v, &index)) - 1.5).abs() < 1e-6);
    }

    /// Three faces on the edge (0,0,0)–(1,0,0), their third vertices at angles `phi` (degrees)
    /// about it: sheets at 0 and 180° and one more at `phi`.
    fn fan_of_three(phi: f64, device: &Device) -> (Tensor<2>, MeshIndex) {
        let at = |deg: f64| {
            let r = deg.to_radians();
            [0.5, r.cos(), r.sin()]
        };
        let p = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            at(0.0),
            at(phi),
            at(180.0),
        ];
        let flat: Vec<f64> = p.iter().flatten().copied().collect();
        let v = Tensor::from_data(
            TensorData::new(flat, [5, 3]),
            (device, burn::tensor::DType::F64),
        );
        let tris = [[0, 1, 2], [0, 1, 3], [0, 1, 4]];
        (
            v,
            MeshIndex::new(5, &tris, &Topology::new(5, &tris), device),
        )
    }

    #[test]
    fn junction_angle_scores_only_sheets_closing_in_at_a_junction() {
        let device = Device::flex();
        // Sheets 20° apart: cos(n_f, n_g) = −cos 20°, below the limit by cos 20° − 0.85; the
        // other two pairs open by 160° and 180°. The mean is over the edge's three pairs.
        let (v, index) = fan_of_three(20.0, &device);
        assert_eq!(index.num_junction_pairs(), 3);
        let want = (20f64.to_radians().cos() + JUNCTION_MIN_COS) / 3.0;
        let got = value(junction_angle(&v, &index));
        assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        // A T-junction (90°, 90°, 180°) and 40° (above the 32° limit) score 0.
        for phi in [90.0, 40.0] {
            let (v, index) = fan_of_three(phi, &device);
            assert_eq!(value(junction_angle(&v, &index)), 0.0, "{phi}°");
        }
        // A manifold mesh has no junction.
        let tris = [[0, 1, 2], [0, 2, 3]];
        let index = MeshIndex::new(4, &tris, &Topology::new(4, &tris), &device);
        let v = verts(
            &[[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.1, 0.1, 0.0]],
            &device,
        );
        assert_eq!(index.num_junction_pairs(), 0);
        assert_eq!(value(junction_angle(&v, &index)), 0.0);
    }

    #[test]
    fn junction_angle_gradient_opens_the_closing_sheets() {
        let device = Device::flex().autodiff();
        let (v, index) = fan_of_three(20.0, &device);
        let v = v.require_grad();
        let grads = junction_angle(&v, &index).backward();
        let g: Vec<f64> = v.grad(&grads).unwrap().into_data().iter::<f64>().collect();
        let x0: Vec<f64> = v.clone().into_data().iter::<f64>().collect();
        // Central differences of the same function, in f64.
        let f = |x: &[f64]| {
            let t = Tensor::from_data(
                TensorData::new(x.to_vec(), [5, 3]),
                (&Device::flex(), burn::tensor::DType::F64),
            );
            let index = fan_of_three(20.0, &Device::flex()).1;
            value(junction_angle(&t, &index))
        };
        for i in 0..x0.len() {
            let (mut plus, mut minus) = (x0.clone(), x0.clone());
            plus[i] += 1e-6;
            minus[i] -= 1e-6;
            let fd = (f(&plus) - f(&minus)) / 2e-6;
            assert!((fd - g[i]).abs() < 1e-6, "d/dx[{i}]: {} vs {fd}", g[i]);
        }
        // A descent step on the middle sheet's vertex (index 3) turns it away from the sheet at 0°.
        let (y, z) = (x0[10] - 0.1 * g[10], x0[11] - 0.1 * g[11]);
        assert!(
            z.atan2(y) > 20f64.to_radians(),
            "{}",
            z.atan2(y).to_degrees()
        );
    }

    #[test]
    fn gradients_stay_finite_at_the_kinks() {
        let device = Device::flex().autodiff();
        type Case = (&'static str, Vec<[f32; 3]>, Vec<[u32; 3]>);
        let cases: [Case; 3] = [
            (
                "flat fan: centre exactly at its neighbours' centroid",
                vec![
                    [0.0, 0.0, 0.0],
                    [1.0, 0.0, 0.0],
                    [0.0, 1.0, 0.0],
                    [-1.0, 0.0, 0.0],
                    [0.0, -1.0, 0.0],
                ],
                vec![[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]],
            ),
            (
                "regular tetrahedron: all edge lengths equal",
                vec![
                    [1.0, 1.0, 1.0],
                    [1.0, -1.0, -1.0],
                    [-1.0, 1.0, -1.0],
                    [-1.0, -1.0, 1.0],
                ],
                vec![[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]],
            ),
            (
                "zero-area face",
                vec![
                    [0.0, 0.0, 0.0],
                    [1.0, 0.0, 0.0],
                    [2.0, 0.0, 0.0],
                    [0.5, 1.0, 0.0],
                ],
                vec![[0, 1, 2], [0, 1, 3]],
            ),
        ];
        type Loss = fn(&Tensor<2>, &MeshIndex) -> Tensor<1>;
        let losses: [(&str, Loss); 4] = [
            ("edge_length", edge_length),
            ("edge_uniformity", edge_uniformity),
            ("normal_consistency", normal_consistency),
            ("laplacian", laplacian),
        ];
        for (case, p, tris) in &cases {
            let index = MeshIndex::new(p.len(), tris, &Topology::new(p.len(), tris), &device);
            for (name, f) in losses {
                let v = verts(p, &device).require_grad();
                let grads = f(&v, &index).backward();
                let g: Vec<f32> = v.grad(&grads).unwrap().into_data().iter::<f32>().collect();
                assert!(g.iter().all(|x| x.is_finite()), "{case}, {name}: {g:?}");
            }
        }
    }
}
