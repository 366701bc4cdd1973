//! The twin: one `step()` that runs named stages in order, each timed.
//!
//! Stages of a step:
//! 1. `forces`: one stage per body force the scene names (gravity, centripetal);
//! 2. `lid`: the lid's own dynamics before the contact solve (load, servo);
//! 3. `neighbours`: rebuild the Verlet list (and re-sort beads) when a pair outside it could
//!    touch within this step (motion relative to the bed's common drift; see
//!    [`crate::geometry::NeighbourList::needs_rebuild`]);
//! 4. `detect`: contacts of this step and their restitution / speculative targets;
//! 5. `solve`: Gauss-Seidel sweeps over the contacts (with the inertial lid as a body);
//! 6. `record`: wall impulses, work and dissipation of the solved contacts;
//! 7. `drift`: positions advance with the new velocities;
//! 8. `project`: overlaps left by the solve are removed by moving positions only;
//! 9. `measure`: blocks, samples, profiles, stability checks.

mod checks;
mod convergence;
mod engine;
mod ledger;
mod state;
mod summary;
mod timing;

pub use checks::StabilityWarning;
pub use convergence::{
    ConditionReport, ConditionTotals, ConvergenceReport, ConvergenceTotals, RESIDUAL_EVERY,
};
pub use ledger::Ledger;
pub use state::TwinState;
pub(crate) use summary::unmeasured;
pub use summary::{RunSummary, WallSummary};
pub use timing::StageTimes;

use std::sync::Arc;
use std::time::Instant;

use glam::DVec3;

use crate::dynamics::forces::{self, BodyForce, Centripetal, Gravity};
use crate::dynamics::solver::{ContactSolver, SolverSettings, StepRecord};
use crate::dynamics::{packing, Beads, Lid, LidDynamics, Material};
use crate::geometry::{CellGeometry, DetectInput, NeighbourList, WallMotion};
use crate::measure::{DaqSample, Meter, MeterGeometry, MeterInput};
use crate::scene::{Boundary, Effect, LidMode, Scene};
use crate::setpoint::{self, SetpointKind};
use crate::TwinError;

/// One running simulation of the cell.
pub struct Twin {
    scene: Scene,
    geometry: CellGeometry,
    material: Material,
    settings: SolverSettings,
    beads: Beads,
    lid: Option<Lid>,
    forces: Vec<Box<dyn BodyForce>>,
    neighbours: NeighbourList,
    solver: ContactSolver,
    motion: WallMotion,
    meter: Meter,
    ledger: Ledger,
    times: StageTimes,
    checks: checks::Checks,
    convergence: ConvergenceTotals,
    steps: u64,
    speed_m_s: f64,
    /// The flow's speed scale at this speed ([`Scene::speed_scale_m_s`]).
    speed_scale_m_s: f64,
    load_pa: f64,
    wall_time_s: f64,
    pool: Arc<rayon::ThreadPool>,
    /// The state it was built or restored with: what a reset returns to.
    origin: Option<Arc<TwinState>>,
    /// The tier it reports itself as (`reference`, or `live`; see [`Twin::as_tier`]).
    tier: &'static str,
}

impl Twin {
    /// Builds the initial bed of the scene (growing radii; see `dynamics::packing`).
    /// Under load control the bed is packed loose in a taller gap and the lid settles it
    /// during the run. A fixed gap is packed directly when growing radii reach its
    /// inventory; a denser one is packed loose and closed by the lid at
    /// `init.compression_speed_m_s` before the run starts, as a lab (or a DEM code)
    /// would fill the cell.
    pub fn new(scene: &Scene) -> Result<Twin, TwinError> {
        let mut twin = Self::pack(scene)?;
        twin.origin = Some(Arc::new(twin.state()));
        Ok(twin)
    }

    fn pack(scene: &Scene) -> Result<Twin, TwinError> {
        scene.validate()?;
        let geometry = CellGeometry::from_scene(scene);
        let count = scene.bead_count();
        let loose_height = {
            let volume = count as f64 * scene.bead_volume_m3();
            (volume / (geometry.wall_area_m2() * scene.init.packing_fraction)).max(scene.cell.gap_m)
        };
        let walls = scene.cell.boundary == Boundary::Walls;
        let floating = scene.effects.floating_lid.is_on();
        let pack = |height: f64| {
            packing::pack(&geometry, count, scene.beads.diameter_m, height, scene.seed)
        };
        let (positions, height) = if floating {
            (pack(loose_height)?, loose_height)
        } else {
            match pack(scene.cell.gap_m) {
                Ok(p) => (p, scene.cell.gap_m),
                Err(e) if !walls || loose_height <= scene.cell.gap_m => return Err(e),
                Err(_) => (pack(loose_height)?, loose_height),
            }
        };
        let beads = Beads {
            position_m: positions,
            velocity_m_s: packing::velocities(count, scene.init.speed_sd_m_s, scene.seed),
            spin_rad_s: vec![DVec3::ZERO; count],
            id: (0..count as u32).collect(),
        };
        let mut lid = Self::initial_lid(scene, height);
        if height > scene.cell.gap_m && !floating {
            // Close the gap with the drive at rest, then start the run from there.
            let mut closing = lid.expect("walls have a lid");
            closing.dynamics = LidDynamics::Closing {
                target_height_m: scene.cell.gap_m,
                speed_m_s: scene.init.compression_speed_m_s,
            };
            let mut filling = Self::assemble(scene, geometry, beads, Some(closing), 0);
            filling.set_speed(0.0)?;
            let steps = 2.0 * (height - scene.cell.gap_m)
                / (scene.init.compression_speed_m_s * scene.time.step_s);
            filling.advance(steps.ceil() as u64 + 1);
            let mut closed = filling.lid.expect("the lid stays");
            closed.height_m = scene.cell.gap_m;
            closed.dynamics = LidDynamics::Fixed;
            closed.velocity_m_s = 0.0;
            closed.max_height_m = scene.cell.gap_m;
            lid = Some(closed);
            return Ok(Self::assemble(
                scene,
                geometry,
                filling.beads.by_id(),
                lid,
                0,
            ));
        }
        Ok(Self::assemble(scene, geometry, beads, lid, 0))
    }

    /// Restores a checkpoint taken with [`Twin::state`] (the scene must have the same beads;
    /// the whole checkpoint is validated first, see [`TwinState`]). Under another time step
    /// the sim time goes on from the nearest whole step.
    pub fn from_state(scene: &Scene, state: &TwinState) -> Result<Twin, TwinError> {
        scene.validate()?;
        state.check_fits(scene)?;
        let steps = state.resume_steps(scene)?;
        let geometry = CellGeometry::from_scene(scene);
        // Position and motion from the state, dynamics (mode, mass, limits) from the scene.
        let lid = state.lid.and_then(|saved| {
            Self::initial_lid(scene, saved.height_m).map(|mut lid| {
                lid.velocity_m_s = saved.velocity_m_s;
                lid.filtered_force_n = saved.filtered_force_n;
                lid
            })
        });
        let mut twin = Self::assemble(scene, geometry, state.beads.clone(), lid, steps);
        twin.set_speed(state.speed_m_s)?;
        twin.set_load(state.load_pa)?;
        twin.origin = Some(Arc::new(state.clone()));
        Ok(twin)
    }

    fn initial_lid(scene: &Scene, height_m: f64) -> Option<Lid> {
        if scene.cell.boundary == Boundary::Periodic {
            return None;
        }
        let (dynamics, max_height_m) = match &scene.effects.floating_lid {
            Effect::Off => (LidDynamics::Fixed, height_m),
            Effect::On(f) => (
                match f.mode {
                    LidMode::Inertial => LidDynamics::Inertial {
                        mass_kg: f.areal_density_kg_m2 * scene.cell.length_m * scene.cell.width_m,
                    },
                    LidMode::Servo => LidDynamics::Servo {
                        gain_m_s: f.servo_gain_m_s,
                        max_speed_m_s: f.servo_max_speed_m_s,
                        filter_s: f.servo_filter_s,
                    },
                },
                f.max_gap_m,
            ),
        };
        Some(Lid {
            height_m,
            velocity_m_s: 0.0,
            dynamics,
            filtered_force_n: scene.drive.load_pa * scene.cell.length_m * scene.cell.width_m,
            max_height_m: max_height_m.max(height_m),
        })
    }

    fn assemble(
        scene: &Scene,
        geometry: CellGeometry,
        beads: Beads,
        lid: Option<Lid>,
        steps: u64,
    ) -> Twin {
        let material = Material::from_scene(scene);
        let d = material.diameter_m();
        let c = &scene.contact;
        let settings = SolverSettings {
            step_s: scene.time.step_s,
            restitution_bead: c.restitution_bead,
            restitution_wall: c.restitution_wall,
            friction_bead: scene.effects.bead_friction.as_ref().map(|f| f.coefficient),
            friction_wall: scene.effects.wall_friction.as_ref().map(|f| f.coefficient),
            friction_law: c.friction_law,
            tangential_restitution: c.tangential_restitution,
            // Fractions of the speed scale: set with the trough speed (`set_speed`).
            bounce_threshold_m_s: 0.0,
            iterations: c.solver_iterations,
            tolerance_m_s: 0.0,
            margin_m: 1e-3 * d,
            slop_m: c.overlap_slop * d,
            warm_start: c.warm_start,
            restitution_rounds: c.restitution_rounds,
        };
        let mut body_forces: Vec<Box<dyn BodyForce>> = Vec::new();
        if let Effect::On(g) = &scene.effects.gravity {
            body_forces.push(Box::new(Gravity {
                acceleration_m_s2: g.acceleration_m_s2,
            }));
        }
        if scene.effects.centripetal.is_on() {
            body_forces.push(Box::new(Centripetal::new(&geometry)));
        }
        let m = &scene.measure;
        let steps_per_block = scene.steps_in(m.block_s).expect("validated");
        let blocks_per_sample =
            (scene.steps_in(m.sample_s).expect("validated") / steps_per_block) as usize;
        let warmup_steps = (m.warmup_s / scene.time.step_s).round() as u64;
        let meter = Meter::new(
            MeterGeometry::of(scene, beads.len()),
            scene.time.step_s,
            steps_per_block,
            blocks_per_sample,
            steps + warmup_steps,
            m.profile_bins as usize,
        );
        let mut twin = Twin {
            neighbours: NeighbourList::new(&geometry, d, c.skin * d),
            scene: scene.clone(),
            geometry,
            material,
            settings,
            lid,
            forces: body_forces,
            solver: ContactSolver::default(),
            motion: WallMotion {
                floor_speed_m_s: 0.0,
                radial_gradient: None,
                inner_speed_m_s: 0.0,
                outer_speed_m_s: 0.0,
                side_walls: !geometry.periodic_z,
            },
            meter,
            ledger: Ledger::default(),
            times: StageTimes::default(),
            checks: checks::Checks::new(scene, steps_per_block),
            convergence: ConvergenceTotals::default(),
            steps,
            speed_m_s: 0.0,
            speed_scale_m_s: 0.0,
            load_pa: scene.drive.load_pa,
            wall_time_s: 0.0,
            pool: Arc::new(build_pool(0).expect("the default thread pool builds")),
            origin: None,
            tier: Twin::REFERENCE,
            beads,
        };
        twin.set_speed(scene.drive.speed_m_s).expect("validated");
        twin.ledger
            .start(&twin.beads, &twin.material, twin.lid.as_ref());
        twin
    }

    /// Changes the sliding speed from the next step on. Out-of-range or non-finite values
    /// are refused and nothing changes.
    pub fn set_speed(&mut self, speed_m_s: f64) -> Result<(), TwinError> {
        setpoint::check(SetpointKind::Speed, speed_m_s)?;
        self.speed_m_s = speed_m_s;
        let scale_m_s = self.scene.speed_scale_m_s(speed_m_s);
        self.speed_scale_m_s = scale_m_s;
        self.settings.bounce_threshold_m_s = self.scene.contact.bounce_threshold * scale_m_s;
        self.settings.tolerance_m_s = self.scene.contact.solver_tolerance * scale_m_s;
        let g = &self.geometry;
        let moving = self
            .scene
            .effects
            .side_walls
            .as_ref()
            .is_some_and(|s| s.moving);
        let gradient = self.scene.effects.radial_speed_gradient.is_on();
        let at = |r: f64| {
            if gradient {
                speed_m_s * r / g.mean_radius_m
            } else {
                speed_m_s
            }
        };
        self.motion.floor_speed_m_s = speed_m_s;
        self.motion.radial_gradient = gradient.then_some((g.inner_radius_m, g.mean_radius_m));
        self.motion.inner_speed_m_s = if moving { at(g.inner_radius_m) } else { 0.0 };
        self.motion.outer_speed_m_s = if moving {
            at(g.inner_radius_m + g.width_m)
        } else {
            0.0
        };
        Ok(())
    }

    /// Changes the load setpoint (normal stress carried by the beads, lid weight
    /// included) from the next step on. Refused like [`Twin::set_speed`].
    pub fn set_load(&mut self, load_pa: f64) -> Result<(), TwinError> {
        setpoint::check(SetpointKind::Load, load_pa)?;
        self.load_pa = load_pa;
        Ok(())
    }

    /// Advances one fixed step; returns a sample when a data-acquisition period completes.
    /// Called from inside the twin's thread pool (see [`Twin::thread_pool`]) it steps in
    /// place; from any other thread it hands the step to the pool and waits.
    pub fn step(&mut self) -> Option<DaqSample> {
        if self.pool.current_thread_index().is_some() {
            return self.step_in_pool();
        }
        let pool = Arc::clone(&self.pool);
        pool.install(|| self.step_in_pool())
    }

    /// The worker pool this twin steps on. A caller that steps one step at a time (the
    /// ROS 2 node, which applies setpoints between steps) runs its loop inside it with
    /// `pool.install(...)`, so no step pays for a hand-over between threads.
    pub fn thread_pool(&self) -> Arc<rayon::ThreadPool> {
        Arc::clone(&self.pool)
    }

    /// Steps on `pool` from now on (e.g. a reset twin keeping the pool its caller runs in).
    pub fn use_thread_pool(&mut self, pool: Arc<rayon::ThreadPool>) {
        self.pool = pool;
    }

    /// Runs `steps` steps, collecting the samples they complete (one hand-over to the
    /// thread pool for the lot, so cheaper per step than [`Twin::step`]).
    pub fn advance(&mut self, steps: u64) -> Vec<DaqSample> {
        let pool = Arc::clone(&self.pool);
        pool.install(|| (0..steps).filter_map(|_| self.step_in_pool()).collect())
    }

    /// Uses `threads` worker threads from now on. Results do not depend on it.
    pub fn set_threads(&mut self, threads: usize) -> Result<(), TwinError> {
        self.pool = Arc::new(build_pool(threads)?);
        Ok(())
    }

    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    fn step_in_pool(&mut self) -> Option<DaqSample> {
        let started = Instant::now();
        let mut clock = timing::Clock::start();
        let dt = self.settings.step_s;

        if !self.forces.is_empty() {
            let (impulse, work) = forces::apply(
                &self.forces,
                &self.beads.position_m,
                &mut self.beads.velocity_m_s,
                dt,
            );
            self.ledger.body_impulse_n_s += impulse * self.material.mass_kg;
            self.ledger.body_work_j += work * self.material.mass_kg;
        }
        clock.lap(&mut self.times.forces);

        let lid_velocity_before = self.lid_pre_solve();
        clock.lap(&mut self.times.lid);

        // After the body forces: the test looks ahead with the velocities detection sees.
        if self.neighbours.needs_rebuild(
            &self.geometry,
            &self.beads.position_m,
            &self.beads.velocity_m_s,
            dt,
            self.settings.margin_m,
        ) {
            let order = self
                .neighbours
                .sort_order(&self.geometry, &self.beads.position_m);
            self.beads.permute(&order);
            self.neighbours
                .rebuild(&self.geometry, &self.beads.position_m);
        }
        clock.lap(&mut self.times.neighbours);

        let max_speed_m_s = self.max_bead_speed_m_s();
        self.solver.detect(
            &DetectInput {
                geometry: &self.geometry,
                neighbours: &self.neighbours,
                motion: &self.motion,
                radius_m: self.material.radius_m,
                step_s: dt,
                margin_m: self.settings.margin_m,
                spin_on: self.settings.spin(),
                lid_height_m: self.lid.map(|l| l.height_m),
                lid_velocity_m_s: self.lid.map_or(0.0, |l| l.velocity_m_s),
                position: &self.beads.position_m,
                velocity: &self.beads.velocity_m_s,
                spin: &self.beads.spin_rad_s,
                max_speed_m_s,
            },
            &self.settings,
            self.lid.as_ref(),
        );
        clock.lap(&mut self.times.detect);

        let (sweeps, converged) = self.solver.solve(
            &self.material,
            &self.settings,
            &mut self.beads.velocity_m_s,
            &mut self.beads.spin_rad_s,
            &mut self.lid,
        );
        clock.lap(&mut self.times.solve);

        let lid_velocity_after = self.lid.map_or(0.0, |l| l.velocity_m_s);
        let mut record = self.solver.record(
            &self.material,
            &self.settings,
            &self.beads.velocity_m_s,
            &self.beads.spin_rad_s,
            self.lid.as_ref(),
            self.steps.is_multiple_of(convergence::RESIDUAL_EVERY),
        );
        record.sweeps = sweeps;
        record.converged = converged;
        self.convergence.observe(&record, self.speed_scale_m_s);
        self.ledger.add_step(
            &record,
            lid_velocity_before,
            lid_velocity_after,
            self.lid.as_ref(),
        );
        clock.lap(&mut self.times.record);

        self.drift(dt);
        clock.lap(&mut self.times.drift);

        let overlaps = self.solver.project(
            &self.geometry,
            &self.material,
            &self.settings,
            &mut self.beads.position_m,
            &mut self.lid,
        );
        clock.lap(&mut self.times.project);

        self.lid_post_step(&record, dt);
        self.steps += 1;
        let film = self.film_thickness_m();
        let sample = self.meter.record(&MeterInput {
            step: self.steps,
            record: &record,
            film_thickness_m: film,
            speed_m_s: self.speed_m_s,
            load_pa: self.load_pa,
            position_m: &self.beads.position_m,
            velocity_m_s: &self.beads.velocity_m_s,
            radius_m: self.material.radius_m,
        });
        self.checks.observe(&checks::StepObservation {
            record: &record,
            overlaps: &overlaps,
            diameter_m: self.material.diameter_m(),
            lid: self.lid.as_ref(),
            fixed_gap: self.lid.is_some_and(|l| {
                matches!(l.dynamics, LidDynamics::Fixed | LidDynamics::Closing { .. })
            }),
            beads: &self.beads,
            geometry: &self.geometry,
            sample: sample.as_ref(),
            bead_count: self.beads.len(),
        });
        clock.lap(&mut self.times.measure);
        self.times.steps += 1;
        self.wall_time_s += started.elapsed().as_secs_f64();
        sample
    }

    /// The lid's dynamics before the solve; returns its velocity at the start of the solve.
    fn lid_pre_solve(&mut self) -> f64 {
        let area = self.geometry.wall_area_m2();
        let dt = self.settings.step_s;
        let load_n = self.load_pa * area;
        let Some(lid) = self.lid.as_mut() else {
            return 0.0;
        };
        match lid.dynamics {
            LidDynamics::Fixed => lid.velocity_m_s = 0.0,
            LidDynamics::Closing {
                target_height_m,
                speed_m_s,
            } => {
                let left = lid.height_m - target_height_m;
                if left <= 0.0 {
                    lid.height_m = target_height_m;
                    lid.velocity_m_s = 0.0;
                    lid.dynamics = LidDynamics::Fixed;
                } else {
                    lid.velocity_m_s = -(left / dt).min(speed_m_s);
                }
            }
            // The setpoint is the normal stress the beads carry, weight included.
            LidDynamics::Inertial { mass_kg } => lid.velocity_m_s -= load_n / mass_kg * dt,
            LidDynamics::Servo {
                gain_m_s,
                max_speed_m_s,
                ..
            } => {
                let error = (lid.filtered_force_n - load_n) / load_n;
                lid.velocity_m_s = (gain_m_s * error).clamp(-max_speed_m_s, max_speed_m_s);
            }
        }
        lid.velocity_m_s
    }

    fn lid_post_step(&mut self, record: &StepRecord, dt: f64) {
        let Some(lid) = self.lid.as_mut() else { return };
        if let LidDynamics::Servo { filter_s, .. } = lid.dynamics {
            let force_n = -record.wall_impulse_n_s[1].y / dt;
            let alpha = if filter_s > 0.0 {
                (dt / filter_s).min(1.0)
            } else {
                1.0
            };
            lid.filtered_force_n += alpha * (force_n - lid.filtered_force_n);
        }
    }

    fn drift(&mut self, dt: f64) {
        use rayon::prelude::*;
        let g = self.geometry;
        self.beads
            .position_m
            .par_chunks_mut(forces::CHUNK)
            .zip(self.beads.velocity_m_s.par_chunks(forces::CHUNK))
            .for_each(|(p, v)| {
                for (p, v) in p.iter_mut().zip(v) {
                    *p = g.wrap(*p + *v * dt);
                }
            });
        if let Some(lid) = self.lid.as_mut() {
            lid.height_m += lid.velocity_m_s * dt;
            if lid.height_m > lid.max_height_m {
                lid.height_m = lid.max_height_m;
                lid.velocity_m_s = lid.velocity_m_s.min(0.0);
                self.checks.lid_at_limit = true;
            }
        }
    }

    fn max_bead_speed_m_s(&self) -> f64 {
        use rayon::prelude::*;
        self.beads
            .velocity_m_s
            .par_chunks(forces::CHUNK)
            .map(|v| v.iter().map(|v| v.length_squared()).fold(0.0, f64::max))
            .reduce(|| 0.0, f64::max)
            .sqrt()
    }

    pub fn film_thickness_m(&self) -> f64 {
        self.lid.map_or(self.geometry.height_m, |l| l.height_m)
    }

    pub fn time_s(&self) -> f64 {
        self.steps as f64 * self.settings.step_s
    }

    pub fn step_count(&self) -> u64 {
        self.steps
    }

    pub fn step_s(&self) -> f64 {
        self.settings.step_s
    }

    pub fn speed_m_s(&self) -> f64 {
        self.speed_m_s
    }

    pub fn load_pa(&self) -> f64 {
        self.load_pa
    }

    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    pub fn particle_count(&self) -> usize {
        self.beads.len()
    }

    pub fn beads(&self) -> &Beads {
        &self.beads
    }

    pub fn material(&self) -> &Material {
        &self.material
    }

    pub fn lid(&self) -> Option<&Lid> {
        self.lid.as_ref()
    }

    pub fn ledger(&self) -> Ledger {
        let mut l = self.ledger.clone();
        l.finish(&self.beads, &self.material, self.lid.as_ref());
        l
    }

    /// Wall-clock time spent stepping, per stage.
    pub fn stage_times(&self) -> &StageTimes {
        &self.times
    }

    pub fn wall_time_s(&self) -> f64 {
        self.wall_time_s
    }

    pub fn neighbour_rebuilds(&self) -> u64 {
        self.neighbours.rebuilds
    }

    pub fn warnings(&self) -> Vec<StabilityWarning> {
        self.checks.warnings()
    }

    /// A checkpoint of the dynamic state.
    pub fn state(&self) -> TwinState {
        TwinState {
            steps: self.steps,
            time_s: Some(self.time_s()),
            step_s: Some(self.settings.step_s),
            speed_m_s: self.speed_m_s,
            load_pa: self.load_pa,
            bead_count: self.beads.len(),
            diameter_m: self.material.diameter_m(),
            beads: self.beads.by_id(),
            lid: self.lid,
        }
    }

    /// The contact solver's convergence since the twin was built or restored.
    pub fn convergence(&self) -> ConvergenceTotals {
        self.convergence
    }

    /// Statistics of the whole measured run (after warm-up).
    pub fn summary(&self) -> RunSummary {
        summary::summarise(self)
    }

    fn meter(&self) -> &Meter {
        &self.meter
    }

    /// The body-force stages this scene runs, in order.
    pub fn body_forces(&self) -> Vec<&'static str> {
        self.forces.iter().map(|f| f.name()).collect()
    }
}

/// A pool of `threads` workers (0: rayon's default, which honours RAYON_NUM_THREADS).
fn build_pool(threads: usize) -> Result<rayon::ThreadPool, TwinError> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| {
            TwinError::SceneConflict(format!("cannot start {threads} worker threads: {e}"))
        })
}
