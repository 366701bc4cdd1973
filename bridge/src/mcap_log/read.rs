//! Reading our logs back (recover, export, replay): whole files in memory, every failure a
//! clear error naming the file.

use std::collections::BTreeMap;
use std::path::Path;

use mcap::{McapError, Message, MessageStream, Summary, MAGIC};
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

/// The bytes of an MCAP file: refused when empty or when it lacks the MCAP magic.
pub fn load(path: &Path) -> Result<Vec<u8>, BridgeError> {
    let bytes = std::fs::read(path).map_err(|e| BridgeError::io(path, e))?;
    if bytes.is_empty() {
        return Err(bad(path, "empty file, not an MCAP log"));
    }
    if !bytes.starts_with(MAGIC) {
        return Err(bad(
            path,
            "not an MCAP file (it does not start with the MCAP magic)",
        ));
    }
    Ok(bytes)
}

/// The summary of a complete file; a file without one was cut short.
pub fn summary(path: &Path, bytes: &[u8]) -> Result<Summary, BridgeError> {
    let truncated = || {
        bad(
            path,
            "truncated MCAP (no summary and footer: was the run killed?); `sheartwin recover` rewrites its completed chunks into a complete file",
        )
    };
    if bytes.len() < 2 * MAGIC.len() || !bytes.ends_with(MAGIC) {
        return Err(truncated());
    }
    match Summary::read(bytes) {
        Ok(Some(s)) => Ok(s),
        Ok(None) => Err(truncated()),
        Err(e) => Err(read_error(path, e)),
    }
}

/// Every message of a complete file, in file order.
pub fn messages<'a>(path: &Path, bytes: &'a [u8]) -> Result<Vec<Message<'a>>, BridgeError> {
    summary(path, bytes)?;
    MessageStream::new(bytes)
        .map_err(|e| read_error(path, e))?
        .map(|m| m.map_err(|e| read_error(path, e)))
        .collect()
}

/// The metadata record named `name`, if the file has one.
pub fn metadata(
    path: &Path,
    bytes: &[u8],
    summary: &Summary,
    name: &str,
) -> Result<Option<BTreeMap<String, String>>, BridgeError> {
    match summary.metadata_indexes.iter().find(|i| i.name == name) {
        Some(index) => {
            let record = mcap::read::metadata(bytes, index).map_err(|e| read_error(path, e))?;
            Ok(Some(record.metadata))
        }
        None => Ok(None),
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
