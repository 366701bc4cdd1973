//! Tolerance specs: what agreement a trace asks of the twin, per channel (a small TOML file
//! beside the trace, `NAME.tolerance.toml`).
//!
//! ```toml
//! settle_s = 0.005            # after each input step, skip this long before comparing a hold
//! [channels.film_thickness_m]
//! band_rel = 0.05             # allowed |twin hold mean - trace hold mean| / |trace hold mean|
//! band_abs = 0.0              # floor of the band, in the channel's unit
//! spread_k = 2.0              # plus this many combined standard errors of the two hold means
//! settle_s = 0.02             # optional per-channel override
//! lag_s = 0.01                # optional: on a ramp, the allowed |lag| of the twin
//! ```
//! The band of a hold is `max(band_abs, band_rel |trace mean|) + spread_k sqrt(sem_trace^2 +
//! sem_twin^2)`. A channel the spec does not list is reported but not judged.
//!
//! Inputs that do not hold (a ramp, a sweep: a setpoint every sample or few) are judged in
//! windows instead; three optional top-level fields say how:
//! ```toml
//! judge = "auto"                  # "auto": holds where the inputs hold, windows where they
//!                                 # ramp; "holds": every hold; "windows": the whole trace
//! min_hold_samples = 10           # auto: a hold of fewer trace samples is part of a ramp
//! window_effective_samples = 10   # each window holds at least this many effective samples
//! curve_bins = 8                  # a ramp of one input: its quasi-steady curve in this many bins
//! ```
//! A window's band (and a curve bin's) is a hold's, of its means and standard errors.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::trace::Quantity;
use crate::BridgeError;

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChannelTolerance {
    #[serde(default)]
    pub band_rel: f64,
    #[serde(default)]
    pub band_abs: f64,
    #[serde(default)]
    pub spread_k: f64,
    pub settle_s: Option<f64>,
    /// On a ramp with a curve: the allowed |lag| of the twin behind the trace, plus
    /// `spread_k` uncertainties of the lag; without it the lag is reported, not judged.
    pub lag_s: Option<f64>,
}

/// How the trace is cut for judging.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Judge {
    /// Holds where the inputs hold, windows where they ramp.
    #[default]
    Auto,
    /// Every hold as a hold (a hold too short after settling is not judged).
    Holds,
    /// The whole trace in windows, whatever its inputs.
    Windows,
}

/// `min_hold_samples` by default: a hold of 10 samples still has a few effective samples
/// after a few samples of settling; shorter ones are a ramp's steps.
pub const DEFAULT_MIN_HOLD_SAMPLES: usize = 10;

/// `window_effective_samples` by default: with 10 effective samples a standard error is
/// itself known to about 25 % (1 / sqrt(2 (n - 1))); fewer make the band's spread term a
/// guess, more make the windows long against a ramp.
pub const DEFAULT_WINDOW_EFFECTIVE_SAMPLES: f64 = 10.0;

/// `curve_bins` by default: enough to show the shape of a smooth curve (film thickness and
/// shear against speed), few enough that a ramp of a few hundred samples gives every bin its
/// effective samples.
pub const DEFAULT_CURVE_BINS: usize = 8;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecFile {
    #[serde(default)]
    settle_s: f64,
    #[serde(default)]
    judge: Judge,
    min_hold_samples: Option<usize>,
    window_effective_samples: Option<f64>,
    curve_bins: Option<usize>,
    #[serde(default)]
    channels: BTreeMap<String, ChannelTolerance>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Tolerance {
    /// Where it came from: a file, or the default.
    pub source: String,
    pub settle_s: f64,
    pub judge: Judge,
    pub min_hold_samples: usize,
    pub window_effective_samples: f64,
    pub curve_bins: usize,
    pub channels: BTreeMap<Quantity, ChannelTolerance>,
}

impl Tolerance {
    /// Without a spec: every channel judged "within the spread" (three combined standard
    /// errors), no settling skipped: what a self-trace with another seed must meet.
    pub fn within_spread() -> Tolerance {
        let t = ChannelTolerance {
            band_rel: 0.0,
            band_abs: 0.0,
            spread_k: 3.0,
            settle_s: None,
            lag_s: None,
        };
        Tolerance {
            source: "default: within 3 combined standard errors".into(),
            settle_s: 0.0,
            judge: Judge::Auto,
            min_hold_samples: DEFAULT_MIN_HOLD_SAMPLES,
            window_effective_samples: DEFAULT_WINDOW_EFFECTIVE_SAMPLES,
            curve_bins: DEFAULT_CURVE_BINS,
            channels: Quantity::ALL.into_iter().map(|q| (q, t)).collect(),
        }
    }

    /// `NAME.tolerance.toml` beside `NAME.mcap`.
    pub fn beside(trace: &Path) -> PathBuf {
        let stem = trace.file_stem().unwrap_or_default().to_string_lossy();
        trace.with_file_name(format!("{stem}.tolerance.toml"))
    }

    pub fn read(path: &Path) -> Result<Tolerance, BridgeError> {
        let text = std::fs::read_to_string(path).map_err(|e| BridgeError::io(path, e))?;
        Tolerance::parse(&text, &path.display().to_string()).map_err(|reason| BridgeError::File {
            path: path.to_path_buf(),
            reason,
        })
    }

    pub fn parse(text: &str, source: &str) -> Result<Tolerance, String> {
        let spec: SpecFile = toml::from_str(text).map_err(|e| e.to_string())?;
        let seconds = |key: &str, v: f64| {
            if v.is_finite() && (0.0..=10.0).contains(&v) {
                Ok(v)
            } else {
                Err(format!("{key} = {v}: must be in [0, 10] s"))
            }
        };
        let settle_s = seconds("settle_s", spec.settle_s)?;
        let min_hold_samples = spec.min_hold_samples.unwrap_or(DEFAULT_MIN_HOLD_SAMPLES);
        if min_hold_samples < 2 {
            return Err(format!(
                "min_hold_samples = {min_hold_samples}: must be at least 2 (a hold's mean and spread need two samples)"
            ));
        }
        let window_effective_samples = spec
            .window_effective_samples
            .unwrap_or(DEFAULT_WINDOW_EFFECTIVE_SAMPLES);
        if !(window_effective_samples.is_finite() && window_effective_samples >= 2.0) {
            return Err(format!(
                "window_effective_samples = {window_effective_samples}: must be at least 2 (a standard error needs two independent samples)"
            ));
        }
        let curve_bins = spec.curve_bins.unwrap_or(DEFAULT_CURVE_BINS);
        if !(1..=1000).contains(&curve_bins) {
            return Err(format!("curve_bins = {curve_bins}: must be in [1, 1000]"));
        }
        let mut channels = BTreeMap::new();
        for (key, t) in spec.channels {
            let q = Quantity::from_key(&key).ok_or_else(|| {
                let known: Vec<&str> = Quantity::ALL.iter().map(|q| q.key()).collect();
                format!(
                    "channels.{key}: unknown channel; known: {}",
                    known.join(", ")
                )
            })?;
            for (field, v) in [
                ("band_rel", t.band_rel),
                ("band_abs", t.band_abs),
                ("spread_k", t.spread_k),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(format!("channels.{key}.{field} = {v}: must be >= 0"));
                }
            }
            if let Some(s) = t.settle_s {
                seconds(&format!("channels.{key}.settle_s"), s)?;
            }
            if let Some(s) = t.lag_s {
                seconds(&format!("channels.{key}.lag_s"), s)?;
            }
            channels.insert(q, t);
        }
        if channels.is_empty() {
            let known: Vec<&str> = Quantity::ALL.iter().map(|q| q.key()).collect();
            return Err(format!(
                "judges no channel: list at least one as [channels.NAME] (NAME one of {})",
                known.join(", ")
            ));
        }
        Ok(Tolerance {
            source: source.to_string(),
            settle_s,
            judge: spec.judge,
            min_hold_samples,
            window_effective_samples,
            curve_bins,
            channels,
        })
    }

    pub fn settle_s(&self, q: Quantity) -> f64 {
        self.channels
            .get(&q)
            .and_then(|t| t.settle_s)
            .unwrap_or(self.settle_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_spec_reads_and_bad_ones_name_the_field() {
        let t = Tolerance::parse(
            "settle_s = 0.005\n[channels.film_thickness_m]\nband_rel = 0.05\nsettle_s = 0.02\n",
            "x",
        )
        .unwrap();
        assert_eq!(t.settle_s(Quantity::FilmThickness), 0.02);
        assert_eq!(t.settle_s(Quantity::LidShearStress), 0.005);
        assert_eq!(t.channels[&Quantity::FilmThickness].band_rel, 0.05);
        assert!(!t.channels.contains_key(&Quantity::LidShearStress));
        let e = Tolerance::parse("[channels.film_mm]\nband_rel = 1\n", "x").unwrap_err();
        assert!(
            e.contains("channels.film_mm") && e.contains("film_thickness_m"),
            "{e}"
        );
        let e = Tolerance::parse("[channels.film_thickness_m]\nband_rel = -1\n", "x").unwrap_err();
        assert!(e.contains("band_rel"), "{e}");
        assert!(Tolerance::parse("settle = 1\n", "x").is_err());
        // The window fields: defaults, and bad values named.
        assert_eq!(t.judge, Judge::Auto);
        assert_eq!(t.min_hold_samples, DEFAULT_MIN_HOLD_SAMPLES);
        assert_eq!(t.window_effective_samples, DEFAULT_WINDOW_EFFECTIVE_SAMPLES);
        let channel = "[channels.film_thickness_m]\nband_rel = 0.05\n";
        let t = Tolerance::parse(
            &format!("judge = \"windows\"\nwindow_effective_samples = 20\n{channel}"),
            "x",
        )
        .unwrap();
        assert_eq!(
            (t.judge, t.window_effective_samples),
            (Judge::Windows, 20.0)
        );
        for (bad, field) in [
            ("judge = \"ramps\"\n", "judge"),
            ("min_hold_samples = 1\n", "min_hold_samples"),
            (
                "window_effective_samples = 0.5\n",
                "window_effective_samples",
            ),
            ("curve_bins = 0\n", "curve_bins"),
        ] {
            let e = Tolerance::parse(&format!("{bad}{channel}"), "x").unwrap_err();
            assert!(e.contains(field), "{bad}: {e}");
        }
        // An empty spec would judge nothing and fail every run.
        for empty in ["", "settle_s = 0.01\n", "[channels]\n"] {
            let e = Tolerance::parse(empty, "x").unwrap_err();
            assert!(e.contains("judges no channel"), "{e}");
        }
    }
}
