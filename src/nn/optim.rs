//! First-order optimizers with PyTorch's update rules and per-tensor state.
//!
//! State is keyed by the position ("slot") of a tensor in the sequence passed to
//! [`Optimizer::step`], so always pass the same tensors in the same order (e.g.
//! `opt.step(q1.tensors_mut().chain(q2.tensors_mut()))`). Optimizers are serde-serializable
//! for checkpoints.

use super::Float;
use serde::{Deserialize, Serialize};

/// A first-order optimizer.
pub trait Optimizer<T: Float> {
    /// Updates `params` from `grads`, using and advancing the state of `slot`.
    fn update(&mut self, slot: usize, params: &mut [T], grads: &[T]);

    /// One optimization step: tensor k of `tensors` (parameters, gradients) is updated
    /// with the state of slot k.
    fn step<'a, I>(&mut self, tensors: I)
    where
        I: IntoIterator<Item = (&'a mut [T], &'a [T])>,
        T: 'a,
        Self: Sized,
    {
        for (slot, (params, grads)) in tensors.into_iter().enumerate() {
            self.update(slot, params, grads);
        }
    }

    fn learning_rate(&self) -> f64;
    fn set_learning_rate(&mut self, lr: f64);
}

/// The per-tensor state of an optimizer with settings `C`.
trait SlotState<C> {
    /// The state of a tensor of `len` parameters before its first update.
    fn zeroed(config: &C, len: usize) -> Self;
    /// The number of parameters the state is for.
    fn state_len(&self) -> usize;
}

/// The state of `slot` for a tensor `params` with gradients `grads`, created (zeroed) on
/// first use; `optimizer` names the optimizer in the messages of the length checks.
#[track_caller]
fn slot_state<'s, T, C, S: SlotState<C>>(
    optimizer: &str,
    config: &C,
    slots: &'s mut Vec<S>,
    slot: usize,
    params: &[T],
    grads: &[T],
) -> &'s mut S {
    let len = params.len();
    assert!(
        len == grads.len(),
        "{optimizer}: {len} parameters but {} gradients",
        grads.len()
    );
    assert!(
        slot <= slots.len(),
        "optimizer slot {slot} used before slot {}",
        slots.len()
    );
    if slot == slots.len() {
        slots.push(S::zeroed(config, len));
    }
    let state = &mut slots[slot];
    assert!(
        state.state_len() == len,
        "optimizer slot {slot} holds state for {} parameters, got a tensor of {len}",
        state.state_len()
    );
    state
}

/// Applies `f(θᵢ, gᵢ, aᵢ, bᵢ)` for every i, vectorized with the widest SIMD the CPU has
/// ([`super::widest_simd`]: the same bits as the plain loop).
fn elementwise<T: Float>(
    params: &mut [T],
    grads: &[T],
    a: &mut [T],
    b: &mut [T],
    f: impl Fn(&mut T, T, &mut T, &mut T) + Copy,
) {
    let n = params.len();
    assert!(grads.len() == n && a.len() == n && b.len() == n);
    // The loop takes its slices and `f` by value: captured by reference, the scalars
    // `f` reads could alias the stores, and the loop stays scalar.
    #[inline(always)]
    fn run<T: Float>(
        p: &mut [T],
        g: &[T],
        a: &mut [T],
        b: &mut [T],
        f: impl Fn(&mut T, T, &mut T, &mut T),
    ) {
        let n = p.len();
        let (g, a, b) = (&g[..n], &mut a[..n], &mut b[..n]);
        for i in 0..n {
            f(&mut p[i], g[i], &mut a[i], &mut b[i]);
        }
    }
    super::widest_simd(
        #[inline(always)]
        move || run(params, grads, a, b, f),
    )
}

/// Settings of [`Adam`]; `Default` is `torch.optim.Adam`'s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    /// PyTorch: 1e-3.
    pub lr: f64,
    /// PyTorch: 0.9.
    pub beta1: f64,
    /// PyTorch: 0.999.
    pub beta2: f64,
    /// PyTorch: 1e-8.
    pub eps: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// Adam (Kingma & Ba 2015) in the order of `torch.optim.Adam` (single-tensor, no weight
/// decay, no amsgrad). For step t = 1, 2, … of a tensor:
///
/// ```text
/// m ← m + (1 − β₁)(g − m)          v ← β₂ v + (1 − β₂) g²
/// bc₁ = 1 − β₁ᵗ,  bc₂ = 1 − β₂ᵗ    (in f64)
/// θ ← θ − (lr/bc₁) · m / (√v / √bc₂ + ε)
/// ```
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(bound = "T: Float")]
pub struct Adam<T> {
    config: AdamConfig,
    slots: Vec<AdamSlot<T>>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(bound = "T: Float")]
struct AdamSlot<T> {
    step: u64,
    exp_avg: Vec<T>,
    exp_avg_sq: Vec<T>,
}

impl<T: Float> SlotState<AdamConfig> for AdamSlot<T> {
    fn zeroed(_: &AdamConfig, len: usize) -> Self {
        Self {
            step: 0,
            exp_avg: vec![T::ZERO; len],
            exp_avg_sq: vec![T::ZERO; len],
        }
    }
    fn state_len(&self) -> usize {
        self.exp_avg.len()
    }
}

impl<T: Float> Adam<T> {
    pub fn new(config: AdamConfig) -> Self {
        Self {
            config,
            slots: Vec::new(),
        }
    }
    pub fn config(&self) -> &AdamConfig {
        &self.config
    }
}

impl<T: Float> Optimizer<T> for Adam<T> {
    fn update(&mut self, slot: usize, params: &mut [T], grads: &[T]) {
        let c = self.config;
        let state = slot_state("Adam", &c, &mut self.slots, slot, params, grads);
        state.step += 1;
        let t = i32::try_from(state.step).unwrap_or(i32::MAX);
        let step_size = T::from_f64(c.lr / (1.0 - c.beta1.powi(t)));
        let bc2_sqrt = T::from_f64((1.0 - c.beta2.powi(t)).sqrt());
        let (w1, beta2, w2, eps) = (
            T::from_f64(1.0 - c.beta1),
            T::from_f64(c.beta2),
            T::from_f64(1.0 - c.beta2),
            T::from_f64(c.eps),
        );
        let (m, v) = (&mut state.exp_avg[..], &mut state.exp_avg_sq[..]);
        let step = move |p: &mut T, g: T, m: &mut T, v: &mut T| {
            *m += w1 * (g - *m);
            *v = beta2 * *v + w2 * g * g;
            let denom = v.sqrt() / bc2_sqrt + eps;
            *p -= step_size * *m / denom;
        };
        elementwise(params, grads, m, v, step);
    }

    fn learning_rate(&self) -> f64 {
        self.config.lr
    }
    fn set_learning_rate(&mut self, lr: f64) {
        self.config.lr = lr;
    }
}

/// Settings of [`RmsProp`]; `Default` is `torch.optim.RMSprop`'s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RmsPropConfig {
    /// PyTorch: 1e-2.
    pub lr: f64,
    /// Smoothing constant of the squared-gradient average. PyTorch: 0.99.
    pub alpha: f64,
    /// Added after the square root. PyTorch: 1e-8.
    pub eps: f64,
    /// PyTorch: 0 (no momentum buffer).
    pub momentum: f64,
    /// Divide by an estimate of the gradient's variance instead of its second moment.
    /// PyTorch: false.
    pub centered: bool,
}

impl Default for RmsPropConfig {
    fn default() -> Self {
        Self {
            lr: 1e-2,
            alpha: 0.99,
            eps: 1e-8,
            momentum: 0.0,
            centered: false,
        }
    }
}

/// RMSprop in the order of `torch.optim.RMSprop` (single-tensor, no weight decay):
///
/// ```text
/// v ← α v + (1 − α) g²
/// centered:  ḡ ← ḡ + (1 − α)(g − ḡ),  a = √(v − ḡ²) + ε;   otherwise a = √v + ε
/// momentum μ > 0:  b ← μ b + g/a,  θ ← θ − lr·b;           otherwise θ ← θ − lr·g/a
/// ```
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(bound = "T: Float")]
pub struct RmsProp<T> {
    config: RmsPropConfig,
    slots: Vec<RmsPropSlot<T>>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(bound = "T: Float")]
struct RmsPropSlot<T> {
    square_avg: Vec<T>,
    /// Empty unless `centered`.
    grad_avg: Vec<T>,
    /// Empty unless `momentum > 0`.
    momentum_buffer: Vec<T>,
}

impl<T: Float> SlotState<RmsPropConfig> for RmsPropSlot<T> {
    fn zeroed(c: &RmsPropConfig, len: usize) -> Self {
        let zeroed_if = |on: bool| if on { vec![T::ZERO; len] } else { Vec::new() };
        Self {
            square_avg: vec![T::ZERO; len],
            grad_avg: zeroed_if(c.centered),
            momentum_buffer: zeroed_if(c.momentum > 0.0),
        }
    }
    fn state_len(&self) -> usize {
        self.square_avg.len()
    }
}

impl<T: Float> RmsProp<T> {
    pub fn new(config: RmsPropConfig) -> Self {
        Self {
            config,
            slots: Vec::new(),
        }
    }
    pub fn config(&self) -> &RmsPropConfig {
        &self.config
    }
}

impl<T: Float> Optimizer<T> for RmsProp<T> {
    fn update(&mut self, slot: usize, params: &mut [T], grads: &[T]) {
        let c = self.config;
        let state = slot_state("RmsProp", &c, &mut self.slots, slot, params, grads);
        let (alpha, w, eps, lr, mu) = (
            T::from_f64(c.alpha),
            T::from_f64(1.0 - c.alpha),
            T::from_f64(c.eps),
            T::from_f64(c.lr),
            T::from_f64(c.momentum),
        );
        if !c.centered && c.momentum == 0.0 {
            // The Table 1 setting: the same arithmetic as the general loop below.
            let v = &mut state.square_avg[..];
            let step = move |p: &mut T, g: T, v: &mut T, _: &mut T| {
                *v = alpha * *v + w * g * g;
                let avg = v.sqrt() + eps;
                *p -= lr * g / avg;
            };
            let mut unused = std::mem::take(&mut state.grad_avg);
            unused.resize(params.len(), T::ZERO);
            elementwise(params, grads, v, &mut unused, step);
            unused.clear();
            state.grad_avg = unused;
            return;
        }
        for (i, (p, &g)) in params.iter_mut().zip(grads).enumerate() {
            let v = &mut state.square_avg[i];
            *v = alpha * *v + w * g * g;
            let avg = if c.centered {
                let gbar = &mut state.grad_avg[i];
                *gbar += w * (g - *gbar);
                (*v - *gbar * *gbar).sqrt() + eps
            } else {
                v.sqrt() + eps
            };
            if c.momentum > 0.0 {
                let b = &mut state.momentum_buffer[i];
                *b = mu * *b + g / avg;
                *p -= lr * *b;
            } else {
                *p -= lr * g / avg;
            }
        }
    }

    fn learning_rate(&self) -> f64 {
        self.config.lr
    }
    fn set_learning_rate(&mut self, lr: f64) {
        self.config.lr = lr;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adam_first_step_moves_every_parameter_by_lr() {
        // At t = 1: m = (1 − β₁)g, v = (1 − β₂)g², so m/bc₁ / (√v/√bc₂ + ε) = sign(g)·(1 − O(ε)).
        let mut adam = Adam::<f64>::new(AdamConfig::default());
        let mut p = vec![1.0, -2.0, 0.5];
        adam.update(0, &mut p, &[3.0, -0.01, 1e3]);
        let expected = [1.0 - 1e-3, -2.0 + 1e-3, 0.5 - 1e-3];
        for (a, e) in p.iter().zip(expected) {
            assert!((a - e).abs() < 1e-9, "{a} vs {e}");
        }
    }

    #[test]
    fn state_round_trips_through_serde() {
        let mut opt = RmsProp::<f32>::new(RmsPropConfig {
            momentum: 0.9,
            centered: true,
            ..RmsPropConfig::default()
        });
        let mut p = vec![1.0f32, 2.0];
        opt.update(0, &mut p, &[0.5, -0.5]);
        let mut restored: RmsProp<f32> =
            serde_json::from_str(&serde_json::to_string(&opt).unwrap()).unwrap();
        let mut q = p.clone();
        opt.update(0, &mut p, &[0.1, 0.2]);
        restored.update(0, &mut q, &[0.1, 0.2]);
        assert_eq!(p, q);
    }
}
