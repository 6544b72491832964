//! The reference kernel: one row at a time, [`LANES`] partial sums in an array. It is the
//! kernel on targets without SIMD lanes (the Cortex-M4F among them, where the compiler keeps
//! the eight sums in FPU registers) and the one the SIMD kernels are tested against.

use super::{f32_at, LANES};
use itd3_core::weights::{DenseLayer, LayerWeights};

/// `Σ w[i] · x[i]` for one row of little-endian f32 weights.
#[inline(always)]
fn dot_f32(row: &[u8], x: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let mut wc = row.chunks_exact(4 * LANES);
    let mut xc = x.chunks_exact(LANES);
    for (w8, x8) in (&mut wc).zip(&mut xc) {
        for ((a, w), xv) in acc.iter_mut().zip(w8.chunks_exact(4)).zip(x8) {
            *a += f32_at(w) * xv;
        }
    }
    let mut tail = 0.0;
    for (w, xv) in wc.remainder().chunks_exact(4).zip(xc.remainder()) {
        tail += f32_at(w) * xv;
    }
    let mut s = 0.0;
    for a in acc {
        s += a;
    }
    s + tail
}

/// `Σ q[i] · x[i]` for one row of int8 weights (the scale is applied by the caller).
#[inline(always)]
fn dot_i8(row: &[u8], x: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let mut wc = row.chunks_exact(LANES);
    let mut xc = x.chunks_exact(LANES);
    for (w8, x8) in (&mut wc).zip(&mut xc) {
        for ((a, &w), xv) in acc.iter_mut().zip(w8).zip(x8) {
            *a += (w as i8) as f32 * xv;
        }
    }
    let mut tail = 0.0;
    for (&w, xv) in wc.remainder().iter().zip(xc.remainder()) {
        tail += (w as i8) as f32 * xv;
    }
    let mut s = 0.0;
    for a in acc {
        s += a;
    }
    s + tail
}

/// `y = W x + b` for a validated layer; `x` holds `inp` floats and `y` `out` floats.
pub fn dense(layer: &DenseLayer<'_>, x: &[f32], y: &mut [f32]) {
    let inp = layer.shape.inp;
    let bias = layer.bias.chunks_exact(4);
    match layer.weights {
        LayerWeights::F32(w) => {
            // `.max(4)` after the product: provably non-zero, so `chunks_exact` cannot panic
            let row_bytes = inp.wrapping_mul(4).max(4);
            for ((yo, row), b) in y.iter_mut().zip(w.chunks_exact(row_bytes)).zip(bias) {
                *yo = f32_at(b) + dot_f32(row, x);
            }
        }
        LayerWeights::Int8 { values, scales } => {
            let rows = values.chunks_exact(inp.max(1)).zip(scales.chunks_exact(4));
            for ((yo, (row, s)), b) in y.iter_mut().zip(rows).zip(bias) {
                *yo = f32_at(b) + f32_at(s) * dot_i8(row, x);
            }
        }
    }
}
