//! Datasets: the real public layouts (MM-WHS, MSD Task04 hippocampus, TotalSegmentator) with
//! their label mappings onto the template's parts, and synthetic phantoms — selected by a small
//! JSON config. Native only: real cases are files on disk.

use crate::phantom::{PhantomError, PhantomOptions, generate};
use crate::template::Organ;
use crate::volume::{ImageVolume, LabelVolume, ReadOptions, Volume, VolumeError, read_volume_path};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A dataset: a layout and, for a real one, where it lies.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetConfig {
    /// How the cases are named and labelled (`{"kind": "mm_whs"}`, ...).
    pub layout: Layout,
    /// Root folder of a real dataset (unused for `synthetic`).
    #[serde(default)]
    pub root: PathBuf,
}

/// The supported layouts. Label values map onto part labels 1..=P in template order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Layout {
    /// MM-WHS CT or MR: `ct_train_1001_image.nii.gz` + `ct_train_1001_label.nii.gz` in one
    /// folder (or `mr_train_…`). 500 LV blood pool and 205 LV myocardium → LV, 600 RV, 420 LA,
    /// 550 RA; aorta (820) and pulmonary artery (850) → background, as in the paper.
    MmWhs,
    /// MSD Task04_Hippocampus: `imagesTr/hippocampus_XXX.nii.gz` + `labelsTr/…`; 1 anterior,
    /// 2 posterior.
    MsdHippocampus,
    /// TotalSegmentator lungs: `sXXXX/ct.nii.gz` + one binary mask per lobe in
    /// `sXXXX/segmentations/`.
    TotalSegmentatorLungs,
    /// TotalSegmentator `heartchambers_highres`: one multi-label file per case at
    /// `sXXXX/segmentations/heartchambers_highres.nii.gz` (1 myocardium, 2 LA, 3 LV, 4 RA,
    /// 5 RV); myocardium is merged into LV as MM-WHS's is.
    TotalSegmentatorHeart,
    /// Phantoms generated on the fly: seeds `first_seed .. first_seed + count`.
    Synthetic {
        /// The organ of the phantoms.
        organ: Organ,
        /// How many cases.
        count: u64,
        /// The first case's seed. Default 0.
        #[serde(default)]
        first_seed: u64,
        /// Grid, spacing and appearance of the phantoms. Default: the phantoms' defaults.
        /// Boxed: the options are far larger than the other layouts.
        #[serde(default)]
        options: Box<PhantomOptions>,
    },
}

/// One case: where its image and labels come from.
#[derive(Clone, Debug, PartialEq)]
pub struct Case {
    /// Unique within the dataset: the file stem, subject folder or `organ_seed`.
    pub id: String,
    /// Where its image and labels come from.
    pub source: CaseSource,
}

/// Where a case's image and labels come from.
#[derive(Clone, Debug, PartialEq)]
pub enum CaseSource {
    /// Files on disk.
    Files {
        /// The scan.
        image: PathBuf,
        /// The label file(s) and their mapping onto part labels.
        labels: LabelSource,
    },
    /// A phantom generated on load (exact labels).
    Phantom {
        /// Its organ.
        organ: Organ,
        /// Its seed.
        seed: u64,
        /// Its options.
        options: PhantomOptions,
    },
}

/// A real case's labels, as its dataset stores them.
#[derive(Clone, Debug, PartialEq)]
pub enum LabelSource {
    /// One label file whose values map through `map` (value → part label; unlisted → 0).
    Multi {
        /// The label file.
        path: PathBuf,
        /// (file value, part label) pairs.
        map: Vec<(u16, u16)>,
    },
    /// One binary mask file per part label.
    Masks(Vec<(PathBuf, u16)>),
}

/// Why a dataset cannot be listed or a case loaded, naming the folder, case and file.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The folder (root, `imagesTr`, ...) cannot be read.
    #[error("dataset folder {0} cannot be listed: {1}")]
    List(PathBuf, std::io::Error),
    /// The folder holds no case of the layout: usually the wrong root or layout.
    #[error("no cases found under {root} for layout {layout}: expected {expected}")]
    Empty {
        /// The dataset's root.
        root: PathBuf,
        /// The layout's name.
        layout: &'static str,
        /// The files the layout looks for.
        expected: &'static str,
    },
    /// A case's image or label file does not exist.
    #[error("case {case}: {file} is missing")]
    MissingFile {
        /// The case.
        case: String,
        /// The missing file.
        file: PathBuf,
    },
    /// A file does not read as a volume (or a label file's values are not labels).
    #[error("case {case}: {file}: {source}")]
    Read {
        /// The case.
        case: String,
        /// The file.
        file: PathBuf,
        /// The reader's error.
        source: Box<VolumeError>,
    },
    /// A label file is on another grid than its image, so its voxels mean other places.
    #[error("case {case}: {file} is on a different grid than the image ({detail})")]
    GridMismatch {
        /// The case.
        case: String,
        /// The label file.
        file: PathBuf,
        /// Dimensions or affines, and how they differ.
        detail: String,
    },
    /// The config does not parse or a value is out of range.
    #[error("dataset config is not valid: {0}")]
    Config(String),
    /// The config asks for more cases than may be listed
    /// ([`crate::limits::MAX_DATASET_CASES`]).
    #[error("{0}")]
    Limit(#[from] crate::limits::LimitExceeded),
    /// A phantom cannot be generated with these options.
    #[error("case {case}: {source}")]
    Phantom {
        /// The case.
        case: String,
        /// The generator's error.
        source: PhantomError,
    },
}

const MM_WHS_MAP: [(u16, u16); 5] = [(500, 1), (205, 1), (600, 2), (420, 3), (550, 4)];
const MSD_HIPPOCAMPUS_MAP: [(u16, u16); 2] = [(1, 1), (2, 2)];
const TOTALSEG_HEART_MAP: [(u16, u16); 5] = [(1, 1), (3, 1), (5, 2), (2, 3), (4, 4)];
/// Template part order: LR, MR, UR, LL, UL.
const TOTALSEG_LUNG_MASKS: [(&str, u16); 5] = [
    ("lung_lower_lobe_right", 1),
    ("lung_middle_lobe_right", 2),
    ("lung_upper_lobe_right", 3),
    ("lung_lower_lobe_left", 4),
    ("lung_upper_lobe_left", 5),
];

impl DatasetConfig {
    /// Parses a JSON config (unknown fields refused).
    pub fn from_json(text: &str) -> Result<Self, DatasetError> {
        serde_json::from_str(text).map_err(|e| DatasetError::Config(e.to_string()))
    }

    /// Every case of the dataset, sorted by id, checking that each case's files exist. A
    /// synthetic count is checked against [`crate::limits::MAX_DATASET_CASES`] before any case
    /// is listed (training, evaluation and the low-data experiment all list through here).
    pub fn cases(&self) -> Result<Vec<Case>, DatasetError> {
        let root = &self.root;
        let files = |id: String, image: PathBuf, labels: LabelSource| Case {
            id,
            source: CaseSource::Files { image, labels },
        };
        let mut cases = match &self.layout {
            Layout::Synthetic {
                organ,
                count,
                first_seed,
                options,
            } => {
                Layout::check_count(*count)?;
                let last = first_seed
                    .checked_add(*count)
                    .ok_or_else(|| DatasetError::Config("first_seed + count overflows".into()))?;
                return Ok((*first_seed..last)
                    .map(|seed| Case {
                        id: format!("{}_{seed}", organ.name()),
                        source: CaseSource::Phantom {
                            organ: *organ,
                            seed,
                            options: (**options).clone(),
                        },
                    })
                    .collect());
            }
            Layout::MmWhs => files_ending(root, "_image.nii.gz")?
                .into_iter()
                .map(|(id, image)| {
                    let labels = LabelSource::Multi {
                        path: root.join(format!("{id}_label.nii.gz")),
                        map: MM_WHS_MAP.to_vec(),
                    };
                    files(id, image, labels)
                })
                .collect::<Vec<_>>(),
            Layout::MsdHippocampus => files_ending(&root.join("imagesTr"), ".nii.gz")?
                .into_iter()
                .filter(|(id, _)| !id.starts_with("._")) // macOS resource forks ship in the archive
                .map(|(id, image)| {
                    let path = root.join("labelsTr").join(format!("{id}.nii.gz"));
                    files(
                        id,
                        image,
                        LabelSource::Multi {
                            path,
                            map: MSD_HIPPOCAMPUS_MAP.to_vec(),
                        },
                    )
                })
                .collect(),
            Layout::TotalSegmentatorLungs | Layout::TotalSegmentatorHeart => subjects(root)?
                .into_iter()
                .map(|(id, dir)| {
                    let seg = dir.join("segmentations");
                    let labels = if matches!(self.layout, Layout::TotalSegmentatorLungs) {
                        LabelSource::Masks(
                            TOTALSEG_LUNG_MASKS
                                .iter()
                                .map(|(name, l)| (seg.join(format!("{name}.nii.gz")), *l))
                                .collect(),
                        )
                    } else {
                        LabelSource::Multi {
                            path: seg.join("heartchambers_highres.nii.gz"),
                            map: TOTALSEG_HEART_MAP.to_vec(),
                        }
                    };
                    files(id, dir.join("ct.nii.gz"), labels)
                })
                .collect(),
        };
        cases.sort_by(|a, b| a.id.cmp(&b.id));
        if cases.is_empty() {
            let (layout, expected) = self.layout.describe();
            return Err(DatasetError::Empty {
                root: root.clone(),
                layout,
                expected,
            });
        }
        for case in &cases {
            let CaseSource::Files { image, labels } = &case.source else {
                continue;
            };
            for file in std::iter::once(image).chain(labels.files()) {
                if !file.is_file() {
                    return Err(DatasetError::MissingFile {
                        case: case.id.clone(),
                        file: file.clone(),
                    });
                }
            }
        }
        Ok(cases)
    }
}

impl Layout {
    /// A synthetic dataset's `count` within [`crate::limits::MAX_DATASET_CASES`]: each case
    /// is listed (about 200 bytes) before any is used.
    pub fn check_count(count: u64) -> Result<(), crate::limits::LimitExceeded> {
        crate::limits::MAX_DATASET_CASES.check("dataset.layout.count", count)
    }

    /// The layout's name as configs spell it.
    pub fn name(&self) -> &'static str {
        self.describe().0
    }

    fn describe(&self) -> (&'static str, &'static str) {
        match self {
            Layout::MmWhs => (
                "mm_whs",
                "files like ct_train_1001_image.nii.gz + ct_train_1001_label.nii.gz",
            ),
            Layout::MsdHippocampus => (
                "msd_hippocampus",
                "imagesTr/hippocampus_XXX.nii.gz + labelsTr/hippocampus_XXX.nii.gz",
            ),
            Layout::TotalSegmentatorLungs => (
                "total_segmentator_lungs",
                "sXXXX/ct.nii.gz + sXXXX/segmentations/lung_*.nii.gz",
            ),
            Layout::TotalSegmentatorHeart => (
                "total_segmentator_heart",
                "sXXXX/ct.nii.gz + sXXXX/segmentations/heartchambers_highres.nii.gz",
            ),
            Layout::Synthetic { .. } => ("synthetic", "count > 0"),
        }
    }
}

impl LabelSource {
    fn files(&self) -> Vec<&PathBuf> {
        match self {
            LabelSource::Multi { path, .. } => vec![path],
            LabelSource::Masks(masks) => masks.iter().map(|(p, _)| p).collect(),
        }
    }
}

impl Case {
    /// Reads (or generates) the image and the part label volume on the image's grid.
    pub fn load(&self, opts: &ReadOptions) -> Result<(ImageVolume, LabelVolume), DatasetError> {
        let (image, labels) = match &self.source {
            CaseSource::Files { image, labels } => (image, labels),
            CaseSource::Phantom {
                organ,
                seed,
                options,
            } => {
                let p =
                    generate(*organ, *seed, options).map_err(|source| DatasetError::Phantom {
                        case: self.id.clone(),
                        source,
                    })?;
                return Ok((p.image, p.labels));
            }
        };
        let read = |file: &Path| {
            read_volume_path(file, opts)
                .map(|s| s.volume)
                .map_err(|source| DatasetError::Read {
                    case: self.id.clone(),
                    file: file.to_path_buf(),
                    source: Box::new(source),
                })
        };
        let image = read(image)?;
        let on_image_grid = |file: &Path, v: Volume<f32>| -> Result<LabelVolume, DatasetError> {
            same_grid(&image, &v).map_err(|detail| DatasetError::GridMismatch {
                case: self.id.clone(),
                file: file.to_path_buf(),
                detail,
            })?;
            v.to_labels().map_err(|source| DatasetError::Read {
                case: self.id.clone(),
                file: file.to_path_buf(),
                source: Box::new(source),
            })
        };
        let mut parts = vec![0u16; image.data.len()];
        match labels {
            LabelSource::Multi { path, map } => {
                let raw = on_image_grid(path, read(path)?)?;
                for (out, &value) in parts.iter_mut().zip(&raw.data) {
                    *out = map
                        .iter()
                        .find(|(from, _)| *from == value)
                        .map_or(0, |&(_, to)| to);
                }
            }
            LabelSource::Masks(masks) => {
                for (path, label) in masks {
                    let mask = on_image_grid(path, read(path)?)?;
                    // Later masks win where TotalSegmentator's masks overlap by a voxel.
                    for (out, &m) in parts.iter_mut().zip(&mask.data) {
                        if m != 0 {
                            *out = *label;
                        }
                    }
                }
            }
        }
        let labels = image
            .with_data(parts)
            .map_err(|e| DatasetError::Config(e.to_string()))?;
        Ok((image, labels))
    }
}

/// Same dimensions, and affines equal to 1e-3 mm (label files are written with the image's
/// header, up to float rounding).
fn same_grid(a: &Volume<f32>, b: &Volume<f32>) -> Result<(), String> {
    if a.dims != b.dims {
        return Err(format!("dimensions {:?} vs {:?}", b.dims, a.dims));
    }
    if !a.affine.abs_diff_eq(b.affine, 1e-3) {
        return Err("affines differ".into());
    }
    Ok(())
}

/// (id, path) of files directly in `dir` whose names end with `suffix` (id = name without it).
fn files_ending(dir: &Path, suffix: &str) -> Result<Vec<(String, PathBuf)>, DatasetError> {
    let entries = std::fs::read_dir(dir).map_err(|e| DatasetError::List(dir.to_path_buf(), e))?;
    Ok(entries
        .filter_map(Result::ok)
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let id = name.strip_suffix(suffix)?.to_string();
            e.path().is_file().then_some((id, e.path()))
        })
        .collect())
}

/// (id, folder) of the subject folders (containing `ct.nii.gz`) of a TotalSegmentator root.
fn subjects(root: &Path) -> Result<Vec<(String, PathBuf)>, DatasetError> {
    let entries = std::fs::read_dir(root).map_err(|e| DatasetError::List(root.to_path_buf(), e))?;
    Ok(entries
        .filter_map(Result::ok)
        .filter(|e| e.path().join("ct.nii.gz").is_file())
        .map(|e| (e.file_name().to_string_lossy().into_owned(), e.path()))
        .collect())
}
