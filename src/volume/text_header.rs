//! Fields of the text headers of NRRD and MetaImage: one number, a list of numbers, the
//! shape, and the `BadHeader` error that quotes the offending value.

use super::error::VolumeError;

/// A malformed field of a text header (NRRD, MetaImage).
pub(crate) fn header_error(
    format: &'static str,
    field: &str,
    value: &str,
    reason: &str,
) -> VolumeError {
    VolumeError::BadHeader {
        format,
        field: field.to_string(),
        value: format!("\"{value}\""),
        reason: reason.to_string(),
    }
}

/// One number of a text header field.
pub(crate) fn parse_field<T: std::str::FromStr>(
    format: &'static str,
    field: &str,
    value: &str,
) -> Result<T, VolumeError> {
    value
        .trim()
        .parse()
        .map_err(|_| header_error(format, field, value, "not a number of the expected kind"))
}

/// The per-axis sizes of a text header (NRRD `dimension` + `sizes`, MetaImage `NDims` +
/// `DimSize`): 3D volumes or 4D series, every size at least 1.
pub(crate) fn parse_shape(
    format: &'static str,
    (ndims_field, ndims_text): (&str, &str),
    (sizes_field, sizes_text): (&str, &str),
) -> Result<Vec<usize>, VolumeError> {
    let ndims: usize = ndims_text
        .trim()
        .parse()
        .map_err(|_| VolumeError::BadHeader {
            format,
            field: ndims_field.to_string(),
            value: format!("\"{ndims_text}\""),
            reason: "not a number of the expected kind".into(),
        })?;
    if !(3..=4).contains(&ndims) {
        return Err(VolumeError::BadDims {
            format,
            dims: format!("{ndims_field} {ndims}"),
            reason: format!("printmesh reads 3D volumes and 4D series ({ndims_field} 3 or 4)"),
        });
    }
    let sizes: Vec<i64> = parse_numbers(format, sizes_field, sizes_text)?;
    if sizes.len() != ndims || sizes.iter().any(|&n| n < 1) {
        return Err(VolumeError::BadDims {
            format,
            dims: format!("{sizes_field}: {sizes_text}"),
            reason: format!("need {ndims} sizes, each at least 1"),
        });
    }
    Ok(sizes
        .iter()
        .map(|&n| usize::try_from(n).unwrap_or(usize::MAX))
        .collect())
}

/// Parses whitespace-separated numbers of a text header field (NRRD, MetaImage).
pub(crate) fn parse_numbers<T: std::str::FromStr>(
    format: &'static str,
    field: &str,
    value: &str,
) -> Result<Vec<T>, VolumeError> {
    value
        .split_whitespace()
        .map(|t| {
            t.parse::<T>().map_err(|_| VolumeError::BadHeader {
                format,
                field: field.to_string(),
                value: format!("\"{value}\""),
                reason: format!("\"{t}\" is not a number of the expected kind"),
            })
        })
        .collect()
}
