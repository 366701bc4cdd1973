//! Every tier through the engine interface: setpoints and refusals behave the same on every
//! engine, runs are deterministic, checkpoints round-trip through their envelope and reset
//! returns to the start; and what the continuum tier is (the model's steady values, a lid
//! relaxing with its stated time constant, a resting bed at speed 0).

mod common;

use common::*;
use twin::continuum::engine::ContinuumTier;
use twin::continuum::{ContinuumModel, Posing, RadialDistribution};
use twin::engine::{self, CheckpointFile, Summary};
use twin::setpoint::Refusal;
use twin::{DaqSample, Engine, Scene, Setpoint, SetpointKind, SetpointQueue, Tier, TwinError};

fn tiers(scene: &Scene) -> Vec<Tier> {
    vec![
        Tier::Reference,
        Tier::Surrogate(Box::new(known_calibration(scene, 1.0))),
        Tier::Continuum(Box::new(ContinuumTier::for_scene(scene))),
    ]
}

fn continuum(scene: &Scene) -> Box<dyn Engine> {
    let tier = Tier::Continuum(Box::new(ContinuumTier::for_scene(scene)));
    engine::build(scene, &tier, None).unwrap()
}

fn summary_of(engine: &dyn Engine) -> Box<twin::engine::ModelSummary> {
    match engine.summary() {
        Summary::Model(s) => s,
        Summary::Particles(_) => panic!("a model summary"),
    }
}

#[test]
fn stamped_setpoints_act_at_the_same_time_on_every_engine() {
    let s = scene("small.toml", &[]);
    for tier in tiers(&s) {
        let mut engine = engine::build(&s, &tier, None).unwrap();
        let mut queue = SetpointQueue::default();
        let at = |kind, value, stamp_ns| Setpoint {
            kind,
            value,
            stamp_ns,
        };
        let speed_at = queue
            .submit(at(SetpointKind::Speed, 1.0, 2_499_001), engine.as_ref())
            .unwrap();
        let load_at = queue
            .submit(at(SetpointKind::Load, 8000.0, 3_000_000), engine.as_ref())
            .unwrap();
        assert!((speed_at - 2.5e-3).abs() < 1e-12 && (load_at - 3e-3).abs() < 1e-12);
        let (samples, refusals) = engine::drive_to(engine.as_mut(), &mut queue, 4e-3);
        let name = tier.name();
        assert!(refusals.is_empty(), "{name}: {refusals:?}");
        assert_eq!(samples.len(), 4, "{name}");
        let speeds: Vec<f64> = samples.iter().map(|x| x.trough_speed_m_s).collect();
        assert_eq!(speeds, [2.0, 2.0, 1.5, 1.0], "{name}: a period mean");
        assert_eq!(samples[2].load_setpoint_pa, 5000.0, "{name}");
        assert_eq!(samples[3].load_setpoint_pa, 8000.0, "{name}");
        assert!((samples[3].time_s - 4e-3).abs() < 1e-12, "{name}");
    }
}

#[test]
fn refusals_are_the_same_on_every_engine_and_change_nothing() {
    let s = scene("small.toml", &[]);
    let mut reasons: Vec<Vec<String>> = Vec::new();
    for tier in tiers(&s) {
        let mut engine = engine::build(&s, &tier, None).unwrap();
        let mut queue = SetpointQueue::default();
        let mut these = Vec::new();
        for (kind, value) in [
            (SetpointKind::Speed, f64::NAN),
            (SetpointKind::Speed, -0.1),
            (SetpointKind::Speed, 10.5),
            (SetpointKind::Load, 0.0),
            (SetpointKind::Load, 2.0e5),
        ] {
            let applied = engine.apply(kind, value).unwrap_err();
            let stamp = Setpoint {
                kind,
                value,
                stamp_ns: 1_000_000,
            };
            let queued = queue.submit(stamp, engine.as_ref()).unwrap_err();
            assert_eq!(applied.to_string(), queued.to_string());
            assert!(matches!(applied, TwinError::Setpoint { .. }), "{applied}");
            these.push(applied.to_string());
        }
        assert!(queue.is_empty(), "nothing refused is queued");
        let samples = engine.advance_to(1e-3);
        assert_eq!(samples.len(), 1, "the run goes on");
        assert_eq!(samples[0].trough_speed_m_s, 2.0, "and nothing changed");
        assert_eq!(samples[0].load_setpoint_pa, 5000.0);
        reasons.push(these);
    }
    assert!(reasons.windows(2).all(|w| w[0] == w[1]), "{reasons:#?}");
}

#[test]
fn the_surrogate_narrows_the_range_to_its_envelope_and_says_so() {
    let s = scene("small.toml", &[]);
    let mut surrogate = engine::build(
        &s,
        &Tier::Surrogate(Box::new(known_calibration(&s, 1.0))),
        None,
    )
    .unwrap();
    let mut others = vec![
        engine::build(&s, &Tier::Reference, None).unwrap(),
        continuum(&s),
    ];
    let envelope = "the calibrated envelope of the surrogate tier (calibration `known`)";
    for (kind, value, range) in [
        (SetpointKind::Speed, 0.0, "[1, 3] m/s"),
        (SetpointKind::Speed, 3.5, "[1, 3] m/s"),
        (SetpointKind::Load, 1000.0, "[2500, 10000] Pa"),
    ] {
        let e = surrogate.apply(kind, value).unwrap_err();
        assert!(
            matches!(
                &e,
                TwinError::Setpoint {
                    refusal: Refusal::OutsideEnvelope { .. },
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains(range), "{e}");
        assert!(e.to_string().ends_with(envelope), "{e}");
        let stamp = Setpoint {
            kind,
            value,
            stamp_ns: 5_000_000,
        };
        let at_submit = SetpointQueue::default()
            .submit(stamp, surrogate.as_ref())
            .unwrap_err();
        assert_eq!(at_submit, e, "refused at once, not when due");
        for other in &mut others {
            other.apply(kind, value).unwrap();
        }
    }
    assert_eq!(surrogate.advance_to(1e-3)[0].trough_speed_m_s, 2.0);
}

#[test]
fn every_engine_is_deterministic_and_restores_and_resets_bit_for_bit() {
    let s = scene("small.toml", &[]);
    for tier in tiers(&s) {
        let name = tier.name();
        // The tiers without particles keep the DAQ period under way in a checkpoint; the
        // particle twin starts a new one at a restore, so its checkpoint is at a sample's end.
        let at_s = if name == "reference" { 2e-3 } else { 2.55e-3 };
        let run = |engine: &mut dyn Engine| {
            let mut samples = engine.advance_to(at_s);
            let checkpoint = engine.checkpoint();
            engine.apply(SetpointKind::Speed, 1.5).unwrap();
            samples.extend(engine.advance_to(5e-3));
            (samples, checkpoint)
        };
        let mut a = engine::build(&s, &tier, None).unwrap();
        let mut b = engine::build(&s, &tier, None).unwrap();
        let (first, checkpoint) = run(a.as_mut());
        assert_eq!(run(b.as_mut()).0, first, "{name}: same scene and seed");
        assert_eq!(checkpoint.tier, a.identity().engine);
        assert!((checkpoint.time_s - at_s).abs() < 1e-12, "{name}");

        // Through JSON, restored, it goes on exactly as the original did.
        let text = serde_json::to_string(&checkpoint).unwrap();
        let read: CheckpointFile = serde_json::from_str(&text).unwrap();
        let read = read.into_checkpoint();
        assert_eq!(read, checkpoint, "{name}");
        let mut restored = engine::build(&s, &tier, Some(&read)).unwrap();
        restored.apply(SetpointKind::Speed, 1.5).unwrap();
        let after = restored.advance_to(5e-3);
        if name != "reference" {
            // (The particle twin's checkpoint keeps beads and lid, not its contact solver's
            // warm-start impulses: a restored bed does not go on bit for bit.)
            assert_eq!(after[..], first[2..], "{name}: restored");
        }
        restored.reset().unwrap();
        assert!((restored.time_s() - at_s).abs() < 1e-12);
        restored.apply(SetpointKind::Speed, 1.5).unwrap();
        assert_eq!(
            restored.advance_to(5e-3),
            after,
            "{name}: reset to the restored state"
        );

        a.reset().unwrap();
        assert_eq!(a.periods(), 0);
        assert_eq!(run(a.as_mut()).0, first, "{name}: reset to the start");
    }
}

#[test]
fn a_checkpoint_of_another_engine_or_calibration_is_refused_and_changes_nothing() {
    let s = scene("small.toml", &[]);
    let engines: Vec<Box<dyn Engine>> = tiers(&s)
        .iter()
        .map(|t| engine::build(&s, t, None).unwrap())
        .collect();
    let checkpoints: Vec<_> = engines.iter().map(|e| e.checkpoint()).collect();
    for (i, tier) in tiers(&s).iter().enumerate() {
        let mut engine = engine::build(&s, tier, None).unwrap();
        engine.advance_to(1e-3);
        for (j, c) in checkpoints.iter().enumerate() {
            if i != j {
                let e = engine.restore(c).unwrap_err();
                assert!(matches!(e, TwinError::CheckpointTier { .. }), "{e}");
            }
        }
        assert!((engine.time_s() - 1e-3).abs() < 1e-12, "nothing changed");
    }
    let mut other = known_calibration(&s, 1.0);
    other.name = "other".into();
    let mut surrogate = engine::build(&s, &Tier::Surrogate(Box::new(other)), None).unwrap();
    let e = surrogate.restore(&checkpoints[1]).unwrap_err();
    assert!(e.to_string().contains("calibration `known`"), "{e}");
    let slower = ContinuumTier {
        lid_relaxation_s: 0.05,
        ..ContinuumTier::for_scene(&s)
    };
    let mut continuum = engine::build(&s, &Tier::Continuum(Box::new(slower)), None).unwrap();
    let e = continuum.restore(&checkpoints[2]).unwrap_err();
    assert!(matches!(e, TwinError::State(_)), "{e}");
}

#[test]
fn identity_and_metadata_name_the_tier() {
    let s = scene("small.toml", &[]);
    let live = Tier::Live(vec!["time.step_s=5e-6".parse().unwrap()]);
    let engine = engine::build(&s, &live, None).unwrap();
    let id = engine.identity();
    assert_eq!((id.tier, id.engine), ("live", "particles"));
    let meta: std::collections::BTreeMap<_, _> = engine.metadata().into_iter().collect();
    assert_eq!(meta["step_s"], "0.000005", "the live overrides apply");
    let surrogate = engine::build(
        &s,
        &Tier::Surrogate(Box::new(known_calibration(&s, 1.0))),
        None,
    )
    .unwrap();
    assert_eq!(surrogate.identity().tier, "surrogate");
    let meta: std::collections::BTreeMap<_, _> = surrogate.metadata().into_iter().collect();
    assert_eq!(meta["calibration"], "known");
    assert_eq!(
        meta["stated_error.shear_stress_pa.top"],
        "5.00 % (9 fitted runs, none held out)"
    );
    assert_eq!(continuum(&s).identity().tier, "continuum");
}

#[test]
fn every_tier_summarises_its_channels_under_the_same_keys() {
    let s = scene("small.toml", &[]);
    let mut keys = Vec::new();
    for tier in tiers(&s) {
        let mut engine = engine::build(&s, &tier, None).unwrap();
        engine.advance_to(2e-3);
        let json = serde_json::to_value(engine.summary()).unwrap();
        let channels: Vec<String> = [
            "normal_stress_pa",
            "shear_stress_pa",
            "film_thickness_m",
            "load_n",
            "torque_n_m",
            "solid_fraction",
            "granular_temperature_m2_s2",
        ]
        .iter()
        .flat_map(|k| {
            let v = &json[k];
            assert!(v.is_object(), "{}: {k} in {json}", tier.name());
            match v.get("mean") {
                Some(mean) => vec![format!("{k} {}", mean.is_number())],
                None => v
                    .as_object()
                    .unwrap()
                    .iter()
                    .map(|(wall, st)| format!("{k}.{wall} {}", st["mean"].is_number()))
                    .collect(),
            }
        })
        .collect();
        keys.push(channels);
        assert!(json["real_time_factor"].is_number());
    }
    assert!(keys.windows(2).all(|w| w[0] == w[1]), "{keys:#?}");
    assert!(keys[0].iter().all(|k| k.ends_with("true")), "{:?}", keys[0]);
}

/// The continuum tier's inventory and posing for `scene` under load control.
fn load_inventory(scene: &Scene, load_pa: f64) -> Posing {
    let c = &scene.cell;
    let volume = scene.bead_count() as f64 * scene.bead_volume_m3();
    Posing::LoadInventory {
        load_pa,
        solid_fraction: volume / (c.length_m * c.width_m * c.gap_m),
        nominal_gap_m: c.gap_m,
    }
}

#[test]
fn the_continuum_tier_publishes_the_models_steady_state() {
    let s = scene("small.toml", &[]);
    let tier = ContinuumTier::for_scene(&s);
    let model = ContinuumModel::new(tier.model.clone()).unwrap();
    let mut engine = continuum(&s);
    let solved = model.solve(2.0, load_inventory(&s, 5000.0)).unwrap();
    let first = engine.advance_to(1e-3)[0];
    assert_eq!(
        first.film_thickness_m, solved.film_thickness_m,
        "a steady start"
    );
    assert_eq!(first.bottom.shear_pa, solved.shear_stress_pa);
    assert_eq!(
        first.top.shear_pa, solved.shear_stress_pa,
        "one shear stress"
    );
    assert_eq!(
        (first.bottom.normal_pa, first.top.normal_pa),
        (5000.0, 5000.0)
    );
    assert_eq!(first.bottom.shear_sd_pa, 0.0, "no noise");
    assert!((first.solid_fraction - solved.mean_solid_fraction).abs() < 1e-12);
    let lid = 0.479 * 6e-3;
    assert!((first.supporting_load_n - 5000.0 * lid).abs() < 1e-9);
    assert!((first.frictional_torque_n_m - solved.shear_stress_pa * lid * 76.2e-3).abs() < 1e-9);
    // Side walls: the isotropic pressure, and no shear (the 1-D flow's frictionless walls).
    for side in [first.inner.unwrap(), first.outer.unwrap()] {
        assert_eq!((side.normal_pa, side.shear_pa), (5000.0, 0.0));
    }
    // Temperature: the per-bead (solid-weighted) mean of the profile lies within it.
    let t = &solved.profiles.granular_temperature_m2_s2;
    let (lo, hi) = t
        .iter()
        .fold((f64::MAX, 0.0f64), |(a, b), x| (a.min(*x), b.max(*x)));
    assert!(first.granular_temperature_m2_s2 > lo && first.granular_temperature_m2_s2 < hi);

    // A new speed: warm-started from the previous state, the same steady state as a cold
    // solve, within the solver's tolerance.
    engine.apply(SetpointKind::Speed, 2.8).unwrap();
    let next = engine.advance_to(2e-3)[0];
    let cold = model.solve(2.8, load_inventory(&s, 5000.0)).unwrap();
    assert!((next.top.shear_pa / cold.shear_stress_pa - 1.0).abs() < 1e-8);
    assert_eq!(
        summary_of(engine.as_ref()).solves,
        Some(1),
        "one solve per change"
    );
    engine.apply(SetpointKind::Speed, 2.8).unwrap();
    engine.advance_to(3e-3);
    assert_eq!(
        summary_of(engine.as_ref()).solves,
        Some(1),
        "none for no change"
    );
    assert!(engine.warnings().is_empty(), "{:?}", engine.warnings());

    // A fixed gap: posing (b), the model's load at that gap and inventory.
    let fixed = scene("fixed_gap.toml", &[]);
    let mut engine = continuum(&fixed);
    let sample = engine.advance_to(1e-3)[0];
    let c = &fixed.cell;
    let posing = Posing::GapSolidFraction {
        gap_m: c.gap_m,
        solid_fraction: fixed.bead_count() as f64 * fixed.bead_volume_m3()
            / (c.length_m * c.width_m * c.gap_m),
    };
    let solved = model.solve(2.0, posing).unwrap();
    assert_eq!(sample.film_thickness_m, c.gap_m);
    assert!((sample.top.normal_pa / solved.normal_stress_pa - 1.0).abs() < 1e-12);
    engine.apply(SetpointKind::Load, 9000.0).unwrap();
    let after = engine.advance_to(2e-3)[0];
    assert_eq!(
        after.top.normal_pa, sample.top.normal_pa,
        "a fixed gap ignores the load"
    );
    assert_eq!(after.load_setpoint_pa, 9000.0, "which is reported");
}

#[test]
fn the_continuum_lid_relaxes_with_its_stated_time_constant() {
    let s = scene("small.toml", &[]);
    let tau = ContinuumTier::for_scene(&s).lid_relaxation_s;
    assert_eq!(tau, 0.025);
    let model = ContinuumModel::new(ContinuumTier::for_scene(&s).model).unwrap();
    let target = model
        .solve(2.8, load_inventory(&s, 5000.0))
        .unwrap()
        .film_thickness_m;
    let mut engine = continuum(&s);
    let start = engine.advance_to(1e-3)[0].film_thickness_m;
    engine.apply(SetpointKind::Speed, 2.8).unwrap();
    let samples = engine.advance_to(0.1);
    assert!(target > start, "faster: the bed dilates");
    // Means over equal periods of an exponential approach fall by exp(-period / tau).
    let gap: Vec<f64> = samples
        .iter()
        .map(|x| target - x.film_thickness_m)
        .collect();
    for w in gap.windows(2) {
        let fitted = -1e-3 / (w[1] / w[0]).ln();
        assert!((fitted / tau - 1.0).abs() < 1e-6, "{fitted} s");
    }
    let (settled, _) = (samples.last().unwrap().film_thickness_m, ());
    assert!((settled - target).abs() < 0.03 * (target - start));
}

#[test]
fn at_speed_zero_the_continuum_bed_rests_and_carries_the_load() {
    let s = scene("small.toml", &[]);
    let mut engine = continuum(&s);
    engine.apply(SetpointKind::Speed, 0.0).unwrap();
    let samples = engine.advance_to(0.5);
    let last = samples.last().unwrap();
    assert_eq!((last.bottom.shear_pa, last.top.shear_pa), (0.0, 0.0));
    assert_eq!(
        (last.bottom.normal_pa, last.top.normal_pa),
        (5000.0, 5000.0)
    );
    assert_eq!(last.granular_temperature_m2_s2, 0.0);
    let rest = ContinuumTier::for_scene(&s).model.max_solid_fraction;
    assert!(
        (last.solid_fraction / rest - 1.0).abs() < 1e-6,
        "{}",
        last.solid_fraction
    );
    let w = engine.warnings();
    assert!(matches!(
        w.as_slice(),
        [twin::StabilityWarning::OutsideKineticTheory { nominal_shear_rate_1_s, .. }] if *nominal_shear_rate_1_s == 0.0
    ));
    assert!(
        w[0].to_string()
            .starts_with("outside kinetic theory: U/H = 0 1/s"),
        "{}",
        w[0]
    );
    // Moving again it shears again, and the warning goes.
    engine.apply(SetpointKind::Speed, 2.0).unwrap();
    assert!(engine.advance_to(0.501)[0].top.shear_pa > 0.0);
    assert!(engine.warnings().is_empty());
    let summary = summary_of(engine.as_ref());
    assert!(summary
        .warnings
        .iter()
        .any(|w| w.contains("outside kinetic theory for")));

    // A stated rest solid fraction, and slow shear outside the collisional regime.
    let tier = ContinuumTier {
        rest_solid_fraction: Some(0.6),
        ..ContinuumTier::for_scene(&s)
    };
    let mut engine = engine::build(&s, &Tier::Continuum(Box::new(tier)), None).unwrap();
    engine.apply(SetpointKind::Speed, 0.0).unwrap();
    let last = *engine.advance_to(0.5).last().unwrap();
    assert!((last.solid_fraction / 0.6 - 1.0).abs() < 1e-6);
    engine.apply(SetpointKind::Speed, 0.2).unwrap();
    engine.advance_to(0.501);
    assert!(matches!(
        engine.warnings()[0],
        twin::StabilityWarning::OutsideKineticTheory { nominal_shear_rate_1_s, .. } if nominal_shear_rate_1_s < 100.0
    ));
}

#[test]
fn the_continuum_refuses_what_it_cannot_solve_and_reports_lift_off() {
    // Carnahan-Starling is finite at the packing limit: a slow, loaded bed has no steady state.
    let s = scene("small.toml", &[]);
    let mut tier = ContinuumTier::for_scene(&s);
    tier.model.radial_distribution = RadialDistribution::CarnahanStarling;
    let s_fast = at(&s, 8.0, 5000.0);
    let mut engine = engine::build(&s_fast, &Tier::Continuum(Box::new(tier)), None).unwrap();
    let before: Vec<DaqSample> = engine.advance_to(1e-3);
    let e = engine.apply(SetpointKind::Speed, 0.5).unwrap_err();
    assert!(
        matches!(
            &e,
            TwinError::Setpoint {
                refusal: Refusal::Model { .. },
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("no steady state"), "{e}");
    assert_eq!(
        engine.advance_to(2e-3)[0].top,
        before[0].top,
        "nothing changed"
    );

    // A light load at speed lifts the lid to its stop: the model at that gap, and a warning.
    let mut engine = continuum(&s);
    engine.apply(SetpointKind::Load, 2.0).unwrap();
    engine.apply(SetpointKind::Speed, 8.0).unwrap();
    let last = *engine.advance_to(0.3).last().unwrap();
    let max_gap = 16e-3;
    assert!(matches!(
        engine.warnings().as_slice(),
        [twin::StabilityWarning::LidLiftOff { height_m }] if *height_m == max_gap
    ));
    assert!(last.film_thickness_m < max_gap && last.film_thickness_m > 0.99 * max_gap);
    assert!(
        last.top.normal_pa > 2.0,
        "the stop holds the bed down beyond the load"
    );
}
