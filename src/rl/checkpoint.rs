//! Resumable checkpoints: one file, `checkpoint.bin`, written atomically (temporary
//! name, fsync, rename), so a crash or a full disk leaves the previous checkpoint
//! intact.
//!
//! Layout: the magic `CNCKPT01`, the length of a JSON header as a little-endian u64,
//! the JSON header (the [`TrainState`](super::train::TrainState): settings, networks,
//! optimizer and normalizer state, RNG positions, counters, evaluations), then the
//! replay buffer's five arrays as raw little-endian f32 in storage order
//! (obs, action, reward, next_obs, not_done), their lengths given by the header's
//! buffer metadata. The buffer is restored row by row in storage order with the ring
//! position of the original, so it samples exactly as the saved one.

use std::fs::{self, File};
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::Path;

use anyhow::{bail, Context, Result};
use serde::{de::DeserializeOwned, Serialize};

use super::buffer::{BufferMeta, ReplayBuffer};

pub const FILE: &str = "checkpoint.bin";
const MAGIC: &[u8; 8] = b"CNCKPT01";

/// Writes `header` and `buffer` to `dir/checkpoint.bin` atomically.
pub fn save<H: Serialize>(dir: &Path, header: &H, buffer: &ReplayBuffer) -> Result<()> {
    let path = dir.join(FILE);
    let tmp = dir.join(format!(".{FILE}.tmp-{}", std::process::id()));
    let json = serde_json::to_vec(&(header, buffer.meta()))
        .context("checkpoint: cannot serialize the training state")?;
    let result = (|| -> std::io::Result<()> {
        let mut w = BufWriter::with_capacity(1 << 20, File::create(&tmp)?);
        w.write_all(MAGIC)?;
        w.write_all(&(json.len() as u64).to_le_bytes())?;
        w.write_all(&json)?;
        for data in [
            buffer.obs(),
            buffer.actions(),
            buffer.rewards(),
            buffer.next_obs(),
            buffer.not_done(),
        ] {
            for chunk in data.chunks(1 << 16) {
                let bytes: Vec<u8> = chunk.iter().flat_map(|v| v.to_le_bytes()).collect();
                w.write_all(&bytes)?;
            }
        }
        let f = w.into_inner().map_err(|e| e.into_error())?;
        f.sync_all()?;
        fs::rename(&tmp, &path)
    })();
    if let Err(e) = result {
        let _ = fs::remove_file(&tmp);
        return Err(e).with_context(|| {
            format!(
                "{}: cannot write checkpoint (the previous one, if any, is intact)",
                path.display()
            )
        });
    }
    Ok(())
}

/// Reads `dir/checkpoint.bin`: the header and the replay buffer.
pub fn load<H: DeserializeOwned>(dir: &Path) -> Result<(H, ReplayBuffer)> {
    let path = dir.join(FILE);
    let file =
        File::open(&path).with_context(|| format!("{}: cannot open checkpoint", path.display()))?;
    let mut r = BufReader::with_capacity(1 << 20, file);
    let ctx = || {
        format!(
            "{}: truncated or not a crossnorm checkpoint",
            path.display()
        )
    };
    let mut magic = [0u8; 8];
    r.read_exact(&mut magic).with_context(ctx)?;
    if &magic != MAGIC {
        bail!(
            "{}: not a crossnorm checkpoint (bad magic {:?}, expected {:?})",
            path.display(),
            magic,
            MAGIC
        );
    }
    let mut len = [0u8; 8];
    r.read_exact(&mut len).with_context(ctx)?;
    let mut json = vec![0u8; u64::from_le_bytes(len) as usize];
    r.read_exact(&mut json).with_context(ctx)?;
    let (header, meta): (H, BufferMeta) = serde_json::from_slice(&json).with_context(|| {
        format!(
            "{}: header does not match this crossnorm version",
            path.display()
        )
    })?;
    let (o, a, n) = (meta.obs_dim, meta.action_dim, meta.len);
    if n > meta.capacity || meta.position >= meta.capacity.max(1) || meta.capacity == 0 {
        bail!(
            "{}: buffer metadata inconsistent (len {n}, capacity {}, position {})",
            path.display(),
            meta.capacity,
            meta.position
        );
    }
    let mut read = |count: usize| -> Result<Vec<f32>> {
        let mut bytes = vec![0u8; count * 4];
        r.read_exact(&mut bytes).with_context(ctx)?;
        Ok(bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect())
    };
    let (obs, action, reward, next_obs, not_done) =
        (read(n * o)?, read(n * a)?, read(n)?, read(n * o)?, read(n)?);
    let mut buffer = ReplayBuffer::new(o, a, meta.capacity);
    let push = |buffer: &mut ReplayBuffer, i: usize| {
        buffer.push(
            &obs[i * o..(i + 1) * o],
            &action[i * a..(i + 1) * a],
            reward[i],
            &next_obs[i * o..(i + 1) * o],
            not_done[i] == 0.0,
        )
    };
    for i in 0..n {
        push(&mut buffer, i);
    }
    if n == meta.capacity {
        // The ring is full: re-push rows 0..position (same contents) to move the
        // write position where the saved buffer had it.
        for i in 0..meta.position {
            push(&mut buffer, i);
        }
    }
    debug_assert_eq!(buffer.meta(), meta);
    Ok((header, buffer))
}
