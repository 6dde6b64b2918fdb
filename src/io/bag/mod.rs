//! ROS 2 bags (rosbag2 with MCAP storage) in and out.
//!
//! - [`read`]: `maght locate --bag`, `maght import --bag` and the `bag`
//!   column of a batch manifest. The magnetometer is the
//!   `sensor_msgs/msg/MagneticField` topic (tesla, turned into µT), the
//!   odometry a `nav_msgs/msg/Odometry` or `geometry_msgs/msg/PoseStamped`
//!   topic or a tf chain between two named frames; samples are taken at
//!   their header stamps, not at their receive times; a `/tf_static`
//!   transform between the magnetometer's frame and the body frame gives
//!   the body-from-magnetometer rotation.
//! - [`write`]: `--mcap-out`: the found poses, the windows' paths and the
//!   map, for Foxglove or RViz.
//! - [`msgs`]: the message layouts (CDR through the `cdr-encoding`
//!   crate) and their `ros2msg` schemas.
//!
//! The MCAP container (chunks uncompressed, zstd or lz4) is the `mcap`
//! crate's. A file with a summary is read through its chunk index, chunks
//! decompressed and decoded on every core (`indexed.rs`); any other is
//! streamed. Either way a bag larger than memory is read with memory for
//! its magnetometer and odometry messages only.

mod decode;
mod indexed;
pub mod msgs;
pub mod read;
pub mod write;

pub use read::{BagOptions, BagRecording, Extrinsic, TopicInfo, bag_files, read_bag};
pub use write::{ResultsBag, RunResults, write_results_bag};
