//! # bridge: the sheartwin node, its logs and its tools, as a library
//!
//! The `sheartwin` command line (`src/main.rs`, `src/cli/`) is a thin front end on this
//! crate. Its layers, each using only those above it (no cycles):
//!
//! 1. [`wire`]: an engine's [`twin::DaqSample`] as one message per DAQ channel of the channel
//!    table (`msgs::channels`), and setpoints to and from their messages;
//! 2. [`ros`]: DDS environment and context, publishers and subscriptions of any table row;
//! 3. [`mcap_log`]: the run log, over any `Write + Seek`, with its reader and recovery;
//! 4. [`node`]: `sheartwin run`, the driver loop ([`node::sim`], written against
//!    [`twin::Engine`] only), the publish thread and the inputs, all built from the table;
//!    [`foxglove`] serves the same channels to the Foxglove app;
//! 5. the tools on top: [`record`], [`export`], [`import`], [`replay`], [`hil`].
//!
//! [`scene_file`] loads scenes, checkpoints and engines for all of them, on the tier
//! [`tiers`] chooses ([`calibrate`] makes the surrogate's calibrations, [`study`] measures what accuracy costs in time); [`BridgeError`] is
//! the crate's one error type; [`progress`] is how long commands tell where they stand. Library code returns errors and results; only the front end
//! prints (the node echoes its `/rosout` log to stderr, as a node's logger does).

pub mod calibrate;
pub mod error;
pub mod export;
pub mod foxglove;
pub mod hil;
#[cfg(test)]
mod hostile_input;
pub mod import;
pub mod mcap_log;
pub mod node;
pub mod outputs;
pub mod progress;
pub mod record;
pub mod replay;
pub mod ros;
pub mod scene_file;
pub mod stop;
pub mod study;
#[cfg(test)]
mod test_support;
pub mod tiers;
pub mod wire;

pub use error::BridgeError;
