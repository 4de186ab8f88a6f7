//! Template alignment: an affine transform of the template estimated, every iteration, from
//! the predicted class centroids and (where centroids are too few) second moments.
//!
//! Two halves:
//! - [`class_moments`] / [`probability_moments`]: soft mass, centroid and covariance of every
//!   class over the normalised grid (align_corners = true, x↔W, y↔H, z↔D, as in
//!   [`crate::model::sample`]), as burn tensor ops: batched and differentiable.
//! - [`fit_affine`]: per batch element, an affine `y = A x + t` mapping the template's parts
//!   onto the predicted ones. The fit runs on the CPU in f64 on **detached** moments: no
//!   gradient flows through `A` and `t` (the template is placed, then deformed by the
//!   network; the moments themselves stay differentiable for callers that want them).
//!
//! ## The fit
//!
//! Template side, per part k: solid volume, centroid `c_k` and covariance `S_k`
//! ([`TemplateMoments`]; by default integrated exactly over the template mesh's closed part
//! surfaces, since the centroid of a part — a sphere truncated by its walls — is not its
//! sphere centre, and only centroids map to centroids under an affine). Prediction side:
//! mass `m_k`, centroid `μ_k`, covariance `Σ_k` of class `k + 1` (class 0 is the
//! background). Parts with `m_k < min_mass` (in voxels) are excluded.
//!
//! 1. Union moments, both sides weighted by the predicted proportions `π_k = m_k / Σ m`:
//!    `c_U, S_U` and `μ_U, Σ_U` (per-part covariance plus between-part scatter). Under an exact
//!    affine `Σ_U = A S_U A^T`, so `A = Σ_U^{1/2} Q S_U^{-1/2}` with `Q` a rotation.
//! 2. `Q` by orthogonal Procrustes (Kabsch, det +1) between whitened centroid offsets
//!    `a_k = S_U^{-1/2}(c_k − c_U)` and `b_k = Σ_U^{-1/2}(μ_k − μ_U)`, plus a small prior
//!    `ε Q0` toward the rotation-free `Q0 = polar(Σ_U^{-1/2} S_U^{1/2})`. With centroid offsets
//!    spanning ≥ 2 dimensions (heart, lungs, or any 3 parts) `Q` is exact; with 2 parts
//!    (hippocampus) rotation about the part axis is unobservable from moments (the template
//!    is axially symmetric) and the prior picks the rotation-free member. This is `A_mom`.
//! 3. Ridge least squares over centroids toward `A_mom`:
//!    `A = (Σ w μ̃ c̃^T + ρ A_mom)(Σ w c̃ c̃^T + ρ I)^{-1}`, `ρ = ridge · λ_max(Σ w c̃ c̃^T)`
//!    (default ridge 1%). Along directions the centroids span well (with ≥ 4 non-coplanar
//!    parts, every direction) this is plain least squares; along (near-)degenerate ones (the
//!    heart's 4 coplanar centres, 2-3 parts) it falls back smoothly to the moment fit.
//! 4. Safety: singular values of `A` clamped to `[min_scale, max_scale]`, covariance
//!    eigenvalues floored at the voxel variance `h²/12`; non-finite input or output →
//!    translation only; no part present → identity. `t = μ̄ − A c̄` (same weights as 3).

use burn::tensor::activation::softmax;
use burn::tensor::{ExecutionError, Tensor, TensorData};
use glam::{DMat3, DVec3};

use crate::mesh::geometry::solid_moments;
use crate::template::Template;
use crate::template::spherify::Sphere;

/// Soft moments of every class, `C` classes, batch `B`. Coordinates are normalised.
#[derive(Clone, Debug)]
pub struct ClassMoments {
    /// `[B, C]`: Σ p (in voxels).
    pub mass: Tensor<2>,
    /// `[B, C, 3]`: Σ p x / m (x, y, z).
    pub centroid: Tensor<3>,
    /// `[B, C, 3, 3]`: Σ p (x − μ)(x − μ)^T / m.
    pub covariance: Tensor<4>,
    /// `[D, H, W]` of the grid the moments were taken over.
    pub grid: [usize; 3],
}

fn axis_coord(i: usize, n: usize) -> f32 {
    if n > 1 {
        2.0 * i as f32 / (n - 1) as f32 - 1.0
    } else {
        0.0
    }
}

/// Moments of `softmax(logits, 1)`: the soft class regions the U-Net predicts.
///
/// # Shapes
///
/// - `logits`: `[B, C, D, H, W]`
/// - output: see [`ClassMoments`] (`mass` `[B, C]`, `centroid` `[B, C, 3]`, `covariance`
///   `[B, C, 3, 3]`)
pub fn class_moments(logits: Tensor<5>) -> ClassMoments {
    probability_moments(softmax(logits, 1))
}

/// Moments of class probabilities (any non-negative weights): mass `Σ p`, centroid
/// `Σ p x / m` and covariance `Σ p x xᵀ / m − μ μᵀ` over the voxel centres. Differentiable
/// w.r.t. `probs`. Classes with zero mass get centroid 0 and covariance 0.
///
/// # Shapes
///
/// - `probs`: `[B, C, D, H, W]`
/// - output: `mass` `[B, C]`, `centroid` `[B, C, 3]`, `covariance` `[B, C, 3, 3]`
pub fn probability_moments(probs: Tensor<5>) -> ClassMoments {
    let [b, c, d, h, w] = probs.dims();
    let n = d * h * w;
    let device = probs.device();
    let dtype = probs.dtype();
    // Per voxel (row-major z, y, x): x, y, z, built on the device from the three axes.
    let axis = |len: usize, shape: [usize; 3]| -> Tensor<2> {
        let v: Vec<f32> = (0..len).map(|i| axis_coord(i, len)).collect();
        let t: Tensor<1> = Tensor::from_data(TensorData::new(v, [len]), (&device, dtype));
        t.reshape(shape).expand([d, h, w]).reshape([n, 1])
    };
    let xyz = [axis(w, [1, 1, w]), axis(h, [1, h, 1]), axis(d, [d, 1, 1])];
    let mut products = Vec::with_capacity(9);
    for i in 0..3 {
        for j in 0..3 {
            products.push(xyz[i].clone() * xyz[j].clone());
        }
    }
    let first: Tensor<2> = Tensor::cat(xyz.to_vec(), 1); // [N, 3]
    let second: Tensor<2> = Tensor::cat(products, 1); // [N, 9]
    let p: Tensor<2> = probs.reshape([b * c, n]);
    let mass: Tensor<2> = p.clone().sum_dim(1); // [BC, 1]
    let safe = mass.clone().clamp_min(1e-12);
    let mu = p.clone().matmul(first) / safe.clone(); // [BC, 3]
    let exx = p.matmul(second) / safe; // [BC, 9]
    let outer: Tensor<3> = mu
        .clone()
        .reshape([b * c, 3, 1])
        .matmul(mu.clone().reshape([b * c, 1, 3]));
    let cov: Tensor<3> = exx.reshape([b * c, 3, 3]) - outer;
    ClassMoments {
        mass: mass.reshape([b, c]),
        centroid: mu.reshape([b, c, 3]),
        covariance: cov.reshape([b, c, 3, 3]),
        grid: [d, h, w],
    }
}

/// Moments of one template part (template frame).
pub use crate::mesh::geometry::SolidMoments as PartMoments;

/// Per-part moments of a template, indexed by part id (class `k + 1` of the logits).
#[derive(Clone, Debug, PartialEq)]
pub struct TemplateMoments {
    /// Volume, centroid and covariance of each part, in part order.
    pub parts: Vec<PartMoments>,
}

impl TemplateMoments {
    /// Exact solid moments of every part's closed surface in the template mesh (divergence
    /// theorem over outward triangles). Falls back to the part's sphere for a part whose
    /// surface encloses no volume.
    pub fn from_template(template: &Template) -> Self {
        let mesh = &template.mesh;
        let parts = template
            .part_spheres
            .iter()
            .enumerate()
            .map(|(k, sphere)| {
                solid_moments(&mesh.positions, &mesh.closed_surface_triangles(k as u32))
                    .unwrap_or_else(|| ball(*sphere))
            })
            .collect();
        Self { parts }
    }

    /// Full balls: centroid = sphere centre, covariance = r²/5 I (ignores the walls'
    /// truncation; a coarser alternative to [`Self::from_template`]).
    pub fn from_spheres(spheres: &[Sphere]) -> Self {
        Self {
            parts: spheres.iter().map(|&s| ball(s)).collect(),
        }
    }
}

fn ball(s: Sphere) -> PartMoments {
    PartMoments {
        volume: 4.0 / 3.0 * std::f64::consts::PI * s.radius.powi(3),
        centroid: s.centre,
        covariance: DMat3::from_diagonal(DVec3::splat(s.radius * s.radius / 5.0)),
    }
}

fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// Fit settings. Defaults: `min_mass` 8 voxels, mass-weighted, ridge 0.01, rotation prior
/// 1e-3, scales in `[0.05, 20]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AlignConfig {
    /// A class with less predicted mass (in voxels) is excluded from the fit.
    pub min_mass: f64,
    /// Weight the centroid least squares by predicted mass (else every part counts once).
    pub mass_weighted: bool,
    /// Ridge toward the moment fit, relative to the largest eigenvalue of the template
    /// centroid scatter.
    pub ridge: f64,
    /// Weight of the rotation-free prior in the Procrustes step (whitened units, O(1) data).
    pub rotation_prior: f64,
    /// Smallest singular value of the linear part: a nearly empty prediction cannot
    /// collapse the template.
    pub min_scale: f64,
    /// Largest singular value of the linear part.
    pub max_scale: f64,
}

impl Default for AlignConfig {
    fn default() -> Self {
        Self {
            min_mass: 8.0,
            mass_weighted: true,
            ridge: 0.01,
            rotation_prior: 1e-3,
            min_scale: 0.05,
            max_scale: 20.0,
        }
    }
}

/// How one batch element's transform was obtained.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FitMethod {
    /// No part present: identity.
    Identity,
    /// Non-finite moments or fit: translation between union centroids only.
    Translation,
    /// Centroid least squares, every direction well determined.
    LeastSquares,
    /// Centroid least squares completed by second moments along degenerate directions.
    Moments,
}

/// One batch element's fit, in f64.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AffineFit {
    /// `A` of `y = A x + t`.
    pub linear: DMat3,
    /// `t` of `y = A x + t`.
    pub translation: DVec3,
    /// Which path of the fit gave the transform.
    pub method: FitMethod,
    /// Parts with enough predicted mass to take part.
    pub parts_used: usize,
}

impl AffineFit {
    /// The fit when no part was found: the template stays where it is.
    pub fn identity() -> Self {
        Self {
            linear: DMat3::IDENTITY,
            translation: DVec3::ZERO,
            method: FitMethod::Identity,
            parts_used: 0,
        }
    }

    /// `A p + t`.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.linear * p + self.translation
    }
}

/// The batch's transforms as tensors (detached), plus the per-element CPU fits.
#[derive(Clone, Debug)]
pub struct Affine {
    /// `[B, 3, 3]`, row i = output coordinate i: `y_i = Σ_j A_ij x_j + t_i`.
    pub linear: Tensor<3>,
    /// `[B, 3]`.
    pub translation: Tensor<2>,
    /// The CPU fit of every batch element, in f64.
    pub fits: Vec<AffineFit>,
}

/// Class moments read back to the host in f64: what the fit works on.
#[derive(Clone, Debug)]
pub struct HostMoments {
    /// Batch size `B`.
    pub batch: usize,
    /// Number of classes `C`.
    pub classes: usize,
    /// `B·C` masses.
    pub mass: Vec<f64>,
    /// `B·C·3` centroids.
    pub centroid: Vec<f64>,
    /// `B·C·9` covariances, each row-major.
    pub covariance: Vec<f64>,
    /// `[D, H, W]` of the grid: the voxel size floors the covariances.
    pub grid: [usize; 3],
}

impl ClassMoments {
    /// Reads the moments back, blocking (native, or a CPU backend in the browser). Panics
    /// where the device fails, as burn's own `into_data` does.
    pub fn to_host(&self) -> HostMoments {
        burn::tensor::read_sync(self.to_host_async()).expect("reading class moments back")
    }

    /// Reads the moments back without blocking, as the browser's WebGPU backend requires.
    pub async fn to_host_async(&self) -> Result<HostMoments, ExecutionError> {
        let [batch, classes] = self.mass.dims();
        Ok(HostMoments {
            batch,
            classes,
            mass: to_f64_async(self.mass.clone()).await?,
            centroid: to_f64_async(self.centroid.clone()).await?,
            covariance: to_f64_async(self.covariance.clone()).await?,
            grid: self.grid,
        })
    }
}

/// Fits one affine per batch element (detached; CPU, f64). Class `k + 1` ↔ template part `k`;
/// classes beyond the template's parts (e.g. walls) are ignored. The steps are in the
/// module documentation.
///
/// # Shapes
///
/// - `moments`: `B` batch elements, `C` classes (see [`ClassMoments`])
/// - output: `linear` `[B, 3, 3]`, `translation` `[B, 3]`
pub fn fit_affine(
    moments: &ClassMoments,
    template: &TemplateMoments,
    config: &AlignConfig,
) -> Affine {
    let host = moments.to_host();
    fit_affine_host(
        &host,
        template,
        config,
        &moments.mass.device(),
        moments.mass.dtype(),
    )
}

/// [`fit_affine`] on moments already read back; the transforms are made on `device`.
///
/// # Shapes
///
/// - output: `linear` `[B, 3, 3]`, `translation` `[B, 3]`, with `B = moments.batch`
pub fn fit_affine_host(
    moments: &HostMoments,
    template: &TemplateMoments,
    config: &AlignConfig,
    device: &burn::tensor::Device,
    dtype: burn::tensor::DType,
) -> Affine {
    let (b, c) = (moments.batch, moments.classes);
    let (mass, mu, cov) = (&moments.mass, &moments.centroid, &moments.covariance);
    let [d, h, w] = moments.grid;
    let spacing = |n: usize| if n > 1 { 2.0 / (n - 1) as f64 } else { 2.0 };
    let voxel_var = [spacing(w), spacing(h), spacing(d)]
        .into_iter()
        .fold(f64::INFINITY, f64::min)
        .powi(2)
        / 12.0;
    let parts = template.parts.len().min(c.saturating_sub(1));
    let mut fits = Vec::with_capacity(b);
    for bi in 0..b {
        let mut obs = Vec::new();
        for k in 0..parts {
            let cls = bi * c + k + 1;
            let m = mass[cls];
            let centroid = DVec3::new(mu[cls * 3], mu[cls * 3 + 1], mu[cls * 3 + 2]);
            let s = &cov[cls * 9..cls * 9 + 9];
            let sigma =
                DMat3::from_cols_array(&[s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8]])
                    .transpose();
            let sigma = (sigma + sigma.transpose()) * 0.5;
            if m.is_finite() && m >= config.min_mass.max(f64::MIN_POSITIVE) {
                obs.push(Observation {
                    part: template.parts[k],
                    mass: m,
                    centroid,
                    covariance: sigma,
                });
            }
        }
        fits.push(fit_one(&obs, config, voxel_var));
    }
    let mut lin = Vec::with_capacity(b * 9);
    let mut tr = Vec::with_capacity(b * 3);
    for f in &fits {
        let rows = f.linear.transpose().to_cols_array(); // row-major A
        lin.extend(rows.iter().map(|&v| v as f32));
        tr.extend(f.translation.to_array().iter().map(|&v| v as f32));
    }
    Affine {
        linear: Tensor::from_data(TensorData::new(lin, [b, 3, 3]), (device, dtype)),
        translation: Tensor::from_data(TensorData::new(tr, [b, 3]), (device, dtype)),
        fits,
    }
}

/// Convenience: moments of `softmax(logits)` then [`fit_affine`].
///
/// # Shapes
///
/// - `logits`: `[B, C, D, H, W]`
/// - output: `linear` `[B, 3, 3]`, `translation` `[B, 3]`
pub fn align_from_logits(
    logits: Tensor<5>,
    template: &TemplateMoments,
    config: &AlignConfig,
) -> Affine {
    fit_affine(&class_moments(logits.detach()), template, config)
}

/// `A v + t` for every vertex `v`. Differentiable w.r.t. the vertices.
///
/// # Shapes
///
/// - `linear`: `[B, 3, 3]` (row i = output coordinate i)
/// - `translation`: `[B, 3]`
/// - `vertices`: `[B, V, 3]`
/// - output: `[B, V, 3]`
pub fn apply_affine(linear: Tensor<3>, translation: Tensor<2>, vertices: Tensor<3>) -> Tensor<3> {
    vertices.matmul(linear.swap_dims(1, 2)) + translation.unsqueeze_dim::<3>(1)
}

async fn to_f64_async<const D: usize>(t: Tensor<D>) -> Result<Vec<f64>, ExecutionError> {
    let data = t.detach().into_data_async().await?;
    Ok(data.iter::<f64>().collect())
}

struct Observation {
    part: PartMoments,
    mass: f64,
    centroid: DVec3,
    covariance: DMat3,
}

fn finite(m: DMat3) -> bool {
    m.to_cols_array().iter().all(|v| v.is_finite())
}

fn fit_one(obs: &[Observation], config: &AlignConfig, voxel_var: f64) -> AffineFit {
    let n = obs.len();
    if n == 0 {
        return AffineFit::identity();
    }
    let total: f64 = obs.iter().map(|o| o.mass).sum();
    let pi: Vec<f64> = obs.iter().map(|o| o.mass / total).collect();
    // Union moments, both sides with the predicted proportions.
    let c_u: DVec3 = obs.iter().zip(&pi).map(|(o, &p)| o.part.centroid * p).sum();
    let mu_u: DVec3 = obs.iter().zip(&pi).map(|(o, &p)| o.centroid * p).sum();
    let translation_only = AffineFit {
        linear: DMat3::IDENTITY,
        translation: mu_u - c_u,
        method: FitMethod::Translation,
        parts_used: n,
    };
    if !c_u.is_finite() || !mu_u.is_finite() {
        return AffineFit {
            translation: DVec3::ZERO,
            ..translation_only
        };
    }
    let mut s_u = DMat3::ZERO;
    let mut sig_u = DMat3::ZERO;
    for (o, &p) in obs.iter().zip(&pi) {
        let dc = o.part.centroid - c_u;
        let dm = o.centroid - mu_u;
        s_u += (o.part.covariance + outer(dc, dc)) * p;
        sig_u += (o.covariance + outer(dm, dm)) * p;
    }
    if !finite(s_u) || !finite(sig_u) {
        return translation_only;
    }
    let floor = voxel_var.max(1e-12);
    let (ls, ls_inv) = sym_sqrt(s_u, floor);
    let (lsig, lsig_inv) = sym_sqrt(sig_u, floor);
    // Procrustes between whitened offsets, with a rotation-free prior.
    let q0 = rotation_part(lsig_inv * ls, DMat3::IDENTITY);
    let mut hm = q0 * config.rotation_prior;
    for (o, &p) in obs.iter().zip(&pi) {
        let a = ls_inv * (o.part.centroid - c_u);
        let b = lsig_inv * (o.centroid - mu_u);
        hm += outer(b, a) * p;
    }
    let q = rotation_part(hm, q0);
    let a_mom = lsig * q * ls_inv;
    // Ridge least squares over centroids toward the moment fit.
    let wts: Vec<f64> = if config.mass_weighted {
        pi.clone()
    } else {
        vec![1.0 / n as f64; n]
    };
    let c_bar: DVec3 = obs
        .iter()
        .zip(&wts)
        .map(|(o, &w)| o.part.centroid * w)
        .sum();
    let mu_bar: DVec3 = obs.iter().zip(&wts).map(|(o, &w)| o.centroid * w).sum();
    let mut scatter = DMat3::ZERO;
    let mut cross = DMat3::ZERO;
    for (o, &w) in obs.iter().zip(&wts) {
        let dc = o.part.centroid - c_bar;
        let dm = o.centroid - mu_bar;
        scatter += outer(dc, dc) * w;
        cross += outer(dm, dc) * w;
    }
    let (evals, _) = sym_eigen(scatter);
    let lmax = evals[0].max(0.0);
    let rho = (config.ridge * lmax).max(1e-12);
    let method = if n >= 4 && evals[2] >= rho {
        FitMethod::LeastSquares
    } else {
        FitMethod::Moments
    };
    let mut a = (cross + a_mom * rho) * (scatter + DMat3::IDENTITY * rho).inverse();
    a = clamp_singular_values(a, config.min_scale, config.max_scale);
    if !finite(a) {
        return translation_only;
    }
    let t = mu_bar - a * c_bar;
    if !t.is_finite() {
        return translation_only;
    }
    AffineFit {
        linear: a,
        translation: t,
        method,
        parts_used: n,
    }
}

/// Eigenvalues (descending) and eigenvectors (columns) of a symmetric 3×3, cyclic Jacobi.
fn sym_eigen(m: DMat3) -> ([f64; 3], DMat3) {
    let mut a = [[0.0; 3]; 3];
    for (i, row) in a.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = 0.5 * (m.col(j)[i] + m.col(i)[j]);
        }
    }
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..50 {
        let off = a[0][1].powi(2) + a[0][2].powi(2) + a[1][2].powi(2);
        let diag = a[0][0].powi(2) + a[1][1].powi(2) + a[2][2].powi(2);
        if off <= 1e-30 * diag.max(1e-300) || !off.is_finite() {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            for row in a.iter_mut() {
                let (kp, kq) = (row[p], row[q]);
                row[p] = c * kp - s * kq;
                row[q] = s * kp + c * kq;
            }
            let (rp, rq) = (a[p], a[q]);
            a[p] = std::array::from_fn(|k| c * rp[k] - s * rq[k]);
            a[q] = std::array::from_fn(|k| s * rp[k] + c * rq[k]);
            for row in v.iter_mut() {
                let vp = row[p];
                let vq = row[q];
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&i, &j| a[j][j].total_cmp(&a[i][i]));
    let vals = idx.map(|i| a[i][i]);
    let col = |i: usize| DVec3::new(v[0][i], v[1][i], v[2][i]);
    (
        vals,
        DMat3::from_cols(col(idx[0]), col(idx[1]), col(idx[2])),
    )
}

/// Symmetric square root and its inverse, eigenvalues floored at `floor`.
fn sym_sqrt(m: DMat3, floor: f64) -> (DMat3, DMat3) {
    let (vals, vecs) = sym_eigen(m);
    let s = vals.map(|l| {
        if l.is_finite() {
            l.max(floor).sqrt()
        } else {
            floor.sqrt()
        }
    });
    let root = vecs * DMat3::from_diagonal(DVec3::from_array(s)) * vecs.transpose();
    let inv = vecs * DMat3::from_diagonal(DVec3::from_array(s.map(|x| 1.0 / x))) * vecs.transpose();
    (root, inv)
}

/// Thin SVD `m = U diag(s) V^T`, s descending, U and V rotations up to the sign of s[2].
fn svd(m: DMat3) -> (DMat3, [f64; 3], DMat3) {
    let (vals, v) = sym_eigen(m.transpose() * m);
    let s = vals.map(|l| l.max(0.0).sqrt());
    let u0 = m * v.col(0);
    let u0 = if u0.length() > 1e-150 {
        u0.normalize()
    } else {
        DVec3::X
    };
    let u1 = m * v.col(1);
    let u1 = u1 - u0 * u0.dot(u1);
    let u1 = if u1.length() > 1e-12 * s[0].max(1e-150) {
        u1.normalize()
    } else {
        u0.any_orthonormal_vector()
    };
    let u2 = u0.cross(u1);
    // Make V right-handed too; with U, V rotations, m = U diag(s0, s1, ±s2) V^T where the
    // sign is det(m)'s.
    let v = if v.determinant() < 0.0 {
        DMat3::from_cols(v.col(0), v.col(1), -v.col(2))
    } else {
        v
    };
    let s2 = if (m * v.col(2)).dot(u2) < 0.0 {
        -s[2]
    } else {
        s[2]
    };
    (DMat3::from_cols(u0, u1, u2), [s[0], s[1], s2], v)
}

/// The rotation maximising tr(R^T m) (Kabsch); `fallback` if `m` is not finite.
fn rotation_part(m: DMat3, fallback: DMat3) -> DMat3 {
    if !finite(m) {
        return fallback;
    }
    let (u, _, v) = svd(m);
    let r = u * v.transpose();
    if finite(r) { r } else { fallback }
}

/// Clamps the singular values of `a` (absolute value; the sign of det is kept).
fn clamp_singular_values(a: DMat3, lo: f64, hi: f64) -> DMat3 {
    if !finite(a) {
        return a;
    }
    let (u, s, v) = svd(a);
    if s.iter().all(|x| (lo..=hi).contains(&x.abs())) {
        return a;
    }
    let c = s.map(|x| {
        let m = x.abs().clamp(lo, hi);
        if x < 0.0 { -m } else { m }
    });
    u * DMat3::from_diagonal(DVec3::from_array(c)) * v.transpose()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn svd_and_rotation() {
        let m = DMat3::from_cols_array(&[0.3, -1.2, 0.5, 2.0, 0.1, -0.4, 0.7, 0.9, 1.1]);
        let (u, s, v) = svd(m);
        let back = u * DMat3::from_diagonal(DVec3::from_array(s)) * v.transpose();
        assert!((back - m).to_cols_array().iter().all(|x| x.abs() < 1e-9));
        assert!((u.determinant() - 1.0).abs() < 1e-9 && (v.determinant() - 1.0).abs() < 1e-9);
        let r = rotation_part(m, DMat3::IDENTITY);
        assert!((r.determinant() - 1.0).abs() < 1e-9);
        let rank1 = outer(DVec3::X, DVec3::Y);
        let r = rotation_part(rank1, DMat3::IDENTITY);
        assert!((r * DVec3::Y - DVec3::X).length() < 1e-9);
    }

    /// Four non-coplanar parts: plain least squares, exact even when the predicted
    /// covariances are inflated (blurred prediction) and so disagree with the centroids.
    #[test]
    fn least_squares_path_ignores_inflated_covariances() {
        let a = DMat3::from_cols_array(&[0.7, 0.2, -0.1, -0.15, 0.55, 0.05, 0.12, -0.05, 0.8]);
        let t = DVec3::new(0.05, -0.1, 0.02);
        let centres = [
            DVec3::new(0.5, 0.5, 0.5),
            DVec3::new(-0.5, -0.5, 0.5),
            DVec3::new(-0.5, 0.5, -0.5),
            DVec3::new(0.5, -0.5, -0.5),
        ];
        let obs: Vec<Observation> = centres
            .iter()
            .enumerate()
            .map(|(k, &c)| {
                let s = DMat3::from_diagonal(DVec3::splat(0.02));
                Observation {
                    part: PartMoments {
                        volume: 1.0,
                        centroid: c,
                        covariance: s,
                    },
                    mass: 100.0 + 30.0 * k as f64,
                    centroid: a * c + t,
                    covariance: a * s * a.transpose() * 1.3,
                }
            })
            .collect();
        let fit = fit_one(&obs, &AlignConfig::default(), 1e-4);
        assert_eq!(fit.method, FitMethod::LeastSquares);
        assert!(max_abs(fit.linear - a) < 1e-2, "{:?}", fit.linear);
        assert!((fit.translation - t).length() < 1e-2);
    }

    fn max_abs(m: DMat3) -> f64 {
        m.to_cols_array().iter().fold(0.0, |x, y| x.max(y.abs()))
    }
}
