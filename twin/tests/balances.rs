//! Momentum and energy balances of the sheared cell close over a window.

mod common;

use common::*;
use twin::Twin;

fn check_balances(sets: &[&str]) {
    let s = scene("small.toml", sets);
    let mut twin = Twin::new(&s).unwrap();
    twin.advance(500); // let the start-up settle, then measure a window
    let before = twin.ledger();
    twin.advance(2000);
    let after = twin.ledger();
    let window = after.since(&before);
    let m = twin.material().mass_kg;

    // x and y momentum: walls + body forces = change of bead momentum.
    let impulse =
        window.wall_impulse_n_s.iter().copied().sum::<glam::DVec3>() + window.body_impulse_n_s;
    let change = window.momentum_end_kg_m_s - window.momentum_start_kg_m_s;
    let scale = impulse.abs().max(change.abs()).max_element().max(m * 1e-3);
    let residual = window.momentum_residual_kg_m_s();
    assert!(
        residual.x.abs() < 1e-9 * scale,
        "x momentum does not close: {residual}, scale {scale:e}"
    );
    assert!(
        residual.y.abs() < 1e-9 * scale,
        "y momentum does not close: {residual}, scale {scale:e}"
    );
    // The floor and side walls drive the beads forward: positive x impulse into the bed.
    assert!(
        window.wall_impulse_n_s[0].x > 0.0,
        "the floor must drag the beads along +x"
    );

    // Energy: wall work + body work = change of kinetic energy + dissipation.
    let work = window.wall_work_j.iter().sum::<f64>() + window.body_work_j;
    let dissipation = window.dissipation();
    let residual = window.energy_residual_j();
    assert!(
        residual.abs() < 1e-9 * work.abs().max(dissipation),
        "energy ledger does not close: {residual:e} of {work:e}"
    );
    assert!(dissipation > 0.0, "collisions dissipate");
    assert!(window.dissipation_normal_j > 0.0);
    assert!(window.dissipation_friction_j > 0.0);
    // No step creates energy in its collisions (beyond round-off of its own size).
    assert!(
        after.min_step_dissipation_j > -1e-9 * dissipation,
        "a step created energy: {:e}",
        after.min_step_dissipation_j
    );
    assert!(twin.warnings().is_empty(), "{:?}", twin.warnings());
}

#[test]
fn servo_lid_cell_balances_close() {
    check_balances(&[]);
}

#[test]
fn inertial_lid_cell_balances_close() {
    check_balances(&["effects.floating_lid.mode=\"inertial\""]);
}

#[test]
fn fixed_gap_cell_balances_close() {
    check_balances(&["effects.floating_lid=false", "beads.solid_fraction=0.45"]);
}
