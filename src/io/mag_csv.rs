//! The magnetometer CSV: header `t,mx,my,mz`, one body-frame sample per line (µT).

use super::{TableFormat, check_increasing_time, read_table, write_err};
use crate::error::{Error, Result};
use crate::recording::MagSample;
use nalgebra::Vector3;
use std::io::Write;
use std::path::Path;

const COLUMNS: &[&str] = &["t", "mx", "my", "mz"];
// Every column fits a row of the table reader.
const _: () = assert!(COLUMNS.len() <= super::MAX_COLUMNS);

/// Reads a magnetometer CSV; timestamps must strictly increase.
pub fn read_mag(path: &Path) -> Result<Vec<MagSample>> {
    let format = TableFormat {
        delimiter: b',',
        header: Some(COLUMNS),
        columns: COLUMNS,
        optional: &[],
        comments: false,
    };
    let (rows, _) = read_table(path, &format)?;
    if rows.is_empty() {
        return Err(Error::input(
            path,
            "no magnetometer samples (only a header line)",
        ));
    }
    check_increasing_time(path, &rows)?;
    super::check_magnitude(
        path,
        &rows,
        &[(1, "mx"), (2, "my"), (3, "mz")],
        super::MAX_FIELD,
        "µT",
    )?;
    Ok(rows
        .iter()
        .map(|r| MagSample {
            t: r.values[0],
            field: Vector3::new(r.values[1], r.values[2], r.values[3]),
        })
        .collect())
}

/// Writes a magnetometer CSV atomically.
pub fn write_mag(path: &Path, samples: &[MagSample]) -> Result<()> {
    check_writable(path, samples)?;
    super::write_atomic(path, |w| write_mag_to(w, samples).map_err(write_err(path)))
}

/// Whether `samples` can be written to `path` and read back: fields within
/// the reader's limit ([`super::check_writable`]).
pub(crate) fn check_writable(path: &Path, samples: &[MagSample]) -> Result<()> {
    let fields = samples.iter().enumerate();
    super::check_writable(
        path,
        fields.map(|(i, s)| ("field", i, &s.field)),
        super::MAX_FIELD,
        "µT",
    )
}

/// Writes the magnetometer CSV (header and samples) to any writer.
pub fn write_mag_to(w: &mut dyn Write, samples: &[MagSample]) -> std::io::Result<()> {
    writeln!(w, "t,mx,my,mz")?;
    for s in samples {
        writeln!(
            w,
            "{},{:.6},{:.6},{:.6}",
            s.t, s.field.x, s.field.y, s.field.z
        )?;
    }
    Ok(())
}
