//! Adam (Kingma & Ba 2015, bias-corrected, as PyTorch implements it) over a flat parameter
//! buffer, and the soft (Polyak) target update.

use serde::{Deserialize, Serialize};

use super::{with_simd, SimdKernel};

/// Adam's state for one network.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Adam {
    /// Learning rate.
    pub lr: f32,
    /// First-moment decay.
    pub beta1: f32,
    /// Second-moment decay.
    pub beta2: f32,
    /// Denominator floor.
    pub eps: f32,
    /// Steps taken.
    pub t: u64,
    m: Vec<f32>,
    v: Vec<f32>,
}

impl Adam {
    /// Lengths of the first and second moments (each the parameter count).
    pub fn moment_lens(&self) -> (usize, usize) {
        (self.m.len(), self.v.len())
    }
}

impl Adam {
    /// Adam for `n` parameters with PyTorch's defaults (β = 0.9, 0.999; ε = 1e-8).
    pub fn new(n: usize, lr: f32) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            t: 0,
            m: vec![0.0; n],
            v: vec![0.0; n],
        }
    }

    /// One step: `p ← p − lr · m̂ / (√v̂ + ε)`.
    pub fn step(&mut self, p: &mut [f32], g: &[f32]) {
        self.step_summed(p, 1, |_| g, 1);
    }

    /// One step whose gradient is `grad(0) + … + grad(count − 1)` (the batch shards'
    /// gradients), summed inside the update and run on `threads` contiguous chunks of the
    /// parameters in parallel.
    pub fn step_summed<'g>(
        &mut self,
        p: &mut [f32],
        count: usize,
        grad: impl Fn(usize) -> &'g [f32] + Sync,
        threads: usize,
    ) {
        self.t += 1;
        let (b1, b2) = (self.beta1, self.beta2);
        let t = self.t.min(u32::MAX as u64) as u32;
        let (c1, c2) = (1.0 - pow_by_squaring(b1, t), 1.0 - pow_by_squaring(b2, t));
        let k = AdamStep {
            b1,
            b2,
            step: self.lr / c1,
            inv_sqrt_c2: 1.0 / c2.sqrt(),
            eps: self.eps,
        };
        let n = p.len();
        let chunk = n.div_ceil(threads.max(1)).max(1);
        type Chunk<'a> = (usize, ((&'a mut [f32], &'a mut [f32]), &'a mut [f32]));
        let job = |(c, ((p, m), v)): Chunk<'_>| {
            with_simd(AdamChunk {
                k: &k,
                p,
                m,
                v,
                count,
                grad: &grad,
                offset: c * chunk,
            })
        };
        if threads > 1 {
            use rayon::prelude::*;
            p.par_chunks_mut(chunk)
                .zip(self.m.par_chunks_mut(chunk))
                .zip(self.v.par_chunks_mut(chunk))
                .enumerate()
                .for_each(job);
        } else {
            p.chunks_mut(chunk)
                .zip(self.m.chunks_mut(chunk))
                .zip(self.v.chunks_mut(chunk))
                .enumerate()
                .for_each(job);
        }
    }
}

/// `x^n` by repeated squaring, the algorithm of the runtime's `powi` (`__powisf2`), written
/// out so that a call the compiler can constant-fold gives the same bits as one it cannot
/// (`f32::powi` is folded with a differently rounded method).
fn pow_by_squaring(mut x: f32, mut n: u32) -> f32 {
    let mut y = if n % 2 == 1 { x } else { 1.0 };
    loop {
        n >>= 1;
        if n == 0 {
            return y;
        }
        x *= x;
        if n % 2 == 1 {
            y *= x;
        }
    }
}

/// The constants of one Adam step.
#[derive(Clone, Copy)]
struct AdamStep {
    b1: f32,
    b2: f32,
    step: f32,
    inv_sqrt_c2: f32,
    eps: f32,
}

/// One chunk of an Adam step, as a loop for [`with_simd`].
struct AdamChunk<'a, 'g, G: Fn(usize) -> &'g [f32]> {
    k: &'a AdamStep,
    p: &'a mut [f32],
    m: &'a mut [f32],
    v: &'a mut [f32],
    count: usize,
    grad: &'a G,
    offset: usize,
}

impl<'g, G: Fn(usize) -> &'g [f32]> SimdKernel for AdamChunk<'_, 'g, G> {
    type Output = ();

    #[inline(always)]
    fn run(self) {
        self.k
            .apply(self.p, self.m, self.v, self.count, self.grad, self.offset);
    }
}

impl AdamStep {
    /// Updates `p, m, v` (a chunk starting at `offset` of the full buffers) with the gradient
    /// summed over `grad(0..count)`, in blocks small enough to stay in L1.
    #[inline(always)]
    fn apply<'g>(
        &self,
        p: &mut [f32],
        m: &mut [f32],
        v: &mut [f32],
        count: usize,
        grad: &impl Fn(usize) -> &'g [f32],
        offset: usize,
    ) {
        const BLOCK: usize = 256;
        let mut g = [0.0f32; BLOCK];
        let mut start = 0;
        while start < p.len() {
            let len = BLOCK.min(p.len() - start);
            let g = &mut g[..len];
            let at = offset + start;
            g.copy_from_slice(&grad(0)[at..at + len]);
            for k in 1..count {
                for (a, &b) in g.iter_mut().zip(&grad(k)[at..at + len]) {
                    *a += b;
                }
            }
            let (p, m, v) = (
                &mut p[start..start + len],
                &mut m[start..start + len],
                &mut v[start..start + len],
            );
            for i in 0..len {
                m[i] = self.b1 * m[i] + (1.0 - self.b1) * g[i];
                v[i] = self.b2 * v[i] + (1.0 - self.b2) * g[i] * g[i];
                p[i] -= self.step * m[i] / (v[i].sqrt() * self.inv_sqrt_c2 + self.eps);
            }
            start += len;
        }
    }
}

/// `target ← τ · source + (1 − τ) · target`, on `threads` chunks in parallel.
pub fn soft_update(target: &mut [f32], source: &[f32], tau: f32, threads: usize) {
    let job = |(t, s): (&mut [f32], &[f32])| {
        for (t, &s) in t.iter_mut().zip(s) {
            *t += tau * (s - *t);
        }
    };
    let chunk = target.len().div_ceil(threads.max(1)).max(1);
    if threads > 1 {
        use rayon::prelude::*;
        target
            .par_chunks_mut(chunk)
            .zip(source.par_chunks(chunk))
            .for_each(job);
    } else {
        target
            .chunks_mut(chunk)
            .zip(source.chunks(chunk))
            .for_each(job);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_each_parameter_by_lr() {
        // with bias correction, step 1 is lr · g/|g| (up to ε)
        let mut adam = Adam::new(3, 0.1);
        let mut p = vec![1.0, 1.0, 1.0];
        adam.step(&mut p, &[2.0, -0.5, 0.0]);
        assert!((p[0] - 0.9).abs() < 1e-6);
        assert!((p[1] - 1.1).abs() < 1e-6);
        assert_eq!(p[2], 1.0);
    }

    #[test]
    fn matches_a_hand_computed_second_step() {
        let mut adam = Adam::new(1, 0.01);
        let mut p = vec![0.0];
        adam.step(&mut p, &[1.0]);
        adam.step(&mut p, &[3.0]);
        let m = 0.9 * 0.1 + 0.1 * 3.0;
        let v = 0.999 * 0.001 + 0.001 * 9.0;
        let mhat = m / (1.0 - 0.81);
        let vhat = v / (1.0 - 0.998001);
        let want = -0.01 - 0.01 * mhat / (f64::sqrt(vhat) + 1e-8);
        assert!((p[0] as f64 - want).abs() < 1e-6, "{} vs {want}", p[0]);
    }

    #[test]
    fn minimises_a_quadratic() {
        let mut adam = Adam::new(2, 0.05);
        let mut p = vec![3.0, -2.0];
        for _ in 0..2000 {
            let g = [2.0 * (p[0] - 1.0), 2.0 * (p[1] + 0.5)];
            adam.step(&mut p, &g);
        }
        assert!((p[0] - 1.0).abs() < 1e-3 && (p[1] + 0.5).abs() < 1e-3);
    }

    #[test]
    fn soft_update_interpolates() {
        let mut t = vec![0.0, 10.0];
        soft_update(&mut t, &[1.0, 0.0], 0.25, 1);
        assert_eq!(t, vec![0.25, 7.5]);
        let mut t2 = vec![0.0, 10.0, 4.0];
        soft_update(&mut t2, &[1.0, 0.0, 4.0], 0.25, 2);
        assert_eq!(t2, vec![0.25, 7.5, 4.0]);
    }

    #[test]
    fn pow_by_squaring_matches_powi_at_run_time() {
        for &x in &[0.9f32, 0.999, 0.5, 1.0] {
            for n in [0u32, 1, 2, 3, 7, 100, 12345] {
                let runtime = std::hint::black_box(x).powi(std::hint::black_box(n as i32));
                assert_eq!(
                    pow_by_squaring(x, n).to_bits(),
                    runtime.to_bits(),
                    "{x}^{n}"
                );
            }
        }
    }

    #[test]
    fn summed_chunked_step_equals_the_plain_step() {
        let n = 1000;
        let g1: Vec<f32> = (0..n)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) * 1e-3)
            .collect();
        let g2: Vec<f32> = (0..n)
            .map(|i| ((i * 11 % 53) as f32 - 26.0) * 1e-3)
            .collect();
        let sum: Vec<f32> = g1.iter().zip(&g2).map(|(a, b)| a + b).collect();
        let (mut a, mut b) = (Adam::new(n, 1e-2), Adam::new(n, 1e-2));
        let (mut pa, mut pb) = (vec![0.5f32; n], vec![0.5f32; n]);
        for _ in 0..3 {
            a.step(&mut pa, &sum);
            b.step_summed(&mut pb, 2, |k| if k == 0 { &g1 } else { &g2 }, 3);
        }
        assert_eq!(pa, pb);
        assert_eq!(a, b);
    }
}
