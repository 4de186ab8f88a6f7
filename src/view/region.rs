//! A region of the scan drawn on the slice views: the box the reconstruction is limited to
//! (`printmesh reconstruct --roi`, the page's "Region" field).
//!
//! A rectangle dragged on a slice image selects a range of voxels along the image's two voxel
//! axes ([`SlicePlane`]); the region is a [`VoxelBox`] of the scan, so a drag on another view
//! refines two of its three ranges and keeps the third. Its world box
//! ([`WorldBox::of_voxels`], RAS mm: the bounding box of its corner voxels' centres, which on an
//! oblique scan is the axis-aligned box around the rotated voxel box) is what the reconstruction gets, as text rounded to 0.1 mm ([`format_box`], what `--roi`
//! parses). The way back, from a typed box to the voxels to draw, is [`voxel_box`].
//!
//! Every mapping between image pixels and voxels goes through [`SlicePlane`], the layout the
//! slices are rendered with, so a box lands on the pixels it was drawn over.

use super::slices::SlicePlane;
use crate::volume::Volume;
use crate::volume::orientation::WorldBox;
use crate::volume::preprocess::VoxelBox;
use glam::DVec3;

/// The region a rectangle dragged on a slice laid out as `plane` selects, on a scan of `dims`
/// voxels.
///
/// `rect` is `[x0, y0, x1, y1]`, two opposite corners in image pixels (`plane`'s coordinates,
/// in either order). The voxels whose pixels the rectangle touches, clipped to the
/// image, give the region's range along the image's two axes; along `axis` the range is
/// `current`'s, or every slice when there is no current region. `Ok(None)` when the rectangle
/// misses the image or touches fewer than two voxels along either of its axes (a click, not a
/// box: a one-voxel range has no extent in the world).
pub fn drag(
    dims: [usize; 3],
    plane: &SlicePlane,
    rect: [f64; 4],
    current: Option<VoxelBox>,
) -> Option<VoxelBox> {
    let [x0, y0, x1, y1] = rect;
    if !rect.iter().all(|v| v.is_finite()) || plane.width == 0 || plane.height == 0 {
        return None;
    }
    // The pixels touched: [floor(min), ceil(max) - 1], clipped to the image.
    let touched = |a: f64, b: f64, n: usize| -> Option<(usize, usize)> {
        let (lo, hi) = (a.min(b).floor(), a.max(b).ceil() - 1.0);
        let (lo, hi) = (lo.max(0.0), hi.min(n as f64 - 1.0));
        (lo < hi).then_some((lo as usize, hi as usize))
    };
    let (Some((u0, u1)), Some((r0, r1))) =
        (touched(x0, x1, plane.width), touched(y0, y1, plane.height))
    else {
        return None;
    };
    // Two opposite corner pixels → their voxels (an axis the image runs backwards flips).
    let a = plane.voxel(0, u0, r0);
    let b = plane.voxel(0, u1, r1);
    let mut region = current.unwrap_or_else(|| VoxelBox::all(dims));
    for c in [plane.cols, plane.rows] {
        region.lo[c] = a[c].min(b[c]);
        region.hi[c] = a[c].max(b[c]);
    }
    Some(region)
}

/// The rectangle `[x0, y0, x1, y1]` (image pixels, `x0 < x1`, `y0 < y1`) that `region` covers
/// on the slices laid out as `plane`: the outer edges of its voxels' pixels, so [`drag`] over
/// it gives the region back.
pub fn slice_rect(plane: &SlicePlane, region: VoxelBox) -> [f64; 4] {
    let (c, r) = (plane.cols, plane.rows);
    // The voxels' outer faces are half a voxel beyond their centres.
    let (xa, ya) = plane.image_point(region.lo[c] as f64 - 0.5, region.lo[r] as f64 - 0.5);
    let (xb, yb) = plane.image_point(region.hi[c] as f64 + 0.5, region.hi[r] as f64 + 0.5);
    [xa.min(xb), ya.min(yb), xa.max(xb), ya.max(yb)]
}

/// The voxels of `scan` that a world box (RAS mm) selects: its 8 corners mapped to continuous
/// voxel coordinates, their bounding box rounded to the nearest voxel centres and clipped to
/// the scan. A box made by [`WorldBox::of_voxels`] and [`format_box`] gives its region back when the
/// scan is not oblique (the 0.05 mm of rounding is well under half a voxel); for an oblique
/// scan the result contains the box. `None` when the box does not overlap the scan.
pub fn voxel_box<T: Copy>(scan: &Volume<T>, world: WorldBox) -> Option<VoxelBox> {
    let to_voxel = scan.affine.inverse();
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    for corner in 0..8 {
        let w = DVec3::from_array(std::array::from_fn(|a| {
            if corner >> a & 1 == 1 {
                world.hi[a]
            } else {
                world.lo[a]
            }
        }));
        let v = to_voxel.transform_point3(w);
        lo = lo.min(v);
        hi = hi.max(v);
    }
    let mut region = VoxelBox::all(scan.dims);
    for a in 0..3 {
        let last = scan.dims[a] as f64 - 1.0;
        let (l, h) = (lo[a].round().max(0.0), hi[a].round().min(last));
        if scan.dims[a] == 0 || !matches!(l.partial_cmp(&h), Some(o) if o.is_le()) {
            return None;
        }
        region.lo[a] = l as usize;
        region.hi[a] = h as usize;
    }
    Some(region)
}

/// `x0,y0,z0,x1,y1,z1` in mm with one decimal, as `--roi` and the page's "Region" field take
/// it (no `-0.0`).
pub fn format_box(b: &WorldBox) -> String {
    b.lo.to_array()
        .iter()
        .chain(b.hi.to_array().iter())
        .map(|v| {
            let s = format!("{v:.1}");
            if s == "-0.0" { "0.0".to_string() } else { s }
        })
        .collect::<Vec<_>>()
        .join(",")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::ImageVolume;
    use glam::DMat4;

    /// The slices along `axis` of `s` in its voxel order ([`SlicePlane::new`]).
    fn plane(s: &ImageVolume, axis: usize) -> SlicePlane {
        SlicePlane::new(s.dims, axis).unwrap()
    }

    fn scan(dims: [usize; 3], affine: DMat4) -> ImageVolume {
        ImageVolume::new(dims, vec![0.0; dims.iter().product()], affine).unwrap()
    }

    /// 40×30×20 voxels stored LPS: i runs to the left (x = 10 − 2 i), j posteriorly
    /// (y = 20 − 1.5 j), k superiorly (z = −30 + 3 k).
    fn lps() -> ImageVolume {
        let affine = DMat4::from_cols_array(&[
            -2.0, 0.0, 0.0, 0.0, //
            0.0, -1.5, 0.0, 0.0, //
            0.0, 0.0, 3.0, 0.0, //
            10.0, 20.0, -30.0, 1.0,
        ]);
        scan([40, 30, 20], affine)
    }

    /// 16×24×32 voxels with permuted axes (PIR-like): i runs posteriorly (y = 5 − 2 i), j
    /// inferiorly (z = 40 − 1 j), k to the right (x = −12 + 0.5 k).
    fn permuted() -> ImageVolume {
        let affine = DMat4::from_cols_array(&[
            0.0, -2.0, 0.0, 0.0, // i → −y
            0.0, 0.0, -1.0, 0.0, // j → −z
            0.5, 0.0, 0.0, 0.0, // k → +x
            -12.0, 5.0, 40.0, 1.0,
        ]);
        scan([16, 24, 32], affine)
    }

    /// The image rectangle from the centre of pixel (u0, row0) to the centre of (u1, row1).
    fn centres(u0: usize, row0: usize, u1: usize, row1: usize) -> [f64; 4] {
        [
            u0 as f64 + 0.5,
            row0 as f64 + 0.5,
            u1 as f64 + 0.5,
            row1 as f64 + 0.5,
        ]
    }

    #[test]
    fn a_drag_on_the_axial_view_of_an_lps_scan_sets_x_and_y_and_keeps_all_of_z() {
        let s = lps();
        // Axial (axis 2): columns are i (0..40), rows are j upwards (row 0 is j = 29).
        // Pixels u 5..=24, rows 3..=10 → i 5..=24, j 19..=26.
        let r = drag(s.dims, &plane(&s, 2), centres(24, 10, 5, 3), None).unwrap();
        assert_eq!(r.lo, [5, 19, 0]);
        assert_eq!(r.hi, [24, 26, 19]);
        // By hand: x = 10 − 2 i ∈ {0, −38}; y = 20 − 1.5 j ∈ {−8.5, −19}; z = −30 + 3 k ∈ {−30, 27}.
        let w = WorldBox::of_voxels(&s, r);
        assert_eq!(w.lo, DVec3::new(-38.0, -19.0, -30.0));
        assert_eq!(w.hi, DVec3::new(0.0, -8.5, 27.0));
        assert_eq!(format_box(&w), "-38.0,-19.0,-30.0,0.0,-8.5,27.0");
        // The text parses back (as `--roi` does) to the same voxels.
        let back = voxel_box(&s, WorldBox::parse(&format_box(&w)).unwrap());
        assert_eq!(back, Some(r));
        // And the rectangle drawn for it is the pixels' outer edges.
        assert_eq!(slice_rect(&plane(&s, 2), r), [5.0, 3.0, 25.0, 11.0]);

        // A drag on the sagittal view (axis 0: columns j, rows k upwards, row 0 = k 19) then
        // refines y and z and keeps x: pixels u 2..=12 → j 2..=12, rows 4..=15 → k 4..=15.
        let r2 = drag(s.dims, &plane(&s, 0), centres(2, 4, 12, 15), Some(r)).unwrap();
        assert_eq!(r2.lo, [5, 2, 4]);
        assert_eq!(r2.hi, [24, 12, 15]);
        let w2 = WorldBox::of_voxels(&s, r2);
        // y = 20 − 1.5 j ∈ {17, 2}; z = −30 + 3 k ∈ {−18, 15}.
        assert_eq!(format_box(&w2), "-38.0,2.0,-18.0,0.0,17.0,15.0");
        assert_eq!(slice_rect(&plane(&s, 0), r2), [2.0, 4.0, 13.0, 16.0]);
        // The coronal view (axis 1: columns i, rows k) shows the box over i 5..=24, k 4..=15.
        assert_eq!(slice_rect(&plane(&s, 1), r2), [5.0, 4.0, 25.0, 16.0]);
    }

    #[test]
    fn a_drag_on_a_permuted_scan_maps_through_the_axes_it_stores() {
        let s = permuted();
        // Axis 0 (fixes i): columns j (24), rows k upwards (32 rows, row 0 = k 31).
        // Pixels u 4..=9 → j 4..=9; rows 1..=20 → k 11..=30.
        let r = drag(s.dims, &plane(&s, 0), [4.2, 1.9, 9.9, 20.1], None).unwrap();
        assert_eq!(r.lo, [0, 4, 11]);
        assert_eq!(r.hi, [15, 9, 30]);
        // By hand: x = −12 + 0.5 k ∈ {−6.5, 3}; y = 5 − 2 i ∈ {5, −25}; z = 40 − j ∈ {36, 31}.
        let w = WorldBox::of_voxels(&s, r);
        assert_eq!(format_box(&w), "-6.5,-25.0,31.0,3.0,5.0,36.0");
        assert_eq!(
            voxel_box(&s, WorldBox::parse("-6.5,-25,31,3,5,36").unwrap()),
            Some(r)
        );
        // A typed box partly outside the scan is clipped to it; one beside it selects nothing.
        let clipped = voxel_box(&s, WorldBox::parse("-100,-100,-100,-11,100,100").unwrap());
        assert_eq!(
            clipped,
            Some(VoxelBox {
                lo: [0, 0, 0],
                hi: [15, 23, 2]
            })
        );
        assert_eq!(
            voxel_box(&s, WorldBox::parse("50,0,0,60,1,1").unwrap()),
            None
        );
    }

    #[test]
    fn the_drawn_rectangle_covers_exactly_the_pixels_that_show_the_region() {
        let r = VoxelBox {
            lo: [3, 5, 7],
            hi: [9, 20, 15],
        };
        // In voxel order and in the patient's orientation, on a permuted and an LPS scan.
        let oriented = |s: &ImageVolume, axis| SlicePlane::oriented(s.dims, &s.affine, axis);
        let (p, l) = (permuted(), lps());
        for (s, plane) in (0..3).flat_map(|axis| {
            [
                (&p, plane(&p, axis)),
                (&p, oriented(&p, axis).unwrap()),
                (&l, oriented(&l, axis).unwrap()),
            ]
        }) {
            let axis = plane.axis;
            let [x0, y0, x1, y1] = slice_rect(&plane, r);
            for row in 0..plane.height {
                for u in 0..plane.width {
                    // The voxel the renderer puts at this pixel, on a slice through the box.
                    let v = plane.voxel(r.lo[axis], u, row);
                    let shown = (0..3).all(|a| (r.lo[a]..=r.hi[a]).contains(&v[a]));
                    let (cx, cy) = (u as f64 + 0.5, row as f64 + 0.5);
                    let covered = (x0..x1).contains(&cx) && (y0..y1).contains(&cy);
                    assert_eq!(covered, shown, "axis {axis}, pixel ({u}, {row})");
                }
            }
            // Dragging over the rectangle gives the region back.
            assert_eq!(drag(s.dims, &plane, [x0, y0, x1, y1], Some(r)), Some(r));
        }
    }

    #[test]
    fn in_the_patient_s_orientation_the_image_s_right_and_top_are_the_patient_s() {
        // The LPS scan's axial view: columns would run to the patient's left and rows to the
        // front in voxel order; oriented, the image's right is the patient's right (+x) and its
        // top anterior (+y), as for a RAS scan. A sagittal view: anterior right, superior up.
        let s = lps();
        let world = |plane: &SlicePlane, u: usize, row: usize| {
            let v = plane.voxel(0, u, row).map(|c| c as f64);
            s.affine.transform_point3(DVec3::from_array(v))
        };
        for (axis, across, up) in [(2, 0, 1), (0, 1, 2), (1, 0, 2)] {
            let p = SlicePlane::oriented(s.dims, &s.affine, axis).unwrap();
            let (w, h) = (p.width - 1, p.height - 1);
            assert!(
                world(&p, w, 0)[across] > world(&p, 0, 0)[across],
                "axis {axis}"
            );
            assert!(world(&p, 0, 0)[up] > world(&p, 0, h)[up], "axis {axis}");
            // A drag over the image's right half selects the patient's right half.
            let r = drag(
                s.dims,
                &p,
                [p.width as f64 / 2.0, 0.0, p.width as f64, p.height as f64],
                None,
            )
            .unwrap();
            let half = WorldBox::of_voxels(&s, r);
            let all = WorldBox::of_voxels(&s, VoxelBox::all(s.dims));
            assert_eq!(half.hi[across], all.hi[across], "axis {axis}");
            assert!(half.lo[across] > all.lo[across], "axis {axis}");
        }
    }

    #[test]
    fn clicks_and_drags_beside_the_image_select_nothing() {
        let s = lps();
        // Inside one pixel: one voxel along both axes.
        assert_eq!(
            drag(s.dims, &plane(&s, 2), [3.2, 4.1, 3.8, 4.9], None),
            None
        );
        // One column wide.
        assert_eq!(
            drag(s.dims, &plane(&s, 2), [3.2, 1.0, 3.8, 9.0], None),
            None
        );
        // Entirely left of the image (negative x), or below it.
        assert_eq!(
            drag(s.dims, &plane(&s, 2), [-9.0, 1.0, -1.0, 9.0], None),
            None
        );
        assert_eq!(
            drag(s.dims, &plane(&s, 2), [1.0, 31.0, 9.0, 40.0], None),
            None
        );
        // Overhanging the image: clipped to it.
        let r = drag(s.dims, &plane(&s, 2), [-5.0, -5.0, 100.0, 2.0], None).unwrap();
        assert_eq!((r.lo, r.hi), ([0, 28, 0], [39, 29, 19]));
        assert!(SlicePlane::new(s.dims, 3).is_err());
    }

    #[test]
    fn an_oblique_scan_gets_the_world_box_around_the_rotated_voxel_box() {
        // Voxel axes rotated 30° about z, 1 mm voxels.
        let rot = DMat4::from_rotation_z(30f64.to_radians());
        let s = scan([20, 20, 10], rot);
        let r = VoxelBox {
            lo: [0, 0, 0],
            hi: [10, 10, 4],
        };
        let w = WorldBox::of_voxels(&s, r);
        // Corners (10, 0) → (8.660, 5), (0, 10) → (−5, 8.660), (10, 10) → (3.660, 13.660).
        let (c, sn) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
        assert!((w.lo.x - (-10.0 * sn)).abs() < 1e-9 && (w.hi.x - 10.0 * c).abs() < 1e-9);
        assert!(w.lo.y.abs() < 1e-9 && (w.hi.y - 10.0 * (c + sn)).abs() < 1e-9);
        // Back to voxels: the box around it, larger than the one drawn but containing it.
        let back = voxel_box(&s, w).unwrap();
        assert!((0..3).all(|a| back.lo[a] <= r.lo[a] && back.hi[a] >= r.hi[a]));
        assert!(back.hi[0] > r.hi[0]);
    }
}
