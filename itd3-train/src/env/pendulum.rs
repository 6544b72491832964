//! Gymnasium's `Pendulum-v1`, ported as a test environment with a known answer for TD3.

use std::f32::consts::PI;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::env::{Env, Mirror, Outcome, Step};

const MAX_SPEED: f32 = 8.0;
const MAX_TORQUE: f32 = 2.0;
const DT: f32 = 0.05;
const G: f32 = 10.0;
const M: f32 = 1.0;
const L: f32 = 1.0;
/// Gymnasium's `TimeLimit` for this task.
pub const EPISODE_STEPS: usize = 200;

/// Pendulum swing-up: observation `[cos θ, sin θ, θ̇]`, action torque / 2 in `[-1, 1]`.
#[derive(Clone, Debug, Default)]
pub struct Pendulum {
    theta: f32,
    theta_dot: f32,
    steps: usize,
}

fn angle_normalize(x: f32) -> f32 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Pendulum {
    fn observe(&self, obs: &mut [f32]) {
        obs[0] = self.theta.cos();
        obs[1] = self.theta.sin();
        obs[2] = self.theta_dot;
    }
}

impl Env for Pendulum {
    fn obs_dim(&self) -> usize {
        3
    }

    fn act_dim(&self) -> usize {
        1
    }

    fn reset(&mut self, seed: u64, obs: &mut [f32]) {
        let mut rng = StdRng::seed_from_u64(seed);
        self.theta = rng.random_range(-PI..PI);
        self.theta_dot = rng.random_range(-1.0..1.0);
        self.steps = 0;
        self.observe(obs);
    }

    fn save_episode(&self) -> Vec<u8> {
        postcard::to_allocvec(&(self.theta, self.theta_dot, self.steps)).unwrap_or_default()
    }

    fn load_episode(&mut self, bytes: &[u8], obs: &mut [f32]) -> Result<(), String> {
        let (theta, theta_dot, steps) =
            postcard::from_bytes(bytes).map_err(|e| format!("pendulum episode: {e}"))?;
        (self.theta, self.theta_dot, self.steps) = (theta, theta_dot, steps);
        self.observe(obs);
        Ok(())
    }

    /// θ → −θ: the swing is the same on the other side with the torque reversed.
    fn mirror(&self) -> Option<Mirror> {
        Some(Mirror {
            obs: vec![(0, 1.0), (1, -1.0), (2, -1.0)],
            act: vec![(0, -1.0)],
        })
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Step {
        let u = itd3_core::action::clamp_unit(action[0]) * MAX_TORQUE;
        let (th, thdot) = (self.theta, self.theta_dot);
        let cost = angle_normalize(th).powi(2) + 0.1 * thdot * thdot + 0.001 * u * u;
        let new_thdot = (thdot + (3.0 * G / (2.0 * L) * th.sin() + 3.0 / (M * L * L) * u) * DT)
            .clamp(-MAX_SPEED, MAX_SPEED);
        self.theta = th + new_thdot * DT;
        self.theta_dot = new_thdot;
        self.steps += 1;
        self.observe(obs);
        let truncated = self.steps >= EPISODE_STEPS;
        Step {
            reward: -cost,
            terminated: false,
            truncated,
            outcome: if truncated {
                Outcome::Timeout
            } else {
                Outcome::Running
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hanging_still_costs_pi_squared_and_episodes_truncate() {
        let mut p = Pendulum::default();
        let mut obs = [0.0; 3];
        p.reset(0, &mut obs);
        p.theta = PI;
        p.theta_dot = 0.0;
        let s = p.step(&[0.0], &mut obs);
        assert!((s.reward + PI * PI).abs() < 1e-4);
        for _ in 1..EPISODE_STEPS - 1 {
            assert!(!p.step(&[0.0], &mut obs).done());
        }
        let last = p.step(&[0.0], &mut obs);
        assert!(last.truncated && !last.terminated);
    }

    #[test]
    fn the_mirrored_swing_earns_the_same_reward() {
        let mirror = Pendulum::default().mirror().unwrap();
        let image = |x: &[f32], map: &[(usize, f32)]| -> Vec<f32> {
            map.iter().map(|&(src, sign)| sign * x[src]).collect()
        };
        let (mut a, mut b) = (Pendulum::default(), Pendulum::default());
        let (mut oa, mut ob) = ([0.0; 3], [0.0; 3]);
        a.reset(3, &mut oa);
        (b.theta, b.theta_dot) = (-a.theta, -a.theta_dot);
        b.observe(&mut ob);
        for u in [0.7, -0.2, 0.4] {
            assert_eq!(image(&oa, &mirror.obs), ob.to_vec());
            let act = [u];
            let (sa, sb) = (
                a.step(&act, &mut oa),
                b.step(&image(&act, &mirror.act), &mut ob),
            );
            assert!((sa.reward - sb.reward).abs() < 1e-5);
        }
        for (x, y) in image(&oa, &mirror.obs).iter().zip(ob) {
            assert!((x - y).abs() < 1e-5);
        }
    }
}
