//! The committed Foxglove layout (`docs/foxglove/sheartwin.layout.json`) names only topics of
//! the channel table, under the node's default namespace, and every message path it plots
//! ends in a numeric field of that topic's type: a renamed topic or field fails here rather
//! than leaving an empty panel in the app.

use std::collections::BTreeSet;

use msgs::channels::{CHANNELS, DEFAULT_NAMESPACE};
use msgs::schema;
use serde_json::Value;

const LAYOUT: &str = include_str!("../../docs/foxglove/sheartwin.layout.json");

const NUMERIC: &[&str] = &[
    "float64", "float32", "int64", "int32", "int16", "int8", "uint64", "uint32", "uint16", "uint8",
    "byte", "bool",
];

/// The type of `field` in message type `type_name` (full name), as written in its `.msg`.
fn field_type(type_name: &str, field: &str) -> Option<String> {
    let text = schema::msg_text(type_name).ok()?;
    let package = type_name.split('/').next()?;
    text.lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .filter(|l| !l.contains('='))
        .find_map(
            |l| match l.split_whitespace().collect::<Vec<_>>().as_slice() {
                [ty, name] if *name == field => Some(if NUMERIC.contains(ty) || ty.contains('/') {
                    ty.to_string()
                } else {
                    format!("{package}/{ty}")
                }),
                _ => None,
            },
        )
}

/// Walks `fields` from `type_name`; the last must be numeric (a plottable value).
fn numeric_path(type_name: &str, fields: &[&str]) -> Result<(), String> {
    let mut ty = type_name.to_string();
    for f in fields {
        let full = schema::full_name(&ty).map_err(|e| e.to_string())?;
        ty = field_type(&full, f).ok_or_else(|| format!("{full} has no field `{f}`"))?;
    }
    if NUMERIC.contains(&ty.as_str()) {
        Ok(())
    } else {
        Err(format!("ends in {ty}, not a number"))
    }
}

/// Every `(topic, fields)` the layout's panels read: plot paths and panels' own topics.
fn layout_paths() -> Vec<(String, Vec<String>)> {
    let layout: Value = serde_json::from_str(LAYOUT).expect("the layout is JSON");
    let configs = layout["configById"].as_object().expect("configById");
    let mut out = Vec::new();
    for config in configs.values() {
        for p in config["paths"].as_array().into_iter().flatten() {
            let value = p["value"].as_str().expect("a plot path has a value");
            let mut parts = value.split('.');
            let topic = parts.next().unwrap_or_default().to_string();
            out.push((topic, parts.map(str::to_string).collect()));
        }
        if let Some(topic) = config["topicToRender"].as_str() {
            out.push((topic.to_string(), Vec::new()));
        }
    }
    out
}

#[test]
fn every_topic_in_the_layout_is_in_the_channel_table_with_its_fields() {
    let paths = layout_paths();
    assert!(paths.len() >= 10, "the layout reads {} paths", paths.len());
    for (topic, fields) in &paths {
        let row = CHANNELS
            .iter()
            .find(|c| c.resolve(DEFAULT_NAMESPACE) == *topic)
            .unwrap_or_else(|| {
                panic!("the layout names {topic}, which is not in the channel table")
            });
        if !fields.is_empty() {
            let fields: Vec<&str> = fields.iter().map(String::as_str).collect();
            numeric_path(row.type_name, &fields)
                .unwrap_or_else(|e| panic!("{topic}.{}: {e}", fields.join(".")));
        }
    }
}

#[test]
fn the_layout_shows_every_published_data_channel() {
    let shown: BTreeSet<String> = layout_paths().into_iter().map(|(t, _)| t).collect();
    let missing: Vec<String> = CHANNELS
        .iter()
        .map(|c| c.resolve(DEFAULT_NAMESPACE))
        .filter(|t| t != "/clock" && !shown.contains(t))
        .collect();
    assert!(missing.is_empty(), "no panel shows {missing:?}");
}

#[test]
fn a_wrong_field_fails_the_walk() {
    assert!(numeric_path("geometry_msgs/msg/TwistStamped", &["twist", "linear", "x"]).is_ok());
    assert!(numeric_path("geometry_msgs/msg/TwistStamped", &["twist", "linear"]).is_err());
    assert!(numeric_path("sensor_msgs/msg/Range", &["distance"]).is_err());
}
