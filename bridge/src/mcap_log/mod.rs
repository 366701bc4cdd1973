//! MCAP logs of the twin, laid out the way rosbag2's MCAP storage plugin writes them, so that
//! `ros2 bag`, Foxglove and the Python readers open them as ROS 2 bags.
//!
//! - header profile `ros2`; one schema per type (encoding `ros2msg`, name `pkg/msg/Type`,
//!   data the concatenated `.msg` texts from `msgs::schema`); one channel per topic of the
//!   channel table, message encoding `cdr`, the exact bytes the node puts on the wire;
//! - channel metadata `offered_qos_profiles` (see [`qos_yaml`]) and `topic_type_hash`;
//! - zstd chunks closed by size and by wall time, summary with statistics, chunk and message
//!   indexes, metadata records that make the run reproducible ([`RunInfo`]).
//!
//! The writer ([`McapLog`]) works over any `Write + Seek` (a file, a buffer in memory), so its
//! golden file is made from fixed samples. [`recover`] rewrites a log cut short; [`read`]
//! reads logs back.
//!
//! Time: `log_time` is the twin's sim time in nanoseconds, counted from the Unix epoch (a run
//! starts at 1970-01-01T00:00:00Z, as a sim-time bag does), kept non-decreasing per channel;
//! `publish_time` is the wall clock (Unix time) when the message was written.

pub mod read;
mod recover;

pub use recover::{recover, Recovered};

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Cursor, Seek, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions, Writer};
use msgs::channels::{ChannelId, Durability, Qos, Reliability, CHANNELS};
use msgs::schema;
use serde::Serialize;

use crate::tiers::TierChoice;
use crate::wire::DaqMessages;
use crate::BridgeError;

/// The MCAP profile rosbag2 writes.
pub const PROFILE: &str = "ros2";
pub const SCHEMA_ENCODING: &str = "ros2msg";
pub const MESSAGE_ENCODING: &str = "cdr";
/// Name of the metadata record with the run's provenance.
pub const RUN_METADATA: &str = "sheartwin";
/// rosbag2's own metadata record (its MCAP plugin reads `ROS_DISTRO` from it).
pub const ROSBAG2_METADATA: &str = "rosbag2";
/// Name of the metadata record written at the end of a particle run: how well the contact
/// solver converged ([`twin::ConvergenceReport::key_values`]).
pub const SOLVER_METADATA: &str = "sheartwin_solver";
/// The distribution whose `.msg` texts and type hashes `msgs` carries.
pub const ROS_DISTRO: &str = "kilted";

/// Chunks close at this much uncompressed data...
pub const CHUNK_SIZE_BYTES: u64 = 1024 * 1024;
/// ...or when the open chunk is this old, so a killed run loses at most this much wall time.
pub const CHUNK_MAX_AGE: Duration = Duration::from_secs(1);

/// The program version, `git describe` at build time (bridge/build.rs).
pub const VERSION: &str = env!("SHEARTWIN_GIT_DESCRIBE");

/// What makes a run reproducible, stored as the `sheartwin` metadata record.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    /// The fully resolved scene (every default and override applied), as TOML.
    pub scene_toml: String,
    pub scene_name: String,
    pub seed: u64,
    pub version: String,
    pub start_unix_ns: u64,
    pub host: String,
    pub pace: String,
    pub namespace: String,
    /// The engine's tier and settings ([`twin::Engine::identity`], [`twin::Engine::metadata`]),
    /// stored as `engine` and `engine.<key>`; see [`RunInfo::with_engine`].
    pub engine: Option<(String, Vec<(String, String)>)>,
    /// How the tier was chosen and what it states (`tier`, `tier_asked`,
    /// `tier_real_time_factor`, `tier_stated_error`, `tier_error_basis`); see
    /// [`RunInfo::with_tier`].
    pub tier: Vec<(String, String)>,
    /// Reproducible mode: version, start time and host pinned and `publish_time` = `log_time`,
    /// so that the same run gives the same bytes (golden files).
    pub reproducible: bool,
    /// Split into numbered files ([`SplitArgs`]); off by default.
    pub split: SplitArgs,
}

/// `--max-log-duration` / `--max-log-size`: a long log split into numbered files, each a
/// complete log (header, schemas, channels, metadata, summary), as rosbag2 splits a bag: the
/// log `runs/x.mcap` becomes `runs/x_0.mcap`, `runs/x_1.mcap`, ...
#[derive(clap::Args, Debug, Clone, Copy, Default, PartialEq)]
pub struct SplitArgs {
    /// Start the next numbered log file (NAME_0.mcap, NAME_1.mcap, ...) when the current one
    /// spans SECONDS of log time (sim time), at a DAQ sample.
    #[arg(long, value_name = "SECONDS")]
    pub max_log_duration: Option<f64>,
    /// Start the next numbered log file at the first DAQ sample after the current one holds
    /// BYTES on disk (it ends with the chunk then open: up to 1 MiB more, before compression).
    #[arg(long, value_name = "BYTES")]
    pub max_log_size: Option<u64>,
}

impl SplitArgs {
    pub fn is_on(&self) -> bool {
        self.max_log_duration.is_some() || self.max_log_size.is_some()
    }

    /// Refuses a duration that is not a positive number of seconds and a size of 0.
    pub fn check(&self) -> Result<(), BridgeError> {
        if let Some(d) = self.max_log_duration {
            crate::scene_file::check_sim_time("--max-log-duration", d)?;
        }
        if self.max_log_size == Some(0) {
            return Err(BridgeError::Usage(
                "--max-log-size 0: must be at least one byte".into(),
            ));
        }
        Ok(())
    }

    /// File `index` of a split log at `path`: `runs/x.mcap` gives `runs/x_3.mcap`.
    pub fn numbered(path: &Path, index: u32) -> PathBuf {
        let stem = path
            .file_stem()
            .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
        let name = match path.extension() {
            Some(ext) => format!("{stem}_{index}.{}", ext.to_string_lossy()),
            None => format!("{stem}_{index}"),
        };
        path.with_file_name(name)
    }
}

impl RunInfo {
    /// Provenance of a run on `scene` starting now on this machine.
    pub fn new(
        scene: &twin::Scene,
        pace: &str,
        namespace: &str,
        reproducible: bool,
    ) -> Result<RunInfo, BridgeError> {
        let scene_toml = toml::to_string(scene)
            .map_err(|e| BridgeError::Usage(format!("scene does not serialise to TOML: {e}")))?;
        let (version, start_unix_ns, host) = if reproducible {
            ("reproducible".to_string(), 0, "reproducible".to_string())
        } else {
            (VERSION.to_string(), unix_now_ns(), host_name())
        };
        Ok(RunInfo {
            scene_toml,
            scene_name: scene.name.clone(),
            seed: scene.seed,
            version,
            start_unix_ns,
            host,
            pace: pace.to_string(),
            namespace: namespace.to_string(),
            engine: None,
            tier: Vec::new(),
            reproducible,
            split: SplitArgs::default(),
        })
    }

    /// The log is split into numbered files as `split` says.
    pub fn with_split(mut self, split: SplitArgs) -> RunInfo {
        self.split = split;
        self
    }

    /// The run is `engine`'s: its tier and settings go into the record too.
    pub fn with_engine(mut self, engine: &dyn twin::Engine) -> RunInfo {
        let settings = engine
            .metadata()
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect();
        self.engine = Some((engine.identity().tier.to_string(), settings));
        self
    }

    /// The run's tier was chosen so: [`TierChoice::metadata`] goes into the record.
    pub fn with_tier(mut self, choice: &TierChoice) -> RunInfo {
        self.tier = choice.metadata();
        self
    }

    fn metadata(&self) -> BTreeMap<String, String> {
        let entries = [
            ("scene_toml", self.scene_toml.clone()),
            ("scene_name", self.scene_name.clone()),
            ("seed", self.seed.to_string()),
            ("version", self.version.clone()),
            ("start_time_utc", utc_text(self.start_unix_ns)),
            ("start_time_unix_ns", self.start_unix_ns.to_string()),
            ("host", self.host.clone()),
            ("pace", self.pace.clone()),
            ("namespace", self.namespace.clone()),
            (
                "log_time",
                "sim time in ns since the Unix epoch (sim time 0 = 1970-01-01T00:00:00Z)".into(),
            ),
            (
                "publish_time",
                if self.reproducible {
                    "equal to log_time (reproducible mode)".into()
                } else {
                    "wall clock (Unix time, ns) when the message was written".into()
                },
            ),
        ];
        let engine = self.engine.iter().flat_map(|(tier, settings)| {
            std::iter::once(("engine".to_string(), tier.clone())).chain(
                settings
                    .iter()
                    .map(|(k, v)| (format!("engine.{k}"), v.clone())),
            )
        });
        entries
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .chain(engine)
            .chain(self.tier.iter().cloned())
            .collect()
    }
}

/// `runs/<start, UTC>_<scene>.mcap`, e.g. `runs/20261214T220500Z_small.mcap`; a second run
/// started in the same second gets `_2`, `_3`, ... rather than overwriting the first.
/// A write error with the errors under it, so that a full disk says so ("I/O error from
/// writing, or reading a compression stream: No space left on device (os error 28)").
pub(crate) fn write_reason(e: &mcap::McapError) -> String {
    let mut text = e.to_string();
    let mut source = std::error::Error::source(e);
    while let Some(s) = source {
        text.push_str(": ");
        text.push_str(&s.to_string());
        source = s.source();
    }
    text
}

pub fn default_path(info: &RunInfo) -> PathBuf {
    default_path_in(Path::new("runs"), info)
}

fn default_path_in(dir: &Path, info: &RunInfo) -> PathBuf {
    let start: String = utc_text(info.start_unix_ns)
        .chars()
        .filter(|c| *c != '-' && *c != ':')
        .collect();
    let scene: String = info
        .scene_name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    std::iter::once(String::new())
        .chain((2u32..).map(|n| format!("_{n}")))
        .map(|suffix| dir.join(format!("{start}_{scene}{suffix}.mcap")))
        .find(|p| !p.exists())
        .expect("some numbered name is free")
}

pub fn unix_now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Sim time in seconds as a log time: nanoseconds since the Unix epoch, rounded.
pub fn sim_log_time_ns(time_s: f64) -> u64 {
    if time_s.is_finite() && time_s > 0.0 {
        (time_s * 1e9).round() as u64
    } else {
        0
    }
}

fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .ok()
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown".to_string())
}

/// `YYYY-MM-DDTHH:MM:SSZ` of a Unix time (proleptic Gregorian, UTC).
pub fn utc_text(unix_ns: u64) -> String {
    let secs = unix_ns / 1_000_000_000;
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// `offered_qos_profiles` as rosbag2 stores it: a YAML sequence (one profile per publisher,
/// here the node's one) in yaml-cpp's block layout, with the policies as integers (rmw enum
/// values). Every rosbag2 generation reads integers: Foxy to Iron only parse integers, and
/// Jazzy and later still parse them for bags of metadata version <= 8, which is the version
/// the MCAP plugin reports for a bare `.mcap` file (string names would fail there). Durations
/// are 0/0 (unspecified, the rmw default), which even the oldest reader's 32-bit parse takes.
pub fn qos_yaml(qos: &Qos) -> String {
    // rmw_qos_*_policy_e: KEEP_LAST 1; RELIABLE 1, BEST_EFFORT 2; TRANSIENT_LOCAL 1,
    // VOLATILE 2; liveliness AUTOMATIC 1.
    let reliability = match qos.reliability {
        Reliability::Reliable => 1,
        Reliability::BestEffort => 2,
    };
    let durability = match qos.durability {
        Durability::TransientLocal => 1,
        Durability::Volatile => 2,
    };
    let zero = "\n    sec: 0\n    nsec: 0";
    format!(
        "- history: 1\n  depth: {}\n  reliability: {reliability}\n  durability: {durability}\n  deadline:{zero}\n  lifespan:{zero}\n  liveliness: 1\n  liveliness_lease_duration:{zero}\n  avoid_ros_namespace_conventions: false",
        qos.depth
    )
}

/// A ROS 2 channel as the log describes it, and the Foxglove server ([`crate::foxglove`])
/// advertises it: topic, schema (encoding [`SCHEMA_ENCODING`], named by the type, the
/// concatenated `.msg` texts) and rosbag2's channel metadata (`offered_qos_profiles`,
/// `topic_type_hash`). Messages on it are [`MESSAGE_ENCODING`].
#[derive(Debug, Clone, PartialEq)]
pub struct Ros2Channel {
    pub topic: String,
    pub type_name: &'static str,
    pub schema_text: String,
    pub metadata: BTreeMap<String, String>,
}

impl Ros2Channel {
    pub fn new(topic: String, type_name: &'static str, qos: &Qos) -> Result<Self, BridgeError> {
        let metadata = BTreeMap::from([
            ("offered_qos_profiles".to_string(), qos_yaml(qos)),
            ("topic_type_hash".to_string(), schema::type_hash(type_name)?),
        ]);
        Ok(Ros2Channel {
            topic,
            type_name,
            schema_text: schema::mcap_schema(type_name)?,
            metadata,
        })
    }

    /// Every row of the channel table under `namespace`, in table order.
    pub fn table(namespace: &str) -> Result<Vec<(ChannelId, Ros2Channel)>, BridgeError> {
        CHANNELS
            .iter()
            .map(|c| {
                Ok((
                    c.id,
                    Ros2Channel::new(c.resolve(namespace), c.type_name, &c.qos)?,
                ))
            })
            .collect()
    }
}

/// An open log over `W` (a file by default): every channel of the table registered,
/// messages appended as they come.
pub struct McapLog<W: Write + Seek = BufWriter<File>> {
    /// Names the log in errors (its file).
    path: PathBuf,
    writer: Writer<W>,
    /// Per table row: MCAP channel id, next sequence number, last log time.
    channels: Vec<(ChannelId, u16, u32, u64)>,
    chunk_opened: Option<Instant>,
    reproducible: bool,
    /// The sim time of the latest DAQ sample logged: the twin's time as far as the log knows.
    latest_ns: u64,
    /// The first write error: every later call returns it, so none goes unnoticed.
    failed: Option<String>,
    /// Splitting into numbered files, when asked.
    split: Option<Splitter<W>>,
}

/// What a split log needs to start its next file.
struct Splitter<W> {
    args: SplitArgs,
    /// The log's path as given; its files are [`SplitArgs::numbered`].
    base: PathBuf,
    index: u32,
    open: fn(&Path) -> std::io::Result<W>,
    namespace: String,
    records: Vec<(String, BTreeMap<String, String>)>,
    /// The first DAQ sample's log time in the current file.
    file_start_ns: Option<u64>,
    /// Messages of the files already finished.
    finished_messages: u64,
}

impl McapLog {
    /// Creates `path` (and its parent folders) and writes header, schemas, channels and the
    /// metadata records, so even a run killed at once leaves them readable.
    pub fn create(path: &Path, info: &RunInfo) -> Result<McapLog, BridgeError> {
        let records = vec![(RUN_METADATA, info.metadata())];
        if !info.split.is_on() {
            return McapLog::create_with(path, &info.namespace, records, info.reproducible);
        }
        info.split.check()?;
        let first = SplitArgs::numbered(path, 0);
        let mut log = McapLog::create_with(&first, &info.namespace, records, info.reproducible)?;
        log.split = Some(Splitter {
            args: info.split,
            base: path.to_path_buf(),
            index: 0,
            open: |p| Ok(BufWriter::new(File::create(p)?)),
            namespace: info.namespace.clone(),
            records: vec![(RUN_METADATA.to_string(), info.metadata())],
            file_start_ns: None,
            finished_messages: 0,
        });
        Ok(log)
    }

    /// A run log into a buffer in memory (named `name` in errors), as [`McapLog::create`]
    /// writes a file.
    pub fn in_memory(name: &Path, info: &RunInfo) -> Result<McapLog<Cursor<Vec<u8>>>, BridgeError> {
        McapLog::new(
            Cursor::new(Vec::new()),
            name,
            &info.namespace,
            vec![(RUN_METADATA, info.metadata())],
            info.reproducible,
        )
    }

    /// As [`McapLog::create`], for any log in the node's channel table under `namespace`
    /// (a run, an imported trace): see [`McapLog::new`].
    pub fn create_with(
        path: &Path,
        namespace: &str,
        records: Vec<(&str, BTreeMap<String, String>)>,
        reproducible: bool,
    ) -> Result<McapLog, BridgeError> {
        let file = File::create(path).map_err(|e| BridgeError::io(path, e))?;
        McapLog::new(BufWriter::new(file), path, namespace, records, reproducible)
    }
}

impl<W: Write + Seek> McapLog<W> {
    /// A log written to `out` (named `path` in errors), every channel of the table under
    /// `namespace`: `records` are written as metadata records, followed by rosbag2's own.
    /// `reproducible` pins the library name to `sheartwin`, sets `publish_time` =
    /// `log_time` and closes chunks by size only, so the same messages give the same bytes.
    pub fn new(
        out: W,
        path: &Path,
        namespace: &str,
        records: Vec<(&str, BTreeMap<String, String>)>,
        reproducible: bool,
    ) -> Result<McapLog<W>, BridgeError> {
        let library = if reproducible {
            "sheartwin".to_string()
        } else {
            format!("sheartwin {VERSION}")
        };
        let options = WriteOptions::new()
            .profile(PROFILE)
            .library(library)
            .compression(Some(Compression::Zstd))
            // One thread: the bytes depend on nothing but the data (golden files).
            .compression_threads(0)
            .chunk_size(Some(CHUNK_SIZE_BYTES));
        let write_err = |e: mcap::McapError| BridgeError::McapWrite {
            path: path.to_path_buf(),
            reason: write_reason(&e),
        };
        let mut writer = options.create(out).map_err(write_err)?;
        let mut channels = Vec::with_capacity(CHANNELS.len());
        for (table_id, c) in Ros2Channel::table(namespace)? {
            let schema_id = writer
                .add_schema(c.type_name, SCHEMA_ENCODING, c.schema_text.as_bytes())
                .map_err(write_err)?;
            let id = writer
                .add_channel(schema_id, &c.topic, MESSAGE_ENCODING, &c.metadata)
                .map_err(write_err)?;
            channels.push((table_id, id, 0, 0));
        }
        let rosbag2 = BTreeMap::from([("ROS_DISTRO".to_string(), ROS_DISTRO.to_string())]);
        for (name, metadata) in records.into_iter().chain([(ROSBAG2_METADATA, rosbag2)]) {
            writer
                .write_metadata(&Metadata {
                    name: name.to_string(),
                    metadata,
                })
                .map_err(write_err)?;
        }
        writer.flush().map_err(write_err)?;
        Ok(McapLog {
            path: path.to_path_buf(),
            writer,
            channels,
            chunk_opened: None,
            reproducible,
            latest_ns: 0,
            failed: None,
            split: None,
        })
    }
    fn write_err(&mut self, e: mcap::McapError) -> BridgeError {
        let reason = self.failed.get_or_insert_with(|| write_reason(&e)).clone();
        BridgeError::McapWrite {
            path: self.path.clone(),
            reason,
        }
    }

    fn check(&self) -> Result<(), BridgeError> {
        match &self.failed {
            Some(reason) => Err(BridgeError::McapWrite {
                path: self.path.clone(),
                reason: reason.clone(),
            }),
            None => Ok(()),
        }
    }

    /// Appends wire bytes (CDR with its encapsulation header) on a channel. `log_time_ns` is
    /// raised to the channel's last log time if it is earlier (after a reset, say).
    pub fn write_raw(
        &mut self,
        id: ChannelId,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), BridgeError> {
        self.check()?;
        let row = self
            .channels
            .iter_mut()
            .find(|r| r.0 == id)
            .expect("every ChannelId has a row in CHANNELS");
        let log_time = log_time_ns.max(row.3);
        let header = MessageHeader {
            channel_id: row.1,
            sequence: row.2,
            log_time,
            publish_time: if self.reproducible {
                log_time
            } else {
                publish_time_ns
            },
        };
        row.2 = row.2.wrapping_add(1);
        row.3 = log_time;
        if let Err(e) = self.writer.write_to_known_channel(&header, data) {
            return Err(self.write_err(e));
        }
        self.chunk_opened.get_or_insert_with(Instant::now);
        self.tick()
    }

    /// Appends a message, serialised exactly as the node publishes it.
    pub fn write<M: Serialize>(
        &mut self,
        id: ChannelId,
        log_time_ns: u64,
        publish_time_ns: u64,
        message: &M,
    ) -> Result<(), BridgeError> {
        let bytes = msgs::cdr::to_cdr(message)?;
        self.write_raw(id, log_time_ns, publish_time_ns, &bytes)
    }

    /// An event (a log line, a report), logged at the sim time of the latest DAQ sample.
    pub fn write_now<M: Serialize>(
        &mut self,
        id: ChannelId,
        publish_time_ns: u64,
        message: &M,
    ) -> Result<(), BridgeError> {
        self.write(id, self.latest_ns, publish_time_ns, message)
    }

    /// Every DAQ-rate channel of one sample, at the sample's sim time, in table order (a
    /// split log starts its next file first when the current one is full).
    pub fn write_daq(&mut self, m: &DaqMessages, publish_time_ns: u64) -> Result<(), BridgeError> {
        let t = u64::try_from(m.stamp.as_ns()).unwrap_or(0);
        self.latest_ns = self.latest_ns.max(t);
        if self.split_due(t)? {
            self.next_file()?;
        }
        if let Some(s) = &mut self.split {
            s.file_start_ns.get_or_insert(t);
        }
        for (id, message) in &m.messages {
            self.write(*id, t, publish_time_ns, message)?;
        }
        Ok(())
    }

    /// Appends a metadata record, for what is known only as the run ends (the solver's
    /// convergence, [`SOLVER_METADATA`]).
    pub fn write_metadata(
        &mut self,
        name: &str,
        metadata: BTreeMap<String, String>,
    ) -> Result<(), BridgeError> {
        self.check()?;
        let record = Metadata {
            name: name.to_string(),
            metadata,
        };
        // The writer closes the open chunk first.
        self.chunk_opened = None;
        match self.writer.write_metadata(&record) {
            Ok(()) => Ok(()),
            Err(e) => Err(self.write_err(e)),
        }
    }

    /// Closes the open chunk if it is older than [`CHUNK_MAX_AGE`]; call it at least once a
    /// second while a run is idle (writes call it too).
    /// (Not in reproducible mode: chunk boundaries must not depend on the machine's speed.)
    pub fn tick(&mut self) -> Result<(), BridgeError> {
        if !self.reproducible
            && self
                .chunk_opened
                .is_some_and(|t| t.elapsed() >= CHUNK_MAX_AGE)
        {
            self.chunk_opened = None;
            if let Err(e) = self.writer.flush() {
                return Err(self.write_err(e));
            }
        }
        Ok(())
    }

    /// Writes the last chunk, the summary and the footer and flushes; returns the message
    /// count (of every file, for a split log).
    pub fn finish(&mut self) -> Result<u64, BridgeError> {
        self.check()?;
        let earlier = self.split.as_ref().map_or(0, |s| s.finished_messages);
        match self.writer.finish() {
            Ok(summary) => Ok(earlier + summary.stats.map_or(0, |s| s.message_count)),
            Err(e) => Err(self.write_err(e)),
        }
    }

    /// The files written: 1, or for a split log its numbered files so far.
    pub fn files(&self) -> u32 {
        self.split.as_ref().map_or(1, |s| s.index + 1)
    }

    /// Whether a split log's current file is full before a sample at `t_ns`.
    fn split_due(&self, t_ns: u64) -> Result<bool, BridgeError> {
        let Some(s) = &self.split else {
            return Ok(false);
        };
        let long = match (s.args.max_log_duration, s.file_start_ns) {
            (Some(d), Some(start)) => t_ns.saturating_sub(start) as f64 >= d * 1e9 - 0.5,
            _ => false,
        };
        let big = match s.args.max_log_size {
            Some(max) if s.file_start_ns.is_some() => {
                let len = std::fs::metadata(&self.path)
                    .map_err(|e| BridgeError::io(&self.path, e))?
                    .len();
                len >= max
            }
            _ => false,
        };
        Ok(long || big)
    }

    /// Finishes the current file of a split log and starts the next, a complete log again
    /// (header, schemas, channels, metadata), the channels' sequence numbers going on.
    fn next_file(&mut self) -> Result<(), BridgeError> {
        self.check()?;
        if self.split.is_none() {
            return Ok(());
        }
        let finished = match self.writer.finish() {
            Ok(summary) => summary.stats.map_or(0, |st| st.message_count),
            Err(e) => return Err(self.write_err(e)),
        };
        let s = self.split.as_mut().expect("a split log");
        s.finished_messages += finished;
        s.index += 1;
        s.file_start_ns = None;
        let path = SplitArgs::numbered(&s.base, s.index);
        let out = (s.open)(&path).map_err(|e| BridgeError::io(&path, e))?;
        let records = s
            .records
            .iter()
            .map(|(name, m)| (name.as_str(), m.clone()))
            .collect();
        let next = McapLog::new(out, &path, &s.namespace, records, self.reproducible)?;
        // The same table in the same order: the same channel ids.
        debug_assert!(next
            .channels
            .iter()
            .zip(&self.channels)
            .all(|(a, b)| a.1 == b.1));
        self.writer = next.writer;
        self.path = path;
        self.chunk_opened = None;
        Ok(())
    }

    /// The finished log's writer (`finish` first), e.g. the bytes of an in-memory log.
    pub fn into_inner(self) -> W {
        self.writer.into_inner()
    }
}

#[cfg(test)]
mod tests;
