//! `sheartwin`: the command line of the shear-cell digital twin, a thin front end on the
//! `bridge` library: it parses arguments, calls the library and prints what it returns.

mod cli;

use bridge::{export, hil, import, mcap_log, node, record, replay, BridgeError};
use std::sync::Arc;

use clap::{Args, Parser, Subcommand};
use cli::progress::{SimBar, StatusLine, SHOW_AFTER};

#[derive(Parser)]
#[command(
    name = "sheartwin",
    version,
    about = "Digital twin of a granular annular shear cell"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Run the twin offline (no ROS; the particle simulation unless --tier) and print / write its channels.
    Simulate(cli::simulate::SimulateArgs),
    /// Solve the kinetic-theory continuum model of the cell.
    Continuum(cli::continuum::ContinuumArgs),
    /// Draw continuum profiles for several speeds (and particle profiles) as a PNG.
    ContinuumFigure(cli::figure::FigureArgs),
    /// Run the twin as a ROS 2 node: channels, setpoints, /clock, services, diagnostics.
    Run(node::RunArgs),
    /// Run the twin offline (no ROS) and log its channels to MCAP, as `run` logs them.
    Record(record::RecordArgs),
    /// Rewrite an MCAP log cut short (a killed run) into a complete file.
    Recover(RecoverArgs),
    /// Export an MCAP log as CSV (one file per channel, or one wide table).
    Export(export::ExportArgs),
    /// Import a lab's DAQ export (CSV) as an MCAP trace in the node's channel table.
    Import(import::ImportArgs),
    /// Drive a twin over ROS 2 with a recorded trace's inputs and judge its outputs against
    /// the trace's measurements (exit 0 pass, 1 fail, 2 bad input).
    Hil(hil::HilArgs),
    /// Calibrate the surrogate tier from particle runs of a scene (writes the calibration).
    Calibrate(bridge::calibrate::CalibrateArgs),
    /// Measure what accuracy costs in time: a study's runs against its reference, locally
    /// or as Slurm arrays, and its report (table, findings, figures).
    Study(bridge::study::StudyArgs),
    /// Publish an MCAP log on ROS 2 again, paced by its log time, with /clock (like `ros2 bag play --clock`).
    Replay(replay::ReplayArgs),
}

#[derive(Args, Debug)]
struct RecoverArgs {
    /// The damaged log.
    file: std::path::PathBuf,
    /// Where to write the complete file (default: FILE with `.recovered.mcap`).
    #[arg(long)]
    out: Option<std::path::PathBuf>,
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Some(Command::Simulate(args)) => cli::simulate::run(args),
        Some(Command::Continuum(args)) => cli::continuum::run(args),
        Some(Command::ContinuumFigure(args)) => cli::figure::run(args),
        Some(Command::Run(args)) => run(args),
        Some(Command::Record(args)) => {
            let bar = SimBar::new("record", SHOW_AFTER);
            let recorded = record::run(&args, &mut |p| bar.set(p));
            bar.finish();
            recorded.map(|r| {
                let log = if args.split.is_on() {
                    let first = mcap_log::SplitArgs::numbered(&args.mcap, 0);
                    format!("{} numbered files from {}", r.files, first.display())
                } else {
                    args.mcap.display().to_string()
                };
                eprintln!(
                    "sheartwin: {} samples, {} messages in {log}",
                    r.samples.len(),
                    r.messages
                )
            })
        }
        Some(Command::Recover(args)) => recover(args),
        Some(Command::Export(args)) => export::run(&args).map(|e| {
            if e.messages == 0 {
                eprintln!(
                    "sheartwin: {}: a complete log with no message on the twin's channels (its run stopped before the first sample): nothing to export",
                    args.file.display()
                );
            }
            for p in e.files {
                eprintln!("sheartwin: wrote {}", p.display());
            }
        }),
        Some(Command::Import(args)) => import::run(&args).map(|r| {
            for w in &r.warnings {
                eprintln!("sheartwin: warning: {}: {w}", args.csv.display());
            }
            eprintln!(
                "sheartwin: {} rows, {} messages in {}",
                r.rows,
                r.messages,
                args.out.display()
            )
        }),
        Some(Command::Hil(args)) => hil_run(args),
        Some(Command::Replay(args)) => replay_run(args),
        Some(Command::Calibrate(args)) => calibrate_run(args),
        Some(Command::Study(args)) => cli::study::run(args),
        // The main job: the ROS 2 node on the default scene.
        None => run(node::RunArgs::main_job()),
    };
    if let Err(e) = result {
        eprintln!("sheartwin: error: {e}");
        std::process::exit(e.exit_code());
    }
}

fn run(args: node::RunArgs) -> Result<(), BridgeError> {
    let line = Arc::new(StatusLine::new());
    let view = node::RunView {
        echo: Arc::new({
            let line = line.clone();
            move |text: &str| line.line(text)
        }),
        status: Arc::new({
            let line = line.clone();
            move |s: &node::sim::Stats| {
                let state = if s.paused {
                    ", paused"
                } else if s.behind.is_some() {
                    ", behind real time"
                } else {
                    ""
                };
                line.set(format!(
                    "sim {:.3} s, {} x real time, tier {}{state}",
                    s.time_s,
                    cli::progress::rate(s.real_time_factor),
                    s.tier
                ))
            }
        }),
    };
    let end = node::run(args, view);
    line.finish();
    let end = end?;
    let rate = end
        .particle_steps_per_s
        .map_or(String::new(), |r| format!(", {r:.0} particle-steps/s"));
    let signal = end
        .stopped_by
        .map_or(String::new(), |s| format!(" on {}", s.name()));
    eprintln!(
        "sheartwin: stopped{signal} at sim time {:.6} s after {:.3} s wall: {} samples published, {} publish failures{rate}",
        end.time_s, end.wall_s, end.published_samples, end.publish_failures
    );
    Ok(())
}

fn recover(args: RecoverArgs) -> Result<(), BridgeError> {
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.file.with_extension("recovered.mcap"));
    let r = mcap_log::recover(&args.file, &out)?;
    let mut lost = Vec::new();
    if r.cut_short {
        lost.push("the input's last, unfinished chunk is lost".to_string());
    }
    lost.push(format!("damaged chunks skipped: {}", r.skipped_chunks));
    if r.rebuilt_channels {
        lost.push("the channels rebuilt from the channel table".into());
    }
    if r.orphans > 0 {
        lost.push(format!("{} messages without a channel left out", r.orphans));
    }
    eprintln!(
        "sheartwin: recovered {} messages into {} ({})",
        r.messages,
        out.display(),
        lost.join("; ")
    );
    Ok(())
}

fn hil_run(args: hil::HilArgs) -> Result<(), BridgeError> {
    let bar = SimBar::new("hil", SHOW_AFTER);
    let report = hil::run(
        &args,
        &mut |line| bar.suspend(|| eprintln!("{line}")),
        &mut |p| bar.set(p),
    );
    bar.finish();
    let report = report?;
    for line in report.summary_lines() {
        eprintln!("{line}");
    }
    match report.verdict_error() {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

fn calibrate_run(args: bridge::calibrate::CalibrateArgs) -> Result<(), BridgeError> {
    let bar = SimBar::new("calibrate", SHOW_AFTER);
    let calibrated = bridge::calibrate::run(&args, &|p| bar.set(p));
    bar.finish();
    let (calibration, report) = calibrated?;
    eprintln!(
        "sheartwin: calibration `{}` of scene `{}` in {}: {:.0} CPU s ({:.0} s wall)",
        calibration.name,
        report.scene,
        args.out.display(),
        report.cpu_s,
        report.wall_s
    );
    for c in &calibration.channels {
        eprintln!(
            "  {:<32} stated error {:5.1} % ({:?}, {} points)",
            c.channel.path(),
            100.0 * c.stated_error.relative,
            c.stated_error.basis,
            c.stated_error.points
        );
    }
    for (channel, e) in &report.continuum_stated_error {
        eprintln!(
            "  continuum {channel:<22} largest error {:5.1} %",
            100.0 * e
        );
    }
    Ok(())
}

fn replay_run(args: replay::ReplayArgs) -> Result<(), BridgeError> {
    let r = replay::run(&args, &mut |line| eprintln!("sheartwin: {line}"))?;
    match r.played {
        Err(signal) => eprintln!(
            "sheartwin: replay stopped by {} before the first message",
            signal.name()
        ),
        Ok(p) => eprintln!(
            "sheartwin: replayed {} messages ({} publish failures) from {} in {:.3} s wall, {} pass{}{}: log span {:.3} s at rate {}, behind schedule at most {:.3} ms (mean {:.3} ms)",
            p.published,
            p.failures,
            args.file.display(),
            p.wall_s,
            p.passes,
            if p.passes == 1 { "" } else { "es" },
            p.interrupted
                .map_or(String::new(), |s| format!(", stopped by {}", s.name())),
            r.span_s,
            args.rate,
            p.max_lag_s * 1e3,
            p.mean_lag_s * 1e3
        ),
    }
    Ok(())
}
