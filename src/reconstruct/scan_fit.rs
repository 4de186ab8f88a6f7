//! Does a scan look like what a model was trained on? Warnings a user sees before the
//! reconstruction (CLI and page): a field of view that cuts the organ off, voxels too coarse
//! for the organ, slices far thicker than the in-plane spacing, and a whole-body field of
//! view given to a model that has no localiser to find the organ in it. They warn and never
//! refuse: the scan may still be fine, but a poor mesh then has a named likely cause.

use crate::volume::ImageVolume;
use crate::volume::preprocess::Crop;
use crate::weights::PreprocessingMeta;

/// Fewest scan voxels across the smallest training organ, along the scan's coarsest axis,
/// before the scan counts as coarse: an eighth of the network grid (4 on the 32³ grid).
const MIN_ORGAN_VOXELS_PER_GRID: f64 = 1.0 / 8.0;

/// Slice thickness over in-plane spacing above which the slices count as thick.
const MAX_ANISOTROPY: f64 = 4.0;

/// Field of view (its largest side) over the largest training organ above which a model
/// without a localiser is unlikely to find the organ by itself.
const MAX_FIELD_WITHOUT_LOCALISER: f64 = 2.5;

/// What the model's metadata says about its training data, and whether it has a localiser.
#[derive(Clone, Copy, Debug)]
pub struct TrainingRange<'a> {
    /// The weights' preprocessing (grid, crop, training organ sizes).
    pub preprocessing: &'a PreprocessingMeta,
    /// Whether a localiser finds the organ in a whole field of view.
    pub has_localiser: bool,
}

/// The warnings for `scan`, each a sentence with the numbers behind it; none when the scan
/// looks like the training data (or the weights do not record enough to tell).
pub fn scan_warnings(scan: &ImageVolume, range: TrainingRange<'_>) -> Vec<String> {
    let pre = range.preprocessing;
    let spacing = scan.spacing();
    let extent: [f64; 3] = std::array::from_fn(|a| scan.dims[a] as f64 * spacing[a]);
    let largest_side = extent.iter().copied().fold(0.0, f64::max);
    let (finest, coarsest) = (spacing.min_element(), spacing.max_element());
    let mut warnings = Vec::new();
    if coarsest > MAX_ANISOTROPY * finest {
        warnings.push(format!(
            "the slices are {coarsest:.2} mm thick against {finest:.2} mm in-plane ({:.1}×): \
             the organ's extent across the slices is coarse (the network resamples it \
             isotropically)",
            coarsest / finest
        ));
    }
    let Some([smallest_organ, largest_organ]) = pre.organ_size_mm else {
        return warnings;
    };
    if pre.crop == Crop::Labels && largest_side < 0.9 * smallest_organ {
        warnings.push(format!(
            "the field of view is {:.0} × {:.0} × {:.0} mm, smaller than the smallest organ in \
             training ({smallest_organ:.0} mm across): the organ is probably cut off",
            extent[0], extent[1], extent[2]
        ));
    }
    let grid_min = pre.grid.iter().copied().min().unwrap_or(0) as f64;
    let organ_voxels = smallest_organ / coarsest;
    if organ_voxels < MIN_ORGAN_VOXELS_PER_GRID * grid_min {
        warnings.push(format!(
            "at {coarsest:.2} mm the smallest organ in training ({smallest_organ:.0} mm) spans \
             {organ_voxels:.1} voxels, where the network sees {grid_min:.0}: expect a blocky, \
             uncertain result"
        ));
    }
    if pre.crop == Crop::Labels
        && !range.has_localiser
        && largest_side > MAX_FIELD_WITHOUT_LOCALISER * largest_organ
    {
        warnings.push(format!(
            "the field of view ({largest_side:.0} mm across) is over {MAX_FIELD_WITHOUT_LOCALISER}× \
             the largest organ in training ({largest_organ:.0} mm) and this model has no \
             localiser: give the organ's region (--roi, or a box drawn on the slice views)"
        ));
    }
    warnings
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::Volume;
    use crate::volume::physical::Resampling;
    use crate::volume::preprocess::Normalisation;
    use glam::{DMat4, DVec3};

    fn meta(crop: Crop, organ: Option<[f64; 2]>) -> PreprocessingMeta {
        PreprocessingMeta {
            grid: [32, 32, 32],
            normalisation: Normalisation::PerInstance,
            crop_margin: 0.1,
            crop,
            resampling: Resampling::Isotropic,
            organ_size_mm: organ,
        }
    }

    fn scan(dims: [usize; 3], spacing: [f64; 3]) -> ImageVolume {
        let n = dims.iter().product();
        Volume::new(
            dims,
            vec![0.0; n],
            DMat4::from_scale(DVec3::from_array(spacing)),
        )
        .unwrap()
    }

    fn warnings(scan: &ImageVolume, pre: &PreprocessingMeta, has_localiser: bool) -> Vec<String> {
        scan_warnings(
            scan,
            TrainingRange {
                preprocessing: pre,
                has_localiser,
            },
        )
    }

    #[test]
    fn a_scan_like_the_training_data_gets_no_warning() {
        // A heart-sized box (120 mm) at 1.5 mm, hearts of 90-130 mm in training.
        let pre = meta(Crop::Labels, Some([90.0, 130.0]));
        assert!(warnings(&scan([80, 80, 80], [1.5; 3]), &pre, false).is_empty());
        // A whole chest (350 mm) is fine with a localiser.
        assert!(warnings(&scan([438, 325, 167], [0.8, 0.8, 1.5]), &pre, true).is_empty());
    }

    #[test]
    fn each_warning_names_its_numbers() {
        let pre = meta(Crop::Labels, Some([90.0, 130.0]));
        // 60 mm across: cut off.
        let w = warnings(&scan([40, 40, 40], [1.5; 3]), &pre, false);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].contains("60 × 60 × 60 mm") && w[0].contains("90 mm"),
            "{w:?}"
        );
        // 1 × 1 × 6 mm: thick slices (6.0×) but 15 voxels across 90 mm, not coarse (4 = 32 / 8).
        let w = warnings(&scan([100, 100, 20], [1.0, 1.0, 6.0]), &pre, false);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].contains("6.00 mm thick") && w[0].contains("6.0×"),
            "{w:?}"
        );
        // 25 mm voxels: 3.6 voxels across the smallest heart.
        let w = warnings(&scan([8, 8, 8], [25.0; 3]), &pre, false);
        assert!(w.iter().any(|s| s.contains("spans 3.6 voxels")), "{w:?}");
        // A 500 mm field of view and no localiser (500 > 2.5 × 130).
        let w = warnings(&scan([500, 400, 300], [1.0; 3]), &pre, false);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].contains("500 mm across") && w[0].contains("no localiser"),
            "{w:?}"
        );
    }

    #[test]
    fn models_trained_on_whole_fields_or_without_sizes_skip_the_organ_checks() {
        let small = scan([40, 40, 40], [1.5; 3]);
        assert!(warnings(&small, &meta(Crop::Full, Some([90.0, 130.0])), false).is_empty());
        assert!(warnings(&small, &meta(Crop::Labels, None), false).is_empty());
        // The slice check needs no training sizes.
        let thick = scan([100, 100, 20], [1.0, 1.0, 6.0]);
        assert_eq!(warnings(&thick, &meta(Crop::Labels, None), false).len(), 1);
    }
}
