//! Checkpoints: one file, written atomically ([`write_atomic`]: temporary file in the output
//! folder, synced, renamed over the old one, folder synced), holding the step, the
//! data/sampling RNG state, the config, the network (burn's `ModuleRecord`, burnpack bytes)
//! and the Adam state (burn's `OptimizerRecord`, burnpack bytes).
//!
//! Layout: `b"PMCK0001"`, then three sections, each a little-endian `u64` length followed by
//! its bytes: the JSON header ([`CheckpointHeader`]), the model record, the optimiser record.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::TrainError;
use super::config::TrainConfig;
use crate::fsutil::write_atomic;

const MAGIC: &[u8; 8] = b"PMCK0001";
/// File name of the checkpoint inside the output folder.
pub const CHECKPOINT_FILE: &str = "checkpoint.pmck";

/// Where the run stands.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointHeader {
    /// Steps completed: the next step to run.
    pub step: usize,
    /// Seed of the step RNG (ChaCha8), 64 hex digits.
    pub rng_seed: String,
    /// Stream of the step RNG.
    pub rng_stream: u64,
    /// Word position of the step RNG, a decimal string (a `u128`, beyond JSON's numbers).
    pub rng_word_pos: String,
    /// The config of the run that wrote the checkpoint.
    pub config: TrainConfig,
    /// Smallest and largest organ size (mm) of the training cases loaded so far, which the
    /// weights file records: a resumed run has not loaded the cases it met before. Absent in
    /// checkpoints written before it was kept (their resumed runs record the cases they load).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub organ_size_mm: Option<[f64; 2]>,
}

/// A checkpoint in memory.
pub struct Checkpoint {
    /// Step, RNG state and config.
    pub header: CheckpointHeader,
    /// The network's `ModuleRecord` (burnpack bytes).
    pub model: Vec<u8>,
    /// Adam's `OptimizerRecord` (burnpack bytes).
    pub optimizer: Vec<u8>,
}

/// Where a run in `output_dir` keeps its checkpoint.
pub fn checkpoint_path(output_dir: &Path) -> PathBuf {
    output_dir.join(CHECKPOINT_FILE)
}

impl Checkpoint {
    /// The file's bytes: magic, then the three length-prefixed sections.
    fn to_bytes(&self) -> Vec<u8> {
        let header = serde_json::to_vec(&self.header).expect("header serialises");
        let mut bytes = MAGIC.to_vec();
        for section in [&header[..], &self.model[..], &self.optimizer[..]] {
            bytes.extend_from_slice(&(section.len() as u64).to_le_bytes());
            bytes.extend_from_slice(section);
        }
        bytes
    }

    /// Writes atomically ([`write_atomic`]) to `output_dir/checkpoint.pmck`.
    pub fn write(&self, output_dir: &Path) -> Result<PathBuf, TrainError> {
        let path = checkpoint_path(output_dir);
        write_atomic(&path, &self.to_bytes()).map_err(|e| TrainError::Checkpoint {
            path: path.clone(),
            message: e.to_string(),
        })?;
        Ok(path)
    }

    /// Reads a checkpoint, checking the magic and every section's length.
    pub fn read(path: &Path) -> Result<Self, TrainError> {
        let fail = |m: String| TrainError::Checkpoint {
            path: path.to_path_buf(),
            message: m,
        };
        let bytes = std::fs::read(path).map_err(|e| fail(e.to_string()))?;
        if bytes.len() < 8 || &bytes[..8] != MAGIC {
            return Err(fail("not a printmesh checkpoint (bad magic)".into()));
        }
        let mut at = 8usize;
        let mut sections = Vec::with_capacity(3);
        for name in ["header", "model", "optimizer"] {
            let len_end = at + 8;
            if len_end > bytes.len() {
                return Err(fail(format!("truncated before the {name} section")));
            }
            let len = u64::from_le_bytes(bytes[at..len_end].try_into().expect("8 bytes")) as usize;
            let end = len_end
                .checked_add(len)
                .filter(|&e| e <= bytes.len())
                .ok_or_else(|| fail(format!("truncated {name} section")))?;
            sections.push(bytes[len_end..end].to_vec());
            at = end;
        }
        let optimizer = sections.pop().expect("3 sections");
        let model = sections.pop().expect("3 sections");
        let header: CheckpointHeader =
            serde_json::from_slice(&sections[0]).map_err(|e| fail(format!("bad header: {e}")))?;
        Ok(Self {
            header,
            model,
            optimizer,
        })
    }
}
