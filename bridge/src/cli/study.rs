//! `sheartwin study`: the front end of [`bridge::study`], with its progress bar.

use std::io::IsTerminal;

use indicatif::{ProgressBar, ProgressStyle};

use bridge::study::{self, local::Progress, Done, StudyArgs};
use bridge::BridgeError;

pub fn run(args: StudyArgs) -> Result<(), BridgeError> {
    let exe = std::env::current_exe().map_err(|e| BridgeError::io("sheartwin", e))?;
    let bar = if std::io::stderr().is_terminal() && args.task.is_none() {
        ProgressBar::new(0)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} tasks  {msg}").expect("valid template"),
    );
    let progress = |p: Progress| {
        bar.set_length((p.done + p.running + p.left) as u64);
        bar.set_position(p.done as u64);
        bar.set_message(format!(
            "{} running, {} left, {:.0} s, eta {}",
            p.running,
            p.left,
            p.elapsed_s,
            p.eta_s.map_or("?".into(), |s| format!("{s:.0} s"))
        ));
    };
    let done = study::run(&args, &exe, &progress);
    bar.finish_and_clear();
    match done? {
        Done::Plan(text) => print!("{text}"),
        Done::Task => {}
        Done::Emitted(e) => eprintln!(
            "sheartwin: {} measuring and {} timing tasks as Slurm arrays; submit with `bash {}` (extra sbatch arguments are passed on), then `sheartwin study {} --collect`",
            e.runs,
            e.timings,
            e.submit.display(),
            args.study.display()
        ),
        Done::Report {
            outcome,
            written,
            findings,
        } => {
            if let Some(o) = outcome {
                eprintln!("sheartwin: {} tasks run, {} cached", o.ran, o.cached);
            }
            for f in findings {
                eprintln!(
                    "  {} ({:.0} %{}): {}",
                    f.question,
                    100.0 * f.band,
                    f.point.map_or(String::new(), |p| format!(", {p}")),
                    f.answer
                );
            }
            for p in written {
                eprintln!("sheartwin: wrote {}", p.display());
            }
        }
    }
    Ok(())
}
