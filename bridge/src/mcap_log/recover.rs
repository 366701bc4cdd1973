//! Recovery of a damaged log (a killed run: no summary, maybe half a chunk at the end; or a
//! chunk whose bytes were corrupted): a complete file holding every record of every intact
//! chunk. A chunk is intact when it decompresses whole to its CRC; a damaged one is skipped
//! and counted, and the chunks after it are kept.
//!
//! The writer puts the schema and channel records in the file's first chunk. If that one is
//! damaged, the channels of a log of the twin (a `sheartwin` or `trace` metadata record, which
//! come after it, naming the namespace) are rebuilt from the channel table as [`McapLog`]
//! registers them, and kept only if every recovered message decodes as its channel's type.
//! Messages on a channel that is nowhere to be found are left out and counted.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::{BufWriter, Cursor, Read};
use std::path::Path;

use mcap::read::{ChunkFlattener, LinearReader, Options};
use mcap::records::{ChunkHeader, Record};
use mcap::{Compression, WriteOptions};
use msgs::channels::DEFAULT_NAMESPACE;
use msgs::AnyMessage;

use super::{read, McapLog, CHUNK_SIZE_BYTES, RUN_METADATA};
use crate::BridgeError;

/// Name of the metadata record `sheartwin import` writes (as `hil::trace` reads it).
const TRACE_METADATA: &str = "trace";

/// What a recovery kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Recovered {
    pub messages: u64,
    /// The input ended inside a record (the chunk being written when the run was killed).
    pub cut_short: bool,
    /// Chunks that were damaged (did not decompress whole to their CRC), left out.
    pub skipped_chunks: u64,
    /// The channel records were in a damaged chunk and were rebuilt from the channel table.
    pub rebuilt_channels: bool,
    /// Messages of intact chunks left out: their channel's record was in a damaged chunk.
    pub orphans: u64,
}

/// A schema or channel as recorded.
struct Schema {
    id: u16,
    name: String,
    encoding: String,
    data: Vec<u8>,
}

struct Channel {
    id: u16,
    schema_id: u16,
    topic: String,
    message_encoding: String,
    metadata: BTreeMap<String, String>,
}

/// What the first pass over the file found.
#[derive(Default)]
struct Layout {
    schemas: BTreeMap<u16, Schema>,
    channels: BTreeMap<u16, Channel>,
    metadata: Vec<mcap::records::Metadata>,
    /// Channel ids the messages of intact chunks use.
    used: BTreeSet<u16>,
}

impl Layout {
    fn take(&mut self, record: &Record) {
        match record {
            Record::Schema { header, data } => {
                self.schemas.entry(header.id).or_insert_with(|| Schema {
                    id: header.id,
                    name: header.name.clone(),
                    encoding: header.encoding.clone(),
                    data: data.to_vec(),
                });
            }
            Record::Channel(c) => {
                self.channels.entry(c.id).or_insert_with(|| Channel {
                    id: c.id,
                    schema_id: c.schema_id,
                    topic: c.topic.clone(),
                    message_encoding: c.message_encoding.clone(),
                    metadata: c.metadata.clone(),
                });
            }
            Record::Message { header, .. } => {
                self.used.insert(header.channel_id);
            }
            Record::Metadata(m) => self.metadata.push(m.clone()),
            _ => {}
        }
    }
}

/// The records of a chunk, decompressed, if it is intact: its bytes decompress to exactly its
/// declared size, at most `limit`, with its CRC. Decompressed here rather than by mcap's
/// `ChunkReader`, which takes a record length inside a chunk on trust and allocates it (a
/// corrupted one aborted `recover` with an allocation of exabytes).
fn unpack(header: &ChunkHeader, data: &[u8], limit: usize) -> Option<Vec<u8>> {
    let size = usize::try_from(header.uncompressed_size)
        .ok()
        .filter(|&n| n <= limit)?;
    let bytes = match header.compression.as_str() {
        "" => data.to_vec(),
        "zstd" => {
            // Read as it decompresses, never more than the declared size (+1 to see an
            // overlong chunk): what is held is what the chunk really holds.
            let mut out = Vec::new();
            zstd::stream::read::Decoder::with_buffer(data)
                .ok()?
                .take(size as u64 + 1)
                .read_to_end(&mut out)
                .ok()?;
            out
        }
        _ => return None,
    };
    let crc_ok = header.uncompressed_crc == 0 || crc32fast::hash(&bytes) == header.uncompressed_crc;
    (bytes.len() == size && crc_ok).then_some(bytes)
}

/// Calls `f` on every record of the file in order, a chunk's records (when it is intact) in
/// its place; returns whether the file was cut inside a record, and the damaged chunks.
fn each_record(
    path: &Path,
    bytes: &[u8],
    f: &mut dyn FnMut(&Record) -> Result<(), BridgeError>,
) -> Result<(bool, u64), BridgeError> {
    let mut damaged = 0;
    let limit = read::record_limit_bytes(bytes.len() as u64);
    let reader = LinearReader::new_with_options(bytes, Options::IgnoreEndMagic.into())
        .map_err(|e| read::read_error(path, e))?;
    for r in reader {
        match r {
            Ok(Record::Chunk { header, data }) => {
                let inner = unpack(&header, &data, limit).and_then(|inner| {
                    LinearReader::sans_magic(&inner)
                        .collect::<Result<Vec<_>, _>>()
                        .ok()
                        .map(|records| {
                            records
                                .into_iter()
                                .map(Record::into_owned)
                                .collect::<Vec<_>>()
                        })
                });
                match inner {
                    Some(records) => records.iter().try_for_each(&mut *f)?,
                    None => damaged += 1,
                }
            }
            Ok(r) => f(&r)?,
            Err(_) => return Ok((true, damaged)),
        }
    }
    Ok((false, damaged))
}

/// The schemas and channels [`McapLog`] registers for the channel table under `namespace`.
fn table_layout(namespace: &str) -> Result<Layout, BridgeError> {
    let mut log = McapLog::new(
        Cursor::new(Vec::new()),
        Path::new("the channel table"),
        namespace,
        Vec::new(),
        true,
    )?;
    log.finish()?;
    let bytes = log.into_inner().into_inner();
    let mut layout = Layout::default();
    let table = Path::new("the channel table");
    for r in ChunkFlattener::new(&bytes).map_err(|e| read::read_error(table, e))? {
        layout.take(&r.map_err(|e| read::read_error(table, e))?);
    }
    Ok(layout)
}

/// Rewrites `input` into `out`.
pub fn recover(input: &Path, out: &Path) -> Result<Recovered, BridgeError> {
    crate::outputs::check(&[("--out", out)], &[("the damaged log", input)])?;
    if input == out {
        return Err(BridgeError::Usage(
            "recover: --out must differ from the input file".into(),
        ));
    }
    let bytes = read::load(input)?;
    let header = LinearReader::new_with_options(&bytes, Options::IgnoreEndMagic.into())
        .map_err(|e| read::read_error(input, e))?
        .next();
    let (profile, library) = match header {
        Some(Ok(Record::Header(h))) => (h.profile, h.library),
        _ => {
            return Err(read::bad(
                input,
                "no MCAP header record: nothing to recover",
            ));
        }
    };
    // First pass: what the intact chunks and the top level declare and use.
    let mut layout = Layout::default();
    let (cut_short, skipped_chunks) = each_record(input, &bytes, &mut |r| {
        layout.take(r);
        Ok(())
    })?;
    // A channel whose schema is nowhere (a damaged summary's copy, say) cannot be written:
    // left out, its messages counted as orphans, rather than failing the whole recovery.
    let schemas = &layout.schemas;
    layout
        .channels
        .retain(|_, c| c.schema_id == 0 || schemas.contains_key(&c.schema_id));
    let mut rebuilt_channels = false;
    if layout
        .used
        .iter()
        .any(|id| !layout.channels.contains_key(id))
    {
        let namespace = layout
            .metadata
            .iter()
            .find(|m| m.name == RUN_METADATA || m.name == TRACE_METADATA)
            .map(|m| {
                m.metadata
                    .get("namespace")
                    .map_or(DEFAULT_NAMESPACE, String::as_str)
                    .to_string()
            });
        if let Some(namespace) = namespace {
            let table = table_layout(&namespace)?;
            layout.schemas = table.schemas;
            layout.channels = table.channels;
            rebuilt_channels = true;
        }
    }
    // A rebuilt channel's type: each of its messages must decode as it, or the table is not
    // the one the log was written with.
    let rebuilt_type = |channel_id: u16| {
        let c = layout.channels.get(&channel_id)?;
        Some(layout.schemas.get(&c.schema_id)?.name.clone())
    };

    let file = File::create(out).map_err(|e| BridgeError::io(out, e))?;
    let write_err = |e: mcap::McapError| BridgeError::McapWrite {
        path: out.to_path_buf(),
        reason: super::write_reason(&e),
    };
    let mut writer = WriteOptions::new()
        .profile(profile)
        .library(library)
        .compression(Some(Compression::Zstd))
        .compression_threads(0)
        .chunk_size(Some(CHUNK_SIZE_BYTES))
        .create(BufWriter::new(file))
        .map_err(write_err)?;
    for s in layout.schemas.values() {
        writer
            .add_schema_with_id(s.id, &s.name, &s.encoding, &s.data)
            .map_err(write_err)?;
    }
    for c in layout.channels.values() {
        writer
            .add_channel_with_id(
                c.id,
                c.schema_id,
                &c.topic,
                &c.message_encoding,
                &c.metadata,
            )
            .map_err(write_err)?;
    }
    for m in &layout.metadata {
        writer.write_metadata(m).map_err(write_err)?;
    }
    // Second pass: the messages of the intact chunks (and of the top level), in file order.
    let (mut messages, mut orphans, mut misfits) = (0, 0, 0);
    each_record(input, &bytes, &mut |r| {
        if let Record::Message { header, data } = r {
            if !layout.channels.contains_key(&header.channel_id) {
                orphans += 1;
                return Ok(());
            }
            if rebuilt_channels {
                let fits = rebuilt_type(header.channel_id)
                    .is_some_and(|ty| AnyMessage::from_cdr(&ty, data).is_ok());
                if !fits {
                    misfits += 1;
                    return Ok(());
                }
            }
            writer
                .write_to_known_channel(header, data)
                .map_err(write_err)?;
            messages += 1;
        }
        Ok(())
    })?;
    writer.finish().map_err(write_err)?;
    if misfits > 0 {
        let _ = std::fs::remove_file(out);
        return Err(read::bad(
            input,
            format!(
                "the channel records were in a damaged chunk, and the channel table rebuilt in their place does not fit {misfits} of the messages (a log of another version?): nothing recovered"
            ),
        ));
    }
    Ok(Recovered {
        messages,
        cut_short,
        skipped_chunks,
        rebuilt_channels,
        orphans,
    })
}
