//! The one error type of the twin crate.

use thiserror::Error;

use crate::setpoint::{Refusal, RefusalText, SetpointKind};

#[derive(Debug, Error, Clone, PartialEq)]
pub enum TwinError {
    /// A scene field holds a value outside what the twin accepts.
    #[error("scene field `{field}` = {value}: {allowed}")]
    SceneField {
        field: String,
        value: String,
        allowed: String,
    },
    /// Two scene settings that cannot hold together.
    #[error("scene conflict: {0}")]
    SceneConflict(String),
    /// A scene file that is not valid TOML or has unknown keys.
    #[error("scene file: {0}")]
    SceneParse(String),
    /// A `--set key=value` that names no field or does not parse.
    #[error("override `{text}`: {reason}")]
    Override { text: String, reason: String },
    /// A setpoint that an engine refuses; the run goes on unchanged. `name` is the field
    /// it sets (`speed_m_s`, `load_pa`).
    #[error("{}", RefusalText { kind: *kind, value: *value, refusal })]
    Setpoint {
        name: &'static str,
        kind: SetpointKind,
        value: f64,
        refusal: Refusal,
    },
    /// A checkpoint written by another engine (tier).
    #[error("a checkpoint of the `{found}` engine cannot start the `{engine}` engine")]
    CheckpointTier { found: String, engine: String },
    /// The initial packing could not be built.
    #[error("initial packing: {0}")]
    Packing(String),
    /// A saved state that does not fit the scene.
    #[error("state does not fit the scene: {0}")]
    State(String),
    /// The continuum model has no solution or was posed badly.
    #[error("continuum model: {0}")]
    Continuum(String),
}
