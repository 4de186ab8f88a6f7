//! The attributes of one DICOM image file that a volume needs: which series it belongs to,
//! its size, and the geometry and rescaling of each of its frames (one for a classic
//! image; one per frame for an enhanced multi-frame file, from its functional groups).

use super::error::DicomError;
use dicom_core::Tag;
use dicom_object::InMemDicomObject;
use dicom_object::mem::InMemElement;
use glam::DVec3;

const SERIES_INSTANCE_UID: Tag = Tag(0x0020, 0x000E);
const SERIES_DESCRIPTION: Tag = Tag(0x0008, 0x103E);
const SERIES_NUMBER: Tag = Tag(0x0020, 0x0011);
const MODALITY: Tag = Tag(0x0008, 0x0060);
const ROWS: Tag = Tag(0x0028, 0x0010);
const COLUMNS: Tag = Tag(0x0028, 0x0011);
const SAMPLES_PER_PIXEL: Tag = Tag(0x0028, 0x0002);
const BITS_ALLOCATED: Tag = Tag(0x0028, 0x0100);
const PIXEL_REPRESENTATION: Tag = Tag(0x0028, 0x0103);
const NUMBER_OF_FRAMES: Tag = Tag(0x0028, 0x0008);
const IMAGE_POSITION: Tag = Tag(0x0020, 0x0032);
const IMAGE_ORIENTATION: Tag = Tag(0x0020, 0x0037);
const PIXEL_SPACING: Tag = Tag(0x0028, 0x0030);
const RESCALE_INTERCEPT: Tag = Tag(0x0028, 0x1052);
const RESCALE_SLOPE: Tag = Tag(0x0028, 0x1053);
// Enhanced multi-frame: the functional groups and the macros that hold the geometry.
const SHARED_GROUPS: Tag = Tag(0x5200, 0x9229);
const PER_FRAME_GROUPS: Tag = Tag(0x5200, 0x9230);
const PLANE_POSITION: Tag = Tag(0x0020, 0x9113);
const PLANE_ORIENTATION: Tag = Tag(0x0020, 0x9116);
const PIXEL_MEASURES: Tag = Tag(0x0028, 0x9110);
const VALUE_TRANSFORMATION: Tag = Tag(0x0028, 0x9145);

/// One image file's attributes.
#[derive(Clone, Debug)]
pub(super) struct Image {
    /// Series Instance UID ("" when the file has none).
    pub series_uid: String,
    /// Series Description.
    pub description: Option<String>,
    /// Series Number.
    pub series_number: Option<i64>,
    /// Modality (CT, MR, ...).
    pub modality: Option<String>,
    /// Columns, rows.
    pub size: [usize; 2],
    /// Samples per pixel (1 for grey images).
    pub samples_per_pixel: u16,
    /// Bits allocated per sample.
    pub bits_allocated: u16,
    /// Pixel Representation: samples are signed (two's complement) rather than unsigned.
    pub signed: bool,
    /// Each frame's geometry, in frame order.
    pub frames: Vec<Frame>,
}

/// Where one frame lies and how its stored values become modality values.
#[derive(Clone, Debug)]
pub(super) struct Frame {
    /// Image Position (Patient): the centre of the first pixel, LPS mm.
    pub position: Option<DVec3>,
    /// Image Orientation (Patient): row then column direction cosines, LPS.
    pub orientation: Option<[f64; 6]>,
    /// Pixel Spacing: between rows, then between columns, mm.
    pub spacing: Option<[f64; 2]>,
    /// (slope, intercept): modality value = slope · stored + intercept.
    pub rescale: (f64, f64),
}

impl Image {
    /// Reads the attributes from a parsed header (`name` for the errors).
    pub fn read(name: &str, obj: &InMemDicomObject) -> Result<Self, DicomError> {
        let text = |tag| {
            obj.get(tag)
                .and_then(|e| e.to_str().ok())
                .map(|s| s.trim().to_string())
                .filter(|s| !s.is_empty())
        };
        let rows = uint(name, obj.get(ROWS), "Rows (0028,0010)")?;
        let cols = uint(name, obj.get(COLUMNS), "Columns (0028,0011)")?;
        let samples_per_pixel = match obj.get(SAMPLES_PER_PIXEL) {
            Some(e) => uint(name, Some(e), "Samples per Pixel (0028,0002)")? as u16,
            None => 1,
        };
        let bits_allocated = uint(name, obj.get(BITS_ALLOCATED), "Bits Allocated (0028,0100)")?;
        let signed = match obj.get(PIXEL_REPRESENTATION) {
            Some(e) => uint(name, Some(e), "Pixel Representation (0028,0103)")? == 1,
            None => false,
        };
        let frame_count = match obj.get(NUMBER_OF_FRAMES) {
            Some(e) => uint(name, Some(e), "Number of Frames (0028,0008)")?,
            None => 1,
        };
        if rows == 0 || cols == 0 || frame_count == 0 {
            return Err(DicomError::BadAttribute {
                file: name.to_string(),
                attribute: "Rows / Columns / Number of Frames",
                value: format!("{rows} / {cols} / {frame_count}"),
                reason: "an image needs at least one pixel and one frame".into(),
            });
        }
        let shared = first_item(obj.get(SHARED_GROUPS));
        let per_frame = obj.get(PER_FRAME_GROUPS).and_then(InMemElement::items);
        if frame_count > 1 && per_frame.is_none_or(|items| items.len() != frame_count) {
            return Err(DicomError::Unsupported {
                file: name.to_string(),
                feature: format!(
                    "a multi-frame image ({frame_count} frames) without one Per-frame Functional \
                     Groups item per frame, so the frames have no positions"
                ),
            });
        }
        let frames = (0..frame_count)
            .map(|f| {
                let levels = Levels {
                    frame: per_frame.and_then(|items| items.get(f)),
                    shared,
                    top: obj,
                };
                levels.frame_geometry(name)
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            series_uid: text(SERIES_INSTANCE_UID).unwrap_or_default(),
            description: text(SERIES_DESCRIPTION),
            series_number: text(SERIES_NUMBER).and_then(|s| s.parse().ok()),
            modality: text(MODALITY),
            size: [cols, rows],
            samples_per_pixel,
            bits_allocated: bits_allocated as u16,
            signed,
            frames,
        })
    }
}

/// Where an attribute may be: a frame's functional groups, the shared ones, the data set.
struct Levels<'a> {
    frame: Option<&'a InMemDicomObject>,
    shared: Option<&'a InMemDicomObject>,
    top: &'a InMemDicomObject,
}

impl Levels<'_> {
    /// `attr` inside the functional-group macro `group` (per frame first, then shared),
    /// else at the top level (classic images).
    fn find(&self, group: Tag, attr: Tag) -> Option<&InMemElement> {
        [self.frame, self.shared]
            .into_iter()
            .flatten()
            .find_map(|g| first_item(g.get(group)).and_then(|m| m.get(attr)))
            .or_else(|| self.top.get(attr))
    }

    fn frame_geometry(&self, name: &str) -> Result<Frame, DicomError> {
        let position = floats::<3>(
            name,
            self.find(PLANE_POSITION, IMAGE_POSITION),
            "Image Position (Patient) (0020,0032)",
        )?;
        let orientation = floats::<6>(
            name,
            self.find(PLANE_ORIENTATION, IMAGE_ORIENTATION),
            "Image Orientation (Patient) (0020,0037)",
        )?;
        let spacing = floats::<2>(
            name,
            self.find(PIXEL_MEASURES, PIXEL_SPACING),
            "Pixel Spacing (0028,0030)",
        )?;
        let slope = floats::<1>(
            name,
            self.find(VALUE_TRANSFORMATION, RESCALE_SLOPE),
            "Rescale Slope (0028,1053)",
        )?;
        let intercept = floats::<1>(
            name,
            self.find(VALUE_TRANSFORMATION, RESCALE_INTERCEPT),
            "Rescale Intercept (0028,1052)",
        )?;
        Ok(Frame {
            position: position.map(DVec3::from_array),
            orientation,
            spacing,
            rescale: (slope.map_or(1.0, |s| s[0]), intercept.map_or(0.0, |i| i[0])),
        })
    }
}

fn first_item(e: Option<&InMemElement>) -> Option<&InMemDicomObject> {
    e.and_then(InMemElement::items).and_then(<[_]>::first)
}

/// A required non-negative integer attribute.
fn uint(
    name: &str,
    e: Option<&InMemElement>,
    attribute: &'static str,
) -> Result<usize, DicomError> {
    let e = e.ok_or_else(|| DicomError::MissingAttribute {
        file: name.to_string(),
        attribute,
    })?;
    e.to_int::<u32>()
        .map(|v| v as usize)
        .map_err(|err| DicomError::BadAttribute {
            file: name.to_string(),
            attribute,
            value: e.to_str().map(|s| s.into_owned()).unwrap_or_default(),
            reason: err.to_string(),
        })
}

/// An optional attribute of exactly N finite numbers (an absent or empty one is `None`).
fn floats<const N: usize>(
    name: &str,
    e: Option<&InMemElement>,
    attribute: &'static str,
) -> Result<Option<[f64; N]>, DicomError> {
    let Some(e) = e else { return Ok(None) };
    let shown = || e.to_str().map(|s| s.into_owned()).unwrap_or_default();
    if shown().trim().is_empty() {
        return Ok(None);
    }
    let bad = |reason: String| DicomError::BadAttribute {
        file: name.to_string(),
        attribute,
        value: shown(),
        reason,
    };
    let values = e.to_multi_float64().map_err(|err| bad(err.to_string()))?;
    let values: [f64; N] = values
        .try_into()
        .map_err(|v: Vec<f64>| bad(format!("{} values where {N} are needed", v.len())))?;
    if values.iter().any(|v| !v.is_finite()) {
        return Err(bad("not a finite number".into()));
    }
    Ok(Some(values))
}
