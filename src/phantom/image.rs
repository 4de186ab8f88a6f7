//! Intensity synthesis: tissue classes → CT (Hounsfield units) or MRI-like (arbitrary units)
//! intensities, then partial-volume blur, a smooth multiplicative bias field (MRI) and noise.
//!
//! Order matters and follows the physics: the point-spread function blurs the object, the coil
//! sensitivity (bias) multiplies the signal, and thermal noise is added last, so noise is white
//! with exactly the requested standard deviation.
//!
//! Besides that scanner model, a case can be drawn with a random appearance
//! ([`synthesize_random`]), as SynthSeg does (Billot et al. 2023, "SynthSeg: Segmentation of
//! brain MRI scans of any contrast and resolution without retraining"): every tissue gets a
//! random mean and texture, and blur, bias, noise and a gamma curve are random too. A network
//! that has seen such contrasts cannot rely on one modality's intensities and has to learn
//! shapes, which is what carries over to real scans of whatever contrast. Both live here
//! because both are the one concept "tissue map → image".

use serde::{Deserialize, Serialize};

use super::shape::{Aabb, Rng, SplineField, dmath};
use glam::DVec3;

/// Imaging modality of the synthetic image.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Modality {
    /// Hounsfield units, clamped at −1024 as scanners store them; the heart is a contrast
    /// enhanced CT angiogram (bright blood pool, darker myocardium).
    Ct,
    /// Arbitrary units, T1-weighted contrast for brain (white > grey > CSF) and bright-blood
    /// contrast in the chest; Rician noise and a bias field.
    Mri,
}

impl Modality {
    /// Default noise standard deviation (image units): ~20 HU for CT; 2 % of white matter for MRI.
    pub fn default_noise(self) -> f64 {
        match self {
            Modality::Ct => 20.0,
            Modality::Mri => 16.0,
        }
    }

    /// The other one: CT ↔ MRI.
    pub fn other(self) -> Self {
        match self {
            Modality::Ct => Modality::Mri,
            Modality::Mri => Modality::Ct,
        }
    }

    /// Default bias strength: approximate standard deviation of the log gain (MRI only).
    pub fn default_bias(self) -> f64 {
        match self {
            Modality::Ct => 0.0,
            Modality::Mri => 0.1,
        }
    }
}

/// Tissue class of a voxel: what the image is made of (labels say which part it belongs to).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[repr(u8)]
pub enum Tissue {
    /// Outside the body, airways, stomach gas.
    Air = 0,
    /// Lung parenchyma.
    Lung,
    /// Fat around the organs.
    Fat,
    /// Skeletal muscle, unenhanced soft tissue, mediastinal organs.
    Muscle,
    /// Heart muscle (the chambers' walls).
    Myocardium,
    /// Contrast-enhanced left-heart and aortic blood.
    ArterialBlood,
    /// Right-heart and caval blood (less enhanced in a typical CT angiogram).
    VenousBlood,
    /// Cortical bone (ribs, vertebral rims).
    Bone,
    /// Trabecular bone / marrow (vertebral bodies, sternum).
    Marrow,
    /// Liver, below the diaphragm on the right.
    Liver,
    /// Visceral pleura of a fissure, seen at voxel size through partial volume.
    Pleura,
    /// Pulmonary vessels inside the lung.
    LungVessel,
    /// Grey matter: the hippocampus itself and the cortex around it.
    GreyMatter,
    /// Cerebral white matter.
    WhiteMatter,
    /// Cerebrospinal fluid: the temporal horn and cisterns by the hippocampus, the spinal canal.
    Csf,
}

impl Tissue {
    /// Every tissue, indexed by its `u8` value.
    pub const ALL: [Tissue; 15] = [
        Tissue::Air,
        Tissue::Lung,
        Tissue::Fat,
        Tissue::Muscle,
        Tissue::Myocardium,
        Tissue::ArterialBlood,
        Tissue::VenousBlood,
        Tissue::Bone,
        Tissue::Marrow,
        Tissue::Liver,
        Tissue::Pleura,
        Tissue::LungVessel,
        Tissue::GreyMatter,
        Tissue::WhiteMatter,
        Tissue::Csf,
    ];

    /// The tissue stored as `v` in [`super::Phantom::tissue`].
    pub fn from_u8(v: u8) -> Option<Tissue> {
        Tissue::ALL.get(v as usize).copied()
    }

    /// Lower-case English name, for reports.
    pub fn name(self) -> &'static str {
        match self {
            Tissue::Air => "air",
            Tissue::Lung => "lung",
            Tissue::Fat => "fat",
            Tissue::Muscle => "muscle",
            Tissue::Myocardium => "myocardium",
            Tissue::ArterialBlood => "arterial blood",
            Tissue::VenousBlood => "venous blood",
            Tissue::Bone => "bone",
            Tissue::Marrow => "marrow",
            Tissue::Liver => "liver",
            Tissue::Pleura => "pleura",
            Tissue::LungVessel => "lung vessel",
            Tissue::GreyMatter => "grey matter",
            Tissue::WhiteMatter => "white matter",
            Tissue::Csf => "csf",
        }
    }

    /// Nominal intensity before the per-case jitter: CT in HU (CT angiography values for
    /// blood), MRI in arbitrary units (T1-weighted brain, bright-blood chest).
    pub fn nominal(self, modality: Modality) -> f64 {
        let (ct, mri) = match self {
            Tissue::Air => (-1000.0, 0.0),
            Tissue::Lung => (-850.0, 40.0),
            Tissue::Fat => (-100.0, 850.0),
            Tissue::Muscle => (45.0, 350.0),
            Tissue::Myocardium => (100.0, 320.0),
            Tissue::ArterialBlood => (320.0, 900.0),
            Tissue::VenousBlood => (250.0, 860.0),
            Tissue::Bone => (700.0, 120.0),
            Tissue::Marrow => (300.0, 600.0),
            Tissue::Liver => (70.0, 450.0),
            Tissue::Pleura => (-550.0, 150.0),
            Tissue::LungVessel => (40.0, 250.0),
            Tissue::GreyMatter => (38.0, 540.0),
            Tissue::WhiteMatter => (28.0, 800.0),
            Tissue::Csf => (8.0, 150.0),
        };
        match modality {
            Modality::Ct => ct,
            Modality::Mri => mri,
        }
    }
}

/// What `synthesize` needs besides the tissue map.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ImageParams {
    pub modality: Modality,
    pub noise: f64,
    pub blur_voxels: f64,
    pub bias: f64,
    pub jitter: f64,
}

/// The image for a tissue map on a grid with voxel world coordinates `axes` (per axis).
/// Three random streams keep the contrast, bias and noise independent of each other.
pub(crate) fn synthesize(
    tissue: &[u8],
    dims: [usize; 3],
    axes: [&[f64]; 3],
    params: &ImageParams,
    rngs: (&mut Rng, &mut Rng, &mut Rng),
) -> Vec<f32> {
    let (rng_contrast, rng_bias, rng_noise) = rngs;
    // Per-case tissue values: scanner calibration, contrast timing and field strength vary.
    let mut table = [0.0f64; 256];
    for t in Tissue::ALL {
        let nominal = t.nominal(params.modality);
        let u = rng_contrast.range(-1.0, 1.0);
        table[t as usize] = if t == Tissue::Air {
            nominal
        } else {
            nominal + params.jitter * nominal.abs() * u
        };
    }
    let mut img: Vec<f64> = tissue.iter().map(|&t| table[t as usize]).collect();

    if params.blur_voxels > 0.0 {
        let kernel = gaussian_kernel(params.blur_voxels);
        let mut tmp = vec![0.0; img.len()];
        for axis in 0..3 {
            blur_axis(&img, &mut tmp, dims, axis, &kernel);
            std::mem::swap(&mut img, &mut tmp);
        }
    }

    if params.bias > 0.0 {
        apply_bias(&mut img, dims, axes, rng_bias, params.bias);
    }

    let sigma = params.noise;
    match params.modality {
        Modality::Ct => {
            for v in img.iter_mut() {
                if sigma > 0.0 {
                    *v += sigma * rng_noise.normal();
                }
                *v = v.clamp(-1024.0, 3071.0);
            }
        }
        Modality::Mri => {
            if sigma > 0.0 {
                // Magnitude of a complex signal with Gaussian noise in both channels: Rician.
                for v in img.iter_mut() {
                    let re = *v + sigma * rng_noise.normal();
                    let im = sigma * rng_noise.normal();
                    *v = (re * re + im * im).sqrt();
                }
            } else {
                for v in img.iter_mut() {
                    *v = v.max(0.0);
                }
            }
        }
    }
    img.into_iter().map(|v| v as f32).collect()
}

/// Multiplies `img` by a smooth random gain exp(g), g a B-spline field over the field of view
/// whose standard deviation is about `strength` (the coil sensitivity profile of MRI).
fn apply_bias(img: &mut [f64], dims: [usize; 3], axes: [&[f64]; 3], rng: &mut Rng, strength: f64) {
    let lo = DVec3::new(axes[0][0], axes[1][0], axes[2][0]);
    let hi = DVec3::new(
        axes[0][dims[0] - 1],
        axes[1][dims[1] - 1],
        axes[2][dims[2] - 1],
    );
    let region = Aabb {
        min: lo.min(hi),
        max: lo.max(hi),
    };
    // Knots half a field of view apart: the coil profile varies over the whole image only.
    let step = (region.max - region.min).max_element().max(1.0) * 0.5;
    // B-spline averaging shrinks iid control values to ~1/3 of their spread, so controls
    // get 3× the requested standard deviation of the log gain.
    let field = SplineField::random(rng, region, step, strength * 3.0);
    let plane = dims[0] * dims[1];
    field.for_each_slice(axes, |k, slice| {
        for (v, d) in img[k * plane..(k + 1) * plane].iter_mut().zip(slice) {
            *v *= dmath::exp(d.x);
        }
    });
}

/// The parameters of one case's random appearance ([`synthesize_random`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct RandomAppearance {
    /// Mean intensity of every tissue, indexed by its `u8` value, in [0, 1000].
    pub mean: [f64; Tissue::ALL.len()],
    /// Within-tissue texture standard deviation, in [0, 25].
    pub texture: [f64; Tissue::ALL.len()],
    /// Blur σ (voxels) per voxel axis, in [0.3, 2].
    pub blur_voxels: [f64; 3],
    /// Bias field strength, in [0, 0.3].
    pub bias: f64,
    /// Noise standard deviation, in [0, 25].
    pub noise: f64,
    /// Exponent of the final gamma curve, exp(N(0, 0.25²)).
    pub gamma: f64,
}

impl RandomAppearance {
    /// Draws every parameter from `rng`, in a fixed order.
    pub fn sample(rng: &mut Rng) -> Self {
        let mut mean = [0.0; Tissue::ALL.len()];
        let mut texture = [0.0; Tissue::ALL.len()];
        for t in 0..Tissue::ALL.len() {
            mean[t] = rng.range(0.0, 1000.0);
            texture[t] = rng.range(0.0, 25.0);
        }
        let blur_voxels = [
            rng.range(0.3, 2.0),
            rng.range(0.3, 2.0),
            rng.range(0.3, 2.0),
        ];
        let bias = rng.range(0.0, 0.3);
        let noise = rng.range(0.0, 25.0);
        let gamma = dmath::exp(0.25 * rng.normal());
        Self {
            mean,
            texture,
            blur_voxels,
            bias,
            noise,
            gamma,
        }
    }
}

/// A SynthSeg-style image (see the module note) for a tissue map: per-voxel Gaussian texture
/// around each tissue's mean, blur with its own σ per axis, a bias field, Gaussian noise, then
/// min–max rescaling to [0, 1], the gamma curve and scaling to [0, 1000]. Streams: `texture`
/// for the per-voxel texture, `bias` for the field, `noise` for the noise, so the parameters
/// (drawn before, in `app`) and each random layer are independent.
pub(crate) fn synthesize_random(
    tissue: &[u8],
    dims: [usize; 3],
    axes: [&[f64]; 3],
    app: &RandomAppearance,
    rngs: (&mut Rng, &mut Rng, &mut Rng),
) -> Vec<f32> {
    let (rng_texture, rng_bias, rng_noise) = rngs;
    let mut img: Vec<f64> = tissue
        .iter()
        .map(|&t| {
            let t = (t as usize).min(Tissue::ALL.len() - 1);
            app.mean[t] + app.texture[t] * rng_texture.normal()
        })
        .collect();
    let mut tmp = vec![0.0; img.len()];
    for (axis, &sigma) in app.blur_voxels.iter().enumerate() {
        blur_axis(&img, &mut tmp, dims, axis, &gaussian_kernel(sigma));
        std::mem::swap(&mut img, &mut tmp);
    }
    if app.bias > 0.0 {
        apply_bias(&mut img, dims, axes, rng_bias, app.bias);
    }
    if app.noise > 0.0 {
        for v in img.iter_mut() {
            *v += app.noise * rng_noise.normal();
        }
    }
    let (lo, hi) = img
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    let span = hi - lo;
    img.into_iter()
        .map(|v| {
            let x = if span > 0.0 { (v - lo) / span } else { 0.0 };
            let y = if x > 0.0 {
                dmath::exp(app.gamma * dmath::ln(x))
            } else {
                0.0
            };
            (1000.0 * y) as f32
        })
        .collect()
}

/// Normalised Gaussian taps out to 3σ.
fn gaussian_kernel(sigma: f64) -> Vec<f64> {
    let r = (3.0 * sigma).ceil().max(1.0) as usize;
    let mut k: Vec<f64> = (0..=2 * r)
        .map(|i| {
            let x = i as f64 - r as f64;
            dmath::exp(-x * x / (2.0 * sigma * sigma))
        })
        .collect();
    let s: f64 = k.iter().sum();
    for w in &mut k {
        *w /= s;
    }
    k
}

/// One separable pass along `axis`, replicating edge voxels.
fn blur_axis(src: &[f64], dst: &mut [f64], dims: [usize; 3], axis: usize, kernel: &[f64]) {
    let n = dims[axis];
    let stride = match axis {
        0 => 1,
        1 => dims[0],
        _ => dims[0] * dims[1],
    };
    let r = (kernel.len() / 2) as isize;
    let mut line = vec![0.0; n];
    let total = dims[0] * dims[1] * dims[2];
    for start in 0..total {
        // Visit each line once, from its first voxel.
        if (start / stride) % n != 0 {
            continue;
        }
        for (t, l) in line.iter_mut().enumerate() {
            *l = src[start + t * stride];
        }
        for t in 0..n {
            let mut acc = 0.0;
            for (q, w) in kernel.iter().enumerate() {
                let s = (t as isize + q as isize - r).clamp(0, n as isize - 1) as usize;
                acc += w * line[s];
            }
            dst[start + t * stride] = acc;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blur_preserves_constants_and_mass() {
        let dims = [9, 4, 3];
        let spike = 4 + 9 * (1 + 4); // (4, 1, 1): 4 voxels from either x end, beyond the 3σ taps
        let src: Vec<f64> = (0..108)
            .map(|i| if i == spike { 60.0 } else { 0.0 })
            .collect();
        let mut dst = vec![0.0; 108];
        let k = gaussian_kernel(0.8);
        assert!((k.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        blur_axis(&vec![3.0; 108], &mut dst, dims, 1, &k);
        assert!(dst.iter().all(|v| (v - 3.0).abs() < 1e-12));
        blur_axis(&src, &mut dst, dims, 0, &k);
        assert!((dst.iter().sum::<f64>() - 60.0).abs() < 1e-9);
        assert!(
            dst[spike] < 60.0
                && dst[spike - 1] > 0.0
                && dst[spike + 1] > 0.0
                && dst[spike + 9] == 0.0
        );
    }

    #[test]
    fn random_appearance_spans_its_ranges() {
        let mut rng = Rng::new(1, 8);
        let apps: Vec<RandomAppearance> = (0..200)
            .map(|_| RandomAppearance::sample(&mut rng))
            .collect();
        for a in &apps {
            assert!(a.mean.iter().all(|m| (0.0..1000.0).contains(m)));
            assert!(a.texture.iter().all(|s| (0.0..25.0).contains(s)));
            assert!(a.blur_voxels.iter().all(|s| (0.3..2.0).contains(s)));
            assert!((0.0..0.3).contains(&a.bias) && (0.0..25.0).contains(&a.noise));
            assert!(a.gamma > 0.4 && a.gamma < 2.2, "{}", a.gamma);
        }
        // log γ ~ N(0, 0.25²).
        let lg: Vec<f64> = apps.iter().map(|a| a.gamma.ln()).collect();
        let m = lg.iter().sum::<f64>() / lg.len() as f64;
        let sd = (lg.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / lg.len() as f64).sqrt();
        assert!(m.abs() < 0.06 && (sd - 0.25).abs() < 0.05, "{m} {sd}");

        // The image spans [0, 1000] exactly and keeps tissues apart on average.
        let dims = [12, 10, 8];
        let tissue: Vec<u8> = (0..960).map(|i| if i % 12 < 6 { 2 } else { 7 }).collect();
        let axes: [Vec<f64>; 3] = [0, 1, 2].map(|a| (0..dims[a]).map(|i| i as f64 * 2.0).collect());
        let app = apps[0];
        let (mut a, mut b, mut c) = (Rng::new(1, 9), Rng::new(1, 10), Rng::new(1, 11));
        let img = synthesize_random(
            &tissue,
            dims,
            [&axes[0], &axes[1], &axes[2]],
            &app,
            (&mut a, &mut b, &mut c),
        );
        let lo = img.iter().cloned().fold(f32::INFINITY, f32::min);
        let hi = img.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
        assert_eq!((lo, hi), (0.0, 1000.0));
    }

    #[test]
    fn tissue_codes_round_trip() {
        for (i, t) in Tissue::ALL.iter().enumerate() {
            assert_eq!(*t as usize, i);
            assert_eq!(Tissue::from_u8(i as u8), Some(*t));
        }
        assert_eq!(Tissue::from_u8(200), None);
    }
}
