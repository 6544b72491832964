//! The replay buffer: a ring of transitions, sampled uniformly into column-major batches.

use rand::Rng;
use serde::{Deserialize, Serialize};

/// A ring buffer of `(s, a, r, s', terminal, horizon)` transitions, stored row by row.
#[derive(Clone, Debug, Serialize, Deserialize)]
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

    /// Stores a transition `horizon` steps long (1 for a single step), overwriting the oldest
    /// once full.
    pub fn push(
        &mut self,
        obs: &[f32],
        act: &[f32],
        rew: f32,
        next_obs: &[f32],
        terminal: bool,
        horizon: u32,
    ) {
        let (n, m) = (self.obs_dim, self.act_dim);
        let t = if terminal { 1.0 } else { 0.0 };
        let h = horizon as f32;
        if self.len() < self.capacity {
            self.obs.extend_from_slice(&obs[..n]);
            self.act.extend_from_slice(&act[..m]);
            self.rew.push(rew);
            self.next_obs.extend_from_slice(&next_obs[..n]);
            self.terminal.push(t);
            self.horizon.push(h);
        } else {
            let i = self.next;
            self.obs[i * n..(i + 1) * n].copy_from_slice(&obs[..n]);
            self.act[i * m..(i + 1) * m].copy_from_slice(&act[..m]);
            self.rew[i] = rew;
            self.next_obs[i * n..(i + 1) * n].copy_from_slice(&next_obs[..n]);
            self.terminal[i] = t;
            self.horizon[i] = h;
        }
        self.next = (self.next + 1) % self.capacity;
    }

    /// Transition `i` in the order stored (before the ring wraps): `(s, a, r, s', terminal,
    /// horizon)`.
    #[cfg(test)]
    pub fn transition(&self, i: usize) -> (&[f32], &[f32], f32, &[f32], bool, u32) {
        let (n, m) = (self.obs_dim, self.act_dim);
        (
            &self.obs[i * n..(i + 1) * n],
            &self.act[i * m..(i + 1) * m],
            self.rew[i],
            &self.next_obs[i * n..(i + 1) * n],
            self.terminal[i] == 1.0,
            self.horizon[i] as u32,
        )
    }

    /// Fills `batch` with transitions drawn uniformly with replacement. The buffer must not be
    /// empty.
    pub fn sample(&self, rng: &mut impl Rng, batch: &mut Batch) {
        let (n, m, rows) = (self.obs_dim, self.act_dim, batch.rows);
        for b in 0..rows {
            let i = rng.random_range(0..self.len());
            for j in 0..n {
                batch.obs[j * rows + b] = self.obs[i * n + j];
                batch.next_obs[j * rows + b] = self.next_obs[i * n + j];
            }
            for j in 0..m {
                batch.act[j * rows + b] = self.act[i * m + j];
            }
            batch.rew[b] = self.rew[i];
            batch.terminal[b] = self.terminal[i];
            batch.horizon[b] = self.horizon[i];
        }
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
            rb.push(&[v, v], &[v], v, &[v + 0.5, v + 0.5], k % 2 == 0, 1);
        }
        assert_eq!(rb.len(), 3);
        let mut rews = rb.rew.clone();
        rews.sort_by(f32::total_cmp);
        assert_eq!(rews, vec![2.0, 3.0, 4.0]);
    }

    #[test]
    fn batches_are_column_major_and_consistent() {
        let mut rb = ReplayBuffer::new(100, 3, 2);
        for k in 0..50 {
            let v = k as f32;
            rb.push(
                &[v, 10.0 + v, 20.0 + v],
                &[-v, v],
                v,
                &[v + 1.0, 0.0, 0.0],
                k == 7,
                1 + k % 3,
            );
        }
        let mut rng = StdRng::seed_from_u64(0);
        let mut batch = Batch::new(16, 3, 2);
        rb.sample(&mut rng, &mut batch);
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

    #[test]
    #[should_panic(expected = "state and action widths")]
    fn a_shard_of_another_state_width_is_refused() {
        // a world with a privileged tail (8 columns) feeding an agent built without it (5)
        let whole = Batch::new(4, 8, 2);
        whole.copy_rows_into(0, &mut Batch::new(2, 5, 2));
    }
}
