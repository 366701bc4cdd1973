//! The surrogate tier: it reproduces its calibration (means within its own noise, spreads and
//! correlation times), its fit recovers a known law from exact runs and from the surrogate's
//! own noisy runs, step-response time constants are recovered from ensemble-averaged steps,
//! and a calibration is refused on a scene it was not made for.

mod common;

use common::*;
use twin::engine::{self, ModelSummary, Summary};
use twin::measure::BlockStats;
use twin::pipeline::WallSummary;
use twin::surrogate::{
    fit, Calibration, CalibrationInput, Channel, ChannelStats, ErrorBasis, FitOptions,
    OperatingPoint, SteadyRun, StepRun,
};
use twin::{Engine, Scene, SetpointKind, Tier, TwinError};

fn surrogate(scene: &Scene, calibration: &Calibration) -> Box<dyn Engine> {
    engine::build(scene, &Tier::Surrogate(Box::new(calibration.clone())), None).unwrap()
}

fn summary_of(engine: &dyn Engine) -> Box<ModelSummary> {
    match engine.summary() {
        Summary::Model(s) => s,
        Summary::Particles(_) => panic!("a model summary"),
    }
}

/// A channel's statistics in a run summary.
fn stats(s: &ModelSummary, channel: Channel) -> BlockStats {
    let wall = |w: &WallSummary, k: usize| match k {
        0 => w.bottom,
        1 => w.top,
        2 => w.inner.unwrap(),
        _ => w.outer.unwrap(),
    };
    let c = &s.channels;
    match channel {
        Channel::FilmThickness => c.film_thickness_m,
        Channel::GranularTemperature => c.granular_temperature_m2_s2,
        Channel::BottomNormal => wall(&c.normal_stress_pa, 0),
        Channel::TopNormal => wall(&c.normal_stress_pa, 1),
        Channel::InnerNormal => wall(&c.normal_stress_pa, 2),
        Channel::OuterNormal => wall(&c.normal_stress_pa, 3),
        Channel::BottomShear => wall(&c.shear_stress_pa, 0),
        Channel::TopShear => wall(&c.shear_stress_pa, 1),
        Channel::InnerShear => wall(&c.shear_stress_pa, 2),
        Channel::OuterShear => wall(&c.shear_stress_pa, 3),
    }
}

/// Sim time of a steady run.
const RUN_S: f64 = 2.0;

/// A steady run of the surrogate at an operating point, as a study would record it.
fn measured(
    scene: &Scene,
    calibration: &Calibration,
    point: OperatingPoint,
    seed: u64,
) -> SteadyRun {
    let s = at(scene, point.speed_m_s, point.load_pa)
        .with_overrides(&[format!("seed={seed}").parse().unwrap()])
        .unwrap();
    let mut engine = surrogate(&s, calibration);
    engine.advance_to(RUN_S);
    let summary = summary_of(engine.as_ref());
    let label = format!("U{}_P{}", point.speed_m_s, point.load_pa);
    SteadyRun::from_stats(
        &label,
        point,
        Channel::ALL.map(|c| (c, stats(&summary, c))),
        scene.measure.block_s,
    )
}

/// The calibration's own statistics at an operating point, as an exact run.
fn exact(calibration: &Calibration, point: OperatingPoint) -> SteadyRun {
    SteadyRun {
        label: format!("exact_U{}_P{}", point.speed_m_s, point.load_pa),
        point,
        channels: Channel::ALL
            .into_iter()
            .map(|c| {
                let p = calibration
                    .predict(c, point.speed_m_s, point.load_pa)
                    .unwrap();
                let stats = ChannelStats {
                    mean: p.mean,
                    sem: 2e-3 * p.mean.abs(),
                    sd: p.sd,
                    correlation_time_s: p.correlation_time_s,
                };
                (c, stats)
            })
            .collect(),
    }
}

fn grid() -> Vec<OperatingPoint> {
    let mut points = Vec::new();
    for speed_m_s in [1.0, 2.0, 3.0] {
        for load_pa in [2500.0, 5000.0, 10000.0] {
            points.push(OperatingPoint { speed_m_s, load_pa });
        }
    }
    points
}

const HELD_OUT: [OperatingPoint; 2] = [
    OperatingPoint {
        speed_m_s: 1.5,
        load_pa: 4000.0,
    },
    OperatingPoint {
        speed_m_s: 2.6,
        load_pa: 7000.0,
    },
];

fn input(runs: Vec<SteadyRun>, held_out: Vec<SteadyRun>, steps: Vec<StepRun>) -> CalibrationInput {
    CalibrationInput {
        name: "fitted".into(),
        physics_hash: "test".into(),
        version: "test".into(),
        cpu_budget_s: 0.0,
        made_by: "cargo test".into(),
        runs,
        held_out,
        steps,
        options: FitOptions::default(),
    }
}

#[test]
fn the_surrogate_reproduces_its_calibration_within_its_own_noise() {
    let s = scene("small.toml", &[]);
    let calibration = known_calibration(&s, 1.0);
    for point in [
        OperatingPoint {
            speed_m_s: 1.2,
            load_pa: 3000.0,
        },
        OperatingPoint {
            speed_m_s: 2.8,
            load_pa: 9000.0,
        },
    ] {
        let run = measured(&s, &calibration, point, 5);
        for (c, got) in &run.channels {
            let want = calibration
                .predict(*c, point.speed_m_s, point.load_pa)
                .unwrap();
            let z = (got.mean - want.mean) / got.sem;
            assert!(z.abs() < 4.0, "{c:?} at {point:?}: {got:?} vs {want:?}");
            // A spread estimated from n effectively independent blocks is off by about
            // 1 / sqrt(2 n).
            let independent = RUN_S / (2.0 * got.correlation_time_s);
            let tolerance = 4.0 / (2.0 * independent).sqrt();
            assert!(
                (got.sd / want.sd - 1.0).abs() < tolerance,
                "{c:?}: {got:?} vs {want:?}"
            );
            // The engine's blocks cannot be less correlated than independent (half a block).
            let tau = want.correlation_time_s.max(0.5 * s.measure.block_s);
            assert!(
                (got.correlation_time_s / tau - 1.0).abs() < 0.25,
                "{c:?} at {point:?}: {} vs {tau} s",
                got.correlation_time_s
            );
        }
    }
}

#[test]
fn derived_channels_follow_from_the_modelled_ones() {
    let s = scene("small.toml", &[]);
    let mut engine = surrogate(&s, &known_calibration(&s, 1.0));
    for x in engine.advance_to(0.01) {
        let volume = s.bead_count() as f64 * s.bead_volume_m3();
        // The solid fraction is the inventory over each block's film, then averaged.
        let expected = volume / (s.cell.length_m * s.cell.width_m * x.film_thickness_m);
        assert!((x.solid_fraction / expected - 1.0).abs() < 1e-4);
        let lid = s.cell.annulus_path_m * s.cell.width_m;
        assert!((x.supporting_load_n - x.top.normal_pa * lid).abs() < 1e-9);
        assert!(
            (x.frictional_torque_n_m - x.top.shear_pa * lid * s.cell.mean_radius_m).abs() < 1e-9
        );
        assert!(
            x.top.normal_sd_pa > 0.0,
            "the spread across a sample's blocks"
        );
    }
}

#[test]
fn a_fit_of_exact_runs_recovers_the_law_exactly() {
    let s = scene("small.toml", &[]);
    let known = known_calibration(&s, 1.0);
    let runs = grid().into_iter().map(|p| exact(&known, p)).collect();
    let held = HELD_OUT.iter().map(|p| exact(&known, *p)).collect();
    let (fitted, report) = fit(&s, &input(runs, held, vec![])).unwrap();
    assert_eq!(fitted.envelope, known.envelope);
    assert_eq!(fitted.provenance.scene_hash, s.calibration_hash());
    assert_eq!(fitted.provenance.runs.len(), 9);
    for c in Channel::ALL {
        for u in [1.0, 1.7, 2.9] {
            for p in [2600.0, 6000.0, 9900.0] {
                let (a, b) = (
                    known.predict(c, u, p).unwrap(),
                    fitted.predict(c, u, p).unwrap(),
                );
                assert!(
                    (a.mean / b.mean - 1.0).abs() < 1e-9,
                    "{c:?} {u} {p}: {a:?} {b:?}"
                );
                assert!((a.sd / b.sd - 1.0).abs() < 1e-9);
                assert!((a.correlation_time_s / b.correlation_time_s - 1.0).abs() < 1e-9);
            }
        }
        let f = fitted.channel(c).unwrap();
        assert!(f.fit.chi2_per_dof.unwrap() < 1e-12, "{c:?}: {:?}", f.fit);
        assert_eq!(f.stated_error.basis, ErrorBasis::HeldOut);
        assert!(f.stated_error.relative < 1e-9);
    }
    // The bed's weight: the gravity term of the floor's normal stress.
    let g = fitted.channel(Channel::BottomNormal).unwrap().mean.gravity;
    assert!((g - 3.0).abs() < 1e-6, "{g}");
    assert_eq!(report.points.len(), 11 * Channel::ALL.len());
    // Round trips as the file it is kept in.
    let json = serde_json::to_string_pretty(&fitted).unwrap();
    assert_eq!(serde_json::from_str::<Calibration>(&json).unwrap(), fitted);
    let toml_text = toml::to_string(&fitted).unwrap();
    assert_eq!(toml::from_str::<Calibration>(&toml_text).unwrap(), fitted);
}

#[test]
fn a_fit_of_the_surrogates_own_runs_recovers_its_calibration_within_the_noise() {
    let s = scene("small.toml", &[]);
    let known = known_calibration(&s, 1.0);
    let runs = grid()
        .into_iter()
        .enumerate()
        .map(|(k, p)| measured(&s, &known, p, 100 + k as u64))
        .collect();
    let held: Vec<SteadyRun> = HELD_OUT
        .iter()
        .enumerate()
        .map(|(k, p)| measured(&s, &known, *p, 200 + k as u64))
        .collect();
    let (fitted, _) = fit(&s, &input(runs, held.clone(), vec![])).unwrap();
    for c in Channel::ALL {
        let f = fitted.channel(c).unwrap();
        assert!(f.fit.chi2_per_dof.unwrap() < 4.0, "{c:?}: {:?}", f.fit);
        // The held-out runs' own noise is part of the stated error.
        let noise = held
            .iter()
            .map(|r| r.channels[&c].sem / r.channels[&c].mean.abs())
            .fold(0.0, f64::max);
        assert!(
            f.stated_error.relative < 4.0 * noise,
            "{c:?}: {:?}, relative sem {noise}",
            f.stated_error
        );
        for run in &held {
            let (u, p) = (run.point.speed_m_s, run.point.load_pa);
            let law = fitted.predict(c, u, p).unwrap();
            let truth = known.predict(c, u, p).unwrap();
            let sem = run.channels[&c].sem;
            assert!(
                (law.mean - truth.mean).abs() < 4.0 * sem,
                "{c:?} at {u} m/s, {p} Pa: fitted {} vs known {} (sem {sem})",
                law.mean,
                truth.mean
            );
            assert!((law.sd / truth.sd - 1.0).abs() < 0.05, "{c:?}");
        }
    }
}

/// An ensemble-averaged step of the surrogate from `before` to `after` at 20 ms.
fn step_run(
    scene: &Scene,
    calibration: &Calibration,
    label: &str,
    before: OperatingPoint,
    after: OperatingPoint,
    runs: u64,
) -> StepRun {
    let ensemble: Vec<_> = (0..runs)
        .map(|k| {
            let s = at(scene, before.speed_m_s, before.load_pa)
                .with_overrides(&[format!("seed={}", 1000 + k).parse().unwrap()])
                .unwrap();
            let mut engine = surrogate(&s, calibration);
            let mut samples = engine.advance_to(0.02);
            engine.apply(SetpointKind::Speed, after.speed_m_s).unwrap();
            engine.apply(SetpointKind::Load, after.load_pa).unwrap();
            samples.extend(engine.advance_to(0.17));
            samples
        })
        .collect();
    StepRun::from_samples(label, before, after, 0.02, &ensemble).unwrap()
}

fn steps(scene: &Scene, calibration: &Calibration, runs: u64) -> Vec<StepRun> {
    let point = |speed_m_s, load_pa| OperatingPoint { speed_m_s, load_pa };
    vec![
        step_run(
            scene,
            calibration,
            "faster",
            point(1.5, 5000.0),
            point(2.5, 5000.0),
            runs,
        ),
        step_run(
            scene,
            calibration,
            "slower",
            point(2.5, 5000.0),
            point(1.5, 5000.0),
            runs,
        ),
        step_run(
            scene,
            calibration,
            "heavier",
            point(2.0, 4000.0),
            point(2.0, 8000.0),
            runs,
        ),
    ]
}

#[test]
fn step_response_constants_are_recovered_exactly_without_noise() {
    let s = scene("small.toml", &[]);
    let known = known_calibration(&s, 0.0);
    let runs = grid().into_iter().map(|p| exact(&known, p)).collect();
    let (fitted, report) = fit(&s, &input(runs, vec![], steps(&s, &known, 1))).unwrap();
    let close = |a: f64, b: f64, tol: f64| (a / b - 1.0).abs() < tol;
    let t = &fitted.transient;
    assert!(close(t.dilation_time_s.unwrap(), 0.010, 1e-5), "{t:?}");
    assert!(close(t.compaction_time_s.unwrap(), 0.020, 1e-5), "{t:?}");
    for c in Channel::ALL
        .into_iter()
        .filter(|c| *c != Channel::FilmThickness)
    {
        let (want, got) = (known.channel(c).unwrap(), fitted.channel(c).unwrap());
        assert!(
            (got.lag_s - want.lag_s).abs() < 1e-3 * want.lag_s.max(1e-4),
            "{c:?}: lag {}",
            got.lag_s
        );
        assert!(
            (got.overshoot - want.overshoot).abs() < 1e-3,
            "{c:?}: overshoot {}",
            got.overshoot
        );
    }
    // The film's settling (10 % of the step) in model and data agree.
    for r in report
        .steps
        .iter()
        .filter(|r| r.channel == Channel::FilmThickness)
    {
        assert_eq!(r.settling_data_s, r.settling_model_s, "{r:?}");
        assert!(r.rms < 1e-9 * 4e-3, "{r:?}");
    }
}

#[test]
fn step_response_constants_are_recovered_from_noisy_ensembles() {
    let s = scene("small.toml", &[]);
    let known = known_calibration(&s, 0.1);
    let runs = grid().into_iter().map(|p| exact(&known, p)).collect();
    let (fitted, report) = fit(&s, &input(runs, vec![], steps(&s, &known, 8))).unwrap();
    let t = &fitted.transient;
    let dilation = t.dilation_time_s.unwrap();
    let compaction = t.compaction_time_s.unwrap();
    assert!((dilation / 0.010 - 1.0).abs() < 0.1, "{t:?}");
    assert!((compaction / 0.020 - 1.0).abs() < 0.1, "{t:?}");
    let top = fitted.channel(Channel::TopShear).unwrap();
    assert!((top.overshoot / 2.0 - 1.0).abs() < 0.3, "{}", top.overshoot);
    // Settling times of data and model within 25 % where the data settle at all.
    for r in report
        .steps
        .iter()
        .filter(|r| r.channel == Channel::FilmThickness)
    {
        let (data, model) = (r.settling_data_s.unwrap(), r.settling_model_s.unwrap());
        assert!((data / model - 1.0).abs() < 0.25, "{r:?}");
    }
}

#[test]
fn a_calibration_is_refused_on_a_scene_it_was_not_made_for() {
    let s = scene("small.toml", &[]);
    let calibration = known_calibration(&s, 1.0);
    let other = scene("small.toml", &["beads.solid_fraction=0.55"]);
    let tier = Tier::Surrogate(Box::new(calibration.clone()));
    let e = engine::build(&other, &tier, None).err().unwrap();
    assert!(matches!(e, TwinError::Calibration(_)), "{e}");
    assert!(e.to_string().contains("made for scene `small`"), "{e}");
    // Another seed, name or operating point inside the envelope is the same scene.
    let same = scene(
        "small.toml",
        &["seed=9", "name=renamed", "drive.speed_m_s=2.5"],
    );
    assert!(engine::build(&same, &tier, None).is_ok());
    // A scene whose own setpoints lie outside the envelope cannot start.
    let slow = at(&s, 0.5, 5000.0);
    let e = engine::build(&slow, &tier, None).err().unwrap();
    assert!(e.to_string().contains("calibrated envelope"), "{e}");
    // A fixed gap is another scene too.
    let fixed = scene("small.toml", &["effects.floating_lid=false"]);
    assert!(engine::build(&fixed, &tier, None).is_err());
}

#[test]
fn a_fixed_gap_calibration_spans_the_speed_and_scales_as_bagnold() {
    let s = scene("fixed_gap.toml", &[]);
    let rho = s.beads.density_kg_m3;
    // Stresses over rho U^2 and temperature over U^2, constant: Bagnold scaling.
    let law = |c: Channel| match c {
        Channel::GranularTemperature => 0.02,
        Channel::FilmThickness => f64::NAN,
        Channel::BottomShear | Channel::TopShear => 0.9,
        _ => 2.5,
    };
    let run = |speed_m_s: f64| SteadyRun {
        label: format!("U{speed_m_s}"),
        point: OperatingPoint {
            speed_m_s,
            load_pa: 5000.0,
        },
        channels: Channel::ALL
            .into_iter()
            .map(|c| {
                let scale = if c == Channel::GranularTemperature {
                    speed_m_s * speed_m_s
                } else {
                    rho * speed_m_s * speed_m_s
                };
                let mean = if c == Channel::FilmThickness {
                    s.cell.gap_m
                } else {
                    law(c) * scale
                };
                let stats = ChannelStats {
                    mean,
                    sem: 2e-3 * mean,
                    sd: 0.3 * mean,
                    correlation_time_s: 1e-4,
                };
                (c, stats)
            })
            .collect(),
    };
    let runs = [1.0, 1.5, 2.0, 2.8].map(run).to_vec();
    let (calibration, _) = fit(&s, &input(runs, vec![run(2.4)], vec![])).unwrap();
    assert_eq!(calibration.envelope.load_pa, None);
    assert_eq!(calibration.envelope.speed_m_s, [1.0, 2.8]);
    assert!(
        calibration.channel(Channel::FilmThickness).is_none(),
        "the film is the gap"
    );
    let top = calibration.predict(Channel::TopNormal, 1.7, 0.0).unwrap();
    assert!((top.mean / (2.5 * rho * 1.7 * 1.7) - 1.0).abs() < 1e-9);
    let mut engine = surrogate(&at(&s, 2.0, 5000.0), &calibration);
    engine.apply(SetpointKind::Load, 90_000.0).unwrap(); // ignored, as by the particle twin
    let e = engine.apply(SetpointKind::Speed, 3.0).unwrap_err();
    assert!(e.to_string().contains("[1, 2.8] m/s"), "{e}");
    for x in engine.advance_to(0.01) {
        assert_eq!(x.film_thickness_m, s.cell.gap_m);
        assert_eq!(x.load_setpoint_pa, 90_000.0);
    }
}
