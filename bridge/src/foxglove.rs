//! `--foxglove`: the twin's channels live in the Foxglove app, over Foxglove's WebSocket
//! protocol (the server of Foxglove's own SDK, crate `foxglove`). No ROS is needed on the
//! viewer's side.
//!
//! Each channel is a raw channel carrying the very CDR bytes of its ROS topic, described as
//! the MCAP log describes it ([`Ros2Channel`]: ros2msg schema, rosbag2 metadata), so Foxglove
//! decodes it as it decodes the log. A message's log time is its sim time, as in the log, and
//! the server announces that time (capability `time`) so the app's clock follows the twin.
//! Nothing is serialised for a channel no client subscribes to.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use foxglove::websocket::Capability;
use foxglove::{
    Context, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle,
};
use msgs::channels::{ChannelId, CHANNELS};
use serde::Serialize;

use crate::mcap_log::{Ros2Channel, MESSAGE_ENCODING, SCHEMA_ENCODING};
use crate::wire::DaqMessages;
use crate::BridgeError;

/// Where `--foxglove` serves without an address: loopback (as the DDS traffic stays on the
/// machine by default), on the port the Foxglove app offers first.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

fn foxglove_err(what: &str, e: foxglove::FoxgloveError) -> BridgeError {
    BridgeError::Foxglove {
        what: what.to_string(),
        reason: e.to_string(),
    }
}

/// A running server with its channels, in the order they were given.
pub struct LiveServer {
    /// Binds channels and server: dropped, it would disconnect them.
    _context: Arc<Context>,
    handle: Option<WebSocketServerHandle>,
    channels: Vec<Arc<RawChannel>>,
    addr: SocketAddr,
    /// The sim time of the latest DAQ sample served: the time of events (log lines, reports).
    latest_ns: AtomicU64,
}

impl LiveServer {
    /// Serves `channels` at `addr` (port 0: any free port, see [`LiveServer::addr`]); `name`
    /// is the server's name shown in the app. Runs on the calling tokio runtime.
    pub async fn start(
        addr: SocketAddr,
        name: &str,
        channels: Vec<Ros2Channel>,
    ) -> Result<LiveServer, BridgeError> {
        // A context of its own: the SDK's default one is global, and a second server (a test)
        // would see this one's channels.
        let context = Context::new();
        let channels = channels
            .into_iter()
            .map(|c| {
                context
                    .channel_builder(c.topic.clone())
                    .message_encoding(MESSAGE_ENCODING)
                    .schema(Schema::new(
                        c.type_name,
                        SCHEMA_ENCODING,
                        c.schema_text.into_bytes(),
                    ))
                    .metadata(c.metadata)
                    .build_raw()
                    .map_err(|e| foxglove_err(&format!("channel {}", c.topic), e))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let handle = WebSocketServer::new()
            .name(name)
            .context(&context)
            .bind(addr.ip().to_string(), addr.port())
            .capabilities([Capability::Time])
            .start()
            .await
            .map_err(|e| foxglove_err(&format!("serving on {addr}"), e))?;
        let addr = SocketAddr::new(addr.ip(), handle.port());
        Ok(LiveServer {
            _context: context,
            handle: Some(handle),
            channels,
            addr,
            latest_ns: AtomicU64::new(0),
        })
    }

    /// Every channel of the table under `namespace`, indexed as [`table_index`] says.
    pub async fn start_table(addr: SocketAddr, namespace: &str) -> Result<LiveServer, BridgeError> {
        let channels = Ros2Channel::table(namespace)?
            .into_iter()
            .map(|(_, c)| c)
            .collect();
        LiveServer::start(addr, &format!("sheartwin {namespace}"), channels).await
    }

    /// The address served, with the port the system chose for port 0.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Wire bytes (CDR with encapsulation) on channel `index` at `log_time_ns`.
    pub fn write_raw(&self, index: usize, log_time_ns: u64, cdr: &[u8]) {
        self.channels[index].log_with_meta(cdr, PartialMetadata::with_log_time(log_time_ns));
    }

    /// A message on channel `index`, serialised as the node publishes it, only when a
    /// client subscribes to the channel.
    pub fn write<M: Serialize>(
        &self,
        index: usize,
        log_time_ns: u64,
        message: &M,
    ) -> Result<(), BridgeError> {
        if self.channels[index].has_sinks() {
            self.write_raw(index, log_time_ns, &msgs::cdr::to_cdr(message)?);
        }
        Ok(())
    }

    /// An event on the table's channel `id`, at the sim time of the latest DAQ sample.
    pub fn write_now<M: Serialize>(&self, id: ChannelId, message: &M) -> Result<(), BridgeError> {
        self.write(
            table_index(id),
            self.latest_ns.load(Ordering::Relaxed),
            message,
        )
    }

    /// Every DAQ-rate channel of one sample, at its sim time; the server's time moves to it.
    pub fn write_daq(&self, m: &DaqMessages) -> Result<(), BridgeError> {
        let t = u64::try_from(m.stamp.as_ns()).unwrap_or(0);
        self.latest_ns.fetch_max(t, Ordering::Relaxed);
        for (id, message) in &m.messages {
            self.write(table_index(*id), t, message)?;
        }
        self.time(t);
        Ok(())
    }

    /// Tells the clients that the data's time is now `time_ns`.
    pub fn time(&self, time_ns: u64) {
        if let Some(h) = &self.handle {
            h.broadcast_time(time_ns);
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        if let Some(h) = self.handle.take() {
            // Closes the connections; the tasks end on their own, or with the runtime.
            h.stop().detach_all();
        }
    }
}

/// The index of the table's channel `id` in a [`LiveServer::start_table`] server.
pub fn table_index(id: ChannelId) -> usize {
    CHANNELS
        .iter()
        .position(|c| c.id == id)
        .expect("every ChannelId has a row in CHANNELS")
}
