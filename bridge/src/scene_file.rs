//! Loading a scene: a file (or the default paper scene) plus `--set` overrides; and the
//! engine of a scene, from a checkpoint when one is given. [`SceneArgs`] is the one set of
//! command-line flags for it, flattened into every command that runs an engine.

use std::path::{Path, PathBuf};

use clap::Args;
use twin::engine::CheckpointFile;
use twin::scene::Override;
use twin::{Checkpoint, Engine, Scene, SetpointKind, Twin};

use crate::tiers::{TierArgs, TierChoice, TierName};
use crate::BridgeError;

/// `--scene`, `--set`, `--load-state`, `--tier` and `--calibration`.
#[derive(Args, Debug, Clone, Default)]
pub struct SceneArgs {
    /// Scene file (TOML); the built-in paper scene when omitted.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Override a scene field by its dotted path, e.g. --set drive.speed_m_s=2.8
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Start from a checkpoint (`sheartwin simulate --save-state`) instead of a new bed: sim
    /// time goes on from the checkpoint's (and the node's `reset` returns to it), at the
    /// speed and load it was saved at unless `--set drive.speed_m_s=` or `drive.load_pa=`
    /// names another.
    #[arg(long, value_name = "FILE.json")]
    pub load_state: Option<PathBuf>,
    #[command(flatten)]
    pub tier: TierArgs,
}

impl SceneArgs {
    /// The files it reads, for [`crate::outputs::check`].
    pub fn inputs(&self) -> Vec<(&'static str, &Path)> {
        crate::outputs::given(&[
            ("--scene", self.scene.as_deref()),
            ("--load-state", self.load_state.as_deref()),
            ("--calibration", self.tier.calibration.as_deref()),
        ])
    }

    /// The scene: `--scene` (or the default) with the `--set` overrides.
    pub fn scene(&self) -> Result<Scene, BridgeError> {
        load_scene(self.scene.as_deref(), &self.sets)
    }

    /// The engine of `scene` on `--tier` (`default` when not given), from `--load-state`
    /// when given, and the tier chosen.
    pub fn engine(
        &self,
        scene: &Scene,
        default: TierName,
    ) -> Result<(Box<dyn Engine>, TierChoice), BridgeError> {
        let checkpoint = self
            .load_state
            .as_deref()
            .map(load_checkpoint)
            .transpose()?;
        let (mut engine, choice) = self.tier.engine(scene, default, checkpoint.as_ref())?;
        if checkpoint.is_some() {
            // A checkpoint carries the speed and load it was saved at; a `--set` of either
            // is the operating point asked for, and wins over it.
            for kind in drive_overrides(&self.sets)? {
                let value = match kind {
                    SetpointKind::Speed => scene.drive.speed_m_s,
                    SetpointKind::Load => scene.drive.load_pa,
                };
                engine.apply(kind, value)?;
            }
        }
        Ok((engine, choice))
    }
}

/// The setpoints that `sets` name (`drive.speed_m_s`, `drive.load_pa`), in order.
fn drive_overrides(sets: &[String]) -> Result<Vec<SetpointKind>, BridgeError> {
    let mut kinds = Vec::new();
    for o in parse_overrides(sets)? {
        let named = SetpointKind::ALL
            .into_iter()
            .find(|k| o.path.len() == 2 && o.path[0] == "drive" && o.path[1] == k.field());
        if let Some(kind) = named.filter(|k| !kinds.contains(k)) {
            kinds.push(kind);
        }
    }
    Ok(kinds)
}

/// A sim-time argument (`--sim-time`, `--duration`): finite, positive and at most
/// [`twin::scene::MAX_SIM_TIME_S`], so no step count made from it saturates.
pub fn check_sim_time(flag: &str, value_s: f64) -> Result<(), BridgeError> {
    let max = twin::scene::MAX_SIM_TIME_S;
    if value_s.is_finite() && value_s > 0.0 && value_s <= max {
        Ok(())
    } else {
        Err(BridgeError::Usage(format!(
            "{flag} {}: must be a number of seconds in (0, {}]",
            twin::number(value_s),
            twin::number(max)
        )))
    }
}

/// The engine periods (of `period_s`) a checked sim-time argument runs, rounded as the
/// drivers round; refused when that is none, for a run that does nothing is no run.
pub fn periods_in(flag: &str, value_s: f64, period_s: f64) -> Result<u64, BridgeError> {
    let periods = (value_s / period_s).round() as u64;
    if periods == 0 {
        return Err(BridgeError::Usage(format!(
            "{flag} {}: shorter than half the engine's period ({} s), so nothing would run",
            twin::number(value_s),
            twin::number(period_s)
        )));
    }
    Ok(periods)
}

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

/// A particle twin of `scene` from `checkpoint`'s beads and lid, at the scene's own speed and
/// load rather than the ones the checkpoint was saved at: a prepared bed moved to another
/// operating point.
pub fn twin_at_scene_setpoints(
    scene: &Scene,
    checkpoint: &Checkpoint,
) -> Result<Twin, BridgeError> {
    let mut twin = Twin::from_checkpoint(scene, checkpoint)?;
    twin.set_speed(scene.drive.speed_m_s)?;
    twin.set_load(scene.drive.load_pa)?;
    Ok(twin)
}

/// Writes `engine`'s checkpoint to `path`.
pub fn save_checkpoint(engine: &dyn Engine, path: &Path) -> Result<(), BridgeError> {
    let text = serde_json::to_string(&engine.checkpoint()).expect("checkpoints serialise");
    std::fs::write(path, text).map_err(|e| BridgeError::io(path, e))
}
