//! Block statistics: mean, spread across blocks, and an error of the mean that accounts
//! for the correlation between successive blocks.

use serde::{Deserialize, Serialize};

/// Statistics of a series of block means.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BlockStats {
    pub mean: f64,
    /// Standard deviation across blocks.
    pub sd: f64,
    /// Standard error of the mean, corrected for autocorrelation.
    pub sem: f64,
    pub blocks: usize,
    /// Number of effectively independent blocks: blocks / (2 tau_int).
    pub effective_blocks: f64,
}

impl BlockStats {
    /// Integrated autocorrelation time from the initial positive sequence of the
    /// autocorrelation function (summed while it stays positive).
    pub fn of(series: &[f64]) -> BlockStats {
        let n = series.len();
        if n == 0 {
            return BlockStats::default();
        }
        // A held value is reported exactly, not as its rounded sum over n.
        let mean = if series.iter().all(|x| *x == series[0]) {
            series[0]
        } else {
            series.iter().sum::<f64>() / n as f64
        };
        if n == 1 {
            return BlockStats {
                mean,
                blocks: 1,
                effective_blocks: 1.0,
                ..Default::default()
            };
        }
        let var = series.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        let sd = var.sqrt();
        let c0 = series.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        let mut tau = 0.5;
        if c0 > 0.0 {
            for lag in 1..n / 2 {
                let c = series[..n - lag]
                    .iter()
                    .zip(&series[lag..])
                    .map(|(a, b)| (a - mean) * (b - mean))
                    .sum::<f64>()
                    / n as f64;
                let rho = c / c0;
                if rho <= 0.0 {
                    break;
                }
                tau += rho;
            }
        }
        let effective_blocks = (n as f64 / (2.0 * tau)).clamp(1.0, n as f64);
        BlockStats {
            mean,
            sd,
            sem: sd / effective_blocks.sqrt(),
            blocks: n,
            effective_blocks,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn independent_series_has_full_effective_count() {
        // A deterministic, uncorrelated-looking alternating series.
        let s: Vec<f64> = (0..100)
            .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let st = BlockStats::of(&s);
        assert_eq!(st.mean, 0.0);
        assert_eq!(st.effective_blocks, 100.0);
    }

    #[test]
    fn a_constant_series_has_its_value_as_mean() {
        let st = BlockStats::of(&[0.8; 45]);
        assert_eq!(st.mean, 0.8);
        assert_eq!((st.sd, st.sem), (0.0, 0.0));
    }

    #[test]
    fn correlated_series_has_fewer_effective_blocks() {
        // Runs of 10 equal values: strongly correlated.
        let s: Vec<f64> = (0..200).map(|i| ((i / 10) % 2) as f64).collect();
        let st = BlockStats::of(&s);
        assert!(st.effective_blocks < 40.0, "{st:?}");
        assert!(st.sem > st.sd / (200f64).sqrt());
    }
}
