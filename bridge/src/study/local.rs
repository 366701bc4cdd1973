//! `sheartwin study --jobs N`: the tasks a study still needs, each as its own process (the
//! same `--task` a Slurm array runs), `N` measuring runs at a time, then the timing runs one
//! at a time so that no run is timed beside another.
//!
//! SIGINT, SIGTERM or SIGHUP stop it: no task is started after the signal, the running ones
//! are killed and waited for (a task writes its bed and its result atomically, so an
//! unfinished one leaves nothing behind), and the study exits 128 + the signal's number. Run it again and it
//! goes on from the results on disk.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use super::plan::{Plan, Task};
use super::task::Layout;
use crate::progress::SimProgress;
use crate::BridgeError;

/// The sim time a task runs, s: a measuring run's warm-up and window, a timing's repeats.
fn sim_s(plan: &Plan, k: usize) -> f64 {
    match plan.task(k) {
        Some(Task::Run(r)) => r.warmup_s + r.window_s,
        Some(Task::Timing(t)) => t.sim_s * f64::from(t.repeats),
        None => 0.0,
    }
}

/// How a local study went.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub cached: usize,
    pub ran: usize,
    /// Tasks that failed, with their log file.
    pub failed: Vec<(usize, PathBuf)>,
}

/// The task indices whose result is not on disk yet.
pub fn missing(plan: &Plan, layout: &Layout) -> Vec<usize> {
    (0..plan.tasks())
        .filter(|&k| layout.result_of(plan, k).is_some_and(|p| !p.exists()))
        .collect()
}

/// Runs every missing task of `plan` with `exe study STUDY --out ROOT --task K`.
pub fn run(
    exe: &Path,
    study_file: &Path,
    plan: &Plan,
    layout: &Layout,
    jobs: usize,
    progress: &dyn Fn(SimProgress),
) -> Result<Outcome, BridgeError> {
    let stop = crate::stop::install()?;
    layout.create()?;
    let todo = missing(plan, layout);
    let cached = plan.tasks() - todo.len();
    let (runs, timings): (Vec<usize>, Vec<usize>) = todo
        .iter()
        .partition(|&&k| matches!(plan.task(k), Some(Task::Run(_))));
    let plan_hash = plan.hash();
    let total = todo.len();
    let total_s: f64 = todo.iter().map(|&k| sim_s(plan, k)).sum();
    let mut done = 0;
    let mut done_s = 0.0;
    let mut failed = Vec::new();
    let report = |done: usize, done_s: f64| {
        progress(SimProgress {
            done_s,
            total_s,
            runs: Some((done, total)),
        })
    };
    for (batch, width) in [(runs, jobs.max(1)), (timings, 1)] {
        let mut queue = batch.into_iter();
        let mut running: Vec<(usize, Child, PathBuf)> = Vec::new();
        loop {
            if let Some(signal) = stop.signal() {
                return Err(stopped(signal, running, done, total));
            }
            while running.len() < width {
                let Some(k) = queue.next() else { break };
                let log = layout.logs().join(format!("task-{k}.log"));
                let child = spawn(exe, study_file, &layout.root, k, &plan_hash, &log)?;
                running.push((k, child, log));
            }
            if running.is_empty() {
                break;
            }
            report(done, done_s);
            std::thread::sleep(Duration::from_millis(50));
            let mut still = Vec::new();
            for (k, mut child, log) in running {
                match child.try_wait() {
                    Ok(Some(status)) => {
                        done += 1;
                        done_s += sim_s(plan, k);
                        if !status.success() {
                            failed.push((k, log));
                        }
                    }
                    Ok(None) => still.push((k, child, log)),
                    Err(e) => return Err(BridgeError::io(&log, e)),
                }
            }
            running = still;
        }
    }
    report(done, done_s);
    Ok(Outcome {
        cached,
        ran: total,
        failed,
    })
}

/// Ends the running tasks after a stopping signal.
fn stopped(
    signal: crate::stop::Signal,
    running: Vec<(usize, Child, PathBuf)>,
    done: usize,
    total: usize,
) -> BridgeError {
    for (_, mut child, _) in running {
        // Already gone if it ended since the last look: nothing to kill then.
        let _ = child.kill();
        let _ = child.wait();
    }
    BridgeError::Interrupted {
        signal,
        what: format!("study stopped with {done} of {total} tasks done; run it again to go on"),
    }
}

fn spawn(
    exe: &Path,
    study: &Path,
    root: &Path,
    k: usize,
    plan_hash: &str,
    log: &Path,
) -> Result<Child, BridgeError> {
    let out = std::fs::File::create(log).map_err(|e| BridgeError::io(log, e))?;
    let err = out.try_clone().map_err(|e| BridgeError::io(log, e))?;
    Command::new(exe)
        .arg("study")
        .arg(study)
        .arg("--out")
        .arg(root)
        .arg("--task")
        .arg(k.to_string())
        .arg("--plan-hash")
        .arg(plan_hash)
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn()
        .map_err(|e| BridgeError::io(exe, e))
}
