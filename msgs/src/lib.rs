//! # msgs: one source of truth for the sheartwin node's wire
//!
//! - [`types`]: Rust types of every stock ROS 2 message the node uses, serialised to CDR by
//!   ros2-client's serializer ([`cdr`]), each with its exact type name (`pkg/msg/Type`).
//! - [`schema`]: their `.msg` texts (verbatim copies of ROS 2 Kilted's), the rosbag2/MCAP
//!   concatenated schema form and the RIHS01 type hashes.
//! - [`any`]: [`AnyMessage`], a message of any of those types as one type.
//! - [`channels`]: the channel table (topic, type, units, frame, QoS, rate, meaning, apparatus
//!   channel) used by the node, the MCAP logger and the docs book.
//!
//! Only stock types are used, so that a stock rclpy with nothing built subscribes to every
//! topic; the book's ROS 2 page (`docs/src/ros2.md`) says why each type was chosen.

pub mod any;
pub mod cdr;
pub mod channels;
mod error;
pub mod schema;
pub mod types;

pub use any::AnyMessage;
pub use error::MsgsError;
pub use types::RosMessage;
