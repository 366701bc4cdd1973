//! SIGINT, SIGTERM and SIGHUP stop the offline commands cleanly at any moment (issue 17 item
//! 5): `record` finishes its log (complete, readable by `export`), `simulate` writes what ran,
//! `calibrate` writes nothing; each says it was interrupted and exits with 128 + the signal's
//! number, within two seconds of the signal. "Early" is while the default (paper) bed is
//! packed, before any output exists: the signal is kept and acted on when the packing
//! returns (about a second here, more on a loaded machine). "Late" is while the run steps.
//! The node (`run`) and `hil` are tested the same way in ros_node.rs and hil.rs (DDS).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{path_str, repo, scratch, sheartwin, stderr};
use rustix::process::{kill_process, Pid, Signal};

const SIGNALS: [(Signal, &str, i32); 3] = [
    (Signal::INT, "SIGINT", 130),
    (Signal::TERM, "SIGTERM", 143),
    (Signal::HUP, "SIGHUP", 129),
];

fn spawn(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_sheartwin"))
        .args(args)
        .current_dir(repo())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("sheartwin starts")
}

/// Waits for `path` to exist (the run is past its packing), then a little longer.
fn wait_for(path: &Path, child: &mut Child) {
    let start = Instant::now();
    while !path.exists() {
        assert!(child.try_wait().unwrap().is_none(), "ended before {path:?}");
        assert!(start.elapsed() < Duration::from_secs(60), "no {path:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(300));
}

/// How long a stop may take: while stepping, and while packing (the packing is not cut).
const STOP_LIMIT: Duration = Duration::from_secs(2);
const PACKING_LIMIT: Duration = Duration::from_secs(15);

/// Sends `signal`, and returns the output once the command ended, within `limit`.
fn stop(child: Child, signal: Signal, limit: Duration) -> Output {
    kill_process(Pid::from_child(&child), signal).unwrap();
    let sent = Instant::now();
    let out = child.wait_with_output().unwrap();
    let took = sent.elapsed();
    assert!(took < limit, "took {took:?} to stop:\n{}", stderr(&out));
    out
}

fn assert_interrupted(o: &Output, name: &str, code: i32) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(code), "{e}");
    assert!(
        e.contains(&format!("interrupted by {name}")) && !e.contains("panicked"),
        "{e}"
    );
}

/// The log is complete (summary and footer) and `export` reads it: its `/clock` rows.
fn exported_clock_rows(log: &Path) -> usize {
    let bytes = std::fs::read(log).unwrap();
    assert!(
        mcap::Summary::read(&bytes).unwrap().is_some(),
        "{log:?} has no summary"
    );
    let dir = log.with_extension("csv");
    let o = sheartwin(&["export", path_str(log), "--csv", path_str(&dir)]);
    assert!(o.status.success(), "{}", stderr(&o));
    match std::fs::read_to_string(dir.join("clock.csv")) {
        Ok(text) => text.lines().count() - 1,
        Err(_) => 0,
    }
}

#[test]
fn record_finishes_its_log_on_each_signal_early_and_late() {
    let cases: Vec<(Signal, &str, i32, bool)> = SIGNALS
        .iter()
        .flat_map(|&(s, name, code)| [(s, name, code, true), (s, name, code, false)])
        .collect();
    let threads: Vec<_> = cases
        .into_iter()
        .map(|(signal, name, code, early)| {
            std::thread::spawn(move || {
                let log = scratch(
                    "signals",
                    &format!("{name}_{}.mcap", if early { "early" } else { "late" }),
                );
                let _ = std::fs::remove_file(&log);
                let mut args = vec!["record", "--mcap", path_str(&log), "--sim-time", "1e5"];
                // Late: a tier that logs hundreds of samples in the time waited.
                if !early {
                    args.extend(["--scene", "scenes/small.toml", "--tier", "continuum"]);
                }
                let mut child = spawn(&args);
                let limit = if early {
                    std::thread::sleep(Duration::from_millis(200));
                    assert!(!log.exists(), "{name}: the bed was packed already");
                    PACKING_LIMIT
                } else {
                    wait_for(&log, &mut child);
                    STOP_LIMIT
                };
                let o = stop(child, signal, limit);
                assert_interrupted(&o, name, code);
                let e = stderr(&o);
                assert!(e.contains("is complete with"), "{e}");
                let rows = exported_clock_rows(&log);
                if early {
                    assert_eq!(rows, 0, "{name}: a sample before the bed was packed?");
                } else {
                    assert!(rows > 0, "{name}: nothing logged:\n{e}");
                    assert!(e.contains(&format!("with {rows} samples")), "{e}");
                }
            })
        })
        .collect();
    for t in threads {
        t.join().unwrap();
    }
}

#[test]
fn simulate_writes_what_ran_and_says_it_was_interrupted() {
    let json = scratch("signals", "sim.json");
    let state = scratch("signals", "sim.state.json");
    let mut child = spawn(&[
        "simulate",
        "--scene",
        "scenes/small.toml",
        "--sim-time",
        "100",
        "--json",
        path_str(&json),
        "--save-state",
        path_str(&state),
    ]);
    // The progress bar is drawn once the bed is packed; give it time to step.
    std::thread::sleep(Duration::from_millis(600));
    assert!(child.try_wait().unwrap().is_none());
    let o = stop(child, Signal::TERM, STOP_LIMIT);
    assert_interrupted(&o, "SIGTERM", 143);
    assert!(stderr(&o).contains("hold what ran"), "{}", stderr(&o));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let steps = summary["steps"].as_u64().unwrap();
    assert!(steps > 0 && steps < 50_000_000, "{summary}");
    // The checkpoint is where the run stopped, and goes on from there.
    let o = sheartwin(&[
        "simulate",
        "--scene",
        "scenes/small.toml",
        "--load-state",
        path_str(&state),
        "--sim-time",
        "0.00001",
        "--json",
        path_str(&json),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let after: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(after["steps"].as_u64(), Some(steps + 5), "{after}");

    // While the bed is packed: stopped before the first period, and said so.
    let child = spawn(&["simulate", "--sim-time", "100"]);
    std::thread::sleep(Duration::from_millis(200));
    let o = stop(child, Signal::INT, PACKING_LIMIT);
    assert_interrupted(&o, "SIGINT", 130);
    assert!(stderr(&o).contains("after 0 of"), "{}", stderr(&o));
}

#[test]
fn calibrate_stops_and_writes_nothing() {
    let out: PathBuf = scratch("signals", "cal.json");
    let _ = std::fs::remove_file(&out);
    let child = spawn(&[
        "calibrate",
        "--scene",
        "scenes/small.toml",
        "--out",
        path_str(&out),
    ]);
    std::thread::sleep(Duration::from_millis(500));
    let o = stop(child, Signal::HUP, STOP_LIMIT);
    assert_interrupted(&o, "SIGHUP", 129);
    assert!(stderr(&o).contains("nothing written"), "{}", stderr(&o));
    assert!(!out.exists());
}
