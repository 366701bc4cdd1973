//! `sheartwin export`: a log as CSV, one file per channel with SI units in the column names,
//! or (`--wide`) one table on the DAQ time base with the columns of the shared traces.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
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

/// Writes the CSV files of `file` under `dir`, streaming: per-channel rows are written as
/// their messages are read, a chunk at a time. A file without any of the twin's channels is
/// no log of the twin: refused (exit 2) rather than exported to nothing. On an error the
/// files begun are removed.
pub fn export(file: &Path, dir: &Path, wide: bool) -> Result<Exported, BridgeError> {
    let mut log = read::Log::open(file)?;
    let run = log.metadata(RUN_METADATA)?.unwrap_or_default();
    let namespace = run
        .get("namespace")
        .map_or(DEFAULT_NAMESPACE, String::as_str);
    let by_topic: BTreeMap<String, ChannelId> = CHANNELS
        .iter()
        .map(|c| (c.resolve(namespace), c.id))
        .collect();
    if !log
        .summary
        .channels
        .values()
        .any(|c| by_topic.contains_key(&c.topic))
    {
        let topics = log.topics();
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
    let created_dir = !dir.is_dir();
    std::fs::create_dir_all(dir).map_err(|e| BridgeError::io(dir, e))?;
    let mut sink = if wide {
        Sink::Wide(WideTable::default())
    } else {
        Sink::Channels(BTreeMap::new())
    };
    let streamed = stream(&log, dir, &by_topic, &mut sink);
    let (files, result) = match sink {
        Sink::Channels(open) => {
            let files: Vec<PathBuf> = open.values().map(|(path, _)| path.clone()).collect();
            let result = streamed.and_then(|n| {
                for (path, out) in open.into_values() {
                    finish(&path, out)?;
                }
                Ok(n)
            });
            (files, result)
        }
        // wide.csv is begun only once every message was read.
        Sink::Wide(table) => match streamed {
            Err(e) => (Vec::new(), Err(e)),
            Ok(n) => {
                let path = dir.join("wide.csv");
                let initial_load_pa = run
                    .get("scene_toml")
                    .and_then(|t| t.parse::<toml::Table>().ok())
                    .and_then(|t| t.get("drive")?.get("load_pa")?.as_float());
                let written = create(&path).and_then(|out| {
                    let out = table
                        .write(out, initial_load_pa)
                        .map_err(|e| BridgeError::io(&path, e))?;
                    finish(&path, out)
                });
                (vec![path], written.map(|()| n))
            }
        },
    };
    match result {
        Ok(messages) => Ok(Exported { files, messages }),
        Err(e) => {
            // Half a table is no export: take back what was begun.
            for path in &files {
                let _ = std::fs::remove_file(path);
            }
            if created_dir {
                let _ = std::fs::remove_dir(dir);
            }
            Err(e)
        }
    }
}

/// Where rows go: one open CSV file per topic (with its path), or the wide table's columns.
enum Sink {
    Channels(BTreeMap<String, (PathBuf, BufWriter<File>)>),
    Wide(WideTable),
}

/// Reads every message of `log` into `sink`; the count on the twin's channels.
fn stream(
    log: &read::Log,
    dir: &Path,
    by_topic: &BTreeMap<String, ChannelId>,
    sink: &mut Sink,
) -> Result<u64, BridgeError> {
    let file = &log.path;
    let mut messages = 0;
    for m in log.messages()? {
        let m = m?;
        // Channels that are not the twin's (another tool's) are left out.
        let Some(&id) = by_topic.get(&m.channel.topic) else {
            continue;
        };
        messages += 1;
        let log_time_s = m.log_time as f64 / 1e9;
        let new = rows(file, id, &m.channel.topic, &m.data, log_time_s)?;
        match sink {
            Sink::Wide(table) => table.add(id, &new),
            Sink::Channels(files) => {
                let topic = &m.channel.topic;
                if !files.contains_key(topic) {
                    let name = format!("{}.csv", topic.trim_start_matches('/').replace('/', "__"));
                    let path = dir.join(name);
                    let mut out = create(&path)?;
                    let mut header = String::from("log_time_s,stamp_s");
                    for c in columns(id) {
                        let _ = write!(header, ",{c}");
                    }
                    writeln!(out, "{header}").map_err(|e| BridgeError::io(&path, e))?;
                    files.insert(topic.clone(), (path, out));
                }
                let (path, out) = files.get_mut(topic).expect("inserted above");
                for r in &new {
                    write_row(out, r).map_err(|e| BridgeError::io(path.as_path(), e))?;
                }
            }
        }
    }
    Ok(messages)
}

fn write_row(out: &mut impl Write, r: &Row) -> std::io::Result<()> {
    write!(out, "{},{}", num(r.log_time_s), num(r.stamp_s))?;
    for v in &r.values {
        write!(out, ",{v}")?;
    }
    writeln!(out)
}

fn create(path: &Path) -> Result<BufWriter<File>, BridgeError> {
    Ok(BufWriter::new(
        File::create(path).map_err(|e| BridgeError::io(path, e))?,
    ))
}

fn finish(path: &Path, out: BufWriter<File>) -> Result<(), BridgeError> {
    out.into_inner()
        .map(drop)
        .map_err(|e| BridgeError::io(path, e.into_error()))
}

/// The wide table's columns (after time and the load setpoint), in [`WIDE_COLUMNS`] order:
/// the channel and the index of its value.
const WIDE_SOURCES: [(ChannelId, usize); 8] = [
    (ChannelId::TroughVelocity, 0),
    (ChannelId::FilmThickness, 0),
    (ChannelId::SectionLidForce, 1),
    (ChannelId::SectionLidForce, 0),
    (ChannelId::SectionBottomForce, 1),
    (ChannelId::SectionBottomForce, 0),
    (ChannelId::LidLoadCell, 1),
    (ChannelId::LidLoadCell, 0),
];

/// What `--wide` keeps while the log streams by: a join on the stamp can only be written
/// once every channel has been read, so it holds the numbers (not the messages) of each
/// DAQ stamp.
#[derive(Default)]
struct WideTable {
    /// The `/clock` stamps, in file order: the table's rows.
    stamps: Vec<u64>,
    /// Per stamp, the [`WIDE_SOURCES`] values (the last one logged) and which are present.
    cells: BTreeMap<u64, (u8, [f64; 8])>,
    /// In-range load setpoints at their effective times.
    setpoints: Vec<(u64, f64)>,
}

impl WideTable {
    fn add(&mut self, id: ChannelId, rows: &[Row]) {
        for r in rows {
            let t = crate::mcap_log::sim_log_time_ns(r.stamp_s);
            match id {
                ChannelId::Clock => self.stamps.push(t),
                ChannelId::LoadSetpoint => {
                    let (lo, hi) = LOAD_SETPOINT_RANGE_PA;
                    let effective_s = r.stamp_s.max(r.log_time_s);
                    if let Some(v) = r.values[0]
                        .parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite() && (lo..=hi).contains(v))
                    {
                        self.setpoints
                            .push((crate::mcap_log::sim_log_time_ns(effective_s), v));
                    }
                }
                _ => {
                    for (k, &(source, col)) in WIDE_SOURCES.iter().enumerate() {
                        if source != id {
                            continue;
                        }
                        // The values are `num` texts of f64s: they parse back exactly.
                        let Ok(v) = r.values[col].parse::<f64>() else {
                            continue;
                        };
                        let cell = self.cells.entry(t).or_insert((0, [0.0; 8]));
                        cell.0 |= 1 << k;
                        cell.1[k] = v;
                    }
                }
            }
        }
    }

    /// One row per DAQ stamp (the `/clock` stamps); each channel's value at that stamp, empty
    /// where it has none. The load setpoint is the scene's (an imported trace has none, but a
    /// `setpoint/load` at its start), then each in-range `setpoint/load` from its effective
    /// time on (its stamp, or its arrival when stamped zero or earlier).
    fn write<W: Write>(&self, mut out: W, initial_load_pa: Option<f64>) -> std::io::Result<W> {
        let mut setpoints = self.setpoints.clone();
        setpoints.sort_by_key(|s| s.0);
        writeln!(out, "{}", WIDE_COLUMNS.join(","))?;
        let mut load = initial_load_pa;
        let mut next = 0;
        for &t in &self.stamps {
            while next < setpoints.len() && setpoints[next].0 <= t {
                load = Some(setpoints[next].1);
                next += 1;
            }
            let cell = |k: usize| match self.cells.get(&t) {
                Some((present, values)) if present & (1 << k) != 0 => num(values[k]),
                _ => String::new(),
            };
            write!(
                out,
                "{},{},{}",
                num(t as f64 / 1e9),
                cell(0),
                load.map(num).unwrap_or_default()
            )?;
            for k in 1..WIDE_SOURCES.len() {
                write!(out, ",{}", cell(k))?;
            }
            writeln!(out)?;
        }
        Ok(out)
    }
}
