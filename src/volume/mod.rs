//! `Volume`: a 3D grid of voxels and the affine that maps voxel indices to world coordinates
//! (RAS millimetres, as nibabel reports them); reading it from NIfTI, NRRD and MetaImage,
//! writing NIfTI, and preprocessing it for the network.
//!
//! Reading is layered so that no module imports one above it: `read` (format detection and
//! dispatch) → the readers `nifti`, `nrrd`, `metaimage` → the shared kit `decode` and
//! `text_header` → the vocabulary `scan` and `error`.

use glam::{DMat3, DMat4, DVec3};

pub mod archive;
mod decode;
use decode::VoxelValue;
use preprocess::VoxelBox;
pub mod dicom;
pub mod error;
pub mod metaimage;
pub mod nifti;
pub mod nrrd;
pub mod orientation;
pub mod physical;
pub mod preprocess;
pub mod read;
pub mod scan;
mod text_header;

pub use error::{GridError, VolumeError};
pub use nifti::{NiftiVoxel, WriteOptions, read_nifti, write_nifti, write_nifti_path};
pub use read::{
    read_labels_path, read_volume, read_volume_files, read_volume_path, read_volume_with,
};
pub use scan::{ByteOrder, DataFiles, Datatype, Format, ReadOptions, ScanFile, ScanInfo};

/// Voxels in x-fastest order (NIfTI's): index = i + nx·(j + ny·k).
#[derive(Clone, Debug, PartialEq)]
pub struct Volume<T> {
    /// (nx, ny, nz): voxels along the i, j, k axes, each at least 1.
    pub dims: [usize; 3],
    /// nx·ny·nz voxels, i fastest, then j, then k.
    pub data: Vec<T>,
    /// Voxel (i, j, k) → world (RAS mm). Columns 0..3 are the voxel axes scaled by the
    /// spacing; column 3 is the world position of voxel (0, 0, 0)'s centre.
    pub affine: DMat4,
}

/// An image: intensities as f32 (after a NIfTI's scl_slope / scl_inter), e.g. CT in HU.
pub type ImageVolume = Volume<f32>;
/// A label map: 0 is background, 1.. the organ's parts (as u16, so every label fits).
pub type LabelVolume = Volume<u16>;

impl<T: Copy> Volume<T> {
    /// A volume, if `data` has exactly nx·ny·nz voxels and the affine is finite and invertible
    /// (its voxel axes span 3D space, tested scale-free: `normalised_determinant`).
    ///
    /// # Errors
    ///
    /// The `GridError` naming which of the two does not hold.
    pub fn new(dims: [usize; 3], data: Vec<T>, affine: DMat4) -> Result<Self, GridError> {
        let count = dims
            .iter()
            .try_fold(1usize, |n, &d| n.checked_mul(d))
            .ok_or(GridError::Overflow { dims })?;
        if dims.contains(&0) {
            return Err(GridError::ZeroSize { dims });
        }
        if data.len() != count {
            return Err(GridError::WrongCount {
                dims,
                found: data.len(),
                needed: count,
            });
        }
        if !affine_is_invertible(affine) {
            return Err(GridError::SingularAffine);
        }
        Ok(Self { dims, data, affine })
    }

    /// Number of voxels, nx·ny·nz.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Whether there are no voxels (never, for a volume made by `new`).
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Position of voxel (i, j, k) in `data`: i + nx·(j + ny·k).
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.dims[0] * (j + self.dims[1] * k)
    }

    /// Voxel (i, j, k); panics outside the grid, as slice indexing does.
    pub fn get(&self, i: usize, j: usize, k: usize) -> T {
        self.data[self.index(i, j, k)]
    }

    /// Volume of one voxel in mm³.
    pub fn voxel_volume_mm3(&self) -> f64 {
        DMat3::from_mat4(self.affine).determinant().abs()
    }

    /// Voxel size along each voxel axis (mm): the lengths of the affine's first three columns.
    pub fn spacing(&self) -> DVec3 {
        DVec3::new(
            self.affine.x_axis.truncate().length(),
            self.affine.y_axis.truncate().length(),
            self.affine.z_axis.truncate().length(),
        )
    }

    /// Continuous voxel coordinates (voxel centres at integers) → world (RAS mm).
    pub fn voxel_to_world(&self, voxel: DVec3) -> DVec3 {
        self.affine.transform_point3(voxel)
    }

    /// World (RAS mm) → continuous voxel coordinates, the inverse of `voxel_to_world`.
    pub fn world_to_voxel(&self, world: DVec3) -> DVec3 {
        self.affine.inverse().transform_point3(world)
    }

    /// Whether the affine mirrors space (negative determinant): meshes built in voxel space
    /// must then have their winding flipped to stay outward in world space.
    pub fn is_mirroring(&self) -> bool {
        DMat3::from_mat4(self.affine).determinant() < 0.0
    }

    /// Axis codes as nibabel's `aff2axcodes`, e.g. "RAS": for each voxel axis, the world
    /// direction (R/L, A/P, S/I) it points to most. As in nibabel's `io_orientation`, the
    /// axes are first replaced by the closest orthogonal ones (polar decomposition), then
    /// assigned greedily, the most decisive axis (largest component) first, each world axis
    /// used once; so sheared and oblique affines get nibabel's answer.
    pub fn orientation_code(&self) -> String {
        let m = DMat3::from_mat4(self.affine);
        let unit = |c: DVec3| if c.length() > 0.0 { c / c.length() } else { c };
        let normalised = DMat3::from_cols(unit(m.x_axis), unit(m.y_axis), unit(m.z_axis));
        let r = polar_orthogonal(normalised).unwrap_or(normalised);
        let cols = [r.x_axis, r.y_axis, r.z_axis];
        let mut order = [0usize, 1, 2];
        // Stable sort by decreasing largest squared component (numpy's argsort, kind=stable).
        order.sort_by(|&a, &b| {
            cols[b]
                .abs()
                .max_element()
                .powi(2)
                .total_cmp(&cols[a].abs().max_element().powi(2))
        });
        let mut used = [false; 3];
        let mut letters = ['?'; 3];
        for in_axis in order {
            let col = cols[in_axis];
            // Largest remaining world component (the first one on ties, as numpy's argmax).
            let (axis, _) = (0..3)
                .filter(|&a| !used[a])
                .map(|a| (a, col[a].abs()))
                .fold(
                    (usize::MAX, -1.0),
                    |best, c| if c.1 > best.1 { c } else { best },
                );
            let Some(slot) = used.get_mut(axis) else {
                break;
            };
            *slot = true;
            letters[in_axis] = match (axis, col[axis] >= 0.0) {
                (0, true) => 'R',
                (0, false) => 'L',
                (1, true) => 'A',
                (1, false) => 'P',
                (2, true) => 'S',
                _ => 'I',
            };
        }
        letters.iter().collect()
    }

    /// A volume of the same grid with other voxel values.
    ///
    /// # Errors
    ///
    /// `GridError::WrongCount` when `data` does not have one value per voxel.
    pub fn with_data<U: Copy>(&self, data: Vec<U>) -> Result<Volume<U>, GridError> {
        Volume::new(self.dims, data, self.affine)
    }

    /// The voxels of `region` (inclusive, as [`VoxelBox`] is), in the same world: the affine's
    /// origin moves to the region's first voxel, the axes are kept. `None` when the region is
    /// empty or leaves the grid.
    pub fn sub_volume(&self, region: &VoxelBox) -> Option<Volume<T>> {
        let VoxelBox { lo, hi } = *region;
        if (0..3).any(|a| lo[a] > hi[a] || hi[a] >= self.dims[a]) {
            return None;
        }
        let dims = [0, 1, 2].map(|a| hi[a] - lo[a] + 1);
        let mut data = Vec::with_capacity(dims.iter().product());
        for k in lo[2]..=hi[2] {
            for j in lo[1]..=hi[1] {
                let row = self.index(lo[0], j, k);
                data.extend_from_slice(&self.data[row..row + dims[0]]);
            }
        }
        let origin = self.voxel_to_world(DVec3::from_array(lo.map(|v| v as f64)));
        let mut affine = self.affine;
        affine.w_axis = origin.extend(1.0);
        Volume::new(dims, data, affine).ok()
    }
}

/// Whether a voxel → world affine is finite and invertible, tested scale-free
/// (`normalised_determinant` above 1e-12): what [`Volume::new`] requires of every volume, so
/// a 50 nm voxel is as usable as a 1 mm one, and axes that do not span 3D space are refused.
pub fn affine_is_invertible(affine: DMat4) -> bool {
    let det = normalised_determinant(DMat3::from_mat4(affine));
    affine.is_finite() && det.is_finite() && det.abs() > 1e-12
}

/// det(M) / (|c0|·|c1|·|c2|): ±1 for orthogonal columns, 0 for columns that do not span 3D
/// space, whatever their lengths — so a 10 µm voxel is as invertible as a 1 mm one. NaN for
/// a zero or non-finite column (every comparison with it fails, so it is refused).
pub(crate) fn normalised_determinant(m: DMat3) -> f64 {
    let norm = m.x_axis.length() * m.y_axis.length() * m.z_axis.length();
    if norm > 0.0 && norm.is_finite() {
        m.determinant() / norm
    } else {
        f64::NAN
    }
}

/// The orthogonal factor of the polar decomposition (the rotation or reflection closest to
/// `m`), by Newton's iteration X ← (X + X⁻ᵀ)/2; `None` for a singular or non-finite `m`.
pub(crate) fn polar_orthogonal(m: DMat3) -> Option<DMat3> {
    if !m.is_finite() || m.determinant().abs() < 1e-300 {
        return None;
    }
    let mut x = m;
    for _ in 0..100 {
        let next = (x + x.inverse().transpose()) * 0.5;
        if !next.is_finite() {
            return None;
        }
        let change = (next - x)
            .to_cols_array()
            .iter()
            .fold(0.0f64, |a, v| a.max(v.abs()));
        x = next;
        if change < 1e-15 {
            break;
        }
    }
    Some(x)
}

impl Volume<f32> {
    /// The distinct values and their voxel counts, ascending, when every voxel holds an
    /// integer and there are at most `max_distinct` of them (i.e. it looks like a label map).
    pub fn label_values(&self, max_distinct: usize) -> Option<Vec<(f32, usize)>> {
        let mut counts: std::collections::BTreeMap<i64, usize> = std::collections::BTreeMap::new();
        for &v in &self.data {
            if v.fract() != 0.0 || !v.is_finite() {
                return None;
            }
            *counts.entry(v as i64).or_default() += 1;
            if counts.len() > max_distinct {
                return None;
            }
        }
        Some(counts.into_iter().map(|(v, n)| (v as f32, n)).collect())
    }

    /// The same grid as u16 labels, refusing (and naming) the first value that is not an
    /// integer in 0..=65535, so that a probability map or a CT is never silently truncated.
    ///
    /// # Errors
    ///
    /// `VolumeError::NotLabels` with the first such voxel and why.
    pub fn to_labels(&self) -> Result<Volume<u16>, VolumeError> {
        let mut data = Vec::with_capacity(self.data.len());
        for (index, &value) in self.data.iter().enumerate() {
            let label = u16::from_sample(value).map_err(|reason| VolumeError::NotLabels {
                index: voxel_ijk(self.dims, index),
                value,
                reason,
            })?;
            data.push(label);
        }
        Ok(Volume {
            dims: self.dims,
            data,
            affine: self.affine,
        })
    }
}

/// (i, j, k) of position `index` in x-fastest order: the inverse of `Volume::index`.
pub(crate) fn voxel_ijk(dims: [usize; 3], index: usize) -> [usize; 3] {
    let nx = dims[0].max(1);
    let ny = dims[1].max(1);
    [index % nx, (index / nx) % ny, index / nx.saturating_mul(ny)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lps_affine_gives_lps_code_and_mirrors() {
        let affine = DMat4::from_cols_array(&[
            -1.0, 0.0, 0.0, 0.0, 0.0, -2.0, 0.0, 0.0, 0.0, 0.0, 3.0, 0.0, 10.0, 20.0, 30.0, 1.0,
        ]);
        let v = Volume::new([2, 3, 4], vec![0u16; 24], affine).unwrap();
        assert_eq!(v.orientation_code(), "LPS");
        assert!(!v.is_mirroring()); // two flips
        assert_eq!(v.spacing(), DVec3::new(1.0, 2.0, 3.0));
        assert_eq!(
            v.voxel_to_world(DVec3::new(1.0, 1.0, 1.0)),
            DVec3::new(9.0, 18.0, 33.0)
        );
        assert!((v.world_to_voxel(DVec3::new(9.0, 18.0, 33.0)) - DVec3::ONE).length() < 1e-12);
        assert_eq!(v.index(1, 2, 3), 1 + 2 * (2 + 3 * 3));
    }

    #[test]
    fn a_sub_volume_keeps_each_voxel_at_its_world_position() {
        let affine = DMat4::from_cols_array(&[
            -1.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 3.0, 0.0, 10.0, 20.0, 30.0, 1.0,
        ]);
        let data: Vec<u16> = (0..4 * 5 * 6).collect();
        let v = Volume::new([4, 5, 6], data, affine).unwrap();
        let region = |lo, hi| VoxelBox { lo, hi };
        let s = v.sub_volume(&region([1, 0, 2], [2, 4, 5])).unwrap();
        assert_eq!(s.dims, [2, 5, 4]);
        for k in 0..4 {
            for j in 0..5 {
                for i in 0..2 {
                    assert_eq!(s.get(i, j, k), v.get(i + 1, j, k + 2));
                    let p = DVec3::new(i as f64, j as f64, k as f64);
                    let q = DVec3::new(i as f64 + 1.0, j as f64, k as f64 + 2.0);
                    assert_eq!(s.voxel_to_world(p), v.voxel_to_world(q));
                }
            }
        }
        assert!(
            v.sub_volume(&region([0, 0, 0], [4, 4, 5])).is_none(),
            "past the grid"
        );
        assert!(
            v.sub_volume(&region([2, 0, 0], [1, 4, 5])).is_none(),
            "empty"
        );
    }

    #[test]
    fn sheared_affine_gets_nibabels_code() {
        // nibabel.aff2axcodes gives RAS: the polar factor of this shear is close to identity,
        // though the first column's largest component is y.
        let mut affine = DMat4::IDENTITY;
        affine.x_axis = glam::DVec4::new(0.6, 0.8, 0.0, 0.0);
        let v = Volume::new([2, 2, 2], vec![0u8; 8], affine).unwrap();
        assert_eq!(v.orientation_code(), "RAS");
    }

    #[test]
    fn rejects_wrong_sizes_and_singular_affines() {
        assert!(Volume::new([2, 2, 2], vec![0u8; 7], DMat4::IDENTITY).is_err());
        assert!(Volume::new([2, 0, 2], Vec::<u8>::new(), DMat4::IDENTITY).is_err());
        assert!(Volume::new([1, 1, 1], vec![0u8], DMat4::ZERO).is_err());
        assert!(Volume::new([usize::MAX, 2, 2], Vec::<u8>::new(), DMat4::IDENTITY).is_err());
    }
}
