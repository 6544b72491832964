//! A floor under the spread of a batch of latents: VICReg's variance term (Bardes, Ponce and
//! LeCun 2022), which keeps a self-predictive latent from collapsing to one point
//! (docs/design.md §4).
//!
//! `L = mean_j max(0, γ − σ_j)`, `σ_j = sqrt(var_j + ε)`, over the `d` features of a
//! column-major `(B, d)` batch (the variance over the batch, divided by `B`).

use super::Real;

/// Added under the square root, as VICReg does, so that a collapsed feature has a gradient.
pub const VARIANCE_EPS: f64 = 1e-4;

/// Each feature's standard deviation over the batch, `sqrt(var_j + ε)`, into `std` (`d`), and
/// the loss `mean_j max(0, floor − σ_j)`.
pub fn variance_floor_forward<T: Real>(z: &[T], rows: usize, floor: T, std: &mut [T]) -> T {
    let n = T::of(rows as f64);
    let mut loss = T::ZERO;
    for (col, s) in z.chunks_exact(rows).zip(std.iter_mut()) {
        let mean = col.iter().fold(T::ZERO, |a, &x| a + x) / n;
        let var = col
            .iter()
            .fold(T::ZERO, |a, &x| a + (x - mean) * (x - mean))
            / n;
        *s = (var + T::of(VARIANCE_EPS)).sqrt();
        loss += (floor - *s).max(T::ZERO);
    }
    loss / T::of(std.len() as f64)
}

/// Adds `c · ∂L/∂z` into `dz`: `−c (z_ij − mean_j) / (d B σ_j)` for every feature below the
/// floor, nothing for the others; `std` as [`variance_floor_forward`] left it.
pub fn variance_floor_backward<T: Real>(
    z: &[T],
    rows: usize,
    floor: T,
    std: &[T],
    c: T,
    dz: &mut [T],
) {
    let n = T::of(rows as f64);
    let d = T::of(std.len() as f64);
    for ((col, dcol), &s) in z.chunks_exact(rows).zip(dz.chunks_exact_mut(rows)).zip(std) {
        if s >= floor {
            continue;
        }
        let mean = col.iter().fold(T::ZERO, |a, &x| a + x) / n;
        let k = c / (d * n * s);
        for (g, &x) in dcol.iter_mut().zip(col) {
            *g -= k * (x - mean);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::{assert_gradients_close, numeric_gradient, random_vec};
    use rand::rngs::StdRng;
    use rand::SeedableRng;

    /// A batch whose first feature is nearly constant, second spread, third in between.
    fn batch() -> Vec<f64> {
        let mut rng = StdRng::seed_from_u64(5);
        let rows = 6;
        let noise = random_vec(&mut rng, 3 * rows);
        (0..3 * rows)
            .map(|k| [0.01, 2.0, 0.4][k / rows] * noise[k] + 0.3)
            .collect()
    }

    #[test]
    fn variance_floor_value_and_gradient() {
        let (z, rows, floor) = (batch(), 6, 0.5);
        let mut std = vec![0.0; 3];
        let loss = variance_floor_forward(&z, rows, floor, &mut std);
        // by hand: each column's population variance, then the hinge
        let by_hand: f64 = z
            .chunks_exact(rows)
            .map(|c| {
                let m = c.iter().sum::<f64>() / 6.0;
                let v = c.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / 6.0;
                (floor - (v + VARIANCE_EPS).sqrt()).max(0.0)
            })
            .sum::<f64>()
            / 3.0;
        assert!((loss - by_hand).abs() < 1e-12, "{loss} against {by_hand}");
        assert!(std[0] < floor && std[1] > floor, "{std:?}");
        let c = 0.7;
        let mut dz = vec![0.1; z.len()];
        variance_floor_backward(&z, rows, floor, &std, c, &mut dz);
        let added: Vec<f64> = dz.iter().map(|g| g - 0.1).collect();
        let num = numeric_gradient(&z, |z| {
            c * variance_floor_forward(z, rows, floor, &mut [0.0; 3])
        });
        assert_gradients_close("variance floor", &added, &num);
        assert!(
            added[rows..2 * rows].iter().all(|&g| g == 0.0),
            "a spread feature is free"
        );
    }

    /// A collapsed batch is pushed apart: a step along the gradient raises every feature's
    /// spread.
    #[test]
    fn a_step_down_the_gradient_spreads_a_collapsed_batch() {
        let rows = 8;
        let mut rng = StdRng::seed_from_u64(9);
        let mut z: Vec<f64> = random_vec(&mut rng, 2 * rows)
            .iter()
            .map(|x| 1.0 + 1e-3 * x)
            .collect();
        let mut before = vec![0.0; 2];
        let loss = variance_floor_forward(&z, rows, 1.0, &mut before);
        let mut dz = vec![0.0; z.len()];
        variance_floor_backward(&z, rows, 1.0, &before, 1.0, &mut dz);
        for (x, g) in z.iter_mut().zip(&dz) {
            *x -= 0.05 * g;
        }
        let mut after = vec![0.0; 2];
        assert!(variance_floor_forward(&z, rows, 1.0, &mut after) < loss);
        assert!(
            after.iter().zip(&before).all(|(a, b)| a > b),
            "{before:?} → {after:?}"
        );
    }
}
