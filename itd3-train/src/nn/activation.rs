//! Element-wise activations. Each keeps its output, which is all its backward pass needs.

use super::Real;

/// `y = max(x, 0)` in place (NaN becomes 0). Branch-free, so it vectorises: the signs of
/// pre-activations are random and a branch would mispredict half the time.
pub fn relu_forward<T: Real>(x: &mut [T]) {
    for v in x {
        *v = v.max(T::ZERO);
    }
}

/// `dy ← dy ⊙ [y > 0]` in place, given the ReLU's output `y` (branch-free).
pub fn relu_backward<T: Real>(y: &[T], dy: &mut [T]) {
    for (d, &v) in dy.iter_mut().zip(y) {
        *d = if v > T::ZERO { *d } else { T::ZERO };
    }
}

/// `y = tanh(x)` in place (libm's tanh in f32, as the runtime computes it).
pub fn tanh_forward<T: Real>(x: &mut [T]) {
    for v in x {
        *v = v.tanh();
    }
}

/// `dy ← dy ⊙ (1 − y²)` in place, given the tanh's output `y`.
pub fn tanh_backward<T: Real>(y: &[T], dy: &mut [T]) {
    for (d, &v) in dy.iter_mut().zip(y) {
        *d *= T::ONE - v * v;
    }
}

/// Adds the gradient of the saturation penalty `c Σ u²` on the pre-activations `u = atanh(y)` of
/// a tanh output to `du = ∂L/∂u`: `du ← du + 2c u`. `y` is clamped to `±(1 − 1e-7)` so that a
/// saturated output still gets a finite pull back towards the region where tanh has a slope.
pub fn tanh_saturation_penalty_backward<T: Real>(y: &[T], du: &mut [T], c: T) {
    let edge = T::ONE - T::of(1e-7);
    for (d, &v) in du.iter_mut().zip(y) {
        let v = v.max(-edge).min(edge);
        *d += T::of(2.0) * c * v.atanh();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::check_layer;

    #[test]
    fn relu_gradient() {
        check_layer(
            0,
            6,
            6,
            5,
            |_, x, y, _| {
                y.copy_from_slice(x);
                relu_forward(y);
            },
            |_, _, _, y, dy, dx, _| {
                let mut d = dy.to_vec();
                relu_backward(y, &mut d);
                for (a, b) in dx.iter_mut().zip(d) {
                    *a += b;
                }
            },
        );
    }

    #[test]
    fn tanh_gradient() {
        check_layer(
            0,
            6,
            6,
            5,
            |_, x, y, _| {
                for (o, i) in y.iter_mut().zip(x) {
                    *o = 3.0 * i; // spread inputs over tanh's curved range
                }
                tanh_forward(y);
            },
            |_, _, _, y, dy, dx, _| {
                let mut d = dy.to_vec();
                tanh_backward(y, &mut d);
                for (a, b) in dx.iter_mut().zip(d) {
                    *a += 3.0 * b;
                }
            },
        );
    }

    /// `L = Σ g ⊙ tanh(u) + c Σ u²`: the analytic `∂L/∂u` against finite differences.
    #[test]
    fn tanh_saturation_penalty_gradient() {
        use crate::nn::gradcheck::{assert_gradients_close, numeric_gradient, random_vec};
        use rand::SeedableRng;
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let u: Vec<f64> = random_vec(&mut rng, 12).iter().map(|x| 4.0 * x).collect();
        let g = random_vec(&mut rng, 12);
        let c = 0.3;
        let loss = |u: &[f64]| -> f64 {
            u.iter()
                .zip(&g)
                .map(|(&x, &gi)| gi * x.tanh() + c * x * x)
                .sum()
        };
        let mut y = u.clone();
        tanh_forward(&mut y);
        let mut du = g.clone();
        tanh_backward(&y, &mut du);
        tanh_saturation_penalty_backward(&y, &mut du, c);
        assert_gradients_close(
            "tanh + saturation penalty",
            &du,
            &numeric_gradient(&u, loss),
        );
    }

    #[test]
    fn saturation_penalty_stays_finite_when_saturated() {
        let mut du = [0.0f32; 2];
        tanh_saturation_penalty_backward(&[1.0, -1.0], &mut du, 0.1);
        assert!(du[0] > 1.0 && du[1] < -1.0 && du.iter().all(|d| d.is_finite()));
    }

    #[test]
    fn relu_zeroes_negatives_and_nan() {
        let mut x = [-1.0f32, 0.0, 2.0, f32::NAN];
        relu_forward(&mut x);
        assert_eq!(x[..3], [0.0, 0.0, 2.0]);
        assert_eq!(x[3], 0.0);
    }

    #[test]
    fn f32_tanh_is_the_runtime_tanh() {
        let mut x = [0.3f32, -2.0, 7.5];
        let want: Vec<f32> = x.iter().map(|v| itd3_core::math::tanh(*v)).collect();
        tanh_forward(&mut x);
        assert_eq!(x.to_vec(), want);
    }
}
