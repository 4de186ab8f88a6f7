//! Intensity synthesis: tissue classes → CT (Hounsfield units) or MRI-like (arbitrary units)
//! intensities, then partial-volume blur, a smooth multiplicative bias field (MRI) and noise.
//!
//! Order matters and follows the physics: the point-spread function blurs the object, the coil
//! sensitivity (bias) multiplies the signal, and thermal noise is added last, so noise is white
//! with exactly the requested standard deviation.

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
        let field = SplineField::random(rng_bias, region, step, params.bias * 3.0);
        let plane = dims[0] * dims[1];
        field.for_each_slice(axes, |k, slice| {
            for (v, d) in img[k * plane..(k + 1) * plane].iter_mut().zip(slice) {
                *v *= dmath::exp(d.x);
            }
        });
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
    fn tissue_codes_round_trip() {
        for (i, t) in Tissue::ALL.iter().enumerate() {
            assert_eq!(*t as usize, i);
            assert_eq!(Tissue::from_u8(i as u8), Some(*t));
        }
        assert_eq!(Tissue::from_u8(200), None);
    }
}
