//! Physical-space preprocessing: the network sees a box in millimetres at one isotropic
//! spacing, sampled through an anti-aliasing filter.
//!
//! The first models stretched whatever region they were given onto their grid axis by axis
//! ([`Resampling::Stretch`]): a 357 × 448 × 91 mm cardiac MR slab became a 32³ cube, so the
//! network saw anatomy squashed by 5× along one axis and never the same shape twice; and
//! point samples 14 mm apart on 0.7 mm voxels alias noise and thin structures into the input.
//! [`Resampling::Isotropic`] grows the region to the grid's aspect (the grid spacing is the
//! same in x, y and z, so a heart looks like a heart at any field of view), fills what lies
//! outside the scan with the scan's lowest value instead of smearing its border slices
//! outward, and averages every grid voxel over its footprint (a box filter by supersampling:
//! it works for any mapping, oblique included, where a separable Gaussian on the scan would
//! need the scan's axes to be the grid's).

use super::orientation::{OrientationError, WorldBox};
use super::preprocess::{GridMapping, PreprocessError, linear, resample_image, trilinear};
use super::{ImageVolume, Volume};
use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// How a region of a scan becomes the network's input grid.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Resampling {
    /// The region stretched onto the grid axis by axis, trilinear point samples, the scan's
    /// border voxels extended outward: how the first shipped models were trained (and what a
    /// weights file without this field means).
    #[default]
    Stretch,
    /// The region's box grown about its centre to the grid's aspect (one spacing in mm along
    /// every axis), box-filtered samples, the scan's minimum outside it.
    Isotropic,
}

impl Resampling {
    /// The network grid over the world box `world` of `scan` (the whole scan, a user's box or
    /// a found organ's box with its margin), axes along RAS: the box itself for
    /// [`Resampling::Stretch`], grown to the grid's aspect for [`Resampling::Isotropic`].
    pub fn mapping<T: Copy>(
        self,
        scan: &Volume<T>,
        world: WorldBox,
        grid: [usize; 3],
    ) -> Result<GridMapping, OrientationError> {
        let world = match self {
            Resampling::Stretch => world,
            Resampling::Isotropic => world.isotropic(grid),
        };
        GridMapping::of_world_box(scan, world, grid)
    }

    /// `image` on `map`'s grid: trilinear point samples for [`Resampling::Stretch`], the
    /// anti-aliased [`resample_image_filtered`] for [`Resampling::Isotropic`].
    ///
    /// # Errors
    ///
    /// `PreprocessError::Grid` when the grid's affine is singular.
    pub fn resample(
        self,
        image: &ImageVolume,
        map: &GridMapping,
    ) -> Result<ImageVolume, PreprocessError> {
        match self {
            Resampling::Stretch => resample_image(image, map),
            Resampling::Isotropic => resample_image_filtered(image, map),
        }
    }
}

/// Most sub-samples per grid axis of the anti-aliasing filter: beyond 8 (512 per grid voxel)
/// the cost grows faster than the aliasing left.
pub const MAX_SUBSAMPLES: usize = 8;

impl WorldBox {
    /// Grown about its centre so that `grid` (align-corners) has the same spacing along every
    /// axis: the largest of `extent / (n − 1)` over the axes, kept on all three.
    pub fn isotropic(self, grid: [usize; 3]) -> Self {
        let steps = DVec3::from_array(grid.map(|n| n.saturating_sub(1).max(1) as f64));
        let spacing = (self.extent() / steps).max_element();
        let half = steps * spacing * 0.5;
        let centre = (self.lo + self.hi) * 0.5;
        Self {
            lo: centre - half,
            hi: centre + half,
        }
    }
}

/// `image` resampled onto `map`'s grid by [`Resampling::Isotropic`]'s filter: every grid
/// voxel is the mean of `n_x · n_y · n_z` trilinear samples spread evenly over its footprint,
/// `n_a` the grid step along axis `a` measured in scan voxels (rounded up, 1 to
/// [`MAX_SUBSAMPLES`]); a sample more than half a voxel outside the scan takes the scan's
/// minimum (air in CT, no signal in MR).
///
/// # Errors
///
/// `PreprocessError::Grid` when the grid's affine is singular.
pub fn resample_image_filtered(
    image: &ImageVolume,
    map: &GridMapping,
) -> Result<ImageVolume, PreprocessError> {
    let pad = image.data.iter().copied().fold(f32::INFINITY, f32::min);
    let pad = if pad.is_finite() { pad } else { 0.0 };
    let step = DMat3::from_mat4(map.grid_to_scan_voxel);
    let counts = subsample_counts(&step);
    match scan_axes(&step) {
        Some(axes) => map.volume(separable_box(image, map, counts, axes, pad)),
        None => map.volume(supersampled_box(image, map, counts, pad)),
    }
}

/// Sub-samples per grid axis: the grid step along it measured in scan voxels (`step`'s
/// columns), rounded up, 1 to [`MAX_SUBSAMPLES`].
fn subsample_counts(step: &DMat3) -> [usize; 3] {
    std::array::from_fn(|a| {
        let reach = step.col(a).abs().max_element();
        (reach.ceil() as usize).clamp(1, MAX_SUBSAMPLES)
    })
}

/// Offset of sub-sample `i` of `n` from its footprint's centre, in grid steps.
fn subsample(i: usize, n: usize) -> f64 {
    (i as f64 + 0.5) / n as f64 - 0.5
}

/// Whether a coordinate lies inside an axis of `n` voxels, or less than half a voxel out.
fn inside_axis(x: f64, n: usize) -> bool {
    x >= -0.5 && x <= n as f64 - 0.5
}

/// For each grid axis, the one scan axis it steps along, when the grid's axes are the
/// scan's (up to order and sign: every crop without rotation of a scan read canonically or
/// stored in any axis order); `None` for an oblique grid.
fn scan_axes(step: &DMat3) -> Option<[usize; 3]> {
    let size = step.abs().to_cols_array().into_iter().fold(0.0, f64::max);
    let mut axes = [0; 3];
    for (a, axis) in axes.iter_mut().enumerate() {
        let col = step.col(a);
        let mut on = (0..3).filter(|&b| col[b].abs() > 1e-9 * size);
        *axis = on.next()?;
        if on.next().is_some() {
            return None;
        }
    }
    (axes[0] != axes[1] && axes[1] != axes[2] && axes[0] != axes[2]).then_some(axes)
}

/// The filter for an oblique grid: every sub-sample interpolated on its own.
fn supersampled_box(
    image: &ImageVolume,
    map: &GridMapping,
    counts: [usize; 3],
    pad: f32,
) -> Vec<f32> {
    let step = DMat3::from_mat4(map.grid_to_scan_voxel);
    let mut offsets = Vec::with_capacity(counts.iter().product());
    for s in 0..counts[2] {
        for r in 0..counts[1] {
            for q in 0..counts[0] {
                offsets.push(
                    step * DVec3::new(
                        subsample(q, counts[0]),
                        subsample(r, counts[1]),
                        subsample(s, counts[2]),
                    ),
                );
            }
        }
    }
    let inside = |p: DVec3| (0..3).all(|a| inside_axis(p[a], image.dims[a]));
    let inv = 1.0 / offsets.len() as f64;
    let [nx, ny, _] = map.grid;
    let mut out = vec![0f32; map.grid.iter().product()];
    crate::model::parallel::for_each_chunk(&mut out, nx * ny, |k, slice| {
        for (index, value) in slice.iter_mut().enumerate() {
            let voxel = DVec3::new((index % nx) as f64, (index / nx) as f64, k as f64);
            let centre = map.grid_to_scan_voxel.transform_point3(voxel);
            let sum: f64 = offsets
                .iter()
                .map(|&o| {
                    let p = centre + o;
                    if inside(p) {
                        trilinear(image, p) as f64
                    } else {
                        pad as f64
                    }
                })
                .sum();
            *value = (sum * inv) as f32;
        }
    });
    out
}

/// What one grid voxel's sub-samples put on the voxels of one scan axis: trilinear
/// interpolation is a product of linear ones and "inside the scan" a product of per-axis
/// tests, so the sum over all `n_x · n_y · n_z` sub-samples is the product of three sums of
/// linear weights. The same filter as [`supersampled_box`], at a fraction of the reads.
struct AxisFilter {
    /// The first scan voxel with a weight.
    first: usize,
    /// Summed weights of voxels `first..first + weights.len()`.
    weights: Vec<f64>,
    /// Sub-samples inside the scan along this axis.
    inside: usize,
}

impl AxisFilter {
    /// The filter of a grid voxel whose footprint along a scan axis of `n` voxels is centred
    /// at `centre`, one grid step (`step` scan voxels, signed) wide, with `count` sub-samples.
    fn new(centre: f64, step: f64, count: usize, n: usize) -> Self {
        let points: Vec<f64> = (0..count)
            .map(|q| centre + step * subsample(q, count))
            .filter(|&x| inside_axis(x, n))
            .collect();
        let taps: Vec<[(usize, f64); 2]> = points.iter().map(|&x| linear(n, x)).collect();
        let first = taps.iter().map(|t| t[0].0).min().unwrap_or(0);
        let last = taps.iter().map(|t| t[1].0).max().unwrap_or(0);
        let mut weights = vec![0.0; last + 1 - first];
        for &(i, w) in taps.iter().flatten() {
            weights[i - first] += w;
        }
        Self {
            first,
            weights,
            inside: points.len(),
        }
    }
}

/// [`supersampled_box`] for a grid whose axes are the scan's (`axes[a]`: the scan axis of
/// grid axis `a`), computed axis by axis.
fn separable_box(
    image: &ImageVolume,
    map: &GridMapping,
    counts: [usize; 3],
    axes: [usize; 3],
    pad: f32,
) -> Vec<f32> {
    let m = map.grid_to_scan_voxel;
    // Per grid axis, per grid index: the filter along the scan axis that grid axis steps.
    let filters: [Vec<AxisFilter>; 3] = std::array::from_fn(|a| {
        let (b, step) = (axes[a], m.col(a)[axes[a]]);
        (0..map.grid[a])
            .map(|i| {
                let centre = step * i as f64 + m.w_axis[b];
                AxisFilter::new(centre, step, counts[a], image.dims[b])
            })
            .collect()
    });
    let total = counts.iter().product::<usize>() as f64;
    let [nx, ny, _] = map.grid;
    let [dx, dy, _] = image.dims;
    let mut out = vec![0f32; map.grid.iter().product()];
    crate::model::parallel::for_each_chunk(&mut out, nx * ny, |k, slice| {
        for (index, value) in slice.iter_mut().enumerate() {
            let grid = [index % nx, index / nx, k];
            // The filter along each scan axis (x, y, z of the scan).
            let mut along: [&AxisFilter; 3] = [&filters[0][0]; 3];
            for a in 0..3 {
                along[axes[a]] = &filters[a][grid[a]];
            }
            let [fx, fy, fz] = along;
            let mut sum = 0.0f64;
            for (z, wz) in fz.weights.iter().enumerate() {
                for (y, wy) in fy.weights.iter().enumerate() {
                    let row = ((fz.first + z) * dy + fy.first + y) * dx + fx.first;
                    let values = &image.data[row..row + fx.weights.len()];
                    let line: f64 = values
                        .iter()
                        .zip(&fx.weights)
                        .map(|(&v, w)| v as f64 * w)
                        .sum();
                    sum += wz * wy * line;
                }
            }
            let inside = (fx.inside * fy.inside * fz.inside) as f64;
            *value = ((sum + pad as f64 * (total - inside)) / total) as f32;
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::preprocess::VoxelBox;
    use glam::DMat4;

    #[test]
    fn an_isotropic_box_keeps_the_region_and_has_one_spacing() {
        let b = WorldBox {
            lo: DVec3::new(-10.0, 0.0, 5.0),
            hi: DVec3::new(30.0, 10.0, 15.0),
        };
        let iso = b.isotropic([32, 32, 16]);
        let spacing = iso.extent() / DVec3::new(31.0, 31.0, 15.0);
        assert!((spacing.x - spacing.y).abs() < 1e-12 && (spacing.x - spacing.z).abs() < 1e-12);
        assert!((spacing.x - 40.0 / 31.0).abs() < 1e-12);
        assert!(iso.lo.cmple(b.lo).all() && iso.hi.cmpge(b.hi).all());
        assert!(((iso.lo + iso.hi) - (b.lo + b.hi)).length() < 1e-12);
    }

    /// A checkerboard at the scan's Nyquist frequency is pure aliasing for a grid 4× coarser:
    /// point samples land on one colour and return ±1, the filtered samples its mean 0.
    #[test]
    fn downsampling_a_checkerboard_averages_it_instead_of_aliasing() {
        let n = 33;
        let mut data = Vec::new();
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    data.push(if (i + j + k) % 2 == 0 { 1.0f32 } else { -1.0 });
                }
            }
        }
        let scan = Volume::new([n; 3], data, DMat4::IDENTITY).unwrap();
        let map = GridMapping::new(&scan, VoxelBox::all(scan.dims), [9; 3]).unwrap();
        let point = resample_image(&scan, &map).unwrap();
        assert!(point.data.iter().all(|&v| v.abs() == 1.0));
        let filtered = resample_image_filtered(&scan, &map).unwrap();
        // 4 sub-samples per axis over 4 voxels: the trilinear samples at quarter offsets
        // average to exactly 0 away from the border.
        let worst = (1..8)
            .flat_map(|k| (1..8).flat_map(move |j| (1..8).map(move |i| (i, j, k))))
            .map(|(i, j, k)| filtered.get(i, j, k).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-5, "largest filtered value inside {worst}");
    }

    #[test]
    fn outside_the_scan_is_the_scans_minimum_not_its_border() {
        // A ramp 10..=19 along x; the grid reaches 10 voxels beyond each end.
        let data: Vec<f32> = (0..10 * 2 * 2).map(|v| 10.0 + (v % 10) as f32).collect();
        let scan = Volume::new([10, 2, 2], data, DMat4::IDENTITY).unwrap();
        let world = WorldBox {
            lo: DVec3::new(-10.0, 0.0, 0.0),
            hi: DVec3::new(19.0, 1.0, 1.0),
        };
        let map = GridMapping::of_world_box(&scan, world, [30, 2, 2]).unwrap();
        let out = resample_image_filtered(&scan, &map).unwrap();
        assert_eq!(out.get(0, 0, 0), 10.0); // far left: the minimum 10 (here also the border)
        assert_eq!(out.get(29, 0, 0), 10.0); // far right: the minimum, not the border's 19
        assert!((out.get(15, 0, 0) - 15.0).abs() < 1e-5); // inside: the ramp itself
    }

    /// On an oblique grid the filter still averages over the footprint: a constant scan
    /// stays constant wherever the grid lies inside it.
    #[test]
    fn a_constant_scan_stays_constant_on_an_oblique_coarse_grid() {
        let scan = Volume::new([40; 3], vec![7.5f32; 40 * 40 * 40], DMat4::IDENTITY).unwrap();
        let map = GridMapping::new(
            &scan,
            VoxelBox {
                lo: [8; 3],
                hi: [31; 3],
            },
            [5; 3],
        )
        .unwrap()
        .transformed(
            &scan,
            DMat3::from_axis_angle(DVec3::new(1.0, 2.0, 3.0).normalize(), 0.4),
            DVec3::new(1.5, -2.0, 0.5),
        );
        let out = resample_image_filtered(&scan, &map).unwrap();
        assert!(out.data.iter().all(|&v| (v - 7.5).abs() < 1e-5));
    }

    /// The separable filter equals sub-sampling every point, on grids whose axes are the
    /// scan's in another order and sign, reaching past the scan (its minimum there), with
    /// 1 to 8 sub-samples per axis; a rotated grid is left to the point-by-point filter.
    #[test]
    fn the_separable_filter_is_the_supersampled_one_on_axis_aligned_grids() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let dims = [23, 17, 11];
        let data: Vec<f32> = (0..dims.iter().product::<usize>())
            .map(|_| rng.random_range(-100.0f32..300.0))
            .collect();
        // Stored "AIL"-like: voxel axes permuted and flipped against RAS, anisotropic.
        let affine = DMat4::from_cols(
            glam::DVec4::new(0.0, -0.7, 0.0, 0.0),
            glam::DVec4::new(0.0, 0.0, -1.1, 0.0),
            glam::DVec4::new(-0.9, 0.0, 0.0, 0.0),
            glam::DVec4::new(10.0, 20.0, 5.0, 1.0),
        );
        let scan = Volume::new(dims, data, affine).unwrap();
        let whole = WorldBox::of_voxels(&scan, VoxelBox::all(dims));
        for (grid, grow) in [
            ([4, 5, 3], 0.3),
            ([9, 9, 9], 0.0),
            ([2, 3, 2], 1.0),
            ([30, 4, 6], 0.1),
        ] {
            let world = whole.with_margin(grow);
            let map = Resampling::Isotropic.mapping(&scan, world, grid).unwrap();
            let step = DMat3::from_mat4(map.grid_to_scan_voxel);
            let axes = scan_axes(&step).expect("an axis-aligned grid");
            assert_eq!(
                axes,
                [2, 0, 1],
                "RAS x is the scan's third axis, y its first, z its second"
            );
            let counts = subsample_counts(&step);
            let pad = scan.data.iter().copied().fold(f32::INFINITY, f32::min);
            let fast = separable_box(&scan, &map, counts, axes, pad);
            let slow = supersampled_box(&scan, &map, counts, pad);
            let worst = fast
                .iter()
                .zip(&slow)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(
                worst < 1e-3,
                "grid {grid:?}, counts {counts:?}: largest difference {worst}"
            );
            if grow >= 1.0 {
                // The box doubled: its corner voxel lies wholly outside the scan.
                assert!((fast[0] - pad).abs() < 1e-3 && (slow[0] - pad).abs() < 1e-3);
            }
        }
        let rotated = GridMapping::new(&scan, VoxelBox::all(dims), [5; 3])
            .unwrap()
            .transformed(&scan, DMat3::from_axis_angle(DVec3::Z, 0.3), DVec3::ZERO);
        assert_eq!(
            scan_axes(&DMat3::from_mat4(rotated.grid_to_scan_voxel)),
            None
        );
    }
}
