//! The patient's side, for an organ that comes in pairs. The hippocampus template is one
//! hippocampus, so a scan of the whole head holds two and, left to itself, the localiser takes
//! whichever it marks more. A user who wants a given side says so, and every pass sees the scan
//! with the other side hidden (set to the scan's minimum, as the resampler fills what lies
//! outside a scan): as if the scan had been cropped to that side, which the localiser handles
//! (results/real/colin27_hippocampus.md, the right half of the head).
//!
//! The cut lies at the midline, estimated as the mean world x (RAS) of the scan's body voxels
//! (above FSL's robust-range threshold): a head is nearly mirror-symmetric about it, whatever
//! the field of view's own centre. The side kept reaches [`MIDLINE_OVERLAP_MM`] across the
//! midline so that a tilted head or a midline misplaced by a few millimetres cannot cut off a
//! hippocampus, whose medial edge lies 15 mm or more from it. The first look (the localiser's
//! field of view, or the model's own first pass) covers the side kept ([`OneSide::kept`]),
//! not the whole field: a head of twice the width would halve the localiser's resolution. A scan that already shows one
//! side only needs no side: its body's mean lies off the midline.

use glam::DVec3;

use super::ReconstructError;
use crate::volume::ImageVolume;
use crate::volume::orientation::WorldBox;
use crate::volume::preprocess::{VoxelBox, body_threshold};

/// The patient's left or right (RAS: the right is +x).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// The patient's left (−x in RAS).
    Left,
    /// The patient's right (+x in RAS).
    Right,
}

/// A name [`Side`]'s `FromStr` does not know.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown side {0:?}: choose left or right (the patient's)")]
pub struct UnknownSide(pub String);

impl Side {
    /// Lower-case name, as the CLI and the page spell it.
    pub fn name(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
        }
    }

    /// The other side.
    pub fn other(self) -> Side {
        match self {
            Side::Left => Side::Right,
            Side::Right => Side::Left,
        }
    }
}

impl std::str::FromStr for Side {
    type Err = UnknownSide;
    /// The side of that name, ignoring case.
    fn from_str(s: &str) -> Result<Self, UnknownSide> {
        [Side::Left, Side::Right]
            .into_iter()
            .find(|side| side.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| UnknownSide(s.to_string()))
    }
}

/// How far past the midline the side kept by [`one_side`] reaches (mm).
pub const MIDLINE_OVERLAP_MM: f64 = 10.0;

/// The midline's world x (RAS mm): the mean x of the voxels above the scan's body threshold
/// ([`body_threshold`]). `None` for a scan with no voxel above it (constant intensities).
pub fn midline_x(scan: &ImageVolume) -> Option<f64> {
    let threshold = body_threshold(&scan.data);
    let [nx, ny, _] = scan.dims;
    let (mut sum, mut count) = (DVec3::ZERO, 0usize);
    for (idx, _) in scan
        .data
        .iter()
        .enumerate()
        .filter(|&(_, &v)| v > threshold)
    {
        sum += voxel(idx, nx, ny);
        count += 1;
    }
    // World x is affine in the voxel index, so the mean index maps to the mean world x.
    (count > 0).then(|| scan.affine.transform_point3(sum / count as f64).x)
}

/// Where the side kept ends (RAS mm): [`MIDLINE_OVERLAP_MM`] past `midline_x`, towards the
/// other side (the right is +x).
pub fn cut_x(side: Side, midline_x: f64) -> f64 {
    match side {
        Side::Left => midline_x + MIDLINE_OVERLAP_MM,
        Side::Right => midline_x - MIDLINE_OVERLAP_MM,
    }
}

/// How far from the midline an organ's centre must lie to be said to lie on one side of it
/// (mm). A hippocampus's centre lies 20–30 mm from the midline of a whole head; in a scan of
/// one side only, the body's mean x (what [`midline_x`] takes for the midline) lies near the
/// organ, and no side is told.
pub const ONE_SIDE_MM: f64 = 10.0;

/// The side of the midline (`midline_x`, RAS mm) an organ centred at world x `centre_x` lies
/// on, and how far from it (mm); `None` within [`ONE_SIDE_MM`] of it.
pub fn side_of(centre_x: f64, midline_x: f64) -> Option<(Side, f64)> {
    let offset = centre_x - midline_x;
    (offset.abs() > ONE_SIDE_MM).then(|| {
        let side = if offset > 0.0 {
            Side::Right
        } else {
            Side::Left
        };
        (side, offset.abs())
    })
}

/// A scan with one side hidden.
pub struct OneSide {
    /// The scan, every voxel centre beyond [`OneSide::cut_x`] on the other side set to the
    /// scan's minimum.
    pub scan: ImageVolume,
    /// The midline's world x (RAS mm, [`midline_x`]).
    pub midline_x: f64,
    /// Where the side kept ends (RAS mm, [`cut_x`]).
    pub cut_x: f64,
    /// The world box of the scan's voxel centres on the side kept.
    pub kept: WorldBox,
}

/// `scan` with everything more than [`MIDLINE_OVERLAP_MM`] across the midline from `side`
/// hidden.
///
/// # Errors
///
/// `Scan` when the scan has no body to find a midline in, or nothing on that side.
pub fn one_side(scan: &ImageVolume, side: Side) -> Result<OneSide, ReconstructError> {
    let midline = midline_x(scan).ok_or_else(|| {
        ReconstructError::Scan(format!(
            "no {} side to look at: the scan has no voxel brighter than its background",
            side.name()
        ))
    })?;
    let cut_x = cut_x(side, midline);
    let kept: fn(f64, f64) -> bool = match side {
        Side::Left => |x, cut| x <= cut,
        Side::Right => |x, cut| x >= cut,
    };
    let minimum = scan.data.iter().copied().fold(f32::INFINITY, f32::min);
    let [nx, ny, _] = scan.dims;
    let mut hidden = scan.clone();
    let mut any_kept = false;
    for (idx, v) in hidden.data.iter_mut().enumerate() {
        if kept(scan.affine.transform_point3(voxel(idx, nx, ny)).x, cut_x) {
            any_kept = true;
        } else {
            *v = minimum;
        }
    }
    if !any_kept {
        return Err(ReconstructError::Scan(format!(
            "the scan holds nothing on the patient's {}: its midline (x = {midline:.1} mm, RAS) \
             lies at its edge",
            side.name()
        )));
    }
    let mut kept_box = WorldBox::of_voxels(scan, VoxelBox::all(scan.dims));
    match side {
        Side::Left => kept_box.hi.x = kept_box.hi.x.min(cut_x),
        Side::Right => kept_box.lo.x = kept_box.lo.x.max(cut_x),
    }
    Ok(OneSide {
        scan: hidden,
        midline_x: midline,
        cut_x,
        kept: kept_box,
    })
}

/// Voxel index `idx` (i fastest) as (i, j, k).
fn voxel(idx: usize, nx: usize, ny: usize) -> DVec3 {
    DVec3::new(
        (idx % nx) as f64,
        ((idx / nx) % ny) as f64,
        (idx / (nx * ny)) as f64,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DMat4;

    /// A bright block on a dark background, its voxels `x0..x1` along i.
    fn block(x0: usize, x1: usize, affine: DMat4) -> ImageVolume {
        let dims = [40, 10, 10];
        let data = (0..400 * 10)
            .map(|idx| {
                if (x0..x1).contains(&(idx % 40)) {
                    100.0
                } else {
                    1.0
                }
            })
            .collect();
        ImageVolume::new(dims, data, affine).unwrap()
    }

    #[test]
    fn sides_parse_by_name_and_refuse_others() {
        assert_eq!(" Left".parse::<Side>(), Ok(Side::Left));
        assert_eq!("RIGHT".parse::<Side>(), Ok(Side::Right));
        let e = "both".parse::<Side>().unwrap_err().to_string();
        assert!(e.contains("\"both\"") && e.contains("left or right"), "{e}");
    }

    #[test]
    fn a_centre_well_off_the_midline_lies_on_that_side() {
        // RAS: the right is +x.
        assert_eq!(side_of(27.0, 2.0), Some((Side::Right, 25.0)));
        assert_eq!(side_of(-23.0, 2.0), Some((Side::Left, 25.0)));
        // Within ONE_SIDE_MM of the midline, on either side: no side told.
        assert_eq!(side_of(2.0 + 0.9 * ONE_SIDE_MM, 2.0), None);
        assert_eq!(side_of(2.0 - 0.9 * ONE_SIDE_MM, 2.0), None);
        assert_eq!(Side::Left.other(), Side::Right);
        assert_eq!(Side::Right.other(), Side::Left);
    }

    #[test]
    fn the_midline_is_the_body_s_centre_whatever_the_field_s_centre() {
        // 2 mm voxels, the block at voxels 4..20 (centres 4..19, mean 11.5): x = 2·11.5 − 30.
        let affine = DMat4::from_cols_array(&[
            2., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., -30., 0., 0., 1.,
        ]);
        let scan = block(4, 20, affine);
        assert!((midline_x(&scan).unwrap() - (2.0 * 11.5 - 30.0)).abs() < 1e-9);
        // Stored mirrored (LPS-like x): voxel i sits at x = 30 − 2i, so the same block's
        // midline is mirrored too.
        let mirrored = DMat4::from_cols_array(&[
            -2., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 30., 0., 0., 1.,
        ]);
        let scan = block(4, 20, mirrored);
        assert!((midline_x(&scan).unwrap() - (30.0 - 2.0 * 11.5)).abs() < 1e-9);
        let flat = ImageVolume::new([4, 4, 4], vec![5.0; 64], DMat4::IDENTITY).unwrap();
        assert_eq!(midline_x(&flat), None);
    }

    #[test]
    fn each_side_keeps_the_overlap_past_the_midline_and_hides_the_rest() {
        let affine = DMat4::from_cols_array(&[
            2., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., -30., 0., 0., 1.,
        ]);
        // The block centred on voxel 19.5 (x = 9 mm); the field spans x −30..48.
        let scan = block(10, 30, affine);
        let x = |idx: usize| -30.0 + 2.0 * (idx % 40) as f64;
        for (side, kept) in [
            (
                Side::Right,
                (|x: f64| x >= 9.0 - MIDLINE_OVERLAP_MM) as fn(f64) -> bool,
            ),
            (Side::Left, |x: f64| x <= 9.0 + MIDLINE_OVERLAP_MM),
        ] {
            let one = one_side(&scan, side).unwrap();
            assert!((one.midline_x - 9.0).abs() < 1e-9);
            // The kept box runs from the field's edge to the cut; y and z are the scan's.
            let (lo, hi) = match side {
                Side::Right => (9.0 - MIDLINE_OVERLAP_MM, 48.0),
                Side::Left => (-30.0, 9.0 + MIDLINE_OVERLAP_MM),
            };
            assert!((one.kept.lo.x - lo).abs() < 1e-9 && (one.kept.hi.x - hi).abs() < 1e-9);
            assert_eq!(
                (one.kept.lo.y, one.kept.hi.y, one.kept.lo.z),
                (0.0, 9.0, 0.0)
            );
            for (idx, (&v, &was)) in one.scan.data.iter().zip(&scan.data).enumerate() {
                let want = if kept(x(idx)) { was } else { 1.0 };
                assert_eq!(v, want, "{side:?} voxel {idx} at x = {}", x(idx));
            }
        }
        // Both sides kept something of the block and hid some of it.
        let right = one_side(&scan, Side::Right).unwrap().scan;
        assert!(right.data.iter().filter(|&&v| v == 100.0).count() < 20 * 100);
        assert!(right.data.contains(&100.0));
    }
}
