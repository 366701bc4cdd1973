//! `sheartwin hil`: the twin driven over ROS 2 with a trace's inputs and judged against its
//! measurements. The DDS tests are `#[ignore]`d and run by tests/run.sh, each alone inside
//! its own private network namespace (loopback only), on the small scene and short excerpts.
//! Bad input is checked before any DDS starts, so those tests run anywhere.

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use common::{path_str as s, repo as root, stderr};
use serde_json::Value;

fn sheartwin(args: &[&str], domain: u16) -> Output {
    let domain = domain.to_string();
    common::sheartwin_with(
        args,
        &[
            ("ROS_DOMAIN_ID", &domain),
            ("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"),
        ],
    )
}

/// A fresh scratch folder for one test.
fn scratch(name: &str) -> PathBuf {
    let d = common::scratch("hil-test", name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn report(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

const CHANNELS: [&str; 8] = [
    "trough_speed_m_s",
    "film_thickness_m",
    "lid_normal_stress_pa",
    "lid_shear_stress_pa",
    "bottom_normal_stress_pa",
    "bottom_shear_stress_pa",
    "frictional_torque_n_m",
    "supporting_load_n",
];

/// The shared virtual-apparatus excerpt (one speed step, 0.4 -> 0.8 m/s at 0.080 s) end to
/// end over ROS 2 on the small scene; then the twin's own log of that run as a self-trace
/// (passes exactly), and that log with its film thickness offset beyond the band in the
/// second hold (fails, naming the channel and the segment).
#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn hil_follows_a_trace_excerpt_then_passes_its_self_trace_exactly_and_fails_an_offset_one() {
    common::require_private_netns();
    let dir = scratch("excerpt");
    let (r1, p1, run1) = (
        dir.join("r1.json"),
        dir.join("p1.png"),
        dir.join("run1.mcap"),
    );
    let o = sheartwin(
        &[
            "hil",
            "--trace",
            "bridge/tests/data/traceA_excerpt.mcap",
            "--scene",
            "scenes/small.toml",
            "--condition-s",
            "0.005",
            "--report",
            s(&r1),
            "--plot",
            s(&p1),
            "--mcap",
            s(&run1),
        ],
        61,
    );
    // The verdict against the virtual apparatus is what it is (README); 2 would be bad input.
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    assert!(stderr(&o).contains("real-time factor"), "{}", stderr(&o));
    let r = report(&r1);
    assert_eq!(r["trace_kind"], "imported");
    assert_eq!(r["scene"], "small");
    assert_eq!(r["conditioning_s"], 0.005);
    // Two holds: 0.4 m/s from the excerpt's start, 0.8 m/s from 0.080 s.
    let segments = r["segments"].as_array().unwrap();
    assert_eq!(segments.len(), 2, "{segments:?}");
    assert_eq!(segments[0]["speed_m_s"], 0.4);
    assert_eq!(segments[1]["speed_m_s"], 0.8);
    assert!((segments[1]["start_s"].as_f64().unwrap() - 0.080).abs() < 1e-9);
    for seg in segments {
        for c in CHANNELS {
            let ch = &seg["channels"][c];
            for side in ["trace", "twin"] {
                assert!(
                    ch[side]["samples"].as_u64().unwrap() >= 10,
                    "{c} {side}: {ch}"
                );
                assert!(ch[side]["mean"].as_f64().unwrap().is_finite());
            }
            assert!(ch["error"].as_f64().unwrap().is_finite());
        }
    }
    // The step went in stamped at its twin time: conditioning + (0.080 - 0.060) s.
    let step = r["inputs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|i| i["kind"] == "speed" && i["value"] == 0.8)
        .expect("the speed step was sent");
    assert!(
        (step["twin_time_s"].as_f64().unwrap() - 0.025).abs() < 1e-9,
        "{step}"
    );
    // The twin responded to the step, and every sample arrived over ROS 2.
    assert_eq!(r["followed_inputs"], true);
    assert_eq!(
        segments[1]["channels"]["trough_speed_m_s"]["twin"]["mean"],
        0.8
    );
    let expected = r["twin"]["samples_expected"].as_u64().unwrap();
    assert_eq!(expected, 45);
    for c in CHANNELS {
        assert_eq!(r["twin"]["samples_received"][c], expected, "{c}");
        assert!(r["channels"][c]["verdict"].is_string());
    }
    let png = std::fs::read(&p1).unwrap();
    assert!(png.starts_with(b"\x89PNG") && png.len() > 20_000);

    // Judging the run's log offline gives the same comparison as the run over ROS 2 did.
    let r1b = dir.join("r1b.json");
    let o = sheartwin(
        &[
            "hil",
            "--trace",
            "bridge/tests/data/traceA_excerpt.mcap",
            "--condition-s",
            "0.005",
            "--compare-log",
            s(&run1),
            "--report",
            s(&r1b),
        ],
        61,
    );
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    let offline = report(&r1b);
    for key in ["segments", "channels", "verdict", "followed_inputs"] {
        assert_eq!(offline[key], r[key], "{key}");
    }

    // The run's own log is a self-trace: same scene, same seed, same inputs -> exact.
    let r2 = dir.join("r2.json");
    let o = sheartwin(&["hil", "--trace", s(&run1), "--report", s(&r2)], 61);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let r = report(&r2);
    assert_eq!(r["trace_kind"], "run log");
    assert_eq!(r["verdict"], "pass");
    assert_eq!(r["segments"].as_array().unwrap().len(), 2);
    for c in CHANNELS {
        assert_eq!(r["channels"][c]["exact"], true, "{c}");
        assert_eq!(r["channels"][c]["max_abs_error"], 0.0, "{c}");
    }

    // Offset: the log exported, its film thickness raised 5 % in the second hold, imported
    // again on the small scene's section, judged with a 1 % band.
    let csv_dir = dir.join("csv");
    let o = sheartwin(&["export", s(&run1), "--csv", s(&csv_dir), "--wide"], 61);
    assert!(o.status.success(), "{}", stderr(&o));
    let wide = std::fs::read_to_string(csv_dir.join("wide.csv")).unwrap();
    let mut lines = wide.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let (t_col, film_col) = (
        header.iter().position(|h| *h == "time_s").unwrap(),
        header
            .iter()
            .position(|h| *h == "film_thickness_m")
            .unwrap(),
    );
    let mut offset = header.join(",") + "\n";
    for line in lines {
        let mut cells: Vec<String> = line.split(',').map(str::to_string).collect();
        if cells[t_col].parse::<f64>().unwrap() > 0.030 {
            let film: f64 = cells[film_col].parse().unwrap();
            cells[film_col] = format!("{:?}", film * 1.05);
        }
        offset += &(cells.join(",") + "\n");
    }
    let offset_csv = dir.join("offset.csv");
    std::fs::write(&offset_csv, offset).unwrap();
    let map = std::fs::read_to_string(root().join("recordings/columns.toml"))
        .unwrap()
        .replace("section_length_m = 0.030", "section_length_m = 0.006")
        .replace("section_width_m = 0.019", "section_width_m = 0.006");
    let map_file = dir.join("small_section.toml");
    std::fs::write(&map_file, map).unwrap();
    let offset_mcap = dir.join("offset.mcap");
    let o = sheartwin(
        &[
            "import",
            s(&offset_csv),
            "--out",
            s(&offset_mcap),
            "--map",
            s(&map_file),
        ],
        61,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let spec = dir.join("offset.tolerance.toml");
    let bands: String = CHANNELS
        .iter()
        .map(|c| format!("[channels.{c}]\nband_rel = 0.01\n"))
        .collect();
    std::fs::write(&spec, format!("settle_s = 0.002\n{bands}")).unwrap();
    let r3 = dir.join("r3.json");
    let o = sheartwin(
        &[
            "hil",
            "--trace",
            s(&offset_mcap),
            "--scene",
            "scenes/small.toml",
            "--condition-s",
            "0",
            "--report",
            s(&r3),
        ],
        61,
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("film_thickness_m (segments [1])"),
        "{}",
        stderr(&o)
    );
    let r = report(&r3);
    assert_eq!(r["tolerance"], s(&spec));
    assert_eq!(r["verdict"], "fail");
    assert_eq!(r["channels"]["film_thickness_m"]["verdict"], "fail");
    assert_eq!(
        r["channels"]["film_thickness_m"]["failed_segments"],
        serde_json::json!([1])
    );
    for c in CHANNELS.iter().filter(|c| **c != "film_thickness_m") {
        assert_eq!(
            r["channels"][c]["verdict"], "pass",
            "{c}: {}",
            r["channels"][c]
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A prepared bed: the twin starts from a checkpoint, sim time going on from the
/// checkpoint's, and every input lands at its time after it.
#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn hil_starts_the_twin_from_a_checkpoint() {
    common::require_private_netns();
    let dir = scratch("checkpoint");
    let state = dir.join("state.json");
    let o = sheartwin(
        &[
            "simulate",
            "--scene",
            "scenes/small.toml",
            "--sim-time",
            "0.004",
            "--save-state",
            s(&state),
        ],
        62,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let r = dir.join("r.json");
    let o = sheartwin(
        &[
            "hil",
            "--trace",
            "bridge/tests/data/traceA_excerpt.mcap",
            "--scene",
            "scenes/small.toml",
            "--load-state",
            s(&state),
            "--condition-s",
            "0.002",
            "--report",
            s(&r),
        ],
        62,
    );
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    let r = report(&r);
    assert_eq!(r["start_time_s"], 0.004);
    let twin_times: Vec<f64> = r["inputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["twin_time_s"].as_f64().unwrap())
        .collect();
    // The first setting from the checkpoint's time, the step 0.002 + 0.020 s after it.
    assert_eq!(twin_times.len(), 3, "{twin_times:?}");
    assert!(twin_times[..2].iter().all(|t| (t - 0.004).abs() < 1e-12));
    assert!((twin_times[2] - 0.026).abs() < 1e-9, "{twin_times:?}");
    assert_eq!(r["followed_inputs"], true);
    assert_eq!(r["twin"]["samples_expected"], 42);
    for c in CHANNELS {
        assert_eq!(r["twin"]["samples_received"][c], 42, "{c}");
    }
    // A checkpoint of another scene is bad input, refused before DDS.
    let o = sheartwin(
        &[
            "hil",
            "--trace",
            "bridge/tests/data/traceA_excerpt.mcap",
            "--load-state",
            s(&state),
        ],
        62,
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A trace with a speed setpoint at every one of 10 000 samples (issue 14), run end to end
/// over ROS 2 on the surrogate tier: far more setpoints than a setpoint topic's keep-last
/// depth, so they must stream ahead of the twin. Every sample arrives, the ramp is judged in
/// windows and passes exactly (the surrogate is deterministic), and the twin's own log shows
/// every setpoint taking effect at its stamp (`--compare-log` checks each input at its twin
/// time).
#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn a_trace_with_ten_thousand_setpoints_streams_and_each_takes_effect_at_its_stamp() {
    common::require_private_netns();
    let dir = scratch("stream");
    // Within the surrogate's calibrated envelope (1.4 to 2.8 m/s on the small scene).
    let speed = |t: f64| 1.4 + 1e-4 * (t / 1e-3).round();
    let (scene, setpoints, samples) = surrogate_run(10.0, twin::SetpointKind::Speed, speed);
    assert_eq!(setpoints.len(), 10_000);
    let trace = dir.join("ramp.mcap");
    write_run_log(
        &trace,
        &scene,
        twin::SetpointKind::Speed,
        &setpoints,
        &samples,
    );
    let (r, run) = (dir.join("r.json"), dir.join("run.mcap"));
    let o = sheartwin(
        &[
            "hil",
            "--trace",
            s(&trace),
            "--tier",
            "surrogate",
            "--report",
            s(&r),
            "--mcap",
            s(&run),
        ],
        64,
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let report = report(&r);
    assert_eq!(report["inputs"].as_array().unwrap().len(), 10_000);
    assert_eq!(report["twin"]["samples_expected"], 10_000);
    for c in CHANNELS {
        assert_eq!(report["twin"]["samples_received"][c], 10_000, "{c}");
    }
    // Judged as a ramp, in windows, on every channel.
    let kinds: Vec<&str> = report["pieces"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["kind"].as_str().unwrap())
        .collect();
    assert!(kinds.contains(&"ramp"), "{kinds:?}");
    for c in CHANNELS {
        let windows = report["windows"][c].as_array().unwrap();
        assert!(windows.len() >= 2, "{c}: {windows:?}");
        // The surrogate is deterministic: the live twin is its own trace again, exactly.
        assert_eq!(report["channels"][c]["verdict"], "pass", "{c}");
        assert_eq!(report["channels"][c]["exact"], true, "{c}");
        for w in windows {
            assert!(
                w["twin"]["effective_samples"].as_f64().unwrap() >= 10.0,
                "{c}: {w}"
            );
        }
    }
    // The node's own record: each of the 10 000 setpoints at its twin time, to a sample.
    let (o, judged) = judge(&dir, &trace, &run, &[]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    assert_eq!(judged["inputs"].as_array().unwrap().len(), 10_000);
    let _ = std::fs::remove_dir_all(&dir);
}

/// SIGTERM to `hil` while the twin runs: the node is stopped and finishes its log, the
/// temporary scene file is removed, no node is left behind, and hil says it was
/// interrupted (exit 143), with no verdict (issue 17 items 2 and 5).
#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn a_signal_stops_hil_and_its_node_and_leaves_nothing_behind() {
    use std::time::{Duration, Instant};
    common::require_private_netns();
    let dir = scratch("signal");
    let (log, r) = (dir.join("run.mcap"), dir.join("r.json"));
    let mut hil = std::process::Command::new(env!("CARGO_BIN_EXE_sheartwin"))
        .args([
            "hil",
            "--trace",
            "bridge/tests/data/traceA_excerpt.mcap",
            "--scene",
            "scenes/small.toml",
            "--condition-s",
            "1",
            "--mcap",
            s(&log),
            "--report",
            s(&r),
        ])
        .current_dir(root())
        .envs([
            ("ROS_DOMAIN_ID", "63"),
            ("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"),
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let scene_file = std::env::temp_dir().join(format!("sheartwin-hil-{}.toml", hil.id()));
    // The node has made its log: it is up (matching, or running the second of conditioning).
    let start = Instant::now();
    while !log.exists() {
        assert!(hil.try_wait().unwrap().is_none(), "hil ended early");
        assert!(start.elapsed() < Duration::from_secs(60), "no node log");
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(1500));
    assert!(scene_file.exists(), "{scene_file:?}");
    rustix::process::kill_process(
        rustix::process::Pid::from_child(&hil),
        rustix::process::Signal::TERM,
    )
    .unwrap();
    let sent = Instant::now();
    let o = hil.wait_with_output().unwrap();
    let e = stderr(&o);
    assert!(
        sent.elapsed() < Duration::from_secs(5),
        "took {:?}: {e}",
        sent.elapsed()
    );
    assert_eq!(o.status.code(), Some(143), "{e}");
    assert!(
        e.contains("interrupted by SIGTERM") && e.contains("no verdict"),
        "{e}"
    );
    assert!(!e.contains("panicked"), "{e}");
    assert!(!r.exists(), "a report of a run cut short");
    assert!(!scene_file.exists(), "{scene_file:?} left behind");
    // No process is left with the node's log open.
    let log_arg = s(&log);
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let cmdline = std::fs::read(entry.path().join("cmdline")).unwrap_or_default();
        assert!(
            !String::from_utf8_lossy(&cmdline).contains(log_arg),
            "a node is still running: {:?}",
            entry.path()
        );
    }
    let o = sheartwin(&["export", log_arg, "--csv", s(&dir.join("csv"))], 63);
    assert!(o.status.success(), "the node's log: {}", stderr(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The processes whose command line holds `needle`.
fn processes_with(needle: &str) -> Vec<u32> {
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|entry| {
            let pid = entry.file_name().to_str()?.parse::<u32>().ok()?;
            let cmdline = std::fs::read(entry.path().join("cmdline")).ok()?;
            String::from_utf8_lossy(&cmdline)
                .contains(needle)
                .then_some(pid)
        })
        .collect()
}

/// SIGKILL to `hil` while the twin runs (issue 16): hil cannot stop its node, so the node's
/// death signal (SIGINT, set at its start) must: the node ends within 10 s of hil with its
/// log finished (`export` reads it, no `recover` needed).
#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn a_killed_hil_takes_its_node_down_with_a_finished_log() {
    use std::time::{Duration, Instant};
    common::require_private_netns();
    let dir = scratch("sigkill");
    let log = dir.join("run.mcap");
    let mut hil = std::process::Command::new(env!("CARGO_BIN_EXE_sheartwin"))
        .args([
            "hil",
            "--trace",
            "bridge/tests/data/traceA_excerpt.mcap",
            "--scene",
            "scenes/small.toml",
            "--condition-s",
            "1",
            "--mcap",
            s(&log),
        ])
        .current_dir(root())
        .envs([
            ("ROS_DOMAIN_ID", "64"),
            ("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"),
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !log.exists() {
        assert!(hil.try_wait().unwrap().is_none(), "hil ended early");
        assert!(start.elapsed() < Duration::from_secs(60), "no node log");
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(1500));
    // hil's command line names the log too.
    let mut node = processes_with(s(&log));
    node.retain(|&pid| pid != hil.id());
    assert_eq!(node.len(), 1, "one node with the log: {node:?}");
    hil.kill().unwrap();
    hil.wait().unwrap();
    let killed = Instant::now();
    while !processes_with(s(&log)).is_empty() {
        assert!(
            killed.elapsed() < Duration::from_secs(10),
            "the node {node:?} outlived hil by 10 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = sheartwin(&["export", s(&log), "--csv", s(&dir.join("csv"))], 64);
    assert!(o.status.success(), "the node's log: {}", stderr(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--compare-log` with a log that does not match the trace, or a tolerance that leaves
/// nothing to judge, is bad input (exit 2, saying what does not match), not a FAIL (issue 17
/// item 7). No DDS: a judged log is read, not run.
#[test]
fn a_compare_log_that_does_not_match_the_trace_is_bad_input() {
    let dir = scratch("mismatch");
    // The continuum tier: 85 ms of sim time in a moment.
    let record = |name: &str, sim_time: &str| {
        let log = dir.join(name);
        let o = sheartwin(
            &[
                "record",
                "--scene",
                "scenes/small.toml",
                "--tier",
                "continuum",
                "--sim-time",
                sim_time,
                "--mcap",
                s(&log),
            ],
            0,
        );
        assert!(o.status.success(), "{}", stderr(&o));
        log
    };
    let (short, long) = (record("short.mcap", "0.005"), record("long.mcap", "0.085"));
    let trace_a = "bridge/tests/data/traceA_excerpt.mcap";
    let hil = |trace: &str, log: &Path, extra: &[&str]| {
        let mut args = vec!["hil", "--trace", trace, "--compare-log", s(log)];
        args.extend(extra);
        sheartwin(&args, 0)
    };
    // 5 ms against a 40 ms excerpt after its 40 ms of conditioning; or a --condition-s that
    // puts the trace past the log's end.
    for extra in [&[][..], &["--condition-s", "50"]] {
        common::assert_refused(
            &hil(trace_a, &short, extra),
            &[
                "does not match the trace",
                "its samples cover twin time 0 to 0.005 s",
            ],
        );
    }
    // Long enough, but never given the trace's inputs.
    common::assert_refused(
        &hil(trace_a, &long, &[]),
        &[
            "not a run of this trace",
            "no speed setpoint 0.4 at twin time 0 s",
        ],
    );
    // A log judged against itself passes (exactly); a spec that judges nothing, or whose
    // settling leaves no hold two samples, is refused.
    let o = hil(s(&long), &long, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let empty = dir.join("empty.tolerance.toml");
    std::fs::write(&empty, "").unwrap();
    common::assert_refused(
        &hil(s(&long), &long, &["--tolerance", s(&empty)]),
        &["empty.tolerance.toml", "judges no channel"],
    );
    let settle = dir.join("settle.tolerance.toml");
    std::fs::write(
        &settle,
        "settle_s = 5\n[channels.film_thickness_m]\nband_rel = 0.1\n",
    )
    .unwrap();
    common::assert_refused(
        &hil(s(&long), &long, &["--tolerance", s(&settle)]),
        &["nothing to judge", "settle_s"],
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Bad input is refused with exit status 2 and a message naming the problem, before DDS.
#[test]
fn bad_input_is_refused_before_any_dds() {
    let dir = scratch("bad");
    let missing = dir.join("missing.mcap");
    let o = sheartwin(&["hil", "--trace", s(&missing)], 0);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("missing.mcap"), "{}", stderr(&o));

    let not_mcap = dir.join("not.mcap");
    std::fs::write(&not_mcap, "time_s,film\n").unwrap();
    let o = sheartwin(&["hil", "--trace", s(&not_mcap)], 0);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("not an MCAP file"), "{}", stderr(&o));

    let trace = "bridge/tests/data/traceA_excerpt.mcap";
    let bad_spec = dir.join("bad.toml");
    std::fs::write(&bad_spec, "[channels.film_mm]\nband_rel = 0.1\n").unwrap();
    let o = sheartwin(&["hil", "--trace", trace, "--tolerance", s(&bad_spec)], 0);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("channels.film_mm"), "{}", stderr(&o));

    let o = sheartwin(&["hil", "--trace", trace, "--condition-s=-1"], 0);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--condition-s"), "{}", stderr(&o));

    let o = sheartwin(&["hil", "--trace", trace, "--set", "cell.length_m=-1"], 0);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("cell.length_m"), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A run log of the surrogate tier on the small scene (thousands of times real time, with the
/// particle twin's noise) driven by `setting_at` (of `kind`, at each sample's start, sent
/// then, as a controller would): its setpoints (time, value) and samples. No DDS: the engine
/// runs here, and the log is written as the node writes one (each setpoint at the sim time it
/// takes effect).
fn surrogate_run(
    duration_s: f64,
    kind: twin::SetpointKind,
    setting_at: impl Fn(f64) -> f64,
) -> (twin::Scene, Vec<(f64, f64)>, Vec<twin::DaqSample>) {
    let scene =
        bridge::scene_file::load_scene(Some(&root().join("scenes/small.toml")), &[]).unwrap();
    let tier = bridge::tiers::TierArgs {
        tier: Some(bridge::tiers::TierName::Surrogate),
        calibration: None,
    };
    let (mut engine, _) = tier
        .engine(&scene, bridge::tiers::TierName::Surrogate, None)
        .unwrap();
    let sample_s = scene.measure.sample_s;
    let count = (duration_s / sample_s).round() as usize;
    let (mut setpoints, mut samples) = (Vec::new(), Vec::new());
    for k in 0..count {
        let t = k as f64 * sample_s;
        let value = setting_at(t);
        if setpoints.last().is_none_or(|(_, v)| *v != value) {
            engine.apply(kind, value).unwrap();
            setpoints.push((t, value));
        }
        samples.push(loop {
            if let Some(s) = engine.step() {
                break s;
            }
        });
    }
    (scene, setpoints, samples)
}

fn write_run_log(
    path: &Path,
    scene: &twin::Scene,
    kind: twin::SetpointKind,
    setpoints: &[(f64, f64)],
    samples: &[twin::DaqSample],
) {
    use bridge::mcap_log::{sim_log_time_ns, McapLog, RunInfo};
    let info = RunInfo::new(scene, "fast", msgs::channels::DEFAULT_NAMESPACE, true).unwrap();
    let mut log = McapLog::create(path, &info).unwrap();
    let geometry = bridge::wire::WireGeometry::from_scene(scene);
    let mut pending = setpoints.iter().peekable();
    for s in samples {
        while let Some((t, v)) = pending.next_if(|(t, _)| *t < s.time_s) {
            let (id, message) = bridge::wire::setpoint_message(&twin::Setpoint {
                kind,
                value: *v,
                stamp_ns: (t * 1e9).round() as i64,
            });
            log.write_raw(id, sim_log_time_ns(*t), 0, &message.to_cdr().unwrap())
                .unwrap();
        }
        log.write_daq(&bridge::wire::daq_messages(s, &geometry), 0)
            .unwrap();
    }
    log.finish().unwrap();
}

/// `hil --trace TRACE --compare-log TWIN`, its report and its output.
fn judge(dir: &Path, trace: &Path, twin: &Path, extra: &[&str]) -> (Output, Value) {
    let r = dir.join("report.json");
    let _ = std::fs::remove_file(&r);
    let mut args = vec![
        "hil",
        "--trace",
        s(trace),
        "--compare-log",
        s(twin),
        "--report",
        s(&r),
    ];
    args.extend(extra);
    let o = sheartwin(&args, 0);
    let report = if r.exists() { report(&r) } else { Value::Null };
    (o, report)
}

/// A hold, a speed ramp with a new setpoint every sample, and a hold (issue 14): judged piece
/// by piece, the holds as holds and the ramp in windows. The twin's own run log against itself
/// is exact; its copy with the film 5 % thicker in one window of the ramp fails on the film in
/// that window only. No DDS: the run logs are written here and judged with --compare-log.
#[test]
fn a_ramp_is_judged_in_windows_and_a_perturbed_window_fails_alone() {
    let dir = scratch("ramp");
    // Two seconds of ramp: the film's windows (about 0.11 s) come in blocks of four for
    // its autocorrelation time, and the ramp holds four blocks.
    let speed = |t: f64| 1.4 + 1.4 * ((t - 0.1) / 2.0).clamp(0.0, 1.0);
    let (scene, setpoints, samples) = surrogate_run(2.2, twin::SetpointKind::Speed, speed);
    let log = dir.join("ramp.mcap");
    write_run_log(
        &log,
        &scene,
        twin::SetpointKind::Speed,
        &setpoints,
        &samples,
    );

    let png = dir.join("ramp.png");
    let (o, r) = judge(&dir, &log, &log, &["--plot", s(&png)]);
    // Time panels with the windows' bands, and a curve panel for every output.
    let figure = std::fs::read(&png).unwrap();
    assert!(figure.starts_with(b"\x89PNG") && figure.len() > 20_000);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("2 holds and a ramp judged in windows"),
        "{}",
        stderr(&o)
    );
    let kinds: Vec<&str> = r["pieces"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["kind"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["hold", "ramp", "hold"]);
    assert_eq!(r["pieces"][1]["varies"], serde_json::json!(["speed"]));
    assert_eq!(r["segments"].as_array().unwrap().len(), 2);
    assert_eq!(r["followed_inputs"], true);
    for c in CHANNELS {
        let v = &r["channels"][c];
        assert_eq!(v["verdict"], "pass", "{c}: {v}");
        assert_eq!(v["exact"], true, "{c}");
        // The speed drives the ramp: every other channel has a curve against it.
        let comparisons = if c == "trough_speed_m_s" {
            serde_json::json!(["holds", "windows"])
        } else {
            serde_json::json!(["holds", "windows", "curve", "lag"])
        };
        assert_eq!(v["comparisons"], comparisons, "{c}");
        if c != "trough_speed_m_s" {
            let bins = r["curves"][c].as_array().unwrap();
            assert_eq!(bins.len(), 8, "{c}: {bins:?}");
            assert!(bins.iter().all(|b| b["pass"] == true), "{c}: {bins:?}");
            // From the ramp's first setting to its last, a step from each hold's.
            assert!((bins[0]["input_from"].as_f64().unwrap() - 1.4007).abs() < 1e-9);
            assert!((bins[7]["input_to"].as_f64().unwrap() - 2.7993).abs() < 1e-9);
            // Its own deviations from the curve: the same, at lag 0.
            assert_eq!(r["lags"][c][0]["estimate"]["lag_s"], 0.0, "{c}");
        }
        let windows = r["windows"][c].as_array().unwrap();
        // Every window judged: each has its effective samples (10 by default) on both sides.
        assert!(windows.len() >= 2, "{c}: {windows:?}");
        for w in windows {
            assert_eq!(w["pass"], true, "{c}: {w}");
            assert!(
                w["trace"]["effective_samples"].as_f64().unwrap() >= 10.0,
                "{c}: {w}"
            );
        }
    }

    // The film 5 % thicker in the ramp's second window.
    let film = &r["windows"]["film_thickness_m"][1];
    let (from_s, to_s) = (
        film["start_s"].as_f64().unwrap(),
        film["end_s"].as_f64().unwrap(),
    );
    let half = 0.5 * scene.measure.sample_s;
    let perturbed: Vec<twin::DaqSample> = samples
        .iter()
        .map(|s| {
            let mut s = *s;
            let centre = s.time_s - half;
            if centre >= from_s && centre < to_s {
                s.film_thickness_m *= 1.05;
            }
            s
        })
        .collect();
    let perturbed_log = dir.join("perturbed.mcap");
    write_run_log(
        &perturbed_log,
        &scene,
        twin::SetpointKind::Speed,
        &setpoints,
        &perturbed,
    );
    let (o, r) = judge(&dir, &perturbed_log, &log, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("hil: FAIL: film_thickness_m (windows ["),
        "{}",
        stderr(&o)
    );
    for c in CHANNELS {
        let expected = if c == "film_thickness_m" {
            "fail"
        } else {
            "pass"
        };
        assert_eq!(r["channels"][c]["verdict"], expected, "{c}");
    }
    assert_eq!(
        r["channels"]["film_thickness_m"]["failed_segments"],
        serde_json::json!([])
    );
    // The perturbed trace's windows need not be the unperturbed run's (its film's deviations
    // are correlated across the steps of the perturbation): a window clear of the perturbed
    // span passes, one mostly in it fails.
    let windows = r["windows"]["film_thickness_m"].as_array().unwrap();
    let mut failed = 0;
    for w in windows {
        let (a, b) = (w["start_s"].as_f64().unwrap(), w["end_s"].as_f64().unwrap());
        let overlap_s = (b.min(to_s) - a.max(from_s)).max(0.0);
        if overlap_s == 0.0 {
            assert_eq!(w["pass"], true, "{w}");
        } else if overlap_s > 0.5 * (b - a) {
            assert_eq!(w["pass"], false, "{w}");
        }
        failed += usize::from(w["pass"] == false);
    }
    assert!((1..=2).contains(&failed), "{windows:?}");
    // On the curve: the bins of the speeds the perturbed span ramped through, and no other.
    let (speed_from, speed_to) = (speed(from_s), speed(to_s));
    let bins = r["curves"]["film_thickness_m"].as_array().unwrap();
    assert!(bins.iter().any(|b| b["pass"] == false), "{bins:?}");
    for b in bins.iter().filter(|b| b["pass"] == false) {
        let (a, z) = (
            b["input_from"].as_f64().unwrap(),
            b["input_to"].as_f64().unwrap(),
        );
        assert!(a < speed_to && z > speed_from, "{b}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A sine sweep of the speed (2 to 8 Hz): no hold at all, so the whole trace is one ramp;
/// its self-comparison is exact, at lag 0, with a warning that the sweep outruns the film.
/// Its copy with the outputs delayed has that lag. A spec asking more effective samples than
/// the trace has judges nothing, and a spec with an unknown way of judging is refused: bad
/// input (exit 2).
#[test]
fn a_sine_sweep_is_one_ramp_and_bad_window_specs_are_refused() {
    let dir = scratch("sweep");
    let sweep = |t: f64| {
        let phase = 2.0 * std::f64::consts::PI * (2.0 * t + 0.5 * 12.0 * t * t);
        2.1 + 0.6 * phase.sin()
    };
    let (scene, setpoints, samples) = surrogate_run(0.5, twin::SetpointKind::Speed, sweep);
    let log = dir.join("sweep.mcap");
    write_run_log(
        &log,
        &scene,
        twin::SetpointKind::Speed,
        &setpoints,
        &samples,
    );
    let (o, r) = judge(&dir, &log, &log, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(r["pieces"].as_array().unwrap().len(), 1, "{}", r["pieces"]);
    assert_eq!(r["segments"], serde_json::json!([]));
    // The trough speed follows the sweep without noise: its deviations from each window's
    // line are the sine's curvature, correlated over the whole sweep, so it is not judged
    // in windows (it is the input, and followed_inputs checks it sample by sample).
    assert_eq!(r["followed_inputs"], true);
    for c in CHANNELS {
        let v = &r["channels"][c];
        let expected = if c == "trough_speed_m_s" {
            "not judged"
        } else {
            "pass"
        };
        assert_eq!(v["verdict"], expected, "{c}: {v}");
        assert_eq!(v["exact"], true, "{c}");
        let comparisons = if c == "trough_speed_m_s" {
            serde_json::json!(["windows"])
        } else {
            serde_json::json!(["windows", "curve", "lag"])
        };
        assert_eq!(v["comparisons"], comparisons, "{c}");
    }
    // The sweep passes every speed many times: the curve's bins pool those passes.
    let bins = r["curves"]["lid_shear_stress_pa"].as_array().unwrap();
    assert!(bins.iter().all(|b| b["pass"] == true), "{bins:?}");
    let windows = r["windows"]["lid_shear_stress_pa"].as_array().unwrap();
    assert!(windows.len() >= 10, "{windows:?}");
    // At 8 Hz the speed crosses a bin (0.15 m/s) in 5 ms, about the film's correlation time.
    assert!(
        stderr(&o).contains("warning: film_thickness_m: ramp 0 is faster than the bed settles"),
        "{}",
        stderr(&o)
    );

    // The trace's outputs 5 samples late (its inputs, and its trough speed, on time): the
    // twin leads it by 5 ms on every output, and a spec allowing the film 2 ms of lag (plus
    // two uncertainties) fails it there alone.
    const DELAY: usize = 5;
    let delayed: Vec<twin::DaqSample> = (0..samples.len())
        .map(|k| twin::DaqSample {
            time_s: samples[k].time_s,
            trough_speed_m_s: samples[k].trough_speed_m_s,
            ..samples[k.saturating_sub(DELAY)]
        })
        .collect();
    let delayed_log = dir.join("delayed.mcap");
    write_run_log(
        &delayed_log,
        &scene,
        twin::SetpointKind::Speed,
        &setpoints,
        &delayed,
    );
    let lag_spec = dir.join("lag.toml");
    std::fs::write(
        &lag_spec,
        "[channels.film_thickness_m]\nband_rel = 1.0\nspread_k = 2.0\nlag_s = 0.002\n\
         [channels.lid_shear_stress_pa]\nband_rel = 1.0\n",
    )
    .unwrap();
    let (o, r) = judge(&dir, &delayed_log, &log, &["--tolerance", s(&lag_spec)]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("hil: FAIL: film_thickness_m (lags [0])"),
        "{}",
        stderr(&o)
    );
    assert_eq!(r["channels"]["lid_shear_stress_pa"]["verdict"], "pass");
    for c in ["film_thickness_m", "lid_shear_stress_pa"] {
        let e = &r["lags"][c][0]["estimate"];
        let (lag_s, uncertainty_s) = (
            e["lag_s"].as_f64().unwrap(),
            e["uncertainty_s"].as_f64().unwrap(),
        );
        assert!((lag_s + 0.005).abs() <= uncertainty_s + 5e-4, "{c}: {e}");
    }
    let spec = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(
            &p,
            format!("{text}[channels.film_thickness_m]\nband_rel = 0.01\n"),
        )
        .unwrap();
        p
    };
    let greedy = spec("greedy.toml", "window_effective_samples = 100000\n");
    let (o, _) = judge(&dir, &log, &log, &["--tolerance", s(&greedy)]);
    common::assert_refused(&o, &["nothing to judge", "100000 effective trace samples"]);
    let unknown = spec("unknown.toml", "judge = \"ramps\"\n");
    let (o, _) = judge(&dir, &log, &log, &["--tolerance", s(&unknown)]);
    common::assert_refused(&o, &["unknown.toml", "judge"]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A load ramp (2.5 to 10 kPa at the scene's 2 m/s): the curves are against the load, and
/// the lid's normal stress, which follows it, has one too. A spec that judges holds alone
/// leaves the ramp unjudged, as before ramps were: nothing to judge.
#[test]
fn a_load_ramp_has_curves_against_the_load_and_holds_alone_judge_nothing() {
    let dir = scratch("load");
    // Two seconds: the film's bins (250 samples) hold their 10 effective samples.
    let load = |t: f64| 2500.0 + 7500.0 * (t / 2.0).clamp(0.0, 1.0);
    let (scene, setpoints, samples) = surrogate_run(2.0, twin::SetpointKind::Load, load);
    let log = dir.join("load.mcap");
    write_run_log(&log, &scene, twin::SetpointKind::Load, &setpoints, &samples);
    let (o, r) = judge(&dir, &log, &log, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(r["pieces"][0]["varies"], serde_json::json!(["load"]));
    for c in CHANNELS {
        let bins = r["curves"][c].as_array().unwrap();
        assert_eq!(bins.len(), 8, "{c}");
        assert!(
            bins.iter()
                .all(|b| b["input"] == "load" && b["pass"] == true),
            "{c}: {bins:?}"
        );
    }
    let holds = dir.join("holds.toml");
    std::fs::write(
        &holds,
        "judge = \"holds\"\n[channels.film_thickness_m]\nband_rel = 0.01\n",
    )
    .unwrap();
    let (o, _) = judge(&dir, &log, &log, &["--tolerance", s(&holds)]);
    common::assert_refused(&o, &["nothing to judge", "two trace samples in any hold"]);
    let _ = std::fs::remove_dir_all(&dir);
}
