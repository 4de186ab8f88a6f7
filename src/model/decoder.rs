//! Mesh stream: deformation stages chained with label-keeping uniform subdivision.
//!
//! The mesh decoder of Voxel2Mesh (Wickramasinghe, Lucchi, Fua, "Voxel2Mesh: 3D Mesh Model
//! Generation from Volumetric Data", MICCAI 2020): features of the voxel decoder sampled at
//! the vertices, graph convolutions predicting displacements, subdivision between stages. As
//! in PrIntMesh it deforms one multi-part template whose parts share their walls, so a
//! wall's vertices move once for both parts and no gap can open between them.
//!
//! A stage samples the U-Net decoder features at the current vertices (trilinear, see
//! `sample`), concatenates the vertex coordinates, runs graph convolutions (hidden width 32 by
//! default, LeakyReLU between them) and returns a per-vertex displacement. Between stages
//! every triangle is split into four (`LabeledMesh::subdivide`): old vertices keep their
//! indices and edge `e`'s midpoint gets index `V + e`, computed from the CURRENT (deformed)
//! positions with two `select`s. All topology (neighbour tables, edge endpoints, vertex
//! counts) is precomputed on the CPU from the template, so shapes are static per stage.
//!
//! Optionally a stage uses Voxel2Mesh's learned neighbourhood sampling: a linear layer reads
//! the features at each vertex and predicts `K` offsets; the features at the `K` offset points
//! are averaged and appended to the vertex's own, so the stage sees where to look.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::tensor::activation::leaky_relu;
use burn::tensor::{Device, Int, Tensor, TensorData};

use super::graph_conv::{GraphConv, GraphConvConfig, Neighbourhood, gather_vertices};
use super::sample::FlatVolume;
use crate::mesh::LabeledMesh;
use crate::mesh::topology::Topology;

/// The static topology of one stage.
#[derive(Clone, Debug)]
pub struct StageTopology {
    /// The template subdivided to this stage (positions are the CPU subdivision of the
    /// template; triangles and labels are what losses and export use).
    pub mesh: LabeledMesh,
    /// The mesh's neighbour table, for the stage's graph convolutions.
    pub neighbourhood: Neighbourhood,
    /// First endpoints `[E]` of the edges: the midpoints that the NEXT stage appends, in
    /// `Topology` edge order (the same order `LabeledMesh::subdivide` numbers them).
    pub edge_a: Tensor<1, Int>,
    /// Second endpoints `[E]`, same order.
    pub edge_b: Tensor<1, Int>,
}

impl StageTopology {
    /// Vertices `V` of this stage's mesh.
    pub fn num_vertices(&self) -> usize {
        self.mesh.num_vertices()
    }

    /// Subdivides this stage's (deformed) positions into the next stage's: the old vertices,
    /// then every edge's midpoint.
    ///
    /// # Shapes
    ///
    /// - `vertices`: `[B, V, 3]`
    /// - output: `[B, V + E, 3]`
    pub fn subdivide_positions(&self, vertices: Tensor<3>) -> Tensor<3> {
        let a = gather_vertices(vertices.clone(), self.edge_a.clone());
        let b = gather_vertices(vertices.clone(), self.edge_b.clone());
        Tensor::cat(vec![vertices, (a + b).mul_scalar(0.5)], 1)
    }
}

/// Topology of every stage: stage `s` is the template subdivided `s` times.
#[derive(Clone, Debug)]
pub struct DecoderTopology {
    /// One per decoder stage, coarse to fine.
    pub stages: Vec<StageTopology>,
}

impl DecoderTopology {
    /// Subdivides `template` `num_stages - 1` times and tabulates every stage's neighbours
    /// and edges on `device`.
    ///
    /// # Errors
    ///
    /// The last stage's faces (`template` faces × 4^(num_stages - 1)) over
    /// [`crate::limits::MAX_TEMPLATE_FACES`], refused before anything is subdivided
    /// ([`crate::limits::check_decoder_faces`]).
    pub fn new(
        template: &LabeledMesh,
        num_stages: usize,
        device: &Device,
    ) -> Result<Self, crate::limits::LimitExceeded> {
        crate::limits::check_decoder_faces(template.num_faces() as u64, num_stages as u64)?;
        let mut stages = Vec::with_capacity(num_stages);
        let mut mesh = template.clone();
        for s in 0..num_stages {
            let topo = Topology::new(mesh.num_vertices(), &mesh.triangles);
            let ends = |k: usize| {
                let v: Vec<i64> = topo.edges.iter().map(|e| e[k] as i64).collect();
                let n = v.len();
                Tensor::<1, Int>::from_data(TensorData::new(v, [n]), device)
            };
            let next = (s + 1 < num_stages).then(|| mesh.subdivide());
            stages.push(StageTopology {
                neighbourhood: Neighbourhood::from_topology(&topo, device),
                edge_a: ends(0),
                edge_b: ends(1),
                mesh,
            });
            match next {
                Some(m) => mesh = m,
                None => break,
            }
        }
        Ok(Self { stages })
    }

    /// The template's positions: the decoder's starting vertices before alignment.
    ///
    /// # Shapes
    ///
    /// - output: `[1, V_0, 3]`
    pub fn initial_vertices(&self, device: &Device) -> Tensor<3> {
        let mesh = &self.stages[0].mesh;
        let flat: Vec<f32> = mesh.positions.iter().flat_map(|p| p.to_array()).collect();
        Tensor::from_data(TensorData::new(flat, [1, mesh.num_vertices(), 3]), device)
    }
}

/// Configuration of a [`DeformStage`].
#[derive(Config, Debug)]
pub struct DeformStageConfig {
    /// Channels of every feature map sampled (summed over the maps).
    pub feature_channels: usize,
    /// Width of the hidden graph convolutions. Default: 32.
    #[config(default = 32)]
    pub hidden: usize,
    /// Graph convolutions in the stage (>= 2): in → hidden → … → hidden → 3. Default: 3.
    #[config(default = 3)]
    pub graph_convs: usize,
    /// Points of the learned neighbourhood sampling. Default: 0 (sample at the vertex only).
    #[config(default = 0)]
    pub neighbourhood_points: usize,
}

/// One deformation stage.
#[derive(Module, Debug)]
pub struct DeformStage {
    /// The graph convolutions, input first; the last outputs the displacement.
    pub convs: Vec<GraphConv>,
    /// Offsets of the learned neighbourhood sampling: features + position → `3 K`.
    pub neighbourhood: Option<Linear>,
}

impl DeformStageConfig {
    /// A freshly initialised stage; the offsets of the neighbourhood sampling start within
    /// ±0.01.
    pub fn init(&self, device: &Device) -> DeformStage {
        let n = self.graph_convs.max(2);
        let convs = (0..n)
            .map(|i| {
                let sampled = if self.neighbourhood_points > 0 { 2 } else { 1 };
                let input = if i == 0 {
                    sampled * self.feature_channels + 3
                } else {
                    self.hidden
                };
                let output = if i + 1 == n { 3 } else { self.hidden };
                GraphConvConfig::new(input, output).init(device)
            })
            .collect();
        // Small random offsets: identical initial offsets would get identical gradients
        // and never separate.
        let neighbourhood = (self.neighbourhood_points > 0).then(|| {
            LinearConfig::new(self.feature_channels + 3, 3 * self.neighbourhood_points)
                .with_initializer(Initializer::Uniform {
                    min: -0.01,
                    max: 0.01,
                })
                .init(device)
        });
        DeformStage {
            convs,
            neighbourhood,
        }
    }
}

impl DeformStage {
    /// Per-vertex displacement of `vertices`, sampling every map in `features` (channels
    /// summing to `feature_channels`; see [`FlatVolume::new`]).
    ///
    /// # Shapes
    ///
    /// - `features[k]`: a flattened `[B, C_k, D_k, H_k, W_k]` map
    /// - `vertices`: `[B, V, 3]`, normalised coordinates
    /// - output: `[B, V, 3]`
    pub fn forward(
        &self,
        features: &[FlatVolume],
        vertices: Tensor<3>,
        neighbourhood: &Neighbourhood,
    ) -> Tensor<3> {
        let sample = |points: &Tensor<3>| -> Tensor<3> {
            let maps: Vec<Tensor<3>> = features.iter().map(|f| f.sample(points.clone())).collect();
            Tensor::cat(maps, 2)
        };
        let own = Tensor::cat(vec![sample(&vertices), vertices.clone()], 2);
        let mut x = match &self.neighbourhood {
            None => own,
            Some(offsets) => {
                let [b, n, _] = vertices.dims();
                let k = offsets.weight.dims()[1] / 3;
                let around = vertices
                    .unsqueeze_dim::<4>(2)
                    .expand([b, n, k, 3])
                    .reshape([b, n * k, 3])
                    + offsets.forward(own.clone()).reshape([b, n * k, 3]);
                let feats = sample(&around);
                let c = feats.dims()[2];
                let mean = feats.reshape([b, n, k, c]).mean_dim(2).reshape([b, n, c]);
                Tensor::cat(vec![own, mean], 2)
            }
        };
        let last = self.convs.len() - 1;
        for (i, conv) in self.convs.iter().enumerate() {
            x = conv.forward(x, neighbourhood);
            if i < last {
                x = leaky_relu(x, 0.01);
            }
        }
        x
    }
}

/// Configuration of a [`MeshDecoder`].
#[derive(Config, Debug)]
pub struct MeshDecoderConfig {
    /// Channels of the U-Net features the stages sample, summed over the levels
    /// ([`UNet3dConfig::feature_channels`](super::UNet3dConfig::feature_channels)).
    pub feature_channels: usize,
    /// Deformation stages; stage s works on the template subdivided s times. Default: 3.
    #[config(default = 3)]
    pub stages: usize,
    /// Width of every stage's hidden graph convolutions. Default: 32.
    #[config(default = 32)]
    pub hidden: usize,
    /// Graph convolutions per stage (>= 2). Default: 3.
    #[config(default = 3)]
    pub graph_convs: usize,
    /// Learned neighbourhood sampling points per vertex. Default: 0 (off).
    #[config(default = 0)]
    pub neighbourhood_points: usize,
}

impl MeshDecoderConfig {
    /// A freshly initialised decoder: `stages` stages of the same configuration.
    pub fn init(&self, device: &Device) -> MeshDecoder {
        let stage = DeformStageConfig::new(self.feature_channels)
            .with_hidden(self.hidden)
            .with_graph_convs(self.graph_convs)
            .with_neighbourhood_points(self.neighbourhood_points);
        MeshDecoder {
            stages: (0..self.stages).map(|_| stage.init(device)).collect(),
        }
    }
}

/// The mesh decoder: deformation stages, each on the template subdivided once more.
#[derive(Module, Debug)]
pub struct MeshDecoder {
    /// The stages, coarse to fine.
    pub stages: Vec<DeformStage>,
}

/// Vertices and displacements after every stage.
#[derive(Clone, Debug)]
pub struct DecoderOutput {
    /// Deformed vertices `[B, V_s, 3]` per stage.
    pub vertices: Vec<Tensor<3>>,
    /// Displacements `[B, V_s, 3]` per stage.
    pub displacements: Vec<Tensor<3>>,
}

impl MeshDecoder {
    /// Deforms `vertices` (template vertices, already aligned, in normalised coordinates)
    /// through every stage; `topology` must have at least as many stages.
    ///
    /// # Shapes
    ///
    /// - `features[k]`: `[B, C_k, D_k, H_k, W_k]` (the U-Net's `features`)
    /// - `vertices`: `[B, V_0, 3]`
    /// - output: `vertices[s]` and `displacements[s]` `[B, V_s, 3]`, `V_s` the vertices of
    ///   `topology.stages[s]`
    pub fn forward(
        &self,
        features: &[Tensor<5>],
        vertices: Tensor<3>,
        topology: &DecoderTopology,
    ) -> DecoderOutput {
        assert!(
            topology.stages.len() >= self.stages.len(),
            "topology has {} stages, decoder {}",
            topology.stages.len(),
            self.stages.len()
        );
        let mut out = DecoderOutput {
            vertices: Vec::with_capacity(self.stages.len()),
            displacements: Vec::with_capacity(self.stages.len()),
        };
        let flat: Vec<FlatVolume> = features.iter().cloned().map(FlatVolume::new).collect();
        let mut v = vertices;
        for (s, stage) in self.stages.iter().enumerate() {
            let topo = &topology.stages[s];
            if s > 0 {
                v = topology.stages[s - 1].subdivide_positions(v);
            }
            let dv = stage.forward(&flat, v.clone(), &topo.neighbourhood);
            v = v + dv.clone();
            out.vertices.push(v.clone());
            out.displacements.push(dv);
        }
        out
    }
}
