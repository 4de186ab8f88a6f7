//! Voxelisation of a labelled mesh's parts on a grid (for Dice against label volumes).
//!
//! Each part's closed surface (own faces + its walls, outward) is filled by scanlines: the
//! mesh is taken into the grid's voxel coordinates, and for every voxel row (fixed j, k) the
//! row's line is intersected with the triangles. A voxel centre is inside when the winding
//! number of the surface around it is non-zero, counted as the signed crossings of the ray
//! towards +i. Whether the line hits a triangle is decided with exact `orient2d` signs and a
//! fixed tie rule (a symbolic perturbation of the line), so a line through a shared edge or
//! vertex counts exactly once; a centre exactly on a crossing belongs to the side towards -i.
//! Two parts sharing a wall therefore never both claim a voxel, and never both miss it.

use super::{LabelSpec, SurfaceError, check_grid};
use crate::mesh::{ClassKind, LabeledMesh};
use crate::volume::LabelVolume;
use glam::{DMat4, DVec3};
use robust::{Coord, orient2d};

/// Whether `q` counts as inside (on the closed side) for directed edge a→b of a
/// counter-clockwise triangle in the (y, z) plane: strictly left, or on the edge and the edge
/// is one the perturbation q + ε(-1, -ε²) falls inside of.
fn inside_edge(side: f64, a: Coord<f64>, b: Coord<f64>) -> bool {
    if side != 0.0 {
        return side > 0.0;
    }
    let (dy, dz) = (b.x - a.x, b.y - a.y);
    dz > 0.0 || (dz == 0.0 && dy < 0.0)
}

/// Row crossings of a triangle list in voxel space: (row = j + ny·k, i-coordinate, sign of
/// the normal's i component).
fn crossings(points: &[DVec3], triangles: &[[u32; 3]], dims: [usize; 3]) -> Vec<(usize, f64, i32)> {
    let mut out = Vec::new();
    let yz = |p: DVec3| Coord { x: p.y, y: p.z };
    for t in triangles {
        let [p0, p1, p2] = t.map(|v| points[v as usize]);
        let (a, mut b, mut c) = (yz(p0), yz(p1), yz(p2));
        let (xa, mut xb, mut xc) = (p0.x, p1.x, p2.x);
        let area = orient2d(a, b, c);
        if area == 0.0 || !area.is_finite() {
            continue;
        }
        let sign = if area > 0.0 { 1 } else { -1 };
        if area < 0.0 {
            std::mem::swap(&mut b, &mut c);
            std::mem::swap(&mut xb, &mut xc);
        }
        let lo_y = a.x.min(b.x).min(c.x).ceil().max(0.0);
        let hi_y = a.x.max(b.x).max(c.x).floor().min(dims[1] as f64 - 1.0);
        let lo_z = a.y.min(b.y).min(c.y).ceil().max(0.0);
        let hi_z = a.y.max(b.y).max(c.y).floor().min(dims[2] as f64 - 1.0);
        if !(lo_y <= hi_y && lo_z <= hi_z) {
            continue;
        }
        for k in lo_z as usize..=hi_z as usize {
            for j in lo_y as usize..=hi_y as usize {
                let q = Coord {
                    x: j as f64,
                    y: k as f64,
                };
                let (wa, wb, wc) = (orient2d(b, c, q), orient2d(c, a, q), orient2d(a, b, q));
                if inside_edge(wa, b, c) && inside_edge(wb, c, a) && inside_edge(wc, a, b) {
                    let sum = wa + wb + wc;
                    let x = if sum != 0.0 {
                        (wa * xa + wb * xb + wc * xc) / sum
                    } else {
                        (xa + xb + xc) / 3.0
                    };
                    out.push((j + dims[1] * k, x, sign));
                }
            }
        }
    }
    out
}

/// Fills a closed, outward surface (triangles over `points` in voxel coordinates).
fn fill(points: &[DVec3], triangles: &[[u32; 3]], dims: [usize; 3]) -> Vec<bool> {
    let mut cross = crossings(points, triangles, dims);
    cross.sort_unstable_by(|p, q| p.0.cmp(&q.0).then(p.1.total_cmp(&q.1)));
    let mut mask = vec![false; dims[0] * dims[1] * dims[2]];
    let mut start = 0;
    while start < cross.len() {
        let row = cross[start].0;
        let mut end = start;
        while end < cross.len() && cross[end].0 == row {
            end += 1;
        }
        // Winding of centre i: signed crossings with x > i (the ray towards +i).
        let list = &cross[start..end];
        let mut winding = 0;
        let mut next = list.len();
        for i in (0..dims[0]).rev() {
            while next > 0 && list[next - 1].1 > i as f64 {
                winding += list[next - 1].2;
                next -= 1;
            }
            if winding != 0 {
                mask[i + dims[0] * row] = true;
            }
        }
        start = end;
    }
    mask
}

fn voxel_points(mesh: &LabeledMesh, affine: DMat4) -> Vec<DVec3> {
    let inverse = affine.inverse();
    mesh.positions
        .iter()
        .map(|p| inverse.transform_point3(p.as_dvec3()))
        .collect()
}

/// Inside-mask of part `part`'s closed surface on the grid `dims` + `affine` (voxel → world).
pub fn voxelise_part(
    mesh: &LabeledMesh,
    part: u32,
    dims: [usize; 3],
    affine: DMat4,
) -> Result<Vec<bool>, SurfaceError> {
    if mesh.classes.get(part).map(|c| c.kind) != Some(ClassKind::Part) {
        return Err(SurfaceError::NotAPart(part));
    }
    checked_inputs(mesh, dims, affine)?;
    Ok(fill(
        &voxel_points(mesh, affine),
        &mesh.closed_surface_triangles(part),
        dims,
    ))
}

/// The voxel count of the grid, once grid, affine and mesh are checked.
fn checked_inputs(
    mesh: &LabeledMesh,
    dims: [usize; 3],
    affine: DMat4,
) -> Result<usize, SurfaceError> {
    let len = dims
        .iter()
        .try_fold(1usize, |n, &d| n.checked_mul(d))
        .unwrap_or(0);
    check_grid(dims, len, affine)?;
    mesh.validate()?;
    Ok(len)
}

/// Every part filled into one label volume on the grid `dims` + `affine`: the part's label
/// from `spec` (by name; parts the spec does not name get `class id + 1`), or `class id + 1`
/// without a spec. Where parts overlap (a self-intersecting mesh) the lower class id wins.
pub fn voxelise(
    mesh: &LabeledMesh,
    dims: [usize; 3],
    affine: DMat4,
    spec: Option<&LabelSpec>,
) -> Result<LabelVolume, SurfaceError> {
    let len = checked_inputs(mesh, dims, affine)?;
    let points = voxel_points(mesh, affine);
    let mut data = vec![0u16; len];
    for part in mesh.classes.parts() {
        let name = &mesh.classes.classes[part as usize].name;
        let value = spec
            .and_then(|s| s.label_of(name))
            .unwrap_or((part + 1).min(u16::MAX as u32) as u16);
        let mask = fill(&points, &mesh.closed_surface_triangles(part), dims);
        for (d, m) in data.iter_mut().zip(mask) {
            if m && *d == 0 {
                *d = value;
            }
        }
    }
    LabelVolume::new(dims, data, affine).map_err(|e| SurfaceError::Grid(e.to_string()))
}

/// Dice overlap 2|A∩B| / (|A| + |B|); 1 when both are empty. Masks of different lengths are
/// compared as if the shorter were padded with `false`.
pub fn dice(a: &[bool], b: &[bool]) -> f64 {
    let both = a.iter().zip(b).filter(|(x, y)| **x && **y).count();
    let total = a.iter().filter(|x| **x).count() + b.iter().filter(|x| **x).count();
    if total == 0 {
        1.0
    } else {
        2.0 * both as f64 / total as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::two_tets;

    #[test]
    fn dice_values() {
        assert_eq!(dice(&[true, true, false], &[true, false, false]), 2.0 / 3.0);
        assert_eq!(dice(&[], &[]), 1.0);
        assert_eq!(dice(&[false], &[true]), 0.0);
        assert_eq!(dice(&[true], &[true, true]), 2.0 / 3.0);
    }

    /// A unit cube whose faces pass exactly through voxel centres: every centre on the
    /// boundary is decided once, by the half-open rule, and shared edges count once.
    #[test]
    fn axis_aligned_cube_through_centres() {
        // Cube [1, 3]³ on a 5³ grid with identity affine: centres at integers.
        let corners: Vec<glam::Vec3> = (0..8)
            .map(|c| {
                glam::Vec3::new(
                    1.0 + 2.0 * (c & 1) as f32,
                    1.0 + 2.0 * ((c >> 1) & 1) as f32,
                    1.0 + 2.0 * (c >> 2) as f32,
                )
            })
            .collect();
        // Outward quads (CCW from outside) split into triangles.
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        let tris: Vec<[u32; 3]> = quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        let points: Vec<DVec3> = corners.iter().map(|p| p.as_dvec3()).collect();
        let mask = fill(&points, &tris, [5, 5, 5]);
        // Along i the half-open rule keeps i in [1, 3); rows j, k in [1, 3] by the tie rule
        // along y and z: exactly one of each pair of faces through centres is included.
        let count = mask.iter().filter(|m| **m).count();
        assert_eq!(count, 2 * 2 * 2, "{count}");
    }

    #[test]
    fn glued_tetrahedra_never_share_or_miss_a_voxel() {
        // Scaled so many centres fall on the shared wall plane z = 0.
        let mut m = two_tets();
        m.map_positions(|p| p * 8.0);
        let affine = DMat4::from_translation(DVec3::new(-2.0, -2.0, -8.0));
        let dims = [12, 12, 17];
        let a = voxelise_part(&m, 0, dims, affine).unwrap();
        let b = voxelise_part(&m, 1, dims, affine).unwrap();
        let union = voxelise(&m, dims, affine, None).unwrap();
        // Independent reference: signed distances to each tetrahedron's four face planes.
        let side = |part: u32, p: DVec3| {
            let tris = m.closed_surface_triangles(part);
            let d: Vec<f64> = tris
                .iter()
                .map(|t| {
                    let [x, y, z] = t.map(|v| m.positions[v as usize].as_dvec3());
                    (y - x).cross(z - x).normalize().dot(p - x)
                })
                .collect();
            if d.iter().all(|&s| s < -1e-9) {
                -1 // strictly inside
            } else if d.iter().any(|&s| s > 1e-9) {
                1 // strictly outside
            } else {
                0 // on the boundary: either, but never both parts
            }
        };
        let (mut on_boundary, mut inside) = (0, 0);
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    let idx = i + dims[0] * (j + dims[1] * k);
                    let p = affine.transform_point3(DVec3::new(i as f64, j as f64, k as f64));
                    for (part, mask) in [(0, &a), (1, &b)] {
                        match side(part, p) {
                            -1 => assert!(mask[idx], "{p} inside part {part}"),
                            1 => assert!(!mask[idx], "{p} outside part {part}"),
                            _ => on_boundary += 1,
                        }
                    }
                    assert!(!(a[idx] && b[idx]), "{p} in both parts");
                    if p.z == 0.0 && p.x > 0.0 && p.y > 0.0 && p.x + p.y < 8.0 {
                        assert!(a[idx] || b[idx], "{p} on the wall in neither part");
                    }
                    inside += (a[idx] || b[idx]) as usize;
                    assert_eq!(union.data[idx] != 0, a[idx] || b[idx]);
                }
            }
        }
        assert!(on_boundary > 40 && inside > 100, "{on_boundary} {inside}");
        assert_eq!(
            voxelise_part(&m, 2, dims, affine),
            Err(SurfaceError::NotAPart(2))
        );
    }
}
