//! The publish thread: turns handed-over samples into the messages of the channel table
//! (`wire`), publishes them on a publisher per `Publish` row, and logs them, the setpoints
//! and the driver's events to the run's MCAP log.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use crossbeam_channel::{select, Receiver};
use msgs::channels::{self, ChannelId, Direction};
use msgs::types::{DiagnosticArray, DiagnosticStatus, Header, KeyValue, Time};
use msgs::AnyMessage;
use ros2_client::log::LogLevel;
use ros2_client::rosout::RosoutRaw;
use ros2_client::{Node, NodeLoggingHandle, Publisher};

use super::sim::{Event, Handoff, Level, Stats};
use super::{Echo, Status};
use crate::foxglove::{self, LiveServer};
use crate::mcap_log::{self, McapLog};
use crate::wire::{self, daq_messages, WireGeometry};
use crate::{ros, BridgeError};

/// A publisher for every published channel but `/rosout`, which goes out through
/// ros2-client's own `/rosout` writer.
pub struct Publishers {
    by_channel: Vec<(ChannelId, Publisher<AnyMessage>)>,
}

impl Publishers {
    pub fn new(node: &mut Node, ns: &str) -> Result<Publishers, BridgeError> {
        let by_channel = super::channels(Direction::Publish)
            .into_iter()
            .filter(|id| *id != ChannelId::Rosout)
            .map(|id| Ok((id, ros::publisher(node, ns, id)?)))
            .collect::<Result<_, BridgeError>>()?;
        Ok(Publishers { by_channel })
    }

    /// Publishes `m` on channel `id`; false when DDS refused it.
    fn publish(&self, id: ChannelId, m: AnyMessage) -> bool {
        self.by_channel
            .iter()
            .find(|(c, _)| *c == id)
            .is_some_and(|(_, p)| ros::publish(p, id, m))
    }
}

/// The run's MCAP log, shared by the publish thread and the setpoint tasks.
pub type SharedLog = Arc<Mutex<McapLog>>;

fn locked(log: &SharedLog) -> Result<std::sync::MutexGuard<'_, McapLog>, BridgeError> {
    log.lock()
        .map_err(|_| BridgeError::LockPoisoned("MCAP log"))
}

/// A simulation event as the `/rosout` record the MCAP log keeps (rcl_interfaces/Log levels).
fn log_record(level: Level, text: &str) -> msgs::types::Log {
    msgs::types::Log {
        stamp: Time::from_ns(mcap_log::unix_now_ns()),
        level: match level {
            Level::Info => 20,
            Level::Warn => 30,
        },
        name: channels::NODE_NAME.to_string(),
        msg: text.to_string(),
        file: file!().to_string(),
        function: "sheartwin run".to_string(),
        line: line!(),
    }
}

/// The node's log: each line to `/rosout`, and echoed to the front end (`sheartwin:
/// warning: ...`), as a node's logger echoes to its console.
pub struct NodeLog {
    pub handle: NodeLoggingHandle,
    pub echo: Echo,
}

impl NodeLog {
    pub fn log(&self, level: Level, text: &str) {
        let (ros_level, word) = match level {
            Level::Info => (LogLevel::Info, "info"),
            Level::Warn => (LogLevel::Warn, "warning"),
        };
        (self.echo)(&format!("sheartwin: {word}: {text}"));
        self.handle.rosout_raw(
            ros2_client::builtin_interfaces::Time::now(),
            ros_level,
            channels::NODE_NAME,
            text,
            file!(),
            "sheartwin run",
            line!(),
        );
    }
}

/// What the publish thread reports when the run is over.
#[derive(Debug, Clone, PartialEq)]
pub struct RunEnd {
    pub time_s: f64,
    pub wall_s: f64,
    pub particle_steps_per_s: Option<f64>,
    pub published_samples: u64,
    pub publish_failures: u64,
    /// The signal that ended the run, if one did.
    pub stopped_by: Option<crate::stop::Signal>,
}

pub struct PublishLoop {
    pub publishers: Publishers,
    pub log: NodeLog,
    /// Told the simulation's statistics once a second (wall).
    pub status: Status,
    pub geometry: WireGeometry,
    pub hardware_id: String,
    pub pace: &'static str,
    /// The tier and what it states ([`crate::tiers::TierChoice::metadata`]), for
    /// `/diagnostics`.
    pub tier: Vec<(String, String)>,
    /// Benchmark hook: one line `stamp_ns handed_monotonic_ns` per published sample.
    pub handoff_log: Option<PathBuf>,
    pub mcap: Option<SharedLog>,
    /// `--foxglove`: the same messages to the Foxglove app.
    pub foxglove: Option<LiveServer>,
}

impl PublishLoop {
    /// Publishes until the simulation reports the end of the run. Takes `&self`, so the
    /// caller keeps the publishers (and their reliable writers' resend queues) alive while
    /// the last samples are flushed.
    pub fn run(
        &self,
        samples: Receiver<Handoff>,
        events: Receiver<Event>,
    ) -> Result<RunEnd, BridgeError> {
        let handoff_path = self.handoff_log.as_deref().unwrap_or(Path::new(""));
        let mut handoff_log = match &self.handoff_log {
            Some(p) => Some(BufWriter::new(
                File::create(p).map_err(|e| BridgeError::io(p, e))?,
            )),
            None => None,
        };
        let mut published = 0u64;
        let mut failures = 0u64;
        let mut last_refused = 0u64;
        let mut publish = |h: Handoff,
                           failures: &mut u64,
                           handoffs: &mut Option<BufWriter<File>>|
         -> Result<(), BridgeError> {
            let m = daq_messages(&h.sample, &self.geometry);
            if let Some(l) = &self.mcap {
                locked(l)?.write_daq(&m, mcap_log::unix_now_ns())?;
            }
            if let Some(f) = &self.foxglove {
                f.write_daq(&m)?;
            }
            let stamp_ns = m.stamp.as_ns();
            for (id, message) in m.messages {
                if !self.publishers.publish(id, message) {
                    *failures += 1;
                }
            }
            published += 1;
            if let Some(w) = handoffs.as_mut() {
                writeln!(w, "{stamp_ns} {}", h.handed_monotonic_ns)
                    .map_err(|e| BridgeError::io(handoff_path, e))?;
            }
            Ok(())
        };
        loop {
            let event = select! {
                recv(samples) -> h => match h {
                    Ok(h) => {
                        publish(h, &mut failures, &mut handoff_log)?;
                        continue;
                    }
                    // The simulation is gone; its last event says why.
                    Err(_) => events.recv().ok(),
                },
                recv(events) -> e => e.ok(),
            };
            match event {
                Some(Event::Log(level, text)) => {
                    // One record for every sink: its stamp is the wall clock now.
                    let record = log_record(level, &text);
                    if let Some(l) = &self.mcap {
                        locked(l)?.write_now(
                            ChannelId::Rosout,
                            mcap_log::unix_now_ns(),
                            &record,
                        )?;
                    }
                    if let Some(f) = &self.foxglove {
                        f.write_now(ChannelId::Rosout, &record)?;
                    }
                    self.log.log(level, &text);
                }
                Some(Event::SetpointLogged { kind, wire, time_s }) => {
                    if let (Some(l), false) = (&self.mcap, wire.is_empty()) {
                        locked(l)?.write_raw(
                            wire::setpoint_channel(kind),
                            mcap_log::sim_log_time_ns(time_s),
                            mcap_log::unix_now_ns(),
                            &wire,
                        )?;
                    }
                    if let (Some(f), false) = (&self.foxglove, wire.is_empty()) {
                        f.write_raw(
                            foxglove::table_index(wire::setpoint_channel(kind)),
                            mcap_log::sim_log_time_ns(time_s),
                            &wire,
                        );
                    }
                }
                Some(Event::Stats(stats)) => {
                    (self.status)(&stats);
                    let d = diagnostics(
                        &stats,
                        &self.hardware_id,
                        self.pace,
                        &self.tier,
                        failures,
                        stats.refused > last_refused,
                    );
                    last_refused = stats.refused;
                    if let Some(l) = &self.mcap {
                        let mut l = locked(l)?;
                        l.write_now(ChannelId::Diagnostics, mcap_log::unix_now_ns(), &d)?;
                        // Closes a chunk a second old while no sample comes (paused).
                        l.tick()?;
                    }
                    if let Some(f) = &self.foxglove {
                        f.write_now(ChannelId::Diagnostics, &d)?;
                    }
                    if !self.publishers.publish(ChannelId::Diagnostics, d.into()) {
                        failures += 1;
                    }
                }
                Some(Event::Finished {
                    time_s,
                    wall_s,
                    particle_steps_per_s,
                    convergence,
                }) => {
                    for h in samples.try_iter() {
                        publish(h, &mut failures, &mut handoff_log)?;
                    }
                    if let Some(l) = &self.mcap {
                        let mut l = locked(l)?;
                        if let Some(c) = &convergence {
                            let record = c.key_values().into_iter().collect();
                            l.write_metadata(mcap_log::SOLVER_METADATA, record)?;
                        }
                        l.finish()?;
                    }
                    if let Some(mut w) = handoff_log.take() {
                        w.flush().map_err(|e| BridgeError::io(handoff_path, e))?;
                    }
                    return Ok(RunEnd {
                        time_s,
                        wall_s,
                        particle_steps_per_s,
                        published_samples: published,
                        publish_failures: failures,
                        stopped_by: None,
                    });
                }
                None => return Err(BridgeError::ThreadEnded("simulation")),
            }
        }
    }
}

fn diagnostics(
    s: &Stats,
    hardware_id: &str,
    pace: &str,
    tier: &[(String, String)],
    publish_failures: u64,
    newly_refused: bool,
) -> DiagnosticArray {
    let kv = |key: &str, value: String| KeyValue {
        key: key.to_string(),
        value,
    };
    let tier_values = tier.iter().map(|(k, v)| kv(k, v.clone()));
    let solver_values = s
        .convergence
        .iter()
        .flat_map(|c| c.key_values())
        .map(|(k, v)| kv(&k, v));
    let warn = !s.warnings.is_empty() || newly_refused || s.behind.is_some();
    let message = if !s.warnings.is_empty() {
        format!("stability warning: {}", s.warnings.join("; "))
    } else if let Some(behind) = &s.behind {
        behind.clone()
    } else if newly_refused {
        format!(
            "refused setpoint: {}",
            s.last_refusal.as_deref().unwrap_or("")
        )
    } else if s.paused {
        "paused".to_string()
    } else {
        format!("running at {:.3} x real time", s.real_time_factor)
    };
    DiagnosticArray {
        header: Header::new(Time::from_s(s.time_s), ""),
        status: vec![DiagnosticStatus {
            level: if warn {
                DiagnosticStatus::LEVEL_WARN
            } else {
                DiagnosticStatus::LEVEL_OK
            },
            name: "sheartwin: simulation".into(),
            message,
            hardware_id: hardware_id.to_string(),
            values: vec![
                kv("sim_time_s", format!("{:.6}", s.time_s)),
                kv("real_time_factor", format!("{:.6}", s.real_time_factor)),
                kv(
                    "particle_steps_per_s",
                    s.particle_steps_per_s
                        .map_or("n/a".to_string(), |r| format!("{r:.0}")),
                ),
                kv("pace", pace.to_string()),
                kv("paused", s.paused.to_string()),
                kv("received_setpoints", s.received.to_string()),
                kv("late_setpoints", s.late.to_string()),
                kv("refused_setpoints", s.refused.to_string()),
                kv("last_refusal", s.last_refusal.clone().unwrap_or_default()),
                kv("dropped_samples", s.dropped_samples.to_string()),
                kv("publish_failures", publish_failures.to_string()),
                kv("stability_warnings", s.warnings.join("; ")),
                kv("behind_real_time", s.behind.clone().unwrap_or_default()),
            ]
            .into_iter()
            .chain(tier_values)
            .chain(solver_values)
            .collect(),
        }],
    }
}
