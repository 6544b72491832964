//! [`Lanes`] in two SSE2 registers: the host kernel on x86-64, where SSE2 is part of the
//! baseline (no feature detection; `safe_arch` wraps the intrinsics without `unsafe` here).
//! A vector multiply then a vector add round exactly like the scalar `*` and `+` of
//! [`super::scalar`], lane for lane.
//!
//! The compiler's own vectoriser is not relied on: given four rows that share one input, it
//! packs the same lane of the four rows into one register and then spends more time
//! shuffling than multiplying.

use super::blocked::Lanes;
use super::LANES;
use safe_arch::{
    add_m128, cmp_lt_mask_i16_m128i, cmp_lt_mask_i8_m128i, convert_to_m128_from_i32_m128i,
    load_unaligned_m128, m128, mul_m128, set_i64_m128i_s, unpack_high_i16_m128i,
    unpack_low_i16_m128i, unpack_low_i8_m128i, zeroed_m128, zeroed_m128i,
};

/// Eight f32 lanes: lanes 0–3 in the first register, 4–7 in the second.
#[derive(Clone, Copy, Debug)]
pub struct Sse2Lanes(m128, m128);

impl Lanes for Sse2Lanes {
    #[inline(always)]
    fn zero() -> Self {
        Self(zeroed_m128(), zeroed_m128())
    }

    #[inline(always)]
    fn from_f32s(x: &[f32]) -> Self {
        match x.split_first_chunk::<4>() {
            Some((lo, rest)) => match <&[f32; 4]>::try_from(rest) {
                Ok(hi) => Self(load_unaligned_m128(lo), load_unaligned_m128(hi)),
                Err(_) => Self::zero(),
            },
            None => Self::zero(),
        }
    }

    #[inline(always)]
    fn from_i8s(q: &[i8]) -> Self {
        let Ok(bytes) = <[i8; LANES]>::try_from(q) else {
            return Self::zero();
        };
        // sign-extend 8 × i8 to 8 × i32 with SSE2 only: interleave each value with its sign
        // mask, to 16 and then to 32 bits. (The shorter `unpack(v, v)` + arithmetic shift
        // lets the compiler leave the discarded half undefined, and the register it then
        // picks chains every row's conversion to the previous row's product: 3× slower.)
        let v = set_i64_m128i_s(i64::from_le_bytes(bytes.map(|b| b as u8)));
        let w16 = unpack_low_i8_m128i(v, cmp_lt_mask_i8_m128i(v, zeroed_m128i()));
        let s16 = cmp_lt_mask_i16_m128i(w16, zeroed_m128i());
        let lo = unpack_low_i16_m128i(w16, s16);
        let hi = unpack_high_i16_m128i(w16, s16);
        Self(
            convert_to_m128_from_i32_m128i(lo),
            convert_to_m128_from_i32_m128i(hi),
        )
    }

    #[inline(always)]
    fn add_product(self, w: Self, x: Self) -> Self {
        Self(
            add_m128(self.0, mul_m128(w.0, x.0)),
            add_m128(self.1, mul_m128(w.1, x.1)),
        )
    }

    #[inline(always)]
    fn to_array(self) -> [f32; LANES] {
        let ([a, b, c, d], [e, f, g, h]) = (self.0.to_array(), self.1.to_array());
        [a, b, c, d, e, f, g, h]
    }
}
