//! The SIMD kernel: rows four at a time over a [`Lanes`] type, so that each chunk of the
//! input is loaded once for four rows and eight independent sums hide the adder's latency.
//! Each row sums in exactly the reference order of [`super::scalar`].

use super::{f32_at, LANES};
use itd3_core::weights::{DenseLayer, LayerWeights};

/// Rows computed together, sharing each load of the input.
pub const ROWS: usize = 4;

/// [`LANES`] f32 partial sums and the operations the kernels need on them.
pub trait Lanes: Copy {
    /// All lanes zero.
    fn zero() -> Self;
    /// Lanes from `LANES` floats (zeros if `x` has another length).
    fn from_f32s(x: &[f32]) -> Self;
    /// Lanes from `4 · LANES` bytes of little-endian f32 (zeros for another length).
    fn from_le_f32_bytes(c: &[u8]) -> Self;
    /// Lanes from `LANES` int8 values (zeros for another length).
    fn from_i8_bytes(c: &[u8]) -> Self;
    /// `self + w · x` lane by lane, rounding after the product and after the sum.
    fn add_product(self, w: Self, x: Self) -> Self;
    /// The lanes as an array, lane 0 first.
    fn to_array(self) -> [f32; LANES];
}

/// How one encoding stores a weight.
trait Weight {
    /// Bytes per weight.
    const BYTES: usize;
    /// `LANES` weights from `LANES · BYTES` bytes.
    fn lanes<L: Lanes>(c: &[u8]) -> L;
    /// One weight from `BYTES` bytes.
    fn one(c: &[u8]) -> f32;
}

/// Little-endian f32 weights.
struct F32;

impl Weight for F32 {
    const BYTES: usize = 4;
    #[inline(always)]
    fn lanes<L: Lanes>(c: &[u8]) -> L {
        L::from_le_f32_bytes(c)
    }
    #[inline(always)]
    fn one(c: &[u8]) -> f32 {
        f32_at(c)
    }
}

/// Symmetric int8 weights (the row scale is applied after the dot product).
struct Int8;

impl Weight for Int8 {
    const BYTES: usize = 1;
    #[inline(always)]
    fn lanes<L: Lanes>(c: &[u8]) -> L {
        L::from_i8_bytes(c)
    }
    #[inline(always)]
    fn one(c: &[u8]) -> f32 {
        match c {
            [w] => (*w as i8) as f32,
            _ => 0.0,
        }
    }
}

/// The lanes in order, then the leftover products of `w` and `x` in order.
#[inline(always)]
fn finish<W: Weight>(acc: [f32; LANES], w: &[u8], x: &[f32]) -> f32 {
    let mut s = 0.0;
    for a in acc {
        s += a;
    }
    let mut tail = 0.0;
    for (w, xv) in w.chunks_exact(W::BYTES).zip(x) {
        tail += W::one(w) * xv;
    }
    s + tail
}

/// The dot product of one row with `x`, in the fixed order.
#[inline(always)]
fn dot1<W: Weight, L: Lanes>(r0: &[u8], x: &[f32]) -> f32 {
    let mut a0 = L::zero();
    let mut c0 = r0.chunks_exact(W::BYTES * LANES);
    let mut xc = x.chunks_exact(LANES);
    for (w0, xv) in (&mut c0).zip(&mut xc) {
        a0 = a0.add_product(W::lanes(w0), L::from_f32s(xv));
    }
    finish::<W>(a0.to_array(), c0.remainder(), xc.remainder())
}

/// The dot products of four rows with `x`, each row in exactly [`dot1`]'s order.
#[inline(always)]
fn dot4<W: Weight, L: Lanes>([r0, r1, r2, r3]: [&[u8]; ROWS], x: &[f32]) -> [f32; ROWS] {
    let chunk = W::BYTES * LANES;
    let (mut a0, mut a1, mut a2, mut a3) = (L::zero(), L::zero(), L::zero(), L::zero());
    let mut c0 = r0.chunks_exact(chunk);
    let mut c1 = r1.chunks_exact(chunk);
    let mut c2 = r2.chunks_exact(chunk);
    let mut c3 = r3.chunks_exact(chunk);
    let mut xc = x.chunks_exact(LANES);
    let rows = (&mut c0).zip(&mut c1).zip(&mut c2).zip(&mut c3);
    for (xv, (((w0, w1), w2), w3)) in (&mut xc).zip(rows) {
        let xv = L::from_f32s(xv);
        a0 = a0.add_product(W::lanes(w0), xv);
        a1 = a1.add_product(W::lanes(w1), xv);
        a2 = a2.add_product(W::lanes(w2), xv);
        a3 = a3.add_product(W::lanes(w3), xv);
    }
    let xt = xc.remainder();
    [
        finish::<W>(a0.to_array(), c0.remainder(), xt),
        finish::<W>(a1.to_array(), c1.remainder(), xt),
        finish::<W>(a2.to_array(), c2.remainder(), xt),
        finish::<W>(a3.to_array(), c3.remainder(), xt),
    ]
}

/// `y = s ⊙ (W x) + b`, [`ROWS`] rows at a time, then one at a time; `scale(i)` is row `i`'s
/// scale, `None` for f32 weights (no multiplication at all).
#[inline(always)]
fn dense_rows<W: Weight, L: Lanes>(
    w: &[u8],
    inp: usize,
    bias: &[u8],
    scale: impl Fn(usize) -> Option<f32>,
    x: &[f32],
    y: &mut [f32],
) {
    // `.max(1)` after the product: provably non-zero, so `chunks_exact` cannot panic
    let row_bytes = inp.wrapping_mul(W::BYTES).max(1);
    let mut rows = w.chunks_exact(row_bytes);
    let mut bias = bias.chunks_exact(4);
    let mut out = |i: usize, yo: &mut f32, d: f32| {
        let b = bias.next().map_or(0.0, f32_at);
        *yo = match scale(i) {
            Some(s) => b + s * d,
            None => b + d,
        };
    };
    let mut y_blocks = y.chunks_exact_mut(ROWS);
    let mut i = 0;
    for yb in &mut y_blocks {
        let block: [&[u8]; ROWS] = core::array::from_fn(|_| rows.next().unwrap_or(&[]));
        for (yo, d) in yb.iter_mut().zip(dot4::<W, L>(block, x)) {
            out(i, yo, d);
            i += 1;
        }
    }
    for yo in y_blocks.into_remainder() {
        let d = dot1::<W, L>(rows.next().unwrap_or(&[]), x);
        out(i, yo, d);
        i += 1;
    }
}

/// `y = W x + b` with the lanes `L`; `x` holds `inp` floats and `y` `out` floats.
#[inline(always)]
pub fn dense<L: Lanes>(layer: &DenseLayer<'_>, x: &[f32], y: &mut [f32]) {
    let inp = layer.shape.inp;
    match layer.weights {
        LayerWeights::F32(w) => dense_rows::<F32, L>(w, inp, layer.bias, |_| None, x, y),
        LayerWeights::Int8 { values, scales } => {
            let scale = |i: usize| Some(scales.get(4 * i..4 * i + 4).map_or(0.0, f32_at));
            dense_rows::<Int8, L>(values, inp, layer.bias, scale, x, y)
        }
    }
}
