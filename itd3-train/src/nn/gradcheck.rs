//! Central finite differences in f64, the reference every backward pass is checked against.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// Largest relative error accepted between analytic and numeric gradients.
pub const TOLERANCE: f64 = 1e-6;
/// Finite-difference step.
const H: f64 = 1e-5;

/// Uniform values in `[-1, 1)`.
pub fn random_vec(rng: &mut StdRng, n: usize) -> Vec<f64> {
    (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
}

/// Central differences of `loss` with respect to every entry of `at`.
pub fn numeric_gradient(at: &[f64], mut loss: impl FnMut(&[f64]) -> f64) -> Vec<f64> {
    let mut x = at.to_vec();
    (0..x.len())
        .map(|i| {
            let orig = x[i];
            x[i] = orig + H;
            let up = loss(&x);
            x[i] = orig - H;
            let down = loss(&x);
            x[i] = orig;
            (up - down) / (2.0 * H)
        })
        .collect()
}

/// Asserts that two gradients agree entry by entry within [`TOLERANCE`], relative to
/// `|a| + |n|` floored at 1e-4 of the largest entry: an entry ten thousand times smaller than
/// the gradient's scale is dominated by the differences' round-off (about 1e-10 absolute), so it
/// is held to the gradient's scale instead of its own.
pub fn assert_gradients_close(what: &str, analytic: &[f64], numeric: &[f64]) {
    assert_eq!(analytic.len(), numeric.len(), "{what}: length");
    let scale = analytic
        .iter()
        .zip(numeric)
        .map(|(a, n)| a.abs() + n.abs())
        .fold(0.0, f64::max);
    assert!(
        scale > 0.0 || analytic.is_empty(),
        "{what}: gradient is identically zero"
    );
    let floor = (1e-4 * scale).max(1e-8);
    let mut worst = (0.0, 0);
    for (i, (a, n)) in analytic.iter().zip(numeric).enumerate() {
        let e = (a - n).abs() / (a.abs() + n.abs()).max(floor);
        if e > worst.0 {
            worst = (e, i);
        }
    }
    let (e, i) = worst;
    assert!(
        e < TOLERANCE,
        "{what}: relative error {e:e} at {i}: analytic {} numeric {}",
        analytic[i],
        numeric[i]
    );
}

/// Checks a layer's backward pass: with `L = Σ c ⊙ y` for random `c`, the gradients that
/// `backward` adds for `dy = c` must match central differences of `L` in the parameters and
/// the input. `forward(p, x, y, rows)`; `backward(p, g, x, y, dy, dx, rows)`.
#[allow(clippy::type_complexity)]
pub fn check_layer(
    n_params: usize,
    inp: usize,
    out: usize,
    rows: usize,
    forward: impl Fn(&[f64], &[f64], &mut [f64], usize),
    backward: impl Fn(&[f64], &mut [f64], &[f64], &[f64], &[f64], &mut [f64], usize),
) {
    let mut rng = StdRng::seed_from_u64(7);
    let p = random_vec(&mut rng, n_params);
    let x = random_vec(&mut rng, rows * inp);
    let c = random_vec(&mut rng, rows * out);
    let loss = |p: &[f64], x: &[f64]| {
        let mut y = vec![0.0; rows * out];
        forward(p, x, &mut y, rows);
        y.iter().zip(&c).map(|(a, b)| a * b).sum::<f64>()
    };
    let mut y = vec![0.0; rows * out];
    forward(&p, &x, &mut y, rows);
    let mut g = vec![0.0; n_params];
    let mut dx = vec![0.0; rows * inp];
    backward(&p, &mut g, &x, &y, &c, &mut dx, rows);
    if n_params > 0 {
        assert_gradients_close("parameters", &g, &numeric_gradient(&p, |p| loss(p, &x)));
    }
    assert_gradients_close("input", &dx, &numeric_gradient(&x, |x| loss(&p, x)));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[should_panic(expected = "relative error")]
    fn a_wrong_backward_is_caught() {
        // y = x², with a backward that is 1 % off
        check_layer(
            0,
            3,
            3,
            2,
            |_, x, y, _| {
                for (o, i) in y.iter_mut().zip(x) {
                    *o = i * i;
                }
            },
            |_, _, x, _, dy, dx, _| {
                for ((d, i), g) in dx.iter_mut().zip(x).zip(dy) {
                    *d += 2.02 * i * g;
                }
            },
        );
    }
}
