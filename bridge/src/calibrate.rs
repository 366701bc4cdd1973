//! `sheartwin calibrate`: the surrogate tier's calibration, made from particle runs of a
//! scene ([`twin::surrogate::fit`]).
//!
//! Steady runs on a grid of operating points (speed x load; speed only with a fixed gap)
//! are fitted, a few more are held out to state the error, and ensembles of step runs
//! (a speed or load step from one point to another, several seeds each) give the
//! transients. Every run starts at its own point from the scene's packed bed, or from a
//! prepared bed (`--load-state`, a checkpoint moved to the run's speed and load), runs
//! `warmup_s` and then measures `window_s` (the summary's autocorrelation-corrected
//! statistics), each on one thread; runs go `jobs` at a time. From a prepared bed every seed
//! of a step ensemble starts from the same beads, so seed `k` first shears
//! `k x ensemble_spacing_s` more at the point before the step: the members are the steady
//! flow sampled at different times. The same runs also judge the
//! continuum tier at those points, so the tier table can state its error too.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use clap::Args;
use serde::Serialize;
use twin::continuum::engine::ContinuumTier;
use twin::engine::{self, Summary};
use twin::measure::BlockStats;
use twin::scene::Override;
use twin::surrogate::{
    self, Calibration, CalibrationInput, Channel, Control, FitOptions, FitReport, OperatingPoint,
    SteadyRun, StepRun,
};
use twin::Engine;
use twin::{Checkpoint, DaqSample, Scene, SetpointKind, Tier, Twin};

use crate::mcap_log::VERSION;
use crate::progress::SimProgress;
use crate::scene_file::SceneArgs;
use crate::stop::Stop;
use crate::BridgeError;

/// Hash of the physics code (`twin/src`) this binary was built from.
pub const PHYSICS_HASH: &str = env!("SHEARTWIN_PHYSICS_HASH");

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Where to write the calibration (JSON).
    #[arg(long, value_name = "FILE.json")]
    pub out: PathBuf,
    /// Where to write the fit's report: every residual, the step fits, and the continuum
    /// tier's error at the same points.
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
    /// Trough speeds of the fitted grid, m/s.
    #[arg(long, value_delimiter = ',', default_value = "1.4,2.0,2.8")]
    pub speeds: Vec<f64>,
    /// Loads of the fitted grid, Pa (ignored with a fixed gap).
    #[arg(long, value_delimiter = ',', default_value = "2500,5000,10000")]
    pub loads: Vec<f64>,
    /// Held-out points `SPEED:LOAD` (judged, not fitted).
    #[arg(long, value_delimiter = ',', default_value = "1.7:3500,2.4:7000")]
    pub held_out: Vec<String>,
    /// Steps `SPEED:LOAD>SPEED:LOAD`, each an ensemble of `--step-runs` seeds.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "1.4:5000>2.8:5000,2.8:5000>1.4:5000,2.0:2500>2.0:10000,2.0:10000>2.0:2500"
    )]
    pub steps: Vec<String>,
    /// Seeds per step ensemble.
    #[arg(long, default_value_t = 2)]
    pub step_runs: usize,
    /// Sim time before measuring, s.
    #[arg(long, default_value_t = 0.06)]
    pub warmup_s: f64,
    /// Sim time measured, s.
    #[arg(long, default_value_t = 0.12)]
    pub window_s: f64,
    /// Sim time recorded after a step, s.
    #[arg(long, default_value_t = 0.1)]
    pub after_step_s: f64,
    /// Runs at a time (each on one thread).
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// From a prepared bed (`--load-state`): the sim time between the starts of a step
    /// ensemble's members, s (several correlation times of the flow, so they are independent).
    #[arg(long, default_value_t = 0.02)]
    pub ensemble_spacing_s: f64,
}

/// What `--report` holds.
#[derive(Debug, Serialize)]
pub struct CalibrationReport {
    pub calibration: String,
    pub scene: String,
    pub scene_hash: String,
    pub cpu_s: f64,
    pub wall_s: f64,
    pub fit: FitReport,
    /// The continuum tier against the particle runs, per point and channel.
    pub continuum: Vec<TierResidual>,
    /// Largest |continuum - particles| / |particles| per channel over all points.
    pub continuum_stated_error: BTreeMap<String, f64>,
}

/// Another tier's steady mean against a particle run's.
#[derive(Debug, Serialize)]
pub struct TierResidual {
    pub label: String,
    pub point: OperatingPoint,
    pub channel: String,
    pub particles: f64,
    pub particles_sem: f64,
    pub tier: f64,
    pub relative: f64,
}

/// One unit of work.
enum Job {
    Steady {
        label: String,
        point: OperatingPoint,
        held_out: bool,
    },
    Step {
        label: String,
        before: OperatingPoint,
        after: OperatingPoint,
        seed_offset: u64,
    },
}

enum Done {
    Steady {
        run: SteadyRun,
        held_out: bool,
    },
    Step {
        label: String,
        before: OperatingPoint,
        after: OperatingPoint,
        samples: Vec<DaqSample>,
    },
}

/// Runs the particle runs, fits, writes the calibration; returns it with its report. A
/// signal stops the runs and writes nothing (a fit needs every run):
/// [`BridgeError::Interrupted`].
pub fn run(
    args: &CalibrateArgs,
    progress: &(dyn Fn(SimProgress) + Sync),
) -> Result<(Calibration, CalibrationReport), BridgeError> {
    let stop = crate::stop::install()?;
    let outputs = crate::outputs::given(&[
        ("--out", Some(args.out.as_path())),
        ("--report", args.report.as_deref()),
    ]);
    crate::outputs::check(&outputs, &args.scene.inputs())?;
    let scene = args.scene.scene()?;
    let start = args
        .scene
        .load_state
        .as_deref()
        .map(crate::scene_file::load_checkpoint)
        .transpose()?;
    for (name, v) in [
        ("--warmup-s", args.warmup_s),
        ("--window-s", args.window_s),
        ("--after-step-s", args.after_step_s),
        ("--ensemble-spacing-s", args.ensemble_spacing_s),
    ] {
        if !(v.is_finite() && v > 0.0 && v <= 10.0) {
            return Err(BridgeError::Usage(format!(
                "{name} {v}: must be in (0, 10] s"
            )));
        }
    }
    if args.jobs == 0 || args.step_runs == 0 {
        return Err(BridgeError::Usage(
            "--jobs and --step-runs must be at least 1".into(),
        ));
    }
    let fixed_gap = matches!(Control::of_scene(&scene), Control::FixedGap { .. });
    let loads: Vec<f64> = if fixed_gap {
        vec![scene.drive.load_pa]
    } else {
        args.loads.clone()
    };
    let mut jobs = Vec::new();
    for &speed_m_s in &args.speeds {
        for &load_pa in &loads {
            let point = OperatingPoint { speed_m_s, load_pa };
            jobs.push(Job::Steady {
                label: label(point),
                point,
                held_out: false,
            });
        }
    }
    for text in &args.held_out {
        let point = parse_point(text, "--held-out")?;
        jobs.push(Job::Steady {
            label: label(point),
            point,
            held_out: true,
        });
    }
    for text in &args.steps {
        let (a, b) = text.split_once('>').ok_or_else(|| {
            BridgeError::Usage(format!("--steps {text}: expected SPEED:LOAD>SPEED:LOAD"))
        })?;
        let (before, after) = (parse_point(a, "--steps")?, parse_point(b, "--steps")?);
        for k in 0..args.step_runs {
            jobs.push(Job::Step {
                label: format!("{}>{}", label(before), label(after)),
                before,
                after,
                seed_offset: k as u64,
            });
        }
    }
    // Every point is a legal scene before anything runs.
    for job in &jobs {
        let points = match job {
            Job::Steady { point, .. } => vec![*point],
            Job::Step { before, after, .. } => vec![*before, *after],
        };
        for p in points {
            at_point(&scene, p, args.warmup_s + args.window_s)?;
        }
    }

    let started = Instant::now();
    let cpu_started = process_cpu_s();
    let total = jobs.len();
    // Sim time each job runs: warm-up then the window, or (after a prepared bed's spacing)
    // warm-up then the step's aftermath.
    let job_s = |job: &Job| match job {
        Job::Steady { .. } => args.warmup_s + args.window_s,
        Job::Step { seed_offset, .. } => {
            spacing_s(&scene, args, start.as_ref(), *seed_offset)
                + args.warmup_s
                + args.after_step_s
        }
    };
    let total_s: f64 = jobs.iter().map(job_s).sum();
    let next = AtomicUsize::new(0);
    // Jobs finished and their sim time.
    let finished = Mutex::new((0usize, 0.0f64));
    let results: Mutex<Vec<(usize, Result<Done, BridgeError>)>> = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..args.jobs.min(total) {
            s.spawn(|| loop {
                if stop.signal().is_some() {
                    break;
                }
                let k = next.fetch_add(1, Ordering::SeqCst);
                let Some(job) = jobs.get(k) else { break };
                let Some(done) = run_job(&scene, start.as_ref(), args, job, stop).transpose()
                else {
                    break;
                };
                let (n, done_s) = {
                    let mut f = finished.lock().expect("no panic");
                    *f = (f.0 + 1, f.1 + job_s(job));
                    *f
                };
                progress(SimProgress {
                    done_s,
                    total_s,
                    runs: Some((n, total)),
                });
                results.lock().expect("no panic").push((k, done));
            });
        }
    });
    let mut results = results.into_inner().expect("no panic");
    if let Some(signal) = stop.signal() {
        return Err(BridgeError::Interrupted {
            signal,
            what: format!(
                "{} of {total} runs done; nothing written (the fit needs every run)",
                results.len()
            ),
        });
    }
    results.sort_by_key(|(k, _)| *k);

    let mut runs = Vec::new();
    let mut held_out = Vec::new();
    let mut ensembles: BTreeMap<String, (OperatingPoint, OperatingPoint, Vec<Vec<DaqSample>>)> =
        BTreeMap::new();
    // Every thread of the process: the runs' workers, and nothing else of weight.
    let cpu_s = process_cpu_s() - cpu_started;
    for (_, done) in results {
        match done? {
            Done::Steady { run, held_out: h } => {
                if h {
                    held_out.push(run);
                } else {
                    runs.push(run);
                }
            }
            Done::Step {
                label,
                before,
                after,
                samples,
            } => {
                ensembles
                    .entry(label)
                    .or_insert_with(|| (before, after, Vec::new()))
                    .2
                    .push(samples);
            }
        }
    }
    let step_time_s = args.warmup_s;
    let steps = ensembles
        .iter()
        .map(|(label, (before, after, runs))| {
            StepRun::from_samples(label, *before, *after, step_time_s, runs)
        })
        .collect::<Result<Vec<_>, _>>()?;

    let name = args
        .out
        .file_stem()
        .map_or(scene.name.clone(), |s| s.to_string_lossy().into_owned());
    let input = CalibrationInput {
        name: name.clone(),
        physics_hash: PHYSICS_HASH.to_string(),
        version: VERSION.to_string(),
        cpu_budget_s: cpu_s,
        made_by: made_by(args),
        runs: runs.clone(),
        held_out: held_out.clone(),
        steps,
        options: FitOptions {
            gravity_term: !fixed_gap && loads.len() > 1,
            ..FitOptions::default()
        },
    };
    let (calibration, fit) = surrogate::fit(&scene, &input)?;
    let text = serde_json::to_string_pretty(&calibration).expect("calibrations serialise");
    std::fs::write(&args.out, text + "\n").map_err(|e| BridgeError::io(&args.out, e))?;

    let continuum = continuum_residuals(&scene, args, runs.iter().chain(&held_out))?;
    let mut continuum_stated_error = BTreeMap::new();
    for r in &continuum {
        let e = continuum_stated_error
            .entry(r.channel.clone())
            .or_insert(0.0_f64);
        *e = e.max(r.relative.abs());
    }
    let report = CalibrationReport {
        calibration: name,
        scene: scene.name.clone(),
        scene_hash: scene.calibration_hash(),
        cpu_s,
        wall_s: started.elapsed().as_secs_f64(),
        fit,
        continuum,
        continuum_stated_error,
    };
    if let Some(path) = &args.report {
        let text = serde_json::to_string_pretty(&report).expect("reports serialise");
        std::fs::write(path, text + "\n").map_err(|e| BridgeError::io(path, e))?;
    }
    Ok((calibration, report))
}

fn made_by(args: &CalibrateArgs) -> String {
    let mut words: Vec<String> = std::env::args().skip(1).collect();
    if words.is_empty() {
        words.push(format!("calibrate --out {}", args.out.display()));
    }
    format!("sheartwin {}", words.join(" "))
}

fn label(p: OperatingPoint) -> String {
    format!(
        "U{}_P{}",
        twin::number(p.speed_m_s),
        twin::number(p.load_pa)
    )
}

fn parse_point(text: &str, flag: &str) -> Result<OperatingPoint, BridgeError> {
    let bad = || BridgeError::Usage(format!("{flag} {text}: expected SPEED:LOAD, e.g. 2.0:5000"));
    let (u, p) = text.split_once(':').ok_or_else(bad)?;
    Ok(OperatingPoint {
        speed_m_s: u.trim().parse().map_err(|_| bad())?,
        load_pa: p.trim().parse().map_err(|_| bad())?,
    })
}

/// The scene at an operating point, measuring after `warmup_s`.
fn at_point(scene: &Scene, p: OperatingPoint, warmup_s: f64) -> Result<Scene, BridgeError> {
    let sets = [
        format!("drive.speed_m_s={}", p.speed_m_s),
        format!("drive.load_pa={}", p.load_pa),
        format!("measure.warmup_s={warmup_s}"),
    ];
    let overrides = sets
        .iter()
        .map(|s| s.parse::<Override>())
        .collect::<Result<Vec<_>, _>>()?;
    Ok(scene.with_overrides(&overrides)?)
}

/// `twin.advance(steps)` in slices, so that a signal stops it within milliseconds (`None`).
fn advance(twin: &mut Twin, steps: u64, stop: Stop) -> Option<Vec<DaqSample>> {
    const SLICE: u64 = 100;
    let mut samples = Vec::new();
    let mut left = steps;
    while left > 0 {
        if stop.signal().is_some() {
            return None;
        }
        let n = left.min(SLICE);
        samples.extend(twin.advance(n));
        left -= n;
    }
    Some(samples)
}

/// The extra sim time seed `seed_offset` of a step ensemble shears before its warm-up, in
/// whole DAQ samples so that every member's samples fall at the same times: none from the
/// packed bed, where the seed makes another bed.
fn spacing_s(
    scene: &Scene,
    args: &CalibrateArgs,
    start: Option<&Checkpoint>,
    seed_offset: u64,
) -> f64 {
    match start {
        Some(_) => member_offset_s(scene.measure.sample_s, args.ensemble_spacing_s, seed_offset),
        None => 0.0,
    }
}

/// `seed_offset x spacing_s`, rounded to whole samples of `sample_s`.
fn member_offset_s(sample_s: f64, spacing_s: f64, seed_offset: u64) -> f64 {
    (seed_offset as f64 * spacing_s / sample_s).round() * sample_s
}

/// A twin of `scene` on one thread, from the prepared bed when there is one.
fn new_twin(scene: &Scene, start: Option<&Checkpoint>) -> Result<Twin, BridgeError> {
    let mut twin = match start {
        Some(checkpoint) => crate::scene_file::twin_at_scene_setpoints(scene, checkpoint)?,
        None => Twin::new(scene)?,
    };
    twin.set_threads(1)?;
    Ok(twin)
}

/// One run; `None` when a signal stopped it.
fn run_job(
    scene: &Scene,
    start: Option<&Checkpoint>,
    args: &CalibrateArgs,
    job: &Job,
    stop: Stop,
) -> Result<Option<Done>, BridgeError> {
    match job {
        Job::Steady {
            label,
            point,
            held_out,
        } => {
            let scene = at_point(scene, *point, args.warmup_s)?;
            let mut twin = new_twin(&scene, start)?;
            let steps = scene
                .steps_in(args.warmup_s + args.window_s)
                .unwrap_or_default();
            if advance(&mut twin, steps, stop).is_none() {
                return Ok(None);
            }
            let summary = Engine::summary(&twin);
            let stats = Channel::ALL
                .into_iter()
                .filter_map(|c| channel_stats(&summary, c).map(|s| (c, s)));
            Ok(Some(Done::Steady {
                run: SteadyRun::from_stats(label, *point, stats, scene.measure.block_s),
                held_out: *held_out,
            }))
        }
        Job::Step {
            label,
            before,
            after,
            seed_offset,
        } => {
            let mut scene = at_point(scene, *before, args.warmup_s)?;
            scene.seed += 1000 * (seed_offset + 1);
            let mut twin = new_twin(&scene, start)?;
            let spacing = scene
                .steps_in(spacing_s(&scene, args, start, *seed_offset))
                .unwrap_or_default();
            if advance(&mut twin, spacing, stop).is_none() {
                return Ok(None);
            }
            // Every member's samples on the same clock: sim time since its warm-up began
            // (a prepared bed's sim time goes on from its checkpoint's).
            let recording_from_s = twin.time_s();
            let steps = scene.steps_in(args.warmup_s).unwrap_or_default();
            let Some(mut samples) = advance(&mut twin, steps, stop) else {
                return Ok(None);
            };
            // Only what changes steps: a speed step keeps the load and the other way round.
            if after.speed_m_s != before.speed_m_s {
                twin.apply(SetpointKind::Speed, after.speed_m_s)?;
            }
            if after.load_pa != before.load_pa {
                twin.apply(SetpointKind::Load, after.load_pa)?;
            }
            let steps = scene.steps_in(args.after_step_s).unwrap_or_default();
            let Some(after_step) = advance(&mut twin, steps, stop) else {
                return Ok(None);
            };
            samples.extend(after_step);
            for sample in &mut samples {
                sample.time_s -= recording_from_s;
            }
            Ok(Some(Done::Step {
                label: label.clone(),
                before: *before,
                after: *after,
                samples,
            }))
        }
    }
}

/// The statistics of `channel` in a summary, by its path (`shear_stress_pa.top`); `None`
/// for a side wall the scene does not have.
pub fn channel_stats(summary: &Summary, channel: Channel) -> Option<BlockStats> {
    let mut value = serde_json::to_value(summary).ok()?;
    for key in channel.path().split('.') {
        value = value.get(key)?.clone();
    }
    serde_json::from_value(value).ok()
}

/// The continuum tier at each run's point against the run.
fn continuum_residuals<'a>(
    scene: &Scene,
    args: &CalibrateArgs,
    runs: impl Iterator<Item = &'a SteadyRun>,
) -> Result<Vec<TierResidual>, BridgeError> {
    let mut out = Vec::new();
    for run in runs {
        let at = at_point(scene, run.point, 0.0)?;
        let tier = Tier::Continuum(Box::new(ContinuumTier::for_scene(&at)));
        let mut engine = engine::build(&at, &tier, None)?;
        let mut queue = twin::SetpointQueue::default();
        engine::drive_to(engine.as_mut(), &mut queue, args.window_s.min(0.05));
        let summary = engine.summary();
        for (channel, particles) in &run.channels {
            let Some(model) = channel_stats(&summary, *channel) else {
                continue;
            };
            out.push(TierResidual {
                label: run.label.clone(),
                point: run.point,
                channel: channel.path().to_string(),
                particles: particles.mean,
                particles_sem: particles.sem,
                tier: model.mean,
                relative: (model.mean - particles.mean) / particles.mean.abs(),
            });
        }
    }
    Ok(out)
}

/// CPU time of this process, all threads, s.
fn process_cpu_s() -> f64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::ProcessCPUTime);
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

#[cfg(test)]
mod tests {
    use super::member_offset_s;

    #[test]
    fn ensemble_members_start_whole_samples_apart() {
        assert_eq!(member_offset_s(1e-3, 0.02, 0), 0.0);
        assert!((member_offset_s(1e-3, 0.02, 3) - 0.06).abs() < 1e-15);
        // 2.4 samples apart rounds to 2: the members' samples fall at the same times.
        assert!((member_offset_s(1e-3, 0.0024, 1) - 0.002).abs() < 1e-15);
        assert!((member_offset_s(1e-3, 0.0024, 2) - 0.005).abs() < 1e-15);
    }
}
