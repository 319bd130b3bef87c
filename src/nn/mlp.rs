//! A sequential network of [`Module`]s, with a builder for the MLPs of the agents.

use super::{
    copy_of, BatchNorm1d, BatchNormConfig, CrossNorm, CrossNormConfig, Float, Layer, LayerNorm,
    LayerNormConfig, Linear, Mode, Relu, Tanh,
};
use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

/// One layer of an [`Mlp`]. An enum rather than `Box<dyn Layer>` so that a whole network
/// (de)serializes with serde for checkpoints.
// The normalization variants carry their caches inline; networks hold a handful of layers
// in a Vec, so the variant size difference costs nothing worth a Box.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(bound = "T: Float")]
pub enum Module<T> {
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
            Module::Linear($layer) => $body,
            Module::Relu($layer) => $body,
            Module::Tanh($layer) => $body,
            Module::BatchNorm($layer) => $body,
            Module::LayerNorm($layer) => $body,
            Module::CrossNorm($layer) => $body,
        }
    };
}

impl<T: Float> Layer<T> for Module<T> {
    fn forward(&mut self, x: MatRef<'_, T>, mode: Mode) -> Mat<T> {
        dispatch!(self, l => l.forward(x, mode))
    }
    fn forward_eval(&self, x: MatRef<'_, T>) -> Mat<T> {
        dispatch!(self, l => l.forward_eval(x))
    }
    fn backward(&mut self, grad_out: MatRef<'_, T>) -> Mat<T> {
        dispatch!(self, l => l.backward(grad_out))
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

/// A sequential network. Train-mode passes cache what backward needs in each layer.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(bound = "T: Float")]
pub struct Mlp<T> {
    layers: Vec<Module<T>>,
}

impl<T: Float> Mlp<T> {
    /// A network of the given layers.
    pub fn from_layers(layers: Vec<Module<T>>) -> Self {
        Self { layers }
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
            Norm::BatchNorm(c) => Module::BatchNorm(BatchNorm1d::new(features, c)),
            Norm::LayerNorm(c) => Module::LayerNorm(LayerNorm::new(features, c)),
            Norm::CrossNorm(c) => Module::CrossNorm(CrossNorm::new(features, c)),
        };
        let activation = |a: Activation| match a {
            Activation::Relu => Module::Relu(Relu::new()),
            Activation::Tanh => Module::Tanh(Tanh::new()),
        };
        let mut layers = Vec::new();
        if config.norm_input && config.norm.is_some() {
            layers.push(norm(config.sizes[0]));
        }
        let last = config.sizes.len() - 2;
        for (k, pair) in config.sizes.windows(2).enumerate() {
            layers.push(Module::Linear(Linear::new(pair[0], pair[1], rng)));
            if k < last {
                layers.push(activation(config.activation));
                if config.norm.is_some() {
                    layers.push(norm(pair[1]));
                }
            } else if let Some(a) = config.output_activation {
                layers.push(activation(a));
            }
        }
        Self { layers }
    }

    pub fn layers(&self) -> &[Module<T>] {
        &self.layers
    }
    pub fn layers_mut(&mut self) -> &mut [Module<T>] {
        &mut self.layers
    }

    /// Forward through all layers in `mode`, caching for [`Mlp::backward`].
    pub fn forward(&mut self, x: MatRef<'_, T>, mode: Mode) -> Mat<T> {
        let mut layers = self.layers.iter_mut();
        let Some(first) = layers.next() else {
            return copy_of(x);
        };
        let mut h = first.forward(x, mode);
        for layer in layers {
            h = layer.forward(h.as_ref(), mode);
        }
        h
    }

    /// `forward(x, Mode::Train)`; for CrossNorm layers `x` is the batch `[off; on]`.
    pub fn forward_train(&mut self, x: MatRef<'_, T>) -> Mat<T> {
        self.forward(x, Mode::Train)
    }

    /// Inference in eval mode; no caching, no state change.
    pub fn forward_eval(&self, x: MatRef<'_, T>) -> Mat<T> {
        self.forward_eval_prefix(x, self.layers.len())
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
    /// batch `x = [off; on]` through the network, each CrossNorm layer computing, holding
    /// and applying its statistics ([`CrossNorm::forward_stats`]); the next
    /// [`Mlp::forward_train`] — on the training batch — normalizes with them. Other layers
    /// act as in eval mode (Linear, activations and LayerNorm are the same in both modes).
    ///
    /// Panics on BatchNorm layers: use CrossNorm with α = ½ for BatchNorm with a
    /// statistics pass.
    pub fn forward_stats(&mut self, x: MatRef<'_, T>) -> Mat<T> {
        let mut h = copy_of(x);
        for layer in &mut self.layers {
            h = match layer {
                Module::CrossNorm(cn) => cn.forward_stats(h.as_ref()),
                Module::BatchNorm(_) => {
                    panic!("Mlp::forward_stats: BatchNorm layers have no statistics pass; use CrossNorm with alpha 0.5")
                }
                other => other.forward_eval(h.as_ref()),
            };
        }
        h
    }

    /// Backward through all layers from dL/d(output); returns dL/d(input) and accumulates
    /// every parameter gradient.
    pub fn backward(&mut self, grad_out: MatRef<'_, T>) -> Mat<T> {
        let mut layers = self.layers.iter_mut().rev();
        let Some(last) = layers.next() else {
            return copy_of(grad_out);
        };
        let mut g = last.backward(grad_out);
        for layer in layers {
            g = layer.backward(g.as_ref());
        }
        g
    }

    pub fn zero_grad(&mut self) {
        self.layers.iter_mut().for_each(Layer::zero_grad);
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
    fn zip_layers(&mut self, source: &Self, mut f: impl FnMut(&mut Module<T>, &Module<T>)) {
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
                Module::Linear(_) => "lin",
                Module::Relu(_) => "relu",
                Module::CrossNorm(_) => "cn",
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
        let Module::CrossNorm(cn) = &back.layers()[0] else {
            panic!("first layer is CrossNorm")
        };
        assert_eq!(cn.steps(), 1);
    }
}
