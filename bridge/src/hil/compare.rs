//! The comparison: per hold segment and channel, the mean and spread of trace and twin, the
//! twin's error, the settling time after the step, and a verdict against the tolerance spec.
//! IO-free: series in, report out.

use std::collections::BTreeMap;

use serde::Serialize;
use twin::measure::BlockStats;

use super::spec::{ChannelTolerance, Tolerance};
use super::trace::{Quantity, Series, Trace};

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

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChannelVerdict {
    pub unit: &'static str,
    /// `pass`, `fail` or `not judged`.
    pub verdict: &'static str,
    /// Every twin sample bit-equal to the trace's, at the same times (to 1 ns): a
    /// self-trace of the same scene and seed.
    pub exact: bool,
    pub failed_segments: Vec<usize>,
    pub max_abs_error: Option<f64>,
    pub max_relative_error: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    pub segments: Vec<Segment>,
    pub channels: BTreeMap<&'static str, ChannelVerdict>,
    /// The twin's trough speed held every speed setting of the trace, and its lid stress
    /// moved the way every load step went.
    pub followed_inputs: bool,
    /// `pass` when every judged channel passes (and one is judged), else `fail`.
    pub verdict: &'static str,
}

fn window(s: &Series, from_s: f64, to_s: f64) -> (Vec<f64>, Vec<f64>) {
    s.time_s
        .iter()
        .zip(&s.value)
        .filter(|(t, _)| **t >= from_s - 1e-12 && **t < to_s - 1e-12)
        .map(|(t, v)| (*t, *v))
        .unzip()
}

fn band(t: &ChannelTolerance, trace: &HoldStats, twin: &HoldStats) -> f64 {
    let floor = t.band_abs.max(t.band_rel * trace.mean.abs());
    floor + t.spread_k * (trace.sem.powi(2) + twin.sem.powi(2)).sqrt()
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
    let cuts = trace.segments();
    let mut segments = Vec::with_capacity(cuts.len());
    for (index, (start_s, end_s)) in cuts.iter().copied().enumerate() {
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
                (Some(a), Some(b)) => {
                    let error = b.mean - a.mean;
                    let rel = (a.mean != 0.0).then(|| error / a.mean.abs());
                    let band_value = spec.map(|t| band(t, a, b));
                    (
                        Some(error),
                        rel,
                        band_value,
                        band_value.map(|w| error.abs() <= w),
                    )
                }
                _ => (None, None, None, None),
            };
            let previous = segments
                .last()
                .and_then(|p: &Segment| p.channels.get(q.key()));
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

    let mut verdicts = BTreeMap::new();
    for q in Quantity::ALL {
        let (Some(a), Some(b)) = (trace.series.get(&q), twin.get(&q)) else {
            continue;
        };
        let rows: Vec<(usize, &SegmentChannel)> = segments
            .iter()
            .filter_map(|s| s.channels.get(q.key()).map(|c| (s.index, c)))
            .collect();
        let failed_segments: Vec<usize> = rows
            .iter()
            .filter(|(_, c)| c.pass == Some(false))
            .map(|(i, _)| *i)
            .collect();
        let judged =
            tolerance.channels.contains_key(&q) && rows.iter().any(|(_, c)| c.pass.is_some());
        let max_of = |f: fn(&SegmentChannel) -> Option<f64>| {
            rows.iter()
                .filter_map(|(_, c)| f(c))
                .map(f64::abs)
                .reduce(f64::max)
        };
        verdicts.insert(
            q.key(),
            ChannelVerdict {
                unit: q.unit(),
                verdict: match (judged, failed_segments.is_empty()) {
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
                max_abs_error: max_of(|c| c.error),
                max_relative_error: max_of(|c| c.relative_error),
            },
        );
    }
    let followed_inputs = followed(&segments);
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
        segments,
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
