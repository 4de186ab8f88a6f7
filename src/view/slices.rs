//! The three orthogonal slices of a scan as RGBA images: the scan in grey (a robust window),
//! the segmentation overlaid in the class colours, and the mesh's cross-section outline.
//!
//! A slice is one slice along a voxel axis (no resampling, so every pixel is a voxel), shown
//! in the patient's orientation of the plane nearest to it ([`SlicePlane::oriented`]: a sagittal
//! view anterior right and superior up, a coronal one the patient's right on the right and
//! superior up, an axial one the right on the right and anterior up), so a scan stored LPS or
//! as a sagittal DICOM series (AIL) looks as a RAS one does. [`SlicePlane`] is that layout, the
//! one mapping between image pixels and voxels (the rendering here and the regions of
//! [`super::region`] use it); [`SliceOrientation`] names it for the page.

use crate::mesh::LabeledMesh;
use crate::volume::{ImageVolume, LabelVolume};
use glam::DVec3;

/// One rendered slice.
#[derive(Clone, Debug, PartialEq)]
pub struct SliceImage {
    /// Pixels per row: the voxels along the slice's column axis.
    pub width: usize,
    /// Rows: the voxels along the slice's row axis.
    pub height: usize,
    /// Row-major RGBA, row 0 at the top.
    pub rgba: Vec<u8>,
    /// Height / width of one pixel on screen (the voxel spacing of the two axes).
    pub pixel_aspect: f64,
}

/// The grey window: intensities from the 1st to the 99th percentile map to black..white, so a
/// few extreme voxels (metal, air) do not wash the image out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Window {
    /// Intensity shown black (and below).
    pub lo: f32,
    /// Intensity shown white (and above); greater than `lo`.
    pub hi: f32,
}

impl Window {
    /// The 1st–99th percentile window of `scan`'s finite voxels (of at most 2¹⁸ evenly
    /// strided samples, so large scans stay fast); [0, 1] when no voxel is finite.
    pub fn of(scan: &ImageVolume) -> Self {
        const SAMPLES: usize = 1 << 18;
        let stride = scan.data.len().div_ceil(SAMPLES).max(1);
        let mut v: Vec<f32> = scan
            .data
            .iter()
            .step_by(stride)
            .copied()
            .filter(|x| x.is_finite())
            .collect();
        if v.is_empty() {
            return Self { lo: 0.0, hi: 1.0 };
        }
        v.sort_by(f32::total_cmp);
        let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
        let (lo, hi) = (at(0.01), at(0.99));
        if hi > lo {
            Self { lo, hi }
        } else {
            Self { lo, hi: lo + 1.0 }
        }
    }

    fn grey(&self, x: f32) -> u8 {
        (((x - self.lo) / (self.hi - self.lo)).clamp(0.0, 1.0) * 255.0).round() as u8
    }
}

/// Where the slices along one voxel axis lie in the patient, from the scan's affine: the
/// anatomical plane nearest to them and the patient's direction at each edge of the image
/// ([`SlicePlane`]'s layout). A scan stored in another order than RAS (a sagittal DICOM series
/// reads as AIL) shows its planes in another order, and mirrored: the page names them so.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct SliceOrientation {
    /// "Sagittal", "Coronal" or "Axial": the plane whose normal lies nearest the world
    /// direction of the voxel axis the slices fix.
    pub plane: &'static str,
    /// The patient's direction (R, L, A, P, S or I, RAS: R is +x) at the image's right edge:
    /// the nearest to the direction its columns run in.
    pub right: char,
    /// At the left edge: the opposite of `right`.
    pub left: char,
    /// At the top edge: the nearest to the direction its rows run in, upwards.
    pub top: char,
    /// At the bottom edge: the opposite of `top`.
    pub bottom: char,
}

impl SliceOrientation {
    /// The orientation of `plane`'s slices of a scan with voxel → world (RAS mm) `affine`.
    pub fn of(affine: &glam::DMat4, plane: &SlicePlane) -> Self {
        const PLANES: [&str; 3] = ["Sagittal", "Coronal", "Axial"];
        // The letter of each world axis's negative and positive directions.
        const LETTERS: [[char; 2]; 3] = [['L', 'R'], ['P', 'A'], ['I', 'S']];
        // The letters (towards increasing, towards decreasing) along a voxel axis, swapped
        // when the image runs it backwards.
        let letters = |voxel_axis: usize, backwards: bool| {
            let (world, positive) = nearest_world_axis(affine, voxel_axis);
            let [neg, pos] = LETTERS[world];
            if positive != backwards {
                (pos, neg)
            } else {
                (neg, pos)
            }
        };
        let (right, left) = letters(plane.cols, plane.cols_reversed);
        let (top, bottom) = letters(plane.rows, !plane.rows_up);
        Self {
            plane: PLANES[nearest_world_axis(affine, plane.axis).0],
            right,
            left,
            top,
            bottom,
        }
    }
}

/// The segmentation overlay: labels on the scan's grid and the sRGB colour of each label value
/// (index = label; 0, the background, is never drawn).
pub struct Overlay<'a> {
    /// The segmentation, on the scan's grid.
    pub labels: &'a LabelVolume,
    /// sRGB of each label value; labels beyond the list are not drawn.
    pub colours: &'a [[u8; 3]],
    /// Blend of the label colour over the grey: 0 invisible, 1 opaque.
    pub opacity: f32,
}

/// The mesh outline: a mesh in the scan's world and the sRGB colour of each class.
pub struct Outline<'a> {
    /// The mesh, in the scan's world (RAS mm).
    pub mesh: &'a LabeledMesh,
    /// sRGB of each class id; classes beyond the list are drawn white.
    pub colours: &'a [[u8; 3]],
}

/// Why a slice cannot be rendered.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SliceError {
    /// The axis is not 0, 1 or 2.
    #[error("slice axis {0}: use 0 (i), 1 (j) or 2 (k)")]
    Axis(usize),
    /// The slice index is past the scan's last slice along the axis.
    #[error("slice {index} along axis {axis}: the scan has {slices} slices there")]
    Index {
        /// The slice asked for.
        index: usize,
        /// The axis.
        axis: usize,
        /// The scan's slices along it.
        slices: usize,
    },
    /// The overlay's segmentation is on another grid than the scan.
    #[error("segmentation grid {segmentation:?} differs from the scan's {scan:?}")]
    OverlayGrid {
        /// The segmentation's dimensions.
        segmentation: [usize; 3],
        /// The scan's dimensions.
        scan: [usize; 3],
    },
}

/// How the slices along one voxel axis are laid out as images: which voxel axes the columns
/// and rows follow, in which direction, and the image size.
///
/// Image coordinates are continuous pixels: `(0, 0)` is the top-left corner of the image,
/// x grows to the right and y downwards, and pixel `(u, row)` covers `[u, u + 1) × [row, row +
/// 1)`. The columns follow voxel axis `cols`, in increasing order unless `cols_reversed`; the
/// rows follow voxel axis `rows` upwards (row 0 shows its last index) when `rows_up`, else
/// downwards. A pixel is one voxel (its height / width on screen is the spacing of `rows` /
/// `cols`). [`SlicePlane::new`] is the scan's voxel order (columns increasing, rows up);
/// [`SlicePlane::oriented`] the patient's view of the plane, whatever the storage order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SlicePlane {
    /// The voxel axis the slice fixes (0 = i, 1 = j, 2 = k).
    pub axis: usize,
    /// The voxel axis along the image's columns (left to right).
    pub cols: usize,
    /// The voxel axis along the image's rows (bottom to top).
    pub rows: usize,
    /// Pixels per row: the scan's voxels along `cols`.
    pub width: usize,
    /// Rows: the scan's voxels along `rows`.
    pub height: usize,
    /// Whether the columns run from the last voxel along `cols` to the first.
    pub cols_reversed: bool,
    /// Whether the rows run upwards (row 0 shows the last voxel along `rows`).
    pub rows_up: bool,
}

impl SlicePlane {
    /// The layout of slices along `axis` of a scan of `dims` voxels.
    pub fn new(dims: [usize; 3], axis: usize) -> Result<Self, SliceError> {
        let (cols, rows) = match axis {
            0 => (1, 2),
            1 => (0, 2),
            2 => (0, 1),
            _ => return Err(SliceError::Axis(axis)),
        };
        Ok(Self {
            axis,
            cols,
            rows,
            width: dims[cols],
            height: dims[rows],
            cols_reversed: false,
            rows_up: true,
        })
    }

    /// The layout that shows the patient's plane nearest to these slices as a RAS-stored scan
    /// shows it in voxel order, whatever the storage order of a scan with voxel → world (RAS
    /// mm) `affine`: a sagittal view with anterior on the right and superior up, a coronal one
    /// with the patient's right on the right and superior up, an axial one with the right on
    /// the right and anterior up. Each in-plane voxel axis goes along the image's axis nearest
    /// its world direction, mirrored where it runs the other way.
    pub fn oriented(
        dims: [usize; 3],
        affine: &glam::DMat4,
        axis: usize,
    ) -> Result<Self, SliceError> {
        let mut plane = Self::new(dims, axis)?;
        // The world axes (0 = x, 1 = y, 2 = z) the image's columns and rows show, by plane.
        let (across, up) = match nearest_world_axis(affine, axis).0 {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        let [a, b] = [plane.cols, plane.rows];
        let (wa, wb) = (
            nearest_world_axis(affine, a).0,
            nearest_world_axis(affine, b).0,
        );
        if wa == up && wb == across {
            (plane.cols, plane.rows) = (b, a);
        } else if !(wa == across && wb == up) {
            return Ok(plane); // no axis near the plane's own two: keep the voxel order
        }
        plane.width = dims[plane.cols];
        plane.height = dims[plane.rows];
        plane.cols_reversed = !nearest_world_axis(affine, plane.cols).1;
        plane.rows_up = nearest_world_axis(affine, plane.rows).1;
        Ok(plane)
    }

    /// The voxel (i, j, k) that pixel `(u, row)` of slice `index` shows.
    pub fn voxel(&self, index: usize, u: usize, row: usize) -> [usize; 3] {
        let mut ijk = [0; 3];
        ijk[self.axis] = index;
        ijk[self.cols] = if self.cols_reversed {
            self.width - 1 - u
        } else {
            u
        };
        ijk[self.rows] = if self.rows_up {
            self.height - 1 - row
        } else {
            row
        };
        ijk
    }

    /// The continuous voxel coordinates (along `cols`, along `rows`) of image point `(x, y)`.
    pub fn voxel_coords(&self, x: f64, y: f64) -> (f64, f64) {
        let flip = |v: f64, n: usize, reversed: bool| {
            if reversed {
                n as f64 - 0.5 - v
            } else {
                v - 0.5
            }
        };
        (
            flip(x, self.width, self.cols_reversed),
            flip(y, self.height, self.rows_up),
        )
    }

    /// The image point of continuous voxel coordinates `(c, r)` (along `cols`, `rows`): the
    /// inverse of [`SlicePlane::voxel_coords`].
    pub fn image_point(&self, c: f64, r: f64) -> (f64, f64) {
        let flip = |v: f64, n: usize, reversed: bool| {
            if reversed {
                n as f64 - 0.5 - v
            } else {
                v + 0.5
            }
        };
        (
            flip(c, self.width, self.cols_reversed),
            flip(r, self.height, self.rows_up),
        )
    }
}

/// The world axis (0 = x, 1 = y, 2 = z, RAS) nearest to the direction of voxel axis
/// `voxel_axis` under `affine`, and whether the voxel axis runs its positive way.
fn nearest_world_axis(affine: &glam::DMat4, voxel_axis: usize) -> (usize, bool) {
    let d = affine.col(voxel_axis).truncate();
    let a = d.abs();
    let world = if a.x >= a.y && a.x >= a.z {
        0
    } else if a.y >= a.z {
        1
    } else {
        2
    };
    (world, d[world] > 0.0)
}

/// Slice `index` along voxel axis `axis` (0 = i, 1 = j, 2 = k) of `scan` in grey through
/// `window`, with the segmentation blended over it and the mesh's cross-section drawn on top
/// (each optional).
pub fn render_slice(
    scan: &ImageVolume,
    window: Window,
    axis: usize,
    index: usize,
    overlay: Option<&Overlay>,
    outline: Option<&Outline>,
) -> Result<SliceImage, SliceError> {
    let plane = SlicePlane::oriented(scan.dims, &scan.affine, axis)?;
    if index >= scan.dims[axis] {
        return Err(SliceError::Index {
            index,
            axis,
            slices: scan.dims[axis],
        });
    }
    if let Some(o) = overlay
        && o.labels.dims != scan.dims
    {
        return Err(SliceError::OverlayGrid {
            segmentation: o.labels.dims,
            scan: scan.dims,
        });
    }
    let (width, height) = (plane.width, plane.height);
    let voxel = |u: usize, row: usize| {
        let [i, j, k] = plane.voxel(index, u, row);
        scan.index(i, j, k)
    };
    let mut rgba = vec![255u8; width * height * 4];
    for row in 0..height {
        for u in 0..width {
            let at = voxel(u, row);
            let g = window.grey(scan.data[at]) as f32;
            let mut px = [g, g, g];
            if let Some(o) = overlay {
                let label = o.labels.data[at] as usize;
                if label > 0
                    && let Some(c) = o.colours.get(label)
                {
                    for ch in 0..3 {
                        px[ch] += (c[ch] as f32 - px[ch]) * o.opacity;
                    }
                }
            }
            let p = (row * width + u) * 4;
            for ch in 0..3 {
                rgba[p + ch] = px[ch].round() as u8;
            }
        }
    }
    let mut image = SliceImage {
        width,
        height,
        rgba,
        pixel_aspect: spacing(scan, plane.rows) / spacing(scan, plane.cols),
    };
    if let Some(outline) = outline {
        draw_outline(&mut image, scan, &plane, index, outline);
    }
    Ok(image)
}

fn spacing(scan: &ImageVolume, axis: usize) -> f64 {
    let s = scan.spacing()[axis];
    if s.is_finite() && s > 0.0 { s } else { 1.0 }
}

/// Where the mesh's triangles cross the slice's plane, as line segments in the image.
fn draw_outline(
    image: &mut SliceImage,
    scan: &ImageVolume,
    plane: &SlicePlane,
    index: usize,
    outline: &Outline,
) {
    let to_voxel = scan.affine.inverse();
    let voxels: Vec<DVec3> = outline
        .mesh
        .positions
        .iter()
        .map(|p| to_voxel.transform_point3(p.as_dvec3()))
        .collect();
    let at = index as f64;
    for (f, tri) in outline.mesh.triangles.iter().enumerate() {
        let p = tri.map(|v| voxels[v as usize]);
        let d = p.map(|q| q[plane.axis] - at);
        let mut crossings = Vec::with_capacity(2);
        for e in 0..3 {
            let (a, b) = (e, (e + 1) % 3);
            if (d[a] < 0.0) != (d[b] < 0.0) {
                let t = d[a] / (d[a] - d[b]);
                let q = p[a] + (p[b] - p[a]) * t;
                crossings.push(plane.image_point(q[plane.cols], q[plane.rows]));
            }
        }
        if let [a, b] = crossings[..] {
            let class = outline.mesh.face_class[f] as usize;
            let colour = outline.colours.get(class).copied().unwrap_or([255; 3]);
            draw_line(image, a, b, colour);
        }
    }
}

/// A one-pixel line (DDA) between two image points, clipped to the image.
fn draw_line(image: &mut SliceImage, a: (f64, f64), b: (f64, f64), colour: [u8; 3]) {
    let steps = (b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil().max(1.0) as usize;
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
        // The pixel the point lies in.
        let (x, y) = (x.floor(), y.floor());
        if x >= 0.0 && y >= 0.0 && (x as usize) < image.width && (y as usize) < image.height {
            let p = (y as usize * image.width + x as usize) * 4;
            image.rgba[p..p + 3].copy_from_slice(&colour);
        }
    }
}

/// Along each voxel axis, the slice holding the most labelled (non-zero) voxels of `labels`
/// (the first such slice on a tie), or `None` when nothing is labelled: where the views must
/// look to show a small region (what the network marked in a scan where it found no organ),
/// which the middle slices usually miss.
pub fn busiest_slices(labels: &LabelVolume) -> Option<[usize; 3]> {
    let [ni, nj, nk] = labels.dims;
    let mut counts = [vec![0usize; ni], vec![0usize; nj], vec![0usize; nk]];
    for (n, &v) in labels.data.iter().enumerate() {
        if v != 0 {
            let (i, j, k) = (n % ni, (n / ni) % nj, n / (ni * nj));
            counts[0][i] += 1;
            counts[1][j] += 1;
            counts[2][k] += 1;
        }
    }
    let busiest = |c: &[usize]| {
        // max_by_key keeps the last maximum: search the reversed indices for the first.
        (0..c.len())
            .rev()
            .max_by_key(|&s| c[s])
            .filter(|&s| c[s] > 0)
    };
    Some([
        busiest(&counts[0])?,
        busiest(&counts[1])?,
        busiest(&counts[2])?,
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{ClassInfo, ClassKind, ClassTable};
    use glam::{DMat4, Vec3};

    /// A 20×16×12 scan with anisotropic spacing whose intensity is 10·i + j, and a label box.
    fn scan_and_labels() -> (ImageVolume, LabelVolume) {
        let dims = [20, 16, 12];
        let affine = DMat4::from_scale(DVec3::new(1.0, 2.0, 3.0));
        let mut data = Vec::new();
        let mut labels = Vec::new();
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    data.push((10 * i + j) as f32);
                    let inside = (5..10).contains(&i) && (4..8).contains(&j) && (3..6).contains(&k);
                    labels.push(u16::from(inside));
                }
            }
        }
        (
            ImageVolume::new(dims, data, affine).unwrap(),
            LabelVolume::new(dims, labels, affine).unwrap(),
        )
    }

    #[test]
    fn slices_are_named_by_the_patient_s_planes_and_directions_whatever_the_storage_order() {
        // In voxel order (SlicePlane::new); `oriented` below shows every plane the same way.
        let name = |affine: &DMat4, axis: usize| {
            let o = SliceOrientation::of(affine, &SlicePlane::new([4, 4, 4], axis).unwrap());
            format!("{} {}{}{}{}", o.plane, o.left, o.right, o.bottom, o.top)
        };
        let oriented = |affine: &DMat4| {
            [0, 1, 2].map(|axis| {
                let plane = SlicePlane::oriented([4, 5, 6], affine, axis).unwrap();
                let o = SliceOrientation::of(affine, &plane);
                format!("{} {}{}{}{}", o.plane, o.left, o.right, o.bottom, o.top)
            })
        };
        // RAS: sagittal (columns j: P→A, rows k: I→S), coronal, axial with the patient's
        // right on the right and anterior up.
        let ras = DMat4::from_scale(DVec3::new(1.0, 2.0, 3.0));
        assert_eq!(
            [0, 1, 2].map(|a| name(&ras, a)),
            ["Sagittal PAIS", "Coronal LRIS", "Axial LRPA"]
        );
        // LPS (as DICOM-derived files often are): the same planes, mirrored left-right and
        // front-back.
        let lps = DMat4::from_scale(DVec3::new(-1.0, -1.0, 1.0));
        assert_eq!(
            [0, 1, 2].map(|a| name(&lps, a)),
            ["Sagittal APIS", "Coronal RLIS", "Axial RLAP"]
        );
        // A sagittal series read as AIL: i runs anterior, j inferior, k left, so the slices
        // that fix i are coronal (columns j run inferior, rows k run left, upwards) and those
        // that fix k are the sagittal ones it was taken in, superior at the bottom.
        let ail = DMat4::from_cols(
            glam::DVec4::new(0.0, 0.7, 0.0, 0.0),
            glam::DVec4::new(0.0, 0.0, -0.7, 0.0),
            glam::DVec4::new(-1.1, 0.0, 0.0, 0.0),
            glam::DVec4::new(93.0, -258.0, 197.0, 1.0),
        );
        assert_eq!(
            [0, 1, 2].map(|a| name(&ail, a)),
            ["Coronal SIRL", "Axial PARL", "Sagittal PASI"]
        );
        // A 30° oblique axial stack is still named by its nearest plane.
        let (s30, c30) = (0.5, 0.75f64.sqrt());
        let oblique = DMat4::from_cols(
            glam::DVec4::new(1.0, 0.0, 0.0, 0.0),
            glam::DVec4::new(0.0, c30, s30, 0.0),
            glam::DVec4::new(0.0, -s30, c30, 0.0),
            glam::DVec4::W,
        );
        assert_eq!(name(&oblique, 2), "Axial LRPA");
        // Oriented, each storage order shows each plane as RAS does, the views in its order.
        assert_eq!(
            oriented(&ras),
            ["Sagittal PAIS", "Coronal LRIS", "Axial LRPA"]
        );
        assert_eq!(
            oriented(&lps),
            ["Sagittal PAIS", "Coronal LRIS", "Axial LRPA"]
        );
        assert_eq!(
            oriented(&ail),
            ["Coronal LRIS", "Axial LRPA", "Sagittal PAIS"]
        );
        assert_eq!(oriented(&oblique)[2], "Axial LRPA");
    }

    #[test]
    fn the_busiest_slices_hold_the_most_marks_and_nothing_marked_has_none() {
        let (_, mut labels) = scan_and_labels();
        // The box i 5..10, j 4..8, k 3..6 has as many marks in each of its slices: the first.
        assert_eq!(busiest_slices(&labels), Some([5, 4, 3]));
        // Three more marks in slice i 8 (at j 12, k 3..6): i 8 now leads; j and k keep theirs.
        for k in 3..6 {
            let n = 8 + 20 * (12 + 16 * k);
            labels.data[n] = 2;
        }
        assert_eq!(busiest_slices(&labels), Some([8, 4, 3]));
        labels.data.iter_mut().for_each(|v| *v = 0);
        assert_eq!(busiest_slices(&labels), None);
    }

    #[test]
    fn axial_slice_shows_the_voxels_with_the_row_axis_up() {
        let (scan, _) = scan_and_labels();
        let w = Window { lo: 0.0, hi: 255.0 };
        let img = render_slice(&scan, w, 2, 4, None, None).unwrap();
        assert_eq!((img.width, img.height), (20, 16));
        assert!((img.pixel_aspect - 2.0).abs() < 1e-12);
        // Row 0 is j = 15; pixel (u = i) has intensity 10 i + j.
        for (u, row) in [(0, 0), (7, 3), (19, 15)] {
            let expect = (10 * u + (15 - row)) as u8;
            assert_eq!(img.rgba[(row * 20 + u) * 4], expect, "({u}, {row})");
        }
        let sag = render_slice(&scan, w, 0, 3, None, None).unwrap();
        assert_eq!((sag.width, sag.height), (16, 12));
        assert!((sag.pixel_aspect - 1.5).abs() < 1e-12);
        assert_eq!(sag.rgba[(11 * 16 + 5) * 4], 35); // row 11 = k 0, u = j 5, i 3
    }

    #[test]
    fn overlay_tints_exactly_the_labelled_voxels() {
        let (scan, labels) = scan_and_labels();
        let w = Window { lo: 0.0, hi: 1e9 }; // all black
        let colours = [[0, 0, 0], [200, 100, 0]];
        let o = Overlay {
            labels: &labels,
            colours: &colours,
            opacity: 0.5,
        };
        let img = render_slice(&scan, w, 2, 4, Some(&o), None).unwrap();
        let mut tinted = 0;
        for row in 0..img.height {
            for u in 0..img.width {
                let p = (row * img.width + u) * 4;
                let j = 15 - row;
                let inside = (5..10).contains(&u) && (4..8).contains(&j);
                assert_eq!(img.rgba[p] == 100, inside, "({u}, {row})");
                tinted += usize::from(inside);
            }
        }
        assert_eq!(tinted, 5 * 4);
        let wrong = LabelVolume::new([2, 2, 2], vec![0; 8], DMat4::IDENTITY).unwrap();
        let bad = Overlay {
            labels: &wrong,
            colours: &colours,
            opacity: 0.5,
        };
        assert!(render_slice(&scan, w, 2, 4, Some(&bad), None).is_err());
        assert!(render_slice(&scan, w, 3, 0, None, None).is_err());
        assert!(render_slice(&scan, w, 2, 12, None, None).is_err());
    }

    #[test]
    fn outline_of_a_triangle_crossing_the_plane_lands_where_it_crosses() {
        let (scan, _) = scan_and_labels();
        // World mm → voxel: x/1, y/2, z/3. A triangle spanning k = 2..8 in the plane j = 5.
        let positions = vec![
            Vec3::new(4.0, 10.0, 6.0),
            Vec3::new(14.0, 10.0, 6.0),
            Vec3::new(9.0, 10.0, 24.0),
        ];
        let classes = ClassTable {
            classes: vec![ClassInfo {
                name: "A".into(),
                colour: [1.0, 0.0, 0.0],
                kind: ClassKind::Part,
                supervised: true,
            }],
        };
        let mesh = LabeledMesh::new(positions, vec![[0, 1, 2]], vec![0], classes).unwrap();
        let colours = [[255, 0, 0]];
        let outline = Outline {
            mesh: &mesh,
            colours: &colours,
        };
        let w = Window { lo: 0.0, hi: 1e9 };
        // Axial slice k = 5 (z = 15 mm, halfway up): the triangle is cut at x in [6.5, 11.5].
        let img = render_slice(&scan, w, 2, 5, None, Some(&outline)).unwrap();
        let row = 15 - 5; // j = 5
        let red: Vec<usize> = (0..img.width)
            .filter(|&u| img.rgba[(row * img.width + u) * 4] == 255)
            .collect();
        assert!(!red.is_empty());
        assert!(red[0] == 6 || red[0] == 7, "{red:?}");
        assert!(
            *red.last().unwrap() == 11 || *red.last().unwrap() == 12,
            "{red:?}"
        );
        let elsewhere = img.rgba.chunks(4).filter(|p| p[0] == 255).count();
        assert_eq!(elsewhere, red.len(), "only row j = 5 is drawn");
        // A slice the triangle does not reach has no outline.
        let none = render_slice(&scan, w, 2, 10, None, Some(&outline)).unwrap();
        assert!(none.rgba.chunks(4).all(|p| p[0] == 0));
    }

    #[test]
    fn window_ignores_outliers() {
        let dims = [100, 10, 10];
        let mut data: Vec<f32> = (0..10_000).map(|i| (i % 100) as f32).collect();
        data[0] = 1e9;
        data[1] = f32::NAN;
        let scan = ImageVolume::new(dims, data, DMat4::IDENTITY).unwrap();
        let w = Window::of(&scan);
        assert!(w.lo <= 2.0 && (97.0..=99.0).contains(&w.hi), "{w:?}");
    }
}
