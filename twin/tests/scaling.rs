//! Rigid frictional inelastic spheres in a fixed gap without gravity have no time scale of
//! their own: at twice every speed, with half the step, the run is the same run twice as
//! fast. Wall stresses are four times larger and the normalised profiles the same, to
//! round-off. This holds only if the solver carries no speed or time scale of its own
//! (its thresholds are fractions of the flow's speed scale). The curvature force
//! `u^2 / r` scales as the square of the speeds too, so it stays on.

mod common;

use common::*;
use twin::{RunSummary, Twin};

const STEPS: u64 = 3000;

/// The fixed-gap cell, cut to 6 x 6 mm, with gravity off, at `factor` x every speed and
/// 1 / `factor` x every time (step, averaging block, sample, warm-up).
fn run(factor: f64) -> (Twin, RunSummary) {
    let speeds = [
        format!("drive.speed_m_s={}", 1.4 * factor),
        format!("init.speed_sd_m_s={}", 0.05 * factor),
        format!("init.compression_speed_m_s={}", 0.2 * factor),
    ];
    let times = [
        format!("time.step_s={:e}", 2e-6 / factor),
        format!("measure.block_s={:e}", 5e-5 / factor),
        format!("measure.sample_s={:e}", 1e-3 / factor),
        format!("measure.warmup_s={:e}", 1e-3 / factor),
    ];
    let mut sets = vec![
        "cell.length_m=6e-3",
        "cell.width_m=6e-3",
        "effects.gravity=false",
    ];
    sets.extend(speeds.iter().chain(&times).map(String::as_str));
    let s = scene("fixed_gap.toml", &sets);
    assert!(s.effects.centripetal.is_on() && s.effects.bead_friction.is_on());
    let mut twin = Twin::new(&s).unwrap();
    twin.advance(STEPS);
    let summary = twin.summary();
    (twin, summary)
}

/// Largest relative difference between `a * factor` and `b`, element by element.
fn worst(a: &[f64], b: &[f64], factor: f64) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = a.iter().map(|x| (x * factor).abs()).fold(0.0, f64::max);
    a.iter()
        .zip(b)
        .map(|(x, y)| (x * factor - y).abs() / scale)
        .fold(0.0, f64::max)
}

#[test]
fn twice_the_speed_at_half_the_step_is_the_same_run_twice_as_fast() {
    let (slow_twin, slow) = run(1.0);
    let (fast_twin, fast) = run(2.0);
    assert_eq!(fast.steps, slow.steps);

    // Positions the same, velocities twice: the same trajectory (beads in id order).
    let (a, b) = (slow_twin.state().beads, fast_twin.state().beads);
    let position: Vec<f64> = a.position_m.iter().flat_map(|p| p.to_array()).collect();
    let position_fast: Vec<f64> = b.position_m.iter().flat_map(|p| p.to_array()).collect();
    let velocity: Vec<f64> = a.velocity_m_s.iter().flat_map(|p| p.to_array()).collect();
    let velocity_fast: Vec<f64> = b.velocity_m_s.iter().flat_map(|p| p.to_array()).collect();
    // Scaling by a power of two is exact in floating point, so the runs agree bit for bit
    // today; the bound allows round-off from a reordered sum.
    let round_off = 1e-12;
    assert!(worst(&position, &position_fast, 1.0) <= round_off);
    assert!(worst(&velocity, &velocity_fast, 2.0) <= round_off);

    // Every wall's normal and shear stress: four times.
    let walls = |s: &RunSummary| {
        let n = &s.normal_stress_pa;
        let t = &s.shear_stress_pa;
        let side = |w: &twin::pipeline::WallSummary| [w.inner.unwrap().mean, w.outer.unwrap().mean];
        let mut v = vec![n.bottom.mean, n.top.mean, t.bottom.mean, t.top.mean];
        v.extend(side(n));
        v.extend(side(t));
        v
    };
    let stress = worst(&walls(&slow), &walls(&fast), 4.0);
    assert!(
        stress <= round_off,
        "stresses {:?} and {:?}: worst {stress:e}",
        walls(&slow),
        walls(&fast)
    );
    assert!(
        slow.normal_stress_pa.top.mean > 100.0,
        "the lid carries load"
    );

    // The solver converges the same way: residuals are fractions of the speed scale, the
    // sweeps stop at the same relative tolerance (and both runs hit the cap on the same
    // steps), so the convergence figures agree exactly.
    let (c, d) = (&slow.solver.convergence, &fast.solver.convergence);
    assert_eq!(c, d, "convergence at 1x and 2x");
    assert!(c.residual_steps > 0 && c.normal.rms > 0.0, "{c:?}");

    // Profiles across the gap: solid fraction the same, velocity twice, temperature 4x.
    let (p, q) = (&slow.profiles, &fast.profiles);
    assert!(worst(&p.solid_fraction, &q.solid_fraction, 1.0) <= round_off);
    assert!(worst(&p.velocity_m_s, &q.velocity_m_s, 2.0) <= round_off);
    let t = worst(
        &p.granular_temperature_m2_s2,
        &q.granular_temperature_m2_s2,
        4.0,
    );
    assert!(t <= round_off, "temperature profile: worst {t:e}");
}
