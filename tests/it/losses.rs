//! The losses of `printmesh::loss` against the independent numpy reference
//! (tests/reference/losses.py → losses.json), and their autodiff gradients against central
//! finite differences (f64 on the flex backend).

use burn::tensor::activation::softmax;
use burn::tensor::{DType, Device, Int, Tensor, TensorData};
use printmesh::loss::{
    self, LossWeights, MeshIndex, StageLosses, SurfaceSampler, VoxelLosses, chamfer, cross_entropy,
    cross_entropy_flat, edge_length, edge_uniformity, laplacian, normal_consistency,
    one_hot_channels, per_class_chamfer, soft_dice, soft_dice_flat,
};
use printmesh::mesh::sampling::SurfaceSamples;
use printmesh::mesh::topology::Topology;
use serde_json::Value;

const REFERENCE: &str = include_str!("../reference/losses.json");

fn reference() -> Value {
    serde_json::from_str(REFERENCE).expect("losses.json parses")
}

fn flat_f64(v: &Value) -> (Vec<f64>, Vec<usize>) {
    fn walk(v: &Value, out: &mut Vec<f64>, shape: &mut Vec<usize>, depth: usize) {
        match v {
            Value::Array(items) => {
                if shape.len() == depth {
                    shape.push(items.len());
                }
                for item in items {
                    walk(item, out, shape, depth + 1);
                }
            }
            other => out.push(other.as_f64().expect("number")),
        }
    }
    let (mut out, mut shape) = (Vec::new(), Vec::new());
    walk(v, &mut out, &mut shape, 0);
    (out, shape)
}

fn float<const D: usize>(v: &Value, device: &Device, dtype: DType) -> Tensor<D> {
    let (data, shape) = flat_f64(v);
    Tensor::from_data(TensorData::new(data, shape), (device, dtype))
}

fn int<const D: usize>(v: &Value, device: &Device) -> Tensor<D, Int> {
    let (data, shape) = flat_f64(v);
    let data: Vec<i64> = data.into_iter().map(|x| x as i64).collect();
    Tensor::from_data(TensorData::new(data, shape), device)
}

fn scalar(t: Tensor<1>) -> f64 {
    t.into_data().iter::<f64>().next().expect("one value")
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f64> {
    t.into_data().iter::<f64>().collect()
}

fn assert_close(name: &str, got: f64, want: f64, rel: f64) {
    let err = (got - want).abs();
    assert!(
        err <= rel * want.abs().max(1e-3),
        "{name}: got {got}, want {want} (rel err {:.3e})",
        err / want.abs().max(1e-12)
    );
}

fn triangles(mesh: &Value) -> Vec<[u32; 3]> {
    mesh["faces"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let f = f.as_array().unwrap();
            [0, 1, 2].map(|k| f[k].as_u64().unwrap() as u32)
        })
        .collect()
}

fn mesh_index(mesh: &Value, device: &Device) -> MeshIndex {
    let tris = triangles(mesh);
    let nv = mesh["verts"].as_array().unwrap().len();
    MeshIndex::new(nv, &tris, &Topology::new(nv, &tris), device)
}

type MeshLoss = fn(&Tensor<2>, &MeshIndex) -> Tensor<1>;

const MESH_LOSSES: [(&str, MeshLoss); 4] = [
    ("edge_length", edge_length),
    ("edge_uniformity", edge_uniformity),
    ("normal_consistency", normal_consistency),
    ("laplacian", laplacian),
];

#[test]
fn mesh_regularisers_match_reference() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    for mesh in reference()["meshes"].as_array().unwrap() {
        let name = mesh["name"].as_str().unwrap();
        let index = mesh_index(mesh, &device);
        assert_eq!(
            index.num_edges() as u64,
            mesh["num_edges"].as_u64().unwrap()
        );
        assert_eq!(
            index.num_face_pairs() as u64,
            mesh["num_face_pairs"].as_u64().unwrap(),
            "{name}: face pairs (non-manifold edges give k(k-1)/2)"
        );
        let verts: Tensor<2> = float(&mesh["verts"], &device, DType::F32);
        for (loss_name, f) in MESH_LOSSES {
            let got = scalar(f(&verts, &index));
            let want = mesh[loss_name].as_f64().unwrap();
            assert_close(&format!("{name} {loss_name}"), got, want, 1e-5);
        }
    }
}

#[test]
fn chamfer_matches_reference() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let r = reference();
    for case in r["chamfer"].as_array().unwrap() {
        let got = scalar(chamfer(
            float(&case["pred"], &device, DType::F32),
            float(&case["target"], &device, DType::F32),
        ));
        assert_close("chamfer", got, case["value"].as_f64().unwrap(), 1e-5);
    }
    let pairs: Vec<(Tensor<2>, Tensor<2>)> = r["per_class"]["pairs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                float(&p["pred"], &device, DType::F32),
                float(&p["target"], &device, DType::F32),
            )
        })
        .collect();
    let got = scalar(per_class_chamfer(&pairs).unwrap());
    assert_close(
        "per_class_chamfer",
        got,
        r["per_class"]["value"].as_f64().unwrap(),
        1e-5,
    );
    // An empty class is skipped, not averaged in.
    let mut with_empty = pairs.clone();
    with_empty.push((Tensor::zeros([0, 3], &device), pairs[0].1.clone()));
    let got = scalar(per_class_chamfer(&with_empty).unwrap());
    assert_close(
        "per_class_chamfer (empty skipped)",
        got,
        r["per_class"]["value"].as_f64().unwrap(),
        1e-5,
    );
    assert!(per_class_chamfer(&[]).is_none());
}

#[test]
fn chamfer_blocks_agree_with_one_block() {
    let _rng = crate::common::burn_rng_shared();
    // 3000 x 3000 points: several row blocks of 1864 rows; compare with the two halves' brute force.
    let device = Device::flex();
    let n = 3000;
    let pts = |phase: f64| -> Tensor<2> {
        let v: Vec<f64> = (0..3 * n)
            .map(|i| ((i as f64) * 0.7311 + phase).sin())
            .collect();
        Tensor::from_data(TensorData::new(v, [n, 3]), (&device, DType::F64))
    };
    let (p, q) = (pts(0.0), pts(1.3));
    let got = scalar(chamfer(p.clone(), q.clone()));
    let pv = values(p);
    let qv = values(q);
    let d = |a: &[f64], b: &[f64]| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>();
    let mut ab = 0.0;
    for i in 0..n {
        ab += (0..n)
            .map(|j| d(&pv[3 * i..], &qv[3 * j..]))
            .fold(f64::MAX, f64::min);
    }
    let mut ba = 0.0;
    for j in 0..n {
        ba += (0..n)
            .map(|i| d(&pv[3 * i..], &qv[3 * j..]))
            .fold(f64::MAX, f64::min);
    }
    assert_close("blocked chamfer", got, (ab + ba) / n as f64, 1e-9);
}

#[test]
fn surface_sampler_matches_reference() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let r = reference();
    let s = &r["sampling"];
    let mesh = &r["meshes"][s["mesh"].as_u64().unwrap() as usize];
    let faces: Vec<u32> = s["faces"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_u64().unwrap() as u32)
        .collect();
    let (bary, _) = flat_f64(&s["barycentric"]);
    let samples = SurfaceSamples {
        points: Vec::new(),
        faces,
        barycentric: bary
            .chunks(3)
            .map(|w| [w[0] as f32, w[1] as f32, w[2] as f32])
            .collect(),
    };
    let sampler = SurfaceSampler::new(&triangles(mesh), &samples, &device);
    assert_eq!(sampler.len(), samples.faces.len());
    let got = values(sampler.points(&float(&mesh["verts"], &device, DType::F32)));
    let (want, _) = flat_f64(&s["points"]);
    for (g, w) in got.iter().zip(&want) {
        assert!((g - w).abs() < 1e-5, "sample point {g} vs {w}");
    }
}

#[test]
fn voxel_losses_match_reference() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let r = reference();
    let f = &r["voxel"]["flat"];
    let logits: Tensor<2> = float(&f["logits"], &device, DType::F32);
    let labels: Tensor<1, Int> = int(&f["labels"], &device);
    let [c, _] = logits.dims();
    assert_close(
        "cross_entropy_flat",
        scalar(cross_entropy_flat(logits.clone(), labels.clone())),
        f["cross_entropy"].as_f64().unwrap(),
        1e-5,
    );
    let probs = softmax(logits, 0);
    let onehot: Tensor<2> = labels.one_hot::<2>(c).float().transpose();
    for (bg, key) in [(true, "dice"), (false, "dice_no_background")] {
        let got = scalar(soft_dice_flat(probs.clone(), onehot.clone(), bg));
        assert_close(key, got, f[key].as_f64().unwrap(), 1e-5);
    }

    let b = &r["voxel"]["batch"];
    let logits: Tensor<5> = float(&b["logits"], &device, DType::F32);
    let labels: Tensor<4, Int> = int(&b["labels"], &device);
    let c = logits.dims()[1];
    assert_close(
        "cross_entropy",
        scalar(cross_entropy(logits.clone(), labels.clone())),
        b["cross_entropy"].as_f64().unwrap(),
        1e-5,
    );
    let probs = softmax(logits, 1);
    let onehot = one_hot_channels(labels, c);
    for (bg, key) in [(true, "dice"), (false, "dice_no_background")] {
        let got = scalar(soft_dice(probs.clone(), onehot.clone(), bg));
        assert_close(key, got, b[key].as_f64().unwrap(), 1e-5);
    }
}

#[test]
fn total_combines_as_documented() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let s = |x: f64| Tensor::<1>::from_data([x], &device);
    let stage = |k: f64| StageLosses {
        chamfer: s(1.0 * k),
        edge: s(2.0 * k),
        uniformity: s(3.0 * k),
        normal: s(4.0 * k),
        laplacian: s(5.0 * k),
        junction: s(6.0 * k),
    };
    let voxel = VoxelLosses {
        cross_entropy: s(0.5),
        dice: s(0.25),
    };
    let w = LossWeights {
        chamfer: 1.0,
        edge: 0.5,
        uniformity: 0.25,
        normal: 0.1,
        laplacian: 0.2,
        junction: 0.5,
        cross_entropy: 2.0,
        dice: 4.0,
    };
    // stage(k) = k (1 + 1 + 0.75 + 0.4 + 1 + 3) = 7.15 k; mean over k = 1, 2 -> 10.725;
    // voxel = 1 + 1.
    let got = scalar(w.total(&voxel, &[stage(1.0), stage(2.0)]));
    assert_close("total", got, 2.0 + 10.725, 1e-6);
    assert_close("total, no stage", scalar(w.total(&voxel, &[])), 2.0, 1e-6);
}

#[test]
fn supervised_classes_follow_the_flag() {
    let _rng = crate::common::burn_rng_shared();
    use printmesh::mesh::{ClassInfo, ClassKind, ClassTable};
    let info = |kind, supervised| ClassInfo {
        name: "x".into(),
        colour: [0.0; 3],
        kind,
        supervised,
    };
    let table = ClassTable {
        classes: vec![
            info(ClassKind::Part, true),
            info(ClassKind::Part, true),
            info(ClassKind::Wall { a: 0, b: 1 }, true),
            info(ClassKind::Wall { a: 0, b: 1 }, false),
        ],
    };
    assert_eq!(loss::supervised_classes(&table), vec![0, 1, 2]);
}

// ---- gradients: autodiff vs central finite differences, f64 ----

/// Checks d loss / d x by autodiff against central differences of step `h`.
fn check_gradient<const D: usize>(name: &str, x: &Value, f: &dyn Fn(Tensor<D>) -> Tensor<1>) {
    let device = Device::flex().autodiff();
    let (x0, shape) = flat_f64(x);
    let make = |v: Vec<f64>| {
        Tensor::<D>::from_data(TensorData::new(v, shape.clone()), (&device, DType::F64))
    };
    let xt = make(x0.clone()).require_grad();
    let y = f(xt.clone());
    assert_eq!(y.dtype(), DType::F64, "{name}: computed in f64");
    let grads = y.backward();
    let g = values(xt.grad(&grads).expect("gradient"));
    let h = 1e-6;
    let mut worst = 0.0f64;
    let scale = g.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-8);
    for i in 0..x0.len() {
        let mut plus = x0.clone();
        plus[i] += h;
        let mut minus = x0.clone();
        minus[i] -= h;
        let fd = (scalar(f(make(plus))) - scalar(f(make(minus)))) / (2.0 * h);
        let err = (fd - g[i]).abs() / scale;
        worst = worst.max(err);
        assert!(
            err < 1e-5,
            "{name}: d/dx[{i}] autodiff {} vs finite difference {fd}",
            g[i]
        );
    }
    eprintln!(
        "{name}: {} partials, worst |ad - fd| / max|grad| = {worst:.2e}",
        x0.len()
    );
}

#[test]
fn mesh_regulariser_gradients_match_finite_differences() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex().autodiff();
    for mesh in reference()["meshes"].as_array().unwrap() {
        let name = mesh["name"].as_str().unwrap();
        let index = mesh_index(mesh, &device);
        for (loss_name, f) in MESH_LOSSES {
            check_gradient(
                &format!("{name} {loss_name}"),
                &mesh["verts"],
                &|v: Tensor<2>| f(&v, &index),
            );
        }
    }
}

#[test]
fn chamfer_gradients_match_finite_differences() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex().autodiff();
    let r = reference();
    let case = &r["chamfer"][0];
    let target: Tensor<2> = float(&case["target"], &device, DType::F64);
    check_gradient("chamfer d/dpred", &case["pred"], &|p: Tensor<2>| {
        chamfer(p, target.clone())
    });
    let pred: Tensor<2> = float(&case["pred"], &device, DType::F64);
    check_gradient("chamfer d/dtarget", &case["target"], &|q: Tensor<2>| {
        chamfer(pred.clone(), q)
    });

    // Through the differentiable sampler to the vertices of the mesh with a non-manifold edge.
    let mesh = &r["meshes"][0];
    let tris = triangles(mesh);
    let mut samples = SurfaceSamples {
        points: Vec::new(),
        faces: Vec::new(),
        barycentric: Vec::new(),
    };
    for i in 0..40u32 {
        let u = ((i as f32) * 0.618).fract();
        let w = ((i as f32) * 0.414 + 0.1).fract();
        samples.faces.push(i % tris.len() as u32);
        samples
            .barycentric
            .push([1.0 - u.sqrt(), u.sqrt() * (1.0 - w), u.sqrt() * w]);
    }
    let sampler = SurfaceSampler::new(&tris, &samples, &device);
    let target: Tensor<2> = float(&r["chamfer"][1]["pred"], &device, DType::F64);
    check_gradient(
        "chamfer of sampled surface d/dverts",
        &mesh["verts"],
        &|v: Tensor<2>| chamfer(sampler.points(&v), target.clone()),
    );
}

#[test]
fn voxel_gradients_match_finite_differences() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex().autodiff();
    let r = reference();
    let f = &r["voxel"]["flat"];
    let labels: Tensor<1, Int> = int(&f["labels"], &device);
    check_gradient(
        "cross_entropy_flat d/dlogits",
        &f["logits"],
        &|z: Tensor<2>| cross_entropy_flat(z, labels.clone()),
    );
    let c = flat_f64(&f["logits"]).1[0];
    let onehot: Tensor<2> = labels
        .clone()
        .one_hot::<2>(c)
        .float()
        .cast(DType::F64)
        .transpose();
    for bg in [true, false] {
        check_gradient(
            &format!("soft_dice_flat(bg={bg}) d/dlogits"),
            &f["logits"],
            &|z: Tensor<2>| soft_dice_flat(softmax(z, 0), onehot.clone(), bg),
        );
    }
    let b = &r["voxel"]["batch"];
    let labels: Tensor<4, Int> = int(&b["labels"], &device);
    check_gradient("cross_entropy d/dlogits", &b["logits"], &|z: Tensor<5>| {
        cross_entropy(z, labels.clone())
    });
    let c = flat_f64(&b["logits"]).1[1];
    let onehot = one_hot_channels(labels.clone(), c).cast(DType::F64);
    check_gradient("soft_dice d/dlogits", &b["logits"], &|z: Tensor<5>| {
        soft_dice(softmax(z, 1), onehot.clone(), true)
    });
}
