//! Reading logs back (export, replay, hil traces): a [`Log`] reads the summary and metadata
//! of a file and streams its messages chunk by chunk, so memory does not grow with the log's
//! length; every failure is a clear error naming the file. ([`load`] reads a whole file, for
//! `recover`, which repairs what has no summary to seek by.)

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::io::MessageReader;
use mcap::sans_io::{
    IndexedReadEvent, IndexedReader, IndexedReaderOptions, LinearReaderOptions, SummaryReadEvent,
    SummaryReader, SummaryReaderOptions,
};
use mcap::{McapError, Message, Summary, MAGIC};
use msgs::cdr::from_cdr;
use msgs::channels::{Durability, Qos, Reliability};
use serde::de::DeserializeOwned;

use crate::BridgeError;

pub fn bad(path: &Path, reason: impl Into<String>) -> BridgeError {
    BridgeError::File {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// A logged message decoded as `T`; a failure names the file and the topic.
pub fn decode<T: DeserializeOwned>(
    path: &Path,
    topic: &str,
    data: &[u8],
) -> Result<T, BridgeError> {
    from_cdr(data).map_err(|e| bad(path, format!("a message on {topic} does not decode: {e}")))
}

pub fn read_error(path: &Path, e: McapError) -> BridgeError {
    bad(path, format!("unreadable MCAP: {e}"))
}

fn empty(path: &Path) -> BridgeError {
    bad(path, "empty file, not an MCAP log")
}

fn no_magic(path: &Path) -> BridgeError {
    bad(
        path,
        "not an MCAP file (it does not start with the MCAP magic)",
    )
}

fn truncated(path: &Path) -> BridgeError {
    bad(
        path,
        "truncated MCAP (no summary and footer: was the run killed?); `sheartwin recover` rewrites its completed chunks into a complete file",
    )
}

/// The longest record, or decompressed chunk, a reader takes from a file of `len_bytes`: 64
/// times the file (a chunk of our logs decompresses to a few times its size; 1 MiB at most
/// as written), at least 8 MiB and at most 64 MiB. A hostile length field beyond it is an
/// error, not an allocation: what a reader holds stays within a small multiple of it.
pub fn record_limit_bytes(len_bytes: u64) -> usize {
    const MIN: u64 = 8 << 20;
    const MAX: u64 = 64 << 20;
    len_bytes.saturating_mul(64).clamp(MIN, MAX) as usize
}

/// The bytes of an MCAP file: refused when empty or when it lacks the MCAP magic.
pub fn load(path: &Path) -> Result<Vec<u8>, BridgeError> {
    let bytes = std::fs::read(path).map_err(|e| BridgeError::io(path, e))?;
    if bytes.is_empty() {
        return Err(empty(path));
    }
    if !bytes.starts_with(MAGIC) {
        return Err(no_magic(path));
    }
    Ok(bytes)
}

/// A complete MCAP file opened for reading: its summary in memory, its messages on disk.
pub struct Log {
    pub path: PathBuf,
    pub summary: Summary,
    file: File,
    len_bytes: u64,
}

impl Log {
    /// Opens `path`: refused when empty, without the MCAP magic, or cut short (no summary).
    pub fn open(path: &Path) -> Result<Log, BridgeError> {
        let io = |e| BridgeError::io(path, e);
        let mut file = File::open(path).map_err(io)?;
        let len_bytes = file.metadata().map_err(io)?.len();
        if len_bytes == 0 {
            return Err(empty(path));
        }
        let mut start = Vec::with_capacity(MAGIC.len());
        (&mut file)
            .take(MAGIC.len() as u64)
            .read_to_end(&mut start)
            .map_err(io)?;
        if start != MAGIC {
            return Err(no_magic(path));
        }
        if len_bytes < 2 * MAGIC.len() as u64 {
            return Err(truncated(path));
        }
        let mut end = [0u8; 8];
        file.seek(SeekFrom::End(-(MAGIC.len() as i64)))
            .map_err(io)?;
        file.read_exact(&mut end).map_err(io)?;
        if end[..] != MAGIC[..] {
            return Err(truncated(path));
        }
        let mut reader = SummaryReader::new_with_options(
            SummaryReaderOptions::default()
                .with_file_size(len_bytes)
                .with_record_length_limit(record_limit_bytes(len_bytes)),
        );
        while let Some(event) = reader.next_event() {
            match event.map_err(|e| read_error(path, e))? {
                SummaryReadEvent::ReadRequest(n) => {
                    let read = file.read(reader.insert(n)).map_err(io)?;
                    reader.notify_read(read);
                }
                SummaryReadEvent::SeekRequest(to) => {
                    // A damaged footer points anywhere: past the end is an error that says
                    // so, not the seek's EINVAL.
                    let target = match to {
                        SeekFrom::Start(n) => Some(n),
                        SeekFrom::End(d) => len_bytes.checked_add_signed(d),
                        SeekFrom::Current(d) => {
                            file.stream_position().map_err(io)?.checked_add_signed(d)
                        }
                    };
                    let Some(target) = target.filter(|&t| t <= len_bytes) else {
                        return Err(bad(
                            path,
                            "unreadable MCAP: its footer or summary points past the end of the file",
                        ));
                    };
                    reader.notify_seeked(file.seek(SeekFrom::Start(target)).map_err(io)?);
                }
            }
        }
        let summary = reader.finish().ok_or_else(|| truncated(path))?;
        Ok(Log {
            path: path.to_path_buf(),
            summary,
            file,
            len_bytes,
        })
    }

    /// Every channel's topic, sorted (for messages that name what a log has).
    pub fn topics(&self) -> Vec<&str> {
        let mut topics: Vec<&str> = self
            .summary
            .channels
            .values()
            .map(|c| c.topic.as_str())
            .collect();
        topics.sort_unstable();
        topics
    }

    /// The metadata record named `name`, if the file has one.
    pub fn metadata(
        &mut self,
        name: &str,
    ) -> Result<Option<BTreeMap<String, String>>, BridgeError> {
        let Some(index) = self
            .summary
            .metadata_indexes
            .iter()
            .find(|i| i.name == name)
        else {
            return Ok(None);
        };
        let bad_index = || read_error(&self.path, McapError::BadIndex);
        let end = index
            .offset
            .checked_add(index.length)
            .ok_or_else(bad_index)?;
        if end > self.len_bytes {
            return Err(bad_index());
        }
        let mut record = vec![0; usize::try_from(index.length).map_err(|_| bad_index())?];
        let io = |e| BridgeError::io(&self.path, e);
        self.file.seek(SeekFrom::Start(index.offset)).map_err(io)?;
        self.file.read_exact(&mut record).map_err(io)?;
        let mut records = mcap::read::LinearReader::sans_magic(&record);
        match (records.next(), records.next()) {
            (Some(Ok(mcap::records::Record::Metadata(m))), None) => Ok(Some(m.metadata)),
            (Some(Err(e)), _) => Err(read_error(&self.path, e)),
            _ => Err(bad_index()),
        }
    }

    /// The opened file again, at its start: every pass reads the file that was checked,
    /// even if its path has since been replaced. (The handles share one position: use one
    /// reader at a time.)
    fn reopen(&self) -> Result<File, BridgeError> {
        let io = |e| BridgeError::io(&self.path, e);
        let mut file = self.file.try_clone().map_err(io)?;
        file.seek(SeekFrom::Start(0)).map_err(io)?;
        Ok(file)
    }

    /// Every message, in file order, read a record (a chunk) at a time.
    pub fn messages(&self) -> Result<Messages, BridgeError> {
        let file = self.reopen()?;
        Ok(Messages {
            path: self.path.clone(),
            reader: MessageReader::new_with_options(
                BufReader::new(file),
                LinearReaderOptions::default()
                    .with_record_length_limit(record_limit_bytes(self.len_bytes)),
            ),
        })
    }

    /// Every message of the file's chunks in log-time order (equal times in file order),
    /// holding the chunks that overlap in time. Messages outside chunks are not indexed and
    /// not read.
    pub fn messages_by_log_time(&self) -> Result<ByLogTime<'_>, BridgeError> {
        let file = self.reopen()?;
        Ok(ByLogTime {
            log: self,
            file,
            reader: IndexedReader::new_with_options(
                &self.summary,
                IndexedReaderOptions {
                    record_length_limit: Some(record_limit_bytes(self.len_bytes)),
                    ..IndexedReaderOptions::default()
                },
            )
            .map_err(|e| read_error(&self.path, e))?,
            buffer: Vec::new(),
            done: false,
        })
    }
}

/// The messages of a [`Log`] in file order (see [`Log::messages`]).
pub struct Messages {
    path: PathBuf,
    reader: MessageReader<BufReader<File>>,
}

impl Iterator for Messages {
    type Item = Result<Message<'static>, BridgeError>;

    fn next(&mut self) -> Option<Self::Item> {
        Some(self.reader.next()?.map_err(|e| read_error(&self.path, e)))
    }
}

/// The messages of a [`Log`] in log-time order (see [`Log::messages_by_log_time`]).
pub struct ByLogTime<'a> {
    log: &'a Log,
    file: File,
    reader: IndexedReader,
    buffer: Vec<u8>,
    done: bool,
}

impl ByLogTime<'_> {
    fn step(&mut self) -> Result<Option<Message<'static>>, BridgeError> {
        let path = &self.log.path;
        let io = |e| BridgeError::io(path, e);
        while let Some(event) = self.reader.next_event() {
            match event.map_err(|e| read_error(path, e))? {
                IndexedReadEvent::ReadChunkRequest { offset, length } => {
                    self.file.seek(SeekFrom::Start(offset)).map_err(io)?;
                    self.buffer.resize(length, 0);
                    self.file.read_exact(&mut self.buffer).map_err(io)?;
                    self.reader
                        .insert_chunk_record_data(offset, &self.buffer)
                        .map_err(|e| read_error(path, e))?;
                }
                IndexedReadEvent::Message { header, data } => {
                    let channel = self
                        .log
                        .summary
                        .channels
                        .get(&header.channel_id)
                        .ok_or_else(|| {
                            read_error(
                                path,
                                McapError::UnknownChannel(header.sequence, header.channel_id),
                            )
                        })?;
                    return Ok(Some(Message {
                        channel: channel.clone(),
                        sequence: header.sequence,
                        log_time: header.log_time,
                        publish_time: header.publish_time,
                        data: std::borrow::Cow::Owned(data.to_vec()),
                    }));
                }
            }
        }
        Ok(None)
    }
}

impl Iterator for ByLogTime<'_> {
    type Item = Result<Message<'static>, BridgeError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let m = self.step().transpose();
        if !matches!(m, Some(Ok(_))) {
            self.done = true;
        }
        m
    }
}

/// rmw's default keep-last depth for `keep_all` or depth 0: history never affects matching,
/// and a deep queue keeps a slow subscriber from losing what a keep-all publisher kept.
const KEEP_ALL_DEPTH: usize = 1000;

/// The first profile of an `offered_qos_profiles` YAML (the inverse of [`super::qos_yaml`]):
/// history, depth, reliability and durability, as the rmw integers we (and rosbag2 up to
/// Iron) write or as the names Jazzy and later write (`keep_last`, `reliable`, ...).
/// `system_default` is the rmw default for a publisher (reliable, volatile), `best_available`
/// the highest level (reliable, transient local). `Ok(None)`: no profile (an empty
/// sequence, as rosbag2 writes for a topic recorded without publishers).
pub fn offered_qos(yaml: &str) -> Result<Option<Qos>, String> {
    let mut fields = BTreeMap::new();
    let mut profiles = 0;
    for line in yaml.lines().filter(|l| !l.trim().is_empty()) {
        let line = match line.strip_prefix("- ") {
            Some(rest) => {
                profiles += 1;
                rest
            }
            // Nested keys (durations' sec/nsec) are deeper than two spaces.
            None => match line.strip_prefix("  ") {
                Some(rest) if !rest.starts_with(' ') => rest,
                _ => continue,
            },
        };
        if profiles > 1 {
            break;
        }
        if let Some((key, value)) = line.split_once(':') {
            let value = value.trim().trim_matches(|c| c == '"' || c == '\'');
            fields.insert(key.trim().to_string(), value.to_string());
        }
    }
    if profiles == 0 {
        return match yaml.trim() {
            "" | "[]" => Ok(None),
            _ => Err("not a YAML sequence of QoS profiles".into()),
        };
    }
    let field = |key: &str| {
        fields
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| format!("QoS profile without `{key}`"))
    };
    let bad = |key: &str, value: &str| format!("QoS `{key}: {value}` not understood");
    let keep_all = match field("history")? {
        "0" | "system_default" | "1" | "keep_last" => false,
        "2" | "keep_all" => true,
        other => return Err(bad("history", other)),
    };
    let depth = match fields.get("depth") {
        Some(d) => d.parse::<usize>().map_err(|_| bad("depth", d))?,
        None => 0,
    };
    let reliability = match field("reliability")? {
        "0" | "system_default" | "1" | "reliable" | "4" | "best_available" => Reliability::Reliable,
        "2" | "best_effort" => Reliability::BestEffort,
        other => return Err(bad("reliability", other)),
    };
    let durability = match field("durability")? {
        "1" | "transient_local" | "4" | "best_available" => Durability::TransientLocal,
        "0" | "system_default" | "2" | "volatile" => Durability::Volatile,
        other => return Err(bad("durability", other)),
    };
    Ok(Some(Qos {
        reliability,
        durability,
        depth: if keep_all || depth == 0 {
            KEEP_ALL_DEPTH
        } else {
            depth
        },
    }))
}
