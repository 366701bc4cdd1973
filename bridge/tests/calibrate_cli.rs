//! `sheartwin calibrate` end to end on a tiny budget: from a prepared bed (`--load-state`),
//! a surrogate calibration is fitted, written with its provenance, and runs as a tier.

mod common;

use common::{path_str, scratch, sheartwin, stderr};

#[test]
fn a_calibration_from_a_prepared_bed_fits_and_runs_as_the_surrogate_tier() {
    let bed = scratch("calibrate", "bed.json");
    let o = sheartwin(&[
        "simulate",
        "--scene",
        "scenes/small.toml",
        "--sim-time",
        "0.02",
        "--save-state",
        path_str(&bed),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));

    let out = scratch("calibrate", "tiny.json");
    let report = scratch("calibrate", "tiny.report.json");
    let o = sheartwin(&[
        "calibrate",
        "--scene",
        "scenes/small.toml",
        "--load-state",
        path_str(&bed),
        "--speeds",
        "1.4,2.0,2.8",
        "--loads",
        "5000",
        "--held-out",
        "1.7:5000",
        "--steps",
        "1.4:5000>2.8:5000",
        "--step-runs",
        "2",
        "--ensemble-spacing-s",
        "0.002",
        "--warmup-s",
        "0.01",
        "--window-s",
        "0.01",
        "--after-step-s",
        "0.008",
        "--out",
        path_str(&out),
        "--report",
        path_str(&report),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let calibration: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let provenance = &calibration["provenance"];
    assert_eq!(provenance["scene"], "small");
    assert!(
        provenance["made_by"]
            .as_str()
            .unwrap()
            .contains("--load-state"),
        "{provenance}"
    );
    assert_eq!(
        provenance["runs"].as_array().unwrap().len(),
        3,
        "{provenance}"
    );
    assert_eq!(provenance["held_out"][0], "U1.7_P5000");
    assert_eq!(calibration["envelope"]["speed_m_s"][0], 1.4);
    assert_eq!(calibration["envelope"]["speed_m_s"][1], 2.8);
    assert!(provenance["cpu_budget_s"].as_f64().unwrap() > 0.0);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert!(
        report["fit"]["steps"]
            .as_array()
            .is_some_and(|s| !s.is_empty()),
        "{report}"
    );

    // The calibration runs as the surrogate tier of the scene it was made for.
    let o = sheartwin(&[
        "simulate",
        "--scene",
        "scenes/small.toml",
        "--tier",
        "surrogate",
        "--calibration",
        path_str(&out),
        "--set",
        "drive.speed_m_s=2.0",
        "--sim-time",
        "0.05",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("on the surrogate tier"),
        "{}",
        stderr(&o)
    );
}
