//! The weight-file format (docs/design.md §5), decoded in place from a byte slice (e.g. flash).
//!
//! ```text
//! offset  size  field
//! 0       4     magic  b"ITD3"
//! 4       2     format version, u16 little-endian: FORMAT_VERSION (4) for a model with a
//!               learned memory, OBSERVATION_MEMORY_FORMAT_VERSION (3) for an observation
//!               with a memory, MEMORYLESS_FORMAT_VERSION (2) for neither
//! 6       4     payload length, u32 little-endian
//! 10      4     CRC-32 (IEEE) of the payload, u32 little-endian
//! 14      …     payload: postcard of (Header, [Tensor])
//! ```
//!
//! Each tensor's values are preceded by 0–3 padding bytes chosen by the encoder so that they
//! start at a multiple of 4 bytes from the start of the file. A file kept at a 4-byte aligned
//! address (any heap buffer; `itd3_embedded::include_weights!` for flash) therefore lets the
//! runtime view f32 tensors as `&[f32]` in place, which lets the compiler load them straight
//! into FPU registers. Values are little-endian, so views are only offered on little-endian
//! targets (all the ones we build for; `itd3-core` refuses to compile for big-endian ones).
//!
//! Tensors come in a canonical order: for each inference layer of the [`ModelSpec`]
//! (`ModelSpec::layer_name`), `<layer>.weight` (rows = out, cols = in, row-major), then for the
//! int8 encoding `<layer>.scale` (out × 1, f32), then `<layer>.bias` (out × 1, f32). Values are
//! little-endian bytes borrowed from the input, so nothing is copied.
//!
//! [`WeightFile::decode`] checks the frame, the CRC, the specs, every tensor's name, type,
//! shape and length, and that every f32 is finite; once it returns `Ok`, [`WeightFile::layer`]
//! hands out views that are known to be consistent.

mod crc;
mod error;

#[cfg(any(feature = "alloc", test))]
mod encode;

pub use crc::crc32;
#[cfg(any(feature = "alloc", test))]
pub use encode::{encode, encode_int8, encode_raw, synthetic, upgrade, Int8Layer, LayerParams};
pub use error::WeightError;

use serde::{Deserialize, Serialize};

use crate::obs::ObsSpec;
use crate::spec::{LayerShape, ModelSpec, MAX_LAYERS};

/// The four bytes every weight file starts with.
pub const MAGIC: [u8; 4] = *b"ITD3";
/// The newest format version, which this build writes for a model with a learned memory
/// (`ModelSpec::recurrent`): its header's model spec ends with the memory's width, and its
/// tensors end with the memory's layers.
pub const FORMAT_VERSION: u16 = 4;
/// The format version of files whose model has no learned memory and whose observation has
/// one (`itd3_core::obs::Memory`): its header's observation spec ends with the memory.
pub const OBSERVATION_MEMORY_FORMAT_VERSION: u16 = 3;
/// The format version of files with no memory of either kind: this build reads it and
/// writes it for such files, byte for byte what the second format wrote, so that runtimes
/// built before either memory still read them (and so each older version for its files).
pub const MEMORYLESS_FORMAT_VERSION: u16 = 2;
/// Bytes before the payload: magic, version, length, CRC.
pub const FRAME_LEN: usize = 14;
/// The most tensors a file may hold (weight, scale, bias for each of [`MAX_LAYERS`] layers).
pub const MAX_TENSORS: usize = 3 * MAX_LAYERS;

/// How weight matrices are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Encoding {
    /// f32 weights.
    F32,
    /// int8 weights with one symmetric f32 scale per output row (TFLite style); biases stay f32.
    Int8,
}

/// Element type of one tensor.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum DType {
    /// 4-byte little-endian IEEE-754 floats.
    F32,
    /// 1-byte signed integers.
    I8,
}

impl DType {
    /// Bytes per element.
    pub const fn size(self) -> usize {
        match self {
            DType::F32 => 4,
            DType::I8 => 1,
        }
    }
}

/// Everything in a file besides the tensors.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Network family and widths.
    pub model: ModelSpec,
    /// Observation layout and action bounds the model was trained with.
    pub obs: ObsSpec,
    /// Storage of the weight matrices.
    pub encoding: Encoding,
}

/// The header of format versions 1 and 2: the observation spec before it had a memory.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct MemorylessHeader {
    model: FeedforwardModelSpec,
    obs: MemorylessObsSpec,
    encoding: Encoding,
}

/// The header of format version 3: the model spec before it had a learned memory.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct ObservationMemoryHeader {
    model: FeedforwardModelSpec,
    obs: ObsSpec,
    encoding: Encoding,
}

/// [`ModelSpec`] without its learned memory, field for field in the same order.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
struct FeedforwardModelSpec {
    arch: crate::spec::Arch,
    obs_dim: usize,
    act_dim: usize,
    hidden: usize,
    latent: usize,
}

impl FeedforwardModelSpec {
    /// `model` without its memory, if it has none.
    #[cfg(any(feature = "alloc", test))]
    fn of(model: &ModelSpec) -> Option<Self> {
        (model.recurrent == 0).then_some(Self {
            arch: model.arch,
            obs_dim: model.obs_dim,
            act_dim: model.act_dim,
            hidden: model.hidden,
            latent: model.latent,
        })
    }

    /// The model spec it stands for.
    fn spec(&self) -> ModelSpec {
        ModelSpec {
            arch: self.arch,
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            hidden: self.hidden,
            latent: self.latent,
            recurrent: 0,
        }
    }
}

impl ObservationMemoryHeader {
    /// The header in the layout of version 3, if its model has no learned memory.
    #[cfg(any(feature = "alloc", test))]
    pub(crate) fn of(header: &Header) -> Option<Self> {
        Some(Self {
            model: FeedforwardModelSpec::of(&header.model)?,
            obs: header.obs,
            encoding: header.encoding,
        })
    }

    /// The header it stands for.
    pub(crate) fn header(&self) -> Header {
        Header {
            model: self.model.spec(),
            obs: self.obs,
            encoding: self.encoding,
        }
    }
}

/// [`ObsSpec`] without its memory, field for field in the same order.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
struct MemorylessObsSpec {
    beams: usize,
    max_range: f32,
    goal_distance_scale: f32,
    bounds: crate::action::ActionBounds,
}

impl MemorylessHeader {
    /// The header in the memoryless layout, if neither its observation nor its model has a
    /// memory.
    #[cfg(any(feature = "alloc", test))]
    pub(crate) fn of(header: &Header) -> Option<Self> {
        let o = header.obs;
        let model = FeedforwardModelSpec::of(&header.model)?;
        (o.memory == crate::obs::Memory::None).then_some(Self {
            model,
            obs: MemorylessObsSpec {
                beams: o.beams,
                max_range: o.max_range,
                goal_distance_scale: o.goal_distance_scale,
                bounds: o.bounds,
            },
            encoding: header.encoding,
        })
    }

    /// The header it stands for.
    pub(crate) fn header(&self) -> Header {
        let o = self.obs;
        Header {
            model: self.model.spec(),
            obs: ObsSpec {
                beams: o.beams,
                max_range: o.max_range,
                goal_distance_scale: o.goal_distance_scale,
                bounds: o.bounds,
                memory: crate::obs::Memory::None,
            },
            encoding: self.encoding,
        }
    }
}

/// Raw little-endian bytes, serialised as a postcard byte string and borrowed on decode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Bytes<'a>(pub &'a [u8]);

impl Serialize for Bytes<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(self.0)
    }
}

impl<'de: 'a, 'a> Deserialize<'de> for Bytes<'a> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        <&'a [u8]>::deserialize(d).map(Bytes)
    }
}

/// One named tensor, its values borrowed from the file.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Tensor<'a> {
    /// `<layer>.weight`, `<layer>.scale` or `<layer>.bias`.
    pub name: &'a str,
    /// Element type.
    pub dtype: DType,
    /// Rows (output features for weights, scales and biases).
    pub rows: u32,
    /// Columns (input features for weights, 1 otherwise).
    pub cols: u32,
    /// 0–3 zero bytes that put `data` on a 4-byte boundary of the file (set by the encoder).
    #[serde(borrow)]
    pub pad: Bytes<'a>,
    /// `rows · cols` little-endian elements.
    #[serde(borrow)]
    pub data: Bytes<'a>,
}

/// Weights of one dense layer, viewed in place.
#[derive(Clone, Copy, Debug)]
pub enum LayerWeights<'a> {
    /// `out · inp` f32, row-major.
    F32(&'a [f32]),
    /// `out · inp` int8, row-major, and `out` f32 scales.
    Int8 {
        /// Quantised weights.
        values: &'a [i8],
        /// Per-row scales.
        scales: &'a [f32],
    },
}

/// One dense layer of a validated file, viewed in place.
#[derive(Clone, Copy, Debug)]
pub struct DenseLayer<'a> {
    /// `(out, inp)`.
    pub shape: LayerShape,
    /// The weight matrix.
    pub weights: LayerWeights<'a>,
    /// `out` biases.
    pub bias: &'a [f32],
}

/// A decoded and fully validated weight file borrowing its bytes.
#[derive(Clone, Debug)]
pub struct WeightFile<'a> {
    /// Specs and encoding.
    pub header: Header,
    tensors: heapless::Vec<Tensor<'a>, MAX_TENSORS>,
}

/// What tensor `k` of a layer must be for an encoding: name suffix and element type.
fn tensor_roles(encoding: Encoding) -> &'static [(&'static str, DType)] {
    match encoding {
        Encoding::F32 => &[("weight", DType::F32), ("bias", DType::F32)],
        Encoding::Int8 => &[
            ("weight", DType::I8),
            ("scale", DType::F32),
            ("bias", DType::F32),
        ],
    }
}

/// `bytes` as f32 in place: `None` unless it starts on a 4-byte boundary and holds whole
/// values. (Little-endian targets only, where the bytes are the values' own layout.)
fn f32_view(bytes: &[u8]) -> Option<&[f32]> {
    bytemuck::try_cast_slice(bytes).ok()
}

/// Checks magic, length and CRC; returns the format version and the payload.
fn unframe(bytes: &[u8]) -> Result<(u16, &[u8]), WeightError> {
    let Some((frame, rest)) = bytes.split_first_chunk::<FRAME_LEN>() else {
        if bytes.len() >= 4 && bytes[..4] != MAGIC {
            return Err(WeightError::BadMagic);
        }
        return Err(WeightError::Truncated {
            needed: FRAME_LEN,
            found: bytes.len(),
        });
    };
    if frame[0..4] != MAGIC {
        return Err(WeightError::BadMagic);
    }
    let version = u16::from_le_bytes([frame[4], frame[5]]);
    let len = u32::from_le_bytes([frame[6], frame[7], frame[8], frame[9]]) as usize;
    let stored = u32::from_le_bytes([frame[10], frame[11], frame[12], frame[13]]);
    if rest.len() < len {
        return Err(WeightError::Truncated {
            needed: FRAME_LEN.saturating_add(len),
            found: bytes.len(),
        });
    }
    if rest.len() > len {
        return Err(WeightError::TrailingBytes {
            extra: rest.len() - len,
        });
    }
    let computed = crc32(rest);
    if computed != stored {
        return Err(WeightError::CrcMismatch { stored, computed });
    }
    Ok((version, rest))
}

impl<'a> WeightFile<'a> {
    /// Decodes and validates a weight file; never panics, whatever the bytes.
    pub fn decode(bytes: &'a [u8]) -> Result<Self, WeightError> {
        let (version, payload) = unframe(bytes)?;
        let (header, rest) = match version {
            FORMAT_VERSION => postcard::take_from_bytes::<Header>(payload),
            OBSERVATION_MEMORY_FORMAT_VERSION => {
                postcard::take_from_bytes::<ObservationMemoryHeader>(payload)
                    .map(|(h, rest)| (h.header(), rest))
            }
            MEMORYLESS_FORMAT_VERSION => postcard::take_from_bytes::<MemorylessHeader>(payload)
                .map(|(h, rest)| (h.header(), rest)),
            found => return Err(WeightError::UnsupportedVersion { found }),
        }
        .map_err(WeightError::Malformed)?;
        let tensors: heapless::Vec<Tensor<'a>, MAX_TENSORS> = match postcard::take_from_bytes(rest)
        {
            Ok((value, [])) => value,
            Ok((_, rest)) => return Err(WeightError::TrailingBytes { extra: rest.len() }),
            Err(e) => return Err(WeightError::Malformed(e)),
        };
        Self::validate(&header, &tensors)?;
        Ok(Self { header, tensors })
    }

    /// Checks specs and every tensor against them.
    fn validate(header: &Header, tensors: &[Tensor<'_>]) -> Result<(), WeightError> {
        let (model, obs) = (&header.model, &header.obs);
        if !model.is_valid() || !obs.is_valid() {
            return Err(WeightError::InvalidSpec);
        }
        if model.obs_dim != obs.obs_dim() {
            return Err(WeightError::SpecMismatch {
                model_obs_dim: model.obs_dim,
                obs_spec_dim: obs.obs_dim(),
            });
        }
        let roles = tensor_roles(header.encoding);
        let expected = model.layer_count() * roles.len();
        if tensors.len() != expected {
            return Err(WeightError::TensorCount {
                expected,
                found: tensors.len(),
            });
        }
        for (index, t) in tensors.iter().enumerate() {
            let layer = index / roles.len();
            let (suffix, dtype) = roles[index % roles.len()];
            let name = model.layer_name(layer);
            let shape = model.layer(layer);
            let named_right = t
                .name
                .strip_prefix(name)
                .and_then(|r| r.strip_prefix('.'))
                .is_some_and(|r| r == suffix);
            if !named_right {
                return Err(WeightError::TensorName { index, layer: name });
            }
            if t.dtype != dtype {
                return Err(WeightError::TensorDType { index });
            }
            let want = if suffix == "weight" {
                (shape.out, shape.inp)
            } else {
                (shape.out, 1)
            };
            let found = (t.rows as usize, t.cols as usize);
            if found != want {
                return Err(WeightError::TensorShape {
                    index,
                    expected: want,
                    found,
                });
            }
            if t.data.0.len() != want.0 * want.1 * dtype.size() {
                return Err(WeightError::TensorLength { index });
            }
            if dtype == DType::F32 {
                let Some(values) = f32_view(t.data.0) else {
                    return Err(WeightError::Misaligned { index });
                };
                for &v in values {
                    if !v.is_finite() {
                        return Err(WeightError::NonFinite { index });
                    }
                    if suffix == "scale" && v <= 0.0 {
                        return Err(WeightError::InvalidScale { index });
                    }
                }
            }
        }
        Ok(())
    }

    /// Decodes, validates, and also requires the given model and observation specs (what a
    /// firmware was built for).
    pub fn decode_expecting(
        bytes: &'a [u8],
        model: &ModelSpec,
        obs: &ObsSpec,
    ) -> Result<Self, WeightError> {
        let file = Self::decode(bytes)?;
        if file.header.obs != *obs {
            return Err(WeightError::ObsSpecMismatch);
        }
        if file.header.model != *model {
            return Err(WeightError::ModelSpecMismatch);
        }
        Ok(file)
    }

    /// The raw tensors in canonical order.
    pub fn tensors(&self) -> &[Tensor<'a>] {
        &self.tensors
    }

    /// Inference layer `i` (in `ModelSpec::layer_name` order), `None` past the last; its
    /// values are typed views of the file's bytes, which validation has found aligned.
    pub fn layer(&self, i: usize) -> Option<DenseLayer<'a>> {
        if i >= self.header.model.layer_count() {
            return None;
        }
        let shape = self.header.model.layer(i);
        match self.header.encoding {
            Encoding::F32 => {
                let [w, b] = self.tensors.get(2 * i..2 * i + 2)? else {
                    return None;
                };
                Some(DenseLayer {
                    shape,
                    weights: LayerWeights::F32(f32_view(w.data.0)?),
                    bias: f32_view(b.data.0)?,
                })
            }
            Encoding::Int8 => {
                let [w, s, b] = self.tensors.get(3 * i..3 * i + 3)? else {
                    return None;
                };
                Some(DenseLayer {
                    shape,
                    weights: LayerWeights::Int8 {
                        values: bytemuck::try_cast_slice(w.data.0).ok()?,
                        scales: f32_view(s.data.0)?,
                    },
                    bias: f32_view(b.data.0)?,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests;
