//! The dataset readers on small fixtures written by the test in each real layout: files are
//! found, labels are mapped onto the template's parts, grids are checked.

use glam::DMat4;
use printmesh::dataset::{DatasetConfig, DatasetError, Layout};
use printmesh::template::Organ;
use printmesh::volume::{ReadOptions, Volume, WriteOptions, write_nifti};
use std::path::Path;

const DIMS: [usize; 3] = [4, 3, 2];

fn affine() -> DMat4 {
    DMat4::from_cols_array(&[
        -0.8, 0.0, 0.0, 0.0, 0.0, -0.8, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 10.0, 20.0, -30.0, 1.0,
    ])
}

fn write(path: &Path, values: &[u16], affine: DMat4) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let v = Volume::new(DIMS, values.to_vec(), affine).unwrap();
    std::fs::write(path, write_nifti(&v, &WriteOptions { gzip: true }).unwrap()).unwrap();
}

fn image(path: &Path) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let data: Vec<f32> = (0..24).map(|i| i as f32 * 10.0 - 100.0).collect();
    let v = Volume::new(DIMS, data, affine()).unwrap();
    std::fs::write(path, write_nifti(&v, &WriteOptions { gzip: true }).unwrap()).unwrap();
}

fn config(layout: &str, root: &Path) -> DatasetConfig {
    DatasetConfig::from_json(&format!(
        "{{\"layout\": {{\"kind\": \"{layout}\"}}, \"root\": {:?}}}",
        root.to_str().unwrap()
    ))
    .unwrap()
}

#[test]
fn mm_whs_merges_lv_myocardium_and_drops_the_great_vessels() {
    let _rng = crate::common::burn_rng_shared();
    let dir = tempfile::tempdir().unwrap();
    let raw = [
        0, 500, 205, 600, 420, 550, 820, 850, 0, 0, 0, 0, 500, 500, 205, 0, 0, 0, 600, 600, 0, 0,
        0, 0,
    ];
    for id in ["ct_train_1002", "ct_train_1001"] {
        image(&dir.path().join(format!("{id}_image.nii.gz")));
        write(
            &dir.path().join(format!("{id}_label.nii.gz")),
            &raw,
            affine(),
        );
    }
    let cases = config("mm_whs", dir.path()).cases().unwrap();
    assert_eq!(
        cases.iter().map(|c| c.id.as_str()).collect::<Vec<_>>(),
        ["ct_train_1001", "ct_train_1002"]
    );
    let (img, labels) = cases[0].load(&ReadOptions::default()).unwrap();
    assert_eq!(img.data[3], -70.0);
    assert_eq!(&labels.data[..8], &[0, 1, 1, 2, 3, 4, 0, 0]);
    assert_eq!(labels.data.iter().filter(|&&l| l == 1).count(), 5);
    assert!(labels.affine.abs_diff_eq(affine(), 1e-6));
}

#[test]
fn msd_hippocampus_and_missing_label_file() {
    let _rng = crate::common::burn_rng_shared();
    let dir = tempfile::tempdir().unwrap();
    image(&dir.path().join("imagesTr/hippocampus_001.nii.gz"));
    let raw: Vec<u16> = (0..24).map(|i| (i % 3) as u16).collect();
    write(
        &dir.path().join("labelsTr/hippocampus_001.nii.gz"),
        &raw,
        affine(),
    );
    let cases = config("msd_hippocampus", dir.path()).cases().unwrap();
    let (_, labels) = cases[0].load(&ReadOptions::default()).unwrap();
    assert_eq!(labels.data, raw);
    image(&dir.path().join("imagesTr/hippocampus_002.nii.gz"));
    match config("msd_hippocampus", dir.path()).cases() {
        Err(DatasetError::MissingFile { case, file }) => {
            assert_eq!(case, "hippocampus_002");
            assert!(file.ends_with("labelsTr/hippocampus_002.nii.gz"));
        }
        other => panic!("expected a missing label file, got {other:?}"),
    }
}

#[test]
fn total_segmentator_lobe_masks_become_template_parts() {
    let _rng = crate::common::burn_rng_shared();
    let dir = tempfile::tempdir().unwrap();
    let subject = dir.path().join("s0001");
    image(&subject.join("ct.nii.gz"));
    // Mask k (in template order LR, MR, UR, LL, UL) covers voxel k + 1.
    let names = [
        "lung_lower_lobe_right",
        "lung_middle_lobe_right",
        "lung_upper_lobe_right",
        "lung_lower_lobe_left",
        "lung_upper_lobe_left",
    ];
    for (k, name) in names.iter().enumerate() {
        let mut mask = vec![0u16; 24];
        mask[k + 1] = 1;
        write(
            &subject.join(format!("segmentations/{name}.nii.gz")),
            &mask,
            affine(),
        );
    }
    let cases = config("total_segmentator_lungs", dir.path())
        .cases()
        .unwrap();
    assert_eq!(cases[0].id, "s0001");
    let (_, labels) = cases[0].load(&ReadOptions::default()).unwrap();
    assert_eq!(&labels.data[..7], &[0, 1, 2, 3, 4, 5, 0]);
    // A mask written on another grid is refused, naming the file.
    let shifted = affine() * DMat4::from_translation(glam::DVec3::new(1.0, 0.0, 0.0));
    write(
        &subject.join("segmentations/lung_upper_lobe_left.nii.gz"),
        &[0; 24],
        shifted,
    );
    let err = cases[0].load(&ReadOptions::default()).unwrap_err();
    assert!(matches!(err, DatasetError::GridMismatch { .. }), "{err}");
    assert!(err.to_string().contains("lung_upper_lobe_left"));
}

#[test]
fn total_segmentator_heart_chambers() {
    let _rng = crate::common::burn_rng_shared();
    let dir = tempfile::tempdir().unwrap();
    let subject = dir.path().join("s0100");
    image(&subject.join("ct.nii.gz"));
    let mut raw = vec![0u16; 24];
    raw[..6].copy_from_slice(&[0, 1, 2, 3, 4, 5]);
    write(
        &subject.join("segmentations/heartchambers_highres.nii.gz"),
        &raw,
        affine(),
    );
    let (_, labels) = config("total_segmentator_heart", dir.path())
        .cases()
        .unwrap()[0]
        .load(&ReadOptions::default())
        .unwrap();
    // myocardium 1 and LV 3 → LV (1); RV 5 → 2; LA 2 → 3; RA 4 → 4.
    assert_eq!(&labels.data[..6], &[0, 1, 3, 1, 4, 2]);
}

#[test]
fn synthetic_cases_are_phantoms_and_empty_layouts_say_what_was_expected() {
    let _rng = crate::common::burn_rng_shared();
    let config = DatasetConfig::from_json(
        r#"{"layout": {"kind": "synthetic", "organ": "hippocampus", "count": 2, "first_seed": 7}}"#,
    )
    .unwrap();
    assert!(matches!(
        config.layout,
        Layout::Synthetic {
            organ: Organ::Hippocampus,
            ..
        }
    ));
    let cases = config.cases().unwrap();
    assert_eq!(
        cases.iter().map(|c| c.id.as_str()).collect::<Vec<_>>(),
        ["hippocampus_7", "hippocampus_8"]
    );
    let (image, labels) = cases[0].load(&ReadOptions::default()).unwrap();
    assert_eq!(image.dims, labels.dims);
    assert!(labels.data.contains(&1) && labels.data.contains(&2));
    let empty = tempfile::tempdir().unwrap();
    let err = self::config("mm_whs", empty.path())
        .cases()
        .unwrap_err()
        .to_string();
    assert!(err.contains("ct_train_1001_image.nii.gz"), "{err}");
    assert!(DatasetConfig::from_json(r#"{"layout": {"kind": "kaggle"}}"#).is_err());
}
