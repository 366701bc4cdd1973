//! The engine interface: the one contract every way of computing the twin's channels keeps.
//!
//! An engine is a model of the cell that advances in periods of its own (the particle twin:
//! one time step; the surrogate and the continuum tier: one averaging block) and yields a
//! [`DaqSample`] whenever a data-acquisition period ends. It assumes no particles. The ROS 2
//! node, `record`, `simulate` and (through the node) `hil` are written against `dyn Engine`
//! and nothing else, so a new tier plugs into all of them by implementing this trait and
//! adding one arm to [`build`].
//!
//! The contract:
//!
//! - **Time.** Sim time is [`Engine::periods`] × [`Engine::period_s`]; it starts at 0, or at
//!   a checkpoint's time. [`Engine::step`] advances one period.
//! - **Setpoints.** [`Engine::apply`] takes a speed or load setpoint from the next period on.
//!   Every engine validates with [`Engine::check`]: the common [`setpoint::check`], then the
//!   engine's own [`Engine::envelope`] when it narrows the range (a surrogate's calibrated
//!   envelope), so values are refused for the same reasons everywhere and a refused setpoint
//!   changes nothing. An engine may still refuse a value its model cannot take
//!   ([`Refusal::Model`]). Stamped setpoints go through a [`SetpointQueue`]: the driver
//!   submits them on arrival and calls [`SetpointQueue::apply_due`] before each step, so each
//!   acts exactly before the first period that starts at or after its stamp.
//! - **Verdicts and cost.** [`Engine::warnings`] says when results are not physics (jammed,
//!   unstable, outside the model's regime); [`Engine::cost`] what the run has cost so far.
//! - **Checkpoints.** [`Engine::checkpoint`] and [`Engine::restore`] carry an engine-specific
//!   [`Payload`] inside a common [`Checkpoint`] envelope; [`Engine::reset`] goes back to the
//!   state the engine started from.
//!
//! # Tiers
//!
//! A [`Tier`] is one engine with its settings: `reference` (the particle twin at the scene's
//! settings), `live` (the particle twin with overrides that hold real time), `surrogate` (a
//! reduced model calibrated from particle runs, [`crate::surrogate`]) and `continuum` (the
//! kinetic-theory model solved quasi-steadily, [`crate::continuum::engine`]). What each
//! channel means in each tier is the docs page "Real-time fidelity tiers".
//!
//! [`setpoint::check`]: crate::setpoint::check
//! [`Refusal::Model`]: crate::setpoint::Refusal::Model

use serde::{Deserialize, Serialize};

use crate::continuum::engine::{ContinuumCheckpoint, ContinuumEngine, ContinuumTier};
use crate::measure::{ChannelSummary, DaqSample};
use crate::pipeline::{RunSummary, StabilityWarning, Twin, TwinState};
use crate::scene::Override;
use crate::setpoint::{self, Envelope, SetpointKind, SetpointQueue};
use crate::surrogate::{Calibration, Surrogate, SurrogateCheckpoint};
use crate::{Scene, TwinError};

/// Which engine this is, for logs and reports.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Identity {
    /// The fidelity tier: `reference`, `live`, `surrogate`, `continuum`.
    pub tier: &'static str,
    /// The kind of state its checkpoints carry (`particles`, `surrogate`, `continuum`): the
    /// reference and live tiers share `particles`, so a bed prepared on one starts the other.
    pub engine: &'static str,
    /// The scene's name.
    pub scene: String,
}

/// Which tier to build, with its settings.
#[derive(Debug, Clone, PartialEq)]
pub enum Tier {
    /// The particle simulation at the scene's own settings.
    Reference,
    /// The particle simulation with these scene overrides (the setting the study found to
    /// hold real time).
    Live(Vec<Override>),
    /// The reduced model of a calibration made from particle runs of this scene.
    Surrogate(Box<Calibration>),
    /// The kinetic-theory model, solved quasi-steadily.
    Continuum(Box<ContinuumTier>),
}

impl Tier {
    /// The tier's name, as [`Identity::tier`] gives it.
    pub fn name(&self) -> &'static str {
        match self {
            Tier::Reference => Twin::REFERENCE,
            Tier::Live(_) => Twin::LIVE,
            Tier::Surrogate(_) => Surrogate::TIER,
            Tier::Continuum(_) => ContinuumEngine::TIER,
        }
    }
}

/// What a run has cost so far (since the engine was built, restored or reset).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Cost {
    /// Sim time advanced.
    pub sim_time_s: f64,
    /// Wall-clock time spent advancing it.
    pub wall_time_s: f64,
    /// Particle-steps computed, for engines with particles.
    pub particle_steps: Option<f64>,
}

impl Cost {
    /// Sim time per wall time (> 1: faster than real time).
    pub fn real_time_factor(&self) -> f64 {
        self.sim_time_s / self.wall_time_s.max(1e-12)
    }

    pub fn particle_steps_per_s(&self) -> Option<f64> {
        self.particle_steps.map(|n| n / self.wall_time_s.max(1e-12))
    }

    /// The cost between `earlier` and `self` (for a reporting window).
    pub fn since(&self, earlier: &Cost) -> Cost {
        Cost {
            sim_time_s: self.sim_time_s - earlier.sim_time_s,
            wall_time_s: self.wall_time_s - earlier.wall_time_s,
            particle_steps: self
                .particle_steps
                .map(|n| n - earlier.particle_steps.unwrap_or(0.0)),
        }
    }

    /// Two stretches of one run together (e.g. either side of a reset).
    pub fn plus(&self, other: &Cost) -> Cost {
        Cost {
            sim_time_s: self.sim_time_s + other.sim_time_s,
            wall_time_s: self.wall_time_s + other.wall_time_s,
            particle_steps: match (self.particle_steps, other.particle_steps) {
                (None, None) => None,
                (a, b) => Some(a.unwrap_or(0.0) + b.unwrap_or(0.0)),
            },
        }
    }
}

/// A checkpoint: the common envelope and the engine's own state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// The engine that wrote it ([`Identity::engine`]); only that engine restores it.
    pub tier: String,
    /// The scene it was taken on (informative: the payload itself is checked against the
    /// scene it is restored on).
    pub scene: String,
    /// Sim time at the checkpoint.
    pub time_s: f64,
    pub payload: Payload,
}

/// The engine-specific part of a checkpoint: one variant per kind of state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Payload {
    /// The particle twin's beads and lid ([`TwinState`]).
    Particles(Box<TwinState>),
    /// The continuum tier's setpoints, solved steady state and lid.
    Continuum(Box<ContinuumCheckpoint>),
    /// The surrogate's setpoints, response state, noise and generator position.
    Surrogate(Box<SurrogateCheckpoint>),
}

/// What a checkpoint file holds: the envelope, or (files written before it existed) a bare
/// particle state.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub enum CheckpointFile {
    Envelope(Checkpoint),
    Particles(Box<TwinState>),
}

impl CheckpointFile {
    pub fn into_checkpoint(self) -> Checkpoint {
        match self {
            CheckpointFile::Envelope(c) => c,
            CheckpointFile::Particles(state) => Checkpoint {
                tier: Twin::ENGINE.to_string(),
                scene: String::new(),
                time_s: f64::NAN,
                payload: Payload::Particles(state),
            },
        }
    }
}

/// The statistics of a whole run, as `simulate --json` writes them: one variant per tier,
/// serialised as the variant itself.
#[derive(Debug, Clone, Serialize)]
#[serde(untagged)]
pub enum Summary {
    Particles(Box<RunSummary>),
    /// The surrogate and continuum tiers: the channels' statistics under the same keys as
    /// [`RunSummary`]'s.
    Model(Box<ModelSummary>),
}

impl Summary {
    /// The warnings of the run, whatever the tier.
    pub fn warnings(&self) -> &[String] {
        match self {
            Summary::Particles(s) => &s.warnings,
            Summary::Model(s) => &s.warnings,
        }
    }
}

/// The statistics of a run of a tier without particles.
#[derive(Debug, Clone, Serialize)]
pub struct ModelSummary {
    pub tier: &'static str,
    /// Averaging blocks (the engine's periods) since the engine was built, restored or reset.
    pub periods: u64,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub real_time_factor: f64,
    pub trough_speed_m_s: f64,
    pub load_setpoint_pa: f64,
    #[serde(flatten)]
    pub channels: ChannelSummary,
    /// Steady-state solves (the continuum tier: one per setpoint change).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub solves: Option<u64>,
    pub warnings: Vec<String>,
}

/// Every way of computing the twin's channels. See the module documentation for the
/// contract.
pub trait Engine: Send {
    /// Tier and scene.
    fn identity(&self) -> Identity;

    /// Settings that say what this engine computes, for logs: key, value (deterministic
    /// for a scene: no thread counts, no host).
    fn metadata(&self) -> Vec<(&'static str, String)>;

    /// The engine's own period, s (the particle twin: its time step).
    fn period_s(&self) -> f64;

    /// Periods completed since sim time 0.
    fn periods(&self) -> u64;

    /// Sim time, s.
    fn time_s(&self) -> f64 {
        self.periods() as f64 * self.period_s()
    }

    /// The range this engine narrows a setpoint to, inside the common one, and what it is
    /// (a surrogate: its calibrated envelope). `None`: the common range.
    fn envelope(&self, _kind: SetpointKind) -> Option<Envelope> {
        None
    }

    /// Whether this engine takes `value`: the common [`setpoint::check`], then
    /// [`Engine::envelope`] ([`setpoint::check_within`]).
    fn check(&self, kind: SetpointKind, value: f64) -> Result<(), TwinError> {
        setpoint::check_within(kind, value, self.envelope(kind).as_ref())
    }

    /// Takes a setpoint from the next period on. Validated by [`Engine::check`]; a refused
    /// setpoint changes nothing. Engines implement [`Engine::apply_checked`], not this.
    fn apply(&mut self, kind: SetpointKind, value: f64) -> Result<(), TwinError> {
        self.check(kind, value)?;
        self.apply_checked(kind, value)
    }

    /// Takes a setpoint that passed [`Engine::check`]; refuses (changing nothing) only a value
    /// the engine's model cannot take (`Refusal::Model`).
    fn apply_checked(&mut self, kind: SetpointKind, value: f64) -> Result<(), TwinError>;

    /// Advances one period; returns the sample of the DAQ period that ended in it, if one did.
    fn step(&mut self) -> Option<DaqSample>;

    /// Advances to sim time `time_s` (to the nearest period), collecting the samples.
    fn advance_to(&mut self, time_s: f64) -> Vec<DaqSample> {
        let target = (time_s / self.period_s()).round() as u64;
        let mut samples = Vec::new();
        while self.periods() < target {
            samples.extend(self.step());
        }
        samples
    }

    /// Runs `body` in the engine's execution context. A driver that steps one period at a
    /// time runs its loop inside, so no step pays for a hand-over between threads (the
    /// particle twin: its worker pool). An engine without one calls `body(self)`.
    fn within(&mut self, body: &mut (dyn FnMut(&mut dyn Engine) + Send));

    /// Stability verdicts so far: empty while the results are physics.
    fn warnings(&self) -> Vec<StabilityWarning>;

    /// The cost so far.
    fn cost(&self) -> Cost;

    /// The contact solver's convergence so far, for engines with one (the particle tiers).
    fn convergence(&self) -> Option<crate::pipeline::ConvergenceTotals> {
        None
    }

    /// Statistics of the run so far.
    fn summary(&self) -> Summary;

    fn checkpoint(&self) -> Checkpoint;

    /// Replaces the state with a checkpoint's (of this tier, fitting the scene); on error
    /// nothing changes. The restored state is what [`Engine::reset`] returns to.
    fn restore(&mut self, checkpoint: &Checkpoint) -> Result<(), TwinError>;

    /// Back to the state the engine started from (built or last restored), setpoints
    /// included.
    fn reset(&mut self) -> Result<(), TwinError>;
}

/// One line naming the engine for logs: scene, tier and settings, e.g. "scene `small` on
/// the reference tier (beads 336, step_s 0.000002, ...)".
pub fn describe(engine: &dyn Engine) -> String {
    let id = engine.identity();
    let settings: Vec<String> = engine
        .metadata()
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    format!(
        "scene `{}` on the {} tier ({})",
        id.scene,
        id.tier,
        settings.join(", ")
    )
}

/// The engine of `tier` for `scene`: from a checkpoint when given, else from the scene's
/// initial state. A new tier adds its arm here.
pub fn build(
    scene: &Scene,
    tier: &Tier,
    checkpoint: Option<&Checkpoint>,
) -> Result<Box<dyn Engine>, TwinError> {
    let particles = |scene: &Scene, name: &'static str| -> Result<Box<dyn Engine>, TwinError> {
        let twin = match checkpoint {
            Some(c) => Twin::from_checkpoint(scene, c)?,
            None => Twin::new(scene)?,
        };
        Ok(Box::new(twin.as_tier(name)))
    };
    let mut engine: Box<dyn Engine> = match tier {
        Tier::Reference => return particles(scene, Twin::REFERENCE),
        Tier::Live(settings) => return particles(&scene.with_overrides(settings)?, Twin::LIVE),
        Tier::Surrogate(calibration) => Box::new(Surrogate::new(scene, calibration)?),
        Tier::Continuum(params) => Box::new(ContinuumEngine::new(scene, params)?),
    };
    if let Some(c) = checkpoint {
        engine.restore(c)?;
    }
    Ok(engine)
}

/// Steps `engine` until sim time `time_s`, applying the queued setpoints before each step
/// ([`SetpointQueue::apply_due`]); returns the samples and the refusals.
pub fn drive_to(
    engine: &mut dyn Engine,
    queue: &mut SetpointQueue,
    time_s: f64,
) -> (Vec<DaqSample>, Vec<TwinError>) {
    let target = (time_s / engine.period_s()).round() as u64;
    let mut samples = Vec::new();
    let mut refusals = Vec::new();
    engine.within(&mut |engine| {
        while engine.periods() < target {
            refusals.extend(queue.apply_due(engine));
            samples.extend(engine.step());
        }
    });
    (samples, refusals)
}
