//! The logger without ROS: fixed samples logged into memory and read back with the mcap
//! crate's own reader, a byte-for-byte golden file, recovery of a cut file, export, and bad
//! input.

use std::path::{Path, PathBuf};

use mcap::{MessageStream, Summary};
use msgs::channels::{channel, ChannelId, Durability, Qos, Reliability, CHANNELS};
use msgs::types::WrenchStamped;

use super::*;
use crate::test_support::{peak_held_bytes, LONG_LOG_SAMPLES, STREAMING_BOUND_BYTES};
use crate::wire::{daq_messages, WireGeometry};

/// `SHEARTWIN_REGENERATE_GOLDEN=1 cargo test -p sheartwin golden` rewrites the golden file.
const GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/small.mcap");
/// The golden file's input: five fixed DAQ samples (the first 5 ms of `scenes/small.toml`
/// as the twin computed them when they were taken; no physics runs here, so a change of the
/// physics never changes the golden file).
const GOLDEN_SAMPLES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/small.samples.json");

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sheartwin-mcap-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn small_scene() -> twin::Scene {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenes/small.toml");
    crate::scene_file::load_scene(Some(Path::new(path)), &[]).unwrap()
}

fn golden_samples() -> Vec<twin::DaqSample> {
    serde_json::from_str(&std::fs::read_to_string(GOLDEN_SAMPLES).unwrap()).unwrap()
}

/// The fixed samples logged as `sheartwin record --reproducible` logs a run, in memory.
fn log_golden_samples() -> (Vec<twin::DaqSample>, Vec<u8>) {
    let scene = small_scene();
    let samples = golden_samples();
    let info = RunInfo::new(&scene, "fast", msgs::channels::DEFAULT_NAMESPACE, true).unwrap();
    let mut log = McapLog::in_memory(Path::new(GOLDEN), &info).unwrap();
    let geometry = WireGeometry::from_scene(&scene);
    for s in &samples {
        log.write_daq(&daq_messages(s, &geometry), 0).unwrap();
    }
    log.finish().unwrap();
    (samples, log.into_inner().into_inner())
}

#[test]
fn golden_file_byte_for_byte_and_read_back() {
    let (samples, bytes) = log_golden_samples();
    assert_eq!(samples.len(), 5);

    let summary = Summary::read(&bytes).unwrap().expect("a summary section");
    let stats = summary.stats.as_ref().expect("statistics");
    let daq_channels = CHANNELS.len() as u64 - 4; // all but diagnostics, rosout, setpoints
    assert_eq!(stats.message_count, daq_channels * samples.len() as u64);
    assert_eq!(stats.channel_count as usize, CHANNELS.len());
    assert_eq!(stats.metadata_count, 2);
    assert!(!summary.chunk_indexes.is_empty());
    assert!(summary
        .chunk_indexes
        .iter()
        .all(|c| c.compression == "zstd"));
    // Every channel with messages is indexed (the first chunk holds only schemas and channels).
    let indexed: std::collections::BTreeSet<u16> = summary
        .chunk_indexes
        .iter()
        .flat_map(|c| c.message_index_offsets.keys().copied())
        .collect();
    assert_eq!(indexed.len() as u64, daq_channels);
    for c in summary.channels.values() {
        let row = CHANNELS
            .iter()
            .find(|r| r.resolve(msgs::channels::DEFAULT_NAMESPACE) == c.topic)
            .unwrap();
        let schema = c.schema.as_ref().unwrap();
        assert_eq!(schema.name, row.type_name);
        assert_eq!(schema.encoding, "ros2msg");
        assert_eq!(
            schema.data.as_ref(),
            msgs::schema::mcap_schema(row.type_name).unwrap().as_bytes()
        );
        assert_eq!(c.message_encoding, "cdr");
        assert_eq!(c.metadata["offered_qos_profiles"], qos_yaml(&row.qos));
        assert!(c.metadata["topic_type_hash"].starts_with("RIHS01_"));
    }
    let copy = scratch("golden").join("small.mcap");
    std::fs::write(&copy, &bytes).unwrap();
    let run = read::Log::open(&copy)
        .unwrap()
        .metadata(RUN_METADATA)
        .unwrap()
        .unwrap();
    assert_eq!(run["seed"], "3");
    assert_eq!(run["version"], "reproducible");
    assert_eq!(
        toml::from_str::<twin::Scene>(&run["scene_toml"]).unwrap(),
        small_scene()
    );

    // The load cell's bytes are exactly the node's message for each sample.
    let geometry = WireGeometry::from_scene(&small_scene());
    let topic = channel(ChannelId::LidLoadCell).resolve(msgs::channels::DEFAULT_NAMESPACE);
    let load_cell: Vec<_> = MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == topic)
        .collect();
    assert_eq!(load_cell.len(), samples.len());
    for (m, s) in load_cell.iter().zip(&samples) {
        let expected = daq_messages(s, &geometry)
            .get(ChannelId::LidLoadCell)
            .cloned()
            .map(WrenchStamped::try_from)
            .unwrap()
            .unwrap();
        assert_eq!(m.data.as_ref(), msgs::cdr::to_cdr(&expected).unwrap());
        assert_eq!(
            msgs::cdr::from_cdr::<WrenchStamped>(&m.data).unwrap(),
            expected
        );
        assert_eq!(m.log_time, sim_log_time_ns(s.time_s));
        assert_eq!(m.publish_time, m.log_time);
    }

    if std::env::var_os("SHEARTWIN_REGENERATE_GOLDEN").is_some() {
        std::fs::create_dir_all(Path::new(GOLDEN).parent().unwrap()).unwrap();
        std::fs::write(GOLDEN, &bytes).unwrap();
    }
    let golden =
        std::fs::read(GOLDEN).expect("golden file (SHEARTWIN_REGENERATE_GOLDEN=1 writes it)");
    assert!(
        golden == bytes,
        "{} differs from this run's log ({} vs {} bytes); if the change is meant, regenerate with SHEARTWIN_REGENERATE_GOLDEN=1",
        GOLDEN,
        golden.len(),
        bytes.len()
    );
}

#[test]
fn log_time_never_goes_back_on_a_channel() {
    let dir = scratch("monotonic");
    let path = dir.join("m.mcap");
    let info = RunInfo::new(&small_scene(), "fast", "/sheartwin", true).unwrap();
    let mut log = McapLog::create(&path, &info).unwrap();
    let clock = |ns| msgs::types::Clock {
        clock: msgs::types::Time::from_ns(ns),
    };
    // A reset sends sim time back to zero.
    for ns in [5, 7, 2] {
        log.write(ChannelId::Clock, ns, 0, &clock(ns)).unwrap();
    }
    log.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let times: Vec<u64> = MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap().log_time)
        .collect();
    assert_eq!(times, [5, 7, 7]);
}

#[test]
fn chunks_close_by_wall_time_and_a_cut_file_recovers() {
    let dir = scratch("recover");
    let path = dir.join("cut.mcap");
    let info = RunInfo::new(&small_scene(), "fast", "/sheartwin", false).unwrap();
    let mut log = McapLog::create(&path, &info).unwrap();
    let clock = |ns| msgs::types::Clock {
        clock: msgs::types::Time::from_ns(ns),
    };
    log.write(ChannelId::Clock, 1, 0, &clock(1)).unwrap();
    std::thread::sleep(CHUNK_MAX_AGE + Duration::from_millis(50));
    // The chunk is now over a second old: it closes with this message in it.
    log.write(ChannelId::Clock, 2, 0, &clock(2)).unwrap();
    let on_disk = std::fs::read(&path).unwrap();
    // As a SIGKILL leaves it: no summary, plus half of a further chunk.
    log.write(ChannelId::Clock, 3, 0, &clock(3)).unwrap();
    log.finish().unwrap();
    let full = std::fs::read(&path).unwrap();
    let mut cut = on_disk.clone();
    cut.extend_from_slice(&full[on_disk.len()..on_disk.len() + 20]);
    std::fs::write(&path, &cut).unwrap();

    let err = crate::export::export(&path, &dir.join("csv"), false).unwrap_err();
    assert!(err.to_string().contains("truncated"), "{err}");
    let out = dir.join("fixed.mcap");
    let r = recover(&path, &out).unwrap();
    assert_eq!(
        r,
        Recovered {
            messages: 2,
            cut_short: true,
            skipped_chunks: 0,
            rebuilt_channels: false,
            orphans: 0,
        }
    );
    let bytes = std::fs::read(&out).unwrap();
    let summary = Summary::read(&bytes).unwrap().unwrap();
    assert_eq!(summary.stats.unwrap().message_count, 2);
    assert_eq!(summary.channels.len(), CHANNELS.len());
    assert_eq!(summary.metadata_indexes.len(), 2);
    assert!(crate::export::export(&out, &dir.join("csv"), false).is_ok());
}

/// A log of `n` DAQ samples (the first golden sample, restamped every ms) over several
/// chunks: its bytes, its chunk indexes and its message count.
fn multi_chunk_log(dir: &Path, n: usize) -> (Vec<u8>, Vec<mcap::records::ChunkIndex>, u64) {
    let scene = small_scene();
    let info = RunInfo::new(&scene, "fast", "/sheartwin", true).unwrap();
    let path = dir.join("full.mcap");
    let mut log = McapLog::create(&path, &info).unwrap();
    let geometry = WireGeometry::from_scene(&scene);
    let base = golden_samples()[0];
    for k in 1..=n {
        let s = twin::DaqSample {
            time_s: k as f64 * 1e-3,
            ..base
        };
        log.write_daq(&daq_messages(&s, &geometry), 0).unwrap();
    }
    let total = log.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let chunks = Summary::read(&bytes).unwrap().unwrap().chunk_indexes;
    (bytes, chunks, total)
}

/// Flips bytes in the middle of chunk `c`'s compressed data.
fn damaged(bytes: &[u8], c: &mcap::records::ChunkIndex) -> Vec<u8> {
    let mut b = bytes.to_vec();
    let mid = (c.chunk_start_offset + c.chunk_length / 2) as usize;
    for x in &mut b[mid..mid + 16] {
        *x ^= 0xA5;
    }
    b
}

#[test]
fn recover_keeps_every_intact_chunk_whichever_is_damaged() {
    let dir = scratch("damaged");
    let (bytes, chunks, total) = multi_chunk_log(&dir, 1500);
    // The writer's first chunk holds the schemas and channels; two or more hold messages.
    assert!(chunks.len() >= 3, "{} chunks", chunks.len());
    let summary = Summary::read(&bytes).unwrap().unwrap();
    let in_chunk = |c| summary.stream_chunk(&bytes, c).unwrap().count() as u64;
    assert_eq!(in_chunk(&chunks[0]), 0);
    let cut_at = mcap::read::footer(&bytes).unwrap().summary_start as usize;
    let cases = [
        // The first chunk: a complete file's summary still names every channel.
        ("first", damaged(&bytes, &chunks[0]), total, false),
        // ... and cut before its summary, as a killed run: channels rebuilt from the table.
        (
            "first, cut",
            damaged(&bytes, &chunks[0])[..cut_at].to_vec(),
            total,
            true,
        ),
        // A chunk of messages: the others kept.
        (
            "second",
            damaged(&bytes, &chunks[1]),
            total - in_chunk(&chunks[1]),
            false,
        ),
    ];
    for (what, file, kept, rebuilt) in cases {
        let input = dir.join("damaged.mcap");
        std::fs::write(&input, &file).unwrap();
        let out = dir.join("fixed.mcap");
        let _ = std::fs::remove_file(&out);
        let r = recover(&input, &out).unwrap();
        assert_eq!(
            (r.messages, r.skipped_chunks, r.rebuilt_channels, r.orphans),
            (kept, 1, rebuilt, 0),
            "{what}"
        );
        assert!(kept > 0 && kept <= total);
        let fixed = std::fs::read(&out).unwrap();
        let summary = Summary::read(&fixed).unwrap().unwrap();
        assert_eq!(summary.stats.unwrap().message_count, kept, "{what}");
        assert_eq!(summary.channels.len(), CHANNELS.len(), "{what}");
        assert_eq!(summary.metadata_indexes.len(), 2, "{what}");
        let e = crate::export::export(&out, &dir.join("csv"), false).unwrap();
        assert_eq!(e.messages, kept, "{what}");
    }
}

#[test]
fn bad_input_is_a_clear_error() {
    let dir = scratch("bad");
    let empty = dir.join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let text = dir.join("text.mcap");
    std::fs::write(&text, b"time_s,load\n0,1\n").unwrap();
    for (file, says) in [
        (&empty, "empty file"),
        (&text, "not an MCAP file"),
        (&dir.join("missing.mcap"), "No such file"),
    ] {
        let out = dir.join("out.mcap");
        for err in [
            recover(file, &out).unwrap_err(),
            crate::export::export(file, &dir.join("csv"), true).unwrap_err(),
        ] {
            assert!(err.to_string().contains(says), "{err}");
        }
    }
}

#[test]
fn offered_qos_reads_what_we_write_and_what_newer_rosbag2_writes() {
    for row in CHANNELS {
        assert_eq!(read::offered_qos(&qos_yaml(&row.qos)), Ok(Some(row.qos)));
    }
    // rosbag2 Jazzy and later: names, infinite durations, one profile per publisher.
    let infinite = "\n    sec: 9223372036\n    nsec: 854775807";
    let names = format!(
        "- history: keep_last\n  depth: 5\n  reliability: best_effort\n  durability: transient_local\n  deadline:{infinite}\n  lifespan:{infinite}\n  liveliness: automatic\n  liveliness_lease_duration:{infinite}\n  avoid_ros_namespace_conventions: false\n- history: keep_last\n  depth: 7\n  reliability: reliable\n  durability: volatile"
    );
    let best_effort = Qos {
        reliability: Reliability::BestEffort,
        durability: Durability::TransientLocal,
        depth: 5,
    };
    assert_eq!(read::offered_qos(&names), Ok(Some(best_effort)));
    let keep_all = "- history: keep_all\n  depth: 0\n  reliability: system_default\n  durability: system_default";
    assert_eq!(
        read::offered_qos(keep_all).unwrap().unwrap(),
        Qos {
            reliability: Reliability::Reliable,
            durability: Durability::Volatile,
            depth: 1000,
        }
    );
    assert_eq!(read::offered_qos(""), Ok(None));
    assert_eq!(read::offered_qos("[]\n"), Ok(None));
    assert!(read::offered_qos("history: 1").is_err());
    assert!(
        read::offered_qos("- history: 1\n  depth: 1\n  reliability: 9\n  durability: 2")
            .unwrap_err()
            .contains("reliability: 9")
    );
    assert!(read::offered_qos("- depth: 1")
        .unwrap_err()
        .contains("history"));
}

#[test]
fn utc_text_of_known_instants() {
    assert_eq!(utc_text(0), "1970-01-01T00:00:00Z");
    assert_eq!(utc_text(1_798_675_200_000_000_000), "2026-12-31T00:00:00Z");
    assert_eq!(utc_text(951_782_400_000_000_000), "2000-02-29T00:00:00Z");
}

/// The logger alone, and its cost next to the twin's own time per sample (small scene):
/// `cargo test --release -p sheartwin --lib logger_bench -- --ignored --nocapture`.
#[test]
#[ignore = "benchmark"]
fn logger_bench() {
    let scene = small_scene();
    let mut twin = twin::Twin::new(&scene).unwrap();
    let geometry = WireGeometry::from_scene(&scene);
    let start = Instant::now();
    let mut samples = Vec::new();
    while samples.len() < 20 {
        samples.extend(twin.step());
    }
    let twin_per_sample_s = start.elapsed().as_secs_f64() / samples.len() as f64;
    let path = scratch("bench").join("bench.mcap");
    let info = RunInfo::new(&scene, "fast", "/sheartwin", false).unwrap();
    let mut log = McapLog::create(&path, &info).unwrap();
    let n = 20_000;
    let start = Instant::now();
    for k in 0..n {
        let mut s = samples[k % samples.len()];
        s.time_s = (k + 1) as f64 * 1e-3;
        log.write_daq(&daq_messages(&s, &geometry), unix_now_ns())
            .unwrap();
    }
    let messages = log.finish().unwrap();
    let log_per_sample_s = start.elapsed().as_secs_f64() / n as f64;
    let bytes = std::fs::metadata(&path).unwrap().len();
    let file = std::fs::read(&path).unwrap();
    let chunks = Summary::read(&file).unwrap().unwrap().chunk_indexes;
    let raw: u64 = chunks.iter().map(|c| c.uncompressed_size).sum();
    // The values repeat every 20 samples, so the compressed size is a lower bound.
    println!(
        "logger: {:.0} messages/s, {:.1} bytes/message in chunks before zstd, {:.1} on disk, {:.1} us per DAQ sample (12 messages); twin {:.0} us per sample: logging adds {:.3} %",
        messages as f64 / (log_per_sample_s * n as f64),
        raw as f64 / messages as f64,
        bytes as f64 / messages as f64,
        log_per_sample_s * 1e6,
        twin_per_sample_s * 1e6,
        100.0 * log_per_sample_s / twin_per_sample_s
    );
}

#[test]
fn default_names_never_overwrite_a_run_of_the_same_second() {
    let dir = std::env::temp_dir().join(format!("sheartwin-names-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut info = RunInfo::new(&twin::Scene::default(), "fast", "/sheartwin", true).unwrap();
    info.start_unix_ns = 1_796_000_000_000_000_000;
    let first = default_path_in(&dir, &info);
    assert!(
        first.ends_with("20261130T005320Z_paper.mcap"),
        "{}",
        first.display()
    );
    std::fs::write(&first, b"").unwrap();
    let second = default_path_in(&dir, &info);
    assert!(
        second.ends_with("20261130T005320Z_paper_2.mcap"),
        "{}",
        second.display()
    );
    std::fs::write(&second, b"").unwrap();
    assert!(default_path_in(&dir, &info).ends_with("20261130T005320Z_paper_3.mcap"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Export streams (issue 17 item 8): a log of many chunks is exported holding a few chunks,
/// not the file (its bytes alone are several times the bound). `--wide` must join every
/// channel on the DAQ stamps before its first row: it holds besides the numbers of each
/// stamp, which grow with the samples (not with the file's bytes).
#[test]
fn export_holds_a_few_chunks_not_the_log() {
    let (path, file_bytes) = crate::test_support::long_run_log();
    let samples = LONG_LOG_SAMPLES as u64;
    assert!(*file_bytes > 2 * STREAMING_BOUND_BYTES, "{file_bytes}");
    let dir = scratch("long-export");
    let (exported, held) =
        peak_held_bytes(|| crate::export::export(path, &dir.join("csv"), false).unwrap());
    // 11 DAQ channels and /clock per sample.
    assert_eq!(exported.messages, 12 * samples);
    assert!(
        held < STREAMING_BOUND_BYTES,
        "export held {held} bytes reading a {file_bytes}-byte log"
    );
    let (_, held) =
        peak_held_bytes(|| crate::export::export(path, &dir.join("wide"), true).unwrap());
    // A stamp, and its eight numbers with a mask in a map's node: about 100 bytes.
    let table = 200 * samples;
    assert!(
        held < STREAMING_BOUND_BYTES + table,
        "export --wide held {held} bytes reading a {file_bytes}-byte log of {samples} samples"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_particle_run_ends_with_the_solvers_convergence_as_a_metadata_record() {
    let dir = scratch("solver");
    let path = dir.join("run.mcap");
    let scene = small_scene();
    let mut engine =
        twin::engine::build(&scene, &twin::Tier::Reference, None).expect("the small scene builds");
    let info = RunInfo::new(&scene, "fast", "/sheartwin", true)
        .unwrap()
        .with_engine(engine.as_ref());
    let stop = crate::stop::install().unwrap();
    crate::record::record(
        engine.as_mut(),
        &scene,
        2e-4,
        &path,
        &info,
        stop,
        &mut |_| {},
    )
    .unwrap();
    let mut log = read::Log::open(&path).unwrap();
    let solver = log
        .metadata(SOLVER_METADATA)
        .unwrap()
        .expect("a solver record");
    let steps: u64 = solver["solver.steps"].parse().unwrap();
    assert_eq!(steps, engine.convergence().unwrap().steps);
    let residual_steps: u64 = solver["solver.residual_steps"].parse().unwrap();
    assert!(residual_steps > 0 && residual_steps < steps);
    let at_cap: f64 = solver["solver.at_sweep_cap_fraction"].parse().unwrap();
    assert!((0.0..=1.0).contains(&at_cap));
    for condition in ["normal", "cone", "slip"] {
        for stat in ["max", "mean_max", "rms", "over_tolerance_fraction"] {
            let key = format!("solver.residual.{condition}.{stat}");
            let v: f64 = solver[&key].parse().unwrap();
            assert!(v.is_finite() && v >= 0.0, "{key} = {v}");
        }
    }
    // The run's own record is still there, ahead of it.
    assert!(log.metadata(RUN_METADATA).unwrap().is_some());
}

/// `--max-log-duration` / `--max-log-size` (issue 16): numbered files, each a complete log
/// with the run's record, together every message of the unsplit log once, in order.
#[test]
fn a_split_log_is_numbered_complete_files_holding_every_message_once() {
    use crate::test_support::write_run_log;
    let dir = scratch("split");
    let whole = dir.join("whole.mcap");
    write_run_log(&whole, 2500, SplitArgs::default());
    let whole_count = read::Log::open(&whole)
        .unwrap()
        .summary
        .stats
        .unwrap()
        .message_count;
    // Each file's /clock log times, and its message count.
    let files = |base: &Path| {
        let mut out = Vec::new();
        for k in 0.. {
            let path = SplitArgs::numbered(base, k);
            if !path.exists() {
                break;
            }
            let mut log = read::Log::open(&path).unwrap();
            assert!(log.metadata(RUN_METADATA).unwrap().is_some(), "{path:?}");
            let clocks: Vec<u64> = log
                .messages()
                .unwrap()
                .map(Result::unwrap)
                .filter(|m| m.channel.topic == "/clock")
                .map(|m| m.log_time)
                .collect();
            let count = log.summary.stats.unwrap().message_count;
            out.push((clocks, count, std::fs::metadata(&path).unwrap().len()));
        }
        assert!(!base.exists(), "the unnumbered file of a split log");
        out
    };
    // 2500 samples at 1 kHz, a file per second of log time: 1000, 1000 and 500 samples.
    let base = dir.join("by_duration.mcap");
    write_run_log(
        &base,
        2500,
        SplitArgs {
            max_log_duration: Some(1.0),
            max_log_size: None,
        },
    );
    let by_duration = files(&base);
    let lengths: Vec<usize> = by_duration.iter().map(|f| f.0.len()).collect();
    assert_eq!(lengths, [1000, 1000, 500]);
    let clocks: Vec<u64> = by_duration.iter().flat_map(|f| f.0.clone()).collect();
    assert_eq!(
        clocks,
        (1..=2500).map(|k| k * 1_000_000).collect::<Vec<u64>>()
    );
    assert_eq!(by_duration.iter().map(|f| f.1).sum::<u64>(), whole_count);
    // By size: each file but the last at least the size, all of them every message.
    let base = dir.join("by_size.mcap");
    let max = 100_000;
    write_run_log(
        &base,
        2500,
        SplitArgs {
            max_log_duration: None,
            max_log_size: Some(max),
        },
    );
    let by_size = files(&base);
    assert!(by_size.len() >= 2, "{} files", by_size.len());
    assert!(by_size[..by_size.len() - 1].iter().all(|f| f.2 >= max));
    let clocks: Vec<u64> = by_size.iter().flat_map(|f| f.0.clone()).collect();
    assert_eq!(
        clocks,
        (1..=2500).map(|k| k * 1_000_000).collect::<Vec<u64>>()
    );
    assert_eq!(by_size.iter().map(|f| f.1).sum::<u64>(), whole_count);
}
