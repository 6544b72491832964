//! The replay buffer: a ring of transitions, sampled uniformly into column-major batches,
//! or, for a policy with a learned memory, into blocks of consecutive steps with the window
//! of their episode a recurrent cell reads ([`Sequences`]; docs/design.md §3).

use rand::Rng;

use crate::env::Mirror;
use serde::{Deserialize, Serialize};

/// A ring buffer of `(s, a, r, s', terminal, horizon)` transitions, stored row by row, and,
/// for n-step transitions, the state one step after `s`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayBuffer {
    capacity: usize,
    obs_dim: usize,
    act_dim: usize,
    next: usize,
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    next_obs: Vec<f32>,
    /// 1.0 where `s'` is terminal (goal or collision), 0.0 otherwise (running or truncated).
    terminal: Vec<f32>,
    /// Steps from `s` to `s'`: 1, or up to `n` with n-step returns, where `r` is the
    /// discounted sum of their rewards and the target bootstraps with `γ^horizon`.
    horizon: Vec<f32>,
    /// The state one step after `s`, kept only by a buffer built with
    /// [`ReplayBuffer::with_step_states`] (empty otherwise, where `s'` is that state): the
    /// one-step pair `(s, a, s₊₁)` a latent model of the dynamics learns from.
    step_obs: Vec<f32>,
    keeps_step_states: bool,
    /// Each transition's step in its episode (0 for its first state): where the episode's
    /// steps before it begin, for [`ReplayBuffer::sample_sequences`]. Not in the digest
    /// ([`ReplayBuffer::hash_into`]): it follows from the order of the pushes, and checkpoints
    /// written before it must still resume. Empty in buffers saved before it.
    #[serde(default)]
    episode_step: Vec<u32>,
}

/// One transition as stored and read back.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition<'a> {
    /// `s`.
    pub obs: &'a [f32],
    /// `a`.
    pub act: &'a [f32],
    /// `r`: the discounted sum of the rewards of its `horizon` steps.
    pub rew: f32,
    /// `s'`, `horizon` steps after `s`.
    pub next_obs: &'a [f32],
    /// The state one step after `s` (`s'` itself when `horizon` is 1).
    pub step_obs: &'a [f32],
    /// True where `s'` is terminal (goal or collision).
    pub terminal: bool,
    /// Steps from `s` to `s'`.
    pub horizon: u32,
    /// The step of `s` in its episode (0 for the episode's first state).
    pub step: u32,
}

/// A sampled minibatch, every field column-major `(B, width)`.
#[derive(Clone, Debug)]
pub struct Batch {
    /// Samples `B`.
    pub rows: usize,
    /// `s`: `(B, n)`.
    pub obs: Vec<f32>,
    /// `a`: `(B, m)`.
    pub act: Vec<f32>,
    /// `r`: `(B)`.
    pub rew: Vec<f32>,
    /// `s'`: `(B, n)`.
    pub next_obs: Vec<f32>,
    /// Terminal flags: `(B)`.
    pub terminal: Vec<f32>,
    /// Steps from `s` to `s'`: `(B)`, 1 unless n-step returns.
    pub horizon: Vec<f32>,
    /// The state one step after `s`: `(B, n)` when sampled from a buffer that keeps it
    /// (n-step returns), empty otherwise; [`Batch::one_step_next`] reads either.
    pub step_obs: Vec<f32>,
    /// The windows of the episodes the rows come from, when sampled as sequences
    /// ([`ReplayBuffer::sample_sequences`]); empty otherwise.
    pub sequences: Sequences,
}

/// How a batch is drawn as sequences for a policy with a learned memory (docs/design.md §3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SequenceSpec {
    /// Consecutive rows of one episode that share a window, at most: `L`.
    pub block: usize,
    /// Steps of the episode before a block's first row that its window starts with (fewer
    /// near the episode's start, whose first step the window then starts at): `K`.
    pub burn_in: usize,
    /// Steps after a block's last row that its window reaches on (`n − 1` with n-step
    /// returns), so that the step before each row's `s'` is in it.
    pub lookahead: usize,
}

/// The windows of a batch drawn as sequences: each holds the stored states of consecutive
/// steps of one episode, a block of the batch's rows among them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Sequences {
    /// Windows `S`.
    pub count: usize,
    /// Steps of the longest window: `T`.
    pub steps: usize,
    /// Stored states, step-major: row `t·S + w` is step `t` of window `w`, column-major
    /// `(T·S, width)`; the rows past a window's end are zero.
    pub states: Vec<f32>,
    /// Each window's steps.
    pub lens: Vec<usize>,
    /// Each window's first batch row.
    pub first_row: Vec<usize>,
    /// Each batch row's window.
    pub row_window: Vec<usize>,
    /// Each batch row's step of `s` in its window.
    pub row_step: Vec<usize>,
    /// Each batch row's step, in its window, of the state one step before `s'` (its `s`
    /// itself for a one-step transition).
    pub row_before_next: Vec<usize>,
}

impl Sequences {
    /// Rewrites the windows that start at row `from` or later as their images under `mirror`
    /// (the rows themselves are mirrored by [`Batch::mirror_rows`]).
    ///
    /// # Panics
    /// If `mirror` does not have one entry per stored state feature.
    pub fn mirror_windows_from(&mut self, from: usize, mirror: &Mirror) {
        let (s, total) = (self.count, self.count * self.steps);
        if total == 0 {
            return;
        }
        assert_eq!(
            self.states.len(),
            mirror.obs.len() * total,
            "a mirror of another width"
        );
        let mut row = vec![0.0; mirror.obs.len()];
        for w in (0..s).filter(|&w| self.first_row[w] >= from) {
            for t in 0..self.lens[w] {
                let r = t * s + w;
                for (j, v) in row.iter_mut().enumerate() {
                    *v = self.states[j * total + r];
                }
                for (j, &(src, sign)) in mirror.obs.iter().enumerate() {
                    self.states[j * total + r] = sign * row[src];
                }
            }
        }
    }
}

impl Batch {
    /// Buffers for `rows` samples.
    pub fn new(rows: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            rows,
            obs: vec![0.0; rows * obs_dim],
            act: vec![0.0; rows * act_dim],
            rew: vec![0.0; rows],
            next_obs: vec![0.0; rows * obs_dim],
            terminal: vec![0.0; rows],
            horizon: vec![1.0; rows],
            step_obs: Vec::new(),
            sequences: Sequences::default(),
        }
    }

    /// The state one step after each `s`, `(B, n)`: the batch's own column of them when it has
    /// one (n-step transitions), else `s'`.
    pub fn one_step_next(&self) -> &[f32] {
        if self.step_obs.is_empty() {
            &self.next_obs
        } else {
            &self.step_obs
        }
    }
}

impl Batch {
    /// Copies rows `start..start + dst.rows` of this batch into `dst` (a shard).
    ///
    /// # Panics
    /// If the two batches' states or actions differ in width: a replay buffer filled by a
    /// world with a privileged tail and an agent built without one (or the other way round)
    /// is a programming error, not something to truncate or pad silently.
    pub fn copy_rows_into(&self, start: usize, dst: &mut Batch) {
        let (rows, part) = (self.rows, dst.rows);
        assert_eq!(
            (self.obs.len() / rows.max(1), self.act.len() / rows.max(1)),
            (dst.obs.len() / part.max(1), dst.act.len() / part.max(1)),
            "state and action widths of a batch and its shard"
        );
        let copy = |src: &[f32], out: &mut [f32]| {
            for (scol, dcol) in src.chunks_exact(rows).zip(out.chunks_exact_mut(part)) {
                dcol.copy_from_slice(&scol[start..start + part]);
            }
        };
        copy(&self.obs, &mut dst.obs);
        copy(&self.act, &mut dst.act);
        copy(&self.rew, &mut dst.rew);
        copy(&self.next_obs, &mut dst.next_obs);
        copy(&self.terminal, &mut dst.terminal);
        copy(&self.horizon, &mut dst.horizon);
        dst.step_obs
            .resize(self.step_obs.len() / rows.max(1) * part, 0.0);
        copy(&self.step_obs, &mut dst.step_obs);
    }
}

impl Batch {
    /// Rewrites rows `rows` as their images under `mirror` (states, actions, next states and
    /// one-step states; rewards, flags and horizons are the image's too). Feature `j` of the
    /// image is `sign * x[source]`, so each column is read from its source column.
    ///
    /// # Panics
    /// If `mirror` does not have one entry per state and action feature of the batch, or
    /// `rows` reaches past the batch: a mirror built for another environment.
    pub fn mirror_rows(&mut self, rows: std::ops::Range<usize>, mirror: &Mirror) {
        let total = self.rows;
        let flip = |x: &mut [f32], map: &[(usize, f32)]| {
            if x.is_empty() {
                return;
            }
            assert_eq!(x.len(), map.len() * total, "a mirror of another width");
            // one row at a time: read it whole, then write its image in place
            let mut row = vec![0.0; map.len()];
            for b in rows.clone() {
                for (j, v) in row.iter_mut().enumerate() {
                    *v = x[j * total + b];
                }
                for (j, &(src, sign)) in map.iter().enumerate() {
                    x[j * total + b] = sign * row[src];
                }
            }
        };
        flip(&mut self.obs, &mirror.obs);
        flip(&mut self.next_obs, &mirror.obs);
        flip(&mut self.step_obs, &mirror.obs);
        flip(&mut self.act, &mirror.act);
    }
}

/// Splits `rows` into `parts` contiguous ranges whose sizes differ by at most one:
/// `(start, len)` of each.
pub fn split_rows(rows: usize, parts: usize) -> Vec<(usize, usize)> {
    let parts = parts.clamp(1, rows.max(1));
    let (base, extra) = (rows / parts, rows % parts);
    let mut start = 0;
    (0..parts)
        .map(|k| {
            let len = base + usize::from(k < extra);
            let r = (start, len);
            start += len;
            r
        })
        .collect()
}

/// The 64-bit FNV-1a hash, fed 32-bit words: cheap enough to run over a million transitions
/// at every checkpoint, and any changed bit changes it.
#[derive(Clone, Copy, Debug)]
pub struct Fnv64(u64);

impl Default for Fnv64 {
    fn default() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv64 {
    /// Feeds one word.
    pub fn word(&mut self, w: u32) {
        self.0 = (self.0 ^ u64::from(w)).wrapping_mul(0x0000_0100_0000_01b3);
    }
    /// Feeds the bits of each value, and how many there are.
    pub fn f32s(&mut self, xs: &[f32]) {
        self.usizes(&[xs.len()]);
        for x in xs {
            self.word(x.to_bits());
        }
    }
    /// Feeds each byte, and how many there are.
    pub fn bytes(&mut self, bytes: &[u8]) {
        self.usizes(&[bytes.len()]);
        for &b in bytes {
            self.word(u32::from(b));
        }
    }
    /// Feeds each count as two words.
    pub fn usizes(&mut self, ns: &[usize]) {
        for &n in ns {
            let n = n as u64;
            self.word(n as u32);
            self.word((n >> 32) as u32);
        }
    }
    /// The hash so far.
    pub fn finish(self) -> u64 {
        self.0
    }
}

/// A window of [`ReplayBuffer::sample_sequences`]: the age of its first step and its length.
type Span = (usize, usize);
/// Its chunk: the age of the first step, the length, the rows taken and the first row's offset.
type Chunk = (usize, usize, usize, usize);

impl ReplayBuffer {
    /// An empty buffer holding at most `capacity` transitions (memory grows as it fills).
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            capacity: capacity.max(1),
            obs_dim,
            act_dim,
            next: 0,
            obs: Vec::new(),
            act: Vec::new(),
            rew: Vec::new(),
            next_obs: Vec::new(),
            terminal: Vec::new(),
            horizon: Vec::new(),
            step_obs: Vec::new(),
            keeps_step_states: false,
            episode_step: Vec::new(),
        }
    }

    /// The same buffer, keeping each transition's state one step after `s` as well (for
    /// n-step transitions, whose `s'` is further on).
    pub fn with_step_states(self) -> Self {
        Self {
            keeps_step_states: true,
            ..self
        }
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.rew.len()
    }

    /// True if empty.
    pub fn is_empty(&self) -> bool {
        self.rew.is_empty()
    }

    /// Stores a transition, overwriting the oldest once full. Its `step_obs` is kept only by a
    /// buffer [`with_step_states`](Self::with_step_states).
    pub fn push(&mut self, t: Transition<'_>) {
        let (n, m) = (self.obs_dim, self.act_dim);
        let terminal = if t.terminal { 1.0 } else { 0.0 };
        let h = t.horizon as f32;
        if self.len() < self.capacity {
            self.obs.extend_from_slice(&t.obs[..n]);
            self.act.extend_from_slice(&t.act[..m]);
            self.rew.push(t.rew);
            self.next_obs.extend_from_slice(&t.next_obs[..n]);
            self.terminal.push(terminal);
            self.horizon.push(h);
            if self.keeps_step_states {
                self.step_obs.extend_from_slice(&t.step_obs[..n]);
            }
            self.episode_step.push(t.step);
        } else {
            let i = self.next;
            self.obs[i * n..(i + 1) * n].copy_from_slice(&t.obs[..n]);
            self.act[i * m..(i + 1) * m].copy_from_slice(&t.act[..m]);
            self.rew[i] = t.rew;
            self.next_obs[i * n..(i + 1) * n].copy_from_slice(&t.next_obs[..n]);
            self.terminal[i] = terminal;
            self.horizon[i] = h;
            if self.keeps_step_states {
                self.step_obs[i * n..(i + 1) * n].copy_from_slice(&t.step_obs[..n]);
            }
            if let Some(e) = self.episode_step.get_mut(i) {
                *e = t.step;
            }
        }
        self.next = (self.next + 1) % self.capacity;
    }

    /// Transitions pushed so far would fit without overwriting any: `pushed` ≤ capacity.
    pub fn holds_all_of(&self, pushed: usize) -> bool {
        pushed <= self.capacity && self.len() == pushed
    }

    /// Every stored action, `len × act_dim`, in the order pushed until the ring wraps.
    pub fn actions(&self) -> &[f32] {
        &self.act
    }

    /// Feeds every stored value, bit for bit, to `hash` (a checkpoint's check that a buffer
    /// rebuilt from its actions is the one the run had).
    pub fn hash_into(&self, hash: &mut Fnv64) {
        hash.usizes(&[self.capacity, self.obs_dim, self.act_dim, self.next]);
        for column in [
            &self.obs,
            &self.act,
            &self.rew,
            &self.next_obs,
            &self.terminal,
            &self.horizon,
            &self.step_obs,
        ] {
            hash.f32s(column);
        }
    }

    /// Transition `i` in the order stored (before the ring wraps).
    #[cfg(test)]
    pub fn transition(&self, i: usize) -> Transition<'_> {
        let (n, m) = (self.obs_dim, self.act_dim);
        let next_obs = &self.next_obs[i * n..(i + 1) * n];
        Transition {
            obs: &self.obs[i * n..(i + 1) * n],
            act: &self.act[i * m..(i + 1) * m],
            rew: self.rew[i],
            next_obs,
            step_obs: if self.keeps_step_states {
                &self.step_obs[i * n..(i + 1) * n]
            } else {
                next_obs
            },
            terminal: self.terminal[i] == 1.0,
            horizon: self.horizon[i] as u32,
            step: self.episode_step.get(i).copied().unwrap_or(0),
        }
    }

    /// Fills `batch` with transitions drawn uniformly with replacement, and its `step_obs`
    /// when this buffer keeps them. The buffer must not be empty.
    pub fn sample(&self, rng: &mut impl Rng, batch: &mut Batch) {
        self.size_step_states(batch);
        batch.sequences = Sequences::default();
        for b in 0..batch.rows {
            let i = rng.random_range(0..self.len());
            self.copy_row(i, batch, b);
        }
    }

    /// Fills `batch` with blocks of consecutive transitions of one episode each, and
    /// `batch.sequences` with each block's window: the `burn_in` steps of the episode before
    /// it, the block, and `lookahead` steps after it (fewer where the episode, or what the
    /// buffer holds of it, ends sooner). Rows `0..B/2` and `B/2..B` are filled separately, so
    /// that no window spans the two halves (the second is the one a mirror rewrites).
    ///
    /// Every transition is as likely to be drawn as with [`Self::sample`]: a draw splits the
    /// episodes into chunks of `block` steps at a random phase, picks the chunk of a uniformly
    /// drawn transition and keeps it with probability `1 / chunk length`, which picks every
    /// chunk, short or long, alike. A chunk longer than the rows left in its half gives as
    /// many of its steps as fit, from a random one on, wrapping round to its first (so each
    /// of its steps is still as likely to be among them), and its window is the whole chunk's.
    /// The newest `lookahead` transitions are not drawn: the steps before their `s'` are not
    /// all stored yet. The buffer must hold more than `lookahead` transitions.
    pub fn sample_sequences(&self, rng: &mut impl Rng, batch: &mut Batch, spec: SequenceSpec) {
        let rows = batch.rows;
        self.size_step_states(batch);
        let drawable = self.len() - spec.lookahead.min(self.len() - 1);
        let block = spec.block.max(1);
        let mut windows: Vec<(Span, Chunk)> = Vec::new();
        for (from, to) in [(0, rows / 2), (rows / 2, rows)] {
            let mut b = from;
            while b < to {
                let age = rng.random_range(0..drawable);
                let phase = rng.random_range(0..block);
                let step = self.step_at(age) as usize;
                // the chunk of steps c0..c0 + block of this phase, what the buffer holds of it
                let back = ((step + phase) % block).min(self.steps_back(age, block));
                let first = age - back;
                let ahead = self.steps_ahead(age, block, drawable);
                let len = (back + 1 + ahead).min(block - (step + phase) % block + back);
                if rng.random::<f32>() * len as f32 >= 1.0 {
                    continue;
                }
                let take = len.min(to - b);
                let offset = if take < len {
                    rng.random_range(0..len)
                } else {
                    0
                };
                let before = self.steps_back(first, spec.burn_in);
                let last = first + len - 1;
                let after = self.steps_ahead(last, spec.lookahead, self.len());
                let window = (first - before, before + len + after);
                windows.push((window, (first, len, take, offset)));
                b += take;
            }
        }
        let (count, width) = (windows.len(), self.obs_dim);
        let steps = windows.iter().map(|w| w.0 .1).max().unwrap_or(0);
        let seq = &mut batch.sequences;
        let total = count * steps;
        seq.count = count;
        seq.steps = steps;
        seq.states.clear();
        seq.states.resize(total * width, 0.0);
        seq.lens.clear();
        seq.first_row.clear();
        seq.row_window.resize(rows, 0);
        seq.row_step.resize(rows, 0);
        seq.row_before_next.resize(rows, 0);
        let mut b = 0;
        for (w, &((start, len), (first, chunk, take, offset))) in windows.iter().enumerate() {
            for t in 0..len {
                let i = self.slot(start + t);
                for j in 0..width {
                    seq.states[j * total + t * count + w] = self.obs[i * width + j];
                }
            }
            seq.lens.push(len);
            seq.first_row.push(b);
            for k in 0..take {
                let age = first + (offset + k) % chunk;
                let i = self.slot(age);
                let at = age - start;
                seq.row_window[b] = w;
                seq.row_step[b] = at;
                seq.row_before_next[b] = at + self.horizon[i] as usize - 1;
                debug_assert!(seq.row_before_next[b] < len, "lookahead below n − 1");
                b += 1;
            }
        }
        for b in 0..rows {
            let ((start, _), _) = windows[batch.sequences.row_window[b]];
            let i = self.slot(start + batch.sequences.row_step[b]);
            self.copy_row(i, batch, b);
        }
    }

    /// The slot of the transition `age` pushes after the oldest one held.
    fn slot(&self, age: usize) -> usize {
        let oldest = if self.len() < self.capacity {
            0
        } else {
            self.next
        };
        (oldest + age) % self.capacity
    }

    /// The episode step of the transition at `age`.
    fn step_at(&self, age: usize) -> u32 {
        self.episode_step[self.slot(age)]
    }

    /// How many of the up to `most` steps before the one at `age` the buffer holds of its
    /// episode.
    fn steps_back(&self, age: usize, most: usize) -> usize {
        let step = self.step_at(age) as usize;
        let mut k = 0;
        while k < most.min(step) && k < age && self.step_at(age - k - 1) as usize + k + 1 == step {
            k += 1;
        }
        k
    }

    /// How many of the up to `most` steps after the one at `age` the buffer holds of its
    /// episode, below age `end`.
    fn steps_ahead(&self, age: usize, most: usize, end: usize) -> usize {
        let step = self.step_at(age) as usize;
        let mut k = 0;
        while k < most && age + k + 1 < end && self.step_at(age + k + 1) as usize == step + k + 1 {
            k += 1;
        }
        k
    }

    /// Sizes `batch.step_obs` for this buffer.
    fn size_step_states(&self, batch: &mut Batch) {
        let steps = if self.keeps_step_states {
            batch.rows * self.obs_dim
        } else {
            0
        };
        batch.step_obs.resize(steps, 0.0);
    }

    /// Copies the transition in slot `i` into row `b` of `batch`.
    fn copy_row(&self, i: usize, batch: &mut Batch, b: usize) {
        let (n, m, rows) = (self.obs_dim, self.act_dim, batch.rows);
        for j in 0..n {
            batch.obs[j * rows + b] = self.obs[i * n + j];
            batch.next_obs[j * rows + b] = self.next_obs[i * n + j];
        }
        if self.keeps_step_states {
            for j in 0..n {
                batch.step_obs[j * rows + b] = self.step_obs[i * n + j];
            }
        }
        for j in 0..m {
            batch.act[j * rows + b] = self.act[i * m + j];
        }
        batch.rew[b] = self.rew[i];
        batch.terminal[b] = self.terminal[i];
        batch.horizon[b] = self.horizon[i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::SeedableRng;

    #[test]
    fn ring_overwrites_the_oldest() {
        let mut rb = ReplayBuffer::new(3, 2, 1);
        for k in 0..5 {
            let v = k as f32;
            let next = [v + 0.5, v + 0.5];
            rb.push(Transition {
                obs: &[v, v],
                act: &[v],
                rew: v,
                next_obs: &next,
                step_obs: &next,
                terminal: k % 2 == 0,
                horizon: 1,
                step: 0,
            });
        }
        assert_eq!(rb.len(), 3);
        let mut rews = rb.rew.clone();
        rews.sort_by(f32::total_cmp);
        assert_eq!(rews, vec![2.0, 3.0, 4.0]);
    }

    #[test]
    fn mirroring_rows_rewrites_only_them_and_twice_restores_them() {
        let mirror = Mirror {
            obs: vec![(2, 1.0), (1, -1.0), (0, 1.0)],
            act: vec![(0, 1.0), (1, -1.0)],
        };
        let mut batch = Batch::new(8, 3, 2);
        filled(true).sample(&mut StdRng::seed_from_u64(1), &mut batch);
        let before = batch.clone();
        batch.mirror_rows(4..8, &mirror);
        for b in 0..8 {
            let row = |x: &[f32], j: usize| x[j * 8 + b];
            let mirrored = b >= 4;
            for x in [
                (&batch.obs, &before.obs),
                (&batch.next_obs, &before.next_obs),
                (&batch.step_obs, &before.step_obs),
            ] {
                let expect = if mirrored {
                    [row(x.1, 2), -row(x.1, 1), row(x.1, 0)]
                } else {
                    [row(x.1, 0), row(x.1, 1), row(x.1, 2)]
                };
                assert_eq!([row(x.0, 0), row(x.0, 1), row(x.0, 2)], expect, "row {b}");
            }
            let sign = if mirrored { -1.0 } else { 1.0 };
            assert_eq!(row(&batch.act, 0), row(&before.act, 0));
            assert_eq!(row(&batch.act, 1), sign * row(&before.act, 1));
        }
        assert_eq!(
            (&batch.rew, &batch.terminal),
            (&before.rew, &before.terminal)
        );
        batch.mirror_rows(4..8, &mirror);
        assert_eq!(batch.obs, before.obs);
        assert_eq!(batch.act, before.act);
    }

    /// A buffer of 50 transitions whose every value is derived from its index `v`, with the
    /// state one step on `(v + 0.5, −v, 1)` where it keeps it.
    fn filled(keeps_step_states: bool) -> ReplayBuffer {
        let mut rb = ReplayBuffer::new(100, 3, 2);
        if keeps_step_states {
            rb = rb.with_step_states();
        }
        for k in 0..50 {
            let v = k as f32;
            rb.push(Transition {
                obs: &[v, 10.0 + v, 20.0 + v],
                act: &[-v, v],
                rew: v,
                next_obs: &[v + 1.0, 0.0, 0.0],
                step_obs: &[v + 0.5, -v, 1.0],
                terminal: k == 7,
                horizon: 1 + k % 3,
                step: 0,
            });
        }
        rb
    }

    #[test]
    fn batches_are_column_major_and_consistent() {
        let rb = filled(false);
        let mut rng = StdRng::seed_from_u64(0);
        let mut batch = Batch::new(16, 3, 2);
        rb.sample(&mut rng, &mut batch);
        assert!(
            batch.step_obs.is_empty(),
            "a one-step buffer keeps no step states"
        );
        assert_eq!(batch.one_step_next(), batch.next_obs);
        for b in 0..16 {
            let v = batch.rew[b];
            assert_eq!(batch.obs[b], v);
            assert_eq!(batch.obs[16 + b], 10.0 + v);
            assert_eq!(batch.obs[32 + b], 20.0 + v);
            assert_eq!(batch.act[b], -v);
            assert_eq!(batch.act[16 + b], v);
            assert_eq!(batch.next_obs[b], v + 1.0);
            assert_eq!(batch.terminal[b], if v == 7.0 { 1.0 } else { 0.0 });
            assert_eq!(batch.horizon[b], (1 + v as u32 % 3) as f32);
        }
        // a shard holds the same rows
        let mut shard = Batch::new(5, 3, 2);
        batch.copy_rows_into(4, &mut shard);
        for b in 0..5 {
            assert_eq!(shard.rew[b], batch.rew[4 + b]);
            assert_eq!(shard.obs[5 + b], batch.obs[16 + 4 + b]);
            assert_eq!(shard.act[5 + b], batch.act[16 + 4 + b]);
        }
        assert_eq!(split_rows(10, 3), vec![(0, 4), (4, 3), (7, 3)]);
        assert_eq!(split_rows(2, 4), vec![(0, 1), (1, 1)]);
        // seeded: the same draws again
        let mut again = Batch::new(16, 3, 2);
        rb.sample(&mut StdRng::seed_from_u64(0), &mut again);
        assert_eq!(batch.rew, again.rew);
    }

    /// A buffer for n-step transitions keeps the state one step after `s` beside `s'`, samples
    /// it into the same rows (with the same draws as a buffer without it), and a shard copies it.
    #[test]
    fn step_states_are_kept_sampled_and_sharded() {
        let rb = filled(true);
        assert_eq!(rb.transition(3).step_obs, [3.5, -3.0, 1.0]);
        assert_eq!(rb.transition(3).next_obs, [4.0, 0.0, 0.0]);
        let mut batch = Batch::new(16, 3, 2);
        rb.sample(&mut StdRng::seed_from_u64(0), &mut batch);
        let mut plain = Batch::new(16, 3, 2);
        filled(false).sample(&mut StdRng::seed_from_u64(0), &mut plain);
        assert_eq!(batch.rew, plain.rew, "the same draws");
        assert_eq!(batch.next_obs, plain.next_obs);
        for b in 0..16 {
            let v = batch.rew[b];
            assert_eq!(batch.step_obs[b], v + 0.5);
            assert_eq!(batch.step_obs[16 + b], -v);
            assert_eq!(batch.step_obs[32 + b], 1.0);
        }
        assert_eq!(batch.one_step_next(), batch.step_obs);
        let mut shard = Batch::new(5, 3, 2);
        batch.copy_rows_into(4, &mut shard);
        for b in 0..5 {
            assert_eq!(shard.step_obs[5 + b], batch.step_obs[16 + 4 + b]);
        }
    }

    #[test]
    #[should_panic(expected = "state and action widths")]
    fn a_shard_of_another_state_width_is_refused() {
        // a world with a privileged tail (8 columns) feeding an agent built without it (5)
        let whole = Batch::new(4, 8, 2);
        whole.copy_rows_into(0, &mut Batch::new(2, 5, 2));
    }

    /// A buffer of `episodes` (lengths) whose state is `(episode, step, 0)` and whose
    /// transitions have horizon up to `n` (truncated at the episode's end), in a ring of
    /// `capacity`.
    fn episodes(lengths: &[u32], n: u32, capacity: usize) -> ReplayBuffer {
        let mut rb = ReplayBuffer::new(capacity, 3, 1);
        for (e, &len) in lengths.iter().enumerate() {
            for step in 0..len {
                let (e, t) = (e as f32, step as f32);
                let horizon = n.min(len - step);
                rb.push(Transition {
                    obs: &[e, t, 0.0],
                    act: &[t],
                    rew: 0.0,
                    next_obs: &[e, t + horizon as f32, 0.0],
                    step_obs: &[e, t + 1.0, 0.0],
                    terminal: step + horizon == len,
                    horizon,
                    step,
                });
            }
        }
        rb
    }

    /// Every window holds consecutive steps of one episode, at most `burn_in` before its
    /// block and `lookahead` after it; each row is the transition its step in the window
    /// says; the step before its `s'` is in the window; no window spans the two halves.
    fn check_windows(
        rb: &ReplayBuffer,
        spec: SequenceSpec,
        rows: usize,
        seed: u64,
        whole_episodes: bool,
    ) {
        let mut batch = Batch::new(rows, 3, 1);
        rb.sample_sequences(&mut StdRng::seed_from_u64(seed), &mut batch, spec);
        let seq = &batch.sequences;
        let total = seq.count * seq.steps;
        let at = |w: usize, t: usize, j: usize| seq.states[j * total + t * seq.count + w];
        for w in 0..seq.count {
            let (e, t0) = (at(w, 0, 0), at(w, 0, 1));
            for t in 0..seq.lens[w] {
                assert_eq!((at(w, t, 0), at(w, t, 1)), (e, t0 + t as f32), "window {w}");
            }
            for t in seq.lens[w]..seq.steps {
                assert_eq!(at(w, t, 1), 0.0, "padding");
            }
        }
        let mut per_window = vec![Vec::new(); seq.count];
        for b in 0..rows {
            let (w, t) = (seq.row_window[b], seq.row_step[b]);
            per_window[w].push(b);
            assert_eq!(batch.obs[b], at(w, t, 0), "row {b}'s episode");
            assert_eq!(batch.obs[rows + b], at(w, t, 1), "row {b}'s step");
            let before = seq.row_before_next[b];
            assert_eq!(before, t + batch.horizon[b] as usize - 1);
            assert!(before < seq.lens[w]);
            assert_eq!(
                at(w, before, 1) + 1.0,
                batch.next_obs[rows + b],
                "s' follows"
            );
        }
        for (w, rows_of) in per_window.iter().enumerate() {
            let first = seq.first_row[w];
            assert_eq!(rows_of[0], first);
            assert!(rows_of.len() <= spec.block);
            assert!(
                rows_of.windows(2).all(|p| p[1] == p[0] + 1),
                "a window's rows are consecutive in the batch"
            );
            assert_eq!(
                first < rows / 2,
                *rows_of.last().unwrap() < rows / 2,
                "one half"
            );
            let steps: Vec<usize> = rows_of.iter().map(|&b| seq.row_step[b]).collect();
            let (lo, hi) = (steps.iter().min().unwrap(), steps.iter().max().unwrap());
            assert!(hi - lo < spec.block, "rows of one chunk");
            // the burn-in: the window starts `burn_in` steps before the chunk, or at the
            // episode's start (or, in a ring, at the oldest step it holds)
            assert!(
                *lo < spec.burn_in + spec.block,
                "burn-in of at most {}",
                spec.burn_in
            );
            if whole_episodes {
                assert!(at(w, 0, 1) == 0.0 || *lo >= spec.burn_in, "a full burn-in");
            }
        }
    }

    #[test]
    fn sequence_windows_follow_their_episode() {
        let spec = SequenceSpec {
            block: 4,
            burn_in: 3,
            lookahead: 2,
        };
        let rb = episodes(&[1, 7, 2, 12, 5, 30, 3], 3, 100);
        for seed in 0..20 {
            check_windows(&rb, spec, 24, seed, true);
        }
        // a ring that has overwritten the first episodes' beginnings
        let ring = episodes(&[9, 14, 6, 20, 11, 4, 17], 3, 40);
        for seed in 0..20 {
            check_windows(&ring, spec, 24, seed, false);
        }
    }

    /// Every transition the buffer may draw is drawn about as often as any other, the first
    /// and the last of an episode included (as with uniform sampling).
    #[test]
    fn sequences_draw_every_transition_alike() {
        let spec = SequenceSpec {
            block: 5,
            burn_in: 2,
            lookahead: 0,
        };
        let lengths = [1, 3, 8, 13, 2, 5];
        let rb = episodes(&lengths, 1, 100);
        let mut counts = vec![0usize; rb.len()];
        let mut batch = Batch::new(32, 3, 1);
        let mut rng = StdRng::seed_from_u64(3);
        let rounds = 4000;
        for _ in 0..rounds {
            rb.sample_sequences(&mut rng, &mut batch, spec);
            for b in 0..32 {
                let (e, t) = (batch.obs[b] as usize, batch.obs[32 + b] as usize);
                let index = lengths[..e].iter().sum::<u32>() as usize + t;
                counts[index] += 1;
            }
        }
        let mean = (rounds * 32) as f64 / rb.len() as f64;
        for (i, &c) in counts.iter().enumerate() {
            let ratio = c as f64 / mean;
            assert!(
                (0.9..1.1).contains(&ratio),
                "transition {i}: {ratio:.3} of the mean"
            );
        }
    }

    /// A mirror rewrites the windows of the second half, as the rows.
    #[test]
    fn a_mirror_rewrites_the_second_halfs_windows() {
        let spec = SequenceSpec {
            block: 3,
            burn_in: 2,
            lookahead: 1,
        };
        let rb = episodes(&[10, 10, 10], 2, 100);
        let mut batch = Batch::new(12, 3, 1);
        rb.sample_sequences(&mut StdRng::seed_from_u64(5), &mut batch, spec);
        let before = batch.sequences.clone();
        let mirror = Mirror {
            obs: vec![(0, 1.0), (1, -1.0), (2, 1.0)],
            act: vec![(0, -1.0)],
        };
        batch.sequences.mirror_windows_from(6, &mirror);
        let seq = &batch.sequences;
        let total = seq.count * seq.steps;
        for w in 0..seq.count {
            let sign = if seq.first_row[w] >= 6 { -1.0 } else { 1.0 };
            for t in 0..seq.lens[w] {
                let r = t * seq.count + w;
                assert_eq!(seq.states[total + r], sign * before.states[total + r]);
                assert_eq!(seq.states[r], before.states[r]);
            }
        }
    }
}
