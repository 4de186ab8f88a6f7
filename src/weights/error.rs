//! What can go wrong reading or writing a weights file. No burn imports: the fuzz crate
//! compiles this file on its own.

/// Why a weights file was rejected (or could not be written). Every message names the
/// offending tensor or field and, where it helps, what to do.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WeightsError {
    #[error(
        "not a weights file: {len} bytes, shorter than the 8-byte header length of a safetensors file"
    )]
    ShortFile { len: usize },
    #[error("safetensors header of {len} bytes exceeds the limit of {max} bytes")]
    HeaderTooLarge { len: u64, max: u64 },
    #[error(
        "not a weights file: it starts with text ({start:?}), where a safetensors file starts \
         with an 8-byte header length (weights are the .safetensors files `printmesh train` \
         writes, not its JSON configs)"
    )]
    TextFile { start: String },
    #[error(
        "file truncated: the header claims {header_len} bytes but only {available} follow the length field"
    )]
    HeaderTruncated { header_len: u64, available: usize },
    #[error("safetensors header is not a JSON object: {0}")]
    HeaderNotJson(String),
    #[error("safetensors header lists more than {max} tensors")]
    TooManyTensors { max: usize },
    #[error("tensor {name:?}: malformed header entry: {reason}")]
    BadTensorEntry { name: String, reason: String },
    #[error("tensor {name:?}: unknown dtype {dtype:?} (supported: F32, F16)")]
    UnknownDtype { name: String, dtype: String },
    #[error("tensor {name:?}: rank {rank} exceeds the limit of {max}")]
    RankTooLarge {
        name: String,
        rank: usize,
        max: usize,
    },
    #[error(
        "tensor {name:?}: shape {shape:?} of {dtype} needs {expected} bytes but data_offsets span {actual}"
    )]
    TensorSizeMismatch {
        name: String,
        shape: Vec<usize>,
        dtype: &'static str,
        expected: u64,
        actual: u64,
    },
    #[error(
        "tensor {name:?}: data_offsets [{begin}, {end}] lie outside the {data_len}-byte data section"
    )]
    TensorOutOfBounds {
        name: String,
        begin: u64,
        end: u64,
        data_len: usize,
    },
    #[error("tensors {first:?} and {second:?} overlap in the data section")]
    TensorsOverlap { first: String, second: String },
    #[error("data section bytes {begin}..{end} belong to no tensor (the file is corrupt)")]
    DataNotCovered { begin: u64, end: u64 },
    #[error("__metadata__ must map strings to strings: {0}")]
    MetadataNotStrings(String),
    #[error("__metadata__ has no {0:?} entry: this is not a printmesh weights file")]
    MissingMetadata(&'static str),
    #[error(
        "weights format version {found:?} is not supported (this build reads version {supported:?}); use a matching printmesh release"
    )]
    UnsupportedVersion {
        found: String,
        supported: &'static str,
    },
    #[error("the \"printmesh\" metadata does not parse: {0}")]
    MetadataInvalid(String),
    #[error("the \"printmesh\" metadata field {field}: {reason}")]
    MetadataOutOfRange { field: &'static str, reason: String },
    #[error("tensor {name:?} is missing from the file (the model expects shape {expected:?})")]
    MissingTensor { name: String, expected: Vec<usize> },
    #[error("tensor {name:?} in the file is not a parameter of the model")]
    UnexpectedTensor { name: String },
    #[error("tensor {name:?} has shape {found:?} in the file but the model expects {expected:?}")]
    WrongShape {
        name: String,
        expected: Vec<usize>,
        found: Vec<usize>,
    },
    #[error("tensor {name:?}: {values} values for shape {shape:?}")]
    ValueCountMismatch {
        name: String,
        shape: Vec<usize>,
        values: usize,
    },
    #[error("tensor name {0:?} is empty or reserved")]
    BadTensorName(String),
    #[error("parameter {name:?}: {reason}")]
    Parameter { name: String, reason: String },
    #[error("tensor {name:?}: size overflows")]
    Overflow { name: String },
}
