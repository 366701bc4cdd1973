//! A trace as `hil` sees it: the inputs the rig got and the channels it measured, on the
//! trace's own clock. Two kinds of MCAP file are traces: imports of a lab's DAQ export
//! (`sheartwin import`, metadata record `trace`) and the twin's own run logs (`sheartwin run`,
//! metadata record `sheartwin`), which makes a previous run the regression test of a change.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use msgs::channels::{channel, ChannelId, CHANNELS};
use msgs::types::{FluidPressure, TwistStamped};
use msgs::AnyMessage;
use twin::{setpoint, Scene, SetpointKind};

use crate::mcap_log::read::{self, bad, decode};
use crate::mcap_log::RUN_METADATA;
use crate::BridgeError;

/// Name of the metadata record `sheartwin import` writes.
pub const TRACE_METADATA: &str = "trace";

/// A compared quantity: one number of one channel of the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Quantity {
    TroughSpeed,
    FilmThickness,
    LidNormalStress,
    LidShearStress,
    BottomNormalStress,
    BottomShearStress,
    FrictionalTorque,
    SupportingLoad,
}

impl Quantity {
    pub const ALL: [Quantity; 8] = [
        Quantity::TroughSpeed,
        Quantity::FilmThickness,
        Quantity::LidNormalStress,
        Quantity::LidShearStress,
        Quantity::BottomNormalStress,
        Quantity::BottomShearStress,
        Quantity::FrictionalTorque,
        Quantity::SupportingLoad,
    ];

    /// Its key in reports and tolerance specs: the trace column name, SI unit suffix.
    pub fn key(self) -> &'static str {
        match self {
            Quantity::TroughSpeed => "trough_speed_m_s",
            Quantity::FilmThickness => "film_thickness_m",
            Quantity::LidNormalStress => "lid_normal_stress_pa",
            Quantity::LidShearStress => "lid_shear_stress_pa",
            Quantity::BottomNormalStress => "bottom_normal_stress_pa",
            Quantity::BottomShearStress => "bottom_shear_stress_pa",
            Quantity::FrictionalTorque => "frictional_torque_n_m",
            Quantity::SupportingLoad => "supporting_load_n",
        }
    }

    pub fn unit(self) -> &'static str {
        match self {
            Quantity::TroughSpeed => "m/s",
            Quantity::FilmThickness => "m",
            Quantity::FrictionalTorque => "N m",
            Quantity::SupportingLoad => "N",
            _ => "Pa",
        }
    }

    pub fn from_key(key: &str) -> Option<Quantity> {
        Quantity::ALL.into_iter().find(|q| q.key() == key)
    }

    /// The channel that carries it.
    pub fn channel(self) -> ChannelId {
        match self {
            Quantity::TroughSpeed => ChannelId::TroughVelocity,
            Quantity::FilmThickness => ChannelId::FilmThickness,
            Quantity::LidNormalStress => ChannelId::LidNormalStress,
            Quantity::LidShearStress => ChannelId::LidShearStress,
            Quantity::BottomNormalStress => ChannelId::BottomNormalStress,
            Quantity::BottomShearStress => ChannelId::BottomShearStress,
            Quantity::FrictionalTorque | Quantity::SupportingLoad => ChannelId::LidLoadCell,
        }
    }
}

/// Samples of one quantity: sample-centre times and values.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    pub time_s: Vec<f64>,
    pub value: Vec<f64>,
}

impl Series {
    pub fn push(&mut self, time_s: f64, value: f64) {
        self.time_s.push(time_s);
        self.value.push(value);
    }
}

/// An input the rig got: a setpoint and the trace time at which it took effect.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Input {
    pub kind: SetpointKind,
    pub value: f64,
    pub time_s: f64,
}

/// A hold segment: the setting (speed m/s, load Pa) in force from its start to its end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hold {
    pub start_s: f64,
    pub end_s: f64,
    pub setting: (Option<f64>, Option<f64>),
}

/// Where the twin's scene comes from, as far as the trace says.
#[derive(Debug, Clone, PartialEq)]
pub enum TraceScene {
    /// A run log's fully resolved scene.
    Resolved(Box<Scene>),
    /// A scene file the trace's metadata names.
    File(PathBuf),
    /// The trace names none.
    Unnamed,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    pub path: PathBuf,
    /// A run log of the twin (else an imported trace).
    pub is_run_log: bool,
    pub inputs: Vec<Input>,
    pub series: BTreeMap<Quantity, Series>,
    /// The trace's time span: its first sample's start to its last sample's end.
    pub start_s: f64,
    pub end_s: f64,
    pub sample_period_s: f64,
    /// Conditioning the trace asks for before its start (imports: `conditioning_s`).
    pub conditioning_s: Option<f64>,
    pub scene: TraceScene,
    /// The setting in force at the start when the trace has no input there (a run log's
    /// scene drive).
    pub initial: Option<(f64, f64)>,
}

/// What a message on `topic` is, by its name relative to any namespace.
fn channel_of(topic: &str) -> Option<ChannelId> {
    CHANNELS
        .iter()
        .find(|c| {
            if c.topic.starts_with('/') {
                topic == c.topic
            } else {
                topic.ends_with(&format!("/{}", c.topic))
            }
        })
        .map(|c| c.id)
}

/// The values of the compared quantities in one message of channel `id`, with its header
/// stamp (none for a message of another type than the channel's).
pub fn quantities(id: ChannelId, m: &AnyMessage) -> Vec<(Quantity, f64, f64)> {
    match m {
        AnyMessage::TwistStamped(m) => vec![(
            Quantity::TroughSpeed,
            m.header.stamp.as_s(),
            m.twist.linear.x,
        )],
        AnyMessage::Range(m) => vec![(
            Quantity::FilmThickness,
            m.header.stamp.as_s(),
            f64::from(m.range),
        )],
        AnyMessage::WrenchStamped(m) => {
            let t = m.header.stamp.as_s();
            vec![
                (Quantity::SupportingLoad, t, m.wrench.force.z),
                (Quantity::FrictionalTorque, t, m.wrench.torque.z),
            ]
        }
        AnyMessage::FluidPressure(m) => {
            let q = match id {
                ChannelId::LidNormalStress => Quantity::LidNormalStress,
                ChannelId::LidShearStress => Quantity::LidShearStress,
                ChannelId::BottomNormalStress => Quantity::BottomNormalStress,
                _ => Quantity::BottomShearStress,
            };
            vec![(q, m.header.stamp.as_s(), m.fluid_pressure)]
        }
        _ => Vec::new(),
    }
}

/// The compared channels.
pub fn is_compared(id: ChannelId) -> bool {
    Quantity::ALL.iter().any(|q| q.channel() == id)
}

fn median_step(times: &[f64]) -> Option<f64> {
    let mut d: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some(d[d.len() / 2])
}

fn parse_seconds(path: &Path, key: &str, text: &str) -> Result<f64, BridgeError> {
    text.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite() && *v >= 0.0)
        .ok_or_else(|| {
            bad(
                path,
                format!("trace metadata {key} = {text:?}: must be a number of seconds >= 0"),
            )
        })
}

impl Trace {
    /// Reads a trace (an imported trace or a run log); every problem is a clear error.
    pub fn read(path: &Path) -> Result<Trace, BridgeError> {
        let mut log = read::Log::open(path)?;
        let run = log.metadata(RUN_METADATA)?;
        let imported = log.metadata(TRACE_METADATA)?;
        let (is_run_log, meta) = match (run, imported) {
            (_, Some(m)) => (false, m),
            (Some(m), None) => (true, m),
            (None, None) => {
                return Err(bad(
                    path,
                    "not a trace: it has neither a `trace` metadata record (sheartwin import) nor a `sheartwin` one (a run log)",
                ))
            }
        };
        let mut series: BTreeMap<Quantity, Series> = BTreeMap::new();
        let mut inputs = Vec::new();
        // Streamed: only the compared numbers and the inputs are kept, not the messages.
        for m in log.messages()? {
            let m = m?;
            let topic = m.channel.topic.as_str();
            let Some(id) = channel_of(topic) else {
                continue;
            };
            match id {
                ChannelId::SpeedSetpoint | ChannelId::LoadSetpoint => {
                    let (kind, value) = if id == ChannelId::SpeedSetpoint {
                        let s: TwistStamped = decode(path, topic, &m.data)?;
                        (SetpointKind::Speed, s.twist.linear.x)
                    } else {
                        let s: FluidPressure = decode(path, topic, &m.data)?;
                        (SetpointKind::Load, s.fluid_pressure)
                    };
                    let input = Input {
                        kind,
                        value,
                        // Both kinds of trace log a setpoint at the time it took effect.
                        time_s: m.log_time as f64 * 1e-9,
                    };
                    // A setpoint the rig (or the twin) refused is no input.
                    if setpoint::check(kind, value).is_ok() {
                        inputs.push(input);
                    }
                }
                id if is_compared(id) => {
                    let d = AnyMessage::from_cdr(channel(id).type_name, &m.data).map_err(|e| {
                        bad(path, format!("a message on {topic} does not decode: {e}"))
                    })?;
                    for (q, t, v) in quantities(id, &d) {
                        series.entry(q).or_default().push(t, v);
                    }
                }
                _ => {}
            }
        }
        inputs.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
        // In time order, as the comparison looks samples up by time.
        for s in series.values_mut() {
            if !s.time_s.is_sorted() {
                let mut pairs: Vec<(f64, f64)> = s
                    .time_s
                    .iter()
                    .copied()
                    .zip(s.value.iter().copied())
                    .collect();
                pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
                (s.time_s, s.value) = pairs.into_iter().unzip();
            }
        }
        let trough = series.get(&Quantity::TroughSpeed).ok_or_else(|| {
            bad(
                path,
                "the trace has no trough velocity channel: nothing to align the twin with",
            )
        })?;
        let median_period_s = median_step(&trough.time_s)
            .filter(|d| *d > 0.0)
            .ok_or_else(|| bad(path, "the trace has fewer than two samples"))?;
        let (scene, initial, conditioning_s, sample_period_s) = if is_run_log {
            let text = meta.get("scene_toml").ok_or_else(|| {
                bad(
                    path,
                    "run log without its resolved scene (metadata scene_toml)",
                )
            })?;
            let scene = Scene::from_toml(text)
                .map_err(|e| bad(path, format!("the run log's scene does not load: {e}")))?;
            let initial = (scene.drive.speed_m_s, scene.drive.load_pa);
            let period_s = scene.measure.sample_s;
            (
                TraceScene::Resolved(Box::new(scene)),
                Some(initial),
                Some(0.0),
                period_s,
            )
        } else {
            let scene = meta
                .get("scene")
                .filter(|s| !s.trim().is_empty())
                .map_or(TraceScene::Unnamed, |s| {
                    TraceScene::File(PathBuf::from(s.trim()))
                });
            let conditioning = meta
                .get("conditioning_s")
                .map(|t| parse_seconds(path, "conditioning_s", t))
                .transpose()?;
            (scene, None, conditioning, median_period_s)
        };
        // A run log stamps a sample at the end of its period, an import at its centre (the
        // block-mean convention of DAQ exports): bring both to centres.
        if is_run_log {
            for s in series.values_mut() {
                for t in &mut s.time_s {
                    *t -= 0.5 * sample_period_s;
                }
            }
        }
        let centres = &series[&Quantity::TroughSpeed].time_s;
        let start_s = match meta.get("start_s") {
            Some(t) => parse_seconds(path, "start_s", t)?,
            None => (centres[0] - 0.5 * sample_period_s).max(0.0),
        };
        let last = centres.last().copied().unwrap_or(start_s);
        let end_s = last + 0.5 * sample_period_s;
        Ok(Trace {
            path: path.to_path_buf(),
            is_run_log,
            inputs,
            series,
            start_s,
            end_s,
            sample_period_s,
            conditioning_s,
            scene,
            initial,
        })
    }

    /// The setting (speed m/s, load Pa) in force at `time_s`, from the inputs and the
    /// initial setting.
    pub fn setting_at(&self, time_s: f64) -> (Option<f64>, Option<f64>) {
        let mut speed = self.initial.map(|s| s.0);
        let mut load = self.initial.map(|s| s.1);
        for i in self.inputs.iter().filter(|i| i.time_s <= time_s + 1e-12) {
            match i.kind {
                SetpointKind::Speed => speed = Some(i.value),
                SetpointKind::Load => load = Some(i.value),
            }
        }
        (speed, load)
    }

    /// The hold segments: the trace span cut at every input that changes the setting. One pass over the inputs, so that a ramp's thousands of inputs cost no more than a read.
    pub fn holds(&self) -> Vec<Hold> {
        let mut current = self.setting_at(self.start_s);
        let mut cuts = vec![(self.start_s, current)];
        let mut setting = (self.initial.map(|s| s.0), self.initial.map(|s| s.1));
        for (k, i) in self.inputs.iter().enumerate() {
            match i.kind {
                SetpointKind::Speed => setting.0 = Some(i.value),
                SetpointKind::Load => setting.1 = Some(i.value),
            }
            // The inputs at one time take effect together.
            let more_now = self
                .inputs
                .get(k + 1)
                .is_some_and(|n| n.time_s <= i.time_s + 1e-12);
            if more_now || i.time_s <= self.start_s + 1e-12 || i.time_s >= self.end_s {
                continue;
            }
            if setting != current {
                let last = cuts.last().map_or(self.start_s, |c| c.0);
                if i.time_s > last + 1e-12 {
                    cuts.push((i.time_s, setting));
                } else if let Some(c) = cuts.last_mut() {
                    c.1 = setting;
                }
                current = setting;
            }
        }
        let ends: Vec<f64> = cuts
            .iter()
            .skip(1)
            .map(|c| c.0)
            .chain([self.end_s])
            .collect();
        cuts.iter()
            .zip(ends)
            .map(|((start_s, setting), end_s)| Hold {
                start_s: *start_s,
                end_s,
                setting: *setting,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channels_are_found_in_any_namespace() {
        assert_eq!(
            channel_of("/sheartwin/film/thickness"),
            Some(ChannelId::FilmThickness)
        );
        assert_eq!(
            channel_of("/rig7/lid/load_cell"),
            Some(ChannelId::LidLoadCell)
        );
        assert_eq!(channel_of("/clock"), Some(ChannelId::Clock));
        assert_eq!(channel_of("/other/thing"), None);
    }

    /// `hil --compare-log` reads its log streaming (issue 17 item 8): it holds the compared
    /// numbers, which grow with the samples, and a few chunks, not the file.
    #[test]
    fn a_long_log_is_read_holding_its_numbers_not_the_file() {
        use crate::test_support::{
            long_run_log, peak_held_bytes, LONG_LOG_SAMPLES, STREAMING_BOUND_BYTES,
        };
        let (path, file_bytes) = long_run_log();
        let (trace, held) = peak_held_bytes(|| Trace::read(path).unwrap());
        assert_eq!(
            trace.series[&Quantity::TroughSpeed].time_s.len(),
            LONG_LOG_SAMPLES
        );
        // Eight quantities, time and value in f64, twice for the vectors' growth.
        let numbers = 8 * 16 * 2 * LONG_LOG_SAMPLES as u64;
        assert!(
            held < STREAMING_BOUND_BYTES + numbers,
            "Trace::read held {held} bytes reading a {file_bytes}-byte log"
        );
    }

    #[test]
    fn every_quantity_has_a_key_that_reads_back() {
        for q in Quantity::ALL {
            assert_eq!(Quantity::from_key(q.key()), Some(q));
        }
    }
}
