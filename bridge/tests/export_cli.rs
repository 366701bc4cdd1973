//! `export` and `recover` on logs that are valid MCAP but not what they expect (issue 17 item
//! 12): an MCAP that is no log of the twin is refused (exit 2) naming what it holds, a log of
//! the twin with no message says there is nothing to export (exit 0: the file is right, its
//! run stopped before a sample), and `recover` keeps every intact chunk after a damaged first
//! one, saying how many it skipped.

mod common;

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use bridge::mcap_log::{McapLog, RunInfo};
use common::{assert_refused, path_str, scratch, sheartwin, stderr};

fn file(name: &str) -> PathBuf {
    scratch("export-cli", name)
}

/// A valid MCAP written by the mcap crate alone: `topics` with one message each.
fn foreign(path: &Path, topics: &[&str]) {
    let out = BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::Writer::new(out).unwrap();
    for t in topics {
        let schema = w.add_schema("Foo", "jsonschema", b"{}").unwrap();
        let channel = w.add_channel(schema, t, "json", &BTreeMap::new()).unwrap();
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: 1,
            publish_time: 1,
        };
        w.write_to_known_channel(&header, b"{}").unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn an_mcap_that_is_no_log_of_the_twin_is_refused_and_an_empty_log_says_so() {
    let csv = file("csv");
    let other = file("other.mcap");
    foreign(&other, &["/camera/image", "/imu"]);
    assert_refused(
        &sheartwin(&["export", path_str(&other), "--csv", path_str(&csv)]),
        &["not a log of the twin", "it has /camera/image, /imu"],
    );
    let empty = file("empty_valid.mcap");
    foreign(&empty, &[]);
    assert_refused(
        &sheartwin(&["export", path_str(&empty), "--csv", path_str(&csv)]),
        &["not a log of the twin", "it has no channels"],
    );
    assert!(!csv.exists(), "a CSV folder for nothing");

    // The log of a run stopped before its first sample: complete, and nothing in it.
    let log = file("no_sample.mcap");
    let scene = twin::Scene::default();
    let info = RunInfo::new(&scene, "fast", "/sheartwin", true).unwrap();
    McapLog::create(&log, &info).unwrap().finish().unwrap();
    let o = sheartwin(&["export", path_str(&log), "--csv", path_str(&csv)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("nothing to export"), "{}", stderr(&o));
}

#[test]
fn recover_keeps_the_chunks_after_a_damaged_first_one() {
    let log = file("run.mcap");
    let o = sheartwin(&[
        "record",
        "--scene",
        "scenes/small.toml",
        "--tier",
        "continuum",
        "--sim-time",
        "0.05",
        "--mcap",
        path_str(&log),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut bytes = std::fs::read(&log).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let total = summary.stats.as_ref().unwrap().message_count;
    // The first chunk (the writer's schemas and channels): bytes flipped in its data.
    let first = &summary.chunk_indexes[0];
    let mid = (first.chunk_start_offset + first.chunk_length / 2) as usize;
    for b in &mut bytes[mid..mid + 16] {
        *b ^= 0xA5;
    }
    let damaged = file("damaged.mcap");
    std::fs::write(&damaged, &bytes).unwrap();
    let fixed = file("fixed.mcap");
    let _ = std::fs::remove_file(&fixed);
    let o = sheartwin(&["recover", path_str(&damaged), "--out", path_str(&fixed)]);
    let e = stderr(&o);
    assert!(o.status.success(), "{e}");
    assert!(
        e.contains(&format!("recovered {total} messages"))
            && e.contains("damaged chunks skipped: 1"),
        "{e}"
    );
    let o = sheartwin(&[
        "export",
        path_str(&fixed),
        "--csv",
        path_str(&file("fixed_csv")),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}
