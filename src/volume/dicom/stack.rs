//! Stacking the frames of one series into a grid: every frame must have the same size,
//! orientation and pixel spacing; the slice order and spacing come from the positions
//! projected on the slice normal (never from Slice Thickness or Instance Number, which
//! scanners fill inconsistently); the affine goes from DICOM's LPS patient frame to RAS.

use super::error::DicomError;
use super::image::Image;
use glam::{DMat4, DVec3, DVec4};

/// Direction cosines that differ by more than this are another orientation.
const ORIENTATION_TOLERANCE: f64 = 1e-4;
/// Relative tolerance on pixel spacing.
const SPACING_TOLERANCE: f64 = 1e-4;
/// Positions closer than this along the normal are the same slice (mm).
const DUPLICATE_MM: f64 = 1e-3;
/// A gap over this many median spacings means slices are missing.
const GAP_FACTOR: f64 = 1.5;
/// A spacing further than this fraction from the median is inconsistent.
const UNEVEN_FRACTION: f64 = 0.2;

/// One slice of the volume: which file and frame it comes from.
#[derive(Clone, Debug)]
pub(super) struct Slice {
    /// Index into the series' files.
    pub file: usize,
    /// Frame within that file.
    pub frame: usize,
    /// (slope, intercept) of its stored values.
    pub rescale: (f64, f64),
}

/// The series as a grid: its slices in k order and the voxel → RAS affine.
#[derive(Clone, Debug)]
pub(super) struct Stack {
    /// Slices, k = 0, 1, ...
    pub slices: Vec<Slice>,
    /// Columns, rows, slices.
    pub dims: [usize; 3],
    /// Voxel (i, j, k) → RAS mm.
    pub affine: DMat4,
    /// The slice normal (row × column), LPS.
    pub normal: DVec3,
    /// Mean distance between slices along the normal, mm.
    pub slice_spacing: f64,
}

/// A frame's name in messages: the file, and the frame when the file has several.
fn label(name: &str, frame: usize, frames: usize) -> String {
    if frames > 1 {
        format!("{name} frame {frame}")
    } else {
        name.to_string()
    }
}

fn show(values: &[f64]) -> String {
    let shown: Vec<String> = values.iter().map(|v| format!("{v}")).collect();
    format!("[{}]", shown.join(", "))
}

/// Orders the frames of `files` (one series) and computes the grid's geometry.
pub(super) fn stack(uid: &str, files: &[(&str, &Image)]) -> Result<Stack, DicomError> {
    let (first_name, first) = files[0];
    let size = first.size;
    for &(name, image) in files {
        if image.size != size {
            return Err(DicomError::MixedSizes {
                first: first_name.to_string(),
                first_size: size,
                file: name.to_string(),
                size: image.size,
            });
        }
        if image.samples_per_pixel != 1 {
            return Err(DicomError::Unsupported {
                file: name.to_string(),
                feature: format!(
                    "{} samples per pixel (colour): a volume needs grey values",
                    image.samples_per_pixel
                ),
            });
        }
    }
    // Every frame with its geometry, in file order.
    struct Placed {
        label: String,
        slice: Slice,
        position: DVec3,
    }
    let mut reference: Option<(String, [f64; 6], [f64; 2])> = None;
    let mut placed = Vec::new();
    for (file, &(name, image)) in files.iter().enumerate() {
        for (frame, g) in image.frames.iter().enumerate() {
            let label = label(name, frame, image.frames.len());
            let missing = |attribute| DicomError::MissingAttribute {
                file: label.clone(),
                attribute,
            };
            let position = g
                .position
                .ok_or_else(|| missing("Image Position (Patient) (0020,0032)"))?;
            let orientation = g
                .orientation
                .ok_or_else(|| missing("Image Orientation (Patient) (0020,0037)"))?;
            let spacing = g
                .spacing
                .ok_or_else(|| missing("Pixel Spacing (0028,0030)"))?;
            match &reference {
                None => reference = Some((label.clone(), orientation, spacing)),
                Some((first, o, s)) => {
                    if o.iter()
                        .zip(&orientation)
                        .any(|(a, b)| (a - b).abs() > ORIENTATION_TOLERANCE)
                    {
                        return Err(DicomError::MixedOrientation {
                            first: first.clone(),
                            first_value: show(o),
                            file: label,
                            value: show(&orientation),
                        });
                    }
                    if s.iter()
                        .zip(&spacing)
                        .any(|(a, b)| (a - b).abs() > SPACING_TOLERANCE * a.abs().max(b.abs()))
                    {
                        return Err(DicomError::MixedPixelSpacing {
                            first: first.clone(),
                            first_value: show(s),
                            file: label,
                            value: show(&spacing),
                        });
                    }
                }
            }
            placed.push(Placed {
                label,
                slice: Slice {
                    file,
                    frame,
                    rescale: g.rescale,
                },
                position,
            });
        }
    }
    let Some((ref_label, orientation, spacing)) = reference else {
        unreachable!("a series has at least one file with at least one frame")
    };
    if placed.len() < 2 {
        return Err(DicomError::SingleImage {
            file: ref_label,
            uid: uid.to_string(),
        });
    }
    let row = DVec3::new(orientation[0], orientation[1], orientation[2]);
    let col = DVec3::new(orientation[3], orientation[4], orientation[5]);
    let normal = row.cross(col);
    let unit = |v: DVec3| (v.length() - 1.0).abs() < 1e-2;
    if !unit(row) || !unit(col) || row.dot(col).abs() > 1e-2 {
        return Err(DicomError::BadAttribute {
            file: ref_label,
            attribute: "Image Orientation (Patient) (0020,0037)",
            value: show(&orientation),
            reason: "the row and column directions must be orthogonal unit vectors".into(),
        });
    }
    if spacing.iter().any(|&s| s <= 0.0) {
        return Err(DicomError::BadAttribute {
            file: ref_label,
            attribute: "Pixel Spacing (0028,0030)",
            value: show(&spacing),
            reason: "pixel spacing must be > 0".into(),
        });
    }
    let (row, col, normal) = (row.normalize(), col.normalize(), normal.normalize());

    // Slice order: position along the normal; ties keep file order for the error message.
    placed.sort_by(|a, b| a.position.dot(normal).total_cmp(&b.position.dot(normal)));
    let along: Vec<f64> = placed.iter().map(|p| p.position.dot(normal)).collect();
    let gaps: Vec<f64> = along.windows(2).map(|w| w[1] - w[0]).collect();
    for (n, &gap) in gaps.iter().enumerate() {
        if gap < DUPLICATE_MM {
            return Err(DicomError::DuplicatePosition {
                file: placed[n].label.clone(),
                other: placed[n + 1].label.clone(),
                position_mm: along[n],
            });
        }
    }
    let mut sorted = gaps.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    for (n, &gap) in gaps.iter().enumerate() {
        let (before, after) = (placed[n].label.clone(), placed[n + 1].label.clone());
        if gap > GAP_FACTOR * median {
            return Err(DicomError::MissingSlices {
                before,
                after,
                gap_mm: gap,
                spacing_mm: median,
                missing: ((gap / median).round() as usize).saturating_sub(1).max(1),
            });
        }
        if (gap - median).abs() > UNEVEN_FRACTION * median {
            return Err(DicomError::InconsistentSpacing {
                before,
                after,
                gap_mm: gap,
                spacing_mm: median,
            });
        }
    }

    // Voxel → LPS: i along a row (the row direction, column spacing), j down the rows, k
    // from the first slice to the last (exact positions even for a tilted gantry, where
    // this axis leans off the normal and the affine is sheared).
    let n = placed.len();
    let first_pos = placed[0].position;
    let k_axis = (placed[n - 1].position - first_pos) / (n - 1) as f64;
    let lps = DMat4::from_cols(
        (row * spacing[1]).extend(0.0),
        (col * spacing[0]).extend(0.0),
        k_axis.extend(0.0),
        first_pos.extend(1.0),
    );
    let lps_to_ras = DMat4::from_diagonal(DVec4::new(-1.0, -1.0, 1.0, 1.0));
    Ok(Stack {
        dims: [size[0], size[1], n],
        affine: lps_to_ras * lps,
        normal,
        slice_spacing: (along[n - 1] - along[0]) / (n - 1) as f64,
        slices: placed.into_iter().map(|p| p.slice).collect(),
    })
}

/// The acquisition plane of a slice normal (LPS): the axis it points along, or oblique
/// when it is more than about 25° off every axis.
pub(super) fn plane(normal: DVec3) -> &'static str {
    let a = normal.abs();
    let largest = a.max_element();
    if largest < 0.9 {
        "oblique"
    } else if a.x == largest {
        "sagittal"
    } else if a.y == largest {
        "coronal"
    } else {
        "axial"
    }
}

#[cfg(test)]
mod tests {
    use super::super::image::Frame;
    use super::*;

    fn image(z: &[f64]) -> Image {
        Image {
            series_uid: "1.2".into(),
            description: None,
            series_number: None,
            modality: Some("CT".into()),
            size: [4, 3],
            samples_per_pixel: 1,
            bits_allocated: 16,
            signed: true,
            frames: z
                .iter()
                .map(|&z| Frame {
                    position: Some(DVec3::new(-10.0, -20.0, z)),
                    orientation: Some([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]),
                    spacing: Some([0.5, 0.25]),
                    rescale: (1.0, -1024.0),
                })
                .collect(),
        }
    }

    #[test]
    fn axial_stack_in_lps_becomes_ras() {
        // Frames given out of order: sorted by position along the normal (+z).
        let img = image(&[4.0, 0.0, 2.0]);
        let s = stack("1.2", &[("f", &img)]).unwrap();
        assert_eq!(s.dims, [4, 3, 3]);
        assert_eq!(
            s.slices.iter().map(|s| s.frame).collect::<Vec<_>>(),
            [1, 2, 0]
        );
        let expected = DMat4::from_cols_array(&[
            -0.25, 0.0, 0.0, 0.0, 0.0, -0.5, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 10.0, 20.0, 0.0, 1.0,
        ]);
        assert!(s.affine.abs_diff_eq(expected, 1e-12), "{:?}", s.affine);
        assert_eq!(plane(s.normal), "axial");
        assert!((s.slice_spacing - 2.0).abs() < 1e-12);
    }

    #[test]
    fn gaps_duplicates_and_uneven_spacing_are_named() {
        let gap = image(&[0.0, 1.0, 2.0, 4.0, 5.0]);
        assert!(matches!(
            stack("1.2", &[("f", &gap)]),
            Err(DicomError::MissingSlices { missing: 1, .. })
        ));
        let dup = image(&[0.0, 1.0, 1.0, 2.0]);
        assert!(matches!(
            stack("1.2", &[("f", &dup)]),
            Err(DicomError::DuplicatePosition { .. })
        ));
        let uneven = image(&[0.0, 1.0, 2.0, 3.3, 4.3]);
        assert!(matches!(
            stack("1.2", &[("f", &uneven)]),
            Err(DicomError::InconsistentSpacing { .. })
        ));
        let single = image(&[0.0]);
        assert!(matches!(
            stack("1.2", &[("f", &single)]),
            Err(DicomError::SingleImage { .. })
        ));
    }
}
