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
    /// A surrogate calibration that does not fit the scene, is not whole, or cannot be
    /// fitted from its runs.
    #[error("surrogate: {0}")]
    Calibration(String),
}

/// A number as people read it in a message: plain for everyday magnitudes, in exponent
/// form for very large or very small ones (never 300 digits).
pub fn number(x: f64) -> String {
    let magnitude = x.abs();
    if x == 0.0 || !x.is_finite() || (1e-4..1e6).contains(&magnitude) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

#[cfg(test)]
mod tests {
    use super::number;

    #[test]
    fn numbers_read_plainly_or_in_exponent_form() {
        assert_eq!(number(2.5), "2.5");
        assert_eq!(number(5000.0), "5000");
        assert_eq!(number(1e300), "1e300");
        assert_eq!(number(-3.5e-300), "-3.5e-300");
        assert_eq!(number(f64::NAN), "NaN");
        assert_eq!(number(0.0), "0");
    }
}
