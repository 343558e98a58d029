//! Sensor messages, independent of the log format they came from.
//!
//! They carry what the SLAM pipeline needs and what `convert` must write back
//! out: the fields of `sensor_msgs/LaserScan`, `sensor_msgs/Imu`,
//! `nav_msgs/Odometry` and `geometry_msgs/TransformStamped`, with ROS units
//! (metres, radians, seconds).

/// A 3-vector (ROS `geometry_msgs/Vector3` / `Point`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vector3 {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
}

/// A unit quaternion (ROS `geometry_msgs/Quaternion`), `w` last as in ROS.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quaternion {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
    /// w (scalar) component.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Quaternion {
    /// The identity rotation.
    pub const IDENTITY: Self = Self {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    };

    /// A rotation about z by `yaw` radians.
    pub fn from_yaw(yaw: f64) -> Self {
        let (s, c) = (yaw / 2.0).sin_cos();
        Self {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }

    /// The rotation's yaw (about z) in (-π, π], ignoring roll and pitch.
    pub fn yaw(&self) -> f64 {
        let siny = 2.0 * (self.w * self.z + self.x * self.y);
        let cosy = 1.0 - 2.0 * (self.y * self.y + self.z * self.z);
        siny.atan2(cosy)
    }
}

/// A planar pose `(x, y, θ)` as CARMEN logs carry it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose2 {
    /// x in metres.
    pub x: f64,
    /// y in metres.
    pub y: f64,
    /// heading in radians.
    pub theta: f64,
}

impl Pose2 {
    /// All three values are finite: a reading a motion model can use.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()
    }
}

/// One sweep of a planar range finder (ROS `sensor_msgs/LaserScan`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LaserScan {
    /// The sensor's frame.
    pub frame_id: String,
    /// Angle of the first beam, radians.
    pub angle_min: f32,
    /// Angle of the last beam, radians.
    pub angle_max: f32,
    /// Angle between beams, radians.
    pub angle_increment: f32,
    /// Time between beams, seconds (0 when unknown).
    pub time_increment: f32,
    /// Time between scans, seconds (0 when unknown).
    pub scan_time: f32,
    /// Shortest valid range, metres.
    pub range_min: f32,
    /// Longest valid range, metres; readings at or beyond it are no-returns.
    pub range_max: f32,
    /// Ranges, metres, one per beam.
    pub ranges: Vec<f32>,
    /// Intensities, one per beam, or empty.
    pub intensities: Vec<f32>,
    /// Wheel-odometry pose of the robot at the scan's time, when the log
    /// carries it inside the scan (CARMEN `FLASER` / `ROBOTLASER1`).
    pub odom_pose: Option<Pose2>,
}

/// An inertial measurement (ROS `sensor_msgs/Imu`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Imu {
    /// The sensor's frame.
    pub frame_id: String,
    /// Orientation estimate; meaningless when `orientation_covariance[0] == -1`.
    pub orientation: Quaternion,
    /// Row-major 3×3 covariance of the orientation.
    pub orientation_covariance: [f64; 9],
    /// Angular velocity, rad/s.
    pub angular_velocity: Vector3,
    /// Row-major 3×3 covariance of the angular velocity.
    pub angular_velocity_covariance: [f64; 9],
    /// Linear acceleration, m/s².
    pub linear_acceleration: Vector3,
    /// Row-major 3×3 covariance of the linear acceleration.
    pub linear_acceleration_covariance: [f64; 9],
}

/// Wheel (or other) odometry (ROS `nav_msgs/Odometry`).
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    /// Frame of the pose (e.g. `odom`).
    pub frame_id: String,
    /// Frame of the twist (e.g. `base_link`).
    pub child_frame_id: String,
    /// Position in `frame_id`.
    pub position: Vector3,
    /// Orientation in `frame_id`.
    pub orientation: Quaternion,
    /// Row-major 6×6 covariance of the pose.
    pub pose_covariance: [f64; 36],
    /// Linear velocity in `child_frame_id`.
    pub linear_velocity: Vector3,
    /// Angular velocity in `child_frame_id`.
    pub angular_velocity: Vector3,
    /// Row-major 6×6 covariance of the twist.
    pub twist_covariance: [f64; 36],
}

impl Default for Odometry {
    fn default() -> Self {
        Self {
            frame_id: String::new(),
            child_frame_id: String::new(),
            position: Vector3::default(),
            orientation: Quaternion::IDENTITY,
            pose_covariance: [0.0; 36],
            linear_velocity: Vector3::default(),
            angular_velocity: Vector3::default(),
            twist_covariance: [0.0; 36],
        }
    }
}

impl Odometry {
    /// The planar pose `(x, y, yaw)` of this odometry message.
    pub fn pose2(&self) -> Pose2 {
        Pose2 {
            x: self.position.x,
            y: self.position.y,
            theta: self.orientation.yaw(),
        }
    }
}

/// A GNSS fix (ROS `sensor_msgs/NavSatFix`). Used as a reference track for
/// evaluating the fusion filters, not as a SLAM input.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct NavSatFix {
    /// The sensor's frame.
    pub frame_id: String,
    /// Fix status: −1 no fix, 0 fix, 1 SBAS, 2 GBAS.
    pub status: i8,
    /// Which constellations were used (bit mask).
    pub service: u16,
    /// Latitude, degrees.
    pub latitude: f64,
    /// Longitude, degrees.
    pub longitude: f64,
    /// Altitude above the WGS 84 ellipsoid, metres.
    pub altitude: f64,
    /// Row-major 3×3 ENU covariance of the position, m².
    pub position_covariance: [f64; 9],
    /// 0 unknown, 1 approximated, 2 diagonal known, 3 known.
    pub position_covariance_type: u8,
}

impl NavSatFix {
    /// True when the receiver reports a fix with finite coordinates.
    pub fn has_fix(&self) -> bool {
        self.status >= 0 && self.latitude.is_finite() && self.longitude.is_finite()
    }
}

/// A rigid transform between two frames (ROS `geometry_msgs/TransformStamped`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Transform {
    /// Stamp of the transform, nanoseconds.
    pub time_ns: i64,
    /// Parent frame.
    pub frame_id: String,
    /// Child frame.
    pub child_frame_id: String,
    /// Translation of the child in the parent.
    pub translation: Vector3,
    /// Rotation of the child in the parent.
    pub rotation: Quaternion,
}
