//! `sheartwin run`: the twin live on ROS 2.
//!
//! The engine steps on its own thread, driven by [`sim`] (no async in the physics); the ROS
//! side runs on tokio with ros2-client. They talk through crossbeam channels: samples go out
//! through a bounded channel that the driver never waits on (a full channel drops and
//! counts), commands (setpoints, pause, resume, reset, stop) come in through an unbounded one
//! from [`inputs`]. A publish thread ([`publish`]) turns samples into messages, so a slow
//! subscriber never stalls the simulation and a stalled simulation never blocks ROS.

pub mod inputs;
pub mod publish;
pub mod sim;

pub use publish::RunEnd;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use clap::{Args, ValueEnum};
use msgs::channels::{ChannelId, Direction, CHANNELS, DEFAULT_NAMESPACE, NODE_NAME};
use ros2_client::{NodeName, NodeOptions};

use crate::foxglove::LiveServer;
use crate::mcap_log::{default_path, McapLog, RunInfo};
use crate::ros::{self, ros_err};
use crate::scene_file::SceneArgs;
use crate::tiers::TierName;
use crate::wire::WireGeometry;
use crate::BridgeError;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Pace {
    /// Hold sim time to wall time when the twin is faster than real time.
    Realtime,
    /// Run flat out.
    Fast,
}

impl Pace {
    pub fn name(self) -> &'static str {
        match self {
            Pace::Realtime => "realtime",
            Pace::Fast => "fast",
        }
    }
}

#[derive(Args, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// `realtime` holds sim time to wall time; `fast` runs flat out.
    #[arg(long, value_enum, default_value_t = Pace::Realtime)]
    pub pace: Pace,
    /// Stop after this much sim time, seconds, from the start (default: run until Ctrl-C).
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// ROS 2 namespace of the node and its relative topics.
    #[arg(long, default_value = DEFAULT_NAMESPACE)]
    pub namespace: String,
    /// Start paused (call the `resume` service to start stepping).
    #[arg(long)]
    pub paused: bool,
    /// Benchmark hook: write `stamp_ns handoff_monotonic_ns` for every published sample.
    #[arg(long, value_name = "FILE")]
    pub handoff_log: Option<PathBuf>,
    /// Log the run to this MCAP file (default: `runs/<start, UTC>_<scene>.mcap`).
    #[arg(long, value_name = "PATH", conflicts_with = "no_log")]
    pub mcap: Option<PathBuf>,
    /// Do not log the run to MCAP.
    #[arg(long)]
    pub no_log: bool,
    #[command(flatten)]
    pub split: crate::mcap_log::SplitArgs,
    /// Also serve every channel to the Foxglove app over its WebSocket protocol, at ADDR
    /// (`--foxglove`: 127.0.0.1:8765, loopback; `--foxglove=HOST:PORT` elsewhere).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, require_equals = true,
          default_missing_value = crate::foxglove::DEFAULT_ADDR)]
    pub foxglove: Option<SocketAddr>,
}

impl RunArgs {
    /// The bare `sheartwin`: the node on the default scene (scenes/paper.toml, or the
    /// built-in paper scene outside the repository), until Ctrl-C.
    pub fn main_job() -> RunArgs {
        RunArgs {
            scene: SceneArgs {
                scene: Some(PathBuf::from("scenes/paper.toml")).filter(|p| p.exists()),
                ..SceneArgs::default()
            },
            pace: Pace::Realtime,
            duration: None,
            namespace: DEFAULT_NAMESPACE.to_string(),
            paused: false,
            handoff_log: None,
            mcap: None,
            no_log: false,
            split: Default::default(),
            foxglove: None,
        }
    }
}

/// The channels the node publishes (`Publish`) or subscribes to (`Subscribe`): every row of
/// the table with that direction. The node builds its publishers and subscriptions from it.
pub fn channels(direction: Direction) -> Vec<ChannelId> {
    CHANNELS
        .iter()
        .filter(|c| c.direction == direction)
        .map(|c| c.id)
        .collect()
}

/// Where the node's log lines go besides `/rosout` (the front end prints them).
pub type Echo = Arc<dyn Fn(&str) + Send + Sync>;
/// Told the simulation's statistics once a second of wall time.
pub type Status = Arc<dyn Fn(&sim::Stats) + Send + Sync>;

/// What the front end sees of a run as it goes.
pub struct RunView {
    pub echo: Echo,
    pub status: Status,
}

/// How long the node stays up after its last sample so reliable writers can resend.
pub const FLUSH: Duration = Duration::from_millis(300);

/// Runs the node until a signal (SIGINT, SIGTERM, SIGHUP: [`crate::stop`]), the end of
/// `--duration` or a fatal error; the log is finished in each case but the last. `view`
/// gets the node's log lines and its statistics as it runs.
pub fn run(args: RunArgs, view: RunView) -> Result<RunEnd, BridgeError> {
    let stop = crate::stop::install()?;
    if let Some(d) = args.duration {
        crate::scene_file::check_sim_time("--duration", d)?;
    }
    ros::check_namespace(&args.namespace)?;
    args.split.check()?;
    let (domain, networks) = ros::environment()?;
    let node_name = NodeName::new(&args.namespace, NODE_NAME)
        .map_err(|e| BridgeError::Usage(format!("--namespace {}: {e:?}", args.namespace)))?;
    let outputs = crate::outputs::given(&[
        ("--mcap", args.mcap.as_deref()),
        ("--handoff-log", args.handoff_log.as_deref()),
    ]);
    crate::outputs::check(&outputs, &args.scene.inputs())?;
    let scene = args.scene.scene()?;
    let (engine, choice) = args.scene.engine(&scene, TierName::Auto)?;
    if let Some(d) = args.duration {
        crate::scene_file::periods_in("--duration", d, engine.period_s())?;
    }
    let mcap = if args.no_log {
        None
    } else {
        let info = RunInfo::new(&scene, args.pace.name(), &args.namespace, false)?
            .with_engine(engine.as_ref())
            .with_tier(&choice)
            .with_split(args.split);
        let path = match &args.mcap {
            Some(p) => p.clone(),
            None => {
                // The default directory is the one output made for the user.
                std::fs::create_dir_all("runs")
                    .map_err(|e| BridgeError::io(Path::new("runs"), e))?;
                default_path(&info)
            }
        };
        Some(Arc::new(Mutex::new(McapLog::create(&path, &info)?)))
    };
    let runtime = ros::runtime()?;
    let end = runtime.block_on(async move {
        let context = ros::context(domain, networks)?;
        let mut node = context
            .new_node(node_name, NodeOptions::new().enable_rosout(true))
            .map_err(|e| ros_err("node", e))?;
        let publishers = publish::Publishers::new(&mut node, &args.namespace)?;
        let inputs = inputs::Inputs::new(&mut node, &args.namespace)?;
        let log = publish::NodeLog {
            handle: node.logging_handle(),
            echo: view.echo.clone(),
        };
        let spinner = node.spinner().map_err(|e| ros_err("spinner", e))?;
        tokio::spawn(spinner.spin());
        let foxglove = match args.foxglove {
            Some(addr) => Some(LiveServer::start_table(addr, &args.namespace).await?),
            None => None,
        };

        let (command_tx, command_rx) = crossbeam_channel::unbounded();
        let (sample_tx, sample_rx) = crossbeam_channel::bounded(sim::HANDOFF_CAPACITY);
        let (event_tx, event_rx) = crossbeam_channel::unbounded();
        let notes = event_tx.clone();
        // Through the publish loop, so that the log keeps it as it keeps every event.
        let _ = event_tx.send(sim::Event::Log(
            sim::Level::Info,
            format!(
                "{}; {}, DAQ every {} s, pace {}, ROS_DOMAIN_ID {domain}, namespace {}",
                twin::engine::describe(engine.as_ref()),
                choice.describe(),
                scene.measure.sample_s,
                args.pace.name(),
                args.namespace
            ),
        ));
        if let Some(f) = &foxglove {
            let _ = event_tx.send(sim::Event::Log(
                sim::Level::Info,
                format!(
                    "Foxglove: serving every channel on ws://{} (in the app: Open connection, Foxglove WebSocket)",
                    f.addr()
                ),
            ));
        }
        let publish = publish::PublishLoop {
            publishers,
            log: publish::NodeLog {
                handle: node.logging_handle(),
                echo: view.echo,
            },
            status: view.status,
            geometry: WireGeometry::from_scene(&scene),
            hardware_id: node.fully_qualified_name(),
            pace: args.pace.name(),
            tier: choice.metadata(),
            handoff_log: args.handoff_log.clone(),
            mcap,
            foxglove,
        };
        let config = sim::SimConfig {
            pace: args.pace,
            duration_s: args.duration,
            start_paused: args.paused,
            tier: choice.name(),
            keeps_up: choice.keeps_up.clone(),
        };
        let channels = sim::Channels {
            commands: command_rx,
            samples: sample_tx,
            events: event_tx,
        };
        let sim_thread = std::thread::Builder::new()
            .name("twin".into())
            .spawn(move || sim::run(config, engine, channels))
            .map_err(|e| BridgeError::Thread {
                what: "simulation thread",
                source: e,
            })?;
        let (done_tx, done_rx) = tokio::sync::oneshot::channel();
        let publish_thread = std::thread::Builder::new()
            .name("publish".into())
            .spawn(move || {
                let end = publish.run(sample_rx, event_rx);
                let _ = done_tx.send(());
                (end, publish)
            })
            .map_err(|e| BridgeError::Thread {
                what: "publish thread",
                source: e,
            })?;

        let stopped_by = tokio::select! {
            _ = inputs.serve(&command_tx, &log) => None,
            signal = stop.wait() => {
                // Into the log before the run's end, which the stop makes the simulation send.
                let _ = notes.send(sim::Event::Log(
                    sim::Level::Info,
                    format!("stopping on {}", signal.name()),
                ));
                Some(signal)
            }
            _ = done_rx => None,
        };
        drop(notes);
        let _ = command_tx.send(sim::Command::Stop);
        let end = tokio::task::spawn_blocking(move || {
            let sim_ok = sim_thread.join().is_ok();
            let end = publish_thread.join();
            (sim_ok, end)
        })
        .await
        .map_err(|_| BridgeError::ThreadEnded("joining"))?;
        let (end, publish) = match end {
            (true, Ok((end, publish))) => (RunEnd { stopped_by, ..end? }, publish),
            (false, _) => return Err(BridgeError::ThreadEnded("simulation")),
            (true, Err(_)) => return Err(BridgeError::ThreadEnded("publish")),
        };
        // The writers live through the flush: a reliable reader that missed one of the
        // last samples gets it resent now (dropped writers resend nothing).
        tokio::time::sleep(FLUSH).await;
        drop(publish);
        drop(node);
        Ok::<_, BridgeError>(end)
    })?;
    runtime.shutdown_timeout(Duration::from_secs(1));
    Ok(end)
}
