//! What can go wrong reading or writing a weights file. No burn imports: the fuzz crate
//! compiles this file on its own.

/// Why a weights file was rejected (or could not be written). Every message names the
/// offending tensor or field and, where it helps, what to do.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WeightsError {
    #[error(
        "not a weights file: {len} bytes, shorter than the 8-byte header length of a safetensors file"
    )]
    /// Fewer than 8 bytes.
    ShortFile {
        /// The file's length.
        len: usize,
    },
    #[error(
        "safetensors header of {len} bytes exceeds the limit of {max} bytes \
         (printmesh::limits::MAX_WEIGHTS_HEADER_BYTES)"
    )]
    /// The header length exceeds [`MAX_WEIGHTS_HEADER_BYTES`](crate::limits::MAX_WEIGHTS_HEADER_BYTES).
    HeaderTooLarge {
        /// The claimed header length.
        len: u64,
        /// The limit.
        max: u64,
    },
    #[error(
        "not a weights file: it starts with text ({start:?}), where a safetensors file starts \
         with an 8-byte header length (weights are the .safetensors files `printmesh train` \
         writes, not its JSON configs)"
    )]
    /// The file starts with printable text (a JSON config, a README) where a length belongs.
    TextFile {
        /// Its first characters.
        start: String,
    },
    #[error(
        "file truncated: the header claims {header_len} bytes but only {available} follow the length field"
    )]
    /// The file ends inside the header.
    HeaderTruncated {
        /// The claimed header length.
        header_len: u64,
        /// Bytes after the length field.
        available: usize,
    },
    #[error("safetensors header is not a JSON object: {0}")]
    /// The header is not a JSON object (serde_json's reason), or has a duplicate key.
    HeaderNotJson(String),
    #[error(
        "safetensors header lists more than {max} tensors (printmesh::limits::MAX_WEIGHTS_TENSORS)"
    )]
    /// More tensors than [`MAX_WEIGHTS_TENSORS`](crate::limits::MAX_WEIGHTS_TENSORS).
    TooManyTensors {
        /// The limit.
        max: usize,
    },
    #[error("tensor {name:?}: malformed header entry: {reason}")]
    /// A tensor's header entry lacks a field or has one of the wrong type.
    BadTensorEntry {
        /// The tensor.
        name: String,
        /// What is wrong.
        reason: String,
    },
    #[error("tensor {name:?}: unknown dtype {dtype:?} (supported: F32, F16)")]
    /// A dtype other than F32 and F16.
    UnknownDtype {
        /// The tensor.
        name: String,
        /// The dtype as the file spells it.
        dtype: String,
    },
    #[error(
        "tensor {name:?}: rank {rank} exceeds the limit of {max} (printmesh::limits::MAX_TENSOR_RANK)"
    )]
    /// More dimensions than [`MAX_TENSOR_RANK`](crate::limits::MAX_TENSOR_RANK).
    RankTooLarge {
        /// The tensor.
        name: String,
        /// Its rank.
        rank: usize,
        /// The limit.
        max: usize,
    },
    #[error(
        "tensor {name:?}: shape {shape:?} of {dtype} needs {expected} bytes but data_offsets span {actual}"
    )]
    /// The data offsets do not span shape × element size.
    TensorSizeMismatch {
        /// The tensor.
        name: String,
        /// Its shape.
        shape: Vec<usize>,
        /// Its dtype's name.
        dtype: &'static str,
        /// Bytes the shape needs.
        expected: u64,
        /// Bytes the offsets span.
        actual: u64,
    },
    #[error(
        "tensor {name:?}: data_offsets [{begin}, {end}] lie outside the {data_len}-byte data section"
    )]
    /// The data offsets point past the data section (or `begin > end`).
    TensorOutOfBounds {
        /// The tensor.
        name: String,
        /// First byte, relative to the data section.
        begin: u64,
        /// One past the last byte.
        end: u64,
        /// The data section's length.
        data_len: usize,
    },
    #[error("tensors {first:?} and {second:?} overlap in the data section")]
    /// Two tensors share bytes: a reader could not tell which values are whose.
    TensorsOverlap {
        /// The tensor that starts first.
        first: String,
        /// The one that starts inside it.
        second: String,
    },
    #[error("data section bytes {begin}..{end} belong to no tensor (the file is corrupt)")]
    /// Bytes of the data section belong to no tensor (a gap, or trailing bytes).
    DataNotCovered {
        /// First uncovered byte.
        begin: u64,
        /// One past the last.
        end: u64,
    },
    #[error("__metadata__ must map strings to strings: {0}")]
    /// `__metadata__` is not an object of strings.
    MetadataNotStrings(String),
    #[error("__metadata__ has no {0:?} entry: this is not a printmesh weights file")]
    /// A required `__metadata__` key is absent.
    MissingMetadata(&'static str),
    #[error(
        "weights format version {found:?} is not supported (this build reads version {supported:?}); use a matching printmesh release"
    )]
    /// A format version this build does not read.
    UnsupportedVersion {
        /// The file's version.
        found: String,
        /// The version this build reads.
        supported: &'static str,
    },
    #[error("the \"printmesh\" metadata does not parse: {0}")]
    /// The `"printmesh"` metadata is not JSON of the expected shape (serde_json's reason).
    MetadataInvalid(String),
    #[error("the \"printmesh\" metadata field {field}: {reason}")]
    /// A metadata value is out of range or inconsistent with another.
    MetadataOutOfRange {
        /// The field, as a dotted path.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    #[error("tensor {name:?} is missing from the file (the model expects shape {expected:?})")]
    /// The model has a parameter the file lacks.
    MissingTensor {
        /// The parameter's path.
        name: String,
        /// Its shape in the model.
        expected: Vec<usize>,
    },
    #[error("tensor {name:?} in the file is not a parameter of the model")]
    /// The file has a tensor the model does not.
    UnexpectedTensor {
        /// The tensor.
        name: String,
    },
    #[error("tensor {name:?} has shape {found:?} in the file but the model expects {expected:?}")]
    /// A tensor's shape differs from its parameter's.
    WrongShape {
        /// The parameter's path.
        name: String,
        /// Its shape in the model.
        expected: Vec<usize>,
        /// The shape in the file.
        found: Vec<usize>,
    },
    #[error("tensor {name:?}: {values} values for shape {shape:?}")]
    /// A tensor holds another number of values than its shape has elements.
    ValueCountMismatch {
        /// The tensor.
        name: String,
        /// Its shape.
        shape: Vec<usize>,
        /// The values it holds.
        values: usize,
    },
    #[error("tensor name {0:?} is empty or reserved")]
    /// A tensor name that cannot be written (empty, or `__metadata__`).
    BadTensorName(String),
    #[error("parameter {name:?}: {reason}")]
    /// A module parameter cannot be read or written in this format.
    Parameter {
        /// The parameter's path.
        name: String,
        /// Why.
        reason: String,
    },
    #[error("tensor {name:?}: size overflows")]
    /// A size does not fit in 64 bits (or in memory).
    Overflow {
        /// The tensor (`<file>` for the whole file).
        name: String,
    },
}
