//! Helpers shared by the physics tests.
#![allow(dead_code)]

use glam::DVec3;
use twin::dynamics::{Beads, Lid, LidDynamics};
use twin::scene::Override;
use twin::{Scene, Twin, TwinState};

/// A scene file from `scenes/` with overrides.
pub fn scene(file: &str, sets: &[&str]) -> Scene {
    let path = format!("{}/../scenes/{file}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let base = Scene::from_toml(&text).unwrap_or_else(|e| panic!("{path}: {e}"));
    let overrides: Vec<Override> = sets.iter().map(|s| s.parse().unwrap()).collect();
    base.with_overrides(&overrides)
        .unwrap_or_else(|e| panic!("{sets:?}: {e}"))
}

/// A twin holding exactly the given beads (positions, velocities, spins).
pub fn twin_with(scene: &Scene, beads: &[(DVec3, DVec3, DVec3)]) -> Twin {
    let lid = (scene.cell.boundary == twin::scene::Boundary::Walls).then_some(Lid {
        height_m: scene.cell.gap_m,
        velocity_m_s: 0.0,
        dynamics: LidDynamics::Fixed,
        filtered_force_n: 0.0,
        max_height_m: scene.cell.gap_m,
    });
    let state = TwinState {
        steps: 0,
        time_s: None,
        step_s: None,
        speed_m_s: scene.drive.speed_m_s,
        load_pa: scene.drive.load_pa,
        bead_count: beads.len(),
        diameter_m: scene.beads.diameter_m,
        beads: Beads {
            position_m: beads.iter().map(|b| b.0).collect(),
            velocity_m_s: beads.iter().map(|b| b.1).collect(),
            spin_rad_s: beads.iter().map(|b| b.2).collect(),
            id: (0..beads.len() as u32).collect(),
        },
        lid,
    };
    Twin::from_state(scene, &state).expect("state fits")
}

/// Beads in id order: (position, velocity, spin).
pub fn beads(twin: &Twin) -> Vec<(DVec3, DVec3, DVec3)> {
    let b = twin.beads().by_id();
    (0..b.len())
        .map(|k| (b.position_m[k], b.velocity_m_s[k], b.spin_rad_s[k]))
        .collect()
}

pub fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * a.abs().max(b.abs()).max(1e-300)
}

pub fn assert_vec_close(a: DVec3, b: DVec3, tol: f64, what: &str) {
    let scale = a.length().max(b.length()).max(1e-300);
    assert!((a - b).length() <= tol * scale, "{what}: {a} vs {b}");
}
