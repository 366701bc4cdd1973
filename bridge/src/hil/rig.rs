//! The rig controller: starts the twin as a ROS 2 node in its own process (`sheartwin run`,
//! paused), sends it the trace's first setpoints, each stamped with the sim time at which it
//! takes effect, waits until the node has them (its diagnostics count them), resumes it and
//! records its channels over ROS 2 until the run ends, streaming the rest of the setpoints
//! ahead of the twin's sim time ([`SetpointStream`]). The node's last diagnostics prove that
//! every setpoint arrived before its stamp. Nothing here knows the physics.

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
use ros2_client::{Name, NodeName, NodeOptions, Publisher, ServiceMapping, ServiceTypeName};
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

/// Setpoints of one kind sent ahead of the twin's sim time at most: half the setpoint topics'
/// keep-last depth, so that the DDS writer never overwrites a sample the node has not read,
/// however long the trace.
pub const SETPOINTS_AHEAD: usize = msgs::channels::Qos::SETPOINT.depth / 2;

/// The plan's setpoints, kind by kind in stamp order, released as the twin's sim time comes
/// within [`SETPOINTS_AHEAD`] setpoints of them. Pure: the controller feeds it sim times.
#[derive(Debug, Clone)]
pub struct SetpointStream {
    kinds: Vec<KindStream>,
}

/// One kind's setpoints (value, stamp s) in stamp order, and how many are released.
#[derive(Debug, Clone)]
struct KindStream {
    kind: SetpointKind,
    setpoints: Vec<(f64, f64)>,
    released: usize,
}

impl SetpointStream {
    pub fn new(setpoints: &[(SetpointKind, f64, f64)]) -> Self {
        let kinds = SetpointKind::ALL
            .into_iter()
            .map(|kind| {
                let mut of_kind: Vec<(f64, f64)> = setpoints
                    .iter()
                    .filter(|s| s.0 == kind)
                    .map(|s| (s.1, s.2))
                    .collect();
                // Stable: equal stamps keep the plan's order, as the node's queue does.
                of_kind.sort_by(|a, b| a.1.total_cmp(&b.1));
                KindStream {
                    kind,
                    setpoints: of_kind,
                    released: 0,
                }
            })
            .collect();
        SetpointStream { kinds }
    }

    /// The setpoints to send now, with the twin at sim time `time_s` (`f64::NEG_INFINITY`
    /// before it starts): of each kind, the next ones until [`SETPOINTS_AHEAD`] released
    /// ones are stamped after `time_s`.
    pub fn release(&mut self, time_s: f64) -> Vec<(SetpointKind, f64, f64)> {
        let mut out = Vec::new();
        for k in &mut self.kinds {
            let due = k.setpoints[..k.released].partition_point(|s| s.1 <= time_s);
            let ahead = k.released - due;
            let more = SETPOINTS_AHEAD
                .saturating_sub(ahead)
                .min(k.setpoints.len() - k.released);
            out.extend(
                k.setpoints[k.released..k.released + more]
                    .iter()
                    .map(|&(value, at_s)| (k.kind, value, at_s)),
            );
            k.released += more;
        }
        out
    }

    pub fn released(&self) -> usize {
        self.kinds.iter().map(|k| k.released).sum()
    }

    pub fn total(&self) -> usize {
        self.kinds.iter().map(|k| k.setpoints.len()).sum()
    }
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

/// A count the node's diagnostics report (`received_setpoints`, `late_setpoints`).
fn diagnostic_count(d: &DiagnosticArray, key: &str) -> Option<u64> {
    d.status
        .iter()
        .flat_map(|s| &s.values)
        .find(|kv| kv.key == key)
        .and_then(|kv| kv.value.parse().ok())
}

/// Setpoints received and received late, as the node's latest diagnostics count them.
type Acknowledged = Arc<Mutex<(u64, u64)>>;

async fn acknowledgements(sub: &dyn AnySubscription, into: &Acknowledged) {
    let mut stream = sub.messages();
    while let Some(r) = stream.next().await {
        if let Ok(AnyMessage::DiagnosticArray(d)) = r {
            let counts = (
                diagnostic_count(&d, "received_setpoints"),
                diagnostic_count(&d, "late_setpoints"),
            );
            if let (Some(received), Some(late), Ok(mut a)) = (counts.0, counts.1, into.lock()) {
                *a = (received, late);
            }
        }
    }
}

fn send(
    setpoints_out: &[(ChannelId, Publisher<AnyMessage>)],
    batch: &[(SetpointKind, f64, f64)],
) -> Result<(), BridgeError> {
    for &(kind, value, at_s) in batch {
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
    Ok(())
}

/// Sends the rest of the stream as the twin's `/clock` advances; then waits for ever.
async fn stream_setpoints(
    clock: &dyn AnySubscription,
    setpoints_out: &[(ChannelId, Publisher<AnyMessage>)],
    stream: &Mutex<SetpointStream>,
) -> Result<(), BridgeError> {
    let mut ticks = clock.messages();
    while let Some(r) = ticks.next().await {
        let Ok(AnyMessage::Clock(c)) = r else {
            continue;
        };
        let batch = {
            let mut s = stream
                .lock()
                .map_err(|_| BridgeError::LockPoisoned("setpoint stream"))?;
            if s.released() == s.total() {
                break;
            }
            s.release(c.clock.as_s())
        };
        send(setpoints_out, &batch)?;
    }
    futures::future::pending().await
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
        let clock = subscription(&mut node, ns, ChannelId::Clock)?;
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
        // SIGINT, so that it still finishes its MCAP log. The kernel sends it when the thread
        // that forked exits: this one, which runs the whole controller (block_on). A pipe the
        // node watched would need the node to poll it; the death signal needs nothing of the
        // node but its signal handling, which every stop already goes through.
        let controller = rustix::process::getpid();
        // SAFETY: the closure runs in the child between fork and exec and makes only
        // async-signal-safe system calls (prctl, getppid), allocating nothing.
        unsafe {
            command.pre_exec(move || {
                rustix::process::set_parent_process_death_signal(Some(
                    rustix::process::Signal::INT,
                ))
                .map_err(std::io::Error::from)?;
                // A controller killed before the prctl: no signal will come, so no node.
                if rustix::process::getppid() != Some(controller) {
                    return Err(rustix::io::Errno::SRCH.into());
                }
                Ok(())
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
                clock.wait_for_publisher(&node),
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

        // The first setpoints before the twin starts; the rest as it runs.
        let mut stream = SetpointStream::new(&plan.setpoints);
        send(&setpoints_out, &stream.release(f64::NEG_INFINITY))?;
        // Resume only once the node has them: a stamp is exact only if it arrives before its
        // step.
        let expected = stream.released() as u64;
        let handshake = async {
            let mut stream = diagnostics.messages();
            while let Some(r) = stream.next().await {
                if let Ok(AnyMessage::DiagnosticArray(d)) = r {
                    if diagnostic_count(&d, "received_setpoints").is_some_and(|n| n >= expected) {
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
        let acknowledged: Acknowledged = Arc::default();
        let stream = Mutex::new(stream);
        let listen = futures::future::join(
            futures::future::join_all(
                compared
                    .iter()
                    .map(|(id, s)| record(s.as_ref(), *id, &sink)),
            ),
            acknowledgements(diagnostics.as_ref(), &acknowledged),
        );
        let streaming = stream_setpoints(clock.as_ref(), &setpoints_out, &stream);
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
            Err(e) = streaming => return Err(e),
            end = ended => end,
            signal = stop.wait() => return Err(interrupted(signal, "the end of the twin's run")),
        };
        match status {
            Ok(s) if s.success() => {}
            Ok(s) => return Err(BridgeError::Node(format!("failed: {s}"))),
            Err(e) => return Err(BridgeError::Node(format!("lost while waiting: {e}"))),
        }
        let total = stream
            .lock()
            .map_err(|_| BridgeError::LockPoisoned("setpoint stream"))?
            .total() as u64;
        let (received, late) = *acknowledged
            .lock()
            .map_err(|_| BridgeError::LockPoisoned("acknowledgements"))?;
        if received != total || late > 0 {
            return Err(BridgeError::SetpointsNotProven {
                sent: total,
                received,
                late,
            });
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A ramp with a speed setpoint every millisecond (10 000 of them) and a few loads, fed
    /// the twin's clock a millisecond at a time: never more than the window of a kind ahead of
    /// the clock, every setpoint released before the clock reaches its stamp, all of them in
    /// the end, each kind in stamp order.
    #[test]
    fn a_long_plan_streams_within_the_window_and_ahead_of_the_clock() {
        let mut plan: Vec<_> = (0..10_000)
            .map(|k| (SetpointKind::Speed, 1.0 + k as f64 * 1e-4, k as f64 * 1e-3))
            .collect();
        plan.extend([0.0, 4.0, 8.0].map(|t| (SetpointKind::Load, 5000.0 + t, t)));
        let mut stream = SetpointStream::new(&plan);
        let mut sent = stream.release(f64::NEG_INFINITY);
        assert_eq!(sent.len(), SETPOINTS_AHEAD + 3);
        for k in 0..=10_000 {
            let now_s = k as f64 * 1e-3;
            sent.extend(stream.release(now_s));
            for kind in SetpointKind::ALL {
                let ahead = sent.iter().filter(|s| s.0 == kind && s.2 > now_s).count();
                assert!(
                    ahead <= SETPOINTS_AHEAD,
                    "{kind:?} at {now_s} s: {ahead} ahead"
                );
                let due = plan.iter().filter(|s| s.0 == kind && s.2 <= now_s).count();
                let released = sent.iter().filter(|s| s.0 == kind && s.2 <= now_s).count();
                assert_eq!(
                    released, due,
                    "{kind:?} at {now_s} s: a due setpoint unsent"
                );
            }
        }
        assert_eq!(stream.released(), plan.len());
        assert_eq!(stream.total(), plan.len());
        assert!(stream.release(f64::INFINITY).is_empty());
        for kind in SetpointKind::ALL {
            let ours: Vec<_> = sent.iter().filter(|s| s.0 == kind).collect();
            let theirs: Vec<_> = plan.iter().filter(|s| s.0 == kind).collect();
            assert_eq!(ours, theirs);
        }
    }

    /// Equal stamps keep the plan's order, as the node's queue keeps arrival order: the last
    /// one sent is the one in force.
    #[test]
    fn equal_stamps_keep_the_plan_order() {
        let plan = [
            (SetpointKind::Speed, 2.0, 0.5),
            (SetpointKind::Speed, 1.0, 0.1),
            (SetpointKind::Speed, 3.0, 0.5),
        ];
        let mut stream = SetpointStream::new(&plan);
        let values: Vec<f64> = stream
            .release(f64::NEG_INFINITY)
            .iter()
            .map(|s| s.1)
            .collect();
        assert_eq!(values, [1.0, 2.0, 3.0]);
    }
}
