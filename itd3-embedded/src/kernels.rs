//! Dense-layer kernels reading weights in place (typed views of the weight file).
//!
//! Every dot product sums in one fixed order, the same on every target: [`LANES`] strided
//! partial sums (lane `i` takes inputs `i, i + LANES, …`), each a separate multiply and add
//! (never a fused multiply-add), then the lanes in order, then the `inp % LANES` leftover
//! products in order. Two kernels keep that order: [`scalar`], one row at a time (the
//! reference, and the kernel on the Cortex-M4F), and [`blocked`], four rows at a time in SIMD
//! registers ([`sse2`] on every x86-64, [`avx2`] when the build enables AVX2). They are
//! bit-identical by construction and by test. No operation here can panic: lengths come from
//! `chunks_exact` and `zip`.

use itd3_core::weights::DenseLayer;

#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
pub mod avx2;
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
pub mod blocked;
// with SIMD lanes, only the tests run it
#[cfg_attr(all(target_arch = "x86_64", target_feature = "sse2"), allow(dead_code))]
pub mod scalar;
// with AVX2, only the tests run it
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
#[cfg_attr(target_feature = "avx2", allow(dead_code))]
pub mod sse2;

/// Strided partial sums per dot product.
pub const LANES: usize = 8;

/// The kernel this build runs: `"avx2"`, `"sse2"` or `"scalar"`.
pub const KERNEL: &str = if cfg!(all(target_arch = "x86_64", target_feature = "avx2")) {
    "avx2"
} else if cfg!(all(target_arch = "x86_64", target_feature = "sse2")) {
    "sse2"
} else {
    "scalar"
};

/// A stored weight: f32, or int8 whose row scale is applied after the dot product.
pub trait Weight: Copy {
    /// The weight as f32 (exact for both types).
    fn value(self) -> f32;
}

impl Weight for f32 {
    #[inline(always)]
    fn value(self) -> f32 {
        self
    }
}

impl Weight for i8 {
    #[inline(always)]
    fn value(self) -> f32 {
        self as f32
    }
}

/// `(whole LANES-chunks, tail)` of a row or input, for a dot product over `n` elements of
/// whole chunks (`n` a multiple of [`LANES`], at most the shorter length). Splitting first
/// lets the chunk loop run on a single counter.
#[inline(always)]
fn split_chunks<T>(s: &[T], n: usize) -> (&[T], &[T]) {
    s.split_at(n.min(s.len()))
}

/// The end of every dot product: the lanes in order, then the leftover products of `w` and
/// `x` in order.
#[inline(always)]
fn finish<W: Weight>(acc: [f32; LANES], w: &[W], x: &[f32]) -> f32 {
    let mut s = 0.0;
    for a in acc {
        s += a;
    }
    let mut tail = 0.0;
    for (&w, xv) in w.iter().zip(x) {
        tail += w.value() * xv;
    }
    s + tail
}

/// `y = W x + b` for a validated layer; `x` holds `inp` floats and `y` `out` floats.
pub fn dense(layer: &DenseLayer<'_>, x: &[f32], y: &mut [f32]) {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    blocked::dense::<avx2::Avx2Lanes>(layer, x, y);
    #[cfg(all(
        target_arch = "x86_64",
        target_feature = "sse2",
        not(target_feature = "avx2")
    ))]
    blocked::dense::<sse2::Sse2Lanes>(layer, x, y);
    #[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
    scalar::dense(layer, x, y);
}

/// ReLU in place.
pub fn relu(x: &mut [f32]) {
    for v in x {
        *v = itd3_core::math::relu(*v);
    }
}

/// tanh in place.
pub fn tanh(x: &mut [f32]) {
    for v in x {
        *v = itd3_core::math::tanh(*v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use itd3_core::weights::LayerWeights;
    use itd3_core::LayerShape;

    /// A deterministic xorshift stream of values in roughly `[-2, 2)`, with some zeros,
    /// tiny and large magnitudes so rounding differences would show.
    fn values(seed: u64, n: usize) -> Vec<f32> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|i| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                let u = (s >> 40) as f32 / (1u64 << 24) as f32 * 4.0 - 2.0;
                match i % 11 {
                    0 => 0.0,
                    1 => u * 1e-6,
                    2 => u * 1e4,
                    _ => u,
                }
            })
            .collect()
    }

    /// The documented order written out naively: strided lane sums, lanes in order, tail.
    fn reference_dot(w: &[f32], x: &[f32]) -> f32 {
        let full = w.len() / LANES * LANES;
        let mut lanes = [0.0f32; LANES];
        for (i, (wv, xv)) in w[..full].iter().zip(&x[..full]).enumerate() {
            lanes[i % LANES] += wv * xv;
        }
        let mut tail = 0.0f32;
        for (wv, xv) in w[full..].iter().zip(&x[full..]) {
            tail += wv * xv;
        }
        lanes.iter().fold(0.0f32, |s, &a| s + a) + tail
    }

    const SHAPES: [(usize, usize); 9] = [
        (1, 1),
        (3, 7),
        (4, 8),
        (5, 9),
        (17, 29),
        (8, 64),
        (6, 100),
        (64, 93),
        (2, 256),
    ];

    fn run(
        f: impl Fn(&DenseLayer<'_>, &[f32], &mut [f32]),
        layer: &DenseLayer<'_>,
        x: &[f32],
    ) -> Vec<u32> {
        let mut y = vec![f32::NAN; layer.shape.out];
        f(layer, x, &mut y);
        y.iter().map(|v| v.to_bits()).collect()
    }

    #[test]
    fn every_kernel_sums_in_the_documented_order() {
        for (k, &(out, inp)) in SHAPES.iter().enumerate() {
            let w = values(k as u64, out * inp);
            let b = values(100 + k as u64, out);
            let x = values(200 + k as u64, inp);
            let q: Vec<i8> = w
                .iter()
                .map(|v| (v * 60.0).clamp(-127.0, 127.0) as i8)
                .collect();
            let s = values(300 + k as u64, out);
            let shape = LayerShape { out, inp };
            let f32_layer = DenseLayer {
                shape,
                weights: LayerWeights::F32(&w),
                bias: &b,
            };
            let int8_layer = DenseLayer {
                shape,
                weights: LayerWeights::Int8 {
                    values: &q,
                    scales: &s,
                },
                bias: &b,
            };
            let qf: Vec<f32> = q.iter().map(|&v| v as f32).collect();
            let want_f32: Vec<u32> = (0..out)
                .map(|r| (b[r] + reference_dot(&w[r * inp..][..inp], &x)).to_bits())
                .collect();
            let want_int8: Vec<u32> = (0..out)
                .map(|r| (b[r] + s[r] * reference_dot(&qf[r * inp..][..inp], &x)).to_bits())
                .collect();
            for (layer, want) in [(&f32_layer, &want_f32), (&int8_layer, &want_int8)] {
                assert_eq!(&run(scalar::dense, layer, &x), want, "scalar {out}x{inp}");
                assert_eq!(&run(dense, layer, &x), want, "{KERNEL} {out}x{inp}");
                #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
                {
                    let sse2 = blocked::dense::<sse2::Sse2Lanes>;
                    assert_eq!(&run(sse2, layer, &x), want, "sse2 {out}x{inp}");
                }
            }
        }
    }
}
