//! Rust mirrors of the stock ROS 2 messages the node uses.
//!
//! Field order and widths follow the `.msg` files exactly: serde serialises a struct's fields
//! in declaration order, which is what CDR needs. `byte`/`uint8` are `u8`, `float32` is `f32`.

use ros2_client::Message;
use serde::{Deserialize, Serialize};

/// A ROS 2 message with its full type name (`pkg/msg/Type`).
pub trait RosMessage: Message + Clone + Send + 'static {
    const TYPE_NAME: &'static str;
}

macro_rules! ros_message {
    ($ty:ty, $name:literal) => {
        impl Message for $ty {}
        impl RosMessage for $ty {
            const TYPE_NAME: &'static str = $name;
        }
    };
}

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}
ros_message!(Time, "builtin_interfaces/msg/Time");

impl Time {
    /// The stamp of a sim time in seconds, rounded to the nanosecond. Negative or
    /// non-finite times give zero.
    pub fn from_s(time_s: f64) -> Time {
        let ns = if time_s.is_finite() && time_s > 0.0 {
            (time_s * 1e9).round() as u64
        } else {
            0
        };
        Time::from_ns(ns)
    }

    pub fn from_ns(ns: u64) -> Time {
        Time {
            sec: (ns / 1_000_000_000).min(i32::MAX as u64) as i32,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    pub fn as_ns(&self) -> i64 {
        self.sec as i64 * 1_000_000_000 + self.nanosec as i64
    }

    pub fn as_s(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}
ros_message!(Header, "std_msgs/msg/Header");

impl Header {
    pub fn new(stamp: Time, frame_id: &str) -> Header {
        Header {
            stamp,
            frame_id: frame_id.to_string(),
        }
    }
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}
ros_message!(Vector3, "geometry_msgs/msg/Vector3");

/// `geometry_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}
ros_message!(Twist, "geometry_msgs/msg/Twist");

/// `geometry_msgs/msg/TwistStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistStamped {
    pub header: Header,
    pub twist: Twist,
}
ros_message!(TwistStamped, "geometry_msgs/msg/TwistStamped");

/// `geometry_msgs/msg/Wrench`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Wrench {
    pub force: Vector3,
    pub torque: Vector3,
}
ros_message!(Wrench, "geometry_msgs/msg/Wrench");

/// `geometry_msgs/msg/WrenchStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct WrenchStamped {
    pub header: Header,
    pub wrench: Wrench,
}
ros_message!(WrenchStamped, "geometry_msgs/msg/WrenchStamped");

/// `sensor_msgs/msg/Range`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Range {
    pub header: Header,
    pub radiation_type: u8,
    pub field_of_view: f32,
    pub min_range: f32,
    pub max_range: f32,
    pub range: f32,
    pub variance: f32,
}
ros_message!(Range, "sensor_msgs/msg/Range");

/// `sensor_msgs/msg/FluidPressure`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FluidPressure {
    pub header: Header,
    pub fluid_pressure: f64,
    pub variance: f64,
}
ros_message!(FluidPressure, "sensor_msgs/msg/FluidPressure");

/// `sensor_msgs/msg/Temperature`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Temperature {
    pub header: Header,
    pub temperature: f64,
    pub variance: f64,
}
ros_message!(Temperature, "sensor_msgs/msg/Temperature");

/// `sensor_msgs/msg/RelativeHumidity`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RelativeHumidity {
    pub header: Header,
    pub relative_humidity: f64,
    pub variance: f64,
}
ros_message!(RelativeHumidity, "sensor_msgs/msg/RelativeHumidity");

/// `rosgraph_msgs/msg/Clock`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Clock {
    pub clock: Time,
}
ros_message!(Clock, "rosgraph_msgs/msg/Clock");

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}
ros_message!(KeyValue, "diagnostic_msgs/msg/KeyValue");

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// One of the `LEVEL_*` constants.
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    pub values: Vec<KeyValue>,
}
ros_message!(DiagnosticStatus, "diagnostic_msgs/msg/DiagnosticStatus");

impl DiagnosticStatus {
    pub const LEVEL_OK: u8 = 0;
    pub const LEVEL_WARN: u8 = 1;
    pub const LEVEL_ERROR: u8 = 2;
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    pub header: Header,
    pub status: Vec<DiagnosticStatus>,
}
ros_message!(DiagnosticArray, "diagnostic_msgs/msg/DiagnosticArray");

/// `rcl_interfaces/msg/Log` (what `/rosout` carries).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Log {
    pub stamp: Time,
    pub level: u8,
    pub name: String,
    pub msg: String,
    pub file: String,
    pub function: String,
    pub line: u32,
}
ros_message!(Log, "rcl_interfaces/msg/Log");

/// `std_srvs/srv/Trigger` request. An empty ROS 2 structure carries this one placeholder
/// byte on the wire (rosidl adds it because IDL forbids empty structs).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerRequest {
    pub structure_needs_at_least_one_member: u8,
}
ros_message!(TriggerRequest, "std_srvs/srv/Trigger_Request");

/// `std_srvs/srv/Trigger` response.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerResponse {
    pub success: bool,
    pub message: String,
}
ros_message!(TriggerResponse, "std_srvs/srv/Trigger_Response");
