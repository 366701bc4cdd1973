//! The ROS 2 side: publishers, setpoint subscriptions and services on ros2-client, created
//! from the channel table; a publish thread that turns handed-over samples into messages.

use std::fmt::Debug;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::net::{IpAddr, Ipv4Addr};
use std::path::{Path, PathBuf};
use std::pin::pin;
use std::sync::{Arc, Mutex};

use crossbeam_channel::{select, Receiver, Sender};
use futures::StreamExt;
use msgs::channels::{self, ChannelId, Durability, Qos, Reliability};
use msgs::types::{
    DiagnosticArray, DiagnosticStatus, FluidPressure, Header, KeyValue, Time, TriggerRequest,
    TriggerResponse, TwistStamped,
};
use msgs::RosMessage;
use ros2_client::log::LogLevel;
use ros2_client::qos::{History, QosProfile, WhenFull};
use ros2_client::rosout::RosoutRaw;
use ros2_client::{
    Context, MessageTypeName, Name, Node, NodeLoggingHandle, Publisher, Server, ServiceMapping,
    ServiceTypeName, Subscription,
};
use rustdds::DomainParticipantBuilder;
use tokio::sync::oneshot;
use twin::{Setpoint, SetpointKind};

use super::sim::{Command, Event, Handoff, Level, Reply, Stats};
use super::wire::{daq_messages, WireGeometry};
use crate::mcap_log::McapLog;
use crate::BridgeError;

pub(crate) fn ros_err(what: &str, e: impl Debug) -> BridgeError {
    BridgeError::Ros(format!("{what}: {e:?}"))
}

/// Where DDS may talk, from `ROS_AUTOMATIC_DISCOVERY_RANGE`. Unset means loopback only, so
/// that a node started by hand on a shared machine keeps its traffic on the host.
pub fn discovery_networks(range: Option<&str>) -> Result<Option<Vec<IpAddr>>, BridgeError> {
    match range.unwrap_or("") {
        "" | "LOCALHOST" => Ok(Some(vec![IpAddr::V4(Ipv4Addr::LOCALHOST)])),
        "SUBNET" | "SYSTEM_DEFAULT" => Ok(None),
        other => Err(BridgeError::Usage(format!(
            "ROS_AUTOMATIC_DISCOVERY_RANGE={other}: this node supports LOCALHOST (its default), SUBNET and SYSTEM_DEFAULT"
        ))),
    }
}

/// `ROS_DOMAIN_ID` (ros2-client's `Context::new` does not read it); unset means 0.
pub fn domain_id(value: Option<&str>) -> Result<u16, BridgeError> {
    match value.map(str::trim).unwrap_or("") {
        "" => Ok(0),
        v => v.parse::<u16>().ok().filter(|d| *d <= 232).ok_or_else(|| {
            BridgeError::Usage(format!("ROS_DOMAIN_ID={v}: must be an integer in [0, 232]"))
        }),
    }
}

/// The DDS domain and discovery networks from the environment, as `run`, `replay` and `hil`
/// all read them.
pub fn environment() -> Result<(u16, Option<Vec<IpAddr>>), BridgeError> {
    let var = |name| std::env::var(name).ok();
    Ok((
        domain_id(var("ROS_DOMAIN_ID").as_deref())?,
        discovery_networks(var("ROS_AUTOMATIC_DISCOVERY_RANGE").as_deref())?,
    ))
}

/// The tokio runtime of a ROS 2 command: two workers are plenty for the DDS side.
pub fn runtime() -> Result<tokio::runtime::Runtime, BridgeError> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| BridgeError::Ros(format!("tokio runtime: {e}")))
}

pub fn context(domain: u16, networks: Option<Vec<IpAddr>>) -> Result<Context, BridgeError> {
    let mut builder = DomainParticipantBuilder::new(domain);
    if let Some(n) = networks {
        builder = builder.with_only_networks(n);
    }
    let participant = builder.build().map_err(|e| ros_err("DDS participant", e))?;
    Context::from_domain_participant(participant).map_err(|e| ros_err("ROS 2 context", e))
}

pub(crate) fn qos_profile(q: &Qos) -> QosProfile {
    let base = QosProfile::publisher_default().history(History::KeepLast { depth: q.depth });
    let base = match q.reliability {
        // Fail instead of waiting: a slow subscriber must never stall the publish path.
        Reliability::Reliable => base.reliability_reliable(WhenFull::Fail),
        Reliability::BestEffort => base.reliability_best_effort(),
    };
    base.durability(match q.durability {
        Durability::Volatile => ros2_client::qos::Durability::Volatile,
        Durability::TransientLocal => ros2_client::qos::Durability::TransientLocal,
    })
}

pub(crate) fn type_name(full: &str) -> Result<MessageTypeName, BridgeError> {
    match full.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, "msg", ty] => Ok(MessageTypeName::new(pkg, ty)),
        _ => Err(BridgeError::Ros(format!("bad message type name {full}"))),
    }
}

fn topic<M: RosMessage>(
    node: &Node,
    namespace: &str,
    id: ChannelId,
) -> Result<(rustdds::Topic, QosProfile), BridgeError> {
    let c = channels::channel(id);
    if c.type_name != M::TYPE_NAME {
        return Err(BridgeError::Ros(format!(
            "{}: table says {}, code uses {}",
            c.topic,
            c.type_name,
            M::TYPE_NAME
        )));
    }
    let name = Name::parse(&c.resolve(namespace)).map_err(|e| ros_err(c.topic, e))?;
    let qos = qos_profile(&c.qos);
    let t = node
        .create_topic(&name, type_name(c.type_name)?, &qos)
        .map_err(|e| ros_err(c.topic, e))?;
    Ok((t, qos))
}

pub(crate) fn publisher<M: RosMessage>(
    node: &mut Node,
    namespace: &str,
    id: ChannelId,
) -> Result<Publisher<M>, BridgeError> {
    let (t, qos) = topic::<M>(node, namespace, id)?;
    node.create_publisher(&t, Some(qos))
        .map_err(|e| ros_err("publisher", e))
}

pub(crate) fn subscription<M: RosMessage>(
    node: &mut Node,
    namespace: &str,
    id: ChannelId,
) -> Result<Subscription<M>, BridgeError> {
    let (t, qos) = topic::<M>(node, namespace, id)?;
    node.create_subscription(&t, Some(qos))
        .map_err(|e| ros_err("subscription", e))
}

/// The publishers of every DAQ-rate channel and of diagnostics.
pub struct Publishers {
    trough_velocity: Publisher<msgs::types::TwistStamped>,
    film_thickness: Publisher<msgs::types::Range>,
    lid_load_cell: Publisher<msgs::types::WrenchStamped>,
    bottom_normal_stress: Publisher<FluidPressure>,
    bottom_shear_stress: Publisher<FluidPressure>,
    lid_normal_stress: Publisher<FluidPressure>,
    lid_shear_stress: Publisher<FluidPressure>,
    section_lid_force: Publisher<msgs::types::WrenchStamped>,
    section_bottom_force: Publisher<msgs::types::WrenchStamped>,
    solid_fraction: Publisher<msgs::types::RelativeHumidity>,
    granular_temperature: Publisher<msgs::types::Temperature>,
    clock: Publisher<msgs::types::Clock>,
    diagnostics: Publisher<DiagnosticArray>,
}

impl Publishers {
    pub fn new(node: &mut Node, ns: &str) -> Result<Publishers, BridgeError> {
        use ChannelId as C;
        Ok(Publishers {
            trough_velocity: publisher(node, ns, C::TroughVelocity)?,
            film_thickness: publisher(node, ns, C::FilmThickness)?,
            lid_load_cell: publisher(node, ns, C::LidLoadCell)?,
            bottom_normal_stress: publisher(node, ns, C::BottomNormalStress)?,
            bottom_shear_stress: publisher(node, ns, C::BottomShearStress)?,
            lid_normal_stress: publisher(node, ns, C::LidNormalStress)?,
            lid_shear_stress: publisher(node, ns, C::LidShearStress)?,
            section_lid_force: publisher(node, ns, C::SectionLidForce)?,
            section_bottom_force: publisher(node, ns, C::SectionBottomForce)?,
            solid_fraction: publisher(node, ns, C::SolidFraction)?,
            granular_temperature: publisher(node, ns, C::GranularTemperature)?,
            clock: publisher(node, ns, C::Clock)?,
            diagnostics: publisher(node, ns, C::Diagnostics)?,
        })
    }
}

/// The node's inputs: setpoint subscriptions and the three services.
pub struct Inputs {
    speed: Subscription<TwistStamped>,
    load: Subscription<FluidPressure>,
    pause: Server<TriggerRequest, TriggerResponse>,
    resume: Server<TriggerRequest, TriggerResponse>,
    reset: Server<TriggerRequest, TriggerResponse>,
}

impl Inputs {
    pub fn new(node: &mut Node, ns: &str) -> Result<Inputs, BridgeError> {
        let server = |node: &mut Node, name: &str| {
            let service = channels::SERVICES
                .iter()
                .find(|s| s.name == name)
                .expect("the service table names pause, resume and reset");
            let full = format!("{}/{}", ns.trim_end_matches('/'), service.name);
            let name = Name::parse(&full).map_err(|e| ros_err(&full, e))?;
            // The ROS 2 default for services: reliable, volatile, keep last 10.
            let qos = QosProfile::publisher_default()
                .reliability_reliable(WhenFull::Fail)
                .history(History::KeepLast { depth: 10 });
            node.create_server(
                ServiceMapping::Enhanced,
                &name,
                &ServiceTypeName::new("std_srvs", "Trigger"),
                qos.clone(),
                qos,
            )
            .map_err(|e| ros_err(&full, e))
        };
        Ok(Inputs {
            speed: subscription(node, ns, ChannelId::SpeedSetpoint)?,
            load: subscription(node, ns, ChannelId::LoadSetpoint)?,
            pause: server(node, "pause")?,
            resume: server(node, "resume")?,
            reset: server(node, "reset")?,
        })
    }

    /// Forwards setpoints and service calls to the simulation until the node stops (the
    /// simulation hands every setpoint back to the log, at the sim time it takes effect).
    pub async fn serve(&self, commands: &Sender<Command>, log: &NodeLoggingHandle) {
        let speed = forward(&self.speed, commands, log, |m: &TwistStamped| Setpoint {
            kind: SetpointKind::Speed,
            value: m.twist.linear.x,
            stamp_ns: m.header.stamp.as_ns(),
        });
        let load = forward(&self.load, commands, log, |m: &FluidPressure| Setpoint {
            kind: SetpointKind::Load,
            value: m.fluid_pressure,
            stamp_ns: m.header.stamp.as_ns(),
        });
        let pause = answer(&self.pause, commands, log, Command::Pause);
        let resume = answer(&self.resume, commands, log, Command::Resume);
        let reset = answer(&self.reset, commands, log, Command::Reset);
        futures::join!(speed, load, pause, resume, reset);
    }
}

/// The run's MCAP log, shared by the publish thread and the setpoint tasks.
pub type SharedLog = Arc<Mutex<McapLog>>;

/// Appends to the log, if any; a write error stops the run (the log keeps the error, and the
/// publish thread reports it when it finishes the file).
fn log_to<M: RosMessage + serde::Serialize>(
    mcap: &Option<SharedLog>,
    id: ChannelId,
    m: &M,
) -> Result<(), BridgeError> {
    match mcap {
        Some(l) => l
            .lock()
            .map_err(|_| BridgeError::Ros("MCAP log lock poisoned".into()))?
            .write_now(id, crate::mcap_log::unix_now_ns(), m),
        None => Ok(()),
    }
}

async fn forward<M: RosMessage + serde::Serialize>(
    sub: &Subscription<M>,
    commands: &Sender<Command>,
    log: &NodeLoggingHandle,
    to_setpoint: impl Fn(&M) -> Setpoint,
) {
    let mut stream = pin!(sub.async_stream());
    while let Some(r) = stream.next().await {
        match r {
            Ok((m, _)) => {
                // The bytes the log keeps: what DDS carried, bar padding.
                let wire = match msgs::cdr::to_cdr(&m) {
                    Ok(w) => w,
                    Err(e) => {
                        rosout(log, Level::Warn, &format!("setpoint not logged: {e}"));
                        Vec::new()
                    }
                };
                if commands
                    .send(Command::Setpoint(to_setpoint(&m), wire))
                    .is_err()
                {
                    return;
                }
            }
            Err(e) => rosout(log, Level::Warn, &format!("setpoint not read: {e:?}")),
        }
    }
}

async fn answer(
    server: &Server<TriggerRequest, TriggerResponse>,
    commands: &Sender<Command>,
    log: &NodeLoggingHandle,
    make: fn(oneshot::Sender<Reply>) -> Command,
) {
    let mut stream = pin!(server.receive_request_stream());
    while let Some(r) = stream.next().await {
        match r {
            Ok((id, _)) => {
                let (tx, rx) = oneshot::channel();
                let reply = if commands.send(make(tx)).is_ok() {
                    rx.await.ok()
                } else {
                    None
                };
                let reply = reply.unwrap_or(Reply {
                    success: false,
                    message: "the simulation has stopped".into(),
                });
                let response = TriggerResponse {
                    success: reply.success,
                    message: reply.message,
                };
                if let Err(e) = server.async_send_response(id, response).await {
                    rosout(
                        log,
                        Level::Warn,
                        &format!("service response not sent: {e:?}"),
                    );
                }
            }
            Err(e) => rosout(
                log,
                Level::Warn,
                &format!("service request not read: {e:?}"),
            ),
        }
    }
}

/// A simulation event as the `/rosout` record the MCAP log keeps (rcl_interfaces/Log levels).
fn log_record(level: Level, text: &str) -> msgs::types::Log {
    msgs::types::Log {
        stamp: Time::from_ns(crate::mcap_log::unix_now_ns()),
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

/// Logs to `/rosout` and to stderr.
pub fn rosout(log: &NodeLoggingHandle, level: Level, text: &str) {
    let (ros_level, word) = match level {
        Level::Info => (LogLevel::Info, "info"),
        Level::Warn => (LogLevel::Warn, "warning"),
    };
    eprintln!("sheartwin: {word}: {text}");
    log.rosout_raw(
        ros2_client::builtin_interfaces::Time::now(),
        ros_level,
        channels::NODE_NAME,
        text,
        file!(),
        "sheartwin run",
        line!(),
    );
}

/// What the publish thread reports when the run is over.
#[derive(Debug, Clone, PartialEq)]
pub struct RunEnd {
    pub time_s: f64,
    pub wall_s: f64,
    pub particle_steps_per_s: Option<f64>,
    pub published_samples: u64,
    pub publish_failures: u64,
}

pub struct PublishLoop {
    pub publishers: Publishers,
    pub log: NodeLoggingHandle,
    pub geometry: WireGeometry,
    pub hardware_id: String,
    pub pace: &'static str,
    /// Benchmark hook: one line `stamp_ns handed_monotonic_ns` per published sample.
    pub handoff_log: Option<PathBuf>,
    pub mcap: Option<SharedLog>,
}

fn send<M: RosMessage>(p: &Publisher<M>, m: M, failures: &mut u64) {
    if p.publish(m).is_err() {
        *failures += 1;
    }
}

impl PublishLoop {
    /// Publishes until the simulation reports the end of the run.
    pub fn run(
        self,
        samples: Receiver<Handoff>,
        events: Receiver<Event>,
    ) -> Result<RunEnd, BridgeError> {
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
                           log: &mut Option<BufWriter<File>>|
         -> Result<(), BridgeError> {
            let m = daq_messages(&h.sample, &self.geometry);
            if let Some(l) = &self.mcap {
                l.lock()
                    .map_err(|_| BridgeError::Ros("MCAP log lock poisoned".into()))?
                    .write_daq(&m, crate::mcap_log::unix_now_ns())?;
            }
            let p = &self.publishers;
            send(&p.trough_velocity, m.trough_velocity, failures);
            send(&p.film_thickness, m.film_thickness, failures);
            send(&p.lid_load_cell, m.lid_load_cell, failures);
            send(&p.bottom_normal_stress, m.bottom_normal_stress, failures);
            send(&p.bottom_shear_stress, m.bottom_shear_stress, failures);
            send(&p.lid_normal_stress, m.lid_normal_stress, failures);
            send(&p.lid_shear_stress, m.lid_shear_stress, failures);
            send(&p.section_lid_force, m.section_lid_force, failures);
            send(&p.section_bottom_force, m.section_bottom_force, failures);
            send(&p.solid_fraction, m.solid_fraction, failures);
            send(&p.granular_temperature, m.granular_temperature, failures);
            send(&p.clock, m.clock, failures);
            published += 1;
            if let Some(w) = log.as_mut() {
                writeln!(w, "{} {}", m.clock.clock.as_ns(), h.handed_monotonic_ns).map_err(
                    |e| BridgeError::io(self.handoff_log.as_deref().unwrap_or(Path::new("")), e),
                )?;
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
                    log_to(&self.mcap, ChannelId::Rosout, &log_record(level, &text))?;
                    rosout(&self.log, level, &text);
                }
                Some(Event::SetpointLogged { kind, wire, time_s }) => {
                    if let (Some(l), false) = (&self.mcap, wire.is_empty()) {
                        let id = match kind {
                            SetpointKind::Speed => ChannelId::SpeedSetpoint,
                            SetpointKind::Load => ChannelId::LoadSetpoint,
                        };
                        l.lock()
                            .map_err(|_| BridgeError::Ros("MCAP log lock poisoned".into()))?
                            .write_raw(
                                id,
                                crate::mcap_log::sim_log_time_ns(time_s),
                                crate::mcap_log::unix_now_ns(),
                                &wire,
                            )?;
                    }
                }
                Some(Event::Stats(stats)) => {
                    let d = diagnostics(
                        &stats,
                        &self.hardware_id,
                        self.pace,
                        failures,
                        stats.refused > last_refused,
                    );
                    last_refused = stats.refused;
                    log_to(&self.mcap, ChannelId::Diagnostics, &d)?;
                    if let Some(l) = &self.mcap {
                        // Closes a chunk a second old while no sample comes (paused).
                        l.lock()
                            .map_err(|_| BridgeError::Ros("MCAP log lock poisoned".into()))?
                            .tick()?;
                    }
                    send(&self.publishers.diagnostics, d, &mut failures);
                }
                Some(Event::Finished {
                    time_s,
                    wall_s,
                    particle_steps_per_s,
                }) => {
                    for h in samples.try_iter() {
                        publish(h, &mut failures, &mut handoff_log)?;
                    }
                    if let Some(l) = &self.mcap {
                        l.lock()
                            .map_err(|_| BridgeError::Ros("MCAP log lock poisoned".into()))?
                            .finish()?;
                    }
                    if let Some(mut w) = handoff_log.take() {
                        w.flush().map_err(|e| {
                            BridgeError::io(self.handoff_log.as_deref().unwrap_or(Path::new("")), e)
                        })?;
                    }
                    return Ok(RunEnd {
                        time_s,
                        wall_s,
                        particle_steps_per_s,
                        published_samples: published,
                        publish_failures: failures,
                    });
                }
                None => {
                    return Err(BridgeError::Ros(
                        "the simulation thread ended without a word".into(),
                    ))
                }
            }
        }
    }
}

fn diagnostics(
    s: &Stats,
    hardware_id: &str,
    pace: &str,
    publish_failures: u64,
    newly_refused: bool,
) -> DiagnosticArray {
    let kv = |key: &str, value: String| KeyValue {
        key: key.to_string(),
        value,
    };
    let warn = !s.warnings.is_empty() || newly_refused;
    let message = if !s.warnings.is_empty() {
        format!("stability warning: {}", s.warnings.join("; "))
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
                kv("refused_setpoints", s.refused.to_string()),
                kv("last_refusal", s.last_refusal.clone().unwrap_or_default()),
                kv("dropped_samples", s.dropped_samples.to_string()),
                kv("publish_failures", publish_failures.to_string()),
                kv("stability_warnings", s.warnings.join("; ")),
            ],
        }],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_scope_is_loopback() {
        assert_eq!(
            discovery_networks(None).unwrap(),
            Some(vec![IpAddr::V4(Ipv4Addr::LOCALHOST)])
        );
        assert_eq!(
            discovery_networks(Some("LOCALHOST")).unwrap(),
            Some(vec![IpAddr::V4(Ipv4Addr::LOCALHOST)])
        );
        assert_eq!(discovery_networks(Some("SUBNET")).unwrap(), None);
        assert!(discovery_networks(Some("OFF")).is_err());
    }

    #[test]
    fn domain_id_is_read() {
        assert_eq!(domain_id(None).unwrap(), 0);
        assert_eq!(domain_id(Some("42")).unwrap(), 42);
        assert!(domain_id(Some("233")).is_err());
        assert!(domain_id(Some("x")).is_err());
    }
}
