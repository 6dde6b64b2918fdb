//! Real handheld walks (Kok & Solin 2024, `tests/data/kok2024/`): the
//! `.mat` reader and its conventions, the survey/query split, the
//! converter's output byte for byte, and the kernel-regression map on a
//! synthetic field with a known answer.

mod run_maght;
use maght::io::kok2024::{
    Kok2024Walk, SplitRule, convention_check, read_kok2024, reference_offset, sensor_to_body,
    split_index,
};
use maght::map::kernel::{KernelParams, build_kernel_map};
use maght::recording::PlacedSample;
use nalgebra::Vector3;
use run_maght::{maght, p};
use std::path::{Path, PathBuf};

fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/kok2024")
}

fn eight() -> Kok2024Walk {
    read_kok2024(&data().join("eight.mat")).unwrap()
}

/// The other walks, where the shared data set sits beside the repository.
fn shared_walk(name: &str) -> Option<Kok2024Walk> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/kok2024")
        .join(format!("{name}.mat"));
    if !path.exists() {
        eprintln!("skipped {name}: {} is not there", path.display());
        return None;
    }
    Some(read_kok2024(&path).unwrap())
}

/// Relative paths of the files under `dir`, sorted.
fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let path = e.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                out.push(path.strip_prefix(dir).unwrap().to_path_buf());
            }
        }
    }
    out.sort();
    out
}

#[test]
fn reader_reads_the_fields_with_their_shapes() {
    let walk = eight();
    assert_eq!(walk.len(), 466);
    assert_eq!(walk.mag_sensor.len(), 466);
    assert_eq!(walk.nav_from_body.len(), 466);
    assert_eq!(walk.increments.len(), 465);
    let span = walk.t[465] - walk.t[0];
    assert!((46.0..47.0).contains(&span), "duration {span}");
    // p = [0; cumsum(dPos)]: starts at the origin; the walk is 46 m long.
    assert_eq!(walk.positions_3d()[0], Vector3::zeros());
    let path = *walk.path_lengths().last().unwrap();
    assert!((40.0..52.0).contains(&path), "path {path}");
    assert!(walk.positions().iter().all(|p| p.z == 0.0));
}

#[test]
fn conventions_pass_the_data_sets_checks() {
    let walk = eight();
    let offset = reference_offset("eight").unwrap();
    let c = convention_check(&walk, &offset);
    // Rotations keep |m|.
    assert!(c.max_norm_change < 1e-9, "{}", c.max_norm_change);
    // Finland: the field points down. The README's −42…−51 µT are the
    // walks' means rounded (eight −42.0, square −51.3).
    assert!(
        (-51.5..-41.5).contains(&c.vertical_mean),
        "vertical {}",
        c.vertical_mean
    );
    assert!(c.vertical_std < 3.0, "vertical spread {}", c.vertical_std);
    assert!(
        (12.5..16.0).contains(&c.horizontal_mean),
        "horizontal {}",
        c.horizontal_mean
    );
    // The reference offset, added, brings revisits into agreement.
    assert!(c.revisits_raw.pairs > 50, "{} pairs", c.revisits_raw.pairs);
    assert!(
        c.revisits_offset.mean < 0.6 * c.revisits_raw.mean,
        "{:?}",
        c
    );
    assert!(c.revisits_offset.mean < 2.0, "{:?}", c.revisits_offset);
    // The README's numbers are medians: about 3.4 µT -> 1.2 µT.
    assert!((3.0..3.9).contains(&c.revisits_raw.median), "{c:?}");
    assert!((0.9..1.5).contains(&c.revisits_offset.median), "{c:?}");
    // Subtracting it instead makes them worse: the sign is right.
    let wrong = convention_check(&walk, &-offset);
    assert!(wrong.revisits_offset.mean > c.revisits_raw.mean);
}

#[test]
fn other_conventions_fail_the_checks() {
    // Taking the sensor frame for the body frame, or the quaternion the
    // other way round, does not give a steady downward field.
    let walk = eight();
    let offset = reference_offset("eight").unwrap();
    let vertical = |f: &dyn Fn(usize) -> Vector3<f64>| {
        let v: Vec<f64> = (0..walk.len()).map(|i| f(i).z).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let std = (v.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        (mean, std)
    };
    let right =
        vertical(&|i| walk.nav_from_body[i] * (sensor_to_body(&walk.mag_sensor[i]) + offset));
    let no_turn = vertical(&|i| walk.nav_from_body[i] * (walk.mag_sensor[i] + offset));
    let minus_turn = vertical(&|i| {
        let m = walk.mag_sensor[i];
        walk.nav_from_body[i] * (Vector3::new(m.y, -m.x, m.z) + offset)
    });
    let inverse = vertical(&|i| {
        walk.nav_from_body[i].inverse() * (sensor_to_body(&walk.mag_sensor[i]) + offset)
    });
    assert!(right.0 < -41.5 && right.1 < 3.0, "{right:?}");
    for wrong in [no_turn, minus_turn, inverse] {
        assert!(
            wrong.0 > -30.0 || wrong.1 > 4.0 * right.1,
            "{wrong:?} vs {right:?}"
        );
    }
}

#[test]
fn the_split_ends_the_first_loop() {
    let check = |walk: &Kok2024Walk, lo: f64, hi: f64| {
        let i = split_index(&walk.positions(), &walk.t, &SplitRule::default()).unwrap();
        let t = walk.t[i] - walk.t[0];
        assert!((lo..hi).contains(&t), "{}: split at {t} s", walk.name());
        // Just before it, no sample was a return yet: the rule holds at i
        // and nowhere earlier.
        let earlier = split_index(&walk.positions()[..i], &walk.t[..i], &SplitRule::default());
        assert_eq!(earlier, None);
    };
    check(&eight(), 14.0, 16.0);
    if let Some(w) = shared_walk("square") {
        check(&w, 18.5, 20.5);
    }
    if let Some(w) = shared_walk("library") {
        check(&w, 41.0, 43.0);
    }
}

#[test]
fn other_walks_pass_the_checks_where_the_data_set_is_present() {
    for name in ["square", "library"] {
        let Some(walk) = shared_walk(name) else {
            continue;
        };
        let c = convention_check(&walk, &reference_offset(name).unwrap());
        assert!(c.max_norm_change < 1e-9);
        assert!((-51.5..-41.5).contains(&c.vertical_mean), "{name}: {c:?}");
        assert!(
            c.revisits_offset.mean < c.revisits_raw.mean,
            "{name}: {c:?}"
        );
    }
}

#[test]
fn import_reproduces_the_committed_files_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("eight");
    let o = maght(&[
        "import",
        "kok2024",
        p(&data().join("eight.mat")),
        "--out",
        p(&out),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let committed = data().join("eight");
    let want = files(&committed);
    assert_eq!(files(&out), want, "the set of files differs");
    assert!(want.len() >= 9);
    for f in &want {
        let (a, b) = (
            std::fs::read(committed.join(f)).unwrap(),
            std::fs::read(out.join(f)).unwrap(),
        );
        assert!(a == b, "{} differs from the committed file", f.display());
    }
}

#[test]
fn map_build_kernel_rebuilds_the_committed_map() {
    let dir = tempfile::tempdir().unwrap();
    let committed = data().join("eight");
    let (poses, mag) = (
        committed.join("mapping/gt.tum"),
        committed.join("mapping/mag.csv"),
    );
    let build = |out: &Path, extra: &[&str]| {
        let mut args = vec!["map", "build", "--method", "kernel"];
        args.extend(["--poses", p(&poses), "--mag", p(&mag), "--lambda", "0.2"]);
        args.extend(extra);
        args.extend(["--out", p(out)]);
        let o = maght(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read_to_string(out).unwrap()
    };
    let out = dir.path().join("map.csv");
    let text = build(&out, &[]);
    assert!(text.as_bytes() == std::fs::read(committed.join("map.csv")).unwrap());
    // `map build`'s --max-distance and --height-band reach the kernel
    // method too (they were taken by the GP's flags of the same names and
    // silently ignored).
    let wide = build(
        &dir.path().join("wide.csv"),
        &["--max-distance", "0.6", "--height-band", "0.3"],
    );
    assert!(
        wide.starts_with(
            "# maght-map lambda=0.2 builder=kernel bandwidth=0.2 max_distance=0.6 height_band=0.3"
        ),
        "{}",
        wide.lines().next().unwrap_or("")
    );
    let nodes = |t: &str| t.lines().filter(|l| !l.starts_with('#')).count();
    assert!(nodes(&wide) > 2 * nodes(&text));
}

#[test]
fn import_seed_moves_only_the_odometry_frame() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let mat = data().join("eight.mat");
    for (out, seed) in [(&a, "1"), (&b, "2")] {
        let o = maght(&[
            "import",
            "kok2024",
            p(&mat),
            "--out",
            p(out),
            "--seed",
            seed,
            "-q",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let read = |d: &Path, f: &str| std::fs::read(d.join(f)).unwrap();
    for f in [
        "gt.tum",
        "mag.csv",
        "map.csv",
        "mapping/gt.tum",
        "mapping/mag.csv",
    ] {
        assert!(read(&a, f) == read(&b, f), "{f} depends on the seed");
    }
    assert!(read(&a, "odo.tum") != read(&b, "odo.tum"));
    // The odometry is the truth moved by walk.json's T_wa.
    let json: serde_json::Value = serde_json::from_slice(&read(&a, "walk.json")).unwrap();
    let t = &json["map_from_odom"];
    let f = |k: &str| t[k].as_f64().unwrap();
    let map_from_odom = maght::GravityTransform::new(f("x"), f("y"), f("z"), f("yaw"));
    let odo = maght::io::tum::read_tum(&a.join("odo.tum")).unwrap();
    let gt = maght::io::tum::read_tum(&a.join("gt.tum")).unwrap();
    assert_eq!(odo.poses.len(), gt.poses.len());
    for (o, g) in odo.poses.iter().zip(&gt.poses) {
        assert!((map_from_odom.apply(o.position) - g.position).norm() < 1e-5);
        let r = map_from_odom.rotation() * o.rotation;
        assert!(r.angle_to(&g.rotation) < 1e-6);
    }
}

// ---- bad input -------------------------------------------------------

/// A minimal MATLAB v5 file of real double matrices (column-major data).
fn mat_file(arrays: &[(&str, usize, usize, Vec<f64>)]) -> Vec<u8> {
    let mut out = vec![b' '; 116];
    out[..19].copy_from_slice(b"MATLAB 5.0 MAT-file");
    out.extend_from_slice(&[0; 8]);
    out.extend_from_slice(&0x0100u16.to_le_bytes());
    out.extend_from_slice(b"IM");
    let pad = |v: &mut Vec<u8>| {
        while v.len() % 8 != 0 {
            v.push(0);
        }
    };
    for (name, rows, cols, values) in arrays {
        let mut body = Vec::new();
        let tag = |b: &mut Vec<u8>, ty: u32, n: usize| {
            b.extend_from_slice(&ty.to_le_bytes());
            b.extend_from_slice(&(n as u32).to_le_bytes());
        };
        tag(&mut body, 6, 8); // array flags, miUINT32
        body.extend_from_slice(&6u32.to_le_bytes()); // mxDOUBLE_CLASS
        body.extend_from_slice(&0u32.to_le_bytes());
        tag(&mut body, 5, 8); // dimensions, miINT32
        body.extend_from_slice(&(*rows as i32).to_le_bytes());
        body.extend_from_slice(&(*cols as i32).to_le_bytes());
        tag(&mut body, 1, name.len()); // name, miINT8
        body.extend_from_slice(name.as_bytes());
        pad(&mut body);
        tag(&mut body, 9, values.len() * 8); // real part, miDOUBLE
        for v in values {
            body.extend_from_slice(&v.to_le_bytes());
        }
        pad(&mut body);
        out.extend_from_slice(&14u32.to_le_bytes()); // miMATRIX
        out.extend_from_slice(&(body.len() as u32).to_le_bytes());
        out.extend_from_slice(&body);
    }
    out
}

/// A valid little walk: `n` samples, then `edit` applied.
fn small_walk(n: usize) -> Vec<(&'static str, usize, usize, Vec<f64>)> {
    let t: Vec<f64> = (0..n).map(|i| 0.1 * i as f64).collect();
    let m: Vec<f64> = (0..3 * n).map(|i| [10.0, 5.0, -40.0][i / n]).collect();
    let quat: Vec<f64> = (0..4 * n).map(|i| if i < n { 1.0 } else { 0.0 }).collect();
    let dpos: Vec<f64> = (0..3 * (n - 1))
        .map(|i| if i < n - 1 { 0.1 } else { 0.0 })
        .collect();
    vec![
        ("t", n, 1, t),
        ("m", n, 3, m),
        ("quat", n, 4, quat),
        ("dPos", n - 1, 3, dpos),
    ]
}

fn read_bytes(bytes: &[u8]) -> maght::Result<Kok2024Walk> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("walk.mat");
    std::fs::write(&path, bytes).unwrap();
    read_kok2024(&path)
}

#[test]
fn a_hand_made_file_reads_back() {
    let walk = read_bytes(&mat_file(&small_walk(5))).unwrap();
    assert_eq!(walk.len(), 5);
    assert_eq!(walk.mag_sensor[2], Vector3::new(10.0, 5.0, -40.0));
    assert!((walk.positions()[4].x - 0.4).abs() < 1e-12);
    // Identity attitude: the body field is the sensor field turned by +90°.
    assert_eq!(
        walk.world_fields(&Vector3::zeros())[0],
        Vector3::new(-5.0, 10.0, -40.0)
    );
}

#[test]
fn bad_files_name_the_file_and_the_field() {
    let err = |arrays: Vec<(&'static str, usize, usize, Vec<f64>)>| {
        read_bytes(&mat_file(&arrays)).unwrap_err().to_string()
    };
    let mut missing = small_walk(5);
    missing.retain(|a| a.0 != "dPos");
    let e = err(missing);
    assert!(e.contains("walk.mat") && e.contains("'dPos'"), "{e}");

    let mut short = small_walk(5);
    short[1] = ("m", 4, 3, vec![1.0; 12]);
    let e = err(short);
    assert!(e.contains("'m'") && e.contains("[4, 3]"), "{e}");

    let mut backwards = small_walk(5);
    backwards[0].3[3] = 0.0;
    let e = err(backwards);
    assert!(e.contains("'t'") && e.contains("increase"), "{e}");

    let mut nan = small_walk(5);
    nan[2].3[1] = f64::NAN;
    let e = err(nan);
    assert!(e.contains("'quat'") && e.contains("finite"), "{e}");

    let mut not_unit = small_walk(5);
    not_unit[2].3[0] = 2.0;
    let e = err(not_unit);
    assert!(e.contains("'quat'") && e.contains("row 1"), "{e}");

    let e = read_bytes(b"not a mat file at all")
        .unwrap_err()
        .to_string();
    assert!(e.contains("walk.mat"), "{e}");
}

#[test]
fn import_fails_cleanly_on_a_walk_without_a_return() {
    // A straight line never comes back: no split, and no output written.
    let dir = tempfile::tempdir().unwrap();
    let mat = dir.path().join("line.mat");
    std::fs::write(&mat, mat_file(&small_walk(400))).unwrap();
    let out = dir.path().join("out");
    let o = maght(&["import", "kok2024", p(&mat), "--out", p(&out)]);
    assert_eq!(o.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("line.mat") && stderr.contains("split"),
        "{stderr}"
    );
    assert!(!out.exists());
}

// ---- the kernel map --------------------------------------------------

/// A smooth field with gradients of a few µT per metre.
fn field(p: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(
        14.0 + 3.0 * (p.x / 1.3).sin() * (p.y / 2.1).cos(),
        2.0 + 2.5 * (p.y / 1.7 + 0.3).sin(),
        -46.0 + 2.0 * ((p.x + p.y) / 1.9).cos() + 0.5 * p.z,
    )
}

/// A lawn-mower walk at height `z` over a 6 × 4 m room, 0.1 m steps, lanes
/// 0.8 m apart, with a deterministic ±`noise` µT error on each component.
fn lawnmower(z: f64, noise: f64) -> Vec<PlacedSample> {
    let mut out = Vec::new();
    let mut k = 0u64;
    for lane in 0..6 {
        let y = 0.8 * lane as f64;
        for i in 0..=60 {
            let x = if lane % 2 == 0 {
                0.1 * i as f64
            } else {
                6.0 - 0.1 * i as f64
            };
            let position = Vector3::new(x, y, z);
            // A cheap deterministic pseudo-noise in [−noise, noise].
            let e = Vector3::from_fn(|c, _| {
                k = k
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407 + c as u64);
                noise * (2.0 * ((k >> 11) as f64 / (1u64 << 53) as f64) - 1.0)
            });
            out.push(PlacedSample {
                t: out.len() as f64 * 0.1,
                position,
                field: field(&position) + e,
                path: out.len() as f64 * 0.1,
            });
        }
    }
    out
}

#[test]
fn kernel_map_recovers_a_smooth_field() {
    let samples = lawnmower(1.0, 0.5);
    let params = KernelParams::new(0.2);
    let built = build_kernel_map(&samples, &params).unwrap();
    let map = &built.map;
    assert!(map.len() > 500, "{} nodes", map.len());
    let errors: Vec<f64> = map
        .positions
        .iter()
        .zip(&map.fields)
        .map(|(p, m)| (m - field(p)).norm())
        .collect();
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    let max = errors.iter().cloned().fold(0.0, f64::max);
    eprintln!(
        "kernel map: {} nodes, RMS error {rms:.3} µT, max {max:.3} µT",
        map.len()
    );
    assert!(rms < 0.45, "RMS error {rms} µT");
    assert!(max < 1.2, "largest error {max} µT");
    // The std column is the local spread: about the noise (uniform ±0.5 µT
    // has a std of 0.29), not zero and not the field's range.
    let std = map.std.as_ref().unwrap();
    let mean_std = std.iter().sum::<f64>() / std.len() as f64;
    eprintln!("mean std {mean_std:.3} µT");
    assert!((0.15..0.6).contains(&mean_std), "mean std {mean_std}");
}

#[test]
fn kernel_map_keeps_only_covered_nodes() {
    let samples = lawnmower(1.0, 0.0);
    let lambda = 0.2;
    let params = KernelParams::new(lambda);
    let (reach, band) = (params.max_distance(), params.height_band());
    assert!((reach - 0.3).abs() < 1e-12 && (band - 0.1).abs() < 1e-12);
    let built = build_kernel_map(&samples, &params).unwrap();
    for p in &built.map.positions {
        // Within the height band of the (planar) survey: nothing far above it.
        assert!((p.z - 1.0).abs() <= band + 1e-9, "node at z = {}", p.z);
        // Within reach of a sample horizontally.
        let d = samples
            .iter()
            .map(|s| (s.position - p).xy().norm())
            .fold(f64::INFINITY, f64::min);
        assert!(d <= reach + 1e-9, "node {p:?} is {d} m from the survey");
    }
    // Between lanes (0.8 m apart) there are no nodes: y = 0.4 is 0.4 m from both.
    assert!(built.map.positions.iter().all(|p| (p.y - 0.4).abs() > 0.05));
    // Every lattice column over the walk has a node: each sample has one
    // within λ horizontally.
    for s in &samples {
        let d = built
            .map
            .positions
            .iter()
            .map(|p| (s.position - p).xy().norm())
            .fold(f64::INFINITY, f64::min);
        assert!(d <= lambda, "sample {:?} has no node within λ", s.position);
    }
    // A wider band and reach keep more nodes, the extra ones further out.
    let wide = KernelParams {
        height_band: Some(0.5),
        max_distance: Some(0.6),
        ..params
    };
    let more = build_kernel_map(&samples, &wide).unwrap();
    assert!(more.map.len() > built.map.len());
    assert!(more.map.positions.iter().any(|p| (p.z - 1.0).abs() > 0.3));
}

#[test]
fn kernel_map_does_not_depend_on_the_thread_count() {
    let samples = lawnmower(0.0, 0.5);
    let params = KernelParams::new(0.2);
    let all = build_kernel_map(&samples, &params).unwrap().map;
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| build_kernel_map(&samples, &params).unwrap().map);
    assert_eq!(all, one);
}

#[test]
fn truncated_files_are_errors_not_panics() {
    let bytes = std::fs::read(data().join("eight.mat")).unwrap();
    let n = bytes.len();
    // Up to half the file, the fields are incomplete: an error naming the
    // file. Further on, only trailing fields the reader does not use may be
    // cut; whatever the outcome, it returns instead of panicking.
    for cut in [0, 3, 100, 127, 128, 136, 300, n / 3, n / 2] {
        let e = read_bytes(&bytes[..cut]).unwrap_err().to_string();
        assert!(e.contains("walk.mat"), "cut at {cut}: {e}");
    }
    for cut in [n - 9, n - 1] {
        if let Ok(walk) = read_bytes(&bytes[..cut]) {
            assert_eq!(walk.len(), 466);
        }
    }
}
