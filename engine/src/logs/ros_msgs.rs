//! Decoding and encoding of the ROS message types the engine uses,
//! generic over the wire encoding, and their ROS 2 schema texts.

use super::wire::{CdrReader, CdrWriter, WireError, WireRead};
use super::{MessageData, StreamKind};
use crate::sensor::{Imu, LaserScan, NavSatFix, Odometry, Quaternion, Transform, Vector3};

/// ROS 2 type name of a laser scan.
pub const LASER_SCAN: &str = "sensor_msgs/msg/LaserScan";
/// ROS 2 type name of an IMU sample.
pub const IMU: &str = "sensor_msgs/msg/Imu";
/// ROS 2 type name of odometry.
pub const ODOMETRY: &str = "nav_msgs/msg/Odometry";
/// ROS 2 type name of a transform list.
pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";
/// `sensor_msgs/msg/NavSatFix`.
pub const NAV_SAT_FIX: &str = "sensor_msgs/msg/NavSatFix";

/// What the engine makes of a ROS type name, ROS 1 (`sensor_msgs/LaserScan`)
/// or ROS 2 (`sensor_msgs/msg/LaserScan`) spelling.
///
/// ```
/// use mapwright_engine::logs::{ros_msgs::kind_of, StreamKind};
/// assert_eq!(kind_of("sensor_msgs/LaserScan"), StreamKind::Scan);
/// assert_eq!(kind_of("nav_msgs/msg/Odometry"), StreamKind::Odometry);
/// assert_eq!(kind_of("sensor_msgs/msg/NavSatFix"), StreamKind::NavSatFix);
/// assert_eq!(kind_of("std_msgs/msg/String"), StreamKind::Other);
/// ```
pub fn kind_of(type_name: &str) -> StreamKind {
    match type_name.replace("/msg/", "/").as_str() {
        "sensor_msgs/LaserScan" => StreamKind::Scan,
        "sensor_msgs/Imu" => StreamKind::Imu,
        "nav_msgs/Odometry" => StreamKind::Odometry,
        "tf2_msgs/TFMessage" | "tf/tfMessage" => StreamKind::Transforms,
        "sensor_msgs/NavSatFix" => StreamKind::NavSatFix,
        _ => StreamKind::Other,
    }
}

/// Decodes a message of `kind` read from `topic`, returning the header stamp
/// (0 when the message has none) and the payload.
pub fn decode<W: WireRead>(
    kind: StreamKind,
    topic: &str,
    w: &mut W,
    size: usize,
) -> Result<(i64, MessageData), WireError> {
    Ok(match kind {
        StreamKind::Scan => {
            let (t, scan) = decode_scan(w)?;
            (t, MessageData::Scan(scan))
        }
        StreamKind::Imu => {
            let (t, imu) = decode_imu(w)?;
            (t, MessageData::Imu(imu))
        }
        StreamKind::Odometry => {
            let (t, odom) = decode_odometry(w)?;
            (t, MessageData::Odometry(odom))
        }
        StreamKind::Transforms => {
            let transforms = decode_tf(w)?;
            let t = transforms.first().map_or(0, |t| t.time_ns);
            (
                t,
                MessageData::Transforms {
                    is_static: is_static_tf_topic(topic),
                    transforms,
                },
            )
        }
        StreamKind::NavSatFix => {
            let (t, fix) = decode_nav_sat_fix(w)?;
            (t, MessageData::NavSatFix(fix))
        }
        StreamKind::Other => (0, MessageData::Other(size)),
    })
}

/// Whether a transforms topic carries static ones: `/tf_static`, or a
/// namespaced robot's (`/robot1/tf_static`).
///
/// ```
/// use mapwright_engine::logs::ros_msgs::is_static_tf_topic;
/// assert!(is_static_tf_topic("/tf_static") && is_static_tf_topic("/robot1/tf_static"));
/// assert!(!is_static_tf_topic("/tf") && !is_static_tf_topic("/my_tf_static"));
/// ```
pub fn is_static_tf_topic(topic: &str) -> bool {
    topic.ends_with("/tf_static")
}

/// Decodes a ROS 2 message (CDR, with its encapsulation header) of `kind`
/// read from `topic`, timed by its header stamp, or by `log_time_ns` (the
/// time the log or the stream gives it) when it has none.
pub fn decode_cdr(
    kind: StreamKind,
    topic: &str,
    payload: &[u8],
    log_time_ns: i64,
) -> Result<(i64, MessageData), WireError> {
    let (stamp, data) = decode(kind, topic, &mut CdrReader::new(payload)?, payload.len())?;
    Ok((if stamp > 0 { stamp } else { log_time_ns }, data))
}

fn vector3<W: WireRead>(w: &mut W) -> Result<Vector3, WireError> {
    Ok(Vector3 {
        x: w.f64()?,
        y: w.f64()?,
        z: w.f64()?,
    })
}

fn quaternion<W: WireRead>(w: &mut W) -> Result<Quaternion, WireError> {
    Ok(Quaternion {
        x: w.f64()?,
        y: w.f64()?,
        z: w.f64()?,
        w: w.f64()?,
    })
}

/// Decodes a `sensor_msgs/LaserScan`.
pub fn decode_scan<W: WireRead>(w: &mut W) -> Result<(i64, LaserScan), WireError> {
    let (t, frame_id) = w.header()?;
    let scan = LaserScan {
        frame_id,
        angle_min: w.f32()?,
        angle_max: w.f32()?,
        angle_increment: w.f32()?,
        time_increment: w.f32()?,
        scan_time: w.f32()?,
        range_min: w.f32()?,
        range_max: w.f32()?,
        ranges: w.f32_seq()?,
        intensities: w.f32_seq()?,
        odom_pose: None,
    };
    Ok((t, scan))
}

/// Decodes a `sensor_msgs/Imu`.
pub fn decode_imu<W: WireRead>(w: &mut W) -> Result<(i64, Imu), WireError> {
    let (t, frame_id) = w.header()?;
    let imu = Imu {
        frame_id,
        orientation: quaternion(w)?,
        orientation_covariance: w.f64_array()?,
        angular_velocity: vector3(w)?,
        angular_velocity_covariance: w.f64_array()?,
        linear_acceleration: vector3(w)?,
        linear_acceleration_covariance: w.f64_array()?,
    };
    Ok((t, imu))
}

/// Decodes a `nav_msgs/Odometry`.
pub fn decode_odometry<W: WireRead>(w: &mut W) -> Result<(i64, Odometry), WireError> {
    let (t, frame_id) = w.header()?;
    let odom = Odometry {
        frame_id,
        child_frame_id: w.string()?,
        position: vector3(w)?,
        orientation: quaternion(w)?,
        pose_covariance: w.f64_array()?,
        linear_velocity: vector3(w)?,
        angular_velocity: vector3(w)?,
        twist_covariance: w.f64_array()?,
    };
    Ok((t, odom))
}

/// Decodes a `tf2_msgs/TFMessage`.
pub fn decode_tf<W: WireRead>(w: &mut W) -> Result<Vec<Transform>, WireError> {
    // A TransformStamped is at least 56 bytes of doubles plus its header.
    let n = w.seq_len(64)?;
    (0..n)
        .map(|_| {
            let (time_ns, frame_id) = w.header()?;
            Ok(Transform {
                time_ns,
                frame_id,
                child_frame_id: w.string()?,
                translation: vector3(w)?,
                rotation: quaternion(w)?,
            })
        })
        .collect()
}

/// Decodes a `sensor_msgs/NavSatFix`.
pub fn decode_nav_sat_fix<W: WireRead>(w: &mut W) -> Result<(i64, NavSatFix), WireError> {
    let (t, frame_id) = w.header()?;
    let fix = NavSatFix {
        frame_id,
        status: w.u8()? as i8,
        service: w.u16()?,
        latitude: w.f64()?,
        longitude: w.f64()?,
        altitude: w.f64()?,
        position_covariance: w.f64_array()?,
        position_covariance_type: w.u8()?,
    };
    Ok((t, fix))
}

fn put_vector3(w: &mut CdrWriter, v: &Vector3) {
    w.f64(v.x);
    w.f64(v.y);
    w.f64(v.z);
}

fn put_quaternion(w: &mut CdrWriter, q: &Quaternion) {
    w.f64(q.x);
    w.f64(q.y);
    w.f64(q.z);
    w.f64(q.w);
}

fn put_f64s(w: &mut CdrWriter, v: &[f64]) {
    for &x in v {
        w.f64(x);
    }
}

/// Encodes a `sensor_msgs/msg/LaserScan` as CDR.
pub fn encode_scan(t: i64, s: &LaserScan) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.header(t, &s.frame_id);
    for v in [
        s.angle_min,
        s.angle_max,
        s.angle_increment,
        s.time_increment,
        s.scan_time,
        s.range_min,
        s.range_max,
    ] {
        w.f32(v);
    }
    w.f32_seq(&s.ranges);
    w.f32_seq(&s.intensities);
    w.finish()
}

/// Encodes a `sensor_msgs/msg/Imu` as CDR.
pub fn encode_imu(t: i64, m: &Imu) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.header(t, &m.frame_id);
    put_quaternion(&mut w, &m.orientation);
    put_f64s(&mut w, &m.orientation_covariance);
    put_vector3(&mut w, &m.angular_velocity);
    put_f64s(&mut w, &m.angular_velocity_covariance);
    put_vector3(&mut w, &m.linear_acceleration);
    put_f64s(&mut w, &m.linear_acceleration_covariance);
    w.finish()
}

/// Encodes a `nav_msgs/msg/Odometry` as CDR.
pub fn encode_odometry(t: i64, m: &Odometry) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.header(t, &m.frame_id);
    w.string(&m.child_frame_id);
    put_vector3(&mut w, &m.position);
    put_quaternion(&mut w, &m.orientation);
    put_f64s(&mut w, &m.pose_covariance);
    put_vector3(&mut w, &m.linear_velocity);
    put_vector3(&mut w, &m.angular_velocity);
    put_f64s(&mut w, &m.twist_covariance);
    w.finish()
}

/// Encodes a `sensor_msgs/msg/NavSatFix` as CDR.
pub fn encode_nav_sat_fix(t: i64, m: &NavSatFix) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.header(t, &m.frame_id);
    w.u8(m.status as u8);
    w.u16(m.service);
    w.f64(m.latitude);
    w.f64(m.longitude);
    w.f64(m.altitude);
    put_f64s(&mut w, &m.position_covariance);
    w.u8(m.position_covariance_type);
    w.finish()
}

/// Encodes a `tf2_msgs/msg/TFMessage` as CDR.
pub fn encode_tf(transforms: &[Transform]) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.u32(transforms.len() as u32);
    for t in transforms {
        w.header(t.time_ns, &t.frame_id);
        w.string(&t.child_frame_id);
        put_vector3(&mut w, &t.translation);
        put_quaternion(&mut w, &t.rotation);
    }
    w.finish()
}

const SEP: &str =
    "================================================================================\n";

const HEADER_DEFS: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
const TIME_DEFS: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
const VECTOR3_DEFS: &str = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n";
const QUATERNION_DEFS: &str =
    "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";

/// The `ros2msg` schema text (with dependencies) of one of the types above.
pub fn schema_text(type_name: &str) -> Option<String> {
    let dep = |parts: &[&str]| -> String {
        parts
            .iter()
            .map(|p| format!("{SEP}{p}"))
            .collect::<String>()
    };
    Some(match type_name {
        LASER_SCAN => format!(
            "std_msgs/Header header\nfloat32 angle_min\nfloat32 angle_max\nfloat32 angle_increment\n\
             float32 time_increment\nfloat32 scan_time\nfloat32 range_min\nfloat32 range_max\n\
             float32[] ranges\nfloat32[] intensities\n{}",
            dep(&[HEADER_DEFS, TIME_DEFS])
        ),
        IMU => format!(
            "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\n\
             float64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\n\
             float64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\n\
             float64[9] linear_acceleration_covariance\n{}",
            dep(&[HEADER_DEFS, TIME_DEFS, QUATERNION_DEFS, VECTOR3_DEFS])
        ),
        ODOMETRY => format!(
            "std_msgs/Header header\nstring child_frame_id\n\
             geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n{}",
            dep(&[
                HEADER_DEFS,
                TIME_DEFS,
                "MSG: geometry_msgs/PoseWithCovariance\ngeometry_msgs/Pose pose\nfloat64[36] covariance\n",
                "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
                "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n",
                QUATERNION_DEFS,
                "MSG: geometry_msgs/TwistWithCovariance\ngeometry_msgs/Twist twist\nfloat64[36] covariance\n",
                "MSG: geometry_msgs/Twist\ngeometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
                VECTOR3_DEFS,
            ])
        ),
        TF_MESSAGE => format!(
            "geometry_msgs/TransformStamped[] transforms\n{}",
            dep(&[
                "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\n\
                 geometry_msgs/Transform transform\n",
                HEADER_DEFS,
                TIME_DEFS,
                "MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\n\
                 geometry_msgs/Quaternion rotation\n",
                VECTOR3_DEFS,
                QUATERNION_DEFS,
            ])
        ),
        NAV_SAT_FIX => format!(
            "std_msgs/Header header\nsensor_msgs/NavSatStatus status\nfloat64 latitude\n\
             float64 longitude\nfloat64 altitude\nfloat64[9] position_covariance\n\
             uint8 position_covariance_type\n{}",
            dep(&[
                HEADER_DEFS,
                TIME_DEFS,
                "MSG: sensor_msgs/NavSatStatus\nint8 status\nuint16 service\n",
            ])
        ),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::logs::wire::CdrReader;

    #[test]
    fn cdr_messages_round_trip() {
        let scan = LaserScan {
            frame_id: "laser".into(),
            angle_min: -1.5,
            angle_max: 1.5,
            angle_increment: 0.01,
            range_max: 30.0,
            ranges: vec![1.0, f32::INFINITY, 2.5],
            ..Default::default()
        };
        let bytes = encode_scan(42, &scan);
        let (t, back) = decode_scan(&mut CdrReader::new(&bytes).unwrap()).unwrap();
        assert_eq!((t, &back), (42, &scan));

        let odom = Odometry {
            frame_id: "odom".into(),
            child_frame_id: "base_link".into(),
            position: Vector3 {
                x: 1.0,
                y: 2.0,
                z: 0.0,
            },
            orientation: Quaternion::from_yaw(0.3),
            ..Default::default()
        };
        let bytes = encode_odometry(-7, &odom);
        assert_eq!(
            decode_odometry(&mut CdrReader::new(&bytes).unwrap()).unwrap(),
            (-7, odom)
        );

        let imu = Imu {
            frame_id: "imu".into(),
            ..Default::default()
        };
        let bytes = encode_imu(5, &imu);
        assert_eq!(
            decode_imu(&mut CdrReader::new(&bytes).unwrap()).unwrap(),
            (5, imu)
        );

        let tf = vec![Transform {
            time_ns: 9,
            frame_id: "a".into(),
            ..Default::default()
        }];
        let bytes = encode_tf(&tf);
        assert_eq!(decode_tf(&mut CdrReader::new(&bytes).unwrap()).unwrap(), tf);
    }

    #[test]
    fn schemas_name_their_dependencies() {
        for t in [LASER_SCAN, IMU, ODOMETRY, TF_MESSAGE] {
            let s = schema_text(t).unwrap();
            assert!(s.contains("MSG: std_msgs/Header"), "{t}");
            assert!(s.contains("MSG: builtin_interfaces/Time"), "{t}");
        }
    }
}
