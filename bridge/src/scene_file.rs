//! Loading a scene: a file (or the default paper scene) plus `--set` overrides.

use std::path::Path;

use twin::scene::Override;
use twin::{Scene, Twin, TwinState};

use crate::BridgeError;

/// Reads `path` (or the built-in default when `None`) and applies the overrides.
pub fn load_scene(path: Option<&Path>, sets: &[String]) -> Result<Scene, BridgeError> {
    let base = match path {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| BridgeError::io(p, e))?;
            Scene::from_toml(&text).map_err(|e| BridgeError::File {
                path: p.to_path_buf(),
                reason: e.to_string(),
            })?
        }
        None => Scene::default(),
    };
    let overrides = parse_overrides(sets)?;
    Ok(base.with_overrides(&overrides)?)
}

pub fn parse_overrides(sets: &[String]) -> Result<Vec<Override>, BridgeError> {
    sets.iter()
        .map(|s| s.parse::<Override>().map_err(BridgeError::from))
        .collect()
}

/// A checkpoint (`sheartwin simulate --save-state`).
pub fn load_state(path: &Path) -> Result<TwinState, BridgeError> {
    let text = std::fs::read_to_string(path).map_err(|e| BridgeError::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| BridgeError::File {
        path: path.to_path_buf(),
        reason: format!("not a sheartwin state: {e}"),
    })
}

/// The twin of `scene`: from a checkpoint when given, else a newly packed bed.
pub fn new_twin(scene: &Scene, state: Option<&Path>) -> Result<Twin, BridgeError> {
    match state {
        Some(path) => Ok(Twin::from_state(scene, &load_state(path)?)?),
        None => Ok(Twin::new(scene)?),
    }
}
