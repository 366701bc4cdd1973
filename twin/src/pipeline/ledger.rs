//! Momentum and energy bookkeeping of a run: what the walls and body forces put in, what
//! collisions dissipate, and what the beads hold. The balances must close.

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::dynamics::solver::StepRecord;
use crate::dynamics::{Beads, Lid, Material};

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Ledger {
    /// Impulse of body forces (gravity, centripetal) on the beads.
    pub body_impulse_n_s: DVec3,
    /// Work of body forces on the beads.
    pub body_work_j: f64,
    /// Per wall (floor, lid, inner, outer): impulse of the wall on the beads.
    pub wall_impulse_n_s: [DVec3; 4],
    /// Per wall: work done on the beads.
    pub wall_work_j: [f64; 4],
    pub dissipation_normal_j: f64,
    pub dissipation_friction_j: f64,
    /// The most negative dissipation of any single step (should never be below round-off).
    pub min_step_dissipation_j: f64,
    pub kinetic_start_j: f64,
    pub kinetic_end_j: f64,
    pub momentum_start_kg_m_s: DVec3,
    pub momentum_end_kg_m_s: DVec3,
    /// Lid momentum (y) at the start and end, for the inertial lid.
    pub lid_momentum_start_kg_m_s: f64,
    pub lid_momentum_end_kg_m_s: f64,
    /// Impulse of the applied load on the inertial lid (y).
    pub lid_load_impulse_n_s: f64,
}

impl Ledger {
    pub(super) fn start(&mut self, beads: &Beads, material: &Material, lid: Option<&Lid>) {
        self.kinetic_start_j = beads.kinetic_energy_j(material);
        self.momentum_start_kg_m_s = beads.momentum_kg_m_s(material);
        self.lid_momentum_start_kg_m_s = lid_momentum(lid);
    }

    pub(super) fn finish(&mut self, beads: &Beads, material: &Material, lid: Option<&Lid>) {
        self.kinetic_end_j = beads.kinetic_energy_j(material);
        self.momentum_end_kg_m_s = beads.momentum_kg_m_s(material);
        self.lid_momentum_end_kg_m_s = lid_momentum(lid);
    }

    pub(super) fn add_step(&mut self, r: &StepRecord, lid_v0: f64, lid_v1: f64, lid: Option<&Lid>) {
        for k in 0..4 {
            self.wall_impulse_n_s[k] += r.wall_impulse_n_s[k];
            self.wall_work_j[k] += r.wall_work_j[k];
        }
        self.dissipation_normal_j += r.dissipation_normal_j;
        self.dissipation_friction_j += r.dissipation_friction_j;
        let d = r.dissipation_normal_j + r.dissipation_friction_j;
        self.min_step_dissipation_j = self.min_step_dissipation_j.min(d);
        if let Some(lid) = lid.filter(|l| l.is_inertial()) {
            // The lid's momentum change not due to the beads is the applied load's impulse.
            let from_beads = -r.wall_impulse_n_s[1].y;
            self.lid_load_impulse_n_s += lid.mass_kg() * (lid_v1 - lid_v0) - from_beads;
        }
    }

    /// The ledger of the stretch of run between `earlier` and `self` (two ledgers of one
    /// twin): flows over the stretch, holdings at its two ends. `min_step_dissipation_j`
    /// stays the whole run's.
    pub fn since(&self, earlier: &Ledger) -> Ledger {
        let mut wall_impulse_n_s = self.wall_impulse_n_s;
        let mut wall_work_j = self.wall_work_j;
        for k in 0..4 {
            wall_impulse_n_s[k] -= earlier.wall_impulse_n_s[k];
            wall_work_j[k] -= earlier.wall_work_j[k];
        }
        Ledger {
            body_impulse_n_s: self.body_impulse_n_s - earlier.body_impulse_n_s,
            body_work_j: self.body_work_j - earlier.body_work_j,
            wall_impulse_n_s,
            wall_work_j,
            dissipation_normal_j: self.dissipation_normal_j - earlier.dissipation_normal_j,
            dissipation_friction_j: self.dissipation_friction_j - earlier.dissipation_friction_j,
            min_step_dissipation_j: self.min_step_dissipation_j,
            kinetic_start_j: earlier.kinetic_end_j,
            kinetic_end_j: self.kinetic_end_j,
            momentum_start_kg_m_s: earlier.momentum_end_kg_m_s,
            momentum_end_kg_m_s: self.momentum_end_kg_m_s,
            lid_momentum_start_kg_m_s: earlier.lid_momentum_end_kg_m_s,
            lid_momentum_end_kg_m_s: self.lid_momentum_end_kg_m_s,
            lid_load_impulse_n_s: self.lid_load_impulse_n_s - earlier.lid_load_impulse_n_s,
        }
    }

    /// Energy put in by walls and body forces, minus dissipation, minus the change of
    /// kinetic energy: zero up to round-off.
    pub fn energy_residual_j(&self) -> f64 {
        let input: f64 = self.wall_work_j.iter().sum::<f64>() + self.body_work_j;
        input - self.dissipation() - (self.kinetic_end_j - self.kinetic_start_j)
    }

    pub fn dissipation(&self) -> f64 {
        self.dissipation_normal_j + self.dissipation_friction_j
    }

    /// Impulse from walls and body forces minus the change of bead momentum.
    pub fn momentum_residual_kg_m_s(&self) -> DVec3 {
        let walls: DVec3 = self.wall_impulse_n_s.iter().copied().sum();
        walls + self.body_impulse_n_s - (self.momentum_end_kg_m_s - self.momentum_start_kg_m_s)
    }
}

fn lid_momentum(lid: Option<&Lid>) -> f64 {
    lid.filter(|l| l.is_inertial())
        .map_or(0.0, |l| l.mass_kg() * l.velocity_m_s)
}
