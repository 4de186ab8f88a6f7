//! `Volume`: a 3D grid of voxels and the affine that maps voxel indices to world coordinates
//! (RAS millimetres, as nibabel reports them).

use glam::{DMat3, DMat4, DVec3};

/// Voxels in x-fastest order (NIfTI's): index = i + nx·(j + ny·k).
#[derive(Clone, Debug, PartialEq)]
pub struct Volume<T> {
    pub dims: [usize; 3],
    pub data: Vec<T>,
    /// Voxel (i, j, k) → world (RAS mm). Columns 0..3 are the voxel axes scaled by the
    /// spacing; column 3 is the world position of voxel (0, 0, 0)'s centre.
    pub affine: DMat4,
}

/// Images are read as f32 (after scl_slope / scl_inter); labels as u16.
pub type ImageVolume = Volume<f32>;
pub type LabelVolume = Volume<u16>;

impl<T: Copy> Volume<T> {
    /// A volume, if `data` has exactly nx·ny·nz voxels and the affine is finite and invertible.
    pub fn new(dims: [usize; 3], data: Vec<T>, affine: DMat4) -> Result<Self, String> {
        let count = dims.iter().try_fold(1usize, |n, &d| n.checked_mul(d)).ok_or("dimensions overflow")?;
        if dims.contains(&0) {
            return Err(format!("dimensions {dims:?} contain a zero"));
        }
        if data.len() != count {
            return Err(format!("{} voxels for dimensions {dims:?} (need {count})", data.len()));
        }
        if !affine.is_finite() || DMat3::from_mat4(affine).determinant().abs() < 1e-12 {
            return Err("the voxel-to-world affine is not finite and invertible".into());
        }
        Ok(Self { dims, data, affine })
    }

    pub fn len(&self) -> usize {
        self.data.len()
    }

    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.dims[0] * (j + self.dims[1] * k)
    }

    pub fn get(&self, i: usize, j: usize, k: usize) -> T {
        self.data[self.index(i, j, k)]
    }

    /// Voxel size along each voxel axis (mm): the lengths of the affine's first three columns.
    pub fn spacing(&self) -> DVec3 {
        DVec3::new(self.affine.x_axis.truncate().length(), self.affine.y_axis.truncate().length(), self.affine.z_axis.truncate().length())
    }

    pub fn voxel_to_world(&self, voxel: DVec3) -> DVec3 {
        self.affine.transform_point3(voxel)
    }

    pub fn world_to_voxel(&self, world: DVec3) -> DVec3 {
        self.affine.inverse().transform_point3(world)
    }

    /// Whether the affine mirrors space (negative determinant): meshes built in voxel space
    /// must then have their winding flipped to stay outward in world space.
    pub fn is_mirroring(&self) -> bool {
        DMat3::from_mat4(self.affine).determinant() < 0.0
    }

    /// Axis codes as nibabel's `aff2axcodes`: for each voxel axis, the world direction
    /// (R/L, A/P, S/I) it points to most, e.g. "RAS" or "LPS".
    pub fn orientation_code(&self) -> String {
        let m = DMat3::from_mat4(self.affine);
        let mut used = [false; 3];
        let mut code = String::new();
        for col in [m.x_axis, m.y_axis, m.z_axis] {
            // Largest remaining world component, so three axes give three distinct letters.
            let (axis, _) = (0..3)
                .filter(|&a| !used[a])
                .map(|a| (a, col[a].abs()))
                .fold((usize::MAX, -1.0), |best, c| if c.1 > best.1 { c } else { best });
            used[axis] = true;
            let positive = col[axis] >= 0.0;
            code.push(match (axis, positive) {
                (0, true) => 'R',
                (0, false) => 'L',
                (1, true) => 'A',
                (1, false) => 'P',
                (2, true) => 'S',
                _ => 'I',
            });
        }
        code
    }

    /// A volume of the same grid with other voxel values.
    pub fn with_data<U: Copy>(&self, data: Vec<U>) -> Result<Volume<U>, String> {
        Volume::new(self.dims, data, self.affine)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lps_affine_gives_lps_code_and_mirrors() {
        let affine = DMat4::from_cols_array(&[-1.0, 0.0, 0.0, 0.0, 0.0, -2.0, 0.0, 0.0, 0.0, 0.0, 3.0, 0.0, 10.0, 20.0, 30.0, 1.0]);
        let v = Volume::new([2, 3, 4], vec![0u16; 24], affine).unwrap();
        assert_eq!(v.orientation_code(), "LPS");
        assert!(!v.is_mirroring()); // two flips
        assert_eq!(v.spacing(), DVec3::new(1.0, 2.0, 3.0));
        assert_eq!(v.voxel_to_world(DVec3::new(1.0, 1.0, 1.0)), DVec3::new(9.0, 18.0, 33.0));
        assert!((v.world_to_voxel(DVec3::new(9.0, 18.0, 33.0)) - DVec3::ONE).length() < 1e-12);
        assert_eq!(v.index(1, 2, 3), 1 + 2 * (2 + 3 * 3));
    }

    #[test]
    fn rejects_wrong_sizes_and_singular_affines() {
        assert!(Volume::new([2, 2, 2], vec![0u8; 7], DMat4::IDENTITY).is_err());
        assert!(Volume::new([2, 0, 2], Vec::<u8>::new(), DMat4::IDENTITY).is_err());
        assert!(Volume::new([1, 1, 1], vec![0u8], DMat4::ZERO).is_err());
        assert!(Volume::new([usize::MAX, 2, 2], Vec::<u8>::new(), DMat4::IDENTITY).is_err());
    }
}
