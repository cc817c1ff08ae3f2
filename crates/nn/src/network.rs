//! A network: a shared ReLU trunk and one or more heads, all params in one flat vector.
//!
//! ```text
//! input (n_inputs, batch) ─ trunk: [Linear → ReLU] × len(trunk) ─┬─ head 0: [Linear → ReLU] × len(hidden) → Linear → aggregation
//!                                                                 └─ head 1: ...
//! ```
//!
//! This one shape covers every network the algorithms use: a Q network (trunk 24-24, Q head), a
//! dueling Q network (dueling head), an actor-critic with a shared trunk (policy head + value head),
//! and two separate networks (empty trunk, each head with its own hidden layers).
//!
//! **Params layout**: layers in order (trunk, then each head's layers); each layer stores its
//! weights `W: (n_out, n_in)` column-major, then its biases `b: (n_out)`. Gradients use the same
//! layout, so params and gradients each travel as one `[f32]`.
//!
//! **Heads**: `Q` outputs `n_actions` values; `DuelingQ` computes `[V, A_0..A_{n-1}]` and outputs
//! `Q_a = V + A_a - mean_a(A)` per state; `Policy` outputs `n_actions` logits (see [`crate::loss`]
//! for the log-softmax); `Value` outputs one value.
//!
//! **Input map**: a spec may carry an [`InputNorm`], a fixed affine map of each input component
//! applied before the first layer and never trained (an observation's components scaled to
//! comparable ranges); [`Network::fold_input_norm`] gives the same function without it, the map
//! folded into the layers that read the input (what exported models carry).
//!
//! Forward and backward allocate nothing: every buffer lives in a [`Workspace`] made once for a
//! largest batch size.

use std::ops::Range;

use nalgebra::{DMatrixView, DMatrixViewMut};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use crate::kernels;

/// How a layer's weights are drawn; biases always start at zero (as in Keras).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Init {
    /// Keras `he_uniform`: U(±sqrt(6 / fan_in)).
    HeUniform,
    /// Keras `glorot_uniform`: U(±sqrt(6 / (fan_in + fan_out))).
    GlorotUniform,
}

impl Init {
    /// The half-width of the uniform distribution for a layer of this shape.
    pub fn limit(self, fan_in: usize, fan_out: usize) -> f32 {
        match self {
            Init::HeUniform => (6.0 / fan_in as f32).sqrt(),
            Init::GlorotUniform => (6.0 / (fan_in + fan_out) as f32).sqrt(),
        }
    }
}

/// What a head computes from its last layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
// Externally tagged (serde's default), so that non-self-describing formats (bincode) can read it.
#[serde(rename_all = "snake_case")]
pub enum HeadKind {
    /// One Q value per action.
    Q {
        /// Number of actions.
        n_actions: usize,
    },
    /// Dueling Q values: `V + A_a - mean_a(A)`, per state.
    DuelingQ {
        /// Number of actions.
        n_actions: usize,
    },
    /// Logits of a softmax policy.
    Policy {
        /// Number of actions.
        n_actions: usize,
    },
    /// A state value.
    Value,
    /// A diagonal Gaussian policy over `dim` continuous action components: per sample the means,
    /// then the log standard deviations (`2·dim` outputs). (Last, so that the variants before
    /// it keep their encoding in snapshots and checkpoints.)
    Gaussian {
        /// Action components.
        dim: usize,
        /// Where the log standard deviations come from.
        std: GaussianStd,
    },
    /// A deterministic policy over `dim` continuous action components: each one's value before
    /// its `tanh` (TD3's actor).
    Deterministic {
        /// Action components.
        dim: usize,
    },
}

/// Where a Gaussian head's log standard deviations come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GaussianStd {
    /// Parameters of their own, one per component, the same in every state (PPO's and A2C's
    /// usual choice; they start at 0, a standard deviation of 1). The head's last layer outputs
    /// the means only.
    Free,
    /// The head's last layer outputs them beside the means, so they depend on the state (SAC's).
    FromState,
}

impl HeadKind {
    /// Width of the head's output (after aggregation).
    pub fn output_len(self) -> usize {
        match self {
            HeadKind::Q { n_actions }
            | HeadKind::DuelingQ { n_actions }
            | HeadKind::Policy { n_actions } => n_actions,
            HeadKind::Value => 1,
            HeadKind::Gaussian { dim, .. } => dim.saturating_mul(2),
            HeadKind::Deterministic { dim } => dim,
        }
    }

    /// Width of the head's last linear layer (before aggregation).
    fn raw_len(self) -> usize {
        match self {
            HeadKind::DuelingQ { n_actions } => n_actions.saturating_add(1),
            HeadKind::Gaussian {
                dim,
                std: GaussianStd::Free,
            } => dim,
            other => other.output_len(),
        }
    }

    /// Params of the head's own beside its layers: a free Gaussian's log standard deviations.
    fn free_len(self) -> usize {
        match self {
            HeadKind::Gaussian {
                dim,
                std: GaussianStd::Free,
            } => dim,
            _ => 0,
        }
    }
}

/// One head: its own hidden ReLU layers, then a linear output layer.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeadSpec {
    /// What the head outputs.
    pub kind: HeadKind,
    /// Widths of the head's own hidden layers (may be empty).
    pub hidden: Vec<usize>,
    /// Initialiser of the head's layers.
    pub init: Init,
}

/// The shape of a network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetSpec {
    /// Length of an input (4 for cart-pole).
    pub n_inputs: usize,
    /// Widths of the shared hidden ReLU layers (may be empty).
    pub trunk: Vec<usize>,
    /// Initialiser of the trunk's layers.
    pub trunk_init: Init,
    /// The heads, at least one.
    pub heads: Vec<HeadSpec>,
    /// A fixed map of the input before the first layer (none: the input as it is).
    #[serde(default)]
    pub input_norm: Option<InputNorm>,
}

/// A fixed affine map of a network's input, `x'_i = (x_i − center_i) · scale_i`, applied before
/// the first layer and not trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputNorm {
    /// Subtracted from each component.
    pub center: Vec<f32>,
    /// Then multiplied into it.
    pub scale: Vec<f32>,
}

impl InputNorm {
    /// Maps each component bounded by `(low, high)` onto `[−1, 1]`; a component with an infinite
    /// bound (or none at all: `bounds` shorter than the input) is left as it is, and so is one
    /// whose range is too wide or too narrow for its scale to be a normal float32 (Gymnasium
    /// writes float32's largest value for "unbounded": a scale of 3e-39 would erase the
    /// component). `None` when no component is mapped.
    pub fn from_bounds(n_inputs: usize, bounds: &[(f32, f32)]) -> Option<Self> {
        let mut center = vec![0.0; n_inputs];
        let mut scale = vec![1.0; n_inputs];
        let mut any = false;
        for (i, &(low, high)) in bounds.iter().take(n_inputs).enumerate() {
            if !(low.is_finite() && high.is_finite() && high > low) {
                continue;
            }
            // In float64, so the midpoint and half-width are the correctly rounded ones.
            let (low, high) = (f64::from(low), f64::from(high));
            let (c, s) = (((low + high) / 2.0) as f32, (2.0 / (high - low)) as f32);
            if c.is_finite() && s.is_normal() {
                center[i] = c;
                scale[i] = s;
                any = true;
            }
        }
        any.then_some(Self { center, scale })
    }

    // Out of line, so a forward pass without a map compiles as it did before there were maps
    // (inlined, this made `fulcrum bench nn`'s batched inference 3-10 % slower).
    #[inline(never)]
    fn apply(&self, input: &[f32], mapped: &mut [f32]) {
        let n_in = self.center.len();
        for (dst, src) in mapped.chunks_exact_mut(n_in).zip(input.chunks_exact(n_in)) {
            for i in 0..n_in {
                dst[i] = (src[i] - self.center[i]) * self.scale[i];
            }
        }
    }

    fn check(&self, n_inputs: usize) -> Result<(), SpecError> {
        if self.center.len() != n_inputs || self.scale.len() != n_inputs {
            return Err(SpecError::InputNorm(format!(
                "{} centres and {} scales for {n_inputs} inputs",
                self.center.len(),
                self.scale.len()
            )));
        }
        let finite = self.center.iter().all(|c| c.is_finite());
        let scales = self.scale.iter().all(|s| s.is_finite() && *s != 0.0);
        if !finite || !scales {
            return Err(SpecError::InputNorm(
                "every centre must be finite and every scale finite and non-zero".to_owned(),
            ));
        }
        Ok(())
    }
}

/// Why a [`NetSpec`] cannot be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SpecError {
    /// The input has no components.
    #[error("a network needs at least one input")]
    NoInputs,
    /// No head was given.
    #[error("a network needs at least one head")]
    NoHeads,
    /// A layer of width 0.
    #[error("{0} has a layer of width 0")]
    EmptyLayer(String),
    /// A Q, dueling or policy head over zero actions.
    #[error("head {0} has no actions")]
    NoActions(usize),
    /// More params than [`MAX_PARAMS`] (or more than a `usize` counts).
    #[error("the network would have more than {MAX_PARAMS} params")]
    TooLarge,
    /// An input map that does not fit the input.
    #[error("the input map: {0}")]
    InputNorm(String),
}

/// The most params a network may have (1 GiB of `f32`): far beyond any CartPole network, and a
/// spec read from a file cannot make the layout overflow or allocate without bound.
pub const MAX_PARAMS: usize = 1 << 28;

/// Where one linear layer lives in the flat params.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinearLayout {
    /// Offset of `W` (column-major, `n_out × n_in`).
    pub weights_offset: usize,
    /// Offset of `b` (`n_out`), right after `W`.
    pub biases_offset: usize,
    /// Input width.
    pub n_in: usize,
    /// Output width.
    pub n_out: usize,
    /// Initialiser.
    pub init: Init,
    /// Followed by a ReLU (every layer but a head's last).
    pub relu: bool,
}

impl LinearLayout {
    /// Range of this layer's params (weights then biases).
    pub fn range(&self) -> Range<usize> {
        self.weights_offset..self.biases_offset + self.n_out
    }

    fn weights<'a>(&self, params: &'a [f32]) -> DMatrixView<'a, f32> {
        DMatrixView::from_slice(
            &params[self.weights_offset..self.biases_offset],
            self.n_out,
            self.n_in,
        )
    }

    fn biases<'a>(&self, params: &'a [f32]) -> &'a [f32] {
        &params[self.biases_offset..self.biases_offset + self.n_out]
    }
}

#[derive(Debug, Clone)]
struct HeadLayout {
    kind: HeadKind,
    layers: Vec<LinearLayout>,
    /// Params of the head's own after its last layer (a free Gaussian's log standard
    /// deviations; empty otherwise).
    free: Range<usize>,
}

/// A built network: its spec and where every layer lives in the flat params.
#[derive(Debug, Clone)]
pub struct Network {
    spec: NetSpec,
    trunk: Vec<LinearLayout>,
    heads: Vec<HeadLayout>,
    n_params: usize,
}

impl Network {
    /// Lays out the params of `spec`.
    pub fn new(spec: NetSpec) -> Result<Self, SpecError> {
        if spec.n_inputs == 0 {
            return Err(SpecError::NoInputs);
        }
        if spec.heads.is_empty() {
            return Err(SpecError::NoHeads);
        }
        if spec.trunk.contains(&0) {
            return Err(SpecError::EmptyLayer("the trunk".to_owned()));
        }
        if let Some(norm) = &spec.input_norm {
            norm.check(spec.n_inputs)?;
        }
        let mut offset = 0usize;
        let push = |offset: &mut usize, n_in: usize, n_out: usize, init: Init, relu: bool| {
            let weights = n_in.checked_mul(n_out).ok_or(SpecError::TooLarge)?;
            let biases_offset = offset.checked_add(weights).ok_or(SpecError::TooLarge)?;
            let end = biases_offset
                .checked_add(n_out)
                .filter(|&end| end <= MAX_PARAMS)
                .ok_or(SpecError::TooLarge)?;
            let layer = LinearLayout {
                weights_offset: *offset,
                biases_offset,
                n_in,
                n_out,
                init,
                relu,
            };
            *offset = end;
            Ok(layer)
        };
        let mut width = spec.n_inputs;
        let mut trunk = Vec::with_capacity(spec.trunk.len());
        for &n_out in &spec.trunk {
            trunk.push(push(&mut offset, width, n_out, spec.trunk_init, true)?);
            width = n_out;
        }
        let trunk_width = width;
        let mut heads = Vec::with_capacity(spec.heads.len());
        for (idx, head) in spec.heads.iter().enumerate() {
            if head.hidden.contains(&0) {
                return Err(SpecError::EmptyLayer(format!("head {idx}")));
            }
            if head.kind.output_len() == 0 {
                return Err(SpecError::NoActions(idx));
            }
            let mut width = trunk_width;
            let mut layers = Vec::with_capacity(head.hidden.len() + 1);
            for &n_out in &head.hidden {
                layers.push(push(&mut offset, width, n_out, head.init, true)?);
                width = n_out;
            }
            layers.push(push(
                &mut offset,
                width,
                head.kind.raw_len(),
                head.init,
                false,
            )?);
            let free_start = offset;
            offset = offset
                .checked_add(head.kind.free_len())
                .filter(|&end| end <= MAX_PARAMS)
                .ok_or(SpecError::TooLarge)?;
            heads.push(HeadLayout {
                kind: head.kind,
                layers,
                free: free_start..offset,
            });
        }
        Ok(Self {
            n_params: offset,
            spec,
            trunk,
            heads,
        })
    }

    /// The spec this network was built from.
    pub fn spec(&self) -> &NetSpec {
        &self.spec
    }

    /// Length of the flat params vector.
    pub fn n_params(&self) -> usize {
        self.n_params
    }

    /// Number of heads.
    pub fn n_heads(&self) -> usize {
        self.heads.len()
    }

    /// The kind of head `head`.
    pub fn head_kind(&self, head: usize) -> HeadKind {
        self.heads[head].kind
    }

    /// Every linear layer in params order (trunk first, then each head).
    pub fn layers(&self) -> impl Iterator<Item = &LinearLayout> {
        self.trunk
            .iter()
            .chain(self.heads.iter().flat_map(|h| h.layers.iter()))
    }

    /// The trunk's linear layers, input first.
    pub fn trunk_layers(&self) -> &[LinearLayout] {
        &self.trunk
    }

    /// Head `head`'s linear layers (its hidden ones, then its output layer).
    pub fn head_layers(&self, head: usize) -> &[LinearLayout] {
        &self.heads[head].layers
    }

    /// The params that only head `head` uses (its hidden and output layers, and its free
    /// params).
    pub fn head_params(&self, head: usize) -> Range<usize> {
        let head = &self.heads[head];
        head.layers[0].weights_offset..head.free.end
    }

    /// Head `head`'s params beside its layers: a free Gaussian's log standard deviations, one
    /// per action component (empty for every other head).
    pub fn head_free_params(&self, head: usize) -> Range<usize> {
        self.heads[head].free.clone()
    }

    /// The params of the shared trunk (empty when there is no trunk).
    pub fn trunk_params(&self) -> Range<usize> {
        match (self.trunk.first(), self.trunk.last()) {
            (Some(first), Some(last)) => first.weights_offset..last.range().end,
            _ => 0..0,
        }
    }

    /// A stable 64-bit hash of the layout (inputs, widths, head kinds, the input map's values; not
    /// the initialisers), so that two processes can check they agree on what a params vector
    /// means.
    pub fn layout_hash(&self) -> u64 {
        let mut words: Vec<u64> = vec![self.spec.n_inputs as u64, self.trunk.len() as u64];
        words.extend(self.spec.trunk.iter().map(|&w| w as u64));
        for head in &self.spec.heads {
            let (tag, n) = match head.kind {
                HeadKind::Q { n_actions } => (1, n_actions),
                HeadKind::DuelingQ { n_actions } => (2, n_actions),
                HeadKind::Policy { n_actions } => (3, n_actions),
                HeadKind::Value => (4, 1),
                HeadKind::Gaussian {
                    dim,
                    std: GaussianStd::Free,
                } => (6, dim),
                HeadKind::Gaussian {
                    dim,
                    std: GaussianStd::FromState,
                } => (7, dim),
                HeadKind::Deterministic { dim } => (8, dim),
            };
            words.extend([tag, n as u64, head.hidden.len() as u64]);
            words.extend(head.hidden.iter().map(|&w| w as u64));
        }
        // A map's values, when there is one (so a network without one hashes as it always did):
        // params trained behind one map mean something else behind another.
        if let Some(norm) = &self.spec.input_norm {
            words.push(5);
            words.extend(
                norm.center
                    .iter()
                    .chain(&norm.scale)
                    .map(|v| u64::from(v.to_bits())),
            );
        }
        fnv1a(&words)
    }

    /// The same function without an input map: this network's spec without it, and `params`
    /// with the map folded into every layer that reads the input (the trunk's first, or each
    /// head's first when there is no trunk): `W'_{oi} = W_{oi} · s_i` and
    /// `b'_o = b_o − Σ_i W_{oi} · s_i · c_i`, in float64 then rounded. A network without a map
    /// is returned as it is.
    pub fn fold_input_norm(&self, params: &[f32]) -> (Network, Vec<f32>) {
        assert_eq!(params.len(), self.n_params, "params length");
        let mut folded = params.to_vec();
        let Some(norm) = &self.spec.input_norm else {
            return (self.clone(), folded);
        };
        let first_layers: Vec<&LinearLayout> = match self.trunk.first() {
            Some(first) => vec![first],
            None => self.heads.iter().map(|h| &h.layers[0]).collect(),
        };
        for layer in first_layers {
            for o in 0..layer.n_out {
                let mut shift = 0.0f64;
                for i in 0..layer.n_in {
                    let w = &mut folded[layer.weights_offset + i * layer.n_out + o];
                    let scaled = f64::from(*w) * f64::from(norm.scale[i]);
                    shift += scaled * f64::from(norm.center[i]);
                    *w = scaled as f32;
                }
                let b = &mut folded[layer.biases_offset + o];
                *b = (f64::from(*b) - shift) as f32;
            }
        }
        let mut net = self.clone();
        net.spec.input_norm = None;
        (net, folded)
    }

    /// Fresh params: weights from each layer's initialiser, biases zero.
    pub fn init_params(&self, rng: &mut impl Rng) -> Vec<f32> {
        let mut params = vec![0.0; self.n_params];
        for layer in self.layers() {
            let limit = layer.init.limit(layer.n_in, layer.n_out);
            for w in &mut params[layer.weights_offset..layer.biases_offset] {
                *w = (rng.random::<f32>() * 2.0 - 1.0) * limit;
            }
        }
        params
    }

    /// Buffers for batches of up to `capacity` samples.
    pub fn workspace(&self, capacity: usize) -> Workspace {
        assert!(
            capacity > 0,
            "a workspace needs room for at least one sample"
        );
        let buf = |width: usize| vec![0.0f32; width * capacity];
        let trunk_width = self.trunk.last().map_or(self.spec.n_inputs, |l| l.n_out);
        Workspace {
            capacity,
            batch: 0,
            input: buf(self.spec.n_inputs),
            trunk_act: self.trunk.iter().map(|l| buf(l.n_out)).collect(),
            trunk_grad: self.trunk.iter().map(|l| buf(l.n_out)).collect(),
            head_act: self
                .heads
                .iter()
                .map(|h| h.layers.iter().map(|l| buf(l.n_out)).collect())
                .collect(),
            head_grad: self
                .heads
                .iter()
                .map(|h| h.layers.iter().map(|l| buf(l.n_out)).collect())
                .collect(),
            outputs: self
                .heads
                .iter()
                .map(|h| buf(h.kind.output_len()))
                .collect(),
            output_grads: self
                .heads
                .iter()
                .map(|h| buf(h.kind.output_len()))
                .collect(),
            trunk_out_grad: buf(trunk_width),
            input_grad: buf(self.spec.n_inputs),
            input_share: buf(self.spec.n_inputs),
            transpose_scratch: vec![
                0.0;
                self.layers().map(|l| l.n_in * l.n_out).max().unwrap_or(0)
            ],
        }
    }

    /// Runs the network on `batch` samples (`input`: `n_inputs × batch`, one sample per column).
    /// Outputs are then in `ws.output(head)`; output gradients are reset to zero.
    pub fn forward(&self, params: &[f32], input: &[f32], batch: usize, ws: &mut Workspace) {
        assert_eq!(params.len(), self.n_params, "params length");
        assert!(
            batch > 0 && batch <= ws.capacity,
            "batch {batch} outside 1..={}",
            ws.capacity
        );
        let n_in = self.spec.n_inputs;
        assert_eq!(input.len(), n_in * batch, "input length");
        ws.batch = batch;
        match &self.spec.input_norm {
            None => ws.input[..n_in * batch].copy_from_slice(input),
            Some(norm) => norm.apply(input, &mut ws.input[..n_in * batch]),
        }

        for (idx, layer) in self.trunk.iter().enumerate() {
            let (before, rest) = ws.trunk_act.split_at_mut(idx);
            let x = if idx == 0 {
                &ws.input[..]
            } else {
                &before[idx - 1][..]
            };
            apply_layer(layer, params, x, &mut rest[0], batch);
        }
        let trunk_out: &[f32] = ws.trunk_act.last().unwrap_or(&ws.input);
        for (h, head) in self.heads.iter().enumerate() {
            let acts = &mut ws.head_act[h];
            for (idx, layer) in head.layers.iter().enumerate() {
                let (before, rest) = acts.split_at_mut(idx);
                let x = if idx == 0 {
                    trunk_out
                } else {
                    &before[idx - 1][..]
                };
                apply_layer(layer, params, x, &mut rest[0], batch);
            }
            let raw = &acts[acts.len() - 1];
            let out = &mut ws.outputs[h];
            aggregate(head.kind, raw, &params[head.free.clone()], out, batch);
            ws.output_grads[h][..head.kind.output_len() * batch].fill(0.0);
        }
    }

    /// Backpropagates the output gradients in `ws` (set through [`Workspace::output_grad_mut`]
    /// after `forward`) and writes dL/dparams into `grads` (overwriting it).
    pub fn backward(&self, params: &[f32], ws: &mut Workspace, grads: &mut [f32]) {
        self.backward_from(params, ws, grads, false);
    }

    /// [`Network::backward`], and dL/dinput too, into [`Workspace::input_grad`] (of the input as
    /// given, before the input map): what an actor's update through a critic `Q(s, a)` needs,
    /// the gradient of the critic with respect to its action inputs. One more product per
    /// layer that reads the input, so only callers that need it pay.
    pub fn backward_to_input(&self, params: &[f32], ws: &mut Workspace, grads: &mut [f32]) {
        self.backward_from(params, ws, grads, true);
    }

    fn backward_from(&self, params: &[f32], ws: &mut Workspace, grads: &mut [f32], to_input: bool) {
        assert_eq!(params.len(), self.n_params, "params length");
        assert_eq!(grads.len(), self.n_params, "grads length");
        let batch = ws.batch;
        assert!(batch > 0, "backward before forward");
        let trunk_width = self.trunk.last().map_or(self.spec.n_inputs, |l| l.n_out);
        let has_trunk = !self.trunk.is_empty();
        let trunk_out_grad = &mut ws.trunk_out_grad[..trunk_width * batch];
        trunk_out_grad.fill(0.0);
        let trunk_out: &[f32] = ws.trunk_act.last().unwrap_or(&ws.input);
        let n_in = self.spec.n_inputs;
        if to_input {
            ws.input_grad[..n_in * batch].fill(0.0);
        }

        for (h, head) in self.heads.iter().enumerate() {
            let acts = &ws.head_act[h];
            let grads_h = &mut ws.head_grad[h];
            let last = head.layers.len() - 1;
            disaggregate(head.kind, &ws.output_grads[h], &mut grads_h[last], batch);
            free_grad(head, &ws.output_grads[h], grads, batch);
            for idx in (0..head.layers.len()).rev() {
                let layer = &head.layers[idx];
                let x = if idx == 0 {
                    trunk_out
                } else {
                    &acts[idx - 1][..]
                };
                let (below, rest) = grads_h.split_at_mut(idx);
                let dy = &mut rest[0];
                if layer.relu {
                    relu_backward(&acts[idx], dy, layer.n_out * batch);
                }
                layer_weight_grad(layer, x, dy, grads, batch);
                if idx > 0 {
                    layer_input_grad(
                        layer,
                        params,
                        dy,
                        &mut below[idx - 1],
                        batch,
                        &mut ws.transpose_scratch,
                    );
                } else if has_trunk {
                    // The trunk's output gradient is the sum over heads: compute this head's
                    // share into the last trunk gradient buffer and add it up.
                    let share = &mut ws.trunk_grad[self.trunk.len() - 1];
                    layer_input_grad(layer, params, dy, share, batch, &mut ws.transpose_scratch);
                    for (acc, v) in trunk_out_grad.iter_mut().zip(&share[..trunk_width * batch]) {
                        *acc += v;
                    }
                } else if to_input {
                    // No trunk: the heads read the input, so its gradient is their sum.
                    let share = &mut ws.input_share;
                    layer_input_grad(layer, params, dy, share, batch, &mut ws.transpose_scratch);
                    for (acc, v) in ws.input_grad[..n_in * batch].iter_mut().zip(&share[..]) {
                        *acc += v;
                    }
                }
            }
        }
        if !has_trunk {
            if to_input {
                self.unmap_input_grad(ws);
            }
            return;
        }
        let n_trunk = self.trunk.len();
        ws.trunk_grad[n_trunk - 1][..trunk_width * batch].copy_from_slice(trunk_out_grad);
        for idx in (0..n_trunk).rev() {
            let layer = &self.trunk[idx];
            let (below, rest) = ws.trunk_grad.split_at_mut(idx);
            let dy = &mut rest[0];
            relu_backward(&ws.trunk_act[idx], dy, layer.n_out * batch);
            let x = if idx == 0 {
                &ws.input[..]
            } else {
                &ws.trunk_act[idx - 1][..]
            };
            layer_weight_grad(layer, x, dy, grads, batch);
            if idx > 0 {
                layer_input_grad(
                    layer,
                    params,
                    dy,
                    &mut below[idx - 1],
                    batch,
                    &mut ws.transpose_scratch,
                );
            } else if to_input {
                layer_input_grad(
                    layer,
                    params,
                    dy,
                    &mut ws.input_grad,
                    batch,
                    &mut ws.transpose_scratch,
                );
            }
        }
        if to_input {
            self.unmap_input_grad(ws);
        }
    }

    /// The input gradient of the mapped input made the gradient of the input as given:
    /// `x' = (x − c)·s`, so `dL/dx = dL/dx' · s`.
    fn unmap_input_grad(&self, ws: &mut Workspace) {
        let Some(norm) = &self.spec.input_norm else {
            return;
        };
        let n_in = self.spec.n_inputs;
        for column in ws.input_grad[..n_in * ws.batch].chunks_exact_mut(n_in) {
            for (d, s) in column.iter_mut().zip(&norm.scale) {
                *d *= s;
            }
        }
    }
}

/// FNV-1a over the little-endian bytes of `words`.
fn fnv1a(words: &[u64]) -> u64 {
    use std::hash::Hasher as _;
    let mut hasher = fnv::FnvHasher::default();
    for word in words {
        hasher.write(&word.to_le_bytes());
    }
    hasher.finish()
}

fn apply_layer(layer: &LinearLayout, params: &[f32], x: &[f32], y: &mut [f32], batch: usize) {
    let x = DMatrixView::from_slice(&x[..layer.n_in * batch], layer.n_in, batch);
    let y_len = layer.n_out * batch;
    let y_view = DMatrixViewMut::from_slice(&mut y[..y_len], layer.n_out, batch);
    kernels::affine(layer.weights(params), layer.biases(params), x, y_view);
    if layer.relu {
        for v in &mut y[..y_len] {
            *v = v.max(0.0);
        }
    }
}

fn relu_backward(act: &[f32], dy: &mut [f32], len: usize) {
    for (d, &a) in dy[..len].iter_mut().zip(&act[..len]) {
        if a <= 0.0 {
            *d = 0.0;
        }
    }
}

fn layer_weight_grad(layer: &LinearLayout, x: &[f32], dy: &[f32], grads: &mut [f32], batch: usize) {
    let (dw, db) = grads[layer.range()].split_at_mut(layer.n_in * layer.n_out);
    kernels::weight_grad(
        DMatrixView::from_slice(&dy[..layer.n_out * batch], layer.n_out, batch),
        DMatrixView::from_slice(&x[..layer.n_in * batch], layer.n_in, batch),
        DMatrixViewMut::from_slice(dw, layer.n_out, layer.n_in),
        db,
    );
}

fn layer_input_grad(
    layer: &LinearLayout,
    params: &[f32],
    dy: &[f32],
    dx: &mut [f32],
    batch: usize,
    scratch: &mut [f32],
) {
    kernels::input_grad(
        layer.weights(params),
        DMatrixView::from_slice(&dy[..layer.n_out * batch], layer.n_out, batch),
        DMatrixViewMut::from_slice(&mut dx[..layer.n_in * batch], layer.n_in, batch),
        scratch,
    );
}

/// Head output from the last layer's raw output (and the head's free params).
fn aggregate(kind: HeadKind, raw: &[f32], free: &[f32], out: &mut [f32], batch: usize) {
    let n_out = kind.output_len();
    match kind {
        HeadKind::DuelingQ { n_actions } => {
            for (q, r) in out[..n_out * batch]
                .chunks_exact_mut(n_actions)
                .zip(raw.chunks_exact(1 + n_actions))
            {
                let (value, advantages) = (r[0], &r[1..]);
                let mean = advantages.iter().sum::<f32>() / n_actions as f32;
                for (qa, &a) in q.iter_mut().zip(advantages) {
                    *qa = value + a - mean;
                }
            }
        }
        HeadKind::Gaussian {
            dim,
            std: GaussianStd::Free,
        } => {
            for (o, mean) in out[..n_out * batch]
                .chunks_exact_mut(2 * dim)
                .zip(raw.chunks_exact(dim))
            {
                o[..dim].copy_from_slice(mean);
                o[dim..].copy_from_slice(free);
            }
        }
        _ => out[..n_out * batch].copy_from_slice(&raw[..n_out * batch]),
    }
}

/// Gradient of the last layer's raw output from the head output's gradient.
fn disaggregate(kind: HeadKind, d_out: &[f32], d_raw: &mut [f32], batch: usize) {
    match kind {
        HeadKind::DuelingQ { n_actions } => {
            for (dr, dq) in d_raw[..(1 + n_actions) * batch]
                .chunks_exact_mut(1 + n_actions)
                .zip(d_out.chunks_exact(n_actions))
            {
                let sum = dq.iter().sum::<f32>();
                dr[0] = sum;
                let mean = sum / n_actions as f32;
                for (da, &g) in dr[1..].iter_mut().zip(dq) {
                    *da = g - mean;
                }
            }
        }
        HeadKind::Gaussian {
            dim,
            std: GaussianStd::Free,
        } => {
            for (dr, d) in d_raw[..dim * batch]
                .chunks_exact_mut(dim)
                .zip(d_out.chunks_exact(2 * dim))
            {
                dr.copy_from_slice(&d[..dim]);
            }
        }
        _ => {
            let len = kind.output_len() * batch;
            d_raw[..len].copy_from_slice(&d_out[..len]);
        }
    }
}

/// The gradient of a head's free params (written: `backward` overwrites every gradient): a free
/// Gaussian's log standard deviations are every sample's, so their gradient is the sum.
fn free_grad(head: &HeadLayout, d_out: &[f32], grads: &mut [f32], batch: usize) {
    if let HeadKind::Gaussian {
        dim,
        std: GaussianStd::Free,
    } = head.kind
    {
        let g = &mut grads[head.free.clone()];
        g.fill(0.0);
        for d in d_out[..2 * dim * batch].chunks_exact(2 * dim) {
            for (acc, v) in g.iter_mut().zip(&d[dim..]) {
                *acc += v;
            }
        }
    }
}

/// Per-batch buffers of a [`Network`]: activations, outputs and their gradients.
#[derive(Debug, Clone)]
pub struct Workspace {
    capacity: usize,
    batch: usize,
    input: Vec<f32>,
    trunk_act: Vec<Vec<f32>>,
    trunk_grad: Vec<Vec<f32>>,
    head_act: Vec<Vec<Vec<f32>>>,
    head_grad: Vec<Vec<Vec<f32>>>,
    outputs: Vec<Vec<f32>>,
    output_grads: Vec<Vec<f32>>,
    trunk_out_grad: Vec<f32>,
    /// dL/dinput after [`Network::backward_to_input`].
    input_grad: Vec<f32>,
    /// One head's share of it when the heads read the input (no trunk).
    input_share: Vec<f32>,
    transpose_scratch: Vec<f32>,
}

impl Workspace {
    /// Largest batch this workspace holds.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Batch size of the last forward pass.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// Output of head `head` from the last forward pass, `output_len × batch`, one sample per column.
    pub fn output(&self, head: usize) -> &[f32] {
        let len = self.outputs[head].len() / self.capacity * self.batch;
        &self.outputs[head][..len]
    }

    /// The gradient of the loss with respect to head `head`'s output, to be filled in by a loss
    /// before `backward` (zero after `forward`).
    pub fn output_grad_mut(&mut self, head: usize) -> &mut [f32] {
        let len = self.output_grads[head].len() / self.capacity * self.batch;
        &mut self.output_grads[head][..len]
    }

    /// dL/dinput of the last [`Network::backward_to_input`], `n_inputs × batch`, one sample per
    /// column (of the input as given to `forward`).
    pub fn input_grad(&self) -> &[f32] {
        let len = self.input_grad.len() / self.capacity * self.batch;
        &self.input_grad[..len]
    }

    /// Head `head`'s output and its gradient buffer together, for a loss to read one and write
    /// the other.
    pub fn output_and_grad_mut(&mut self, head: usize) -> (&[f32], &mut [f32]) {
        let len = self.outputs[head].len() / self.capacity * self.batch;
        (
            &self.outputs[head][..len],
            &mut self.output_grads[head][..len],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(n_inputs: usize, trunk: Vec<usize>, kind: HeadKind) -> NetSpec {
        NetSpec {
            n_inputs,
            trunk,
            trunk_init: Init::HeUniform,
            heads: vec![HeadSpec {
                kind,
                hidden: vec![],
                init: Init::GlorotUniform,
            }],
            input_norm: None,
        }
    }

    fn bounds_norm(n_inputs: usize) -> InputNorm {
        let bounds: Vec<(f32, f32)> = (0..n_inputs)
            .map(|i| match i % 3 {
                0 => (-1.2, 0.6),
                1 => (-0.07, 0.07),
                _ => (f32::NEG_INFINITY, f32::INFINITY),
            })
            .collect();
        InputNorm::from_bounds(n_inputs, &bounds).expect("a bounded component")
    }

    #[test]
    fn bounds_map_onto_minus_one_to_one_and_unbounded_components_stay() {
        let norm = bounds_norm(3);
        let map = |i: usize, x: f32| (x - norm.center[i]) * norm.scale[i];
        assert!((map(0, -1.2) + 1.0).abs() < 1e-6 && (map(0, 0.6) - 1.0).abs() < 1e-6);
        assert!((map(1, -0.07) + 1.0).abs() < 1e-6 && (map(1, 0.07) - 1.0).abs() < 1e-6);
        assert_eq!((norm.center[2], norm.scale[2]), (0.0, 1.0));
        assert_eq!(InputNorm::from_bounds(2, &[]), None);
        let unbounded = [(f32::NEG_INFINITY, f32::INFINITY); 2];
        assert_eq!(InputNorm::from_bounds(2, &unbounded), None);
        // Gymnasium's "unbounded" (float32's largest value) and a range too narrow for a finite
        // scale are left as they are.
        let degenerate = [(-f32::MAX, f32::MAX), (1.0, 1.0 + f32::EPSILON / 1e30)];
        assert_eq!(InputNorm::from_bounds(2, &degenerate), None);
        let tiny = [(0.0, 1e-39)];
        assert_eq!(InputNorm::from_bounds(1, &tiny), None);
    }

    #[test]
    fn an_input_map_is_the_network_on_mapped_inputs_and_folds_into_the_first_layers() {
        use rand::SeedableRng;
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
        let n_inputs = 5;
        let two_heads = |trunk: Vec<usize>, hidden: Vec<usize>| NetSpec {
            n_inputs,
            trunk,
            trunk_init: Init::HeUniform,
            heads: vec![
                HeadSpec {
                    kind: HeadKind::Policy { n_actions: 3 },
                    hidden: hidden.clone(),
                    init: Init::HeUniform,
                },
                HeadSpec {
                    kind: HeadKind::Value,
                    hidden,
                    init: Init::HeUniform,
                },
            ],
            input_norm: None,
        };
        // A shared trunk, separate networks, and heads with no hidden layer at all.
        for plain in [
            two_heads(vec![16, 16], vec![]),
            two_heads(vec![], vec![16]),
            two_heads(vec![], vec![]),
        ] {
            let norm = bounds_norm(n_inputs);
            let mapped_spec = NetSpec {
                input_norm: Some(norm.clone()),
                ..plain.clone()
            };
            let (net, mapped) = (
                Network::new(plain).expect("net"),
                Network::new(mapped_spec).expect("net"),
            );
            let params = mapped.init_params(&mut rng);
            let batch = 7;
            let input: Vec<f32> = (0..n_inputs * batch)
                .map(|_| rng.random::<f32>() * 4.0 - 2.0)
                .collect();
            let by_hand: Vec<f32> = input
                .iter()
                .enumerate()
                .map(|(k, &x)| (x - norm.center[k % n_inputs]) * norm.scale[k % n_inputs])
                .collect();
            let (mut ws_a, mut ws_b) = (mapped.workspace(batch), net.workspace(batch));
            mapped.forward(&params, &input, batch, &mut ws_a);
            net.forward(&params, &by_hand, batch, &mut ws_b);
            for h in 0..2 {
                assert_eq!(ws_a.output(h), ws_b.output(h), "head {h}: bit-identical");
            }
            let (folded_net, folded) = mapped.fold_input_norm(&params);
            assert_eq!(folded_net.spec().input_norm, None);
            // The map is part of what the params mean: the hashes tell the two apart.
            assert_ne!(folded_net.layout_hash(), mapped.layout_hash());
            assert_eq!(folded_net.layout_hash(), net.layout_hash());
            let mut ws_c = folded_net.workspace(batch);
            folded_net.forward(&folded, &input, batch, &mut ws_c);
            for h in 0..2 {
                for (a, c) in ws_a.output(h).iter().zip(ws_c.output(h)) {
                    assert!(
                        (a - c).abs() <= 1e-5 * (1.0 + a.abs()),
                        "head {h}: {a} vs {c}"
                    );
                }
            }
        }
    }

    #[test]
    fn an_input_map_that_does_not_fit_the_input_is_refused() {
        let q = HeadKind::Q { n_actions: 2 };
        let with = |norm: InputNorm| NetSpec {
            input_norm: Some(norm),
            ..spec(2, vec![8], q)
        };
        for bad in [
            InputNorm {
                center: vec![0.0; 3],
                scale: vec![1.0; 3],
            },
            InputNorm {
                center: vec![0.0, f32::NAN],
                scale: vec![1.0; 2],
            },
            InputNorm {
                center: vec![0.0; 2],
                scale: vec![1.0, 0.0],
            },
        ] {
            let err = Network::new(with(bad)).err();
            assert!(matches!(err, Some(SpecError::InputNorm(_))), "{err:?}");
        }
    }

    #[test]
    fn the_layout_hash_is_pinned() {
        // FNV-1a 64 over the words [4, 2, 32, 32, 1, 2, 0] as little-endian bytes (computed by a
        // separate Python loop): checkpoints written by earlier builds must still be recognised.
        let net = Network::new(spec(4, vec![32, 32], HeadKind::Q { n_actions: 2 })).expect("net");
        assert_eq!(net.layout_hash(), 0x6f58_1750_e2c6_ec60);
    }

    #[test]
    fn a_spec_too_large_to_lay_out_is_refused_not_overflowed() {
        let q = HeadKind::Q { n_actions: 2 };
        let ok = Network::new(spec(4, vec![24, 24], q)).expect("the chapter's network");
        assert_eq!(ok.n_params(), 4 * 24 + 24 + 24 * 24 + 24 + 24 * 2 + 2);
        for bad in [
            spec(usize::MAX, vec![2], q),
            spec(4, vec![usize::MAX / 2, 3], q),
            spec(4, vec![1 << 15, 1 << 15], q),
            spec(
                4,
                vec![8],
                HeadKind::DuelingQ {
                    n_actions: usize::MAX,
                },
            ),
        ] {
            assert_eq!(Network::new(bad).err(), Some(SpecError::TooLarge));
        }
    }
}
