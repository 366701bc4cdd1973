//! Particle-simulation benchmark: particle-steps per second and real-time factor, median
//! of several runs, per scene and thread count, with the time of each stage.
//!
//! `cargo bench -p sheartwin-twin --bench particles -- [--steps N] [--runs N]
//!  [--scene FILE[:key=value;...]]... [--threads 1,2] [--state CHECKPOINT.json]`
//! Without `--scene`: the paper scene and the reduced-effect scene. Each scene's bed is
//! conditioned by `--steps` steps from its packing, or, with `--state`, restored from a
//! particle checkpoint (e.g. the pre-sheared paper bed in `docs/`). Every timed run
//! restores that bed and first takes [`SETTLE_STEPS`] untimed steps, which rebuild the
//! warm-start memory a restore lacks.

use std::time::Instant;

use twin::engine::{Checkpoint, CheckpointFile};
use twin::scene::Override;
use twin::{Scene, Twin};

/// Steps after a restore before timing starts (see the module docs).
const SETTLE_STEPS: u64 = 20;

struct Options {
    steps: u64,
    runs: usize,
    scenes: Vec<String>,
    threads: Vec<usize>,
    state: Option<String>,
}

fn options() -> Options {
    let mut o = Options {
        steps: 400,
        runs: 3,
        scenes: Vec::new(),
        threads: vec![1, 2],
        state: None,
    };
    // `cargo bench` passes --bench; `cargo test --all-targets` does not: then run a quick
    // smoke check on the small scene instead of the benchmark.
    let benchmarking = std::env::args().any(|a| a == "--bench");
    if !benchmarking {
        o.steps = 20;
        o.runs = 1;
        o.scenes = vec!["scenes/small.toml".into()];
    }
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--steps" => o.steps = args.next().and_then(|v| v.parse().ok()).expect("--steps N"),
            "--runs" => o.runs = args.next().and_then(|v| v.parse().ok()).expect("--runs N"),
            "--scene" => o.scenes.push(args.next().expect("--scene FILE")),
            "--state" => o.state = Some(args.next().expect("--state CHECKPOINT.json")),
            "--threads" => {
                o.threads = args
                    .next()
                    .expect("--threads 1,2")
                    .split(',')
                    .map(|t| t.parse().expect("thread count"))
                    .collect()
            }
            _ => {} // cargo bench passes --bench
        }
    }
    if o.scenes.is_empty() && benchmarking {
        o.scenes = vec!["scenes/paper.toml".into(), "scenes/reduced.toml".into()];
    }
    o
}

fn load(spec: &str) -> Scene {
    let (file, sets) = spec.split_once(':').unwrap_or((spec, ""));
    let path = format!("{}/../{file}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let overrides: Vec<Override> = sets
        .split(';')
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap())
        .collect();
    Scene::from_toml(&text)
        .unwrap()
        .with_overrides(&overrides)
        .unwrap()
}

fn checkpoint(path: &str) -> Checkpoint {
    let path = format!("{}/../{path}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let file: CheckpointFile = serde_json::from_str(&text).unwrap();
    file.into_checkpoint()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let o = options();
    println!(
        "machine: {} cores ({})",
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        cpu_name()
    );
    println!(
        "{:<44} {:>3} {:>6} {:>13} {:>10} {:>7} {:>7} {:>7} {:>7} {:>9} {:>9}",
        "scene",
        "thr",
        "beads",
        "particle-st/s",
        "RTF",
        "solve",
        "detect",
        "sweeps",
        "at_cap",
        "ovl_mean",
        "ovl_max"
    );
    for spec in &o.scenes {
        let scene = load(spec);
        // Condition the bed once so every run starts from the same sheared state.
        let conditioned = match &o.state {
            Some(path) => Twin::from_checkpoint(&scene, &checkpoint(path)).unwrap(),
            None => {
                let mut twin = Twin::new(&scene).unwrap();
                twin.advance(o.steps);
                twin
            }
        };
        let start = conditioned.state();
        for &threads in &o.threads {
            let mut rates = Vec::new();
            let mut last = None;
            for _ in 0..o.runs {
                let mut twin = Twin::from_state(&scene, &start).unwrap();
                twin.set_threads(threads).unwrap();
                twin.advance(SETTLE_STEPS);
                let before = (
                    twin.neighbour_rebuilds(),
                    *twin.stage_times(),
                    twin.convergence(),
                );
                let t = Instant::now();
                twin.advance(o.steps);
                let wall = t.elapsed().as_secs_f64();
                rates.push(twin.particle_count() as f64 * o.steps as f64 / wall);
                last = Some((twin, before));
            }
            let (twin, (rebuilds_before, times_before, convergence_before)) =
                last.expect("at least one run");
            let rebuilds = twin.neighbour_rebuilds() - rebuilds_before;
            let rate = median(rates);
            let rtf = rate / twin.particle_count() as f64 * twin.step_s();
            // Stage seconds and solver figures of the timed steps only.
            let stages: Vec<(&str, f64)> = twin
                .stage_times()
                .stages()
                .iter()
                .zip(times_before.stages())
                .map(|(after, before)| (after.0, after.1 - before.1))
                .collect();
            let total: f64 = stages.iter().map(|s| s.1).sum();
            let share =
                |name: &str| stages.iter().find(|s| s.0 == name).map_or(0.0, |s| s.1) / total;
            let convergence = twin.convergence().since(&convergence_before).report();
            let summary = twin.summary();
            println!(
                "{:<44} {:>3} {:>6} {:>13.3e} {:>10.3e} {:>6.1}% {:>6.1}% {:>7.1} {:>6.1}% {:>8.4}% {:>8.3}%",
                spec,
                threads,
                twin.particle_count(),
                rate,
                rtf,
                100.0 * share("solve"),
                100.0 * share("detect"),
                convergence.mean_sweeps,
                100.0 * convergence.at_sweep_cap_fraction,
                100.0 * summary.overlap.mean_fraction_of_d,
                100.0 * summary.overlap.max_fraction_of_d
            );
            for w in &summary.warnings {
                println!("    warning: {w}");
            }
            println!(
                "    stresses: bottom {:.0} / {:.0} Pa, lid {:.0} / {:.0} Pa, film {:.4} mm",
                summary.normal_stress_pa.bottom.mean,
                summary.shear_stress_pa.bottom.mean,
                summary.normal_stress_pa.top.mean,
                summary.shear_stress_pa.top.mean,
                1e3 * summary.film_thickness_m.mean
            );
            let detail: Vec<String> = stages
                .iter()
                .map(|(n, s)| format!("{n} {:.1}", s / o.steps as f64 * 1e6))
                .collect();
            println!("    us per step: {}", detail.join(", "));
            println!(
                "    neighbour rebuilds: {rebuilds} in {} steps ({:.3} per step)",
                o.steps,
                rebuilds as f64 / o.steps as f64
            );
        }
    }
}

fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}
