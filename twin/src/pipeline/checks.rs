//! Stability checks: the twin says what is happening instead of producing garbage.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::dynamics::solver::{OverlapStats, StepRecord};
use crate::dynamics::{Beads, Lid};
use crate::geometry::CellGeometry;
use crate::measure::DaqSample;
use crate::scene::Scene;

/// Largest overlap (fraction of D) before a warning.
pub const OVERLAP_WARNING: f64 = 0.02;
/// Mean overlap of a block (fraction of D) that, in a fixed gap with more than four
/// contacts per bead, means the bed is jammed. A flowing bed stays near 0.01 %.
pub const JAM_OVERLAP: f64 = 0.001;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StabilityWarning {
    /// A position or velocity became NaN or infinite.
    NonFinite { time_s: f64 },
    /// A bead centre left the cell.
    BeadOutsideWalls { time_s: f64, beads: usize },
    /// Overlaps beyond the warning level.
    Overlap { max_fraction_of_d: f64, limit: f64 },
    /// Fixed gap, and the bed cannot shear without overlapping: rigid spheres at this
    /// inventory are jammed (they cannot dilate); stresses are then set by how far the
    /// solver lets them overlap, not by physics.
    Jammed {
        unconverged_fraction: f64,
        mean_overlap_fraction_of_d: f64,
        contacts_per_bead: f64,
    },
    /// The lid reached its maximum height: the load cannot hold the bed down.
    LidLiftOff { height_m: f64 },
    /// No energy sink: elastic, frictionless beads sheared by walls heat without bound.
    NoEnergySink,
    /// The continuum tier's state is below the collisional regime (the model's
    /// `collisional = false`): kinetic theory does not describe it.
    OutsideKineticTheory {
        nominal_shear_rate_1_s: f64,
        collisional_shear_rate_1_s: f64,
    },
}

impl fmt::Display for StabilityWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StabilityWarning::NonFinite { time_s } => write!(f, "non-finite bead state at t = {time_s:.6} s"),
            StabilityWarning::BeadOutsideWalls { time_s, beads } => {
                write!(f, "{beads} bead(s) outside the walls at t = {time_s:.6} s")
            }
            StabilityWarning::Overlap {
                max_fraction_of_d,
                limit,
            } => write!(
                f,
                "overlap reached {:.2} % of D (warning level {:.1} %)",
                100.0 * max_fraction_of_d,
                100.0 * limit
            ),
            StabilityWarning::Jammed {
                unconverged_fraction,
                mean_overlap_fraction_of_d,
                contacts_per_bead,
            } => write!(
                f,
                "jammed: rigid beads in a fixed gap cannot dilate to shear (mean overlap {:.3} % of D, \
                 {:.1} contacts per bead, solver unconverged on {:.0} % of steps); stresses reflect the solver, \
                 not the physics: lower the inventory or float the lid",
                100.0 * mean_overlap_fraction_of_d,
                contacts_per_bead,
                100.0 * unconverged_fraction
            ),
            StabilityWarning::LidLiftOff { height_m } => write!(
                f,
                "lid lift-off: the lid reached its maximum height {:.3} mm (effects.floating_lid.max_gap_m)",
                1e3 * height_m
            ),
            StabilityWarning::NoEnergySink => write!(
                f,
                "no energy sink: elastic (e = 1), frictionless beads sheared by moving walls heat without bound"
            ),
            StabilityWarning::OutsideKineticTheory {
                nominal_shear_rate_1_s,
                collisional_shear_rate_1_s,
            } => write!(
                f,
                "outside kinetic theory: U/H = {} 1/s is below the collisional regime ({} 1/s, \
                 model.collisional_shear_rate_1_s); long-lasting contacts carry the load there, \
                 which the continuum model does not describe",
                crate::number(*nominal_shear_rate_1_s),
                crate::number(*collisional_shear_rate_1_s)
            ),
        }
    }
}

pub(super) struct StepObservation<'a> {
    pub record: &'a StepRecord,
    pub overlaps: &'a OverlapStats,
    pub diameter_m: f64,
    pub lid: Option<&'a Lid>,
    pub fixed_gap: bool,
    pub beads: &'a Beads,
    pub geometry: &'a CellGeometry,
    pub sample: Option<&'a DaqSample>,
    pub bead_count: usize,
}

/// Running checks over the run.
pub(super) struct Checks {
    steps_per_block: u64,
    diameter_m: f64,
    no_energy_sink: bool,
    pub lid_at_limit: bool,
    lid_limit_height_m: f64,
    steps: u64,
    sweep_sum: u64,
    unconverged_steps: u64,
    max_overlap_m: f64,
    overlap_sum_m: f64,
    overlap_count: u64,
    contact_sum: u64,
    // The current block.
    block_steps: u64,
    block_unconverged: u64,
    block_overlap_sum_m: f64,
    block_overlap_count: u64,
    block_contacts: u64,
    jammed: Option<StabilityWarning>,
    non_finite: Option<f64>,
    outside: Option<(f64, usize)>,
}

impl Checks {
    pub fn new(scene: &Scene, steps_per_block: u64) -> Self {
        let frictionless =
            !scene.effects.bead_friction.is_on() && !scene.effects.wall_friction.is_on();
        let elastic =
            scene.contact.restitution_bead >= 1.0 && scene.contact.restitution_wall >= 1.0;
        Checks {
            steps_per_block,
            diameter_m: scene.beads.diameter_m,
            no_energy_sink: frictionless
                && elastic
                && scene.cell.boundary == crate::scene::Boundary::Walls,
            lid_at_limit: false,
            lid_limit_height_m: scene
                .effects
                .floating_lid
                .as_ref()
                .map_or(scene.cell.gap_m, |l| l.max_gap_m),
            steps: 0,
            sweep_sum: 0,
            unconverged_steps: 0,
            max_overlap_m: 0.0,
            overlap_sum_m: 0.0,
            overlap_count: 0,
            contact_sum: 0,
            block_steps: 0,
            block_unconverged: 0,
            block_overlap_sum_m: 0.0,
            block_overlap_count: 0,
            block_contacts: 0,
            jammed: None,
            non_finite: None,
            outside: None,
        }
    }

    pub fn observe(&mut self, o: &StepObservation) {
        self.steps += 1;
        self.sweep_sum += o.record.sweeps as u64;
        let unconverged = !o.record.converged as u64;
        self.unconverged_steps += unconverged;
        self.max_overlap_m = self.max_overlap_m.max(o.overlaps.max_m);
        self.overlap_sum_m += o.overlaps.sum_m;
        self.overlap_count += o.overlaps.count;
        let contacts = o.record.pair_contacts * 2 + o.record.wall_contacts;
        self.contact_sum += contacts;
        self.block_steps += 1;
        self.block_unconverged += unconverged;
        self.block_overlap_sum_m += o.overlaps.sum_m;
        self.block_overlap_count += o.overlaps.count;
        self.block_contacts += contacts;
        if self.block_steps < self.steps_per_block {
            return;
        }
        let time_s = o.sample.map_or(0.0, |s| s.time_s);
        if self.non_finite.is_none() && !o.beads.is_finite() {
            self.non_finite = Some(time_s);
        }
        if self.outside.is_none() {
            let tolerance = 0.05 * o.diameter_m;
            let top = o.lid.map_or(f64::INFINITY, |l| l.height_m);
            let outside = if o.geometry.periodic_y {
                0
            } else {
                o.beads
                    .position_m
                    .iter()
                    .filter(|p| {
                        p.y < -tolerance
                            || p.y > top + tolerance
                            || (!o.geometry.periodic_z
                                && (p.z < -tolerance || p.z > o.geometry.width_m + tolerance))
                    })
                    .count()
            };
            if outside > 0 {
                self.outside = Some((time_s, outside));
            }
        }
        let unconverged_fraction = self.block_unconverged as f64 / self.block_steps as f64;
        let mean_overlap = if self.block_overlap_count > 0 {
            self.block_overlap_sum_m / self.block_overlap_count as f64 / o.diameter_m
        } else {
            0.0
        };
        let contacts_per_bead =
            self.block_contacts as f64 / (self.block_steps as f64 * o.bead_count.max(1) as f64);
        // A fixed gap in which the beads sit on one another with many contacts each and
        // cannot be kept apart: rigid spheres that cannot dilate to shear.
        if o.fixed_gap
            && self.jammed.is_none()
            && mean_overlap > JAM_OVERLAP
            && contacts_per_bead > 4.0
        {
            self.jammed = Some(StabilityWarning::Jammed {
                unconverged_fraction,
                mean_overlap_fraction_of_d: mean_overlap,
                contacts_per_bead,
            });
        }
        self.block_steps = 0;
        self.block_unconverged = 0;
        self.block_overlap_sum_m = 0.0;
        self.block_overlap_count = 0;
        self.block_contacts = 0;
    }

    pub fn warnings(&self) -> Vec<StabilityWarning> {
        let mut w = Vec::new();
        if let Some(time_s) = self.non_finite {
            w.push(StabilityWarning::NonFinite { time_s });
        }
        if let Some((time_s, beads)) = self.outside {
            w.push(StabilityWarning::BeadOutsideWalls { time_s, beads });
        }
        if let Some(j) = &self.jammed {
            w.push(j.clone());
        }
        if self.no_energy_sink {
            w.push(StabilityWarning::NoEnergySink);
        }
        if self.lid_at_limit {
            w.push(StabilityWarning::LidLiftOff {
                height_m: self.lid_limit_height_m,
            });
        }
        let max_fraction = self.max_overlap_m / self.diameter_m;
        if max_fraction > OVERLAP_WARNING {
            w.push(StabilityWarning::Overlap {
                max_fraction_of_d: max_fraction,
                limit: OVERLAP_WARNING,
            });
        }
        w
    }

    pub fn mean_sweeps(&self) -> f64 {
        self.sweep_sum as f64 / self.steps.max(1) as f64
    }

    pub fn unconverged_fraction(&self) -> f64 {
        self.unconverged_steps as f64 / self.steps.max(1) as f64
    }

    /// (mean overlap of overlapping contacts, largest overlap), metres.
    pub fn overlaps_m(&self) -> (f64, f64) {
        let mean = if self.overlap_count > 0 {
            self.overlap_sum_m / self.overlap_count as f64
        } else {
            0.0
        };
        (mean, self.max_overlap_m)
    }

    pub fn contacts_per_bead(&self, beads: usize) -> f64 {
        self.contact_sum as f64 / (self.steps.max(1) as f64 * beads.max(1) as f64)
    }
}
