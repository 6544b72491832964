//! Round trips, one crafted file per error variant, and a never-panics property test.

use super::*;
use crate::spec::{Arch, Preset};
use alloc::vec::Vec;
use proptest::prelude::*;

fn small_model(arch: Arch) -> (ModelSpec, ObsSpec) {
    let obs = ObsSpec {
        beams: 3,
        ..ObsSpec::DEFAULT
    };
    let mut model = ModelSpec::new(arch, Preset::Compact, obs.obs_dim());
    model.hidden = 4;
    model.latent = 3;
    (model, obs)
}

/// (weights, biases) of every layer.
type Params = Vec<(Vec<f32>, Vec<f32>)>;

/// Deterministic pseudo-random layer parameters for a model.
fn params(model: &ModelSpec) -> Params {
    let mut seed = 12345u32;
    let mut next = move || {
        seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        (seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5
    };
    (0..model.layer_count())
        .map(|i| {
            let s = model.layer(i);
            let w = (0..s.out * s.inp).map(|_| next()).collect();
            let b = (0..s.out).map(|_| next()).collect();
            (w, b)
        })
        .collect()
}

/// The encoder's view of `p`.
fn layer_params(p: &Params) -> Vec<LayerParams<'_>> {
    p.iter()
        .map(|(w, b)| LayerParams { weight: w, bias: b })
        .collect()
}

fn file(arch: Arch, encoding: Encoding) -> (Vec<u8>, Params) {
    let (model, obs) = small_model(arch);
    let p = params(&model);
    let layers = layer_params(&p);
    (encode(&model, &obs, encoding, &layers).unwrap(), p)
}

/// Re-frames a payload of the memoryless format with a correct header so payload-level errors
/// can be crafted.
fn reframe(payload: &[u8]) -> Vec<u8> {
    reframe_as(MEMORYLESS_FORMAT_VERSION, payload)
}

fn reframe_as(version: u16, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&version.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(&crc32(payload).to_le_bytes());
    out.extend_from_slice(payload);
    out
}

/// Decodes a valid file, lets `edit` change its header and tensors, and re-encodes it.
fn crafted<'x>(edit: impl FnOnce(&mut Header, &mut Vec<Tensor<'x>>)) -> Result<(), WeightError> {
    let bytes: &'static [u8] =
        alloc::boxed::Box::leak(file(Arch::Itd3, Encoding::Int8).0.into_boxed_slice());
    let wf = WeightFile::decode(bytes).unwrap();
    let mut header = wf.header;
    let mut tensors: Vec<Tensor<'x>> = wf.tensors().to_vec();
    edit(&mut header, &mut tensors);
    WeightFile::decode(&encode_raw(&header, &tensors)).map(|_| ())
}

#[test]
fn each_memory_is_written_in_the_oldest_format_that_holds_it() {
    let (model, obs) = small_model(Arch::Itd3);
    let p = params(&model);
    let layers = layer_params(&p);
    let plain = encode(&model, &obs, Encoding::F32, &layers).unwrap();
    assert_eq!(plain[4..6], MEMORYLESS_FORMAT_VERSION.to_le_bytes());
    // the memoryless header is the second format's, field for field
    let header = WeightFile::decode(&plain).unwrap().header;
    let old = postcard::to_allocvec(&MemorylessHeader::of(&header).unwrap()).unwrap();
    assert!(plain[FRAME_LEN..].starts_with(&old));
    assert_eq!(MemorylessHeader::of(&header).unwrap().header(), header);

    let obs = ObsSpec {
        memory: crate::obs::Memory::TRACES,
        ..obs
    };
    let model = ModelSpec::new(Arch::Itd3, Preset::Compact, obs.obs_dim());
    let p = params(&model);
    let layers = layer_params(&p);
    for encoding in [Encoding::F32, Encoding::Int8] {
        let with = encode(&model, &obs, encoding, &layers).unwrap();
        assert_eq!(with[4..6], OBSERVATION_MEMORY_FORMAT_VERSION.to_le_bytes());
        let wf = WeightFile::decode(&with).unwrap();
        assert_eq!(wf.header.obs, obs);
        assert_eq!(wf.header.model.obs_dim, 3 + 5 + 3);
        assert_eq!(upgrade(&with).unwrap(), with);
        // the same payload under the old version number does not pass for a memoryless file
        assert!(
            WeightFile::decode(&reframe_as(MEMORYLESS_FORMAT_VERSION, &with[FRAME_LEN..])).is_err()
        );
    }

    // a learned memory: format 4, its two layers after the actor's
    let model = ModelSpec {
        recurrent: 6,
        ..model
    };
    let p = params(&model);
    let layers = layer_params(&p);
    for encoding in [Encoding::F32, Encoding::Int8] {
        let with = encode(&model, &obs, encoding, &layers).unwrap();
        assert_eq!(with[4..6], FORMAT_VERSION.to_le_bytes());
        let wf = WeightFile::decode(&with).unwrap();
        assert_eq!(wf.header.model, model);
        assert_eq!(wf.layer(8).unwrap().shape, model.layer(8));
        assert_eq!(upgrade(&with).unwrap(), with);
        for old in [MEMORYLESS_FORMAT_VERSION, OBSERVATION_MEMORY_FORMAT_VERSION] {
            assert!(WeightFile::decode(&reframe_as(old, &with[FRAME_LEN..])).is_err());
        }
    }
    // the layers must match the memory's width
    let short = ModelSpec {
        recurrent: 5,
        ..model
    };
    assert!(encode(&short, &obs, Encoding::F32, &layers).is_err());
}

#[test]
fn f32_round_trip_is_exact() {
    for arch in [Arch::Td3, Arch::Itd3] {
        let (bytes, p) = file(arch, Encoding::F32);
        let wf = WeightFile::decode(&bytes).unwrap();
        let (model, obs) = small_model(arch);
        assert_eq!(wf.header.model, model);
        assert_eq!(wf.header.obs, obs);
        for (i, (w, b)) in p.iter().enumerate() {
            let layer = wf.layer(i).unwrap();
            assert_eq!(layer.shape, model.layer(i));
            let LayerWeights::F32(wb) = layer.weights else {
                panic!("f32 file gave int8 weights")
            };
            assert_eq!(wb, &w[..]);
            assert_eq!(layer.bias, &b[..]);
        }
        assert!(wf.layer(model.layer_count()).is_none());
    }
}

#[test]
fn int8_round_trip_within_half_a_step() {
    let (bytes, p) = file(Arch::Itd3, Encoding::Int8);
    let wf = WeightFile::decode(&bytes).unwrap();
    for (i, (w, _)) in p.iter().enumerate() {
        let layer = wf.layer(i).unwrap();
        let LayerWeights::Int8 { values, scales } = layer.weights else {
            panic!("int8 file gave f32 weights")
        };
        for (k, (q, v)) in values.iter().zip(w).enumerate() {
            let s = scales[k / layer.shape.inp];
            assert!((*q as f32 * s - v).abs() <= s * 0.5 + 1e-6);
        }
    }
    let (f32_bytes, _) = file(Arch::Itd3, Encoding::F32);
    assert!(bytes.len() < f32_bytes.len());
}

#[test]
fn int8_layers_given_are_stored_as_given() {
    let (model, obs) = small_model(Arch::Itd3);
    let p = params(&model);
    // quantised by hand with `quantize_row`, the file is `encode`'s byte for byte
    let quantised: Vec<(Vec<i8>, Vec<f32>)> = p
        .iter()
        .enumerate()
        .map(|(i, (w, _))| {
            let inp = model.layer(i).inp;
            let mut q = alloc::vec![0i8; w.len()];
            let s = w
                .chunks(inp)
                .zip(q.chunks_mut(inp))
                .map(|(r, q)| crate::math::quantize_row(r, q))
                .collect();
            (q, s)
        })
        .collect();
    let layers: Vec<Int8Layer<'_>> = quantised
        .iter()
        .zip(&p)
        .map(|((values, scales), (_, bias))| Int8Layer {
            values,
            scales,
            bias,
        })
        .collect();
    let bytes = encode_int8(&model, &obs, &layers).unwrap();
    assert_eq!(bytes, file(Arch::Itd3, Encoding::Int8).0);
    // other values and scales are kept exactly
    let values: Vec<i8> = quantised[2].0.iter().map(|v| v.saturating_sub(3)).collect();
    let scales = alloc::vec![0.125f32; model.layer(2).out];
    let mut edited = layers.clone();
    edited[2].values = &values;
    edited[2].scales = &scales;
    let bytes = encode_int8(&model, &obs, &edited).unwrap();
    let wf = WeightFile::decode(&bytes).unwrap();
    let LayerWeights::Int8 {
        values: v,
        scales: s,
    } = wf.layer(2).unwrap().weights
    else {
        panic!("int8 file gave f32 weights")
    };
    assert_eq!((v, s), (&values[..], &scales[..]));
    // a layer of the wrong shape is refused with its index
    edited[4].scales = &scales[..1];
    assert_eq!(
        encode_int8(&model, &obs, &edited).unwrap_err(),
        WeightError::LayerMismatch { index: 4 }
    );
}

#[test]
fn decode_expecting_refuses_other_specs() {
    let (bytes, _) = file(Arch::Itd3, Encoding::F32);
    let (model, obs) = small_model(Arch::Itd3);
    assert!(WeightFile::decode_expecting(&bytes, &model, &obs).is_ok());
    let other_obs = ObsSpec {
        max_range: 5.0,
        ..obs
    };
    assert_eq!(
        WeightFile::decode_expecting(&bytes, &model, &other_obs).unwrap_err(),
        WeightError::ObsSpecMismatch
    );
    let other_model = ModelSpec { hidden: 5, ..model };
    assert_eq!(
        WeightFile::decode_expecting(&bytes, &other_model, &obs).unwrap_err(),
        WeightError::ModelSpecMismatch
    );
}

#[test]
fn frame_errors() {
    let (bytes, _) = file(Arch::Td3, Encoding::F32);
    assert!(matches!(
        WeightFile::decode(&bytes[..10]),
        Err(WeightError::Truncated {
            needed: 14,
            found: 10
        })
    ));
    assert!(matches!(
        WeightFile::decode(&bytes[..bytes.len() - 1]),
        Err(WeightError::Truncated { .. })
    ));
    let mut long = bytes.clone();
    long.push(0);
    assert_eq!(
        WeightFile::decode(&long).unwrap_err(),
        WeightError::TrailingBytes { extra: 1 }
    );
    let mut bad = bytes.clone();
    bad[0] = b'X';
    assert_eq!(WeightFile::decode(&bad).unwrap_err(), WeightError::BadMagic);
    assert_eq!(
        WeightFile::decode(b"NOPE").unwrap_err(),
        WeightError::BadMagic
    );
    for other in [1u16, FORMAT_VERSION + 1] {
        let mut v = bytes.clone();
        v[4..6].copy_from_slice(&other.to_le_bytes());
        assert_eq!(
            WeightFile::decode(&v).unwrap_err(),
            WeightError::UnsupportedVersion { found: other }
        );
    }
    let mut flipped = bytes.clone();
    let last = flipped.len() - 1;
    flipped[last] ^= 0x40;
    assert!(matches!(
        WeightFile::decode(&flipped),
        Err(WeightError::CrcMismatch { .. })
    ));
}

#[test]
fn payload_errors() {
    // not postcard of the format's types
    assert!(matches!(
        WeightFile::decode(&reframe(&[0xFF; 8])),
        Err(WeightError::Malformed(_))
    ));
    // a valid payload followed by junk inside the CRC
    let (bytes, _) = file(Arch::Td3, Encoding::F32);
    let mut payload = bytes[FRAME_LEN..].to_vec();
    payload.push(7);
    assert!(matches!(
        WeightFile::decode(&reframe(&payload)),
        Err(WeightError::TrailingBytes { extra: 1 })
    ));
}

#[test]
fn spec_errors() {
    assert_eq!(
        crafted(|h, _| h.model.hidden = 0),
        Err(WeightError::InvalidSpec)
    );
    assert_eq!(
        crafted(|h, _| h.obs.max_range = f32::NAN),
        Err(WeightError::InvalidSpec)
    );
    assert_eq!(
        crafted(|h, _| h.model.obs_dim = 9),
        Err(WeightError::SpecMismatch {
            model_obs_dim: 9,
            obs_spec_dim: 8
        })
    );
    assert_eq!(
        crafted(|h, _| h.encoding = Encoding::F32),
        Err(WeightError::TensorCount {
            expected: 14,
            found: 21
        })
    );
}

#[test]
fn tensor_errors() {
    assert_eq!(
        crafted(|_, t| {
            t.pop();
        }),
        Err(WeightError::TensorCount {
            expected: 21,
            found: 20
        })
    );
    assert_eq!(
        crafted(|_, t| t[4].name = "encoder.l2.bias"),
        Err(WeightError::TensorName {
            index: 4,
            layer: "encoder.l2"
        })
    );
    assert_eq!(
        crafted(|_, t| t[3].name = "encoder.l2weight"),
        Err(WeightError::TensorName {
            index: 3,
            layer: "encoder.l2"
        })
    );
    assert_eq!(
        crafted(|_, t| t[0].dtype = DType::F32),
        Err(WeightError::TensorDType { index: 0 })
    );
    assert_eq!(
        crafted(|_, t| t[0].cols = 7),
        Err(WeightError::TensorShape {
            index: 0,
            expected: (4, 8),
            found: (4, 7)
        })
    );
    assert_eq!(
        crafted(|_, t| t[2].data = Bytes(&t[2].data.0[..4])),
        Err(WeightError::TensorLength { index: 2 })
    );
    let nan = [
        f32::NAN.to_le_bytes(),
        1f32.to_le_bytes(),
        1f32.to_le_bytes(),
        1f32.to_le_bytes(),
    ]
    .concat();
    assert_eq!(
        crafted(|_, t| t[2].data = Bytes(&nan)),
        Err(WeightError::NonFinite { index: 2 })
    );
    let zero = [0f32.to_le_bytes(); 4].concat();
    assert_eq!(
        crafted(|_, t| t[1].data = Bytes(&zero)),
        Err(WeightError::InvalidScale { index: 1 })
    );
}

#[test]
fn encode_refuses_mismatched_layers() {
    let (model, obs) = small_model(Arch::Td3);
    let p = params(&model);
    let mut layers: Vec<LayerParams<'_>> = p
        .iter()
        .map(|(w, b)| LayerParams { weight: w, bias: b })
        .collect();
    layers[1].bias = &p[0].1[..1];
    assert_eq!(
        encode(&model, &obs, Encoding::F32, &layers).unwrap_err(),
        WeightError::LayerMismatch { index: 1 }
    );
    assert_eq!(
        encode(&model, &obs, Encoding::F32, &layers[..2]).unwrap_err(),
        WeightError::LayerMismatch { index: 2 }
    );
}

#[test]
fn every_error_displays() {
    let e = WeightError::TensorShape {
        index: 1,
        expected: (2, 3),
        found: (4, 5),
    };
    assert_eq!(
        alloc::format!("{e}"),
        "tensor 1 has shape 4x5, the model needs 2x3"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4096))]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let _ = WeightFile::decode(&bytes);
        let _ = WeightFile::decode(&reframe(&bytes));
    }

    #[test]
    fn mutated_files_never_panic(
        edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8),
        cut in any::<usize>(),
    ) {
        let (bytes, _) = file(Arch::Itd3, Encoding::Int8);
        let mut m = bytes.clone();
        for (pos, val) in &edits {
            let i = pos % m.len();
            m[i] = *val;
        }
        let _ = WeightFile::decode(&m);
        // the same mutation with a fixed-up CRC reaches the payload checks
        let payload = &m[FRAME_LEN..];
        if let Ok(f) = WeightFile::decode(&reframe(payload)) {
            for i in 0..f.header.model.layer_count() {
                prop_assert!(f.layer(i).is_some());
            }
        }
        let _ = WeightFile::decode(&m[..cut % (m.len() + 1)]);
    }
}

#[test]
fn every_f32_tensor_starts_on_a_4_byte_boundary_of_the_file() {
    for arch in [Arch::Td3, Arch::Itd3] {
        for encoding in [Encoding::F32, Encoding::Int8] {
            let (bytes, _) = file(arch, encoding);
            let wf = WeightFile::decode(&bytes).unwrap();
            for t in wf.tensors() {
                let offset = t.data.0.as_ptr() as usize - bytes.as_ptr() as usize;
                assert_eq!(offset % 4, 0, "{} at offset {offset}", t.name);
                assert!(t.pad.0.len() < 4 && t.pad.0.iter().all(|&b| b == 0));
            }
        }
    }
}

#[test]
fn a_file_at_an_unaligned_address_is_refused_with_a_typed_error() {
    let (bytes, _) = file(Arch::Itd3, Encoding::F32);
    // a u32 buffer is 4-byte aligned; the file copied 1 byte in is not
    let mut words = vec![0u32; bytes.len() / 4 + 2];
    let buf: &mut [u8] = bytemuck::cast_slice_mut(&mut words);
    buf[1..1 + bytes.len()].copy_from_slice(&bytes);
    let shifted = &buf[1..1 + bytes.len()];
    assert!(matches!(
        WeightFile::decode(shifted),
        Err(WeightError::Misaligned { .. })
    ));
    buf[4..4 + bytes.len()].copy_from_slice(&bytes);
    assert!(WeightFile::decode(&buf[4..4 + bytes.len()]).is_ok());
}

#[test]
fn upgrade_rewrites_a_version_1_file_with_every_value_unchanged() {
    for encoding in [Encoding::F32, Encoding::Int8] {
        let (bytes, _) = file(Arch::Itd3, encoding);
        let current = WeightFile::decode(&bytes).unwrap();
        // the same file in format 1: tensors without `pad`, values wherever they fall
        let v1_tensors: Vec<_> = current
            .tensors()
            .iter()
            .map(|t| (t.name, t.dtype, t.rows, t.cols, t.data))
            .collect();
        let payload =
            postcard::to_allocvec(&(MemorylessHeader::of(&current.header).unwrap(), v1_tensors))
                .unwrap();
        let mut v1 = MAGIC.to_vec();
        v1.extend_from_slice(&1u16.to_le_bytes());
        v1.extend_from_slice(&(payload.len() as u32).to_le_bytes());
        v1.extend_from_slice(&crc32(&payload).to_le_bytes());
        v1.extend_from_slice(&payload);
        assert_eq!(
            WeightFile::decode(&v1).unwrap_err(),
            WeightError::UnsupportedVersion { found: 1 }
        );
        let upgraded = upgrade(&v1).unwrap();
        assert_eq!(upgraded, bytes, "{encoding:?}");
        assert_eq!(upgrade(&bytes).unwrap(), bytes);
    }
    let mut future = file(Arch::Td3, Encoding::F32).0;
    future[4..6].copy_from_slice(&(FORMAT_VERSION + 1).to_le_bytes());
    assert!(matches!(
        upgrade(&future),
        Err(WeightError::UnsupportedVersion { .. })
    ));
}
