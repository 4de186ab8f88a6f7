//! Preprocessing as in the paper: crop a region (the labels' bounding box in training, a given
//! or detected region at inference) with a margin, resample it onto the network's grid
//! (trilinear for images, nearest for labels), z-normalise intensities — and the inverse
//! mapping from the network's normalised coordinates back to the scan's world.

use super::orientation::WorldBox;
use super::{GridError, ImageVolume, LabelVolume, Volume};
use glam::{DMat4, DVec3};

/// Why the network grid cannot be placed on a scan, or resampled onto.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PreprocessError {
    /// Align-corners mapping needs a first and a last voxel centre on every axis.
    #[error("network grid {grid:?} needs at least 2 voxels per axis")]
    GridTooSmall {
        /// The grid (nx, ny, nz).
        grid: [usize; 3],
    },
    /// The region has `lo > hi` on an axis or reaches past the volume.
    #[error("region {region:?} is not inside the volume {dims:?}")]
    RegionOutside {
        /// The region asked for.
        region: VoxelBox,
        /// The volume's (nx, ny, nz).
        dims: [usize; 3],
    },
    /// Normalisation parameters that make no sense (a window with `lo >= hi`, ...).
    #[error("normalisation: {reason}")]
    BadNormalisation {
        /// Which parameter is wrong and why.
        reason: String,
    },
    /// The resampled grid is not a valid volume (a region of one voxel along an axis gives a
    /// singular grid-to-world affine).
    #[error(transparent)]
    Grid(#[from] GridError),
}

/// A box of voxel indices `lo..=hi` (inclusive) of a volume.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct VoxelBox {
    /// The first voxel (i, j, k) inside the box.
    pub lo: [usize; 3],
    /// The last voxel (i, j, k) inside the box (inclusive).
    pub hi: [usize; 3],
}

impl VoxelBox {
    /// The whole volume.
    pub fn all(dims: [usize; 3]) -> Self {
        Self {
            lo: [0; 3],
            hi: dims.map(|d| d.saturating_sub(1)),
        }
    }

    /// Bounding box of the non-zero labels; `None` when every voxel is background.
    pub fn of_labels(labels: &LabelVolume) -> Option<Self> {
        let [nx, ny, _] = labels.dims;
        let mut lo = [usize::MAX; 3];
        let mut hi = [0; 3];
        for (idx, _) in labels.data.iter().enumerate().filter(|(_, l)| **l != 0) {
            let ijk = [idx % nx, (idx / nx) % ny, idx / (nx * ny)];
            lo = std::array::from_fn(|a| lo[a].min(ijk[a]));
            hi = std::array::from_fn(|a| hi[a].max(ijk[a]));
        }
        (lo[0] != usize::MAX).then_some(Self { lo, hi })
    }

    /// Grown by `fraction` of its extent on every side (the paper uses 10%), clipped to the
    /// volume.
    pub fn with_margin(self, fraction: f64, dims: [usize; 3]) -> Self {
        let margin =
            |a: usize| ((self.hi[a] - self.lo[a] + 1) as f64 * fraction.max(0.0)).ceil() as usize;
        Self {
            lo: std::array::from_fn(|a| self.lo[a].saturating_sub(margin(a))),
            hi: std::array::from_fn(|a| (self.hi[a] + margin(a)).min(dims[a] - 1)),
        }
    }
}

/// Where the network grid sits in the scan. Grid voxel g ∈ [0, n)³ maps to the scan's
/// continuous voxel coordinates so that the grid's first and last voxel centres land on the
/// region's first and last voxel centres (align_corners = true).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridMapping {
    /// The network grid's (nx, ny, nz).
    pub grid: [usize; 3],
    /// Grid voxel → scan voxel (continuous).
    pub grid_to_scan_voxel: DMat4,
    /// Grid voxel → world (RAS mm): the resampled volume's affine.
    pub grid_to_world: DMat4,
}

impl GridMapping {
    /// The grid `grid` over `region` of `scan`, along the scan's own voxel axes.
    ///
    /// # Errors
    ///
    /// `GridTooSmall` for a grid under 2 voxels on an axis, `RegionOutside` for a region
    /// that is empty or not inside the scan.
    pub fn new<T: Copy>(
        scan: &Volume<T>,
        region: VoxelBox,
        grid: [usize; 3],
    ) -> Result<Self, PreprocessError> {
        if grid.iter().any(|&n| n < 2) {
            return Err(PreprocessError::GridTooSmall { grid });
        }
        if (0..3).any(|a| region.lo[a] > region.hi[a] || region.hi[a] >= scan.dims[a]) {
            return Err(PreprocessError::RegionOutside {
                region,
                dims: scan.dims,
            });
        }
        let scale = DVec3::from_array(std::array::from_fn(|a| {
            (region.hi[a] - region.lo[a]) as f64 / (grid[a] - 1) as f64
        }));
        let offset = DVec3::from_array(region.lo.map(|v| v as f64));
        let grid_to_scan_voxel = DMat4::from_translation(offset) * DMat4::from_scale(scale);
        Ok(Self {
            grid,
            grid_to_scan_voxel,
            grid_to_world: scan.affine * grid_to_scan_voxel,
        })
    }

    /// The same grid moved in the world by `world_map` about the grid's centre (rotation and
    /// scaling for training augmentation), then translated by `shift` (world mm): the grid
    /// then samples the scan along the moved axes, and meshes predicted on it map back
    /// through the moved `grid_to_world`.
    pub fn transformed<T: Copy>(
        &self,
        scan: &Volume<T>,
        world_map: glam::DMat3,
        shift: DVec3,
    ) -> Self {
        let n = DVec3::from_array(self.grid.map(|n| (n - 1) as f64));
        let centre = self.grid_to_world.transform_point3(n * 0.5);
        let about = DMat4::from_translation(centre + shift)
            * DMat4::from_mat3(world_map)
            * DMat4::from_translation(-centre);
        let grid_to_world = about * self.grid_to_world;
        Self {
            grid: self.grid,
            grid_to_scan_voxel: scan.affine.inverse() * grid_to_world,
            grid_to_world,
        }
    }

    /// Network coordinates ([-1, 1] per axis, align_corners) → grid voxel coordinates.
    pub fn normalised_to_grid(&self, p: DVec3) -> DVec3 {
        let n = DVec3::from_array(self.grid.map(|n| (n - 1) as f64));
        (p + DVec3::ONE) * 0.5 * n
    }

    /// Network coordinates → world (RAS mm): where a mesh predicted on the grid belongs.
    pub fn normalised_to_world(&self, p: DVec3) -> DVec3 {
        self.grid_to_world
            .transform_point3(self.normalised_to_grid(p))
    }

    /// World (RAS mm) → network coordinates, the inverse of `normalised_to_world`.
    pub fn world_to_normalised(&self, w: DVec3) -> DVec3 {
        let g = self.grid_to_world.inverse().transform_point3(w);
        let n = DVec3::from_array(self.grid.map(|n| (n - 1) as f64));
        g / n * 2.0 - DVec3::ONE
    }

    /// The world box (RAS mm) the grid's voxel centres span: where the network looked, in
    /// the terms `--roi` takes.
    pub fn world_box(&self) -> WorldBox {
        let n = DVec3::from_array(self.grid.map(|n| (n - 1) as f64));
        WorldBox::spanned(self.grid_to_world, DVec3::ZERO, n)
    }

    /// The full normalised → world affine (for mapping whole meshes at once).
    pub fn normalised_to_world_matrix(&self) -> DMat4 {
        let n = DVec3::from_array(self.grid.map(|n| (n - 1) as f64));
        self.grid_to_world * DMat4::from_scale(n * 0.5) * DMat4::from_translation(DVec3::ONE)
    }

    pub(super) fn volume<T: Copy>(&self, data: Vec<T>) -> Result<Volume<T>, PreprocessError> {
        Ok(Volume::new(self.grid, data, self.grid_to_world)?)
    }

    /// Every grid voxel's centre in scan voxel coordinates, x fastest.
    pub(super) fn scan_points(&self) -> impl Iterator<Item = DVec3> + '_ {
        let [nx, ny, nz] = self.grid;
        (0..nz).flat_map(move |k| {
            (0..ny).flat_map(move |j| {
                (0..nx).map(move |i| {
                    self.grid_to_scan_voxel
                        .transform_point3(DVec3::new(i as f64, j as f64, k as f64))
                })
            })
        })
    }
}

/// Trilinear resampling of `image` onto the grid; coordinates are clamped to the volume, so
/// the border voxels extend outward.
///
/// # Errors
///
/// `PreprocessError::Grid` when the grid's affine is singular (a one-voxel region).
pub fn resample_image(
    image: &ImageVolume,
    map: &GridMapping,
) -> Result<ImageVolume, PreprocessError> {
    let data = map.scan_points().map(|p| trilinear(image, p)).collect();
    map.volume(data)
}

/// Nearest-neighbour resampling of labels onto the grid (labels must never be blended).
///
/// # Errors
///
/// As `resample_image`.
pub fn resample_labels(
    labels: &LabelVolume,
    map: &GridMapping,
) -> Result<LabelVolume, PreprocessError> {
    let data = map
        .scan_points()
        .map(|p| {
            let ijk: [usize; 3] =
                std::array::from_fn(|a| (p[a].round().max(0.0) as usize).min(labels.dims[a] - 1));
            labels.get(ijk[0], ijk[1], ijk[2])
        })
        .collect();
    map.volume(data)
}

/// Grid labels back onto a scan's voxel grid (`dims`, `affine`): each scan voxel takes the
/// label of the nearest grid voxel; voxels outside the grid are background.
pub fn labels_to_scan(
    grid_labels: &LabelVolume,
    map: &GridMapping,
    dims: [usize; 3],
    affine: DMat4,
) -> LabelVolume {
    onto_scan(map, grid_labels.dims, dims, affine, |g| {
        let r = g.round();
        grid_labels.get(r.x as usize, r.y as usize, r.z as usize)
    })
}

/// Class probabilities on the grid (one volume per class, class 0 the background) back onto
/// a scan's voxel grid as labels: each class resampled trilinearly at the scan voxel, then the
/// argmax. The voxel result at the scan's own resolution, without the staircase that
/// nearest-neighbour labels from a coarse grid leave. Voxels outside the grid are background.
///
/// # Panics
///
/// If `classes` is empty or its volumes do not share one grid.
pub fn probabilities_to_scan(
    classes: &[ImageVolume],
    map: &GridMapping,
    dims: [usize; 3],
    affine: DMat4,
) -> LabelVolume {
    let grid = classes[0].dims;
    assert!(
        classes.iter().all(|c| c.dims == grid),
        "one grid for all classes"
    );
    onto_scan(map, grid, dims, affine, |g| {
        let corners = trilinear_corners(grid, g);
        let mut best = (0u16, f32::NEG_INFINITY);
        for (c, volume) in classes.iter().enumerate() {
            let p = sample(volume, &corners);
            if p > best.1 {
                best = (c as u16, p);
            }
        }
        best.0
    })
}

/// A label volume on the scan's grid: `label(g)` at each voxel whose centre `g` (in grid voxel
/// coordinates) lies inside the `grid`-sized grid of `map`, background elsewhere.
fn onto_scan(
    map: &GridMapping,
    grid: [usize; 3],
    dims: [usize; 3],
    affine: DMat4,
    mut label: impl FnMut(DVec3) -> u16,
) -> LabelVolume {
    let scan_to_grid = map.grid_to_world.inverse() * affine;
    let [nx, ny, nz] = dims;
    let mut data = Vec::with_capacity(nx * ny * nz);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let g = scan_to_grid.transform_point3(DVec3::new(i as f64, j as f64, k as f64));
                let inside = (0..3).all(|a| g[a] > -0.5 && g[a] < grid[a] as f64 - 0.5);
                data.push(if inside { label(g) } else { 0 });
            }
        }
    }
    Volume { dims, data, affine }
}

/// Trilinear interpolation at continuous voxel coordinates `p`, clamped to the volume.
pub(super) fn trilinear(v: &ImageVolume, p: DVec3) -> f32 {
    sample(v, &trilinear_corners(v.dims, p))
}

/// Trilinear interpolation of every volume of `volumes` (all on one grid) at continuous voxel
/// coordinates `p`, clamped to the grid, into `out`: the corners are found once for all.
pub(crate) fn trilinear_each(volumes: &[ImageVolume], p: DVec3, out: &mut [f32]) {
    let Some(first) = volumes.first() else {
        return;
    };
    let corners = trilinear_corners(first.dims, p);
    for (o, v) in out.iter_mut().zip(volumes) {
        *o = sample(v, &corners);
    }
}

/// The flat indices and weights of the 8 corners trilinear interpolation at `p` reads in a
/// `dims` grid (clamped to it): computed once, they serve every volume on that grid.
fn trilinear_corners(dims: [usize; 3], p: DVec3) -> [(usize, f64); 8] {
    let axes: [[(usize, f64); 2]; 3] = std::array::from_fn(|a| linear(dims[a], p[a]));
    std::array::from_fn(|corner| {
        let [(x, wx), (y, wy), (z, wz)] = std::array::from_fn(|a| axes[a][(corner >> a) & 1]);
        (x + dims[0] * (y + dims[1] * z), wx * wy * wz)
    })
}

/// Linear interpolation at `x` along an axis of `n` voxels, clamped to it: the two voxels it
/// reads and their weights (trilinear interpolation is the product of three of these).
pub(super) fn linear(n: usize, x: f64) -> [(usize, f64); 2] {
    let x = x.clamp(0.0, (n - 1) as f64);
    let base = (x.floor() as usize).min(n.saturating_sub(2));
    let frac = if n == 1 { 0.0 } else { x - base as f64 };
    [(base, 1.0 - frac), ((base + 1).min(n - 1), frac)]
}

/// The weighted sum of `v` at `corners` (from [`trilinear_corners`] on `v`'s grid).
fn sample(v: &ImageVolume, corners: &[(usize, f64); 8]) -> f32 {
    let mut sum = 0.0f64;
    for &(i, w) in corners {
        if w != 0.0 {
            sum += w * v.data[i] as f64;
        }
    }
    sum as f32
}

/// Which region of the scan the network sees.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Crop {
    /// The labels' bounding box grown by `crop_margin` (the paper's training crop; at
    /// inference the box comes from a first pass on the whole scan).
    #[default]
    Labels,
    /// The whole scan (phantoms and scans already framed on the organ).
    Full,
}

/// How intensities are normalised before the network (on the network grid, after
/// resampling, so training and inference compute it on the same samples).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Normalisation {
    /// (x − mean) / std of this volume.
    PerInstance,
    /// (x − mean) / std with statistics of the training set (e.g. CT in HU).
    Dataset {
        /// The training set's mean intensity.
        mean: f32,
        /// The training set's standard deviation; 0 (or non-finite) maps everything to 0.
        std: f32,
    },
    /// CT: Hounsfield units clipped to the window `[lo, hi]`, then mapped linearly onto
    /// [−1, 1] (a soft-tissue window such as −200..600 HU keeps the heart's contrast and
    /// ignores metal and air), so every scanner's calibrated values mean the same.
    Window {
        /// Lower end of the window (image units, HU for CT).
        lo: f32,
        /// Upper end of the window; must exceed `lo`.
        hi: f32,
    },
    /// MR (or any modality): clipped to this volume's `lo`-th and `hi`-th percentiles, then
    /// z-scored (nnU-Net's and SynthSeg's robust intensity normalisation: MR units are
    /// arbitrary and a few bright voxels — fat, vessels, artefacts — would dominate a plain
    /// z-score).
    Percentiles {
        /// Lower percentile, in [0, 100).
        lo: f32,
        /// Upper percentile, in (lo, 100].
        hi: f32,
    },
    /// As `Percentiles`, with the percentiles, mean and std taken over the body only: the
    /// voxels above a tenth of the way from the 2nd to the 98th percentile (FSL's "robust
    /// range" threshold), which drops the air around the body and the padding outside the
    /// field of view. Why: on a whole field of view the share of air and padding varies from
    /// scan to scan far more than the body's own intensities do — a sagittal cardiac MR slab
    /// fills a fifth of its isotropic box, a chest CT most of it — and a z-score over all
    /// voxels then scales the same tissue differently (twice as bright on that slab as on the
    /// phantoms). Every voxel, air included, is clipped and z-scored with the body's values.
    BodyPercentiles {
        /// Lower percentile of the body's voxels, in [0, 100).
        lo: f32,
        /// Upper percentile of the body's voxels, in (lo, 100].
        hi: f32,
    },
    /// Intensities as stored (already normalised, or a phantom).
    None,
}

/// Fewest voxels, as a fraction of all, that [`Normalisation::BodyPercentiles`] takes as the
/// body; with fewer above the threshold (a nearly empty volume) it uses every voxel.
const MIN_BODY_FRACTION: f64 = 0.01;

/// The voxels of `data` that [`Normalisation::BodyPercentiles`] takes as the body (in their
/// order in `data`) and the body's `lo`-th and `hi`-th percentiles, from one sort: the body is
/// the sorted values' tail above the threshold.
fn body_voxels(data: &[f32], lo: f32, hi: f32) -> (Vec<f32>, f32, f32) {
    let sorted = sorted(data);
    let threshold = robust_range_threshold(&sorted);
    let start = sorted.partition_point(|&x| x <= threshold);
    let tail = &sorted[start..];
    if (tail.len() as f64) < MIN_BODY_FRACTION * data.len() as f64 {
        return (
            data.to_vec(),
            nearest_rank(&sorted, lo),
            nearest_rank(&sorted, hi),
        );
    }
    let body = data.iter().copied().filter(|&x| x > threshold).collect();
    (body, nearest_rank(tail, lo), nearest_rank(tail, hi))
}

/// FSL's "robust range" threshold of sorted intensities: a tenth of the way from their 2nd to
/// their 98th percentile. Above it lies the body (or head); below, the air and padding.
fn robust_range_threshold(sorted: &[f32]) -> f32 {
    let (p2, p98) = (nearest_rank(sorted, 2.0), nearest_rank(sorted, 98.0));
    p2 + 0.1 * (p98 - p2)
}

/// Most voxels [`body_threshold`] sorts: a larger scan is sampled evenly, which moves a
/// percentile by a fraction of a grey level but keeps a 500-megavoxel scan's cost bounded.
const THRESHOLD_SAMPLES: usize = 1 << 20;

/// The intensity above which a scan's voxel is the body (or head) rather than the air around
/// it, by the threshold [`Normalisation::BodyPercentiles`] uses.
pub fn body_threshold(data: &[f32]) -> f32 {
    let stride = data.len().div_ceil(THRESHOLD_SAMPLES).max(1);
    let sample: Vec<f32> = data.iter().step_by(stride).copied().collect();
    robust_range_threshold(&sorted(&sample))
}

impl Normalisation {
    /// Checks the parameters are finite and ordered (a window with `lo < hi`, percentiles
    /// with `0 ≤ lo < hi ≤ 100`, a dataset std > 0); the error says which.
    pub fn check(&self) -> Result<(), PreprocessError> {
        let reason = match *self {
            Normalisation::Dataset { mean, std }
                if !(mean.is_finite() && std.is_finite() && std > 0.0) =>
            {
                format!("dataset mean {mean} / std {std} must be finite, std > 0")
            }
            Normalisation::Window { lo, hi } if !(lo.is_finite() && hi.is_finite() && lo < hi) => {
                format!("window [{lo}, {hi}] must be finite with lo < hi")
            }
            Normalisation::Percentiles { lo, hi } | Normalisation::BodyPercentiles { lo, hi }
                if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo < hi && hi <= 100.0) =>
            {
                format!("percentiles [{lo}, {hi}] must satisfy 0 <= lo < hi <= 100")
            }
            _ => return Ok(()),
        };
        Err(PreprocessError::BadNormalisation { reason })
    }
}

/// Applies the normalisation in place; a constant image (std 0) becomes all zeros.
pub fn normalise(image: &mut ImageVolume, how: Normalisation) {
    let data = &mut image.data;
    let (mean, std) = match how {
        Normalisation::None => return,
        Normalisation::Dataset { mean, std } => (mean as f64, std as f64),
        Normalisation::PerInstance => mean_std(data),
        Normalisation::Window { lo, hi } => {
            for x in data.iter_mut() {
                *x = x.clamp(lo, hi);
            }
            ((lo as f64 + hi as f64) * 0.5, (hi as f64 - lo as f64) * 0.5)
        }
        Normalisation::Percentiles { lo, hi } => {
            let (lo, hi) = (percentile(data, lo), percentile(data, hi));
            for x in data.iter_mut() {
                *x = x.clamp(lo, hi);
            }
            mean_std(data)
        }
        Normalisation::BodyPercentiles { lo, hi } => {
            let (mut body, lo, hi) = body_voxels(data, lo, hi);
            for x in data.iter_mut().chain(body.iter_mut()) {
                *x = x.clamp(lo, hi);
            }
            mean_std(&body)
        }
    };
    let inv = if std > 0.0 && std.is_finite() {
        1.0 / std
    } else {
        0.0
    };
    for x in data {
        *x = ((*x as f64 - mean) * inv) as f32;
    }
}

fn mean_std(data: &[f32]) -> (f64, f64) {
    let n = data.len().max(1) as f64;
    let mean = data.iter().map(|&x| x as f64).sum::<f64>() / n;
    let var = data.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// The `q`-th percentile (0..=100) of `data`, by the nearest rank on the sorted values
/// (numpy's `method="nearest"` up to ties); 0 for no data.
fn percentile(data: &[f32], q: f32) -> f32 {
    nearest_rank(&sorted(data), q)
}

/// A sorted copy of `data`.
fn sorted(data: &[f32]) -> Vec<f32> {
    let mut sorted = data.to_vec();
    sorted.sort_unstable_by(f32::total_cmp);
    sorted
}

/// [`percentile`] of already sorted values.
fn nearest_rank(sorted: &[f32], q: f32) -> f32 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = (q.clamp(0.0, 100.0) as f64 / 100.0 * (sorted.len() - 1) as f64).round() as usize;
    sorted[rank.min(sorted.len() - 1)]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn oblique_affine() -> DMat4 {
        DMat4::from_cols_array(&[
            0.0, -1.5, 0.2, 0.0, 0.9, 0.0, 0.0, 0.0, 0.1, 0.0, 2.5, 0.0, -40.0, 12.0, 7.0, 1.0,
        ])
    }

    #[test]
    fn probabilities_are_resampled_before_the_argmax() {
        // Grid voxels of 2 mm along x (4 × 2 × 2); scan voxels of 1 mm whose centres sit at
        // x = i − 0.5 mm, i.e. at grid coordinate g = (i − 0.5) / 2. Class 1 ramps as g / 3,
        // class 0 is 1 − g / 3 and class 2 a constant 0.6, so class 2 wins for g in (1.2, 1.8):
        // scan voxels 3 and 4, which no grid voxel's argmax holds.
        let grid = [4, 2, 2];
        let grid_to_world = DMat4::from_scale(DVec3::splat(2.0));
        let map = GridMapping {
            grid,
            grid_to_scan_voxel: DMat4::IDENTITY,
            grid_to_world,
        };
        let class = |f: &dyn Fn(f64) -> f64| {
            let data = (0..16).map(|v| f((v % 4) as f64) as f32).collect();
            ImageVolume::new(grid, data, grid_to_world).unwrap()
        };
        let classes = [
            class(&|g| 1.0 - g / 3.0),
            class(&|g| g / 3.0),
            class(&|_| 0.6),
        ];
        let affine = DMat4::from_translation(DVec3::new(-0.5, -0.5, -0.5));
        let dims = [9, 1, 1];
        let labels = probabilities_to_scan(&classes, &map, dims, affine);
        // Scan voxel 8 (g = 3.75) lies outside the grid: background.
        assert_eq!(labels.data, [0, 0, 0, 2, 2, 1, 1, 1, 0]);
        // Nearest neighbour of the grid's argmax (0, 0, 1, 1) has no class 2 at all.
        let argmax = Volume::new(
            grid,
            (0..16).map(|v| u16::from(v % 4 >= 2)).collect(),
            grid_to_world,
        )
        .unwrap();
        let nearest = labels_to_scan(&argmax, &map, dims, affine);
        assert_eq!(nearest.data, [0, 0, 0, 0, 1, 1, 1, 1, 0]);
    }

    /// A ramp f(i,j,k) = 2i − 3j + 0.5k + 1 is reproduced exactly by trilinear interpolation.
    fn ramp(dims: [usize; 3]) -> ImageVolume {
        let mut data = Vec::new();
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    data.push(2.0 * i as f32 - 3.0 * j as f32 + 0.5 * k as f32 + 1.0);
                }
            }
        }
        Volume::new(dims, data, oblique_affine()).unwrap()
    }

    #[test]
    fn trilinear_resampling_is_exact_on_a_linear_ramp() {
        let img = ramp([9, 7, 5]);
        let region = VoxelBox {
            lo: [1, 2, 0],
            hi: [7, 6, 4],
        };
        let map = GridMapping::new(&img, region, [13, 9, 3]).unwrap();
        let out = resample_image(&img, &map).unwrap();
        for k in 0..3 {
            for j in 0..9 {
                for i in 0..13 {
                    let p = map
                        .grid_to_scan_voxel
                        .transform_point3(DVec3::new(i as f64, j as f64, k as f64));
                    let expected = 2.0 * p.x - 3.0 * p.y + 0.5 * p.z + 1.0;
                    assert!((out.get(i, j, k) as f64 - expected).abs() < 1e-4);
                }
            }
        }
        // The grid's corners are the region's corner voxel centres, in world space too.
        assert!(
            (map.normalised_to_world(DVec3::splat(-1.0))
                - img.voxel_to_world(DVec3::new(1.0, 2.0, 0.0)))
            .length()
                < 1e-9
        );
        assert!(
            (map.normalised_to_world(DVec3::ONE) - img.voxel_to_world(DVec3::new(7.0, 6.0, 4.0)))
                .length()
                < 1e-9
        );
        let w = DVec3::new(-39.0, 10.0, 9.0);
        assert!((map.normalised_to_world(map.world_to_normalised(w)) - w).length() < 1e-9);
        let m = map.normalised_to_world_matrix();
        let q = DVec3::new(0.3, -0.7, 0.1);
        assert!((m.transform_point3(q) - map.normalised_to_world(q)).length() < 1e-9);
    }

    #[test]
    fn labels_resample_by_nearest_and_crop_with_margin() {
        let dims = [20, 10, 10];
        let mut labels = Volume::new(dims, vec![0u16; 2000], DMat4::IDENTITY).unwrap();
        for k in 3..6 {
            for j in 2..8 {
                for i in 5..15 {
                    let idx = labels.index(i, j, k);
                    labels.data[idx] = if i < 10 { 1 } else { 2 };
                }
            }
        }
        let bbox = VoxelBox::of_labels(&labels).unwrap();
        assert_eq!(
            bbox,
            VoxelBox {
                lo: [5, 2, 3],
                hi: [14, 7, 5]
            }
        );
        // 10% of extents 10, 6, 3 → margins 1, 1, 1 (rounded up).
        let grown = bbox.with_margin(0.1, dims);
        assert_eq!(
            grown,
            VoxelBox {
                lo: [4, 1, 2],
                hi: [15, 8, 6]
            }
        );
        let map = GridMapping::new(&labels, bbox, [10, 6, 3]).unwrap();
        let out = resample_labels(&labels, &map).unwrap();
        let ones = out.data.iter().filter(|&&l| l == 1).count();
        let twos = out.data.iter().filter(|&&l| l == 2).count();
        assert_eq!((ones, twos), (90, 90)); // identity-sized crop keeps every label
        assert_eq!(
            VoxelBox::of_labels(&Volume::new([2, 2, 2], vec![0u16; 8], DMat4::IDENTITY).unwrap()),
            None
        );
        assert!(
            GridMapping::new(
                &labels,
                VoxelBox {
                    lo: [0; 3],
                    hi: [20, 9, 9]
                },
                [4, 4, 4]
            )
            .is_err()
        );
        assert!(GridMapping::new(&labels, bbox, [1, 4, 4]).is_err());
    }

    #[test]
    fn z_normalisation() {
        let mut img = ramp([4, 4, 4]);
        normalise(&mut img, Normalisation::PerInstance);
        let n = img.data.len() as f64;
        let mean = img.data.iter().map(|&x| x as f64).sum::<f64>() / n;
        let var = img
            .data
            .iter()
            .map(|&x| (x as f64 - mean).powi(2))
            .sum::<f64>()
            / n;
        assert!(mean.abs() < 1e-5 && (var - 1.0).abs() < 1e-4);
        let mut flat = Volume::new([2, 2, 2], vec![5.0f32; 8], DMat4::IDENTITY).unwrap();
        normalise(&mut flat, Normalisation::PerInstance);
        assert!(flat.data.iter().all(|&x| x == 0.0));
        let mut ct = Volume::new([1, 1, 2], vec![40.0f32, -960.0], DMat4::IDENTITY).unwrap();
        normalise(
            &mut ct,
            Normalisation::Dataset {
                mean: 40.0,
                std: 500.0,
            },
        );
        assert_eq!(ct.data, vec![0.0, -2.0]);
    }

    #[test]
    fn a_ct_window_clips_and_maps_onto_minus_one_to_one() {
        let mut ct = Volume::new(
            [4, 1, 1],
            vec![-1024.0f32, -200.0, 200.0, 3000.0],
            DMat4::IDENTITY,
        )
        .unwrap();
        normalise(
            &mut ct,
            Normalisation::Window {
                lo: -200.0,
                hi: 600.0,
            },
        );
        assert_eq!(ct.data, vec![-1.0, -1.0, 0.0, 1.0]);
    }

    #[test]
    fn percentile_clipping_ignores_a_few_bright_outliers() {
        // 1000 voxels 0..999 plus ten of 1e6: clipped at the 99th percentile the outliers
        // take the clip value, and the z-score is that of the clipped values.
        let mut data: Vec<f32> = (0..1000).map(|v| v as f32).collect();
        data.extend([1e6f32; 10]);
        let mut clipped = data.clone();
        let mut sorted = data.clone();
        sorted.sort_by(f32::total_cmp);
        let (lo, hi) = (
            sorted[(0.01f64 * 1009.0).round() as usize],
            sorted[(0.99f64 * 1009.0).round() as usize],
        );
        assert!(hi < 1000.0);
        for x in &mut clipped {
            *x = x.clamp(lo, hi);
        }
        let n = clipped.len() as f64;
        let mean = clipped.iter().map(|&x| x as f64).sum::<f64>() / n;
        let std = (clipped
            .iter()
            .map(|&x| (x as f64 - mean).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        let mut img = Volume::new([1010, 1, 1], data.clone(), DMat4::IDENTITY).unwrap();
        normalise(&mut img, Normalisation::Percentiles { lo: 1.0, hi: 99.0 });
        for (out, x) in img.data.iter().zip(&clipped) {
            assert!((*out as f64 - (*x as f64 - mean) / std).abs() < 1e-5);
        }
        // A plain z-score lets the outliers squash the anatomy into a sliver near -0.1.
        let mut plain = Volume::new([1010, 1, 1], data, DMat4::IDENTITY).unwrap();
        normalise(&mut plain, Normalisation::PerInstance);
        assert!((plain.data[999] - plain.data[0]).abs() < 0.02);
        assert!((img.data[999] - img.data[0]).abs() > 3.0);
    }

    #[test]
    fn body_percentiles_do_not_depend_on_how_much_air_surrounds_the_body() {
        // A "body" of 1000 voxels, values 100..=199, in 1000 or in 9000 voxels of air (0). The
        // body's own mean and std, computed here, give its values in both; a plain percentile
        // normalisation scales the same body differently.
        let body: Vec<f32> = (0..1000).map(|v| (100 + v % 100) as f32).collect();
        let n = body.len() as f64;
        let mean = body.iter().map(|&x| x as f64).sum::<f64>() / n;
        let std = (body.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n).sqrt();
        let with_air = |air: usize, how: Normalisation| {
            let mut data = body.clone();
            data.extend(std::iter::repeat_n(0.0f32, air));
            let mut img = Volume::new([data.len(), 1, 1], data, DMat4::IDENTITY).unwrap();
            normalise(&mut img, how);
            img.data
        };
        let how = Normalisation::BodyPercentiles { lo: 0.0, hi: 100.0 };
        for air in [1000, 9000] {
            let out = with_air(air, how);
            for (o, x) in out.iter().zip(&body) {
                assert!(
                    (*o as f64 - (*x as f64 - mean) / std).abs() < 1e-4,
                    "air {air}"
                );
            }
            // Air is clipped to the body's lowest value (its 0th percentile here: 100).
            let floor = (100.0 - mean) / std;
            assert!(
                (out[1000] as f64 - floor).abs() < 1e-4,
                "air {air}: the air voxel"
            );
        }
        let plain = Normalisation::Percentiles { lo: 0.0, hi: 100.0 };
        let (a, b) = (with_air(1000, plain), with_air(9000, plain));
        assert!(
            (a[99] - a[0]) * 1.5 < b[99] - b[0],
            "{} vs {}",
            a[99] - a[0],
            b[99] - b[0]
        );
        // An almost empty volume (the body under 1 % of it) falls back to every voxel.
        let mut sparse = vec![0.0f32; 1000];
        sparse[0] = 50.0;
        let mut img = Volume::new([1000, 1, 1], sparse.clone(), DMat4::IDENTITY).unwrap();
        normalise(&mut img, how);
        let mut all = Volume::new([1000, 1, 1], sparse, DMat4::IDENTITY).unwrap();
        normalise(&mut all, plain);
        assert_eq!(img.data, all.data);
        assert!(
            Normalisation::BodyPercentiles { lo: 60.0, hi: 40.0 }
                .check()
                .is_err()
        );
    }

    #[test]
    fn bad_normalisation_parameters_are_named() {
        for bad in [
            Normalisation::Window { lo: 5.0, hi: 5.0 },
            Normalisation::Window {
                lo: f32::NAN,
                hi: 5.0,
            },
            Normalisation::Percentiles { lo: -1.0, hi: 99.0 },
            Normalisation::Percentiles {
                lo: 50.0,
                hi: 101.0,
            },
            Normalisation::Dataset {
                mean: 0.0,
                std: 0.0,
            },
        ] {
            assert!(bad.check().is_err(), "{bad:?}");
        }
        assert!(
            Normalisation::Percentiles { lo: 0.5, hi: 99.5 }
                .check()
                .is_ok()
        );
    }
}
