//! The caps on what an input may ask for, in one place.
//!
//! Specs, label volumes, weights files and training configs come from users and from files
//! of unknown origin. Each count that decides how much work or memory follows (parts,
//! walls, cells, faces, voxels) is checked against one of these caps before that work
//! starts, and a refusal says which cap and by how much, e.g. "parts in the template spec is
//! 300000, the limit is 255 (printmesh::limits::MAX_PARTS)". Every value leaves ample room
//! above the shipped models and the configs in `models/*.json` and `results/*/*.json`.

use std::fmt;
use std::io::Read;
use std::path::Path;

/// One cap: its name (the const's, for messages) and its value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limit {
    /// The name of the const in this module, e.g. `"MAX_PARTS"`.
    pub name: &'static str,
    /// The largest value allowed (inclusive).
    pub max: u64,
}

impl Limit {
    /// The cap as a `usize` (saturating where `usize` is narrower than the cap).
    pub const fn usize(self) -> usize {
        if self.max > usize::MAX as u64 {
            usize::MAX
        } else {
            self.max as usize
        }
    }

    /// `Ok` when `value` is within the cap; otherwise the refusal, naming `what` was counted.
    pub fn check<T: TryInto<u64>>(self, what: &str, value: T) -> Result<(), LimitExceeded> {
        let value = value.try_into().unwrap_or(u64::MAX);
        if value <= self.max {
            Ok(())
        } else {
            Err(LimitExceeded {
                what: what.to_string(),
                value,
                at_least: false,
                limit: self,
            })
        }
    }
}

/// An input asked for more than a [`Limit`] allows.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub struct LimitExceeded {
    /// What was counted, e.g. "parts in the template spec".
    pub what: String,
    /// Its value (a lower bound when `at_least`).
    pub value: u64,
    /// Whether only a lower bound of the value is known (a stream read up to the cap).
    pub at_least: bool,
    /// The cap it exceeds.
    pub limit: Limit,
}

impl fmt::Display for LimitExceeded {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let at_least = if self.at_least { "at least " } else { "" };
        write!(
            f,
            "{} is {at_least}{}, the limit is {} (printmesh::limits::{})",
            self.what, self.value, self.limit.max, self.limit.name
        )
    }
}

const fn limit(name: &'static str, max: u64) -> Limit {
    Limit { name, max }
}

/// Parts of one class table (template spec, label spec, weights file). The shipped organs have
/// 2–5; 255 is what an 8-bit label map holds beside background (TotalSegmentator's 117
/// classes fit), and the U-Net predicts one channel per part.
pub const MAX_PARTS: Limit = limit("MAX_PARTS", 255);

/// Walls (touching pairs of parts) of one class table. The shipped organs have 1–4; real
/// segmentations have a handful of neighbours per structure, and 4096 is 16 per part at
/// [`MAX_PARTS`] (a noise volume, where every label touches every other, is refused).
pub const MAX_WALLS: Limit = limit("MAX_WALLS", 4096);

/// Classes (parts and walls) of one class table: [`MAX_PARTS`] + [`MAX_WALLS`].
pub const MAX_CLASSES: Limit = limit("MAX_CLASSES", MAX_PARTS.max + MAX_WALLS.max);

/// Cells of a template spec. Each cell is one part or two (split), so a valid spec has at
/// most one cell per part; gluing is quadratic in the cells, and 255 cells build in seconds.
pub const MAX_TEMPLATE_CELLS: Limit = limit("MAX_TEMPLATE_CELLS", MAX_PARTS.max);

/// Largest |coordinate| of a cell's `at` in a template spec (construction frame, cells of
/// edge length 2): far beyond any arrangement of [`MAX_TEMPLATE_CELLS`] cells, small enough
/// that welding at 1e-7 keeps its precision.
pub const MAX_CELL_COORDINATE: Limit = limit("MAX_CELL_COORDINATE", 1000);

/// Subdivision levels of a template (each multiplies its faces by 4). The shipped models use
/// level 1 and the CLI offers 0..=6; level 6 of the lungs preset is about 1M faces.
pub const MAX_SUBDIVISION_LEVELS: Limit = limit("MAX_SUBDIVISION_LEVELS", 6);

/// Faces of a built template (checked from the glued cells' faces × 4^levels before any
/// subdivision): 4 × the largest preset at [`MAX_SUBDIVISION_LEVELS`], about 100 MB of mesh.
pub const MAX_TEMPLATE_FACES: Limit = limit("MAX_TEMPLATE_FACES", 1 << 22);

/// Labels `printmesh surface` meshes in one volume (each becomes a part): [`MAX_PARTS`].
pub const MAX_SURFACE_LABELS: Limit = limit("MAX_SURFACE_LABELS", MAX_PARTS.max);

/// Voxels of a label volume `printmesh surface` meshes (and [`crate::surface::extract`]
/// takes): 2^28, a 512 × 512 × 1024 CT segmentation. `surface` decodes the file straight into
/// u16 labels and turns them into slots in place, within a read budget of this many u16
/// labels (512 MiB: the larger of the stored samples and the labels must fit, so u8 and u16
/// maps reach the cap, f32 maps half of it, and a header claiming more is refused before
/// anything is read or inflated). What scales with the volume is then the file in memory
/// plus 2 bytes a voxel, at most ~1.1 GB; 601 MB measured for 512³ u8 labels around a
/// 1.9M-face surface (863 MB when the labels went through f32).
pub const MAX_SURFACE_VOXELS: Limit = limit("MAX_SURFACE_VOXELS", 1 << 28);

/// Faces of the surface `printmesh surface` builds (voxel faces between different labels,
/// each two triangles), counted in one pass over the voxels before anything is built. The
/// CLI holds at most about 390 bytes a face at its peak (the net while it is smoothed and
/// untangled; then the mesh while its quality is checked; measured peak RSS: 385 B a face on
/// a 64³ checkerboard of 0.79M faces, 347 on an 88³ checkerboard of 2.04M, 240 beside the
/// volume on a 256³ ball of three labels with 0.26M; 700 B a face before the net and the
/// checks were slimmed), so at most about 800 MB, and about a minute of work, at the cap of
/// 2^21 faces. A checkerboard or noise volume, each of whose voxel faces is a face, is
/// refused from 0.7M voxels on.
pub const MAX_SURFACE_FACES: Limit = limit("MAX_SURFACE_FACES", 1 << 21);

/// Cases of a synthetic dataset in a training config (`dataset.layout.count`): each is listed
/// before training (about 200 bytes), so a count of 10^12 asked for 216 TB at once. The
/// shipped configs use 64; 65536 phantoms would take weeks to train on.
pub const MAX_DATASET_CASES: Limit = limit("MAX_DATASET_CASES", 1 << 16);

/// Elements of the largest network tensor: grid voxels × channels (2 × U-Net base channels,
/// or the classes, whichever is more). The shipped models: 32³ × 16 = 2^19; the benchmark's
/// largest grid: 128³ × 16 = 2^25; the cap, 2^30 f32 values, is a 4 GiB buffer. Checked on
/// weights files and training configs.
pub const MAX_GRID_VOXEL_CHANNELS: Limit = limit("MAX_GRID_VOXEL_CHANNELS", 1 << 30);

/// Mesh-decoder stages (each on a template subdivided once more), in training configs and
/// weights files alike: a file may describe only what training can make. The shipped models
/// and training configs use 3; 5 stages from a level-2 template end on a level-6 mesh, the
/// [`MAX_SUBDIVISION_LEVELS`] that [`check_last_decoder_stage`] also holds them to.
pub const MAX_DECODER_STAGES: Limit = limit("MAX_DECODER_STAGES", 5);

/// The last mesh-decoder stage works on the template subdivided `stages - 1` more times:
/// its level, `template_level + stages - 1`, is capped as a template's is
/// ([`MAX_SUBDIVISION_LEVELS`]). One check for training configs and weights files.
pub fn check_last_decoder_stage(template_level: u64, stages: u64) -> Result<(), LimitExceeded> {
    MAX_SUBDIVISION_LEVELS.check(
        "subdivision levels of the last decoder stage (template_level + decoder_stages - 1)",
        template_level.saturating_add(stages.saturating_sub(1)),
    )
}

/// The faces of the last mesh-decoder stage, `template_faces × 4^(stages - 1)`, capped as a
/// built template's are ([`MAX_TEMPLATE_FACES`]): checked before the stages are subdivided,
/// so a template of many cells or a large data-based template cannot ask for millions of
/// faces at every level that follows.
pub fn check_decoder_faces(template_faces: u64, stages: u64) -> Result<(), LimitExceeded> {
    let levels = stages.saturating_sub(1).min(32) as u32;
    let faces = template_faces.saturating_mul(1u64 << (2 * levels).min(63));
    MAX_TEMPLATE_FACES.check(
        &format!("faces of the last decoder stage (the template's {template_faces} × 4^{levels})"),
        faces,
    )
}

/// Bytes of a weights file (read one byte past this, so a pipe or a growing file is refused
/// too). The shipped models are about 2 MB; a paper-scale model (32–320 channels, f32) is
/// about 100 MB.
pub const MAX_WEIGHTS_BYTES: Limit = limit("MAX_WEIGHTS_BYTES", 512 << 20);

/// Bytes of a weights file's JSON header (the safetensors reference accepts 100 MB; ours are a
/// few kilobytes, plus a data-based template's mesh): bounds what a hostile file makes the
/// parser read.
pub const MAX_WEIGHTS_HEADER_BYTES: Limit = limit("MAX_WEIGHTS_HEADER_BYTES", 16 << 20);

/// Tensors of one weights file: the shipped models hold about 100.
pub const MAX_WEIGHTS_TENSORS: Limit = limit("MAX_WEIGHTS_TENSORS", 1 << 16);

/// Rank (dimensions) of one tensor in a weights file: the networks' largest is 5 (3D
/// convolution kernels).
pub const MAX_TENSOR_RANK: Limit = limit("MAX_TENSOR_RANK", 8);

/// Bytes a scan reader may allocate by default (`ReadOptions::max_bytes`: the larger of the
/// stored voxel bytes and the f32 volume they become): 2 GiB, larger than any CT or MRI volume
/// printmesh is meant for, small enough to fail cleanly instead of aborting on allocation.
pub const MAX_SCAN_BYTES: Limit = limit("MAX_SCAN_BYTES", 2 << 30);

/// Voxels along one axis of a synthetic phantom (`PhantomOptions::grid`; at least 16): the
/// defaults are 48–96.
pub const MAX_PHANTOM_GRID_SIDE: Limit = limit("MAX_PHANTOM_GRID_SIDE", 1024);

/// Voxels of a synthetic phantom in all: 2^26, 256 MiB of f32 image, so a request cannot
/// exhaust memory (the default heart is 96³, under 2^20).
pub const MAX_PHANTOM_VOXELS: Limit = limit("MAX_PHANTOM_VOXELS", 1 << 26);

/// Bytes of one scan file the page reads: wasm32 addresses 4 GiB, and the file, its decoded
/// volume and the network's buffers must fit together.
pub const MAX_WEB_FILE_BYTES: Limit = limit("MAX_WEB_FILE_BYTES", 768 << 20);

/// Bytes of the volume the page decodes (f32 voxels plus the stored ones), within wasm32's
/// 4 GiB beside [`MAX_WEB_FILE_BYTES`] of file.
pub const MAX_WEB_VOLUME_BYTES: Limit = limit("MAX_WEB_VOLUME_BYTES", 768 << 20);

/// Bytes of a JSON file given on the command line (`template --spec`, `surface --labels`,
/// the `--config` of `train`, `eval` and `low-data`): the presets are 1–2 KB, the shipped
/// training configs 1–3 KB, a spec at [`MAX_PARTS`] and [`MAX_TEMPLATE_CELLS`] about 100 KB.
pub const MAX_SPEC_FILE_BYTES: Limit = limit("MAX_SPEC_FILE_BYTES", 4 << 20);

/// Why a capped text file could not be read ([`read_text_file`]).
#[derive(Debug, thiserror::Error)]
pub enum ReadTextError {
    /// Opening or reading failed (missing file, permissions, not UTF-8).
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file, as given.
        path: String,
        /// What the system said.
        source: std::io::Error,
    },
    /// The file is larger than the cap; it was not read in full.
    #[error("{0}")]
    TooLarge(LimitExceeded),
}

/// Reads a UTF-8 text file of at most `limit.max` bytes ([`read_file`], then UTF-8).
pub fn read_text_file(path: &Path, limit: Limit) -> Result<String, ReadTextError> {
    let bytes = read_file(path, limit)?;
    String::from_utf8(bytes).map_err(|e| ReadTextError::Io {
        path: path.display().to_string(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidData, e),
    })
}

/// Reads a file of at most `limit.max` bytes. The size is checked from the file's metadata
/// before reading, and the read itself stops one byte past the cap, so neither a huge file
/// nor an endless stream (a pipe, a device) is ever read in full.
pub fn read_file(path: &Path, limit: Limit) -> Result<Vec<u8>, ReadTextError> {
    let io = |source| ReadTextError::Io {
        path: path.display().to_string(),
        source,
    };
    let what = format!("the size of {} in bytes", path.display());
    let file = std::fs::File::open(path).map_err(io)?;
    if let Ok(meta) = file.metadata()
        && meta.is_file()
    {
        limit
            .check(&what, meta.len())
            .map_err(ReadTextError::TooLarge)?;
    }
    read_capped(file, limit, &what).map_err(|e| match e {
        CappedRead::Io(source) => io(source),
        CappedRead::TooLarge(e) => ReadTextError::TooLarge(e),
    })
}

enum CappedRead {
    Io(std::io::Error),
    TooLarge(LimitExceeded),
}

/// At most `limit.max` bytes of `reader`; more is refused after reading one byte past the cap.
fn read_capped(reader: impl Read, limit: Limit, what: &str) -> Result<Vec<u8>, CappedRead> {
    let mut bytes = Vec::new();
    reader
        .take(limit.max.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(CappedRead::Io)?;
    if bytes.len() as u64 > limit.max {
        return Err(CappedRead::TooLarge(LimitExceeded {
            what: what.to_string(),
            value: bytes.len() as u64,
            at_least: true,
            limit,
        }));
    }
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refusals_name_the_limit_and_the_value() {
        assert_eq!(MAX_PARTS.check("parts", 255usize), Ok(()));
        let e = MAX_PARTS.check("parts", 300_000usize).unwrap_err();
        assert_eq!(
            e.to_string(),
            "parts is 300000, the limit is 255 (printmesh::limits::MAX_PARTS)"
        );
        assert_eq!(MAX_CLASSES.max, 255 + 4096);
        assert_eq!(MAX_SUBDIVISION_LEVELS.usize(), 6);
    }

    #[test]
    fn the_last_decoder_stage_is_capped_in_level_and_faces() {
        assert_eq!(check_last_decoder_stage(2, 5), Ok(()));
        assert_eq!(
            check_last_decoder_stage(6, 5).unwrap_err().to_string(),
            "subdivision levels of the last decoder stage (template_level + decoder_stages - 1) \
             is 10, the limit is 6 (printmesh::limits::MAX_SUBDIVISION_LEVELS)"
        );
        // Absurd values saturate rather than wrap.
        assert_eq!(
            check_last_decoder_stage(u64::MAX, u64::MAX)
                .unwrap_err()
                .value,
            u64::MAX
        );
        assert_eq!(check_decoder_faces(1 << 14, 5), Ok(()));
        assert_eq!(
            check_decoder_faces((1 << 14) + 1, 5)
                .unwrap_err()
                .to_string(),
            "faces of the last decoder stage (the template's 16385 × 4^4) is 4194560, the limit \
             is 4194304 (printmesh::limits::MAX_TEMPLATE_FACES)"
        );
        assert_eq!(
            check_decoder_faces(3, 1_000_000).unwrap_err().value,
            u64::MAX
        );
        assert_eq!(
            check_decoder_faces(u64::MAX, 1).unwrap_err().value,
            u64::MAX
        );
    }

    #[test]
    fn a_stream_is_read_only_up_to_the_cap() {
        let small = limit("SMALL", 4);
        assert!(matches!(
            read_capped(&b"abcd"[..], small, "x"),
            Ok(s) if s == b"abcd"
        ));
        // An endless stream: refused after 5 bytes, not read for ever.
        let Err(CappedRead::TooLarge(e)) = read_capped(std::io::repeat(b'a'), small, "x") else {
            panic!("an endless stream must be refused");
        };
        assert_eq!(
            e.to_string(),
            "x is at least 5, the limit is 4 (printmesh::limits::SMALL)"
        );
    }

    #[test]
    fn text_files_are_capped_and_must_be_utf8() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.json");
        std::fs::write(&path, b"abcde").unwrap();
        let small = limit("SMALL", 4);
        let Err(ReadTextError::TooLarge(e)) = read_text_file(&path, small) else {
            panic!("a file over the cap must be refused");
        };
        assert_eq!(e.value, 5);
        assert!(!e.at_least, "a regular file's size is known exactly");
        std::fs::write(&path, [0xff, 0xfe]).unwrap();
        assert!(matches!(
            read_text_file(&path, small),
            Err(ReadTextError::Io { .. })
        ));
        assert_eq!(read_file(&path, small).unwrap(), [0xff, 0xfe]);
    }

    #[test]
    fn the_shipped_training_configs_fit_with_room() {
        for text in [
            include_str!("../models/heart.json"),
            include_str!("../models/hippocampus.json"),
            include_str!("../models/lungs.json"),
            include_str!("../results/heart/data_template.train.json"),
            include_str!("../results/heart/independent.train.json"),
            include_str!("../results/heart/no_walls.train.json"),
        ] {
            let c: serde_json::Value = serde_json::from_str(text).unwrap();
            let voxels: u64 = (0..3).map(|i| c["grid"][i].as_u64().unwrap()).product();
            let channels = 2 * c["unet_base_channels"].as_u64().unwrap();
            // At least 64 times the largest tensor, twice the stages, three levels more.
            assert!(64 * voxels * channels <= MAX_GRID_VOXEL_CHANNELS.max);
            let stages = c["decoder_stages"].as_u64().unwrap();
            assert!(stages + 2 <= MAX_DECODER_STAGES.max);
            assert!(c["template_level"].as_u64().unwrap() + 3 <= MAX_SUBDIVISION_LEVELS.max);
            let level = c["template_level"].as_u64().unwrap();
            assert!(check_last_decoder_stage(level + 1, stages + 1).is_ok());
            let cases = c["dataset"]["layout"]["count"].as_u64().unwrap_or(16);
            assert!(64 * cases <= MAX_DATASET_CASES.max);
        }
    }
}
