//! The magnetic map CSV: header `x,y,z,mx,my,mz` (an optional `std` column
//! may follow), one lattice node per line, all in the map frame `w`.
//!
//! Maps maght writes start with a metadata line before the header (the
//! contract allows `#` lines there):
//!
//! ```text
//! # maght-map lambda=0.2 builder=kernel bandwidth=0.2
//! x,y,z,mx,my,mz,std
//! ```
//!
//! `lambda` is the lattice step; the other `key=value` pairs record how the
//! map was made. Other `#` lines are comments.

use super::{TableFormat, read_table, write_err};
use crate::error::{Error, Result};
use crate::map::{MagneticMap, MapMeta};
use nalgebra::Vector3;
use std::io::{BufRead, Write};
use std::path::Path;

/// What starts a metadata line.
const META_PREFIX: &str = "# maght-map";

const COLUMNS: &[&str] = &["x", "y", "z", "mx", "my", "mz"];
const OPTIONAL: &[&str] = &["std"];
// Every column fits a row of the table reader.
const _: () = assert!(COLUMNS.len() + OPTIONAL.len() <= super::MAX_COLUMNS);

/// Reads a map CSV.
pub fn read_map(path: &Path) -> Result<MagneticMap> {
    let format = TableFormat {
        delimiter: b',',
        header: Some(COLUMNS),
        columns: COLUMNS,
        optional: OPTIONAL,
        comments: true,
    };
    let meta = read_meta(path)?;
    let (rows, optional) = read_table(path, &format)?;
    if rows.is_empty() {
        return Err(Error::input(
            path,
            "the map has no nodes (only a header line)",
        ));
    }
    super::check_magnitude(
        path,
        &rows,
        &[(0, "x"), (1, "y"), (2, "z")],
        super::MAX_COORDINATE,
        "m",
    )?;
    super::check_magnitude(
        path,
        &rows,
        &[(3, "mx"), (4, "my"), (5, "mz")],
        super::MAX_FIELD,
        "µT",
    )?;
    check_distinct_nodes(path, &rows)?;
    let mut map = MagneticMap {
        meta,
        ..MagneticMap::default()
    };
    let mut std = Vec::new();
    for row in &rows {
        let v = &row.values;
        map.positions.push(Vector3::new(v[0], v[1], v[2]));
        map.fields.push(Vector3::new(v[3], v[4], v[5]));
        if optional > 0 {
            if v[6] < 0.0 {
                return Err(Error::parse(
                    path,
                    row.line,
                    "field 'std': must not be negative",
                ));
            }
            std.push(v[6]);
        }
    }
    if optional > 0 {
        map.std = Some(std);
    }
    check_metadata_step(path, &map, &rows)?;
    Ok(map)
}

/// Checks the metadata line's λ against the nodes: an error when the nodes
/// lie on an axis-aligned lattice of another step and not on λ's, naming
/// the first node off λ's lattice. Such a map would be localized with the
/// wrong step, silently (nothing found, or nonsense). Nodes on no
/// axis-aligned lattice (a map moved into another frame by a rotation)
/// cannot contradict it. The common case, every node on λ's lattice, is
/// one pass; only a map with a node off it pays for the step detection
/// (two sorts of the coordinates).
fn check_metadata_step(path: &Path, map: &MagneticMap, rows: &[super::NumericRow]) -> Result<()> {
    use crate::map::lattice::{detect_step, off_lattice};
    let Some(step) = map.meta.lambda else {
        return Ok(());
    };
    let Some(i) = off_lattice(&map.positions, step) else {
        return Ok(());
    };
    let Some(detected) = detect_step(map) else {
        return Ok(());
    };
    let p = map.positions[i];
    Err(Error::parse(
        path,
        rows[i].line,
        format!(
            "the metadata line says lambda={step}, but the nodes lie on a {detected} m \
             lattice and this one, ({}, {}, {}), is not on a {step} m lattice through the \
             first node; correct or remove the metadata line",
            p.x, p.y, p.z
        ),
    ))
}

/// Checks that no two nodes share a position: a lattice has one node per
/// point, and a map of many copies of one node makes every measurement
/// match every copy (minutes and gigabytes of identical votes).
fn check_distinct_nodes(path: &Path, rows: &[super::NumericRow]) -> Result<()> {
    let mut seen: rustc_hash::FxHashMap<[u64; 3], u64> = Default::default();
    seen.reserve(rows.len());
    for row in rows {
        // +0.0 for -0.0, so that both spellings of the origin collide.
        let key = [0, 1, 2].map(|i| (row.values[i] + 0.0).to_bits());
        if let Some(first) = seen.insert(key, row.line) {
            return Err(Error::parse(
                path,
                row.line,
                format!(
                    "node ({}, {}, {}) is already on line {first}: a lattice has one node per position",
                    row.values[0], row.values[1], row.values[2]
                ),
            ));
        }
    }
    Ok(())
}

/// Writes a map CSV atomically (with the `std` column when the map has one).
pub fn write_map(path: &Path, map: &MagneticMap) -> Result<()> {
    check_writable(path, map)?;
    super::write_atomic(path, |w| write_map_to(w, map).map_err(write_err(path)))
}

/// Whether `map` can be written to `path` and read back: positions and
/// fields within the reader's limits ([`super::check_writable`]).
pub(crate) fn check_writable(path: &Path, map: &MagneticMap) -> Result<()> {
    let positions = map.positions.iter().enumerate();
    super::check_writable(
        path,
        positions.map(|(i, p)| ("position", i, p)),
        super::MAX_COORDINATE,
        "m",
    )?;
    let fields = map.fields.iter().enumerate();
    super::check_writable(
        path,
        fields.map(|(i, f)| ("field", i, f)),
        super::MAX_FIELD,
        "µT",
    )
}

/// The metadata of the `#` lines before the header (empty without one).
fn read_meta(path: &Path) -> Result<MapMeta> {
    let reader = std::io::BufReader::new(super::open(path)?);
    let mut meta = MapMeta::default();
    for (i, line) in reader.lines().enumerate() {
        let line_no = i as u64 + 1;
        let Ok(line) = line else {
            // Unreadable text is reported, with its line, by the table reader.
            break;
        };
        let line = line.trim_start_matches('\u{feff}');
        if !line.starts_with('#') {
            break;
        }
        let Some(rest) = line.strip_prefix(META_PREFIX) else {
            continue;
        };
        for pair in rest.split_whitespace() {
            let Some((key, value)) = pair.split_once('=') else {
                return Err(Error::parse(
                    path,
                    line_no,
                    format!("metadata '{pair}' is not key=value"),
                ));
            };
            if key == "lambda" {
                let l = super::parse_number(path, line_no, "lambda", value)?;
                if l <= 0.0 {
                    return Err(Error::parse(
                        path,
                        line_no,
                        format!("metadata 'lambda': {value} is not a positive step"),
                    ));
                }
                meta.lambda = Some(l);
            } else {
                meta.notes.push((key.to_string(), value.to_string()));
            }
        }
    }
    Ok(meta)
}

/// Writes a map CSV (metadata line, header, nodes) to any writer.
pub fn write_map_to(w: &mut dyn Write, map: &MagneticMap) -> std::io::Result<()> {
    let meta = &map.meta;
    if meta.lambda.is_some() || !meta.notes.is_empty() {
        write!(w, "{META_PREFIX}")?;
        if let Some(l) = meta.lambda {
            write!(w, " lambda={l}")?;
        }
        for (k, v) in &meta.notes {
            write!(w, " {k}={v}")?;
        }
        writeln!(w)?;
    }
    match &map.std {
        Some(_) => writeln!(w, "x,y,z,mx,my,mz,std")?,
        None => writeln!(w, "x,y,z,mx,my,mz")?,
    }
    for i in 0..map.len() {
        let (p, m) = (map.positions[i], map.fields[i]);
        write!(
            w,
            "{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
            p.x, p.y, p.z, m.x, m.y, m.z
        )?;
        match &map.std {
            Some(s) => writeln!(w, ",{:.6}", s[i])?,
            None => writeln!(w)?,
        }
    }
    Ok(())
}
