//! What the page shows of a scan before (and under) a reconstruction: its slices, and the
//! region drawn on them (the box the reconstruction is limited to, `reconstruct`'s `roi`).
//!
//! The page only converts between its canvas and the slice image's pixels (the fit it draws
//! the image with); image pixels ↔ voxels ↔ world millimetres are [`crate::view::region`]'s.

use super::input::Volume;
use super::session::SliceImage;
use super::{ErrorKind, js_error};
use crate::view::region::{self, format_box};
use crate::view::slices::{Overlay, SliceOrientation, SlicePlane, busiest_slices, render_slice};
use crate::volume::LabelVolume;
use crate::volume::orientation::WorldBox;
use crate::volume::preprocess::VoxelBox;
use wasm_bindgen::prelude::*;

#[wasm_bindgen]
impl Volume {
    /// Number of slices along voxel axis `axis` (0, 1, 2) of the scan.
    pub fn slice_count(&self, axis: usize) -> Result<usize, JsValue> {
        slice_count(&self.data, axis)
    }

    /// Where the slices along voxel axis `axis` lie in the patient: the nearest anatomical
    /// plane and the direction at each edge, as JSON (www/API.md).
    pub fn slice_orientation(&self, axis: usize) -> Result<String, JsValue> {
        slice_orientation(&self.data, axis)
    }

    /// Slice `index` along voxel axis `axis`: the scan alone, in grey, exactly as a
    /// reconstruction of it shows it under its overlays (same window, layout and pixel aspect).
    pub fn slice(&self, axis: usize, index: usize) -> Result<SliceImage, JsValue> {
        let d = &self.data;
        render_slice(&d.image, d.window(), axis, index, None, None)
            .map(SliceImage::from)
            .map_err(|e| js_error(ErrorKind::Argument, e))
    }

    /// This scan with `marks` over it (one label per voxel, x fastest, 0 = unmarked): what a
    /// reconstruction that found no organ marked instead (the rejected error's `marks`).
    /// Throws `ArgumentError` when `marks` does not have one value per voxel.
    pub fn with_marks(&self, marks: Vec<u16>) -> Result<MarkedScan, JsValue> {
        let image = &self.data.image;
        let labels = LabelVolume::new(image.dims, marks, image.affine).map_err(|e| {
            js_error(
                ErrorKind::Argument,
                format!("marks for a {:?} scan: {e}", image.dims),
            )
        })?;
        // One colour for every label the marks hold (found once, not per slice drawn).
        let top = labels.data.iter().copied().max().unwrap_or(0) as usize;
        let mut colours = vec![MARK_COLOUR; top + 1];
        colours[0] = [0, 0, 0];
        Ok(MarkedScan {
            volume: self.data.clone(),
            marks: labels,
            colours,
        })
    }

    /// The region a rectangle dragged on a slice along `axis` selects: `x0, y0, x1, y1` are
    /// two opposite corners in the slice image's pixels (top-left origin, y down; any order).
    /// The region's ranges along the image's two voxel axes come from the rectangle; along
    /// `axis` from `current` (`[i0, j0, k0, i1, j1, k1]`, a region's `voxels`), or the whole
    /// scan. `undefined` when the rectangle touches fewer than two voxels along either axis
    /// (a click) or misses the image; else a region object (see [`Volume::region_from_text`]).
    pub fn region_from_drag(
        &self,
        axis: usize,
        x0: f64,
        y0: f64,
        x1: f64,
        y1: f64,
        current: Option<Vec<u32>>,
    ) -> Result<JsValue, JsValue> {
        let current = current.map(|v| self.voxel_box(&v)).transpose()?;
        let plane = slice_plane(&self.data, axis)?;
        let region = region::drag(self.data.image.dims, &plane, [x0, y0, x1, y1], current);
        Ok(region.map_or(JsValue::UNDEFINED, |r| self.region_object(r)))
    }

    /// The region a box typed as `reconstruct`'s `roi` takes (`"x0,y0,z0,x1,y1,z1"`, world
    /// mm, RAS): the scan's voxels inside it, clipped to the scan. Throws `ArgumentError` for
    /// malformed text; `undefined` when the box misses the scan. A region object is
    /// `{ voxels: Uint32Array [i0, j0, k0, i1, j1, k1] (inclusive), world: Float64Array [x0,
    /// y0, z0, x1, y1, z1] (mm), text }`: `world` is the axis-aligned box of the corner voxels'
    /// centres (on an oblique scan, the world box that contains the voxel box) and `text` is
    /// it rounded to 0.1 mm, for the `roi` field.
    pub fn region_from_text(&self, text: &str) -> Result<JsValue, JsValue> {
        let world = WorldBox::parse(text.trim())
            .map_err(|e| js_error(ErrorKind::Argument, format!("region: {e}")))?;
        Ok(region::voxel_box(&self.data.image, world)
            .map_or(JsValue::UNDEFINED, |r| self.region_object(r)))
    }

    /// Where a region (its `voxels`) lies on the slices along `axis`: `[x0, y0, x1, y1]` in
    /// the slice image's pixels, the outer edges of its voxels (`x0 < x1`, `y0 < y1`).
    pub fn region_slice_rect(&self, axis: usize, voxels: Vec<u32>) -> Result<Vec<f64>, JsValue> {
        let r = self.voxel_box(&voxels)?;
        Ok(region::slice_rect(&slice_plane(&self.data, axis)?, r).to_vec())
    }
}

impl Volume {
    /// `[i0, j0, k0, i1, j1, k1]` from the page as a voxel box of this scan.
    fn voxel_box(&self, v: &[u32]) -> Result<VoxelBox, JsValue> {
        let dims = self.data.image.dims;
        let ok = v.len() == 6 && (0..3).all(|a| v[a] <= v[a + 3] && (v[a + 3] as usize) < dims[a]);
        if !ok {
            return Err(js_error(
                ErrorKind::Argument,
                format!("region voxels {v:?}: want [i0, j0, k0, i1, j1, k1] inside {dims:?}"),
            ));
        }
        Ok(VoxelBox {
            lo: std::array::from_fn(|a| v[a] as usize),
            hi: std::array::from_fn(|a| v[a + 3] as usize),
        })
    }

    /// `{ voxels, world, text }` of a region.
    fn region_object(&self, r: VoxelBox) -> JsValue {
        let world = WorldBox::of_voxels(&self.data.image, r);
        let voxels: Vec<u32> = r.lo.iter().chain(&r.hi).map(|&i| i as u32).collect();
        let corners: Vec<f64> = world
            .lo
            .to_array()
            .into_iter()
            .chain(world.hi.to_array())
            .collect();
        let o = js_sys::Object::new();
        let set = |k: &str, v: JsValue| js_sys::Reflect::set(&o, &k.into(), &v);
        let _ = set("voxels", js_sys::Uint32Array::from(&voxels[..]).into());
        let _ = set("world", js_sys::Float64Array::from(&corners[..]).into());
        let _ = set("text", format_box(&world).into());
        o.into()
    }
}

/// A scan with what a "not found" reconstruction marked on it, shown as the slice views show a
/// reconstruction (`slice_count`, `slice`), the marks in one colour whatever part they name.
#[wasm_bindgen]
pub struct MarkedScan {
    volume: std::rc::Rc<super::input::VolumeData>,
    marks: LabelVolume,
    /// The overlay colour of each label value (0 is not drawn).
    colours: Vec<[u8; 3]>,
}

/// The colour of the marks (magenta): neither a part's colour nor the region outline's yellow,
/// since the marks are not the parts.
const MARK_COLOUR: [u8; 3] = [230, 60, 230];

#[wasm_bindgen]
impl MarkedScan {
    /// Number of slices along voxel axis `axis` (0, 1, 2) of the scan.
    pub fn slice_count(&self, axis: usize) -> Result<usize, JsValue> {
        slice_count(&self.volume, axis)
    }

    /// Where the slices along voxel axis `axis` lie in the patient: the nearest anatomical
    /// plane and the direction at each edge, as JSON (www/API.md).
    pub fn slice_orientation(&self, axis: usize) -> Result<String, JsValue> {
        slice_orientation(&self.volume, axis)
    }

    /// Along each voxel axis, the slice holding the most marks (`[i, j, k]`), for the views to
    /// show them (the middle slices may miss a small marked region); `undefined` when nothing
    /// is marked.
    pub fn busiest_slices(&self) -> Option<Vec<usize>> {
        busiest_slices(&self.marks).map(|s| s.to_vec())
    }

    /// Slice `index` along voxel axis `axis`, with the marks over it when `show_marks`
    /// (`_show_outline` is there for the views' one call for both: there is no mesh).
    pub fn slice(
        &self,
        axis: usize,
        index: usize,
        show_marks: bool,
        _show_outline: bool,
    ) -> Result<SliceImage, JsValue> {
        let overlay = Overlay {
            labels: &self.marks,
            colours: &self.colours,
            opacity: 0.45,
        };
        render_slice(
            &self.volume.image,
            self.volume.window(),
            axis,
            index,
            show_marks.then_some(&overlay),
            None,
        )
        .map(SliceImage::from)
        .map_err(|e| js_error(ErrorKind::Argument, e))
    }
}

/// Where the slices of `volume`'s scan along voxel axis `axis` lie in the patient, as JSON
/// (`{"plane": "Coronal", "right": "R", "left": "L", "top": "S", "bottom": "I"}`,
/// [`SliceOrientation`]), for every object the slice views show.
pub(crate) fn slice_orientation(
    volume: &super::input::VolumeData,
    axis: usize,
) -> Result<String, JsValue> {
    let orientation = SliceOrientation::of(&volume.image.affine, &slice_plane(volume, axis)?);
    serde_json::to_string(&orientation)
        .map_err(|e| js_error(ErrorKind::Viewer, format!("slice orientation: {e}")))
}

/// How the page lays out `volume`'s slices along voxel axis `axis`: in the patient's
/// orientation ([`SlicePlane::oriented`], as [`render_slice`] draws them), for the regions
/// drawn on them and the letters at their edges.
fn slice_plane(volume: &super::input::VolumeData, axis: usize) -> Result<SlicePlane, JsValue> {
    SlicePlane::oriented(volume.image.dims, &volume.image.affine, axis)
        .map_err(|e| js_error(ErrorKind::Argument, e))
}

/// Number of slices of `volume`'s scan along voxel axis `axis`, for every object the slice
/// views show (a scan, a reconstruction of it, the marks on it).
pub(crate) fn slice_count(
    volume: &super::input::VolumeData,
    axis: usize,
) -> Result<usize, JsValue> {
    volume.image.dims.get(axis).copied().ok_or_else(|| {
        js_error(
            ErrorKind::Argument,
            format!("slice axis {axis}: use 0, 1 or 2"),
        )
    })
}
