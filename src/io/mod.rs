//! File formats of the contract (`docs/formats.md`): the map CSV, TUM
//! trajectories, the magnetometer CSV and the results CSV; whole datasets
//! ([`dataset`]); atomic writes of every output ([`write_atomic`],
//! [`write_json`]).
//!
//! Tokenising is done by the `csv` crate; this module adds what the crate
//! does not know: the exact headers, finite numbers, monotonic timestamps and
//! error messages that name the file, the line and the field.

#[cfg(feature = "ros")]
pub mod bag;
pub mod bias;
pub mod dataset;
pub mod guard;
pub mod import;
pub mod kok2024;
pub mod mag_csv;
pub mod map_csv;
pub mod results;
pub mod tum;

use crate::error::{Error, Result};
use std::fs::File;
use std::io::Write;
use std::path::Path;

/// The most columns a numeric table reads (TUM's eight).
pub const MAX_COLUMNS: usize = 8;

/// One numeric data row of a table, with the 1-based line it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct NumericRow {
    /// 1-based line number in the file.
    pub line: u64,
    /// The row's values in column order, zero past the columns read.
    pub values: [f64; MAX_COLUMNS],
}

/// How a numeric table file is laid out.
pub(crate) struct TableFormat<'a> {
    /// Field delimiter.
    pub delimiter: u8,
    /// Required leading header columns, or `None` for a headerless file.
    pub header: Option<&'a [&'a str]>,
    /// Column names used in error messages (and the required header).
    pub columns: &'a [&'a str],
    /// Optional trailing columns that are parsed when present (with
    /// `columns`, at most [`MAX_COLUMNS`]).
    pub optional: &'a [&'a str],
    /// Whether lines starting with `#` are comments.
    pub comments: bool,
}

/// Opens a file for reading, with the path in the error.
pub fn open(path: &Path) -> Result<File> {
    File::open(path).map_err(|e| Error::io(path, e))
}

/// Parses one field as a finite number; the error names file, line and field.
pub(crate) fn parse_number(path: &Path, line: u64, column: &str, text: &str) -> Result<f64> {
    let text = text.trim();
    if text.is_empty() {
        return Err(Error::parse(
            path,
            line,
            format!("field '{column}' is empty"),
        ));
    }
    let value: f64 = text.parse().map_err(|_| {
        Error::parse(
            path,
            line,
            format!("field '{column}': '{text}' is not a number"),
        )
    })?;
    if !value.is_finite() {
        return Err(Error::parse(
            path,
            line,
            format!("field '{column}': '{text}' is not a finite number"),
        ));
    }
    Ok(value)
}

/// The records of a comma-separated file read by column name (results,
/// manifests), after its header: the header's trimmed names, which must
/// start with `required`, and the records that follow. `what` names the file
/// kind in the error for an empty file.
pub(crate) fn named_records(
    path: &Path,
    required: &[&str],
    what: &str,
) -> Result<(
    Vec<String>,
    csv::StringRecordsIntoIter<std::io::BufReader<File>>,
)> {
    let mut records = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(std::io::BufReader::new(open(path)?))
        .into_records();
    let header = match records.next() {
        None => return Err(Error::input(path, format!("empty {what} (no header line)"))),
        Some(r) => r.map_err(|e| csv_error(path, e))?,
    };
    let names: Vec<String> = header.iter().map(|n| n.trim().to_string()).collect();
    if names.len() < required.len() || names[..required.len()] != *required {
        return Err(Error::parse(
            path,
            1,
            format!(
                "wrong header: expected it to start with '{}'",
                required.join(",")
            ),
        ));
    }
    Ok((names, records))
}

/// A record of [`named_records`] that the CSV reader could not read, as an
/// error naming its line.
pub(crate) fn record_error(path: &Path, e: csv::Error) -> Error {
    csv_error(path, e)
}

/// Reads a whole numeric table. Returns the rows and the names of the
/// optional columns present (in order).
pub(crate) fn read_table(path: &Path, format: &TableFormat) -> Result<(Vec<NumericRow>, usize)> {
    let file = open(path)?;
    let mut reader = csv::ReaderBuilder::new()
        .delimiter(format.delimiter)
        .has_headers(false)
        .flexible(true)
        .comment(format.comments.then_some(b'#'))
        .from_reader(std::io::BufReader::new(file));

    // One record, refilled line after line, and values in a fixed array: a
    // map or a recording has up to millions of lines, and a fresh record
    // and value vector for each cost a quarter of the instructions of
    // reading a 10⁶-node map.
    let mut record = csv::StringRecord::new();
    let mut next =
        |record: &mut csv::StringRecord| reader.read_record(record).map_err(|e| csv_error(path, e));
    let mut optional_present = 0;
    // The fields every line has: the header's, or the columns of a
    // headerless format.
    let mut width: Vec<String> = format.columns.iter().map(|c| c.to_string()).collect();
    if let Some(header) = format.header {
        if !next(&mut record)? {
            return Err(Error::input(path, "empty file (no header line)"));
        }
        let first = &record;
        let line = first.position().map_or(1, |p| p.line());
        let names: Vec<&str> = first.iter().map(str::trim).collect();
        if names.len() < header.len() || names[..header.len()] != *header {
            return Err(Error::parse(
                path,
                line,
                format!(
                    "wrong header '{}': expected '{}'",
                    first.iter().collect::<Vec<_>>().join(","),
                    header.join(",")
                ),
            ));
        }
        width = names.iter().map(|n| n.to_string()).collect();
        // Optional columns are recognised by name, in order, right after the
        // required ones; unknown extra columns are allowed and ignored.
        for (name, want) in names[header.len()..].iter().zip(format.optional) {
            if name == want {
                optional_present += 1;
            } else {
                break;
            }
        }
    }

    debug_assert!(format.columns.len() + format.optional.len() <= MAX_COLUMNS);
    let wanted = (format.columns.len() + optional_present).min(MAX_COLUMNS);
    let mut rows = Vec::new();
    while next(&mut record)? {
        let line = record.position().map_or(0, |p| p.line());
        // A fully blank line (e.g. a trailing newline pair) is skipped.
        if record.len() == 1 && record[0].trim().is_empty() {
            continue;
        }
        check_width(path, line, &record, &width)?;
        let mut values = [0.0; MAX_COLUMNS];
        for (i, name) in format
            .columns
            .iter()
            .chain(format.optional)
            .take(wanted)
            .enumerate()
        {
            let text = record.get(i).unwrap_or("");
            values[i] = parse_number(path, line, name, text)?;
        }
        rows.push(NumericRow { line, values });
    }
    Ok((rows, optional_present))
}

/// Checks that a line has one field per column of `columns` (the header's):
/// none missing, and none more but empty ones (a trailing delimiter or
/// space), so that no value is dropped or taken from the wrong column.
pub(crate) fn check_width(
    path: &Path,
    line: u64,
    record: &csv::StringRecord,
    columns: &[String],
) -> Result<()> {
    // A trailing delimiter on the header names no column.
    let named = columns.len() - columns.iter().rev().take_while(|c| c.is_empty()).count();
    let extra = record.iter().skip(named).any(|f| !f.trim().is_empty());
    if record.len() < named || extra {
        return Err(Error::parse(
            path,
            line,
            format!(
                "expected {named} fields ({}), found {}",
                columns[..named].join(","),
                record.len()
            ),
        ));
    }
    Ok(())
}

fn csv_error(path: &Path, e: csv::Error) -> Error {
    // A record's position is known for every error but I/O; line 1 is the
    // best guess where it is not.
    let line = e.position().map_or(1, |p| p.line().max(1));
    match e.into_kind() {
        csv::ErrorKind::Io(io) => Error::io(path, io),
        csv::ErrorKind::Utf8 { err, .. } => {
            Error::parse(path, line, format!("not UTF-8 text: {err}"))
        }
        other => Error::parse(path, line, format!("{other:?}")),
    }
}

/// Checks that timestamps (first column) strictly increase.
pub(crate) fn check_increasing_time(path: &Path, rows: &[NumericRow]) -> Result<()> {
    for pair in rows.windows(2) {
        if pair[1].values[0] <= pair[0].values[0] {
            return Err(Error::parse(
                path,
                pair[1].line,
                format!(
                    "timestamp {} is not after the previous one ({}, line {}): timestamps must strictly increase",
                    pair[1].values[0], pair[0].values[0], pair[0].line
                ),
            ));
        }
    }
    Ok(())
}

/// Writes a file atomically: the content goes to a temporary file in the same
/// folder which is renamed over `path` only once everything is written, so a
/// failed or interrupted run never leaves a partial file behind. Several
/// outputs that must appear together go through one [`guard::Staged`].
pub fn write_atomic(path: &Path, write: impl FnOnce(&mut dyn Write) -> Result<()>) -> Result<()> {
    let mut staged = guard::Staged::new();
    staged.write(path, write)?;
    staged.commit()
}

/// The largest coordinate accepted in an input file (m): a position
/// beyond it is a corrupt line, not a building.
pub const MAX_COORDINATE: f64 = 1e6;

/// The largest magnetic field component accepted in an input file (µT):
/// the Earth's field is about 50 µT, and a magnetometer saturates far
/// below this.
pub const MAX_FIELD: f64 = 1e4;

/// Refuses to write `path` when one of `values` (what it is, its item's
/// index, the three components) is not finite or lies beyond `limit`: maght
/// would refuse to read such a file back (see [`check_magnitude`]), so an
/// absurd parameter is reported here, before anything is written, rather
/// than by the next command.
pub(crate) fn check_writable<'a>(
    path: &Path,
    values: impl IntoIterator<Item = (&'a str, usize, &'a nalgebra::Vector3<f64>)>,
    limit: f64,
    unit: &str,
) -> Result<()> {
    for (what, i, v) in values {
        if v.iter().any(|c| !c.is_finite() || c.abs() > limit) {
            return Err(Error::input(
                path,
                format!(
                    "not written: the {what} of item {i} is ({}, {}, {}) {unit}, beyond the \
                     ±{limit:e} {unit} that maght reads back (the parameters that made it are \
                     out of any physical range)",
                    v.x, v.y, v.z
                ),
            ));
        }
    }
    Ok(())
}

/// Checks that the values of `columns` (indices into each row, with their
/// names) lie within ±`limit`; the error names the file, the line and the
/// field.
pub(crate) fn check_magnitude(
    path: &Path,
    rows: &[NumericRow],
    columns: &[(usize, &str)],
    limit: f64,
    unit: &str,
) -> Result<()> {
    for row in rows {
        for &(i, name) in columns {
            let v = row.values[i];
            if v.abs() > limit {
                return Err(Error::parse(
                    path,
                    row.line,
                    format!(
                        "field '{name}': {v} {unit} is beyond the physically plausible limit of \
                         ±{limit:e} {unit}"
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Maps a `std::io::Error` during writing to an [`Error::Io`] on `path`.
pub(crate) fn write_err(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |e| Error::io(path, e)
}

/// Writes `value` as pretty-printed JSON followed by a newline, atomically.
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<()> {
    write_atomic(path, json_writer(path, value)?)
}

/// What [`write_json`] writes for `value`, as a writer for
/// [`write_atomic`] or [`guard::Staged::write`].
pub fn json_writer(
    path: &Path,
    value: &impl serde::Serialize,
) -> Result<impl FnOnce(&mut dyn Write) -> Result<()>> {
    let text = serde_json::to_string_pretty(value).map_err(|e| Error::Json {
        what: path.display().to_string(),
        source: e,
    })?;
    let path = path.to_path_buf();
    Ok(move |w: &mut dyn Write| {
        w.write_all(text.as_bytes())
            .and_then(|_| w.write_all(b"\n"))
            .map_err(|e| Error::io(&path, e))
    })
}
