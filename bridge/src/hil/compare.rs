//! The comparison: per hold segment and channel, the mean and spread of trace and twin, the
//! twin's error, the settling time after the step, and a verdict against the tolerance spec;
//! where the inputs do not hold (ramps, sweeps), the same per window of the trace. The trace
//! is cut into pieces first (`pieces`): holds judged hold by hold, ramps window by window.
//! IO-free: series in, report out.

use std::collections::BTreeMap;

use serde::Serialize;
use twin::measure::BlockStats;
use twin::SetpointKind;

use super::lag::{self, LagEstimate, Tagged};
use super::spec::{ChannelTolerance, Judge, Tolerance};
use super::trace::{Hold, Quantity, Series, Trace};

/// Mean and spread of the samples of one hold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HoldStats {
    pub samples: usize,
    pub mean: f64,
    pub sd: f64,
    /// Standard error of the mean, for correlated samples: sd / sqrt(effective samples).
    pub sem: f64,
}

impl HoldStats {
    /// The twin's block statistics (`twin::measure::BlockStats`: the error of the mean from
    /// the integrated autocorrelation time), of two samples or more.
    pub fn of(values: &[f64]) -> Option<HoldStats> {
        if values.len() < 2 {
            return None;
        }
        let s = BlockStats::of(values);
        Some(HoldStats {
            samples: s.blocks,
            mean: s.mean,
            sd: s.sd,
            sem: s.sem,
        })
    }
}

/// One channel in one hold segment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentChannel {
    /// The window compared: from the segment start plus the channel's settling skip.
    pub compared_from_s: f64,
    pub trace: Option<HoldStats>,
    pub twin: Option<HoldStats>,
    /// Twin mean minus trace mean.
    pub error: Option<f64>,
    pub relative_error: Option<f64>,
    /// The allowed |error| (absent where the channel is not judged).
    pub band: Option<f64>,
    /// `None` where not judged (no spec entry, or too few samples after settling).
    pub pass: Option<bool>,
    /// From the step at the segment start until the 5-sample moving average stays within
    /// 10 % of the step (from the previous hold's mean to this hold's final value, the mean
    /// of its last quarter) of the final value, or within the noise of that average
    /// (3 sd / sqrt 5) where that is wider; `None` if it never does, and in the first
    /// segment (no step).
    pub settle_trace_s: Option<f64>,
    pub settle_twin_s: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Segment {
    pub index: usize,
    pub start_s: f64,
    pub end_s: f64,
    pub speed_m_s: Option<f64>,
    pub load_pa: Option<f64>,
    pub channels: BTreeMap<&'static str, SegmentChannel>,
}

/// A stretch of the trace judged one way.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Piece {
    pub index: usize,
    /// `hold`: one hold segment, judged as a hold; `ramp`: a run of hold segments too short
    /// to judge one by one (or the whole trace, `judge = "windows"`), judged in windows.
    pub kind: &'static str,
    pub start_s: f64,
    pub end_s: f64,
    /// The first and last hold segment it spans.
    pub segments: (usize, usize),
    /// The inputs whose setting changes within it (`speed`, `load`).
    pub varies: Vec<&'static str>,
}

impl Piece {
    pub const HOLD: &'static str = "hold";
    pub const RAMP: &'static str = "ramp";
}

/// Mean and spread of the samples of one window of a ramp.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WindowStats {
    pub samples: usize,
    pub mean: f64,
    /// Standard deviation about the window's least-squares line (the noise, not the ramp);
    /// in a curve bin, about the bin's mean.
    pub sd: f64,
    /// Samples over twice the integrated autocorrelation time of the deviations from the
    /// windows' lines, as estimated on blocks of four windows (see [`windows_of`]).
    pub effective_samples: f64,
    /// Standard error of the mean: sd / sqrt(effective samples).
    pub sem: f64,
}

/// A window's samples about their least-squares line: mean, deviations, and the
/// integrated autocorrelation time of the deviations in samples (`twin::measure::BlockStats`).
fn about_line(times: &[f64], values: &[f64]) -> Option<(f64, Vec<f64>, f64)> {
    let n = values.len();
    if n < 3 {
        return None;
    }
    let mean = BlockStats::of(values).mean;
    let time_mean = times.iter().sum::<f64>() / n as f64;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (t, v) in times.iter().zip(values) {
        sxy += (t - time_mean) * (v - mean);
        sxx += (t - time_mean).powi(2);
    }
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    let deviations: Vec<f64> = times
        .iter()
        .zip(values)
        .map(|(t, v)| v - mean - slope * (t - time_mean))
        .collect();
    let tau = n as f64 / (2.0 * BlockStats::of(&deviations).effective_blocks);
    Some((mean, deviations, tau))
}

impl WindowStats {
    /// Of samples with `mean`, `deviations` from what was fitted to them (`fitted`
    /// parameters: 2 for a line, 1 for a mean) and the autocorrelation time `tau_samples`.
    fn of(mean: f64, deviations: &[f64], fitted: usize, tau_samples: f64) -> WindowStats {
        let n = deviations.len();
        let sd = (deviations.iter().map(|d| d * d).sum::<f64>() / (n - fitted) as f64).sqrt();
        let effective_samples = (n as f64 / (2.0 * tau_samples)).clamp(1.0, n as f64);
        WindowStats {
            samples: n,
            mean,
            sd,
            effective_samples,
            sem: sd / effective_samples.sqrt(),
        }
    }
}

/// One channel in one window of a ramp piece.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Window {
    /// Its place in the channel's windows.
    pub index: usize,
    pub piece: usize,
    pub start_s: f64,
    pub end_s: f64,
    pub trace: Option<WindowStats>,
    pub twin: Option<WindowStats>,
    /// Twin mean minus trace mean.
    pub error: Option<f64>,
    pub relative_error: Option<f64>,
    pub band: Option<f64>,
    /// `None` where not judged: no spec entry, or fewer effective samples than the spec's
    /// `window_effective_samples` on either side (the whole piece then is one window).
    pub pass: Option<bool>,
}

/// One channel in one bin of a ramp's quasi-steady curve: the samples taken while the
/// driving input's setting was in `[input_from, input_to)` (the last bin closed).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CurveBin {
    /// Its place in the channel's bins.
    pub index: usize,
    pub piece: usize,
    /// `speed` (m/s) or `load` (Pa).
    pub input: &'static str,
    pub input_from: f64,
    pub input_to: f64,
    /// The standard errors from the samples' autocorrelation time as the piece's windows
    /// estimate it (a bin's samples are not consecutive where the input passes it more than
    /// once).
    pub trace: Option<WindowStats>,
    pub twin: Option<WindowStats>,
    pub error: Option<f64>,
    pub relative_error: Option<f64>,
    pub band: Option<f64>,
    /// `None` where not judged, as for windows.
    pub pass: Option<bool>,
}

/// One channel's lag behind the trace on one ramp driven by one input.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Lag {
    /// Its place in the channel's lags.
    pub index: usize,
    pub piece: usize,
    /// `speed` or `load`.
    pub input: &'static str,
    /// Lags searched: up to this, either way (half the input's slowest period, at most a
    /// quarter of the ramp).
    pub search_s: f64,
    /// `None` where the deviations from the curves do not correlate beyond noise.
    pub estimate: Option<LagEstimate>,
    /// The spec's `lag_s`: the allowed |lag|, plus `spread_k` uncertainties.
    pub allowed_s: Option<f64>,
    /// `None` where not judged (no `lag_s` in the spec, or no estimate).
    pub pass: Option<bool>,
    /// The ramp moves the input through a curve bin faster than the trace's channel
    /// decorrelates (its integrated autocorrelation time): the bed cannot settle, and the
    /// curve mixes settings.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub warning: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChannelVerdict {
    pub unit: &'static str,
    /// `pass`, `fail` or `not judged`.
    pub verdict: &'static str,
    /// Every twin sample bit-equal to the trace's, at the same times (to 1 ns): a
    /// self-trace of the same scene and seed.
    pub exact: bool,
    pub failed_segments: Vec<usize>,
    /// The comparisons made: `holds`, `windows` (written only where a ramp was judged).
    #[serde(skip_serializing_if = "holds_only")]
    pub comparisons: Vec<&'static str>,
    /// Indexes into the channel's `windows`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub failed_windows: Vec<usize>,
    /// Indexes into the channel's `curves`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub failed_bins: Vec<usize>,
    /// Indexes into the channel's `lags`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub failed_lags: Vec<usize>,
    pub max_abs_error: Option<f64>,
    pub max_relative_error: Option<f64>,
}

/// A report of a trace of holds alone reads as it did before windows were judged.
fn holds_only(comparisons: &[&str]) -> bool {
    comparisons == ["holds"]
}

fn no_ramp(pieces: &[Piece]) -> bool {
    pieces.iter().all(|p| p.kind == Piece::HOLD)
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// How the trace was cut (written only where it has a ramp).
    #[serde(skip_serializing_if = "no_ramp")]
    pub pieces: Vec<Piece>,
    /// The hold segments judged as holds.
    pub segments: Vec<Segment>,
    /// Per channel, the windows of the ramp pieces.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub windows: BTreeMap<&'static str, Vec<Window>>,
    /// Per channel, the quasi-steady curve of each ramp driven by one input: the channel
    /// binned by the input's setting.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub curves: BTreeMap<&'static str, Vec<CurveBin>>,
    /// Per channel, its lag on each ramp that has a curve.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub lags: BTreeMap<&'static str, Vec<Lag>>,
    /// Ramps faster than the bed settles (see [`Lag::warning`]).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    pub channels: BTreeMap<&'static str, ChannelVerdict>,
    /// The twin's trough speed held every speed setting of the trace, and its lid stress
    /// moved the way every load step went.
    pub followed_inputs: bool,
    /// `pass` when every judged channel passes (and one is judged), else `fail`.
    pub verdict: &'static str,
}

/// The samples in `[from_s, to_s)` of a series in time order.
fn window(s: &Series, from_s: f64, to_s: f64) -> (Vec<f64>, Vec<f64>) {
    let first = s.time_s.partition_point(|t| *t < from_s - 1e-12);
    let end = s.time_s.partition_point(|t| *t < to_s - 1e-12).max(first);
    (s.time_s[first..end].to_vec(), s.value[first..end].to_vec())
}

/// The allowed |twin mean - trace mean|, of the trace's mean and both standard errors.
fn band(t: &ChannelTolerance, trace_mean: f64, trace_sem: f64, twin_sem: f64) -> f64 {
    let floor = t.band_abs.max(t.band_rel * trace_mean.abs());
    floor + t.spread_k * (trace_sem.powi(2) + twin_sem.powi(2)).sqrt()
}

/// The trace cut for judging: each hold segment of at least `min_hold_samples` trace samples
/// a hold, each run of shorter ones a ramp (`judge = "auto"`); or all holds, or one ramp.
pub fn pieces(trace: &Trace, tolerance: &Tolerance) -> Vec<Piece> {
    let holds = trace.holds();
    let times = trace
        .series
        .get(&Quantity::TroughSpeed)
        .map_or(&[][..], |s| s.time_s.as_slice());
    let samples_in = |from_s: f64, to_s: f64| {
        let first = times.partition_point(|t| *t < from_s - 1e-12);
        let end = times.partition_point(|t| *t < to_s - 1e-12);
        end.saturating_sub(first)
    };
    let mut pieces: Vec<Piece> = Vec::new();
    let mut first_setting = holds.first().map(|h| h.setting);
    for (i, hold) in holds.iter().enumerate() {
        let (start_s, end_s, setting) = (hold.start_s, hold.end_s, hold.setting);
        let is_hold = match tolerance.judge {
            Judge::Holds => true,
            Judge::Windows => false,
            Judge::Auto => samples_in(start_s, end_s) >= tolerance.min_hold_samples,
        };
        match pieces.last_mut() {
            Some(p) if !is_hold && p.kind == Piece::RAMP => {
                p.end_s = end_s;
                p.segments.1 = i;
                let first = first_setting.unwrap_or(setting);
                for (name, varies) in [
                    ("speed", setting.0 != first.0),
                    ("load", setting.1 != first.1),
                ] {
                    if varies && !p.varies.contains(&name) {
                        p.varies.push(name);
                    }
                }
            }
            _ => {
                first_setting = Some(setting);
                pieces.push(Piece {
                    index: pieces.len(),
                    kind: if is_hold { Piece::HOLD } else { Piece::RAMP },
                    start_s,
                    end_s,
                    segments: (i, i),
                    varies: Vec::new(),
                });
            }
        }
    }
    pieces
}

/// Consecutive windows over `[from_s, to_s)`, each long enough for `effective` effective
/// samples of trace and twin, the last taking the remainder; where even the whole span does
/// not hold them, it is one window, short of them.
///
/// The autocorrelation time of each side is estimated on blocks four windows long (a
/// window's own estimate is biased low where it is not many times the correlation time,
/// which would overstate its effective samples), as the median of the blocks': a step or a
/// drift within one (what the comparison is there to find) is no noise, and must not
/// lengthen every window until it is averaged away. Windows are lengthened until they hold
/// `effective` samples of that time, which is returned too (trace, twin; in samples).
fn windows_of(
    trace: &Series,
    twin: &Series,
    (from_s, to_s): (f64, f64),
    sample_period_s: f64,
    effective: f64,
) -> (Vec<Compared>, (f64, f64)) {
    const BLOCK_WINDOWS: usize = 4;
    let span_s = to_s - from_s;
    let cut = |samples: usize| -> Vec<(f64, f64)> {
        let length_s = samples as f64 * sample_period_s;
        let count = ((span_s / length_s + 1e-9).floor() as usize).max(1);
        (0..count)
            .map(|k| {
                let a = from_s + k as f64 * length_s;
                (a, if k + 1 == count { to_s } else { a + length_s })
            })
            .collect()
    };
    let fit = |s: &Series, (a, b): (f64, f64)| {
        let (t, v) = window(s, a, b);
        about_line(&t, &v)
    };
    let tau_of = |s: &Series, blocks: &[(f64, f64)]| {
        let mut taus: Vec<f64> = blocks
            .iter()
            .filter_map(|b| fit(s, *b))
            .map(|f| f.2)
            .collect();
        taus.sort_by(f64::total_cmp);
        taus.get(taus.len() / 2).copied().unwrap_or(0.5)
    };
    let mut samples = (effective.ceil() as usize).max(3);
    loop {
        let windows = cut(samples);
        let blocks = cut(BLOCK_WINDOWS * samples);
        let (trace_tau, twin_tau) = (tau_of(trace, &blocks), tau_of(twin, &blocks));
        let needed = (effective * 2.0 * trace_tau.max(twin_tau)).ceil() as usize;
        if needed <= samples || windows.len() == 1 {
            let stats = |s: &Series, w: (f64, f64), tau: f64| {
                fit(s, w).map(|(mean, d, _)| WindowStats::of(mean, &d, 2, tau))
            };
            let cut = windows
                .into_iter()
                .map(|w| Compared {
                    from: w.0,
                    to: w.1,
                    trace: stats(trace, w, trace_tau),
                    twin: stats(twin, w, twin_tau),
                })
                .collect();
            return (cut, (trace_tau, twin_tau));
        }
        samples = needed;
    }
}

/// Trace and twin over one span: of time (a window), or of an input's setting (a curve bin).
#[derive(Debug)]
struct Compared {
    from: f64,
    to: f64,
    trace: Option<WindowStats>,
    twin: Option<WindowStats>,
}

/// A channel's lag on a ramp (the `Lag` with index 0): from its deviations from each side's
/// curve (`bins`, `tagged` samples), searched up to half the input's slowest period (from
/// the ramp's `holds`) and a quarter of the ramp; and the warning where the ramp moves
/// through a bin faster than the trace's channel decorrelates.
fn ramp_lag(
    bins: &[CurveBin],
    (trace_tagged, twin_tagged): (&[Tagged], &[Tagged]),
    holds: &[Hold],
    (q, piece, input): (Quantity, &Piece, SetpointKind),
    (trace_tau, twin_tau): (f64, f64),
    sample_period_s: f64,
    spec: Option<&ChannelTolerance>,
) -> Lag {
    let value = |h: &Hold| match input {
        SetpointKind::Speed => h.setting.0,
        SetpointKind::Load => h.setting.1,
    };
    let settings: Vec<(f64, f64)> = holds
        .iter()
        .filter_map(|h| Some((h.start_s, value(h)?)))
        .collect();
    let search_s = lag::half_slowest_period_s(&settings, piece.end_s)
        .min(0.25 * (piece.end_s - piece.start_s));
    let curve = |side: fn(&CurveBin) -> Option<WindowStats>| -> Vec<(f64, f64)> {
        bins.iter()
            .filter_map(|b| Some((0.5 * (b.input_from + b.input_to), side(b)?.mean)))
            .collect()
    };
    let estimate = match (
        lag::deviations(trace_tagged, &curve(|b| b.trace)),
        lag::deviations(twin_tagged, &curve(|b| b.twin)),
    ) {
        (Some(a), Some(b)) => lag::estimate(
            &a,
            &b,
            sample_period_s,
            (search_s / sample_period_s).floor() as usize,
            trace_tau.max(twin_tau),
        ),
        _ => None,
    };
    let allowed_s = spec.and_then(|t| {
        let e = estimate?;
        Some(t.lag_s? + t.spread_k * e.uncertainty_s)
    });
    let pass = allowed_s.zip(estimate).map(|(a, e)| e.lag_s.abs() <= a);
    // The fastest the input moves: a setting's step over the time it was held.
    let fastest = settings
        .windows(2)
        .map(|w| (w[1].1 - w[0].1).abs() / (w[1].0 - w[0].0))
        .fold(0.0, f64::max);
    let bin_width = bins.first().map_or(0.0, |b| b.input_to - b.input_from);
    let decorrelation_s = trace_tau * sample_period_s;
    let warning = (fastest > 0.0 && bin_width / fastest < decorrelation_s).then(|| {
        format!(
            "{}: ramp {} is faster than the bed settles: its {} crosses a curve bin in {:.3e} s, the trace's integrated autocorrelation time is {:.3e} s",
            q.key(),
            piece.index,
            input.name(),
            bin_width / fastest,
            decorrelation_s
        )
    });
    Lag {
        index: 0,
        piece: piece.index,
        input: input.name(),
        search_s,
        estimate,
        allowed_s,
        pass,
        warning,
    }
}

/// Error, relative error, band and verdict of a comparison of two means.
type Judgement = (Option<f64>, Option<f64>, Option<f64>, Option<bool>);

/// Two means, each with its standard error (trace, twin), compared; judged where `spec` is
/// given. The one rule for holds, windows and curve bins.
fn judge(
    (trace_mean, trace_sem): (f64, f64),
    (twin_mean, twin_sem): (f64, f64),
    spec: Option<&ChannelTolerance>,
) -> Judgement {
    let error = twin_mean - trace_mean;
    let band_value = spec.map(|t| band(t, trace_mean, trace_sem, twin_sem));
    (
        Some(error),
        (trace_mean != 0.0).then(|| error / trace_mean.abs()),
        band_value,
        band_value.map(|w| error.abs() <= w),
    )
}

/// [`judge`] of a window's or a curve bin's means; judged where the spec lists the channel
/// and both sides have `effective` effective samples.
fn judge_means(
    trace: Option<WindowStats>,
    twin: Option<WindowStats>,
    spec: Option<&ChannelTolerance>,
    effective: f64,
) -> Judgement {
    let (Some(a), Some(b)) = (trace, twin) else {
        return (None, None, None, None);
    };
    let judged = a.effective_samples >= effective && b.effective_samples >= effective;
    judge((a.mean, a.sem), (b.mean, b.sem), spec.filter(|_| judged))
}

/// The samples of `s` in `[from_s, to_s)` with the setting of `input` in force at their
/// time (from `holds`).
fn tagged(
    s: &Series,
    (from_s, to_s): (f64, f64),
    holds: &[Hold],
    input: SetpointKind,
) -> Vec<Tagged> {
    let setting_at = |t: f64| {
        let i = holds
            .partition_point(|h| h.start_s <= t + 1e-12)
            .checked_sub(1)?;
        match input {
            SetpointKind::Speed => holds[i].setting.0,
            SetpointKind::Load => holds[i].setting.1,
        }
    };
    let (t, v) = window(s, from_s, to_s);
    t.iter()
        .zip(v)
        .filter_map(|(t, v)| {
            Some(Tagged {
                time_s: *t,
                setting: setting_at(*t)?,
                value: v,
            })
        })
        .collect()
}

/// The quasi-steady curve of trace and twin from their [`tagged`] samples: `bins` equal
/// bins over the trace's settings' range; per bin the mean of each side, its spread about
/// it, and its effective samples from that side's autocorrelation time (`taus`, trace and
/// twin, in samples).
fn curve_bins(
    (trace_tagged, twin_tagged): (&[Tagged], &[Tagged]),
    bins: usize,
    (trace_tau, twin_tau): (f64, f64),
) -> Vec<Compared> {
    let (lo, hi) = trace_tagged
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
            (lo.min(s.setting), hi.max(s.setting))
        });
    if !(lo.is_finite() && hi > lo) {
        return Vec::new();
    }
    let width = (hi - lo) / bins as f64;
    let bin_of = |x: f64| (((x - lo) / width).floor().max(0.0) as usize).min(bins - 1);
    let stats = |tagged: &[Tagged], k: usize, tau: f64| {
        let values: Vec<f64> = tagged
            .iter()
            .filter(|s| bin_of(s.setting) == k)
            .map(|s| s.value)
            .collect();
        if values.len() < 2 {
            return None;
        }
        let mean = BlockStats::of(&values).mean;
        let deviations: Vec<f64> = values.iter().map(|v| v - mean).collect();
        Some(WindowStats::of(mean, &deviations, 1, tau))
    };
    (0..bins)
        .map(|k| Compared {
            from: lo + k as f64 * width,
            to: lo + (k + 1) as f64 * width,
            trace: stats(trace_tagged, k, trace_tau),
            twin: stats(twin_tagged, k, twin_tau),
        })
        .collect()
}

/// Time from `start_s` until the 5-sample moving average stays within `half_width` of
/// `target`.
fn settling_time(
    times: &[f64],
    values: &[f64],
    start_s: f64,
    target: f64,
    half_width: f64,
) -> Option<f64> {
    const AVERAGE: usize = 5;
    if values.len() < AVERAGE {
        return None;
    }
    let averages: Vec<(f64, f64)> = values
        .windows(AVERAGE)
        .zip(times.windows(AVERAGE))
        .map(|(v, t)| (t[AVERAGE / 2], v.iter().sum::<f64>() / AVERAGE as f64))
        .collect();
    let outside = |(_, a): &(f64, f64)| (a - target).abs() > half_width;
    match averages.iter().rposition(outside) {
        None => Some((averages[0].0 - start_s).max(0.0)),
        Some(i) if i + 1 < averages.len() => Some(averages[i + 1].0 - start_s),
        Some(_) => None,
    }
}

pub fn compare(
    trace: &Trace,
    twin: &BTreeMap<Quantity, Series>,
    tolerance: &Tolerance,
) -> Comparison {
    let pieces = pieces(trace, tolerance);
    let mut segments: Vec<Segment> = Vec::new();
    for piece in pieces.iter().filter(|p| p.kind == Piece::HOLD) {
        let (index, start_s, end_s) = (piece.segments.0, piece.start_s, piece.end_s);
        let (speed, load) = trace.setting_at(start_s);
        let mut channels = BTreeMap::new();
        for q in Quantity::ALL {
            let (Some(trace_series), Some(twin_series)) = (trace.series.get(&q), twin.get(&q))
            else {
                continue;
            };
            let from_s = start_s + tolerance.settle_s(q);
            let (_, trace_values) = window(trace_series, from_s, end_s);
            let (_, twin_values) = window(twin_series, from_s, end_s);
            let trace_stats = HoldStats::of(&trace_values);
            let twin_stats = HoldStats::of(&twin_values);
            let spec = tolerance.channels.get(&q);
            let (error, relative_error, band_value, pass) = match (&trace_stats, &twin_stats) {
                (Some(a), Some(b)) => judge((a.mean, a.sem), (b.mean, b.sem), spec),
                _ => (None, None, None, None),
            };
            // The step's start: the hold before, where it was judged as a hold.
            let previous = segments
                .last()
                .filter(|p| p.index + 1 == index)
                .and_then(|p| p.channels.get(q.key()));
            let settle = |s: &Series, before: Option<HoldStats>| {
                let before = before?;
                let (t, v) = window(s, start_s, end_s);
                // The final value: the last quarter of the hold (holds may creep).
                let last = HoldStats::of(&v[v.len() - (v.len() / 4).max(5).min(v.len())..])?;
                let half_width =
                    (0.1 * (last.mean - before.mean).abs()).max(3.0 * last.sd / 5f64.sqrt());
                settling_time(&t, &v, start_s, last.mean, half_width)
            };
            let settle_trace_s = settle(trace_series, previous.and_then(|p| p.trace));
            let settle_twin_s = settle(twin_series, previous.and_then(|p| p.twin));
            channels.insert(
                q.key(),
                SegmentChannel {
                    compared_from_s: from_s,
                    trace: trace_stats,
                    twin: twin_stats,
                    error,
                    relative_error,
                    band: band_value,
                    pass,
                    settle_trace_s,
                    settle_twin_s,
                },
            );
        }
        segments.push(Segment {
            index,
            start_s,
            end_s,
            speed_m_s: speed,
            load_pa: load,
            channels,
        });
    }

    let mut windows: BTreeMap<&'static str, Vec<Window>> = BTreeMap::new();
    let mut curves: BTreeMap<&'static str, Vec<CurveBin>> = BTreeMap::new();
    let mut lags: BTreeMap<&'static str, Vec<Lag>> = BTreeMap::new();
    let mut warnings = Vec::new();
    let holds = trace.holds();
    for piece in pieces.iter().filter(|p| p.kind == Piece::RAMP) {
        // A curve needs one input that drives the outputs.
        let drive = match piece.varies.as_slice() {
            ["speed"] => Some(SetpointKind::Speed),
            ["load"] => Some(SetpointKind::Load),
            _ => None,
        };
        for q in Quantity::ALL {
            let (Some(trace_series), Some(twin_series)) = (trace.series.get(&q), twin.get(&q))
            else {
                continue;
            };
            let from_s = (piece.start_s + tolerance.settle_s(q)).min(piece.end_s);
            let spec = tolerance.channels.get(&q);
            let rows = windows.entry(q.key()).or_default();
            let (cut, taus) = windows_of(
                trace_series,
                twin_series,
                (from_s, piece.end_s),
                trace.sample_period_s,
                tolerance.window_effective_samples,
            );
            for w in cut {
                let judged = judge_means(w.trace, w.twin, spec, tolerance.window_effective_samples);
                rows.push(Window {
                    index: rows.len(),
                    piece: piece.index,
                    start_s: w.from,
                    end_s: w.to,
                    trace: w.trace,
                    twin: w.twin,
                    error: judged.0,
                    relative_error: judged.1,
                    band: judged.2,
                    pass: judged.3,
                });
            }
            // The input itself has no curve against itself.
            let Some(input) =
                drive.filter(|d| !(*d == SetpointKind::Speed && q == Quantity::TroughSpeed))
            else {
                continue;
            };
            let span = (from_s, piece.end_s);
            let sides = (
                tagged(trace_series, span, &holds, input),
                tagged(twin_series, span, &holds, input),
            );
            let bins = curves.entry(q.key()).or_default();
            let first_bin = bins.len();
            for bin in curve_bins((&sides.0, &sides.1), tolerance.curve_bins, taus) {
                let judged = judge_means(
                    bin.trace,
                    bin.twin,
                    spec,
                    tolerance.window_effective_samples,
                );
                bins.push(CurveBin {
                    index: bins.len(),
                    piece: piece.index,
                    input: input.name(),
                    input_from: bin.from,
                    input_to: bin.to,
                    trace: bin.trace,
                    twin: bin.twin,
                    error: judged.0,
                    relative_error: judged.1,
                    band: judged.2,
                    pass: judged.3,
                });
            }
            let lag = ramp_lag(
                &bins[first_bin..],
                (&sides.0, &sides.1),
                &holds[piece.segments.0..=piece.segments.1],
                (q, piece, input),
                taus,
                trace.sample_period_s,
                spec,
            );
            if let Some(w) = &lag.warning {
                warnings.push(w.clone());
            }
            let rows = lags.entry(q.key()).or_default();
            rows.push(Lag {
                index: rows.len(),
                ..lag
            });
        }
    }

    let mut verdicts = BTreeMap::new();
    for q in Quantity::ALL {
        let (Some(a), Some(b)) = (trace.series.get(&q), twin.get(&q)) else {
            continue;
        };
        let channel_windows = windows.get(q.key()).map_or(&[][..], Vec::as_slice);
        let channel_bins = curves.get(q.key()).map_or(&[][..], Vec::as_slice);
        let channel_lags = lags.get(q.key()).map_or(&[][..], Vec::as_slice);
        let failed_lags: Vec<usize> = channel_lags
            .iter()
            .filter(|l| l.pass == Some(false))
            .map(|l| l.index)
            .collect();
        let failed_bins: Vec<usize> = channel_bins
            .iter()
            .filter(|b| b.pass == Some(false))
            .map(|b| b.index)
            .collect();
        let rows: Vec<(usize, &SegmentChannel)> = segments
            .iter()
            .filter_map(|s| s.channels.get(q.key()).map(|c| (s.index, c)))
            .collect();
        let failed_segments: Vec<usize> = rows
            .iter()
            .filter(|(_, c)| c.pass == Some(false))
            .map(|(i, _)| *i)
            .collect();
        let failed_windows: Vec<usize> = channel_windows
            .iter()
            .filter(|w| w.pass == Some(false))
            .map(|w| w.index)
            .collect();
        let judged = tolerance.channels.contains_key(&q)
            && (rows.iter().any(|(_, c)| c.pass.is_some())
                || channel_windows.iter().any(|w| w.pass.is_some())
                || channel_bins.iter().any(|b| b.pass.is_some())
                || channel_lags.iter().any(|l| l.pass.is_some()));
        let max_of = |hold: fn(&SegmentChannel) -> Option<f64>,
                      win: fn(&Window) -> Option<f64>,
                      bin: fn(&CurveBin) -> Option<f64>| {
            rows.iter()
                .filter_map(|(_, c)| hold(c))
                .chain(channel_windows.iter().filter_map(win))
                .chain(channel_bins.iter().filter_map(bin))
                .map(f64::abs)
                .reduce(f64::max)
        };
        let mut comparisons = Vec::new();
        if !rows.is_empty() {
            comparisons.push("holds");
        }
        if !channel_windows.is_empty() {
            comparisons.push("windows");
        }
        if !channel_bins.is_empty() {
            comparisons.push("curve");
        }
        if channel_lags.iter().any(|l| l.estimate.is_some()) {
            comparisons.push("lag");
        }
        verdicts.insert(
            q.key(),
            ChannelVerdict {
                unit: q.unit(),
                verdict: match (
                    judged,
                    failed_segments.is_empty()
                        && failed_windows.is_empty()
                        && failed_bins.is_empty()
                        && failed_lags.is_empty(),
                ) {
                    (false, _) => "not judged",
                    (true, true) => "pass",
                    (true, false) => "fail",
                },
                exact: a.value == b.value
                    && a.time_s.len() == b.time_s.len()
                    && a.time_s
                        .iter()
                        .zip(&b.time_s)
                        .all(|(x, y)| (x - y).abs() < 1e-9),
                failed_segments,
                comparisons,
                failed_windows,
                failed_bins,
                failed_lags,
                max_abs_error: max_of(|c| c.error, |w| w.error, |b| b.error),
                max_relative_error: max_of(
                    |c| c.relative_error,
                    |w| w.relative_error,
                    |b| b.relative_error,
                ),
            },
        );
    }
    let followed_inputs = followed(&segments) && ramps_followed(trace, twin, &pieces);
    let judged: Vec<&ChannelVerdict> = verdicts
        .values()
        .filter(|v| v.verdict != "not judged")
        .collect();
    let verdict = if !judged.is_empty() && judged.iter().all(|v| v.verdict == "pass") {
        "pass"
    } else {
        "fail"
    };
    Comparison {
        pieces,
        segments,
        windows,
        curves,
        lags,
        warnings,
        channels: verdicts,
        followed_inputs,
        verdict,
    }
}

/// The twin held each speed setting, and its lid normal stress moved with each load step.
fn followed(segments: &[Segment]) -> bool {
    let twin_mean =
        |s: &Segment, q: Quantity| s.channels.get(q.key()).and_then(|c| c.twin).map(|t| t.mean);
    let speeds_held =
        segments.iter().all(
            |s| match (s.speed_m_s, twin_mean(s, Quantity::TroughSpeed)) {
                (Some(set), Some(got)) => (got - set).abs() <= 1e-9 * set.abs().max(1.0),
                _ => true,
            },
        );
    let loads_followed = segments
        .windows(2)
        .all(|w| match (w[0].load_pa, w[1].load_pa) {
            (Some(a), Some(b)) if a != b => {
                match (
                    twin_mean(&w[0], Quantity::LidNormalStress),
                    twin_mean(&w[1], Quantity::LidNormalStress),
                ) {
                    (Some(x), Some(y)) => (y - x).signum() == (b - a).signum(),
                    _ => true,
                }
            }
            _ => true,
        });
    speeds_held && loads_followed
}

/// In a ramp the twin's trough speed is the speed setting in every sample that lies wholly
/// in one hold segment (a sample across a change is a mean of two settings).
fn ramps_followed(trace: &Trace, twin: &BTreeMap<Quantity, Series>, pieces: &[Piece]) -> bool {
    let Some(speed) = twin.get(&Quantity::TroughSpeed) else {
        return true;
    };
    let holds = trace.holds();
    let half = 0.5 * trace.sample_period_s;
    let ramp_holds = pieces
        .iter()
        .filter(|p| p.kind == Piece::RAMP)
        .flat_map(|p| &holds[p.segments.0..=p.segments.1]);
    ramp_holds.into_iter().all(|hold| {
        let first = speed
            .time_s
            .partition_point(|t| *t < hold.start_s + half - 1e-12);
        let end = speed
            .time_s
            .partition_point(|t| *t <= hold.end_s - half + 1e-12);
        let Some(set) = hold.setting.0 else {
            return true;
        };
        speed.value[first..end.max(first)]
            .iter()
            .all(|got| (got - set).abs() <= 1e-9 * set.abs().max(1.0))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hold_stats_of_white_and_of_correlated_noise() {
        let white: Vec<f64> = (0..1000)
            .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let s = HoldStats::of(&white).unwrap();
        assert_eq!(s.mean, 0.0);
        // Anticorrelated samples count as independent (r1 clamped at 0).
        assert!((s.sem - s.sd / 1000f64.sqrt()).abs() < 1e-12);
        let slow: Vec<f64> = (0..1000)
            .map(|i| if (i / 50) % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let s = HoldStats::of(&slow).unwrap();
        assert!(s.sem > 5.0 * s.sd / 1000f64.sqrt(), "{s:?}");
        assert!(HoldStats::of(&[1.0]).is_none());
    }

    /// An AR(1) series (xorshift noise) of lag-one correlation `phi` on a ramp.
    fn ramp_with_noise(samples: usize, phi: f64) -> Series {
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut noise = 0.0;
        let mut s = Series::default();
        for k in 0..samples {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let uniform = (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            noise = phi * noise + (1.0 - phi * phi).sqrt() * uniform;
            let t = (k as f64 + 0.5) * 1e-3;
            s.push(t, 10.0 + 100.0 * t + noise);
        }
        s
    }

    #[test]
    fn windows_hold_their_effective_samples_of_white_and_of_correlated_noise() {
        let lengths = |s: &Series| -> Vec<(usize, f64)> {
            windows_of(s, s, (0.0, 2.0), 1e-3, 10.0)
                .0
                .iter()
                .map(|w| {
                    let stats = w.trace.unwrap();
                    (stats.samples, stats.effective_samples)
                })
                .collect()
        };
        // White noise on the ramp: the shortest windows, 10 samples (the ramp is no noise).
        let white = lengths(&ramp_with_noise(2000, 0.0));
        assert!(white.len() >= 150, "{white:?}");
        assert!(white.iter().all(|(_, e)| *e >= 10.0), "{white:?}");
        // tau = (1 + phi) / (2 (1 - phi)) = 4.5 samples at phi 0.8: windows of about 90.
        let correlated = lengths(&ramp_with_noise(2000, 0.8));
        assert!(correlated.iter().all(|(_, e)| *e >= 10.0), "{correlated:?}");
        assert!(
            (10..=30).contains(&correlated.len()),
            "{} windows: {correlated:?}",
            correlated.len()
        );
        // Too short for them: one window, short of its effective samples (not judged).
        let short = windows_of(
            &ramp_with_noise(40, 0.95),
            &ramp_with_noise(40, 0.95),
            (0.0, 0.04),
            1e-3,
            10.0,
        )
        .0;
        assert_eq!(short.len(), 1);
        assert!(
            short[0].trace.unwrap().effective_samples < 10.0,
            "{short:?}"
        );
    }

    #[test]
    fn settling_time_is_when_the_average_stays_in_the_band() {
        let t: Vec<f64> = (0..100).map(|i| i as f64 * 1e-3).collect();
        let v: Vec<f64> = t
            .iter()
            .map(|t| if *t < 0.02 { 10.0 } else { 1.0 })
            .collect();
        let settle = settling_time(&t, &v, 0.0, 1.0, 0.1).unwrap();
        assert!((settle - 0.022).abs() < 1.5e-3, "{settle}");
        let never: Vec<f64> = t.iter().map(|t| t * 100.0).collect();
        assert_eq!(settling_time(&t, &never, 0.0, 1.0, 0.1), None);
    }
}
