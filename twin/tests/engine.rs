//! The particle twin through the engine interface: stamped setpoints act exactly at their
//! period, refusals are the same on every path, checkpoints round-trip through their
//! envelope, reset returns to the start, and the cost figures add up.

mod common;

use common::*;
use twin::engine::{self, CheckpointFile, Payload};
use twin::{Engine, Setpoint, SetpointKind, SetpointQueue, Tier, Twin, TwinError};

const SAMPLE_STEPS: u64 = 500; // small.toml: 1 ms DAQ period of 2 us steps

#[test]
fn a_stamped_setpoint_acts_before_the_first_step_at_or_after_its_stamp() {
    let s = scene("small.toml", &[]);
    // By hand: the speed changes before step 1250 (t = 2.5 ms), the load before step 1500.
    let mut by_hand = Twin::new(&s).unwrap();
    let mut expected = by_hand.advance(1250);
    by_hand.set_speed(1.0).unwrap();
    expected.extend(by_hand.advance(250));
    by_hand.set_load(8000.0).unwrap();
    expected.extend(by_hand.advance(1500));

    let mut engine = engine::build(&s, &Tier::Reference, None).unwrap();
    let mut queue = SetpointQueue::default();
    let at = |kind, value, stamp_ns| Setpoint {
        kind,
        value,
        stamp_ns,
    };
    // Submitted out of order and all before the run; a stamp between step starts rounds up.
    let load_at = queue
        .submit(at(SetpointKind::Load, 8000.0, 3_000_000), engine.as_ref())
        .unwrap();
    let speed_at = queue
        .submit(at(SetpointKind::Speed, 1.0, 2_499_001), engine.as_ref())
        .unwrap();
    assert!((speed_at - 2.5e-3).abs() < 1e-12 && (load_at - 3e-3).abs() < 1e-12);
    let (samples, refusals) = engine::drive_to(engine.as_mut(), &mut queue, 6e-3);
    assert!(refusals.is_empty(), "{refusals:?}");
    assert!(queue.is_empty());
    assert_eq!(samples, expected, "bit for bit");
    // Samples are period means: the speed changed half way through the third.
    assert_eq!(samples[1].trough_speed_m_s, 2.0);
    assert_eq!(samples[2].trough_speed_m_s, 1.5);
    assert_eq!(samples[3].trough_speed_m_s, 1.0);
    assert_eq!(samples[2].load_setpoint_pa, 5000.0);
    assert_eq!(samples[3].load_setpoint_pa, 8000.0);
    assert_eq!(engine.periods(), 3000);
}

#[test]
fn refusals_are_the_same_whichever_way_a_setpoint_comes() {
    let s = scene("small.toml", &[]);
    let mut engine = engine::build(&s, &Tier::Reference, None).unwrap();
    let mut queue = SetpointQueue::default();
    for (kind, value) in [
        (SetpointKind::Speed, f64::NAN),
        (SetpointKind::Speed, -0.1),
        (SetpointKind::Speed, 10.5),
        (SetpointKind::Load, 0.0),
        (SetpointKind::Load, 2.0e5),
    ] {
        let applied = engine.apply(kind, value).unwrap_err();
        let queued = queue
            .submit(
                Setpoint {
                    kind,
                    value,
                    stamp_ns: 0,
                },
                engine.as_ref(),
            )
            .unwrap_err();
        let direct = match kind {
            SetpointKind::Speed => Twin::new(&s).unwrap().set_speed(value),
            SetpointKind::Load => Twin::new(&s).unwrap().set_load(value),
        }
        .unwrap_err();
        assert_eq!(applied.to_string(), queued.to_string());
        assert_eq!(applied.to_string(), direct.to_string());
        assert!(matches!(applied, TwinError::Setpoint { .. }), "{applied}");
    }
    let early = Setpoint {
        kind: SetpointKind::Speed,
        value: 1.0,
        stamp_ns: -1,
    };
    let e = queue.submit(early, engine.as_ref()).unwrap_err();
    assert!(e.to_string().contains("before sim time 0"), "{e}");
    assert!(queue.is_empty(), "nothing refused is queued");
    let samples = engine.advance_to(1e-3);
    assert_eq!(samples.len(), 1, "the run goes on");
    assert_eq!(samples[0].trough_speed_m_s, 2.0, "and nothing changed");
}

#[test]
fn a_checkpoint_round_trips_through_its_envelope_and_reset_returns_to_the_start() {
    let s = scene("small.toml", &[]);
    let mut engine = engine::build(&s, &Tier::Reference, None).unwrap();
    let first = engine.advance_to(2e-3);
    engine.apply(SetpointKind::Speed, 1.5).unwrap();
    engine.advance_to(3e-3);
    let checkpoint = engine.checkpoint();
    assert_eq!(checkpoint.tier, "particles");
    assert_eq!(checkpoint.scene, "small");
    assert!((checkpoint.time_s - 3e-3).abs() < 1e-12);
    let text = serde_json::to_string(&checkpoint).unwrap();
    let read: CheckpointFile = serde_json::from_str(&text).unwrap();
    assert_eq!(read.into_checkpoint(), checkpoint);

    // Restored, it goes on at its time with its setpoint, and resets to it.
    let mut restored = engine::build(&s, &Tier::Reference, Some(&checkpoint)).unwrap();
    assert_eq!(restored.periods(), 3 * SAMPLE_STEPS);
    let after = restored.advance_to(5e-3);
    assert_eq!(after.len(), 2);
    assert!(after.iter().all(|x| x.trough_speed_m_s == 1.5));
    restored.reset().unwrap();
    assert_eq!(restored.periods(), 3 * SAMPLE_STEPS);
    assert_eq!(
        restored.advance_to(5e-3),
        after,
        "a reset run repeats bit for bit"
    );

    // The first engine resets to its freshly packed bed and repeats its first samples.
    engine.reset().unwrap();
    assert_eq!(engine.periods(), 0);
    assert_eq!(engine.advance_to(2e-3), first);

    // A bare particle state (checkpoints written before the envelope) still loads.
    let Payload::Particles(state) = &checkpoint.payload else {
        panic!("a particle checkpoint")
    };
    let bare: CheckpointFile =
        serde_json::from_str(&serde_json::to_string(state).unwrap()).unwrap();
    let mut from_bare = engine::build(&s, &Tier::Reference, Some(&bare.into_checkpoint())).unwrap();
    assert_eq!(from_bare.advance_to(5e-3), after);
}

#[test]
fn a_checkpoint_of_another_tier_or_another_bed_is_refused_and_changes_nothing() {
    let s = scene("small.toml", &[]);
    let mut engine = engine::build(&s, &Tier::Reference, None).unwrap();
    engine.advance_to(1e-3);
    let mut other = engine.checkpoint();
    other.tier = "surrogate".into();
    let e = engine.restore(&other).unwrap_err();
    assert!(matches!(e, TwinError::CheckpointTier { .. }), "{e}");
    assert!(e.to_string().contains("surrogate"), "{e}");
    let fewer = Twin::new(&scene("small.toml", &["beads.solid_fraction=0.45"])).unwrap();
    let e = engine.restore(&fewer.checkpoint()).unwrap_err();
    assert!(matches!(e, TwinError::State(_)), "{e}");
    assert_eq!(engine.periods(), SAMPLE_STEPS, "nothing changed");
}

#[test]
fn identity_metadata_and_cost_describe_the_run() {
    let s = scene("small.toml", &[]);
    let mut engine = engine::build(&s, &Tier::Reference, None).unwrap();
    let id = engine.identity();
    assert_eq!(
        (id.tier, id.engine, id.scene.as_str()),
        ("reference", "particles", "small")
    );
    let meta: std::collections::BTreeMap<_, _> = engine.metadata().into_iter().collect();
    let beads: f64 = meta["beads"].parse().unwrap();
    assert!(beads > 100.0, "{meta:?}");
    assert_eq!(meta["step_s"], "0.000002");
    let before = engine.cost();
    assert_eq!(before.particle_steps, Some(0.0));
    engine.advance_to(1e-3);
    let cost = engine.cost().since(&before);
    assert_eq!(cost.particle_steps, Some(SAMPLE_STEPS as f64 * beads));
    assert!((cost.sim_time_s - 1e-3).abs() < 1e-12);
    assert!(cost.wall_time_s > 0.0);
    let rate = cost.particle_steps_per_s().unwrap();
    let rtf = cost.real_time_factor();
    assert!(
        (rate / beads * engine.period_s() - rtf).abs() < 1e-9 * rtf,
        "{rate} vs {rtf}"
    );
    assert!(engine.warnings().is_empty());
}

/// A flood of setpoints stamped far ahead (issue 16): the queue takes its bound and refuses the
/// next one with a reason naming the bound, rather than growing without end or dropping it.
#[test]
fn a_full_setpoint_queue_refuses_the_next_setpoint_naming_its_bound() {
    let s = scene("small.toml", &[]);
    let engine = engine::build(&s, &Tier::Reference, None).unwrap();
    let mut queue = SetpointQueue::default();
    let ahead = |k: usize| Setpoint {
        kind: SetpointKind::Speed,
        value: 1.0,
        stamp_ns: 1_000_000_000 + k as i64,
    };
    for k in 0..twin::setpoint::MAX_PENDING {
        queue.submit(ahead(k), engine.as_ref()).unwrap();
    }
    let e = queue
        .submit(ahead(twin::setpoint::MAX_PENDING), engine.as_ref())
        .unwrap_err();
    assert!(
        matches!(
            &e,
            TwinError::Setpoint {
                refusal: twin::setpoint::Refusal::QueueFull { limit: 100_000 },
                ..
            }
        ),
        "{e:?}"
    );
    assert!(
        e.to_string().contains("100000 setpoints already wait"),
        "{e}"
    );
    assert_eq!(queue.len(), twin::setpoint::MAX_PENDING);
}
