//! Every row of the channel table (`msgs::channels::CHANNELS`) is published or subscribed
//! by the node, logged by the MCAP logger and documented in the rendered table, because
//! each of them loops over the table. Adding a DAQ channel is its row plus its arm in
//! `bridge::wire::daq_message`; this test fails until both are there.

use std::collections::BTreeSet;
use std::path::Path;

use bridge::mcap_log::{qos_yaml, McapLog, RunInfo};
use bridge::node;
use bridge::wire::{self, daq_messages, WireGeometry};
use mcap::{MessageStream, Summary};
use msgs::channels::{markdown_table, ChannelId, Direction, Rate, CHANNELS, DEFAULT_NAMESPACE};
use twin::{DaqSample, Scene, SetpointKind};

fn sample() -> DaqSample {
    DaqSample {
        time_s: 0.003,
        trough_speed_m_s: 2.0,
        film_thickness_m: 4e-3,
        supporting_load_n: 12.0,
        ..DaqSample::default()
    }
}

#[test]
fn every_row_is_published_or_subscribed() {
    let published = node::channels(Direction::Publish);
    let subscribed = node::channels(Direction::Subscribe);
    let geometry = WireGeometry::from_scene(&Scene::default());
    let messages = daq_messages(&sample(), &geometry);
    for c in CHANNELS {
        match c.direction {
            Direction::Publish => assert!(published.contains(&c.id), "{} not published", c.topic),
            Direction::Subscribe => {
                assert!(subscribed.contains(&c.id), "{} not subscribed", c.topic);
                // ...and a setpoint kind arrives on it.
                assert!(
                    SetpointKind::ALL
                        .iter()
                        .any(|k| wire::setpoint_channel(*k) == c.id),
                    "{}: no setpoint comes on it",
                    c.topic
                );
            }
        }
        // A DAQ-rate row gets its message from every sample, of the row's type (the publish
        // loop publishes every message of `daq_messages`).
        if c.rate == Rate::Daq {
            let m = messages
                .get(c.id)
                .unwrap_or_else(|| panic!("{}: no message from a sample", c.topic));
            assert_eq!(m.type_name(), c.type_name, "{}", c.topic);
        }
    }
    assert_eq!(published.len() + subscribed.len(), CHANNELS.len());
}

#[test]
fn every_row_is_logged() {
    let scene = Scene::default();
    let info = RunInfo::new(&scene, "fast", DEFAULT_NAMESPACE, true).unwrap();
    let mut log = McapLog::in_memory(Path::new("channel_table.mcap"), &info).unwrap();
    log.write_daq(
        &daq_messages(&sample(), &WireGeometry::from_scene(&scene)),
        0,
    )
    .unwrap();
    // The events the publish thread logs on the other rows, as it logs them.
    let diagnostics = msgs::types::DiagnosticArray::default();
    log.write_now(ChannelId::Diagnostics, 0, &diagnostics)
        .unwrap();
    log.write_now(ChannelId::Rosout, 0, &msgs::types::Log::default())
        .unwrap();
    for kind in SetpointKind::ALL {
        let (id, m) = wire::setpoint_message(&twin::Setpoint {
            kind,
            value: 1.0,
            stamp_ns: 0,
        });
        log.write_raw(id, 3_000_000, 0, &m.to_cdr().unwrap())
            .unwrap();
    }
    log.finish().unwrap();
    let bytes = log.into_inner().into_inner();

    let summary = Summary::read(&bytes).unwrap().unwrap();
    let with_messages: BTreeSet<String> = MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap().channel.topic.clone())
        .collect();
    for c in CHANNELS {
        let topic = c.resolve(DEFAULT_NAMESPACE);
        let logged = summary
            .channels
            .values()
            .find(|l| l.topic == topic)
            .unwrap_or_else(|| panic!("{topic}: no channel in the log"));
        assert_eq!(logged.schema.as_ref().unwrap().name, c.type_name);
        assert_eq!(logged.metadata["offered_qos_profiles"], qos_yaml(&c.qos));
        assert!(with_messages.contains(&topic), "{topic}: nothing logged");
    }
}

#[test]
fn every_row_is_documented() {
    let table = markdown_table();
    for c in CHANNELS {
        let row = table
            .lines()
            .find(|l| l.starts_with(&format!("| `{}` |", c.topic)))
            .unwrap_or_else(|| panic!("{}: no row in the rendered table", c.topic));
        assert!(row.contains(&format!("`{}`", c.type_name)), "{row}");
        assert!(
            !c.meaning.is_empty() && !c.mirrors.is_empty(),
            "{}",
            c.topic
        );
        assert!(row.contains(c.meaning), "{row}");
    }
}

/// The Python scripts (tests/ros/probe.py, tests/mcap/check_logs.py, the reliability
/// benchmarks) take topics and message types from `tests/channels.json`, so that they need
/// no rclpy to know them; this keeps that file equal to the table. After a change to the
/// table, `SHEARTWIN_WRITE_CHANNELS=1 cargo test -p sheartwin --test channel_table` rewrites it.
#[test]
fn the_python_scripts_channel_list_is_the_table() {
    let rows: Vec<serde_json::Value> = CHANNELS
        .iter()
        .map(|c| {
            serde_json::json!({
                "topic": c.topic,
                "type": c.type_name,
                "direction": match c.direction {
                    Direction::Publish => "publish",
                    Direction::Subscribe => "subscribe",
                },
                "rate": match c.rate {
                    Rate::Daq => "daq",
                    Rate::WallHz(_) => "wall",
                    Rate::Event => "event",
                },
            })
        })
        .collect();
    let table = serde_json::json!({ "namespace": DEFAULT_NAMESPACE, "channels": rows });
    let expected = serde_json::to_string_pretty(&table).unwrap() + "\n";
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/channels.json");
    if std::env::var_os("SHEARTWIN_WRITE_CHANNELS").is_some() {
        std::fs::write(&path, &expected).unwrap();
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == expected,
        "{} differs from msgs::channels::CHANNELS; rewrite it with \
         SHEARTWIN_WRITE_CHANNELS=1 cargo test -p sheartwin --test channel_table",
        path.display()
    );
}
