//! Cross-crate tests live in `tests/tests/`; this library holds what they share: the golden
//! parity vectors format.
//!
//! A `.golden` file sits next to each weight file in `weights/`: little-endian
//! `b"GOLD"`, `u32` count, `u32` observation width, `u32` action width, then per vector the
//! observation and the action the runtime computed for it. The firmware example reads the same
//! format on the target.

/// Observations and the actions expected for them.
#[derive(Clone, Debug, PartialEq)]
pub struct Golden {
    /// Observation width.
    pub obs_dim: usize,
    /// `(observation, action)` pairs.
    pub vectors: Vec<(Vec<f32>, [f32; 2])>,
}

impl Golden {
    /// Encodes the vectors.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = b"GOLD".to_vec();
        for v in [self.vectors.len(), self.obs_dim, 2] {
            out.extend_from_slice(&(v as u32).to_le_bytes());
        }
        for (o, a) in &self.vectors {
            for x in o.iter().chain(a) {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
        out
    }

    /// Decodes vectors, `None` if the bytes are not a golden file.
    pub fn from_bytes(b: &[u8]) -> Option<Self> {
        let word = |i: usize| {
            Some(u32::from_le_bytes(b.get(4 + 4 * i..8 + 4 * i)?.try_into().ok()?) as usize)
        };
        if b.get(..4)? != b"GOLD" || word(2)? != 2 {
            return None;
        }
        let (count, n) = (word(0)?, word(1)?);
        let floats: Vec<f32> = b
            .get(16..)?
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        if floats.len() != count * (n + 2) {
            return None;
        }
        let vectors = floats
            .chunks_exact(n + 2)
            .map(|c| (c[..n].to_vec(), [c[n], c[n + 1]]))
            .collect();
        Some(Self {
            obs_dim: n,
            vectors,
        })
    }
}
