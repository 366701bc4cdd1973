//! `sheartwin replay`: a log back on ROS 2, as `ros2 bag play --clock` would play it: the
//! recorded topics, types and QoS, in `log_time` order, paced by log time over `--rate`.
//!
//! Everything about the file is checked before DDS starts: the file itself (as export checks
//! it), every channel's type (one of the channel table's, else an error naming topic and
//! type), QoS, filters, remaps, and that every message decodes with our msgs types. Each
//! message is then decoded again and published typed, so what a subscriber gets is what the
//! node published live.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use clap::Args;
use mcap::Message;
use msgs::cdr::to_cdr;
use msgs::channels::{ChannelId, Qos, CHANNELS, DEFAULT_NAMESPACE};
use msgs::types::{Clock, Time};
use msgs::{schema, AnyMessage, MsgsError, RosMessage};
use ros2_client::{Name, NodeName, NodeOptions, Publisher};

use crate::foxglove::LiveServer;
use crate::mcap_log::{read, Ros2Channel, MESSAGE_ENCODING, RUN_METADATA};
use crate::ros;
use crate::stop::{Signal, Stop};
use crate::BridgeError;

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// The log: a complete MCAP file (a run log, a record, an imported trace).
    pub file: PathBuf,
    /// Playback speed: log time runs RATE times as fast as wall time (1e-6 to 1e6; a large
    /// rate is as good as flat out).
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Play the log again and again until Ctrl-C.
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Skip the first SECONDS of the log, counted from its first message.
    #[arg(long, value_name = "SECONDS", default_value_t = 0.0)]
    pub start: f64,
    /// Replay only these recorded topics (default: every topic with messages).
    #[arg(long, num_args = 1.., value_name = "TOPIC")]
    pub topics: Vec<String>,
    /// Publish the recorded topic FROM on TO instead (repeatable).
    #[arg(long = "remap", value_name = "FROM:=TO")]
    pub remaps: Vec<String>,
    /// Seconds between creating the publishers and the first message, for discovery.
    #[arg(long, value_name = "SECONDS", default_value_t = 1.0)]
    pub delay: f64,
    /// Before the delay, wait (until Ctrl-C) until every replayed topic has a subscriber.
    #[arg(long)]
    pub wait_for_subscribers: bool,
    /// Also serve the replayed topics to the Foxglove app over its WebSocket protocol, at
    /// ADDR (`--foxglove`: 127.0.0.1:8765, loopback; `--foxglove=HOST:PORT` elsewhere).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, require_equals = true,
          default_missing_value = crate::foxglove::DEFAULT_ADDR)]
    pub foxglove: Option<SocketAddr>,
}

/// A message type replay can decode and publish: any of the channel table's ([`AnyMessage`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct ReplayType {
    name: &'static str,
}

impl ReplayType {
    fn decode(&self, cdr: &[u8]) -> Result<AnyMessage, MsgsError> {
        AnyMessage::from_cdr(self.name, cdr)
    }
}

/// Every message type of the channel table.
fn replay_types() -> Vec<ReplayType> {
    AnyMessage::TYPE_NAMES
        .iter()
        .map(|name| ReplayType { name })
        .collect()
}

/// A track's publisher, fed with recorded CDR bytes.
struct Republisher {
    ty: ReplayType,
    publisher: Publisher<AnyMessage>,
}

impl Republisher {
    /// Decodes the bytes as the track's type and publishes the message; `Ok(false)` when
    /// DDS refused it.
    fn publish_cdr(&self, cdr: &[u8]) -> Result<bool, MsgsError> {
        Ok(self.publisher.publish(self.ty.decode(cdr)?).is_ok())
    }
}

/// One published topic: a recorded channel (maybe remapped), or the `/clock` made from the
/// log times.
struct Track {
    /// The recorded topic; `None` for the `/clock` made from log times.
    recorded: Option<String>,
    topic: Name,
    ty: ReplayType,
    qos: Qos,
}

struct Outgoing {
    log_time_ns: u64,
    track: usize,
    cdr: Vec<u8>,
}

/// What replay publishes, checked in full before any DDS starts; the messages stay in the
/// file and are read again (a chunk at a time) for each pass.
pub(crate) struct Plan {
    log: read::Log,
    tracks: Vec<Track>,
    /// The track of each replayed recorded channel, by channel id.
    track_of: BTreeMap<u16, usize>,
    /// The `/clock` track made from log times, when the log's own is not replayed.
    made_clock: Option<usize>,
    /// `--topics` (empty: all).
    topics: Vec<String>,
    /// The log time that wall time 0 of each pass corresponds to: first message + `--start`.
    origin_ns: u64,
    /// The last replayed message's log time.
    last_ns: u64,
    /// The replayed messages are in log-time order in the file: they play in file order,
    /// else through the chunk indexes in log-time order.
    in_order: bool,
}

impl Plan {
    fn span_s(&self) -> f64 {
        (self.last_ns - self.origin_ns) as f64 / 1e9
    }

    fn selected(&self, m: &Message) -> bool {
        m.log_time >= self.origin_ns
            && (self.topics.is_empty() || self.topics.contains(&m.channel.topic))
    }

    /// The messages to publish, in `log_time` order (file order among equal times), after
    /// `--start` and `--topics`, with a made-up `/clock` before the first message of each
    /// log time when the log's own is not replayed.
    fn outgoing(
        &self,
    ) -> Result<impl Iterator<Item = Result<Outgoing, BridgeError>> + '_, BridgeError> {
        let source: Box<dyn Iterator<Item = Result<Message<'static>, BridgeError>> + '_> =
            if self.in_order {
                Box::new(self.log.messages()?)
            } else {
                Box::new(self.log.messages_by_log_time()?)
            };
        let mut last = None;
        Ok(source
            .filter(|m| match m {
                Ok(m) => self.selected(m),
                Err(_) => true,
            })
            .flat_map(move |m| -> Vec<Result<Outgoing, BridgeError>> {
                let m = match m {
                    Ok(m) => m,
                    Err(e) => return vec![Err(e)],
                };
                let mut out = Vec::with_capacity(2);
                if let Some(track) = self.made_clock {
                    if last != Some(m.log_time) {
                        last = Some(m.log_time);
                        out.push(
                            to_cdr(&Clock {
                                clock: Time::from_ns(m.log_time),
                            })
                            .map_err(BridgeError::from)
                            .map(|cdr| Outgoing {
                                log_time_ns: m.log_time,
                                track,
                                cdr,
                            }),
                        );
                    }
                }
                // Every selected channel got a track when the plan read the file.
                out.push(match self.track_of.get(&m.channel.id) {
                    Some(&track) => Ok(Outgoing {
                        log_time_ns: m.log_time,
                        track,
                        cdr: m.data.into_owned(),
                    }),
                    None => Err(read::bad(
                        &self.log.path,
                        format!(
                            "changed while replaying: {} has a channel it had not",
                            m.channel.topic
                        ),
                    )),
                });
                out
            }))
    }
}

fn usage(text: String) -> BridgeError {
    BridgeError::Usage(text)
}

/// `value` in `[min, max]`: every time argument is bounded, so no wall-clock duration made
/// from it can overflow.
fn seconds(flag: &str, value: f64, min: f64, max: f64) -> Result<(), BridgeError> {
    if value.is_finite() && (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(usage(format!(
            "{flag} {}: must be a finite number in [{}, {}]",
            twin::number(value),
            twin::number(min),
            twin::number(max)
        )))
    }
}

/// The playback rate's range: a millionth of real time up to a million times it.
const RATE_RANGE: (f64, f64) = (1e-6, 1e6);
/// `--start` and `--delay`, s: up to about eleven days.
const MAX_SECONDS: f64 = 1e6;

/// `FROM:=TO` pairs; TO must be an absolute ROS 2 topic name.
fn parse_remaps(remaps: &[String]) -> Result<BTreeMap<String, String>, BridgeError> {
    let mut out = BTreeMap::new();
    for r in remaps {
        let bad = |why: &str| usage(format!("--remap {r}: {why}"));
        let (from, to) = r.split_once(":=").ok_or_else(|| bad("expected FROM:=TO"))?;
        if from.is_empty() || to.is_empty() {
            return Err(bad("expected FROM:=TO"));
        }
        if !to.starts_with('/') {
            return Err(bad("TO must be an absolute topic name (starting with /)"));
        }
        Name::parse(to).map_err(|e| bad(&format!("{to} is not a ROS 2 topic name: {e:?}")))?;
        if out.insert(from.to_string(), to.to_string()).is_some() {
            return Err(bad(&format!("{from} is remapped twice")));
        }
    }
    Ok(out)
}

fn clock_track() -> Track {
    let c = msgs::channels::channel(ChannelId::Clock);
    Track {
        recorded: None,
        topic: Name::parse(c.topic).expect("the table's /clock is a valid name"),
        ty: ReplayType {
            name: Clock::TYPE_NAME,
        },
        qos: c.qos,
    }
}

/// Checks the whole file and the arguments and lays out what to publish, holding no
/// message: one pass over the messages checks every replayed one (a second first finds the
/// log's first time when no statistics record states it, and a last one counts the indexed
/// messages when the log is out of log-time order).
pub(crate) fn plan(path: &Path, args: &ReplayArgs) -> Result<Plan, BridgeError> {
    seconds("--rate", args.rate, RATE_RANGE.0, RATE_RANGE.1)?;
    seconds("--start", args.start, 0.0, MAX_SECONDS)?;
    seconds("--delay", args.delay, 0.0, MAX_SECONDS)?;
    let remaps = parse_remaps(&args.remaps)?;
    let mut log = read::Log::open(path)?;
    let file_err = |reason: String| BridgeError::File {
        path: path.to_path_buf(),
        reason,
    };
    let recorded = log.topics();
    for t in args.topics.iter().chain(remaps.keys()) {
        if !recorded.contains(&t.as_str()) {
            return Err(usage(format!(
                "{t}: no such topic in {} (it has {})",
                path.display(),
                recorded.join(", ")
            )));
        }
    }
    let namespace = log
        .metadata(RUN_METADATA)?
        .and_then(|m| m.get("namespace").cloned())
        .unwrap_or_else(|| DEFAULT_NAMESPACE.to_string());
    let stated_first_ns = log
        .summary
        .stats
        .as_ref()
        .filter(|s| s.message_count > 0)
        .map(|s| s.message_start_time);
    let first_ns = match stated_first_ns {
        Some(t) => t,
        None => {
            let mut first_ns = None::<u64>;
            for m in log.messages()? {
                let t = m?.log_time;
                first_ns = Some(first_ns.map_or(t, |f| f.min(t)));
            }
            first_ns.unwrap_or(0)
        }
    };
    let start_ns = crate::mcap_log::sim_log_time_ns(args.start);
    let mut plan = Plan {
        log,
        tracks: Vec::new(),
        track_of: BTreeMap::new(),
        made_clock: None,
        topics: args.topics.clone(),
        origin_ns: first_ns.saturating_add(start_ns),
        last_ns: 0,
        in_order: true,
    };
    let mut checked = check(&plan, &namespace, remaps.clone())?;
    // Statistics that misstate the first time cost the pass they saved.
    if let Some(seen) = checked.first_ns.filter(|t| *t != first_ns) {
        plan.origin_ns = seen.saturating_add(start_ns);
        checked = check(&plan, &namespace, remaps)?;
    }
    if checked.selected == 0 {
        return Err(usage(format!(
            "{}: nothing to replay (after --start {} s{})",
            path.display(),
            args.start,
            if args.topics.is_empty() {
                ""
            } else {
                ", on the --topics given"
            }
        )));
    }
    plan.in_order = checked.in_order;
    plan.last_ns = checked.last_ns;
    let mut firsts: Vec<(u64, usize, u16, Track)> = checked
        .first_of
        .into_iter()
        .map(|(id, (t, position, track))| (t, position, id, track))
        .collect();
    firsts.sort_by_key(|f| (f.0, f.1));
    for (_, _, id, track) in firsts {
        if let Some(other) = plan.tracks.iter().find(|t| t.topic == track.topic) {
            return Err(usage(format!(
                "{} and {} would both publish on {}",
                other.recorded.as_deref().unwrap_or_default(),
                track.recorded.as_deref().unwrap_or_default(),
                track.topic
            )));
        }
        plan.tracks.push(track);
        plan.track_of.insert(id, plan.tracks.len() - 1);
    }
    let clock = clock_track();
    if !plan.tracks.iter().any(|t| t.topic == clock.topic) {
        plan.tracks.push(clock);
        plan.made_clock = Some(plan.tracks.len() - 1);
    }
    // Out of order, the messages play through the chunk indexes, which know no message
    // outside a chunk.
    if !plan.in_order {
        let mut indexed = 0usize;
        for m in plan.log.messages_by_log_time()? {
            indexed += usize::from(plan.selected(&m?));
        }
        if indexed != checked.selected {
            return Err(file_err(format!(
                "its messages are out of log-time order and {} of them are outside chunks, which replay cannot put in order without holding the whole log; `sheartwin recover` rewrites it into chunks",
                checked.selected - indexed
            )));
        }
    }
    Ok(plan)
}

/// What a pass over the messages found (see [`check`]).
struct Checked {
    /// The first log time of all messages; `None` without any.
    first_ns: Option<u64>,
    /// Whether the replayed messages are in log-time order in the file.
    in_order: bool,
    /// How many messages replay publishes, and the last one's log time.
    selected: usize,
    last_ns: u64,
    /// Each replayed channel's track, and where its first message falls in the playing
    /// order (log time, then file position): tracks are laid out in that order.
    first_of: BTreeMap<u16, (u64, usize, Track)>,
}

/// One pass over the messages of `plan`'s log: every one it selects decodes as its
/// channel's type, which replay knows.
fn check(
    plan: &Plan,
    namespace: &str,
    mut remaps: BTreeMap<String, String>,
) -> Result<Checked, BridgeError> {
    let path = &plan.log.path;
    let file_err = |reason: String| BridgeError::File {
        path: path.to_path_buf(),
        reason,
    };
    let types = replay_types();
    let mut checked = Checked {
        first_ns: None,
        in_order: true,
        selected: 0,
        last_ns: plan.origin_ns,
        first_of: BTreeMap::new(),
    };
    for (position, m) in plan.log.messages()?.enumerate() {
        let m = m?;
        checked.first_ns = Some(checked.first_ns.map_or(m.log_time, |f| f.min(m.log_time)));
        if !plan.selected(&m) {
            continue;
        }
        // Every selected time is at or after the origin, where `last_ns` begins.
        checked.in_order &= m.log_time >= checked.last_ns;
        checked.selected += 1;
        checked.last_ns = checked.last_ns.max(m.log_time);
        let c = &m.channel;
        let first = match checked.first_of.entry(c.id) {
            std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::btree_map::Entry::Vacant(e) => {
                let track = new_track(c, &types, namespace, &mut remaps).map_err(file_err)?;
                e.insert((m.log_time, position, track))
            }
        };
        if m.log_time < first.0 {
            (first.0, first.1) = (m.log_time, position);
        }
        let ty = first.2.ty;
        ty.decode(&m.data).map_err(|e| {
            file_err(format!(
                "a message on {} at log time {} s does not decode as {}: {e}",
                c.topic,
                m.log_time as f64 / 1e9,
                ty.name
            ))
        })?;
    }
    Ok(checked)
}

/// The track of a recorded channel: its type (one replay knows), its QoS (the recorded
/// offer, else the channel table's row for the topic, else the ROS 2 default offer) and its
/// topic after `--remap`.
fn new_track(
    c: &mcap::Channel,
    types: &[ReplayType],
    namespace: &str,
    remaps: &mut BTreeMap<String, String>,
) -> Result<Track, String> {
    let topic = &c.topic;
    if c.message_encoding != MESSAGE_ENCODING {
        return Err(format!(
            "{topic}: message encoding `{}`, replay publishes only `{MESSAGE_ENCODING}`",
            c.message_encoding
        ));
    }
    let recorded_type = c.schema.as_ref().map_or("", |s| s.name.as_str());
    let known = schema::full_name(recorded_type)
        .ok()
        .and_then(|name| types.iter().find(|t| t.name == name));
    let Some(&ty) = known else {
        let names: Vec<&str> = types.iter().map(|t| t.name).collect();
        return Err(format!(
            "{topic}: type `{recorded_type}` is not one sheartwin replays (those of the channel table: {}); leave it out with --topics",
            names.join(", ")
        ));
    };
    if let Some(hash) = c.metadata.get("topic_type_hash") {
        let ours = schema::type_hash(ty.name).map_err(|e| e.to_string())?;
        if *hash != ours {
            return Err(format!(
                "{topic}: {} recorded with type hash {hash}, sheartwin's is {ours} (another definition of the type)",
                ty.name
            ));
        }
    }
    let offered = match c.metadata.get("offered_qos_profiles") {
        Some(yaml) => {
            read::offered_qos(yaml).map_err(|e| format!("{topic}: offered_qos_profiles: {e}"))?
        }
        None => None,
    };
    let qos = offered
        .or_else(|| {
            CHANNELS
                .iter()
                .find(|row| row.resolve(namespace) == *topic)
                .map(|row| row.qos)
        })
        .unwrap_or(ROS_DEFAULT_QOS);
    let out = remaps.remove(topic).unwrap_or_else(|| topic.clone());
    let name = Name::parse(&out).map_err(|e| format!("{out}: not a ROS 2 topic name: {e:?}"))?;
    Ok(Track {
        recorded: Some(topic.clone()),
        topic: name,
        ty,
        qos,
    })
}

/// rclcpp's default publisher offer (`rclcpp::QoS(10)`), for a channel with neither a
/// recorded offer nor a row in the channel table.
const ROS_DEFAULT_QOS: Qos = Qos {
    reliability: msgs::channels::Reliability::Reliable,
    durability: msgs::channels::Durability::Volatile,
    depth: 10,
};

/// How a replay went.
#[derive(Debug, Clone)]
pub struct Played {
    pub published: u64,
    pub failures: u64,
    pub passes: u64,
    pub wall_s: f64,
    /// How late messages went out against the schedule, worst and mean, seconds.
    pub max_lag_s: f64,
    pub mean_lag_s: f64,
    /// The signal that stopped the replay, if one did.
    pub interrupted: Option<Signal>,
}

fn play(
    plan: &Plan,
    publishers: &[Republisher],
    foxglove: Option<&LiveServer>,
    rate: f64,
    repeat: bool,
    stop: Stop,
) -> Result<Played, BridgeError> {
    let started = Instant::now();
    let (mut published, mut failures, mut passes) = (0u64, 0u64, 0u64);
    let (mut max_lag, mut lag_sum) = (Duration::ZERO, Duration::ZERO);
    let mut interrupted = None;
    'passes: loop {
        let mut outgoing = plan.outgoing()?.peekable();
        // The first message is read before the pass's clock starts: the file is read from
        // its start, and `--start` may lie far into it.
        outgoing.peek();
        let pass_start = Instant::now();
        for m in outgoing {
            let m = m?;
            let offset_s = (m.log_time_ns - plan.origin_ns) as f64 / 1e9 / rate;
            let due = pass_start + Duration::from_secs_f64(offset_s);
            interrupted = stop.sleep_until(due);
            if interrupted.is_some() {
                break 'passes;
            }
            let lag = Instant::now().saturating_duration_since(due);
            max_lag = max_lag.max(lag);
            lag_sum += lag;
            if publishers[m.track].publish_cdr(&m.cdr)? {
                published += 1;
            } else {
                failures += 1;
            }
            if let Some(f) = foxglove {
                f.write_raw(m.track, m.log_time_ns, &m.cdr);
                f.time(m.log_time_ns);
            }
        }
        passes += 1;
        if !repeat {
            break;
        }
    }
    let sent = (published + failures).max(1);
    Ok(Played {
        published,
        failures,
        passes,
        wall_s: started.elapsed().as_secs_f64(),
        max_lag_s: max_lag.as_secs_f64(),
        mean_lag_s: lag_sum.as_secs_f64() / sent as f64,
        interrupted,
    })
}

/// What a replay did.
#[derive(Debug, Clone)]
pub struct Replayed {
    /// `Err` with the signal that came before the first message.
    pub played: Result<Played, Signal>,
    /// The log time the plan spans, s.
    pub span_s: f64,
}

/// Checks the file and the arguments, then plays the log on ROS 2, until its end (of the
/// last pass) or a signal. `note` gets a line for the user when the Foxglove server is up.
pub fn run(args: &ReplayArgs, note: &mut dyn FnMut(String)) -> Result<Replayed, BridgeError> {
    let stop = crate::stop::install()?;
    let plan = plan(&args.file, args)?;
    // The environment after the file: no DDS unless everything above was right.
    let (domain, networks) = ros::environment()?;
    let runtime = ros::runtime()?;
    let context = ros::context(domain, networks)?;
    let name = NodeName::new("/", "sheartwin_replay").map_err(|e| ros::ros_err("node name", e))?;
    let mut node = context
        .new_node(name, NodeOptions::new().enable_rosout(false))
        .map_err(|e| ros::ros_err("node", e))?;
    let publishers = plan
        .tracks
        .iter()
        .map(|t| {
            Ok(Republisher {
                ty: t.ty,
                publisher: ros::publisher_on(&mut node, &t.topic, t.ty.name, &t.qos)?,
            })
        })
        .collect::<Result<Vec<_>, BridgeError>>()?;
    let spinner = node.spinner().map_err(|e| ros::ros_err("spinner", e))?;
    runtime.spawn(spinner.spin());
    // One Foxglove channel per track, in track order, as the DDS publishers.
    let foxglove = match args.foxglove {
        Some(addr) => {
            let channels = plan
                .tracks
                .iter()
                .map(|t| Ros2Channel::new(t.topic.to_string(), t.ty.name, &t.qos))
                .collect::<Result<Vec<_>, _>>()?;
            let name = format!("sheartwin replay {}", args.file.display());
            let server = runtime.block_on(LiveServer::start(addr, &name, channels))?;
            note(format!(
                "Foxglove: serving the replay on ws://{} (in the app: Open connection, Foxglove WebSocket)",
                server.addr()
            ));
            Some(server)
        }
        None => None,
    };
    let mut interrupted = None;
    if args.wait_for_subscribers {
        while interrupted.is_none()
            && !publishers
                .iter()
                .all(|p| p.publisher.get_subscription_count(&node) > 0)
        {
            interrupted = stop.sleep_until(Instant::now() + Duration::from_millis(50));
        }
    }
    let interrupted = interrupted
        .or_else(|| stop.sleep_until(Instant::now() + Duration::from_secs_f64(args.delay)));
    let played = match interrupted {
        Some(signal) => Err(signal),
        None => Ok(play(
            &plan,
            &publishers,
            foxglove.as_ref(),
            args.rate,
            args.repeat,
            stop,
        )?),
    };
    // Reliable writers resend what a subscriber missed only while they exist.
    std::thread::sleep(crate::node::FLUSH);
    drop(foxglove);
    drop(publishers);
    drop(node);
    runtime.shutdown_timeout(Duration::from_secs(1));
    Ok(Replayed {
        played,
        span_s: plan.span_s(),
    })
}

#[cfg(test)]
mod tests;
