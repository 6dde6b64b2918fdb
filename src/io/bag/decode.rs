//! One topic's messages, decoded: what the readers of an MCAP file (the
//! streaming `read.rs` and the parallel `indexed.rs`) keep of
//! the magnetometer, odometry and tf messages, in the order they appear in
//! the file.

use super::msgs::{self, names};
use nalgebra::{Quaternion, Vector3};

/// Tesla to microtesla.
const TESLA_TO_MICROTESLA: f64 = 1e6;

/// What maght does with a topic's messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Kind {
    /// `sensor_msgs/msg/MagneticField`.
    Mag,
    /// `nav_msgs/msg/Odometry`.
    Odometry,
    /// `geometry_msgs/msg/PoseStamped`.
    PoseStamped,
    /// `tf2_msgs/msg/TFMessage` (`/tf` and `/tf_static`).
    Tf,
    /// Anything else: counted, not decoded.
    Other,
}

/// A schema name in its ROS 2 form (`pkg/msg/Type`); ROS 1 style names
/// (`pkg/Type`) that some converters write are accepted too.
pub(super) fn kind_of(schema: &str) -> Kind {
    let normal = match schema.split('/').collect::<Vec<_>>()[..] {
        [pkg, ty] => format!("{pkg}/msg/{ty}"),
        _ => schema.to_string(),
    };
    match normal.as_str() {
        names::MAGNETIC_FIELD => Kind::Mag,
        names::ODOMETRY => Kind::Odometry,
        names::POSE_STAMPED => Kind::PoseStamped,
        names::TF_MESSAGE => Kind::Tf,
        _ => Kind::Other,
    }
}

/// The kind of a channel's messages: only CDR messages with a schema are
/// decoded.
pub(super) fn channel_kind(schema: Option<&str>, encoding: &str) -> Kind {
    match schema {
        Some(name) if encoding == "cdr" => kind_of(name),
        _ => Kind::Other,
    }
}

/// A frame name as its place in a topic's table of frame names: a topic
/// has one or a few frames and many messages.
pub(super) type FrameId = u32;

/// A decoded stamped pose and its frames.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct FramedPose {
    /// Header stamp, seconds.
    pub t: f64,
    /// `header.frame_id`, in the topic's [`TopicData::frames`].
    pub frame: FrameId,
    /// `child_frame_id` (empty for `PoseStamped`), in the same table.
    pub child: FrameId,
    /// Position, metres.
    pub position: Vector3<f64>,
    /// Orientation as stored (not normalised).
    pub rotation: Quaternion<f64>,
    /// The message's index on its topic, for errors.
    pub index: usize,
}

/// A decoded magnetometer sample and its frame.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct FramedMag {
    /// Header stamp, seconds.
    pub t: f64,
    /// `header.frame_id`, in the topic's [`TopicData::frames`].
    pub frame: FrameId,
    /// The field, µT.
    pub field: Vector3<f64>,
    /// The message's index on its topic, for errors.
    pub index: usize,
}

/// Everything read from one topic.
#[derive(Debug, PartialEq)]
pub(super) struct TopicData {
    /// The schema name of the topic's (first) channel.
    pub schema: Option<String>,
    /// Its message encoding.
    pub encoding: String,
    /// Messages on the topic, decoded or not.
    pub messages: usize,
    /// What its messages are (from the topic's first channel).
    pub kind: Kind,
    /// Magnetometer samples, in file order.
    pub mag: Vec<FramedMag>,
    /// Poses (odometry, `PoseStamped` or tf transforms), in file order.
    pub poses: Vec<FramedPose>,
    /// The frame names the messages name, in order of first appearance.
    pub frames: Vec<String>,
}

impl TopicData {
    /// A topic whose channel has this schema and encoding.
    pub fn new(schema: Option<String>, encoding: String) -> Self {
        TopicData {
            kind: channel_kind(schema.as_deref(), &encoding),
            schema,
            encoding,
            messages: 0,
            mag: Vec::new(),
            poses: Vec::new(),
            frames: Vec::new(),
        }
    }

    /// A topic as [`TopicData::new`] with room for `messages` decoded
    /// messages (one pose per tf message: more grow the vector).
    pub fn with_capacity(schema: Option<String>, encoding: String, messages: usize) -> Self {
        let mut data = TopicData::new(schema, encoding);
        match data.kind {
            Kind::Mag => data.mag.reserve_exact(messages),
            Kind::Odometry | Kind::PoseStamped | Kind::Tf => data.poses.reserve_exact(messages),
            Kind::Other => {}
        }
        data
    }

    /// The name of a frame of this topic.
    pub fn frame(&self, id: FrameId) -> &str {
        self.frames.get(id as usize).map_or("", String::as_str)
    }

    /// The id of a frame name, added to the table if new.
    fn intern(&mut self, name: &str) -> FrameId {
        // Most messages name the frame the last one named.
        match self.frames.iter().rposition(|f| f == name) {
            Some(at) => at as FrameId,
            None => {
                self.frames.push(name.to_string());
                (self.frames.len() - 1) as FrameId
            }
        }
    }

    /// Counts the topic's next message and decodes it if maght uses its
    /// kind. The error says what is wrong with the message, for the caller
    /// to name the topic and index.
    pub fn push(&mut self, data: &[u8]) -> Result<(), String> {
        let index = self.messages;
        self.messages += 1;
        match self.kind {
            Kind::Other => {}
            Kind::Mag => {
                let m: msgs::MagneticField = msgs::decode(data)?;
                let v = m.magnetic_field;
                let frame = self.intern(&m.header.frame_id);
                self.mag.push(FramedMag {
                    t: msgs::stamp_seconds(m.header.stamp),
                    frame,
                    field: Vector3::new(v.x, v.y, v.z) * TESLA_TO_MICROTESLA,
                    index,
                });
            }
            Kind::Odometry => {
                let m: msgs::Odometry = msgs::decode(data)?;
                let pose = self.framed(&m.header, &m.child_frame_id, &m.pose, index);
                self.poses.push(pose);
            }
            Kind::PoseStamped => {
                let m: msgs::PoseStamped = msgs::decode(data)?;
                let pose = self.framed(&m.header, "", &m.pose, index);
                self.poses.push(pose);
            }
            Kind::Tf => {
                let m: msgs::TfMessage = msgs::decode(data)?;
                for tf in m.transforms {
                    let (tr, r) = (tf.transform.translation, tf.transform.rotation);
                    let pose = msgs::Pose {
                        position: tr,
                        orientation: r,
                    };
                    let framed = self.framed(&tf.header, &tf.child_frame_id, &pose, index);
                    self.poses.push(framed);
                }
            }
        }
        Ok(())
    }

    /// Appends the messages of the same topic that come later in the file
    /// (or in a later file of the bag), their indices shifted to follow
    /// this topic's and their frames renamed into this topic's table.
    /// Schema and kind stay this (the first) channel's.
    pub fn append(&mut self, later: TopicData) {
        let shift = self.messages;
        self.messages += later.messages;
        let ids: Vec<FrameId> = later.frames.iter().map(|f| self.intern(f)).collect();
        let id = |f: FrameId| ids.get(f as usize).copied().unwrap_or(f);
        self.mag.extend(later.mag.into_iter().map(|mut m| {
            m.index += shift;
            m.frame = id(m.frame);
            m
        }));
        self.poses.extend(later.poses.into_iter().map(|mut p| {
            p.index += shift;
            p.frame = id(p.frame);
            p.child = id(p.child);
            p
        }));
    }

    /// A pose message's decoded part.
    fn framed(
        &mut self,
        header: &msgs::Header,
        child: &str,
        pose: &msgs::Pose,
        index: usize,
    ) -> FramedPose {
        let (p, q) = (pose.position, pose.orientation);
        FramedPose {
            t: msgs::stamp_seconds(header.stamp),
            frame: self.intern(&header.frame_id),
            child: self.intern(child),
            position: Vector3::new(p.x, p.y, p.z),
            rotation: Quaternion::new(q.w, q.x, q.y, q.z),
            index,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schema_names_in_both_styles() {
        assert_eq!(kind_of("sensor_msgs/msg/MagneticField"), Kind::Mag);
        assert_eq!(kind_of("sensor_msgs/MagneticField"), Kind::Mag);
        assert_eq!(kind_of("nav_msgs/msg/Odometry"), Kind::Odometry);
        assert_eq!(kind_of("tf2_msgs/msg/TFMessage"), Kind::Tf);
        assert_eq!(kind_of("sensor_msgs/msg/Imu"), Kind::Other);
    }
}
