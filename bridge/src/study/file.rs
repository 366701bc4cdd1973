//! The study file (TOML): a reference scene at its finest settings, the operating points it
//! is judged at, and the knobs that trade accuracy for time. Every field is documented in
//! `docs/src/study.md`; unknown keys are errors, and [`StudyFile::validate`] names the
//! field and its allowed range.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use twin::scene::Override;

use crate::BridgeError;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyFile {
    /// Names the study's report and Slurm jobs.
    pub name: String,
    pub reference: Reference,
    pub measure: Measure,
    #[serde(default)]
    pub timing: Timing,
    /// Where the study is judged: at least one.
    pub points: Vec<Point>,
    /// What is varied, one knob at a time from the reference.
    #[serde(default)]
    pub knobs: Vec<Knob>,
    /// Groups of knob names whose values are crossed (every combination), e.g.
    /// `[["step", "section"]]`.
    #[serde(default)]
    pub cross: Vec<Vec<String>>,
    /// Error bands the findings are stated for, fractions (default 5 %, 10 %, 15 %).
    #[serde(default = "default_bands")]
    pub bands: Vec<f64>,
    /// With it, the report also draws the paper's comparison: wall stresses against the
    /// shear rate U/H at every point, with fitted log-log slopes.
    pub comparison: Option<Comparison>,
}

/// The paper's comparison (its Figs. 9 and 10) drawn from the study's points.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Comparison {
    /// Solve the continuum tier at every point beside the particle runs.
    #[serde(default)]
    pub continuum: bool,
    /// A soft-sphere DEM's points (JSON, relative to the study file; written by
    /// `benches/liggghts/comparison.py`), drawn beside the twin's where one matches a point.
    pub dem: Option<PathBuf>,
}

/// The reference: every run is this scene, at a point, with knob settings on top.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reference {
    /// Scene file, relative to the study file; the built-in paper scene when absent.
    pub scene: Option<PathBuf>,
    /// Overrides that make the scene's finest settings (`time.step_s=5e-7`).
    #[serde(default)]
    pub set: Vec<String>,
    /// Seeds of the reference's beds at each point; their spread is the noise floor. The
    /// knob runs use the first.
    pub seeds: Vec<u64>,
    /// A checkpoint of the reference scene (relative to the study file) that the beds of
    /// its points start from instead of a new bed, sheared `measure.prepare_s` at each point
    /// from there: a bed already sheared long enough to forget its packing.
    pub start: Option<PathBuf>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Measure {
    /// Sim time a new bed is sheared at the point, at the reference settings, before it is
    /// saved as the point's prepared bed (once per point, bed-shaping knob value and seed).
    pub prepare_s: f64,
    /// Sim time each run goes on from the bed at its own settings before measuring.
    pub warmup_s: f64,
    /// Sim time each run measures (the summary's autocorrelation-corrected statistics).
    pub window_s: f64,
}

/// How runs are timed: one at a time, after the measuring runs, from the same beds.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    /// Sim time of one timed repeat.
    pub sim_s: f64,
    /// Repeats per run and thread count; the median is reported.
    pub repeats: u32,
    /// Thread counts timed (results do not depend on them, so only time is measured).
    pub threads: Vec<usize>,
    /// Particle-steps per second per core assumed by `--plan`'s CPU estimate before any run
    /// of the study has measured its own.
    pub estimate_particle_steps_per_s: f64,
}

impl Default for Timing {
    fn default() -> Self {
        Timing {
            sim_s: 2e-3,
            repeats: 3,
            threads: vec![1],
            estimate_particle_steps_per_s: 1.0e6,
        }
    }
}

/// An operating point: overrides on the reference (and, optionally, another scene file:
/// the fixed-gap points of a load-controlled study).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Point {
    pub label: String,
    /// Scene file instead of the reference's, relative to the study file.
    pub scene: Option<PathBuf>,
    #[serde(default)]
    pub set: Vec<String>,
    /// A checkpoint its bed starts from (as `reference.start`), relative to the study file.
    pub start: Option<PathBuf>,
}

/// A knob: a list of settings, ordered from the most accurate to the cheapest, each a set
/// of overrides. With `field`, each value is one number (or bool, or string) of that field.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Knob {
    pub name: String,
    pub field: Option<String>,
    pub values: Vec<KnobValue>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub enum KnobValue {
    /// `{ label = "15 x 10 mm", set = ["cell.length_m=0.015", "cell.width_m=0.0095"] }`
    Settings { label: String, set: Vec<String> },
    /// A value of the knob's `field`.
    Value(toml::Value),
}

/// One value of a knob, resolved: its label and overrides.
#[derive(Debug, Clone, PartialEq, serde::Serialize, Deserialize)]
pub struct Setting {
    pub knob: String,
    pub label: String,
    pub set: Vec<String>,
}

fn default_bands() -> Vec<f64> {
    vec![0.05, 0.10, 0.15]
}

impl StudyFile {
    /// Reads and validates a study file.
    pub fn load(path: &Path) -> Result<StudyFile, BridgeError> {
        let text = std::fs::read_to_string(path).map_err(|e| BridgeError::io(path, e))?;
        let bad = |reason: String| BridgeError::File {
            path: path.to_path_buf(),
            reason,
        };
        let study: StudyFile = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
        study.validate().map_err(bad)?;
        Ok(study)
    }

    fn validate(&self) -> Result<(), String> {
        let m = &self.measure;
        for (name, v, lo) in [
            ("measure.prepare_s", m.prepare_s, 0.0),
            ("measure.warmup_s", m.warmup_s, 0.0),
            ("measure.window_s", m.window_s, f64::MIN_POSITIVE),
            ("timing.sim_s", self.timing.sim_s, f64::MIN_POSITIVE),
        ] {
            if !(v.is_finite() && v >= lo && v <= 100.0) {
                return Err(format!(
                    "{name} = {}: must be a number of seconds in {}0, 100]",
                    twin::number(v),
                    if lo > 0.0 { "(" } else { "[" }
                ));
            }
        }
        if !(1..=100).contains(&self.timing.repeats) {
            return Err(format!(
                "timing.repeats = {}: must be in [1, 100]",
                self.timing.repeats
            ));
        }
        if self.timing.threads.is_empty() || self.timing.threads.iter().any(|&t| t == 0 || t > 256)
        {
            return Err("timing.threads: must list thread counts in [1, 256]".into());
        }
        let e = self.timing.estimate_particle_steps_per_s;
        if !(e.is_finite() && e > 0.0) {
            return Err(format!(
                "timing.estimate_particle_steps_per_s = {}: must be > 0",
                twin::number(e)
            ));
        }
        if self.reference.seeds.is_empty() {
            return Err("reference.seeds: must list at least one seed".into());
        }
        if self.points.is_empty() {
            return Err("points: must list at least one operating point".into());
        }
        let starts =
            self.reference.start.is_some() || self.points.iter().any(|p| p.start.is_some());
        if starts && self.reference.seeds.len() > 1 {
            return Err(format!(
                "reference.seeds = {:?}: beds started from a checkpoint are the same bed whatever the seed, so a study with a `start` takes one seed",
                self.reference.seeds
            ));
        }
        if self.bands.is_empty()
            || self
                .bands
                .iter()
                .any(|b| !(b.is_finite() && *b > 0.0 && *b < 10.0))
        {
            return Err("bands: must list fractions in (0, 10), e.g. [0.05, 0.1]".into());
        }
        let mut labels: Vec<&str> = self.points.iter().map(|p| p.label.as_str()).collect();
        labels.sort_unstable();
        if let Some(w) = labels.windows(2).find(|w| w[0] == w[1]) {
            return Err(format!("points: the label {:?} is used twice", w[0]));
        }
        let mut names: Vec<&str> = self.knobs.iter().map(|k| k.name.as_str()).collect();
        names.sort_unstable();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return Err(format!("knobs: the name {:?} is used twice", w[0]));
        }
        for knob in &self.knobs {
            if knob.values.is_empty() {
                return Err(format!("knobs.{}: has no values", knob.name));
            }
            knob.settings()?;
        }
        for group in &self.cross {
            if group.len() < 2 {
                return Err(format!(
                    "cross {group:?}: a crossing needs two knobs or more"
                ));
            }
            for name in group {
                if !self.knobs.iter().any(|k| &k.name == name) {
                    return Err(format!("cross {group:?}: no knob is named {name:?}"));
                }
            }
        }
        let all_sets = self
            .reference
            .set
            .iter()
            .chain(self.points.iter().flat_map(|p| &p.set));
        for text in all_sets {
            text.parse::<Override>()
                .map_err(|e| format!("{text:?}: {e}"))?;
        }
        Ok(())
    }

    /// The checkpoint a point's bed starts from, relative to the study file's directory: its
    /// own `start`, else the reference's when the point keeps the reference scene.
    pub fn start_path(&self, base: &Path, point: &Point) -> Option<PathBuf> {
        let start = match (&point.start, &point.scene) {
            (Some(own), _) => Some(own),
            (None, None) => self.reference.start.as_ref(),
            (None, Some(_)) => None,
        };
        start.map(|p| base.join(p))
    }

    /// The reference scene of a point, relative to the study file's directory.
    pub fn scene_path(&self, base: &Path, point: &Point) -> Option<PathBuf> {
        point
            .scene
            .as_ref()
            .or(self.reference.scene.as_ref())
            .map(|p| base.join(p))
    }
}

impl Knob {
    /// Its values as labelled override lists.
    pub fn settings(&self) -> Result<Vec<Setting>, String> {
        self.values
            .iter()
            .map(|v| {
                let (label, set) = match (v, &self.field) {
                    (KnobValue::Settings { label, set }, _) => (label.clone(), set.clone()),
                    (KnobValue::Value(value), Some(field)) => {
                        let text = match value {
                            toml::Value::String(s) => s.clone(),
                            toml::Value::Float(x) => twin::number(*x),
                            other => other.to_string(),
                        };
                        (text.clone(), vec![format!("{field}={text}")])
                    }
                    (KnobValue::Value(value), None) => {
                        return Err(format!(
                            "knobs.{}: the value {value} needs the knob's `field`, or write it as {{ label = \"...\", set = [\"key=value\"] }}",
                            self.name
                        ))
                    }
                };
                for text in &set {
                    text.parse::<Override>()
                        .map_err(|e| format!("knobs.{}: {text:?}: {e}", self.name))?;
                }
                Ok(Setting {
                    knob: self.name.clone(),
                    label,
                    set,
                })
            })
            .collect()
    }
}
