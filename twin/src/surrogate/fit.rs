//! Fitting a calibration from particle runs.
//!
//! The input is plain data a study produces: per steady run, its operating point and every
//! channel's mean, standard error, spread and correlation time (what `simulate --json` writes
//! per channel, through [`ChannelStats::from_block_stats`]); per step, an ensemble-averaged
//! series of DAQ samples around a speed or load step ([`StepRun::from_samples`]).
//!
//! - **Steady laws**: each channel's mean over its scale is a polynomial in the similarity
//!   variable (degree at most [`FitOptions::max_degree`], and below the number of distinct
//!   values), plus the gravity term when the runs span several loads; weighted least squares
//!   with the runs' standard errors. Fluctuations: `ln(sd / scale)` and `ln(tau_int U / D)` as
//!   polynomials of the same degree, unweighted.
//! - **Film time constants**: dilation and compaction separately, each one constant for all
//!   step runs of its direction; for a trial constant every run's level before and after is
//!   fitted linearly (variable projection), and the constant minimises the summed squares.
//! - **Lags and overshoots**: per channel, the same way, with the film's fitted response
//!   driving the overshoot term.
//!
//! The stated error of a channel is the largest relative deviation of its law from the runs
//! held out of the fit (from the fitted runs when none is held out, which the calibration
//! then says).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::calibration::{
    CalibratedEnvelope, Calibration, Channel, ChannelCalibration, ChannelFit, Control, ErrorBasis,
    Law, Provenance, Similarity, StatedError, Transient,
};
use super::response::Targets;
use crate::measure::{BlockStats, DaqSample};
use crate::relax::Lag;
use crate::scene::{Effect, Scene};
use crate::TwinError;

/// A channel's statistics in one steady run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChannelStats {
    pub mean: f64,
    /// Standard error of the mean (autocorrelation-corrected).
    pub sem: f64,
    /// Standard deviation across averaging blocks.
    pub sd: f64,
    /// Integrated autocorrelation time of the block series, s.
    pub correlation_time_s: f64,
}

impl ChannelStats {
    /// From a run summary's statistics of the channel (`simulate --json`: mean, sd, sem,
    /// blocks, effective_blocks) and the averaging block: `tau_int = block_s x blocks /
    /// (2 effective_blocks)`.
    pub fn from_block_stats(stats: &BlockStats, block_s: f64) -> ChannelStats {
        ChannelStats {
            mean: stats.mean,
            sem: stats.sem,
            sd: stats.sd,
            correlation_time_s: block_s * stats.blocks as f64 / (2.0 * stats.effective_blocks),
        }
    }
}

/// An operating point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OperatingPoint {
    pub speed_m_s: f64,
    pub load_pa: f64,
}

/// One steady particle run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SteadyRun {
    /// The run's label or key (provenance).
    pub label: String,
    pub point: OperatingPoint,
    pub channels: BTreeMap<Channel, ChannelStats>,
}

impl SteadyRun {
    /// A run from its summary statistics by channel (absent side walls left out).
    pub fn from_stats(
        label: &str,
        point: OperatingPoint,
        stats: impl IntoIterator<Item = (Channel, BlockStats)>,
        block_s: f64,
    ) -> SteadyRun {
        SteadyRun {
            label: label.to_string(),
            point,
            channels: stats
                .into_iter()
                .filter(|(_, s)| !s.is_empty())
                .map(|(c, s)| (c, ChannelStats::from_block_stats(&s, block_s)))
                .collect(),
        }
    }
}

/// An ensemble-averaged step: DAQ samples around a step of speed or load at time 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRun {
    pub label: String,
    pub before: OperatingPoint,
    pub after: OperatingPoint,
    /// Runs averaged.
    pub runs: usize,
    /// Sample end times relative to the step, evenly spaced by the DAQ period, the step on a
    /// sample boundary; samples ending at or before 0 are before the step.
    pub time_s: Vec<f64>,
    /// Ensemble means by channel, one per sample.
    pub channels: BTreeMap<Channel, Vec<f64>>,
}

impl StepRun {
    /// The ensemble mean of runs' DAQ samples (each run's samples at the same times), the
    /// step at `step_time_s`.
    pub fn from_samples(
        label: &str,
        before: OperatingPoint,
        after: OperatingPoint,
        step_time_s: f64,
        ensemble: &[Vec<DaqSample>],
    ) -> Result<StepRun, TwinError> {
        let first = ensemble
            .first()
            .ok_or_else(|| bad(format!("step run `{label}`: no runs")))?;
        if ensemble.iter().any(|r| {
            r.len() != first.len()
                || r.iter()
                    .zip(first)
                    .any(|(a, b)| (a.time_s - b.time_s).abs() > 1e-9)
        }) {
            return Err(bad(format!(
                "step run `{label}`: the runs' samples are not at the same times"
            )));
        }
        let n = ensemble.len() as f64;
        let channels = Channel::ALL
            .into_iter()
            .filter_map(|c| {
                let series: Option<Vec<f64>> = (0..first.len())
                    .map(|k| {
                        ensemble
                            .iter()
                            .map(|r| c.of_sample(&r[k]))
                            .sum::<Option<f64>>()
                            .map(|s| s / n)
                    })
                    .collect();
                series.map(|s| (c, s))
            })
            .collect();
        Ok(StepRun {
            label: label.to_string(),
            before,
            after,
            runs: ensemble.len(),
            time_s: first.iter().map(|s| s.time_s - step_time_s).collect(),
            channels,
        })
    }
}

/// Choices of the fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FitOptions {
    /// Highest power of the similarity variable in a law.
    pub max_degree: usize,
    /// Fit the gravity term `G = rho g D / P` (load control with gravity, several loads).
    pub gravity_term: bool,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            max_degree: 2,
            gravity_term: true,
        }
    }
}

/// Everything a calibration is made from besides the scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationInput {
    pub name: String,
    /// Hash of the physics code the runs were made with.
    pub physics_hash: String,
    pub version: String,
    /// CPU core-seconds the runs cost.
    pub cpu_budget_s: f64,
    pub made_by: String,
    /// Fitted.
    pub runs: Vec<SteadyRun>,
    /// Judged only (the stated error).
    pub held_out: Vec<SteadyRun>,
    pub steps: Vec<StepRun>,
    pub options: FitOptions,
}

/// A steady run's residual in one channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointResidual {
    pub label: String,
    pub held_out: bool,
    pub channel: Channel,
    pub point: OperatingPoint,
    pub run_mean: f64,
    pub run_sem: f64,
    pub law: f64,
    /// `(law - run) / sem`.
    pub z: f64,
    /// `(law - run) / |run|`.
    pub relative: f64,
}

/// A step run's fit in one channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepResidual {
    pub label: String,
    pub channel: Channel,
    /// Levels before and after, fitted from this run.
    pub before: f64,
    pub after: f64,
    /// Root mean square of data - model over the run's samples.
    pub rms: f64,
    /// When the data and the model enter (and stay in) 10 % of the step around the level
    /// after; `None`: not within the series.
    pub settling_data_s: Option<f64>,
    pub settling_model_s: Option<f64>,
    /// The film's time constant fitted to this run alone (film only).
    pub own_time_constant_s: Option<f64>,
}

/// The residuals of a fit, for the calibration's report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    pub points: Vec<PointResidual>,
    pub steps: Vec<StepResidual>,
}

fn bad(reason: String) -> TwinError {
    TwinError::Calibration(reason)
}

/// Fits a calibration of `scene` from `input`.
pub fn fit(scene: &Scene, input: &CalibrationInput) -> Result<(Calibration, FitReport), TwinError> {
    scene.validate()?;
    let control = Control::of_scene(scene);
    check_runs(scene, input)?;
    let runs = &input.runs;
    let gravity_m_s2 = match &scene.effects.gravity {
        Effect::On(g) => g.acceleration_m_s2,
        Effect::Off => 0.0,
    };
    let mut calibration = Calibration {
        name: input.name.clone(),
        provenance: Provenance {
            scene: scene.name.clone(),
            scene_hash: scene.calibration_hash(),
            physics_hash: input.physics_hash.clone(),
            version: input.version.clone(),
            runs: runs.iter().map(|r| r.label.clone()).collect(),
            held_out: input.held_out.iter().map(|r| r.label.clone()).collect(),
            step_runs: input.steps.iter().map(|r| r.label.clone()).collect(),
            cpu_budget_s: input.cpu_budget_s,
            made_by: input.made_by.clone(),
        },
        control,
        similarity: Similarity {
            bead_diameter_m: scene.beads.diameter_m,
            bead_density_kg_m3: scene.beads.density_kg_m3,
            gravity_m_s2,
            x_ref: 0.0,
        },
        block_s: scene.measure.block_s,
        envelope: envelope(control, runs),
        transient: Transient::default(),
        channels: Vec::new(),
    };
    let xs: Vec<f64> = runs
        .iter()
        .map(|r| calibration.variable(r.point.speed_m_s, r.point.load_pa))
        .collect();
    calibration.similarity.x_ref = xs.iter().sum::<f64>() / xs.len() as f64;
    let mut report = FitReport {
        points: Vec::new(),
        steps: Vec::new(),
    };
    // With a fixed gap the film is the gap: nothing to fit.
    let channels: Vec<Channel> = runs[0]
        .channels
        .keys()
        .copied()
        .filter(|c| control == Control::LoadControl || *c != Channel::FilmThickness)
        .collect();
    for &channel in &channels {
        let c = fit_channel(&calibration, channel, input, &mut report)?;
        calibration.channels.push(c);
    }
    if !input.steps.is_empty() {
        fit_transients(&mut calibration, &input.steps, &mut report)?;
    }
    calibration.validate()?;
    Ok((calibration, report))
}

fn check_runs(scene: &Scene, input: &CalibrationInput) -> Result<(), TwinError> {
    let runs = &input.runs;
    let first = runs
        .first()
        .ok_or_else(|| bad("no steady runs to fit".into()))?;
    let needed = Calibration::required_channels(scene);
    for run in runs.iter().chain(&input.held_out) {
        let p = run.point;
        if !(p.speed_m_s.is_finite()
            && p.speed_m_s > 0.0
            && p.load_pa.is_finite()
            && p.load_pa > 0.0)
        {
            return Err(bad(format!(
                "run `{}`: speed and load must be positive (speed 0 cannot be calibrated)",
                run.label
            )));
        }
        let keys: Vec<_> = run.channels.keys().copied().collect();
        let first_keys: Vec<_> = first.channels.keys().copied().collect();
        if keys != first_keys {
            return Err(bad(format!(
                "run `{}` has other channels than run `{}`",
                run.label, first.label
            )));
        }
        for (c, s) in &run.channels {
            let ok = s.mean.is_finite()
                && [s.sem, s.sd, s.correlation_time_s]
                    .iter()
                    .all(|x| x.is_finite() && *x >= 0.0);
            if !ok {
                return Err(bad(format!(
                    "run `{}`, {}: mean, sem, sd and correlation time must be finite, the last three >= 0",
                    run.label,
                    c.path()
                )));
            }
        }
    }
    if let Some(missing) = needed.iter().find(|c| !first.channels.contains_key(c)) {
        return Err(bad(format!(
            "the runs have no {} (scene `{}` needs {})",
            missing.path(),
            scene.name,
            needed
                .iter()
                .map(|c| c.path())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    Ok(())
}

fn envelope(control: Control, runs: &[SteadyRun]) -> CalibratedEnvelope {
    let range = |f: &dyn Fn(&SteadyRun) -> f64| {
        let lo = runs.iter().map(f).fold(f64::INFINITY, f64::min);
        let hi = runs.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
        [lo, hi]
    };
    CalibratedEnvelope {
        speed_m_s: range(&|r| r.point.speed_m_s),
        load_pa: match control {
            Control::LoadControl => Some(range(&|r| r.point.load_pa)),
            Control::FixedGap { .. } => None,
        },
    }
}

/// Distinct values (to a relative 1e-9).
fn distinct(values: impl Iterator<Item = f64>) -> usize {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    v.dedup_by(|a, b| (*a - *b).abs() <= 1e-9 * b.abs().max(1e-300));
    v.len()
}

/// The columns of a law's design matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Columns {
    degree: usize,
    gravity: bool,
}

impl Columns {
    fn count(&self) -> usize {
        self.degree + 1 + self.gravity as usize
    }

    fn row(&self, dx: f64, g: f64) -> Vec<f64> {
        let mut row: Vec<f64> = (0..=self.degree).map(|k| dx.powi(k as i32)).collect();
        if self.gravity {
            row.push(g);
        }
        row
    }

    fn law(&self, beta: &[f64]) -> Law {
        Law {
            coefficients: beta[..=self.degree].to_vec(),
            gravity: if self.gravity {
                beta[self.degree + 1]
            } else {
                0.0
            },
        }
    }

    /// Fewer parameters: a lower degree first, then no gravity term.
    fn reduced(&self) -> Option<Columns> {
        if self.degree > 0 {
            Some(Columns {
                degree: self.degree - 1,
                ..*self
            })
        } else if self.gravity {
            Some(Columns {
                degree: 0,
                gravity: false,
            })
        } else {
            None
        }
    }
}

/// Weighted least squares `min sum w (y - A beta)^2` by the normal equations of the
/// column-scaled problem (a handful of columns); `None` when the columns are (nearly)
/// dependent.
fn least_squares(rows: &[Vec<f64>], y: &[f64], w: &[f64]) -> Option<Vec<f64>> {
    let p = rows[0].len();
    let norm: Vec<f64> = (0..p)
        .map(|j| {
            let s = rows
                .iter()
                .zip(w)
                .map(|(r, wi)| wi * r[j] * r[j])
                .sum::<f64>()
                .sqrt();
            if s > 0.0 {
                s
            } else {
                1.0
            }
        })
        .collect();
    let mut m = vec![vec![0.0; p]; p];
    let mut v = vec![0.0; p];
    for ((r, yi), wi) in rows.iter().zip(y).zip(w) {
        for j in 0..p {
            v[j] += wi * r[j] / norm[j] * yi;
            for k in 0..p {
                m[j][k] += wi * r[j] * r[k] / (norm[j] * norm[k]);
            }
        }
    }
    // Cholesky; a pivot below 1e-10 of the (unit) diagonal means dependent columns.
    let mut l = vec![vec![0.0; p]; p];
    for j in 0..p {
        let d = m[j][j] - (0..j).map(|k| l[j][k] * l[j][k]).sum::<f64>();
        if d <= 1e-10 {
            return None;
        }
        l[j][j] = d.sqrt();
        for i in j + 1..p {
            l[i][j] = (m[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>()) / l[j][j];
        }
    }
    let mut z = vec![0.0; p];
    for i in 0..p {
        z[i] = (v[i] - (0..i).map(|k| l[i][k] * z[k]).sum::<f64>()) / l[i][i];
    }
    let mut beta = vec![0.0; p];
    for i in (0..p).rev() {
        beta[i] = (z[i] - (i + 1..p).map(|k| l[k][i] * beta[k]).sum::<f64>()) / l[i][i];
    }
    Some(beta.iter().zip(&norm).map(|(b, n)| b / n).collect())
}

/// The largest set of columns (from `start` down) that the points determine.
fn fit_law(
    start: Columns,
    points: &[(f64, f64)],
    y: &[f64],
    w: &[f64],
) -> Result<(Columns, Vec<f64>), TwinError> {
    let mut columns = start;
    // Leave a degree of freedom to judge the fit by, where there are points for it.
    while columns.count() > points.len().saturating_sub(1).max(1) {
        match columns.reduced() {
            Some(c) => columns = c,
            None => break,
        }
    }
    loop {
        let rows: Vec<Vec<f64>> = points.iter().map(|&(dx, g)| columns.row(dx, g)).collect();
        if let Some(beta) = least_squares(&rows, y, w) {
            return Ok((columns, beta));
        }
        columns = columns
            .reduced()
            .ok_or_else(|| bad("the runs do not determine even a constant law".into()))?;
    }
}

fn fit_channel(
    calibration: &Calibration,
    channel: Channel,
    input: &CalibrationInput,
    report: &mut FitReport,
) -> Result<ChannelCalibration, TwinError> {
    let runs = &input.runs;
    let x_ref = calibration.similarity.x_ref;
    let point = |r: &SteadyRun| {
        let (u, p) = (r.point.speed_m_s, r.point.load_pa);
        (
            calibration.variable(u, p) - x_ref,
            calibration.gravity_number(p),
            calibration.scale(channel.quantity(), u, p),
        )
    };
    let geometry: Vec<(f64, f64, f64)> = runs.iter().map(point).collect();
    let points: Vec<(f64, f64)> = geometry.iter().map(|&(dx, g, _)| (dx, g)).collect();
    let stats: Vec<ChannelStats> = runs.iter().map(|r| r.channels[&channel]).collect();
    let y: Vec<f64> = stats
        .iter()
        .zip(&geometry)
        .map(|(s, g)| s.mean / g.2)
        .collect();
    // Weights 1 / sem^2, a zero sem floored at 1e-9 of the channel's size.
    let size = y.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
    let w: Vec<f64> = stats
        .iter()
        .zip(&geometry)
        .map(|(s, g)| (s.sem / g.2).max(1e-9 * size).powi(-2))
        .collect();
    let load_control = calibration.control == Control::LoadControl;
    let start = Columns {
        degree: input
            .options
            .max_degree
            .min(distinct(points.iter().map(|p| p.0)) - 1),
        gravity: input.options.gravity_term
            && load_control
            && calibration.similarity.gravity_m_s2 > 0.0
            && distinct(runs.iter().map(|r| r.point.load_pa)) >= 2,
    };
    let (columns, beta) = fit_law(start, &points, &y, &w)?;
    let mean = columns.law(&beta);
    // Fluctuations: ln of the scaled sd and correlation time, same degree, no gravity term.
    let log_law = |values: Vec<Option<f64>>| -> Result<Option<Law>, TwinError> {
        let (pts, ys): (Vec<(f64, f64)>, Vec<f64>) = points
            .iter()
            .zip(values)
            .filter_map(|(p, v)| v.map(|v| (*p, v.ln())))
            .unzip();
        if pts.is_empty() {
            return Ok(None);
        }
        let start = Columns {
            degree: columns.degree.min(distinct(pts.iter().map(|p| p.0)) - 1),
            gravity: false,
        };
        let (c, beta) = fit_law(start, &pts, &ys, &vec![1.0; ys.len()])?;
        Ok(Some(c.law(&beta)))
    };
    let positive = |v: f64| (v > 0.0).then_some(v);
    let sd = log_law(
        stats
            .iter()
            .zip(&geometry)
            .map(|(s, g)| positive(s.sd / g.2))
            .collect(),
    )?;
    let d = calibration.similarity.bead_diameter_m;
    let correlation = log_law(
        stats
            .iter()
            .zip(runs)
            .map(|(s, r)| positive(s.correlation_time_s * r.point.speed_m_s / d))
            .collect(),
    )?;
    // Residuals at the fitted and the held-out runs.
    let residual = |r: &SteadyRun, held_out: bool| {
        let (dx, g, scale) = point(r);
        let s = r.channels[&channel];
        let law = scale * mean.eval(dx, g);
        PointResidual {
            label: r.label.clone(),
            held_out,
            channel,
            point: r.point,
            run_mean: s.mean,
            run_sem: s.sem,
            law,
            z: if s.sem > 0.0 {
                (law - s.mean) / s.sem
            } else {
                f64::INFINITY.copysign(law - s.mean)
            },
            relative: (law - s.mean) / s.mean.abs().max(s.sem).max(1e-300),
        }
    };
    let fitted: Vec<PointResidual> = runs.iter().map(|r| residual(r, false)).collect();
    let held: Vec<PointResidual> = input.held_out.iter().map(|r| residual(r, true)).collect();
    let dof = runs.len() as f64 - columns.count() as f64;
    let chi2: f64 = fitted.iter().map(|p| p.z * p.z).sum();
    let fit = ChannelFit {
        points: runs.len(),
        parameters: columns.count(),
        chi2_per_dof: (dof > 0.0).then(|| chi2 / dof),
        max_abs_z: fitted.iter().map(|p| p.z.abs()).fold(0.0, f64::max),
        max_relative_residual: fitted.iter().map(|p| p.relative.abs()).fold(0.0, f64::max),
    };
    let (judged, basis) = if held.is_empty() {
        (&fitted, ErrorBasis::FitPoints)
    } else {
        (&held, ErrorBasis::HeldOut)
    };
    let stated_error = StatedError {
        relative: judged.iter().map(|p| p.relative.abs()).fold(0.0, f64::max),
        absolute: judged
            .iter()
            .map(|p| (p.law - p.run_mean).abs())
            .fold(0.0, f64::max),
        basis,
        points: judged.len(),
    };
    report.points.extend(fitted);
    report.points.extend(held);
    Ok(ChannelCalibration {
        channel,
        mean,
        sd,
        correlation,
        lag_s: 0.0,
        overshoot: 0.0,
        fit,
        stated_error,
    })
}

/// A step run laid out in averaging blocks.
struct Layout<'a> {
    run: &'a StepRun,
    /// Per sample: `None` before the step, else its blocks `[start, end)` after the step.
    windows: Vec<Option<(usize, usize)>>,
    blocks: usize,
}

impl<'a> Layout<'a> {
    fn new(run: &'a StepRun, block_s: f64) -> Result<Layout<'a>, TwinError> {
        let t = &run.time_s;
        let fail = |why: &str| Err(bad(format!("step run `{}`: {why}", run.label)));
        if t.len() < 5 || run.channels.values().any(|s| s.len() != t.len()) {
            return fail("needs at least 5 samples, and one value per sample in every channel");
        }
        let period = t[1] - t[0];
        let per_sample = (period / block_s).round() as usize;
        let whole = |x: f64, unit: f64| ((x / unit) - (x / unit).round()).abs() < 1e-6;
        if per_sample == 0 || !whole(period, block_s) {
            return fail("the DAQ period must be a whole number of averaging blocks");
        }
        if t.windows(2)
            .any(|w| !whole(w[1] - w[0] - period, period) || w[1] <= w[0])
            || !t.iter().all(|&x| whole(x, period))
        {
            return fail("samples must be evenly spaced with the step on a sample boundary");
        }
        let before = t.iter().filter(|&&x| x <= 1e-9 * period).count();
        if before == 0 || t.len() - before < 3 {
            return fail("needs samples before the step and at least 3 after it");
        }
        let windows: Vec<Option<(usize, usize)>> = t
            .iter()
            .map(|&x| {
                let end = (x / block_s).round();
                (end > 0.0).then(|| (end as usize - per_sample, end as usize))
            })
            .collect();
        let blocks = windows.iter().flatten().map(|w| w.1).max().unwrap_or(0);
        Ok(Layout {
            run,
            windows,
            blocks,
        })
    }

    /// The samples of a block-level response that is `pre` before the step.
    fn sampled(&self, pre: f64, blocks: &[f64]) -> Vec<f64> {
        self.windows
            .iter()
            .map(|w| match w {
                None => pre,
                Some((a, b)) => blocks[*a..*b].iter().sum::<f64>() / (b - a) as f64,
            })
            .collect()
    }

    fn duration_s(&self, block_s: f64) -> f64 {
        self.blocks as f64 * block_s
    }
}

/// Block means of a lag of `tau_s` from `initial` toward `targets[n]` (one per block): the
/// engine's arithmetic.
fn lagged(initial: f64, targets: impl Iterator<Item = f64>, dt_s: f64, tau_s: f64) -> Vec<f64> {
    let lag = Lag::new(dt_s, tau_s);
    let mut value = initial;
    targets
        .map(|target| {
            let (end, mean) = lag.step(value, target);
            value = end;
            mean
        })
        .collect()
}

/// Least squares of `data` on the given basis series; the coefficients and the residual sum
/// of squares.
fn project(bases: &[Vec<f64>], data: &[f64]) -> Option<(Vec<f64>, f64)> {
    let rows: Vec<Vec<f64>> = (0..data.len())
        .map(|k| bases.iter().map(|b| b[k]).collect())
        .collect();
    let beta = least_squares(&rows, data, &vec![1.0; data.len()])?;
    let sse = rows
        .iter()
        .zip(data)
        .map(|(r, d)| (r.iter().zip(&beta).map(|(a, b)| a * b).sum::<f64>() - d).powi(2))
        .sum();
    Some((beta, sse))
}

/// The minimiser of `f` over `[lo, hi]` on a log scale: a scan, then golden sections around
/// the best point of the scan.
fn minimise_log(f: &dyn Fn(f64) -> f64, lo: f64, hi: f64) -> f64 {
    const SCAN: usize = 48;
    let (a, b) = (lo.ln(), hi.ln());
    let at = |i: usize| a + (b - a) * i as f64 / (SCAN - 1) as f64;
    let g = |u: f64| f(u.exp());
    let best = (0..SCAN)
        .map(|i| (i, g(at(i))))
        .min_by(|p, q| p.1.total_cmp(&q.1))
        .map(|p| p.0)
        .expect("a scan");
    let (mut lo, mut hi) = (at(best.saturating_sub(1)), at((best + 1).min(SCAN - 1)));
    let ratio = 0.5 * (5f64.sqrt() - 1.0);
    let (mut c, mut d) = (hi - ratio * (hi - lo), lo + ratio * (hi - lo));
    let (mut fc, mut fd) = (g(c), g(d));
    for _ in 0..60 {
        if fc < fd {
            hi = d;
            d = c;
            fd = fc;
            c = hi - ratio * (hi - lo);
            fc = g(c);
        } else {
            lo = c;
            c = d;
            fc = fd;
            d = lo + ratio * (hi - lo);
            fd = g(d);
        }
    }
    (0.5 * (lo + hi)).exp()
}

/// Settling time: the end time of the first sample after which every sample stays within
/// 10 % of the step around `after`.
fn settling(layout: &Layout, series: &[f64], before: f64, after: f64) -> Option<f64> {
    let band = 0.1 * (after - before).abs();
    let t = &layout.run.time_s;
    let mut settled = None;
    for k in (0..series.len()).rev() {
        if t[k] <= 0.0 {
            break;
        }
        if (series[k] - after).abs() > band {
            break;
        }
        settled = Some(t[k]);
    }
    settled
}

fn film_of(run: &StepRun) -> Result<&Vec<f64>, TwinError> {
    run.channels
        .get(&Channel::FilmThickness)
        .ok_or_else(|| bad(format!("step run `{}` has no film thickness", run.label)))
}

/// The film's fit in one step run: levels before and after.
struct FilmFit {
    before: f64,
    after: f64,
}

fn fit_transients(
    calibration: &mut Calibration,
    steps: &[StepRun],
    report: &mut FitReport,
) -> Result<(), TwinError> {
    let dt = calibration.block_s;
    let layouts: Vec<Layout> = steps
        .iter()
        .map(|s| Layout::new(s, dt))
        .collect::<Result<_, _>>()?;
    let longest = layouts.iter().map(|l| l.duration_s(dt)).fold(0.0, f64::max);
    let film_channel = Channel::FilmThickness;
    let mut films: Vec<Option<(FilmFit, f64)>> = layouts.iter().map(|_| None).collect();
    if calibration.control == Control::LoadControl {
        let steady_film = |p: OperatingPoint| {
            Targets::at(calibration, p.speed_m_s, p.load_pa)
                .film_m
                .expect("load control has a film law")
        };
        let mut time_constants = [None, None];
        for (slot, grows) in [(0, true), (1, false)] {
            let members: Vec<usize> = (0..layouts.len())
                .filter(|&i| (steady_film(steps[i].after) > steady_film(steps[i].before)) == grows)
                .collect();
            if members.is_empty() {
                continue;
            }
            let fit_one = |i: usize, tau: f64| -> Option<(FilmFit, f64)> {
                let l = &layouts[i];
                let r = l.sampled(0.0, &lagged(0.0, (0..l.blocks).map(|_| 1.0), dt, tau));
                let ones = vec![1.0; r.len()];
                let (beta, sse) = project(&[ones, r], film_of(l.run).ok()?)?;
                Some((
                    FilmFit {
                        before: beta[0],
                        after: beta[0] + beta[1],
                    },
                    sse,
                ))
            };
            for &i in &members {
                film_of(&steps[i])?;
            }
            let total = |set: &[usize], tau: f64| {
                set.iter()
                    .map(|&i| fit_one(i, tau).map_or(f64::INFINITY, |f| f.1))
                    .sum::<f64>()
            };
            let tau = minimise_log(&|tau| total(&members, tau), 0.5 * dt, 10.0 * longest);
            for &i in &members {
                let own = minimise_log(&|t| total(&[i], t), 0.5 * dt, 10.0 * longest);
                let fitted = fit_one(i, tau).ok_or_else(|| {
                    bad(format!(
                        "step run `{}`: the film does not determine a step",
                        steps[i].label
                    ))
                })?;
                films[i] = Some((fitted.0, own));
            }
            time_constants[slot] = Some(tau);
        }
        calibration.transient.dilation_time_s = time_constants[0];
        calibration.transient.compaction_time_s = time_constants[1];
    }
    // The film's block-level response in each run, for the overshoot term.
    let transient = calibration.transient.clone();
    let film_blocks = |i: usize| -> Option<(Vec<f64>, f64)> {
        let (f, _) = films[i].as_ref()?;
        let tau = if f.after > f.before {
            transient.dilation_time_s?
        } else {
            transient.compaction_time_s?
        };
        // Film at each block's start, as the engine's `eps` reads it.
        let lag = Lag::new(dt, tau);
        let mut h = f.before;
        let starts = (0..layouts[i].blocks)
            .map(|_| {
                let start = h;
                h = lag.step(h, f.after).0;
                start
            })
            .collect();
        Some((starts, f.after))
    };
    let eps: Vec<Option<Vec<f64>>> = (0..layouts.len())
        .map(|i| film_blocks(i).map(|(h, after)| h.iter().map(|h| (after - h) / after).collect()))
        .collect();
    for (i, l) in layouts.iter().enumerate() {
        if let Some((f, own)) = &films[i] {
            let data = &l.run.channels[&film_channel];
            let tau = if f.after > f.before {
                transient.dilation_time_s
            } else {
                transient.compaction_time_s
            }
            .expect("fitted");
            let model: Vec<f64> = l
                .sampled(0.0, &lagged(0.0, (0..l.blocks).map(|_| 1.0), dt, tau))
                .iter()
                .map(|r| f.before + (f.after - f.before) * r)
                .collect();
            report.steps.push(step_residual(
                l,
                film_channel,
                data,
                &model,
                f.before,
                f.after,
                Some(*own),
            ));
        }
    }
    let channels: Vec<Channel> = calibration
        .channels
        .iter()
        .map(|c| c.channel)
        .filter(|c| *c != film_channel)
        .collect();
    for channel in channels {
        let members: Vec<usize> = (0..layouts.len())
            .filter(|&i| steps[i].channels.contains_key(&channel))
            .collect();
        if members.is_empty() {
            continue;
        }
        let bases = |i: usize, lag: f64| -> Vec<Vec<f64>> {
            let l = &layouts[i];
            let n = l.blocks;
            let mut b = vec![
                l.sampled(1.0, &lagged(1.0, (0..n).map(|_| 0.0), dt, lag)),
                l.sampled(0.0, &lagged(0.0, (0..n).map(|_| 1.0), dt, lag)),
            ];
            if let Some(e) = &eps[i] {
                b.push(l.sampled(0.0, &lagged(0.0, e.iter().copied(), dt, lag)));
            }
            b
        };
        let fit_one = |i: usize, lag: f64| project(&bases(i, lag), &steps[i].channels[&channel]);
        let total = |lag: f64| {
            members
                .iter()
                .map(|&i| fit_one(i, lag).map_or(f64::INFINITY, |f| f.1))
                .sum::<f64>()
        };
        let searched = minimise_log(&total, 0.1 * dt, longest);
        let lag = if total(0.0) <= total(searched) {
            0.0
        } else {
            searched
        };
        let mut num = 0.0;
        let mut den = 0.0;
        for &i in &members {
            let (beta, _) = fit_one(i, lag).ok_or_else(|| {
                bad(format!(
                    "step run `{}`: {} does not determine a step",
                    steps[i].label,
                    channel.path()
                ))
            })?;
            if beta.len() == 3 {
                num += beta[2] * beta[1];
                den += beta[1] * beta[1];
            }
            let b = bases(i, lag);
            let model: Vec<f64> = (0..b[0].len())
                .map(|k| b.iter().zip(&beta).map(|(s, c)| s[k] * c).sum())
                .collect();
            let l = &layouts[i];
            report.steps.push(step_residual(
                l,
                channel,
                &steps[i].channels[&channel],
                &model,
                beta[0],
                beta[1],
                None,
            ));
        }
        let c = calibration
            .channels
            .iter_mut()
            .find(|c| c.channel == channel)
            .expect("calibrated");
        c.lag_s = lag;
        c.overshoot = if den > 0.0 { num / den } else { 0.0 };
    }
    Ok(())
}

fn step_residual(
    layout: &Layout,
    channel: Channel,
    data: &[f64],
    model: &[f64],
    before: f64,
    after: f64,
    own_time_constant_s: Option<f64>,
) -> StepResidual {
    let rms = (data
        .iter()
        .zip(model)
        .map(|(d, m)| (d - m).powi(2))
        .sum::<f64>()
        / data.len() as f64)
        .sqrt();
    StepResidual {
        label: layout.run.label.clone(),
        channel,
        before,
        after,
        rms,
        settling_data_s: settling(layout, data, before, after),
        settling_model_s: settling(layout, model, before, after),
        own_time_constant_s,
    }
}
