//! Neural-network building blocks with explicit forward and backward passes (llm.c style).
//!
//! Conventions, shared by every layer:
//! - a batch of activations is a column-major `(B, F)` matrix stored in a flat slice: feature
//!   `j` of all `B` samples is the contiguous run `x[j·B .. (j+1)·B]`, so concatenating or
//!   splitting features is slicing, never copying;
//! - weights are stored row-major `(OUT, IN)` inside one flat parameter buffer per network,
//!   followed by the bias `(OUT)`; the same layout holds the gradients, so Adam and the soft
//!   target update are single loops;
//! - `forward` writes its output; `backward` *adds* into the input gradient and the parameter
//!   gradients, which the caller zeroes once per step.

mod activation;
pub mod adam;
mod avg_l1;
mod gru;
mod linear;
mod loss;
mod mlp;
mod mmd;
mod params;
mod variance_floor;

#[cfg(test)]
pub(crate) mod gradcheck;

pub use activation::{
    relu_backward, relu_forward, tanh_backward, tanh_forward, tanh_saturation_penalty_backward,
};
pub use avg_l1::AvgL1Norm;
pub use gru::{Gru, GruTape};
pub use linear::Linear;
pub use loss::{mse_backward, mse_forward};
pub use mlp::{Mlp, MlpTape, OutputActivation};
pub use mmd::{mean_bandwidth, mmd2_backward, mmd2_forward, MmdTape};
pub use params::{init_linear, ParamLayout};
pub use variance_floor::{variance_floor_backward, variance_floor_forward, VARIANCE_EPS};

use faer::{MatMut, MatRef};

/// The floating-point types the layers run in: f32 for training, f64 for gradient checks.
pub trait Real:
    faer::traits::ComplexField<Real = Self>
    + Copy
    + Default
    + PartialOrd
    + Send
    + Sync
    + std::fmt::Debug
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::Neg<Output = Self>
    + std::ops::AddAssign
    + std::ops::SubAssign
    + std::ops::MulAssign
    + 'static
{
    /// Zero.
    const ZERO: Self;
    /// One.
    const ONE: Self;
    /// Conversion from f64 (rounding for f32).
    fn of(x: f64) -> Self;
    /// Conversion to f64.
    fn to_f64(self) -> f64;
    /// Hyperbolic tangent (libm, as the runtime computes it).
    fn tanh(self) -> Self;
    /// Inverse hyperbolic tangent.
    fn atanh(self) -> Self;
    /// Absolute value.
    fn abs(self) -> Self;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Exponential.
    fn exp(self) -> Self;
    /// Exponential for arguments ≤ 0 (kernel values), vectorisable: in f32 a branch-free
    /// range reduction and degree-6 polynomial (relative error below 3e-7); in f64 `exp`.
    fn kernel_exp(self) -> Self;
    /// The larger of two values.
    fn max(self, other: Self) -> Self;
    /// The smaller of two values.
    fn min(self, other: Self) -> Self;
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    fn of(x: f64) -> Self {
        x as f32
    }
    fn to_f64(self) -> f64 {
        self as f64
    }
    fn tanh(self) -> Self {
        itd3_core::math::tanh(self)
    }
    fn atanh(self) -> Self {
        f32::atanh(self)
    }
    fn abs(self) -> Self {
        f32::abs(self)
    }
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }
    fn exp(self) -> Self {
        f32::exp(self)
    }
    #[inline(always)]
    fn kernel_exp(self) -> Self {
        fast_exp_f32(self)
    }
    fn max(self, other: Self) -> Self {
        f32::max(self, other)
    }
    fn min(self, other: Self) -> Self {
        f32::min(self, other)
    }
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    fn of(x: f64) -> Self {
        x
    }
    fn to_f64(self) -> f64 {
        self
    }
    fn tanh(self) -> Self {
        f64::tanh(self)
    }
    fn atanh(self) -> Self {
        f64::atanh(self)
    }
    fn abs(self) -> Self {
        f64::abs(self)
    }
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    fn exp(self) -> Self {
        f64::exp(self)
    }
    fn kernel_exp(self) -> Self {
        f64::exp(self)
    }
    fn max(self, other: Self) -> Self {
        f64::max(self, other)
    }
    fn min(self, other: Self) -> Self {
        f64::min(self, other)
    }
}

/// Sum with eight independent accumulators, so the loop vectorises instead of waiting on one
/// add chain (the order is fixed, so results stay deterministic).
#[inline(always)]
pub(crate) fn wide_sum<T: Real>(x: &[T]) -> T {
    let mut acc = [T::ZERO; 8];
    let mut chunks = x.chunks_exact(8);
    for c in &mut chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += v;
        }
    }
    let mut s = T::ZERO;
    for &v in chunks.remainder() {
        s += v;
    }
    for a in acc {
        s += a;
    }
    s
}

/// An elementwise loop worth compiling for wide vector registers: [`with_simd`] runs it with
/// the widest the CPU has. `run` must be `#[inline(always)]`, as must what it calls, so that
/// it is compiled inside the dispatching function.
pub trait SimdKernel {
    /// What the loop returns.
    type Output;
    /// The loop.
    fn run(self) -> Self::Output;
}

/// Runs `k` compiled for the widest vector instructions the CPU has (AVX-512, else AVX2); the
/// build itself targets baseline x86-64. The results are the same bits either way: wider
/// registers change no rounding (Rust never fuses a multiply and an add, and reductions keep
/// their order).
#[inline(always)]
pub fn with_simd<K: SimdKernel>(k: K) -> K::Output {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F, checked just above.
            return unsafe { x86::avx512(k) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, checked just above.
            return unsafe { x86::avx2(k) };
        }
    }
    k.run()
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::SimdKernel;

    /// `k` with AVX-512F enabled.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn avx512<K: SimdKernel>(k: K) -> K::Output {
        k.run()
    }

    /// `k` with AVX2 enabled.
    #[target_feature(enable = "avx2")]
    pub unsafe fn avx2<K: SimdKernel>(k: K) -> K::Output {
        k.run()
    }
}

/// `e^x` for `x ∈ [-87, 88]` (clamped outside) without a libm call, so loops over it vectorise:
/// `x = n ln2 + r`, `|r| ≤ ln2/2`, `e^x = 2^n · p(r)` with `p` the degree-6 Taylor polynomial.
#[inline(always)]
pub fn fast_exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    const ROUND: f32 = 12_582_912.0; // 1.5 · 2²³: adding and subtracting it rounds to an integer
                                     // max/min rather than clamp: clamp's NaN checks keep the loop from vectorising
    #[allow(clippy::manual_clamp)]
    let x = x.max(-87.0).min(88.0);
    let shifted = x * LOG2E + ROUND;
    let n = shifted - ROUND;
    // the integer n sits in the low mantissa bits of `shifted`: no float-to-int conversion
    let n_int = (shifted.to_bits() as i32).wrapping_sub(ROUND.to_bits() as i32);
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    let scale = f32::from_bits((n_int.wrapping_add(127) as u32) << 23);
    scale * p
}

/// A column-major `(rows, cols)` view of the first `rows × cols` floats of a flat slice: of a
/// wider column-major matrix, its first `cols` columns (the actor reads a stored state's
/// observation this way, without its privileged columns).
#[inline]
pub fn view<T: Real>(x: &[T], rows: usize, cols: usize) -> MatRef<'_, T> {
    MatRef::from_column_major_slice(&x[..rows * cols], rows, cols)
}

/// A mutable column-major `(rows, cols)` view of a flat slice.
#[inline]
pub fn view_mut<T: Real>(x: &mut [T], rows: usize, cols: usize) -> MatMut<'_, T> {
    MatMut::from_column_major_slice_mut(&mut x[..rows * cols], rows, cols)
}

#[cfg(test)]
mod tests {
    use super::{fast_exp_f32, with_simd, SimdKernel};

    /// The exponentials of a range of arguments, as a [`SimdKernel`].
    struct Exps<'a>(&'a mut [f32]);

    impl SimdKernel for Exps<'_> {
        type Output = ();

        #[inline(always)]
        fn run(self) {
            for v in self.0.iter_mut() {
                *v = fast_exp_f32(*v) * 0.5 + v.max(-1.0) / 3.0;
            }
        }
    }

    #[test]
    fn wide_vector_loops_give_the_baseline_bits() {
        let args: Vec<f32> = (0..4099).map(|i| -80.0 + i as f32 * 0.021).collect();
        let (mut wide, mut base) = (args.clone(), args);
        with_simd(Exps(&mut wide));
        Exps(&mut base).run();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&wide), bits(&base));
    }

    #[test]
    fn fast_exp_is_accurate() {
        let mut worst = 0.0f64;
        let mut x = -87.0f32;
        while x <= 10.0 {
            let want = (x as f64).exp();
            let got = fast_exp_f32(x) as f64;
            worst = worst.max(((got - want) / want).abs());
            x += 0.013;
        }
        assert!(worst < 3e-7, "relative error {worst:e}");
    }
}
