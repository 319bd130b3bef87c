//! The replay buffer: a ring of transitions `(s, a, r, s', not_done)` in `f32`,
//! sampled uniformly with replacement (as Fujimoto's `ReplayBuffer.sample`).
//!
//! `not_done` is 0 only on true termination, so that the TD target
//! `r + γ · not_done · Q(s', π(s'))` still bootstraps through a time-limit truncation
//! (the stored `s'` is then the real final observation, see [`crate::env::Step`]).
//!
//! Memory: one row per transition holding `2·obs_dim + action_dim + 2` floats, no other
//! copy. A 1M-transition Walker2d buffer (obs 17, action 6) is
//! (2·17 + 6 + 2) · 4 B = 168 B per transition, **168 MB (160.2 MiB)** in all. The
//! full capacity is reserved up front, so the storage never reallocates (no transient
//! second copy while filling); untouched reserved pages are not resident.
//!
//! On disk (`save` / `load`) a buffer is a directory of five float32 `.npy` files of
//! shape `[n, width]` (`obs.npy`, `action.npy`, `reward.npy` `[n, 1]`, `next_obs.npy`,
//! `not_done.npy` `[n, 1]`), rows in storage order, plus `buffer.json` ([`BufferMeta`]:
//! capacity and ring position) so that a reloaded buffer overwrites and samples exactly
//! as the saved one would. Arrays without `buffer.json` (made by another tool) load too.

use std::fs;
use std::path::{Path, PathBuf};

use ndarray::{Array2, ArrayView2};
use rand::Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::env::Step;

/// The usual capacity: every transition of a 1M-step run is kept.
pub const DEFAULT_CAPACITY: usize = 1_000_000;

/// File holding [`BufferMeta`] next to the arrays.
pub const META_FILE: &str = "buffer.json";

/// Why a buffer could not be saved or loaded. Messages name the file, the field and
/// the offending value.
#[derive(Debug, Error)]
pub enum BufferError {
    #[error("{}: {field}: {reason}", path.display())]
    Invalid {
        path: PathBuf,
        field: &'static str,
        reason: String,
    },
    #[error("{}: {during}: {source}", path.display())]
    Io {
        path: PathBuf,
        during: &'static str,
        source: std::io::Error,
    },
    /// From [`crate::io::write_atomic`], whose message already names the file.
    #[error("{0:#}")]
    Write(anyhow::Error),
    /// [`ReplayBuffer::try_new`] could not reserve the storage.
    #[error(
        "cannot reserve {bytes} bytes for a replay buffer of {capacity} transitions: {reason}"
    )]
    Reserve {
        bytes: u128,
        capacity: usize,
        reason: String,
    },
}

/// Everything about a buffer except its rows: what a checkpoint records so that a
/// restored buffer continues exactly (same capacity, same next slot to overwrite).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BufferMeta {
    pub obs_dim: usize,
    pub action_dim: usize,
    pub capacity: usize,
    /// Stored transitions, `≤ capacity`.
    pub len: usize,
    /// The row the next `push` writes: `len` until the ring is full, then the oldest row.
    pub position: usize,
}

/// A ring buffer of transitions; row `i` of every array is one transition.
///
/// Serializes (serde) as its [`BufferMeta`] fields plus the five arrays, flattened
/// row-major; deserializing validates lengths like [`ReplayBuffer::load`].
///
/// Deliberately not `Clone`: a clone's storage would not keep the reserved capacity.
#[derive(Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "UncheckedBuffer")]
pub struct ReplayBuffer {
    obs_dim: usize,
    action_dim: usize,
    capacity: usize,
    position: usize,
    /// Each holds `len` rows; its allocation is reserved for `capacity` rows.
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    not_done: Vec<f32>,
}

/// A sampled minibatch, row-major, allocated once by the caller and refilled by
/// [`ReplayBuffer::sample`] every update.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    pub size: usize,
    pub obs: Vec<f32>,
    pub action: Vec<f32>,
    /// `[size]`, one reward per row.
    pub reward: Vec<f32>,
    pub next_obs: Vec<f32>,
    /// `[size]`, 0.0 where the transition terminated, else 1.0.
    pub not_done: Vec<f32>,
}

impl Batch {
    pub fn new(size: usize, obs_dim: usize, action_dim: usize) -> Self {
        Self {
            size,
            obs: vec![0.0; size * obs_dim],
            action: vec![0.0; size * action_dim],
            reward: vec![0.0; size],
            next_obs: vec![0.0; size * obs_dim],
            not_done: vec![0.0; size],
        }
    }
}

/// One stored transition, borrowed from the buffer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition<'a> {
    pub obs: &'a [f32],
    pub action: &'a [f32],
    pub reward: f32,
    pub next_obs: &'a [f32],
    pub not_done: f32,
}

impl ReplayBuffer {
    /// An empty buffer for `capacity` transitions (panics if `capacity` or `obs_dim` is 0).
    #[track_caller]
    pub fn new(obs_dim: usize, action_dim: usize, capacity: usize) -> Self {
        assert!(capacity > 0, "replay buffer capacity must be positive");
        assert!(obs_dim > 0, "replay buffer obs_dim must be positive");
        Self {
            obs_dim,
            action_dim,
            capacity,
            position: 0,
            obs: Vec::with_capacity(capacity * obs_dim),
            action: Vec::with_capacity(capacity * action_dim),
            reward: Vec::with_capacity(capacity),
            next_obs: Vec::with_capacity(capacity * obs_dim),
            not_done: Vec::with_capacity(capacity),
        }
    }

    /// Bytes that a buffer of `capacity` transitions of these widths reserves:
    /// `capacity × (2·obs_dim + action_dim + 2) × 4`.
    pub fn bytes_for(obs_dim: usize, action_dim: usize, capacity: usize) -> u128 {
        capacity as u128 * (2 * obs_dim as u128 + action_dim as u128 + 2) * 4
    }

    /// [`ReplayBuffer::new`] whose reservation failing (too little memory, or the
    /// kernel refusing to overcommit) is an error instead of an abort. The storage is
    /// the same: each array reserved for exactly `capacity` rows.
    pub fn try_new(
        obs_dim: usize,
        action_dim: usize,
        capacity: usize,
    ) -> Result<Self, BufferError> {
        let bytes = Self::bytes_for(obs_dim, action_dim, capacity);
        let fail = |reason: String| BufferError::Reserve {
            bytes,
            capacity,
            reason,
        };
        if capacity == 0 || obs_dim == 0 {
            return Err(fail("capacity and obs_dim must be positive".into()));
        }
        let mut arrays: [Vec<f32>; 5] = Default::default();
        for (v, width) in arrays.iter_mut().zip([obs_dim, action_dim, 1, obs_dim, 1]) {
            let n = capacity
                .checked_mul(width)
                .ok_or_else(|| fail("the size overflows".into()))?;
            v.try_reserve_exact(n).map_err(|e| fail(e.to_string()))?;
        }
        let [obs, action, reward, next_obs, not_done] = arrays;
        Ok(Self {
            obs_dim,
            action_dim,
            capacity,
            position: 0,
            obs,
            action,
            reward,
            next_obs,
            not_done,
        })
    }

    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    pub fn len(&self) -> usize {
        self.reward.len()
    }

    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }

    pub fn meta(&self) -> BufferMeta {
        BufferMeta {
            obs_dim: self.obs_dim,
            action_dim: self.action_dim,
            capacity: self.capacity,
            len: self.len(),
            position: self.position,
        }
    }

    /// Store a transition, overwriting the oldest once full. `terminated` is the env's
    /// `terminated` flag only, never `terminated || truncated` (see the module docs).
    #[track_caller]
    pub fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
    ) {
        assert_eq!(
            obs.len(),
            self.obs_dim,
            "push: obs has {} entries, expected {}",
            obs.len(),
            self.obs_dim
        );
        assert_eq!(
            action.len(),
            self.action_dim,
            "push: action has {} entries, expected {}",
            action.len(),
            self.action_dim
        );
        assert_eq!(
            next_obs.len(),
            self.obs_dim,
            "push: next_obs has {} entries, expected {}",
            next_obs.len(),
            self.obs_dim
        );
        let not_done = if terminated { 0.0 } else { 1.0 };
        let i = self.position;
        if self.len() < self.capacity {
            // Filling: appending stays within the reserved allocation.
            self.obs.extend_from_slice(obs);
            self.action.extend_from_slice(action);
            self.reward.push(reward);
            self.next_obs.extend_from_slice(next_obs);
            self.not_done.push(not_done);
        } else {
            self.obs[i * self.obs_dim..(i + 1) * self.obs_dim].copy_from_slice(obs);
            self.action[i * self.action_dim..(i + 1) * self.action_dim].copy_from_slice(action);
            self.reward[i] = reward;
            self.next_obs[i * self.obs_dim..(i + 1) * self.obs_dim].copy_from_slice(next_obs);
            self.not_done[i] = not_done;
        }
        self.position = (i + 1) % self.capacity;
    }

    /// [`ReplayBuffer::push`] for the step taken from `obs` with `action`.
    #[track_caller]
    pub fn push_step(&mut self, obs: &[f32], action: &[f32], step: &Step) {
        self.push(obs, action, step.reward as f32, &step.obs, step.terminated);
    }

    /// Row `index` in storage order (panics if `index ≥ len`).
    #[track_caller]
    pub fn transition(&self, index: usize) -> Transition<'_> {
        assert!(
            index < self.len(),
            "transition {index} out of range for a buffer of {}",
            self.len()
        );
        let (o, a) = (self.obs_dim, self.action_dim);
        Transition {
            obs: &self.obs[index * o..(index + 1) * o],
            action: &self.action[index * a..(index + 1) * a],
            reward: self.reward[index],
            next_obs: &self.next_obs[index * o..(index + 1) * o],
            not_done: self.not_done[index],
        }
    }

    /// All stored observations, `[len, obs_dim]` row-major, storage order.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }

    /// All stored actions, `[len, action_dim]`.
    pub fn actions(&self) -> &[f32] {
        &self.action
    }

    /// All stored rewards, `[len]`.
    pub fn rewards(&self) -> &[f32] {
        &self.reward
    }

    /// All stored next observations, `[len, obs_dim]`.
    pub fn next_obs(&self) -> &[f32] {
        &self.next_obs
    }

    /// All stored not-done flags, `[len]`.
    pub fn not_done(&self) -> &[f32] {
        &self.not_done
    }

    /// Fill `batch` with `batch.size` transitions drawn uniformly with replacement using
    /// `rng`; the same RNG state gives the same batch. Panics if the buffer is empty or
    /// `batch` was made for other dimensions.
    #[track_caller]
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R, batch: &mut Batch) {
        assert!(!self.is_empty(), "sample from an empty replay buffer");
        let (o, a) = (self.obs_dim, self.action_dim);
        assert!(
            batch.obs.len() == batch.size * o && batch.action.len() == batch.size * a,
            "batch was made for other dimensions than obs {o}, action {a}"
        );
        let len = self.len();
        for row in 0..batch.size {
            let i = rng.random_range(0..len);
            batch.obs[row * o..(row + 1) * o].copy_from_slice(&self.obs[i * o..(i + 1) * o]);
            batch.action[row * a..(row + 1) * a].copy_from_slice(&self.action[i * a..(i + 1) * a]);
            batch.reward[row] = self.reward[i];
            batch.next_obs[row * o..(row + 1) * o]
                .copy_from_slice(&self.next_obs[i * o..(i + 1) * o]);
            batch.not_done[row] = self.not_done[i];
        }
    }

    /// Write the five `.npy` arrays and `buffer.json` into `dir` (created if absent),
    /// each file atomically. `buffer.json` goes last, after the arrays it describes.
    pub fn save(&self, dir: &Path) -> Result<(), BufferError> {
        fs::create_dir_all(dir).map_err(|source| BufferError::Io {
            path: dir.to_path_buf(),
            during: "cannot create directory",
            source,
        })?;
        let n = self.len();
        for (field, width, data) in self.fields() {
            // Encoded from a view of the storage: no copy of the rows besides the bytes.
            let view = ArrayView2::from_shape((n, width), data).expect("storage holds len rows");
            let mut bytes = Vec::with_capacity(128 + data.len() * 4);
            ndarray_npy::WriteNpyExt::write_npy(&view, &mut bytes)
                .expect("writing to a Vec cannot fail");
            crate::io::write_atomic(&dir.join(format!("{field}.npy")), &bytes)
                .map_err(BufferError::Write)?;
        }
        crate::io::write_json(&dir.join(META_FILE), &self.meta()).map_err(BufferError::Write)
    }

    /// Read a buffer written by [`ReplayBuffer::save`] (or five arrays in that layout
    /// from another tool; without `buffer.json` the capacity is
    /// `max(n, DEFAULT_CAPACITY)` and the ring position `n mod capacity`).
    ///
    /// `obs_dim` / `action_dim`, when given, must match the arrays' widths (loading a
    /// Hopper buffer into a Walker2d run is an error, not a crash later).
    pub fn load(
        dir: &Path,
        obs_dim: Option<usize>,
        action_dim: Option<usize>,
    ) -> Result<Self, BufferError> {
        let obs = read_array(dir, "obs")?;
        let action = read_array(dir, "action")?;
        let reward = read_array(dir, "reward")?;
        let next_obs = read_array(dir, "next_obs")?;
        let not_done = read_array(dir, "not_done")?;
        let n = obs.rows;

        let invalid = |field: &'static str, reason: String| BufferError::Invalid {
            path: dir.join(format!("{field}.npy")),
            field,
            reason,
        };
        for (array, expected, what) in [
            (&obs, obs_dim, "the env's observation size"),
            (&action, action_dim, "the env's action size"),
            (&reward, Some(1), "1 ([n, 1])"),
            (&next_obs, Some(obs.width), "the width of obs.npy"),
            (&not_done, Some(1), "1 ([n, 1])"),
        ] {
            if let Some(expected) = expected.filter(|&w| w != array.width) {
                return Err(invalid(
                    array.field,
                    format!("has width {}, expected {expected} ({what})", array.width),
                ));
            }
            if array.rows != n {
                return Err(invalid(
                    array.field,
                    format!("has {} rows, but obs.npy has {n}", array.rows),
                ));
            }
            if let Some((i, v)) = array.data.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(invalid(
                    array.field,
                    format!(
                        "row {} column {} is {v}, expected a finite value",
                        i / array.width.max(1),
                        i % array.width.max(1)
                    ),
                ));
            }
        }
        if obs.width == 0 {
            return Err(invalid(
                "obs",
                "has width 0, expected at least one observation value".into(),
            ));
        }
        if let Some((i, v)) = not_done
            .data
            .iter()
            .enumerate()
            .find(|(_, &v)| v != 0.0 && v != 1.0)
        {
            return Err(invalid(
                "not_done",
                format!("row {i} is {v}, expected 0 (terminated) or 1"),
            ));
        }

        let meta_path = dir.join(META_FILE);
        let meta = match fs::read(&meta_path) {
            Ok(bytes) => {
                let meta: BufferMeta =
                    serde_json::from_slice(&bytes).map_err(|e| BufferError::Invalid {
                        path: meta_path.clone(),
                        field: "buffer meta",
                        reason: format!(
                            "{e}, expected {{obs_dim, action_dim, capacity, len, position}}"
                        ),
                    })?;
                let found = BufferMeta {
                    obs_dim: obs.width,
                    action_dim: action.width,
                    len: n,
                    ..meta
                };
                check_meta(&meta, &found).map_err(|(field, reason)| BufferError::Invalid {
                    path: meta_path.clone(),
                    field,
                    reason,
                })?;
                meta
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                let capacity = n.max(DEFAULT_CAPACITY);
                BufferMeta {
                    obs_dim: obs.width,
                    action_dim: action.width,
                    capacity,
                    len: n,
                    position: n % capacity,
                }
            }
            Err(source) => {
                return Err(BufferError::Io {
                    path: meta_path,
                    during: "cannot read",
                    source,
                })
            }
        };
        Ok(Self::from_parts(
            meta,
            obs.data,
            action.data,
            reward.data,
            next_obs.data,
            not_done.data,
        ))
    }

    /// Assemble a validated buffer, reserving the rest of the capacity once.
    fn from_parts(
        meta: BufferMeta,
        obs: Vec<f32>,
        action: Vec<f32>,
        reward: Vec<f32>,
        next_obs: Vec<f32>,
        not_done: Vec<f32>,
    ) -> Self {
        let mut buffer = Self {
            obs_dim: meta.obs_dim,
            action_dim: meta.action_dim,
            capacity: meta.capacity,
            position: meta.position,
            obs,
            action,
            reward,
            next_obs,
            not_done,
        };
        let free = meta.capacity - meta.len;
        buffer.obs.reserve_exact(free * meta.obs_dim);
        buffer.action.reserve_exact(free * meta.action_dim);
        buffer.reward.reserve_exact(free);
        buffer.next_obs.reserve_exact(free * meta.obs_dim);
        buffer.not_done.reserve_exact(free);
        buffer
    }

    fn fields(&self) -> [(&'static str, usize, &[f32]); 5] {
        [
            ("obs", self.obs_dim, &self.obs),
            ("action", self.action_dim, &self.action),
            ("reward", 1, &self.reward),
            ("next_obs", self.obs_dim, &self.next_obs),
            ("not_done", 1, &self.not_done),
        ]
    }
}

/// `meta` as recorded against what the arrays show (`found`: widths and length).
fn check_meta(meta: &BufferMeta, found: &BufferMeta) -> Result<(), (&'static str, String)> {
    for (field, recorded, array, width) in [
        ("obs_dim", meta.obs_dim, "obs.npy", found.obs_dim),
        (
            "action_dim",
            meta.action_dim,
            "action.npy",
            found.action_dim,
        ),
    ] {
        if recorded != width {
            return Err((
                field,
                format!("is {recorded}, but {array} has width {width}"),
            ));
        }
    }
    if meta.len != found.len {
        return Err((
            "len",
            format!("is {}, but the arrays have {} rows", meta.len, found.len),
        ));
    }
    if meta.capacity == 0 || meta.capacity < meta.len {
        return Err((
            "capacity",
            format!(
                "is {}, expected at least len = {} and at least 1",
                meta.capacity, meta.len
            ),
        ));
    }
    let position_ok = if meta.len < meta.capacity {
        meta.position == meta.len
    } else {
        meta.position < meta.capacity
    };
    if !position_ok {
        return Err((
            "position",
            format!(
                "is {}, expected {} (len {}, capacity {})",
                meta.position,
                if meta.len < meta.capacity {
                    format!("{}", meta.len)
                } else {
                    format!("below {}", meta.capacity)
                },
                meta.len,
                meta.capacity
            ),
        ));
    }
    Ok(())
}

struct LoadedArray {
    field: &'static str,
    rows: usize,
    width: usize,
    data: Vec<f32>,
}

fn read_array(dir: &Path, field: &'static str) -> Result<LoadedArray, BufferError> {
    let path = dir.join(format!("{field}.npy"));
    let array: Array2<f32> = ndarray_npy::read_npy(&path).map_err(|e| BufferError::Invalid {
        path: path.clone(),
        field,
        reason: format!("cannot read as a 2-D float32 array: {e}"),
    })?;
    let (rows, width) = array.dim();
    let data = if array.is_standard_layout() {
        array.into_raw_vec_and_offset().0
    } else {
        array.iter().copied().collect()
    };
    Ok(LoadedArray {
        field,
        rows,
        width,
        data,
    })
}

/// The serde form of [`ReplayBuffer`] before its lengths are checked.
#[derive(Deserialize)]
struct UncheckedBuffer {
    obs_dim: usize,
    action_dim: usize,
    capacity: usize,
    position: usize,
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    not_done: Vec<f32>,
}

impl TryFrom<UncheckedBuffer> for ReplayBuffer {
    type Error = String;

    fn try_from(raw: UncheckedBuffer) -> Result<Self, String> {
        let len = raw.reward.len();
        let rows = |field: &str, data: &[f32], width: usize| -> Result<(), String> {
            if data.len() == len * width {
                Ok(())
            } else {
                Err(format!(
                    "replay buffer field {field} has {} values, expected {len} rows × {width}",
                    data.len()
                ))
            }
        };
        rows("obs", &raw.obs, raw.obs_dim)?;
        rows("action", &raw.action, raw.action_dim)?;
        rows("next_obs", &raw.next_obs, raw.obs_dim)?;
        rows("not_done", &raw.not_done, 1)?;
        if raw.obs_dim == 0 {
            return Err("replay buffer field obs_dim is 0, expected at least 1".into());
        }
        let meta = BufferMeta {
            obs_dim: raw.obs_dim,
            action_dim: raw.action_dim,
            capacity: raw.capacity,
            len,
            position: raw.position,
        };
        check_meta(&meta, &meta)
            .map_err(|(field, reason)| format!("replay buffer field {field} {reason}"))?;
        Ok(Self::from_parts(
            meta,
            raw.obs,
            raw.action,
            raw.reward,
            raw.next_obs,
            raw.not_done,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Transition `t` of a synthetic stream: every value encodes `t`, so a row can be
    /// traced back to the push that wrote it.
    fn push_numbered(buffer: &mut ReplayBuffer, t: usize) {
        let v = t as f32;
        let obs: Vec<f32> = (0..buffer.obs_dim()).map(|j| v + 0.01 * j as f32).collect();
        let next: Vec<f32> = obs.iter().map(|x| x + 1.0).collect();
        let action = vec![-v; buffer.action_dim()];
        buffer.push(&obs, &action, 10.0 * v, &next, t.is_multiple_of(3));
    }

    fn filled(obs_dim: usize, action_dim: usize, capacity: usize, pushes: usize) -> ReplayBuffer {
        let mut buffer = ReplayBuffer::new(obs_dim, action_dim, capacity);
        (0..pushes).for_each(|t| push_numbered(&mut buffer, t));
        buffer
    }

    #[test]
    fn ring_overwrites_the_oldest_and_keeps_capacity() {
        let buffer = filled(3, 2, 5, 12);
        assert_eq!(buffer.len(), 5);
        assert_eq!(buffer.meta().position, 12 % 5);
        // Slots hold t = 10, 11, 7, 8, 9 (slot = t mod 5, newest write wins).
        let stored: Vec<f32> = (0..5).map(|i| buffer.transition(i).reward / 10.0).collect();
        assert_eq!(stored, vec![10.0, 11.0, 7.0, 8.0, 9.0]);
        for i in 0..5 {
            let tr = buffer.transition(i);
            let t = tr.reward / 10.0;
            assert_eq!(tr.obs[0], t);
            assert_eq!(tr.next_obs[2], t + 0.02 + 1.0);
            assert_eq!(tr.action, &[-t, -t]);
            assert_eq!(
                tr.not_done,
                if (t as usize).is_multiple_of(3) {
                    0.0
                } else {
                    1.0
                }
            );
        }
        // The reserved allocation is never outgrown.
        assert_eq!(buffer.obs.capacity(), 5 * 3);
    }

    #[test]
    fn truncation_is_not_terminal() {
        let mut buffer = ReplayBuffer::new(1, 1, 4);
        let truncated = Step {
            obs: vec![2.0],
            reward: 1.0,
            terminated: false,
            truncated: true,
        };
        let terminated = Step {
            obs: vec![3.0],
            reward: 1.0,
            terminated: true,
            truncated: false,
        };
        let both = Step {
            obs: vec![4.0],
            reward: 1.0,
            terminated: true,
            truncated: true,
        };
        buffer.push_step(&[1.0], &[0.0], &truncated);
        buffer.push_step(&[1.0], &[0.0], &terminated);
        buffer.push_step(&[1.0], &[0.0], &both);
        assert_eq!(buffer.not_done(), &[1.0, 0.0, 0.0]);
        assert_eq!(buffer.next_obs(), &[2.0, 3.0, 4.0]);
    }

    #[test]
    fn sampling_is_deterministic_by_seed_and_uniform() {
        let buffer = filled(2, 1, 10, 10);
        let mut a = Batch::new(64, 2, 1);
        let mut b = Batch::new(64, 2, 1);
        buffer.sample(&mut ChaCha8Rng::seed_from_u64(7), &mut a);
        buffer.sample(&mut ChaCha8Rng::seed_from_u64(7), &mut b);
        assert_eq!(a, b);
        buffer.sample(&mut ChaCha8Rng::seed_from_u64(8), &mut b);
        assert_ne!(a, b);
        // Rows stay whole: obs, action, reward and next_obs come from the same push.
        for row in 0..a.size {
            let t = a.reward[row] / 10.0;
            assert_eq!(a.obs[2 * row], t);
            assert_eq!(a.action[row], -t);
            assert_eq!(a.next_obs[2 * row + 1], t + 0.01 + 1.0);
        }
        // Uniform: 100k draws over 10 rows, each count within 5 standard deviations.
        let mut big = Batch::new(100_000, 2, 1);
        buffer.sample(&mut ChaCha8Rng::seed_from_u64(1), &mut big);
        let mut counts = [0usize; 10];
        big.reward
            .iter()
            .for_each(|r| counts[(r / 10.0) as usize] += 1);
        let (mean, sd) = (10_000.0, (100_000.0f64 * 0.1 * 0.9).sqrt());
        assert!(
            counts.iter().all(|&c| (c as f64 - mean).abs() < 5.0 * sd),
            "{counts:?}"
        );
    }

    #[test]
    fn save_load_round_trip_keeps_ring_state() {
        let dir = tempfile::tempdir().unwrap();
        let buffer = filled(3, 2, 5, 7);
        buffer.save(dir.path()).unwrap();
        let loaded = ReplayBuffer::load(dir.path(), Some(3), Some(2)).unwrap();
        assert_eq!(loaded, buffer);
        assert_eq!(loaded.meta(), buffer.meta());
        // Continues identically: same slot overwritten, same samples.
        let (mut a, mut b) = (buffer, loaded);
        push_numbered(&mut a, 7);
        push_numbered(&mut b, 7);
        assert_eq!(a, b);
        let (mut ba, mut bb) = (Batch::new(8, 3, 2), Batch::new(8, 3, 2));
        a.sample(&mut ChaCha8Rng::seed_from_u64(3), &mut ba);
        b.sample(&mut ChaCha8Rng::seed_from_u64(3), &mut bb);
        assert_eq!(ba, bb);
    }

    #[test]
    fn saved_arrays_are_plain_float32_npy() {
        let dir = tempfile::tempdir().unwrap();
        let buffer = filled(4, 3, 10, 6);
        buffer.save(dir.path()).unwrap();
        let obs: Array2<f32> = ndarray_npy::read_npy(dir.path().join("obs.npy")).unwrap();
        let action: Array2<f32> = ndarray_npy::read_npy(dir.path().join("action.npy")).unwrap();
        let reward: Array2<f32> = ndarray_npy::read_npy(dir.path().join("reward.npy")).unwrap();
        let next_obs: Array2<f32> = ndarray_npy::read_npy(dir.path().join("next_obs.npy")).unwrap();
        let not_done: Array2<f32> = ndarray_npy::read_npy(dir.path().join("not_done.npy")).unwrap();
        assert_eq!(
            (
                obs.dim(),
                action.dim(),
                reward.dim(),
                next_obs.dim(),
                not_done.dim()
            ),
            ((6, 4), (6, 3), (6, 1), (6, 4), (6, 1))
        );
        assert_eq!(obs[[5, 1]], 5.01);
        assert_eq!(reward[[4, 0]], 40.0);
        assert_eq!(
            not_done.column(0).to_vec(),
            vec![0.0, 1.0, 1.0, 0.0, 1.0, 1.0]
        );
        // No temporary files left behind.
        let mut names: Vec<String> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        assert_eq!(
            names,
            [
                "action.npy",
                "buffer.json",
                "next_obs.npy",
                "not_done.npy",
                "obs.npy",
                "reward.npy"
            ]
        );
    }

    #[test]
    fn arrays_without_meta_load_with_default_capacity() {
        let dir = tempfile::tempdir().unwrap();
        filled(2, 1, 10, 4).save(dir.path()).unwrap();
        fs::remove_file(dir.path().join(META_FILE)).unwrap();
        let loaded = ReplayBuffer::load(dir.path(), None, None).unwrap();
        assert_eq!(
            loaded.meta(),
            BufferMeta {
                obs_dim: 2,
                action_dim: 1,
                capacity: DEFAULT_CAPACITY,
                len: 4,
                position: 4
            }
        );
    }

    fn load_error(
        setup: impl FnOnce(&Path),
        obs_dim: Option<usize>,
        action_dim: Option<usize>,
    ) -> String {
        let dir = tempfile::tempdir().unwrap();
        filled(3, 2, 8, 5).save(dir.path()).unwrap();
        setup(dir.path());
        ReplayBuffer::load(dir.path(), obs_dim, action_dim)
            .unwrap_err()
            .to_string()
    }

    fn write_f32(path: &Path, rows: usize, cols: usize, data: &[f32]) {
        fs::write(path, crate::io::npy_f32_2d(rows, cols, data)).unwrap();
    }

    #[test]
    fn load_errors_name_file_field_and_value() {
        let e = load_error(|_| {}, Some(17), Some(2));
        assert!(e.contains("obs.npy: obs: has width 3, expected 17"), "{e}");

        let e = load_error(|_| {}, Some(3), Some(6));
        assert!(
            e.contains("action.npy: action: has width 2, expected 6"),
            "{e}"
        );

        let e = load_error(
            |d| fs::remove_file(d.join("next_obs.npy")).unwrap(),
            None,
            None,
        );
        assert!(e.contains("next_obs.npy: next_obs: cannot read"), "{e}");

        let e = load_error(
            |d| write_f32(&d.join("reward.npy"), 4, 1, &[0.0; 4]),
            None,
            None,
        );
        assert!(
            e.contains("reward.npy: reward: has 4 rows, but obs.npy has 5"),
            "{e}"
        );

        let e = load_error(
            |d| write_f32(&d.join("reward.npy"), 5, 2, &[0.0; 10]),
            None,
            None,
        );
        assert!(
            e.contains("reward.npy: reward: has width 2, expected 1"),
            "{e}"
        );

        let e = load_error(
            |d| write_f32(&d.join("not_done.npy"), 5, 1, &[1.0, 1.0, 0.5, 1.0, 0.0]),
            None,
            None,
        );
        assert!(e.contains("not_done.npy: not_done: row 2 is 0.5"), "{e}");

        let mut bad = vec![0.0f32; 15];
        bad[7] = f32::NAN;
        let e = load_error(
            |d| write_f32(&d.join("next_obs.npy"), 5, 3, &bad),
            None,
            None,
        );
        assert!(
            e.contains("next_obs.npy: next_obs: row 2 column 1 is NaN"),
            "{e}"
        );

        let e = load_error(
            |d| fs::write(d.join("obs.npy"), crate::io::npy_f64_2d(5, 3, &[0.0; 15])).unwrap(),
            None,
            None,
        );
        assert!(
            e.contains("obs.npy: obs: cannot read as a 2-D float32 array"),
            "{e}"
        );

        let e = load_error(
            |d| {
                fs::write(
                    d.join(META_FILE),
                    r#"{"obs_dim":3,"action_dim":2,"capacity":4,"len":5,"position":0}"#,
                )
                .unwrap()
            },
            None,
            None,
        );
        assert!(e.contains("buffer.json: capacity: is 4"), "{e}");
    }

    #[test]
    fn serde_round_trip_validates() {
        let buffer = filled(2, 2, 4, 6);
        let json = serde_json::to_string(&buffer).unwrap();
        let back: ReplayBuffer = serde_json::from_str(&json).unwrap();
        assert_eq!(back, buffer);
        let broken = json.replace("\"obs_dim\":2", "\"obs_dim\":3");
        let e = serde_json::from_str::<ReplayBuffer>(&broken)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("field obs has 8 values, expected 4 rows × 3"),
            "{e}"
        );
    }
}
