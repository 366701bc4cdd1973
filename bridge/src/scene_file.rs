//! Loading a scene: a file (or the default paper scene) plus `--set` overrides; and the
//! engine of a scene, from a checkpoint when one is given.

use std::path::Path;

use twin::engine::{self, CheckpointFile};
use twin::scene::Override;
use twin::{Checkpoint, Engine, Scene};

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

/// A checkpoint (`sheartwin simulate --save-state`): the engine's envelope, or a bare
/// particle state as files written before the envelope hold.
pub fn load_checkpoint(path: &Path) -> Result<Checkpoint, BridgeError> {
    let text = std::fs::read_to_string(path).map_err(|e| BridgeError::io(path, e))?;
    let file: CheckpointFile = serde_json::from_str(&text).map_err(|e| BridgeError::File {
        path: path.to_path_buf(),
        reason: format!("not a sheartwin state: {e}"),
    })?;
    Ok(file.into_checkpoint())
}

/// Writes `engine`'s checkpoint to `path`.
pub fn save_checkpoint(engine: &dyn Engine, path: &Path) -> Result<(), BridgeError> {
    let text = serde_json::to_string(&engine.checkpoint()).expect("checkpoints serialise");
    std::fs::write(path, text).map_err(|e| BridgeError::io(path, e))
}

/// The engine of `scene`: from a checkpoint when given, else from the scene's initial state.
pub fn new_engine(scene: &Scene, state: Option<&Path>) -> Result<Box<dyn Engine>, BridgeError> {
    let checkpoint = state.map(load_checkpoint).transpose()?;
    Ok(engine::build(scene, checkpoint.as_ref())?)
}
