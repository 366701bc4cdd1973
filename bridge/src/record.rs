//! `sheartwin record`: an offline run (no ROS) logged to MCAP exactly as `sheartwin run` logs
//! its DAQ channels and `/clock`: the same messages, built by the node's own wire mapping.

use std::path::{Path, PathBuf};

use clap::Args;
use twin::{DaqSample, Engine, Scene};

use crate::mcap_log::{self, McapLog, RunInfo};
use crate::progress::SimProgress;
use crate::scene_file::SceneArgs;
use crate::stop::{Signal, Stop};
use crate::tiers::TierName;
use crate::wire::{daq_messages, WireGeometry};
use crate::BridgeError;

#[derive(Args, Debug)]
pub struct RecordArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Simulated time to run, seconds.
    #[arg(long, default_value_t = 0.01)]
    pub sim_time: f64,
    /// The log to write.
    #[arg(long)]
    pub mcap: PathBuf,
    /// Pin version, start time and host and set publish_time = log_time, so the same run
    /// gives the same bytes.
    #[arg(long)]
    pub reproducible: bool,
    /// Also write the twin's samples as JSON (what the log must hold, for tests).
    #[arg(long, value_name = "FILE")]
    pub samples_json: Option<PathBuf>,
    #[command(flatten)]
    pub split: mcap_log::SplitArgs,
}

/// What a record wrote.
#[derive(Debug, Clone)]
pub struct Recorded {
    pub samples: Vec<DaqSample>,
    pub messages: u64,
    /// The log's files: 1, or the numbered files of a split log.
    pub files: u32,
    /// The signal that ended the run before `--sim-time` (the log is complete all the same).
    pub interrupted: Option<Signal>,
}

/// Records as the arguments say, telling `progress` how far it is. A signal ends the log
/// early, cleanly: the log and `--samples-json` hold what ran, and the result is
/// [`BridgeError::Interrupted`].
pub fn run(
    args: &RecordArgs,
    progress: &mut (dyn FnMut(SimProgress) + Send),
) -> Result<Recorded, BridgeError> {
    let stop = crate::stop::install()?;
    crate::scene_file::check_sim_time("--sim-time", args.sim_time)?;
    args.split.check()?;
    let outputs = crate::outputs::given(&[
        ("--mcap", Some(args.mcap.as_path())),
        ("--samples-json", args.samples_json.as_deref()),
    ]);
    crate::outputs::check(&outputs, &args.scene.inputs())?;
    let scene = args.scene.scene()?;
    let (mut engine, choice) = args.scene.engine(&scene, TierName::Reference)?;
    crate::scene_file::periods_in("--sim-time", args.sim_time, engine.period_s())?;
    let info = RunInfo::new(
        &scene,
        "fast",
        msgs::channels::DEFAULT_NAMESPACE,
        args.reproducible,
    )?
    .with_engine(engine.as_ref())
    .with_tier(&choice)
    .with_split(args.split);
    let start_s = engine.time_s();
    let recorded = record(
        engine.as_mut(),
        &scene,
        args.sim_time,
        &args.mcap,
        &info,
        stop,
        progress,
    )?;
    if let Some(path) = &args.samples_json {
        let text = serde_json::to_string(&recorded.samples).expect("samples serialise");
        std::fs::write(path, text).map_err(|e| BridgeError::io(path, e))?;
    }
    match recorded.interrupted {
        None => Ok(recorded),
        Some(signal) => Err(BridgeError::Interrupted {
            signal,
            what: format!(
                "stopped after {:.6} of {} s sim time; {} is complete with {} samples ({} messages)",
                engine.time_s() - start_s,
                twin::number(args.sim_time),
                args.mcap.display(),
                recorded.samples.len(),
                recorded.messages
            ),
        }),
    }
}

/// Runs `engine` for `sim_time_s` and logs every DAQ sample to `path`, each as it comes (so
/// a killed run leaves its completed chunks), telling `progress` after each; a signal
/// (`stop`) ends the run and the log early.
pub fn record(
    engine: &mut dyn Engine,
    scene: &Scene,
    sim_time_s: f64,
    path: &Path,
    info: &RunInfo,
    stop: Stop,
    progress: &mut (dyn FnMut(SimProgress) + Send),
) -> Result<Recorded, BridgeError> {
    let geometry = WireGeometry::from_scene(scene);
    let mut log = McapLog::create(path, info)?;
    let start = engine.periods();
    let end = start + (sim_time_s / engine.period_s()).round() as u64;
    let period_s = engine.period_s();
    let mut samples = Vec::new();
    let mut logged = Ok(());
    let mut interrupted = stop.signal();
    engine.within(&mut |engine| {
        while engine.periods() < end && logged.is_ok() && interrupted.is_none() {
            if let Some(s) = engine.step() {
                logged = log.write_daq(&daq_messages(&s, &geometry), mcap_log::unix_now_ns());
                samples.push(s);
                let done_s = (engine.periods() - start) as f64 * period_s;
                progress(SimProgress::of_one(done_s, sim_time_s));
            }
            interrupted = stop.signal();
        }
    });
    logged?;
    if let Some(c) = engine.convergence() {
        let record = c.report().key_values().into_iter().collect();
        log.write_metadata(mcap_log::SOLVER_METADATA, record)?;
    }
    let messages = log.finish()?;
    Ok(Recorded {
        samples,
        messages,
        files: log.files(),
        interrupted,
    })
}
