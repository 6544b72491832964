//! Whole-network gradients of ITD3's losses against central differences, in f64.

use super::*;
use crate::nn::gradcheck::{assert_gradients_close, numeric_gradient, random_vec};
use crate::nn::{
    mean_bandwidth, mmd2_backward, mmd2_forward, variance_floor_backward, variance_floor_forward,
    MmdTape,
};
use rand::rngs::StdRng;
use rand::SeedableRng;

const N: usize = 5;
const M: usize = 2;
const H: usize = 8;
const D: usize = 6;
const B: usize = 4;
const LAMBDA: f64 = 1.0;
/// Weight and floor of the latent's variance floor (`Itd3Config::latent_variance_weight`): a
/// floor above the fixture's spread, so that every feature is below it.
const MU: f64 = 0.8;
const FLOOR: f64 = 5.0;

/// Which terms of the encoder loss a check includes.
#[derive(Clone, Copy, Debug)]
struct Terms {
    mmd: bool,
    floor: bool,
}

struct Fixture {
    ep: EncoderPredictor,
    p: Vec<f64>,
    s: Vec<f64>,
    a: Vec<f64>,
    s2: Vec<f64>,
}

fn fixture() -> Fixture {
    let mut rng = StdRng::seed_from_u64(21);
    let ep = EncoderPredictor::new(N, M, H, D);
    let mut p = vec![0.0; ep.params];
    ep.init(&mut p, &mut rng);
    Fixture {
        ep,
        p,
        s: random_vec(&mut rng, B * N),
        a: random_vec(&mut rng, B * M),
        s2: random_vec(&mut rng, B * N),
    }
}

/// `mean_b ‖P(E(s), a) − z'‖² + λ MMD²(E(s), P(E(s), a)) + μ mean_j max(0, γ − σ_j(E(s)))`
/// with `z'` and `h` held fixed.
fn encoder_loss(f: &Fixture, p: &[f64], z_next: &[f64], h: f64, terms: Terms) -> f64 {
    let (e, pr) = (&f.ep.encoder, &f.ep.predictor);
    let mut et = EncoderTape::new(e, B);
    e.forward(p, &f.s, &mut et, Par::Seq);
    let mut pt = PredictorTape::new(pr, B);
    pr.forward(p, &et.z, &f.a, &mut pt, Par::Seq);
    let mse: f64 = pt
        .out
        .iter()
        .zip(z_next)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        / B as f64;
    let mmd = if terms.mmd {
        let mut mt = MmdTape::new(B);
        mmd2_forward(&et.z, &pt.out, D, h, &mut mt, Par::Seq)
    } else {
        0.0
    };
    let floor = if terms.floor {
        variance_floor_forward(&et.z, B, FLOOR, &mut [0.0; D])
    } else {
        0.0
    };
    mse + LAMBDA * mmd + MU * floor
}

/// The hand-written gradient of [`encoder_loss`], as the ITD3 update computes it; returns the
/// total and the predictor path's share of W2's gradient.
fn encoder_grad(f: &Fixture, z_next: &[f64], h: f64, terms: Terms) -> (Vec<f64>, Vec<f64>) {
    let (e, pr, p) = (&f.ep.encoder, &f.ep.predictor, &f.p);
    let mut et = EncoderTape::new(e, B);
    e.forward(p, &f.s, &mut et, Par::Seq);
    let mut pt = PredictorTape::new(pr, B);
    pr.forward(p, &et.z, &f.a, &mut pt, Par::Seq);
    let mut dzhat: Vec<f64> = pt
        .out
        .iter()
        .zip(z_next)
        .map(|(a, b)| 2.0 * (a - b) / B as f64)
        .collect();
    let mut dz = vec![0.0; B * D];
    if terms.mmd {
        let mut mt = MmdTape::new(B);
        mmd2_forward(&et.z, &pt.out, D, h, &mut mt, Par::Seq);
        mmd2_backward(
            &et.z,
            &pt.out,
            D,
            &mut mt,
            LAMBDA,
            &mut dz,
            &mut dzhat,
            Par::Seq,
        );
    }
    if terms.floor {
        let mut std = [0.0; D];
        variance_floor_forward(&et.z, B, FLOOR, &mut std);
        assert!(
            std.iter().all(|&s| s < FLOOR),
            "every feature below the floor"
        );
        variance_floor_backward(&et.z, B, FLOOR, &std, MU, &mut dz);
    }
    let mut g = vec![0.0; p.len()];
    pr.backward(p, Some(&mut g), &mut pt, &dzhat, 0..D, Par::Seq);
    let w2 = e.l2.offset..e.l2.offset + e.l2.params();
    let predictor_w2 = g[w2].to_vec();
    for (d, v) in dz.iter_mut().zip(&pt.dinput[..B * D]) {
        *d += v;
    }
    e.backward(p, &mut g, &f.s, &mut et, &dz, Par::Seq);
    (g, predictor_w2)
}

fn next_latent(f: &Fixture) -> Vec<f64> {
    let mut t = EncoderTape::new(&f.ep.encoder, B);
    f.ep.encoder.forward(&f.p, &f.s2, &mut t, Par::Seq);
    t.z.clone()
}

#[test]
fn encoder_loss_gradient_with_and_without_mmd_and_the_variance_floor() {
    let f = fixture();
    let z_next = next_latent(&f);
    let mut et = EncoderTape::new(&f.ep.encoder, B);
    f.ep.encoder.forward(&f.p, &f.s, &mut et, Par::Seq);
    let h = mean_bandwidth(&et.z, &z_next, B);
    for (mmd, floor) in [(false, false), (true, false), (false, true), (true, true)] {
        let terms = Terms { mmd, floor };
        let (g, _) = encoder_grad(&f, &z_next, h, terms);
        let num = numeric_gradient(&f.p, |p| encoder_loss(&f, p, &z_next, h, terms));
        assert_gradients_close(&format!("encoder loss ({terms:?})"), &g, &num);
    }
}

#[test]
fn w2_receives_the_gradients_of_both_uses() {
    let f = fixture();
    let z_next = next_latent(&f);
    let terms = Terms {
        mmd: true,
        floor: false,
    };
    let (g, from_predictor) = encoder_grad(&f, &z_next, 1.0, terms);
    let l2 = f.ep.encoder.l2;
    let total = &g[l2.offset..l2.offset + l2.params()];
    let from_encoder: Vec<f64> = total
        .iter()
        .zip(&from_predictor)
        .map(|(t, p)| t - p)
        .collect();
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    assert!(
        norm(&from_predictor) > 1e-6,
        "the predictor's use of W2 adds a gradient"
    );
    assert!(
        norm(&from_encoder) > 1e-6,
        "the encoder's use of W2 adds a gradient"
    );
    // and the finite-difference check above proves the sum is the true gradient
}

#[test]
fn critic_gradient_in_parameters_and_inputs() {
    let mut rng = StdRng::seed_from_u64(22);
    let c = LatentCritic::new(N, M, H, D);
    let mut p = vec![0.0; c.params];
    c.init(&mut p, &mut rng);
    let (s, a) = (random_vec(&mut rng, B * N), random_vec(&mut rng, B * M));
    let (zs, zsa) = (random_vec(&mut rng, B * D), random_vec(&mut rng, B * D));
    let w = random_vec(&mut rng, B);
    let loss = |p: &[f64], a: &[f64], zsa: &[f64]| {
        let mut t = CriticTape::new(&c, B);
        c.forward(p, &s, a, &zs, zsa, &mut t, Par::Seq);
        t.q.iter().zip(&w).map(|(q, w)| q * w).sum::<f64>()
    };
    let mut t = CriticTape::new(&c, B);
    c.forward(&p, &s, &a, &zs, &zsa, &mut t, Par::Seq);
    let mut g = vec![0.0; p.len()];
    c.backward(&p, Some(&mut g), &mut t, &w, true, Par::Seq);
    assert_gradients_close(
        "critic params",
        &g,
        &numeric_gradient(&p, |p| loss(p, &a, &zsa)),
    );
    assert_gradients_close(
        "critic action",
        &t.dsa[B * N..],
        &numeric_gradient(&a, |a| loss(&p, a, &zsa)),
    );
    assert_gradients_close(
        "critic z_sa",
        t.dzsa(),
        &numeric_gradient(&zsa, |z| loss(&p, &a, z)),
    );
}

#[test]
fn actor_gradient_flows_through_the_critic_and_the_predictor() {
    let f = fixture();
    let mut rng = StdRng::seed_from_u64(23);
    let actor = LatentActor::new(N, M, H, D);
    let critic = LatentCritic::new(N, M, H, D);
    let mut pa = vec![0.0; actor.params];
    actor.init(&mut pa, &mut rng);
    let mut pc = vec![0.0; critic.params];
    critic.init(&mut pc, &mut rng);
    let mut et = EncoderTape::new(&f.ep.encoder, B);
    f.ep.encoder.forward(&f.p, &f.s, &mut et, Par::Seq);
    let zs = et.z.clone();
    // −mean Q(s, π(s, z), z, P(z, π(s, z))) + c Σ atanh(π)², the saturation penalty
    let c = 0.05;
    let loss = |pa: &[f64]| {
        let mut at = ActorTape::new(&actor, B);
        actor.forward(pa, &f.s, &zs, &mut at, Par::Seq);
        let mut pt = PredictorTape::new(&f.ep.predictor, B);
        f.ep.predictor
            .forward(&f.p, &zs, &at.out, &mut pt, Par::Seq);
        let mut ct = CriticTape::new(&critic, B);
        critic.forward(&pc, &f.s, &at.out, &zs, &pt.out, &mut ct, Par::Seq);
        let penalty: f64 = at.out.iter().map(|a| a.atanh().powi(2)).sum();
        -ct.q.iter().sum::<f64>() / B as f64 + c * penalty
    };
    let mut at = ActorTape::new(&actor, B);
    actor.forward(&pa, &f.s, &zs, &mut at, Par::Seq);
    let mut pt = PredictorTape::new(&f.ep.predictor, B);
    f.ep.predictor
        .forward(&f.p, &zs, &at.out, &mut pt, Par::Seq);
    let mut ct = CriticTape::new(&critic, B);
    critic.forward(&pc, &f.s, &at.out, &zs, &pt.out, &mut ct, Par::Seq);
    critic.backward(&pc, None, &mut ct, &[-1.0 / B as f64; B], true, Par::Seq);
    let dzsa = ct.dzsa().to_vec();
    f.ep.predictor
        .backward(&f.p, None, &mut pt, &dzsa, D..D + M, Par::Seq);
    let mut da = ct.dsa[B * N..].to_vec();
    for (d, v) in da.iter_mut().zip(&pt.dinput[B * D..]) {
        *d += v;
    }
    let mut g = vec![0.0; pa.len()];
    actor.backward(&pa, &mut g, &f.s, &mut at, &da, c, None, Par::Seq);
    assert_gradients_close(
        "actor through critic and predictor",
        &g,
        &numeric_gradient(&pa, loss),
    );
}

/// The gradient in the actor's input state, which a learned memory trains through.
#[test]
fn actor_input_gradient_matches_differences() {
    let f = fixture();
    let mut rng = StdRng::seed_from_u64(29);
    let actor = LatentActor::new(N, M, H, D);
    let mut pa = vec![0.0; actor.params];
    actor.init(&mut pa, &mut rng);
    let mut et = EncoderTape::new(&f.ep.encoder, B);
    f.ep.encoder.forward(&f.p, &f.s, &mut et, Par::Seq);
    let zs = et.z.clone();
    let w = random_vec(&mut rng, B * M);
    let c = 0.05;
    let loss = |s: &[f64]| {
        let mut at = ActorTape::new(&actor, B);
        actor.forward(&pa, s, &zs, &mut at, Par::Seq);
        let penalty: f64 = at.out.iter().map(|a| a.atanh().powi(2)).sum();
        at.out.iter().zip(&w).map(|(a, w)| a * w).sum::<f64>() + c * penalty
    };
    let mut at = ActorTape::new(&actor, B);
    actor.forward(&pa, &f.s, &zs, &mut at, Par::Seq);
    let (mut g, mut ds) = (vec![0.0; pa.len()], vec![0.0; f.s.len()]);
    actor.backward(&pa, &mut g, &f.s, &mut at, &w, c, Some(&mut ds), Par::Seq);
    assert_gradients_close("actor input", &ds, &numeric_gradient(&f.s, loss));
}
