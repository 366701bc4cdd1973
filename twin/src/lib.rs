//! # twin: the physics of the sheartwin digital twin
//!
//! A fixed-step rigid-sphere simulation of a periodic section of a granular annular shear
//! cell (Sawyer & Tichy 2001), and a kinetic-theory continuum model of the same cell.
//! No I/O, no async, no ROS: the `sheartwin` binary in `bridge/` does those.
//!
//! Every way of computing the twin's channels implements [`Engine`] (see [`engine`]); the
//! particle simulation is [`Twin`], the reduced model calibrated from it
//! [`surrogate::Surrogate`], the kinetic-theory tier [`continuum::engine::ContinuumEngine`].

mod blocks;
pub mod continuum;
pub mod dynamics;
pub mod engine;
mod error;
pub mod geometry;
pub mod measure;
pub mod pipeline;
mod relax;
pub mod scene;
pub mod setpoint;
pub mod surrogate;

pub use engine::{Checkpoint, Engine, Tier};
pub use error::{number, TwinError};
pub use measure::{DaqSample, WallReading};
pub use pipeline::{
    ConvergenceReport, ConvergenceTotals, RunSummary, StabilityWarning, Twin, TwinState,
};
pub use scene::Scene;
pub use setpoint::{Setpoint, SetpointKind, SetpointQueue};
