//! A sequential network of [`Layer`]s, with a builder for the MLPs of the agents.

use super::activation::{relu_backward_in_place, relu_in_place};
use super::{
    copy_of, store, BatchNorm1d, BatchNormConfig, CrossNorm, CrossNormConfig, Float, LayerNorm,
    LayerNormConfig, Linear, Mode, Module, Relu, Tanh,
};
use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

/// One layer of an [`Mlp`]. An enum rather than `Box<dyn Module>` so that a whole network
/// (de)serializes with serde for checkpoints.
// The normalization variants carry their caches inline; networks hold a handful of layers
// in a Vec, so the variant size difference costs nothing worth a Box.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(bound = "T: Float")]
pub enum Layer<T> {
    Linear(Linear<T>),
    Relu(Relu<T>),
    Tanh(Tanh<T>),
    BatchNorm(BatchNorm1d<T>),
    LayerNorm(LayerNorm<T>),
    CrossNorm(CrossNorm<T>),
}

macro_rules! dispatch {
    ($self:expr, $layer:ident => $body:expr) => {
        match $self {
            Layer::Linear($layer) => $body,
            Layer::Relu($layer) => $body,
            Layer::Tanh($layer) => $body,
            Layer::BatchNorm($layer) => $body,
            Layer::LayerNorm($layer) => $body,
            Layer::CrossNorm($layer) => $body,
        }
    };
}

impl<T: Float> Module<T> for Layer<T> {
    fn forward_into(&mut self, x: MatRef<'_, T>, mode: Mode, out: &mut Mat<T>) {
        dispatch!(self, l => l.forward_into(x, mode, out))
    }
    fn forward_eval_into(&self, x: MatRef<'_, T>, out: &mut Mat<T>) {
        dispatch!(self, l => l.forward_eval_into(x, out))
    }
    fn backward_into(&mut self, grad_out: MatRef<'_, T>, grad_in: &mut Mat<T>) {
        dispatch!(self, l => l.backward_into(grad_out, grad_in))
    }
    fn params(&self) -> &[T] {
        dispatch!(self, l => l.params())
    }
    fn params_mut(&mut self) -> &mut [T] {
        dispatch!(self, l => l.params_mut())
    }
    fn grads(&self) -> &[T] {
        dispatch!(self, l => l.grads())
    }
    fn params_and_grads_mut(&mut self) -> (&mut [T], &[T]) {
        dispatch!(self, l => l.params_and_grads_mut())
    }
    fn zero_grad(&mut self) {
        dispatch!(self, l => l.zero_grad())
    }
    fn buffers(&self) -> &[T] {
        dispatch!(self, l => l.buffers())
    }
    fn buffers_mut(&mut self) -> &mut [T] {
        dispatch!(self, l => l.buffers_mut())
    }
}

/// Hidden-layer (or output) activation of an [`MlpConfig`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Activation {
    Relu,
    Tanh,
}

/// Normalization layer of an [`MlpConfig`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Norm {
    BatchNorm(BatchNormConfig),
    LayerNorm(LayerNormConfig),
    CrossNorm(CrossNormConfig),
}

/// Shape of an MLP:
/// `[norm(input)] Linear act [norm] Linear act [norm] … Linear [output_activation]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MlpConfig {
    /// Layer widths: input, hidden…, output (at least input and output).
    pub sizes: Vec<usize>,
    pub activation: Activation,
    /// Applied after the last Linear (e.g. `Tanh` for a deterministic actor).
    pub output_activation: Option<Activation>,
    /// Normalization after every hidden activation, as in the CrossNorm paper.
    pub norm: Option<Norm>,
    /// Also normalize the network input with `norm` (the paper does for BatchNorm and
    /// CrossNorm critics, not for LayerNorm).
    pub norm_input: bool,
}

/// A sequential network. Train-mode passes keep every layer's output in a workspace
/// owned by the network (reused from update to update: no allocation once the batch
/// size is fixed), and a Linear layer followed by ReLU runs as one: the GEMM writes into
/// the buffer that the ReLU then clamps in place. The results are those of running the
/// layers one by one, bit for bit.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(bound = "T: Float")]
pub struct Mlp<T> {
    layers: Vec<Layer<T>>,
    #[serde(skip)]
    work: Workspace<T>,
}

/// What the last train-mode pass of an [`Mlp`] left for its backward.
#[derive(Clone, Debug)]
struct Workspace<T> {
    /// A copy of the network input (the first Linear layer's backward needs it).
    input: Mat<T>,
    /// `outs[k]`: the output of layer k; empty for a Linear fused with the ReLU after it
    /// (whose buffer holds the pair's output).
    outs: Vec<Mat<T>>,
    /// `fused[k]`: layer k is a Linear whose ReLU (layer k + 1) ran in place.
    fused: Vec<bool>,
    /// The two gradient buffers backward alternates between.
    grads: [Mat<T>; 2],
}

impl<T> Default for Workspace<T> {
    fn default() -> Self {
        Self {
            input: Mat::new(),
            outs: Vec::new(),
            fused: Vec::new(),
            grads: [Mat::new(), Mat::new()],
        }
    }
}

/// The layer outputs of eval-mode passes ([`Mlp::forward_eval_with`]), one matrix per
/// layer (a fused Linear + ReLU shares one): keep one per caller to run inference without
/// allocating. Each buffer keeps its shape from pass to pass; two buffers alternating
/// between a wide hidden layer and the 1-wide output were zero-filled again on every pass.
/// The second field is the normalized x̂ of a CrossNorm layer in a statistics pass.
#[derive(Clone, Debug)]
pub struct EvalScratch<T>(Vec<Mat<T>>, Mat<T>);

impl<T> Default for EvalScratch<T> {
    fn default() -> Self {
        Self(Vec::new(), Mat::new())
    }
}

/// Where the gradient being propagated lives during [`Mlp::backward_with`].
#[derive(Clone, Copy)]
enum Grad {
    Caller,
    Buffer(usize),
}

impl<T: Float> Mlp<T> {
    /// A network of the given layers.
    pub fn from_layers(layers: Vec<Layer<T>>) -> Self {
        Self {
            layers,
            work: Workspace::default(),
        }
    }

    /// Builds the network of `config`, initializing the Linear layers from `rng` in order.
    #[track_caller]
    pub fn new(config: &MlpConfig, rng: &mut impl rand::Rng) -> Self {
        assert!(
            config.sizes.len() >= 2,
            "MlpConfig.sizes needs at least input and output widths, got {:?}",
            config.sizes
        );
        let norm = |features: usize| match config.norm.expect("checked") {
            Norm::BatchNorm(c) => Layer::BatchNorm(BatchNorm1d::new(features, c)),
            Norm::LayerNorm(c) => Layer::LayerNorm(LayerNorm::new(features, c)),
            Norm::CrossNorm(c) => Layer::CrossNorm(CrossNorm::new(features, c)),
        };
        let activation = |a: Activation| match a {
            Activation::Relu => Layer::Relu(Relu::new()),
            Activation::Tanh => Layer::Tanh(Tanh::new()),
        };
        let mut layers = Vec::new();
        if config.norm_input && config.norm.is_some() {
            layers.push(norm(config.sizes[0]));
        }
        let last = config.sizes.len() - 2;
        for (k, pair) in config.sizes.windows(2).enumerate() {
            layers.push(Layer::Linear(Linear::new(pair[0], pair[1], rng)));
            if k < last {
                layers.push(activation(config.activation));
                if config.norm.is_some() {
                    layers.push(norm(pair[1]));
                }
            } else if let Some(a) = config.output_activation {
                layers.push(activation(a));
            }
        }
        Self::from_layers(layers)
    }

    pub fn layers(&self) -> &[Layer<T>] {
        &self.layers
    }
    pub fn layers_mut(&mut self) -> &mut [Layer<T>] {
        &mut self.layers
    }

    /// Forward through all layers in `mode`, keeping what [`Mlp::backward`] needs;
    /// returns a copy of the output (use [`Mlp::forward_ref`] to read it in place).
    pub fn forward(&mut self, x: MatRef<'_, T>, mode: Mode) -> Mat<T> {
        copy_of(self.forward_ref(x, mode))
    }

    /// [`Mlp::forward`], returning the output where the network keeps it.
    pub fn forward_ref(&mut self, x: MatRef<'_, T>, mode: Mode) -> MatRef<'_, T> {
        let Self { layers, work } = self;
        let n = layers.len();
        store(&mut work.input, x);
        work.outs.resize_with(n, Mat::new);
        work.fused.clear();
        work.fused.resize(n, false);
        // The output buffer holding the current activation (None: the network input).
        let mut current: Option<usize> = None;
        let mut k = 0;
        while k < n {
            let fuse = fuses_relu(layers, k);
            let target = if fuse { k + 1 } else { k };
            let (done, rest) = work.outs.split_at_mut(target);
            let input = match current {
                None => work.input.as_ref(),
                Some(c) => done[c].as_ref(),
            };
            let out = &mut rest[0];
            match &mut layers[k] {
                // The Linear layer's input stays in the workspace for backward.
                Layer::Linear(l) => l.affine_into(input, out),
                other => other.forward_into(input, mode, out),
            }
            if fuse {
                relu_in_place(out);
                work.fused[k] = true;
            }
            current = Some(target);
            k = target + 1;
        }
        match current {
            None => work.input.as_ref(),
            Some(c) => work.outs[c].as_ref(),
        }
    }

    /// `forward(x, Mode::Train)`; for CrossNorm layers `x` is the batch `[off; on]`.
    pub fn forward_train(&mut self, x: MatRef<'_, T>) -> Mat<T> {
        self.forward(x, Mode::Train)
    }

    /// Inference in eval mode; no caching, no state change.
    pub fn forward_eval(&self, x: MatRef<'_, T>) -> Mat<T> {
        copy_of(self.forward_eval_with(x, &mut EvalScratch::default()))
    }

    /// [`Mlp::forward_eval`] in `scratch`'s buffers (no allocation once they have the
    /// shapes), returning the output there. Linear + ReLU run fused as in train mode.
    pub fn forward_eval_with<'s>(
        &self,
        x: MatRef<'_, T>,
        scratch: &'s mut EvalScratch<T>,
    ) -> MatRef<'s, T> {
        let bufs = &mut scratch.0;
        let layers = &self.layers;
        match buffered_pass(x, bufs, layers.len(), |k, input, out| {
            layers[k].forward_eval_into(input, out);
            fuses_relu(layers, k)
        }) {
            Some(last) => bufs[last].as_ref(),
            None => {
                bufs.resize_with(1, Mat::new);
                store(&mut bufs[0], x);
                bufs[0].as_ref()
            }
        }
    }

    /// Eval-mode output of the first `layers` layers (e.g. the critic's last-layer
    /// features: all but the final Linear).
    #[track_caller]
    pub fn forward_eval_prefix(&self, x: MatRef<'_, T>, layers: usize) -> Mat<T> {
        assert!(
            layers <= self.layers.len(),
            "the network has {} layers, asked for {layers}",
            self.layers.len()
        );
        let mut h = copy_of(x);
        for layer in &self.layers[..layers] {
            h = layer.forward_eval(h.as_ref());
        }
        h
    }

    /// Statistics pass for CrossNorm layers (the "CrossNorm 2048" preset): runs the large
    /// batch `x = [off; on]` through the network up to its last CrossNorm layer, each
    /// CrossNorm layer computing, holding and applying its statistics
    /// ([`CrossNorm::forward_stats`]); the next [`Mlp::forward_train`] — on the training
    /// batch — normalizes with them. Other layers act as in eval mode (Linear, activations
    /// and LayerNorm are the same in both modes); the layers after the last CrossNorm hold
    /// no statistics and are not run.
    ///
    /// In `scratch`'s buffers, one per layer (Linear + ReLU fused, as in eval passes): at
    /// 2 × 2048 rows every layer output is megabytes, and allocating them afresh (zero
    /// fill and page faults) was a third of a td3-crossnorm-2048 update.
    ///
    /// Panics on BatchNorm layers: use CrossNorm with α = ½ for BatchNorm with a
    /// statistics pass.
    pub fn forward_stats_with(&mut self, x: MatRef<'_, T>, scratch: &mut EvalScratch<T>) {
        assert!(
            !self.layers.iter().any(|l| matches!(l, Layer::BatchNorm(_))),
            "Mlp::forward_stats_with: BatchNorm layers have no statistics pass; use CrossNorm with alpha 0.5"
        );
        let Some(last) = self
            .layers
            .iter()
            .rposition(|l| matches!(l, Layer::CrossNorm(_)))
        else {
            return;
        };
        let EvalScratch(bufs, z) = scratch;
        let layers = &mut self.layers;
        buffered_pass(x, bufs, last + 1, |k, input, out| {
            match &mut layers[k] {
                Layer::CrossNorm(cn) => cn.forward_stats_into(input, z, out),
                Layer::BatchNorm(_) => unreachable!("checked above"),
                other => other.forward_eval_into(input, out),
            }
            fuses_relu(layers, k)
        });
    }

    /// Backward through all layers from dL/d(output); returns dL/d(input) and accumulates
    /// every parameter gradient.
    pub fn backward(&mut self, grad_out: MatRef<'_, T>) -> Mat<T> {
        copy_of(self.backward_with(grad_out, true))
    }

    /// Backward that accumulates the parameter gradients only: the first layer's dL/dx
    /// (a GEMM when it is Linear) is skipped, as a critic step needs no input gradient.
    pub fn backward_params(&mut self, grad_out: MatRef<'_, T>) {
        self.backward_with(grad_out, false);
    }

    /// Backward in the workspace; returns dL/d(input) there (unspecified when
    /// `input_grad` is false and the first layer is Linear).
    pub fn backward_with<'a>(
        &'a mut self,
        grad_out: MatRef<'a, T>,
        input_grad: bool,
    ) -> MatRef<'a, T> {
        let Self { layers, work } = self;
        let n = layers.len();
        assert!(
            work.outs.len() == n && work.fused.len() == n,
            "Mlp::backward before a train-mode forward"
        );
        let mut grad = Grad::Caller;
        let mut k = n;
        while k > 0 {
            k -= 1;
            let [g0, g1] = &mut work.grads;
            let (cur, other, next_index) = match grad {
                Grad::Caller => (grad_out, &mut *g0, 0),
                Grad::Buffer(0) => (g0.as_ref(), &mut *g1, 1),
                Grad::Buffer(_) => (g1.as_ref(), &mut *g0, 0),
            };
            // Layer j's input is layer j − 1's output: only a fused Linear's own buffer
            // is empty, and the layer after one is its ReLU, handled with it.
            let input_of = |j: usize| j.checked_sub(1);
            if k >= 1 && work.fused[k - 1] {
                // Fused ReLU (layer k) then its Linear (layer k − 1): the ReLU's backward
                // in place on the gradient, then the Linear's into the other buffer.
                let Layer::Linear(linear) = &mut layers[k - 1] else {
                    unreachable!("only Linear layers are fused")
                };
                let g = match grad {
                    Grad::Caller => {
                        store(other, grad_out);
                        other
                    }
                    Grad::Buffer(0) => g0,
                    Grad::Buffer(_) => g1,
                };
                relu_backward_in_place(work.outs[k].as_ref(), g);
                let [g0, g1] = &mut work.grads;
                let (g, other, next_index) = match grad {
                    Grad::Caller | Grad::Buffer(0) => (g0.as_ref(), g1, 1),
                    Grad::Buffer(_) => (g1.as_ref(), g0, 0),
                };
                let x = match input_of(k - 1) {
                    None => work.input.as_ref(),
                    Some(c) => work.outs[c].as_ref(),
                };
                let want = input_grad || k - 1 > 0;
                linear.backward_from(x, g, want.then_some(other));
                grad = Grad::Buffer(next_index);
                k -= 1;
                continue;
            }
            match &mut layers[k] {
                Layer::Linear(linear) => {
                    let x = match input_of(k) {
                        None => work.input.as_ref(),
                        Some(c) => work.outs[c].as_ref(),
                    };
                    let want = input_grad || k > 0;
                    linear.backward_from(x, cur, want.then_some(other));
                }
                layer => layer.backward_into(cur, other),
            }
            grad = Grad::Buffer(next_index);
        }
        match grad {
            Grad::Caller => grad_out,
            Grad::Buffer(i) => work.grads[i].as_ref(),
        }
    }

    pub fn zero_grad(&mut self) {
        self.layers.iter_mut().for_each(Module::zero_grad);
    }

    /// (parameters, gradients) of every layer that has parameters, in order — the
    /// argument of [`super::Optimizer::step`].
    pub fn tensors_mut(&mut self) -> impl Iterator<Item = (&mut [T], &[T])> {
        self.layers
            .iter_mut()
            .map(|l| l.params_and_grads_mut())
            .filter(|(p, _)| !p.is_empty())
    }

    /// Parameter slices of every layer that has parameters, in order.
    pub fn params(&self) -> impl Iterator<Item = &[T]> {
        self.layers
            .iter()
            .map(|l| l.params())
            .filter(|p| !p.is_empty())
    }

    pub fn num_params(&self) -> usize {
        self.params().map(<[T]>::len).sum()
    }

    /// Copies parameters and buffers (running statistics) from a network of the same shape.
    #[track_caller]
    pub fn copy_from(&mut self, source: &Self) {
        self.polyak(source, T::ONE);
        self.copy_buffers_from(source);
    }

    /// Target-network update θ ← τ θ_source + (1 − τ) θ over the parameters only (as in
    /// Fujimoto's TD3.py); buffers are left alone, see [`Mlp::copy_buffers_from`].
    #[track_caller]
    pub fn polyak(&mut self, source: &Self, tau: T) {
        self.zip_layers(source, |dst, src| {
            let (dst, src) = (dst.params_mut(), src.params());
            assert!(
                dst.len() == src.len(),
                "Mlp::polyak: parameter counts differ ({} vs {})",
                dst.len(),
                src.len()
            );
            let keep = T::ONE - tau;
            dst.iter_mut()
                .zip(src)
                .for_each(|(d, &s)| *d = tau * s + keep * *d);
        });
    }

    /// Copies the buffers (running statistics) from a network of the same shape.
    #[track_caller]
    pub fn copy_buffers_from(&mut self, source: &Self) {
        self.zip_layers(source, |dst, src| {
            dst.buffers_mut().copy_from_slice(src.buffers())
        });
    }

    #[track_caller]
    fn zip_layers(&mut self, source: &Self, mut f: impl FnMut(&mut Layer<T>, &Layer<T>)) {
        assert!(
            self.layers.len() == source.layers.len(),
            "networks differ in depth: {} vs {} layers",
            self.layers.len(),
            source.layers.len()
        );
        self.layers
            .iter_mut()
            .zip(&source.layers)
            .for_each(|(d, s)| f(d, s));
    }
}

/// Layer k is a Linear followed by a ReLU, which then runs in place on its output.
fn fuses_relu<T>(layers: &[Layer<T>], k: usize) -> bool {
    matches!(layers[k], Layer::Linear(_)) && matches!(layers.get(k + 1), Some(Layer::Relu(_)))
}

/// The pass of [`Mlp::forward_eval_with`] and [`Mlp::forward_stats_with`]: layers
/// `0..end`, each from the previous output (`x` first) into its own buffer of `bufs`, so
/// that every buffer keeps its shape from pass to pass; `run(k, input, out)` does layer
/// k and returns whether it is a Linear fused with its ReLU ([`fuses_relu`]), which then
/// runs in place in the same buffer. Returns the buffer holding the last output (None
/// when `end` is 0).
fn buffered_pass<T: Float>(
    x: MatRef<'_, T>,
    bufs: &mut Vec<Mat<T>>,
    end: usize,
    mut run: impl FnMut(usize, MatRef<'_, T>, &mut Mat<T>) -> bool,
) -> Option<usize> {
    let (mut k, mut slot) = (0, 0);
    while k < end {
        if bufs.len() <= slot {
            bufs.push(Mat::new());
        }
        let (done, rest) = bufs.split_at_mut(slot);
        let input = done.last().map_or(x, |m| m.as_ref());
        let out = &mut rest[0];
        if run(k, input, out) {
            relu_in_place(out);
            k += 1;
        }
        k += 1;
        slot += 1;
    }
    slot.checked_sub(1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn config(norm: Option<Norm>, norm_input: bool) -> MlpConfig {
        MlpConfig {
            sizes: vec![3, 8, 8, 1],
            activation: Activation::Relu,
            output_activation: None,
            norm,
            norm_input,
        }
    }

    #[test]
    fn builder_places_norm_after_activations_and_on_input() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let net = Mlp::<f32>::new(
            &config(Some(Norm::CrossNorm(CrossNormConfig::default())), true),
            &mut rng,
        );
        let kinds: Vec<&str> = net
            .layers()
            .iter()
            .map(|l| match l {
                Layer::Linear(_) => "lin",
                Layer::Relu(_) => "relu",
                Layer::CrossNorm(_) => "cn",
                _ => "other",
            })
            .collect();
        assert_eq!(
            kinds,
            ["cn", "lin", "relu", "cn", "lin", "relu", "cn", "lin"]
        );
        assert_eq!(
            net.num_params(),
            2 * 3 + (3 * 8 + 8) + 2 * 8 + (8 * 8 + 8) + 2 * 8 + (8 + 1)
        );
    }

    /// The fused, workspace-based passes of an Mlp against its layers run one by one
    /// through the allocating [`Module`] methods: equal to the bit, outputs, input
    /// gradients and parameter gradients alike, for every normalization.
    #[test]
    fn fused_passes_equal_layer_by_layer_bits() {
        let norms = [
            None,
            Some(Norm::CrossNorm(CrossNormConfig::default())),
            Some(Norm::BatchNorm(BatchNormConfig::default())),
            Some(Norm::LayerNorm(LayerNormConfig::default())),
        ];
        for norm in norms {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
            let mut cfg = config(norm, norm.is_some());
            cfg.output_activation = Some(Activation::Tanh);
            let mut net = Mlp::<f32>::new(&cfg, &mut rng);
            let mut layers: Vec<Layer<f32>> = net.layers().to_vec();
            let x = Mat::from_fn(8, 3, |i, j| ((i * 7 + j * 3) % 5) as f32 * 0.37 - 0.6);
            let g = Mat::from_fn(8, 1, |i, _| (i as f32 - 3.5) * 0.1);
            for round in 0..2 {
                let y = net.forward_train(x.as_ref());
                let dx = net.backward(g.as_ref());
                let mut h = x.clone();
                for l in &mut layers {
                    h = l.forward_train(h.as_ref());
                }
                let mut d = g.clone();
                for l in layers.iter_mut().rev() {
                    d = l.backward(d.as_ref());
                }
                assert_eq!(y, h, "{norm:?} round {round}: outputs");
                assert_eq!(dx, d, "{norm:?} round {round}: input gradients");
                for (a, b) in net.layers().iter().zip(&layers) {
                    assert_eq!(a.grads(), b.grads(), "{norm:?}: parameter gradients");
                    assert_eq!(a.buffers(), b.buffers(), "{norm:?}: running statistics");
                }
                let mut scratch = EvalScratch::default();
                let mut e = x.clone();
                for l in &layers {
                    e = l.forward_eval(e.as_ref());
                }
                assert_eq!(copy_of(net.forward_eval_with(x.as_ref(), &mut scratch)), e);
            }
        }
    }

    #[test]
    fn polyak_and_copy() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let cfg = config(Some(Norm::BatchNorm(BatchNormConfig::default())), false);
        let mut source = Mlp::<f64>::new(&cfg, &mut rng);
        let mut target = Mlp::<f64>::new(&cfg, &mut rng);
        let before: Vec<f64> = target.params().flatten().copied().collect();
        let x = Mat::from_fn(6, 3, |i, j| (i * 3 + j) as f64);
        source.forward_train(x.as_ref());
        target.polyak(&source, 0.25);
        for ((t, s), b) in target
            .params()
            .flatten()
            .zip(source.params().flatten())
            .zip(&before)
        {
            assert!((t - (0.25 * s + 0.75 * b)).abs() < 1e-15);
        }
        assert_ne!(target.layers()[2].buffers(), source.layers()[2].buffers());
        target.copy_from(&source);
        assert_eq!(
            target.forward_eval(x.as_ref()),
            source.forward_eval(x.as_ref())
        );
    }

    #[test]
    fn serde_round_trip_keeps_parameters_and_buffers() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut net = Mlp::<f32>::new(
            &config(Some(Norm::CrossNorm(CrossNormConfig::crossq())), true),
            &mut rng,
        );
        let x = Mat::from_fn(4, 3, |i, j| (i as f32 - j as f32) * 0.5);
        net.forward_train(x.as_ref());
        let json = serde_json::to_string(&net).unwrap();
        let back: Mlp<f32> = serde_json::from_str(&json).unwrap();
        assert_eq!(back.forward_eval(x.as_ref()), net.forward_eval(x.as_ref()));
        let Layer::CrossNorm(cn) = &back.layers()[0] else {
            panic!("first layer is CrossNorm")
        };
        assert_eq!(cn.steps(), 1);
    }

    /// The statistics pass in reused buffers (fused Linear + ReLU, stopping at the last
    /// CrossNorm) leaves the network in the state of the layer-by-layer pass: the next
    /// train-mode forward and backward, and the running statistics, agree bit for bit.
    /// Run twice, so that the second pass reuses the buffers of the first.
    #[test]
    fn stats_pass_in_buffers_equals_the_layer_by_layer_pass() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let cfg = config(Some(Norm::CrossNorm(CrossNormConfig::default())), true);
        let mut fast = Mlp::<f32>::new(&cfg, &mut rng);
        let mut slow = fast.clone();
        let mut scratch = EvalScratch::default();
        for round in 0..2 {
            let big = Mat::<f32>::from_fn(64, 3, |i, j| {
                ((i * 7 + j * 5 + round) % 11) as f32 * 0.3 - 1.4
            });
            let small =
                Mat::<f32>::from_fn(8, 3, |i, j| ((i * 3 + j + round) % 5) as f32 * 0.5 - 1.0);
            fast.forward_stats_with(big.as_ref(), &mut scratch);
            let mut h = big.clone();
            for layer in slow.layers.iter_mut() {
                h = match layer {
                    Layer::CrossNorm(cn) => cn.forward_stats(h.as_ref()),
                    other => other.forward_eval(h.as_ref()),
                };
            }
            let (yf, ys) = (
                fast.forward_train(small.as_ref()),
                slow.forward_train(small.as_ref()),
            );
            let g = Mat::<f32>::from_fn(8, 1, |i, _| i as f32 - 3.5);
            let (gf, gs) = (fast.backward(g.as_ref()), slow.backward(g.as_ref()));
            let bits = |m: &Mat<f32>| -> Vec<u32> {
                (0..m.ncols())
                    .flat_map(|j| (0..m.nrows()).map(move |i| (i, j)))
                    .map(|(i, j)| m[(i, j)].to_bits())
                    .collect()
            };
            assert_eq!(bits(&yf), bits(&ys), "round {round}: output");
            assert_eq!(bits(&gf), bits(&gs), "round {round}: input gradient");
            for (a, b) in fast.layers.iter().zip(&slow.layers) {
                if let (Layer::CrossNorm(a), Layer::CrossNorm(b)) = (a, b) {
                    assert_eq!(a.running_mean(), b.running_mean());
                    assert_eq!(a.running_var(), b.running_var());
                }
            }
        }
    }
}
