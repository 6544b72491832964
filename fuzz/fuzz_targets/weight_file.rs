//! Feeds arbitrary bytes to the weight-file decoder and the runtime's loader, both as a raw
//! file and as a payload framed with a correct header and CRC (so the fuzzer reaches the
//! postcard and validation layers instead of stopping at the checksum) in each format version
//! (3, with an observation memory; 2, without; 1, for the upgrader, whose output must then
//! load). Any panic is a bug.
#![no_main]

use itd3_core::weights::{
    crc32, FORMAT_VERSION, MAGIC, MEMORYLESS_FORMAT_VERSION, OBSERVATION_MEMORY_FORMAT_VERSION,
};
use itd3_core::WeightFile;
use itd3_embedded::Policy;
use libfuzzer_sys::fuzz_target;

fn exercise(bytes: &[u8]) {
    if let Ok(upgraded) = itd3_core::weights::upgrade(bytes) {
        assert!(WeightFile::decode(&upgraded).is_ok());
    }
    if let Ok(file) = WeightFile::decode(bytes) {
        for i in 0..file.header.model.layer_count() {
            assert!(file.layer(i).is_some());
        }
    }
    if let Ok(mut policy) = Policy::<'_, 4096>::new(bytes) {
        let a = policy.act(&[0.5; 64]);
        assert!(a.normalized.iter().all(|v| v.is_finite() && v.abs() <= 1.0));
    }
}

fuzz_target!(|data: &[u8]| {
    exercise(data);
    let mut framed = Vec::with_capacity(data.len() + 14);
    framed.extend_from_slice(&MAGIC);
    // the first byte picks the format version the payload is framed as
    let version = match data.first().map(|b| b % 4) {
        Some(0) => FORMAT_VERSION,
        Some(1) => 1,
        Some(2) => OBSERVATION_MEMORY_FORMAT_VERSION,
        _ => MEMORYLESS_FORMAT_VERSION,
    };
    framed.extend_from_slice(&version.to_le_bytes());
    framed.extend_from_slice(&(data.len() as u32).to_le_bytes());
    framed.extend_from_slice(&crc32(data).to_le_bytes());
    framed.extend_from_slice(data);
    exercise(&framed);
});
