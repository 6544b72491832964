//! The policy: a validated weight file plus a fixed activation scratch.

use itd3_core::action::clamp_unit;
use itd3_core::geometry::RobotFrameVector;
use itd3_core::spec::MAX_LAYERS;
use itd3_core::weights::DenseLayer;
use itd3_core::{
    math, Arch, Encoding, History, LidarScan, ModelSpec, ObsSpec, Velocity, WeightFile,
};

use crate::kernels::{dense, relu, tanh};
use crate::Error;

/// Floats of scratch a model needs: its activations plus one observation (a learned memory's
/// state, which the scratch carries from one call to the next, among the activations).
pub const fn scratch_floats(model: &ModelSpec) -> usize {
    model.activation_floats() + model.obs_dim
}

/// Where the observation starts in the scratch: after the activations, but for a learned
/// memory's state, which follows it (the actor reads `[observation, state]`).
const fn obs_offset(model: &ModelSpec) -> usize {
    model.activation_floats().saturating_sub(model.recurrent)
}

/// One decision: the policy's normalised output and the velocity command it scales to.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Action {
    /// Normalised action in `[-1, 1]^2` (linear, angular): feed it back as the previous action.
    pub normalized: [f32; 2],
    /// The velocity command, inside the weight file's bounds.
    pub velocity: Velocity,
}

/// Where a learned memory's state sits in the scratch: right after the observation, which
/// the actor reads with it as one input (empty without a memory).
fn memory_range(model: &ModelSpec) -> core::ops::Range<usize> {
    let at = obs_offset(model) + model.obs_dim;
    at..at + model.recurrent
}

/// A policy that runs from a weight file in place, with `N` floats of scratch.
pub struct Policy<'a, const N: usize> {
    model: ModelSpec,
    obs_spec: ObsSpec,
    encoding: Encoding,
    layers: [Option<DenseLayer<'a>>; MAX_LAYERS],
    scratch: [f32; N],
}

impl<'a, const N: usize> Policy<'a, N> {
    /// Loads and validates any weight file whose model fits in `N` floats of scratch.
    pub fn new(bytes: &'a [u8]) -> Result<Self, Error> {
        Self::from_file(WeightFile::decode(bytes)?)
    }

    /// Loads a weight file, also requiring the model and observation specs the firmware was
    /// built for (a robot with another sensor setup is refused here).
    pub fn new_expecting(bytes: &'a [u8], model: &ModelSpec, obs: &ObsSpec) -> Result<Self, Error> {
        Self::from_file(WeightFile::decode_expecting(bytes, model, obs)?)
    }

    fn from_file(file: WeightFile<'a>) -> Result<Self, Error> {
        let model = file.header.model;
        let needed = scratch_floats(&model);
        if needed > N {
            return Err(Error::ScratchTooSmall {
                needed,
                available: N,
            });
        }
        let mut layers = [None; MAX_LAYERS];
        for (i, slot) in layers.iter_mut().enumerate() {
            *slot = file.layer(i);
        }
        Ok(Self {
            model,
            obs_spec: file.header.obs,
            encoding: file.header.encoding,
            layers,
            scratch: [0.0; N],
        })
    }

    /// The model's widths.
    pub fn model(&self) -> &ModelSpec {
        &self.model
    }

    /// How the file stores its weights (f32 or int8).
    pub fn encoding(&self) -> Encoding {
        self.encoding
    }

    /// The observation spec the model was trained with.
    pub fn obs_spec(&self) -> &ObsSpec {
        &self.obs_spec
    }

    /// Runs the network on an observation built by `itd3_core::ObsSpec::observe`. Missing
    /// features read as 0, extra ones are ignored, NaN reads as 0 and values are clamped to
    /// `[-1, 1]` (the range every feature has).
    pub fn act(&mut self, obs: &[f32]) -> Action {
        self.act_observing(obs, |_, _| {})
    }

    /// [`Self::act`], handing `observe(i, x)` the input `x` of layer `i` (weight-file order)
    /// just before the layer runs: the inputs the trainer's calibrated int8 export fits each
    /// layer's rounding to. [`Self::act`] is this with an observer that does nothing.
    pub fn act_observing(&mut self, obs: &[f32], mut observe: impl FnMut(usize, &[f32])) -> Action {
        let n = self.model.obs_dim;
        let at = obs_offset(&self.model);
        if let Some(dst) = self.scratch.get_mut(at..at + n) {
            dst.fill(0.0);
            for (d, &v) in dst.iter_mut().zip(obs) {
                *d = clamp_unit(v);
            }
        }
        self.run(&mut observe)
    }

    /// Builds the observation from raw sensors with the `itd3-core` pipeline (any beam count,
    /// any readings) and acts: all a firmware author needs to hand in. The caller keeps the
    /// [`History`] and records every action it sends into it (`History::record`, with the same
    /// goal), and resets it when a new goal begins.
    pub fn act_from_sensors(
        &mut self,
        scan: &LidarScan<'_>,
        goal_in_robot: RobotFrameVector,
        history: &History,
    ) -> Action {
        let n = self.model.obs_dim;
        let at = obs_offset(&self.model);
        let spec = self.obs_spec;
        let built = match self.scratch.get_mut(at..at + n) {
            Some(dst) => spec
                .observe_relative(scan, goal_in_robot, history, dst)
                .is_ok(),
            None => false,
        };
        if built {
            self.run(&mut |_, _| {})
        } else {
            Action::default()
        }
    }

    /// Forgets the episode so far: a learned memory's state back to zero, as a new goal (an
    /// episode) begins. A memoryless policy has nothing to forget.
    pub fn reset(&mut self) {
        if let Some(state) = self.scratch.get_mut(memory_range(&self.model)) {
            state.fill(0.0);
        }
    }

    /// Sets the learned memory's state, as a host that keeps it between calls does (the wire
    /// protocol's requests carry it). Returns `false` and changes nothing unless `state` has
    /// the memory's width (`ModelSpec::recurrent`; empty without a memory) and is finite.
    pub fn set_memory_state(&mut self, state: &[f32]) -> bool {
        let r = self.model.recurrent;
        match self.scratch.get_mut(memory_range(&self.model)) {
            Some(slot) if state.len() == r && state.iter().all(|v| v.is_finite()) => {
                slot.copy_from_slice(state);
                true
            }
            _ => false,
        }
    }

    /// The learned memory's state (empty without one).
    pub fn memory_state(&self) -> &[f32] {
        self.scratch.get(memory_range(&self.model)).unwrap_or(&[])
    }

    /// The network on the observation at the end of the scratch; the stop action if the
    /// output is not finite (or, unreachably after validation, the scratch does not fit).
    fn run(&mut self, observe: &mut impl FnMut(usize, &[f32])) -> Action {
        let normalized = self.forward(observe).unwrap_or([0.0; 2]);
        Action {
            normalized,
            velocity: self.obs_spec.bounds.scale(normalized),
        }
    }

    /// The layers in order; every slice is carved without a panicking operation.
    fn forward(&mut self, observe: &mut impl FnMut(usize, &[f32])) -> Option<[f32; 2]> {
        let Self {
            model,
            layers: l,
            scratch,
            ..
        } = self;
        let (h, d, m, r) = (model.hidden, model.latent, model.act_dim, model.recurrent);
        // scratch: the activations | a memory's gates (2 · 3r) | the observation (n) and a
        // memory's state (r), which the actor reads as one input
        let mut rest: &mut [f32] = scratch;
        let acts = carve(&mut rest, model.activation_floats().saturating_sub(7 * r))?;
        let (gx, gh) = (carve(&mut rest, 3 * r)?, carve(&mut rest, 3 * r)?);
        let input = carve(&mut rest, model.obs_dim + r)?;
        if r > 0 {
            // the memory's step over this observation: h ← GRU(h, o), its layers the last two
            let first = model.layer_count().saturating_sub(2);
            let (obs, state) = input.split_at_mut_checked(model.obs_dim)?;
            layer(l.get(first)?, first, obs, gx, observe);
            layer(l.get(first + 1)?, first + 1, state, gh, observe);
            math::gru_update(gx, gh, state);
        }
        let (input, obs) = (&*input, input.get(..model.obs_dim)?);
        let mut acts: &mut [f32] = acts;
        let out = match model.arch {
            Arch::Td3 => {
                // scratch: a (h) | b (h) | out (m)
                let (a, b) = (carve(&mut acts, h)?, carve(&mut acts, h)?);
                layer(&l[0], 0, input, a, observe);
                relu(a);
                layer(&l[1], 1, a, b, observe);
                relu(b);
                layer(&l[2], 2, b, acts, observe);
                acts
            }
            Arch::Itd3 => {
                // scratch: z (d) | cat (h + d) | a (h) | b (h) | out (m)
                let (z, cat) = (carve(&mut acts, d)?, carve(&mut acts, h + d)?);
                let (a, b) = (carve(&mut acts, h)?, carve(&mut acts, h)?);
                // encoder: z = AvgL1Norm(W3 relu(W2 relu(W1 s)))
                layer(&l[0], 0, obs, a, observe);
                relu(a);
                layer(&l[1], 1, a, b, observe);
                relu(b);
                layer(&l[2], 2, b, z, observe);
                math::avg_l1_norm(z);
                // actor: tanh(A3 relu(A2 relu(A1 [AvgL1Norm(A0 s), z])))
                let (head, tail) = cat.split_at_mut_checked(h)?;
                layer(&l[3], 3, input, head, observe);
                math::avg_l1_norm(head);
                for (t, &zv) in tail.iter_mut().zip(z.iter()) {
                    *t = zv;
                }
                layer(&l[4], 4, cat, a, observe);
                relu(a);
                layer(&l[5], 5, a, b, observe);
                relu(b);
                layer(&l[6], 6, b, acts, observe);
                acts
            }
        };
        let out = out.get_mut(..m)?;
        tanh(out);
        let mut normalized = [0.0f32; 2];
        for (n, &o) in normalized.iter_mut().zip(out.iter()) {
            *n = if o.is_finite() { clamp_unit(o) } else { 0.0 };
        }
        Some(normalized)
    }
}

/// Takes the next `n` floats off the front of `rest`; `None` if fewer are left.
#[inline(always)]
fn carve<'s>(rest: &mut &'s mut [f32], n: usize) -> Option<&'s mut [f32]> {
    let (head, tail) = core::mem::take(rest).split_at_mut_checked(n)?;
    *rest = tail;
    Some(head)
}

/// Layer `i` if present (always, after validation), its input shown to `observe` first.
#[inline(always)]
fn layer(
    l: &Option<DenseLayer<'_>>,
    i: usize,
    x: &[f32],
    y: &mut [f32],
    observe: &mut impl FnMut(usize, &[f32]),
) {
    if let Some(l) = l {
        observe(i, x);
        dense(l, x, y);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use itd3_core::weights::synthetic;
    use itd3_core::{Encoding, Preset};

    fn file(model: &ModelSpec, scale: f32) -> &'static [u8] {
        let bytes = synthetic(model, &ObsSpec::DEFAULT, Encoding::F32, 7, scale).unwrap();
        Box::leak(bytes.into_boxed_slice())
    }

    const MODEL: ModelSpec = ModelSpec::new(Arch::Itd3, Preset::Compact, 29);

    #[test]
    fn garbage_input_gives_a_finite_action_inside_the_bounds() {
        // weights large enough to saturate, inputs of every kind of bad
        let mut p = Policy::<'static, { scratch_floats(&MODEL) }>::new(file(&MODEL, 50.0)).unwrap();
        let bad = [
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            1e30,
            -1e30,
            -0.0,
            3.0,
        ];
        for k in 0..200 {
            let obs: Vec<f32> = (0..29).map(|i| bad[(i * 7 + k) % bad.len()]).collect();
            let a = p.act(&obs);
            for v in a.normalized {
                assert!(v.is_finite() && (-1.0..=1.0).contains(&v));
            }
            assert!(a.velocity.linear.abs() <= 1.0 && a.velocity.angular.abs() <= 1.0);
        }
        // short and long observations are padded or cut
        assert!(p.act(&[]).normalized.iter().all(|v| v.is_finite()));
        assert!(p.act(&[0.5; 100]).normalized.iter().all(|v| v.is_finite()));
    }

    const MEMORY: ModelSpec = ModelSpec {
        recurrent: 6,
        ..MODEL
    };

    #[test]
    fn the_observer_sees_every_layer_input_once_in_order() {
        let td3 = ModelSpec::new(Arch::Td3, Preset::Compact, 29);
        let td3_memory = ModelSpec {
            recurrent: 6,
            ..td3
        };
        for model in [MODEL, td3, MEMORY, td3_memory] {
            let mut p =
                Policy::<'static, { scratch_floats(&MEMORY) }>::new(file(&model, 1.0)).unwrap();
            let obs: Vec<f32> = (0..29).map(|i| (i as f32 * 0.37).sin()).collect();
            let mut seen = Vec::new();
            let a = p.act_observing(&obs, |i, x| seen.push((i, x.to_vec())));
            p.reset();
            assert_eq!(a, p.act(&obs));
            // a memory's two layers first (its step), then the rest in file order
            let count = model.layer_count();
            let order: Vec<usize> = seen.iter().map(|(i, _)| *i).collect();
            let want: Vec<usize> = if model.recurrent > 0 {
                (count - 2..count).chain(0..count - 2).collect()
            } else {
                (0..count).collect()
            };
            assert_eq!(order, want);
            for (i, x) in &seen {
                assert_eq!(x.len(), model.layer(*i).inp, "layer {i}");
            }
            // the first layer reads the observation (inside [-1, 1], so unclamped)
            assert_eq!(seen[0].1, obs);
        }
    }

    /// A learned memory's state carries from one call to the next, is what the cell's formula
    /// gives, reaches the actor, and goes back to zero on a reset.
    #[test]
    fn a_memory_carries_its_state_and_forgets_it_on_reset() {
        let bytes = file(&MEMORY, 1.0);
        let mut p = Policy::<'static, { scratch_floats(&MEMORY) }>::new(bytes).unwrap();
        let wf = WeightFile::decode(bytes).unwrap();
        let obs: Vec<f32> = (0..29).map(|i| (i as f32 * 0.61).cos()).collect();
        let dense_of = |i: usize, x: &[f32]| {
            let mut y = vec![0.0; MEMORY.layer(i).out];
            dense(&wf.layer(i).unwrap(), x, &mut y);
            y
        };
        let mut h = vec![0.0f32; 6];
        let mut actions = Vec::new();
        for _ in 0..5 {
            let (gx, gh) = (dense_of(7, &obs), dense_of(8, &h));
            math::gru_update(&gx, &gh, &mut h);
            actions.push(p.act(&obs));
        }
        let (first, later) = (actions[0], actions[4]);
        assert_eq!(p.memory_state(), &h[..], "the state after five steps");
        assert_ne!(first, later, "the actor reads the state");
        p.reset();
        assert!(p.memory_state().iter().all(|&v| v == 0.0));
        assert_eq!(p.act(&obs), first, "a reset starts the episode afresh");
        let plain = Policy::<'static, { scratch_floats(&MODEL) }>::new(file(&MODEL, 1.0)).unwrap();
        assert!(plain.memory_state().is_empty());
    }

    /// A state set from outside (a host that keeps it) acts as the state the policy reached
    /// itself; a state of another width or not finite is refused and changes nothing.
    #[test]
    fn a_memory_state_set_from_outside_resumes_the_episode() {
        let bytes = file(&MEMORY, 1.0);
        let mut p = Policy::<'static, { scratch_floats(&MEMORY) }>::new(bytes).unwrap();
        let obs: Vec<f32> = (0..29).map(|i| (i as f32 * 0.23).sin()).collect();
        for _ in 0..3 {
            p.act(&obs);
        }
        let kept = p.memory_state().to_vec();
        let next = p.act(&obs);
        let mut q = Policy::<'static, { scratch_floats(&MEMORY) }>::new(bytes).unwrap();
        assert!(q.set_memory_state(&kept));
        assert_eq!(q.act(&obs), next, "the same action, bit for bit");
        assert_eq!(q.memory_state(), p.memory_state());
        let before = q.memory_state().to_vec();
        assert!(!q.set_memory_state(&kept[..5]), "too narrow");
        assert!(!q.set_memory_state(&[0.0; 7]), "too wide");
        let mut nan = kept.clone();
        nan[2] = f32::NAN;
        assert!(!q.set_memory_state(&nan), "not finite");
        assert_eq!(
            q.memory_state(),
            &before[..],
            "a refused state changes nothing"
        );
        let mut plain =
            Policy::<'static, { scratch_floats(&MODEL) }>::new(file(&MODEL, 1.0)).unwrap();
        assert!(plain.set_memory_state(&[]), "no memory: the empty state");
        assert!(!plain.set_memory_state(&[0.0]));
    }

    #[test]
    fn raw_sensors_of_any_beam_count() {
        let mut p = Policy::<'static, { scratch_floats(&MODEL) }>::new(file(&MODEL, 1.0)).unwrap();
        let nan = [f32::NAN; 720];
        let scan = LidarScan {
            ranges: &nan,
            angle_min: 0.0,
            angle_increment: core::f32::consts::TAU / 720.0,
        };
        let a = p.act_from_sensors(
            &scan,
            RobotFrameVector::new(f32::NAN, 2.0),
            &History::with_prev_action([f32::INFINITY, 0.0]),
        );
        assert!(a.normalized.iter().all(|v| v.is_finite() && v.abs() <= 1.0));
        // the same observation through the pipeline by hand gives the same action
        let ranges: [f32; 360] = core::array::from_fn(|i| 0.5 + (i % 7) as f32);
        let scan = LidarScan {
            ranges: &ranges,
            angle_min: -1.0,
            angle_increment: core::f32::consts::TAU / 360.0,
        };
        let goal = RobotFrameVector::new(3.0, -1.0);
        let history = History::with_prev_action([0.2, -0.1]);
        let a = p.act_from_sensors(&scan, goal, &history);
        let mut obs = [0.0; 29];
        ObsSpec::DEFAULT
            .observe_relative(&scan, goal, &history, &mut obs)
            .unwrap();
        assert_eq!(a, p.act(&obs));
    }

    /// A policy with the observation's traces: from raw sensors and a history that records each
    /// action, the same actions as the pipeline's observation by hand.
    #[test]
    fn raw_sensors_with_the_traces_of_a_history() {
        let obs_spec = ObsSpec {
            memory: itd3_core::Memory::TRACES,
            ..ObsSpec::DEFAULT
        };
        const TRACED: ModelSpec = ModelSpec::new(Arch::Itd3, Preset::Compact, 32);
        assert_eq!(obs_spec.obs_dim(), TRACED.obs_dim);
        let bytes = synthetic(&TRACED, &obs_spec, Encoding::Int8, 3, 1.0).unwrap();
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        let mut p = Policy::<'static, { scratch_floats(&TRACED) }>::new(bytes).unwrap();
        assert_eq!(p.obs_spec(), &obs_spec);
        let ranges: [f32; 360] = core::array::from_fn(|i| 0.4 + (i % 11) as f32 * 0.3);
        let scan = LidarScan {
            ranges: &ranges,
            angle_min: 0.0,
            angle_increment: core::f32::consts::TAU / 360.0,
        };
        let mut history = History::NEW;
        let mut obs = [0.0; 32];
        for k in 0..20 {
            let goal = RobotFrameVector::new(4.0 - 0.1 * k as f32, 1.0);
            let a = p.act_from_sensors(&scan, goal, &history);
            obs_spec
                .observe_relative(&scan, goal, &history, &mut obs)
                .unwrap();
            assert_eq!(a, p.act(&obs));
            history.record(&obs_spec, goal, a.normalized);
        }
        assert!(obs[29..].iter().any(|&v| v != 0.0), "{obs:?}");
    }

    #[test]
    fn scratch_and_spec_checks() {
        let bytes = file(&MODEL, 1.0);
        assert!(matches!(
            Policy::<'static, 10>::new(bytes),
            Err(Error::ScratchTooSmall {
                needed: 543,
                available: 10
            })
        ));
        let other = ObsSpec {
            beams: 36,
            ..ObsSpec::DEFAULT
        };
        assert!(Policy::<'static, 2048>::new_expecting(bytes, &MODEL, &other).is_err());
        assert!(Policy::<'static, 2048>::new_expecting(bytes, &MODEL, &ObsSpec::DEFAULT).is_ok());
        assert!(Policy::<'static, 2048>::new(&bytes[..bytes.len() - 3]).is_err());
    }

    #[test]
    fn documented_memory_figures() {
        let n = ObsSpec::DEFAULT.obs_dim();
        let rows = [
            (
                Arch::Itd3,
                Preset::Paper,
                1_378_312,
                355_344,
                5_244,
                343_040,
            ),
            (Arch::Itd3, Preset::Compact, 295_688, 78_864, 2_172, 73_216),
            (Arch::Td3, Preset::Paper, 295_944, 77_584, 2_172, 73_472),
            (Arch::Td3, Preset::Compact, 82_440, 22_416, 1_148, 20_352),
        ];
        for (arch, preset, f32b, i8b, ram, macs) in rows {
            let m = ModelSpec::new(arch, preset, n);
            assert_eq!(
                (
                    m.f32_bytes(),
                    m.int8_bytes(),
                    4 * scratch_floats(&m),
                    m.inference_macs()
                ),
                (f32b, i8b, ram, macs)
            );
        }
        // with the observation's traces (32 features)
        let traced = ObsSpec {
            memory: itd3_core::Memory::TRACES,
            ..ObsSpec::DEFAULT
        };
        let m = ModelSpec::new(Arch::Itd3, Preset::Compact, traced.obs_dim());
        assert_eq!(
            (m.f32_bytes(), m.int8_bytes(), 4 * scratch_floats(&m)),
            (298_760, 79_632, 2_184)
        );
        assert_eq!(core::mem::size_of::<History>(), 24);
        // with a learned memory of 32 features
        let m = ModelSpec {
            recurrent: 32,
            ..ModelSpec::new(Arch::Itd3, Preset::Compact, n)
        };
        assert_eq!(
            (
                m.f32_bytes(),
                m.int8_bytes(),
                4 * scratch_floats(&m),
                m.inference_macs()
            ),
            (336_264, 90_352, 3_068, 83_168)
        );
    }
}
