//! The `sheartwin simulate` command line as a user meets it: bad input gets a clear error
//! (exit status 2) naming the field, value and allowed range; a good run writes the JSON
//! summary; checkpoints round-trip.

mod common;

use std::path::PathBuf;

use common::{sheartwin, stderr};

fn scratch(name: &str) -> PathBuf {
    common::scratch("cli", name)
}

/// The command is refused as bad input (exit status 2) with each of `needles` in its message.
fn assert_refused(args: &[&str], needles: &[&str]) {
    common::assert_refused(&sheartwin(args), needles);
}

#[test]
fn out_of_range_scene_value_names_field_value_and_range() {
    let file = scratch("bad.toml");
    std::fs::write(&file, "[contact]\nrestitution_bead = 1.7\n").unwrap();
    let path = file.to_str().unwrap();
    assert_refused(
        &["simulate", "--scene", path, "--sim-time", "0.001"],
        &["contact.restitution_bead", "1.7", "[0, 1]"],
    );
}

#[test]
fn unknown_scene_key_is_an_error() {
    let file = scratch("typo.toml");
    std::fs::write(&file, "[drive]\nspeed = 2.0\n").unwrap();
    let path = file.to_str().unwrap();
    assert_refused(
        &["simulate", "--scene", path, "--sim-time", "0.001"],
        &["unknown field `speed`"],
    );
}

#[test]
fn unknown_override_path_is_an_error() {
    assert_refused(
        &[
            "simulate",
            "--scene",
            "scenes/small.toml",
            "--set",
            "drive.sped_m_s=2",
            "--sim-time",
            "0.001",
        ],
        &["drive.sped_m_s", "speed_m_s"],
    );
}

#[test]
fn simulate_writes_the_summary_and_checkpoints_round_trip() {
    let json = scratch("summary.json");
    let state = scratch("state.json");
    let o = sheartwin(&[
        "simulate",
        "--scene",
        "scenes/small.toml",
        "--sim-time",
        "0.002",
        "--set",
        "drive.speed_m_s=2.8",
        "--json",
        json.to_str().unwrap(),
        "--save-state",
        state.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for key in [
        "particles",
        "steps",
        "sim_time_s",
        "wall_time_s",
        "particle_steps_per_s",
        "real_time_factor",
        "film_thickness_m",
        "load_n",
        "torque_n_m",
        "solid_fraction",
        "granular_temperature_m2_s2",
    ] {
        assert!(s.get(key).is_some(), "missing {key}");
    }
    for stress in ["normal_stress_pa", "shear_stress_pa"] {
        for wall in ["bottom", "top"] {
            assert!(
                s[stress][wall]["mean"].is_f64() && s[stress][wall]["sd"].is_f64(),
                "{stress}.{wall}"
            );
        }
    }
    for profile in [
        "y_m",
        "solid_fraction",
        "velocity_m_s",
        "granular_temperature_m2_s2",
    ] {
        assert_eq!(
            s["profiles"][profile].as_array().unwrap().len(),
            24,
            "profiles.{profile}"
        );
    }
    assert_eq!(s["steps"], 1000);
    assert_eq!(s["trough_speed_m_s"], 2.8);
    // The solver's convergence: residuals as fractions of the speed scale, on every 8th step.
    let c = &s["solver"]["convergence"];
    assert_eq!(c["steps"], 1000);
    assert_eq!(c["residual_steps"], 125);
    assert!((0.0..=1.0).contains(&c["at_sweep_cap_fraction"].as_f64().unwrap()));
    for condition in ["normal", "cone", "slip"] {
        for stat in ["max", "mean_max", "rms", "over_tolerance_fraction"] {
            let v = c[condition][stat].as_f64();
            assert!(
                v.is_some_and(|v| v >= 0.0),
                "solver.convergence.{condition}.{stat}"
            );
        }
    }
    assert!(s["normal_stress_pa"]["bottom"]["mean"].as_f64().unwrap() > 0.0);

    // The checkpoint continues where it stopped.
    let o = sheartwin(&[
        "simulate",
        "--scene",
        "scenes/small.toml",
        "--load-state",
        state.to_str().unwrap(),
        "--sim-time",
        "0.001",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(s["steps"], 1500);
    assert_eq!(
        s["trough_speed_m_s"], 2.8,
        "the setpoint travels with the state"
    );

    // A speed or load named by --set is the operating point asked for: it wins over the
    // checkpoint's (it was silently ignored before).
    let o = sheartwin(&[
        "simulate",
        "--scene",
        "scenes/small.toml",
        "--load-state",
        state.to_str().unwrap(),
        "--set",
        "drive.speed_m_s=0.4",
        "--set",
        "drive.load_pa=2500",
        "--sim-time",
        "0.001",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(s["steps"], 1500);
    assert_eq!(s["trough_speed_m_s"], 0.4);
    assert_eq!(s["load_setpoint_pa"], 2500.0);

    // A checkpoint of another scene is refused with a reason.
    let state = state.to_str().unwrap();
    assert_refused(
        &["simulate", "--load-state", state, "--sim-time", "0.001"],
        &["beads"],
    );
}

#[test]
fn a_file_that_is_not_a_state_is_refused() {
    let file = scratch("garbage.json");
    std::fs::write(&file, "{\"hello\": 1}").unwrap();
    let path = file.to_str().unwrap();
    assert_refused(
        &[
            "simulate",
            "--scene",
            "scenes/small.toml",
            "--load-state",
            path,
            "--sim-time",
            "0.001",
        ],
        &["not a sheartwin state"],
    );
}

#[test]
fn a_sim_time_that_runs_nothing_or_never_ends_is_refused() {
    for (value, needle) in [
        ("1e-300", "nothing would run"),
        ("1e300", "(0, 1e8]"),
        ("0", "(0, 1e8]"),
    ] {
        assert_refused(
            &[
                "simulate",
                "--scene",
                "scenes/small.toml",
                "--tier",
                "continuum",
                "--sim-time",
                value,
            ],
            &["--sim-time", needle],
        );
    }
    // `record` likewise: an empty log is no recording.
    let log = scratch("nothing.mcap");
    assert_refused(
        &[
            "record",
            "--scene",
            "scenes/small.toml",
            "--sim-time",
            "1e-9",
            "--mcap",
            log.to_str().unwrap(),
        ],
        &["--sim-time 1e-9", "nothing would run"],
    );
    assert!(!log.exists());
}
