//! The SIMD kernel: rows four at a time over a [`Lanes`] type, so that each chunk of the
//! input is loaded once for four rows and eight independent sums hide the adder's latency.
//! Each row sums in exactly the reference order of [`super::scalar`].

use super::{finish, split_chunks, Weight, LANES};
use itd3_core::weights::{DenseLayer, LayerWeights};

/// Rows computed together, sharing each load of the input.
pub const ROWS: usize = 4;

/// [`LANES`] f32 partial sums and the operations the kernel needs on them.
pub trait Lanes: Copy {
    /// All lanes zero.
    fn zero() -> Self;
    /// Lanes from `LANES` floats (zeros if `x` has another length).
    fn from_f32s(x: &[f32]) -> Self;
    /// Lanes from `LANES` int8 values (zeros for another length).
    fn from_i8s(q: &[i8]) -> Self;
    /// `self + w · x` lane by lane, rounding after the product and after the sum.
    fn add_product(self, w: Self, x: Self) -> Self;
    /// The lanes as an array, lane 0 first.
    fn to_array(self) -> [f32; LANES];
}

/// A weight type the lanes can load.
trait LoadLanes: Weight {
    /// `LANES` weights as lanes.
    fn lanes<L: Lanes>(c: &[Self]) -> L;
}

impl LoadLanes for f32 {
    #[inline(always)]
    fn lanes<L: Lanes>(c: &[f32]) -> L {
        L::from_f32s(c)
    }
}

impl LoadLanes for i8 {
    #[inline(always)]
    fn lanes<L: Lanes>(c: &[i8]) -> L {
        L::from_i8s(c)
    }
}

/// The dot product of one row with `x`, in the fixed order.
#[inline(always)]
fn dot1<W: LoadLanes, L: Lanes>(r0: &[W], x: &[f32]) -> f32 {
    let n = r0.len().min(x.len()) / LANES * LANES;
    let ((w0, t0), (xh, xt)) = (split_chunks(r0, n), split_chunks(x, n));
    let mut a0 = L::zero();
    for (w, xv) in w0.chunks_exact(LANES).zip(xh.chunks_exact(LANES)) {
        a0 = a0.add_product(W::lanes(w), L::from_f32s(xv));
    }
    finish(a0.to_array(), t0, xt)
}

/// The dot products of four rows with `x`, each row in exactly [`dot1`]'s order.
#[inline(always)]
fn dot4<W: LoadLanes, L: Lanes>([r0, r1, r2, r3]: [&[W]; ROWS], x: &[f32]) -> [f32; ROWS] {
    let n = [r0.len(), r1.len(), r2.len(), r3.len(), x.len()]
        .into_iter()
        .fold(usize::MAX, usize::min)
        / LANES
        * LANES;
    let ((w0, t0), (w1, t1), (w2, t2), (w3, t3)) = (
        split_chunks(r0, n),
        split_chunks(r1, n),
        split_chunks(r2, n),
        split_chunks(r3, n),
    );
    let (xh, xt) = split_chunks(x, n);
    let (mut a0, mut a1, mut a2, mut a3) = (L::zero(), L::zero(), L::zero(), L::zero());
    let rows = w0
        .chunks_exact(LANES)
        .zip(w1.chunks_exact(LANES))
        .zip(w2.chunks_exact(LANES))
        .zip(w3.chunks_exact(LANES));
    for (xv, (((c0, c1), c2), c3)) in xh.chunks_exact(LANES).zip(rows) {
        let xv = L::from_f32s(xv);
        a0 = a0.add_product(W::lanes(c0), xv);
        a1 = a1.add_product(W::lanes(c1), xv);
        a2 = a2.add_product(W::lanes(c2), xv);
        a3 = a3.add_product(W::lanes(c3), xv);
    }
    [
        finish(a0.to_array(), t0, xt),
        finish(a1.to_array(), t1, xt),
        finish(a2.to_array(), t2, xt),
        finish(a3.to_array(), t3, xt),
    ]
}

/// `y = s ⊙ (W x) + b`, [`ROWS`] rows at a time, then one at a time; `scales` is `None` for
/// f32 weights (no multiplication at all).
#[inline(always)]
fn dense_rows<W: LoadLanes, L: Lanes>(
    w: &[W],
    inp: usize,
    bias: &[f32],
    scales: Option<&[f32]>,
    x: &[f32],
    y: &mut [f32],
) {
    // `.max(1)`: provably non-zero, so `chunks_exact` cannot panic
    let mut rows = w.chunks_exact(inp.max(1));
    let mut bias = bias.iter();
    let mut scales = scales.map(|s| s.iter());
    let mut out = |yo: &mut f32, d: f32| {
        let b = bias.next().copied().unwrap_or(0.0);
        *yo = match scales.as_mut() {
            Some(s) => b + s.next().copied().unwrap_or(0.0) * d,
            None => b + d,
        };
    };
    let mut y_blocks = y.chunks_exact_mut(ROWS);
    for yb in &mut y_blocks {
        let block: [&[W]; ROWS] = core::array::from_fn(|_| rows.next().unwrap_or(&[]));
        for (yo, d) in yb.iter_mut().zip(dot4::<W, L>(block, x)) {
            out(yo, d);
        }
    }
    for yo in y_blocks.into_remainder() {
        let d = dot1::<W, L>(rows.next().unwrap_or(&[]), x);
        out(yo, d);
    }
}

/// `y = W x + b` with the lanes `L`; `x` holds `inp` floats and `y` `out` floats.
#[inline(always)]
pub fn dense<L: Lanes>(layer: &DenseLayer<'_>, x: &[f32], y: &mut [f32]) {
    let inp = layer.shape.inp;
    match layer.weights {
        LayerWeights::F32(w) => dense_rows::<f32, L>(w, inp, layer.bias, None, x, y),
        LayerWeights::Int8 { values, scales } => {
            dense_rows::<i8, L>(values, inp, layer.bias, Some(scales), x, y)
        }
    }
}
