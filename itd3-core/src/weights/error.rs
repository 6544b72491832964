//! Every way a weight file can be wrong.

/// Why a weight file was refused. The decoder returns one of these for any malformed input and
/// never panics.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum WeightError {
    /// Shorter than its header or than the payload length it declares.
    Truncated {
        /// Bytes the header says are needed.
        needed: usize,
        /// Bytes available.
        found: usize,
    },
    /// Bytes follow the declared payload.
    TrailingBytes {
        /// Number of extra bytes.
        extra: usize,
    },
    /// The first four bytes are not `ITD3`.
    BadMagic,
    /// A format version this build does not read.
    UnsupportedVersion {
        /// Version in the file.
        found: u16,
    },
    /// The payload's CRC-32 does not match the header's.
    CrcMismatch {
        /// CRC stored in the header.
        stored: u32,
        /// CRC computed over the payload.
        computed: u32,
    },
    /// The payload is not a valid postcard encoding of the format's types.
    Malformed(postcard::Error),
    /// A model or observation spec with a zero, oversized or non-finite field.
    InvalidSpec,
    /// The model's observation width differs from the observation spec's.
    SpecMismatch {
        /// `ModelSpec::obs_dim`.
        model_obs_dim: usize,
        /// `ObsSpec::obs_dim()`.
        obs_spec_dim: usize,
    },
    /// The file's observation spec is not the one this firmware was built for.
    ObsSpecMismatch,
    /// The file's model spec is not the one this firmware was built for.
    ModelSpecMismatch,
    /// Wrong number of tensors for the model and encoding.
    TensorCount {
        /// Tensors the spec requires.
        expected: usize,
        /// Tensors in the file.
        found: usize,
    },
    /// Tensor `index` has the wrong name for its position.
    TensorName {
        /// Position in the file.
        index: usize,
        /// Layer the position belongs to.
        layer: &'static str,
    },
    /// Tensor `index` has the wrong element type for the file's encoding.
    TensorDType {
        /// Position in the file.
        index: usize,
    },
    /// Tensor `index` has a shape other than the spec's.
    TensorShape {
        /// Position in the file.
        index: usize,
        /// `(rows, cols)` the spec requires.
        expected: (usize, usize),
        /// `(rows, cols)` in the file.
        found: (usize, usize),
    },
    /// Tensor `index` holds a byte count other than `rows · cols · element size`.
    TensorLength {
        /// Position in the file.
        index: usize,
    },
    /// f32 tensor `index` does not start on a 4-byte boundary in memory: the file is kept at
    /// an unaligned address (or was not padded by the encoder).
    Misaligned {
        /// Position in the file.
        index: usize,
    },
    /// Tensor `index` holds a NaN or infinity.
    NonFinite {
        /// Position in the file.
        index: usize,
    },
    /// Tensor `index` holds an int8 scale that is not positive.
    InvalidScale {
        /// Position in the file.
        index: usize,
    },
    /// Encoding was given layer parameters of the wrong number or length.
    LayerMismatch {
        /// Layer position.
        index: usize,
    },
}

impl core::fmt::Display for WeightError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            WeightError::Truncated { needed, found } => {
                write!(f, "weight file is truncated: needs {needed} bytes, has {found}")
            }
            WeightError::TrailingBytes { extra } => {
                write!(f, "weight file has {extra} unexpected bytes after its payload")
            }
            WeightError::BadMagic => write!(f, "not an itd3 weight file (bad magic bytes)"),
            WeightError::UnsupportedVersion { found } => write!(
                f,
                "weight file format version {found} is not supported (this build reads versions {} to {}; `itd3-train upgrade FILE` rewrites an older file)",
                super::MEMORYLESS_FORMAT_VERSION,
                super::FORMAT_VERSION
            ),
            WeightError::CrcMismatch { stored, computed } => write!(
                f,
                "weight file is corrupted: CRC-32 {computed:#010x} does not match stored {stored:#010x}"
            ),
            WeightError::Malformed(e) => write!(f, "weight file payload is malformed: {e}"),
            WeightError::InvalidSpec => {
                write!(f, "weight file declares an invalid model or observation spec")
            }
            WeightError::SpecMismatch { model_obs_dim, obs_spec_dim } => write!(
                f,
                "model expects {model_obs_dim} observation features but its observation spec gives {obs_spec_dim}"
            ),
            WeightError::ObsSpecMismatch => write!(
                f,
                "weight file was trained for another observation spec (beams, range, scaling or action bounds)"
            ),
            WeightError::ModelSpecMismatch => {
                write!(f, "weight file holds another model (architecture or widths) than expected")
            }
            WeightError::TensorCount { expected, found } => {
                write!(f, "weight file holds {found} tensors, the model needs {expected}")
            }
            WeightError::TensorName { index, layer } => {
                write!(f, "tensor {index} is misnamed: expected a tensor of layer {layer}")
            }
            WeightError::TensorDType { index } => {
                write!(f, "tensor {index} has the wrong element type for the file's encoding")
            }
            WeightError::TensorShape { index, expected, found } => write!(
                f,
                "tensor {index} has shape {}x{}, the model needs {}x{}",
                found.0, found.1, expected.0, expected.1
            ),
            WeightError::TensorLength { index } => {
                write!(f, "tensor {index} holds the wrong number of bytes for its shape")
            }
            WeightError::Misaligned { index } => write!(
                f,
                "tensor {index} is not 4-byte aligned in memory: keep the weight file at a 4-byte aligned address (in firmware, embed it with itd3_embedded::include_weights!)"
            ),
            WeightError::NonFinite { index } => {
                write!(f, "tensor {index} holds a NaN or infinite value")
            }
            WeightError::InvalidScale { index } => {
                write!(f, "tensor {index} holds an int8 scale that is not positive")
            }
            WeightError::LayerMismatch { index } => {
                write!(f, "layer {index} parameters do not match the model spec")
            }
        }
    }
}

impl From<postcard::Error> for WeightError {
    fn from(e: postcard::Error) -> Self {
        WeightError::Malformed(e)
    }
}

impl core::error::Error for WeightError {}
