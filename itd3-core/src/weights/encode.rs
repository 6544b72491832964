//! Writing weight files (trainer side; needs `alloc`).

use alloc::format;
use alloc::string::String;
use alloc::vec::Vec;

use super::{
    crc32, Bytes, DType, Encoding, Header, MemorylessHeader, ObservationMemoryHeader, Tensor,
    WeightError, WeightFile, FORMAT_VERSION, FRAME_LEN, MAGIC, MEMORYLESS_FORMAT_VERSION,
    OBSERVATION_MEMORY_FORMAT_VERSION,
};
use crate::math::quantize_row;
use crate::obs::ObsSpec;
use crate::spec::ModelSpec;

/// Parameters of one dense layer as the trainer holds them.
#[derive(Clone, Copy, Debug)]
pub struct LayerParams<'a> {
    /// `(out, inp)` row-major weights.
    pub weight: &'a [f32],
    /// `out` biases.
    pub bias: &'a [f32],
}

/// Frames already-built tensors into a file without checking them (for tests and tools that
/// need to craft files; [`encode`] is the checked path). Each tensor's `pad` is replaced by
/// the 0–3 zero bytes that put its values on a 4-byte boundary of the file. A header with no
/// memory of either kind is written in [`MEMORYLESS_FORMAT_VERSION`], one whose observation
/// alone has a memory in [`OBSERVATION_MEMORY_FORMAT_VERSION`], one whose model has a learned
/// memory in [`FORMAT_VERSION`]: each file in the oldest version that holds it.
pub fn encode_raw(header: &Header, tensors: &[Tensor<'_>]) -> Vec<u8> {
    const ZEROS: [u8; 3] = [0; 3];
    let (version, header_bytes) = match (
        MemorylessHeader::of(header),
        ObservationMemoryHeader::of(header),
    ) {
        (Some(old), _) => (MEMORYLESS_FORMAT_VERSION, postcard::to_allocvec(&old)),
        (None, Some(old)) => (
            OBSERVATION_MEMORY_FORMAT_VERSION,
            postcard::to_allocvec(&old),
        ),
        (None, None) => (FORMAT_VERSION, postcard::to_allocvec(header)),
    };
    let header_bytes = header_bytes.unwrap_or_default();
    // bytes of the file before the first tensor: frame, header, the tensor count's varint
    let mut offset = FRAME_LEN + header_bytes.len() + serialized_len(&tensors.len());
    let padded: Vec<Tensor<'_>> = tensors
        .iter()
        .map(|t| {
            let fields = serialized_len(&(t.name, t.dtype, t.rows, t.cols));
            // the pad's own length is one varint byte (it is at most 3)
            let unpadded_start = offset + fields + 1 + serialized_len(&t.data.0.len());
            let pad = (4 - unpadded_start % 4) % 4;
            offset = unpadded_start + pad + t.data.0.len();
            Tensor {
                pad: Bytes(&ZEROS[..pad]),
                ..*t
            }
        })
        .collect();
    // postcard writes a tuple as its fields one after the other
    let mut payload = header_bytes;
    payload.extend_from_slice(&postcard::to_allocvec(&padded[..]).unwrap_or_default());
    let mut out = Vec::with_capacity(FRAME_LEN + payload.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&version.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(&crc32(&payload).to_le_bytes());
    out.extend_from_slice(&payload);
    out
}

/// Bytes `value` takes in postcard.
fn serialized_len<T: serde::Serialize + ?Sized>(value: &T) -> usize {
    postcard::to_allocvec(value).map_or(0, |v| v.len())
}

fn le_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// One dense layer already quantised: what [`encode_int8`] stores for it.
#[derive(Clone, Copy, Debug)]
pub struct Int8Layer<'a> {
    /// `(out, inp)` row-major int8 weights; row `r` stands for `scales[r] · values[r]`.
    pub values: &'a [i8],
    /// `out` per-row scales.
    pub scales: &'a [f32],
    /// `out` biases.
    pub bias: &'a [f32],
}

/// Encodes the inference layers of a model (in `ModelSpec::layer_name` order) as a weight file,
/// quantising weights for [`Encoding::Int8`] row by row with [`quantize_row`]; the result is
/// decoded once as a self-check.
pub fn encode(
    model: &ModelSpec,
    obs: &ObsSpec,
    encoding: Encoding,
    layers: &[LayerParams<'_>],
) -> Result<Vec<u8>, WeightError> {
    check_layer_count(model, layers.len())?;
    match encoding {
        Encoding::F32 => {
            let mut owned = Vec::new();
            for (i, p) in layers.iter().enumerate() {
                let shape = model.layer(i);
                if p.weight.len() != shape.out * shape.inp || p.bias.len() != shape.out {
                    return Err(WeightError::LayerMismatch { index: i });
                }
                let name = model.layer_name(i);
                let (rows, cols) = (shape.out as u32, shape.inp as u32);
                let w = le_bytes(p.weight);
                owned.push((format!("{name}.weight"), DType::F32, rows, cols, w));
                let b = le_bytes(p.bias);
                owned.push((format!("{name}.bias"), DType::F32, rows, 1, b));
            }
            frame(model, obs, Encoding::F32, &owned)
        }
        Encoding::Int8 => {
            let mut quantised = Vec::with_capacity(layers.len());
            for (i, p) in layers.iter().enumerate() {
                let inp = model.layer(i).inp;
                let mut values = alloc::vec![0i8; p.weight.len()];
                let scales: Vec<f32> = p
                    .weight
                    .chunks(inp.max(1))
                    .zip(values.chunks_mut(inp.max(1)))
                    .map(|(row, q)| quantize_row(row, q))
                    .collect();
                quantised.push((values, scales));
            }
            let int8: Vec<Int8Layer<'_>> = quantised
                .iter()
                .zip(layers)
                .map(|((values, scales), p)| Int8Layer {
                    values,
                    scales,
                    bias: p.bias,
                })
                .collect();
            encode_int8(model, obs, &int8)
        }
    }
}

/// Encodes already-quantised layers (in `ModelSpec::layer_name` order) as an
/// [`Encoding::Int8`] weight file, each row's values and scale as given; the result is decoded
/// once as a self-check.
pub fn encode_int8(
    model: &ModelSpec,
    obs: &ObsSpec,
    layers: &[Int8Layer<'_>],
) -> Result<Vec<u8>, WeightError> {
    check_layer_count(model, layers.len())?;
    let mut owned = Vec::new();
    for (i, p) in layers.iter().enumerate() {
        let shape = model.layer(i);
        if p.values.len() != shape.out * shape.inp
            || p.scales.len() != shape.out
            || p.bias.len() != shape.out
        {
            return Err(WeightError::LayerMismatch { index: i });
        }
        let name = model.layer_name(i);
        let (rows, cols) = (shape.out as u32, shape.inp as u32);
        let values = p.values.iter().map(|v| *v as u8).collect();
        owned.push((format!("{name}.weight"), DType::I8, rows, cols, values));
        let scales = le_bytes(p.scales);
        owned.push((format!("{name}.scale"), DType::F32, rows, 1, scales));
        let bias = le_bytes(p.bias);
        owned.push((format!("{name}.bias"), DType::F32, rows, 1, bias));
    }
    frame(model, obs, Encoding::Int8, &owned)
}

/// The error for `given` layers where the model has another count.
fn check_layer_count(model: &ModelSpec, given: usize) -> Result<(), WeightError> {
    if given == model.layer_count() {
        Ok(())
    } else {
        Err(WeightError::LayerMismatch { index: given })
    }
}

/// Frames `(name, dtype, rows, cols, bytes)` tensors under the header of `model`, `obs` and
/// `encoding`, and decodes the result once as a self-check.
fn frame(
    model: &ModelSpec,
    obs: &ObsSpec,
    encoding: Encoding,
    owned: &[(String, DType, u32, u32, Vec<u8>)],
) -> Result<Vec<u8>, WeightError> {
    let tensors: Vec<Tensor<'_>> = owned
        .iter()
        .map(|(name, dtype, rows, cols, data)| Tensor {
            name,
            dtype: *dtype,
            rows: *rows,
            cols: *cols,
            pad: Bytes(&[]),
            data: Bytes(data),
        })
        .collect();
    let header = Header {
        model: *model,
        obs: *obs,
        encoding,
    };
    let bytes = encode_raw(&header, &tensors);
    WeightFile::decode(&bytes)?;
    Ok(bytes)
}

/// A weight file of deterministic pseudo-random weights uniform in `±scale/2` (an LCG seeded
/// with `seed`), for tests, benches and fuzz seeds where the values do not matter.
pub fn synthetic(
    model: &ModelSpec,
    obs: &ObsSpec,
    encoding: Encoding,
    seed: u32,
    scale: f32,
) -> Result<Vec<u8>, WeightError> {
    let mut state = seed;
    let mut next = move || {
        state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        ((state >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * scale
    };
    let params: Vec<(Vec<f32>, Vec<f32>)> = (0..model.layer_count())
        .map(|i| {
            let s = model.layer(i);
            let w = (0..s.out * s.inp).map(|_| next()).collect();
            let b = (0..s.out).map(|_| next()).collect();
            (w, b)
        })
        .collect();
    let layers: Vec<LayerParams<'_>> = params
        .iter()
        .map(|(w, b)| LayerParams { weight: w, bias: b })
        .collect();
    encode(model, obs, encoding, &layers)
}

/// A version-1 tensor: the current one without `pad` (its values could start anywhere).
#[derive(serde::Deserialize)]
struct TensorV1<'a> {
    name: &'a str,
    dtype: DType,
    rows: u32,
    cols: u32,
    #[serde(borrow)]
    data: Bytes<'a>,
}

/// Rewrites a weight file of an older format version in the current one, every value
/// unchanged; a current file is only validated and returned as it is.
pub fn upgrade(bytes: &[u8]) -> Result<Vec<u8>, WeightError> {
    let (version, payload) = super::unframe(bytes)?;
    match version {
        FORMAT_VERSION | OBSERVATION_MEMORY_FORMAT_VERSION | MEMORYLESS_FORMAT_VERSION => {
            WeightFile::decode(bytes)?;
            Ok(bytes.to_vec())
        }
        1 => {
            let (header, old): (MemorylessHeader, Vec<TensorV1<'_>>) =
                postcard::from_bytes(payload)?;
            let header = header.header();
            let tensors: Vec<Tensor<'_>> = old
                .iter()
                .map(|t| Tensor {
                    name: t.name,
                    dtype: t.dtype,
                    rows: t.rows,
                    cols: t.cols,
                    pad: Bytes(&[]),
                    data: t.data,
                })
                .collect();
            let out = encode_raw(&header, &tensors);
            WeightFile::decode(&out)?;
            Ok(out)
        }
        found => Err(WeightError::UnsupportedVersion { found }),
    }
}
