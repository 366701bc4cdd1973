//! Benchmark of the node's publish path, against a real rclpy subscriber:
//! - latency from the simulation thread handing a sample over to rclpy receiving its
//!   `lid/load_cell` message (both on CLOCK_MONOTONIC): median, 99th percentile, max;
//! - the cost of publishing on the simulation's throughput: particle-steps per second of
//!   stepping time in the node (publishing every channel at the DAQ rate to a subscriber)
//!   against the same binary's offline `sheartwin simulate` of the same scene (no ROS).
//!
//! Starts DDS, so it runs only inside a private network namespace:
//! `bash tests/ros/bench.sh` (builds, then runs this under `unshare -n`).

#[path = "../tests/common/mod.rs"]
mod common;

use std::collections::HashMap;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use twin::Scene;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

/// Particle-steps per second of stepping time, the twin alone: the same binary's offline
/// `sheartwin simulate` (no ROS), which reports the twin's own step timing.
fn baseline(sim_s: f64, sample_s: f64) -> f64 {
    let out = Command::new(env!("CARGO_BIN_EXE_sheartwin"))
        .args(["simulate", "--sim-time", &format!("{sim_s}"), "--scene"])
        .arg(root().join("scenes/small.toml"))
        .arg("--set")
        .arg(format!("measure.sample_s={sample_s}"))
        .stdout(Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "simulate failed:\n{stderr}");
    particle_steps_per_s(&stderr)
}

/// The number just before `particle-steps/s` in a program's report.
fn particle_steps_per_s(text: &str) -> f64 {
    text.lines()
        .find_map(|l| {
            let words: Vec<&str> = l.split_whitespace().collect();
            let i = words
                .iter()
                .position(|w| w.starts_with("particle-steps/s"))?;
            words.get(i.checked_sub(1)?)?.trim_matches(',').parse().ok()
        })
        .unwrap_or_else(|| panic!("no particle-steps/s in:\n{text}"))
}

fn node_run(sim_s: f64, sample_s: f64, domain: &str, dir: &std::path::Path) -> (f64, Vec<f64>) {
    let python = root().join(".venv-ros/bin/python");
    let handoff = dir.join("handoff.txt");
    let probe_out = dir.join("probe.json");
    let scene = root().join("scenes/small.toml");
    let mut probe = Command::new(&python)
        .arg(root().join("tests/ros/probe.py"))
        .args(["latency", "--until-sim", &format!("{sim_s}"), "--out"])
        .arg(&probe_out)
        .env("ROS_DOMAIN_ID", domain)
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let node = Command::new(env!("CARGO_BIN_EXE_sheartwin"))
        .args([
            "run",
            "--paused",
            "--pace",
            "fast",
            "--duration",
            &format!("{sim_s}"),
            "--scene",
        ])
        .arg(&scene)
        .arg("--set")
        .arg(format!("measure.sample_s={sample_s}"))
        .arg("--handoff-log")
        .arg(&handoff)
        .env("ROS_DOMAIN_ID", domain)
        .output()
        .unwrap();
    assert!(probe.wait().unwrap().success(), "probe failed");
    let stderr = String::from_utf8_lossy(&node.stderr).into_owned();
    assert!(node.status.success(), "node failed:\n{stderr}");
    let rate = particle_steps_per_s(&stderr);
    let handed: HashMap<i64, i64> = std::fs::read_to_string(&handoff)
        .unwrap()
        .lines()
        .map(|l| {
            let mut w = l.split_whitespace().map(|x| x.parse::<i64>().unwrap());
            (w.next().unwrap(), w.next().unwrap())
        })
        .collect();
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&probe_out).unwrap()).unwrap();
    let latencies: Vec<f64> = doc["load_cell_received_monotonic_ns"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|r| {
            let stamp = r[0].as_i64()?;
            Some((r[1].as_i64()? - handed.get(&stamp)?) as f64 * 1e-6)
        })
        .collect();
    (rate, latencies)
}

fn main() {
    // `cargo test --all-targets` runs bench binaries without `--bench`: nothing to do then.
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    common::require_private_netns();
    let sim_s: f64 = std::env::var("SHEARTWIN_BENCH_SIM_S")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.1);
    // The DAQ period: the default 1 ms, or shorter to load the publish path harder.
    let sample_s: f64 = std::env::var("SHEARTWIN_BENCH_SAMPLE_S")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1e-3);
    let text = std::fs::read_to_string(root().join("scenes/small.toml")).unwrap();
    let set: twin::scene::Override = format!("measure.sample_s={sample_s}").parse().unwrap();
    let scene = Scene::from_toml(&text)
        .unwrap()
        .with_overrides(&[set])
        .unwrap();
    let dir = std::env::temp_dir().join(format!("sheartwin-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();

    // Interleaved rounds, medians: the twin's speed drifts by a few per cent between runs.
    let rounds: usize = std::env::var("SHEARTWIN_BENCH_ROUNDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    let mut alone = vec![baseline(sim_s, sample_s)];
    let mut published = Vec::new();
    let mut latencies = Vec::new();
    for _ in 0..rounds {
        let (rate, l) = node_run(sim_s, sample_s, "71", &dir);
        published.push(rate);
        latencies.extend(l);
        alone.push(baseline(sim_s, sample_s));
    }
    std::fs::remove_dir_all(&dir).unwrap();
    latencies.sort_by(f64::total_cmp);
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        percentile(v, 0.5)
    };
    let reference = median(&mut alone);
    let with_ros = median(&mut published);

    println!(
        "publish path, scene `small` ({} beads), {sim_s} s of sim time, DAQ every {} s, pace fast",
        scene.bead_count(),
        scene.measure.sample_s
    );
    println!(
        "hand-off -> rclpy receive (lid/load_cell), {} samples: median {:.3} ms, p99 {:.3} ms, max {:.3} ms",
        latencies.len(),
        percentile(&latencies, 0.5),
        percentile(&latencies, 0.99),
        latencies.last().copied().unwrap_or(f64::NAN)
    );
    println!(
        "throughput (median of {} / {} runs): twin alone {:.0}, node publishing {:.0} particle-steps/s: cost {:.2} %",
        alone.len(),
        published.len(),
        reference,
        with_ros,
        100.0 * (1.0 - with_ros / reference)
    );
    println!("  twin alone runs {alone:.0?}; node runs {published:.0?}");
}
