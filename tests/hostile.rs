//! Hostile inputs, one table row per defect class of issue [S]: whatever
//! is fed in, `maght` ends with exit code 2 and a message naming the file
//! (and line), or with a correct exit 0; it never panics, never modifies an
//! input, never leaves a temporary file, and a failing command writes none
//! of its outputs.

use maght::sim::room::random_transform;
use maght::testkit::{room, write_scenario};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The files of one case: a small room scenario, a manifest of one
/// recording, a second map (a copy of the first) for `align`.
struct Fx {
    dir: PathBuf,
    map: PathBuf,
    odo: PathBuf,
    mag: PathBuf,
    gt: PathBuf,
    manifest: PathBuf,
    map_b: PathBuf,
}

impl Fx {
    fn new(dir: &Path) -> Fx {
        let files = write_scenario(&room(1, 10.0, 30.0, random_transform(21, 300.0)), dir).unwrap();
        let manifest = dir.join("runs.csv");
        std::fs::write(
            &manifest,
            "name,odometry,mag,ground_truth\nr0,odo.tum,mag.csv,gt.tum\n",
        )
        .unwrap();
        let map_b = dir.join("b.csv");
        std::fs::copy(&files.map, &map_b).unwrap();
        Fx {
            dir: dir.to_path_buf(),
            map: files.map,
            odo: files.odometry,
            mag: files.mag,
            gt: files.ground_truth,
            manifest,
            map_b,
        }
    }

    fn p(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// Replaces line `line` (1-based) of `file` by `text`.
    fn set_line(&self, file: &Path, line: usize, text: &str) {
        let content = std::fs::read_to_string(file).unwrap();
        let mut lines: Vec<&str> = content.lines().collect();
        lines[line - 1] = text;
        std::fs::write(file, lines.join("\n") + "\n").unwrap();
    }

    fn locate(&self, out: &Path, extra: &[&str]) -> Vec<String> {
        let mut v = args(&["locate", "--backend", "cpu", "-q"]);
        for (flag, p) in [
            ("--map", &self.map),
            ("--odometry", &self.odo),
            ("--mag", &self.mag),
            ("--out", &out.to_path_buf()),
        ] {
            v.push(flag.into());
            v.push(s(p));
        }
        v.extend(args(extra));
        v
    }

    fn batch(&self, out: &Path, extra: &[&str]) -> Vec<String> {
        let mut v = args(&["batch", "--backend", "cpu"]);
        v.extend([
            "--map".into(),
            s(&self.map),
            "--manifest".into(),
            s(&self.manifest),
            "--out".into(),
            s(out),
        ]);
        v.extend(args(extra));
        v
    }

    fn eval(&self, results: &Path, extra: &[&str]) -> Vec<String> {
        let mut v = args(&["eval", "-q"]);
        v.extend([
            "--results".into(),
            s(results),
            "--ground-truth".into(),
            s(&self.gt),
            "--odometry".into(),
            s(&self.odo),
        ]);
        v.extend(args(extra));
        v
    }

    fn align(&self, out: &Path, extra: &[&str]) -> Vec<String> {
        let mut v = args(&["align", "--backend", "cpu", "-q"]);
        v.extend([
            "--map".into(),
            s(&self.map),
            "--map-b".into(),
            s(&self.map_b),
            "--out".into(),
            s(out),
        ]);
        v.extend(args(extra));
        v
    }

    fn map_build(&self, out: &Path, extra: &[&str]) -> Vec<String> {
        let mut v = args(&["map", "build", "-q"]);
        v.extend([
            "--poses".into(),
            s(&self.gt),
            "--mag".into(),
            s(&self.mag),
            "--out".into(),
            s(out),
        ]);
        v.extend(args(extra));
        v
    }

    /// A results file of this scenario, made by `locate`.
    fn results(&self) -> PathBuf {
        let out = self.p("results.csv");
        let o = maght(&self.locate(&out, &[]));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        out
    }
}

fn s(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

fn args(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| s.to_string()).collect()
}

fn maght(args: &[String]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_maght"))
        .args(args)
        .output()
        .expect("the maght binary runs")
}

/// What one row expects.
struct Run {
    args: Vec<String>,
    code: i32,
    /// Texts the error output must contain (file, line, flag).
    expect: Vec<String>,
    /// Outputs that must not exist afterwards.
    absent: Vec<PathBuf>,
    /// Files the command may legitimately change (its outputs).
    outputs: Vec<PathBuf>,
}

fn fails(args: Vec<String>, expect: &[&str], absent: &[PathBuf]) -> Run {
    Run {
        args,
        code: 2,
        expect: expect.iter().map(|s| s.to_string()).collect(),
        absent: absent.to_vec(),
        outputs: absent.to_vec(),
    }
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            let kind = e.file_type().unwrap();
            if kind.is_dir() {
                stack.push(p);
            } else if kind.is_file() {
                // Never a fifo: reading one would wait for a writer.
                out.insert(p.clone(), std::fs::read(&p).unwrap_or_default());
            }
        }
    }
    out
}

/// One row: its name and how it prepares its run.
type Row<'a> = (&'a str, &'a dyn Fn(&Fx) -> Run);

/// Runs the rows of one table: each on a fresh scenario, prepared by its
/// closure.
fn table(rows: &[Row]) {
    for (name, make) in rows {
        let tmp = tempfile::tempdir().unwrap();
        let fx = Fx::new(tmp.path());
        let run = make(&fx);
        let before = snapshot(tmp.path());
        let o = maght(&run.args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(
            o.status.code(),
            Some(run.code),
            "{name}: exit code; stderr: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{name}: {stderr}");
        for e in &run.expect {
            assert!(
                stderr.contains(e.as_str()),
                "{name}: expected '{e}' in: {stderr}"
            );
        }
        for a in &run.absent {
            assert!(
                !a.exists() || before.contains_key(a) && before[a] == std::fs::read(a).unwrap(),
                "{name}: {} was written",
                a.display()
            );
        }
        let after = snapshot(tmp.path());
        for (path, bytes) in &before {
            if run.outputs.iter().any(|o| path.starts_with(o)) {
                continue;
            }
            assert_eq!(
                after.get(path),
                Some(bytes),
                "{name}: the input {} was modified or removed",
                path.display()
            );
        }
        let temps: Vec<_> = after
            .keys()
            .filter(|p| {
                let n = p.file_name().unwrap().to_string_lossy();
                n.contains(".tmp") || n.contains(".probe")
            })
            .collect();
        assert!(temps.is_empty(), "{name}: temporary files left: {temps:?}");
    }
}

/// 1. Absurd values and work sizes: errors, not panics or aborts.
#[test]
fn class1_panics_and_aborts() {
    table(&[
        ("odometry 1e308", &|fx| {
            fx.set_line(&fx.odo, 5, "0.13 1e308 0 1.5 0 0 0 1");
            fails(
                fx.locate(&fx.p("r.csv"), &[]),
                &["odo.tum:5", "'tx'"],
                &[fx.p("r.csv")],
            )
        }),
        ("odometry 1e9", &|fx| {
            fx.set_line(&fx.odo, 5, "0.13 1e9 0 1.5 0 0 0 1");
            fails(
                fx.locate(&fx.p("r.csv"), &[]),
                &["odo.tum:5"],
                &[fx.p("r.csv")],
            )
        }),
        ("map build poses 1e9", &|fx| {
            fx.set_line(&fx.gt, 3, "0.066 0 1e9 1.5 0 0 0 1");
            fails(
                fx.map_build(&fx.p("m.csv"), &[]),
                &["gt.tum:3", "'ty'"],
                &[fx.p("m.csv")],
            )
        }),
        ("batch odometry 1e308: summary, exit 3", &|fx| {
            fx.set_line(&fx.odo, 5, "0.13 1e308 0 1.5 0 0 0 1");
            let out = fx.p("out");
            Run {
                args: fx.batch(&out, &[]),
                code: 3,
                expect: vec!["odo.tum:5".into()],
                absent: vec![out.join("r0.csv")],
                outputs: vec![out],
            }
        }),
        ("align map-B node 1e308", &|fx| {
            fx.set_line(&fx.map_b, 4, "1e308,0,1,20,0,-40");
            fails(
                fx.align(&fx.p("a.json"), &[]),
                &["b.csv:4"],
                &[fx.p("a.json")],
            )
        }),
        ("stride 1e-9", &|fx| {
            fails(
                fx.locate(&fx.p("r.csv"), &["--stride", "1e-9"]),
                &["--stride", "windows"],
                &[fx.p("r.csv")],
            )
        }),
        ("batch stride 1e-9", &|fx| {
            let out = fx.p("out");
            Run {
                args: fx.batch(&out, &["--stride", "1e-9"]),
                code: 3,
                expect: vec![],
                absent: vec![out.join("r0.csv")],
                outputs: vec![out],
            }
        }),
        ("align probes 1e9", &|fx| {
            fails(
                fx.align(&fx.p("a.json"), &["--probes", "1000000000"]),
                &["--probes", "1000000000"],
                &[fx.p("a.json")],
            )
        }),
        ("pf particles 2^64 - 1", &|fx| {
            fails(
                fx.locate(
                    &fx.p("r.csv"),
                    &["--method", "pf", "--particles", "18446744073709551615"],
                ),
                &["--particles", "1000000"],
                &[fx.p("r.csv")],
            )
        }),
        ("bench windows 2^64 - 1", &|fx| {
            fails(
                args(&[
                    "bench",
                    "--backend",
                    "cpu",
                    "--nodes",
                    "1000",
                    "--windows",
                    "18446744073709551615",
                ]),
                &["--windows", "10000000"],
                &[fx.p("r.csv")],
            )
        }),
        ("map build max-distance 1e4", &|fx| {
            fails(
                fx.map_build(&fx.p("m.csv"), &["--max-distance", "1e4"]),
                &["--max-distance", "lattice columns"],
                &[fx.p("m.csv")],
            )
        }),
        ("map build height-band 1e9", &|fx| {
            fails(
                fx.map_build(&fx.p("m.csv"), &["--height-band", "1e9"]),
                &["--height-band", "nodes per lattice column"],
                &[fx.p("m.csv")],
            )
        }),
        ("map build l2 1e-9", &|fx| {
            fails(
                fx.map_build(&fx.p("m.csv"), &["--l2", "1e-9"]),
                &["--l2", "length scale"],
                &[fx.p("m.csv")],
            )
        }),
        (
            "map build lambda 1e9 (nodes beyond what maght reads)",
            &|fx| {
                fails(
                    fx.map_build(&fx.p("m.csv"), &["--method", "kernel", "--lambda", "1e9"]),
                    &["m.csv", "not written", "position"],
                    &[fx.p("m.csv")],
                )
            },
        ),
        (
            "simulate sensor-noise 1e9 (a recording maght would refuse)",
            &|fx| {
                let out = fx.p("sim");
                fails(
                    args(&[
                        "simulate",
                        "--scene",
                        "lab",
                        "--duration",
                        "20",
                        "--sensor-noise",
                        "1e9",
                        "--out",
                        &s(&out),
                    ]),
                    &["mag.csv", "not written"],
                    &[out],
                )
            },
        ),
        ("campaign stride 1e-9", &|fx| {
            let out = fx.p("camp");
            fails(
                args(&[
                    "campaign",
                    "--scene",
                    "lab",
                    "--duration",
                    "20",
                    "--lengths",
                    "3",
                    "--methods",
                    "maght",
                    "--stride",
                    "1e-9",
                    "--out",
                    &s(&out),
                ]),
                &["--stride", "10000000"],
                &[out],
            )
        }),
        ("calibrate ridge inf (a NaN model)", &|fx| {
            let out = fx.p("cal");
            fails(
                args(&[
                    "calibrate",
                    "--scene",
                    "lab",
                    "--duration",
                    "20",
                    "--ridge",
                    "inf",
                    "--out",
                    &s(&out),
                ]),
                &["--ridge"],
                &[out],
            )
        }),
        ("jobs 100000", &|fx| {
            fails(
                fx.locate(&fx.p("r.csv"), &["--jobs", "100000"]),
                &["--jobs", "100000"],
                &[fx.p("r.csv")],
            )
        }),
    ]);
}

/// 2. An output that is an input is refused before any work.
#[test]
fn class2_outputs_that_are_inputs() {
    table(&[
        ("locate --out = --mag", &|fx| {
            fails(fx.locate(&fx.mag, &[]), &["--out", "--mag"], &[])
        }),
        ("locate --out = --map by another spelling", &|fx| {
            let other = fx.dir.join(".").join("map.csv");
            fails(fx.locate(&other, &[]), &["--out", "--map"], &[])
        }),
        ("locate --out = --odometry by a hard link", &|fx| {
            let link = fx.p("link.tum");
            std::fs::hard_link(&fx.odo, &link).unwrap();
            fails(fx.locate(&link, &[]), &["--odometry"], &[])
        }),
        ("locate --tum-out = --out", &|fx| {
            let out = fx.p("r.csv");
            fails(
                fx.locate(&out, &["--tum-out", &s(&out)]),
                &["--tum-out", "--out"],
                &[out],
            )
        }),
        ("eval --json = --results", &|fx| {
            let r = fx.results();
            fails(
                fx.eval(&r, &["--json", &s(&r)]),
                &["--json", "--results"],
                &[],
            )
        }),
        ("map build --out = --mag", &|fx| {
            fails(fx.map_build(&fx.mag, &[]), &["--out", "--mag"], &[])
        }),
        ("align --out = --map", &|fx| {
            fails(fx.align(&fx.map, &[]), &["--out", "--map"], &[])
        }),
        ("align --merged-out = --map-b", &|fx| {
            let out = fx.p("a.json");
            fails(
                fx.align(&out, &["--merged-out", &s(&fx.map_b)]),
                &["--merged-out", "--map-b"],
                &[out],
            )
        }),
        ("batch name whose results file is the manifest", &|fx| {
            std::fs::write(
                &fx.manifest,
                "name,odometry,mag,ground_truth\nruns,odo.tum,mag.csv,gt.tum\n",
            )
            .unwrap();
            fails(fx.batch(&fx.dir, &[]), &["runs.csv:2", "manifest"], &[])
        }),
        ("locate --out = --mag-bias BIAS.json", &|fx| {
            let bias = fx.p("bias.json");
            std::fs::write(&bias, r#"{"offset": [0.1, 0.2, 0.3]}"#).unwrap();
            fails(
                fx.locate(&bias, &["--mag-bias", &s(&bias)]),
                &["--out", "--mag-bias"],
                &[],
            )
        }),
        (
            "batch --mag-bias BIAS.json that a results file would be",
            &|fx| {
                let bias = fx.p("r0.csv");
                std::fs::write(&bias, r#"{"offset": [0.1, 0.2, 0.3]}"#).unwrap();
                fails(
                    fx.batch(&fx.dir, &["--mag-bias", &s(&bias)]),
                    &["r0.csv", "--mag-bias"],
                    &[],
                )
            },
        ),
        (
            "batch row's mag_bias that its results file would be",
            &|fx| {
                std::fs::write(fx.p("r1.csv"), r#"{"offset": [0.1, 0.2, 0.3]}"#).unwrap();
                std::fs::write(
                    &fx.manifest,
                    "name,odometry,mag,ground_truth,body_from_mag,mag_bias\n\
                 r1,odo.tum,mag.csv,gt.tum,,r1.csv\n",
                )
                .unwrap();
                fails(fx.batch(&fx.dir, &[]), &["runs.csv:2", "mag_bias"], &[])
            },
        ),
        ("batch name whose results file is an input", &|fx| {
            std::fs::copy(&fx.mag, fx.p("mag2.csv")).unwrap();
            std::fs::write(
                &fx.manifest,
                "name,odometry,mag,ground_truth\nmag2,odo.tum,mag2.csv,gt.tum\n",
            )
            .unwrap();
            fails(fx.batch(&fx.dir, &[]), &["runs.csv:2"], &[])
        }),
    ]);
}

/// 3. A non-regular output is never replaced.
#[test]
fn class3_non_regular_outputs() {
    table(&[
        ("--out a folder", &|fx| {
            let d = fx.p("folder");
            std::fs::create_dir(&d).unwrap();
            fails(fx.locate(&d, &[]), &["folder", "folder"], &[])
        }),
        ("--out a fifo", &|fx| {
            let f = fx.p("fifo");
            let made = Command::new("mkfifo")
                .arg(&f)
                .status()
                .is_ok_and(|s| s.success());
            if !made {
                // No mkfifo here: a folder stands in for the special file.
                std::fs::create_dir(&f).unwrap();
            }
            fails(fx.locate(&f, &[]), &["fifo"], &[])
        }),
    ]);
}

/// 4. A failing second output leaves no first one.
#[test]
fn class4_all_outputs_or_none() {
    table(&[
        ("locate --tum-out in a missing folder", &|fx| {
            let out = fx.p("r.csv");
            let tum = fx.p("missing/dir/f.tum");
            fails(
                fx.locate(&out, &["--tum-out", &s(&tum)]),
                &["missing/dir"],
                &[out],
            )
        }),
        ("eval --per-window in a missing folder with --json", &|fx| {
            let r = fx.results();
            let json = fx.p("e.json");
            let pw = fx.p("missing/pw.csv");
            fails(
                fx.eval(&r, &["--json", &s(&json), "--per-window", &s(&pw)]),
                &["missing"],
                &[json],
            )
        }),
    ]);
}

/// 5. `--resume` removes the temporary files of an interrupted run.
#[test]
fn class5_resume_removes_stale_temps() {
    table(&[("stale .r0.csv.tmpPID", &|fx| {
        let out = fx.p("out");
        std::fs::create_dir(&out).unwrap();
        // A pid far beyond any real one: that process is gone.
        std::fs::write(out.join(".r0.csv.tmp4000000000"), "window,t_sta").unwrap();
        Run {
            args: fx.batch(&out, &["--resume"]),
            code: 0,
            expect: vec![],
            absent: vec![],
            outputs: vec![out],
        }
    })]);
}

/// 6. `--resume` keys on content, not on paths and sizes.
#[test]
fn class6_resume_keys_on_content() {
    table(&[
        ("a replaced map of equal size is refused", &|fx| {
            let out = fx.p("out");
            assert!(maght(&fx.batch(&out, &[])).status.success());
            // Same size, other content: one digit of one field changed.
            let text = std::fs::read_to_string(&fx.map).unwrap();
            let mut lines: Vec<String> = text.lines().map(String::from).collect();
            let last = lines.len() - 1;
            let l = &mut lines[last];
            let c = l.pop().unwrap();
            l.push(if c == '1' { '2' } else { '1' });
            std::fs::write(&fx.map, lines.join("\n") + "\n").unwrap();
            Run {
                args: fx.batch(&out, &["--resume"]),
                code: 2,
                expect: vec!["batch.json".into(), "another map".into()],
                absent: vec![],
                outputs: vec![out],
            }
        }),
        ("the same map by another path resumes", &|fx| {
            let out = fx.p("out");
            assert!(maght(&fx.batch(&out, &[])).status.success());
            let copy = fx.p("copy.csv");
            std::fs::copy(&fx.map, &copy).unwrap();
            let mut a = fx.batch(&out, &["--resume"]);
            let i = a.iter().position(|x| x == "--map").unwrap();
            a[i + 1] = s(&copy);
            Run {
                args: a,
                code: 0,
                expect: vec![],
                absent: vec![],
                outputs: vec![out],
            }
        }),
    ]);
}

/// 7. A map node or survey sample at 1e308 is an error, not NaN or emptiness.
#[test]
fn class7_absurd_map_and_survey_values() {
    table(&[
        ("map node 1e308 in locate", &|fx| {
            fx.set_line(&fx.map, 4, "1e308,0,1,20,0,-40");
            fails(
                fx.locate(&fx.p("r.csv"), &[]),
                &["map.csv:4", "'x'"],
                &[fx.p("r.csv")],
            )
        }),
        ("map field 1e5 µT", &|fx| {
            fx.set_line(&fx.map, 4, "0,0,1,1e5,0,-40");
            fails(
                fx.locate(&fx.p("r.csv"), &[]),
                &["map.csv:4", "'mx'"],
                &[fx.p("r.csv")],
            )
        }),
        ("map build survey sample 1e308", &|fx| {
            fx.set_line(&fx.mag, 7, "0.05,1e308,0,-40");
            fails(
                fx.map_build(&fx.p("m.csv"), &[]),
                &["mag.csv:7", "'mx'"],
                &[fx.p("m.csv")],
            )
        }),
    ]);
}

/// Class 8: `eval` never reports zeros for nothing, checks its flags, and
/// rejects duplicated rows.
#[test]
fn class8_eval() {
    table(&[
        ("no window overlaps the ground truth", &|fx| {
            let r = fx.results();
            let text = std::fs::read_to_string(&fx.gt).unwrap();
            let shifted: String = text
                .lines()
                .map(|l| {
                    let (t, rest) = l.split_once(' ').unwrap();
                    format!("{} {rest}\n", t.parse::<f64>().unwrap() + 1e5)
                })
                .collect();
            std::fs::write(&fx.gt, shifted).unwrap();
            fails(fx.eval(&r, &[]), &["results.csv", "no window"], &[])
        }),
        ("--max-translation nan", &|fx| {
            let r = fx.results();
            fails(
                fx.eval(&r, &["--max-translation", "nan"]),
                &["--max-translation"],
                &[],
            )
        }),
        ("--max-yaw-deg -1", &|fx| {
            let r = fx.results();
            fails(
                fx.eval(&r, &["--max-yaw-deg", "-1"]),
                &["--max-yaw-deg"],
                &[],
            )
        }),
        ("duplicated window row", &|fx| {
            let r = fx.results();
            let text = std::fs::read_to_string(&r).unwrap();
            let lines: Vec<&str> = text.lines().collect();
            let mut dup = lines[..4].to_vec();
            dup.push(lines[3]);
            dup.extend(&lines[4..]);
            std::fs::write(&r, dup.join("\n") + "\n").unwrap();
            fails(
                fx.eval(&r, &[]),
                &["results.csv:5", "already appears on line 4"],
                &[],
            )
        }),
    ]);
}

/// 9. The minor items: messages, early checks, degenerate maps.
#[test]
fn class9_minor() {
    table(&[
        ("an OS error is printed once", &|fx| {
            let d = fx.p("folder");
            std::fs::create_dir(&d).unwrap();
            let mut a = fx.locate(&fx.p("r.csv"), &[]);
            let i = a.iter().position(|x| x == "--map").unwrap();
            a[i + 1] = s(&d);
            fails(
                a,
                &["folder: Is a directory (os error 21)\n"],
                &[fx.p("r.csv")],
            )
        }),
        ("an unusable output folder is named early", &|fx| {
            // A file where the folder should be (permissions do not stop root).
            let out = fx.p("odo.tum/r.csv");
            fails(fx.locate(&out, &[]), &["odo.tum: output folder"], &[])
        }),
        ("too short names the odometry", &|fx| {
            let text = std::fs::read_to_string(&fx.odo).unwrap();
            let short: String = text.lines().take(30).map(|l| format!("{l}\n")).collect();
            std::fs::write(&fx.odo, short).unwrap();
            fails(
                fx.locate(&fx.p("r.csv"), &[]),
                &["odo.tum: recording too short"],
                &[fx.p("r.csv")],
            )
        }),
        ("no overlap names both files", &|fx| {
            let text = std::fs::read_to_string(&fx.odo).unwrap();
            let shifted: String = text
                .lines()
                .map(|l| {
                    let (t, rest) = l.split_once(' ').unwrap();
                    format!("{} {rest}\n", t.parse::<f64>().unwrap() + 1e5)
                })
                .collect();
            std::fs::write(&fx.odo, shifted).unwrap();
            fails(
                fx.locate(&fx.p("r.csv"), &[]),
                &["mag.csv", "odo.tum"],
                &[fx.p("r.csv")],
            )
        }),
        ("a map of identical nodes", &|fx| {
            let node = "1,1,1,20,0,-40\n";
            std::fs::write(&fx.map, format!("x,y,z,mx,my,mz\n{}", node.repeat(5000))).unwrap();
            fails(
                fx.locate(&fx.p("r.csv"), &["--lambda", "0.5"]),
                &["map.csv:3", "already on line 2"],
                &[fx.p("r.csv")],
            )
        }),
    ]);
}
