//! `sheartwin study`: what accuracy costs in time. A study file ([`file`]) names a reference
//! scene at its finest settings, the operating points and the knobs; [`plan`] expands it
//! into prepared beds, measuring runs and timing runs under cache keys; each is one task, one
//! process ([`task`]), run locally `--jobs` at a time ([`local`]) or as Slurm job arrays
//! ([`slurm`]); [`report`] judges every case against the reference with its statistical
//! resolution and states the findings, [`figure`] draws them. See `docs/src/study.md`.

pub mod comparison;
pub mod figure;
pub mod file;
pub mod local;
pub mod plan;
pub mod report;
pub mod slurm;
pub mod task;

use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};

use crate::progress::SimProgress;
use crate::BridgeError;
use file::StudyFile;
use plan::{Plan, Task};
use task::{Layout, TimingResult};

#[derive(Args, Debug)]
pub struct StudyArgs {
    /// The study file (TOML), e.g. studies/small.toml.
    pub study: PathBuf,
    /// The study's directory: beds, results, logs and the report (default runs/study-NAME).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print the runs and an estimate of their CPU time; run nothing.
    #[arg(long)]
    pub plan: bool,
    /// Measuring runs at a time (each its own process on one thread); timing runs are
    /// always one at a time.
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Write job scripts for a scheduler instead of running: `ROOT/slurm/submit.sh`.
    #[arg(long, value_name = "SCHEDULER")]
    pub emit: Option<Scheduler>,
    /// Only read the results on disk and write the report (after a Slurm run).
    #[arg(long)]
    pub collect: bool,
    /// Run task K of the plan and write its result (what each job of `--jobs` and each
    /// Slurm array task runs).
    #[arg(long, value_name = "K", conflicts_with_all = ["plan", "emit", "collect"])]
    pub task: Option<usize>,
    /// With --task: refuse unless the study's plan has this hash (what `--jobs` and the
    /// Slurm scripts pass, so a study file edited after they started cannot mismatch tasks).
    #[arg(long, value_name = "HASH", requires = "task")]
    pub plan_hash: Option<String>,
    /// Where to write the report (default OUT/report).
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Scheduler {
    Slurm,
}

/// What a study command did, for the front end to print.
pub enum Done {
    Plan(String),
    Task,
    Emitted(slurm::Emitted),
    Report {
        outcome: Option<local::Outcome>,
        written: Vec<PathBuf>,
        findings: Vec<report::Finding>,
    },
}

/// A loaded study: its file, plan and directories.
pub struct Study {
    pub file: StudyFile,
    pub plan: Plan,
    pub layout: Layout,
    /// The study file's directory: what its paths are relative to.
    pub base: PathBuf,
}

impl Study {
    pub fn load(args: &StudyArgs) -> Result<Study, BridgeError> {
        let file = StudyFile::load(&args.study)?;
        let base = args
            .study
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let plan = Plan::of(&file, base)?;
        let base = base.to_path_buf();
        let root = args
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from("runs").join(format!("study-{}", file.name)));
        Ok(Study {
            file,
            plan,
            layout: Layout { root },
            base,
        })
    }
}

/// Runs `sheartwin study`; `exe` is the binary the tasks run as.
pub fn run(
    args: &StudyArgs,
    exe: &Path,
    progress: &dyn Fn(SimProgress),
) -> Result<Done, BridgeError> {
    if args.jobs == 0 || args.jobs > 1024 {
        return Err(BridgeError::Usage(format!(
            "--jobs {}: must be in [1, 1024]",
            args.jobs
        )));
    }
    let study = Study::load(args)?;
    if let Some(out) = &args.out {
        if out.is_file() {
            return Err(BridgeError::Usage(format!(
                "--out {}: is a file; the study needs a directory",
                out.display()
            )));
        }
    }
    if args.plan {
        return Ok(Done::Plan(plan_text(&study, args.jobs)));
    }
    if let Some(k) = args.task {
        if let Some(expected) = &args.plan_hash {
            let found = study.plan.hash();
            if &found != expected {
                return Err(BridgeError::Usage(format!(
                    "--plan-hash {expected}: the study's plan is now {found}: {} changed since the tasks were started; start the study again",
                    args.study.display()
                )));
            }
        }
        task::execute(&study.plan, &study.layout, k)?;
        return Ok(Done::Task);
    }
    if let Some(Scheduler::Slurm) = args.emit {
        let emitted = slurm::emit(
            exe,
            &args.study,
            &study.file.name,
            &study.plan,
            &study.layout,
        )?;
        return Ok(Done::Emitted(emitted));
    }
    let outcome = if args.collect {
        None
    } else {
        let outcome = local::run(
            exe,
            &args.study,
            &study.plan,
            &study.layout,
            args.jobs,
            progress,
        )?;
        if let Some((k, log)) = outcome.failed.first() {
            let tail = std::fs::read_to_string(log).unwrap_or_default();
            let last = tail
                .lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .unwrap_or("");
            return Err(BridgeError::Usage(format!(
                "{} of {} tasks failed; task {k}: {last} (log {})",
                outcome.failed.len(),
                outcome.ran,
                log.display()
            )));
        }
        Some(outcome)
    };
    let report = report::collect(&study.file, &study.plan, &study.layout)?;
    let dir = args
        .report
        .clone()
        .unwrap_or_else(|| study.layout.root.join("report"));
    std::fs::create_dir_all(&dir).map_err(|e| BridgeError::io(&dir, e))?;
    let json = dir.join("study.json");
    task::write_whole(&json, &report)?;
    let md = dir.join("study.md");
    std::fs::write(&md, report::markdown(&report)).map_err(|e| BridgeError::io(&md, e))?;
    let mut written = vec![json, md];
    written.extend(figure::draw_all(&report, &dir)?);
    if study.file.comparison.is_some() {
        let c = comparison::collect(&study.file, &study.plan, &study.layout, &study.base)?;
        let json = dir.join("comparison.json");
        task::write_whole(&json, &c)?;
        let md = dir.join("comparison.md");
        std::fs::write(&md, comparison::markdown(&c)).map_err(|e| BridgeError::io(&md, e))?;
        written.extend([
            json,
            md,
            comparison::figure(&c, &dir.join("comparison.png"))?,
        ]);
    }
    Ok(Done::Report {
        outcome,
        written,
        findings: report.findings,
    })
}

/// The plan as a table, with the CPU time it will take.
fn plan_text(study: &Study, jobs: usize) -> String {
    let plan = &study.plan;
    let layout = &study.layout;
    // Particle-steps per second per core: measured by this study's timing runs so far, or
    // the study file's estimate.
    let measured: Vec<f64> = plan
        .timings
        .iter()
        .filter(|t| t.threads == 1)
        .filter_map(|t| std::fs::read_to_string(layout.timing_result(&t.key)).ok())
        .filter_map(|text| serde_json::from_str::<TimingResult>(&text).ok())
        .map(|r| r.particle_steps_per_s)
        .collect();
    let (rate, basis) = if measured.is_empty() {
        (
            study.file.timing.estimate_particle_steps_per_s,
            "timing.estimate_particle_steps_per_s",
        )
    } else {
        (task::median(&measured), "this study's timing runs so far")
    };
    let cpu = |particles: usize, sim_s: f64, step_s: f64| particles as f64 * sim_s / step_s / rate;
    let mut text = format!(
        "study {}: {} points, {} beds, {} measuring runs, {} timing runs, {} skipped\n\
         {:>4}  {:<8} {:<14} {:<44} {:>6} {:>9} {:>10}  {}\n",
        study.file.name,
        study.file.points.len(),
        plan.beds.len(),
        plan.runs.len(),
        plan.timings.len(),
        plan.skipped.len(),
        "task",
        "kind",
        "point",
        "setting",
        "beads",
        "step s",
        "est CPU s",
        "state"
    );
    let (mut total, mut left) = (0.0, 0.0);
    let mut beds_counted = Vec::new();
    for k in 0..plan.tasks() {
        let (kind, run, est) = match plan.task(k).expect("k < tasks") {
            Task::Run(r) => (
                "run",
                r,
                cpu(r.particles, r.warmup_s + r.window_s, r.step_s),
            ),
            Task::Timing(t) => {
                let r = plan.run(&t.run);
                let n = t.repeats as f64 * t.threads as f64;
                ("timing", r, n * cpu(r.particles, t.sim_s, r.step_s))
            }
        };
        let bed = plan.bed(&run.bed);
        let mut est = est;
        if !beds_counted.contains(&bed.key) && !layout.bed(&bed.key).exists() {
            beds_counted.push(bed.key.clone());
            let bed_step: f64 = toml::from_str::<toml::Table>(&bed.scene_toml)
                .ok()
                .and_then(|t| t.get("time")?.get("step_s")?.as_float())
                .unwrap_or(run.step_s);
            est += cpu(bed.particles, bed.prepare_s, bed_step);
        }
        let done = layout.result_of(plan, k).is_some_and(|p| p.exists());
        let case = plan
            .cases
            .iter()
            .find(|c| c.run == run.key)
            .expect("every run has a case");
        let label = if case.is_reference() {
            format!("reference (seed {})", case.seed)
        } else {
            case.label()
        };
        text += &format!(
            "{k:>4}  {kind:<8} {:<14} {:<44} {:>6} {:>9.1e} {:>10.0}  {}\n",
            case.point,
            label,
            run.particles,
            run.step_s,
            est,
            if done { "cached" } else { "to run" }
        );
        total += est;
        if !done {
            left += est;
        }
    }
    for s in &plan.skipped {
        text += &format!("skipped: {} {}: {}\n", s.point, s.settings, s.reason);
    }
    text += &format!(
        "estimated CPU time: {total:.0} s in all, {left:.0} s still to run (at {rate:.2e} particle-steps/s per core, from {basis}); on {jobs} local jobs about {:.0} s of wall time\n",
        left / jobs as f64
    );
    text
}
