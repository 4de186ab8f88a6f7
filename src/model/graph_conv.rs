//! Voxel2Mesh-style graph convolution on a mesh with a fixed neighbourhood:
//! `out_i = W0 x_i + b + W1 mean_{j ∈ N(i)} x_j` (Wickramasinghe, Lucchi, Fua, "Voxel2Mesh:
//! 3D Mesh Model Generation from Volumetric Data", MICCAI 2020, whose GraphConv multiplies by
//! the row-normalised adjacency; PrIntMesh's decoder is built of the same layers).
//!
//! The neighbourhood is a padded neighbour index table `[N, K]` (K = the largest degree)
//! with a weight table holding `1 / deg(i)` for real neighbours and 0 for padding, so the
//! mean is one `select` + weighted sum with static shapes. A vertex without neighbours gets a
//! zero mean term.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::mesh::topology::{Rows, Topology};

/// The padded neighbour table of one mesh, on a device.
#[derive(Clone, Debug)]
pub struct Neighbourhood {
    /// Vertex count N.
    pub num_vertices: usize,
    /// Padded width K (largest degree, at least 1).
    pub width: usize,
    /// Neighbour indices, row-major `[N * K]`; padding repeats the vertex itself.
    pub index: Tensor<1, Int>,
    /// `1 / deg(i)` for real neighbours, 0 for padding: `[1, N, K, 1]`.
    pub weight: Tensor<4>,
}

impl Neighbourhood {
    /// From neighbour lists (one list per vertex).
    pub fn from_lists(lists: &[Vec<u32>], device: &Device) -> Self {
        let n = lists.len();
        let width = lists.iter().map(Vec::len).max().unwrap_or(0).max(1);
        let mut index = Vec::with_capacity(n * width);
        let mut weight = Vec::with_capacity(n * width);
        for (i, list) in lists.iter().enumerate() {
            let w = if list.is_empty() {
                0.0
            } else {
                1.0 / list.len() as f32
            };
            for k in 0..width {
                match list.get(k) {
                    Some(&j) => {
                        index.push(j as i64);
                        weight.push(w);
                    }
                    None => {
                        index.push(i as i64);
                        weight.push(0.0);
                    }
                }
            }
        }
        Self {
            num_vertices: n,
            width,
            index: Tensor::from_data(TensorData::new(index, [n * width]), device),
            weight: Tensor::from_data(TensorData::new(weight, [1, n, width, 1]), device),
        }
    }

    /// From compressed neighbour rows (`Topology::vertex_neighbors`).
    pub fn from_rows(rows: &Rows, device: &Device) -> Self {
        let lists: Vec<Vec<u32>> = (0..rows.len()).map(|i| rows.row(i).to_vec()).collect();
        Self::from_lists(&lists, device)
    }

    /// From a mesh topology's vertex neighbours.
    pub fn from_topology(topology: &Topology, device: &Device) -> Self {
        Self::from_rows(&topology.vertex_neighbors, device)
    }

    /// Mean of the neighbours' features (0 for a vertex without neighbours).
    ///
    /// # Shapes
    ///
    /// - `x`: `[B, N, F]`, `N` = `num_vertices`
    /// - output: `[B, N, F]`
    pub fn mean(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, n, f] = x.dims();
        assert_eq!(
            n, self.num_vertices,
            "features have {n} vertices, neighbourhood {}",
            self.num_vertices
        );
        let gathered: Tensor<4> =
            gather_vertices(x, self.index.clone()).reshape([b, n, self.width, f]);
        (gathered * self.weight.clone())
            .sum_dim(2)
            .reshape([b, n, f])
    }
}

/// `x.select(1, index)` for vertex features `x: [B, N, F]`, gathered as rows of a `[B·N, F]`
/// matrix: flex's select and its backward (select_add) take a fast row-copy path for 2D
/// tensors and an element-by-element one otherwise, which cost a sixth of a heart training
/// step.
///
/// # Shapes
///
/// - `x`: `[B, N, F]`, `index`: `[M]` with values in `0..N`
/// - output: `[B, M, F]`
pub fn gather_vertices(x: Tensor<3>, index: Tensor<1, Int>) -> Tensor<3> {
    let [b, n, f] = x.dims();
    let m = index.dims()[0];
    let rows = match b {
        1 => index,
        _ => Tensor::cat(
            (0..b)
                .map(|k| index.clone().add_scalar((k * n) as i64))
                .collect(),
            0,
        ),
    };
    x.reshape([b * n, f]).select(0, rows).reshape([b, m, f])
}

/// Configuration of a [`GraphConv`].
#[derive(Config, Debug)]
pub struct GraphConvConfig {
    /// Features per vertex in.
    pub in_features: usize,
    /// Features per vertex out.
    pub out_features: usize,
}

/// `out = W0 x + b + W1 mean_neighbours(x)` (Voxel2Mesh's GraphConv with a row-normalised
/// adjacency).
#[derive(Module, Debug)]
pub struct GraphConv {
    /// Self term, with bias.
    pub self_weight: Linear,
    /// Neighbour-mean term, without bias.
    pub neighbour_weight: Linear,
}

impl GraphConvConfig {
    /// A freshly initialised layer (burn's default `Linear` initialisation).
    pub fn init(&self, device: &Device) -> GraphConv {
        GraphConv {
            self_weight: LinearConfig::new(self.in_features, self.out_features).init(device),
            neighbour_weight: LinearConfig::new(self.in_features, self.out_features)
                .with_bias(false)
                .init(device),
        }
    }
}

impl GraphConv {
    /// `W0 x_i + b + W1 mean_{j ∈ N(i)} x_j` for every vertex `i`.
    ///
    /// # Shapes
    ///
    /// - `x`: `[B, N, in_features]`
    /// - output: `[B, N, out_features]`
    pub fn forward(&self, x: Tensor<3>, neighbourhood: &Neighbourhood) -> Tensor<3> {
        let mean = neighbourhood.mean(x.clone());
        self.self_weight.forward(x) + self.neighbour_weight.forward(mean)
    }
}
