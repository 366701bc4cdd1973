//! The summary of a run: what `sheartwin simulate --json` writes.

use serde::Serialize;

use crate::measure::{BlockStats, ProfileReport};
use crate::Scene;

use super::{ConvergenceReport, Ledger, StageTimes, Twin};

/// Statistics of one wall's stress.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct WallSummary {
    pub bottom: BlockStats,
    pub top: BlockStats,
    /// Side walls, when present.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inner: Option<BlockStats>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub outer: Option<BlockStats>,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct OverlapSummary {
    /// Mean depth of the overlapping contacts, as a fraction of D.
    pub mean_fraction_of_d: f64,
    pub max_fraction_of_d: f64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct SolverSummary {
    /// Gauss-Seidel sweeps per step (compression and restitution phases together).
    pub mean_sweeps: f64,
    pub unconverged_fraction: f64,
    pub contacts_per_bead: f64,
    pub neighbour_rebuilds: u64,
    /// The contact conditions after the solve, in units of the flow's speed scale, and the
    /// share of steps ending at the sweep cap.
    pub convergence: ConvergenceReport,
}

#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    pub particles: usize,
    pub steps: u64,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub particle_steps_per_s: f64,
    pub real_time_factor: f64,
    pub trough_speed_m_s: f64,
    pub load_setpoint_pa: f64,
    pub normal_stress_pa: WallSummary,
    pub shear_stress_pa: WallSummary,
    pub film_thickness_m: BlockStats,
    /// Supporting load on the whole annular lid.
    pub load_n: BlockStats,
    /// Frictional torque on the whole annular lid.
    pub torque_n_m: BlockStats,
    pub solid_fraction: BlockStats,
    pub granular_temperature_m2_s2: BlockStats,
    /// Bead-bead impacts per bead per second (NaN, null in JSON, when nothing was measured).
    pub collision_frequency_hz: f64,
    /// Collisional (virial) part of the bulk pressure, from the bead-bead impulses.
    pub collisional_pressure_pa: f64,
    pub profiles: ProfileReport,
    pub overlap: OverlapSummary,
    pub solver: SolverSummary,
    pub ledger: Ledger,
    pub stage_times: StageTimes,
    /// The body-force stages the scene ran (an effect left out has no stage).
    pub body_forces: Vec<&'static str>,
    pub warnings: Vec<String>,
}

pub(super) fn summarise(twin: &Twin) -> RunSummary {
    let meter = twin.meter();
    let channels = meter.record.summary();
    let (mean_overlap, max_overlap) = twin.checks.overlaps_m();
    let d = twin.material.diameter_m();
    let measured_s = meter.measured_steps as f64 * twin.settings.step_s;
    let volume = twin.geometry.wall_area_m2() * twin.film_thickness_m();
    RunSummary {
        particles: twin.beads.len(),
        steps: twin.steps,
        sim_time_s: twin.time_s(),
        wall_time_s: twin.wall_time_s,
        particle_steps_per_s: twin.beads.len() as f64 * twin.times.steps as f64
            / twin.wall_time_s.max(1e-12),
        real_time_factor: twin.times.steps as f64 * twin.settings.step_s
            / twin.wall_time_s.max(1e-12),
        trough_speed_m_s: twin.speed_m_s,
        load_setpoint_pa: twin.load_pa,
        normal_stress_pa: channels.normal_stress_pa,
        shear_stress_pa: channels.shear_stress_pa,
        film_thickness_m: channels.film_thickness_m,
        load_n: channels.load_n,
        torque_n_m: channels.torque_n_m,
        solid_fraction: channels.solid_fraction,
        granular_temperature_m2_s2: channels.granular_temperature_m2_s2,
        collision_frequency_hz: if measured_s > 0.0 {
            2.0 * meter.impacts as f64 / (twin.beads.len() as f64 * measured_s)
        } else {
            f64::NAN
        },
        collisional_pressure_pa: if measured_s > 0.0 {
            meter.pair_virial_n_m_s / (3.0 * volume * measured_s)
        } else {
            f64::NAN
        },
        profiles: meter.profiles.report(),
        overlap: OverlapSummary {
            mean_fraction_of_d: mean_overlap / d,
            max_fraction_of_d: max_overlap / d,
        },
        solver: SolverSummary {
            mean_sweeps: twin.checks.mean_sweeps(),
            unconverged_fraction: twin.checks.unconverged_fraction(),
            contacts_per_bead: twin.checks.contacts_per_bead(twin.beads.len()),
            neighbour_rebuilds: twin.neighbours.rebuilds,
            convergence: twin.convergence.report(),
        },
        ledger: twin.ledger(),
        stage_times: twin.times,
        body_forces: twin.body_forces(),
        warnings: twin
            .warnings()
            .iter()
            .map(ToString::to_string)
            .chain(unmeasured(
                &twin.scene,
                twin.time_s(),
                meter.record.blocks() as usize,
            ))
            .collect(),
    }
}

/// A warning when a run of any tier measured nothing: its statistics are then null, not zero.
pub(crate) fn unmeasured(scene: &Scene, time_s: f64, blocks: usize) -> Option<String> {
    (blocks == 0).then(|| {
        let m = &scene.measure;
        format!(
            "no measurement: the run ended at t = {} s, before warm-up (measure.warmup_s = {} s) and one averaging block (measure.block_s = {} s) were over; every statistic is null",
            crate::number(time_s),
            crate::number(m.warmup_s),
            crate::number(m.block_s)
        )
    })
}
