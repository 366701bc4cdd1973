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

/// A calibration of `scene` under load control with laws written down by hand (roughly the
/// paper cell's magnitudes), for the surrogate's tests. `noise` scales every spread.
pub fn known_calibration(scene: &Scene, noise: f64) -> twin::surrogate::Calibration {
    use twin::surrogate::*;
    let law = |c: &[f64], gravity: f64| Law {
        coefficients: c.to_vec(),
        gravity,
    };
    let stated = StatedError {
        relative: 0.05,
        absolute: 0.0,
        basis: ErrorBasis::FitPoints,
        points: 9,
    };
    let fit = ChannelFit {
        points: 9,
        parameters: 3,
        chi2_per_dof: Some(1.0),
        max_abs_z: 1.0,
        max_relative_residual: 0.01,
    };
    // (channel, mean law, gravity, sd, correlation time x U / D, lag, overshoot)
    type Row<'a> = (Channel, &'a [f64], f64, f64, f64, f64, f64);
    let table: [Row; 10] = [
        (
            Channel::FilmThickness,
            &[5.2, 0.25, 0.05],
            0.0,
            0.01,
            20.0,
            0.0,
            0.0,
        ),
        (Channel::BottomNormal, &[1.0], 3.0, 0.3, 0.05, 0.0, 0.5),
        (
            Channel::BottomShear,
            &[0.35, 0.04, -0.01],
            0.0,
            0.2,
            0.05,
            0.0,
            1.5,
        ),
        (Channel::TopNormal, &[1.0], 0.0, 0.25, 0.5, 0.0, 0.0),
        (Channel::TopShear, &[0.33, 0.04], 0.0, 0.2, 0.5, 3e-4, 2.0),
        (Channel::InnerNormal, &[0.6, 0.02], 0.0, 0.2, 0.05, 0.0, 0.0),
        (Channel::InnerShear, &[0.2], 0.0, 0.2, 0.05, 0.0, 0.0),
        (Channel::OuterNormal, &[0.9, 0.03], 0.0, 0.2, 0.05, 0.0, 0.0),
        (Channel::OuterShear, &[0.25], 0.0, 0.2, 0.05, 0.0, 0.0),
        (
            Channel::GranularTemperature,
            &[0.02, 0.01],
            0.0,
            0.005,
            2.0,
            1e-3,
            0.0,
        ),
    ];
    let channels = table
        .iter()
        .map(
            |&(channel, mean, gravity, sd, corr, lag_s, overshoot)| ChannelCalibration {
                channel,
                mean: law(mean, gravity),
                sd: (noise > 0.0).then(|| law(&[(sd * noise).ln()], 0.0)),
                correlation: Some(law(&[corr.ln()], 0.0)),
                lag_s,
                overshoot,
                fit: fit.clone(),
                stated_error: stated.clone(),
            },
        )
        .collect();
    Calibration {
        name: "known".into(),
        provenance: Provenance {
            scene: scene.name.clone(),
            scene_hash: scene.calibration_hash(),
            physics_hash: "test".into(),
            ..Provenance::default()
        },
        control: Control::LoadControl,
        similarity: Similarity {
            bead_diameter_m: scene.beads.diameter_m,
            bead_density_kg_m3: scene.beads.density_kg_m3,
            gravity_m_s2: 9.81,
            x_ref: 0.3,
        },
        block_s: scene.measure.block_s,
        envelope: CalibratedEnvelope {
            speed_m_s: [1.0, 3.0],
            load_pa: Some([2500.0, 10000.0]),
        },
        transient: Transient {
            dilation_time_s: Some(0.010),
            compaction_time_s: Some(0.020),
        },
        channels,
    }
}

/// `scene` at another operating point.
pub fn at(scene: &Scene, speed_m_s: f64, load_pa: f64) -> Scene {
    let sets = [
        format!("drive.speed_m_s={speed_m_s}"),
        format!("drive.load_pa={load_pa}"),
    ];
    let overrides: Vec<Override> = sets.iter().map(|s| s.parse().unwrap()).collect();
    scene.with_overrides(&overrides).unwrap()
}
