//! Calibrated int8 export (`docs/design.md` §5): each layer's int8 rounding, row scales and
//! biases fitted to the layer inputs the policy meets, instead of rounding every weight to the
//! nearest step of its row's max-abs grid.
//!
//! The file format does not change: a row is still `scale · values` plus an f32 bias, run by
//! the same runtime kernels. Only which integers and scales are stored does. Layers are fitted
//! in order, each to the inputs the already-quantised layers before it produce, so a layer
//! also makes up for part of the error upstream of it.

use itd3_core::weights::{encode, encode_int8, Int8Layer, LayerParams, LayerWeights};
use itd3_core::{Encoding, WeightError, WeightFile};

use crate::env::world::{NavWorld, WorldConfig};
use crate::env::{Env, Outcome};
use crate::rl::seeds::EpisodeSet;
use crate::run::{RunError, EVAL_SCRATCH};

/// Validation episodes of the training world whose observations calibrate an int8 export.
pub const CALIBRATION_EPISODES: u64 = 200;

/// Row scales tried, as fractions of the max-abs scale `max|w| / 127`: below 1 a row's largest
/// weights clip at ±127 steps and every other weight gets a finer step.
const SCALE_FRACTIONS: [f64; 8] = [1.0, 0.97, 0.94, 0.9, 0.85, 0.8, 0.75, 0.7];

/// Coordinate-descent sweeps over a row at most (they stop when no step helps).
const MAX_SWEEPS: usize = 20;

/// One layer quantised: `out` rows of `inp` int8 values, a scale and a bias per row.
#[derive(Clone, Debug, PartialEq)]
pub struct Int8Rows {
    /// `(out, inp)` row-major.
    pub values: Vec<i8>,
    /// `out` row scales.
    pub scales: Vec<f32>,
    /// `out` biases, corrected for the mean error the rounding leaves.
    pub bias: Vec<f32>,
}

/// Means and covariances of a layer's calibration inputs, accumulated in f64.
struct InputStats {
    inp: usize,
    /// Mean of the quantised network's inputs `x̂`.
    mean_q: Vec<f64>,
    /// Mean of the f32 network's inputs `x`.
    mean_f: Vec<f64>,
    /// `Cov(x̂, x̂)` with a small ridge on the diagonal: `(inp, inp)`.
    h: Vec<f64>,
    /// `Cov(x̂, x̂) − Cov(x̂, x)`: maps a row's weights to the pull of the upstream error.
    upstream: Vec<f64>,
}

impl InputStats {
    fn new(inp: usize, quantised: &[f32], exact: &[f32]) -> Self {
        let n = (quantised.len() / inp.max(1)).max(1) as f64;
        let mean = |x: &[f32]| {
            let mut m = vec![0.0f64; inp];
            for row in x.chunks_exact(inp) {
                for (m, v) in m.iter_mut().zip(row) {
                    *m += *v as f64;
                }
            }
            m.iter_mut().for_each(|v| *v /= n);
            m
        };
        let (mean_q, mean_f) = (mean(quantised), mean(exact));
        let mut h = vec![0.0f64; inp * inp];
        let mut cross = vec![0.0f64; inp * inp];
        let (mut dq, mut df) = (vec![0.0f64; inp], vec![0.0f64; inp]);
        for (q, f) in quantised.chunks_exact(inp).zip(exact.chunks_exact(inp)) {
            for j in 0..inp {
                dq[j] = q[j] as f64 - mean_q[j];
                df[j] = f[j] as f64 - mean_f[j];
            }
            for i in 0..inp {
                let a = dq[i];
                if a == 0.0 {
                    continue;
                }
                let (hr, cr) = (&mut h[i * inp..][..inp], &mut cross[i * inp..][..inp]);
                for j in 0..inp {
                    hr[j] += a * dq[j];
                    cr[j] += a * df[j];
                }
            }
        }
        h.iter_mut().for_each(|v| *v /= n);
        let upstream = h.iter().zip(&cross).map(|(h, c)| h - c / n).collect();
        let trace: f64 = (0..inp).map(|i| h[i * inp + i]).sum();
        let ridge = 1e-6 * trace / inp.max(1) as f64 + f64::MIN_POSITIVE;
        for i in 0..inp {
            h[i * inp + i] += ridge;
        }
        Self {
            inp,
            mean_q,
            mean_f,
            h,
            upstream,
        }
    }

    /// `H v`.
    fn h_times(&self, v: &[f64]) -> Vec<f64> {
        self.h
            .chunks_exact(self.inp)
            .map(|r| r.iter().zip(v).map(|(a, b)| a * b).sum())
            .collect()
    }
}

/// The int8 row `(values, scale)` of least output error for weights `w`: for each candidate
/// scale, coordinate descent by single steps from nearest rounding on the error
/// `dᵀ H d + 2 cᵀ d`, `d = scale · values − w`; the best candidate.
fn fit_row(w: &[f32], stats: &InputStats, c: &[f64]) -> (Vec<i8>, f32) {
    let inp = stats.inp;
    let max_abs = w.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    if max_abs == 0.0 {
        return (vec![0; inp], 1.0);
    }
    let mut best: Option<(f64, f32, Vec<f64>)> = None;
    for fraction in SCALE_FRACTIONS {
        let scale = max_abs / 127.0 * fraction as f32;
        let s = scale as f64;
        let mut q: Vec<f64> = w
            .iter()
            .map(|v| (*v as f64 / s).round().clamp(-127.0, 127.0))
            .collect();
        let d: Vec<f64> = q.iter().zip(w).map(|(q, w)| s * q - *w as f64).collect();
        let mut g: Vec<f64> = stats
            .h_times(&d)
            .iter()
            .zip(c)
            .map(|(a, b)| a + b)
            .collect();
        for _ in 0..MAX_SWEEPS {
            let mut moved = false;
            for j in 0..inp {
                let hjj = stats.h[j * inp + j];
                for step in [-1.0f64, 1.0] {
                    if (q[j] + step).abs() > 127.0 {
                        continue;
                    }
                    // change of dᵀHd + 2cᵀd when d_j moves by step · s
                    if 2.0 * s * step * g[j] + s * s * hjj < 0.0 {
                        q[j] += step;
                        let col = stats.h.iter().skip(j).step_by(inp);
                        for (gi, hij) in g.iter_mut().zip(col) {
                            *gi += s * step * hij;
                        }
                        moved = true;
                        break;
                    }
                }
            }
            if !moved {
                break;
            }
        }
        let d: Vec<f64> = q.iter().zip(w).map(|(q, w)| s * q - *w as f64).collect();
        let hd = stats.h_times(&d);
        let loss: f64 = d
            .iter()
            .zip(&hd)
            .zip(c)
            .map(|((d, hd), c)| d * (hd + 2.0 * c))
            .sum();
        if best.as_ref().is_none_or(|b| loss < b.0) {
            best = Some((loss, scale, q));
        }
    }
    let (_, scale, q) = best.unwrap_or_default();
    (q.iter().map(|v| *v as i8).collect(), scale)
}

/// Quantises one dense layer (`weight` `(out, inp)` row-major, `bias` `out`) to least mean
/// squared output error over calibration samples: `quantised` holds the inputs this layer gets
/// in the network whose earlier layers are already quantised, `exact` the f32 network's, both
/// `(samples, inp)` row-major. Each row's values and scale minimise
/// `E[(x̂·ŵ − x·w − E[x̂·ŵ − x·w])²]`, and its bias is corrected by the mean error, so the
/// quantised layer's outputs have the f32 layer's mean on the samples.
pub fn calibrate_layer(
    weight: &[f32],
    bias: &[f32],
    inp: usize,
    quantised: &[f32],
    exact: &[f32],
) -> Int8Rows {
    let stats = InputStats::new(inp, quantised, exact);
    let out = bias.len();
    let mut rows = Int8Rows {
        values: Vec::with_capacity(out * inp),
        scales: Vec::with_capacity(out),
        bias: Vec::with_capacity(out),
    };
    for (w, &b) in weight.chunks_exact(inp).zip(bias) {
        let w64: Vec<f64> = w.iter().map(|v| *v as f64).collect();
        let c: Vec<f64> = stats
            .upstream
            .chunks_exact(inp)
            .map(|r| r.iter().zip(&w64).map(|(a, b)| a * b).sum())
            .collect();
        let (values, scale) = fit_row(w, &stats, &c);
        // E[x·w] − E[x̂·ŵ], split so that an unchanged row on unchanged inputs adds exactly 0
        let shift: f64 = (0..inp)
            .map(|j| {
                let wq = (scale * values[j] as f32) as f64;
                stats.mean_f[j] * w64[j] - stats.mean_q[j] * wq
            })
            .sum();
        rows.values.extend_from_slice(&values);
        rows.scales.push(scale);
        rows.bias.push((b as f64 + shift) as f32);
    }
    rows
}

/// The f32 policy's own observations over the first `episodes` validation episodes of `world`
/// for run seed `seed`, one list per episode (`(steps, obs_dim)` row-major each): what
/// [`calibrated_int8`] fits to.
pub fn calibration_observations(
    f32_file: &[u8],
    world: &WorldConfig,
    seed: u64,
    episodes: u64,
) -> Result<Vec<Vec<f32>>, RunError> {
    let mut env = NavWorld::new(world.clone())?;
    let mut policy = itd3_embedded::Policy::<EVAL_SCRATCH>::new(f32_file)
        .map_err(|e| RunError::Weights(e.to_string()))?;
    if policy.obs_spec() != env.obs_spec() {
        return Err(RunError::Weights(format!(
            "the file was trained for another observation spec ({:?}) than the run's world ({:?})",
            policy.obs_spec(),
            env.obs_spec()
        )));
    }
    let mut obs = vec![0.0; env.obs_dim()];
    let mut seen = Vec::new();
    for k in 0..episodes {
        env.reset(EpisodeSet::Validation(seed).episode(k), &mut obs);
        policy.reset();
        let mut episode = Vec::new();
        loop {
            episode.extend_from_slice(&obs);
            let action = policy.act(&obs).normalized;
            if env.step(&action, &mut obs).outcome != Outcome::Running {
                break;
            }
        }
        seen.push(episode);
    }
    Ok(seen)
}

/// Layer `layer`'s input for every observation (`obs_dim` floats each) of every episode, as
/// the runtime computes it on `file` (a learned memory's state starting afresh with each
/// episode): `(observations, inp)` row-major.
fn layer_inputs(file: &[u8], layer: usize, episodes: &[Vec<f32>]) -> Result<Vec<f32>, RunError> {
    let mut policy = itd3_embedded::Policy::<EVAL_SCRATCH>::new(file)
        .map_err(|e| RunError::Weights(e.to_string()))?;
    let n = policy.model().obs_dim;
    let mut inputs = Vec::new();
    for episode in episodes {
        policy.reset();
        for obs in episode.chunks_exact(n) {
            policy.act_observing(obs, |i, x| {
                if i == layer {
                    inputs.extend_from_slice(x);
                }
            });
        }
    }
    Ok(inputs)
}

/// The int8 weight file of an f32 one, each layer fitted by [`calibrate_layer`] to its inputs
/// over `episodes` (each `(steps, obs_dim)` row-major; [`calibration_observations`]), in the
/// order the runtime runs them (a learned memory's two layers first), each to the inputs the
/// layers fitted before it give.
pub fn calibrated_int8(f32_file: &[u8], episodes: &[Vec<f32>]) -> Result<Vec<u8>, RunError> {
    let weights = |e: WeightError| RunError::Weights(e.to_string());
    let file = WeightFile::decode(f32_file).map_err(weights)?;
    let (model, obs) = (file.header.model, file.header.obs);
    // every layer as f32, replaced by its dequantised self as it is fitted
    let mut current: Vec<(Vec<f32>, Vec<f32>)> = Vec::with_capacity(model.layer_count());
    for i in 0..model.layer_count() {
        let layer = file.layer(i).ok_or(RunError::Weights(
            "the weight file lacks a layer of its model".into(),
        ))?;
        let LayerWeights::F32(w) = layer.weights else {
            return Err(RunError::Weights(
                "calibrated int8 export needs an f32 weight file".into(),
            ));
        };
        current.push((w.to_vec(), layer.bias.to_vec()));
    }
    let count = current.len();
    let order: Vec<usize> = if model.recurrent > 0 && count >= 2 {
        (count - 2..count).chain(0..count - 2).collect()
    } else {
        (0..count).collect()
    };
    let mut fitted: Vec<Option<Int8Rows>> = (0..count).map(|_| None).collect();
    for (k, &i) in order.iter().enumerate() {
        let inp = model.layer(i).inp;
        let exact = layer_inputs(f32_file, i, episodes)?;
        let quantised = if k == 0 {
            exact.clone()
        } else {
            let params: Vec<LayerParams<'_>> = current
                .iter()
                .map(|(w, b)| LayerParams { weight: w, bias: b })
                .collect();
            let partly = encode(&model, &obs, Encoding::F32, &params).map_err(weights)?;
            layer_inputs(&partly, i, episodes)?
        };
        let (w, b) = &current[i];
        let rows = calibrate_layer(w, b, inp, &quantised, &exact);
        let dequantised = rows
            .values
            .chunks_exact(inp)
            .zip(&rows.scales)
            .flat_map(|(q, &s)| q.iter().map(move |v| s * *v as f32))
            .collect();
        current[i] = (dequantised, rows.bias.clone());
        fitted[i] = Some(rows);
    }
    let layers: Vec<Int8Layer<'_>> = fitted
        .iter()
        .flatten()
        .map(|r| Int8Layer {
            values: &r.values,
            scales: &r.scales,
            bias: &r.bias,
        })
        .collect();
    encode_int8(&model, &obs, &layers).map_err(weights)
}

#[cfg(test)]
mod tests {
    use super::*;
    use itd3_core::math::quantize_row;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    /// Mean squared output error of `(values, scales, bias)` on `quantised` against the f32
    /// layer on `exact`, and the mean error.
    fn output_error(
        w: &[f32],
        b: &[f32],
        rows: &Int8Rows,
        inp: usize,
        quantised: &[f32],
        exact: &[f32],
    ) -> (f64, f64) {
        let (mut sq, mut sum, mut n) = (0.0f64, 0.0f64, 0usize);
        for (xq, xf) in quantised.chunks_exact(inp).zip(exact.chunks_exact(inp)) {
            for r in 0..b.len() {
                let row = &w[r * inp..][..inp];
                let q = &rows.values[r * inp..][..inp];
                let f: f64 = row
                    .iter()
                    .zip(xf)
                    .map(|(a, b)| (*a * *b) as f64)
                    .sum::<f64>()
                    + b[r] as f64;
                let s = rows.scales[r] as f64;
                let g: f64 = q
                    .iter()
                    .zip(xq)
                    .map(|(a, b)| s * *a as f64 * *b as f64)
                    .sum::<f64>()
                    + rows.bias[r] as f64;
                sq += (g - f) * (g - f);
                sum += g - f;
                n += 1;
            }
        }
        (sq / n as f64, sum / n as f64)
    }

    /// Max-abs nearest rounding of a layer, biases as they are.
    fn plain(w: &[f32], b: &[f32], inp: usize) -> Int8Rows {
        let mut values = vec![0i8; w.len()];
        let scales = w
            .chunks_exact(inp)
            .zip(values.chunks_exact_mut(inp))
            .map(|(row, q)| quantize_row(row, q))
            .collect();
        Int8Rows {
            values,
            scales,
            bias: b.to_vec(),
        }
    }

    /// A layer with one outlier weight per row, and correlated inputs with a non-zero mean.
    fn layer_and_inputs(
        seed: u64,
        inp: usize,
        out: usize,
        n: usize,
    ) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut w: Vec<f32> = (0..inp * out)
            .map(|_| rng.random_range(-0.3..0.3))
            .collect();
        for r in 0..out {
            w[r * inp + r % inp] = 2.0;
        }
        let b = (0..out).map(|_| rng.random_range(-0.1..0.1)).collect();
        let x = (0..n)
            .flat_map(|_| {
                let common: f32 = rng.random_range(0.0..1.0);
                (0..inp)
                    .map(|_| 0.5 + common + rng.random_range(-0.2f32..0.2))
                    .collect::<Vec<_>>()
            })
            .collect();
        (w, b, x)
    }

    #[test]
    fn fitted_rounding_has_less_output_error_and_no_mean_error() {
        let (inp, out) = (16, 6);
        let (w, b, x) = layer_and_inputs(3, inp, out, 2000);
        let fitted = calibrate_layer(&w, &b, inp, &x, &x);
        let (plain_mse, _) = output_error(&w, &b, &plain(&w, &b, inp), inp, &x, &x);
        let (mse, mean) = output_error(&w, &b, &fitted, inp, &x, &x);
        assert!(
            mse < 0.5 * plain_mse,
            "fitted {mse} against max-abs {plain_mse}"
        );
        assert!(mean.abs() < 1e-5, "mean error {mean}");
        assert!(fitted.values.iter().all(|v| *v != i8::MIN));
    }

    #[test]
    fn a_layer_makes_up_for_an_error_upstream_of_it() {
        let (inp, out) = (12, 4);
        let (w, b, exact) = layer_and_inputs(5, inp, out, 2000);
        // the quantised network's inputs: scaled and shifted a little, feature by feature
        let quantised: Vec<f32> = exact
            .iter()
            .enumerate()
            .map(|(k, v)| v * (1.0 + 0.02 * ((k % inp) as f32 - 6.0) / 6.0) + 0.01)
            .collect();
        let naive = calibrate_layer(&w, &b, inp, &exact, &exact);
        let fitted = calibrate_layer(&w, &b, inp, &quantised, &exact);
        let (naive_mse, _) = output_error(&w, &b, &naive, inp, &quantised, &exact);
        let (mse, mean) = output_error(&w, &b, &fitted, inp, &quantised, &exact);
        assert!(
            mse < naive_mse,
            "fitted {mse} against fitted to exact inputs {naive_mse}"
        );
        assert!(mean.abs() < 1e-5, "mean error {mean}");
    }

    /// Mean over the episodes' observations of the largest action difference between two
    /// files (each policy reset at each episode's start).
    fn action_error(a: &[u8], b: &[u8], episodes: &[Vec<f32>]) -> f32 {
        let mut pa = itd3_embedded::Policy::<EVAL_SCRATCH>::new(a).unwrap();
        let mut pb = itd3_embedded::Policy::<EVAL_SCRATCH>::new(b).unwrap();
        let n = pa.model().obs_dim;
        let (mut sum, mut count) = (0.0f32, 0usize);
        for episode in episodes {
            pa.reset();
            pb.reset();
            for o in episode.chunks_exact(n) {
                let (x, y) = (pa.act(o).normalized, pb.act(o).normalized);
                sum += (x[0] - y[0]).abs().max((x[1] - y[1]).abs());
                count += 1;
            }
        }
        sum / count as f32
    }

    #[test]
    fn a_calibrated_file_acts_closer_to_its_f32_file_than_nearest_rounding() {
        let world = WorldConfig::default();
        let obs = world.obs_spec();
        // a learned memory's layers too (fitted first, as the runtime runs them)
        for (arch, recurrent) in [
            (itd3_core::Arch::Itd3, 0),
            (itd3_core::Arch::Td3, 0),
            (itd3_core::Arch::Itd3, 8),
        ] {
            let model = itd3_core::ModelSpec {
                recurrent,
                ..itd3_core::ModelSpec::new(arch, itd3_core::Preset::Compact, obs.obs_dim())
            };
            let f32_file =
                itd3_core::weights::synthetic(&model, &obs, Encoding::F32, 11, 0.4).unwrap();
            let seen = calibration_observations(&f32_file, &world, 0, 4).unwrap();
            assert_eq!(seen.len(), 4);
            assert!(seen.iter().all(|e| e.len().is_multiple_of(obs.obs_dim())));
            let calibrated = calibrated_int8(&f32_file, &seen).unwrap();
            let plain =
                itd3_core::weights::synthetic(&model, &obs, Encoding::Int8, 11, 0.4).unwrap();
            let file = WeightFile::decode(&calibrated).unwrap();
            assert_eq!(file.header.encoding, Encoding::Int8);
            assert_eq!((file.header.model, file.header.obs), (model, obs));
            let (fitted, nearest) = (
                action_error(&f32_file, &calibrated, &seen),
                action_error(&f32_file, &plain, &seen),
            );
            assert!(
                fitted < 0.5 * nearest,
                "{arch:?} with {recurrent} memory: {fitted} against {nearest}"
            );
            // the same inputs give the same file
            assert_eq!(calibrated_int8(&f32_file, &seen).unwrap(), calibrated);
        }
    }

    #[test]
    fn calibration_refuses_an_int8_file_and_another_world() {
        let world = WorldConfig::default();
        let obs = world.obs_spec();
        let model = itd3_core::ModelSpec::new(
            itd3_core::Arch::Td3,
            itd3_core::Preset::Compact,
            obs.obs_dim(),
        );
        let int8 = itd3_core::weights::synthetic(&model, &obs, Encoding::Int8, 1, 0.4).unwrap();
        let seen = vec![vec![0.0; 3 * obs.obs_dim()]];
        let err = calibrated_int8(&int8, &seen).unwrap_err().to_string();
        assert!(err.contains("needs an f32 weight file"), "{err}");
        let mut other = world.clone();
        other.sensor.beams = 12;
        let f32_file = itd3_core::weights::synthetic(&model, &obs, Encoding::F32, 1, 0.4).unwrap();
        let err = calibration_observations(&f32_file, &other, 0, 1)
            .unwrap_err()
            .to_string();
        assert!(err.contains("another observation spec"), "{err}");
    }

    #[test]
    fn weights_on_the_grid_stay_as_they_are() {
        let inp = 8;
        let scale = 0.01f32;
        let q: Vec<i8> = (0..2 * inp as i32)
            .map(|k| (k * 37 % 255 - 127) as i8)
            .collect();
        let q: Vec<i8> = q
            .chunks(inp)
            .flat_map(|r| {
                let mut r = r.to_vec();
                r[0] = 127;
                r
            })
            .collect();
        let w: Vec<f32> = q.iter().map(|v| scale * *v as f32).collect();
        let b = [0.25f32, -0.5];
        let (_, _, x) = layer_and_inputs(9, inp, 2, 500);
        let rows = calibrate_layer(&w, &b, inp, &x, &x);
        assert_eq!(rows.values, q);
        assert_eq!(rows.scales, [scale * 127.0 / 127.0; 2]);
        assert_eq!(rows.bias, b);
    }

    #[test]
    fn an_all_zero_row_quantises_to_zeros() {
        let rows = calibrate_layer(&[0.0; 4], &[0.5], 4, &[1.0; 40], &[1.0; 40]);
        assert_eq!(rows.values, [0; 4]);
        assert_eq!(rows.scales, [1.0]);
        assert_eq!(rows.bias, [0.5]);
    }
}
