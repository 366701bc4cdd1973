//! Recovery of a log cut short (a killed run: no summary, maybe half a chunk at the end):
//! a complete file holding every record of its completed chunks.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use mcap::read::{ChunkFlattener, Options};
use mcap::records::Record;
use mcap::{Compression, WriteOptions};

use super::{read, CHUNK_SIZE_BYTES};
use crate::BridgeError;

/// What a recovery kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Recovered {
    pub messages: u64,
    /// The input ended inside a record (the chunk being written when the run was killed).
    pub cut_short: bool,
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
    let mut records = ChunkFlattener::new_with_options(&bytes, Options::IgnoreEndMagic.into())
        .map_err(|e| read::read_error(input, e))?;
    let (profile, library) = match records.next() {
        Some(Ok(Record::Header(h))) => (h.profile, h.library),
        _ => {
            return Err(BridgeError::File {
                path: input.to_path_buf(),
                reason: "no MCAP header record: nothing to recover".into(),
            })
        }
    };
    let file = File::create(out).map_err(|e| BridgeError::io(out, e))?;
    let write_err = |e: mcap::McapError| BridgeError::McapWrite {
        path: out.to_path_buf(),
        reason: e.to_string(),
    };
    let mut writer = WriteOptions::new()
        .profile(profile)
        .library(library)
        .compression(Some(Compression::Zstd))
        .compression_threads(0)
        .chunk_size(Some(CHUNK_SIZE_BYTES))
        .create(BufWriter::new(file))
        .map_err(write_err)?;
    let mut messages = 0;
    let mut cut_short = false;
    for record in records {
        match record {
            Ok(Record::Schema { header, data }) => {
                writer
                    .add_schema_with_id(header.id, &header.name, &header.encoding, &data)
                    .map_err(write_err)?;
            }
            Ok(Record::Channel(c)) => {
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
            Ok(Record::Message { header, data }) => {
                writer
                    .write_to_known_channel(&header, &data)
                    .map_err(write_err)?;
                messages += 1;
            }
            Ok(Record::Metadata(m)) => writer.write_metadata(&m).map_err(write_err)?,
            // The rest (indexes, statistics, footer; we write no attachments) is rebuilt by the writer.
            Ok(_) => {}
            Err(_) => {
                cut_short = true;
                break;
            }
        }
    }
    writer.finish().map_err(write_err)?;
    Ok(Recovered {
        messages,
        cut_short,
    })
}
