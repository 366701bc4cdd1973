//! The node's inputs: a subscription for every `Subscribe` row of the channel table (the
//! setpoints) and the services of `msgs::channels::SERVICES`, forwarded to the driver.

use std::pin::pin;

use crossbeam_channel::Sender;
use futures::StreamExt;
use msgs::channels::{self, ChannelId, Direction};
use msgs::types::{TriggerRequest, TriggerResponse};
use ros2_client::{Name, Node, Server, ServiceMapping, ServiceTypeName};
use tokio::sync::oneshot;

use super::publish::NodeLog;
use super::sim::{Command, Level, Reply};
use crate::ros::{self, ros_err, AnySubscription};
use crate::{wire, BridgeError};

pub struct Inputs {
    setpoints: Vec<(ChannelId, Box<dyn AnySubscription>)>,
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
            node.create_server(
                ServiceMapping::Enhanced,
                &name,
                &ServiceTypeName::new("std_srvs", "Trigger"),
                ros::service_qos(),
                ros::service_qos(),
            )
            .map_err(|e| ros_err(&full, e))
        };
        let setpoints = super::channels(Direction::Subscribe)
            .into_iter()
            .map(|id| Ok((id, ros::subscription(node, ns, id)?)))
            .collect::<Result<_, BridgeError>>()?;
        Ok(Inputs {
            setpoints,
            pause: server(node, "pause")?,
            resume: server(node, "resume")?,
            reset: server(node, "reset")?,
        })
    }

    /// Forwards setpoints and service calls to the simulation until the node stops (the
    /// simulation hands every setpoint back to the log, at the sim time it takes effect).
    pub async fn serve(&self, commands: &Sender<Command>, log: &NodeLog) {
        let setpoints = futures::future::join_all(
            self.setpoints
                .iter()
                .map(|(id, sub)| forward(*id, sub.as_ref(), commands, log)),
        );
        let pause = answer(&self.pause, commands, log, Command::Pause);
        let resume = answer(&self.resume, commands, log, Command::Resume);
        let reset = answer(&self.reset, commands, log, Command::Reset);
        futures::join!(setpoints, pause, resume, reset);
    }
}

async fn forward(
    id: ChannelId,
    sub: &dyn AnySubscription,
    commands: &Sender<Command>,
    log: &NodeLog,
) {
    let mut stream = sub.messages();
    while let Some(r) = stream.next().await {
        match r {
            Ok(m) => {
                let Some(setpoint) = wire::setpoint_of(id, &m) else {
                    continue;
                };
                // The bytes the log keeps: what DDS carried, bar padding.
                let cdr = match m.to_cdr() {
                    Ok(w) => w,
                    Err(e) => {
                        log.log(Level::Warn, &format!("setpoint not logged: {e}"));
                        Vec::new()
                    }
                };
                if commands.send(Command::Setpoint(setpoint, cdr)).is_err() {
                    return;
                }
            }
            Err(e) => log.log(Level::Warn, &format!("setpoint not read: {e}")),
        }
    }
}

async fn answer(
    server: &Server<TriggerRequest, TriggerResponse>,
    commands: &Sender<Command>,
    log: &NodeLog,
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
                    log.log(Level::Warn, &format!("service response not sent: {e:?}"));
                }
            }
            Err(e) => log.log(Level::Warn, &format!("service request not read: {e:?}")),
        }
    }
}
