//! What keeps a command from destroying anything: its outputs are checked
//! before any work ([`check_outputs`]), and written together or not at all
//! ([`Staged`]).
//!
//! An output must not be one of the command's inputs (compared by
//! device and inode through `same-file`, so a symlink, a hard link or
//! another spelling of the same path is caught), nor another of its
//! outputs; it must be a regular file or not exist yet (never a device, a
//! pipe or a folder, which a rename would replace); and its folder must
//! exist and accept a new file. A [`Staged`] set writes every output to a
//! temporary file next to it and renames them all only once every one is
//! complete, so a failing second output never leaves the first behind.

use crate::error::{Error, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The folder a file is written in (`.` for a bare file name).
pub fn folder_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// The temporary file [`Staged`] writes `path` to before renaming it:
/// `.NAME.tmpPID` in the same folder.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    folder_of(path).join(format!(".{name}.tmp{}", std::process::id()))
}

/// A path made absolute without resolving its last component (which may
/// not exist yet): the canonical folder plus the file name.
fn normalised(path: &Path) -> Option<PathBuf> {
    let dir = folder_of(path).canonicalize().ok()?;
    Some(dir.join(path.file_name()?))
}

/// Checks one output alone: a regular file or absent, in an existing
/// folder that accepts a new file.
pub fn check_output(path: &Path) -> Result<()> {
    if path.file_name().is_none() {
        return Err(Error::input(
            path,
            "not a file name an output can be written to",
        ));
    }
    // The folder first, so that a missing or unusable one is reported
    // under its own name.
    let dir = folder_of(path);
    match std::fs::metadata(&dir) {
        Ok(m) if m.is_dir() => {}
        Ok(_) => return Err(Error::input(&dir, "output folder is not a folder")),
        Err(e) => {
            return Err(Error::input(
                &dir,
                format!("output folder cannot be used: {e}"),
            ));
        }
    }
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => {}
        Ok(m) => {
            let what = if m.is_dir() {
                "a folder"
            } else {
                "not a regular file"
            };
            return Err(Error::input(
                path,
                format!("output is {what}; refusing to replace it"),
            ));
        }
        // Absent (or a dangling symlink, which a rename replaces harmlessly).
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(Error::io(path, e)),
    }
    // The only reliable test of "can a file be made here": make one.
    let probe = dir.join(format!(
        ".{}.probe{}",
        path.file_name()
            .map_or("out".into(), |n| n.to_string_lossy()),
        std::process::id()
    ));
    match std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
    {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(()),
        Err(e) => Err(Error::input(
            &dir,
            format!("output folder is not writable: {e}"),
        )),
    }
}

/// Whether two paths name the same file: the same device and inode when
/// both exist, else the same normalised path.
pub fn same_file(a: &Path, b: &Path) -> bool {
    if identical(a, b) {
        return true;
    }
    match (normalised(a), normalised(b)) {
        (Some(x), Some(y)) => x == y,
        _ => a == b,
    }
}

/// Device and inode from the metadata alone: opening a file to compare it
/// (what `same_file` does) would block on a fifo.
#[cfg(unix)]
fn identical(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => false,
    }
}

#[cfg(not(unix))]
fn identical(a: &Path, b: &Path) -> bool {
    matches!(same_file::is_same_file(a, b), Ok(true))
}

/// Checks a command's outputs before it does any work: each one alone
/// ([`check_output`]), none the same file as one of `inputs` or as another
/// output. `outputs` pairs each path with the flag that named it, and
/// `inputs` likewise, for the message.
pub fn check_outputs(inputs: &[(&str, &Path)], outputs: &[(&str, &Path)]) -> Result<()> {
    for (i, (flag, out)) in outputs.iter().enumerate() {
        for (in_flag, input) in inputs {
            if same_file(out, input) {
                return Err(Error::input(
                    out,
                    format!(
                        "{flag} is the same file as the input {in_flag} ({}); refusing to overwrite an input",
                        input.display()
                    ),
                ));
            }
        }
        for (other_flag, other) in &outputs[..i] {
            if same_file(out, other) {
                return Err(Error::input(
                    out,
                    format!(
                        "{flag} is the same file as {other_flag}; give each output its own file"
                    ),
                ));
            }
        }
        check_output(out)?;
    }
    Ok(())
}

/// Outputs written to temporary files, renamed into place together by
/// [`Staged::commit`]; dropped uncommitted, the temporary files are
/// removed and nothing is left.
#[derive(Debug, Default)]
pub struct Staged {
    /// (temporary file, final path), in the order staged.
    files: Vec<(PathBuf, PathBuf)>,
}

impl Staged {
    /// An empty set.
    pub fn new() -> Staged {
        Staged::default()
    }

    /// Writes `path`'s content to its temporary file (flushed and synced).
    pub fn write(
        &mut self,
        path: &Path,
        write: impl FnOnce(&mut dyn Write) -> Result<()>,
    ) -> Result<()> {
        let tmp = temp_path(path);
        // Registered first, so that a failure below still removes it.
        self.files.push((tmp.clone(), path.to_path_buf()));
        let file = File::create(&tmp).map_err(|e| Error::io(folder_of(path), e))?;
        let mut w = BufWriter::new(file);
        write(&mut w)?;
        let file = w
            .into_inner()
            .map_err(|e| Error::io(path, e.into_error()))?;
        file.sync_all().map_err(|e| Error::io(path, e))?;
        Ok(())
    }

    /// Renames every staged file into place.
    pub fn commit(mut self) -> Result<()> {
        let files = std::mem::take(&mut self.files);
        for (i, (tmp, path)) in files.iter().enumerate() {
            if let Err(e) = std::fs::rename(tmp, path) {
                for (tmp, _) in &files[i..] {
                    let _ = std::fs::remove_file(tmp);
                }
                return Err(Error::io(path, e));
            }
        }
        Ok(())
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        for (tmp, _) in &self.files {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

/// Removes the temporary files an interrupted run of maght left for
/// `path` (`.NAME.tmpPID` of a process that is gone); returns how many.
pub fn remove_stale_temps(path: &Path) -> usize {
    let Some(name) = path.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return 0;
    };
    let prefix = format!(".{name}.tmp");
    let Ok(entries) = std::fs::read_dir(folder_of(path)) else {
        return 0;
    };
    let mut removed = 0;
    for entry in entries.flatten() {
        let file = entry.file_name().to_string_lossy().into_owned();
        let Some(pid) = file.strip_prefix(&prefix) else {
            continue;
        };
        let Ok(pid) = pid.parse::<u32>() else {
            continue;
        };
        let alive = pid == std::process::id()
            || (Path::new("/proc/self").exists() && Path::new(&format!("/proc/{pid}")).exists());
        if !alive && std::fs::remove_file(entry.path()).is_ok() {
            removed += 1;
        }
    }
    removed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outputs_that_are_inputs_are_refused() {
        let dir = std::env::temp_dir().join(format!("maght-guard-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let a = dir.join("a.csv");
        std::fs::write(&a, "x").unwrap();
        let other_spelling = dir.join(".").join("a.csv");
        assert!(check_outputs(&[("--map", &a)], &[("--out", &other_spelling)]).is_err());
        let b = dir.join("b.csv");
        assert!(check_outputs(&[("--map", &a)], &[("--out", &b), ("--tum-out", &b)]).is_err());
        assert!(check_outputs(&[("--map", &a)], &[("--out", &b)]).is_ok());
        assert!(check_output(&dir).is_err());
        assert!(check_output(&dir.join("missing").join("f")).is_err());
        let mut staged = Staged::new();
        staged
            .write(&b, |w| {
                w.write_all(b"1").unwrap();
                Ok(())
            })
            .unwrap();
        drop(staged);
        assert!(!b.exists() && !temp_path(&b).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
