//! Speed and load setpoints: one validation (and one set of refusal reasons) for every engine,
//! and the queue that applies a stamped setpoint exactly before the first period that starts
//! at or after its stamp, so replayed inputs act at the same step however slowly an engine
//! runs.
//!
//! An engine may accept less than the common range (a surrogate: its calibrated envelope):
//! it states an [`Envelope`], checked by [`check_within`] after the common [`check`], so a
//! narrower range never lets through what the common check refuses. An engine may also refuse
//! a value its model cannot take ([`Refusal::Model`], e.g. no steady state).

use std::collections::BTreeMap;
use std::fmt;

use crate::engine::Engine;
use crate::scene::{LOAD_RANGE_PA, SPEED_RANGE_M_S};
use crate::TwinError;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SetpointKind {
    /// Sliding speed of floor and side walls, m/s.
    Speed,
    /// Normal stress the lid is to hold, Pa.
    Load,
}

impl SetpointKind {
    pub const ALL: [SetpointKind; 2] = [SetpointKind::Speed, SetpointKind::Load];

    /// `speed` or `load`, as reports and logs name it.
    pub fn name(self) -> &'static str {
        match self {
            SetpointKind::Speed => "speed",
            SetpointKind::Load => "load",
        }
    }

    pub fn unit(self) -> &'static str {
        match self {
            SetpointKind::Speed => "m/s",
            SetpointKind::Load => "Pa",
        }
    }

    /// The scene field it sets (`drive.speed_m_s`, `drive.load_pa`), without `drive.`.
    pub fn field(self) -> &'static str {
        match self {
            SetpointKind::Speed => "speed_m_s",
            SetpointKind::Load => "load_pa",
        }
    }

    /// The range every engine accepts.
    pub fn range(self) -> (f64, f64) {
        match self {
            SetpointKind::Speed => SPEED_RANGE_M_S,
            SetpointKind::Load => LOAD_RANGE_PA,
        }
    }
}

/// Why a setpoint is refused.
#[derive(Debug, Clone, PartialEq)]
pub enum Refusal {
    NotFinite,
    OutOfRange {
        min: f64,
        max: f64,
    },
    /// Inside the common range, outside the engine's own ([`Envelope`]).
    OutsideEnvelope {
        min: f64,
        max: f64,
        /// What the range is, e.g. "the calibrated envelope of the surrogate tier".
        envelope: String,
    },
    /// A value the engine's model cannot take, and why.
    Model {
        reason: String,
    },
    /// A stamp before sim time 0.
    StampedBeforeStart,
    /// The queue already holds its bound ([`MAX_PENDING`]) of setpoints waiting for their
    /// stamps.
    QueueFull {
        limit: usize,
    },
}

/// The range an engine narrows a setpoint to, and what that range is (the refusal names it).
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope {
    pub min: f64,
    pub max: f64,
    /// What the range is, as a refusal names it: "the calibrated envelope of the surrogate
    /// tier (calibration `paper`)".
    pub name: String,
}

/// The sentence a refusal is reported with (node log, diagnostics, errors).
pub(crate) struct RefusalText<'a> {
    pub kind: SetpointKind,
    pub value: f64,
    pub refusal: &'a Refusal,
}

impl fmt::Display for RefusalText<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (name, unit) = (self.kind.name(), self.kind.unit());
        let value = crate::number(self.value);
        match self.refusal {
            Refusal::NotFinite => {
                let (min, max) = self.kind.range();
                write!(
                    f,
                    "{name} setpoint {value} is not finite (allowed [{min}, {max}] {unit})"
                )
            }
            Refusal::OutOfRange { min, max } => {
                write!(
                    f,
                    "{name} setpoint {value} {unit} is outside [{min}, {max}] {unit}"
                )
            }
            Refusal::OutsideEnvelope { min, max, envelope } => write!(
                f,
                "{name} setpoint {value} {unit} is outside [{}, {}] {unit}, {envelope}",
                crate::number(*min),
                crate::number(*max)
            ),
            Refusal::Model { reason } => {
                write!(f, "{name} setpoint {value} {unit} refused: {reason}")
            }
            Refusal::StampedBeforeStart => write!(f, "{name} setpoint stamped before sim time 0"),
            Refusal::QueueFull { limit } => write!(
                f,
                "{name} setpoint {value} {unit} refused: {limit} setpoints already wait for their stamps, the queue's bound"
            ),
        }
    }
}

/// A setpoint refused for `refusal`.
pub fn refused(kind: SetpointKind, value: f64, refusal: Refusal) -> TwinError {
    TwinError::Setpoint {
        name: kind.field(),
        kind,
        value,
        refusal,
    }
}

/// The one validation of a setpoint value: finite and inside [`SetpointKind::range`].
pub fn check(kind: SetpointKind, value: f64) -> Result<(), TwinError> {
    let (min, max) = kind.range();
    if !value.is_finite() {
        Err(refused(kind, value, Refusal::NotFinite))
    } else if value < min || value > max {
        Err(refused(kind, value, Refusal::OutOfRange { min, max }))
    } else {
        Ok(())
    }
}

/// [`check`], then (when the engine states one) the engine's own `envelope`.
pub fn check_within(
    kind: SetpointKind,
    value: f64,
    envelope: Option<&Envelope>,
) -> Result<(), TwinError> {
    check(kind, value)?;
    match envelope {
        Some(e) if value < e.min || value > e.max => Err(refused(
            kind,
            value,
            Refusal::OutsideEnvelope {
                min: e.min,
                max: e.max,
                envelope: e.name.clone(),
            },
        )),
        _ => Ok(()),
    }
}

/// A setpoint and the sim time at which it takes effect.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    pub kind: SetpointKind,
    pub value: f64,
    /// Sim time at which it takes effect, ns; 0 (or past) means the next period.
    pub stamp_ns: i64,
}

impl Setpoint {
    /// [`check`] of the value, and a stamp not before sim time 0.
    pub fn check(&self) -> Result<(), TwinError> {
        check(self.kind, self.value)?;
        if self.stamp_ns < 0 {
            return Err(refused(self.kind, self.value, Refusal::StampedBeforeStart));
        }
        Ok(())
    }

    /// The index of the first period (of `period_s`) that starts at or after the stamp.
    pub fn due_period(&self, period_s: f64) -> u64 {
        let periods = self.stamp_ns as f64 * 1e-9 / period_s;
        // A stamp within a millionth of a period of a period start belongs to that period.
        (periods - 1e-6).ceil().max(0.0) as u64
    }
}

/// The most setpoints a [`SetpointQueue`] holds waiting for their periods (about 10 MB): one
/// more is refused with [`Refusal::QueueFull`], never dropped, so a flood of far-ahead stamps
/// cannot grow the node without bound. `hil` streams a trace a few periods ahead of sim time.
pub const MAX_PENDING: usize = 100_000;

/// Accepted setpoints waiting for their period, in order of due period then arrival.
/// Insert and removal are O(log n), so a trace with a setpoint per sample queues cheaply.
#[derive(Debug, Default, Clone)]
pub struct SetpointQueue {
    pending: BTreeMap<(u64, u64), Setpoint>,
    arrivals: u64,
}

impl SetpointQueue {
    /// Queues `setpoint` for period `due`; equal periods keep their arrival order.
    pub fn push(&mut self, due: u64, setpoint: Setpoint) {
        self.pending.insert((due, self.arrivals), setpoint);
        self.arrivals += 1;
    }

    /// Checks `setpoint` now, against the common range and `engine`'s own ([`Engine::check`]):
    /// a setpoint stamped far ahead is refused at once, not when it falls due; so is one beyond
    /// [`MAX_PENDING`]. Then queues it
    /// for the first of `engine`'s periods at or after its stamp (the next one if the stamp is
    /// past). Returns the sim time at which it takes effect.
    pub fn submit(&mut self, setpoint: Setpoint, engine: &dyn Engine) -> Result<f64, TwinError> {
        setpoint.check()?;
        engine.check(setpoint.kind, setpoint.value)?;
        if self.pending.len() >= MAX_PENDING {
            let limit = MAX_PENDING;
            return Err(refused(
                setpoint.kind,
                setpoint.value,
                Refusal::QueueFull { limit },
            ));
        }
        let period_s = engine.period_s();
        let due = setpoint.due_period(period_s).max(engine.periods());
        self.push(due, setpoint);
        Ok(due as f64 * period_s)
    }

    /// Removes and returns the setpoints due at or before `period`, in order.
    pub fn take_due(&mut self, period: u64) -> Vec<Setpoint> {
        let later = match period.checked_add(1) {
            Some(next) => self.pending.split_off(&(next, 0)),
            None => BTreeMap::new(),
        };
        std::mem::replace(&mut self.pending, later)
            .into_values()
            .collect()
    }

    /// Applies to `engine` every setpoint due before its next period; returns the refusals
    /// (an engine may still refuse a value its model cannot take, [`Refusal::Model`]).
    pub fn apply_due(&mut self, engine: &mut dyn Engine) -> Vec<TwinError> {
        self.take_due(engine.periods())
            .into_iter()
            .filter_map(|s| engine.apply(s.kind, s.value).err())
            .collect()
    }

    pub fn len(&self) -> usize {
        self.pending.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pending.is_empty()
    }

    pub fn clear(&mut self) {
        self.pending.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn speed(value: f64, stamp_ns: i64) -> Setpoint {
        Setpoint {
            kind: SetpointKind::Speed,
            value,
            stamp_ns,
        }
    }

    #[test]
    fn due_period_is_the_first_period_starting_at_or_after_the_stamp() {
        let dt = 2e-6;
        assert_eq!(speed(1.0, 0).due_period(dt), 0);
        assert_eq!(speed(1.0, 1_000_000).due_period(dt), 500);
        assert_eq!(speed(1.0, 1_000_001).due_period(dt), 501);
        assert_eq!(speed(1.0, 999_999).due_period(dt), 500);
    }

    #[test]
    fn refusals_name_the_reason() {
        let reason = |s: Setpoint| s.check().unwrap_err().to_string();
        assert!(speed(0.0, 0).check().is_ok());
        assert!(speed(10.0, 0).check().is_ok());
        assert!(reason(speed(-1.0, 0)).contains("outside [0, 10]"));
        assert!(reason(speed(f64::NAN, 0)).contains("not finite"));
        assert!(speed(1.0, -5).check().is_err());
        let load = Setpoint {
            kind: SetpointKind::Load,
            value: 0.5,
            stamp_ns: 0,
        };
        assert!(reason(load).contains("Pa"));
        assert!(matches!(
            check(SetpointKind::Load, 0.5),
            Err(TwinError::Setpoint {
                name: "load_pa",
                refusal: Refusal::OutOfRange { .. },
                ..
            })
        ));
    }

    #[test]
    fn an_envelope_narrows_the_range_and_never_widens_it() {
        let envelope = Envelope {
            min: 1.4,
            max: 2.8,
            name: "the calibrated envelope of the test tier".into(),
        };
        let within = |v: f64| check_within(SetpointKind::Speed, v, Some(&envelope));
        assert!(within(2.0).is_ok() && within(1.4).is_ok() && within(2.8).is_ok());
        let e = within(3.0).unwrap_err().to_string();
        assert_eq!(
            e,
            "speed setpoint 3 m/s is outside [1.4, 2.8] m/s, the calibrated envelope of the test tier"
        );
        let wide = Envelope {
            min: -5.0,
            max: 50.0,
            name: "too wide".into(),
        };
        let common = check(SetpointKind::Speed, 20.0).unwrap_err();
        assert_eq!(
            check_within(SetpointKind::Speed, 20.0, Some(&wide)).unwrap_err(),
            common,
            "the common check comes first"
        );
        assert!(check_within(SetpointKind::Speed, f64::NAN, Some(&wide)).is_err());
    }

    #[test]
    fn queue_keeps_period_then_arrival_order() {
        let mut q = SetpointQueue::default();
        q.push(10, speed(1.0, 0));
        q.push(5, speed(2.0, 0));
        q.push(10, speed(3.0, 0));
        assert_eq!(q.len(), 3);
        assert!(q.take_due(4).is_empty());
        assert_eq!(q.take_due(5), vec![speed(2.0, 0)]);
        assert_eq!(q.take_due(100), vec![speed(1.0, 0), speed(3.0, 0)]);
        assert!(q.take_due(u64::MAX).is_empty());
        q.push(u64::MAX, speed(4.0, 0));
        assert_eq!(q.take_due(u64::MAX), vec![speed(4.0, 0)]);
        assert!(q.is_empty());
    }

    #[test]
    fn a_setpoint_per_period_over_a_long_trace_queues_in_order() {
        // Arrivals in reverse order of their periods, as the worst case for a sorted vector.
        let mut q = SetpointQueue::default();
        let n = 100_000u64;
        for k in (0..n).rev() {
            q.push(k, speed(k as f64, 0));
        }
        let due = q.take_due(n / 2);
        assert_eq!(due.len() as u64, n / 2 + 1);
        assert!(due.windows(2).all(|w| w[0].value < w[1].value));
        assert_eq!(q.len() as u64, n - n / 2 - 1);
    }
}
