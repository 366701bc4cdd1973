//! The fully periodic box against kinetic theory: conservation for elastic frictionless
//! beads (at solid fraction 0.3, and dense at 0.5 with chained impacts), the Enskog
//! collision frequency and Carnahan-Starling pressure at solid fraction 0.3 (which catches
//! missed collisions), the dense gas's pressure and its first-order step error at 0.5, and
//! Haff's cooling law for e < 1.

mod common;

use common::*;
use glam::DVec3;
use twin::Twin;

const PI: f64 = std::f64::consts::PI;

/// Granular temperature from the total kinetic energy (no mean flow in the box).
fn temperature(twin: &Twin) -> f64 {
    let b = twin.beads();
    let n = b.len() as f64;
    let mean: DVec3 = b.velocity_m_s.iter().copied().sum::<DVec3>() / n;
    b.velocity_m_s
        .iter()
        .map(|v| (*v - mean).length_squared())
        .sum::<f64>()
        / (3.0 * n)
}

fn carnahan_starling(phi: f64) -> f64 {
    (1.0 - 0.5 * phi) / (1.0 - phi).powi(3)
}

/// Enskog collision frequency per bead: 4 n sigma^2 g0 sqrt(pi T).
fn enskog_frequency(number_density: f64, d: f64, phi: f64, t: f64) -> f64 {
    4.0 * number_density * d * d * carnahan_starling(phi) * (PI * t).sqrt()
}

/// Number density and solid fraction of the box's beads.
fn density(s: &twin::Scene, twin: &Twin) -> (f64, f64) {
    let volume = s.cell.length_m * s.cell.width_m * s.cell.gap_m;
    let n = twin.particle_count() as f64 / volume;
    (n, n * PI / 6.0 * s.beads.diameter_m.powi(3))
}

fn box_scene(sets: &[&str]) -> twin::Scene {
    let mut all = vec![
        "time.step_s=2e-6",
        "measure.block_s=1e-4",
        "measure.sample_s=1e-3",
    ];
    all.extend_from_slice(sets);
    scene("periodic_box.toml", &all)
}

#[test]
fn elastic_frictionless_box_conserves_momentum_and_energy() {
    // Energy: binary impacts are exact to round-off; the rare three-body encounters within
    // one step are resolved approximately. What they cost is a rare-event sum, so it is
    // averaged over beds: over 24 seeds it is 0.3 % (standard deviation 0.17 % per bed, so
    // one bed against 0.3 % fails about one seed in two; means of 8 beds span 0.21 to
    // 0.44 %), the same before and after the drift-relative Verlet test. Stated bound: 0.6 %
    // on the mean of the first 8 seeds.
    let seeds = 1..=8u64;
    let mut drift_sum = 0.0;
    for seed in seeds.clone() {
        let seed = format!("seed={seed}");
        let s = box_scene(&[seed.as_str()]);
        let mut twin = Twin::new(&s).unwrap();
        // The packing leaves touching clusters; their first, simultaneous impacts are
        // resolved by Poisson restitution, which is not energy-exact for clusters. Let the
        // gas form.
        twin.advance(500);
        let m = twin.material().mass_kg;
        let p0 = twin.beads().momentum_kg_m_s(twin.material());
        let e0 = twin.beads().kinetic_energy_j(twin.material());
        twin.advance(5000);
        let p1 = twin.beads().momentum_kg_m_s(twin.material());
        let e1 = twin.beads().kinetic_energy_j(twin.material());
        let summary = twin.summary();
        assert!(
            summary.collision_frequency_hz > 100.0,
            "the beads must collide: {}",
            summary.collision_frequency_hz
        );
        // Momentum: round-off of the sum of per-bead momenta, in every bed.
        let scale = m * 0.1 * (twin.particle_count() as f64).sqrt();
        assert!(
            (p1 - p0).length() < 1e-12 * scale,
            "{seed}: momentum drift {}",
            (p1 - p0).length()
        );
        drift_sum += (e1 - e0) / e0;
    }
    let mean = drift_sum / seeds.count() as f64;
    assert!(mean.abs() < 6e-3, "mean kinetic energy drift {mean:e}");
}

/// Relative change of the kinetic energy of the elastic box at solid fraction 0.5, over
/// 0.02 s at a 5 us step (about 100 collisions a bead), after 1 ms for the packing's
/// touching clusters to part.
fn dense_elastic_energy_drift(sets: &[&str]) -> f64 {
    let mut all = vec![
        "beads.solid_fraction=0.5",
        "time.step_s=5e-6",
        "contact.solver_iterations=512",
        "contact.solver_tolerance=5e-7",
    ];
    all.extend_from_slice(sets);
    let mut twin = Twin::new(&box_scene(&all)).unwrap();
    twin.advance(200);
    let e0 = twin.beads().kinetic_energy_j(twin.material());
    twin.advance(4000);
    let e1 = twin.beads().kinetic_energy_j(twin.material());
    assert!(twin.summary().collision_frequency_hz > 2000.0);
    (e1 - e0) / e0
}

#[test]
fn a_dense_elastic_gas_keeps_its_energy_when_chained_impacts_rebound() {
    // At solid fraction 0.5 a bead struck within a step often strikes the next one within
    // the same step. With one restitution round that second contact only closes its gap
    // and stops: plastic, even at e = 1. Measured (this box, converged solve): one round
    // loses 17 % of the kinetic energy in these 0.02 s; four rounds, 4.5e-8.
    let chained = dense_elastic_energy_drift(&["contact.restitution_rounds=4"]);
    assert!(
        chained.abs() < 1e-3,
        "chained impacts: energy drift {chained:e}"
    );
    let plastic = dense_elastic_energy_drift(&[]);
    assert!(plastic < -0.05, "one round: energy drift {plastic:e}");
}

/// What the dense gas run measured, over 10 ms after a 2 ms warm-up.
struct DenseGas {
    /// Collisional pressure over Carnahan-Starling's 4 phi g0 n m T.
    pressure_ratio: f64,
    temperature_m2_s2: f64,
    solid_fraction: f64,
    diameter_m: f64,
}

/// The dense elastic gas (solid fraction 0.5, rms bead speed about 1 m/s, chained impacts,
/// a tight converged solve) at step `step_s`.
fn dense_gas(step_s: f64) -> DenseGas {
    let step = format!("time.step_s={step_s}");
    let s = box_scene(&[
        "beads.solid_fraction=0.5",
        "init.speed_sd_m_s=1.0",
        step.as_str(),
        "measure.block_s=5e-5",
        "measure.warmup_s=0.002",
        "contact.restitution_rounds=4",
        "contact.solver_iterations=512",
        "contact.solver_tolerance=5e-6",
    ]);
    let mut twin = Twin::new(&s).unwrap();
    twin.advance((0.012 / step_s).round() as u64);
    let summary = twin.summary();
    let (n, phi) = density(&s, &twin);
    let t = summary.granular_temperature_m2_s2.mean;
    let expected = 4.0 * phi * carnahan_starling(phi) * n * s.bead_mass_kg() * t;
    DenseGas {
        pressure_ratio: summary.collisional_pressure_pa / expected,
        temperature_m2_s2: t,
        solid_fraction: phi,
        diameter_m: s.beads.diameter_m,
    }
}

#[test]
fn the_dense_gas_pressure_has_the_step_error_of_collisions_taken_at_the_start_of_the_step() {
    // Dense known limit: at 0.5 us the pressure is Carnahan-Starling's within 4 % (measured
    // +2.7 %; seeds 1 and 2: +2.3, +2.8 %).
    let fine = dense_gas(5e-7);
    let ratio = fine.pressure_ratio;
    assert!(
        (ratio - 1.0).abs() < 0.04,
        "0.5 us: pressure / CS = {ratio}"
    );
    // The solver resolves an impact at the start of the step, where the pair still has a
    // gap (uniform up to its closing speed times the step): the gas behaves as spheres
    // larger by the mean such gap, sqrt(pi T) dt / 2 for the collision-weighted closing
    // speed. With phi_eff = phi (1 + delta)^3 the pressure grows by
    // 3 (1 + phi g0' / g0) delta = 11.0 delta at phi = 0.5. That first-order error is the
    // step error of the sheared cells too (the fixed gap's stresses: +9 % at 5 us).
    // Measured: +6.2 % from 0.5 to 5 us (pressure / CS 1.027 and 1.091), predicted +5.5 %.
    let coarse = dense_gas(5e-6);
    let phi = fine.solid_fraction;
    let dlng0 = -1.0 / (2.0 - phi) + 3.0 / (1.0 - phi);
    let sensitivity = 3.0 * (1.0 + phi * dlng0);
    let delta = (PI * fine.temperature_m2_s2).sqrt() * (5e-6 - 5e-7) / (2.0 * fine.diameter_m);
    let predicted = sensitivity * delta;
    let measured = coarse.pressure_ratio / fine.pressure_ratio - 1.0;
    assert!(
        (0.6..1.5).contains(&(measured / predicted)),
        "pressure excess from 0.5 to 5 us: {measured} (predicted {predicted})"
    );
}

#[test]
fn collision_frequency_and_pressure_match_enskog() {
    let s = box_scene(&["measure.warmup_s=0.005"]);
    let mut twin = Twin::new(&s).unwrap();
    twin.advance(30_000);
    let summary = twin.summary();
    let d = s.beads.diameter_m;
    let (n, phi) = density(&s, &twin);
    let t = temperature(&twin);
    let omega = enskog_frequency(n, d, phi, t);
    let ratio = summary.collision_frequency_hz / omega;
    assert!(
        (ratio - 1.0).abs() < 0.04,
        "collision frequency {} vs Enskog {omega} (ratio {ratio})",
        summary.collision_frequency_hz
    );
    // Collisional pressure of elastic hard spheres: 4 phi g0 n m T.
    let m = s.bead_mass_kg();
    let expected = 4.0 * phi * carnahan_starling(phi) * n * m * t;
    let ratio = summary.collisional_pressure_pa / expected;
    assert!(
        (ratio - 1.0).abs() < 0.04,
        "collisional pressure {} vs {expected} (ratio {ratio})",
        summary.collisional_pressure_pa
    );
}

#[test]
fn inelastic_box_cools_by_haffs_law() {
    let e: f64 = 0.9;
    let s = box_scene(&["contact.restitution_bead=0.9"]);
    let mut twin = Twin::new(&s).unwrap();
    let d = s.beads.diameter_m;
    let (n, phi) = density(&s, &twin);
    let t0 = temperature(&twin);
    // T(t) = T0 / (1 + t / tau)^2, 1 / tau = (1 - e^2) omega_E(T0) / 6.
    let tau = 6.0 / ((1.0 - e * e) * enskog_frequency(n, d, phi, t0));
    let mut worst: f64 = 0.0;
    for k in 1..=5 {
        // Out to t = 1.5 tau, where T has fallen to 0.16 T0, still homogeneous in this box.
        let target_s = 0.3 * tau * k as f64;
        let steps = (target_s / s.time.step_s) as u64 - twin.step_count();
        twin.advance(steps);
        let law = t0 / (1.0 + twin.time_s() / tau).powi(2);
        worst = worst.max((temperature(&twin) / law - 1.0).abs());
    }
    assert!(
        worst < 0.06,
        "temperature departs from Haff's law by {:.1} %",
        100.0 * worst
    );
}
