//! The particle twin as an [`Engine`]: one period is one time step. It is the `reference` tier
//! at the scene's own settings and the `live` tier under the live overrides.

use std::sync::Arc;

use crate::engine::{Checkpoint, Cost, Engine, Identity, Payload, Summary};
use crate::measure::DaqSample;
use crate::setpoint::SetpointKind;
use crate::{Scene, StabilityWarning, TwinError};

use super::{Twin, TwinState};

impl Twin {
    /// The engine name of the particle twin, which its checkpoints carry.
    pub const ENGINE: &'static str = "particles";
    /// The tier at the scene's own settings.
    pub const REFERENCE: &'static str = "reference";
    /// The tier under the live overrides.
    pub const LIVE: &'static str = "live";

    /// Restores a checkpoint of this engine (see [`Twin::from_state`]).
    pub fn from_checkpoint(scene: &Scene, checkpoint: &Checkpoint) -> Result<Twin, TwinError> {
        match &checkpoint.payload {
            Payload::Particles(state) if checkpoint.tier == Twin::ENGINE => {
                Twin::from_state(scene, state)
            }
            _ => Err(TwinError::CheckpointTier {
                found: checkpoint.tier.clone(),
                engine: Twin::ENGINE.to_string(),
            }),
        }
    }

    /// The same twin, reporting itself as `tier` ([`Twin::REFERENCE`] or [`Twin::LIVE`]).
    pub fn as_tier(mut self, tier: &'static str) -> Twin {
        self.tier = tier;
        self
    }

    /// Replaces this twin by one restored from `state`, on the same worker pool and tier.
    fn replace_with(&mut self, state: &TwinState) -> Result<(), TwinError> {
        let mut restored = Twin::from_state(&self.scene, state)?;
        restored.pool = Arc::clone(&self.pool);
        restored.tier = self.tier;
        *self = restored;
        Ok(())
    }
}

impl Engine for Twin {
    fn identity(&self) -> Identity {
        Identity {
            tier: self.tier,
            engine: Twin::ENGINE,
            scene: self.scene.name.clone(),
        }
    }

    fn metadata(&self) -> Vec<(&'static str, String)> {
        vec![
            ("beads", self.particle_count().to_string()),
            ("step_s", self.step_s().to_string()),
            ("body_forces", self.body_forces().join(" ")),
        ]
    }

    fn period_s(&self) -> f64 {
        self.step_s()
    }

    fn periods(&self) -> u64 {
        self.step_count()
    }

    fn apply_checked(&mut self, kind: SetpointKind, value: f64) -> Result<(), TwinError> {
        match kind {
            SetpointKind::Speed => self.set_speed(value),
            SetpointKind::Load => self.set_load(value),
        }
    }

    fn step(&mut self) -> Option<DaqSample> {
        Twin::step(self)
    }

    fn advance_to(&mut self, time_s: f64) -> Vec<DaqSample> {
        let target = (time_s / self.step_s()).round() as u64;
        self.advance(target.saturating_sub(self.step_count()))
    }

    fn within(&mut self, body: &mut (dyn FnMut(&mut dyn Engine) + Send)) {
        let pool = self.thread_pool();
        pool.install(|| body(self));
    }

    fn convergence(&self) -> Option<super::ConvergenceTotals> {
        Some(Twin::convergence(self))
    }

    fn warnings(&self) -> Vec<StabilityWarning> {
        Twin::warnings(self)
    }

    fn cost(&self) -> Cost {
        let steps = self.times.steps as f64;
        Cost {
            sim_time_s: steps * self.step_s(),
            wall_time_s: self.wall_time_s,
            particle_steps: Some(steps * self.particle_count() as f64),
        }
    }

    fn summary(&self) -> Summary {
        Summary::Particles(Box::new(Twin::summary(self)))
    }

    fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            tier: Twin::ENGINE.to_string(),
            scene: self.scene.name.clone(),
            time_s: self.time_s(),
            payload: Payload::Particles(Box::new(self.state())),
        }
    }

    fn restore(&mut self, checkpoint: &Checkpoint) -> Result<(), TwinError> {
        let restored = Twin::from_checkpoint(&self.scene, checkpoint)?;
        let (pool, tier) = (Arc::clone(&self.pool), self.tier);
        *self = restored;
        self.pool = pool;
        self.tier = tier;
        Ok(())
    }

    fn reset(&mut self) -> Result<(), TwinError> {
        let origin = self
            .origin
            .clone()
            .expect("a twin keeps the state it was built with");
        self.replace_with(&origin)
    }
}
