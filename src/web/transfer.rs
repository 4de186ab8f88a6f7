//! Scans, meshes and reconstructions as plain JS objects of typed arrays ("transfer
//! objects"), so that they cross between the page and its compute worker by `postMessage`
//! with their buffers transferred, not copied. The worker reads scans and reconstructs; the
//! page keeps what it shows (slices, the region, the 3D view) in its own wasm instance. The
//! shapes are in www/API.md ("Transfer objects"); a malformed object is an `ArgumentError`.

use super::input::{SeriesOption, Volume, VolumeData};
use super::session::{Reconstruction, SessionData};
use super::{ErrorKind, js_error};
use crate::mesh::{ClassTable, LabeledMesh};
use crate::reconstruct::StageMesh;
use crate::template::Organ;
use crate::view::slices::Window;
use glam::{DMat4, Vec3};
use js_sys::{Array, Float64Array, Object, Reflect};
use std::rc::Rc;
use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;

/// A voxel or index type that crosses as the JS typed array of the same element type.
trait Element: Copy + Sized {
    /// A new JS typed array holding a copy of `data`.
    fn to_js(data: &[Self]) -> JsValue;
    /// The elements of a JS typed array of this type, `None` for anything else.
    fn from_js(value: &JsValue) -> Option<Vec<Self>>;
}

macro_rules! element {
    ($t:ty, $array:ty) => {
        impl Element for $t {
            fn to_js(data: &[Self]) -> JsValue {
                <$array>::from(data).into()
            }
            fn from_js(value: &JsValue) -> Option<Vec<Self>> {
                value.dyn_ref::<$array>().map(<$array>::to_vec)
            }
        }
    };
}
element!(f32, js_sys::Float32Array);
element!(u16, js_sys::Uint16Array);
element!(u32, js_sys::Uint32Array);

fn bad(what: impl std::fmt::Display) -> JsValue {
    js_error(ErrorKind::Argument, format!("transfer object: {what}"))
}

fn set(o: &Object, key: &str, value: impl Into<JsValue>) {
    // Setting a property of a fresh plain object cannot fail.
    let _ = Reflect::set(o, &key.into(), &value.into());
}

fn get(o: &JsValue, key: &str) -> Result<JsValue, JsValue> {
    Reflect::get(o, &key.into()).map_err(|_| bad(format!("cannot read `{key}`")))
}

fn get_string(o: &JsValue, key: &str) -> Result<String, JsValue> {
    get(o, key)?
        .as_string()
        .ok_or_else(|| bad(format!("`{key}` is not a string")))
}

fn get_array<T: Element>(o: &JsValue, key: &str) -> Result<Vec<T>, JsValue> {
    T::from_js(&get(o, key)?).ok_or_else(|| bad(format!("`{key}` is not the typed array expected")))
}

/// `[{ uid, label }]`: the series of a DICOM file set.
pub(crate) fn series_to_js(series: &[SeriesOption]) -> Array {
    series
        .iter()
        .map(|s| {
            let o = Object::new();
            set(&o, "uid", s.uid.as_str());
            set(&o, "label", s.label.as_str());
            JsValue::from(o)
        })
        .collect()
}

fn series_from_js(value: &JsValue) -> Result<Vec<SeriesOption>, JsValue> {
    if value.is_undefined() || value.is_null() {
        return Ok(Vec::new());
    }
    let array = value
        .dyn_ref::<Array>()
        .ok_or_else(|| bad("`series` is not an array"))?;
    array
        .iter()
        .map(|s| {
            Ok(SeriesOption {
                uid: get_string(&s, "uid")?,
                label: get_string(&s, "label")?,
            })
        })
        .collect()
}

/// `{ dims: [nx, ny, nz], affine: Float64Array(16) (column-major voxel → world), data }`.
fn grid_to_js<T: Element>(v: &crate::volume::Volume<T>) -> JsValue {
    let o = Object::new();
    let dims: Array = v.dims.iter().map(|&n| JsValue::from(n as f64)).collect();
    set(&o, "dims", dims);
    set(
        &o,
        "affine",
        Float64Array::from(&v.affine.to_cols_array()[..]),
    );
    set(&o, "data", T::to_js(&v.data));
    o.into()
}

fn grid_from_js<T: Element>(value: &JsValue) -> Result<crate::volume::Volume<T>, JsValue> {
    let dims = Array::from(&get(value, "dims")?);
    let dims: Vec<usize> = dims
        .iter()
        .map(|d| d.as_f64().filter(|d| d.fract() == 0.0 && *d >= 1.0))
        .collect::<Option<Vec<f64>>>()
        .ok_or_else(|| bad("`dims` must be three positive integers"))?
        .into_iter()
        .map(|d| d as usize)
        .collect();
    let dims: [usize; 3] = dims
        .try_into()
        .map_err(|_| bad("`dims` must be three positive integers"))?;
    let affine = get(value, "affine")?
        .dyn_into::<Float64Array>()
        .map_err(|_| bad("`affine` is not a Float64Array"))?
        .to_vec();
    let affine: [f64; 16] = affine
        .try_into()
        .map_err(|_| bad("`affine` must hold 16 numbers"))?;
    crate::volume::Volume::new(
        dims,
        get_array(value, "data")?,
        DMat4::from_cols_array(&affine),
    )
    .map_err(bad)
}

/// `{ classes: JSON of the class table, positions: Float32Array (x, y, z per vertex),
/// triangles: Uint32Array (3 per face), face_class: Uint32Array }`.
fn mesh_to_js(mesh: &LabeledMesh) -> Result<JsValue, JsValue> {
    let o = Object::new();
    let classes = serde_json::to_string(&mesh.classes).map_err(bad)?;
    let positions: Vec<f32> = mesh.positions.iter().flat_map(|p| p.to_array()).collect();
    let triangles: Vec<u32> = mesh.triangles.iter().flatten().copied().collect();
    set(&o, "classes", classes);
    set(&o, "positions", f32::to_js(&positions));
    set(&o, "triangles", u32::to_js(&triangles));
    set(&o, "face_class", u32::to_js(&mesh.face_class));
    Ok(o.into())
}

/// The mesh of a transfer object, checked ([`LabeledMesh::validate`]): the viewer, the slice
/// outline and the exports index with it.
pub(crate) fn mesh_from_js(value: &JsValue) -> Result<LabeledMesh, JsValue> {
    let classes: ClassTable = serde_json::from_str(&get_string(value, "classes")?).map_err(bad)?;
    let positions: Vec<f32> = get_array(value, "positions")?;
    let triangles: Vec<u32> = get_array(value, "triangles")?;
    if !positions.len().is_multiple_of(3) || !triangles.len().is_multiple_of(3) {
        return Err(bad("`positions` and `triangles` must hold triples"));
    }
    let mesh = LabeledMesh {
        positions: positions
            .chunks_exact(3)
            .map(|p| Vec3::new(p[0], p[1], p[2]))
            .collect(),
        triangles: triangles
            .chunks_exact(3)
            .map(|t| [t[0], t[1], t[2]])
            .collect(),
        face_class: get_array(value, "face_class")?,
        classes,
    };
    mesh.validate().map_err(bad)?;
    Ok(mesh)
}

/// A label volume (`{ dims, affine, data: Uint16Array }`, as [`Reconstruction::segmentation_transfer`]).
pub(crate) fn labels_from_js(value: &JsValue) -> Result<crate::volume::LabelVolume, JsValue> {
    grid_from_js(value)
}

#[wasm_bindgen]
impl Volume {
    /// The scan as a transfer object: `{ name, description, organ, window: [lo, hi], image,
    /// truth, series, series_uid }` (`image` and `truth` as `{ dims, affine, data }`; `truth`
    /// null but for phantoms; `series` as [`Volume::series`], `series_uid` null but for DICOM). The grey window is computed here, so the side that receives it need not.
    pub fn to_transfer(&self) -> JsValue {
        let d = &self.data;
        let o = Object::new();
        let window = d.window();
        set(&o, "name", d.name.as_str());
        set(&o, "description", d.description.as_str());
        set(&o, "organ", d.organ.map(|o| o.name()));
        set(&o, "window", f32::to_js(&[window.lo, window.hi]));
        set(&o, "image", grid_to_js(&d.image));
        set(
            &o,
            "truth",
            d.truth.as_ref().map_or(JsValue::NULL, grid_to_js),
        );
        set(&o, "series", series_to_js(&d.series));
        set(&o, "series_uid", d.series_uid.as_deref());
        o.into()
    }
}

/// The scan of a transfer object made by `Volume.to_transfer` (the worker's scan, in the page).
#[wasm_bindgen]
pub fn volume_from_transfer(transfer: JsValue) -> Result<Volume, JsValue> {
    let t = &transfer;
    let organ = match get(t, "organ")?.as_string() {
        Some(name) => Some(
            name.parse::<Organ>()
                .map_err(|e: crate::template::UnknownOrgan| bad(e))?,
        ),
        None => None,
    };
    let truth = get(t, "truth")?;
    let truth = if truth.is_null() || truth.is_undefined() {
        None
    } else {
        Some(grid_from_js(&truth)?)
    };
    let window = match get_array::<f32>(t, "window")?[..] {
        [lo, hi] if lo.is_finite() && hi.is_finite() && hi > lo => Window { lo, hi },
        _ => return Err(bad("`window` must be [lo, hi] with lo < hi")),
    };
    let mut data = VolumeData::new(
        get_string(t, "name")?,
        get_string(t, "description")?,
        grid_from_js(&get(t, "image")?)?,
        truth,
        organ,
    )
    .with_window(window);
    if let Some(uid) = get(t, "series_uid")?.as_string() {
        data = data.with_series(series_from_js(&get(t, "series")?)?, uid);
    }
    Ok(Volume {
        data: Rc::new(data),
    })
}

#[wasm_bindgen]
impl Reconstruction {
    /// The reconstruction as a transfer object: `{ stats_json, stages: [{ name, mesh }], mesh,
    /// segmentation }` (meshes as `{ classes, positions, triangles, face_class }`, the
    /// segmentation as `{ dims, affine, data: Uint16Array }`); not its scan, which the page
    /// already has.
    pub fn to_transfer(&self) -> Result<JsValue, JsValue> {
        let d = &self.data;
        let stages = Array::new();
        for s in &d.stages {
            let stage = Object::new();
            set(&stage, "name", s.name.as_str());
            set(&stage, "mesh", mesh_to_js(&s.mesh)?);
            stages.push(&stage);
        }
        let o = Object::new();
        set(&o, "stats_json", d.stats_json.as_str());
        set(&o, "stages", stages);
        set(&o, "mesh", mesh_to_js(&d.mesh)?);
        set(&o, "segmentation", self.segmentation_transfer());
        Ok(o.into())
    }

    /// The mesh of one stage as a transfer object, for `export_mesh` in the worker.
    pub fn stage_transfer(&self, stage: usize) -> Result<JsValue, JsValue> {
        mesh_to_js(&self.stage(stage)?.mesh)
    }

    /// The predicted segmentation on the scan's grid as a transfer object, for
    /// `segmentation_nifti` in the worker.
    pub fn segmentation_transfer(&self) -> JsValue {
        grid_to_js(&self.data.segmentation)
    }
}

/// The reconstruction of a transfer object made by `Reconstruction.to_transfer`, of `volume`
/// (the scan it was made from, on this side).
#[wasm_bindgen]
pub fn reconstruction_from_transfer(
    transfer: JsValue,
    volume: &Volume,
) -> Result<Reconstruction, JsValue> {
    let t = &transfer;
    let stages = Array::from(&get(t, "stages")?)
        .iter()
        .map(|s| {
            Ok(StageMesh {
                name: get_string(&s, "name")?,
                mesh: mesh_from_js(&get(&s, "mesh")?)?,
            })
        })
        .collect::<Result<Vec<_>, JsValue>>()?;
    if stages.is_empty() {
        return Err(bad("a reconstruction has at least one stage"));
    }
    let segmentation = labels_from_js(&get(t, "segmentation")?)?;
    if segmentation.dims != volume.data.image.dims {
        return Err(bad(format!(
            "segmentation of {:?} voxels for a scan of {:?}",
            segmentation.dims, volume.data.image.dims
        )));
    }
    Ok(Reconstruction {
        data: Rc::new(SessionData {
            mesh: mesh_from_js(&get(t, "mesh")?)?,
            stages,
            volume: volume.data.clone(),
            segmentation,
            stats_json: get_string(t, "stats_json")?,
        }),
    })
}
