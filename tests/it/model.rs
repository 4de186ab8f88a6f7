//! Network modules: trilinear sampling against a CPU reference, graph convolution against a
//! hand computation, U-Net and decoder shapes on the heart template, one autodiff backward.
//! Timings are printed (run with `--nocapture`), never asserted.

use std::time::Instant;

use burn::module::Param;
use burn::tensor::{Device, Tensor, TensorData};
use printmesh::mesh::topology::Topology;
use printmesh::model::{
    DecoderTopology, GraphConvConfig, MeshDecoderConfig, Neighbourhood, UNet3dConfig,
    trilinear_sample,
};
use printmesh::template::{Organ, Template};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn values(t: Tensor<3>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

fn tensor<const D: usize>(v: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

/// Independent reference: grid_sample(align_corners=True, padding_mode="border") in f64,
/// volume [B, C, D, H, W] row-major, point (x, y, z) ↔ (W, H, D).
fn reference_sample(vol: &[f32], dims: [usize; 5], p: [f64; 3], batch: usize) -> Vec<f64> {
    let [_, c, d, h, w] = dims;
    let sizes = [w, h, d];
    let mut lo = [0usize; 3];
    let mut hi = [0usize; 3];
    let mut t = [0f64; 3];
    for a in 0..3 {
        let n = sizes[a];
        let g = ((p[a] + 1.0) * 0.5 * (n - 1) as f64).clamp(0.0, (n - 1) as f64);
        let f = g.floor() as usize;
        lo[a] = f.min(n - 1);
        hi[a] = (f + 1).min(n - 1);
        t[a] = g - f as f64;
    }
    let at = |ch: usize, z: usize, y: usize, x: usize| {
        vol[(((batch * c + ch) * d + z) * h + y) * w + x] as f64
    };
    (0..c)
        .map(|ch| {
            let mut s = 0.0;
            for (zi, wz) in [(lo[2], 1.0 - t[2]), (hi[2], t[2])] {
                for (yi, wy) in [(lo[1], 1.0 - t[1]), (hi[1], t[1])] {
                    for (xi, wx) in [(lo[0], 1.0 - t[0]), (hi[0], t[0])] {
                        s += wz * wy * wx * at(ch, zi, yi, xi);
                    }
                }
            }
            s
        })
        .collect()
}

#[test]
fn trilinear_matches_cpu_reference_on_random_volume() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let dims = [2, 3, 5, 4, 6];
    let [b, c, d, h, w] = dims;
    let vol: Vec<f32> = (0..b * c * d * h * w)
        .map(|_| rng.random_range(-1.0f32..1.0))
        .collect();
    let mut pts: Vec<[f64; 3]> = Vec::new();
    // Random points inside.
    for _ in 0..40 {
        pts.push(std::array::from_fn(|_| rng.random_range(-1.0..1.0)));
    }
    // Corners and faces of the box.
    for k in 0..8 {
        pts.push(std::array::from_fn(|a| {
            if k >> a & 1 == 1 { 1.0 } else { -1.0 }
        }));
    }
    pts.push([1.0, 0.3, -0.2]);
    pts.push([-1.0, -1.0, 0.7]);
    // Exact voxel centres.
    let centre = |i: usize, n: usize| 2.0 * i as f64 / (n - 1) as f64 - 1.0;
    for _ in 0..10 {
        let (x, y, z) = (
            rng.random_range(0..w),
            rng.random_range(0..h),
            rng.random_range(0..d),
        );
        pts.push([centre(x, w), centre(y, h), centre(z, d)]);
    }
    // Outside: clamped to the border.
    pts.push([1.5, -2.0, 0.1]);
    let n = pts.len() / 2;
    let pts = &pts[..2 * n];
    let flat: Vec<f32> = pts.iter().flat_map(|p| p.map(|v| v as f32)).collect();
    let out = values(trilinear_sample(
        tensor(vol.clone(), dims, &device),
        tensor(flat, [b, n, 3], &device),
    ));
    let mut max_err = 0f64;
    for bi in 0..b {
        for i in 0..n {
            let p32 = pts[bi * n + i].map(|v| v as f32 as f64);
            let r = reference_sample(&vol, dims, p32, bi);
            for ch in 0..c {
                let got = out[(bi * n + i) * c + ch] as f64;
                max_err = max_err.max((got - r[ch]).abs());
            }
        }
    }
    println!(
        "trilinear vs CPU reference: max |err| = {max_err:.3e} over {} points",
        2 * n
    );
    assert!(max_err < 1e-5, "max error {max_err}");

    // Voxel centres return the voxel value exactly (to f32 rounding).
    let (x, y, z) = (4usize, 3usize, 1usize);
    let p = [centre(x, w), centre(y, h), centre(z, d)].map(|v| v as f32);
    let one = values(trilinear_sample(
        tensor(vol.clone(), dims, &device).narrow(0, 1, 1),
        tensor(p.to_vec(), [1, 1, 3], &device),
    ));
    for ch in 0..c {
        let want = vol[(((c + ch) * d + z) * h + y) * w + x];
        assert!((one[ch] - want).abs() < 1e-6, "{} vs {want}", one[ch]);
    }
}

#[test]
fn trilinear_reproduces_a_linear_ramp_and_has_point_gradients() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let (d, h, w) = (7usize, 5usize, 9usize);
    // f = 0.5 i_x - 0.25 i_y + 2 i_z + 1 in voxel units, stored [1, 1, D, H, W].
    let f = |x: f64, y: f64, z: f64| 0.5 * x - 0.25 * y + 2.0 * z + 1.0;
    let mut vol = Vec::with_capacity(d * h * w);
    for z in 0..d {
        for y in 0..h {
            for x in 0..w {
                vol.push(f(x as f64, y as f64, z as f64) as f32);
            }
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let n = 64;
    let mut pts: Vec<f32> = (0..n * 3).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    pts[..3].copy_from_slice(&[1.0, 1.0, 1.0]);
    pts[3..6].copy_from_slice(&[-1.0, -1.0, -1.0]);
    let out = values(trilinear_sample(
        tensor(vol.clone(), [1, 1, d, h, w], &device),
        tensor(pts.clone(), [1, n, 3], &device),
    ));
    let grid = |v: f32, n: usize| (v as f64 + 1.0) * 0.5 * (n - 1) as f64;
    let mut max_err = 0f64;
    for i in 0..n {
        let want = f(
            grid(pts[3 * i], w),
            grid(pts[3 * i + 1], h),
            grid(pts[3 * i + 2], d),
        );
        max_err = max_err.max((out[i] as f64 - want).abs());
    }
    println!("linear ramp: max |err| = {max_err:.3e}");
    assert!(max_err < 1e-5, "ramp error {max_err}");

    // d(sample)/d(point) = slope * (n - 1) / 2 per axis, away from the border.
    let ad = device.clone().autodiff();
    let inner: Vec<f32> = pts.iter().map(|v| v * 0.9).collect();
    let p = tensor(inner, [1, n, 3], &ad).require_grad();
    let s = trilinear_sample(tensor(vol, [1, 1, d, h, w], &ad), p.clone());
    let grads = s.sum().backward();
    let g = p.grad(&grads).expect("point gradient");
    let g: Vec<f32> = g.into_data().try_to_vec().unwrap();
    let want = [0.5 * 4.0, -0.25 * 2.0, 2.0 * 3.0];
    for i in 0..n {
        for a in 0..3 {
            assert!(
                (g[3 * i + a] as f64 - want[a]).abs() < 1e-4,
                "{:?}",
                &g[3 * i..3 * i + 3]
            );
        }
    }
}

#[test]
fn graph_conv_matches_hand_computation() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    // Path 0-1-2 plus an isolated vertex 3 (no neighbours: mean term 0).
    let lists = vec![vec![1], vec![0, 2], vec![1], vec![]];
    let nb = Neighbourhood::from_lists(&lists, &device);
    assert_eq!(nb.width, 2);
    // x: [1, 4, 2]
    let x = [[1.0f32, 2.0], [3.0, -1.0], [0.5, 4.0], [-2.0, 1.0]];
    let xt = tensor(x.concat(), [1, 4, 2], &device);
    let mean = values(nb.mean(xt.clone()));
    let want_mean = [[3.0, -1.0], [0.75, 3.0], [3.0, -1.0], [0.0, 0.0]];
    for i in 0..4 {
        for k in 0..2 {
            assert!((mean[i * 2 + k] - want_mean[i][k]).abs() < 1e-6);
        }
    }
    let mut conv = GraphConvConfig::new(2, 3).init(&device);
    // Linear weights are [in, out]: out = x W + b.
    let w0 = [[1.0f32, 0.0, 2.0], [0.0, 1.0, -1.0]];
    let b0 = [0.5f32, -0.5, 0.0];
    let w1 = [[0.0f32, 1.0, 1.0], [1.0, 0.0, 2.0]];
    conv.self_weight.weight = Param::from_tensor(tensor(w0.concat(), [2, 3], &device));
    conv.self_weight.bias = Some(Param::from_tensor(tensor(b0.to_vec(), [3], &device)));
    conv.neighbour_weight.weight = Param::from_tensor(tensor(w1.concat(), [2, 3], &device));
    let out = values(conv.forward(xt, &nb));
    for i in 0..4 {
        for o in 0..3 {
            let mut want = b0[o];
            for k in 0..2 {
                want += x[i][k] * w0[k][o] + want_mean[i][k] * w1[k][o];
            }
            assert!((out[i * 3 + o] - want).abs() < 1e-5, "vertex {i} out {o}");
        }
    }
    // Vertex 1 written out by hand: x W0 + b = (3.5, -1.5, 7.0), mean W1 = (3.0, 0.75, 6.75).
    let v1 = &out[3..6];
    assert!(
        (v1[0] - 6.5).abs() < 1e-5 && (v1[1] + 0.75).abs() < 1e-5 && (v1[2] - 13.75).abs() < 1e-5
    );
}

/// Batches of two: every batch gathers its own rows, and the gradient adds up on the rows
/// gathered (row 2 of batch 1 twice), as `select` along the vertex axis would.
#[test]
fn gather_vertices_keeps_batches_apart_and_sums_gradients() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex().autodiff();
    let x: Vec<f32> = (0..2 * 3 * 2).map(|v| v as f32).collect();
    let xt = tensor(x.clone(), [2, 3, 2], &device).require_grad();
    let index =
        Tensor::<1, burn::tensor::Int>::from_data(TensorData::new(vec![2i64, 0, 2], [3]), &device);
    let out = printmesh::model::gather_vertices(xt.clone(), index);
    assert_eq!(out.dims(), [2, 3, 2]);
    let got: Vec<f32> = out.clone().into_data().try_to_vec().unwrap();
    let mut want = Vec::new();
    for b in 0..2 {
        for &i in &[2usize, 0, 2] {
            want.extend_from_slice(&x[(b * 3 + i) * 2..(b * 3 + i) * 2 + 2]);
        }
    }
    assert_eq!(got, want);
    // d(sum of out · w)/dx: w = the output's own position, so each gathered row adds its weights.
    let w: Vec<f32> = (0..12).map(|v| v as f32 + 1.0).collect();
    let wt = tensor(w.clone(), [2, 3, 2], &device);
    let grads = (out * wt).sum().backward();
    let g: Vec<f32> = xt.grad(&grads).unwrap().into_data().try_to_vec().unwrap();
    let mut want_g = vec![0.0f32; 12];
    for b in 0..2 {
        for (k, &i) in [2usize, 0, 2].iter().enumerate() {
            for c in 0..2 {
                want_g[(b * 3 + i) * 2 + c] += w[(b * 3 + k) * 2 + c];
            }
        }
    }
    assert_eq!(g, want_g);
}

#[test]
fn neighbourhood_from_topology_matches_rows() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let t = Template::preset(Organ::Heart, 0).unwrap();
    let topo = Topology::new(t.mesh.num_vertices(), &t.mesh.triangles);
    let nb = Neighbourhood::from_topology(&topo, &device);
    let v = t.mesh.num_vertices();
    // Mean of the vertex ids equals the mean of each row.
    let ids: Vec<f32> = (0..v).map(|i| i as f32).collect();
    let mean = values(nb.mean(tensor(ids, [1, v, 1], &device)));
    assert_eq!(mean.len(), v);
    for (i, got) in mean.iter().enumerate() {
        let row = topo.vertex_neighbors.row(i);
        let want = row.iter().map(|&j| j as f32).sum::<f32>() / row.len() as f32;
        assert!((got - want).abs() < 1e-3);
    }
}

fn unet_shapes(side: usize, levels: usize) {
    let device = Device::flex();
    let cfg = UNet3dConfig::new(1, 8)
        .with_levels(levels)
        .with_base_channels(8);
    let unet = cfg.init(&device);
    let x: Tensor<5> = Tensor::random(
        [1, 1, side, side, side],
        burn::tensor::Distribution::Normal(0.0, 1.0),
        &device,
    );
    let _ = unet.forward(x.clone()); // warm-up
    let t0 = Instant::now();
    let out = unet.forward(x);
    let logits = out.logits.into_data();
    println!(
        "U-Net forward {side}³ (levels {levels}, base 8) on flex: {:.1} ms",
        t0.elapsed().as_secs_f64() * 1e3
    );
    assert_eq!(logits.shape().as_slice(), &[1, 8, side, side, side]);
    assert_eq!(out.features.len(), levels);
    for (k, (f, c)) in out.features.iter().zip(cfg.feature_channels()).enumerate() {
        let s = side >> (levels - 1 - k);
        assert_eq!(f.dims(), [1, c, s, s, s], "feature level {k}");
    }
}

#[test]
fn unet_forward_shapes_16() {
    let _rng = crate::common::burn_rng_shared();
    unet_shapes(16, 3);
}

#[test]
fn unet_forward_shapes_32() {
    let _rng = crate::common::burn_rng_shared();
    unet_shapes(32, 4);
}

#[test]
fn decoder_vertex_counts_follow_template_subdivision() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let template = Template::preset(Organ::Heart, 0).unwrap();
    let stages = 3;
    let topology = DecoderTopology::new(&template.mesh, stages, &device).unwrap();
    assert_eq!(topology.stages.len(), stages);
    for (s, st) in topology.stages.iter().enumerate() {
        let preset = Template::preset(Organ::Heart, s as u32).unwrap();
        assert_eq!(st.num_vertices(), preset.mesh.num_vertices(), "stage {s}");
        assert_eq!(st.mesh.triangles, preset.mesh.triangles, "stage {s}");
        assert_eq!(st.mesh.face_class, preset.mesh.face_class, "stage {s}");
        assert_eq!(st.neighbourhood.num_vertices, st.num_vertices());
    }
    // Subdividing positions on the device equals the CPU subdivision.
    let v0 = topology.initial_vertices(&device);
    let v1 = values(topology.stages[0].subdivide_positions(v0));
    let cpu = &topology.stages[1].mesh.positions;
    assert_eq!(v1.len(), cpu.len() * 3);
    for (i, p) in cpu.iter().enumerate() {
        for a in 0..3 {
            assert!((v1[3 * i + a] - p[a]).abs() < 1e-6);
        }
    }

    let ucfg = UNet3dConfig::new(1, 8).with_levels(3).with_base_channels(8);
    let unet = ucfg.init(&device);
    let fc: usize = ucfg.feature_channels().iter().sum();
    let decoder = MeshDecoderConfig::new(fc).with_stages(stages).init(&device);
    let x: Tensor<5> = Tensor::random(
        [2, 1, 16, 16, 16],
        burn::tensor::Distribution::Normal(0.0, 1.0),
        &device,
    );
    let feats = unet.forward(x).features;
    let v0 = topology.initial_vertices(&device).repeat_dim(0, 2);
    let t0 = Instant::now();
    let out = decoder.forward(&feats, v0, &topology);
    let last = out.vertices.last().unwrap().clone().into_data();
    println!(
        "mesh decoder forward, {stages} stages ({} → {} vertices), batch 2: {:.1} ms",
        topology.stages[0].num_vertices(),
        topology.stages[stages - 1].num_vertices(),
        t0.elapsed().as_secs_f64() * 1e3
    );
    assert!(last.iter::<f32>().all(f32::is_finite));
    for s in 0..stages {
        let nv = topology.stages[s].num_vertices();
        assert_eq!(out.vertices[s].dims(), [2, nv, 3]);
        assert_eq!(out.displacements[s].dims(), [2, nv, 3]);
    }
}

#[test]
fn backward_through_unet_and_decoder_gives_finite_nonzero_gradients() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex().autodiff();
    let template = Template::preset(Organ::Heart, 0).unwrap();
    let topology = DecoderTopology::new(&template.mesh, 2, &device).unwrap();
    let ucfg = UNet3dConfig::new(1, 4).with_levels(3).with_base_channels(8);
    let unet = ucfg.init(&device);
    let fc: usize = ucfg.feature_channels().iter().sum();
    let decoder = MeshDecoderConfig::new(fc).with_stages(2).init(&device);
    let x: Tensor<5> = Tensor::random(
        [1, 1, 16, 16, 16],
        burn::tensor::Distribution::Normal(0.0, 1.0),
        &device,
    );
    let t0 = Instant::now();
    let out = unet.forward(x);
    let mesh = decoder.forward(&out.features, topology.initial_vertices(&device), &topology);
    let loss = out.logits.powf_scalar(2.0).mean()
        + mesh.vertices[1].clone().powf_scalar(2.0).mean()
        + mesh.displacements[0].clone().powf_scalar(2.0).mean();
    let grads = loss.backward();
    println!(
        "forward + backward, U-Net 16³ + 2-stage decoder, flex autodiff: {:.1} ms",
        t0.elapsed().as_secs_f64() * 1e3
    );
    let check = |name: &str, g: Option<Tensor<5>>| {
        let g: Vec<f32> = g
            .unwrap_or_else(|| panic!("{name}: no gradient"))
            .into_data()
            .try_to_vec()
            .unwrap();
        assert!(
            g.iter().all(|v| v.is_finite()),
            "{name}: non-finite gradient"
        );
        let norm = g.iter().map(|v| v * v).sum::<f32>().sqrt();
        println!("|grad {name}| = {norm:.3e}");
        assert!(norm > 0.0, "{name}: zero gradient");
    };
    check(
        "unet.encoder[0].conv1",
        unet.encoder[0].conv1.weight.val().grad(&grads),
    );
    check("unet.down[1]", unet.down[1].weight.val().grad(&grads));
    check("unet.up[0]", unet.up[0].weight.val().grad(&grads));
    check("unet.head", unet.head.weight.val().grad(&grads));
    let g = decoder.stages[1].convs[0]
        .neighbour_weight
        .weight
        .val()
        .grad(&grads)
        .expect("decoder gradient");
    let g: Vec<f32> = g.into_data().try_to_vec().unwrap();
    assert!(g.iter().all(|v| v.is_finite()) && g.iter().any(|&v| v != 0.0));

    // A loss on the mesh alone reaches the U-Net's first conv through the sampled features.
    let out = unet.forward(Tensor::random(
        [1, 1, 16, 16, 16],
        burn::tensor::Distribution::Normal(0.0, 1.0),
        &device,
    ));
    let mesh = decoder.forward(&out.features, topology.initial_vertices(&device), &topology);
    let grads = mesh.vertices[1].clone().powf_scalar(2.0).mean().backward();
    check(
        "unet.encoder[0].conv1 (mesh loss only)",
        unet.encoder[0].conv1.weight.val().grad(&grads),
    );
    assert!(
        unet.head
            .weight
            .val()
            .grad(&grads)
            .is_none_or(|g| { g.into_data().iter::<f32>().all(|v| v == 0.0) })
    );
}

/// Realistic-size timings (printed only): U-Net 64³ (levels 4, base 16) and a 4-stage decoder
/// up to the level-3 heart template.
#[test]
fn timings_at_64_cubed() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let ucfg = UNet3dConfig::new(1, 8)
        .with_levels(4)
        .with_base_channels(16);
    let unet = ucfg.init(&device);
    let x: Tensor<5> = Tensor::random(
        [1, 1, 64, 64, 64],
        burn::tensor::Distribution::Normal(0.0, 1.0),
        &device,
    );
    let t0 = Instant::now();
    let out = unet.forward(x);
    let _ = out.logits.clone().into_data();
    let t_unet = t0.elapsed().as_secs_f64() * 1e3;
    let template = Template::preset(Organ::Heart, 0).unwrap();
    let topology = DecoderTopology::new(&template.mesh, 4, &device).unwrap();
    let fc: usize = ucfg.feature_channels().iter().sum();
    let decoder = MeshDecoderConfig::new(fc).with_stages(4).init(&device);
    let t1 = Instant::now();
    let mesh = decoder.forward(&out.features, topology.initial_vertices(&device), &topology);
    let _ = mesh.vertices[3].clone().into_data();
    let t_dec = t1.elapsed().as_secs_f64() * 1e3;
    println!(
        "flex, 64³: U-Net (levels 4, base 16) forward {t_unet:.0} ms; 4-stage decoder \
         ({} vertices at the last stage, {fc} feature channels) {t_dec:.0} ms",
        topology.stages[3].num_vertices()
    );
}

/// The same weights on wgpu give the flex results (needs a wgpu adapter, e.g. lavapipe from
/// `mesa-vulkan-drivers`, which tests/run.sh installs, or a GPU).
#[test]
fn wgpu_matches_flex() {
    let _rng = crate::common::burn_rng_shared();
    use burn::module::Module;
    use burn::tensor::DeviceKind;
    let cpu = Device::flex();
    let gpu = Device::wgpu(DeviceKind::DefaultDevice);
    let ucfg = UNet3dConfig::new(1, 4).with_levels(3).with_base_channels(8);
    let unet = ucfg.init(&cpu);
    let fc: usize = ucfg.feature_channels().iter().sum();
    let decoder = MeshDecoderConfig::new(fc).with_stages(2).init(&cpu);
    let template = Template::preset(Organ::Heart, 0).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let x: Vec<f32> = (0..16 * 16 * 16)
        .map(|_| rng.random_range(-1.0f32..1.0))
        .collect();
    let run =
        |device: &Device, unet: &printmesh::model::UNet3d, dec: &printmesh::model::MeshDecoder| {
            let topology = DecoderTopology::new(&template.mesh, 2, device).unwrap();
            let t0 = Instant::now();
            let out = unet.forward(tensor(x.clone(), [1, 1, 16, 16, 16], device));
            let mesh = dec.forward(&out.features, topology.initial_vertices(device), &topology);
            let logits: Vec<f32> = out.logits.into_data().try_to_vec().unwrap();
            let verts = values(mesh.vertices[1].clone());
            (logits, verts, t0.elapsed().as_secs_f64() * 1e3)
        };
    let (l_cpu, v_cpu, t_cpu) = run(&cpu, &unet, &decoder);
    let (l_gpu, v_gpu, t_gpu) = run(
        &gpu,
        &unet.clone().to_device(&gpu),
        &decoder.clone().to_device(&gpu),
    );
    let diff = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0f32, f32::max)
    };
    let (dl, dv) = (diff(&l_cpu, &l_gpu), diff(&v_cpu, &v_gpu));
    println!(
        "wgpu vs flex: max |Δlogits| = {dl:.2e}, max |Δvertices| = {dv:.2e}; \
         forward flex {t_cpu:.0} ms, wgpu (first run, incl. shader compilation) {t_gpu:.0} ms"
    );
    assert!(dl < 1e-3 && dv < 1e-4);
}

/// Learned neighbourhood sampling (Voxel2Mesh): the offsets are parameters that the loss
/// reaches through the trilinear sampling, and a stage without it has no such parameter.
#[test]
fn learned_neighbourhood_sampling_is_trained_through_the_sampling() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex().autodiff();
    let template = Template::preset(Organ::Hippocampus, 0).unwrap();
    let topology = DecoderTopology::new(&template.mesh, 1, &device).unwrap();
    let ucfg = UNet3dConfig::new(1, 3).with_levels(2).with_base_channels(4);
    let unet = ucfg.init(&device);
    let fc: usize = ucfg.feature_channels().iter().sum();
    let plain = MeshDecoderConfig::new(fc).with_stages(1).init(&device);
    assert!(plain.stages[0].neighbourhood.is_none());
    let decoder = MeshDecoderConfig::new(fc)
        .with_stages(1)
        .with_neighbourhood_points(6)
        .init(&device);
    let lns = decoder.stages[0].neighbourhood.as_ref().expect("enabled");
    assert_eq!(lns.weight.dims(), [fc + 3, 18]);
    assert_eq!(
        decoder.stages[0].convs[0].self_weight.weight.dims()[0],
        2 * fc + 3
    );
    let x: Tensor<5> = Tensor::random(
        [1, 1, 8, 8, 8],
        burn::tensor::Distribution::Normal(0.0, 1.0),
        &device,
    );
    let out = unet.forward(x);
    let mesh = decoder.forward(&out.features, topology.initial_vertices(&device), &topology);
    let nv = topology.stages[0].num_vertices();
    assert_eq!(mesh.vertices[0].dims(), [1, nv, 3]);
    let loss = mesh.vertices[0].clone().powf_scalar(2.0).mean();
    let grads = loss.backward();
    let g: Vec<f32> = lns
        .weight
        .val()
        .grad(&grads)
        .expect("a gradient")
        .into_data()
        .try_to_vec()
        .unwrap();
    let norm = g.iter().map(|v| v * v).sum::<f32>().sqrt();
    println!("|grad neighbourhood offsets| = {norm:.3e}");
    assert!(norm.is_finite() && norm > 0.0);
}
