//! Squared maximum mean discrepancy with a Gaussian kernel, between two batches of latents.
//!
//! `MMD²(X, Y) = mean K(x, x') + mean K(y, y') − 2 mean K(x, y)` (the biased V-statistic, all
//! pairs including `i = j`), `K(u, v) = exp(−‖u − v‖² / h)`.
//!
//! **Bandwidth rule (ours; the paper does not give one):** `h` is the mean squared distance
//! between all pairs of the pooled sample `X ∪ Y`, `h = 2 (mean‖u‖² − ‖mean u‖²)`, floored at
//! 1e-6 and treated as a constant (no gradient flows through it). It adapts to the latents'
//! scale like the median heuristic but costs O(B·d) instead of a sort of B² distances.

use faer::linalg::matmul::matmul;
use faer::{Accum, Par};

use super::{view, view_mut, wide_sum, with_simd, Real, SimdKernel};

/// Kernel matrices kept for the backward pass.
#[derive(Clone, Debug)]
pub struct MmdTape<T> {
    rows: usize,
    /// `K(x_i, x_j)`, `K(y_i, y_j)`, `K(x_i, y_j)`: `(B, B)` column-major each.
    kxx: Vec<T>,
    kyy: Vec<T>,
    kxy: Vec<T>,
    /// Squared row norms of X and Y: `(B)`.
    nx: Vec<T>,
    ny: Vec<T>,
    /// Row sums of Kxx, Kyy, Kxy (backward scratch) and column sums of Kxy (from the forward
    /// pass): `(B)` each.
    sums: [Vec<T>; 4],
    /// The bandwidth used.
    pub bandwidth: T,
}

impl<T: Real> MmdTape<T> {
    /// Buffers for batches of `rows` samples.
    pub fn new(rows: usize) -> Self {
        Self {
            rows,
            kxx: vec![T::ZERO; rows * rows],
            kyy: vec![T::ZERO; rows * rows],
            kxy: vec![T::ZERO; rows * rows],
            nx: vec![T::ZERO; rows],
            ny: vec![T::ZERO; rows],
            sums: std::array::from_fn(|_| vec![T::ZERO; rows]),
            bandwidth: T::ONE,
        }
    }
}

/// Squared norm of every row of a `(B, d)` column-major matrix.
#[inline(always)]
fn row_norms<T: Real>(x: &[T], rows: usize, out: &mut [T]) {
    out.fill(T::ZERO);
    for col in x.chunks_exact(rows) {
        for (o, &v) in out.iter_mut().zip(col) {
            *o += v * v;
        }
    }
}

/// The bandwidth rule above, for `x, y: (B, d)`.
pub fn mean_bandwidth<T: Real>(x: &[T], y: &[T], rows: usize) -> T {
    let n = T::of(2.0 * rows as f64);
    let mut sq = T::ZERO;
    let mut mean_sq = T::ZERO;
    for (cx, cy) in x.chunks_exact(rows).zip(y.chunks_exact(rows)) {
        let mut s = T::ZERO;
        for (&a, &b) in cx.iter().zip(cy) {
            s += a + b;
            sq += a * a + b * b;
        }
        let m = s / n;
        mean_sq += m * m;
    }
    let h = T::of(2.0) * (sq / n - mean_sq);
    h.max(T::of(1e-6))
}

/// `K = exp(−(n_a[i] + n_b[j] − 2 G[i, j]) / h)` in place over the Gram matrix `G`.
#[inline(always)]
fn kernel_from_gram<T: Real>(g: &mut [T], na: &[T], nb: &[T], rows: usize, h: T) {
    let inv_h = T::ONE / h;
    let two = T::of(2.0);
    for (col, &nbj) in g.chunks_exact_mut(rows).zip(nb) {
        for (v, &nai) in col.iter_mut().zip(na) {
            let d = (nai + nbj - two * *v).max(T::ZERO);
            *v = (-(d * inv_h)).kernel_exp();
        }
    }
}

#[inline(always)]
fn sum<T: Real>(x: &[T]) -> T {
    let mut s = T::ZERO;
    for &v in x {
        s += v;
    }
    s
}

/// One column block of a kernel matrix, from its Gram block: the kernel in place, the
/// block's share of the MMD² sum, and (for `Kxy`) its column sums.
struct KernelBlock<'a, T> {
    block: &'a mut [T],
    na: &'a [T],
    nb: &'a [T],
    rows: usize,
    h: T,
    cs: Option<&'a mut [T]>,
}

impl<T: Real> SimdKernel for KernelBlock<'_, T> {
    type Output = T;

    #[inline(always)]
    fn run(self) -> T {
        let Self {
            block,
            na,
            nb,
            rows,
            h,
            cs,
        } = self;
        kernel_from_gram(block, na, nb, rows, h);
        match cs {
            Some(cs) => {
                for (c, col) in cs.iter_mut().zip(block.chunks_exact(rows)) {
                    *c = sum(col);
                }
                T::of(-2.0) * wide_sum(block)
            }
            None => wide_sum(block),
        }
    }
}

/// `acc[i] += x[i]`.
#[inline(always)]
fn add_into<T: Real>(acc: &mut [T], x: &[T]) {
    for (a, &v) in acc.iter_mut().zip(x) {
        *a += v;
    }
}

/// The row sums of the kernel matrices and the diagonal parts of the MMD² gradient.
struct DiagonalParts<'a, T> {
    kxx: &'a [T],
    kyy: &'a [T],
    kxy: &'a [T],
    rs: [&'a mut [T]; 3],
    cs_xy: &'a [T],
    x: &'a [T],
    y: &'a [T],
    dx: &'a mut [T],
    dy: &'a mut [T],
    k: T,
    rows: usize,
}

impl<T: Real> SimdKernel for DiagonalParts<'_, T> {
    type Output = ();

    #[inline(always)]
    fn run(self) {
        let Self {
            kxx,
            kyy,
            kxy,
            rs: [rs_xx, rs_yy, rs_xy],
            cs_xy,
            x,
            y,
            dx,
            dy,
            k,
            rows,
        } = self;
        for v in [&mut *rs_xx, &mut *rs_yy, &mut *rs_xy] {
            v.fill(T::ZERO);
        }
        let columns = kxx
            .chunks_exact(rows)
            .zip(kyy.chunks_exact(rows))
            .zip(kxy.chunks_exact(rows));
        for ((cxx, cyy), cxy) in columns {
            add_into(rs_xx, cxx);
            add_into(rs_yy, cyy);
            add_into(rs_xy, cxy);
        }
        // diagonal parts: dx[i, :] += k (rs_xy[i] − rs_xx[i]) x[i, :]
        for ((dcol, xcol), (dycol, ycol)) in dx
            .chunks_exact_mut(rows)
            .zip(x.chunks_exact(rows))
            .zip(dy.chunks_exact_mut(rows).zip(y.chunks_exact(rows)))
        {
            let (rs_xx, rs_xy) = (&rs_xx[..rows], &rs_xy[..rows]);
            for ((d, &xv), (&a, &b)) in dcol.iter_mut().zip(xcol).zip(rs_xy.iter().zip(rs_xx)) {
                *d += k * (a - b) * xv;
            }
            let (rs_yy, cs_xy) = (&rs_yy[..rows], &cs_xy[..rows]);
            for ((d, &yv), (&a, &b)) in dycol.iter_mut().zip(ycol).zip(cs_xy.iter().zip(rs_yy)) {
                *d += k * (a - b) * yv;
            }
        }
    }
}

/// Number of blocks `par` splits a whole-batch step into (one per thread).
fn blocks(par: Par) -> usize {
    match par {
        Par::Seq => 1,
        Par::Rayon(n) => n.get(),
    }
}

/// Runs every job, on rayon's threads when there is more than one; returns their results in
/// job order.
fn run_all<J: Send, R: Send>(jobs: Vec<J>, f: impl Fn(J) -> R + Sync + Send) -> Vec<R> {
    if jobs.len() > 1 {
        use rayon::prelude::*;
        jobs.into_par_iter().map(f).collect()
    } else {
        jobs.into_iter().map(f).collect()
    }
}

/// `MMD²(X, Y)` for `x, y: (B, d)` with bandwidth `h`; fills the tape for the backward pass.
///
/// With `Par::Rayon(n)` the three kernel matrices are computed as `n` column blocks each, every
/// block a single-threaded product (deterministic for a given `n`). The
/// column sums of `Kxy` the backward pass needs are taken here, block by block.
pub fn mmd2_forward<T: Real + Send + Sync>(
    x: &[T],
    y: &[T],
    dim: usize,
    h: T,
    tape: &mut MmdTape<T>,
    par: Par,
) -> T {
    let rows = tape.rows;
    row_norms(x, rows, &mut tape.nx);
    row_norms(y, rows, &mut tape.ny);
    let (xm, ym) = (view(x, rows, dim), view(y, rows, dim));
    let (nx, ny) = (&tape.nx, &tape.ny);
    let split = crate::rl::replay::split_rows(rows, blocks(par));
    // K[:, c0..c0 + len] = kernel(A B[c0..c0 + len]ᵀ): (B, d) · (d, len), one job per block;
    // each job returns the block's sum, weighted +1 (Kxx, Kyy) or −2 (Kxy)
    let mut jobs = Vec::new();
    let mut cs_rest = Some(tape.sums[3].as_mut_slice());
    for (k, a, b, na, nb, cross) in [
        (&mut tape.kxx, xm, xm, nx, nx, false),
        (&mut tape.kyy, ym, ym, ny, ny, false),
        (&mut tape.kxy, xm, ym, nx, ny, true),
    ] {
        let mut rest = k.as_mut_slice();
        let mut cs = if cross { cs_rest.take() } else { None };
        for &(c0, len) in &split {
            let (block, tail) = rest.split_at_mut(len * rows);
            rest = tail;
            let cs_block = cs.take().map(|c| {
                let (head, tail) = c.split_at_mut(len);
                cs = Some(tail);
                head
            });
            jobs.push((
                block,
                a,
                b.subrows(c0, len),
                na,
                &nb[c0..c0 + len],
                cs_block,
            ));
        }
    }
    let sums = run_all(jobs, |(block, a, b, na, nb, cs)| {
        let len = nb.len();
        matmul(
            view_mut(block, rows, len),
            Accum::Replace,
            a,
            b.transpose(),
            T::ONE,
            Par::Seq,
        );
        with_simd(KernelBlock {
            block,
            na,
            nb,
            rows,
            h,
            cs,
        })
    });
    tape.bandwidth = h;
    let mut total = T::ZERO;
    for v in sums {
        total += v;
    }
    total / T::of((rows * rows) as f64)
}

/// Adds `c · ∂MMD²/∂X` into `dx` and `c · ∂MMD²/∂Y` into `dy`, with `k = 4c / (B² h)`:
/// `dX = k [(diag(Kxy 1) X − Kxy Y) − (diag(Kxx 1) X − Kxx X)]`,
/// `dY = k [(diag(Kxyᵀ 1) Y − Kxyᵀ X) − (diag(Kyy 1) Y − Kyy Y)]`.
///
/// With `Par::Rayon(n)` the rows of `dX` and `dY` are split into `n` blocks, each a
/// single-threaded job (deterministic for a given `n`); every row sum is taken in the same
/// order whatever `n`.
#[allow(clippy::too_many_arguments)]
pub fn mmd2_backward<T: Real + Send + Sync>(
    x: &[T],
    y: &[T],
    dim: usize,
    tape: &mut MmdTape<T>,
    c: T,
    dx: &mut [T],
    dy: &mut [T],
    par: Par,
) {
    let rows = tape.rows;
    let k = T::of(4.0) * c / (T::of((rows * rows) as f64) * tape.bandwidth);
    let (xm, ym) = (view(x, rows, dim), view(y, rows, dim));
    // row sums of Kxx, Kyy, Kxy (the column sums of Kxy come from the forward pass)
    let [rs_xx, rs_yy, rs_xy, cs_xy] = &mut tape.sums;
    with_simd(DiagonalParts {
        kxx: &tape.kxx,
        kyy: &tape.kyy,
        kxy: &tape.kxy,
        rs: [rs_xx, rs_yy, rs_xy],
        cs_xy,
        x,
        y,
        dx,
        dy,
        k,
        rows,
    });
    // matrix parts: dX += k (Kxx X − Kxy Y), dY += k (Kyy Y − Kxyᵀ X), by blocks of rows
    let (kxx, kyy, kxy) = (
        view(&tape.kxx, rows, rows),
        view(&tape.kyy, rows, rows),
        view(&tape.kxy, rows, rows),
    );
    let mut jobs = Vec::new();
    for (mut out, same, other, kss, kso) in [
        (view_mut(dx, rows, dim), xm, ym, kxx, kxy),
        (view_mut(dy, rows, dim), ym, xm, kyy, kxy.transpose()),
    ] {
        for &(r0, len) in crate::rl::replay::split_rows(rows, blocks(par))
            .iter()
            .rev()
        {
            let (top, block) = out.split_at_row_mut(r0);
            out = top;
            jobs.push((
                block,
                kss.subrows(r0, len),
                kso.subrows(r0, len),
                same,
                other,
            ));
        }
    }
    run_all(jobs, |(mut block, kss, kso, same, other)| {
        matmul(block.as_mut(), Accum::Add, kss, same, k, Par::Seq);
        matmul(block.as_mut(), Accum::Add, kso, other, -k, Par::Seq);
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::{assert_gradients_close, numeric_gradient, random_vec};
    use rand::rngs::StdRng;
    use rand::SeedableRng;

    fn naive_mmd2(x: &[f64], y: &[f64], rows: usize, dim: usize, h: f64) -> f64 {
        let k = |a: &[f64], i: usize, b: &[f64], j: usize| {
            let d: f64 = (0..dim)
                .map(|c| (a[c * rows + i] - b[c * rows + j]).powi(2))
                .sum();
            (-d / h).exp()
        };
        let mut s = 0.0;
        for i in 0..rows {
            for j in 0..rows {
                s += k(x, i, x, j) + k(y, i, y, j) - 2.0 * k(x, i, y, j);
            }
        }
        s / (rows * rows) as f64
    }

    #[test]
    fn forward_matches_the_definition_and_is_zero_for_equal_sets() {
        let mut rng = StdRng::seed_from_u64(1);
        let (rows, dim) = (6, 4);
        let x = random_vec(&mut rng, rows * dim);
        let y = random_vec(&mut rng, rows * dim);
        let mut tape = MmdTape::new(rows);
        let h = mean_bandwidth(&x, &y, rows);
        let v = mmd2_forward(&x, &y, dim, h, &mut tape, Par::Seq);
        assert!((v - naive_mmd2(&x, &y, rows, dim, h)).abs() < 1e-12);
        assert!(v > 0.0);
        assert!(mmd2_forward(&x, &x, dim, h, &mut tape, Par::Seq).abs() < 1e-12);
    }

    #[test]
    fn bandwidth_is_the_mean_pooled_squared_distance() {
        let mut rng = StdRng::seed_from_u64(2);
        let (rows, dim) = (5, 3);
        let x = random_vec(&mut rng, rows * dim);
        let y = random_vec(&mut rng, rows * dim);
        let pooled: Vec<Vec<f64>> = (0..rows)
            .map(|i| (0..dim).map(|c| x[c * rows + i]).collect())
            .chain((0..rows).map(|i| (0..dim).map(|c| y[c * rows + i]).collect()))
            .collect();
        let mut total = 0.0;
        for a in &pooled {
            for b in &pooled {
                total += a.iter().zip(b).map(|(p, q)| (p - q).powi(2)).sum::<f64>();
            }
        }
        let want = total / (pooled.len() * pooled.len()) as f64;
        assert!((mean_bandwidth(&x, &y, rows) - want).abs() < 1e-12);
    }

    #[test]
    fn blocks_compute_what_the_whole_batch_does() {
        // one block per thread computes the same kernel and gradient, up to the rounding of
        // products of other shapes (faer does not promise the same bits across shapes)
        let mut rng = StdRng::seed_from_u64(4);
        let (rows, dim) = (37, 5);
        let x = random_vec(&mut rng, rows * dim);
        let y = random_vec(&mut rng, rows * dim);
        let h = mean_bandwidth(&x, &y, rows);
        let run = |par: Par| {
            let mut tape = MmdTape::new(rows);
            let v = mmd2_forward(&x, &y, dim, h, &mut tape, par);
            let (mut dx, mut dy) = (vec![0.0; x.len()], vec![0.0; y.len()]);
            mmd2_backward(&x, &y, dim, &mut tape, 0.7, &mut dx, &mut dy, par);
            (v, tape.kxx, tape.kyy, tape.kxy, dx, dy)
        };
        let one = run(Par::Seq);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .expect("pool");
        let three = pool.install(|| run(Par::rayon(3)));
        assert!((one.0 - three.0).abs() < 1e-12);
        let close = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .all(|(x, y)| (x - y).abs() <= 1e-12 * x.abs().max(1e-3))
        };
        for (a, b) in [
            (&one.1, &three.1),
            (&one.2, &three.2),
            (&one.3, &three.3),
            (&one.4, &three.4),
            (&one.5, &three.5),
        ] {
            assert!(close(a, b));
        }
        let again = pool.install(|| run(Par::rayon(3)));
        assert_eq!(again.4, three.4, "blocks on threads are deterministic");
        assert_eq!(again.5, three.5, "blocks on threads are deterministic");
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let mut rng = StdRng::seed_from_u64(3);
        let (rows, dim) = (5, 3);
        let x = random_vec(&mut rng, rows * dim);
        let y = random_vec(&mut rng, rows * dim);
        let h = mean_bandwidth(&x, &y, rows); // held fixed, as in training
        let f = |x: &[f64], y: &[f64]| {
            let mut tape = MmdTape::new(rows);
            mmd2_forward(x, y, dim, h, &mut tape, Par::Seq)
        };
        let mut tape = MmdTape::new(rows);
        mmd2_forward(&x, &y, dim, h, &mut tape, Par::Seq);
        let (mut dx, mut dy) = (vec![0.0; x.len()], vec![0.0; y.len()]);
        mmd2_backward(&x, &y, dim, &mut tape, 1.5, &mut dx, &mut dy, Par::Seq);
        let nx: Vec<f64> = numeric_gradient(&x, |x| f(x, &y))
            .iter()
            .map(|g| 1.5 * g)
            .collect();
        let ny: Vec<f64> = numeric_gradient(&y, |y| f(&x, y))
            .iter()
            .map(|g| 1.5 * g)
            .collect();
        assert_gradients_close("mmd dx", &dx, &nx);
        assert_gradients_close("mmd dy", &dy, &ny);
    }
}
