//! One task of a study, as its own process (`sheartwin study FILE --out DIR --task N`, run
//! by `--jobs` or by a Slurm array task): a measuring run or a timing run, which prepares
//! the bed it starts from first if no other task has (under a file lock, so tasks sharing a
//! bed make it once). Results are written whole or not at all (a temporary file renamed),
//! so a killed task leaves nothing a resumed study would mistake for a result.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use twin::engine::CheckpointFile;
use twin::{Checkpoint, Engine, Scene, Twin};

use super::plan::{Bed, Plan, Run, Task, Timing};
use crate::scene_file::{load_checkpoint, twin_at_scene_setpoints};
use crate::BridgeError;

/// What a measuring run writes: its run and the twin's summary of it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunResult {
    pub run: Run,
    /// `simulate --json`'s summary of the run ([`twin::RunSummary`]).
    pub summary: serde_json::Value,
    pub machine: String,
}

/// What a timing run writes.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TimingResult {
    pub timing: Timing,
    pub particles: usize,
    /// Wall time per simulated second of each repeat.
    pub wall_per_sim_s: Vec<f64>,
    /// Their median.
    pub median_wall_per_sim_s: f64,
    pub real_time_factor: f64,
    pub particle_steps_per_s: f64,
    pub machine: String,
    /// The 1-minute load average as the timing began (`/proc/loadavg`; NaN where there is
    /// none): a figure timed beside other work is slower than the machine.
    pub load_average_1min: f64,
}

/// The study's directories under `--out`.
pub struct Layout {
    pub root: PathBuf,
}

impl Layout {
    pub fn beds(&self) -> PathBuf {
        self.root.join("beds")
    }
    pub fn results(&self) -> PathBuf {
        self.root.join("results")
    }
    pub fn logs(&self) -> PathBuf {
        self.root.join("logs")
    }
    pub fn bed(&self, key: &str) -> PathBuf {
        self.beds().join(format!("{key}.json"))
    }
    pub fn run_result(&self, key: &str) -> PathBuf {
        self.results().join(format!("run-{key}.json"))
    }
    pub fn timing_result(&self, key: &str) -> PathBuf {
        self.results().join(format!("timing-{key}.json"))
    }

    /// The result file of task `index` of `plan`.
    pub fn result_of(&self, plan: &Plan, index: usize) -> Option<PathBuf> {
        match plan.task(index)? {
            Task::Run(r) => Some(self.run_result(&r.key)),
            Task::Timing(t) => Some(self.timing_result(&t.key)),
        }
    }

    pub fn create(&self) -> Result<(), BridgeError> {
        for dir in [self.beds(), self.results(), self.logs()] {
            std::fs::create_dir_all(&dir).map_err(|e| BridgeError::io(&dir, e))?;
        }
        Ok(())
    }
}

/// Runs task `index` of `plan` and writes its result.
pub fn execute(plan: &Plan, layout: &Layout, index: usize) -> Result<(), BridgeError> {
    layout.create()?;
    let task = plan.task(index).ok_or_else(|| {
        BridgeError::Usage(format!(
            "--task {index}: the study has {} tasks (0 to {})",
            plan.tasks(),
            plan.tasks().saturating_sub(1)
        ))
    })?;
    let machine = machine();
    match task {
        Task::Run(run) => {
            let checkpoint = ensure_bed(layout, plan.bed(&run.bed))?;
            let scene = scene_of(&run.scene_toml)?;
            let mut twin = Twin::from_checkpoint(&scene, &checkpoint)?;
            twin.set_threads(1)?;
            twin.advance(steps(&scene, run.warmup_s + run.window_s));
            let summary = serde_json::to_value(twin.summary()).expect("summaries serialise");
            let result = RunResult {
                run: run.clone(),
                summary,
                machine,
            };
            write_whole(&layout.run_result(&run.key), &result)
        }
        Task::Timing(timing) => {
            let run = plan.run(&timing.run);
            let checkpoint = ensure_bed(layout, plan.bed(&run.bed))?;
            let scene = scene_of(&run.scene_toml)?;
            let n = steps(&scene, timing.sim_s);
            let load_average_1min = load_average_1min();
            let mut walls = Vec::new();
            let mut particles = 0;
            for _ in 0..timing.repeats {
                let mut twin = Twin::from_checkpoint(&scene, &checkpoint)?;
                twin.set_threads(timing.threads)?;
                particles = twin.particle_count();
                let started = Instant::now();
                twin.advance(n);
                walls.push(started.elapsed().as_secs_f64() / (n as f64 * scene.time.step_s));
            }
            let median = median(&walls);
            let result = TimingResult {
                timing: timing.clone(),
                particles,
                wall_per_sim_s: walls,
                median_wall_per_sim_s: median,
                real_time_factor: 1.0 / median,
                particle_steps_per_s: particles as f64 / (median * scene.time.step_s),
                machine,
                load_average_1min,
            };
            write_whole(&layout.timing_result(&timing.key), &result)
        }
    }
}

pub fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn steps(scene: &Scene, duration_s: f64) -> u64 {
    (duration_s / scene.time.step_s).round() as u64
}

fn scene_of(toml_text: &str) -> Result<Scene, BridgeError> {
    Ok(Scene::from_toml(toml_text)?)
}

/// The bed's checkpoint: read, or prepared now (one task at a time per bed).
fn ensure_bed(layout: &Layout, bed: &Bed) -> Result<Checkpoint, BridgeError> {
    let path = layout.bed(&bed.key);
    let lock_path = path.with_extension("lock");
    let lock = File::create(&lock_path).map_err(|e| BridgeError::io(&lock_path, e))?;
    // Released when `lock` is dropped; another task waits here while this one prepares.
    lock.lock().map_err(|e| BridgeError::io(&lock_path, e))?;
    if path.exists() {
        return read_bed(&path);
    }
    let scene = scene_of(&bed.scene_toml)?;
    let mut twin = match &bed.start {
        Some(start) => twin_at_scene_setpoints(&scene, &load_checkpoint(start)?)?,
        None => Twin::new(&scene)?,
    };
    twin.set_threads(1)?;
    twin.advance(steps(&scene, bed.prepare_s));
    let checkpoint = Engine::checkpoint(&twin);
    write_whole(&path, &checkpoint)?;
    Ok(checkpoint)
}

fn read_bed(path: &Path) -> Result<Checkpoint, BridgeError> {
    let text = std::fs::read_to_string(path).map_err(|e| BridgeError::io(path, e))?;
    let file: CheckpointFile = serde_json::from_str(&text).map_err(|e| BridgeError::File {
        path: path.to_path_buf(),
        reason: format!("not a prepared bed: {e}"),
    })?;
    Ok(file.into_checkpoint())
}

/// Writes `value` as JSON to a temporary file beside `path` and renames it into place.
pub fn write_whole(path: &Path, value: &impl Serialize) -> Result<(), BridgeError> {
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    let text = serde_json::to_string_pretty(value).expect("study files serialise");
    std::fs::write(&tmp, text + "\n").map_err(|e| BridgeError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| BridgeError::io(path, e))
}

/// The 1-minute load average, NaN where `/proc/loadavg` is missing.
fn load_average_1min() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|t| t.split_whitespace().next()?.parse().ok())
        .unwrap_or(f64::NAN)
}

/// The machine, in words: CPU model and core count.
pub fn machine() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, m)| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{model}, {cores} cores")
}
