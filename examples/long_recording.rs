//! Writes a long recording through the analytic room fixture, for memory
//! and throughput runs of `maght batch`:
//!
//! ```text
//! cargo run --release --example long_recording -- OUT_DIR SECONDS
//! ```
//!
//! `OUT_DIR` gets `map.csv`, `odo.tum`, `mag.csv`, `gt.tum` and `runs.csv`
//! (a one-line manifest). At 1.2 m/s, a stride of 0.01 m gives about 120
//! windows per second of walk: 8 400 s give 10⁶ windows.
use maght::sim::room::random_transform;
use maght::testkit::{room, write_scenario};
use std::path::PathBuf;

fn main() -> maght::Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = PathBuf::from(args.next().unwrap_or_else(|| "long".into()));
    let seconds: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(600.0);
    std::fs::create_dir_all(&dir).map_err(|e| maght::Error::io(&dir, e))?;
    let scenario = room(1, 20.0, seconds, random_transform(2, 100.0));
    write_scenario(&scenario, &dir)?;
    let manifest = dir.join("runs.csv");
    std::fs::write(
        &manifest,
        "name,odometry,mag,ground_truth\nlong,odo.tum,mag.csv,gt.tum\n",
    )
    .map_err(|e| maght::Error::io(&manifest, e))?;
    println!(
        "wrote {} ({} magnetometer samples)",
        dir.display(),
        scenario.mag.len()
    );
    Ok(())
}
