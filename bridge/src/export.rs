//! `sheartwin export`: a log as CSV, one file per channel with SI units in the column names,
//! or (`--wide`) one table on the DAQ time base with the columns of the shared traces.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use clap::Args;
use msgs::channels::{ChannelId, CHANNELS, DEFAULT_NAMESPACE};
use msgs::types::{
    Clock, DiagnosticArray, FluidPressure, Log, Range, RelativeHumidity, Temperature, TwistStamped,
    WrenchStamped,
};

use crate::mcap_log::read::{self, decode};
use crate::mcap_log::RUN_METADATA;
use crate::BridgeError;

#[derive(Args, Debug)]
pub struct ExportArgs {
    /// The log (a complete MCAP file; `sheartwin recover` first if it was cut short).
    pub file: PathBuf,
    /// Folder for the CSV files (created if missing).
    #[arg(long)]
    pub csv: PathBuf,
    /// One table (`wide.csv`) on the DAQ time base instead of one file per channel.
    #[arg(long)]
    pub wide: bool,
}

/// The columns of the shared traces (/work/shared/traces), in their order.
pub const WIDE_COLUMNS: [&str; 10] = [
    "time_s",
    "trough_speed_m_s",
    "load_setpoint_pa",
    "film_thickness_m",
    "lid_normal_force_n",
    "lid_shear_force_n",
    "bottom_normal_force_n",
    "bottom_shear_force_n",
    "frictional_torque_n_m",
    "supporting_load_n",
];

/// The documented range of load setpoints the node accepts (channel table).
const LOAD_SETPOINT_RANGE_PA: (f64, f64) = (1.0, 100_000.0);

/// What an export wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Exported {
    pub files: Vec<PathBuf>,
    /// Messages read on the twin's channels: 0 for the complete log of a run that stopped
    /// before its first sample (nothing but `--wide`'s header is written then).
    pub messages: u64,
}

/// Exports as the arguments say.
pub fn run(args: &ExportArgs) -> Result<Exported, BridgeError> {
    // The directory itself is created; the directory it goes in must exist.
    if !args.csv.is_dir() {
        crate::outputs::check(&[("--csv", &args.csv)], &[("FILE", &args.file)])?;
    }
    export(&args.file, &args.csv, args.wide)
}

/// A decoded message: header stamp (or clock) in seconds and the values of its columns.
struct Row {
    log_time_s: f64,
    stamp_s: f64,
    values: Vec<String>,
}

fn num(x: f64) -> String {
    // Shortest text that reads back to the same f64.
    format!("{x:?}")
}

/// CSV field: quoted when it holds a separator, quote or line break.
fn text(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn stem(id: ChannelId) -> &'static str {
    match id {
        ChannelId::BottomNormalStress => "bottom_normal_stress",
        ChannelId::BottomShearStress => "bottom_shear_stress",
        ChannelId::LidNormalStress => "lid_normal_stress",
        _ => "lid_shear_stress",
    }
}

/// Column names (after `log_time_s,stamp_s`) of a channel's CSV.
fn columns(id: ChannelId) -> Vec<String> {
    let v = |names: &[&str]| names.iter().map(|s| s.to_string()).collect();
    match id {
        ChannelId::TroughVelocity => v(&["trough_speed_m_s", "trough_angular_speed_rad_s"]),
        ChannelId::FilmThickness => v(&["film_thickness_m"]),
        ChannelId::LidLoadCell => v(&["supporting_load_n", "frictional_torque_n_m"]),
        ChannelId::BottomNormalStress
        | ChannelId::BottomShearStress
        | ChannelId::LidNormalStress
        | ChannelId::LidShearStress => {
            vec![
                format!("{}_pa", stem(id)),
                format!("{}_variance_pa2", stem(id)),
            ]
        }
        ChannelId::SectionLidForce => v(&["lid_shear_force_n", "lid_normal_force_n"]),
        ChannelId::SectionBottomForce => v(&["bottom_shear_force_n", "bottom_normal_force_n"]),
        ChannelId::SolidFraction => v(&["solid_fraction"]),
        ChannelId::GranularTemperature => v(&["granular_temperature_m2_s2"]),
        ChannelId::Clock => v(&[]),
        ChannelId::Diagnostics => v(&["level", "name", "message", "hardware_id", "values"]),
        ChannelId::Rosout => v(&["level", "name", "msg"]),
        ChannelId::SpeedSetpoint => v(&["speed_setpoint_m_s"]),
        ChannelId::LoadSetpoint => v(&["load_setpoint_pa"]),
    }
}

/// One message as rows (a diagnostics array gives one row per status).
fn rows(
    path: &Path,
    id: ChannelId,
    topic: &str,
    data: &[u8],
    log_time_s: f64,
) -> Result<Vec<Row>, BridgeError> {
    let row = |stamp_s: f64, values: Vec<f64>| Row {
        log_time_s,
        stamp_s,
        values: values.into_iter().map(num).collect(),
    };
    let d = |data| -> Result<FluidPressure, BridgeError> { decode(path, topic, data) };
    Ok(vec![match id {
        ChannelId::TroughVelocity | ChannelId::SpeedSetpoint => {
            let m: TwistStamped = decode(path, topic, data)?;
            let mut values = vec![m.twist.linear.x];
            if id == ChannelId::TroughVelocity {
                values.push(m.twist.angular.z);
            }
            row(m.header.stamp.as_s(), values)
        }
        ChannelId::FilmThickness => {
            let m: Range = decode(path, topic, data)?;
            row(m.header.stamp.as_s(), vec![f64::from(m.range)])
        }
        ChannelId::LidLoadCell => {
            let m: WrenchStamped = decode(path, topic, data)?;
            row(
                m.header.stamp.as_s(),
                vec![m.wrench.force.z, m.wrench.torque.z],
            )
        }
        ChannelId::BottomNormalStress
        | ChannelId::BottomShearStress
        | ChannelId::LidNormalStress
        | ChannelId::LidShearStress => {
            let m = d(data)?;
            row(m.header.stamp.as_s(), vec![m.fluid_pressure, m.variance])
        }
        ChannelId::LoadSetpoint => {
            let m = d(data)?;
            row(m.header.stamp.as_s(), vec![m.fluid_pressure])
        }
        ChannelId::SectionLidForce => {
            let m: WrenchStamped = decode(path, topic, data)?;
            row(
                m.header.stamp.as_s(),
                vec![m.wrench.force.x, m.wrench.force.z],
            )
        }
        // Back to the traces' magnitudes: the wire carries the force on the floor as a vector.
        ChannelId::SectionBottomForce => {
            let m: WrenchStamped = decode(path, topic, data)?;
            row(
                m.header.stamp.as_s(),
                vec![-m.wrench.force.x, -m.wrench.force.z],
            )
        }
        ChannelId::SolidFraction => {
            let m: RelativeHumidity = decode(path, topic, data)?;
            row(m.header.stamp.as_s(), vec![m.relative_humidity])
        }
        ChannelId::GranularTemperature => {
            let m: Temperature = decode(path, topic, data)?;
            row(m.header.stamp.as_s(), vec![m.temperature])
        }
        ChannelId::Clock => {
            let m: Clock = decode(path, topic, data)?;
            row(m.clock.as_s(), vec![])
        }
        ChannelId::Rosout => {
            let m: Log = decode(path, topic, data)?;
            Row {
                log_time_s,
                stamp_s: m.stamp.as_s(),
                values: vec![m.level.to_string(), text(&m.name), text(&m.msg)],
            }
        }
        ChannelId::Diagnostics => {
            let m: DiagnosticArray = decode(path, topic, data)?;
            let stamp_s = m.header.stamp.as_s();
            return Ok(m
                .status
                .iter()
                .map(|s| {
                    let values: Vec<String> = s
                        .values
                        .iter()
                        .map(|kv| format!("{}={}", kv.key, kv.value))
                        .collect();
                    Row {
                        log_time_s,
                        stamp_s,
                        values: vec![
                            s.level.to_string(),
                            text(&s.name),
                            text(&s.message),
                            text(&s.hardware_id),
                            text(&values.join("; ")),
                        ],
                    }
                })
                .collect());
        }
    }])
}

/// Writes the CSV files of `file` under `dir`. A file without any of the twin's channels is
/// no log of the twin: refused (exit 2) rather than exported to nothing.
pub fn export(file: &Path, dir: &Path, wide: bool) -> Result<Exported, BridgeError> {
    let bytes = read::load(file)?;
    let summary = read::summary(file, &bytes)?;
    let run = read::metadata(file, &bytes, &summary, RUN_METADATA)?.unwrap_or_default();
    let namespace = run
        .get("namespace")
        .map_or(DEFAULT_NAMESPACE, String::as_str);
    let by_topic: BTreeMap<String, ChannelId> = CHANNELS
        .iter()
        .map(|c| (c.resolve(namespace), c.id))
        .collect();
    if !summary
        .channels
        .values()
        .any(|c| by_topic.contains_key(&c.topic))
    {
        let mut topics: Vec<&str> = summary
            .channels
            .values()
            .map(|c| c.topic.as_str())
            .collect();
        topics.sort_unstable();
        return Err(read::bad(
            file,
            format!(
                "not a log of the twin: none of its channels is one of the twin's under namespace {namespace} ({})",
                if topics.is_empty() {
                    "it has no channels".to_string()
                } else {
                    format!("it has {}", topics.join(", "))
                }
            ),
        ));
    }
    let mut messages = 0;
    let mut tables: BTreeMap<String, (ChannelId, Vec<Row>)> = BTreeMap::new();
    for m in read::messages(file, &bytes)? {
        // Channels that are not the twin's (another tool's) are left out.
        let Some(&id) = by_topic.get(&m.channel.topic) else {
            continue;
        };
        messages += 1;
        let log_time_s = m.log_time as f64 / 1e9;
        let new = rows(file, id, &m.channel.topic, &m.data, log_time_s)?;
        tables
            .entry(m.channel.topic.clone())
            .or_insert_with(|| (id, Vec::new()))
            .1
            .extend(new);
    }
    std::fs::create_dir_all(dir).map_err(|e| BridgeError::io(dir, e))?;
    let mut written = Vec::new();
    if wide {
        let path = dir.join("wide.csv");
        let initial_load_pa = run
            .get("scene_toml")
            .and_then(|t| t.parse::<toml::Table>().ok())
            .and_then(|t| t.get("drive")?.get("load_pa")?.as_float());
        write(&path, &wide_table(&tables, initial_load_pa))?;
        written.push(path);
    } else {
        for (topic, (id, rows)) in &tables {
            let mut out = String::from("log_time_s,stamp_s");
            for c in columns(*id) {
                let _ = write!(out, ",{c}");
            }
            out.push('\n');
            for r in rows {
                let _ = write!(out, "{},{}", num(r.log_time_s), num(r.stamp_s));
                for v in &r.values {
                    let _ = write!(out, ",{v}");
                }
                out.push('\n');
            }
            let name = format!("{}.csv", topic.trim_start_matches('/').replace('/', "__"));
            let path = dir.join(name);
            write(&path, &out)?;
            written.push(path);
        }
    }
    Ok(Exported {
        files: written,
        messages,
    })
}

fn write(path: &Path, text: &str) -> Result<(), BridgeError> {
    std::fs::write(path, text).map_err(|e| BridgeError::io(path, e))
}

/// One row per DAQ stamp (the `/clock` stamps); each channel's value at that stamp, empty
/// where it has none. The load setpoint is the scene's (an imported trace has none, but a
/// `setpoint/load` at its start), then each in-range `setpoint/load` from its effective time
/// on (its stamp, or its arrival when stamped zero or earlier).
fn wide_table(
    tables: &BTreeMap<String, (ChannelId, Vec<Row>)>,
    initial_load_pa: Option<f64>,
) -> String {
    let find = |id: ChannelId| tables.values().find(|(i, _)| *i == id).map(|(_, r)| r);
    let at = |id: ChannelId, col: usize| -> BTreeMap<u64, String> {
        find(id)
            .into_iter()
            .flatten()
            .map(|r| {
                (
                    crate::mcap_log::sim_log_time_ns(r.stamp_s),
                    r.values[col].clone(),
                )
            })
            .collect()
    };
    let stamps: Vec<u64> = find(ChannelId::Clock)
        .into_iter()
        .flatten()
        .map(|r| crate::mcap_log::sim_log_time_ns(r.stamp_s))
        .collect();
    let columns = [
        at(ChannelId::TroughVelocity, 0),
        at(ChannelId::FilmThickness, 0),
        at(ChannelId::SectionLidForce, 1),
        at(ChannelId::SectionLidForce, 0),
        at(ChannelId::SectionBottomForce, 1),
        at(ChannelId::SectionBottomForce, 0),
        at(ChannelId::LidLoadCell, 1),
        at(ChannelId::LidLoadCell, 0),
    ];
    let mut setpoints: Vec<(u64, f64)> = find(ChannelId::LoadSetpoint)
        .into_iter()
        .flatten()
        .filter_map(|r| {
            let v: f64 = r.values[0].parse().ok()?;
            let (lo, hi) = LOAD_SETPOINT_RANGE_PA;
            let effective_s = r.stamp_s.max(r.log_time_s);
            (v.is_finite() && (lo..=hi).contains(&v))
                .then_some((crate::mcap_log::sim_log_time_ns(effective_s), v))
        })
        .collect();
    setpoints.sort_by_key(|s| s.0);
    let mut out = WIDE_COLUMNS.join(",");
    out.push('\n');
    let mut load = initial_load_pa;
    let mut next = 0;
    for t in stamps {
        while next < setpoints.len() && setpoints[next].0 <= t {
            load = Some(setpoints[next].1);
            next += 1;
        }
        let cell = |c: &BTreeMap<u64, String>| c.get(&t).cloned().unwrap_or_default();
        let _ = write!(
            out,
            "{},{},{}",
            num(t as f64 / 1e9),
            cell(&columns[0]),
            load.map(num).unwrap_or_default()
        );
        for c in &columns[1..] {
            let _ = write!(out, ",{}", cell(c));
        }
        out.push('\n');
    }
    out
}
