//! [`Lanes`] in one AVX register, for x86-64 builds that enable AVX2 at compile time
//! (e.g. `-C target-cpu=x86-64-v3` or `native`). A vector multiply then a vector add round
//! exactly like the scalar `*` and `+` of [`super::scalar`], lane for lane; no FMA.

use super::blocked::Lanes;
use super::LANES;
use safe_arch::{
    add_m256, convert_to_i32_m256i_from_lower8_i8_m128i, convert_to_m256_from_i32_m256i,
    load_unaligned_m256, m256, mul_m256, set_i64_m128i_s, zeroed_m256,
};

/// Eight f32 lanes in one 256-bit register.
#[derive(Clone, Copy, Debug)]
pub struct Avx2Lanes(m256);

impl Lanes for Avx2Lanes {
    #[inline(always)]
    fn zero() -> Self {
        Self(zeroed_m256())
    }

    #[inline(always)]
    fn from_f32s(x: &[f32]) -> Self {
        match <&[f32; LANES]>::try_from(x) {
            Ok(x) => Self(load_unaligned_m256(x)),
            Err(_) => Self::zero(),
        }
    }

    #[inline(always)]
    fn from_i8s(q: &[i8]) -> Self {
        match <[i8; LANES]>::try_from(q) {
            Ok(bytes) => {
                let v = set_i64_m128i_s(i64::from_le_bytes(bytes.map(|b| b as u8)));
                Self(convert_to_m256_from_i32_m256i(
                    convert_to_i32_m256i_from_lower8_i8_m128i(v),
                ))
            }
            Err(_) => Self::zero(),
        }
    }

    #[inline(always)]
    fn add_product(self, w: Self, x: Self) -> Self {
        Self(add_m256(self.0, mul_m256(w.0, x.0)))
    }

    #[inline(always)]
    fn to_array(self) -> [f32; LANES] {
        self.0.to_array()
    }
}
