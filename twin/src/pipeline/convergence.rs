//! How well the contact solve converged, in the flow's own units: per step, the largest
//! and RMS residual of each contact condition after the solve
//! ([`crate::dynamics::solver::Residuals`]) over the flow's speed scale
//! ([`crate::Scene::speed_scale_m_s`]), and the share of steps ending at the sweep cap.
//!
//! The residuals take a few square roots per contact, about three times the rest of the
//! recording pass, so they are measured on every [`RESIDUAL_EVERY`]-th step only (the sweep
//! counts on every step): a sample of the steps, which changes nothing in the run.

/// Residuals are measured on the steps whose count is a multiple of this.
pub const RESIDUAL_EVERY: u64 = 8;

use serde::Serialize;

use crate::dynamics::solver::{Residual, StepRecord};

/// Running totals of one condition over steps (each step's figures already divided by the
/// speed scale).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ConditionTotals {
    /// Sum over steps of the step's largest residual.
    pub sum_max: f64,
    /// The largest residual of any step so far.
    pub max: f64,
    /// Sum over steps of the step's mean square residual (over its contacts).
    pub sum_mean_square: f64,
    /// Contacts over the solver tolerance, summed over steps.
    pub over_tolerance: u64,
}

impl ConditionTotals {
    fn observe(&mut self, r: &Residual, contacts: u64, scale_m_s: f64) {
        let max = r.max_m_s() / scale_m_s;
        self.sum_max += max;
        self.max = self.max.max(max);
        if contacts > 0 {
            self.sum_mean_square += r.sum_sq_m2_s2 / (contacts as f64 * scale_m_s * scale_m_s);
        }
        self.over_tolerance += r.over_tolerance;
    }

    fn since(&self, earlier: &ConditionTotals) -> ConditionTotals {
        ConditionTotals {
            sum_max: self.sum_max - earlier.sum_max,
            max: self.max,
            sum_mean_square: self.sum_mean_square - earlier.sum_mean_square,
            over_tolerance: self.over_tolerance - earlier.over_tolerance,
        }
    }

    fn report(&self, steps: u64, contacts: u64) -> ConditionReport {
        let n = steps.max(1) as f64;
        ConditionReport {
            max: self.max,
            mean_max: self.sum_max / n,
            rms: (self.sum_mean_square / n).sqrt(),
            over_tolerance_fraction: self.over_tolerance as f64 / contacts.max(1) as f64,
        }
    }
}

/// Running totals of the solver's convergence: cumulative, so that a reporting window is
/// the difference of two ([`ConvergenceTotals::since`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ConvergenceTotals {
    pub steps: u64,
    /// Steps whose residuals were measured, and their contacts.
    pub residual_steps: u64,
    pub residual_contacts: u64,
    /// Steps in which a phase of the solve ended at the sweep cap without meeting the
    /// tolerance.
    pub capped_steps: u64,
    pub sweeps: u64,
    pub normal: ConditionTotals,
    pub cone: ConditionTotals,
    pub slip: ConditionTotals,
}

impl ConvergenceTotals {
    /// Adds a step whose flow has the speed scale `scale_m_s`.
    pub(super) fn observe(&mut self, r: &StepRecord, scale_m_s: f64) {
        self.steps += 1;
        self.capped_steps += !r.converged as u64;
        self.sweeps += r.sweeps as u64;
        // No speed scale (nothing moves): nothing to measure against.
        let Some(res) = r.residual.filter(|_| scale_m_s > 0.0) else {
            return;
        };
        let contacts = r.pair_contacts + r.wall_contacts;
        self.residual_steps += 1;
        self.residual_contacts += contacts;
        self.normal.observe(&res.normal, contacts, scale_m_s);
        self.cone.observe(&res.cone, contacts, scale_m_s);
        self.slip.observe(&res.slip, contacts, scale_m_s);
    }

    /// The steps after `earlier` (a reporting window); the largest residuals stay those of
    /// the whole run so far. Totals restarted since `earlier` (a reset) are all window.
    pub fn since(&self, earlier: &ConvergenceTotals) -> ConvergenceTotals {
        if earlier.steps > self.steps {
            return *self;
        }
        ConvergenceTotals {
            steps: self.steps - earlier.steps,
            residual_steps: self.residual_steps - earlier.residual_steps,
            residual_contacts: self.residual_contacts - earlier.residual_contacts,
            capped_steps: self.capped_steps - earlier.capped_steps,
            sweeps: self.sweeps - earlier.sweeps,
            normal: self.normal.since(&earlier.normal),
            cone: self.cone.since(&earlier.cone),
            slip: self.slip.since(&earlier.slip),
        }
    }

    pub fn report(&self) -> ConvergenceReport {
        let n = self.steps.max(1) as f64;
        ConvergenceReport {
            steps: self.steps,
            residual_steps: self.residual_steps,
            at_sweep_cap_fraction: self.capped_steps as f64 / n,
            mean_sweeps: self.sweeps as f64 / n,
            normal: self
                .normal
                .report(self.residual_steps, self.residual_contacts),
            cone: self
                .cone
                .report(self.residual_steps, self.residual_contacts),
            slip: self
                .slip
                .report(self.residual_steps, self.residual_contacts),
        }
    }
}

/// One condition's residual after the solve, as a fraction of the flow's speed scale.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ConditionReport {
    /// The largest residual of any measured step.
    pub max: f64,
    /// Each step's largest residual, averaged over the steps.
    pub mean_max: f64,
    /// RMS over each step's contacts, then over the steps.
    pub rms: f64,
    /// Share of the contacts that would keep the sweeps going: one more update of them
    /// would change an impulse by more than the stopping test allows
    /// (`contact.solver_tolerance` times a bead's mass). A few contacts, or all.
    pub over_tolerance_fraction: f64,
}

/// The solver's convergence over a stretch of steps, in units of the flow's speed scale
/// (see [`crate::dynamics::solver::Residuals`] for the conditions).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ConvergenceReport {
    pub steps: u64,
    /// The steps the residuals are over (every [`RESIDUAL_EVERY`]-th).
    pub residual_steps: u64,
    /// Share of steps in which a phase ended at the sweep cap (`contact.solver_iterations`)
    /// without meeting the tolerance.
    pub at_sweep_cap_fraction: f64,
    pub mean_sweeps: f64,
    /// Approach beyond the target, or push while separating.
    pub normal: ConditionReport,
    /// Friction outside the Coulomb cone.
    pub cone: ConditionReport,
    /// Slip that friction inside the cone would stop (or sliding not opposed at the cone).
    pub slip: ConditionReport,
}

impl ConvergenceReport {
    /// Keys and values for `/diagnostics` and the MCAP metadata (`solver.` prefixed).
    pub fn key_values(&self) -> Vec<(String, String)> {
        let mut kv = vec![
            ("solver.steps".to_string(), self.steps.to_string()),
            (
                "solver.residual_steps".to_string(),
                self.residual_steps.to_string(),
            ),
            (
                "solver.at_sweep_cap_fraction".to_string(),
                format!("{:.4}", self.at_sweep_cap_fraction),
            ),
            (
                "solver.mean_sweeps".to_string(),
                format!("{:.3}", self.mean_sweeps),
            ),
        ];
        for (name, c) in [
            ("normal", &self.normal),
            ("cone", &self.cone),
            ("slip", &self.slip),
        ] {
            for (stat, v) in [
                ("max", c.max),
                ("mean_max", c.mean_max),
                ("rms", c.rms),
                ("over_tolerance_fraction", c.over_tolerance_fraction),
            ] {
                kv.push((format!("solver.residual.{name}.{stat}"), format!("{v:.3e}")));
            }
        }
        kv
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::solver::Residuals;

    fn step(max: f64, sum_sq: f64, contacts: u64, converged: bool) -> StepRecord {
        let residual = Residuals {
            normal: Residual {
                max_sq_m2_s2: max * max,
                sum_sq_m2_s2: sum_sq,
                over_tolerance: 1,
            },
            ..Default::default()
        };
        StepRecord {
            pair_contacts: contacts,
            sweeps: if converged { 3 } else { 8 },
            converged,
            residual: Some(residual),
            ..Default::default()
        }
    }

    #[test]
    fn figures_are_fractions_of_the_speed_scale_and_windows_subtract() {
        let mut t = ConvergenceTotals::default();
        // 2 m/s flow: residuals 0.02 and 0.01 m/s are 1 % and 0.5 %.
        t.observe(&step(0.02, 4.0e-4, 4, false), 2.0);
        let first = t;
        t.observe(&step(0.01, 2.5e-5, 1, true), 2.0);
        let r = t.report();
        assert_eq!(r.steps, 2);
        assert_eq!(r.at_sweep_cap_fraction, 0.5);
        assert_eq!(r.mean_sweeps, 5.5);
        assert!((r.normal.max - 0.01).abs() < 1e-15);
        assert!((r.normal.mean_max - 0.0075).abs() < 1e-15);
        // Per step RMS 0.5 % and 0.25 %: over the steps sqrt((0.25 + 0.0625) / 2) %.
        let rms = ((0.005f64.powi(2) + 0.0025f64.powi(2)) / 2.0).sqrt();
        assert!((r.normal.rms - rms).abs() < 1e-15);
        // One contact over the tolerance in each step: 2 of 5.
        assert!((r.normal.over_tolerance_fraction - 0.4).abs() < 1e-15);
        // A window is the steps since; totals restarted by a reset are all window.
        assert_eq!(first.since(&t), first);
        let window = t.since(&first).report();
        assert_eq!((window.steps, window.at_sweep_cap_fraction), (1, 0.0));
        assert!((window.normal.mean_max - 0.005).abs() < 1e-15);
        assert_eq!(r.cone, ConditionReport::default());
        let keys: Vec<String> = r.key_values().into_iter().map(|(k, _)| k).collect();
        assert!(keys.contains(&"solver.residual.slip.rms".to_string()));
        assert!(keys.contains(&"solver.at_sweep_cap_fraction".to_string()));
    }

    #[test]
    fn steps_without_residuals_count_for_the_sweeps_only() {
        let mut t = ConvergenceTotals::default();
        t.observe(&step(0.02, 4.0e-4, 4, false), 2.0);
        t.observe(
            &StepRecord {
                residual: None,
                ..step(0.5, 1.0, 4, true)
            },
            2.0,
        );
        // Nothing moves: no scale to measure the residuals against.
        t.observe(&step(0.5, 1.0, 4, true), 0.0);
        let r = t.report();
        assert_eq!((r.steps, r.residual_steps), (3, 1));
        assert!((r.at_sweep_cap_fraction - 1.0 / 3.0).abs() < 1e-15);
        assert!((r.normal.mean_max - 0.01).abs() < 1e-15);
        assert!(r.normal.max.is_finite());
    }
}
