//! A fuzz corpus on stable Rust: proptest generates malformed and extreme
//! map, TUM, magnetometer, results and manifest files and feeds them to the
//! readers. Whatever the file, a reader returns its value or an input
//! error (the command line's exit code 2) that names the file, and the line
//! where it is a line's fault; it never panics.
//!
//! The quick variant runs in CI (a few hundred files per reader); the long
//! one (`cargo test --release --test fuzz_readers -- --ignored`) runs 10⁵
//! per reader, its count and time are in BENCHMARKS.md.

use maght::io::{mag_csv, map_csv, results, tum};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use std::path::Path;

/// One field: mostly plausible numbers, often hostile text.
fn field() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => (-50.0f64..50.0).prop_map(|v| format!("{v}")),
        2 => (0u32..1000).prop_map(|v| v.to_string()),
        1 => Just("1e308".to_string()),
        1 => Just("-1e308".to_string()),
        1 => Just("1e9".to_string()),
        1 => Just("1e5".to_string()),
        1 => Just("nan".to_string()),
        1 => Just("inf".to_string()),
        1 => Just("-0".to_string()),
        1 => Just("1e-320".to_string()),
        1 => Just(String::new()),
        1 => Just(" ".to_string()),
        1 => Just("abc".to_string()),
        1 => Just("found".to_string()),
        1 => Just("none".to_string()),
        1 => Just("\"q,uoted\"".to_string()),
        1 => Just("\u{feff}".to_string()),
        1 => Just("18446744073709551616".to_string()),
        1 => "[ -~]{0,6}",
        1 => any::<u8>().prop_map(|b| String::from_utf8_lossy(&[b]).into_owned()),
    ]
}

/// One line of `sep`-separated fields, sometimes with CR or a comment.
fn line(sep: &'static str, width: usize) -> impl Strategy<Value = String> {
    (
        prop::collection::vec(field(), 0..width + 3),
        prop_oneof![8 => Just(""), 1 => Just("\r"), 1 => Just("#")],
    )
        .prop_map(move |(fields, extra)| match extra {
            "#" => format!("#{}", fields.join(sep)),
            e => format!("{}{e}", fields.join(sep)),
        })
}

/// A whole file: a header (right, wrong or absent), lines, optional BOM,
/// optional missing final newline; or raw bytes.
fn file(header: &'static str, sep: &'static str, width: usize) -> impl Strategy<Value = Vec<u8>> {
    let text = (
        prop_oneof![
            6 => Just(header.to_string()),
            1 => Just(String::new()),
            1 => "[a-z,_ ]{0,20}",
            1 => Just(format!("\u{feff}{header}")),
            1 => Just("# maght-map lambda=0.5".to_string()),
            1 => Just("# maght-map lambda=nan".to_string()),
        ],
        prop::collection::vec(line(sep, width), 0..12),
        any::<bool>(),
    )
        .prop_map(|(head, lines, newline)| {
            let mut t = head;
            for l in lines {
                t.push('\n');
                t.push_str(&l);
            }
            if newline {
                t.push('\n');
            }
            t.into_bytes()
        });
    prop_oneof![9 => text, 1 => prop::collection::vec(any::<u8>(), 0..64)]
}

/// Checks one reader's outcome: a value, or an input error naming `path`
/// (and a line ≥ 1 for a line's fault).
fn check<T>(path: &Path, outcome: maght::Result<T>) -> Result<(), TestCaseError> {
    if let Err(e) = outcome {
        prop_assert!(e.is_input_error(), "not an input error: {e}");
        let text = e.to_string();
        prop_assert!(
            text.starts_with(&path.display().to_string()),
            "error does not name the file: {text}"
        );
        if let maght::Error::Parse { line, .. } = e {
            prop_assert!(line >= 1, "line 0 in: {text}");
        }
    }
    Ok(())
}

/// A reader's name, its file generator and its check.
type Reader = (
    &'static str,
    BoxedStrategy<Vec<u8>>,
    fn(&Path) -> Result<(), TestCaseError>,
);

/// Runs `cases` generated files through every reader.
fn fuzz(cases: u32) {
    let dir = tempfile::tempdir().unwrap();
    let readers: Vec<Reader> = vec![
        ("map.csv", file("x,y,z,mx,my,mz", ",", 7).boxed(), |p| {
            check(p, map_csv::read_map(p))
        }),
        ("odo.tum", file("", " ", 8).boxed(), |p| {
            check(p, tum::read_tum(p))
        }),
        ("mag.csv", file("t,mx,my,mz", ",", 4).boxed(), |p| {
            check(p, mag_csv::read_mag(p))
        }),
        (
            "results.csv",
            file("window,t_start,t_end,status,x,y,z,yaw", ",", 8).boxed(),
            |p| check(p, results::read_results(p)),
        ),
        (
            "runs.csv",
            file("name,odometry,mag,ground_truth,body_from_mag", ",", 5).boxed(),
            |p| check(p, maght::batch::read_manifest(p)),
        ),
    ];
    for (name, strategy, read) in readers {
        let path = dir.path().join(name);
        let mut runner = TestRunner::new(Config {
            cases,
            failure_persistence: None,
            ..Config::default()
        });
        let start = std::time::Instant::now();
        runner
            .run(&strategy, |bytes| {
                std::fs::write(&path, &bytes).unwrap();
                read(&path)
            })
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        eprintln!(
            "{name}: {cases} generated files, {:.2} s",
            start.elapsed().as_secs_f64()
        );
    }
}

#[test]
fn readers_survive_hostile_files_quick() {
    fuzz(300);
}

#[test]
#[ignore = "long: 10^5 files per reader (see BENCHMARKS.md)"]
fn readers_survive_hostile_files_long() {
    fuzz(100_000);
}
