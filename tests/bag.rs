//! ROS 2 bags in and out (`--bag`, `import --bag`, a manifest's `bag`
//! column, `--mcap-out`), on bags these tests write themselves with the
//! `mcap` crate's writer and a CDR encoder of their own (independent of
//! maght's message structs), and on a bag rosbag2 itself wrote
//! (`tests/data/rosbag2_talker`).
#![cfg(feature = "ros")]

mod run_maght;
use maght::io::bag::msgs::{names, schema_text};
use maght::io::dataset::DatasetFiles;
use maght::io::{mag_csv, map_csv, tum};
use maght::recording::MagSample;
use maght::sim::room::random_transform;
use maght::testkit::{oracle, write_scenario};
use maght::trajectory::{StampedPose, Trajectory};
use nalgebra::{UnitQuaternion, Vector3};
use run_maght::{maght, p};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;

fn ok(o: &Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Exit code 2 with every piece of `want` in the message.
fn fails_with(o: &Output, want: &[&str]) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    for w in want {
        assert!(err.contains(w), "'{w}' not in: {err}");
    }
}

/// Epoch-like stamps, as ROS 2 bags hold (beyond 2^53 ns).
const EPOCH: f64 = 1_700_000_000.0;

/// The oracle scenario with its timestamps moved to the epoch and rounded
/// to the nanosecond (what a ROS 2 stamp holds), written as contract files.
fn scenario(dir: &Path) -> DatasetFiles {
    let mut s = oracle(1, random_transform(21, 300.0));
    let ns = |t: f64| ((EPOCH + t) * 1e9).round() / 1e9;
    for traj in [&mut s.odometry, &mut s.ground_truth] {
        for pose in &mut traj.poses {
            pose.t = ns(pose.t);
        }
    }
    for m in &mut s.mag {
        m.t = ns(m.t);
    }
    write_scenario(&s, dir).unwrap()
}

/// Classic CDR, as ROS 2 writes it: the encapsulation header, then
/// primitives aligned to their size from the byte after it; little-endian
/// (`new`, what x86 and ARM hosts write) or big-endian (`big_endian`).
struct Cdr(Vec<u8>, bool);

impl Cdr {
    fn new() -> Self {
        Cdr(vec![0, 1, 0, 0], false)
    }
    fn big_endian() -> Self {
        Cdr(vec![0, 0, 0, 0], true)
    }
    fn align(&mut self, n: usize) {
        while (self.0.len() - 4) % n != 0 {
            self.0.push(0);
        }
    }
    fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        let b = if self.1 {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        };
        self.0.extend(b);
        self
    }
    fn i32(&mut self, v: i32) -> &mut Self {
        self.u32(v as u32)
    }
    fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        let b = if self.1 {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        };
        self.0.extend(b);
        self
    }
    fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.0.extend(s.as_bytes());
        self.0.push(0);
        self
    }
    fn header(&mut self, t: f64, frame: &str) -> &mut Self {
        let sec = t.floor();
        let mut ns = ((t - sec) * 1e9).round() as u32;
        let mut sec = sec as i32;
        if ns >= 1_000_000_000 {
            sec += 1;
            ns -= 1_000_000_000;
        }
        self.i32(sec).u32(ns).string(frame)
    }
    fn pose(&mut self, position: &Vector3<f64>, q: &UnitQuaternion<f64>) -> &mut Self {
        for v in [position.x, position.y, position.z, q.i, q.j, q.k, q.w] {
            self.f64(v);
        }
        self
    }
    fn zeros(&mut self, n: usize) -> &mut Self {
        for _ in 0..n {
            self.f64(0.0);
        }
        self
    }
    fn done(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.0)
    }
}

fn mag_msg(m: &MagSample, frame: &str) -> Vec<u8> {
    mag_msg_in(Cdr::new(), m, frame)
}

fn mag_msg_in(mut c: Cdr, m: &MagSample, frame: &str) -> Vec<u8> {
    c.header(m.t, frame);
    for v in [m.field.x, m.field.y, m.field.z] {
        c.f64(v / 1e6);
    }
    c.zeros(9).done()
}

fn odometry_msg(p: &StampedPose, frame: &str, child: &str) -> Vec<u8> {
    odometry_msg_in(Cdr::new(), p, frame, child)
}

fn odometry_msg_in(mut c: Cdr, p: &StampedPose, frame: &str, child: &str) -> Vec<u8> {
    c.header(p.t, frame)
        .string(child)
        .pose(&p.position, &p.rotation);
    c.zeros(36).zeros(6).zeros(36).done()
}

fn pose_stamped_msg(p: &StampedPose, frame: &str) -> Vec<u8> {
    Cdr::new()
        .header(p.t, frame)
        .pose(&p.position, &p.rotation)
        .done()
}

fn tf_msg(transforms: &[(&StampedPose, &str, &str)]) -> Vec<u8> {
    let mut c = Cdr::new();
    c.u32(transforms.len() as u32);
    for (p, parent, child) in transforms {
        c.header(p.t, parent)
            .string(child)
            .pose(&p.position, &p.rotation);
    }
    c.done()
}

/// A topic to write: name, schema name (`None`: schemaless), message
/// encoding, and (log time in s, bytes) messages.
struct Topic {
    name: &'static str,
    schema: Option<&'static str>,
    encoding: &'static str,
    messages: Vec<(f64, Vec<u8>)>,
}

impl Topic {
    fn cdr(name: &'static str, schema: &'static str, messages: Vec<(f64, Vec<u8>)>) -> Self {
        Topic {
            name,
            schema: Some(schema),
            encoding: "cdr",
            messages,
        }
    }
}

/// Writes the topics as an MCAP file with the `mcap` crate, messages in
/// log-time order (receive times: 20–60 ms after the stamps, so out of
/// stamp order across topics and within a topic).
fn write_bag(path: &Path, compression: Option<mcap::Compression>, topics: &[Topic]) {
    write_bag_with(
        path,
        mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(64 * 1024)),
        topics,
    );
}

/// [`write_bag`] with the writer's layout given.
fn write_bag_with(path: &Path, options: mcap::WriteOptions, topics: &[Topic]) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut writer = options.profile("ros2").create(file).unwrap();
    let mut all = Vec::new();
    for topic in topics {
        let schema_id = match topic.schema {
            Some(s) => {
                let text = schema_text(s).unwrap_or_else(|| format!("# {s}\n"));
                let encoding = if topic.encoding == "cdr" {
                    "ros2msg"
                } else {
                    "jsonschema"
                };
                writer.add_schema(s, encoding, text.as_bytes()).unwrap()
            }
            None => 0,
        };
        let channel = writer
            .add_channel(schema_id, topic.name, topic.encoding, &BTreeMap::new())
            .unwrap();
        for (i, (t, data)) in topic.messages.iter().enumerate() {
            let delay = 0.02 + 0.04 * ((i * 7919) % 13) as f64 / 13.0;
            let ns = ((t + delay) * 1e9) as u64;
            all.push((ns, channel, i as u32, data));
        }
    }
    all.sort_by_key(|m| m.0);
    for (ns, channel, seq, data) in all {
        writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: channel,
                    sequence: seq,
                    log_time: ns,
                    publish_time: ns,
                },
                data,
            )
            .unwrap();
    }
    writer.finish().unwrap();
}

/// A rosbag2 folder's `metadata.yaml` naming its MCAP files in order.
fn write_metadata(folder: &Path, files: &[&str]) {
    let mut text = String::from(
        "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n  \
         relative_file_paths:\n",
    );
    for f in files {
        text.push_str(&format!("  - {f}\n"));
    }
    std::fs::write(folder.join("metadata.yaml"), text).unwrap();
}

struct Recorded {
    odometry: Trajectory,
    mag: Vec<MagSample>,
}

fn recorded(files: &DatasetFiles) -> Recorded {
    Recorded {
        odometry: tum::read_tum(&files.odometry).unwrap(),
        mag: mag_csv::read_mag(&files.mag).unwrap(),
    }
}

fn mag_topic(name: &'static str, mag: &[MagSample], frame: &str) -> Topic {
    Topic::cdr(
        name,
        names::MAGNETIC_FIELD,
        mag.iter().map(|m| (m.t, mag_msg(m, frame))).collect(),
    )
}

fn odom_topic(name: &'static str, odometry: &Trajectory) -> Topic {
    Topic::cdr(
        name,
        names::ODOMETRY,
        odometry
            .poses
            .iter()
            .map(|p| (p.t, odometry_msg(p, "odom", "base_link")))
            .collect(),
    )
}

/// Topics maght has no use for: an image, a JSON topic, a schemaless one.
fn distractors(odometry: &Trajectory) -> Vec<Topic> {
    let times: Vec<f64> = odometry.poses.iter().step_by(10).map(|p| p.t).collect();
    vec![
        Topic::cdr(
            "/camera/image_raw",
            "sensor_msgs/msg/Image",
            times.iter().map(|&t| (t, vec![7u8; 3000])).collect(),
        ),
        Topic {
            name: "/diagnostics",
            schema: Some("diagnostic_msgs/msg/DiagnosticArray"),
            encoding: "json",
            messages: times
                .iter()
                .map(|&t| (t, b"{\"status\":[]}".to_vec()))
                .collect(),
        },
        Topic {
            name: "/raw",
            schema: None,
            encoding: "",
            messages: times.iter().map(|&t| (t, vec![1, 2, 3])).collect(),
        },
    ]
}

fn locate_files(files: &DatasetFiles, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "locate",
        "--map",
        p(&files.map),
        "--odometry",
        p(&files.odometry),
        "--mag",
        p(&files.mag),
        "--out",
        p(out),
        "--backend",
        "cpu",
    ];
    args.extend_from_slice(extra);
    maght(&args)
}

fn locate_bag(map: &Path, bag: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "locate",
        "--map",
        p(map),
        "--bag",
        p(bag),
        "--out",
        p(out),
        "--backend",
        "cpu",
    ];
    args.extend_from_slice(extra);
    maght(&args)
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap()
}

/// The results of the files, once per test.
fn files_results(dir: &Path, files: &DatasetFiles) -> String {
    let out = dir.join("files.csv");
    ok(&locate_files(files, &out, &[]));
    read(&out)
}

#[test]
fn a_bag_of_the_files_gives_their_results_byte_for_byte_and_imports_back_to_them() {
    let dir = tempfile::tempdir().unwrap();
    let files = scenario(dir.path());
    let expected = files_results(dir.path(), &files);
    assert!(expected.matches(",found,").count() >= 50, "{expected}");
    let r = recorded(&files);
    let bag = dir.path().join("run.mcap");
    write_bag(
        &bag,
        None,
        &[
            mag_topic("/imu/mag", &r.mag, "base_link"),
            odom_topic("/odom", &r.odometry),
        ],
    );
    let out = dir.path().join("bag.csv");
    let o = locate_bag(&files.map, &bag, &out, &[]);
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stderr).contains("magnetometer '/imu/mag'"));
    assert_eq!(read(&out), expected);

    // A rosbag2 folder: metadata.yaml naming the file.
    let folder = dir.path().join("rosbag");
    std::fs::create_dir(&folder).unwrap();
    std::fs::copy(&bag, folder.join("rosbag_0.mcap")).unwrap();
    write_metadata(&folder, &["rosbag_0.mcap"]);
    let out = dir.path().join("folder.csv");
    ok(&locate_bag(&files.map, &folder, &out, &[]));
    assert_eq!(read(&out), expected);

    // import --bag writes the contract files: the magnetometer byte for
    // byte the original, the odometry's stamps and positions too, its
    // quaternions to the last printed digit (the TUM reader normalised
    // them before they went into the bag).
    let imported = dir.path().join("imported");
    ok(&maght(&["import", "--bag", p(&bag), "--out", p(&imported)]));
    assert_eq!(read(&imported.join("mag.csv")), read(&files.mag));
    let (a, b) = (read(&imported.join("odo.tum")), read(&files.odometry));
    assert_eq!(a.lines().count(), b.lines().count());
    for (x, y) in a.lines().zip(b.lines()) {
        let (x, y): (Vec<&str>, Vec<&str>) = (x.split(' ').collect(), y.split(' ').collect());
        assert_eq!(x[..4], y[..4]);
        for (u, v) in x[4..].iter().zip(&y[4..]) {
            let (u, v): (f64, f64) = (u.parse().unwrap(), v.parse().unwrap());
            assert!((u - v).abs() <= 1.5e-9, "{u} vs {v}");
        }
    }
}

/// Bags laid out as other recorders write them give the files' results
/// byte for byte: a rosbag2 folder split in two files by time (as `ros2 bag
/// record --max-bag-duration` does) whose channels are numbered the other
/// way round in the second; the first file unchunked, without a summary
/// section or indexes, the second in lz4 chunks of 4 KiB; big-endian CDR
/// payloads; ROS 1 style schema names (`sensor_msgs/MagneticField`), as some
/// converters write them.
#[test]
fn bags_laid_out_as_other_recorders_write_them_give_the_files_results() {
    let dir = tempfile::tempdir().unwrap();
    let files = scenario(dir.path());
    let expected = files_results(dir.path(), &files);
    let r = recorded(&files);
    let split = r.odometry.poses[r.odometry.poses.len() / 2].t;
    let part = |first: bool| -> Vec<Topic> {
        let keep = |t: f64| (t < split) == first;
        let mag = Topic::cdr(
            "/imu/mag",
            "sensor_msgs/MagneticField",
            r.mag
                .iter()
                .filter(|m| keep(m.t))
                .map(|m| (m.t, mag_msg_in(Cdr::big_endian(), m, "base_link")))
                .collect(),
        );
        let odom = Topic::cdr(
            "/odom",
            "nav_msgs/Odometry",
            r.odometry
                .poses
                .iter()
                .filter(|p| keep(p.t))
                .map(|p| {
                    let msg = odometry_msg_in(Cdr::big_endian(), p, "odom", "base_link");
                    (p.t, msg)
                })
                .collect(),
        );
        if first {
            vec![mag, odom]
        } else {
            vec![odom, mag]
        }
    };
    let folder = dir.path().join("split");
    std::fs::create_dir(&folder).unwrap();
    write_bag_with(
        &folder.join("split_0.mcap"),
        mcap::WriteOptions::new()
            .use_chunks(false)
            .emit_summary_records(false)
            .emit_summary_offsets(false)
            .emit_statistics(false)
            .emit_message_indexes(false)
            .emit_chunk_indexes(false),
        &part(true),
    );
    write_bag_with(
        &folder.join("split_1.mcap"),
        mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Lz4))
            .chunk_size(Some(4096)),
        &part(false),
    );
    write_metadata(&folder, &["split_0.mcap", "split_1.mcap"]);
    let out = dir.path().join("split.csv");
    ok(&locate_bag(&files.map, &folder, &out, &[]));
    assert_eq!(read(&out), expected);
}

#[test]
fn compressed_bags_with_distractors_pick_topics_by_type_and_by_flag() {
    let dir = tempfile::tempdir().unwrap();
    let files = scenario(dir.path());
    let expected = files_results(dir.path(), &files);
    let r = recorded(&files);
    // A second magnetometer (the raw one, offset) and a second pose topic.
    let raw: Vec<MagSample> = r
        .mag
        .iter()
        .map(|m| MagSample {
            t: m.t,
            field: m.field + Vector3::new(30.0, -20.0, 10.0),
        })
        .collect();
    let goals: Vec<(f64, Vec<u8>)> = r
        .odometry
        .poses
        .iter()
        .step_by(50)
        .map(|p| (p.t, pose_stamped_msg(p, "map")))
        .collect();
    for (name, compression) in [
        ("zstd", mcap::Compression::Zstd),
        ("lz4", mcap::Compression::Lz4),
    ] {
        let bag = dir.path().join(format!("{name}.mcap"));
        let mut topics = distractors(&r.odometry);
        topics.push(mag_topic("/imu/mag", &r.mag, "base_link"));
        topics.push(mag_topic("/imu/mag_uncalibrated", &raw, "base_link"));
        topics.push(odom_topic("/odom", &r.odometry));
        topics.push(Topic::cdr("/goal_pose", names::POSE_STAMPED, goals.clone()));
        write_bag(&bag, Some(compression), &topics);
        let head = std::fs::read(&bag).unwrap();
        assert!(
            head.windows(name.len()).any(|w| w == name.as_bytes()),
            "{name} chunks"
        );

        let out = dir.path().join(format!("{name}.csv"));
        fails_with(
            &locate_bag(&files.map, &bag, &out, &[]),
            &[
                "several sensor_msgs/msg/MagneticField topics",
                "'/imu/mag' (",
                "'/imu/mag_uncalibrated' (",
                "--mag-topic",
            ],
        );
        fails_with(
            &locate_bag(&files.map, &bag, &out, &["--mag-topic", "/imu/mag"]),
            &[
                "several nav_msgs/msg/Odometry or geometry_msgs/msg/PoseStamped topics",
                "'/goal_pose'",
                "'/odom'",
                "--odom-topic",
            ],
        );
        fails_with(
            &locate_bag(
                &files.map,
                &bag,
                &out,
                &["--mag-topic", "/camera/image_raw"],
            ),
            &["--mag-topic '/camera/image_raw' is a sensor_msgs/msg/Image topic"],
        );
        assert!(!out.exists(), "a failed run writes nothing");
        ok(&locate_bag(
            &files.map,
            &bag,
            &out,
            &["--mag-topic", "/imu/mag", "--odom-topic", "/odom"],
        ));
        assert_eq!(read(&out), expected, "{name}");
    }
}

/// One results line's window, status, and position and yaw when found.
type Row = (String, String, Option<(Vector3<f64>, f64)>);

/// A results file's rows.
fn rows(text: &str) -> Vec<Row> {
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let pose = (f[3] == "found").then(|| {
                let v = |i: usize| f[i].parse::<f64>().unwrap();
                (Vector3::new(v(4), v(5), v(6)), v(7))
            });
            (f[0].to_string(), f[3].to_string(), pose)
        })
        .collect()
}

/// The same decisions, and poses within 1 mm and 0.01°.
fn agree(a: &str, b: &str) {
    let (a, b) = (rows(a), rows(b));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!((&x.0, &x.1), (&y.0, &y.1));
        if let (Some((pa, ya)), Some((pb, yb))) = (x.2, y.2) {
            assert!(
                (pa - pb).norm() < 1e-3,
                "window {}: {:?} vs {:?}",
                x.0,
                pa.as_slice(),
                pb.as_slice()
            );
            let dyaw = (ya - yb + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
                - std::f64::consts::PI;
            assert!(
                dyaw.abs().to_degrees() < 0.01,
                "window {}: yaw {ya} vs {yb}",
                x.0
            );
        }
    }
}

#[test]
fn a_tf_chain_and_a_magnetometer_in_another_frame_agree_with_the_files() {
    let dir = tempfile::tempdir().unwrap();
    let files = scenario(dir.path());
    // Default settings on both sides: `--mag-bias auto` estimates the
    // offset in the body frame, whatever the magnetometer's mounting.
    let files_out = dir.path().join("files.csv");
    let o = locate_files(&files, &files_out, &[]);
    ok(&o);
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("fitted against the map"),
        "the offset is estimated and fitted: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let expected = read(&files_out);
    let r = recorded(&files);
    // The magnetometer is mounted turned (yaw 90°, roll 10°) in imu_link.
    let body_from_mag = UnitQuaternion::from_euler_angles(0.1745, 0.0, std::f64::consts::FRAC_PI_2);
    let mag_in_imu: Vec<MagSample> = r
        .mag
        .iter()
        .map(|m| MagSample {
            t: m.t,
            field: body_from_mag.inverse() * m.field,
        })
        .collect();
    let tf: Vec<(f64, Vec<u8>)> = r
        .odometry
        .poses
        .iter()
        .map(|p| (p.t, tf_msg(&[(p, "odom", "base_link")])))
        .collect();
    let mount = StampedPose {
        t: r.odometry.poses[0].t,
        position: Vector3::new(0.1, 0.0, 0.3),
        rotation: body_from_mag,
    };
    let camera = StampedPose {
        rotation: UnitQuaternion::identity(),
        ..mount
    };
    let tf_static = Topic::cdr(
        "/tf_static",
        names::TF_MESSAGE,
        vec![(
            mount.t,
            tf_msg(&[
                (&mount, "base_link", "imu_link"),
                (&camera, "base_link", "camera"),
            ]),
        )],
    );
    let bag = dir.path().join("tf.mcap");
    write_bag(
        &bag,
        Some(mcap::Compression::Zstd),
        &[
            mag_topic("/imu/mag", &mag_in_imu, "imu_link"),
            Topic::cdr("/tf", names::TF_MESSAGE, tf.clone()),
            tf_static,
        ],
    );
    let out = dir.path().join("tf.csv");
    fails_with(
        &locate_bag(&files.map, &bag, &out, &[]),
        &[
            "no nav_msgs/msg/Odometry or geometry_msgs/msg/PoseStamped topic",
            "--odom-frames PARENT,CHILD",
            "odom,base_link",
        ],
    );
    let o = locate_bag(&files.map, &bag, &out, &["--odom-frames", "odom,base_link"]);
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stderr).contains("from /tf_static"));
    agree(&read(&out), &expected);

    // Without /tf_static the frames are not linked: an error, unless the
    // rotation is given.
    let bare = dir.path().join("bare.mcap");
    write_bag(
        &bare,
        None,
        &[
            mag_topic("/imu/mag", &mag_in_imu, "imu_link"),
            Topic::cdr("/tf", names::TF_MESSAGE, tf),
        ],
    );
    fails_with(
        &locate_bag(
            &files.map,
            &bare,
            &out,
            &["--odom-frames", "odom,base_link"],
        ),
        &["'imu_link'", "'base_link'", "--body-from-mag"],
    );
    let q = body_from_mag.quaternion();
    let given = format!("{},{},{},{}", q.i, q.j, q.k, q.w);
    ok(&locate_bag(
        &files.map,
        &bare,
        &out,
        &["--odom-frames", "odom,base_link", "--body-from-mag", &given],
    ));
    agree(&read(&out), &expected);
}

#[test]
fn bags_maght_cannot_use_are_errors_that_say_what_was_found() {
    let dir = tempfile::tempdir().unwrap();
    let files = scenario(dir.path());
    let r = recorded(&files);
    let out = dir.path().join("out.csv");
    let case = |name: &str, topics: &[Topic]| -> PathBuf {
        let bag = dir.path().join(name);
        write_bag(&bag, None, topics);
        bag
    };

    let ros1 = dir.path().join("old.bag");
    std::fs::write(&ros1, b"#ROSBAG V2.0\nE\0\0\0op=\x03").unwrap();
    fails_with(
        &locate_bag(&files.map, &ros1, &out, &[]),
        &["ROS 1 bag", "rosbags-convert"],
    );

    let sqlite = dir.path().join("old.db3");
    std::fs::write(&sqlite, b"SQLite format 3\0rest").unwrap();
    fails_with(
        &locate_bag(&files.map, &sqlite, &out, &[]),
        &["SQLite", "ros2 bag convert"],
    );

    let schemaless = case(
        "schemaless.mcap",
        &[Topic {
            name: "/imu/mag",
            schema: None,
            encoding: "cdr",
            messages: r
                .mag
                .iter()
                .map(|m| (m.t, mag_msg(m, "base_link")))
                .collect(),
        }],
    );
    fails_with(
        &locate_bag(&files.map, &schemaless, &out, &[]),
        &[
            "no channel of this MCAP has a schema",
            "'/imu/mag' (no schema",
        ],
    );

    let json = case(
        "json.mcap",
        &[
            Topic {
                name: "/imu/mag",
                schema: Some(names::MAGNETIC_FIELD),
                encoding: "json",
                messages: vec![(r.mag[0].t, b"{}".to_vec())],
            },
            odom_topic("/odom", &r.odometry),
        ],
    );
    fails_with(
        &locate_bag(&files.map, &json, &out, &[]),
        &[
            "no sensor_msgs/msg/MagneticField topic in CDR",
            "'/imu/mag' is encoded as 'json'",
        ],
    );

    let no_odom = case(
        "no_odom.mcap",
        &[mag_topic("/imu/mag", &r.mag, "base_link")],
    );
    fails_with(
        &locate_bag(&files.map, &no_odom, &out, &[]),
        &[
            "no nav_msgs/msg/Odometry or geometry_msgs/msg/PoseStamped topic",
            "'/imu/mag' (sensor_msgs/msg/MagneticField, encoding 'cdr', ",
        ],
    );

    // Microtesla where tesla belong.
    let mut c = Cdr::new();
    c.header(r.mag[0].t, "base_link")
        .f64(20.0)
        .f64(5.0)
        .f64(-40.0)
        .zeros(9);
    let wrong_unit = case(
        "microtesla.mcap",
        &[
            Topic::cdr(
                "/imu/mag",
                names::MAGNETIC_FIELD,
                vec![(r.mag[0].t, c.done())],
            ),
            odom_topic("/odom", &r.odometry),
        ],
    );
    fails_with(
        &locate_bag(&files.map, &wrong_unit, &out, &[]),
        &["topic '/imu/mag', message 0", "is in tesla"],
    );

    // A truncated message.
    let short = case(
        "short.mcap",
        &[
            Topic::cdr(
                "/imu/mag",
                names::MAGNETIC_FIELD,
                vec![(r.mag[0].t, vec![0, 1, 0, 0, 1])],
            ),
            odom_topic("/odom", &r.odometry),
        ],
    );
    fails_with(
        &locate_bag(&files.map, &short, &out, &[]),
        &["topic '/imu/mag', message 0 (sensor_msgs/msg/MagneticField)"],
    );

    // A corrupt record length (the first record's, after the magic) is an
    // error, not an allocation of what it claims.
    let mut bytes = std::fs::read(&no_odom).unwrap();
    bytes[9..17].copy_from_slice(&[0xff; 8]);
    let corrupt = dir.path().join("corrupt.mcap");
    std::fs::write(&corrupt, &bytes).unwrap();
    fails_with(
        &locate_bag(&files.map, &corrupt, &out, &[]),
        &["not a readable MCAP file", "exceeds limit"],
    );

    // A bag that rosbag2 wrote: read (folder and file), and it has no
    // magnetometer.
    let talker = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/rosbag2_talker");
    for bag in [talker.clone(), talker.join("talker.mcap")] {
        fails_with(
            &locate_bag(&files.map, &bag, &out, &[]),
            &[
                "no sensor_msgs/msg/MagneticField topic in CDR",
                "'/topic' (std_msgs/msg/String, encoding 'cdr', 10 messages)",
                "'/rosout' (rcl_interfaces/msg/Log, encoding 'cdr', 10 messages)",
            ],
        );
    }
    assert!(!out.exists(), "a failed run writes nothing");
    // Nor does a failed import, not even its folder (or the parents it
    // would have made).
    let imported = dir.path().join("new").join("run");
    let o = maght(&[
        "import",
        "--bag",
        p(&talker.join("talker.mcap")),
        "--out",
        p(&imported),
    ]);
    fails_with(&o, &["no sensor_msgs/msg/MagneticField topic in CDR"]);
    assert!(
        !dir.path().join("new").exists(),
        "a failed import left a folder"
    );
}

#[test]
fn mcap_out_holds_the_map_the_poses_and_the_paths() {
    let dir = tempfile::tempdir().unwrap();
    let files = scenario(dir.path());
    let (out, tum_out, mcap_out) = (
        dir.path().join("r.csv"),
        dir.path().join("poses.tum"),
        dir.path().join("found.mcap"),
    );
    let flags = ["--tum-out", p(&tum_out), "--mcap-out", p(&mcap_out)];
    ok(&locate_files(&files, &out, &flags));
    let bytes = std::fs::read(&mcap_out).unwrap();
    // Deterministic.
    let again = dir.path().join("again.mcap");
    ok(&locate_files(&files, &out, &["--mcap-out", p(&again)]));
    assert_eq!(std::fs::read(&again).unwrap(), bytes);

    let map = map_csv::read_map(&files.map).unwrap();
    let poses = tum::read_tum(&tum_out).unwrap();
    let found = read(&out).matches(",found,").count();
    assert_eq!(poses.poses.len(), found);
    let mut seen: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "ros2msg");
        assert_eq!(m.channel.message_encoding, "cdr");
        let expected_schema = match m.channel.topic.as_str() {
            "/maght/map" => names::POINT_CLOUD2,
            "/maght/pose" => names::POSE_STAMPED,
            "/maght/path" => names::PATH,
            t => panic!("topic {t}"),
        };
        assert_eq!(schema.name, expected_schema);
        seen.entry(m.channel.topic.clone())
            .or_default()
            .push(m.data.to_vec());
    }
    assert_eq!(seen["/maght/pose"].len(), found);
    assert_eq!(seen["/maght/path"].len(), found);
    assert_eq!(seen["/maght/map"].len(), 1);
    // Poses: map frame, stamps and positions of --tum-out.
    let f64_at = |d: &[u8], at: usize| f64::from_le_bytes(d[at..at + 8].try_into().unwrap());
    for (d, pose) in seen["/maght/pose"].iter().zip(&poses.poses) {
        // header: sec, nanosec, "map\0" (len 4): doubles from byte 4 + 16.
        assert_eq!(&d[12..20], &[4, 0, 0, 0, b'm', b'a', b'p', 0]);
        let sec = i32::from_le_bytes(d[4..8].try_into().unwrap()) as f64;
        let ns = u32::from_le_bytes(d[8..12].try_into().unwrap()) as f64;
        assert!((sec + ns * 1e-9 - pose.t).abs() < 1e-6);
        let position = Vector3::new(f64_at(d, 20), f64_at(d, 28), f64_at(d, 36));
        assert!(
            (position - pose.position).norm() < 2e-6,
            "{position} vs {}",
            pose.position
        );
    }
    // The map: one float32 point of 7 fields per node, magnitude 4th.
    let cloud = &seen["/maght/map"][0];
    let width = u32::from_le_bytes(cloud[24..28].try_into().unwrap()) as usize;
    assert_eq!(width, map.len());
    let data_len = map.len() * 28;
    // The data sits before the trailing is_dense byte.
    let data = &cloud[cloud.len() - 1 - data_len..cloud.len() - 1];
    for (i, (pos, field)) in map
        .positions
        .iter()
        .zip(&map.fields)
        .enumerate()
        .step_by(97)
    {
        let f = |k: usize| {
            f32::from_le_bytes(data[i * 28 + 4 * k..i * 28 + 4 * k + 4].try_into().unwrap())
        };
        assert_eq!(f(0), pos.x as f32);
        assert_eq!(f(3), field.norm() as f32);
    }
}

#[test]
fn batch_reads_a_manifest_bag_column() {
    let dir = tempfile::tempdir().unwrap();
    let files = scenario(dir.path());
    let expected = files_results(dir.path(), &files);
    let r = recorded(&files);
    let bag = dir.path().join("run.mcap");
    write_bag(
        &bag,
        Some(mcap::Compression::Lz4),
        &[
            mag_topic("/imu/mag", &r.mag, "base_link"),
            odom_topic("/odom", &r.odometry),
        ],
    );
    let manifest = dir.path().join("runs.csv");
    std::fs::write(&manifest, "name,bag,ground_truth\nrun,run.mcap,gt.tum\n").unwrap();
    let out = dir.path().join("batch");
    let mcap_out = dir.path().join("batch.mcap");
    ok(&maght(&[
        "batch",
        "--map",
        p(&files.map),
        "--manifest",
        p(&manifest),
        "--out",
        p(&out),
        "--backend",
        "cpu",
        "--mcap-out",
        p(&mcap_out),
    ]));
    assert_eq!(read(&out.join("run.csv")), expected);
    let summary = read(&out.join("summary.csv"));
    assert!(
        summary.lines().nth(1).unwrap().starts_with("run,ok,"),
        "{summary}"
    );
    let bytes = std::fs::read(&mcap_out).unwrap();
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        *counts.entry(m.unwrap().channel.topic.clone()).or_default() += 1;
    }
    let found = expected.matches(",found,").count();
    assert_eq!(counts["/maght/run/pose"], found);
    assert_eq!(counts["/maght/run/path"], found);
    assert_eq!(counts["/maght/map"], 1);
}
