//! The rig controller: starts the twin as a ROS 2 node in its own process (`sheartwin run`,
//! paused), sends it every setpoint of the trace stamped with the sim time at which it takes
//! effect, waits until the node has them all (its diagnostics count them), resumes it and
//! records its channels over ROS 2 until the run ends. Nothing here knows the physics.

use std::collections::BTreeMap;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures::StreamExt;
use msgs::channels::{ChannelId, CHANNELS};
use msgs::types::{DiagnosticArray, Time, TriggerRequest, TriggerResponse};
use msgs::AnyMessage;
use ros2_client::{Name, NodeName, NodeOptions, ServiceMapping, ServiceTypeName};
use twin::{Setpoint, SetpointKind};

use super::trace::{is_compared, quantities, Quantity, Series};
use crate::progress::SimProgress;
use crate::ros::{
    context, environment, publish, publisher, ros_err, runtime, service_qos, subscription,
    AnySubscription,
};
use crate::stop::Stop;
use crate::{wire, BridgeError};

/// What the controller does.
#[derive(Debug, Clone)]
pub struct RigPlan {
    /// The twin's scene, fully resolved, as a TOML file.
    pub scene_file: PathBuf,
    pub namespace: String,
    /// Sim time to run, s.
    pub duration_s: f64,
    /// Setpoints: kind, value, the twin's sim time at which each takes effect.
    pub setpoints: Vec<(SetpointKind, f64, f64)>,
    /// The node's own MCAP log of the run (else its default under runs/).
    pub mcap: Option<PathBuf>,
    /// A checkpoint to start from.
    pub load_state: Option<PathBuf>,
    /// The node's tier, and the surrogate's calibration file when one is given.
    pub tier: String,
    pub calibration: Option<PathBuf>,
}

/// What the controller recorded.
#[derive(Debug, Clone)]
pub struct RigRecord {
    /// Every compared quantity as received, at the twin's header stamps.
    pub series: BTreeMap<Quantity, Series>,
    /// Wall time from resume to the end of the run.
    pub wall_s: f64,
}

/// How long the node may take to appear and match (a cold start of DDS discovery).
const DISCOVERY_LIMIT: Duration = Duration::from_secs(60);
/// Extra time after discovery for the node to match our readers.
const MATCH_SETTLE: Duration = Duration::from_millis(500);
/// How long to keep listening after the node exits (reliable resends in flight).
const FLUSH: Duration = Duration::from_millis(500);

/// How long a node asked to stop may take to finish its log before it is killed.
const STOP_LIMIT: Duration = Duration::from_secs(10);

/// Stops the node if the controller ends first, whatever the reason (an error, a signal):
/// SIGINT, so that it finishes its MCAP log; SIGKILL only if it does not end in
/// [`STOP_LIMIT`].
struct NodeProcess(Child);

impl Drop for NodeProcess {
    fn drop(&mut self) {
        let c = &mut self.0;
        if !matches!(c.try_wait(), Ok(None)) {
            return;
        }
        let _ = rustix::process::kill_process(
            rustix::process::Pid::from_child(c),
            rustix::process::Signal::INT,
        );
        let asked = Instant::now();
        while asked.elapsed() < STOP_LIMIT {
            if !matches!(c.try_wait(), Ok(None)) {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = c.kill();
        let _ = c.wait();
    }
}

async fn within<T>(
    what: &str,
    limit: Duration,
    f: impl std::future::Future<Output = T>,
) -> Result<T, BridgeError> {
    tokio::time::timeout(limit, f)
        .await
        .map_err(|_| BridgeError::NoAnswer {
            what: what.to_string(),
            limit_s: limit.as_secs(),
        })
}

/// Resolves when the node has exited (it should only once the run is over).
async fn exited(child: &mut NodeProcess) -> std::io::Result<std::process::ExitStatus> {
    loop {
        if let Some(status) = child.0.try_wait().transpose() {
            return status;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The controller stopped by a signal while waiting for `what`: the node is stopped as it
/// is dropped, and finishes its log.
fn interrupted(signal: crate::stop::Signal, what: &str) -> BridgeError {
    BridgeError::Interrupted {
        signal,
        what: format!(
            "while waiting for {what}; the twin node was stopped (it finishes its log); no verdict"
        ),
    }
}

/// `f` within `limit`, unless the node exits or a signal comes first.
async fn while_alive<T>(
    child: &mut NodeProcess,
    stop: Stop,
    what: &str,
    limit: Duration,
    f: impl std::future::Future<Output = T>,
) -> Result<T, BridgeError> {
    tokio::select! {
        r = within(what, limit, f) => r,
        status = exited(child) => Err(BridgeError::Node(match status {
            Ok(status) => format!("exited ({status}) before {what} (its own messages are above)"),
            Err(e) => format!("lost before {what}: {e}"),
        })),
        signal = stop.wait() => Err(interrupted(signal, what)),
    }
}

fn received_setpoints(d: &DiagnosticArray) -> Option<u64> {
    d.status
        .iter()
        .flat_map(|s| &s.values)
        .find(|kv| kv.key == "received_setpoints")
        .and_then(|kv| kv.value.parse().ok())
}

type Sink = Arc<Mutex<BTreeMap<Quantity, Series>>>;

async fn record(sub: &dyn AnySubscription, id: ChannelId, sink: &Sink) {
    let mut stream = sub.messages();
    while let Some(r) = stream.next().await {
        if let Ok(m) = r {
            if let Ok(mut s) = sink.lock() {
                for (q, t, v) in quantities(id, &m) {
                    s.entry(q).or_default().push(t, v);
                }
            }
        }
    }
}

/// How often the controller tells how far the twin has run.
const PROGRESS_PERIOD: Duration = Duration::from_millis(200);

/// Runs the twin under the plan and returns what it published, telling `progress` how far
/// the twin's samples have come; a signal (`stop`) stops the node and ends the run with
/// [`BridgeError::Interrupted`].
pub fn drive(
    plan: &RigPlan,
    stop: Stop,
    progress: &mut dyn FnMut(SimProgress),
) -> Result<RigRecord, BridgeError> {
    let (domain, networks) = environment()?;
    let runtime = runtime()?;
    let record = runtime.block_on(async {
        let ctx = context(domain, networks)?;
        let name = NodeName::new("/", "sheartwin_hil").map_err(|e| ros_err("node name", e))?;
        let mut node = ctx
            .new_node(name, NodeOptions::new())
            .map_err(|e| ros_err("node", e))?;
        let ns = plan.namespace.as_str();
        let setpoints_out = SetpointKind::ALL
            .into_iter()
            .map(|kind| {
                let id = wire::setpoint_channel(kind);
                Ok((id, publisher(&mut node, ns, id)?))
            })
            .collect::<Result<Vec<_>, BridgeError>>()?;
        // Every compared channel of the table, recorded as it comes.
        let compared = CHANNELS
            .iter()
            .filter(|c| is_compared(c.id))
            .map(|c| Ok((c.id, subscription(&mut node, ns, c.id)?)))
            .collect::<Result<Vec<_>, BridgeError>>()?;
        let diagnostics = subscription(&mut node, ns, ChannelId::Diagnostics)?;
        let resume_name = format!("{}/resume", ns.trim_end_matches('/'));
        let resume = node
            .create_client::<TriggerRequest, TriggerResponse>(
                ServiceMapping::Enhanced,
                &Name::parse(&resume_name).map_err(|e| ros_err(&resume_name, e))?,
                &ServiceTypeName::new("std_srvs", "Trigger"),
                service_qos(),
                service_qos(),
            )
            .map_err(|e| ros_err(&resume_name, e))?;
        let spinner = node.spinner().map_err(|e| ros_err("spinner", e))?;
        tokio::spawn(spinner.spin());

        let exe = std::env::current_exe()
            .map_err(|e| BridgeError::Node(format!("the own executable to start: {e}")))?;
        let mut command = Command::new(exe);
        // Paced to wall time, as the rig runs: a tier faster than real time would otherwise
        // outrun this controller's subscriptions (samples lost), and a slower one is not
        // held back by pacing at all.
        command
            .arg("run")
            .arg("--scene")
            .arg(&plan.scene_file)
            .args(["--paused", "--pace", "realtime", "--namespace", ns])
            .arg("--duration")
            .arg(format!("{:?}", plan.duration_s))
            .stdin(Stdio::null());
        if let Some(p) = &plan.mcap {
            command.arg("--mcap").arg(p);
        }
        if let Some(p) = &plan.load_state {
            command.arg("--load-state").arg(p);
        }
        command.args(["--tier", &plan.tier]);
        if let Some(p) = &plan.calibration {
            command.arg("--calibration").arg(p);
        }
        // In its own process group, so that a terminal's Ctrl-C reaches the controller only,
        // which stops the node once (NodeProcess).
        command.process_group(0);
        // The node ends with the controller, however the controller ends (SIGKILL too):
        // SIGINT, so that it still finishes its MCAP log.
        // SAFETY: the closure runs in the child between fork and exec and only makes one
        // async-signal-safe system call (prctl).
        unsafe {
            command.pre_exec(|| {
                rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::INT))
                    .map_err(std::io::Error::from)
            });
        }
        let mut child = NodeProcess(
            command
                .spawn()
                .map_err(|e| BridgeError::Node(format!("not started: {e}")))?,
        );

        let matched = async {
            futures::join!(
                futures::future::join_all(
                    setpoints_out
                        .iter()
                        .map(|(_, p)| p.wait_for_subscription(&node))
                ),
                futures::future::join_all(
                    compared.iter().map(|(_, s)| s.wait_for_publisher(&node))
                ),
                diagnostics.wait_for_publisher(&node),
                resume.wait_for_service(&node),
            );
            // We have seen the node's writers; give its side time to see our readers, or
            // its first samples go to nobody.
            tokio::time::sleep(MATCH_SETTLE).await;
        };
        while_alive(
            &mut child,
            stop,
            "the twin node matching the controller",
            DISCOVERY_LIMIT,
            matched,
        )
        .await?;

        for &(kind, value, at_s) in &plan.setpoints {
            let (id, m) = wire::setpoint_message(&Setpoint {
                kind,
                value,
                stamp_ns: Time::from_s(at_s).as_ns(),
            });
            let sent = setpoints_out
                .iter()
                .find(|(c, _)| *c == id)
                .is_some_and(|(_, p)| publish(p, id, m));
            if !sent {
                return Err(BridgeError::Ros {
                    what: format!("{} setpoint {value}", kind.name()),
                    reason: "not sent (the DDS writer refused it)".into(),
                });
            }
        }
        // Resume only once the node has every setpoint: a stamp is exact only if it arrives
        // before its step.
        let expected = plan.setpoints.len() as u64;
        let handshake = async {
            let mut stream = diagnostics.messages();
            while let Some(r) = stream.next().await {
                if let Ok(AnyMessage::DiagnosticArray(d)) = r {
                    if received_setpoints(&d).is_some_and(|n| n >= expected) {
                        return;
                    }
                }
            }
        };
        while_alive(
            &mut child,
            stop,
            "the twin node acknowledging the setpoints",
            DISCOVERY_LIMIT,
            handshake,
        )
        .await?;
        let reply = while_alive(
            &mut child,
            stop,
            "the resume service",
            DISCOVERY_LIMIT,
            resume.async_call_service(TriggerRequest::default()),
        )
        .await?
        .map_err(|e| ros_err("resume", e))?;
        if !reply.success {
            return Err(BridgeError::ServiceRefused {
                service: resume_name,
                message: reply.message,
            });
        }
        let resumed = Instant::now();

        let sink: Sink = Arc::default();
        let listen = futures::future::join_all(
            compared
                .iter()
                .map(|(id, s)| record(s.as_ref(), *id, &sink)),
        );
        let ended = async {
            let status = exited(&mut child).await;
            let wall_s = resumed.elapsed().as_secs_f64();
            tokio::time::sleep(FLUSH).await;
            (status, wall_s)
        };
        let report = async {
            let mut tick = tokio::time::interval(PROGRESS_PERIOD);
            loop {
                tick.tick().await;
                // The trough speed comes with every sample: its span is the run's so far.
                let span_s = sink.lock().ok().and_then(|s| {
                    let t = &s.get(&Quantity::TroughSpeed)?.time_s;
                    Some(t.last()? - t.first()?)
                });
                progress(SimProgress::of_one(span_s.unwrap_or(0.0), plan.duration_s));
            }
        };
        let (status, wall_s) = tokio::select! {
            _ = listen => unreachable!("subscription streams do not end"),
            _ = report => unreachable!("the progress ticker does not end"),
            end = ended => end,
            signal = stop.wait() => return Err(interrupted(signal, "the end of the twin's run")),
        };
        match status {
            Ok(s) if s.success() => {}
            Ok(s) => return Err(BridgeError::Node(format!("failed: {s}"))),
            Err(e) => return Err(BridgeError::Node(format!("lost while waiting: {e}"))),
        }
        let series = std::mem::take(
            &mut *sink
                .lock()
                .map_err(|_| BridgeError::LockPoisoned("recording"))?,
        );
        Ok::<_, BridgeError>(RigRecord { series, wall_s })
    })?;
    runtime.shutdown_timeout(Duration::from_secs(1));
    Ok(record)
}
