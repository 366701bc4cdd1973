//! The replay plan without DDS: order, filters, remaps, `--start`, the `/clock` rule, the type
//! and QoS rules, on the golden file and on small hand-made logs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use clap::Parser;
use msgs::channels::{channel, Durability, Reliability};

use msgs::cdr::from_cdr;
use msgs::types::WrenchStamped;

use super::*;

const GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/small.mcap");
const LOAD_CELL: &str = "/sheartwin/lid/load_cell";

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: ReplayArgs,
}

fn args(line: &[&str]) -> ReplayArgs {
    Cli::try_parse_from(std::iter::once("replay").chain(line.iter().copied()))
        .unwrap()
        .args
}

fn plan_of(path: &Path, line: &[&str]) -> Result<Plan, BridgeError> {
    let mut full = vec![path.to_str().unwrap()];
    full.extend_from_slice(line);
    plan(path, &args(&full))
}

/// What a pass publishes.
fn messages(plan: &Plan) -> Vec<Outgoing> {
    plan.outgoing().unwrap().map(Result::unwrap).collect()
}

fn topics(plan: &Plan) -> Vec<String> {
    messages(plan)
        .iter()
        .map(|m| plan.tracks[m.track].topic.to_string())
        .collect()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sheartwin-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn wrench(t_ns: u64) -> Vec<u8> {
    let mut m = WrenchStamped::default();
    m.header.stamp = Time::from_ns(t_ns);
    m.wrench.force.z = t_ns as f64;
    to_cdr(&m).unwrap()
}

fn clock(t_ns: u64) -> Vec<u8> {
    to_cdr(&Clock {
        clock: Time::from_ns(t_ns),
    })
    .unwrap()
}

/// One channel of a hand-made log: topic, type, metadata, message bytes at a log time.
type Spec<'a> = (
    &'a str,
    &'a str,
    &'a [(&'a str, &'a str)],
    fn(u64) -> Vec<u8>,
);

/// A log with these channels (our schema texts where we have them), each with a message at
/// each of `times_ns`.
fn hand_made(name: &str, channels: &[Spec], times_ns: &[u64]) -> PathBuf {
    hand_made_with(name, true, channels, times_ns)
}

/// As [`hand_made`], its messages in chunks or (`chunked` false) outside any.
fn hand_made_with(name: &str, chunked: bool, channels: &[Spec], times_ns: &[u64]) -> PathBuf {
    let path = scratch(name);
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .use_chunks(chunked)
        .create(std::io::BufWriter::new(
            std::fs::File::create(&path).unwrap(),
        ))
        .unwrap();
    let mut ids = Vec::new();
    for (topic, type_name, metadata, payload) in channels {
        let text = schema::mcap_schema(type_name).unwrap_or_default();
        let schema = w.add_schema(type_name, "ros2msg", text.as_bytes()).unwrap();
        let metadata: BTreeMap<String, String> = metadata
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        ids.push((
            w.add_channel(schema, topic, "cdr", &metadata).unwrap(),
            *payload,
        ));
    }
    for (k, t) in times_ns.iter().enumerate() {
        for (id, payload) in &ids {
            let header = mcap::records::MessageHeader {
                channel_id: *id,
                sequence: k as u32,
                log_time: *t,
                publish_time: *t,
            };
            w.write_to_known_channel(&header, &payload(*t)).unwrap();
        }
    }
    w.finish().unwrap();
    drop(w);
    path
}

fn usage_text(r: Result<Plan, BridgeError>) -> String {
    match r {
        Err(e @ BridgeError::Usage(_)) => e.to_string(),
        Err(e) => panic!("not a usage error: {e}"),
        Ok(_) => panic!("accepted"),
    }
}

fn file_text(r: Result<Plan, BridgeError>) -> String {
    match r {
        Err(e @ BridgeError::File { .. }) => {
            assert_eq!(e.exit_code(), 2);
            e.to_string()
        }
        Err(e) => panic!("not a file error: {e}"),
        Ok(_) => panic!("accepted"),
    }
}

#[test]
fn every_channel_type_of_the_table_is_replayed() {
    for c in CHANNELS {
        assert!(
            replay_types().iter().any(|t| t.name == c.type_name),
            "{}",
            c.type_name
        );
    }
}

#[test]
fn the_golden_log_in_log_time_order_with_its_own_clock_and_qos() {
    let p = plan_of(Path::new(GOLDEN), &[]).unwrap();
    assert!(p.in_order);
    let all = messages(&p);
    // 5 samples of 11 DAQ channels and /clock; the recorded /clock, none made up.
    assert_eq!(all.len(), 60);
    assert_eq!(p.tracks.len(), 12);
    assert!(p.tracks.iter().all(|t| t.recorded.is_some()));
    assert_eq!(p.origin_ns, 1_000_000);
    assert!((p.span_s() - 0.004).abs() < 1e-12);
    let times: Vec<u64> = all.iter().map(|m| m.log_time_ns).collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]));
    // Within one sample, the node's order: the DAQ channels, then /clock.
    assert_eq!(topics(&p)[..12].last().unwrap(), "/clock");
    assert_eq!(topics(&p)[0], "/sheartwin/trough/velocity");
    for t in &p.tracks {
        let row = CHANNELS
            .iter()
            .find(|r| r.resolve(DEFAULT_NAMESPACE) == t.topic.to_string())
            .unwrap();
        assert_eq!(t.qos, row.qos, "{}", row.topic);
        assert_eq!(t.ty.name, row.type_name);
    }
    // Bytes as recorded: decoding them gives the recorded values.
    let first_load = all
        .iter()
        .find(|m| p.tracks[m.track].topic.to_string() == LOAD_CELL)
        .unwrap();
    let m: WrenchStamped = from_cdr(&first_load.cdr).unwrap();
    assert_eq!(m.header.stamp, Time::from_ns(1_000_000));
}

#[test]
fn a_log_out_of_log_time_order_plays_in_it_through_the_chunk_indexes() {
    let path = hand_made(
        "unordered.mcap",
        &[
            (LOAD_CELL, WrenchStamped::TYPE_NAME, &[], wrench),
            ("/clock", Clock::TYPE_NAME, &[], clock),
        ],
        &[5, 3, 9, 3],
    );
    let p = plan_of(&path, &[]).unwrap();
    assert!(!p.in_order);
    let played: Vec<(u64, String)> = messages(&p)
        .iter()
        .map(|m| (m.log_time_ns, p.tracks[m.track].topic.to_string()))
        .collect();
    // Equal log times in file order: both messages at 3 ns in turn, each load cell before
    // its clock.
    let want: Vec<(u64, String)> = [3, 3, 5, 9]
        .iter()
        .flat_map(|t| [(*t, LOAD_CELL.to_string()), (*t, "/clock".to_string())])
        .collect();
    assert_eq!(played, want);
    assert_eq!(p.origin_ns, 3);
    assert!((p.span_s() - 6e-9).abs() < 1e-18);

    // Without chunks there is no index to sort by: refused, not played out of order.
    let path = hand_made_with(
        "unordered_unchunked.mcap",
        false,
        &[(LOAD_CELL, WrenchStamped::TYPE_NAME, &[], wrench)],
        &[5, 3],
    );
    let e = file_text(plan_of(&path, &[]));
    assert!(
        e.contains("out of log-time order") && e.contains("recover"),
        "{e}"
    );
    // In order, an unchunked log plays in file order.
    let path = hand_made_with(
        "ordered_unchunked.mcap",
        false,
        &[(LOAD_CELL, WrenchStamped::TYPE_NAME, &[], wrench)],
        &[3, 5],
    );
    let p = plan_of(&path, &[]).unwrap();
    assert!(p.in_order);
    assert_eq!(topics(&p), ["/clock", LOAD_CELL, "/clock", LOAD_CELL]);
}

/// A statistics record that misstates the first log time does not move the origin: the
/// messages' own first time is it (the pass the statistics would have saved is made again).
#[test]
fn misstated_statistics_do_not_move_the_origin() {
    for stated_ns in [1u64, 5] {
        let path = hand_made(
            &format!("stated_{stated_ns}.mcap"),
            &[(LOAD_CELL, WrenchStamped::TYPE_NAME, &[], wrench)],
            &[3, 5, 9],
        );
        let mut bytes = std::fs::read(&path).unwrap();
        let statistics_at = {
            let footer = mcap::read::footer(&bytes).unwrap();
            let offsets = &bytes[footer.summary_offset_start as usize..bytes.len() - 8];
            mcap::read::LinearReader::sans_magic(offsets)
                .find_map(|r| match r.unwrap() {
                    mcap::records::Record::SummaryOffset(o)
                        if o.group_opcode == mcap::records::op::STATISTICS =>
                    {
                        Some(o.group_start as usize)
                    }
                    _ => None,
                })
                .unwrap()
        };
        // Opcode and length; the message count; schema, channel, attachment, metadata and
        // chunk counts; then the first log time.
        let at = statistics_at + 1 + 8 + 8 + 2 + 4 * 4;
        bytes[at..at + 8].copy_from_slice(&stated_ns.to_le_bytes());
        std::fs::write(&path, &bytes).unwrap();
        let stats = mcap::Summary::read(&bytes).unwrap().unwrap().stats.unwrap();
        assert_eq!(stats.message_start_time, stated_ns);
        let p = plan_of(&path, &[]).unwrap();
        assert_eq!(p.origin_ns, 3);
        assert_eq!(topics(&p), ["/clock", LOAD_CELL].repeat(3));
    }
}

#[test]
fn start_skips_from_the_first_message_on() {
    let p = plan_of(Path::new(GOLDEN), &["--start", "0.002"]).unwrap();
    // First message at 1 ms: 3, 4 and 5 ms are left (a message exactly at the start stays).
    assert_eq!(p.origin_ns, 3_000_000);
    let all = messages(&p);
    assert_eq!(all.len(), 36);
    assert_eq!(all[0].log_time_ns, 3_000_000);
    let e = usage_text(plan_of(Path::new(GOLDEN), &["--start", "1"]));
    assert!(e.contains("nothing to replay"), "{e}");
}

#[test]
fn topics_filter_and_the_clock_is_made_from_log_times() {
    let p = plan_of(Path::new(GOLDEN), &["--topics", LOAD_CELL]).unwrap();
    assert_eq!(p.tracks.len(), 2);
    assert!(p.tracks[1].recorded.is_none());
    assert_eq!(p.tracks[1].qos, channel(ChannelId::Clock).qos);
    // /clock first at each log time, then the load cell.
    let want: Vec<&str> = (0..5).flat_map(|_| ["/clock", LOAD_CELL]).collect();
    assert_eq!(topics(&p), want);
    for pair in messages(&p).chunks(2) {
        let c: Clock = from_cdr(&pair[0].cdr).unwrap();
        assert_eq!(c.clock.as_ns() as u64, pair[1].log_time_ns);
    }
    let e = usage_text(plan_of(
        Path::new(GOLDEN),
        &["--topics", "/sheartwin/lid/load_cel"],
    ));
    assert!(e.contains("no such topic") && e.contains(LOAD_CELL), "{e}");
}

#[test]
fn remap_renames_and_a_remapped_clock_is_made_up_again() {
    let p = plan_of(
        Path::new(GOLDEN),
        &[
            "--remap",
            "/clock:=/recorded_clock",
            "--remap",
            &format!("{LOAD_CELL}:=/cell"),
        ],
    )
    .unwrap();
    let names: Vec<String> = p.tracks.iter().map(|t| t.topic.to_string()).collect();
    assert!(names.contains(&"/cell".to_string()) && !names.contains(&LOAD_CELL.to_string()));
    assert!(names.contains(&"/recorded_clock".to_string()));
    assert_eq!(names.last().unwrap(), "/clock");
    assert_eq!(messages(&p).len(), 65);
    for bad in [
        "nope",
        ":=/x",
        "/clock:=",
        "/clock:=relative",
        "/clock:=/bad name",
        "/not_there:=/x",
    ] {
        let e = usage_text(plan_of(Path::new(GOLDEN), &["--remap", bad]));
        assert!(e.contains("--remap") || e.contains("no such topic"), "{e}");
    }
    let e = usage_text(plan_of(
        Path::new(GOLDEN),
        &["--remap", &format!("{LOAD_CELL}:=/clock")],
    ));
    assert!(e.contains("would both publish on /clock"), "{e}");
}

#[test]
fn bad_rate_start_and_delay_are_refused() {
    for arg in [
        "--rate=0",
        "--rate=-1",
        "--rate=NaN",
        "--rate=inf",
        "--start=-0.1",
        "--delay=-1",
    ] {
        let e = usage_text(plan_of(Path::new(GOLDEN), &[arg]));
        assert!(e.contains(arg.split('=').next().unwrap()), "{e}");
    }
}

#[test]
fn an_unknown_type_is_named_with_its_topic_unless_left_out() {
    let path = hand_made(
        "string.mcap",
        &[
            ("/note", "std_msgs/msg/String", &[], clock),
            (LOAD_CELL, WrenchStamped::TYPE_NAME, &[], wrench),
        ],
        &[1, 2],
    );
    let e = file_text(plan_of(&path, &[]));
    assert!(
        e.contains("/note") && e.contains("std_msgs/msg/String") && e.contains("--topics"),
        "{e}"
    );
    let p = plan_of(&path, &["--topics", LOAD_CELL]).unwrap();
    assert_eq!(topics(&p), ["/clock", LOAD_CELL, "/clock", LOAD_CELL]);
}

#[test]
fn qos_comes_from_the_recording_then_the_table_then_the_ros_default() {
    let t = WrenchStamped::TYPE_NAME;
    let names = "- history: keep_last\n  depth: 3\n  reliability: best_effort\n  durability: transient_local\n";
    let path = hand_made(
        "qos.mcap",
        &[
            (LOAD_CELL, t, &[("offered_qos_profiles", names)], wrench),
            // No recorded offer: the table's row for the topic...
            ("/sheartwin/section/lid_force", t, &[], wrench),
            // ...or, for a topic the table does not know, rclcpp's default offer.
            ("/rig2/lid/load_cell", t, &[], wrench),
        ],
        &[5],
    );
    let p = plan_of(&path, &[]).unwrap();
    let qos: Vec<Qos> = p.tracks.iter().map(|t| t.qos).collect();
    let recorded = Qos {
        reliability: Reliability::BestEffort,
        durability: Durability::TransientLocal,
        depth: 3,
    };
    assert_eq!(
        qos,
        [
            recorded,
            channel(ChannelId::SectionLidForce).qos,
            ROS_DEFAULT_QOS,
            channel(ChannelId::Clock).qos
        ]
    );
    let bad: &[(&str, &str)] = &[(
        "offered_qos_profiles",
        "- history: 1\n  reliability: 7\n  durability: 2",
    )];
    let path = hand_made("bad_qos.mcap", &[(LOAD_CELL, t, bad, wrench)], &[5]);
    let e = file_text(plan_of(&path, &[]));
    assert!(e.contains(LOAD_CELL) && e.contains("reliability: 7"), "{e}");
}

#[test]
fn a_message_that_does_not_decode_and_a_foreign_type_hash_are_file_errors() {
    let hash: &[(&str, &str)] = &[("topic_type_hash", "RIHS01_00")];
    let path = hand_made(
        "hash.mcap",
        &[(LOAD_CELL, WrenchStamped::TYPE_NAME, hash, wrench)],
        &[5],
    );
    let e = file_text(plan_of(&path, &[]));
    assert!(e.contains("type hash RIHS01_00"), "{e}");
    // A clock's 8 bytes are too short for a load cell's header and wrench.
    let path = hand_made(
        "short.mcap",
        &[(LOAD_CELL, WrenchStamped::TYPE_NAME, &[], clock)],
        &[5],
    );
    let e = file_text(plan_of(&path, &[]));
    assert!(
        e.contains("does not decode as geometry_msgs/msg/WrenchStamped"),
        "{e}"
    );
}

#[test]
fn file_problems_are_the_same_clear_errors_as_export() {
    let empty = scratch("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    assert!(file_text(plan_of(&empty, &[])).contains("empty file"));
    let golden = std::fs::read(GOLDEN).unwrap();
    let half = scratch("half.mcap");
    std::fs::write(&half, &golden[..golden.len() / 2]).unwrap();
    let e = file_text(plan_of(&half, &[]));
    assert!(e.contains("truncated") && e.contains("recover"), "{e}");
}

/// Replay streams (issue 17 item 8): planning a log of many chunks and playing one pass of it
/// hold a few chunks, not the file.
#[test]
fn planning_and_a_pass_hold_a_few_chunks_not_the_log() {
    use crate::test_support::{
        long_run_log, peak_held_bytes, LONG_LOG_SAMPLES, STREAMING_BOUND_BYTES,
    };
    let (path, file_bytes) = long_run_log();
    let (played, held) = peak_held_bytes(|| {
        let p = plan_of(path, &[]).unwrap();
        p.outgoing().unwrap().map(Result::unwrap).count()
    });
    assert_eq!(played, 12 * LONG_LOG_SAMPLES);
    assert!(
        held < STREAMING_BOUND_BYTES,
        "replay held {held} bytes reading a {file_bytes}-byte log"
    );
}

#[test]
fn foxglove_takes_its_address_only_with_an_equals_sign() {
    let default: SocketAddr = crate::foxglove::DEFAULT_ADDR.parse().unwrap();
    assert_eq!(args(&["log.mcap"]).foxglove, None);
    // A bare flag before the file leaves the file a file.
    let a = args(&["--foxglove", "log.mcap"]);
    assert_eq!(
        (a.foxglove, a.file),
        (Some(default), PathBuf::from("log.mcap"))
    );
    let a = args(&["log.mcap", "--foxglove=0.0.0.0:9000"]);
    assert_eq!(a.foxglove, Some("0.0.0.0:9000".parse().unwrap()));
    assert!(Cli::try_parse_from(["replay", "log.mcap", "--foxglove=localhost"]).is_err());
}
