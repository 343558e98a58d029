//! Writes any log the readers understand as a ROS 2 MCAP: CDR messages,
//! `ros2msg` schemas, zstd chunks and a summary section, so CARMEN and ROS 1
//! data open in ROS 2 tools and Foxglove.

use std::collections::{BTreeMap, HashMap};
use std::io::{Seek, Write};

use super::{LogReader, MessageData, StreamKind, ros_msgs};
use crate::sensor::Odometry;

/// Why a conversion failed.
#[derive(Debug, thiserror::Error)]
pub enum ConvertError {
    /// Reading the input failed.
    #[error(transparent)]
    Read(#[from] super::LogError),
    /// Writing the output failed.
    #[error("writing MCAP: {0}")]
    Write(#[from] mcap::McapError),
}

/// What a conversion wrote.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct ConvertStats {
    /// Messages written per output topic.
    pub written: BTreeMap<String, u64>,
    /// Input messages of types that have no ROS 2 equivalent here, skipped.
    pub skipped: u64,
}

/// The ROS topic a CARMEN stream is written to; ROS topics keep their name.
fn output_topic(topic: &str) -> String {
    match topic {
        "FLASER" => "/scan".into(),
        "RLASER" => "/scan_rear".into(),
        "ROBOTLASER1" => "/robotlaser1".into(),
        "ODOM" => "/odom".into(),
        "tf_static" => "/tf_static".into(),
        t if t.starts_with('/') => t.into(),
        t => format!("/{t}"),
    }
}

/// The topic that odometry poses embedded in CARMEN scans are written to.
pub const SCAN_ODOM_TOPIC: &str = "/scan_odom";

struct Out<W: Write + Seek> {
    writer: mcap::Writer<W>,
    schemas: HashMap<&'static str, u16>,
    channels: HashMap<String, u16>,
    sequence: u32,
    stats: ConvertStats,
}

impl<W: Write + Seek> Out<W> {
    fn channel(&mut self, topic: &str, type_name: &'static str) -> Result<u16, mcap::McapError> {
        if let Some(&c) = self.channels.get(topic) {
            return Ok(c);
        }
        let schema = match self.schemas.get(type_name) {
            Some(&s) => s,
            None => {
                let text = ros_msgs::schema_text(type_name).unwrap_or_default();
                let s = self
                    .writer
                    .add_schema(type_name, "ros2msg", text.as_bytes())?;
                self.schemas.insert(type_name, s);
                s
            }
        };
        let c = self
            .writer
            .add_channel(schema, topic, "cdr", &BTreeMap::new())?;
        self.channels.insert(topic.to_string(), c);
        Ok(c)
    }

    fn write(
        &mut self,
        topic: &str,
        type_name: &'static str,
        t: i64,
        data: &[u8],
    ) -> Result<(), mcap::McapError> {
        let channel_id = self.channel(topic, type_name)?;
        self.sequence = self.sequence.wrapping_add(1);
        let time = u64::try_from(t).unwrap_or(0);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: time,
            publish_time: time,
        };
        self.writer.write_to_known_channel(&header, data)?;
        *self.stats.written.entry(topic.to_string()).or_default() += 1;
        Ok(())
    }
}

/// One message as ROS 2 writes it.
#[derive(Debug, Clone, PartialEq)]
pub struct Ros2Record {
    /// Output topic.
    pub topic: String,
    /// ROS 2 type name.
    pub type_name: &'static str,
    /// CDR payload.
    pub cdr: Vec<u8>,
}

/// A message of stream `topic` as ROS 2 records: itself, plus the odometry
/// pose a CARMEN scan carries (on [`SCAN_ODOM_TOPIC`]); none for types
/// without a ROS 2 equivalent here. Shared by `convert` and `stream`.
pub fn ros2_records(topic: &str, msg: &super::Message) -> Vec<Ros2Record> {
    let topic = output_topic(topic);
    let t = msg.time_ns;
    let rec = |topic: &str, type_name, cdr| Ros2Record {
        topic: topic.to_string(),
        type_name,
        cdr,
    };
    match &msg.data {
        MessageData::Scan(scan) => {
            let mut out = Vec::with_capacity(2);
            if let Some(p) = scan.odom_pose {
                let odom = Odometry {
                    frame_id: "odom".into(),
                    child_frame_id: "base_link".into(),
                    position: crate::sensor::Vector3 {
                        x: p.x,
                        y: p.y,
                        z: 0.0,
                    },
                    orientation: crate::sensor::Quaternion::from_yaw(p.theta),
                    ..Default::default()
                };
                out.push(rec(
                    SCAN_ODOM_TOPIC,
                    ros_msgs::ODOMETRY,
                    ros_msgs::encode_odometry(t, &odom),
                ));
            }
            out.push(rec(
                &topic,
                ros_msgs::LASER_SCAN,
                ros_msgs::encode_scan(t, scan),
            ));
            out
        }
        MessageData::Imu(imu) => vec![rec(&topic, ros_msgs::IMU, ros_msgs::encode_imu(t, imu))],
        MessageData::Odometry(odom) => {
            vec![rec(
                &topic,
                ros_msgs::ODOMETRY,
                ros_msgs::encode_odometry(t, odom),
            )]
        }
        MessageData::Transforms { transforms, .. } => {
            vec![rec(
                &topic,
                ros_msgs::TF_MESSAGE,
                ros_msgs::encode_tf(transforms),
            )]
        }
        MessageData::NavSatFix(fix) => {
            vec![rec(
                &topic,
                ros_msgs::NAV_SAT_FIX,
                ros_msgs::encode_nav_sat_fix(t, fix),
            )]
        }
        MessageData::Other(_) => Vec::new(),
    }
}

/// Converts everything `reader` yields into an MCAP written to `out`.
pub fn convert<W: Write + Seek>(
    reader: &mut dyn LogReader,
    out: W,
) -> Result<ConvertStats, ConvertError> {
    let writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("ros2")
        .library(concat!("mapwright ", env!("CARGO_PKG_VERSION")))
        .create(out)?;
    let mut o = Out {
        writer,
        schemas: HashMap::new(),
        channels: HashMap::new(),
        sequence: 0,
        stats: ConvertStats::default(),
    };
    while let Some(msg) = reader.next_message()? {
        let info = &reader.streams()[msg.stream];
        let records = ros2_records(&info.topic, &msg);
        if records.is_empty() {
            debug_assert_eq!(info.kind, StreamKind::Other);
            o.stats.skipped += 1;
        }
        for r in records {
            o.write(&r.topic, r.type_name, msg.time_ns, &r.cdr)?;
        }
    }
    o.writer.finish()?;
    Ok(o.stats)
}
