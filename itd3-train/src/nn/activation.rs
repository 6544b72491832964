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
