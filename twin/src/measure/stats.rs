//! Block statistics: mean, spread across blocks, and an error of the mean that accounts
//! for the correlation between successive blocks.

use serde::{Deserialize, Serialize};

/// Statistics of a series of block means. Of no blocks, mean, sd and sem are NaN (null in
/// JSON): nothing was measured, which is not a measurement of zero.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BlockStats {
    #[serde(deserialize_with = "null_as_nan")]
    pub mean: f64,
    /// Standard deviation across blocks.
    #[serde(deserialize_with = "null_as_nan")]
    pub sd: f64,
    /// Standard error of the mean, corrected for autocorrelation.
    #[serde(deserialize_with = "null_as_nan")]
    pub sem: f64,
    pub blocks: usize,
    /// Number of effectively independent blocks: blocks / (2 tau_int).
    pub effective_blocks: f64,
}

impl Default for BlockStats {
    fn default() -> Self {
        BlockStats::EMPTY
    }
}

/// JSON writes a non-finite number as null; read it back as NaN.
fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

impl BlockStats {
    /// The statistics of no blocks at all.
    pub const EMPTY: BlockStats = BlockStats {
        mean: f64::NAN,
        sd: f64::NAN,
        sem: f64::NAN,
        blocks: 0,
        effective_blocks: 0.0,
    };

    /// Whether any block was measured.
    pub fn is_empty(&self) -> bool {
        self.blocks == 0
    }

    /// Integrated autocorrelation time from the initial positive sequence of the
    /// autocorrelation function (summed while it stays positive).
    pub fn of(series: &[f64]) -> BlockStats {
        let n = series.len();
        if n == 0 {
            return BlockStats::EMPTY;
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
                sd: 0.0,
                sem: 0.0,
                blocks: 1,
                effective_blocks: 1.0,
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
    fn no_blocks_is_no_measurement_and_null_in_json() {
        let st = BlockStats::of(&[]);
        assert!(st.is_empty() && st.mean.is_nan() && st.sem.is_nan());
        let json = serde_json::to_string(&st).unwrap();
        assert!(json.contains("\"mean\":null"), "{json}");
        let back: BlockStats = serde_json::from_str(&json).unwrap();
        assert!(back.is_empty() && back.mean.is_nan());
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
