//! A study file expanded into what runs: prepared beds, measuring runs and timing runs,
//! each under a key of what it depends on (its resolved scene, its bed and a hash of the
//! physics code), so a result on disk is reused exactly when nothing it depends on changed.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use twin::scene::{apply_overrides, Override};
use twin::Scene;

use super::file::{Setting, StudyFile};
use crate::calibrate::PHYSICS_HASH;
use crate::BridgeError;

/// A prepared bed: a new bed sheared at the point's reference settings for
/// `measure.prepare_s`, saved once and started from by every run that shares it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Bed {
    pub key: String,
    pub point: String,
    pub seed: u64,
    pub particles: usize,
    pub prepare_s: f64,
    /// The bed's scene (TOML), every field resolved.
    pub scene_toml: String,
    /// The checkpoint it starts from (`start` in the study file); a new bed when `None`.
    pub start: Option<PathBuf>,
}

/// A measuring run: from its bed, `warmup_s` then `window_s` at its own settings, one thread.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Run {
    pub key: String,
    pub bed: String,
    pub warmup_s: f64,
    pub window_s: f64,
    pub particles: usize,
    pub step_s: f64,
    pub scene_toml: String,
}

/// A timing run: a run's settings from its bed, `repeats` times on `threads` threads.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Timing {
    pub key: String,
    pub run: String,
    pub threads: usize,
    pub repeats: u32,
    pub sim_s: f64,
}

/// What the report compares: a point, the knob settings on the reference (none: the
/// reference itself), a seed, and the run that measures it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Case {
    pub point: String,
    pub seed: u64,
    pub settings: Vec<Setting>,
    pub run: String,
}

impl Case {
    pub fn is_reference(&self) -> bool {
        self.settings.is_empty()
    }

    /// `step=5e-6 + section=15x10`, or `reference`.
    pub fn label(&self) -> String {
        setting_label(&self.settings)
    }
}

/// The label of a combination of settings.
pub fn setting_label(settings: &[Setting]) -> String {
    if settings.is_empty() {
        return "reference".into();
    }
    settings
        .iter()
        .map(|s| format!("{}={}", s.knob, s.label))
        .collect::<Vec<_>>()
        .join(" + ")
}

/// A combination the scene refuses, with its reason.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Skipped {
    pub point: String,
    pub settings: String,
    pub reason: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Plan {
    pub beds: Vec<Bed>,
    pub runs: Vec<Run>,
    pub timings: Vec<Timing>,
    pub cases: Vec<Case>,
    pub skipped: Vec<Skipped>,
}

/// What one task index (`--task`) is: runs first, then timings.
pub enum Task<'a> {
    Run(&'a Run),
    Timing(&'a Timing),
}

impl Plan {
    /// Expands a study file; `base` is the directory scene paths are relative to.
    pub fn of(study: &StudyFile, base: &Path) -> Result<Plan, BridgeError> {
        let mut plan = Plan {
            beds: Vec::new(),
            runs: Vec::new(),
            timings: Vec::new(),
            cases: Vec::new(),
            skipped: Vec::new(),
        };
        let combos = combinations(study)?;
        for point in &study.points {
            let path = study.scene_path(base, point);
            let base_scene = crate::scene_file::load_scene(path.as_deref(), &[])?;
            let mut sets: Vec<String> = study.reference.set.clone();
            sets.extend(point.set.iter().cloned());
            let at_point = apply(&base_scene, &sets).map_err(|e| {
                BridgeError::Usage(format!(
                    "point {:?}: the reference does not hold there: {e}",
                    point.label
                ))
            })?;
            let start = match study.start_path(base, point) {
                Some(path) => {
                    let bytes = std::fs::read(&path).map_err(|e| BridgeError::io(&path, e))?;
                    Some(Start {
                        hash: hex(&Sha256::digest(&bytes)[..8]),
                        path,
                    })
                }
                None => None,
            };
            for (k, &seed) in study.reference.seeds.iter().enumerate() {
                // The first seed carries every knob; the others only the reference.
                let settings_list: &[Vec<Setting>] = if k == 0 { &combos } else { &combos[..1] };
                for settings in settings_list {
                    match plan.add(
                        study,
                        &at_point,
                        &point.label,
                        seed,
                        settings,
                        start.as_ref(),
                    ) {
                        Ok(()) => {}
                        Err(reason) if !settings.is_empty() => plan.skipped.push(Skipped {
                            point: point.label.clone(),
                            settings: setting_label(settings),
                            reason,
                        }),
                        Err(reason) => {
                            return Err(BridgeError::Usage(format!(
                                "point {:?} seed {seed}: the reference does not hold: {reason}",
                                point.label
                            )))
                        }
                    }
                }
            }
        }
        for run in plan
            .cases
            .iter()
            .filter(|c| c.seed == study.reference.seeds[0])
            .map(|c| c.run.clone())
            .collect::<Vec<_>>()
        {
            for &threads in &study.timing.threads {
                let key = hash(&[
                    "timing",
                    &run,
                    &threads.to_string(),
                    &study.timing.repeats.to_string(),
                    &study.timing.sim_s.to_string(),
                ]);
                if !plan.timings.iter().any(|t| t.key == key) {
                    plan.timings.push(Timing {
                        key,
                        run: run.clone(),
                        threads,
                        repeats: study.timing.repeats,
                        sim_s: study.timing.sim_s,
                    });
                }
            }
        }
        Ok(plan)
    }

    fn add(
        &mut self,
        study: &StudyFile,
        at_point: &Scene,
        point: &str,
        seed: u64,
        settings: &[Setting],
        start: Option<&Start>,
    ) -> Result<(), String> {
        let m = &study.measure;
        let knob_sets: Vec<String> = settings.iter().flat_map(|s| s.set.clone()).collect();
        // A setting that changes the bed goes to the bed whole: its overrides may only hold
        // together (side walls off needs the curvature force off too).
        let shaping: Vec<String> = settings
            .iter()
            .filter(|s| s.set.iter().any(|o| shapes_bed(o)))
            .flat_map(|s| s.set.clone())
            .collect();
        let mut seed_set = vec![format!("seed={seed}")];
        seed_set.extend(shaping);
        let bed_scene = resolve(at_point, &seed_set, m.prepare_s.max(0.0))?;
        let bed_toml = bed_scene.to_toml();
        let start_hash = start.map_or("new", |s| s.hash.as_str());
        let bed_key = hash(&[
            "bed",
            PHYSICS_HASH,
            &bed_toml,
            &m.prepare_s.to_string(),
            start_hash,
        ]);
        let mut run_sets = vec![format!("seed={seed}")];
        run_sets.extend(knob_sets);
        let run_scene = resolve(at_point, &run_sets, m.warmup_s)?;
        let run_toml = run_scene.to_toml();
        let run_key = hash(&[
            "run",
            PHYSICS_HASH,
            &run_toml,
            &bed_key,
            &m.warmup_s.to_string(),
            &m.window_s.to_string(),
        ]);
        if !self.beds.iter().any(|b| b.key == bed_key) {
            self.beds.push(Bed {
                key: bed_key.clone(),
                point: point.to_string(),
                seed,
                particles: bed_scene.bead_count(),
                prepare_s: m.prepare_s,
                scene_toml: bed_toml,
                start: start.map(|s| s.path.clone()),
            });
        }
        if !self.runs.iter().any(|r| r.key == run_key) {
            self.runs.push(Run {
                key: run_key.clone(),
                bed: bed_key,
                warmup_s: m.warmup_s,
                window_s: m.window_s,
                particles: run_scene.bead_count(),
                step_s: run_scene.time.step_s,
                scene_toml: run_toml,
            });
        }
        self.cases.push(Case {
            point: point.to_string(),
            seed,
            settings: settings.to_vec(),
            run: run_key,
        });
        Ok(())
    }

    /// Task `index`: runs `0..runs`, then timings.
    pub fn task(&self, index: usize) -> Option<Task<'_>> {
        if index < self.runs.len() {
            Some(Task::Run(&self.runs[index]))
        } else {
            self.timings.get(index - self.runs.len()).map(Task::Timing)
        }
    }

    /// A digest of every task's key in order: a task index means the same task only
    /// under the same plan hash.
    pub fn hash(&self) -> String {
        let keys: Vec<&str> = self
            .runs
            .iter()
            .map(|r| r.key.as_str())
            .chain(self.timings.iter().map(|t| t.key.as_str()))
            .collect();
        hash(&keys)
    }

    pub fn tasks(&self) -> usize {
        self.runs.len() + self.timings.len()
    }

    pub fn bed(&self, key: &str) -> &Bed {
        self.beds
            .iter()
            .find(|b| b.key == key)
            .expect("a plan's runs name its beds")
    }

    pub fn run(&self, key: &str) -> &Run {
        self.runs
            .iter()
            .find(|r| r.key == key)
            .expect("a plan's cases name its runs")
    }
}

/// The reference (empty) first, then every knob's values one at a time, then each
/// crossing's combinations.
fn combinations(study: &StudyFile) -> Result<Vec<Vec<Setting>>, BridgeError> {
    let mut by_name = BTreeMap::new();
    for knob in &study.knobs {
        by_name.insert(
            knob.name.clone(),
            knob.settings().map_err(BridgeError::Usage)?,
        );
    }
    let mut out: Vec<Vec<Setting>> = vec![Vec::new()];
    for knob in &study.knobs {
        out.extend(by_name[&knob.name].iter().map(|s| vec![s.clone()]));
    }
    for group in &study.cross {
        let mut product: Vec<Vec<Setting>> = vec![Vec::new()];
        for name in group {
            product = product
                .into_iter()
                .flat_map(|prefix| {
                    by_name[name].iter().map(move |s| {
                        let mut next = prefix.clone();
                        next.push(s.clone());
                        next
                    })
                })
                .collect();
        }
        out.extend(product);
    }
    // A crossing repeats the one-at-a-time settings where it meets them only by name.
    let mut seen = Vec::new();
    out.retain(|c| {
        let label = setting_label(c);
        let new = !seen.contains(&label);
        seen.push(label);
        new
    });
    Ok(out)
}

/// Overrides that change the bed itself (its geometry, inventory or walls): a run with one
/// gets a bed of its own, prepared at the reference settings with that override's setting.
fn shapes_bed(set: &str) -> bool {
    let key = set.split('=').next().unwrap_or("").trim();
    [
        "cell.",
        "beads.",
        "init.",
        "effects.side_walls",
        "effects.floating_lid",
    ]
    .iter()
    .any(|p| key.starts_with(p) || key == p.trim_end_matches('.'))
}

fn apply(scene: &Scene, sets: &[String]) -> Result<Scene, String> {
    let overrides = sets
        .iter()
        .map(|s| s.parse::<Override>())
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| e.to_string())?;
    scene.with_overrides(&overrides).map_err(|e| e.to_string())
}

/// `scene` with `sets`, measuring after `warmup_s`, its averaging block made to follow the
/// step: the smallest whole multiple of the step at or above the scene's block that divides
/// the DAQ sample period.
fn resolve(scene: &Scene, sets: &[String], warmup_s: f64) -> Result<Scene, String> {
    let overrides = sets
        .iter()
        .map(|s| s.parse::<Override>())
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| e.to_string())?;
    let mut out: Scene = apply_overrides(scene, &overrides).map_err(|e| e.to_string())?;
    out.measure.warmup_s = warmup_s;
    let step_s = out.time.step_s;
    if out.steps_in(out.measure.block_s).is_none() {
        let sample_steps = out.steps_in(out.measure.sample_s).ok_or_else(|| {
            format!(
                "time.step_s = {} does not divide measure.sample_s = {}",
                twin::number(step_s),
                twin::number(out.measure.sample_s)
            )
        })?;
        let first = (out.measure.block_s / step_s).ceil().max(1.0) as u64;
        let n = (first..=sample_steps)
            .find(|n| sample_steps % n == 0)
            .expect("sample_steps divides itself");
        out.measure.block_s = n as f64 * step_s;
    }
    out.validate().map_err(|e| e.to_string())?;
    Ok(out)
}

/// A checkpoint a point's beds start from, and a digest of its bytes (part of their key).
struct Start {
    path: PathBuf,
    hash: String,
}

/// A short hex digest of the parts.
pub fn hash(parts: &[&str]) -> String {
    let mut h = Sha256::new();
    for p in parts {
        h.update(p.as_bytes());
        h.update([0u8]);
    }
    hex(&h.finalize()[..8])
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
