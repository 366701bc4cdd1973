//! The surrogate tier: a reduced model of a scene, calibrated from particle runs, that runs
//! thousands of times faster than real time and publishes DAQ samples that look like the
//! particle twin's.
//!
//! # Model
//!
//! One period is one averaging block (`measure.block_s`, the particle twin's block); a DAQ
//! sample is the mean of its blocks, made as the particle twin makes it
//! ([`MeterGeometry::sample`](crate::measure::MeterGeometry::sample)). Per block, each modelled
//! [`Channel`] is
//!
//! ```text
//! value = response (deterministic: the steady law after a lagged, overshooting transient)
//!       + sd x n,    n an AR(1) series of unit variance: n' = phi n + sqrt(1 - phi^2) xi
//! ```
//!
//! - **Steady laws** ([`Law`]): every channel's mean over its scale is a smooth function of
//!   the similarity variable. Under load control that is the scaled speed
//!   `U / sqrt(P / rho)`: rigid spheres have no time scale of their own, so a dimensionless
//!   channel depends on speed and load through it alone, and shear / P is `mu(I)` with the
//!   inertial number `I = (U / H) D / sqrt(P / rho)` (the scaled speed times `D / H`); a
//!   gravity term `rho g D / P` carries the bed's weight. With a fixed gap the stresses are
//!   over `rho U^2` (Bagnold) as functions of `ln U`.
//! - **Fluctuations**: each channel's spread across blocks and the integrated
//!   autocorrelation time of its block series, as laws of the same variable; `phi` makes an
//!   AR(1) series with that correlation time at the block length. The noise is seeded from
//!   the scene's seed (its own generator stream), so a run is deterministic; channels are
//!   independent of each other.
//! - **Transients** ([`Response`]): the film relaxes toward its steady value with the
//!   calibrated dilation or compaction time constant; every other channel relaxes with its
//!   own lag toward its steady value times `1 + overshoot x (H* - H) / H*`.
//! - **Derived channels**: solid fraction = inventory over the block's film; section forces,
//!   supporting load and torque from the stresses, as the particle twin scales them.
//!
//! # Envelope and scene
//!
//! A setpoint outside the calibrated envelope (speed x load under load control, speed with a
//! fixed gap) is refused like any other out-of-range setpoint, the reason naming the
//! envelope ([`Engine::envelope`](crate::Engine::envelope)); speed 0 is outside every
//! envelope. A scene whose [`Scene::calibration_hash`](crate::Scene::calibration_hash)
//! differs from the calibration's is refused at build.

mod calibration;
mod engine;
pub mod fit;
mod response;

pub use calibration::{
    CalibratedEnvelope, Calibration, Channel, ChannelCalibration, ChannelFit, Control, ErrorBasis,
    Law, Prediction, Provenance, Similarity, StatedError, Transient, CHANNELS,
};
pub use engine::{Surrogate, SurrogateCheckpoint};
pub use fit::{
    fit, CalibrationInput, ChannelStats, FitOptions, FitReport, OperatingPoint, PointResidual,
    SteadyRun, StepResidual, StepRun,
};
pub use response::Response;
