//! The network sees every scan in one orientation: its grid axes are the world's RAS axes,
//! whatever order the scan's voxels were stored in (RAS, LPS, LAS, permuted such as PIR, or
//! oblique). A scan stored LPS would otherwise show the network mirrored anatomy (its LV
//! where the RV belongs); an oblique one, rotated anatomy.
//!
//! This is the effect of nibabel's `as_closest_canonical` followed by a resampling of the
//! remaining obliqueness, done in one step: the grid is placed on a box in world millimetres
//! ([`WorldBox`]) and [`GridMapping::world_aligned`] maps it to the scan's voxels, so the
//! trilinear resampling the network input needs anyway also reorients. Everything predicted on
//! the grid (meshes, the segmentation) maps back through the same [`GridMapping`] into the
//! scan's own world and voxel grid.
//!
//! A scan already stored canonically (positive diagonal voxel axes, as the phantoms are) takes
//! the voxel-box path of [`GridMapping::new`] unchanged, so results on such scans are
//! bit-identical to before.

use super::Volume;
use super::preprocess::{GridMapping, PreprocessError, VoxelBox};
use glam::{DMat3, DMat4, DVec3};

/// An axis-aligned box in world coordinates (RAS mm): `lo` and `hi` are opposite corners with
/// `lo < hi` on every axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldBox {
    /// The corner with the smallest x, y, z (mm).
    pub lo: DVec3,
    /// The corner with the largest x, y, z (mm).
    pub hi: DVec3,
}

/// Why a box or a grid placement was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OrientationError {
    /// The text of a box is not six finite numbers with `lo < hi`.
    #[error(
        "box {text:?}: {reason}; give x0,y0,z0,x1,y1,z1 in world millimetres (RAS), with \
         x0 < x1, y0 < y1, z0 < z1"
    )]
    BadBox {
        /// The text as given.
        text: String,
        /// What was wrong with it.
        reason: String,
    },
    /// The box does not overlap the scan.
    #[error(
        "box from {lo:?} to {hi:?} mm does not overlap the scan, which covers {scan_lo:?} to \
         {scan_hi:?} mm (RAS)"
    )]
    OutsideScan {
        /// The box's low corner (mm).
        lo: [f64; 3],
        /// The box's high corner (mm).
        hi: [f64; 3],
        /// The scan's low corner (voxel centres, mm).
        scan_lo: [f64; 3],
        /// The scan's high corner (voxel centres, mm).
        scan_hi: [f64; 3],
    },
    /// The network grid needs at least two voxels per axis.
    #[error("network grid {0:?} needs at least 2 voxels per axis")]
    Grid([usize; 3]),
    /// The voxel region does not make a grid (empty, or not inside the scan).
    #[error(transparent)]
    Region(#[from] PreprocessError),
}

impl WorldBox {
    /// The bounding box of the voxel centres of `region` in `scan`'s world.
    pub fn of_voxels<T: Copy>(scan: &Volume<T>, region: VoxelBox) -> Self {
        Self::spanned(
            scan.affine,
            DVec3::from_array(region.lo.map(|v| v as f64)),
            DVec3::from_array(region.hi.map(|v| v as f64)),
        )
    }

    /// The axis-aligned box around the image of the box `lo`..`hi` under `affine` (its eight
    /// corners mapped; an affine map takes the box's extremes to corners).
    pub fn spanned(affine: DMat4, lo: DVec3, hi: DVec3) -> Self {
        let mut out = Self {
            lo: DVec3::splat(f64::INFINITY),
            hi: DVec3::splat(f64::NEG_INFINITY),
        };
        for corner in 0..8 {
            let p = DVec3::from_array(std::array::from_fn(|a| {
                if corner >> a & 1 == 1 { hi[a] } else { lo[a] }
            }));
            let w = affine.transform_point3(p);
            out.lo = out.lo.min(w);
            out.hi = out.hi.max(w);
        }
        out
    }

    /// Parses `x0,y0,z0,x1,y1,z1` (world mm, RAS), as `--roi` takes it. The corners may come
    /// in either order per axis; a box with no extent along an axis is refused.
    pub fn parse(text: &str) -> Result<Self, OrientationError> {
        let bad = |reason: String| OrientationError::BadBox {
            text: text.to_string(),
            reason,
        };
        let values = text
            .split(',')
            .map(|s| {
                let s = s.trim();
                s.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| bad(format!("{s:?} is not a finite number")))
            })
            .collect::<Result<Vec<f64>, _>>()?;
        if values.len() != 6 {
            return Err(bad(format!("{} numbers", values.len())));
        }
        let a = DVec3::new(values[0], values[1], values[2]);
        let b = DVec3::new(values[3], values[4], values[5]);
        let (lo, hi) = (a.min(b), a.max(b));
        if let Some(axis) = (0..3).find(|&k| hi[k] - lo[k] <= 0.0) {
            return Err(bad(format!("no extent along {}", ["x", "y", "z"][axis])));
        }
        Ok(Self { lo, hi })
    }

    /// The box's size along x, y, z (mm).
    pub fn extent(&self) -> DVec3 {
        self.hi - self.lo
    }

    /// Grown by `fraction` of its extent on every side (the paper's 10 % training margin).
    pub fn with_margin(self, fraction: f64) -> Self {
        let m = self.extent() * fraction.max(0.0);
        Self {
            lo: self.lo - m,
            hi: self.hi + m,
        }
    }

    /// The part of the box inside `other`, or `None` when they do not overlap with a positive
    /// extent along every axis.
    pub fn intersect(&self, other: &Self) -> Option<Self> {
        let lo = self.lo.max(other.lo);
        let hi = self.hi.min(other.hi);
        (lo.cmplt(hi).all()).then_some(Self { lo, hi })
    }
}

/// True when the voxel axes are the world's x, y, z in that order and direction (a positive
/// diagonal voxel-to-world matrix): the scan is already stored RAS, not oblique.
pub fn is_canonical(affine: DMat4) -> bool {
    let m = DMat3::from_mat4(affine);
    let scale = m
        .x_axis
        .length()
        .max(m.y_axis.length())
        .max(m.z_axis.length());
    let tol = 1e-9 * scale;
    (0..3).all(|c| {
        (0..3).all(|r| {
            let v = m.col(c)[r];
            if r == c { v > tol } else { v.abs() <= tol }
        })
    })
}

impl GridMapping {
    /// The network grid over `region` of `scan`, with its axes along the world's RAS axes:
    /// for a canonically stored scan exactly [`GridMapping::new`]; otherwise the grid spans
    /// the world bounding box of the region's voxel centres ([`WorldBox::of_voxels`]), so a
    /// scan stored LPS, permuted or oblique is seen in the same orientation as a RAS one.
    pub fn world_aligned<T: Copy>(
        scan: &Volume<T>,
        region: VoxelBox,
        grid: [usize; 3],
    ) -> Result<Self, OrientationError> {
        if is_canonical(scan.affine) {
            return Ok(Self::new(scan, region, grid)?);
        }
        Self::of_world_box(scan, WorldBox::of_voxels(scan, region), grid)
    }

    /// The network grid over `world` (RAS axes, align_corners: the grid's first and last
    /// voxel centres on the box's corners). The part of the box outside the scan samples the
    /// scan's border (the resampling clamps).
    pub fn of_world_box<T: Copy>(
        scan: &Volume<T>,
        world: WorldBox,
        grid: [usize; 3],
    ) -> Result<Self, OrientationError> {
        if grid.iter().any(|&n| n < 2) {
            return Err(OrientationError::Grid(grid));
        }
        let scan_box = WorldBox::of_voxels(scan, VoxelBox::all(scan.dims));
        // A scan one voxel thick along an axis has no extent there; compare with a voxel's
        // size of slack so such a scan still overlaps a box through it.
        let slack = scan.spacing().max_element();
        let grown = WorldBox {
            lo: scan_box.lo - DVec3::splat(slack),
            hi: scan_box.hi + DVec3::splat(slack),
        };
        if world.intersect(&grown).is_none() {
            return Err(OrientationError::OutsideScan {
                lo: world.lo.to_array(),
                hi: world.hi.to_array(),
                scan_lo: scan_box.lo.to_array(),
                scan_hi: scan_box.hi.to_array(),
            });
        }
        let n = DVec3::from_array(grid.map(|n| (n - 1) as f64));
        let grid_to_world =
            DMat4::from_translation(world.lo) * DMat4::from_scale(world.extent() / n);
        Ok(Self {
            grid,
            grid_to_scan_voxel: scan.affine.inverse() * grid_to_world,
            grid_to_world,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_parses_in_either_corner_order_and_refuses_nonsense() {
        let b = WorldBox::parse("10, -5,3,-10,5,30").unwrap();
        assert_eq!(b.lo, DVec3::new(-10.0, -5.0, 3.0));
        assert_eq!(b.hi, DVec3::new(10.0, 5.0, 30.0));
        for bad in [
            "1,2,3,4,5",
            "1,2,3,4,5,6,7",
            "1,2,3,1,5,6",
            "a,2,3,4,5,6",
            "1,2,3,4,5,NaN",
        ] {
            assert!(WorldBox::parse(bad).is_err(), "{bad} accepted");
        }
    }

    #[test]
    fn canonical_means_positive_diagonal() {
        assert!(is_canonical(DMat4::from_scale(DVec3::new(0.7, 0.7, 2.5))));
        assert!(!is_canonical(DMat4::from_scale(DVec3::new(
            -0.7, -0.7, 2.5
        ))));
        let permuted = DMat4::from_cols_array(&[
            0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0,
        ]);
        assert!(!is_canonical(permuted));
    }

    /// An LPS-stored scan (x and y axes reversed): the world-aligned grid visits the same
    /// world points as the grid of the same scan stored RAS, and its axes run along +x, +y.
    #[test]
    fn an_lps_scan_gets_the_grid_of_its_ras_twin() {
        let dims = [5, 4, 3];
        let ras = Volume::new(
            dims,
            vec![0f32; 60],
            DMat4::from_translation(DVec3::new(-2.0, -1.5, 0.0))
                * DMat4::from_scale(DVec3::new(1.0, 1.0, 2.0)),
        )
        .unwrap();
        let lps_affine = DMat4::from_translation(DVec3::new(2.0, 1.5, 0.0))
            * DMat4::from_scale(DVec3::new(-1.0, -1.0, 2.0));
        let lps = Volume::new(dims, vec![0f32; 60], lps_affine).unwrap();
        let grid = [3, 3, 3];
        let a = GridMapping::world_aligned(&ras, VoxelBox::all(dims), grid).unwrap();
        let b = GridMapping::world_aligned(&lps, VoxelBox::all(dims), grid).unwrap();
        assert!(a.grid_to_world.abs_diff_eq(b.grid_to_world, 1e-12));
        // Grid x runs along world +x in both; in the LPS scan that is voxel −i.
        let step = b.grid_to_scan_voxel.transform_vector3(DVec3::X);
        assert!(step.x < 0.0 && step.y.abs() < 1e-12 && step.z.abs() < 1e-12);
    }
}
