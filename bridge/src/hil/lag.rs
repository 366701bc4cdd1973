//! The lag between trace and twin on a ramp: from the cross-correlation of their deviations
//! from their quasi-steady curves. Where an output follows its input with a delay, its
//! deviation from the curve swings with the input's direction (above the curve going up,
//! below coming down); a twin that lags the trace by `d` shows the same swings `d` later.
//! IO-free, as the rest of the comparison.

use serde::Serialize;

/// A lag of the twin behind the trace (negative: ahead), measured on one ramp.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LagEstimate {
    pub lag_s: f64,
    /// Half the span of lags whose correlation is within a standard error of the peak's
    /// ((1 - r^2) / sqrt(effective samples)), at least half a sample.
    pub uncertainty_s: f64,
    /// The peak's correlation coefficient.
    pub correlation: f64,
    pub effective_samples: f64,
}

/// A sample of a ramp with the setting of its driving input in force at its time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tagged {
    pub time_s: f64,
    pub setting: f64,
    pub value: f64,
}

/// A side's deviations from its curve: each sample's value less the curve (bin means,
/// linear between bin centres, flat beyond the end ones) at its input setting.
pub fn deviations(samples: &[Tagged], curve: &[(f64, f64)]) -> Option<Vec<(f64, f64)>> {
    if curve.is_empty() {
        return None;
    }
    let at = |x: f64| {
        let k = curve.partition_point(|(c, _)| *c <= x);
        match k {
            0 => curve[0].1,
            k if k == curve.len() => curve[k - 1].1,
            k => {
                let ((x0, y0), (x1, y1)) = (curve[k - 1], curve[k]);
                y0 + (y1 - y0) * (x - x0) / (x1 - x0)
            }
        }
    };
    Some(
        samples
            .iter()
            .map(|s| (s.time_s, s.value - at(s.setting)))
            .collect(),
    )
}

/// The lag maximising the correlation of `trace` and `twin` deviations (times and
/// values, on one sample clock) over `[-max_lag, max_lag]` samples, refined by a parabola
/// through the peak; `None` where the peak is no higher than the largest of that many
/// correlations of noise alone would be: deviations that are noise have no lag. `tau_samples`: the larger
/// autocorrelation time of the two sides, for the effective samples.
pub fn estimate(
    trace: &[(f64, f64)],
    twin: &[(f64, f64)],
    sample_period_s: f64,
    max_lag: usize,
    tau_samples: f64,
) -> Option<LagEstimate> {
    // Pair the samples by time (the twin on the trace's clock: the same centres).
    let pairs: Vec<(f64, f64)> = trace
        .iter()
        .filter_map(|(t, a)| {
            let j = twin.partition_point(|(u, _)| *u < t - 0.5 * sample_period_s);
            twin.get(j)
                .filter(|(u, _)| (u - t).abs() < 0.5 * sample_period_s)
                .map(|(_, b)| (*a, *b))
        })
        .collect();
    let n = pairs.len();
    let max_lag = max_lag.min(n / 4);
    if n < 8 {
        return None;
    }
    // Pearson correlation of trace[i] with twin[i + k] over their overlap.
    let correlation = |k: isize| {
        let (a, b): (Vec<f64>, Vec<f64>) = if k >= 0 {
            let k = k as usize;
            (0..n - k).map(|i| (pairs[i].0, pairs[i + k].1)).unzip()
        } else {
            let k = (-k) as usize;
            (0..n - k).map(|i| (pairs[i + k].0, pairs[i].1)).unzip()
        };
        let m = a.len() as f64;
        let (ma, mb) = (a.iter().sum::<f64>() / m, b.iter().sum::<f64>() / m);
        let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
        for (x, y) in a.iter().zip(&b) {
            sab += (x - ma) * (y - mb);
            saa += (x - ma).powi(2);
            sbb += (y - mb).powi(2);
        }
        if saa > 0.0 && sbb > 0.0 {
            sab / (saa * sbb).sqrt()
        } else {
            0.0
        }
    };
    let lags: Vec<isize> = (-(max_lag as isize)..=max_lag as isize).collect();
    let values: Vec<f64> = lags.iter().map(|k| correlation(*k)).collect();
    let peak = (0..values.len()).max_by(|i, j| values[*i].total_cmp(&values[*j]))?;
    let effective_samples = (n as f64 / (2.0 * tau_samples)).clamp(1.0, n as f64);
    // The largest of m correlations of noise alone (each of standard error 1 / sqrt(n))
    // stays below sqrt(2 ln(40 m) / n) about 19 times in 20 (Bonferroni on a normal tail).
    let chance = (2.0 * (40.0 * values.len() as f64).ln() / effective_samples).sqrt();
    if values[peak] < chance {
        return None;
    }
    // The standard error of a correlation coefficient r: (1 - r^2) / sqrt(n).
    let noise = (1.0 - values[peak].powi(2)) / effective_samples.sqrt();
    let offset = if peak > 0 && peak + 1 < values.len() {
        let (l, c, r) = (values[peak - 1], values[peak], values[peak + 1]);
        let curvature = l - 2.0 * c + r;
        if curvature < 0.0 {
            (0.5 * (l - r) / curvature).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    } else {
        0.0
    };
    let within = |i: &usize| values[*i] >= values[peak] - noise;
    let low = (0..=peak).rev().take_while(within).last().unwrap_or(peak);
    let high = (peak..values.len())
        .take_while(within)
        .last()
        .unwrap_or(peak);
    Some(LagEstimate {
        lag_s: (lags[peak] as f64 + offset) * sample_period_s,
        uncertainty_s: (0.5 * (high - low) as f64).max(0.5) * sample_period_s,
        correlation: values[peak],
        effective_samples,
    })
}

/// Half the slowest period of an input: the longest time it moves one way, from the times
/// and values of its settings in order (a monotone ramp: its whole span).
pub fn half_slowest_period_s(settings: &[(f64, f64)], end_s: f64) -> f64 {
    let mut longest: f64 = 0.0;
    let mut run_start = settings.first().map_or(end_s, |s| s.0);
    let mut direction = 0.0;
    for w in settings.windows(2) {
        let step = (w[1].1 - w[0].1).signum();
        if step != 0.0 && direction != 0.0 && step != direction {
            longest = longest.max(w[0].0 - run_start);
            run_start = w[0].0;
        }
        if step != 0.0 {
            direction = step;
        }
    }
    longest.max(end_s - run_start)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise(state: &mut u64) -> f64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        (*state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }

    #[test]
    fn a_delayed_copy_has_its_delay_and_noise_alone_none() {
        let period_s = 1e-3;
        let swing = |t: f64| (2.0 * std::f64::consts::PI * 5.0 * t).sin();
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let (mut trace, mut twin) = (Vec::new(), Vec::new());
        for k in 0..1000 {
            let t = k as f64 * period_s;
            trace.push((t, swing(t) + 0.1 * noise(&mut state)));
            // The twin 7 samples behind.
            twin.push((t, swing(t - 0.007) + 0.1 * noise(&mut state)));
        }
        let lag = estimate(&trace, &twin, period_s, 50, 0.5).unwrap();
        assert!((lag.lag_s - 0.007).abs() <= lag.uncertainty_s, "{lag:?}");
        assert!(lag.uncertainty_s < 0.003, "{lag:?}");
        let same = estimate(&trace, &trace, period_s, 50, 0.5).unwrap();
        assert_eq!((same.lag_s, same.correlation), (0.0, 1.0));
        let white: Vec<(f64, f64)> = trace.iter().map(|(t, _)| (*t, noise(&mut state))).collect();
        let other: Vec<(f64, f64)> = trace.iter().map(|(t, _)| (*t, noise(&mut state))).collect();
        assert_eq!(estimate(&white, &other, period_s, 50, 0.5), None);
    }

    #[test]
    fn the_slowest_half_period_is_the_longest_run_one_way() {
        let ramp: Vec<(f64, f64)> = (0..10).map(|k| (k as f64, k as f64)).collect();
        assert_eq!(half_slowest_period_s(&ramp, 10.0), 10.0);
        // Up for 4, down for 2, up to the end (3).
        let zigzag = [(0.0, 0.0), (4.0, 4.0), (6.0, 2.0), (9.0, 5.0)];
        assert_eq!(half_slowest_period_s(&zigzag, 9.0), 4.0);
    }
}
