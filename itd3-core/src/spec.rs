//! Model widths and everything derived from them.
//!
//! All sizes are `const fn`, so firmware can write
//! `const SPEC: ModelSpec = ModelSpec::new(Arch::Itd3, Preset::Compact, ObsSpec::DEFAULT.obs_dim());`
//! and size its activation buffer with `SPEC.activation_floats()` at compile time.

use serde::{Deserialize, Serialize};

/// Which network family a model is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Arch {
    /// Plain TD3 (Fujimoto et al. 2018): actor `s → h → h → m`.
    Td3,
    /// Improved TD3: encoder `s → h → h → d` with AvgL1Norm, actor
    /// `[AvgL1Norm(s → h), z_s] → h → h → m` (docs/design.md §4).
    Itd3,
}

/// Named width presets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Preset {
    /// The paper's widths: hidden 256, latent 256.
    Paper,
    /// For small controllers: hidden 128, latent 64.
    Compact,
}

impl Preset {
    /// Hidden width of every hidden layer.
    pub const fn hidden(self) -> usize {
        match self {
            Preset::Paper => 256,
            Preset::Compact => 128,
        }
    }

    /// Latent width `d` of the encoder output.
    pub const fn latent(self) -> usize {
        match self {
            Preset::Paper => 256,
            Preset::Compact => 64,
        }
    }

    /// The preset's lower-case name (`paper`, `compact`).
    pub const fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::Compact => "compact",
        }
    }
}

/// The shape of one dense layer: weights `(out, inp)` row-major, bias `(out)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LayerShape {
    /// Output features (rows of the weight matrix).
    pub out: usize,
    /// Input features (columns of the weight matrix).
    pub inp: usize,
}

impl LayerShape {
    /// Weights plus biases.
    pub const fn params(&self) -> usize {
        self.out * self.inp + self.out
    }

    /// Bytes in the int8 encoding: int8 weights, one f32 scale per row, f32 biases.
    pub const fn int8_bytes(&self) -> usize {
        self.out * self.inp + 8 * self.out
    }
}

/// The largest number of dense layers an inference model has (ITD3: 3 encoder + 4 actor, and
/// the two of a learned memory).
pub const MAX_LAYERS: usize = 9;

/// Widths of a model: observation, action, hidden and latent dimensions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModelSpec {
    /// Network family.
    pub arch: Arch,
    /// Observation dimension `n` (see [`crate::ObsSpec::obs_dim`]).
    pub obs_dim: usize,
    /// Action dimension `m` (2: linear and angular).
    pub act_dim: usize,
    /// Hidden width `h` of every hidden layer.
    pub hidden: usize,
    /// Latent width `d` (ITD3 only; ignored by TD3).
    pub latent: usize,
    /// State features `H` of a learned memory: a GRU cell over the observations, whose state
    /// the actor reads after the observation (docs/design.md §3); 0: none. Files whose
    /// model has one are format 4 ([`crate::weights::FORMAT_VERSION`]).
    pub recurrent: usize,
}

/// Upper bound on any width a weight file may declare (keeps size arithmetic far from overflow).
pub const MAX_WIDTH: usize = 4096;

const ITD3_LAYER_NAMES: [&str; 7] = [
    "encoder.l1",
    "encoder.l2",
    "encoder.l3",
    "actor.l0",
    "actor.l1",
    "actor.l2",
    "actor.l3",
];
const TD3_LAYER_NAMES: [&str; 3] = ["actor.l1", "actor.l2", "actor.l3"];
const MEMORY_LAYER_NAMES: [&str; 2] = ["memory.input", "memory.recurrent"];

impl ModelSpec {
    /// A model of the given family and preset for an `obs_dim`-wide observation and 2 actions.
    pub const fn new(arch: Arch, preset: Preset, obs_dim: usize) -> Self {
        Self {
            arch,
            obs_dim,
            act_dim: 2,
            hidden: preset.hidden(),
            latent: preset.latent(),
            recurrent: 0,
        }
    }

    /// True if every width is in `1..=MAX_WIDTH` and there are two actions.
    pub const fn is_valid(&self) -> bool {
        self.obs_dim >= 1
            && self.obs_dim <= MAX_WIDTH
            && self.act_dim == 2
            && self.hidden >= 1
            && self.hidden <= MAX_WIDTH
            && self.latent >= 1
            && self.latent <= MAX_WIDTH
            && self.recurrent <= MAX_WIDTH
    }

    /// Number of dense layers in the inference model (encoder + actor, then a learned
    /// memory's input and recurrent layers).
    pub const fn layer_count(&self) -> usize {
        let memory = if self.recurrent > 0 { 2 } else { 0 };
        self.feedforward_layers() + memory
    }

    /// The encoder's and actor's layers: those before a memory's.
    const fn feedforward_layers(&self) -> usize {
        match self.arch {
            Arch::Td3 => 3,
            Arch::Itd3 => 7,
        }
    }

    /// Width of the actor's input state: the observation and the memory's state.
    pub const fn actor_inputs(&self) -> usize {
        self.obs_dim + self.recurrent
    }

    /// Shape of inference layer `i` (in [`Self::layer_name`] order); `(0, 0)` past the end.
    pub const fn layer(&self, i: usize) -> LayerShape {
        let (n, m, h, d) = (self.obs_dim, self.act_dim, self.hidden, self.latent);
        let (s, r) = (self.actor_inputs(), self.recurrent);
        let first_memory = self.feedforward_layers();
        let (out, inp) = match (self.arch, i) {
            _ if r > 0 && i == first_memory => (3 * r, n), // memory.input: gates z, r, n
            _ if r > 0 && i == first_memory + 1 => (3 * r, r), // memory.recurrent
            (Arch::Td3, 0) => (h, s),
            (Arch::Td3, 1) => (h, h),
            (Arch::Td3, 2) => (m, h),
            (Arch::Itd3, 0) => (h, n),     // encoder.l1
            (Arch::Itd3, 1) => (h, h),     // encoder.l2 (W2, shared with the predictor)
            (Arch::Itd3, 2) => (d, h),     // encoder.l3
            (Arch::Itd3, 3) => (h, s),     // actor.l0 on [s, memory], then AvgL1Norm
            (Arch::Itd3, 4) => (h, h + d), // actor.l1 on [AvgL1Norm(l0(s)), z_s]
            (Arch::Itd3, 5) => (h, h),     // actor.l2
            (Arch::Itd3, 6) => (m, h),     // actor.l3, then tanh
            _ => (0, 0),
        };
        LayerShape { out, inp }
    }

    /// Name of inference layer `i` (`encoder.l1`, …, `actor.l3`, `memory.input`,
    /// `memory.recurrent`); `""` past the end.
    pub const fn layer_name(&self, i: usize) -> &'static str {
        let first_memory = self.feedforward_layers();
        if self.recurrent > 0 && i >= first_memory && i < first_memory + 2 {
            return MEMORY_LAYER_NAMES[i - first_memory];
        }
        match self.arch {
            Arch::Td3 if i < TD3_LAYER_NAMES.len() => TD3_LAYER_NAMES[i],
            Arch::Itd3 if i < ITD3_LAYER_NAMES.len() => ITD3_LAYER_NAMES[i],
            _ => "",
        }
    }

    /// Parameters of the inference model (encoder + actor), i.e. of a weight file.
    pub const fn inference_params(&self) -> usize {
        let mut sum = 0;
        let mut i = 0;
        while i < self.layer_count() {
            sum += self.layer(i).params();
            i += 1;
        }
        sum
    }

    /// Tensor bytes of the inference model stored as f32.
    pub const fn f32_bytes(&self) -> usize {
        4 * self.inference_params()
    }

    /// Tensor bytes of the inference model stored as int8 with per-row f32 scales.
    pub const fn int8_bytes(&self) -> usize {
        let mut sum = 0;
        let mut i = 0;
        while i < self.layer_count() {
            sum += self.layer(i).int8_bytes();
            i += 1;
        }
        sum
    }

    /// Multiply-accumulates of one inference (`act`) call.
    pub const fn inference_macs(&self) -> usize {
        let mut sum = 0;
        let mut i = 0;
        while i < self.layer_count() {
            let l = self.layer(i);
            sum += l.out * l.inp;
            i += 1;
        }
        sum
    }

    /// f32 activations one inference needs besides the observation.
    ///
    /// ITD3: `z` (d), the actor's concatenation (h + d), two ping-pong hidden buffers (2h) and
    /// the action (m). TD3: two hidden buffers and the action. A memory adds its state after
    /// the observation (H) and both products of its gates (2 · 3H).
    pub const fn activation_floats(&self) -> usize {
        let (m, h, d, r) = (self.act_dim, self.hidden, self.latent, self.recurrent);
        let memory = r + 6 * r;
        memory
            + match self.arch {
                Arch::Td3 => 2 * h + m,
                Arch::Itd3 => d + (h + d) + 2 * h + m,
            }
    }

    /// Bytes of [`Self::activation_floats`].
    pub const fn activation_bytes(&self) -> usize {
        4 * self.activation_floats()
    }

    /// Parameters of a learned memory's cell alone (0 without one).
    pub const fn memory_params(&self) -> usize {
        if self.recurrent == 0 {
            return 0;
        }
        let first = self.feedforward_layers();
        self.layer(first).params() + self.layer(first + 1).params()
    }

    /// Parameters of the encoder alone (0 for TD3).
    pub const fn encoder_params(&self) -> usize {
        match self.arch {
            Arch::Td3 => 0,
            Arch::Itd3 => self.layer(0).params() + self.layer(1).params() + self.layer(2).params(),
        }
    }

    /// Parameters of the actor alone.
    pub const fn actor_params(&self) -> usize {
        self.inference_params() - self.encoder_params() - self.memory_params()
    }

    /// Parameters the predictor owns (W4, W5 and biases; W2 is the encoder's).
    pub const fn predictor_params(&self) -> usize {
        let (m, h, d) = (self.act_dim, self.hidden, self.latent);
        match self.arch {
            Arch::Td3 => 0,
            Arch::Itd3 => (h * (d + m) + h) + (d * h + d),
        }
    }

    /// Parameters of one critic.
    pub const fn critic_params(&self) -> usize {
        let (n, m, h, d) = (self.actor_inputs(), self.act_dim, self.hidden, self.latent);
        let first = h * (n + m) + h;
        let last = h + 1;
        match self.arch {
            Arch::Td3 => first + (h * h + h) + last,
            Arch::Itd3 => first + (h * (h + 2 * d) + h) + (h * h + h) + last,
        }
    }

    /// Trainable parameters of the whole learner (encoder, predictor, actor, two critics,
    /// memory), target copies excluded.
    pub const fn training_params(&self) -> usize {
        self.encoder_params()
            + self.predictor_params()
            + self.actor_params()
            + 2 * self.critic_params()
            + self.memory_params()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const N: usize = 29;

    #[test]
    fn paper_itd3_counts_by_hand() {
        let s = ModelSpec::new(Arch::Itd3, Preset::Paper, N);
        // encoder: 256·29+256, 256·256+256, 256·256+256
        assert_eq!(s.encoder_params(), 7_680 + 65_792 + 65_792);
        // actor: 256·29+256, 256·512+256, 256·256+256, 2·256+2
        assert_eq!(s.actor_params(), 7_680 + 131_328 + 65_792 + 514);
        assert_eq!(s.inference_params(), 344_578);
        assert_eq!(s.f32_bytes(), 4 * 344_578);
        assert_eq!(s.activation_floats(), 256 + 512 + 512 + 2);
        // the peer figure in the runtime issue (342,018) is this model at n = 24
        assert_eq!(
            ModelSpec::new(Arch::Itd3, Preset::Paper, 24).inference_params(),
            342_018
        );
    }

    #[test]
    fn td3_counts_by_hand() {
        let s = ModelSpec::new(Arch::Td3, Preset::Paper, N);
        assert_eq!(s.inference_params(), 7_680 + 65_792 + 514);
        assert_eq!(s.critic_params(), 256 * 31 + 256 + 65_792 + 257);
        assert_eq!(s.encoder_params(), 0);
        assert_eq!(s.predictor_params(), 0);
        assert_eq!(s.layer(3), LayerShape { out: 0, inp: 0 });
        assert_eq!(s.layer_name(3), "");
    }

    #[test]
    fn int8_bytes_and_macs() {
        let s = ModelSpec::new(Arch::Itd3, Preset::Compact, N);
        let mut bytes = 0;
        let mut macs = 0;
        for i in 0..s.layer_count() {
            let l = s.layer(i);
            bytes += l.out * l.inp + 4 * l.out + 4 * l.out;
            macs += l.out * l.inp;
        }
        assert_eq!(s.int8_bytes(), bytes);
        assert_eq!(s.inference_macs(), macs);
        // biases: five hidden layers of 128, the latent's 64, the action's 2
        assert_eq!(s.inference_params(), macs + (128 * 5 + 64 + 2));
    }

    #[test]
    fn sizes_are_const() {
        const S: ModelSpec = ModelSpec::new(Arch::Itd3, Preset::Compact, N);
        const BUF: [f32; S.activation_floats()] = [0.0; S.activation_floats()];
        // z, [h, z], two hidden buffers, the action
        assert_eq!(BUF.len(), 64 + 192 + 2 * 128 + 2);
    }

    #[test]
    fn a_memory_adds_its_two_layers_and_widens_the_actor_by_hand() {
        let plain = ModelSpec::new(Arch::Itd3, Preset::Compact, N);
        let s = ModelSpec {
            recurrent: 32,
            ..plain
        };
        assert_eq!(s.layer_count(), 9);
        assert_eq!(
            (s.layer_name(7), s.layer_name(8)),
            ("memory.input", "memory.recurrent")
        );
        assert_eq!(s.layer(7), LayerShape { out: 96, inp: N });
        assert_eq!(s.layer(8), LayerShape { out: 96, inp: 32 });
        assert_eq!(
            s.layer(3),
            LayerShape {
                out: 128,
                inp: N + 32
            }
        );
        assert_eq!(
            s.layer(0),
            plain.layer(0),
            "the encoder reads the observation alone"
        );
        assert_eq!(s.memory_params(), (96 * N + 96) + (96 * 32 + 96));
        assert_eq!(s.actor_params(), plain.actor_params() + 128 * 32);
        assert_eq!(
            s.activation_floats(),
            plain.activation_floats() + 32 + 6 * 32
        );
        let td3 = ModelSpec {
            recurrent: 8,
            ..ModelSpec::new(Arch::Td3, Preset::Compact, N)
        };
        assert_eq!(
            td3.layer(0),
            LayerShape {
                out: 128,
                inp: N + 8
            }
        );
        assert_eq!((td3.layer_name(3), td3.layer(4).inp), ("memory.input", 8));
        assert_eq!(td3.layer_name(5), "");
    }

    #[test]
    fn validity() {
        assert!(ModelSpec::new(Arch::Itd3, Preset::Paper, N).is_valid());
        let mut s = ModelSpec::new(Arch::Td3, Preset::Compact, N);
        s.hidden = 0;
        assert!(!s.is_valid());
        s.hidden = MAX_WIDTH + 1;
        assert!(!s.is_valid());
        s.hidden = 64;
        s.act_dim = 3;
        assert!(!s.is_valid());
    }
}
