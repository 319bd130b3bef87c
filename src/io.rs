//! File output shared by every command: atomic writes (temporary name, then rename),
//! `.npy` arrays, JSON, and output-directory checks.
//!
//! Every result file is written to `DIR/.NAME.tmp-PID` and renamed onto `DIR/NAME`,
//! so an interrupted run never leaves a half-written result under its final name.
use std::fs;
use std::io::Write;
use std::path::{Component, Path, PathBuf};

use anyhow::{bail, Context, Result};

/// Write `bytes` to `path` atomically: temporary file in the same directory, fsync, rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .with_context(|| format!("{}: not a file path", path.display()))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| -> std::io::Result<()> {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("{}: cannot write", path.display()));
    }
    Ok(())
}

/// Remove the temporary files that a killed writer left in `dir`: names of the form
/// `.NAME.tmp-PID` (what [`write_atomic`] and the checkpoint writer use) whose process
/// PID no longer runs. A live PID's file is another writer's, and is kept. Called by
/// every command before it writes into a directory, so a kill mid-write (or a full
/// disk) leaves nothing behind for long. Errors listing `dir` are ignored (a fresh
/// `--out` does not exist yet).
pub fn remove_stale_temps(dir: &Path) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(pid) = stale_temp_pid(&name.to_string_lossy()) else {
            continue;
        };
        if !process_alive(pid) {
            let path = entry.path();
            // A staging directory ([`Staging`]) or a temporary file.
            let _ = if path.is_dir() {
                fs::remove_dir_all(&path)
            } else {
                fs::remove_file(&path)
            };
        }
    }
}

/// The PID of a temporary name `.NAME.tmp-PID`, else None.
fn stale_temp_pid(name: &str) -> Option<i32> {
    let rest = name.strip_prefix('.')?;
    let (_, pid) = rest.rsplit_once(".tmp-")?;
    if pid.is_empty() || !pid.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    pid.parse().ok()
}

/// Whether a process with this PID exists (signal 0 probes without sending).
fn process_alive(pid: i32) -> bool {
    if pid <= 0 {
        return false;
    }
    if pid as u32 == std::process::id() {
        return true;
    }
    // SAFETY: kill with signal 0 only checks for existence and permission.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Serialize `value` as pretty JSON and write it atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut bytes = serde_json::to_vec_pretty(value)?;
    bytes.push(b'\n');
    write_atomic(path, &bytes)
}

/// Encode a 2-D float64 array (row-major, `rows × cols`) as `.npy` bytes.
pub fn npy_f64_2d(rows: usize, cols: usize, data: &[f64]) -> Vec<u8> {
    npy_2d("npy_f64_2d", rows, cols, data)
}

/// Encode a 1-D float64 array as `.npy` bytes.
pub fn npy_f64_1d(data: &[f64]) -> Vec<u8> {
    let arr = ndarray::Array1::from_vec(data.to_vec());
    let mut out = Vec::new();
    ndarray_npy::WriteNpyExt::write_npy(&arr, &mut out).expect("writing to a Vec cannot fail");
    out
}

/// Encode a 2-D float32 array (row-major) as `.npy` bytes.
pub fn npy_f32_2d(rows: usize, cols: usize, data: &[f32]) -> Vec<u8> {
    npy_2d("npy_f32_2d", rows, cols, data)
}

/// The `.npy` bytes of a row-major `rows × cols` array; `caller` names the public
/// function in the shape assertion.
fn npy_2d<T: ndarray_npy::WritableElement + Clone>(
    caller: &str,
    rows: usize,
    cols: usize,
    data: &[T],
) -> Vec<u8> {
    assert_eq!(
        rows * cols,
        data.len(),
        "{caller}: shape does not match data"
    );
    let arr = ndarray::Array2::from_shape_vec((rows, cols), data.to_vec()).expect("shape checked");
    let mut out = Vec::new();
    ndarray_npy::WriteNpyExt::write_npy(&arr, &mut out).expect("writing to a Vec cannot fail");
    out
}

/// Check that `dir` can be an output directory (absent, or an existing directory),
/// without creating anything. Call before any work so bad input leaves nothing behind.
pub fn check_out_dir(dir: &Path) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        bail!(
            "--out {}: exists and is not a directory, expected a directory path",
            dir.display()
        );
    }
    Ok(())
}

/// Create the output directory (after all input has been validated), and remove the
/// temporaries that a killed writer left there ([`remove_stale_temps`]).
pub fn create_out_dir(dir: &Path) -> Result<PathBuf> {
    check_out_dir(dir)?;
    fs::create_dir_all(dir)
        .with_context(|| format!("--out {}: cannot create directory", dir.display()))?;
    remove_stale_temps(dir);
    Ok(dir.to_path_buf())
}

/// A result set written as a whole: every file goes first into a staging directory
/// `OUT/.staged.tmp-PID/`, and only once all of them are written does [`Staging::publish`]
/// move them into OUT. A failure while writing (a full disk, a kill) leaves OUT as it
/// was, an earlier complete result included; the staging directory is removed on drop,
/// or by the next run into OUT if the process was killed.
pub struct Staging {
    out: PathBuf,
    dir: PathBuf,
}

impl Staging {
    /// Create OUT (if absent) and its staging directory.
    pub fn new(out: &Path) -> Result<Staging> {
        let out = create_out_dir(out)?;
        let dir = out.join(format!(".staged.tmp-{}", std::process::id()));
        if dir.exists() {
            fs::remove_dir_all(&dir)
                .with_context(|| format!("{}: cannot remove", dir.display()))?;
        }
        fs::create_dir(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
        Ok(Staging { out, dir })
    }

    /// Where to write the files of the set.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// Make the staged set OUT's result: first `marker` (the file whose presence says a
    /// result is complete, e.g. summary.json) and every name in `owned` (all the files
    /// such a run may write) are removed from OUT, so no file of an earlier run is left
    /// beside the new ones; then the staged files are renamed into OUT, `marker` last.
    /// Files of OUT that are not in `owned` are left alone.
    pub fn publish(self, owned: &[&str], marker: &str) -> Result<()> {
        let gone = |name: &str| -> Result<()> {
            let p = self.out.join(name);
            match fs::remove_file(&p) {
                Ok(()) => Ok(()),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
                Err(e) => Err(e).with_context(|| format!("{}: cannot remove", p.display())),
            }
        };
        gone(marker)?;
        for name in owned {
            gone(name)?;
        }
        let mut names: Vec<std::ffi::OsString> = fs::read_dir(&self.dir)
            .with_context(|| format!("{}: cannot list", self.dir.display()))?
            .map(|e| e.map(|e| e.file_name()))
            .collect::<std::io::Result<_>>()
            .with_context(|| format!("{}: cannot list", self.dir.display()))?;
        // The marker last; the rest in name order, so a run publishes the same way each time.
        names.sort_by_key(|n| (n == marker, n.clone()));
        for name in names {
            let (from, to) = (self.dir.join(&name), self.out.join(&name));
            fs::rename(&from, &to).with_context(|| format!("{}: cannot write", to.display()))?;
        }
        Ok(())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.dir);
    }
}

/// `p` made absolute, with symbolic links of its longest existing prefix resolved and
/// `.` / `..` of the rest applied, so two spellings of one directory compare equal.
fn resolved(p: &Path) -> Result<PathBuf> {
    let abs = std::path::absolute(p).with_context(|| format!("{}: cannot resolve", p.display()))?;
    let mut existing = abs.clone();
    let mut rest: Vec<std::ffi::OsString> = Vec::new();
    while !existing.exists() {
        match existing.file_name() {
            Some(name) => {
                rest.push(name.to_owned());
                existing.pop();
            }
            None => break,
        }
    }
    let mut out = existing.canonicalize().unwrap_or(existing);
    for name in rest.iter().rev() {
        for c in Path::new(name).components() {
            match c {
                Component::ParentDir => {
                    out.pop();
                }
                Component::CurDir => {}
                other => out.push(other.as_os_str()),
            }
        }
    }
    Ok(out)
}

/// `--out` of a merge must be a new place: not one of `inputs`, not inside one (the
/// merge would write into what it reads), and not holding one (a later merge into it
/// would overwrite its inputs' parent, and a collect's cleanup would take them).
pub fn out_apart_from_inputs(out: &Path, inputs: &[PathBuf]) -> Result<()> {
    let o = resolved(out)?;
    for input in inputs {
        let i = resolved(input)?;
        let how = if o == i {
            "is the input directory"
        } else if o.starts_with(&i) {
            "lies inside the input directory"
        } else if i.starts_with(&o) {
            "contains the input directory"
        } else {
            continue;
        };
        bail!(
            "--out {}: {how} {}, expected a directory apart from every input",
            out.display(),
            input.display()
        );
    }
    Ok(())
}

/// A `.npy` file must be about the size of a float64 `rows × cols` array (its data and a
/// header of at most 64 KiB) before it is read: a corrupted header that claims a huge
/// shape is an error, not an allocation abort.
pub fn check_npy_size(path: &Path, rows: u64, cols: u64) -> Result<()> {
    let len = std::fs::metadata(path)
        .with_context(|| format!("{}: cannot read", path.display()))?
        .len() as u128;
    let data = rows as u128 * cols as u128 * 8;
    if len < data || len > data + 65_536 {
        bail!(
            "{}: {len} bytes, expected a float64 [{rows}, {cols}] array ({data} bytes of data and a header)",
            path.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_and_leaves_no_temp() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"two");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn stale_temps_of_dead_writers_are_removed_live_ones_kept() {
        let dir = tempfile::tempdir().unwrap();
        // PID 2^22 + 1 is above Linux's pid_max limit (2^22), so no process has it.
        let dead = dir.path().join(".heatmap.png.tmp-4194305");
        let live = dir
            .path()
            .join(format!(".grid.npy.tmp-{}", std::process::id()));
        let other = dir.path().join("grid.npy");
        for p in [&dead, &live, &other] {
            fs::write(p, b"x").unwrap();
        }
        remove_stale_temps(dir.path());
        assert!(!dead.exists());
        assert!(live.exists() && other.exists());
        assert_eq!(stale_temp_pid(".a.tmp-12"), Some(12));
        assert_eq!(stale_temp_pid("a.tmp-12"), None);
        assert_eq!(stale_temp_pid(".a.tmp-"), None);
    }

    #[test]
    fn npy_roundtrip_header() {
        let b = npy_f64_2d(2, 3, &[1., 2., 3., 4., 5., 6.]);
        assert_eq!(&b[..6], b"\x93NUMPY");
        let arr: ndarray::Array2<f64> = ndarray_npy::ReadNpyExt::read_npy(&b[..]).unwrap();
        assert_eq!(arr[[1, 2]], 6.0);
    }
}
