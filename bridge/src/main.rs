//! `sheartwin`: the command line of the shear-cell digital twin.

mod continuum_cmd;
mod error;
mod export_cmd;
mod figures;
mod hil;
mod import_cmd;
mod mcap_log;
mod node;
mod record_cmd;
mod recover_cmd;
mod replay_cmd;
mod scene_file;
mod simulate;

use clap::{Parser, Subcommand};

pub use error::BridgeError;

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
    /// Run the particle simulation offline (no ROS) and print / write its channels.
    Simulate(simulate::SimulateArgs),
    /// Solve the kinetic-theory continuum model of the cell.
    Continuum(continuum_cmd::ContinuumArgs),
    /// Draw continuum profiles for several speeds (and particle profiles) as a PNG.
    ContinuumFigure(figures::FigureArgs),
    /// Run the twin as a ROS 2 node: channels, setpoints, /clock, services, diagnostics.
    Run(node::RunArgs),
    /// Run the twin offline (no ROS) and log its channels to MCAP, as `run` logs them.
    Record(record_cmd::RecordArgs),
    /// Rewrite an MCAP log cut short (a killed run) into a complete file.
    Recover(recover_cmd::RecoverArgs),
    /// Export an MCAP log as CSV (one file per channel, or one wide table).
    Export(export_cmd::ExportArgs),
    /// Import a lab's DAQ export (CSV) as an MCAP trace in the node's channel table.
    Import(import_cmd::ImportArgs),
    /// Drive a twin over ROS 2 with a recorded trace's inputs and judge its outputs against
    /// the trace's measurements (exit 0 pass, 1 fail, 2 bad input).
    Hil(hil::HilArgs),
    /// Publish an MCAP log on ROS 2 again, paced by its log time, with /clock (like `ros2 bag play --clock`).
    Replay(replay_cmd::ReplayArgs),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Some(Command::Simulate(args)) => simulate::run(args),
        Some(Command::Continuum(args)) => continuum_cmd::run(args),
        Some(Command::Run(args)) => node::run(args),
        Some(Command::ContinuumFigure(args)) => figures::run(args),
        Some(Command::Record(args)) => record_cmd::run(args),
        Some(Command::Recover(args)) => recover_cmd::run(args),
        Some(Command::Export(args)) => export_cmd::run(args),
        Some(Command::Import(args)) => import_cmd::run(args),
        Some(Command::Hil(args)) => hil::run(args),
        Some(Command::Replay(args)) => replay_cmd::run(args),
        // The main job: the ROS 2 node on the default scene.
        None => node::run(node::RunArgs::main_job()),
    };
    if let Err(e) = result {
        eprintln!("sheartwin: error: {e}");
        std::process::exit(e.exit_code());
    }
}
