//! `sheartwin replay` refusing bad input before any DDS starts: exit status 2 and a clear
//! error. No DDS here: every case must fail on the file or the arguments, and the
//! environment names a discovery range replay refuses, so a case that got past them would
//! still stop (with a different message, failing the test) instead of starting DDS.

mod common;

use std::path::{Path, PathBuf};

const GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/small.mcap");
const BAD_RANGE: &str = "NOT_A_RANGE";

fn scratch(name: &str) -> PathBuf {
    common::scratch("replay-cli", name)
}

/// Runs `sheartwin replay FILE ARGS...`; exit status 2 and each of `needles` in stderr.
fn assert_refused(file: &Path, args: &[&str], needles: &[&str]) {
    let mut all = vec!["replay", common::path_str(file)];
    all.extend_from_slice(args);
    let o = common::sheartwin_with(&all, &[("ROS_AUTOMATIC_DISCOVERY_RANGE", BAD_RANGE)]);
    common::assert_refused(&o, needles);
}

#[test]
fn bad_files_are_the_clear_errors_of_export() {
    let empty = scratch("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let text = scratch("text.mcap");
    std::fs::write(&text, "time_s,load\n0,1\n").unwrap();
    let golden = std::fs::read(GOLDEN).unwrap();
    let half = scratch("half.mcap");
    std::fs::write(&half, &golden[..golden.len() / 2]).unwrap();
    for (file, says) in [
        (&empty, "empty file"),
        (&text, "not an MCAP file"),
        (&scratch("missing.mcap"), "No such file"),
        (&half, "truncated"),
    ] {
        assert_refused(file, &[], &["error:", says]);
    }
}

#[test]
fn bad_rate_remap_topics_and_start_are_refused() {
    let golden = Path::new(GOLDEN);
    for rate in [
        "--rate=0",
        "--rate=-2",
        "--rate=nan",
        "--rate=inf",
        "--rate=1e-300",
        "--rate=1e300",
    ] {
        assert_refused(golden, &[rate], &["--rate"]);
    }
    assert_refused(golden, &["--rate", "fast"], &["--rate"]);
    for remap in [
        "/clock",
        "/clock:=",
        ":=/x",
        "/clock:=clock",
        "/clock:=/a b",
    ] {
        assert_refused(golden, &["--remap", remap], &["--remap", remap]);
    }
    assert_refused(golden, &["--remap", "/nope:=/x"], &["/nope: no such topic"]);
    assert_refused(golden, &["--topics", "/nope"], &["/nope: no such topic"]);
    assert_refused(golden, &["--start", "10"], &["nothing to replay"]);
    // Bounded: neither panics making a wall-clock duration.
    assert_refused(golden, &["--delay", "1e300"], &["--delay", "[0, 1e6]"]);
    assert_refused(golden, &["--start", "1e300"], &["--start", "[0, 1e6]"]);
}

#[test]
fn a_good_file_gets_as_far_as_the_environment() {
    // Everything about the file and the arguments was right: only then is the environment
    // read, and the bad range stops it before DDS.
    assert_refused(Path::new(GOLDEN), &[], &[BAD_RANGE]);
}
