//! Feeds arbitrary bytes to the controller's serving loop (`itd3_embedded::serve::Server`) and
//! the protocol's frame reader: as raw line bytes, and wrapped in a valid CRC and COBS frame
//! (so the fuzzer reaches postcard decoding and the request handler instead of stopping at the
//! checksum). Every frame must get exactly one reply, every reply must decode, and a decoded
//! message must re-encode to a frame that decodes to the same bytes. Any panic is a bug.
#![no_main]

use itd3_core::weights::crc32;
use itd3_core::wire::{
    cobs_decode_in_place, cobs_encode, decode_payload, encode_frame, max_encoded_len, FrameReader,
    Message, MAX_FRAME, MAX_PAYLOAD, MAX_REPLY_FRAME, PROTOCOL_VERSION,
};
use itd3_embedded::serve::{NoCycleCounter, Server};
use libfuzzer_sys::fuzz_target;

static WEIGHTS: &[u8] = itd3_embedded::include_weights!("../../weights/itd3-compact-int8.itd3");

fn serve(server: &mut Server<'static, 2048>, bytes: &[u8]) -> usize {
    let mut reply = [0u8; MAX_REPLY_FRAME];
    let mut replies = 0;
    for &b in bytes {
        let n = server.push(b, &mut NoCycleCounter, &mut reply);
        if n > 0 {
            replies += 1;
            let mut f = reply[..n - 1].to_vec();
            let m = cobs_decode_in_place(&mut f).expect("reply is COBS");
            decode_payload(&f[..m]).expect("reply decodes");
        }
    }
    replies
}

fn frames_in(bytes: &[u8]) -> usize {
    let mut reader = FrameReader::<MAX_FRAME>::new();
    let mut frames = 0;
    let (mut scratch, mut out) = (vec![0u8; MAX_PAYLOAD], vec![0u8; MAX_FRAME]);
    for &b in bytes {
        if let Some(r) = reader.push(b) {
            frames += 1;
            if let Ok((seq, msg)) = r {
                let n = encode_frame(seq, &msg, &mut scratch, &mut out).expect("re-encodes");
                let mut again = FrameReader::<MAX_FRAME>::new();
                let back = out[..n]
                    .iter()
                    .find_map(|&b| again.push(b))
                    .expect("a frame");
                let (s, m): (u32, Message) = back.expect("decodes");
                let mut out2 = vec![0u8; MAX_FRAME];
                let n2 = encode_frame(s, &m, &mut scratch, &mut out2).unwrap();
                assert_eq!(out[..n], out2[..n2]);
            }
        }
    }
    frames
}

fuzz_target!(|data: &[u8]| {
    let mut server = Server::<'static, 2048>::new(WEIGHTS);
    // start a session so that requests reach the policy
    let (mut scratch, mut out) = (vec![0u8; MAX_PAYLOAD], vec![0u8; MAX_FRAME]);
    let hello = Message::Hello {
        protocol: PROTOCOL_VERSION,
    };
    let n = encode_frame(0, &hello, &mut scratch, &mut out).unwrap();
    assert_eq!(serve(&mut server, &out[..n]), 1);

    // raw bytes on the line
    let expected = frames_in(data);
    assert_eq!(serve(&mut server, data), expected);

    // the same bytes as the body of a frame with a valid CRC
    let mut payload = data.to_vec();
    payload.extend_from_slice(&crc32(data).to_le_bytes());
    let mut framed = vec![0u8; max_encoded_len(payload.len()) + 1];
    let k = cobs_encode(&payload, &mut framed).unwrap();
    framed.truncate(k);
    framed.push(0);
    assert_eq!(frames_in(&framed), 1);
    assert_eq!(serve(&mut server, &framed), 1);
});
