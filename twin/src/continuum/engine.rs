//! The continuum tier: the kinetic-theory model as an [`Engine`], solved quasi-steadily.
//!
//! One period is one averaging block of the scene (`measure.block_s`); a DAQ sample is the
//! mean of its blocks, as in the particle twin. The model is solved only when a setpoint
//! changes (a warm-started Newton solve from the previous state, tens of microseconds), never
//! per period. Between solves:
//!
//! - **Film thickness.** Under load control the lid relaxes toward the solved film thickness
//!   (posing (c): load and inventory) as a first-order lag with
//!   [`ContinuumTier::lid_relaxation_s`]. With a fixed gap it is the gap.
//! - **Stresses.** The solved state's from the period the setpoint takes effect: the same on
//!   floor and lid (the model's momentum balance). Under load control the normal stress is
//!   the load; with a fixed gap the model's load at that gap and inventory (posing (b)).
//! - **Side walls** (when the scene has them): the normal stress is the model's pressure,
//!   which is isotropic; the shear is 0. A profile that does not vary across the channel is
//!   exactly the flow between frictionless side walls, so these are the side walls the 1-D
//!   model describes (the particle twin's side walls drag the bed; the model has no such
//!   effect).
//! - **Solid fraction** is the inventory over the current film; **granular temperature** the
//!   bed mean (weighted by solid fraction, i.e. per bead) of the solved profile.
//! - **At speed 0** the bed rests: no shear, temperature 0, under load control the load
//!   carried and the film at [`ContinuumTier::rest_solid_fraction`]; with a fixed gap no
//!   stress at all (the model has no gravity).
//! - **Lid lift-off.** A solved film beyond `effects.floating_lid.max_gap_m` leaves the lid at
//!   that height, the model solved at that gap (the bed then pushes on the lid harder than the
//!   load: the stop holds it down), and a [`StabilityWarning::LidLiftOff`].
//!
//! Below the collisional regime (the model's `collisional = false`, at rest included) the
//! engine warns [`StabilityWarning::OutsideKineticTheory`] for as long as it stays there. A
//! setpoint at which the model has no steady state is refused and changes nothing.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::{ContinuumModel, ContinuumParams, ContinuumState, Posing, WarmStart};
use crate::blocks::{self, BlockEngine, Blocks, Run};
use crate::engine::{Checkpoint, Cost, Engine, Identity, Payload, Summary};
use crate::measure::{BlockReading, DaqSample};
use crate::relax::Lag;
use crate::scene::{Boundary, Effect, Scene, MAX_SIM_TIME_S};
use crate::setpoint::{refused, Refusal, SetpointKind};
use crate::{StabilityWarning, TwinError};

/// The continuum tier's settings: the model and how the engine runs it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContinuumTier {
    pub model: ContinuumParams,
    /// Time constant of the lid's first-order approach to the solved film thickness, s.
    /// 25 ms: the particle twin's film settles into 10 % of a speed or load step in 50-60 ms
    /// in most holds of the HIL traces on the paper scene (`docs/hil_trace*_paper*.json`), and
    /// a first-order lag settles there in `ln 10 x tau = 2.3 tau`.
    pub lid_relaxation_s: f64,
    /// Mean solid fraction of the resting bed at speed 0 under load control; unset: the
    /// model's `max_solid_fraction`, the limit it approaches as the speed goes to 0, so the
    /// lid does not jump when the trough stops.
    pub rest_solid_fraction: Option<f64>,
}

impl Default for ContinuumTier {
    fn default() -> Self {
        ContinuumTier {
            model: ContinuumParams::default(),
            lid_relaxation_s: 0.025,
            rest_solid_fraction: None,
        }
    }
}

impl ContinuumTier {
    /// The model of `scene`'s beads: its diameter, density, bead and wall restitution and
    /// bead friction (0 without `effects.bead_friction`); the rest default.
    pub fn for_scene(scene: &Scene) -> ContinuumTier {
        let mut tier = ContinuumTier::default();
        let m = &mut tier.model;
        m.bead_diameter_m = scene.beads.diameter_m;
        m.bead_density_kg_m3 = scene.beads.density_kg_m3;
        m.restitution_bead = scene.contact.restitution_bead;
        m.bottom_wall.restitution = scene.contact.restitution_wall;
        m.top_wall.restitution = scene.contact.restitution_wall;
        m.bead_friction = scene
            .effects
            .bead_friction
            .as_ref()
            .map_or(0.0, |f| f.coefficient);
        tier
    }

    fn rest_solid_fraction(&self) -> f64 {
        self.rest_solid_fraction
            .unwrap_or(self.model.max_solid_fraction)
    }

    fn validate(&self) -> Result<(), TwinError> {
        let bad = |field: &str, value: f64, allowed: String| {
            Err(TwinError::Continuum(format!(
                "{field} = {}: {allowed}",
                crate::number(value)
            )))
        };
        let tau = self.lid_relaxation_s;
        if !(tau.is_finite() && (0.0..=1e3).contains(&tau)) {
            return bad(
                "lid_relaxation_s",
                tau,
                "allowed range is [0, 1000] s".into(),
            );
        }
        let rest = self.rest_solid_fraction();
        let vmax = self.model.max_solid_fraction;
        if !(rest.is_finite() && rest > 0.0 && rest <= vmax) {
            return bad(
                "rest_solid_fraction",
                rest,
                format!("allowed range is (0, model.max_solid_fraction = {vmax}]"),
            );
        }
        Ok(())
    }
}

/// How the lid is held.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Control {
    /// Under the load setpoint; the inventory as a mean solid fraction over the nominal gap.
    Load {
        solid_fraction: f64,
        nominal_gap_m: f64,
        max_gap_m: f64,
    },
    /// At a fixed gap holding this mean solid fraction.
    Gap { gap_m: f64, solid_fraction: f64 },
}

/// What the model says at the current setpoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Steady {
    /// Where the lid goes (the gap, with a fixed gap).
    pub film_thickness_m: f64,
    /// Normal stress on floor and lid.
    pub normal_pa: f64,
    /// Shear stress on floor and lid.
    pub shear_pa: f64,
    /// Normal stress on the side walls (the model's isotropic pressure; their shear is 0).
    pub side_normal_pa: f64,
    /// Bed mean, per bead.
    pub temperature_m2_s2: f64,
    /// `U / H` of the solved state.
    pub nominal_shear_rate_1_s: f64,
    pub collisional: bool,
    /// The solved film was beyond the lid's travel.
    pub lifted_off: bool,
    /// The last moving state's solver variables (kept through a rest).
    warm: Option<WarmStart>,
}

/// The continuum tier's checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContinuumCheckpoint {
    /// The settings it ran with; only an engine with the same restores it.
    pub settings: ContinuumTier,
    pub speed_m_s: f64,
    pub load_pa: f64,
    /// The lid's height now.
    pub film_thickness_m: f64,
    pub steady: Steady,
    pub periods: u64,
    pub period_s: f64,
    /// The blocks of the DAQ period under way.
    pub sample_blocks: Vec<BlockReading>,
}

/// The continuum model of the cell, run as the `continuum` tier.
pub struct ContinuumEngine {
    scene: Scene,
    tier: ContinuumTier,
    model: ContinuumModel,
    blocks: Blocks,
    control: Control,
    /// The lid's approach to the solved film, over one block.
    lid: Lag,
    state: ContinuumCheckpoint,
    /// The state built or restored: what a reset returns to.
    origin: ContinuumCheckpoint,
    solves: u64,
    outside_s: f64,
}

impl ContinuumEngine {
    pub const TIER: &'static str = "continuum";

    /// The engine at the scene's setpoints, the lid at the solved film (a steady start).
    pub fn new(scene: &Scene, tier: &ContinuumTier) -> Result<ContinuumEngine, TwinError> {
        scene.validate()?;
        tier.validate()?;
        if scene.cell.boundary != Boundary::Walls {
            return Err(TwinError::SceneConflict(
                "the continuum tier models flow between a floor and a lid: cell.boundary = \"periodic\" has neither".into(),
            ));
        }
        let model = ContinuumModel::new(tier.model.clone())?;
        let block_s = scene.measure.block_s;
        let blocks = Blocks::new(scene, block_s);
        let nominal_gap_m = scene.cell.gap_m;
        let solid_fraction = blocks.geometry.solid_fraction(nominal_gap_m);
        let control = match &scene.effects.floating_lid {
            Effect::On(lid) => Control::Load {
                solid_fraction,
                nominal_gap_m,
                max_gap_m: lid.max_gap_m,
            },
            Effect::Off => Control::Gap {
                gap_m: nominal_gap_m,
                solid_fraction,
            },
        };
        let start = ContinuumCheckpoint {
            settings: tier.clone(),
            speed_m_s: scene.drive.speed_m_s,
            load_pa: scene.drive.load_pa,
            film_thickness_m: nominal_gap_m,
            steady: Steady::rest(0.0, 0.0),
            periods: 0,
            period_s: block_s,
            sample_blocks: Vec::new(),
        };
        let mut engine = ContinuumEngine {
            scene: scene.clone(),
            tier: tier.clone(),
            model,
            blocks,
            control,
            lid: Lag::new(block_s, tier.lid_relaxation_s),
            state: start.clone(),
            origin: start,
            solves: 0,
            outside_s: 0.0,
        };
        let steady = engine.solve(scene.drive.speed_m_s, scene.drive.load_pa, None)?;
        engine.state.film_thickness_m = steady.film_thickness_m;
        engine.state.steady = steady;
        let start = engine.state.clone();
        engine.start_from(start);
        Ok(engine)
    }

    /// The model's steady state at `speed_m_s` and `load_pa`, warm-started from `previous`.
    fn solve(
        &mut self,
        speed_m_s: f64,
        load_pa: f64,
        previous: Option<&WarmStart>,
    ) -> Result<Steady, TwinError> {
        if speed_m_s == 0.0 {
            return Ok(self.rest(load_pa, previous));
        }
        let started = Instant::now();
        let solve = |posing: Posing, start: Option<&WarmStart>| match start {
            Some(w) => self.model.solve_from_start(speed_m_s, posing, w),
            None => self.model.solve(speed_m_s, posing),
        };
        let (state, lifted_off) = match self.control {
            Control::Load {
                solid_fraction,
                nominal_gap_m,
                max_gap_m,
            } => {
                let free = solve(
                    Posing::LoadInventory {
                        load_pa,
                        solid_fraction,
                        nominal_gap_m,
                    },
                    previous,
                )?;
                if free.film_thickness_m > max_gap_m {
                    let at_stop = Posing::GapSolidFraction {
                        gap_m: max_gap_m,
                        solid_fraction: solid_fraction * nominal_gap_m / max_gap_m,
                    };
                    let mut held = solve(at_stop, Some(&free.warm_start()))?;
                    held.film_thickness_m = max_gap_m; // not its round trip through ln(H / D)
                    (held, true)
                } else {
                    (free, false)
                }
            }
            Control::Gap {
                gap_m,
                solid_fraction,
            } => (
                solve(
                    Posing::GapSolidFraction {
                        gap_m,
                        solid_fraction,
                    },
                    previous,
                )?,
                false,
            ),
        };
        self.solves += 1;
        self.blocks.add_wall_time(started.elapsed().as_secs_f64());
        Ok(self.steady_of(&state, lifted_off))
    }

    fn rest(&self, load_pa: f64, previous: Option<&WarmStart>) -> Steady {
        let mut rest = match self.control {
            Control::Load {
                solid_fraction,
                nominal_gap_m,
                ..
            } => {
                let film = solid_fraction * nominal_gap_m / self.tier.rest_solid_fraction();
                let mut s = Steady::rest(film, load_pa);
                s.side_normal_pa = load_pa;
                s
            }
            Control::Gap { gap_m, .. } => Steady::rest(gap_m, 0.0),
        };
        rest.warm = previous.cloned();
        rest
    }

    /// The channels of a solved state.
    fn steady_of(&self, state: &ContinuumState, lifted_off: bool) -> Steady {
        let p = &state.profiles;
        let n = p.y_m.len();
        // Trapezoid weights on the uniform grid.
        let weight = |i: usize| if i == 0 || i == n - 1 { 0.5 } else { 1.0 };
        let solid: f64 = (0..n).map(|i| weight(i) * p.solid_fraction[i]).sum();
        let temperature = (0..n)
            .map(|i| weight(i) * p.solid_fraction[i] * p.granular_temperature_m2_s2[i])
            .sum::<f64>()
            / solid;
        Steady {
            film_thickness_m: state.film_thickness_m,
            normal_pa: state.normal_stress_pa,
            shear_pa: state.shear_stress_pa,
            side_normal_pa: state.normal_stress_pa,
            temperature_m2_s2: temperature,
            nominal_shear_rate_1_s: state.nominal_shear_rate_1_s,
            collisional: state.collisional,
            lifted_off,
            warm: Some(state.warm_start()),
        }
    }

    /// Makes `state` the current and the origin state; statistics and cost start again.
    fn start_from(&mut self, state: ContinuumCheckpoint) {
        self.blocks.restart(state.periods);
        self.solves = 0;
        self.outside_s = 0.0;
        self.origin = state.clone();
        self.state = state;
    }

    fn block(&self, film_thickness_m: f64) -> BlockReading {
        let s = &self.state.steady;
        let side = if self.blocks.geometry.side_walls {
            [s.side_normal_pa, 0.0]
        } else {
            [0.0; 2]
        };
        BlockReading {
            stress_pa: [
                [s.normal_pa, s.shear_pa],
                [s.normal_pa, s.shear_pa],
                side,
                side,
            ],
            film_thickness_m,
            speed_m_s: self.state.speed_m_s,
            load_pa: self.state.load_pa,
            solid_fraction: self.blocks.geometry.solid_fraction(film_thickness_m),
            temperature_m2_s2: s.temperature_m2_s2,
        }
    }
}

impl BlockEngine for ContinuumEngine {
    fn advance_block(&mut self) -> Option<DaqSample> {
        let (film_end, film_mean) = match self.control {
            Control::Load { .. } => self.lid.step(
                self.state.film_thickness_m,
                self.state.steady.film_thickness_m,
            ),
            Control::Gap { gap_m, .. } => (gap_m, gap_m),
        };
        let block = self.block(film_mean);
        self.state.film_thickness_m = film_end;
        self.state.periods += 1;
        if !self.state.steady.collisional {
            self.outside_s += self.blocks.block_s;
        }
        self.blocks
            .close(self.state.periods, block, &mut self.state.sample_blocks)
    }

    fn blocks_mut(&mut self) -> &mut Blocks {
        &mut self.blocks
    }
}

impl Steady {
    /// A bed at rest in a film of `film_thickness_m` carrying `normal_pa` on floor and lid.
    fn rest(film_thickness_m: f64, normal_pa: f64) -> Steady {
        Steady {
            film_thickness_m,
            normal_pa,
            shear_pa: 0.0,
            side_normal_pa: 0.0,
            temperature_m2_s2: 0.0,
            nominal_shear_rate_1_s: 0.0,
            collisional: false,
            lifted_off: false,
            warm: None,
        }
    }
}

impl Engine for ContinuumEngine {
    fn identity(&self) -> Identity {
        Identity {
            tier: Self::TIER,
            engine: Self::TIER,
            scene: self.scene.name.clone(),
        }
    }

    fn metadata(&self) -> Vec<(&'static str, String)> {
        let m = &self.tier.model;
        vec![
            ("period_s", self.blocks.block_s.to_string()),
            ("lid_relaxation_s", self.tier.lid_relaxation_s.to_string()),
            (
                "rest_solid_fraction",
                self.tier.rest_solid_fraction().to_string(),
            ),
            ("restitution_bead", m.restitution_bead.to_string()),
            ("bead_friction", m.bead_friction.to_string()),
            (
                "radial_distribution",
                format!("{:?}", m.radial_distribution),
            ),
            ("grid_points", m.grid_points.to_string()),
        ]
    }

    fn period_s(&self) -> f64 {
        self.blocks.block_s
    }

    fn periods(&self) -> u64 {
        self.state.periods
    }

    fn apply_checked(&mut self, kind: SetpointKind, value: f64) -> Result<(), TwinError> {
        let (speed, load) = match kind {
            SetpointKind::Speed => (value, self.state.load_pa),
            SetpointKind::Load => (self.state.speed_m_s, value),
        };
        let changes_state = match (kind, self.control) {
            (SetpointKind::Speed, _) => speed != self.state.speed_m_s,
            // A fixed gap ignores the load setpoint (it is reported, as by the particle twin).
            (SetpointKind::Load, Control::Gap { .. }) => false,
            (SetpointKind::Load, Control::Load { .. }) => load != self.state.load_pa,
        };
        if changes_state {
            let warm = self.state.steady.warm.clone();
            let steady = self.solve(speed, load, warm.as_ref()).map_err(|e| {
                refused(
                    kind,
                    value,
                    Refusal::Model {
                        reason: format!(
                            "the continuum model has no steady state at {} m/s and {} Pa ({e})",
                            crate::number(speed),
                            crate::number(load)
                        ),
                    },
                )
            })?;
            self.state.steady = steady;
        }
        self.state.speed_m_s = speed;
        self.state.load_pa = load;
        Ok(())
    }

    fn step(&mut self) -> Option<DaqSample> {
        blocks::step(self)
    }

    fn advance_to(&mut self, time_s: f64) -> Vec<DaqSample> {
        blocks::advance_to(self, time_s)
    }

    fn within(&mut self, body: &mut (dyn FnMut(&mut dyn Engine) + Send)) {
        body(self)
    }

    fn warnings(&self) -> Vec<StabilityWarning> {
        let s = &self.state.steady;
        let mut warnings = Vec::new();
        if !s.collisional {
            warnings.push(StabilityWarning::OutsideKineticTheory {
                nominal_shear_rate_1_s: s.nominal_shear_rate_1_s,
                collisional_shear_rate_1_s: self.tier.model.collisional_shear_rate_1_s,
            });
        }
        if s.lifted_off {
            warnings.push(StabilityWarning::LidLiftOff {
                height_m: s.film_thickness_m,
            });
        }
        warnings
    }

    fn cost(&self) -> Cost {
        self.blocks.cost(self.state.periods)
    }

    fn summary(&self) -> Summary {
        let mut warnings: Vec<String> = self.warnings().iter().map(ToString::to_string).collect();
        if self.outside_s > 0.0 {
            warnings.push(format!(
                "outside kinetic theory for {} s of the {} s run (below the collisional regime)",
                crate::number(self.outside_s),
                crate::number(self.cost().sim_time_s)
            ));
        }
        let run = Run {
            tier: Self::TIER,
            periods: self.state.periods,
            speed_m_s: self.state.speed_m_s,
            load_pa: self.state.load_pa,
            solves: Some(self.solves),
        };
        self.blocks.summary(&self.scene, run, warnings)
    }

    fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            tier: Self::TIER.to_string(),
            scene: self.scene.name.clone(),
            time_s: self.time_s(),
            payload: Payload::Continuum(Box::new(self.state.clone())),
        }
    }

    fn restore(&mut self, checkpoint: &Checkpoint) -> Result<(), TwinError> {
        let state = match &checkpoint.payload {
            Payload::Continuum(state) if checkpoint.tier == Self::TIER => state,
            _ => {
                return Err(TwinError::CheckpointTier {
                    found: checkpoint.tier.clone(),
                    engine: Self::TIER.to_string(),
                })
            }
        };
        if state.settings != self.tier {
            return Err(TwinError::State(
                "the continuum checkpoint was made with other tier settings (model parameters, lid relaxation or rest solid fraction)".into(),
            ));
        }
        self.check(SetpointKind::Speed, state.speed_m_s)?;
        self.check(SetpointKind::Load, state.load_pa)?;
        let time_s = state.periods as f64 * state.period_s;
        let finite = [
            state.film_thickness_m,
            state.steady.film_thickness_m,
            state.steady.normal_pa,
            state.steady.shear_pa,
            state.steady.temperature_m2_s2,
        ]
        .iter()
        .all(|x| x.is_finite());
        if !finite || state.film_thickness_m <= 0.0 || !(0.0..=MAX_SIM_TIME_S).contains(&time_s) {
            return Err(TwinError::State(
                "the continuum checkpoint holds a non-finite or non-positive film, stress or temperature, or a sim time outside [0, 1e8] s".into(),
            ));
        }
        let mut state = (**state).clone();
        let block_s = self.blocks.block_s;
        if state.period_s != block_s {
            // Another averaging block: resume at the nearest whole block, with a new sample.
            state.periods = (time_s / block_s).round() as u64;
            state.period_s = block_s;
            state.sample_blocks.clear();
        }
        self.blocks.check_sample(&state.sample_blocks)?;
        self.start_from(state);
        Ok(())
    }

    fn reset(&mut self) -> Result<(), TwinError> {
        let origin = self.origin.clone();
        self.start_from(origin);
        Ok(())
    }
}
