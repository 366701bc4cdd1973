//! `sheartwin study`: the front end of [`bridge::study`], with its progress bar.

use super::progress::{SimBar, SHOW_AFTER};
use bridge::study::{self, Done, StudyArgs};
use bridge::BridgeError;

pub fn run(args: StudyArgs) -> Result<(), BridgeError> {
    let exe = std::env::current_exe().map_err(|e| BridgeError::io("sheartwin", e))?;
    let bar = SimBar::new("study", SHOW_AFTER);
    let done = study::run(&args, &exe, &|p| bar.set(p));
    bar.finish();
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
