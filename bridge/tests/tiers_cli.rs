//! Fidelity tiers on the command line and the committed tier table: every tier runs behind
//! `--tier`, the table matches the scenes it names (a stale row fails here, not in a user's
//! hands), `auto` picks only what holds real time, and a tier that cannot run a scene says
//! why (exit status 2).

mod common;

use bridge::tiers::{TierArgs, TierName, TierTable};
use common::{repo, sheartwin, stderr};
use twin::Scene;

fn scene(name: &str) -> Scene {
    let text = std::fs::read_to_string(repo().join(format!("scenes/{name}.toml"))).unwrap();
    Scene::from_toml(&text).unwrap()
}

#[test]
fn every_row_of_the_table_matches_its_scene_and_every_tier_in_it_builds() {
    let table = TierTable::committed().unwrap();
    assert!(!table.scenes.is_empty());
    for row in &table.scenes {
        let scene = scene(&row.name);
        assert_eq!(
            row.hash,
            scene.calibration_hash(),
            "scenes/tiers.toml: the row of `{}` was measured on another scene (or physics \
             settings); measure it again",
            row.name
        );
        for entry in &row.tiers {
            let name = match entry.name.as_str() {
                "reference" => TierName::Reference,
                "live" => TierName::Live,
                "surrogate" => TierName::Surrogate,
                "continuum" => TierName::Continuum,
                other => panic!("unknown tier {other} in the row of {}", row.name),
            };
            let rtf = table.real_time_factor(&scene, &entry.name);
            assert!(
                rtf.is_some_and(|r| r > 0.0),
                "{} on {}",
                entry.name,
                row.name
            );
            if name == TierName::Reference {
                continue; // packing the paper bed is not a unit test
            }
            let args = TierArgs {
                tier: Some(name),
                calibration: None,
            };
            let (engine, choice) = args
                .engine(&scene, TierName::Reference, None)
                .unwrap_or_else(|e| panic!("{} on {}: {e}", entry.name, row.name));
            assert_eq!(engine.identity().tier, entry.name);
            assert_eq!(choice.real_time_factor, rtf);
            assert!(
                !choice.stated_error.is_empty(),
                "{} on {}: no stated error",
                entry.name,
                row.name
            );
        }
    }
}

#[test]
fn auto_takes_the_most_accurate_tier_that_holds_real_time() {
    let table = TierTable::committed().unwrap();
    for row in &table.scenes {
        let scene = scene(&row.name);
        let args = TierArgs::default();
        let (_, choice) = args.engine(&scene, TierName::Auto, None).unwrap();
        let rtf = choice.real_time_factor.unwrap();
        assert!(rtf >= table.headroom, "{}: auto chose {rtf} x", row.name);
        // The reference, when it holds real time, is never passed over.
        let reference = table.real_time_factor(&scene, "reference");
        if reference.is_some_and(|r| r >= table.headroom) {
            assert_eq!(choice.name(), "reference");
        }
        // Nothing more accurate (a smaller largest stated error) that also holds was left.
        let worst = |e: &std::collections::BTreeMap<String, f64>| {
            e.values().copied().fold(0.0_f64, f64::max)
        };
        for entry in &row.tiers {
            if entry.name == "reference" || entry.name == choice.name() {
                continue;
            }
            let holds = table
                .real_time_factor(&scene, &entry.name)
                .is_some_and(|r| r >= table.headroom);
            let better = !entry.stated_error.is_empty()
                && worst(&entry.stated_error) < worst(&choice.stated_error);
            assert!(
                !(holds && better),
                "{}: auto chose {} over {}, which holds and states less error",
                row.name,
                choice.name(),
                entry.name
            );
        }
    }
}

#[test]
fn simulate_runs_every_model_tier_and_says_which() {
    for tier in ["continuum", "surrogate"] {
        let o = sheartwin(&[
            "simulate",
            "--scene",
            "scenes/small.toml",
            "--tier",
            tier,
            "--sim-time",
            "0.05",
        ]);
        let text = stderr(&o);
        assert!(o.status.success(), "{tier}: {text}");
        assert!(text.contains(&format!("on the {tier} tier")), "{text}");
        assert!(text.contains("stresses bottom"), "{text}");
    }
}

#[test]
fn a_tier_that_cannot_run_the_scene_says_why() {
    common::assert_refused(
        &sheartwin(&[
            "simulate",
            "--scene",
            "scenes/jammed.toml",
            "--tier",
            "surrogate",
        ]),
        &[
            "no committed calibration for scene `jammed`",
            "--calibration",
        ],
    );
    common::assert_refused(
        &sheartwin(&[
            "simulate",
            "--scene",
            "scenes/jammed.toml",
            "--tier",
            "live",
        ]),
        &["no live setting for scene `jammed`"],
    );
    let bad = common::scratch("tiers", "not_a_calibration.json");
    std::fs::write(&bad, "{}").unwrap();
    common::assert_refused(
        &sheartwin(&[
            "simulate",
            "--scene",
            "scenes/small.toml",
            "--tier",
            "surrogate",
            "--calibration",
            common::path_str(&bad),
        ]),
        &["not a surrogate calibration"],
    );
}
