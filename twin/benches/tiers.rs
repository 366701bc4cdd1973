//! Real-time factor of the tiers without particles, one thread, on the paper scene:
//! the surrogate (a calibration of the same form as the tests', every channel with noise) and
//! the continuum tier, steady and with a speed setpoint every DAQ sample (a ramping trough:
//! one warm-started solve per millisecond).
//!
//! `cargo bench -p sheartwin-twin --bench tiers`; one iteration is 0.1 s of sim time, so the
//! real-time factor is 0.1 s over criterion's time per iteration.

#[path = "../tests/common/mod.rs"]
mod common;

use criterion::{criterion_group, criterion_main, Criterion};
use twin::continuum::engine::ContinuumTier;
use twin::engine::{self, Tier};
use twin::{Scene, SetpointKind};

const SIM_S: f64 = 0.1;

fn tiers(c: &mut Criterion) {
    let scene = Scene::default();
    let mut group = c.benchmark_group("tiers");
    let surrogate = Tier::Surrogate(Box::new(common::known_calibration(&scene, 1.0)));
    let continuum = Tier::Continuum(Box::new(ContinuumTier::for_scene(&scene)));
    for (name, tier) in [("surrogate", &surrogate), ("continuum_steady", &continuum)] {
        let mut engine = engine::build(&scene, tier, None).unwrap();
        group.bench_function(name, |b| {
            b.iter(|| {
                let until = engine.time_s() + SIM_S;
                engine.advance_to(until)
            })
        });
    }
    let mut engine = engine::build(&scene, &continuum, None).unwrap();
    let mut k = 0u64;
    group.bench_function("continuum_ramp", |b| {
        b.iter(|| {
            let mut samples = Vec::new();
            for _ in 0..(SIM_S / 1e-3).round() as u64 {
                k += 1;
                // 2 to 2.5 m/s and back, 0.5 mm/s per sample.
                let speed = 2.0 + 0.5e-3 * (k % 1000) as f64;
                engine.apply(SetpointKind::Speed, speed).unwrap();
                let until = engine.time_s() + 1e-3;
                samples.extend(engine.advance_to(until));
            }
            samples
        })
    });
    group.finish();
}

criterion_group!(benches, tiers);
criterion_main!(benches);
