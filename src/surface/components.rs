//! Connected components of voxel masks: floaters (pieces of a label beyond its largest) and
//! unwanted gaps (background components enclosed by the labels, i.e. not touching the border).

use super::SurfaceError;
use crate::volume::LabelVolume;
use serde::{Deserialize, Serialize};

/// Which voxels count as neighbours.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Connectivity {
    /// Sharing a face.
    #[default]
    Six,
    /// Sharing a face or an edge.
    Eighteen,
    /// Sharing a face, an edge or a corner.
    TwentySix,
}

impl Connectivity {
    fn offsets(self) -> Vec<[i64; 3]> {
        let mut out = Vec::new();
        for z in -1..=1i64 {
            for y in -1..=1i64 {
                for x in -1..=1i64 {
                    let n = x.abs() + y.abs() + z.abs();
                    let keep = match self {
                        Connectivity::Six => n == 1,
                        Connectivity::Eighteen => n == 1 || n == 2,
                        Connectivity::TwentySix => n >= 1,
                    };
                    if keep {
                        out.push([x, y, z]);
                    }
                }
            }
        }
        out
    }
}

/// Connected components of a mask.
#[derive(Clone, Debug, PartialEq)]
pub struct Components {
    /// Component of each voxel (`u32::MAX` outside the mask), numbered in scan order.
    pub ids: Vec<u32>,
    /// Voxels per component.
    pub sizes: Vec<usize>,
    /// Whether the component has a voxel on the grid border.
    pub touches_border: Vec<bool>,
}

/// Summary of a label's or the background's components.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct ComponentStats {
    /// Number of components.
    pub count: usize,
    /// Component sizes in voxels, largest first.
    pub sizes: Vec<usize>,
    /// Components beyond the largest one.
    pub floaters: usize,
    /// Voxels in those components.
    pub floater_voxels: usize,
}

impl ComponentStats {
    fn from_sizes(mut sizes: Vec<usize>) -> Self {
        sizes.sort_unstable_by(|a, b| b.cmp(a));
        let floaters = sizes.len().saturating_sub(1);
        let floater_voxels = sizes.iter().skip(1).sum();
        Self {
            count: sizes.len(),
            sizes,
            floaters,
            floater_voxels,
        }
    }
}

/// Labels the connected components of `values` (x fastest, `dims`), by flood fill. Voxels
/// equal to `T::default()` (`false`, label 0) are outside; neighbours join when their values
/// are equal, so a mask gives its pieces and a label volume every label's pieces in one pass.
pub fn components<T: Copy + Default + PartialEq>(
    dims: [usize; 3],
    values: &[T],
    connectivity: Connectivity,
) -> Result<Components, SurfaceError> {
    let len = dims.iter().try_fold(1usize, |n, &d| n.checked_mul(d));
    if len != Some(values.len()) {
        return Err(SurfaceError::Grid(format!(
            "{} mask voxels do not fill dimensions {dims:?}",
            values.len()
        )));
    }
    let n = dims.map(|d| d as i64);
    let offsets = connectivity.offsets();
    let mut ids = vec![u32::MAX; values.len()];
    let mut sizes = Vec::new();
    let mut touches_border = Vec::new();
    let mut stack: Vec<[i64; 3]> = Vec::new();
    let border = |p: [i64; 3]| (0..3).any(|a| p[a] == 0 || p[a] == n[a] - 1);
    let index = |p: [i64; 3]| (p[0] + n[0] * (p[1] + n[1] * p[2])) as usize;
    for start in 0..values.len() {
        let value = values[start];
        if value == T::default() || ids[start] != u32::MAX {
            continue;
        }
        let id = sizes.len() as u32;
        let s = start as i64;
        let p0 = [s % n[0], (s / n[0]) % n[1], s / (n[0] * n[1])];
        ids[start] = id;
        stack.push(p0);
        let (mut size, mut touches) = (0usize, false);
        while let Some(p) = stack.pop() {
            size += 1;
            touches |= border(p);
            for o in &offsets {
                let q = [p[0] + o[0], p[1] + o[1], p[2] + o[2]];
                if (0..3).any(|a| q[a] < 0 || q[a] >= n[a]) {
                    continue;
                }
                let qi = index(q);
                if values[qi] == value && ids[qi] == u32::MAX {
                    ids[qi] = id;
                    stack.push(q);
                }
            }
        }
        sizes.push(size);
        touches_border.push(touches);
    }
    Ok(Components {
        ids,
        sizes,
        touches_border,
    })
}

/// Components of the voxels with value `label`: count, sizes and floaters.
pub fn label_components(
    labels: &LabelVolume,
    label: u16,
    connectivity: Connectivity,
) -> Result<ComponentStats, SurfaceError> {
    let mask: Vec<bool> = labels.data.iter().map(|&v| v == label).collect();
    let c = components(labels.dims, &mask, connectivity)?;
    Ok(ComponentStats::from_sizes(c.sizes))
}

/// Enclosed background cavities.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct GapStats {
    /// Number of cavities.
    pub count: usize,
    /// Cavity sizes in voxels, largest first.
    pub sizes: Vec<usize>,
}

/// Unwanted gaps: components of the background (voxels where `is_background` holds) that do
/// not touch the volume border, i.e. cavities enclosed by the labels.
pub fn gaps(
    labels: &LabelVolume,
    is_background: impl Fn(u16) -> bool,
    connectivity: Connectivity,
) -> Result<GapStats, SurfaceError> {
    let mask: Vec<bool> = labels.data.iter().map(|&v| is_background(v)).collect();
    let c = components(labels.dims, &mask, connectivity)?;
    let mut sizes: Vec<usize> = c
        .sizes
        .iter()
        .zip(&c.touches_border)
        .filter(|(_, t)| !**t)
        .map(|(s, _)| *s)
        .collect();
    sizes.sort_unstable_by(|a, b| b.cmp(a));
    Ok(GapStats {
        count: sizes.len(),
        sizes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn connectivities_differ_on_diagonals() {
        // Two voxels touching at an edge, two more at a corner only.
        let dims = [4, 4, 4];
        let mut mask = vec![false; 64];
        for p in [[0, 0, 0], [1, 1, 0], [2, 2, 1]] {
            mask[p[0] + 4 * (p[1] + 4 * p[2])] = true;
        }
        let count = |c| components(dims, &mask, c).unwrap().sizes.len();
        assert_eq!(count(Connectivity::Six), 3);
        assert_eq!(count(Connectivity::Eighteen), 2);
        assert_eq!(count(Connectivity::TwentySix), 1);
        assert!(components(dims, &mask[1..], Connectivity::Six).is_err());
    }

    #[test]
    fn a_groove_open_through_a_corner_is_a_cavity_only_for_the_6_connected_background() {
        // A 9³ grid, a solid 7³ block of label 1 in the middle. Carve (a) a closed cavity at
        // (5, 5, 5), away from (b), and (b) a voxel near a block corner, (2, 2, 2), whose only
        // link to the outside background is the corner it shares with (1, 1, 1).
        let n = 9;
        let at = |i: usize, j: usize, k: usize| i + n * (j + n * k);
        let mut data = vec![0u16; n * n * n];
        for k in 1..8 {
            for j in 1..8 {
                for i in 1..8 {
                    data[at(i, j, k)] = 1;
                }
            }
        }
        data[at(5, 5, 5)] = 0; // enclosed
        data[at(1, 1, 1)] = 0; // the block's corner voxel: opens to the outside by faces
        data[at(2, 2, 2)] = 0; // touches (1, 1, 1) only at a corner
        let labels = LabelVolume::new([n; 3], data, glam::DMat4::IDENTITY).unwrap();
        let count = |c| gaps(&labels, |v| v == 0, c).unwrap().count;
        assert_eq!(count(Connectivity::Six), 2);
        assert_eq!(count(Connectivity::TwentySix), 1);
    }
}
