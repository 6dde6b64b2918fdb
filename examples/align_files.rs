//! Writes simulated maps (see `maght::testkit::align_pairs`) as CSV files, with
//! the true transforms as JSON, for trying `maght align` by hand:
//!
//! ```sh
//! cargo run --release --example align_files -- DIR [OVERLAP] [NOISE] [SEED]
//! maght align --map DIR/a.csv --map-b DIR/b.csv --out DIR/align.json
//! maght align --maps DIR/maps --out DIR/all.json
//! ```
//!
//! `DIR/a.csv`, `DIR/b.csv`: a pair with about OVERLAP (default 0.6) of B
//! inside A, NOISE µT (default 0.5) per component; `DIR/truth.json`: the
//! true `a_from_b`. `DIR/maps/m0..m3.csv`: the all-pairs scenario of
//! `tests/align.rs` (m0–m1–m2 a chain through one building, m0 and m2 apart,
//! m3 another building); `DIR/maps_truth.json`: each map's true pose in
//! m0's frame (null for m3).

use maght::GravityTransform;
use maght::io::map_csv;
use maght::sim::room::random_transform;
use maght::testkit::align_pairs::{
    BAND, Footprint, PAIR_BUILDING, building, overlapping_pair, sample_map,
};
use serde_json::json;
use std::path::PathBuf;

fn pose(t: &GravityTransform) -> serde_json::Value {
    json!({"x": t.x, "y": t.y, "z": t.z, "yaw": t.yaw})
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let dir = PathBuf::from(
        args.get(1)
            .ok_or("usage: align_files DIR [OVERLAP] [NOISE] [SEED]")?,
    );
    let overlap: f64 = args.get(2).map_or(Ok(0.6), |s| s.parse())?;
    let noise: f64 = args.get(3).map_or(Ok(0.5), |s| s.parse())?;
    let seed: u64 = args.get(4).map_or(Ok(1), |s| s.parse())?;
    std::fs::create_dir_all(dir.join("maps"))?;

    let pair = overlapping_pair(seed, overlap, noise, false);
    map_csv::write_map(&dir.join("a.csv"), &pair.a)?;
    map_csv::write_map(&dir.join("b.csv"), &pair.b)?;
    let mut truth = pose(&pair.a_from_b);
    truth["overlap"] = json!(pair.overlap);
    std::fs::write(
        dir.join("truth.json"),
        serde_json::to_string_pretty(&truth)?,
    )?;

    let field = building(31, PAIR_BUILDING);
    let w_from: Vec<GravityTransform> = (0..4).map(|i| random_transform(300 + i, 100.0)).collect();
    let mut poses = Vec::new();
    for (i, x) in [12.0, 20.0, 29.0].into_iter().enumerate() {
        let disc = Footprint::Disc {
            centre: [x, 18.0],
            radius: 8.0,
        };
        let map = sample_map(
            &field,
            &disc,
            BAND,
            &w_from[i],
            0.5,
            noise,
            40 + i as u64,
            false,
        );
        map_csv::write_map(&dir.join("maps").join(format!("m{i}.csv")), &map)?;
        poses.push(pose(&w_from[0].inverse().compose(&w_from[i])));
    }
    let stranger = Footprint::Disc {
        centre: [20.0, 18.0],
        radius: 8.0,
    };
    let map = sample_map(
        &building(99, PAIR_BUILDING),
        &stranger,
        BAND,
        &w_from[3],
        0.5,
        noise,
        43,
        false,
    );
    map_csv::write_map(&dir.join("maps").join("m3.csv"), &map)?;
    poses.push(serde_json::Value::Null);
    std::fs::write(
        dir.join("maps_truth.json"),
        serde_json::to_string_pretty(&poses)?,
    )?;
    println!("{}", serde_json::to_string(&truth)?);
    Ok(())
}
