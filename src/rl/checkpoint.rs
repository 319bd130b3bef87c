//! Resumable checkpoints: one file, `checkpoint.bin`, written atomically (temporary
//! name, fsync, rename), so a crash or a full disk leaves the previous checkpoint
//! intact.
//!
//! Layout: the magic `CNCKPT02`, the length of a JSON header as a little-endian u64,
//! the JSON header (the [`TrainState`](super::train::TrainState): settings, networks,
//! optimizer and normalizer state, RNG positions, counters, evaluations, the log row in
//! progress), then the replay buffer's five arrays as raw little-endian f32 in storage
//! order (obs, action, reward, next_obs, not_done), their lengths given by the header's
//! buffer metadata, and last the CRC-32 (IEEE, little-endian u32) of every byte before
//! it. The checksum is verified over the whole file before anything in it is used, so
//! a flipped bit, an edited digit, a truncation or a trailing byte is an error naming
//! the file, never a silently different run (CRC-32 detects every error burst of up to
//! 32 bits, so every single-byte corruption). The buffer is restored row by row in
//! storage order with the ring position of the original, so it samples exactly as the
//! saved one.
//!
//! Checkpoints of the first format (`CNCKPT01`, no checksum) are refused.

use std::fs::{self, File};
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::Path;

use anyhow::{bail, Context, Result};
use serde::{de::DeserializeOwned, Serialize};

use super::buffer::{BufferMeta, ReplayBuffer};

pub const FILE: &str = "checkpoint.bin";
const MAGIC: &[u8; 8] = b"CNCKPT02";
/// The magic of the first format, which had no checksum.
const MAGIC_V1: &[u8; 8] = b"CNCKPT01";
/// Magic, header length, checksum.
const FIXED_BYTES: u64 = 8 + 8 + 4;

/// A writer that feeds every byte it passes on into a CRC-32.
struct Crc<W> {
    inner: W,
    hasher: crc32fast::Hasher,
}

impl<W: Write> Write for Crc<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hasher.update(&buf[..n]);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// Writes `header` and `buffer` to `dir/checkpoint.bin` atomically.
pub fn save<H: Serialize>(dir: &Path, header: &H, buffer: &ReplayBuffer) -> Result<()> {
    let path = dir.join(FILE);
    let tmp = dir.join(format!(".{FILE}.tmp-{}", std::process::id()));
    let json = serde_json::to_vec(&(header, buffer.meta()))
        .context("checkpoint: cannot serialize the training state")?;
    let result = (|| -> std::io::Result<()> {
        let mut w = Crc {
            inner: BufWriter::with_capacity(1 << 20, File::create(&tmp)?),
            hasher: crc32fast::Hasher::new(),
        };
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
        let Crc { mut inner, hasher } = w;
        inner.write_all(&hasher.finalize().to_le_bytes())?;
        let f = inner.into_inner().map_err(|e| e.into_error())?;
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

/// Checks the magic and the checksum of the open checkpoint `file` (`size` bytes),
/// reading it once; leaves the position anywhere.
fn verify(path: &Path, file: &mut File, size: u64) -> Result<()> {
    let mut r = BufReader::with_capacity(1 << 20, &mut *file);
    let mut magic = [0u8; 8];
    if size < 8 || r.read_exact(&mut magic).is_err() {
        bail!(
            "{}: truncated or not a crossnorm checkpoint ({size} bytes)",
            path.display()
        );
    }
    if &magic == MAGIC_V1 {
        bail!(
            "{}: written by an older build of crossnorm and has no checksum, so it cannot \
             be checked; start the run again (a new --out) with this build",
            path.display()
        );
    }
    if &magic != MAGIC {
        bail!(
            "{}: not a crossnorm checkpoint (bad magic {:?}, expected {:?})",
            path.display(),
            String::from_utf8_lossy(&magic),
            String::from_utf8_lossy(MAGIC)
        );
    }
    if size < FIXED_BYTES {
        bail!(
            "{}: truncated checkpoint ({size} bytes, expected at least {FIXED_BYTES})",
            path.display()
        );
    }
    let mut hasher = crc32fast::Hasher::new();
    hasher.update(&magic);
    let mut left = size - 4 - 8;
    let mut chunk = vec![0u8; 1 << 20];
    while left > 0 {
        let n = left.min(chunk.len() as u64) as usize;
        r.read_exact(&mut chunk[..n])
            .with_context(|| format!("{}: cannot read checkpoint", path.display()))?;
        hasher.update(&chunk[..n]);
        left -= n as u64;
    }
    let mut stored = [0u8; 4];
    r.read_exact(&mut stored)
        .with_context(|| format!("{}: cannot read checkpoint", path.display()))?;
    let (stored, computed) = (u32::from_le_bytes(stored), hasher.finalize());
    if stored != computed {
        bail!(
            "{}: checksum mismatch (stored {stored:08x}, computed {computed:08x}): the \
             checkpoint is corrupt or truncated; nothing was used",
            path.display()
        );
    }
    Ok(())
}

/// Reads `dir/checkpoint.bin`: the header and the replay buffer, after verifying the
/// whole file's checksum.
pub fn load<H: DeserializeOwned>(dir: &Path) -> Result<(H, ReplayBuffer)> {
    let path = dir.join(FILE);
    let mut file =
        File::open(&path).with_context(|| format!("{}: cannot open checkpoint", path.display()))?;
    let size = file
        .metadata()
        .with_context(|| format!("{}: cannot open checkpoint", path.display()))?
        .len();
    verify(&path, &mut file, size)?;
    file.seek(SeekFrom::Start(8))
        .with_context(|| format!("{}: cannot read checkpoint", path.display()))?;
    let mut r = BufReader::with_capacity(1 << 20, file);
    let ctx = || format!("{}: cannot read checkpoint", path.display());
    let mut len = [0u8; 8];
    r.read_exact(&mut len).with_context(ctx)?;
    let len = u64::from_le_bytes(len);
    let Some(data_bytes) = (size - FIXED_BYTES).checked_sub(len) else {
        bail!(
            "{}: header length {len} exceeds the file's {size} bytes",
            path.display()
        );
    };
    let mut json = vec![0u8; len as usize];
    r.read_exact(&mut json).with_context(ctx)?;
    let (header, meta): (H, BufferMeta) = serde_json::from_slice(&json).with_context(|| {
        format!(
            "{}: header does not match this crossnorm version",
            path.display()
        )
    })?;
    let (o, a, n) = (meta.obs_dim, meta.action_dim, meta.len);
    if n > meta.capacity
        || meta.position >= meta.capacity.max(1)
        || meta.capacity == 0
        || meta.capacity > crate::limits::MAX_BUFFER_CAPACITY
        || o == 0
    {
        bail!(
            "{}: buffer metadata inconsistent (obs {o}, len {n}, capacity {}, position {})",
            path.display(),
            meta.capacity,
            meta.position
        );
    }
    let row_bytes = (2 * o as u128 + a as u128 + 2) * 4;
    if n as u128 * row_bytes != data_bytes as u128 {
        bail!(
            "{}: {data_bytes} bytes of buffer data, expected {} for {n} rows of obs {o}, action {a}",
            path.display(),
            n as u128 * row_bytes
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
    let mut buffer = ReplayBuffer::try_new(o, a, meta.capacity)
        .with_context(|| format!("{}: the checkpoint's buffer", path.display()))?;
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
