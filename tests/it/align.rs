//! Template alignment: soft class moments against a direct CPU computation, and affine
//! recovery from synthetic probability volumes built from the template's parts moved by a
//! known affine (rotation 20°, anisotropic scale, translation).
//!
//! The synthetic volumes are built independently of the fit: voxel x belongs to part k when
//! its pull-back u = A⁻¹(x − t) lies in part k's sphere and k minimises the power distance
//! |u − c_k|² − r_k² (spherified template walls lie in power planes), else to the background.

use burn::tensor::{Device, Tensor, TensorData};
use glam::{DMat3, DVec3};
use printmesh::model::align::{
    AlignConfig, FitMethod, TemplateMoments, align_from_logits, apply_affine, class_moments,
};
use printmesh::template::{Organ, Sphere, Template};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const GRID: [usize; 3] = [40, 44, 48]; // D, H, W
const LOGIT: f32 = 30.0;

fn coord(i: usize, n: usize) -> f64 {
    2.0 * i as f64 / (n - 1) as f64 - 1.0
}

fn rotation(axis: DVec3, deg: f64) -> DMat3 {
    let k = axis.normalize();
    let (s, c) = deg.to_radians().sin_cos();
    let kx = DMat3::from_cols(
        DVec3::new(0.0, k.z, -k.y),
        DVec3::new(-k.z, 0.0, k.x),
        DVec3::new(k.y, -k.x, 0.0),
    );
    DMat3::IDENTITY + kx * s + kx * kx * (1.0 - c)
}

/// The known transform of every test.
fn true_affine() -> (DMat3, DVec3) {
    let a = rotation(DVec3::new(1.0, 2.0, 3.0), 20.0)
        * DMat3::from_diagonal(DVec3::new(0.68, 0.58, 0.74));
    (a, DVec3::new(0.06, -0.05, 0.04))
}

/// Labels [D, H, W] (0 = background, k + 1 = part k) of the template's parts under (a, t).
/// `skip`: parts left out (as if never predicted).
fn labels(spheres: &[Sphere], a: DMat3, t: DVec3, skip: &[usize]) -> Vec<usize> {
    let [d, h, w] = GRID;
    let inv = a.inverse();
    let mut out = vec![0; d * h * w];
    for z in 0..d {
        for y in 0..h {
            for x in 0..w {
                let p = DVec3::new(coord(x, w), coord(y, h), coord(z, d));
                let u = inv * (p - t);
                let (best, pow) = spheres
                    .iter()
                    .enumerate()
                    .map(|(k, s)| (k, (u - s.centre).length_squared() - s.radius * s.radius))
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .unwrap();
                if pow < 0.0 && !skip.contains(&best) {
                    assert!(
                        x > 0 && y > 0 && z > 0 && x < w - 1 && y < h - 1 && z < d - 1,
                        "part touches the volume border"
                    );
                    out[(z * h + y) * w + x] = best + 1;
                }
            }
        }
    }
    out
}

/// One-hot logits [B, C, D, H, W] from per-batch label volumes.
fn logits(batches: &[Vec<usize>], classes: usize, device: &Device) -> Tensor<5> {
    let [d, h, w] = GRID;
    let n = d * h * w;
    let mut v = vec![0f32; batches.len() * classes * n];
    for (b, lab) in batches.iter().enumerate() {
        for (i, &l) in lab.iter().enumerate() {
            v[(b * classes + l) * n + i] = LOGIT;
        }
    }
    Tensor::from_data(
        TensorData::new(v, [batches.len(), classes, d, h, w]),
        device,
    )
}

fn mat(v: &[f32]) -> DMat3 {
    let r: Vec<f64> = v.iter().map(|&x| x as f64).collect();
    DMat3::from_cols_array(&[r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]]).transpose()
}

fn vals<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

fn max_abs(m: DMat3) -> f64 {
    m.to_cols_array().iter().fold(0.0, |a, b| a.max(b.abs()))
}

fn show(name: &str, m: DMat3) {
    let r = m.transpose().to_cols_array();
    println!(
        "{name}: [{:+.4} {:+.4} {:+.4}; {:+.4} {:+.4} {:+.4}; {:+.4} {:+.4} {:+.4}]",
        r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]
    );
}

/// Fits on a two-element batch (the true transform, and the identity), returns the first
/// element's (A, t) from the tensors and checks the second one as well.
fn recover(organ: Organ, skip: &[usize], config: &AlignConfig) -> (DMat3, DVec3, Template) {
    let device = Device::flex();
    let template = Template::preset(organ, 2).unwrap();
    let spheres = &template.part_spheres;
    let (a, t) = true_affine();
    let shrink = DMat3::from_diagonal(DVec3::splat(0.8));
    let lab = vec![
        labels(spheres, a, t, skip),
        labels(spheres, shrink, DVec3::ZERO, skip),
    ];
    let moments = TemplateMoments::from_template(&template);
    let fit = align_from_logits(logits(&lab, spheres.len() + 1, &device), &moments, config);
    assert_eq!(fit.linear.dims(), [2, 3, 3]);
    assert_eq!(fit.translation.dims(), [2, 3]);
    let lin = vals(fit.linear);
    let tr = vals(fit.translation);
    let a0 = mat(&lin[..9]);
    let t0 = DVec3::new(tr[0] as f64, tr[1] as f64, tr[2] as f64);
    let a1 = mat(&lin[9..]);
    let t1 = DVec3::new(tr[3] as f64, tr[4] as f64, tr[5] as f64);
    println!("{organ:?}: fits {:?}", fit.fits);
    show("true A     ", a);
    show("recovered A", a0);
    println!("true t {t:.4}, recovered t {t0:.4}");
    for f in &fit.fits {
        assert_eq!(f.parts_used, spheres.len() - skip.len());
    }
    if organ != Organ::Hippocampus {
        let e1 = max_abs(a1 - shrink);
        println!("batch 1 (0.8 I): max |ΔA| {e1:.4}, |t| {:.4}", t1.length());
        assert!(e1 < 0.02 && t1.length() < 0.02);
    }
    (a0, t0, template)
}

fn check_full(organ: Organ, skip: &[usize], config: &AlignConfig) {
    let (a, t) = true_affine();
    let (a0, t0, _) = recover(organ, skip, config);
    let ea = max_abs(a0 - a);
    let rel = (a0 - a)
        .to_cols_array()
        .iter()
        .map(|x| x * x)
        .sum::<f64>()
        .sqrt()
        / a.to_cols_array().iter().map(|x| x * x).sum::<f64>().sqrt();
    let et = (t0 - t).length();
    println!("{organ:?}: max |ΔA| {ea:.4}, rel ‖ΔA‖_F {rel:.4}, |Δt| {et:.4}");
    assert!(ea < 0.02 && rel < 0.02 && et < 0.02);
}

#[test]
fn heart_four_coplanar_parts_recovered() {
    let _rng = crate::common::burn_rng_shared();
    check_full(Organ::Heart, &[], &AlignConfig::default());
}

#[test]
fn lungs_five_parts_two_components_recovered() {
    let _rng = crate::common::burn_rng_shared();
    check_full(Organ::Lungs, &[], &AlignConfig::default());
}

#[test]
fn empty_class_is_ignored() {
    let _rng = crate::common::burn_rng_shared();
    // Heart without the right atrium, every part weighted equally (so a wrongly included
    // empty class would pull the fit).
    let config = AlignConfig {
        mass_weighted: false,
        ..AlignConfig::default()
    };
    check_full(Organ::Heart, &[3], &config);
}

#[test]
fn hippocampus_two_parts_recovered_up_to_axial_symmetry() {
    let _rng = crate::common::burn_rng_shared();
    let (a, t) = true_affine();
    let (a0, t0, template) = recover(Organ::Hippocampus, &[], &AlignConfig::default());
    let s = &template.part_spheres;
    // Centres map where the true transform maps them.
    for sp in s {
        let e = (a0 * sp.centre + t0 - (a * sp.centre + t)).length();
        println!("centre {:.3}: error {e:.4}", sp.centre);
        assert!(e < 0.02);
    }
    // Two spheres are symmetric about their axis, so the recovered A may differ from the
    // true one by a rotation about it: M = A_true⁻¹ A must be a rotation fixing the axis.
    let m = a.inverse() * a0;
    let axis = (s[1].centre - s[0].centre).normalize();
    let ortho = max_abs(m.transpose() * m - DMat3::IDENTITY);
    let fixed = (m * axis - axis).length();
    // Rotation about the axis: angle between e ⊥ axis and M e projected off the axis.
    let e = axis.any_orthonormal_vector();
    let me = m * e;
    let me = me - axis * me.dot(axis);
    let spin = axis.cross(e).dot(me).atan2(e.dot(me)).to_degrees();
    println!(
        "hippocampus: |MᵀM − I| {ortho:.4}, |M axis − axis| {fixed:.4}, det M {:.4}, \
         residual rotation about the axis {spin:.2}°, max |ΔA| {:.4}",
        m.determinant(),
        max_abs(a0 - a)
    );
    assert!(ortho < 0.03 && fixed < 0.02 && (m.determinant() - 1.0).abs() < 0.03);
}

#[test]
fn all_background_gives_identity() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let template = Template::preset(Organ::Heart, 1).unwrap();
    let n = GRID.iter().product();
    let lg = logits(&[vec![0; n]], 5, &device);
    let fit = align_from_logits(
        lg,
        &TemplateMoments::from_template(&template),
        &AlignConfig::default(),
    );
    assert_eq!(fit.fits[0].method, FitMethod::Identity);
    assert_eq!(vals(fit.linear), vec![1., 0., 0., 0., 1., 0., 0., 0., 1.]);
    assert_eq!(vals(fit.translation), vec![0., 0., 0.]);
}

#[test]
fn single_voxel_classes_give_finite_transforms() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let template = Template::preset(Organ::Hippocampus, 1).unwrap();
    let moments = TemplateMoments::from_template(&template);
    let [d, h, w] = GRID;
    let n = d * h * w;
    let mut one = vec![0; n];
    one[(20 * h + 10) * w + 30] = 1;
    let mut two = one.clone();
    two[(5 * h + 40) * w + 3] = 2;
    let mut same = vec![0; n];
    same[(7 * h + 7) * w + 7] = 1;
    same[(7 * h + 7) * w + 8] = 2;
    let config = AlignConfig {
        min_mass: 0.5,
        ..AlignConfig::default()
    };
    let fit = align_from_logits(logits(&[one, two, same], 3, &device), &moments, &config);
    println!("single voxels: {:?}", fit.fits);
    let lin = vals(fit.linear);
    let tr = vals(fit.translation);
    assert!(lin.iter().chain(&tr).all(|v| v.is_finite()));
    assert_eq!(
        fit.fits.iter().map(|f| f.parts_used).collect::<Vec<_>>(),
        [1, 2, 2]
    );
    // The single part's centroid lands on its voxel.
    let f = fit.fits[0];
    let target = DVec3::new(coord(30, w), coord(10, h), coord(20, d));
    assert!((f.apply(moments.parts[0].centroid) - target).length() < 1e-3);
    // With the default threshold single voxels are excluded: identity.
    let n = GRID.iter().product();
    let mut tiny = vec![0; n];
    tiny[100] = 1;
    let fit = align_from_logits(
        logits(&[tiny], 3, &device),
        &moments,
        &AlignConfig::default(),
    );
    assert_eq!(fit.fits[0].method, FitMethod::Identity);
}

#[test]
fn moments_match_direct_computation_and_are_differentiable() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex().autodiff();
    let (b, c, d, h, w) = (2, 3, 4, 5, 6);
    let n = d * h * w;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let raw: Vec<f32> = (0..b * c * n)
        .map(|_| rng.random_range(-3.0..3.0))
        .collect();
    let lg: Tensor<5> =
        Tensor::from_data(TensorData::new(raw.clone(), [b, c, d, h, w]), &device).require_grad();
    let m = class_moments(lg.clone());
    let mass = vals(m.mass.clone());
    let mu = vals(m.centroid.clone());
    let cov = vals(m.covariance.clone());
    for bi in 0..b {
        let mut acc = vec![(0f64, DVec3::ZERO, DMat3::ZERO); c];
        for z in 0..d {
            for y in 0..h {
                for x in 0..w {
                    let i = (z * h + y) * w + x;
                    let l: Vec<f64> = (0..c).map(|k| raw[(bi * c + k) * n + i] as f64).collect();
                    let mx = l.iter().cloned().fold(f64::MIN, f64::max);
                    let e: Vec<f64> = l.iter().map(|v| (v - mx).exp()).collect();
                    let s: f64 = e.iter().sum();
                    let p = DVec3::new(coord(x, w), coord(y, h), coord(z, d));
                    for k in 0..c {
                        let q = e[k] / s;
                        acc[k].0 += q;
                        acc[k].1 += p * q;
                        acc[k].2 += DMat3::from_cols(p * p.x, p * p.y, p * p.z) * q;
                    }
                }
            }
        }
        for (k, (m0, m1, m2)) in acc.into_iter().enumerate() {
            let bk = bi * c + k;
            let centroid = m1 / m0;
            let cv = m2 * (1.0 / m0)
                - DMat3::from_cols(
                    centroid * centroid.x,
                    centroid * centroid.y,
                    centroid * centroid.z,
                );
            assert!((mass[bk] as f64 - m0).abs() < 1e-3 * m0);
            for j in 0..3 {
                assert!((mu[bk * 3 + j] as f64 - centroid[j]).abs() < 1e-4);
            }
            assert!(max_abs(mat(&cov[bk * 9..bk * 9 + 9]) - cv) < 1e-4);
        }
    }
    // Gradient of a centroid coordinate w.r.t. the logits.
    let loss = m.centroid.sum() + m.covariance.sum();
    let grads = loss.backward();
    let g = vals(lg.grad(&grads).expect("gradient"));
    assert!(g.iter().all(|v| v.is_finite()));
    assert!(g.iter().map(|v| v * v).sum::<f32>() > 0.0);
}

#[test]
fn apply_affine_matches_manual() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let a = [
        DMat3::from_cols_array(&[0.9, 0.1, -0.2, 0.05, 1.1, 0.3, -0.1, 0.2, 0.8]),
        DMat3::IDENTITY * 0.5,
    ];
    let t = [DVec3::new(0.1, -0.2, 0.3), DVec3::new(-0.4, 0.0, 0.2)];
    let verts = [[0.3, -0.5, 0.7], [1.0, 0.0, -1.0], [0.0, 0.2, 0.1]];
    let lin: Vec<f32> = a
        .iter()
        .flat_map(|m| m.transpose().to_cols_array().map(|v| v as f32))
        .collect();
    let tr: Vec<f32> = t
        .iter()
        .flat_map(|v| v.to_array().map(|x| x as f32))
        .collect();
    let vs: Vec<f32> = (0..2)
        .flat_map(|_| verts.concat())
        .map(|v| v as f32)
        .collect();
    let out = vals(apply_affine(
        Tensor::from_data(TensorData::new(lin, [2, 3, 3]), &device),
        Tensor::from_data(TensorData::new(tr, [2, 3]), &device),
        Tensor::from_data(TensorData::new(vs, [2, 3, 3]), &device),
    ));
    for b in 0..2 {
        for (v, p) in verts.iter().enumerate() {
            let want = a[b] * DVec3::from_array(*p) + t[b];
            for j in 0..3 {
                assert!((out[(b * 3 + v) * 3 + j] as f64 - want[j]).abs() < 1e-5);
            }
        }
    }
}

#[test]
fn template_moments_from_mesh_are_close_to_the_truncated_spheres() {
    let _rng = crate::common::burn_rng_shared();
    // Independent check of the divergence-theorem moments: grid integration of the power
    // cells in the template frame.
    for organ in Organ::ALL {
        let template = Template::preset(organ, 2).unwrap();
        let mesh = TemplateMoments::from_template(&template);
        let s = &template.part_spheres;
        let n = 120;
        let mut acc = vec![(0f64, DVec3::ZERO, DMat3::ZERO); s.len()];
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    let u = DVec3::new(coord(x, n), coord(y, n), coord(z, n)) * 1.1;
                    let (k, pow) = s
                        .iter()
                        .enumerate()
                        .map(|(k, sp)| (k, (u - sp.centre).length_squared() - sp.radius.powi(2)))
                        .min_by(|a, b| a.1.total_cmp(&b.1))
                        .unwrap();
                    if pow < 0.0 {
                        acc[k].0 += 1.0;
                        acc[k].1 += u;
                        acc[k].2 += DMat3::from_cols(u * u.x, u * u.y, u * u.z);
                    }
                }
            }
        }
        for (k, (m0, m1, m2)) in acc.into_iter().enumerate() {
            let c = m1 / m0;
            let cv = m2 * (1.0 / m0) - DMat3::from_cols(c * c.x, c * c.y, c * c.z);
            let p = mesh.parts[k];
            let ec = (p.centroid - c).length();
            let ev = max_abs(p.covariance - cv) / max_abs(cv);
            println!(
                "{organ:?} part {k}: mesh centroid {:.4} vs grid {c:.4} (sphere centre {:.4}), \
                 |Δc| {ec:.4}, rel |ΔΣ| {ev:.4}",
                p.centroid, s[k].centre
            );
            assert!(ec < 0.01 && ev < 0.05);
        }
    }
}
