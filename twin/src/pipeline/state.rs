//! Checkpoints: the dynamic state of a twin, to save a conditioned bed and reuse it.
//!
//! A checkpoint is a file a user may have edited, truncated or taken from another scene, so
//! [`TwinState::check_fits`] validates all of it before a twin is built from it: array
//! lengths and ids, finite and bounded values, every bead inside the walls, no deep
//! overlaps, a lid inside its travel, setpoints in range and a sim time the twin can stamp.

use serde::{Deserialize, Serialize};

use crate::dynamics::{Beads, Lid, LidDynamics};
use crate::geometry::{CellGeometry, NeighbourList};
use crate::scene::{Boundary, LOAD_RANGE_PA, MAX_SIM_TIME_S, SPEED_RANGE_M_S};
use crate::{number, Scene, TwinError};

/// Deepest overlap (bead-bead or bead-wall, fraction of D) a checkpoint may hold. The twin
/// warns at 2 %; a bed with overlaps this deep was not made by it, or made by a run whose
/// results are not worth continuing.
pub const MAX_CHECKPOINT_OVERLAP: f64 = 0.25;

/// Fastest bead or lid a checkpoint may hold: ten times the fastest drive.
const MAX_SPEED_M_S: f64 = 10.0 * SPEED_RANGE_M_S.1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TwinState {
    pub steps: u64,
    /// Sim time of the checkpoint and the step it was taken with (absent in checkpoints
    /// written before they were recorded: the sim time is then `steps` x the scene's step).
    /// Restored under another step, the sim time goes on from the nearest whole step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step_s: Option<f64>,
    pub speed_m_s: f64,
    pub load_pa: f64,
    pub bead_count: usize,
    pub diameter_m: f64,
    /// Beads in id order.
    pub beads: Beads,
    pub lid: Option<Lid>,
}

impl TwinState {
    /// The step count at which a twin of `scene` resumes this checkpoint.
    pub(super) fn resume_steps(&self, scene: &Scene) -> Result<u64, TwinError> {
        let step_s = scene.time.step_s;
        let time_s = match (self.time_s, self.step_s) {
            (Some(time_s), Some(saved_step_s)) => {
                if !(saved_step_s.is_finite() && saved_step_s > 0.0 && time_s.is_finite()) {
                    return Err(state(format!(
                        "time_s = {} and step_s = {} are not a sim time and a step",
                        number(time_s),
                        number(saved_step_s)
                    )));
                }
                let implied = self.steps as f64 * saved_step_s;
                if (implied - time_s).abs() > 1e-9 * time_s.abs().max(saved_step_s) {
                    return Err(state(format!(
                        "steps = {} at step_s = {} is {} s, not time_s = {} s",
                        self.steps,
                        number(saved_step_s),
                        number(implied),
                        number(time_s)
                    )));
                }
                time_s
            }
            (None, None) => self.steps as f64 * step_s,
            _ => {
                return Err(state(
                    "time_s and step_s come together or not at all".into(),
                ))
            }
        };
        if !(0.0..=MAX_SIM_TIME_S).contains(&time_s) {
            return Err(state(format!(
                "sim time {} s is outside [0, {}] s, the longest run the twin stamps",
                number(time_s),
                number(MAX_SIM_TIME_S)
            )));
        }
        Ok((time_s / step_s).round() as u64)
    }

    pub(super) fn check_fits(&self, scene: &Scene) -> Result<(), TwinError> {
        let n = scene.bead_count();
        let b = &self.beads;
        let lengths = [
            b.position_m.len(),
            b.velocity_m_s.len(),
            b.spin_rad_s.len(),
            b.id.len(),
        ];
        if lengths.iter().any(|&l| l != self.bead_count) {
            return Err(state(format!(
                "bead_count is {} but the arrays hold {} positions, {} velocities, {} spins and {} ids",
                self.bead_count, lengths[0], lengths[1], lengths[2], lengths[3]
            )));
        }
        if self.bead_count != n {
            return Err(state(format!(
                "the state holds {} beads, the scene {n}",
                self.bead_count
            )));
        }
        let mut seen = vec![false; n];
        for &id in &b.id {
            match seen.get_mut(id as usize) {
                Some(slot) if !*slot => *slot = true,
                _ => {
                    return Err(state(format!(
                        "bead ids must be 0..{n}, each once; {id} is out of range or repeated"
                    )))
                }
            }
        }
        if (self.diameter_m - scene.beads.diameter_m).abs() > 1e-12 * scene.beads.diameter_m {
            return Err(state(format!(
                "bead diameter {} m in the state, {} m in the scene",
                number(self.diameter_m),
                number(scene.beads.diameter_m)
            )));
        }
        if !b.is_finite() {
            return Err(state("non-finite positions, velocities or spins".into()));
        }
        for (name, value, (lo, hi)) in [
            ("speed_m_s", self.speed_m_s, SPEED_RANGE_M_S),
            ("load_pa", self.load_pa, LOAD_RANGE_PA),
        ] {
            if !(value.is_finite() && (lo..=hi).contains(&value)) {
                return Err(state(format!(
                    "{name} = {} is outside the setpoint range [{}, {}]",
                    number(value),
                    number(lo),
                    number(hi)
                )));
            }
        }
        let radius = 0.5 * self.diameter_m;
        if let Some((k, v)) = b
            .velocity_m_s
            .iter()
            .enumerate()
            .find(|(_, v)| v.length() > MAX_SPEED_M_S)
        {
            return Err(state(format!(
                "bead {} moves at {} m/s; at most {} m/s is allowed",
                b.id[k],
                number(v.length()),
                number(MAX_SPEED_M_S)
            )));
        }
        if let Some((k, w)) = b
            .spin_rad_s
            .iter()
            .enumerate()
            .find(|(_, w)| w.length() * radius > MAX_SPEED_M_S)
        {
            return Err(state(format!(
                "bead {} spins at {} rad/s (surface speed above {} m/s)",
                b.id[k],
                number(w.length()),
                number(MAX_SPEED_M_S)
            )));
        }
        self.resume_steps(scene)?;
        let walls = scene.cell.boundary == Boundary::Walls;
        if self.lid.is_some() != walls {
            return Err(state(
                "the state's lid does not match the scene's boundary".into(),
            ));
        }
        let lid_height_m = match &self.lid {
            Some(lid) => Some(self.check_lid(lid, scene)?),
            None => None,
        };
        self.check_inside(scene, lid_height_m)?;
        self.check_overlaps(scene)
    }

    /// The lid inside its travel, moving no faster than a bead may; returns its height.
    fn check_lid(&self, lid: &Lid, scene: &Scene) -> Result<f64, TwinError> {
        let h = lid.height_m;
        let floating = scene.effects.floating_lid.as_ref();
        let max_gap_m = floating.map_or(scene.cell.gap_m, |f| f.max_gap_m);
        let lowest_m = 2.0 * self.diameter_m;
        if !(h.is_finite() && h >= lowest_m && h <= max_gap_m * (1.0 + 1e-9)) {
            return Err(state(format!(
                "the lid is at {} m; it must lie in [{}, {}] m (two bead diameters up to the scene's {})",
                number(h),
                number(lowest_m),
                number(max_gap_m),
                if floating.is_some() {
                    "effects.floating_lid.max_gap_m"
                } else {
                    "fixed gap cell.gap_m"
                }
            )));
        }
        if floating.is_none() && (h - scene.cell.gap_m).abs() > 1e-9 * scene.cell.gap_m {
            return Err(state(format!(
                "the lid is at {} m but the scene's fixed gap is cell.gap_m = {} m",
                number(h),
                number(scene.cell.gap_m)
            )));
        }
        if !(lid.velocity_m_s.is_finite() && lid.velocity_m_s.abs() <= MAX_SPEED_M_S) {
            return Err(state(format!(
                "the lid moves at {} m/s; at most {} m/s is allowed",
                number(lid.velocity_m_s),
                number(MAX_SPEED_M_S)
            )));
        }
        if !lid.filtered_force_n.is_finite() {
            return Err(state("the lid's filtered force is not finite".into()));
        }
        if matches!(lid.dynamics, LidDynamics::Closing { .. }) {
            return Err(state(
                "the lid is still closing the gap (a state taken during preparation)".into(),
            ));
        }
        Ok(h)
    }

    /// Every bead centre in the periodic length, and within its walls to the overlap limit.
    fn check_inside(&self, scene: &Scene, lid_height_m: Option<f64>) -> Result<(), TwinError> {
        let geometry = CellGeometry::from_scene(scene);
        let radius = 0.5 * self.diameter_m;
        let give = MAX_CHECKPOINT_OVERLAP * self.diameter_m;
        let mut bounds = vec![("x", 0.0, geometry.length_m, true)];
        if let Some(h) = lid_height_m {
            bounds.push(("y", radius - give, h - radius + give, false));
        } else {
            bounds.push(("y", 0.0, geometry.height_m, true));
        }
        if geometry.periodic_z {
            bounds.push(("z", 0.0, geometry.width_m, true));
        } else {
            bounds.push(("z", radius - give, geometry.width_m - radius + give, false));
        }
        for (k, p) in self.beads.position_m.iter().enumerate() {
            for (axis, (name, lo, hi, periodic)) in bounds.iter().enumerate() {
                let c = p[axis];
                if !(c >= *lo && c <= *hi) {
                    let what = if *periodic {
                        "the periodic box"
                    } else {
                        "the walls (deeper than the overlap limit)"
                    };
                    return Err(state(format!(
                        "bead {} at {name} = {} m lies outside {what}: allowed [{}, {}] m",
                        self.beads.id[k],
                        number(c),
                        number(*lo),
                        number(*hi)
                    )));
                }
            }
        }
        Ok(())
    }

    /// No two beads overlap by more than [`MAX_CHECKPOINT_OVERLAP`] (coincident beads give
    /// NaN normals, and deep overlaps explode on the first projection).
    fn check_overlaps(&self, scene: &Scene) -> Result<(), TwinError> {
        let geometry = CellGeometry::from_scene(scene);
        let mut list = NeighbourList::new(&geometry, self.diameter_m, 0.0);
        let order = list.sort_order(&geometry, &self.beads.position_m);
        let positions: Vec<_> = order
            .iter()
            .map(|&k| self.beads.position_m[k as usize])
            .collect();
        list.rebuild(&geometry, &positions);
        let limit = MAX_CHECKPOINT_OVERLAP * self.diameter_m;
        for &(i, j) in list.pairs.iter().flatten() {
            let distance = geometry
                .separation(positions[i as usize], positions[j as usize])
                .length();
            let overlap = self.diameter_m - distance;
            if overlap > limit {
                let id = |k: u32| self.beads.id[order[k as usize] as usize];
                return Err(state(format!(
                    "beads {} and {} overlap by {:.1} % of D; at most {:.0} % is allowed",
                    id(i),
                    id(j),
                    100.0 * overlap / self.diameter_m,
                    100.0 * MAX_CHECKPOINT_OVERLAP
                )));
            }
        }
        Ok(())
    }
}

fn state(reason: String) -> TwinError {
    TwinError::State(reason)
}
