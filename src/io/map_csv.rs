//! The magnetic map CSV: header `x,y,z,mx,my,mz` (an optional `std` column
//! may follow), one lattice node per line, all in the map frame `w`.

use super::{TableFormat, read_table, write_err};
use crate::error::{Error, Result};
use crate::map::MagneticMap;
use nalgebra::Vector3;
use std::io::Write;
use std::path::Path;

const COLUMNS: &[&str] = &["x", "y", "z", "mx", "my", "mz"];
const OPTIONAL: &[&str] = &["std"];

/// Reads a map CSV.
pub fn read_map(path: &Path) -> Result<MagneticMap> {
    let format = TableFormat {
        delimiter: b',',
        header: Some(COLUMNS),
        columns: COLUMNS,
        optional: OPTIONAL,
        comments: false,
    };
    let (rows, optional) = read_table(path, &format)?;
    if rows.is_empty() {
        return Err(Error::input(
            path,
            "the map has no nodes (only a header line)",
        ));
    }
    let mut map = MagneticMap::default();
    let mut std = Vec::new();
    for row in rows {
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
    Ok(map)
}

/// Writes a map CSV atomically (with the `std` column when the map has one).
pub fn write_map(path: &Path, map: &MagneticMap) -> Result<()> {
    super::write_atomic(path, |w| write_map_to(w, map).map_err(write_err(path)))
}

fn write_map_to(w: &mut dyn Write, map: &MagneticMap) -> std::io::Result<()> {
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
