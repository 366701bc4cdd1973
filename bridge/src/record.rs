//! `sheartwin record`: an offline run (no ROS) logged to MCAP exactly as `sheartwin run` logs
//! its DAQ channels and `/clock`: the same messages, built by the node's own wire mapping.

use std::path::{Path, PathBuf};

use clap::Args;
use twin::{DaqSample, Engine, Scene};

use crate::mcap_log::{self, McapLog, RunInfo};
use crate::scene_file::SceneArgs;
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
}

/// What a record wrote.
#[derive(Debug, Clone)]
pub struct Recorded {
    pub samples: Vec<DaqSample>,
    pub messages: u64,
}

pub fn run(args: &RecordArgs) -> Result<Recorded, BridgeError> {
    crate::scene_file::check_sim_time("--sim-time", args.sim_time)?;
    let outputs = crate::outputs::given(&[
        ("--mcap", Some(args.mcap.as_path())),
        ("--samples-json", args.samples_json.as_deref()),
    ]);
    crate::outputs::check(&outputs, &args.scene.inputs())?;
    let scene = args.scene.scene()?;
    let (mut engine, choice) = args.scene.engine(&scene, TierName::Reference)?;
    let info = RunInfo::new(
        &scene,
        "fast",
        msgs::channels::DEFAULT_NAMESPACE,
        args.reproducible,
    )?
    .with_engine(engine.as_ref())
    .with_tier(&choice);
    let recorded = record(engine.as_mut(), &scene, args.sim_time, &args.mcap, &info)?;
    if let Some(path) = &args.samples_json {
        let text = serde_json::to_string(&recorded.samples).expect("samples serialise");
        std::fs::write(path, text).map_err(|e| BridgeError::io(path, e))?;
    }
    Ok(recorded)
}

/// Runs `engine` for `sim_time_s` and logs every DAQ sample to `path`, each as it comes (so
/// a killed run leaves its completed chunks).
pub fn record(
    engine: &mut dyn Engine,
    scene: &Scene,
    sim_time_s: f64,
    path: &Path,
    info: &RunInfo,
) -> Result<Recorded, BridgeError> {
    let geometry = WireGeometry::from_scene(scene);
    let mut log = McapLog::create(path, info)?;
    let end = engine.periods() + (sim_time_s / engine.period_s()).round() as u64;
    let mut samples = Vec::new();
    let mut logged = Ok(());
    engine.within(&mut |engine| {
        while engine.periods() < end && logged.is_ok() {
            if let Some(s) = engine.step() {
                logged = log.write_daq(&daq_messages(&s, &geometry), mcap_log::unix_now_ns());
                samples.push(s);
            }
        }
    });
    logged?;
    if let Some(c) = engine.convergence() {
        let record = c.report().key_values().into_iter().collect();
        log.write_metadata(mcap_log::SOLVER_METADATA, record)?;
    }
    let messages = log.finish()?;
    Ok(Recorded { samples, messages })
}
