//! Reading a rosbag2 recording: the MCAP files of a bag, the topics that
//! hold the magnetometer and the odometry, picked by schema name, and the
//! static transforms between their frames.

use super::decode::{FramedMag, FramedPose, Kind, TopicData, kind_of};
use super::indexed::MAX_RECORD_BYTES;
use super::msgs::names;
use crate::error::{Error, Result};
use crate::recording::MagSample;
use crate::trajectory::{StampedPose, Trajectory};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use std::collections::BTreeMap;
use std::collections::btree_map::Entry;
use std::fmt::Write as _;
use std::io::Read;
use std::path::{Path, PathBuf};

/// The first bytes of an MCAP file.
const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";
/// The first bytes of a ROS 1 bag.
const ROS1_MAGIC: &[u8] = b"#ROSBAG V2.0";
/// The first bytes of an SQLite database (rosbag2's `.db3` storage).
const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";

/// The topic of static transforms.
pub const TF_STATIC: &str = "/tf_static";

/// Which topics to read, when the bag holds several candidates.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct BagOptions {
    /// The `sensor_msgs/msg/MagneticField` topic.
    pub mag_topic: Option<String>,
    /// The `nav_msgs/msg/Odometry` or `geometry_msgs/msg/PoseStamped` topic.
    pub odom_topic: Option<String>,
    /// A tf chain as the odometry: the pose of the child frame in the
    /// parent frame, from `/tf` (and `/tf_static` links on the way).
    pub odom_frames: Option<(String, String)>,
}

/// Where the body-from-magnetometer rotation of a bag comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum Extrinsic {
    /// The magnetometer is in the body frame (same `frame_id`, or none given).
    Identity,
    /// `/tf_static` links the magnetometer's frame to the body frame.
    Static(UnitQuaternion<f64>),
    /// The frames differ and no static transform links them.
    Missing {
        /// The magnetometer's `frame_id`.
        mag_frame: String,
        /// The odometry's body frame.
        body_frame: String,
    },
    /// The odometry names no body frame (`PoseStamped`).
    Unknown {
        /// The magnetometer's `frame_id`.
        mag_frame: String,
    },
}

/// One topic of a bag, as the listings in errors and summaries show it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    /// The topic.
    pub topic: String,
    /// Its schema name, `None` for a schemaless channel.
    pub schema: Option<String>,
    /// Its message encoding (`cdr` for ROS 2).
    pub encoding: String,
    /// Messages read.
    pub messages: usize,
}

/// A recording read from a bag, in the units and frames of the file
/// contract.
#[derive(Debug, Clone)]
pub struct BagRecording {
    /// The MCAP files read, in order.
    pub files: Vec<PathBuf>,
    /// Body poses in the odometry frame, at their header stamps.
    pub odometry: Trajectory,
    /// The magnetometer (µT, in its own frame), at its header stamps.
    pub mag: Vec<MagSample>,
    /// The magnetometer's topic.
    pub mag_topic: String,
    /// The magnetometer's `frame_id`.
    pub mag_frame: String,
    /// Where the odometry came from: a topic, or `tf PARENT -> CHILD`.
    pub odom_source: String,
    /// The odometry's body frame, when it names one.
    pub body_frame: Option<String>,
    /// The body-from-magnetometer rotation the bag gives.
    pub extrinsic: Extrinsic,
    /// Every topic of the bag.
    pub topics: Vec<TopicInfo>,
}

impl BagRecording {
    /// The body-from-magnetometer rotation: `given` when there is one, else
    /// the bag's own. A magnetometer in another frame than the body with no
    /// static transform between them is an error naming both frames.
    pub fn body_from_mag(
        &self,
        given: Option<UnitQuaternion<f64>>,
        path: &Path,
    ) -> Result<UnitQuaternion<f64>> {
        if let Some(q) = given {
            return Ok(q);
        }
        match &self.extrinsic {
            Extrinsic::Identity | Extrinsic::Unknown { .. } => Ok(UnitQuaternion::identity()),
            Extrinsic::Static(q) => Ok(*q),
            Extrinsic::Missing {
                mag_frame,
                body_frame,
            } => Err(Error::input(
                path,
                format!(
                    "the magnetometer (topic '{}') is in frame '{mag_frame}' and the odometry's \
                     body in frame '{body_frame}', and no {TF_STATIC} transform links them: give \
                     the rotation with --body-from-mag qx,qy,qz,qw",
                    self.mag_topic
                ),
            )),
        }
    }

    /// A one-line account of what was read, for the user.
    pub fn describe(&self) -> String {
        let extrinsic = match &self.extrinsic {
            Extrinsic::Identity => "magnetometer in the body frame".to_string(),
            Extrinsic::Static(q) => {
                let (r, p, y) = q.euler_angles();
                format!(
                    "body-from-magnetometer from {TF_STATIC} ('{}' in '{}': roll {:.2}°, pitch \
                     {:.2}°, yaw {:.2}°)",
                    self.mag_frame,
                    self.body_frame.as_deref().unwrap_or(""),
                    r.to_degrees(),
                    p.to_degrees(),
                    y.to_degrees()
                )
            }
            Extrinsic::Missing { .. } => "no static transform to the body frame".to_string(),
            Extrinsic::Unknown { .. } => {
                "the odometry names no body frame: magnetometer taken as in the body frame"
                    .to_string()
            }
        };
        format!(
            "bag: magnetometer '{}' ({} samples), odometry {} ({} poses); {extrinsic}",
            self.mag_topic,
            self.mag.len(),
            self.odom_source,
            self.odometry.poses.len()
        )
    }
}

/// The MCAP files of a bag: `path` itself, or for a rosbag2 folder the
/// files its `metadata.yaml` lists (else its `.mcap` files by name).
pub fn bag_files(path: &Path) -> Result<Vec<PathBuf>> {
    if !path.is_dir() {
        check_magic(path)?;
        return Ok(vec![path.to_path_buf()]);
    }
    let metadata = path.join("metadata.yaml");
    let mut files = Vec::new();
    if let Ok(text) = std::fs::read_to_string(&metadata) {
        if let Some(storage) = yaml_value(&text, "storage_identifier") {
            if storage != "mcap" {
                return Err(Error::input(
                    &metadata,
                    format!(
                        "rosbag2 storage '{storage}': maght reads the MCAP storage only; convert \
                         the bag with `ros2 bag convert` (output storage_id: mcap)"
                    ),
                ));
            }
        }
        files = relative_file_paths(&text)
            .into_iter()
            .map(|f| path.join(f))
            .collect();
    }
    if files.is_empty() {
        let entries = std::fs::read_dir(path).map_err(|e| Error::io(path, e))?;
        let mut db3 = false;
        for entry in entries {
            let p = entry.map_err(|e| Error::io(path, e))?.path();
            match p.extension().and_then(|e| e.to_str()) {
                Some("mcap") => files.push(p),
                Some("db3") => db3 = true,
                _ => {}
            }
        }
        files.sort();
        if files.is_empty() {
            return Err(Error::input(
                path,
                if db3 {
                    "a rosbag2 folder in SQLite storage (.db3): maght reads the MCAP storage \
                     only; convert the bag with `ros2 bag convert` (output storage_id: mcap)"
                } else {
                    "no .mcap file in this folder (and no metadata.yaml listing one)"
                },
            ));
        }
    }
    for f in &files {
        check_magic(f)?;
    }
    Ok(files)
}

/// The scalar value of a top-level or nested `key: value` line of a YAML
/// text (rosbag2's metadata is flat enough for this).
fn yaml_value<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    text.lines().find_map(|l| {
        let rest = l.trim_start().strip_prefix(key)?.strip_prefix(':')?;
        Some(rest.trim().trim_matches(|c| c == '"' || c == '\''))
    })
}

/// The items of `relative_file_paths:` in rosbag2's `metadata.yaml`.
fn relative_file_paths(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut lines = text
        .lines()
        .skip_while(|l| l.trim() != "relative_file_paths:");
    lines.next();
    for l in lines {
        match l.trim().strip_prefix("- ") {
            Some(item) => out.push(
                item.trim()
                    .trim_matches(|c| c == '"' || c == '\'')
                    .to_string(),
            ),
            None => break,
        }
    }
    out
}

/// Checks that `path` is an MCAP file; a ROS 1 bag, an SQLite database or
/// anything else is an error that says what it is.
fn check_magic(path: &Path) -> Result<()> {
    let mut head = [0u8; 16];
    let mut file = super::super::open(path)?;
    let mut n = 0;
    while n < head.len() {
        match file.read(&mut head[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(Error::io(path, e)),
        }
    }
    let head = &head[..n];
    if head.starts_with(MCAP_MAGIC) {
        return Ok(());
    }
    let message = if head.starts_with(ROS1_MAGIC) {
        "a ROS 1 bag (#ROSBAG V2.0): maght reads ROS 2 bags in MCAP storage; convert it with \
         `rosbags-convert --src FILE.bag --dst DIR --dst-storage mcap` (pip install rosbags) \
         and give --bag DIR"
            .to_string()
    } else if head.starts_with(SQLITE_MAGIC) {
        "an SQLite database (rosbag2's .db3 storage): maght reads the MCAP storage only; \
         convert the bag with `ros2 bag convert` (output storage_id: mcap)"
            .to_string()
    } else if head.is_empty() {
        "an empty file, not an MCAP bag".to_string()
    } else {
        format!(
            "not an MCAP file (it starts with {:02x?}, not the MCAP magic)",
            &head[..head.len().min(8)]
        )
    };
    Err(Error::input(path, message))
}

/// The static transforms by child frame: child → (parent, translation,
/// rotation).
type StaticLinks = BTreeMap<String, (String, Vector3<f64>, UnitQuaternion<f64>)>;

/// What a topic's listing in an error says.
fn info(topic: &str, data: &TopicData) -> TopicInfo {
    TopicInfo {
        topic: topic.to_string(),
        schema: data.schema.clone(),
        encoding: data.encoding.clone(),
        messages: data.messages,
    }
}

/// Reads a bag (an MCAP file or a rosbag2 folder): the magnetometer and the
/// odometry topics picked by schema name ([`BagOptions`] chooses among
/// several), at their header stamps, and the static transform from the
/// magnetometer's frame to the body. Every error names the bag and, for a
/// message, its topic and index.
pub fn read_bag(path: &Path, options: &BagOptions) -> Result<BagRecording> {
    let files = bag_files(path)?;
    let mut topics: BTreeMap<String, TopicData> = BTreeMap::new();
    for file in &files {
        read_file(file, &mut topics)?;
    }
    let infos: Vec<TopicInfo> = topics.iter().map(|(t, d)| info(t, d)).collect();
    let listing = listing(&infos);
    if topics.is_empty() {
        return Err(Error::input(path, "the bag holds no messages"));
    }
    if topics.values().all(|d| d.schema.is_none()) {
        return Err(Error::input(
            path,
            format!(
                "no channel of this MCAP has a schema: maght finds the magnetometer and the \
                 odometry by their ROS 2 message types; found {listing}"
            ),
        ));
    }

    // The magnetometer.
    let mag_topic = pick(
        path,
        &topics,
        &[Kind::Mag],
        options.mag_topic.as_deref(),
        "--mag-topic",
        names::MAGNETIC_FIELD,
        &listing,
    )?;
    let mag_data = &topics[&mag_topic];
    let mag_frame = mag_data
        .mag
        .first()
        .map(|m| mag_data.frame(m.frame).to_string())
        .unwrap_or_default();

    // The static transforms; the magnetometer's samples and the odometry
    // side by side (each sorts and checks every message), a magnetometer
    // error first.
    let statics = static_links(&topics);
    let (mag, odometry) = rayon::join(
        || mag_samples(path, &mag_topic, mag_data),
        || odometry(path, &topics, &statics, options, &listing),
    );
    let mag = mag?;
    let (odometry, odom_source, body_frame) = odometry?;
    let extrinsic = match &body_frame {
        _ if mag_frame.is_empty() => Extrinsic::Identity,
        Some(body) if *body == mag_frame => Extrinsic::Identity,
        Some(body) => match static_rotation(&statics, body, &mag_frame) {
            Some(q) => Extrinsic::Static(q),
            None => Extrinsic::Missing {
                mag_frame: mag_frame.clone(),
                body_frame: body.clone(),
            },
        },
        None => Extrinsic::Unknown {
            mag_frame: mag_frame.clone(),
        },
    };
    Ok(BagRecording {
        files,
        odometry,
        mag,
        mag_topic,
        mag_frame,
        odom_source,
        body_frame,
        extrinsic,
        topics: infos,
    })
}

/// Reads every message of one MCAP file into `topics` (after those of the
/// bag's earlier files), decoding those of the types maght uses: through
/// the chunk index on every core where the file has one
/// (`indexed.rs`), else streamed record by record.
fn read_file(path: &Path, topics: &mut BTreeMap<String, TopicData>) -> Result<()> {
    let read = match super::indexed::read(path) {
        Some(read) => read,
        None => stream_file(path)?,
    };
    for (topic, data) in read {
        // The first file of a topic moves in; later files are appended.
        match topics.entry(topic) {
            Entry::Vacant(slot) => {
                slot.insert(data);
            }
            Entry::Occupied(mut slot) => slot.get_mut().append(data),
        }
    }
    Ok(())
}

/// Reads one MCAP file record by record: any MCAP, indexed or not, and the
/// reader whose errors `maght` reports.
fn stream_file(path: &Path) -> Result<BTreeMap<String, TopicData>> {
    let file = super::super::open(path)?;
    // A corrupt record or chunk length is an error, not an allocation of
    // whatever it claims.
    let options =
        mcap::sans_io::LinearReaderOptions::default().with_record_length_limit(MAX_RECORD_BYTES);
    let reader = mcap::io::MessageReader::new_with_options(
        std::io::BufReader::with_capacity(1 << 20, file),
        options,
    );
    let mut topics: BTreeMap<String, TopicData> = BTreeMap::new();
    for message in reader {
        let message =
            message.map_err(|e| Error::input(path, format!("not a readable MCAP file: {e}")))?;
        let channel = &message.channel;
        let data = match topics.get_mut(&channel.topic) {
            Some(data) => data,
            None => topics.entry(channel.topic.clone()).or_insert_with(|| {
                TopicData::new(
                    channel.schema.as_ref().map(|s| s.name.clone()),
                    channel.message_encoding.clone(),
                )
            }),
        };
        let index = data.messages;
        data.push(&message.data).map_err(|e| {
            Error::input(
                path,
                format!(
                    "topic '{}', message {index} ({}): {e}",
                    channel.topic,
                    data_schema(&channel.schema)
                ),
            )
        })?;
    }
    Ok(topics)
}

fn data_schema(schema: &Option<std::sync::Arc<mcap::Schema<'_>>>) -> String {
    schema
        .as_ref()
        .map_or_else(|| "no schema".to_string(), |s| s.name.clone())
}

/// The bag's topics for an error message.
fn listing(infos: &[TopicInfo]) -> String {
    let mut s = String::new();
    for (i, t) in infos.iter().enumerate() {
        if i > 0 {
            s.push_str(", ");
        }
        let _ = write!(
            s,
            "'{}' ({}, encoding '{}', {} messages)",
            t.topic,
            t.schema.as_deref().unwrap_or("no schema"),
            t.encoding,
            t.messages
        );
    }
    if s.is_empty() { "no topics".into() } else { s }
}

/// The topic of one of `kinds`: `chosen` when given (it must be one), else
/// the only candidate; none or several is an error listing what there is.
fn pick(
    path: &Path,
    topics: &BTreeMap<String, TopicData>,
    kinds: &[Kind],
    chosen: Option<&str>,
    flag: &str,
    wanted: &str,
    listing: &str,
) -> Result<String> {
    let is = |d: &TopicData| kinds.contains(&d.kind);
    let candidates: Vec<&String> = topics
        .iter()
        .filter(|(_, d)| is(d))
        .map(|(t, _)| t)
        .collect();
    if let Some(topic) = chosen {
        return match topics.get(topic) {
            Some(d) if is(d) => Ok(topic.to_string()),
            Some(d) => Err(Error::input(
                path,
                format!(
                    "{flag} '{topic}' is a {} topic (encoding '{}'), not {wanted} in CDR",
                    d.schema.as_deref().unwrap_or("schemaless"),
                    d.encoding
                ),
            )),
            None => Err(Error::input(
                path,
                format!("{flag} '{topic}': no such topic; the bag holds {listing}"),
            )),
        };
    }
    match candidates[..] {
        [one] => Ok(one.clone()),
        [] => {
            // Topics of the right type in another encoding say why they are
            // not used.
            let foreign: Vec<String> = topics
                .iter()
                .filter(|(_, d)| {
                    d.kind == Kind::Other
                        && d.schema.as_deref().is_some_and(|s| {
                            let k = kind_of(s);
                            kinds.contains(&k) || wanted.contains(s)
                        })
                })
                .map(|(t, d)| format!("'{t}' is encoded as '{}'", d.encoding))
                .collect();
            let why = if foreign.is_empty() {
                String::new()
            } else {
                format!(
                    " ({}; maght decodes CDR, the encoding of ROS 2 bags, only)",
                    foreign.join(", ")
                )
            };
            Err(Error::input(
                path,
                format!("no {wanted} topic in CDR{why}; the bag holds {listing}"),
            ))
        }
        _ => Err(Error::input(
            path,
            format!(
                "several {wanted} topics: {}; choose one with {flag}",
                candidates
                    .iter()
                    .map(|t| format!("'{t}' ({} messages)", topics[*t].messages))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )),
    }
}

/// The odometry as `options` picks it (a topic, or a tf chain): the
/// trajectory, where it comes from (for the summary line) and the body
/// frame it names.
fn odometry(
    path: &Path,
    topics: &BTreeMap<String, TopicData>,
    statics: &StaticLinks,
    options: &BagOptions,
    listing: &str,
) -> Result<(Trajectory, String, Option<String>)> {
    match &options.odom_frames {
        Some((parent, child)) => {
            if options.odom_topic.is_some() {
                return Err(Error::input(
                    path,
                    "give --odom-topic or --odom-frames, not both",
                ));
            }
            let poses = tf_chain(path, topics, statics, parent, child)?;
            Ok((
                poses,
                format!("tf '{parent}' -> '{child}'"),
                Some(child.clone()),
            ))
        }
        None => {
            let wanted = format!("{} or {}", names::ODOMETRY, names::POSE_STAMPED);
            let topic = pick(
                path,
                topics,
                &[Kind::Odometry, Kind::PoseStamped],
                options.odom_topic.as_deref(),
                "--odom-topic",
                &wanted,
                listing,
            )
            .map_err(|e| with_tf_hint(e, topics))?;
            let data = &topics[&topic];
            let poses = trajectory(path, &topic, data)?;
            let body = match data.kind {
                Kind::Odometry => data.poses.first().map(|p| data.frame(p.child).to_string()),
                _ => None,
            };
            Ok((poses, format!("'{topic}'"), body))
        }
    }
}

/// Adds the tf chains the bag offers to a "no odometry topic" error.
fn with_tf_hint(e: Error, topics: &BTreeMap<String, TopicData>) -> Error {
    let mut pairs: Vec<String> = topics
        .iter()
        .filter(|(t, d)| d.kind == Kind::Tf && t.as_str() != TF_STATIC)
        .flat_map(|(_, d)| {
            d.poses
                .iter()
                .map(|p| format!("{},{}", d.frame(p.frame), d.frame(p.child)))
        })
        .collect();
    pairs.sort();
    pairs.dedup();
    match (e, pairs.is_empty()) {
        (Error::Input { path, message }, false) if message.starts_with("no ") => Error::input(
            path,
            format!(
                "{message}; for a tf chain as the odometry give --odom-frames PARENT,CHILD \
                 (/tf has {})",
                pairs.join("; ")
            ),
        ),
        (e, _) => e,
    }
}

/// Magnetometer messages as samples in time order; every error names the
/// topic and the message.
fn mag_samples(path: &Path, topic: &str, data: &TopicData) -> Result<Vec<MagSample>> {
    let mag = &data.mag;
    if mag.is_empty() {
        return Err(Error::input(
            path,
            format!("topic '{topic}' holds no messages"),
        ));
    }
    let frame = mag[0].frame;
    for m in mag {
        if m.frame != frame {
            return Err(Error::input(
                path,
                format!(
                    "topic '{topic}', message {}: frame_id '{}' differs from the first \
                     message's '{}'",
                    m.index,
                    data.frame(m.frame),
                    data.frame(frame)
                ),
            ));
        }
        for (v, axis) in m.field.iter().zip(["x", "y", "z"]) {
            if !v.is_finite() || v.abs() > super::super::MAX_FIELD {
                return Err(Error::input(
                    path,
                    format!(
                        "topic '{topic}', message {}: magnetic_field.{axis} = {} µT is not a \
                         plausible field (sensor_msgs/msg/MagneticField is in tesla)",
                        m.index, v
                    ),
                ));
            }
        }
    }
    let mut sorted: Vec<&FramedMag> = mag.iter().collect();
    sorted.sort_by(|a, b| a.t.total_cmp(&b.t));
    check_stamps(path, topic, sorted.iter().map(|m| (m.t, m.index)))?;
    Ok(sorted
        .iter()
        .map(|m| MagSample {
            t: m.t,
            field: m.field,
        })
        .collect())
}

/// Checks that header stamps, sorted, strictly increase.
fn check_stamps(
    path: &Path,
    topic: &str,
    stamps: impl Iterator<Item = (f64, usize)>,
) -> Result<()> {
    let mut prev: Option<(f64, usize)> = None;
    for (t, index) in stamps {
        if let Some((tp, ip)) = prev {
            if t <= tp {
                let zero = if t == 0.0 {
                    " (zero stamps: the publisher did not set header.stamp)"
                } else {
                    ""
                };
                return Err(Error::input(
                    path,
                    format!(
                        "topic '{topic}': messages {ip} and {index} have the same header stamp \
                         {t} s{zero}; maght uses header stamps, not receive times"
                    ),
                ));
            }
        }
        prev = Some((t, index));
    }
    Ok(())
}

/// Poses of one topic as a trajectory in time order.
fn trajectory(path: &Path, topic: &str, data: &TopicData) -> Result<Trajectory> {
    let poses = &data.poses;
    if poses.is_empty() {
        return Err(Error::input(
            path,
            format!("topic '{topic}' holds no messages"),
        ));
    }
    let first = &poses[0];
    let mut out = Vec::with_capacity(poses.len());
    for p in poses {
        if p.frame != first.frame || p.child != first.child {
            return Err(Error::input(
                path,
                format!(
                    "topic '{topic}', message {}: frames '{}' -> '{}' differ from the first \
                     message's '{}' -> '{}'",
                    p.index,
                    data.frame(p.frame),
                    data.frame(p.child),
                    data.frame(first.frame),
                    data.frame(first.child)
                ),
            ));
        }
        out.push(stamped(path, topic, p)?);
    }
    out.sort_by(|a, b| a.t.total_cmp(&b.t));
    let mut indices: Vec<(f64, usize)> = poses.iter().map(|p| (p.t, p.index)).collect();
    indices.sort_by(|a, b| a.0.total_cmp(&b.0));
    check_stamps(path, topic, indices.into_iter())?;
    Ok(Trajectory::new(out))
}

/// One pose, checked as the TUM reader checks a line.
fn stamped(path: &Path, topic: &str, p: &FramedPose) -> Result<StampedPose> {
    let bad = |what: String| {
        Error::input(
            path,
            format!("topic '{topic}', message {}: {what}", p.index),
        )
    };
    if p.position
        .iter()
        .any(|v| !v.is_finite() || v.abs() > super::super::MAX_COORDINATE)
    {
        return Err(bad(format!(
            "position ({}, {}, {}) is not a plausible position in metres",
            p.position.x, p.position.y, p.position.z
        )));
    }
    let norm = p.rotation.norm();
    if !(0.5..=1.5).contains(&norm) {
        return Err(bad(format!(
            "orientation quaternion has norm {norm:.4}, expected 1"
        )));
    }
    Ok(StampedPose {
        t: p.t,
        position: p.position,
        rotation: unit(p.rotation),
    })
}

/// A quaternion as a rotation: normalised, unless it is a unit quaternion
/// to rounding already (as written from a normalised one), which is kept
/// as stored so that a bag of a TUM file's poses gives the TUM reader's
/// rotations bit for bit (normalising twice moves the last bits, and the
/// votes of a window can follow them).
fn unit(q: Quaternion<f64>) -> UnitQuaternion<f64> {
    if (q.norm_squared() - 1.0).abs() <= 4.0 * f64::EPSILON {
        UnitQuaternion::new_unchecked(q)
    } else {
        UnitQuaternion::from_quaternion(q)
    }
}

/// The latest static transform of each child frame in `/tf_static`:
/// child → (parent, translation, rotation).
fn static_links(topics: &BTreeMap<String, TopicData>) -> StaticLinks {
    let mut links = BTreeMap::new();
    if let Some(d) = topics.get(TF_STATIC).filter(|d| d.kind == Kind::Tf) {
        for p in &d.poses {
            let norm = p.rotation.norm();
            if (0.5..=1.5).contains(&norm) && p.position.iter().all(|v| v.is_finite()) {
                links.insert(
                    d.frame(p.child).to_string(),
                    (d.frame(p.frame).to_string(), p.position, unit(p.rotation)),
                );
            }
        }
    }
    links
}

/// The rotation of `frame` in the root of its static tree, and that root.
fn static_root(links: &StaticLinks, frame: &str) -> (String, UnitQuaternion<f64>) {
    let mut q = UnitQuaternion::identity();
    let mut f = frame.to_string();
    // At most one step per link: a loop in a broken bag ends here too.
    for _ in 0..=links.len() {
        match links.get(&f) {
            Some((parent, _, r)) => {
                q = r * q;
                f = parent.clone();
            }
            None => break,
        }
    }
    (f, q)
}

/// The body-from-magnetometer rotation that `/tf_static` gives, when it
/// links the two frames.
fn static_rotation(links: &StaticLinks, body: &str, mag: &str) -> Option<UnitQuaternion<f64>> {
    let (root_b, r_b) = static_root(links, body);
    let (root_m, r_m) = static_root(links, mag);
    (root_b == root_m).then(|| r_b.inverse() * r_m)
}

/// The pose of `child` in `parent` over time from the tf topics: the chain
/// of links from `child` up to `parent`, each from `/tf` (interpolated at
/// the stamps of the link nearest the child that moves) or `/tf_static`.
fn tf_chain(
    path: &Path,
    topics: &BTreeMap<String, TopicData>,
    statics: &StaticLinks,
    parent: &str,
    child: &str,
) -> Result<Trajectory> {
    // Dynamic links: child → (parent, poses).
    let mut dynamic: BTreeMap<&str, (&str, Vec<&FramedPose>)> = BTreeMap::new();
    for (topic, d) in topics {
        if d.kind != Kind::Tf || topic == TF_STATIC {
            continue;
        }
        for p in &d.poses {
            let (up, down) = (d.frame(p.frame), d.frame(p.child));
            let entry = dynamic.entry(down).or_insert_with(|| (up, Vec::new()));
            if entry.0 == up {
                entry.1.push(p);
            }
        }
    }
    if dynamic.is_empty() && statics.is_empty() {
        return Err(Error::input(
            path,
            format!(
                "--odom-frames {parent},{child}: the bag has no tf2_msgs/msg/TFMessage \
                 transforms"
            ),
        ));
    }
    enum Link {
        Dynamic(Trajectory),
        Static(StampedPose),
    }
    let mut chain = Vec::new();
    let mut frame = child.to_string();
    while frame != parent {
        if chain.len() > dynamic.len() + statics.len() {
            return Err(Error::input(
                path,
                format!("the tf tree has a loop at '{frame}'"),
            ));
        }
        if let Some((up, poses)) = dynamic.get(frame.as_str()) {
            let mut sorted: Vec<&FramedPose> = poses.clone();
            sorted.sort_by(|a, b| a.t.total_cmp(&b.t));
            // Repeated stamps with the same transform (republished) are
            // kept once; different transforms at one stamp are an error.
            let mut out: Vec<StampedPose> = Vec::with_capacity(sorted.len());
            for p in sorted {
                let pose = stamped(path, "/tf", p)?;
                if let Some(last) = out.last() {
                    if last.t == pose.t {
                        if (last.position - pose.position).norm() > 1e-9
                            || last.rotation.angle_to(&pose.rotation) > 1e-9
                        {
                            return Err(Error::input(
                                path,
                                format!(
                                    "/tf: two different transforms '{up}' -> '{frame}' at \
                                     stamp {} s",
                                    pose.t
                                ),
                            ));
                        }
                        continue;
                    }
                }
                out.push(pose);
            }
            chain.push(Link::Dynamic(Trajectory::new(out)));
            frame = up.to_string();
        } else if let Some((up, t, r)) = statics.get(&frame) {
            chain.push(Link::Static(StampedPose {
                t: 0.0,
                position: *t,
                rotation: *r,
            }));
            frame = up.clone();
        } else {
            let mut known: Vec<String> = dynamic
                .iter()
                .map(|(c, (p, _))| format!("{p} -> {c}"))
                .chain(
                    statics
                        .iter()
                        .map(|(c, (p, _, _))| format!("{p} -> {c} (static)")),
                )
                .collect();
            known.sort();
            return Err(Error::input(
                path,
                format!(
                    "--odom-frames {parent},{child}: no tf chain from '{child}' up to \
                     '{parent}' (it stops at '{frame}'); the tf tree has {}",
                    known.join(", ")
                ),
            ));
        }
    }
    let Some(times) = chain.iter().find_map(|l| match l {
        Link::Dynamic(t) => Some(t.poses.iter().map(|p| p.t).collect::<Vec<f64>>()),
        Link::Static(_) => None,
    }) else {
        return Err(Error::input(
            path,
            format!("--odom-frames {parent},{child}: every link of the chain is static: no motion"),
        ));
    };
    let mut poses = Vec::with_capacity(times.len());
    'times: for t in times {
        // p_parent = L_n · … · L_1 · p_child, L_1 the link at the child.
        let mut position = Vector3::zeros();
        let mut rotation = UnitQuaternion::identity();
        for link in &chain {
            let l = match link {
                Link::Dynamic(traj) => match traj.interpolate(t) {
                    Some(p) => p,
                    None => continue 'times,
                },
                Link::Static(p) => *p,
            };
            position = l.rotation * position + l.position;
            rotation = l.rotation * rotation;
        }
        poses.push(StampedPose {
            t,
            position,
            rotation,
        });
    }
    if poses.is_empty() {
        return Err(Error::input(
            path,
            format!("--odom-frames {parent},{child}: the moving links never overlap in time"),
        ));
    }
    Ok(Trajectory::new(poses))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metadata_lists_its_files_in_order() {
        let text = "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n  \
                    relative_file_paths:\n    - run_0.mcap\n    - \"run_1.mcap\"\n  \
                    starting_time:\n    nanoseconds_since_epoch: 1\n";
        assert_eq!(relative_file_paths(text), ["run_0.mcap", "run_1.mcap"]);
        assert_eq!(yaml_value(text, "storage_identifier"), Some("mcap"));
    }

    #[test]
    fn static_rotations_compose_through_a_common_parent() {
        let z = |a: f64| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a);
        let mut links = BTreeMap::new();
        links.insert(
            "base".to_string(),
            ("root".to_string(), Vector3::zeros(), z(0.3)),
        );
        links.insert(
            "imu".to_string(),
            ("root".to_string(), Vector3::x(), z(1.0)),
        );
        let q = static_rotation(&links, "base", "imu").unwrap();
        assert!((q.angle() - 0.7).abs() < 1e-12);
        assert!(static_rotation(&links, "base", "elsewhere").is_none());
    }

    /// Writes a bag whose magnetometer moves between two frames, whose
    /// odometry and tf share the chunks with an IMU topic maght does not
    /// decode and a JSON topic, and whose `/odom` has two channels.
    fn write_mixed(path: &Path, options: mcap::WriteOptions, second_odom_schema: &str) {
        use super::super::msgs::{self, Header, Pose, Vector3 as V3};
        // The leading fields of the two types (what the readers decode).
        #[derive(serde::Serialize)]
        struct MagneticField {
            header: Header,
            magnetic_field: V3,
            magnetic_field_covariance: [f64; 9],
        }
        #[derive(serde::Serialize)]
        struct Odometry {
            header: Header,
            child_frame_id: String,
            pose: Pose,
        }
        let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
        let mut writer = options.profile("ros2").create(file).unwrap();
        let schema = |w: &mut mcap::Writer<_>, name: &str| {
            let text = msgs::schema_text(name).unwrap_or_else(|| format!("# {name}\n"));
            w.add_schema(name, "ros2msg", text.as_bytes()).unwrap()
        };
        let (mag_s, odom_s, tf_s, imu_s) = (
            schema(&mut writer, names::MAGNETIC_FIELD),
            schema(&mut writer, names::ODOMETRY),
            schema(&mut writer, names::TF_MESSAGE),
            schema(&mut writer, "sensor_msgs/msg/Imu"),
        );
        let odom2_s = schema(&mut writer, second_odom_schema);
        let none = BTreeMap::new();
        let mag_c = writer.add_channel(mag_s, "/imu/mag", "cdr", &none).unwrap();
        let odom_c = writer.add_channel(odom_s, "/odom", "cdr", &none).unwrap();
        let odom2_c = writer.add_channel(odom2_s, "/odom", "cdr", &none).unwrap();
        let tf_c = writer.add_channel(tf_s, "/tf", "cdr", &none).unwrap();
        let imu_c = writer
            .add_channel(imu_s, "/imu/data", "cdr", &none)
            .unwrap();
        let json_c = writer.add_channel(0, "/status", "json", &none).unwrap();
        let header = |t: f64, frame: &str| Header {
            stamp: msgs::to_stamp(t).unwrap(),
            frame_id: frame.to_string(),
        };
        let pose = |t: f64| Pose {
            position: V3 {
                x: t,
                y: 0.5 * t,
                z: 0.1,
            },
            orientation: msgs::Quaternion {
                x: 0.0,
                y: 0.0,
                z: (0.1 * t).sin(),
                w: (0.1 * t).cos(),
            },
        };
        let mut sequence = 0;
        let mut write = |w: &mut mcap::Writer<_>, channel: u16, t: f64, data: &[u8]| {
            sequence += 1;
            let ns = (t * 1e9) as u64;
            let h = mcap::records::MessageHeader {
                channel_id: channel,
                sequence,
                log_time: ns,
                publish_time: ns,
            };
            w.write_to_known_channel(&h, data).unwrap();
        };
        for i in 0..600 {
            let t = 1.0 + 0.01 * f64::from(i);
            let frame = if i < 400 { "imu_link" } else { "mag_link" };
            let mag = MagneticField {
                header: header(t, frame),
                magnetic_field: V3 {
                    x: 2e-5,
                    y: -1e-5 * t,
                    z: 4e-5,
                },
                magnetic_field_covariance: [0.0; 9],
            };
            write(&mut writer, mag_c, t, &msgs::encode(&mag).unwrap());
            write(&mut writer, imu_c, t, &[0, 1, 0, 0, 7, 7, 7, 7]);
            if i % 3 == 0 {
                let odom = Odometry {
                    header: header(t, "odom"),
                    child_frame_id: "base_link".into(),
                    pose: pose(t),
                };
                let channel = if i % 6 == 0 { odom_c } else { odom2_c };
                write(&mut writer, channel, t, &msgs::encode(&odom).unwrap());
                let tf = msgs::TfMessage {
                    transforms: vec![msgs::TransformStamped {
                        header: header(t, "odom"),
                        child_frame_id: "base_link".into(),
                        transform: msgs::Transform {
                            translation: pose(t).position,
                            rotation: pose(t).orientation,
                        },
                    }],
                };
                write(&mut writer, tf_c, t, &msgs::encode(&tf).unwrap());
            }
            if i % 50 == 0 {
                write(&mut writer, json_c, t, b"{}");
            }
        }
        writer.finish().unwrap();
    }

    #[test]
    fn the_chunk_index_reader_gives_the_streaming_readers_topics() {
        let dir = tempfile::tempdir().unwrap();
        let chunked = |compression| {
            mcap::WriteOptions::new()
                .compression(compression)
                .chunk_size(Some(4096))
        };
        for (name, options) in [
            ("zstd", chunked(Some(mcap::Compression::Zstd))),
            ("lz4", chunked(Some(mcap::Compression::Lz4))),
            ("stored", chunked(None)),
        ] {
            let path = dir.path().join(format!("{name}.mcap"));
            write_mixed(&path, options, names::ODOMETRY);
            let streamed = stream_file(&path).unwrap();
            let indexed = super::super::indexed::read(&path).expect("read by its index");
            assert_eq!(indexed, streamed, "{name}");
            let mag = &indexed["/imu/mag"];
            assert_eq!((mag.mag.len(), mag.frames.len()), (600, 2), "{name}");
            assert_eq!(indexed["/odom"].poses.len(), 200, "{name}");
            assert_eq!(indexed["/imu/data"].messages, 600, "{name}");
            assert_eq!(indexed["/status"].kind, Kind::Other, "{name}");
        }
    }

    #[test]
    fn files_the_chunk_index_cannot_read_are_streamed() {
        let dir = tempfile::tempdir().unwrap();
        // No chunks, no summary: nothing to index.
        let plain = dir.path().join("plain.mcap");
        let unchunked = mcap::WriteOptions::new()
            .use_chunks(false)
            .emit_summary_records(false)
            .emit_chunk_indexes(false);
        write_mixed(&plain, unchunked, names::ODOMETRY);
        assert!(super::super::indexed::read(&plain).is_none());
        assert_eq!(stream_file(&plain).unwrap()["/imu/mag"].mag.len(), 600);
        // One topic on two channels of different types: only the file order
        // says which comes first.
        let mixed = dir.path().join("mixed.mcap");
        write_mixed(&mixed, mcap::WriteOptions::new(), names::POSE_STAMPED);
        assert!(super::super::indexed::read(&mixed).is_none());
        // A message that does not decode: the streaming reader names it.
        let bad = dir.path().join("bad.mcap");
        let stored = mcap::WriteOptions::new()
            .compression(None)
            .chunk_size(Some(4096));
        write_mixed(&bad, stored, names::ODOMETRY);
        let mut bytes = std::fs::read(&bad).unwrap();
        let at = bytes
            .windows(8)
            .position(|w| w == b"imu_link")
            .expect("a stored frame name");
        // The frame name's length prefix, four bytes before it: now longer
        // than the message.
        bytes[at - 4..at].copy_from_slice(&u32::MAX.to_le_bytes());
        std::fs::write(&bad, &bytes).unwrap();
        assert!(super::super::indexed::read(&bad).is_none());
        let e = stream_file(&bad).unwrap_err().to_string();
        assert!(e.contains("topic '/imu/mag', message 0"), "{e}");
    }
}
