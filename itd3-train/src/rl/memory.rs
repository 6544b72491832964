//! A memory the policy learns itself (ours; docs/design.md §3): a GRU cell reads every
//! observation of the episode, and its state `h_t` joins the observation as the actor and the
//! critics see it, `[o_t, h_t, privileged]`. The actor's loss trains the cell through time,
//! over windows of the episode drawn from the replay
//! ([`crate::rl::replay::Sequences`]); the critics read
//! `h_t` as an input and send it no gradient, and the TD target reads the online cell's state
//! at `s'`.
//!
//! One update with a memory, before the core's steps (docs/design.md §3 lists them):
//! 1. the cell runs over every window from a zero state (its first step is the episode's,
//!    or `burn_in` steps before the block);
//! 2. each row's `h_t` is the state after its `s`, and its `h'` one more step of the cell,
//!    from the state after the step before `s'`, over `s'` itself (exact for a timeout's last
//!    state too, which no stored transition starts from);
//! 3. after the actor's step, `∂L/∂h_t` of every row flows back through time
//!    ([`Memory::backward`]) and the cell takes one Adam step.

use faer::Par;
use rand::Rng;

use crate::nn::{init_linear, Gru, GruTape, ParamLayout};
use crate::rl::replay::Batch;

/// The cell, the widths it joins, and its buffers for one update.
pub struct Memory {
    /// The cell: `obs → units`.
    pub gru: Gru,
    /// Observation features it reads: a stored state's first columns.
    pub obs: usize,
    /// Privileged features stored after the observation (the critics' only).
    pub privileged: usize,
    tape: GruTape<f32>,
    /// Capacity of `tape`: rows of the unrolled input `(T·S)` and windows `S`.
    capacity: (usize, usize),
    h0: Vec<f32>,
    dh: Vec<f32>,
    /// The state after the step before each row's `s'`, then the one-step tape over `s'`.
    before_next: Vec<f32>,
    next_tape: GruTape<f32>,
    rows: usize,
}

impl Memory {
    /// A memory of `units` over `obs` observation features (and `privileged` after them) for
    /// batches of `rows`; its tapes grow to the largest windows a batch brings.
    pub fn new(obs: usize, privileged: usize, units: usize, rows: usize) -> Self {
        let mut layout = ParamLayout::new();
        let gru = Gru::new(&mut layout, obs, units);
        Self {
            tape: gru.tape(1, 1),
            capacity: (1, 1),
            h0: Vec::new(),
            dh: Vec::new(),
            before_next: vec![0.0; rows * units],
            next_tape: gru.tape(1, rows),
            gru,
            obs,
            privileged,
            rows,
        }
    }

    /// State features `H`.
    pub fn units(&self) -> usize {
        self.gru.hidden()
    }

    /// Width of an augmented state: observation, memory, privileged features.
    pub fn state_width(&self) -> usize {
        self.obs + self.units() + self.privileged
    }

    /// Initial parameters: each layer's weights and biases uniform in `±1/√fan_in`, as
    /// every layer of ours.
    pub fn init(&self, rng: &mut impl Rng) -> Vec<f32> {
        let mut p = vec![0.0; self.gru.params()];
        for l in [self.gru.input, self.gru.recurrent] {
            init_linear(&l, &mut p, rng);
        }
        p
    }

    /// Steps 1-2: runs the cell over `batch.sequences` and writes `raw`'s rows with their
    /// memory into `aug` (`[o, h, privileged]`, `s` and `s'` alike; every other column as is).
    pub fn forward(&mut self, p: &[f32], raw: &Batch, aug: &mut Batch, par: Par) {
        let seq = &raw.sequences;
        let (units, rows) = (self.units(), raw.rows);
        let (s, all) = (seq.count, seq.count * seq.steps);
        if all > self.capacity.0 || s > self.capacity.1 {
            self.capacity = (all.max(self.capacity.0), s.max(self.capacity.1));
            let steps = self.capacity.0.div_ceil(self.capacity.1);
            self.tape = self.gru.tape(steps, self.capacity.1);
        }
        self.h0.clear();
        self.h0.resize(s * units, 0.0);
        self.gru
            .forward(p, &seq.states, &self.h0, &mut self.tape, seq.steps, s, par);
        // the states of s, and of the step before s'
        let state = |t: usize, w: usize, j: usize| self.tape.h[t * s * units + j * s + w];
        for b in 0..rows {
            let w = seq.row_window[b];
            for j in 0..units {
                self.before_next[j * rows + b] = state(seq.row_before_next[b], w, j);
            }
        }
        self.gru.forward(
            p,
            &raw.next_obs,
            &self.before_next,
            &mut self.next_tape,
            1,
            rows,
            par,
        );
        let (n, k) = (self.obs, self.privileged);
        join(&raw.obs, &mut aug.obs, rows, n, k, units, |j, b| {
            state(seq.row_step[b], seq.row_window[b], j)
        });
        let next = &self.next_tape.h;
        join(
            &raw.next_obs,
            &mut aug.next_obs,
            rows,
            n,
            k,
            units,
            |j, b| next[j * rows + b],
        );
        aug.act.copy_from_slice(&raw.act);
        aug.rew.copy_from_slice(&raw.rew);
        aug.terminal.copy_from_slice(&raw.terminal);
        aug.horizon.copy_from_slice(&raw.horizon);
        aug.step_obs.clone_from(&raw.step_obs);
    }

    /// Step 3: backpropagates `dh = ∂L/∂h_t` of every row (`(B, H)`) through time over the
    /// windows of the latest [`Self::forward`], adding the cell's parameter gradient into `g`.
    pub fn backward(&mut self, p: &[f32], raw: &Batch, dh_rows: &[f32], g: &mut [f32], par: Par) {
        let seq = &raw.sequences;
        let (units, rows, s) = (self.units(), raw.rows, seq.count);
        self.dh.clear();
        self.dh.resize(seq.count * seq.steps * units, 0.0);
        for b in 0..rows {
            let (t, w) = (seq.row_step[b], seq.row_window[b]);
            for j in 0..units {
                self.dh[t * s * units + j * s + w] += dh_rows[j * rows + b];
            }
        }
        self.gru.backward(
            p,
            Some(g),
            &seq.states,
            &self.h0,
            &mut self.tape,
            &mut self.dh,
            None,
            None,
            seq.steps,
            s,
            par,
        );
    }

    /// One control step of a robot: `h ← GRU(h, o)` for one observation, on `tape` (one step
    /// of one row, [`Self::step_tape`]).
    pub fn step(&self, p: &[f32], obs: &[f32], h: &mut [f32], tape: &mut GruTape<f32>) {
        self.gru.forward(p, obs, h, tape, 1, 1, Par::Seq);
        h.copy_from_slice(&tape.h[..self.units()]);
    }

    /// A tape for [`Self::step`].
    pub fn step_tape(&self) -> GruTape<f32> {
        self.gru.tape(1, 1)
    }

    /// Rows of the batches it is sized for.
    pub fn rows(&self) -> usize {
        self.rows
    }
}

/// Writes `[o, h, privileged]` of `rows` rows into `out` (column-major) from `stored`
/// (`[o, privileged]`) and `h(j, b)`.
fn join(
    stored: &[f32],
    out: &mut [f32],
    rows: usize,
    obs: usize,
    privileged: usize,
    units: usize,
    h: impl Fn(usize, usize) -> f32,
) {
    out[..obs * rows].copy_from_slice(&stored[..obs * rows]);
    for j in 0..units {
        for b in 0..rows {
            out[(obs + j) * rows + b] = h(j, b);
        }
    }
    out[(obs + units) * rows..][..privileged * rows]
        .copy_from_slice(&stored[obs * rows..][..privileged * rows]);
}

/// Joins one observation (`[o, privileged]`) with the memory `h` into `out`: the private `join` of
/// one row, whose column-major layout is the row itself.
pub fn join_one(stored: &[f32], h: &[f32], obs: usize, out: &mut [f32]) {
    let privileged = stored.len() - obs;
    join(stored, out, 1, obs, privileged, h.len(), |j, _| h[j]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::replay::{ReplayBuffer, SequenceSpec, Transition};
    use rand::rngs::StdRng;
    use rand::SeedableRng;

    const OBS: usize = 3;
    const PRIV: usize = 1;
    const UNITS: usize = 4;
    const ROWS: usize = 10;

    /// A batch of sequences from episodes of random states (`OBS` features, then `PRIV`).
    fn sequence_batch(seed: u64) -> Batch {
        let mut rng = StdRng::seed_from_u64(seed);
        let width = OBS + PRIV;
        let mut rb = ReplayBuffer::new(200, width, 1);
        for len in [6u32, 1, 9, 4, 12] {
            for step in 0..len {
                let horizon = 2.min(len - step);
                let obs: Vec<f32> = (0..width).map(|_| rng.random_range(-1.0..1.0)).collect();
                let next: Vec<f32> = (0..width).map(|_| rng.random_range(-1.0..1.0)).collect();
                rb.push(Transition {
                    obs: &obs,
                    act: &[0.0],
                    rew: 0.0,
                    next_obs: &next,
                    step_obs: &next,
                    terminal: false,
                    horizon,
                    step,
                });
            }
        }
        let spec = SequenceSpec {
            block: 3,
            burn_in: 2,
            lookahead: 1,
        };
        let mut batch = Batch::new(ROWS, width, 1);
        rb.sample_sequences(&mut rng, &mut batch, spec);
        batch
    }

    fn memory_and_params(seed: u64) -> (Memory, Vec<f32>) {
        let memory = Memory::new(OBS, PRIV, UNITS, ROWS);
        let p = memory.init(&mut StdRng::seed_from_u64(seed));
        (memory, p)
    }

    /// Each row's memory is what a robot stepping the cell through the window from a zero
    /// state holds after its `s`, and its `s'`'s one step on from the step before; the
    /// observation and privileged columns are the stored ones.
    #[test]
    fn each_row_holds_the_state_a_robot_would() {
        let batch = sequence_batch(1);
        let (mut memory, p) = memory_and_params(2);
        let mut joined = Batch::new(ROWS, memory.state_width(), 1);
        memory.forward(&p, &batch, &mut joined, Par::Seq);
        let seq = &batch.sequences;
        let total = seq.count * seq.steps;
        let mut tape = memory.step_tape();
        for b in 0..ROWS {
            let w = seq.row_window[b];
            let mut h = vec![0.0; UNITS];
            let mut before_next = Vec::new();
            for t in 0..=seq.row_step[b].max(seq.row_before_next[b]) {
                let o: Vec<f32> = (0..OBS)
                    .map(|j| seq.states[j * total + t * seq.count + w])
                    .collect();
                memory.step(&p, &o, &mut h, &mut tape);
                if t == seq.row_step[b] {
                    for (j, &want) in h.iter().enumerate() {
                        let got = joined.obs[(OBS + j) * ROWS + b];
                        assert!((got - want).abs() <= 1e-6, "row {b} h[{j}]");
                    }
                }
                if t == seq.row_before_next[b] {
                    before_next = h.clone();
                }
            }
            let o: Vec<f32> = (0..OBS).map(|j| batch.next_obs[j * ROWS + b]).collect();
            memory.step(&p, &o, &mut before_next, &mut tape);
            for (j, &want) in before_next.iter().enumerate() {
                let got = joined.next_obs[(OBS + j) * ROWS + b];
                assert!((got - want).abs() <= 1e-6, "row {b} h'[{j}]");
            }
            for j in (0..OBS).chain(OBS + UNITS..OBS + UNITS + PRIV) {
                let stored = if j < OBS { j } else { j - UNITS };
                assert_eq!(joined.obs[j * ROWS + b], batch.obs[stored * ROWS + b]);
                assert_eq!(
                    joined.next_obs[j * ROWS + b],
                    batch.next_obs[stored * ROWS + b]
                );
            }
        }
    }

    /// The gradient through time of `Σ c ⊙ h` over the rows' memories matches central
    /// differences (in f32, over several windows of different lengths; the cell itself is
    /// checked in f64 in `nn::gru`).
    #[test]
    fn the_gradient_through_the_windows_matches_differences() {
        let batch = sequence_batch(3);
        let (mut memory, p) = memory_and_params(4);
        let mut rng = StdRng::seed_from_u64(5);
        let c: Vec<f32> = (0..ROWS * UNITS)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let mut joined = Batch::new(ROWS, memory.state_width(), 1);
        let mut loss = |memory: &mut Memory, p: &[f32]| {
            memory.forward(p, &batch, &mut joined, Par::Seq);
            let h = &joined.obs[OBS * ROWS..(OBS + UNITS) * ROWS];
            h.iter().zip(&c).map(|(h, c)| (h * c) as f64).sum::<f64>()
        };
        loss(&mut memory, &p);
        let mut g = vec![0.0; p.len()];
        memory.backward(&p, &batch, &c, &mut g, Par::Seq);
        let eps = 1e-2f32;
        let mut worst = 0.0f64;
        for i in 0..p.len() {
            let mut q = p.clone();
            q[i] = p[i] + eps;
            let up = loss(&mut memory, &q);
            q[i] = p[i] - eps;
            let down = loss(&mut memory, &q);
            let numeric = (up - down) / (2.0 * eps as f64);
            let err = (g[i] as f64 - numeric).abs() / (1.0 + numeric.abs());
            worst = worst.max(err);
        }
        assert!(worst < 2e-3, "worst relative error {worst:.2e}");
        let norm = g.iter().map(|x| x * x).sum::<f32>().sqrt();
        assert!(norm > 0.1, "a gradient to check: |g| = {norm}");
    }

    /// A task only a memory solves: the first observation shows a cue of ±1, the next
    /// `DELAY` show 0 and a clock, and the last step pays the action times the cue.
    #[derive(Clone, Default)]
    struct Recall {
        cue: f32,
        t: usize,
    }

    const DELAY: usize = 3;

    impl Recall {
        fn observe(&self, obs: &mut [f32]) {
            obs[0] = if self.t == 0 { self.cue } else { 0.0 };
            obs[1] = self.t as f32 / DELAY as f32;
        }
    }

    impl crate::env::Env for Recall {
        fn obs_dim(&self) -> usize {
            2
        }
        fn act_dim(&self) -> usize {
            1
        }
        fn reset(&mut self, seed: u64, obs: &mut [f32]) {
            let mut rng = StdRng::seed_from_u64(seed);
            self.cue = if rng.random::<bool>() { 1.0 } else { -1.0 };
            self.t = 0;
            self.observe(obs);
        }
        fn step(&mut self, action: &[f32], obs: &mut [f32]) -> crate::env::Step {
            let last = self.t == DELAY;
            self.t += 1;
            self.observe(obs);
            crate::env::Step {
                reward: if last {
                    action[0].clamp(-1.0, 1.0) * self.cue
                } else {
                    0.0
                },
                terminated: last,
                truncated: false,
                outcome: if last {
                    crate::env::Outcome::Goal
                } else {
                    crate::env::Outcome::Running
                },
            }
        }
        fn save_episode(&self) -> Vec<u8> {
            Vec::new()
        }
        fn load_episode(&mut self, _: &[u8], _: &mut [f32]) -> Result<(), String> {
            Err("not kept".into())
        }
    }

    /// The mean return of TD3 trained on [`Recall`] with `units` of memory (0: none).
    fn recall_return(units: usize) -> f64 {
        use crate::rl::seeds::EpisodeSet;
        use crate::rl::td3::{Td3, Td3Config};
        use crate::rl::train::{LoopState, TrainConfig, Trainer};
        let cfg = TrainConfig {
            total_steps: 6_000,
            warmup_steps: 400,
            eval_every: 6_000,
            eval_episodes: 1,
            ..TrainConfig::default()
        };
        let td3 = Td3Config {
            hidden: 32,
            batch_size: 64,
            recurrent_units: units,
            recurrent_burn_in: 4,
            recurrent_block: 4,
            ..Td3Config::default()
        };
        let agent = Td3::new(2, 1, td3, cfg.seed, 1);
        let mut t = Trainer::new(cfg, agent, Recall::default(), None, LoopState::default());
        while !t.finished() {
            t.step();
        }
        t.evaluate(200, EpisodeSet::Test(0)).mean_return
    }

    /// TD3 with a memory learns to answer with the cue it saw `DELAY` steps before; without
    /// one it cannot do better than chance (a mean return of 0).
    #[test]
    fn a_memory_learns_what_a_memoryless_policy_cannot() {
        let (with, without) = (recall_return(8), recall_return(0));
        assert!(with > 0.8, "with a memory: mean return {with:.3}");
        assert!(without.abs() < 0.3, "without: mean return {without:.3}");
    }
}
