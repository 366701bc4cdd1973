//! The ROS 2 node against a real rclpy (Fast DDS, from PyPI wheels): tests/ros/probe.py is
//! the other process. Every test starts DDS, so each must run alone inside its own private
//! network namespace with loopback only; tests/run.sh runs them one at a time as
//! `unshare -n -- sh -c 'ip link set lo up && ros_node --ignored --exact NAME'`. Each uses its
//! own ROS_DOMAIN_ID, and the small scene.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use common::repo as root;
use msgs::channels::{Direction, CHANNELS};
use serde_json::Value;
use twin::{DaqSample, Scene, Twin};

const NS: &str = "/sheartwin";

fn python() -> PathBuf {
    let p = std::env::var("SHEARTWIN_ROS_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|_| root().join(".venv-ros/bin/python"));
    assert!(
        p.exists(),
        "{}: missing; tests/run.sh creates the rclpy venv",
        p.display()
    );
    p
}

fn small_scene() -> Scene {
    Scene::from_toml(&std::fs::read_to_string(root().join("scenes/small.toml")).unwrap()).unwrap()
}

/// A child process killed when the test ends, whatever happens.
struct Proc {
    child: Child,
    name: &'static str,
    stderr: PathBuf,
}

impl Proc {
    fn wait_timeout(&mut self, limit: Duration) -> ExitStatus {
        let start = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s;
            }
            assert!(
                start.elapsed() < limit,
                "{} ran past {limit:?}:\n{}",
                self.name,
                self.stderr_text()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn stderr_text(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    fn signal(&self, sig: &str) {
        let ok = Command::new("kill")
            .args([sig, &self.child.id().to_string()])
            .status()
            .unwrap()
            .success();
        assert!(ok, "kill {sig} {}", self.name);
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

struct Env {
    domain: u16,
    dir: PathBuf,
}

impl Env {
    fn new(domain: u16) -> Env {
        common::require_private_netns();
        let dir =
            std::env::temp_dir().join(format!("sheartwin-ros-{domain}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        Env { domain, dir }
    }

    fn command(&self, program: &Path) -> Command {
        let mut c = Command::new(program);
        c.env("ROS_DOMAIN_ID", self.domain.to_string())
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .stdin(Stdio::null());
        c
    }

    /// The node on the small scene, on the reference tier unless `extra` names one
    /// (`run` alone would choose with `auto`).
    fn node(&self, extra: &[&str]) -> Proc {
        let stderr = self.dir.join("node.stderr");
        let tier: &[&str] = if extra.contains(&"--tier") {
            &[]
        } else {
            &["--tier", "reference"]
        };
        let scene = root().join("scenes/small.toml");
        let child = self
            .command(Path::new(env!("CARGO_BIN_EXE_sheartwin")))
            .arg("run")
            .arg("--scene")
            .arg(&scene)
            .args(tier)
            .args(extra)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .unwrap();
        Proc {
            child,
            name: "node",
            stderr,
        }
    }

    /// Starts probe.py and waits until its subscriptions exist.
    fn probe(&self, tag: &str, args: &[&str]) -> (Proc, PathBuf) {
        let out = self.dir.join(format!("{tag}.json"));
        let stderr = self.dir.join(format!("{tag}.stderr"));
        let mut child = self
            .command(&python())
            .arg(root().join("tests/ros/probe.py"))
            .args(args)
            .arg("--out")
            .arg(&out)
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .unwrap();
        let mut line = String::new();
        let stdout = child.stdout.take().unwrap();
        std::io::BufRead::read_line(&mut std::io::BufReader::new(stdout), &mut line).unwrap();
        let p = Proc {
            child,
            name: "probe",
            stderr,
        };
        assert_eq!(
            line.trim(),
            "ready",
            "probe did not start:\n{}",
            p.stderr_text()
        );
        (p, out)
    }

    fn finish_probe(&self, mut p: Proc, out: &Path, limit: Duration) -> Value {
        let status = p.wait_timeout(limit);
        assert!(
            status.success(),
            "probe failed ({status}):\n{}",
            p.stderr_text()
        );
        serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap()
    }
}

impl Drop for Env {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn stamp_ns(m: &Value) -> i64 {
    let t = if m.get("header").is_some() {
        &m["header"]["stamp"]
    } else {
        &m["clock"]
    };
    t["sec"].as_i64().unwrap() * 1_000_000_000 + t["nanosec"].as_i64().unwrap()
}

fn messages<'a>(doc: &'a Value, topic: &str) -> &'a Vec<Value> {
    doc["messages"][topic]
        .as_array()
        .unwrap_or_else(|| panic!("no messages for {topic}"))
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// What every DAQ message must hold for this sample (the mapping restated from the table).
fn check_sample(doc: &Value, s: &DaqSample, scene: &Scene) {
    let at = |topic: &str| -> Value {
        let ns = (s.time_s * 1e9).round() as i64;
        messages(doc, &format!("{NS}/{topic}"))
            .iter()
            .find(|m| stamp_ns(m) == ns)
            .cloned()
            .unwrap_or_else(|| panic!("{topic}: no message stamped {ns} ns"))
    };
    let eq = |what: &str, got: &Value, want: f64| {
        assert_eq!(f(got), want, "{what} at t = {} s", s.time_s);
    };
    let tv = at("trough/velocity");
    assert_eq!(tv["header"]["frame_id"], "sheartwin_cell");
    eq(
        "trough linear.x",
        &tv["twist"]["linear"]["x"],
        s.trough_speed_m_s,
    );
    eq(
        "trough angular.z",
        &tv["twist"]["angular"]["z"],
        s.trough_speed_m_s / scene.cell.mean_radius_m,
    );
    let film = at("film/thickness");
    eq(
        "film range",
        &film["range"],
        s.film_thickness_m as f32 as f64,
    );
    let lc = at("lid/load_cell");
    assert_eq!(lc["header"]["frame_id"], "sheartwin_annulus");
    eq(
        "load cell force.z",
        &lc["wrench"]["force"]["z"],
        s.supporting_load_n,
    );
    eq(
        "load cell torque.z",
        &lc["wrench"]["torque"]["z"],
        s.frictional_torque_n_m,
    );
    eq("load cell force.x", &lc["wrench"]["force"]["x"], 0.0);
    for (topic, value, sd) in [
        (
            "bottom/normal_stress",
            s.bottom.normal_pa,
            s.bottom.normal_sd_pa,
        ),
        (
            "bottom/shear_stress",
            s.bottom.shear_pa,
            s.bottom.shear_sd_pa,
        ),
        ("lid/normal_stress", s.top.normal_pa, s.top.normal_sd_pa),
        ("lid/shear_stress", s.top.shear_pa, s.top.shear_sd_pa),
    ] {
        let m = at(topic);
        eq(topic, &m["fluid_pressure"], value);
        eq(&format!("{topic} variance"), &m["variance"], sd * sd);
    }
    let lid = at("section/lid_force");
    eq(
        "section lid force.x",
        &lid["wrench"]["force"]["x"],
        s.lid_shear_force_n,
    );
    eq(
        "section lid force.z",
        &lid["wrench"]["force"]["z"],
        s.lid_normal_force_n,
    );
    let bottom = at("section/bottom_force");
    eq(
        "section bottom force.x",
        &bottom["wrench"]["force"]["x"],
        -s.bottom_shear_force_n,
    );
    eq(
        "section bottom force.z",
        &bottom["wrench"]["force"]["z"],
        -s.bottom_normal_force_n,
    );
    eq(
        "solid fraction",
        &at("bulk/solid_fraction")["relative_humidity"],
        s.solid_fraction,
    );
    eq(
        "granular temperature",
        &at("bulk/granular_temperature")["temperature"],
        s.granular_temperature_m2_s2,
    );
}

/// The twin run in-process, with setpoints applied before the first step that starts at or
/// after their stamp: what the node must have published.
fn expected_run(scene: &Scene, until_s: f64, setpoints: &[(&str, f64, f64)]) -> Vec<DaqSample> {
    let mut twin = Twin::new(scene).unwrap();
    let mut out = Vec::new();
    while twin.time_s() < until_s - 0.5 * twin.step_s() {
        for (kind, value, at_s) in setpoints {
            let due = ((at_s / twin.step_s()) - 1e-6).ceil() as u64;
            if due == twin.step_count() {
                let r = if *kind == "speed" {
                    twin.set_speed(*value)
                } else {
                    twin.set_load(*value)
                };
                r.unwrap();
            }
        }
        out.extend(twin.step());
    }
    out
}

fn rosout_texts(doc: &Value) -> Vec<String> {
    messages(doc, "/rosout")
        .iter()
        .map(|m| m["msg"].as_str().unwrap().to_string())
        .collect()
}

#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn every_channel_has_its_type_its_values_and_its_rate() {
    let env = Env::new(61);
    let scene = small_scene();
    let (probe, out) = env.probe("probe", &["record", "--resume", "--until-sim", "0.040"]);
    let mut node = env.node(&["--paused", "--pace", "fast", "--duration", "0.045"]);
    let doc = env.finish_probe(probe, &out, Duration::from_secs(120));
    let status = node.wait_timeout(Duration::from_secs(60));
    assert!(status.success(), "node: {status}\n{}", node.stderr_text());

    for c in CHANNELS
        .iter()
        .filter(|c| c.direction == Direction::Publish)
    {
        let topic = c.resolve(NS);
        let types = doc["publishers"][&topic]
            .as_array()
            .unwrap_or_else(|| panic!("{topic} not looked up"));
        assert!(
            types.iter().any(|t| t == c.type_name),
            "{topic}: publishers {types:?}, want {}",
            c.type_name
        );
        if topic != "/rosout" {
            assert_eq!(types.len(), 1, "{topic}: {types:?}");
        }
    }
    assert!(doc["services"]["resume"]["success"].as_bool().unwrap());

    let expected = expected_run(&scene, 0.045, &[]);
    let period_ns = (scene.measure.sample_s * 1e9).round() as i64;
    let window = 40; // samples in (0, 40 ms] of sim time
    for c in CHANNELS
        .iter()
        .filter(|c| c.rate == msgs::channels::Rate::Daq && c.direction == Direction::Publish)
    {
        let stamps: Vec<i64> = messages(&doc, &c.resolve(NS))
            .iter()
            .map(stamp_ns)
            .collect();
        let in_window: Vec<i64> = stamps
            .iter()
            .copied()
            .filter(|t| *t <= window * period_ns)
            .collect();
        let want: Vec<i64> = (1..=window).map(|k| k * period_ns).collect();
        assert_eq!(
            in_window, want,
            "{}: one message per DAQ period, none lost",
            c.topic
        );
    }
    for s in expected.iter().take(window as usize) {
        check_sample(&doc, s, &scene);
    }
    assert!(
        node.stderr_text().contains("stopped at sim time 0.045"),
        "{}",
        node.stderr_text()
    );
}

#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn setpoints_act_at_their_stamp_and_bad_ones_are_refused() {
    let env = Env::new(62);
    let scene = small_scene();
    let setpoints = [("speed", 1.0, 0.010), ("load", 10000.0, 0.015)];
    let (probe, out) = env.probe(
        "probe",
        &[
            "record",
            "--resume",
            "--until-sim",
            "0.035",
            "--setpoint",
            "speed:1.0@0.010",
            "--setpoint",
            "load:10000@0.015",
            "--setpoint",
            "speed:-1@0",
            "--setpoint",
            "speed:nan@0",
            "--setpoint",
            "load:0@0.02",
        ],
    );
    let mut node = env.node(&["--paused", "--pace", "fast", "--duration", "0.04"]);
    let doc = env.finish_probe(probe, &out, Duration::from_secs(120));
    let status = node.wait_timeout(Duration::from_secs(60));
    assert!(status.success(), "node: {status}\n{}", node.stderr_text());

    let expected = expected_run(&scene, 0.035, &setpoints);
    let unchanged = expected_run(&scene, 0.035, &[]);
    for s in &expected {
        check_sample(&doc, s, &scene);
    }
    // Within one DAQ period: the sample ending 1 ms after the stamp is all new speed, and its
    // stresses already differ from a run without the setpoint.
    let at = |run: &[DaqSample], t: f64| *run.iter().find(|s| (s.time_s - t).abs() < 1e-9).unwrap();
    assert_eq!(at(&expected, 0.010).trough_speed_m_s, 2.0);
    assert_eq!(at(&expected, 0.011).trough_speed_m_s, 1.0);
    assert_ne!(
        at(&expected, 0.011).bottom.shear_pa,
        at(&unchanged, 0.011).bottom.shear_pa
    );
    assert_eq!(at(&expected, 0.016).load_setpoint_pa, 10000.0);
    // Under load control the doubled load pushes the lid down.
    assert!(
        at(&expected, 0.035).film_thickness_m < at(&unchanged, 0.035).film_thickness_m,
        "film {} vs {} without the load step",
        at(&expected, 0.035).film_thickness_m,
        at(&unchanged, 0.035).film_thickness_m
    );
    let refusals: Vec<String> = rosout_texts(&doc)
        .into_iter()
        .filter(|t| t.contains("refused setpoint"))
        .collect();
    assert_eq!(refusals.len(), 3, "{refusals:?}");
    assert!(refusals.iter().any(|t| t.contains("not finite")));
    let last_diag = messages(&doc, "/diagnostics")
        .last()
        .expect("diagnostics")
        .clone();
    let values = &last_diag["status"][0]["values"];
    let refused = values
        .as_array()
        .unwrap()
        .iter()
        .find(|kv| kv["key"] == "refused_setpoints")
        .unwrap();
    assert_eq!(refused["value"], "3");
    // And the node kept publishing after the refusals.
    assert!(stamp_ns(messages(&doc, "/clock").last().unwrap()) >= 35_000_000);
}

#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn clock_is_monotonic_and_drives_use_sim_time() {
    let env = Env::new(63);
    let (probe, out) = env.probe(
        "probe",
        &["record", "--until-sim", "0.030", "--sim-time-node"],
    );
    let _node = env.node(&["--pace", "realtime"]);
    let doc = env.finish_probe(probe, &out, Duration::from_secs(120));
    let clocks: Vec<i64> = messages(&doc, "/clock").iter().map(stamp_ns).collect();
    assert!(clocks.len() > 10, "{} clock messages", clocks.len());
    assert!(
        clocks.windows(2).all(|w| w[1] > w[0]),
        "/clock not strictly increasing"
    );
    let readings = doc["sim_time_readings"].as_array().unwrap();
    let sim: Vec<i64> = readings
        .iter()
        .map(|r| r[1].as_i64().unwrap())
        .filter(|now| *now > 0)
        .collect();
    assert!(
        !sim.is_empty(),
        "the use_sim_time node never saw the twin's time"
    );
    // ROS time under use_sim_time is the last /clock the node received: one of the twin's
    // sim times (milliseconds), not Unix time.
    for now in &sim {
        assert!(
            clocks.contains(now),
            "use_sim_time now {now} ns is not a published /clock value"
        );
    }
}

#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn pause_resume_and_reset_from_rclpy() {
    let env = Env::new(64);
    let (probe, out) = env.probe("probe", &["services"]);
    let _node = env.node(&["--pace", "realtime"]);
    let doc = env.finish_probe(probe, &out, Duration::from_secs(120));
    let steps: BTreeMap<String, Value> = doc["steps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| (s["label"].as_str().unwrap().to_string(), s.clone()))
        .collect();
    let ok = |label: &str| steps[label]["reply"]["success"].as_bool().unwrap();
    assert!(ok("pause") && ok("resume") && ok("reset"), "{steps:?}");
    assert!(!ok("pause again") && !ok("resume again"), "{steps:?}");
    let count = |label: &str| steps[label]["clocks"].as_u64().unwrap();
    assert_eq!(
        count("paused"),
        count("still paused"),
        "clock advanced while paused"
    );
    assert!(
        count("resumed") > count("still paused"),
        "clock did not advance after resume"
    );
    let before = steps["resumed"]["last_clock_ns"].as_i64().unwrap();
    let after: Vec<i64> = steps["after reset"]["clocks_after"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_i64().unwrap())
        .collect();
    let first_small = after
        .iter()
        .position(|t| *t <= 2_000_000)
        .expect("no sample after reset near sim time 0");
    assert!(after[first_small] < before);
    assert!(after[first_small..].windows(2).all(|w| w[1] > w[0]));
}

#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn survives_late_joiners_early_leavers_and_stops_cleanly_on_ctrl_c() {
    let env = Env::new(65);
    let mut node = env.node(&["--pace", "realtime"]);
    let (steady, steady_out) = env.probe("steady", &["record", "--wall-timeout", "15"]);
    std::thread::sleep(Duration::from_secs(2));
    // Joins late, takes a second of data, leaves normally.
    let (late, late_out) = env.probe("late", &["record", "--wall-timeout", "1"]);
    // Joins late and dies mid-stream.
    let (killed, _) = env.probe("killed", &["record", "--wall-timeout", "30"]);
    std::thread::sleep(Duration::from_secs(3));
    killed.signal("-KILL");
    let late_doc = env.finish_probe(late, &late_out, Duration::from_secs(60));
    let late_clocks: Vec<i64> = messages(&late_doc, "/clock").iter().map(stamp_ns).collect();
    assert!(!late_clocks.is_empty(), "the late joiner received nothing");
    let left_at = *late_clocks.last().unwrap();
    let doc = env.finish_probe(steady, &steady_out, Duration::from_secs(60));
    let clocks: Vec<i64> = messages(&doc, "/clock").iter().map(stamp_ns).collect();
    assert!(
        clocks.iter().filter(|t| **t > left_at).count() > 3,
        "the node stopped publishing after subscribers left"
    );
    assert!(
        node.child.try_wait().unwrap().is_none(),
        "node died:\n{}",
        node.stderr_text()
    );
    node.signal("-INT");
    let status = node.wait_timeout(Duration::from_secs(20));
    let stderr = node.stderr_text();
    assert!(status.success(), "Ctrl-C exit {status}:\n{stderr}");
    assert!(
        stderr.contains("stopped on SIGINT at sim time") && !stderr.contains("panicked"),
        "{stderr}"
    );
}

/// The node killed (SIGKILL: no goodbye to DDS) and started again on the same domain while
/// one rclpy subscriber stays up (issue 16): the subscriber gets the new node's data without
/// a restart of its own, on `/clock` and on a DAQ channel.
#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn a_restarted_node_reaches_a_subscriber_that_stayed_up() {
    let env = Env::new(72);
    let surrogate = ["--tier", "surrogate"];
    let first = env.node(&surrogate);
    let (probe, out) = env.probe("stays", &["record", "--wall-timeout", "10"]);
    std::thread::sleep(Duration::from_secs(3));
    first.signal("-KILL");
    drop(first);
    let mut second = env.node(&surrogate);
    let doc = env.finish_probe(probe, &out, Duration::from_secs(60));
    assert!(
        second.child.try_wait().unwrap().is_none(),
        "the second node died:\n{}",
        second.stderr_text()
    );
    second.signal("-INT");
    second.wait_timeout(Duration::from_secs(20));
    // The second node's sim time starts again from zero: where it falls is the restart.
    let after_restart = |topic: &str| {
        let stamps: Vec<i64> = messages(&doc, topic).iter().map(stamp_ns).collect();
        let restart = stamps.windows(2).position(|w| w[1] < w[0]);
        let restart = restart
            .unwrap_or_else(|| panic!("{topic}: no restart seen in {} messages", stamps.len()));
        (restart + 1, stamps.len() - restart - 1)
    };
    for topic in ["/clock", &format!("{NS}/lid/load_cell")] {
        let (before, after) = after_restart(topic);
        // 1000 samples a second, paced to wall time: at least a tenth of a second of the
        // first node (the probe joins it late) and half a second of the second.
        assert!(
            before > 100 && after > 500,
            "{topic}: {before} messages from the first node, {after} from the second"
        );
    }
}

/// `export` of a finished log: its `/clock` rows and its `/rosout` text.
fn export_log(log: &Path) -> (usize, String) {
    let dir = log.with_extension("csv");
    let o = common::sheartwin(&[
        "export",
        log.to_str().unwrap(),
        "--csv",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "export {log:?}: {}", common::stderr(&o));
    let rows = std::fs::read_to_string(dir.join("clock.csv")).map_or(0, |t| t.lines().count() - 1);
    (
        rows,
        std::fs::read_to_string(dir.join("rosout.csv")).unwrap_or_default(),
    )
}

/// SIGINT, SIGTERM and SIGHUP each end the node cleanly (exit 0: a signal is how a node
/// ends) with its log finished, early (packing the paper bed, before DDS starts: issue 17
/// item 5) and late (while it steps).
#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn run_finishes_its_log_on_each_signal_early_and_late() {
    let env = Env::new(69);
    let signals = [("-INT", "SIGINT"), ("-TERM", "SIGTERM"), ("-HUP", "SIGHUP")];
    // The node ended within `limit` of the signal, cleanly, and said on what.
    let stopped = |node: &mut Proc, name: &str, sent: Instant, limit: Duration| {
        let status = node.wait_timeout(Duration::from_secs(30));
        let stderr = node.stderr_text();
        assert!(
            sent.elapsed() < limit,
            "{name}: took {:?}:\n{stderr}",
            sent.elapsed()
        );
        assert!(status.success(), "{name}: exit {status}:\n{stderr}");
        assert!(
            stderr.contains(&format!("stopped on {name} at sim time"))
                && !stderr.contains("panicked"),
            "{stderr}"
        );
    };
    // Early: the paper scene on the reference tier, each in its own folder, where `runs/`
    // gets its default log, on its own domain.
    let mut early: Vec<(Proc, PathBuf)> = signals
        .iter()
        .enumerate()
        .map(|(k, (_, name))| {
            let cwd = env.dir.join(format!("early_{name}"));
            std::fs::create_dir_all(&cwd).unwrap();
            let stderr = env.dir.join(format!("early_{name}.stderr"));
            let child = env
                .command(Path::new(env!("CARGO_BIN_EXE_sheartwin")))
                .env("ROS_DOMAIN_ID", (env.domain + 10 + k as u16).to_string())
                .args(["run", "--tier", "reference"])
                .current_dir(&cwd)
                .stdout(Stdio::null())
                .stderr(std::fs::File::create(&stderr).unwrap())
                .spawn()
                .unwrap();
            (
                Proc {
                    child,
                    name: "sheartwin",
                    stderr,
                },
                cwd.join("runs"),
            )
        })
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    for ((node, runs), (sig, name)) in early.iter().zip(signals) {
        assert!(!runs.exists(), "{name}: the bed was packed already");
        node.signal(sig);
    }
    let sent = Instant::now();
    for ((node, runs), (_, name)) in early.iter_mut().zip(signals) {
        // Acted on when the packing returns: about a second here.
        stopped(node, name, sent, Duration::from_secs(15));
        let logs: Vec<PathBuf> = std::fs::read_dir(&*runs)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        assert_eq!(logs.len(), 1, "{logs:?}");
        let (rows, rosout) = export_log(&logs[0]);
        assert_eq!(rows, 0, "{name}: stepped before stopping");
        assert!(rosout.contains(&format!("stopping on {name}")), "{rosout}");
    }
    // Late: the small scene, stepping.
    for (sig, name) in signals {
        let log = env.dir.join(format!("late_{name}.mcap"));
        let mut node = env.node(&["--pace", "fast", "--mcap", log.to_str().unwrap()]);
        let start = Instant::now();
        while !log.exists() {
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "no log:\n{}",
                node.stderr_text()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        std::thread::sleep(Duration::from_millis(1500));
        node.signal(sig);
        stopped(&mut node, name, Instant::now(), Duration::from_secs(3));
        let (rows, rosout) = export_log(&log);
        assert!(rows > 0, "{name}: nothing logged");
        assert!(rosout.contains(&format!("stopping on {name}")), "{rosout}");
    }
}

/// `run --duration` shorter than half the engine's period would run nothing: refused, exit 2,
/// before DDS, as `simulate --sim-time` is (in the DDS suite all the same: a regression
/// would start the node).
#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn run_refuses_a_duration_that_runs_no_period() {
    let env = Env::new(70);
    let o = env
        .command(Path::new(env!("CARGO_BIN_EXE_sheartwin")))
        .args(["run", "--scene", "scenes/small.toml", "--tier", "continuum"])
        .args(["--duration", "1e-9", "--no-log"])
        .current_dir(root())
        .output()
        .unwrap();
    common::assert_refused(&o, &["--duration 1e-9", "nothing would run"]);
}

const GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/small.mcap");

impl Env {
    fn replay(&self, file: &Path, extra: &[&str]) -> Proc {
        let stderr = self.dir.join("replay.stderr");
        let child = self
            .command(Path::new(env!("CARGO_BIN_EXE_sheartwin")))
            .arg("replay")
            .arg(file)
            .args(extra)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .unwrap();
        Proc {
            child,
            name: "replay",
            stderr,
        }
    }
}

/// A message as exact text: every float printed shortest-round-trip, so equal text is equal
/// bits (and -0.0 differs from 0.0).
fn exact(v: &Value) -> String {
    serde_json::to_string(v).unwrap()
}

/// What the golden log holds on `topic` from log time `from_ns` on, decoded with our types.
fn golden_messages<M: serde::de::DeserializeOwned>(topic: &str, from_ns: u64) -> Vec<M> {
    let bytes = std::fs::read(GOLDEN).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == topic && m.log_time >= from_ns)
        .map(|m| msgs::cdr::from_cdr(&m.data).unwrap())
        .collect()
}

#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn replay_is_to_rclpy_what_the_live_node_was() {
    let env = Env::new(66);
    let log = env.dir.join("live.mcap");
    let (probe, out) = env.probe("live", &["record", "--resume", "--until-sim", "0.045"]);
    let mut node = env.node(&[
        "--paused",
        "--pace",
        "fast",
        "--duration",
        "0.045",
        "--mcap",
        log.to_str().unwrap(),
    ]);
    let live = env.finish_probe(probe, &out, Duration::from_secs(120));
    let status = node.wait_timeout(Duration::from_secs(60));
    assert!(status.success(), "node: {status}\n{}", node.stderr_text());

    let (listener, out) = env.probe("replayed", &["listen"]);
    let mut replay = env.replay(&log, &["--wait-for-subscribers", "--delay", "1"]);
    let replayed = env.finish_probe(listener, &out, Duration::from_secs(120));
    let status = replay.wait_timeout(Duration::from_secs(60));
    let stderr = replay.stderr_text();
    assert!(status.success(), "replay: {status}\n{stderr}");
    assert!(stderr.contains("0 publish failures"), "{stderr}");

    assert_eq!(
        replayed["publishers"], live["publishers"],
        "the same topics with the same types"
    );
    for c in CHANNELS
        .iter()
        .filter(|c| c.rate == msgs::channels::Rate::Daq)
    {
        let topic = c.resolve(NS);
        let (want, got) = (messages(&live, &topic), messages(&replayed, &topic));
        assert_eq!(want.len(), 45, "{topic}: live");
        assert_eq!(got.len(), want.len(), "{topic}: replayed");
        for (w, g) in want.iter().zip(got) {
            assert_eq!(exact(g), exact(w), "{topic}");
        }
    }
    let clocks: Vec<i64> = messages(&replayed, "/clock").iter().map(stamp_ns).collect();
    assert!(clocks.windows(2).all(|w| w[1] > w[0]), "{clocks:?}");
    // Diagnostics and /rosout are events of wall time: the replay is the log's, exactly, and
    // the diagnostics the live probe saw (those after it matched) are a run of them.
    let diagnostics = logged::<msgs::types::DiagnosticArray>(&log, "/diagnostics");
    assert!(!diagnostics.is_empty());
    assert_eq!(exact_all(messages(&replayed, "/diagnostics")), diagnostics);
    let seen = exact_all(messages(&live, "/diagnostics"));
    assert!(!seen.is_empty());
    assert!(
        diagnostics
            .windows(seen.len())
            .any(|w| w == seen.as_slice()),
        "live diagnostics are not a run of the replayed ones"
    );
    // rclpy's own node logs to /rosout too: only the twin's records count.
    let twin_records: Vec<Value> = messages(&replayed, "/rosout")
        .iter()
        .filter(|m| m["name"] == msgs::channels::NODE_NAME)
        .cloned()
        .collect();
    assert_eq!(
        exact_all(&twin_records),
        logged::<msgs::types::Log>(&log, "/rosout")
    );
}

fn exact_all(values: &[Value]) -> Vec<String> {
    values.iter().map(exact).collect()
}

/// The messages a log holds on `topic`, decoded with our types, as exact JSON text.
fn logged<M: serde::de::DeserializeOwned + serde::Serialize>(
    path: &Path,
    topic: &str,
) -> Vec<String> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == topic)
        .map(|m| {
            let decoded: M = msgs::cdr::from_cdr(&m.data).unwrap();
            exact(&serde_json::to_value(decoded).unwrap())
        })
        .collect()
}

#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn replay_topics_remap_and_start_take_effect() {
    let env = Env::new(67);
    let load_cell = format!("{NS}/lid/load_cell");
    let film = format!("{NS}/film/thickness");
    let (listener, out) = env.probe(
        "listener",
        &[
            "listen",
            "--topic",
            &load_cell,
            "--topic",
            "/replayed/film=sensor_msgs/msg/Range",
            "--topic",
            "/clock",
            "--topic",
            &film,
            "--topic",
            &format!("{NS}/trough/velocity"),
            "--wait-for",
            &load_cell,
            "--wait-for",
            "/replayed/film",
            "--wait-for",
            "/clock",
        ],
    );
    let remap = format!("{film}:=/replayed/film");
    let mut replay = env.replay(
        Path::new(GOLDEN),
        &[
            "--topics",
            &load_cell,
            &film,
            "--remap",
            &remap,
            "--start",
            "0.002",
            "--wait-for-subscribers",
            "--delay",
            "1",
        ],
    );
    let doc = env.finish_probe(listener, &out, Duration::from_secs(120));
    let status = replay.wait_timeout(Duration::from_secs(60));
    assert!(
        status.success(),
        "replay: {status}\n{}",
        replay.stderr_text()
    );

    // The golden log's samples are at 1..5 ms: --start 0.002 leaves 3, 4 and 5 ms.
    let kept = [3_000_000, 4_000_000, 5_000_000];
    let cell = messages(&doc, &load_cell);
    assert_eq!(cell.iter().map(stamp_ns).collect::<Vec<_>>(), kept);
    let want: Vec<msgs::types::WrenchStamped> = golden_messages(&load_cell, kept[0] as u64);
    for (g, w) in cell.iter().zip(&want) {
        assert_eq!(g["header"]["frame_id"], w.header.frame_id.as_str());
        assert_eq!(f(&g["wrench"]["force"]["z"]), w.wrench.force.z);
        assert_eq!(f(&g["wrench"]["torque"]["z"]), w.wrench.torque.z);
    }
    let remapped = messages(&doc, "/replayed/film");
    let want: Vec<msgs::types::Range> = golden_messages(&film, kept[0] as u64);
    assert_eq!(remapped.iter().map(stamp_ns).collect::<Vec<_>>(), kept);
    for (g, w) in remapped.iter().zip(&want) {
        assert_eq!(f(&g["range"]), f64::from(w.range));
    }
    // Filtered out, and remapped away: no publisher, no message.
    for gone in [film.clone(), format!("{NS}/trough/velocity")] {
        assert!(messages(&doc, &gone).is_empty(), "{gone}");
        assert_eq!(doc["publishers"][&gone], serde_json::json!([]), "{gone}");
    }
    // The recorded /clock is filtered out: one made from the log times, before the data.
    let clocks: Vec<i64> = messages(&doc, "/clock").iter().map(stamp_ns).collect();
    assert_eq!(clocks, kept);
}

#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn replay_loops_at_its_rate_until_sigterm() {
    let env = Env::new(68);
    let (listener, out) = env.probe(
        "listener",
        &["listen", "--topic", "/clock", "--wall-timeout", "3"],
    );
    // 4 ms of log at rate 0.01: a pass every 0.4 s.
    let mut replay = env.replay(
        Path::new(GOLDEN),
        &[
            "--topics",
            "/clock",
            "--loop",
            "--rate",
            "0.01",
            "--wait-for-subscribers",
            "--delay",
            "0.5",
        ],
    );
    let doc = env.finish_probe(listener, &out, Duration::from_secs(60));
    assert!(
        replay.child.try_wait().unwrap().is_none(),
        "replay ended without a signal:\n{}",
        replay.stderr_text()
    );
    // What `kill`, systemd and container runtimes send; a replay ends on it as on Ctrl-C.
    replay.signal("-TERM");
    let status = replay.wait_timeout(Duration::from_secs(20));
    let stderr = replay.stderr_text();
    assert!(status.success(), "SIGTERM exit {status}:\n{stderr}");
    assert!(
        stderr.contains("stopped by SIGTERM") && !stderr.contains("panicked"),
        "{stderr}"
    );

    let received: Vec<(i64, i64)> = doc["clock_received_monotonic_ns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r[0].as_i64().unwrap(), r[1].as_i64().unwrap()))
        .collect();
    // The recorded /clock, over and over: 1..5 ms, back to 1 ms at each new pass.
    let passes: Vec<&[(i64, i64)]> = received
        .split_inclusive(|(clock, _)| *clock == 5_000_000)
        .filter(|p| p.len() == 5)
        .collect();
    assert!(passes.len() >= 3, "{received:?}");
    for pass in passes {
        let clocks: Vec<i64> = pass.iter().map(|r| r.0).collect();
        assert_eq!(clocks, [1, 2, 3, 4, 5].map(|k| k * 1_000_000));
        // Paced by log time over the rate: 4 ms of log in 0.4 s of wall time.
        let wall_s = (pass[4].1 - pass[0].1) as f64 / 1e9;
        assert!((wall_s - 0.4).abs() < 0.05, "a pass took {wall_s} s");
    }
}

/// The value of `key` in a diagnostics message.
fn diagnostic(m: &Value, key: &str) -> String {
    m["status"][0]["values"]
        .as_array()
        .unwrap()
        .iter()
        .find(|kv| kv["key"] == key)
        .unwrap_or_else(|| panic!("no diagnostics key {key}"))["value"]
        .as_str()
        .unwrap()
        .to_string()
}

/// Every DAQ channel of the table arrives with one message per DAQ period, none lost, for
/// `sim_s` of sim time.
fn assert_every_channel_at_its_rate(doc: &Value, sim_s: f64, scene: &Scene) {
    let period_ns = (scene.measure.sample_s * 1e9).round() as i64;
    let window = (sim_s / scene.measure.sample_s).round() as i64;
    for c in CHANNELS
        .iter()
        .filter(|c| c.rate == msgs::channels::Rate::Daq && c.direction == Direction::Publish)
    {
        let in_window: Vec<i64> = messages(doc, &c.resolve(NS))
            .iter()
            .map(stamp_ns)
            .filter(|t| *t <= window * period_ns)
            .collect();
        let want: Vec<i64> = (1..=window).map(|k| k * period_ns).collect();
        assert!(
            in_window == want,
            "{}: {} messages in (0, {sim_s}] s, want one per DAQ period ({window})",
            c.topic,
            in_window.len()
        );
    }
}

#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn the_surrogate_tier_keeps_to_wall_time_and_refuses_outside_its_envelope() {
    let env = Env::new(66);
    let (probe, out) = env.probe(
        "probe",
        &[
            "record",
            "--resume",
            "--until-sim",
            "3.0",
            "--wall-timeout",
            "40",
            "--setpoint",
            "speed:2.4@1.0",
            "--setpoint",
            "speed:3.5@1.5",
            // Three seconds of every channel at 1 kHz is more than a Python subscriber keeps
            // up with on two shared cores: the channels that this test reads.
            "--topic",
            "/sheartwin/trough/velocity",
            "--topic",
            "/sheartwin/lid/load_cell",
            "--topic",
            "/clock",
            "--topic",
            "/diagnostics",
            "--topic",
            "/rosout",
        ],
    );
    let mut node = env.node(&["--tier", "surrogate", "--paused", "--duration", "3.2"]);
    let doc = env.finish_probe(probe, &out, Duration::from_secs(120));
    let status = node.wait_timeout(Duration::from_secs(60));
    assert!(status.success(), "node: {status}\n{}", node.stderr_text());
    for topic in ["trough/velocity", "lid/load_cell"] {
        let stamps: Vec<i64> = messages(&doc, &format!("{NS}/{topic}"))
            .iter()
            .map(stamp_ns)
            .filter(|t| *t <= 3_000_000_000)
            .collect();
        let want: Vec<i64> = (1..=3000).map(|k| k * 1_000_000).collect();
        assert!(stamps == want, "{topic}: {} of 3000 samples", stamps.len());
    }

    // Paced to wall time: sim stamps against the probe's monotonic receive clock, from
    // 0.5 s of sim time on (discovery and the start are over by then). The rate is the
    // least-squares slope of sim time over receive time, so one sample the probe took late
    // (its callbacks run in Python) does not stand for the pacing of all the others.
    let received: Vec<(f64, f64)> = doc["load_cell_received_monotonic_ns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r[0].as_f64().unwrap() * 1e-9, r[1].as_f64().unwrap() * 1e-9))
        .filter(|(sim, _)| (0.5..=3.0).contains(sim))
        .collect();
    let n = received.len() as f64;
    let (sim_mean, wall_mean) = received
        .iter()
        .fold((0.0, 0.0), |(s, w), r| (s + r.0 / n, w + r.1 / n));
    let (covariance, wall_variance) = received.iter().fold((0.0, 0.0), |(c, v), r| {
        let dw = r.1 - wall_mean;
        (c + (r.0 - sim_mean) * dw, v + dw * dw)
    });
    let rate = covariance / wall_variance;
    assert!(
        (0.95..=1.05).contains(&rate),
        "sim time ran at {rate} x wall time over {} samples",
        received.len()
    );

    // In the envelope: acts at its stamp. Outside: refused with the envelope named.
    let speed_at = |t_ns: i64| {
        messages(&doc, &format!("{NS}/trough/velocity"))
            .iter()
            .find(|m| stamp_ns(m) == t_ns)
            .map(|m| f(&m["twist"]["linear"]["x"]))
            .unwrap()
    };
    assert_eq!(speed_at(1_000_000_000), 2.0);
    assert_eq!(speed_at(1_001_000_000), 2.4);
    assert_eq!(speed_at(2_000_000_000), 2.4);
    let refusals: Vec<String> = rosout_texts(&doc)
        .into_iter()
        .filter(|t| t.contains("refused setpoint"))
        .collect();
    assert_eq!(refusals.len(), 1, "{refusals:?}");
    assert!(
        refusals[0].contains("calibrated envelope"),
        "{}",
        refusals[0]
    );
    let last = messages(&doc, "/diagnostics").last().unwrap().clone();
    assert_eq!(diagnostic(&last, "tier"), "surrogate");
    assert!(
        diagnostic(&last, "tier_stated_error").contains("shear_stress_pa.top="),
        "{}",
        diagnostic(&last, "tier_stated_error")
    );
    assert_eq!(diagnostic(&last, "behind_real_time"), "");
}

#[test]
#[ignore = "DDS: run by tests/run.sh inside unshare -n"]
fn auto_states_its_choice_and_every_tier_publishes_the_table() {
    let env = Env::new(67);
    let scene = small_scene();
    // `run` without --tier: auto.
    let (probe, out) = env.probe("auto", &["record", "--resume", "--until-sim", "1.2"]);
    let mut node = env.node(&["--tier", "auto", "--paused", "--duration", "1.3"]);
    let doc = env.finish_probe(probe, &out, Duration::from_secs(120));
    let status = node.wait_timeout(Duration::from_secs(60));
    assert!(status.success(), "node: {status}\n{}", node.stderr_text());
    let stderr = node.stderr_text();
    let start = stderr
        .lines()
        .find(|l| l.contains("chosen by auto"))
        .unwrap_or_else(|| panic!("no start line naming auto's choice:\n{stderr}"));
    let last = messages(&doc, "/diagnostics").last().unwrap().clone();
    let tier = diagnostic(&last, "tier");
    assert!(
        start.contains(&format!("tier {tier} (")),
        "{start} vs {tier}"
    );
    assert_eq!(diagnostic(&last, "tier_asked"), "auto");
    assert_every_channel_at_its_rate(&doc, 1.2, &scene);
    drop(node);

    // The continuum tier: the same channels, and the same refusals. Paced to wall time: flat
    // out it would send its 50 samples in a burst of under a millisecond, and a burst that
    // overflows the Python reader's socket waits for reliable resends the node's exit cuts
    // short.
    let (probe, out) = env.probe(
        "continuum",
        &[
            "record",
            "--resume",
            "--until-sim",
            "0.05",
            "--setpoint",
            "speed:-1@0",
            "--setpoint",
            "speed:1.4@0.02",
        ],
    );
    let mut node = env.node(&["--tier", "continuum", "--paused", "--duration", "0.06"]);
    let doc = env.finish_probe(probe, &out, Duration::from_secs(120));
    let status = node.wait_timeout(Duration::from_secs(60));
    assert!(status.success(), "node: {status}\n{}", node.stderr_text());
    assert_every_channel_at_its_rate(&doc, 0.05, &scene);
    let refusals: Vec<String> = rosout_texts(&doc)
        .into_iter()
        .filter(|t| t.contains("refused setpoint"))
        .collect();
    assert_eq!(refusals.len(), 1, "{refusals:?}");
    let last = messages(&doc, "/diagnostics").last().unwrap().clone();
    assert_eq!(diagnostic(&last, "tier"), "continuum");
    let film = messages(&doc, &format!("{NS}/film/thickness"));
    assert!(film.iter().all(|m| f(&m["range"]) > 0.0));
}
