//! `sheartwin study --collect`: every case's error against the reference, channel by
//! channel, with its statistical resolution; the cost of every case in wall time; the
//! findings (per knob, the cheapest value up to which every value stays within each band;
//! the cheapest setting within each band everywhere); and the table (JSON, Markdown).
//!
//! The reference at a point is the mean over its seeds. A case's difference from it is
//! "within noise" when it is below twice the larger of the combined standard error
//! (autocorrelation-corrected sems of both) and the seed-to-seed spread of one run; such an
//! error is reported as a bound, never as zero. A band that the resolution itself exceeds
//! is "not resolved" at that case: the study cannot say.

use std::collections::BTreeMap;

use serde::Serialize;
use twin::measure::BlockStats;

use super::file::StudyFile;
use super::plan::{setting_label, Case, Plan};
use super::task::{Layout, RunResult, TimingResult};
use crate::BridgeError;

/// The wall channels and the film thickness, by their path in a summary.
pub const CHANNELS: [&str; 9] = [
    "film_thickness_m",
    "normal_stress_pa.bottom",
    "shear_stress_pa.bottom",
    "normal_stress_pa.top",
    "shear_stress_pa.top",
    "normal_stress_pa.inner",
    "shear_stress_pa.inner",
    "normal_stress_pa.outer",
    "shear_stress_pa.outer",
];

/// How many resolutions (combined standard errors or seed spreads) a difference must
/// exceed to be told from noise.
pub const NOISE_SIGMAS: f64 = 2.0;

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub study: String,
    pub machine: String,
    pub physics_hash: String,
    pub bands: Vec<f64>,
    /// CPU time of every measuring run and bed (their wall time on one thread each), s.
    pub measuring_wall_s: f64,
    /// Lowest and highest 1-minute load average as the timing runs began: near 0 on a quiet
    /// machine; above 1 the timings were taken beside other work and read slow.
    pub timing_load_average: (f64, f64),
    pub references: Vec<ReferenceAt>,
    pub cases: Vec<CaseRow>,
    pub findings: Vec<Finding>,
    pub skipped: Vec<super::plan::Skipped>,
}

/// The reference at one point: per channel, the mean over seeds and its noise.
#[derive(Debug, Clone, Serialize)]
pub struct ReferenceAt {
    pub point: String,
    pub seeds: usize,
    pub channels: BTreeMap<String, ReferenceChannel>,
    pub profiles: serde_json::Value,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct ReferenceChannel {
    pub mean: f64,
    /// Standard error of the seed mean from the runs' own sems.
    pub sem: f64,
    /// Sample standard deviation of the seeds' means (NaN with one seed).
    pub seed_sd: f64,
    /// The smallest relative difference any case could be told from here: the resolution
    /// of a case with no noise of its own. A band below it cannot judge this channel.
    pub resolution_floor: f64,
}

/// One case against the reference at its point.
#[derive(Debug, Clone, Serialize)]
pub struct CaseRow {
    pub point: String,
    pub seed: u64,
    pub label: String,
    pub settings: Vec<super::file::Setting>,
    pub run: String,
    pub particles: usize,
    pub step_s: f64,
    /// Wall time per simulated second, by thread count (median of the repeats).
    pub wall_per_sim_s: BTreeMap<usize, f64>,
    /// Real-time factor on one thread (or the fewest timed).
    pub real_time_factor: f64,
    pub particle_steps_per_s: f64,
    /// Solver and stability figures of the measuring run.
    pub mean_sweeps: f64,
    pub unconverged_fraction: f64,
    pub warnings: Vec<String>,
    pub channels: BTreeMap<String, ChannelError>,
    /// Largest |relative error| over the channels told apart from noise (0 when none is),
    /// and its channel.
    pub worst: f64,
    pub worst_channel: String,
    /// Largest error or noise bound over every channel: what the case is known to be within.
    pub worst_bound: f64,
    pub profiles: serde_json::Value,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct ChannelError {
    pub mean: f64,
    pub sem: f64,
    /// (mean - reference) / |reference|.
    pub relative: f64,
    /// The smallest relative difference told from noise here.
    pub resolution: f64,
    /// The reference's own [`ReferenceChannel::resolution_floor`].
    pub resolution_floor: f64,
    pub within_noise: bool,
}

/// A finding: for a knob (or all settings), per point and band, the answer.
#[derive(Debug, Clone, Serialize)]
pub struct Finding {
    pub question: String,
    pub band: f64,
    pub point: Option<String>,
    pub answer: String,
    pub real_time_factor: Option<f64>,
    /// Channels the band cannot judge at this point (all points for a finding over
    /// every point): the reference's own noise exceeds it. A case is still outside the
    /// band when such a channel's error is told from noise and beyond it.
    pub unjudged: Vec<String>,
}

/// Reads every result of `plan` under `layout` and judges them.
pub fn collect(study: &StudyFile, plan: &Plan, layout: &Layout) -> Result<Report, BridgeError> {
    let missing = super::local::missing(plan, layout);
    if !missing.is_empty() {
        return Err(BridgeError::Usage(format!(
            "the study is not complete: {} of {} tasks have no result yet (tasks {}); run `sheartwin study` again (it runs only those)",
            missing.len(),
            plan.tasks(),
            super::slurm::ranges(&missing)
        )));
    }
    let mut runs: BTreeMap<String, RunResult> = BTreeMap::new();
    for run in &plan.runs {
        let path = layout.run_result(&run.key);
        runs.insert(run.key.clone(), read(&path)?);
    }
    let mut timings: BTreeMap<String, BTreeMap<usize, TimingResult>> = BTreeMap::new();
    for t in &plan.timings {
        let r: TimingResult = read(&layout.timing_result(&t.key))?;
        timings
            .entry(t.run.clone())
            .or_default()
            .insert(t.threads, r);
    }
    let machine = runs
        .values()
        .next()
        .map_or_else(super::task::machine, |r| r.machine.clone());
    let measuring_wall_s = runs
        .values()
        .map(|r| r.summary["wall_time_s"].as_f64().unwrap_or(0.0))
        .sum();
    let loads = timings
        .values()
        .flat_map(|t| t.values())
        .map(|t| t.load_average_1min);
    let timing_load_average = (
        loads.clone().fold(f64::INFINITY, f64::min),
        loads.fold(f64::NEG_INFINITY, f64::max),
    );

    let mut references = Vec::new();
    for point in &study.points {
        let seeds: Vec<&Case> = plan
            .cases
            .iter()
            .filter(|c| c.point == point.label && c.is_reference())
            .collect();
        let mut channels = BTreeMap::new();
        for name in CHANNELS {
            let stats: Vec<BlockStats> = seeds
                .iter()
                .filter_map(|c| stats(&runs[&c.run].summary, name))
                .collect();
            if stats.len() != seeds.len() || stats.is_empty() {
                continue; // a side wall the scene does not have
            }
            // An input, not a response (the film of a fixed gap): nothing to judge.
            if stats.iter().all(|s| s.sd == 0.0) {
                continue;
            }
            let k = stats.len() as f64;
            let mean = stats.iter().map(|s| s.mean).sum::<f64>() / k;
            let sem = stats.iter().map(|s| s.sem * s.sem).sum::<f64>().sqrt() / k;
            let seed_sd = if stats.len() > 1 {
                (stats.iter().map(|s| (s.mean - mean).powi(2)).sum::<f64>() / (k - 1.0)).sqrt()
            } else {
                f64::NAN
            };
            let resolution_floor =
                NOISE_SIGMAS * sem.max(spread(seed_sd, stats.len())) / mean.abs();
            channels.insert(
                name.to_string(),
                ReferenceChannel {
                    mean,
                    sem,
                    seed_sd,
                    resolution_floor,
                },
            );
        }
        references.push(ReferenceAt {
            point: point.label.clone(),
            seeds: seeds.len(),
            channels,
            profiles: runs[&seeds[0].run].summary["profiles"].clone(),
        });
    }

    let mut cases = Vec::new();
    for case in plan
        .cases
        .iter()
        .filter(|c| c.seed == study.reference.seeds[0])
    {
        let reference = references
            .iter()
            .find(|r| r.point == case.point)
            .expect("every point has a reference");
        let result = &runs[&case.run];
        let s = &result.summary;
        let mut channels = BTreeMap::new();
        for (name, r) in &reference.channels {
            let Some(st) = stats(s, name) else { continue };
            let combined = (st.sem * st.sem + r.sem * r.sem).sqrt();
            let resolution =
                NOISE_SIGMAS * combined.max(spread(r.seed_sd, reference.seeds)) / r.mean.abs();
            let relative = (st.mean - r.mean) / r.mean.abs();
            channels.insert(
                name.clone(),
                ChannelError {
                    mean: st.mean,
                    sem: st.sem,
                    relative,
                    resolution,
                    resolution_floor: r.resolution_floor,
                    within_noise: relative.abs() <= resolution,
                },
            );
        }
        let (worst_channel, worst) = channels
            .iter()
            .filter(|(_, e)| !e.within_noise)
            .map(|(n, e)| (n.clone(), e.relative.abs()))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or_default();
        let worst_bound = channels
            .values()
            .map(ChannelError::bound)
            .fold(0.0, f64::max);
        let timed = timings.get(&case.run);
        let wall_per_sim_s: BTreeMap<usize, f64> = timed
            .map(|t| {
                t.iter()
                    .map(|(n, r)| (*n, r.median_wall_per_sim_s))
                    .collect()
            })
            .unwrap_or_default();
        let fewest = timed.and_then(|t| t.values().next());
        cases.push(CaseRow {
            point: case.point.clone(),
            seed: case.seed,
            label: case.label(),
            settings: case.settings.clone(),
            run: case.run.clone(),
            particles: result.run.particles,
            step_s: result.run.step_s,
            wall_per_sim_s,
            real_time_factor: fewest.map_or(f64::NAN, |t| t.real_time_factor),
            particle_steps_per_s: fewest.map_or(f64::NAN, |t| t.particle_steps_per_s),
            mean_sweeps: s["solver"]["mean_sweeps"].as_f64().unwrap_or(f64::NAN),
            unconverged_fraction: s["solver"]["unconverged_fraction"]
                .as_f64()
                .unwrap_or(f64::NAN),
            warnings: serde_json::from_value(s["warnings"].clone()).unwrap_or_default(),
            channels,
            worst,
            worst_channel,
            worst_bound,
            profiles: s["profiles"].clone(),
        });
    }
    let findings = findings(study, &references, &cases);
    Ok(Report {
        study: study.name.clone(),
        machine,
        physics_hash: crate::calibrate::PHYSICS_HASH.to_string(),
        bands: study.bands.clone(),
        measuring_wall_s,
        timing_load_average,
        references,
        cases,
        findings,
        skipped: plan.skipped.clone(),
    })
}

/// The spread of one seed's mean about a mean of `seeds` seeds (0 without a spread).
fn spread(seed_sd: f64, seeds: usize) -> f64 {
    if seed_sd.is_finite() {
        seed_sd * (1.0 + 1.0 / seeds as f64).sqrt()
    } else {
        0.0
    }
}

pub(super) fn read<T: serde::de::DeserializeOwned>(
    path: &std::path::Path,
) -> Result<T, BridgeError> {
    let text = std::fs::read_to_string(path).map_err(|e| BridgeError::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| BridgeError::File {
        path: path.to_path_buf(),
        reason: format!("not a study result: {e}"),
    })
}

/// A channel's statistics in a summary, by its dotted path.
fn stats(summary: &serde_json::Value, path: &str) -> Option<BlockStats> {
    let mut v = summary;
    for key in path.split('.') {
        v = v.get(key)?;
    }
    serde_json::from_value(v.clone()).ok()
}

impl CaseRow {
    /// Every channel within `band`, and told apart from a `band` error (resolution below it).
    /// Channels whose reference alone cannot resolve `band` are not judged (they are named
    /// in the findings), unless their error is told from noise and beyond the band.
    pub fn within(&self, band: f64) -> Verdict {
        if self
            .channels
            .values()
            .any(|e| e.relative.abs() > band && !e.within_noise)
        {
            Verdict::Outside
        } else if self
            .channels
            .values()
            .any(|e| judged(e.resolution_floor, band) && e.resolution > band)
        {
            Verdict::NotResolved
        } else {
            Verdict::Within
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Verdict {
    Within,
    Outside,
    NotResolved,
}

/// Whether a channel whose reference has `resolution_floor` is judged at `band`: its
/// reference alone resolves the band (a NaN floor, no figure, never does).
pub(super) fn judged(resolution_floor: f64, band: f64) -> bool {
    resolution_floor <= band
}

/// The answer at a point and band where the reference resolves no channel: any setting
/// would pass, which says nothing.
const NOTHING_JUDGED: &str = "nothing judged: the reference resolves no channel at this band";

/// Whether the reference at `point` resolves at least one channel at `band`.
fn judges_any(references: &[ReferenceAt], point: &str, band: f64) -> bool {
    references
        .iter()
        .filter(|r| r.point == point)
        .flat_map(|r| r.channels.values())
        .any(|c| judged(c.resolution_floor, band))
}

/// The channels at `point` (every point when `None`) that `band` cannot judge, short names.
fn unjudged(references: &[ReferenceAt], point: Option<&str>, band: f64) -> Vec<String> {
    let mut names: Vec<String> = references
        .iter()
        .filter(|r| point.is_none_or(|p| r.point == p))
        .flat_map(|r| r.channels.iter())
        .filter(|(_, c)| !judged(c.resolution_floor, band))
        .map(|(n, _)| short(n))
        .collect();
    names.sort_unstable();
    names.dedup();
    names
}

fn findings(study: &StudyFile, references: &[ReferenceAt], cases: &[CaseRow]) -> Vec<Finding> {
    let mut out = Vec::new();
    for knob in &study.knobs {
        let Ok(values) = knob.settings() else {
            continue;
        };
        for point in &study.points {
            for &band in &study.bands {
                let question = format!("{}: cheapest value within the band", knob.name);
                if !judges_any(references, &point.label, band) {
                    out.push(Finding {
                        question,
                        band,
                        point: Some(point.label.clone()),
                        answer: NOTHING_JUDGED.into(),
                        real_time_factor: None,
                        unjudged: unjudged(references, Some(&point.label), band),
                    });
                    continue;
                }
                // Values in order, most accurate first: the last one up to which all pass.
                let mut answer = None;
                let mut stopped = None;
                for v in &values {
                    let label = setting_label(std::slice::from_ref(v));
                    let Some(row) = cases
                        .iter()
                        .find(|c| c.point == point.label && c.label == label)
                    else {
                        continue; // skipped: refused by the scene
                    };
                    match row.within(band) {
                        Verdict::Within => answer = Some(row),
                        verdict => {
                            stopped = Some((v.label.clone(), verdict));
                            break;
                        }
                    }
                }
                let text = match (answer, &stopped) {
                    (Some(row), None) => format!("every value, up to {}", row.settings[0].label),
                    (Some(row), Some((v, Verdict::NotResolved))) => format!(
                        "{} (the next, {v}, is not resolved at this band)",
                        row.settings[0].label
                    ),
                    (Some(row), Some((v, _))) => {
                        format!("{} (the next, {v}, is outside)", row.settings[0].label)
                    }
                    (None, Some((v, Verdict::NotResolved))) => {
                        format!("none resolved (the first, {v}, is not resolved)")
                    }
                    (None, Some((v, _))) => format!("none (the first, {v}, is outside)"),
                    (None, None) => "no value ran".into(),
                };
                out.push(Finding {
                    question,
                    band,
                    point: Some(point.label.clone()),
                    answer: text,
                    real_time_factor: answer.map(|r| r.real_time_factor),
                    unjudged: unjudged(references, Some(&point.label), band),
                });
            }
        }
    }
    // The cheapest setting within each band at every point: its slowest point's speed.
    let mut labels: Vec<&str> = cases.iter().map(|c| c.label.as_str()).collect();
    labels.sort_unstable();
    labels.dedup();
    for &band in &study.bands {
        let mut best: Option<(&str, f64)> = None;
        for label in &labels {
            let rows: Vec<&CaseRow> = cases.iter().filter(|c| c.label == *label).collect();
            if rows.len() != study.points.len()
                || rows.iter().any(|r| r.within(band) != Verdict::Within)
            {
                continue;
            }
            let slowest = rows
                .iter()
                .map(|r| r.real_time_factor)
                .fold(f64::INFINITY, f64::min);
            if best.is_none_or(|(_, rtf)| slowest > rtf) {
                best = Some((label, slowest));
            }
        }
        let blind: Vec<&str> = study
            .points
            .iter()
            .map(|p| p.label.as_str())
            .filter(|p| !judges_any(references, p, band))
            .collect();
        let mut answer = best.map_or_else(|| "none".into(), |(l, _)| l.to_string());
        if !blind.is_empty() {
            answer += &format!(" (nothing judged at {})", blind.join(", "));
        }
        out.push(Finding {
            question: "cheapest setting within the band at every point".into(),
            band,
            point: None,
            answer,
            real_time_factor: best.map(|(_, r)| r),
            unjudged: unjudged(references, None, band),
        });
    }
    out
}

impl ChannelError {
    /// The error, or for one within noise the bound it is known to be below.
    pub fn bound(&self) -> f64 {
        if self.within_noise {
            self.resolution
        } else {
            self.relative.abs()
        }
    }
}

/// `+3.2 %`, or `±1.1 % (noise)` for a difference within noise (its bound).
pub fn error_text(e: &ChannelError) -> String {
    if e.within_noise {
        format!("<{:.1} % (noise)", 100.0 * e.resolution)
    } else {
        format!("{:+.1} %", 100.0 * e.relative)
    }
}

/// The report as Markdown: findings, then one table per point, then what was skipped.
pub fn markdown(report: &Report) -> String {
    let mut md = format!(
        "# Study `{}`\n\nMachine: {}. Physics hash {}. Measuring runs: {:.0} s of one-thread wall time.\n\
         Load average as the timings began: {:.1} to {:.1} (a quiet machine reads near 0).\n\
         Errors are relative to the reference (the mean over its seeds); `<x % (noise)` is a difference\n\
         below {NOISE_SIGMAS} x the larger of the combined standard error and the seed spread, reported as\n\
         that bound. RTF: real-time factor on one thread, median of the timing repeats.\n\n## Findings\n\n\
         Channels a band cannot judge (the reference's own noise exceeds it) are listed as not\n\
         judged; a case is still outside a band when such a channel's error is told from noise\n\
         and beyond it.\n\n\
         | question | band | point | answer | RTF | not judged |\n|---|---|---|---|---|---|\n",
        report.study,
        report.machine,
        report.physics_hash,
        report.measuring_wall_s,
        report.timing_load_average.0,
        report.timing_load_average.1
    );
    for f in &report.findings {
        md += &format!(
            "| {} | {:.0} % | {} | {} | {} | {} |\n",
            f.question,
            100.0 * f.band,
            f.point.as_deref().unwrap_or("all"),
            f.answer,
            f.real_time_factor.map_or("".into(), |r| format!("{r:.2e}")),
            f.unjudged.join(", ")
        );
    }
    for r in &report.references {
        let names: Vec<&String> = r.channels.keys().collect();
        md += &format!(
            "\n## {}\n\nReference over {} seeds: {}.\n\n| setting | beads | step s | RTF | particle-steps/s | sweeps | unconverged | {} | worst |\n|---|---|---|---|---|---|---|{}---|\n",
            r.point,
            r.seeds,
            names
                .iter()
                .map(|n| {
                    let c = &r.channels[*n];
                    format!("{n} {} (sem {}, seed sd {})", sig(c.mean), sig(c.sem), sig(c.seed_sd))
                })
                .collect::<Vec<_>>()
                .join("; "),
            names.iter().map(|n| short(n)).collect::<Vec<_>>().join(" | "),
            "---|".repeat(names.len())
        );
        for c in report.cases.iter().filter(|c| c.point == r.point) {
            let label = if c.label == "reference" {
                format!("reference, seed {} of {}", c.seed, r.seeds)
            } else {
                c.label.clone()
            };
            let errors: Vec<String> = names
                .iter()
                .map(|n| c.channels.get(*n).map_or("".into(), error_text))
                .collect();
            md += &format!(
                "| {} | {} | {:.1e} | {:.2e} | {:.2e} | {:.1} | {:.2} | {} | {} |\n",
                label,
                c.particles,
                c.step_s,
                c.real_time_factor,
                c.particle_steps_per_s,
                c.mean_sweeps,
                c.unconverged_fraction,
                errors.join(" | "),
                if c.worst_channel.is_empty() {
                    format!("<{:.1} % (noise)", 100.0 * c.worst_bound)
                } else {
                    format!("{:.1} % ({})", 100.0 * c.worst, short(&c.worst_channel))
                }
            );
        }
    }
    if !report.skipped.is_empty() {
        md += "\n## Skipped (the scene refuses them)\n\n| point | setting | reason |\n|---|---|---|\n";
        for s in &report.skipped {
            md += &format!("| {} | {} | {} |\n", s.point, s.settings, s.reason);
        }
    }
    md
}

fn sig(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.4e}")
    } else {
        "n/a".into()
    }
}

/// `normal_stress_pa.bottom` as `σ bottom`.
pub fn short(name: &str) -> String {
    name.replace("normal_stress_pa.", "σ ")
        .replace("shear_stress_pa.", "τ ")
        .replace("film_thickness_m", "film")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn error(relative: f64, resolution: f64, resolution_floor: f64) -> ChannelError {
        ChannelError {
            mean: 1.0 + relative,
            sem: 0.0,
            relative,
            resolution,
            resolution_floor,
            within_noise: relative.abs() <= resolution,
        }
    }

    fn case(channels: &[(&str, ChannelError)]) -> CaseRow {
        CaseRow {
            point: "p".into(),
            seed: 1,
            label: "step=2e-6".into(),
            settings: Vec::new(),
            run: String::new(),
            particles: 1,
            step_s: 1e-6,
            wall_per_sim_s: BTreeMap::new(),
            real_time_factor: 1.0,
            particle_steps_per_s: 1.0,
            mean_sweeps: 1.0,
            unconverged_fraction: 0.0,
            warnings: Vec::new(),
            channels: channels.iter().map(|(n, e)| (n.to_string(), *e)).collect(),
            worst: 0.0,
            worst_channel: String::new(),
            worst_bound: 0.0,
            profiles: serde_json::Value::Null,
        }
    }

    #[test]
    fn a_band_judges_only_channels_its_reference_resolves() {
        let band = 0.05;
        // Film resolved (2 %) and within; a side wall whose reference alone resolves only
        // 60 %: not judged, so the case is within.
        let mut c = case(&[
            ("film_thickness_m", error(0.01, 0.02, 0.015)),
            ("shear_stress_pa.inner", error(0.3, 0.64, 0.6)),
        ]);
        assert_eq!(c.within(band), Verdict::Within);
        // The same side wall 90 % off, beyond its noise: outside, judged or not.
        c.channels
            .insert("shear_stress_pa.inner".into(), error(0.9, 0.64, 0.6));
        assert_eq!(c.within(band), Verdict::Outside);
        // A channel the reference resolves but this case does not (its own noise): not
        // resolved.
        let c = case(&[("film_thickness_m", error(0.01, 0.08, 0.015))]);
        assert_eq!(c.within(band), Verdict::NotResolved);
        // A NaN floor (no reference figure) is never judged.
        let c = case(&[("film_thickness_m", error(0.01, f64::NAN, f64::NAN))]);
        assert_eq!(c.within(band), Verdict::Within);

        let reference = ReferenceAt {
            point: "p".into(),
            seeds: 3,
            channels: [("film_thickness_m", 0.015), ("shear_stress_pa.inner", 0.6)]
                .into_iter()
                .map(|(n, floor)| {
                    (
                        n.to_string(),
                        ReferenceChannel {
                            mean: 1.0,
                            sem: 0.0,
                            seed_sd: 0.0,
                            resolution_floor: floor,
                        },
                    )
                })
                .collect(),
            profiles: serde_json::Value::Null,
        };
        let refs = [reference];
        assert_eq!(unjudged(&refs, Some("p"), band), ["τ inner"]);
        assert!(unjudged(&refs, None, 0.7).is_empty());
        assert!(unjudged(&refs, Some("other"), band).is_empty());
        assert!(judges_any(&refs, "p", band) && !judges_any(&refs, "p", 0.01));
    }
}
