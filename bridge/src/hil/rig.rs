//! The rig controller: starts the twin as a ROS 2 node in its own process (`sheartwin run`,
//! paused), sends it every setpoint of the trace stamped with the sim time at which it takes
//! effect, waits until the node has them all (its diagnostics count them), resumes it and
//! records its channels over ROS 2 until the run ends. Nothing here knows the physics.

use std::collections::BTreeMap;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::pin::pin;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures::StreamExt;
use msgs::channels::ChannelId;
use msgs::types::{
    DiagnosticArray, FluidPressure, Range, Time, TriggerRequest, TriggerResponse, TwistStamped,
    WrenchStamped,
};
use msgs::RosMessage;
use ros2_client::qos::{History, QosProfile, WhenFull};
use ros2_client::{Name, NodeName, NodeOptions, ServiceMapping, ServiceTypeName, Subscription};
use twin::SetpointKind;

use super::trace::{quantities, Decoded, Quantity, Series};
use crate::node::ros::{context, environment, publisher, ros_err, runtime, subscription};
use crate::node::wire::{load_setpoint, speed_setpoint};
use crate::BridgeError;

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

/// Kills the node if the controller gives up early.
struct NodeProcess(Option<Child>);

impl Drop for NodeProcess {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

async fn within<T>(
    what: &str,
    limit: Duration,
    f: impl std::future::Future<Output = T>,
) -> Result<T, BridgeError> {
    tokio::time::timeout(limit, f)
        .await
        .map_err(|_| BridgeError::Ros(format!("{what}: no answer within {} s", limit.as_secs())))
}

fn received_setpoints(d: &DiagnosticArray) -> Option<u64> {
    d.status
        .iter()
        .flat_map(|s| &s.values)
        .find(|kv| kv.key == "received_setpoints")
        .and_then(|kv| kv.value.parse().ok())
}

type Sink = Arc<Mutex<BTreeMap<Quantity, Series>>>;

async fn record<M: RosMessage + 'static>(
    sub: &Subscription<M>,
    id: ChannelId,
    wrap: fn(M) -> Decoded,
    sink: &Sink,
) {
    let mut stream = pin!(sub.async_stream());
    while let Some(r) = stream.next().await {
        if let Ok((m, _)) = r {
            if let Ok(mut s) = sink.lock() {
                for (q, t, v) in quantities(id, wrap(m)) {
                    s.entry(q).or_default().push(t, v);
                }
            }
        }
    }
}

/// Runs the twin under the plan and returns what it published.
pub fn drive(plan: &RigPlan) -> Result<RigRecord, BridgeError> {
    let (domain, networks) = environment()?;
    let runtime = runtime()?;
    let record = runtime.block_on(async {
        let ctx = context(domain, networks)?;
        let name = NodeName::new("/", "sheartwin_hil").map_err(|e| ros_err("node name", e))?;
        let mut node = ctx
            .new_node(name, NodeOptions::new())
            .map_err(|e| ros_err("node", e))?;
        let ns = plan.namespace.as_str();
        let speed_out = publisher::<TwistStamped>(&mut node, ns, ChannelId::SpeedSetpoint)?;
        let load_out = publisher::<FluidPressure>(&mut node, ns, ChannelId::LoadSetpoint)?;
        let trough = subscription::<TwistStamped>(&mut node, ns, ChannelId::TroughVelocity)?;
        let film = subscription::<Range>(&mut node, ns, ChannelId::FilmThickness)?;
        let load_cell = subscription::<WrenchStamped>(&mut node, ns, ChannelId::LidLoadCell)?;
        let stresses = [
            ChannelId::LidNormalStress,
            ChannelId::LidShearStress,
            ChannelId::BottomNormalStress,
            ChannelId::BottomShearStress,
        ]
        .map(|id| subscription::<FluidPressure>(&mut node, ns, id).map(|s| (id, s)));
        let [a, b, c, d] = stresses;
        let stresses = [a?, b?, c?, d?];
        let diagnostics = subscription::<DiagnosticArray>(&mut node, ns, ChannelId::Diagnostics)?;
        let resume_name = format!("{}/resume", ns.trim_end_matches('/'));
        let qos = QosProfile::publisher_default()
            .reliability_reliable(WhenFull::Fail)
            .history(History::KeepLast { depth: 10 });
        let resume = node
            .create_client::<TriggerRequest, TriggerResponse>(
                ServiceMapping::Enhanced,
                &Name::parse(&resume_name).map_err(|e| ros_err(&resume_name, e))?,
                &ServiceTypeName::new("std_srvs", "Trigger"),
                qos.clone(),
                qos,
            )
            .map_err(|e| ros_err(&resume_name, e))?;
        let spinner = node.spinner().map_err(|e| ros_err("spinner", e))?;
        tokio::spawn(spinner.spin());

        let exe = std::env::current_exe()
            .map_err(|e| BridgeError::Ros(format!("own executable: {e}")))?;
        let mut command = Command::new(exe);
        command
            .arg("run")
            .arg("--scene")
            .arg(&plan.scene_file)
            .args(["--paused", "--pace", "fast", "--namespace", ns])
            .arg("--duration")
            .arg(format!("{:?}", plan.duration_s))
            .stdin(Stdio::null());
        if let Some(p) = &plan.mcap {
            command.arg("--mcap").arg(p);
        }
        if let Some(p) = &plan.load_state {
            command.arg("--load-state").arg(p);
        }
        // The node ends with the controller, however the controller ends (SIGTERM, SIGKILL):
        // SIGINT, so that it still finishes its MCAP log.
        // SAFETY: the closure runs in the child between fork and exec and only makes one
        // async-signal-safe system call (prctl).
        unsafe {
            command.pre_exec(|| {
                rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::INT))
                    .map_err(std::io::Error::from)
            });
        }
        let mut child =
            NodeProcess(Some(command.spawn().map_err(|e| {
                BridgeError::Ros(format!("starting the twin node: {e}"))
            })?));

        let matched = async {
            let [s0, s1, s2, s3] = &stresses;
            futures::join!(
                speed_out.wait_for_subscription(&node),
                load_out.wait_for_subscription(&node),
                trough.wait_for_publisher(&node),
                film.wait_for_publisher(&node),
                load_cell.wait_for_publisher(&node),
                s0.1.wait_for_publisher(&node),
                s1.1.wait_for_publisher(&node),
                s2.1.wait_for_publisher(&node),
                s3.1.wait_for_publisher(&node),
                diagnostics.wait_for_publisher(&node),
                resume.wait_for_service(&node),
            );
            // We have seen the node's writers; give its side time to see our readers, or
            // its first samples go to nobody.
            tokio::time::sleep(MATCH_SETTLE).await;
        };
        within(
            "the twin node matching the controller",
            DISCOVERY_LIMIT,
            matched,
        )
        .await?;

        for &(kind, value, at_s) in &plan.setpoints {
            let sent = match kind {
                SetpointKind::Speed => speed_out
                    .publish(speed_setpoint(Time::from_s(at_s), value))
                    .is_ok(),
                SetpointKind::Load => load_out
                    .publish(load_setpoint(Time::from_s(at_s), value))
                    .is_ok(),
            };
            if !sent {
                return Err(BridgeError::Ros(format!(
                    "{} setpoint {value} not sent",
                    kind.name()
                )));
            }
        }
        // Resume only once the node has every setpoint: a stamp is exact only if it arrives
        // before its step.
        let expected = plan.setpoints.len() as u64;
        let handshake = async {
            let mut stream = pin!(diagnostics.async_stream());
            while let Some(r) = stream.next().await {
                if let Ok((d, _)) = r {
                    if received_setpoints(&d).is_some_and(|n| n >= expected) {
                        return;
                    }
                }
            }
        };
        within(
            "the twin node acknowledging the setpoints",
            DISCOVERY_LIMIT,
            handshake,
        )
        .await?;
        let reply = within(
            "the resume service",
            DISCOVERY_LIMIT,
            resume.async_call_service(TriggerRequest::default()),
        )
        .await?
        .map_err(|e| ros_err("resume", e))?;
        if !reply.success {
            return Err(BridgeError::Ros(format!(
                "resume refused: {}",
                reply.message
            )));
        }
        let resumed = Instant::now();

        let sink: Sink = Arc::default();
        let listen = async {
            let [s0, s1, s2, s3] = &stresses;
            futures::join!(
                record(&trough, ChannelId::TroughVelocity, Decoded::Twist, &sink),
                record(&film, ChannelId::FilmThickness, Decoded::Range, &sink),
                record(&load_cell, ChannelId::LidLoadCell, Decoded::Wrench, &sink),
                record(&s0.1, s0.0, Decoded::Pressure, &sink),
                record(&s1.1, s1.0, Decoded::Pressure, &sink),
                record(&s2.1, s2.0, Decoded::Pressure, &sink),
                record(&s3.1, s3.0, Decoded::Pressure, &sink),
            )
        };
        let mut process = child.0.take().expect("the node was started");
        let ended = async {
            let status = tokio::task::spawn_blocking(move || process.wait()).await;
            let wall_s = resumed.elapsed().as_secs_f64();
            tokio::time::sleep(FLUSH).await;
            (status, wall_s)
        };
        let (status, wall_s) = tokio::select! {
            _ = listen => unreachable!("subscription streams do not end"),
            end = ended => end,
        };
        match status {
            Ok(Ok(s)) if s.success() => {}
            Ok(Ok(s)) => return Err(BridgeError::Ros(format!("the twin node failed: {s}"))),
            other => {
                return Err(BridgeError::Ros(format!(
                    "waiting for the twin node: {other:?}"
                )))
            }
        }
        let series = std::mem::take(
            &mut *sink
                .lock()
                .map_err(|_| BridgeError::Ros("recording lock poisoned".into()))?,
        );
        Ok::<_, BridgeError>(RigRecord { series, wall_s })
    })?;
    runtime.shutdown_timeout(Duration::from_secs(1));
    Ok(record)
}
