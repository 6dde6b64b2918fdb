//! The command line's side of `maght::io::guard`: every subcommand names
//! its inputs and outputs (with their flags) here before it does any work,
//! and writes its outputs through one [`Staged`] set, so that it never
//! writes over an input or a device and writes all of its outputs or none.

use anyhow::Result;
pub use maght::io::guard::Staged;
use std::path::Path;

/// Checks the outputs (flag, path; `None` where the flag was not given)
/// against the inputs and each other, before any work.
pub fn check(inputs: &[(&str, Option<&Path>)], outputs: &[(&str, Option<&Path>)]) -> Result<()> {
    let inputs = given(inputs);
    let outputs = given(outputs);
    maght::io::guard::check_outputs(&borrowed(&inputs), &borrowed(&outputs))?;
    Ok(())
}

/// Runs `work` with the folder `dir` there: made first (with any missing
/// parents) when absent, and removed again, with the parents made for it,
/// when `work` fails, so that a failing command leaves no empty folder
/// behind. Only empty folders are removed (`std::fs::remove_dir`): `work`
/// stages its files and writes none when it fails.
pub fn in_new_folder<T>(dir: &Path, work: impl FnOnce() -> Result<T>) -> Result<T> {
    // The folders to make, deepest first.
    let made: Vec<&Path> = dir
        .ancestors()
        .take_while(|d| !d.as_os_str().is_empty() && !d.exists())
        .collect();
    std::fs::create_dir_all(dir).map_err(|e| maght::Error::io(dir, e))?;
    let result = work();
    if result.is_err() {
        for d in made {
            // Not empty (someone else's file) or already gone: leave it.
            if std::fs::remove_dir(d).is_err() {
                break;
            }
        }
    }
    result
}

/// The flags that were given, as `--flag` with their paths.
fn given<'a>(list: &[(&str, Option<&'a Path>)]) -> Vec<(String, &'a Path)> {
    list.iter()
        .filter_map(|(flag, p)| p.map(|p| (format!("--{flag}"), p)))
        .collect()
}

fn borrowed<'a>(list: &'a [(String, &'a Path)]) -> Vec<(&'a str, &'a Path)> {
    list.iter().map(|(f, p)| (f.as_str(), *p)).collect()
}

/// Stages a value as JSON.
pub fn json(staged: &mut Staged, path: &Path, value: &impl serde::Serialize) -> Result<()> {
    staged.write(path, maght::io::json_writer(path, value)?)?;
    Ok(())
}

/// Stages whatever `write` writes (an `std::io` writer function).
pub fn text(
    staged: &mut Staged,
    path: &Path,
    write: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>,
) -> Result<()> {
    staged.write(path, |w| write(w).map_err(|e| maght::Error::io(path, e)))?;
    Ok(())
}
