//! Consistent Overhead Byte Stuffing: a frame's bytes re-coded without any `0x00`, so that
//! `0x00` can end every frame on the line and a receiver resynchronises at the next one.
//!
//! Written here rather than taken from a crate so that both directions are panic-free by
//! construction (every access is `get`/`get_mut`), which the firmware's link-time proof needs;
//! the tests hold both to the `cobs` crate, the implementation `postcard` uses.

/// Longest output of [`encode`] for `n` input bytes (one code byte per 254 data bytes, plus
/// one), without the `0x00` delimiter.
pub const fn max_encoded_len(n: usize) -> usize {
    n + n / 254 + 1
}

/// COBS-encodes `src` into `dst`; returns the encoded length, or `None` if `dst` is too short.
pub fn encode(src: &[u8], dst: &mut [u8]) -> Option<usize> {
    let mut code_at = 0usize; // where the current block's code byte goes
    let mut out = 1usize; // next data byte's position
    let mut code = 1u8; // 1 + data bytes in the current block
    let mut after_full_block = false; // the last block was closed by its length, not a zero
    for &b in src {
        after_full_block = false;
        if b == 0 {
            *dst.get_mut(code_at)? = code;
            code_at = out;
            out += 1;
            code = 1;
        } else {
            *dst.get_mut(out)? = b;
            out += 1;
            code += 1;
            if code == 0xFF {
                *dst.get_mut(code_at)? = code;
                code_at = out;
                out += 1;
                code = 1;
                after_full_block = true;
            }
        }
    }
    if after_full_block {
        // The canonical encoding ends with the full block: no empty block after it.
        return Some(code_at);
    }
    *dst.get_mut(code_at)? = code;
    Some(out)
}

/// Decodes a COBS frame (without its delimiter) in place; returns the decoded length, or
/// `None` if the bytes are not a valid encoding (a zero byte, or a block running past the end).
pub fn decode_in_place(buf: &mut [u8]) -> Option<usize> {
    let (mut read, mut write) = (0usize, 0usize);
    let len = buf.len();
    while read < len {
        let code = *buf.get(read)?;
        if code == 0 {
            return None;
        }
        read += 1;
        let end = read + (code as usize - 1);
        if end > len {
            return None;
        }
        while read < end {
            let b = *buf.get(read)?;
            if b == 0 {
                return None;
            }
            *buf.get_mut(write)? = b;
            write += 1;
            read += 1;
        }
        // A block shorter than 254 data bytes stands for a zero, except at the very end.
        if code != 0xFF && read < len {
            *buf.get_mut(write)? = 0;
            write += 1;
        }
    }
    Some(write)
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;
    use alloc::vec::Vec;
    use proptest::prelude::*;

    fn round_trip(data: &[u8]) -> Vec<u8> {
        let mut enc = vec![0u8; max_encoded_len(data.len())];
        let n = encode(data, &mut enc).unwrap();
        enc.truncate(n);
        assert!(!enc.contains(&0), "encoded bytes hold a zero");
        let m = decode_in_place(&mut enc).unwrap();
        enc.truncate(m);
        enc
    }

    #[test]
    fn hand_computed_examples() {
        // The examples of Cheshire & Baker's paper (and Wikipedia's table).
        let cases: &[(&[u8], &[u8])] = &[
            (&[0x00], &[0x01, 0x01]),
            (&[0x00, 0x00], &[0x01, 0x01, 0x01]),
            (&[0x11, 0x22, 0x00, 0x33], &[0x03, 0x11, 0x22, 0x02, 0x33]),
            (&[0x11, 0x00, 0x00, 0x00], &[0x02, 0x11, 0x01, 0x01, 0x01]),
            (&[], &[0x01]),
        ];
        for (raw, coded) in cases {
            let mut out = [0u8; 16];
            let n = encode(raw, &mut out).unwrap();
            assert_eq!(&out[..n], *coded);
            let mut back = coded.to_vec();
            let m = decode_in_place(&mut back).unwrap();
            assert_eq!(&back[..m], *raw);
        }
    }

    #[test]
    fn long_runs_without_zeros_split_at_254() {
        for n in [253, 254, 255, 508, 509, 1000] {
            let data: Vec<u8> = (0..n).map(|i| (i % 255 + 1) as u8).collect();
            assert_eq!(round_trip(&data), data);
        }
    }

    #[test]
    fn short_destination_and_invalid_frames_are_refused() {
        let mut tiny = [0u8; 3];
        assert_eq!(encode(&[1, 2, 3], &mut tiny), None);
        assert_eq!(
            decode_in_place(&mut [0x05, 0x01]),
            None,
            "block past the end"
        );
        assert_eq!(
            decode_in_place(&mut [0x02, 0x00]),
            None,
            "zero inside a frame"
        );
        assert_eq!(decode_in_place(&mut [0x00]), None, "zero code byte");
    }

    proptest! {
        #[test]
        fn round_trips_and_agrees_with_the_cobs_crate(data in proptest::collection::vec(any::<u8>(), 0..1200)) {
            prop_assert_eq!(round_trip(&data), data.clone());
            let ours = {
                let mut enc = vec![0u8; max_encoded_len(data.len())];
                let n = encode(&data, &mut enc).unwrap();
                enc.truncate(n);
                enc
            };
            // the empty message is the one the two differ on: COBS proper writes it as the single
            // code byte 0x01 (ours), the `cobs` crate as nothing
            if data.is_empty() {
                prop_assert_eq!(ours, vec![1u8]);
            } else {
                prop_assert_eq!(ours, cobs::encode_vec(&data));
            }
        }

        #[test]
        fn decoding_arbitrary_bytes_never_panics(mut data in proptest::collection::vec(any::<u8>(), 0..600)) {
            let _ = decode_in_place(&mut data);
        }
    }
}
