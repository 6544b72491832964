//! The reference kernel: one row at a time, [`LANES`] partial sums in an array. It is the
//! kernel on targets without SIMD lanes (the Cortex-M4F among them, where the compiler keeps
//! the eight sums in FPU registers) and the one the SIMD kernels are tested against.

use super::{finish, split_chunks, Weight, LANES};
use itd3_core::weights::{DenseLayer, LayerWeights};

/// `Σ w[i] · x[i]` for one row, in the fixed order.
#[inline(always)]
fn dot<W: Weight>(row: &[W], x: &[f32]) -> f32 {
    let n = row.len().min(x.len()) / LANES * LANES;
    let ((wh, wt), (xh, xt)) = (split_chunks(row, n), split_chunks(x, n));
    let mut acc = [0.0f32; LANES];
    for (w8, x8) in wh.chunks_exact(LANES).zip(xh.chunks_exact(LANES)) {
        for ((a, &w), xv) in acc.iter_mut().zip(w8).zip(x8) {
            *a += w.value() * xv;
        }
    }
    finish(acc, wt, xt)
}

/// `y = W x + b` for a validated layer; `x` holds `inp` floats and `y` `out` floats.
pub fn dense(layer: &DenseLayer<'_>, x: &[f32], y: &mut [f32]) {
    // `.max(1)`: provably non-zero, so `chunks_exact` cannot panic
    let inp = layer.shape.inp.max(1);
    match layer.weights {
        LayerWeights::F32(w) => {
            for ((yo, row), b) in y.iter_mut().zip(w.chunks_exact(inp)).zip(layer.bias) {
                *yo = b + dot(row, x);
            }
        }
        LayerWeights::Int8 { values, scales } => {
            let rows = values.chunks_exact(inp).zip(scales);
            for ((yo, (row, s)), b) in y.iter_mut().zip(rows).zip(layer.bias) {
                *yo = b + s * dot(row, x);
            }
        }
    }
}
