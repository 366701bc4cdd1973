//! `sheartwin record`: an offline run (no ROS) logged to MCAP exactly as `sheartwin run` logs
//! its DAQ channels and `/clock`: the same messages, built by the node's own wire mapping.

use std::path::{Path, PathBuf};

use clap::Args;
use twin::{DaqSample, Scene};

use crate::mcap_log::{self, McapLog, RunInfo};
use crate::node::wire::{daq_messages, WireGeometry};
use crate::BridgeError;

#[derive(Args, Debug)]
pub struct RecordArgs {
    /// Scene file (TOML); the built-in paper scene when omitted.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Override a scene field by its dotted path, e.g. --set drive.speed_m_s=2.8
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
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

pub fn run(args: RecordArgs) -> Result<(), BridgeError> {
    if !(args.sim_time.is_finite() && args.sim_time > 0.0) {
        return Err(BridgeError::Usage(format!(
            "--sim-time {} must be a positive number of seconds",
            args.sim_time
        )));
    }
    let scene = crate::scene_file::load_scene(args.scene.as_deref(), &args.sets)?;
    let info = RunInfo::new(
        &scene,
        "fast",
        msgs::channels::DEFAULT_NAMESPACE,
        args.reproducible,
    )?;
    let (samples, messages) = record(&scene, args.sim_time, &args.mcap, &info)?;
    if let Some(path) = &args.samples_json {
        let text = serde_json::to_string(&samples).expect("samples serialise");
        std::fs::write(path, text).map_err(|e| BridgeError::io(path, e))?;
    }
    eprintln!(
        "sheartwin: {} samples, {messages} messages in {}",
        samples.len(),
        args.mcap.display()
    );
    Ok(())
}

/// Runs `scene` for `sim_time_s` and logs every DAQ sample to `path`; returns the samples and
/// the message count.
pub fn record(
    scene: &Scene,
    sim_time_s: f64,
    path: &Path,
    info: &RunInfo,
) -> Result<(Vec<DaqSample>, u64), BridgeError> {
    let mut engine = crate::scene_file::new_engine(scene, None)?;
    let geometry = WireGeometry::from_scene(scene);
    let mut log = McapLog::create(path, info)?;
    let periods = (sim_time_s / engine.period_s()).round() as u64;
    let end = engine.periods() + periods;
    let mut samples = Vec::new();
    let mut logged = Ok(());
    // Each sample is logged as it comes, so a killed run leaves its completed chunks.
    engine.within(&mut |engine| {
        while engine.periods() < end && logged.is_ok() {
            if let Some(s) = engine.step() {
                logged = log.write_daq(&daq_messages(&s, &geometry), mcap_log::unix_now_ns());
                samples.push(s);
            }
        }
    });
    logged?;
    let messages = log.finish()?;
    Ok((samples, messages))
}
