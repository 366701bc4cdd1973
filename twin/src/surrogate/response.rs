//! The surrogate's deterministic response: what every channel does after a setpoint changes,
//! one averaging block at a time. The engine adds the noise; the fit evaluates step responses
//! with these same functions, so what it fits is what the engine does.
//!
//! Per block, with the film's target `H*` (the steady film at the new setpoints):
//!
//! 1. `eps = (H* - H) / H*`, the relative dilation still to come (0 with a fixed gap);
//! 2. the film relaxes toward `H*`, first-order, with the dilation time constant when it
//!    grows and the compaction one when it shrinks;
//! 3. every other channel relaxes, with its own lag, toward `steady x (1 + overshoot x eps)`:
//!    a bed still denser than its steady state at a new speed carries more stress (overshoot),
//!    and the excess fades as it dilates.
//!
//! Each block reports the mean over the block of each relaxing value
//! ([`crate::relax::Lag`]).

use serde::{Deserialize, Serialize};

use super::calibration::{Calibration, Channel, Control, CHANNELS};
use crate::relax::Lag;

/// The steady state the response heads for, and the transient constants.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Targets {
    /// Steady means by [`Channel::index`] (0 for a channel not calibrated).
    pub mean: [f64; CHANNELS],
    /// The film's target; `None` with a fixed gap.
    pub film_m: Option<f64>,
    /// The film's lag while it grows and while it shrinks.
    pub dilation: Lag,
    pub compaction: Lag,
    /// Every channel's lag, over blocks of the calibration.
    pub lag: [Lag; CHANNELS],
    pub overshoot: [f64; CHANNELS],
}

impl Targets {
    /// The steady means at an operating point and the calibration's transient constants.
    pub(crate) fn at(calibration: &Calibration, speed_m_s: f64, load_pa: f64) -> Targets {
        let lag = |tau_s: f64| Lag::new(calibration.block_s, tau_s);
        let t = &calibration.transient;
        let mut t = Targets {
            mean: [0.0; CHANNELS],
            film_m: None,
            dilation: lag(t.dilation_time_s.unwrap_or(0.0)),
            compaction: lag(t.compaction_time_s.unwrap_or(0.0)),
            lag: [lag(0.0); CHANNELS],
            overshoot: [0.0; CHANNELS],
        };
        for c in &calibration.channels {
            let k = c.channel.index();
            let p = calibration
                .predict(c.channel, speed_m_s, load_pa)
                .expect("a calibrated channel");
            t.mean[k] = p.mean;
            t.lag[k] = lag(c.lag_s);
            t.overshoot[k] = c.overshoot;
            if c.channel == Channel::FilmThickness && calibration.control == Control::LoadControl {
                t.film_m = Some(p.mean);
            }
        }
        t
    }
}

/// The deterministic state: the film and every channel's level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Response {
    /// The film (the gap, with a fixed gap).
    pub film_m: f64,
    /// Levels by [`Channel::index`] (the film's entry unused).
    pub level: Vec<f64>,
}

impl Response {
    /// At rest at `targets` (the steady state), film `gap_m` with a fixed gap.
    pub(crate) fn steady(targets: &Targets, gap_m: f64) -> Response {
        Response {
            film_m: targets.film_m.unwrap_or(gap_m),
            level: targets.mean.to_vec(),
        }
    }

    /// The relative dilation still to come, `(H* - H) / H*`.
    fn dilation_to_come(&self, targets: &Targets) -> f64 {
        targets
            .film_m
            .map_or(0.0, |target| (target - self.film_m) / target)
    }

    /// Advances one block; returns the block means by [`Channel::index`] (the film's too).
    pub(crate) fn advance(&mut self, targets: &Targets) -> [f64; CHANNELS] {
        let eps = self.dilation_to_come(targets);
        let mut means = [0.0; CHANNELS];
        let film = Channel::FilmThickness.index();
        if let Some(target) = targets.film_m {
            let lag = film_lag(targets, target > self.film_m);
            let (end, mean) = lag.step(self.film_m, target);
            self.film_m = end;
            means[film] = mean;
        } else {
            means[film] = self.film_m;
        }
        for k in (0..CHANNELS).filter(|&k| k != film) {
            let target = targets.mean[k] * (1.0 + targets.overshoot[k] * eps);
            let (end, mean) = targets.lag[k].step(self.level[k], target);
            self.level[k] = end;
            means[k] = mean;
        }
        means
    }
}

/// The film's lag: dilation when it grows, compaction when it shrinks.
fn film_lag(targets: &Targets, grows: bool) -> Lag {
    if grows {
        targets.dilation
    } else {
        targets.compaction
    }
}
