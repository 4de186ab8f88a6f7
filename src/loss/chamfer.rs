//! Chamfer distance (PyTorch3D `chamfer_distance`; as a loss between point sets: Fan, Su and
//! Guibas, "A point set generation network for 3D object reconstruction from a single
//! image", CVPR 2017) and differentiable surface sampling.

use crate::mesh::sampling::SurfaceSamples;
use crate::mesh::{ClassTable, LabeledMesh};
use burn::tensor::{Device, Int, Tensor, TensorData, s};

/// Largest number of `f32` coordinate differences held at once by [`chamfer`]
/// (16 Mi elements = 64 MiB in f32); `pred` is processed in row blocks of this size.
const CHUNK_ELEMENTS: usize = 1 << 24;

/// Symmetric Chamfer distance between two point clouds, as PyTorch3D's
/// `chamfer_distance(pred, target, point_reduction="mean")` for a batch of one:
///
/// `(1/N) Σ_i min_j ‖p_i − q_j‖² + (1/M) Σ_j min_i ‖q_j − p_i‖²`
///
/// with `pred` = `p` of shape `[N, 3]` and `target` = `q` of shape `[M, 3]`: squared
/// Euclidean distances, the mean over each direction, the two directions summed. Returns a
/// one-element tensor, differentiable with respect to both clouds (the gradient of each
/// minimum goes to its nearest point, as in PyTorch3D).
///
/// Distances are computed as explicit coordinate differences (not `|p|²+|q|²−2p·q`, which
/// loses precision in f32). Memory: the `N × M` distance matrix is built in row blocks of
/// `pred` holding at most 16 Mi coordinate differences (a block of `B` rows costs about
/// `4·B·M` floats, also kept for the backward pass), so the whole matrix is materialised across
/// blocks: `N·M` floats of distances plus `3·N·M` of differences for autodiff, i.e. about
/// 1.6 GB in f32 for 10k × 10k points. That is fine on the CPU up to ~10k × 10k; beyond, sample
/// fewer points.
///
/// Both clouds must be non-empty (an empty cloud has no nearest point; the result would be
/// NaN or a panic inside burn).
///
/// # Shapes
///
/// - `pred`: `[N, 3]`
/// - `target`: `[M, 3]`
/// - output: `[1]`
pub fn chamfer(pred: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
    let [n, _] = pred.dims();
    let [m, _] = target.dims();
    let block = (CHUNK_ELEMENTS / (3 * m.max(1))).clamp(1, n.max(1));
    let target_b: Tensor<3> = target.unsqueeze_dim(0); // [1, M, 3]
    let mut row_min = Vec::new();
    let mut col_min = Vec::new();
    let mut start = 0;
    while start < n {
        let end = (start + block).min(n);
        let p: Tensor<3> = pred.clone().slice(s![start..end, ..]).unsqueeze_dim(1); // [B, 1, 3]
        let d: Tensor<2> = (p - target_b.clone())
            .powi_scalar(2)
            .sum_dim(2)
            .reshape([end - start, m]); // [B, M]
        row_min.push(d.clone().min_dim(1)); // [B, 1]
        col_min.push(d.min_dim(0)); // [1, M]
        start = end;
    }
    let pred_to_target = Tensor::cat(row_min, 0).mean();
    let target_to_pred = Tensor::cat(col_min, 0).min_dim(0).mean();
    pred_to_target + target_to_pred
}

/// Mean of [`chamfer`] over classes, every class weighted equally (parts and walls alike):
///
/// `(1/K) Σ_k chamfer(pred_k, target_k)`
///
/// over the `(pred_k, target_k)` pairs given (one per supervised class; see
/// [`supervised_classes`]). Pairs where either cloud is empty (a class with no area on one
/// side) are skipped and do not count in `K`. Returns `None` when no pair is left.
///
/// # Shapes
///
/// - each pair: `[N_k, 3]` and `[M_k, 3]`
/// - output: `[1]`
pub fn per_class_chamfer(pairs: &[(Tensor<2>, Tensor<2>)]) -> Option<Tensor<1>> {
    let mut sum: Option<Tensor<1>> = None;
    let mut count = 0usize;
    for (pred, target) in pairs {
        if pred.dims()[0] == 0 || target.dims()[0] == 0 {
            continue;
        }
        let c = chamfer(pred.clone(), target.clone());
        sum = Some(match sum {
            Some(s) => s + c,
            None => c,
        });
        count += 1;
    }
    sum.map(|s| s.div_scalar(count as f64))
}

/// Ids of the classes the Chamfer loss supervises: every part and every wall whose
/// `supervised` flag is set, in id order.
pub fn supervised_classes(classes: &ClassTable) -> Vec<u32> {
    classes
        .classes
        .iter()
        .enumerate()
        .filter(|(_, c)| c.supervised)
        .map(|(i, _)| i as u32)
        .collect()
}

/// Fixed surface samples on a mesh topology (a face and three barycentric weights per point),
/// turned into points of a *deformed* mesh differentiably:
///
/// `point_i = Σ_k w_ik · verts[face_i[k]]`, `k = 0, 1, 2`
///
/// with `verts.select` so gradients flow to the vertex positions. The faces and weights come
/// from [`LabeledMesh::sample_points`] on the template (same topology as the prediction), as
/// PyTorch3D's `sample_points_from_meshes` would draw them; resample them (new seed) as often
/// as wanted.
#[derive(Clone, Debug)]
pub struct SurfaceSampler {
    /// Corner vertex ids, `[3P]` (point-major).
    corners: Tensor<1, Int>,
    /// Barycentric weights `[P, 3]`, kept on the host so [`Self::points`] can create them in
    /// the dtype of the vertices.
    weights: TensorData,
    count: usize,
}

impl SurfaceSampler {
    /// Samples of `samples` (faces index `triangles`), on `device`.
    pub fn new(triangles: &[[u32; 3]], samples: &SurfaceSamples, device: &Device) -> Self {
        let count = samples.faces.len();
        let corners: Vec<i64> = samples
            .faces
            .iter()
            .flat_map(|&f| triangles[f as usize].map(i64::from))
            .collect();
        let weights: Vec<f32> = samples.barycentric.iter().flatten().copied().collect();
        Self {
            corners: Tensor::from_data(TensorData::new(corners, [3 * count]), device),
            weights: TensorData::new(weights, [count, 3]),
            count,
        }
    }

    /// `count` area-uniform samples over `faces` of `mesh` (see [`LabeledMesh::sample_points`]).
    pub fn from_mesh(
        mesh: &LabeledMesh,
        faces: &[u32],
        count: usize,
        seed: u64,
        device: &Device,
    ) -> Self {
        Self::new(
            &mesh.triangles,
            &mesh.sample_points(faces, count, seed),
            device,
        )
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether there are no points (the faces had no area).
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The sample points on the mesh with vertex positions `verts`.
    ///
    /// # Shapes
    ///
    /// - `verts`: `[V, 3]`
    /// - output: `[P, 3]`, `P` = [`Self::len`]
    pub fn points(&self, verts: &Tensor<2>) -> Tensor<2> {
        let device = verts.device();
        let w: Tensor<3> =
            Tensor::<2>::from_data(self.weights.clone(), (&device, verts.dtype())).unsqueeze_dim(2);
        let corners: Tensor<3> = verts
            .clone()
            .select(0, self.corners.clone())
            .reshape([self.count, 3, 3]);
        (corners * w).sum_dim(1).reshape([self.count, 3])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::two_tets;

    #[test]
    fn sampler_reproduces_the_sampled_points_on_the_template() {
        let device = Device::flex();
        let mesh = two_tets();
        let faces: Vec<u32> = (0..mesh.num_faces() as u32).collect();
        let samples = mesh.sample_points(&faces, 64, 7);
        let sampler = SurfaceSampler::new(&mesh.triangles, &samples, &device);
        let flat: Vec<f32> = mesh.positions.iter().flat_map(|p| p.to_array()).collect();
        let verts =
            Tensor::<2>::from_data(TensorData::new(flat, [mesh.num_vertices(), 3]), &device);
        let got: Vec<f32> = sampler.points(&verts).into_data().iter::<f32>().collect();
        for (g, want) in got.chunks(3).zip(&samples.points) {
            assert!((glam::Vec3::new(g[0], g[1], g[2]) - *want).length() < 1e-5);
        }
        // A cloud against itself.
        let pts = sampler.points(&verts);
        let d: f64 = chamfer(pts.clone(), pts)
            .into_data()
            .iter::<f64>()
            .next()
            .unwrap();
        assert!(d.abs() < 1e-12);
    }
}
