//! `sheartwin import`: a lab's DAQ export (CSV) as an MCAP **trace** in the node's channel
//! table, so `export`, `replay`, the Python readers and `hil` read it like a run log.
//!
//! The trace format (what `hil` relies on):
//!
//! - Written by [`McapLog`] as run logs are (profile `ros2`, schemas, QoS metadata, type
//!   hashes, zstd chunks, summary), namespace `/sheartwin`, reproducible: the same CSV and
//!   mapping give the same bytes.
//! - Time: `log_time` = trace time in ns since the Unix epoch (trace time 0 =
//!   1970-01-01T00:00:00Z), rounded to the ns; `publish_time` = `log_time`. Negative times are
//!   refused; times must strictly increase.
//! - Measurements, one message per row at `log_time` = row time, header stamps = row time,
//!   built by the node's own mapping (`wire::daq_messages`): `trough/velocity`
//!   (linear.x = speed, angular.z = speed / mean radius), `film/thickness` (a float32 on the
//!   wire: the round trip is exact to float32 there), `lid/load_cell` (force.z = supporting
//!   load, torque.z = frictional torque), `section/lid_force` (x = shear, z = normal),
//!   `section/bottom_force` (x = -shear, z = -normal), the four stresses = section force /
//!   section area with the twin's signs (normal compressive positive, lid shear along +x,
//!   bottom shear resisting the floor's motion) and variance 0, and `/clock`. A quantity the
//!   mapping leaves out has no channel; solid fraction, granular temperature and diagnostics
//!   are never in a trace.
//! - Inputs: `setpoint/speed` (linear.x) and `setpoint/load` (fluid_pressure), one of each at
//!   the trace start and one each time the input column changes. Rows are block means with
//!   `time` at the block centre, so a change between rows i-1 and i happened at the block
//!   boundary `(t[i-1] + t[i]) / 2`, and the trace starts at `t[0] - (t[1] - t[0]) / 2` (clamped at
//!   0), both in whole ns (rounded down). Header stamp = `log_time` = that time: the node
//!   applies a stamped setpoint exactly at its stamp.
//! - Metadata record `trace` (see [`trace_metadata`]) and rosbag2's `rosbag2` record.
//! - Bad input is an error naming file, row and column; a time step over 1.5 x the median is
//!   a gap: a warning (printed and stored under `warnings`), not an error, because the rows
//!   either side are still good data; only an input change across it is uncertain (it is
//!   placed at the midpoint, as any other).

mod mapping;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use clap::Args;
use msgs::channels::{ChannelId, DEFAULT_NAMESPACE};
use twin::scene::{LOAD_RANGE_PA, SPEED_RANGE_M_S};
use twin::{DaqSample, Setpoint, SetpointKind, WallReading};

use mapping::{Mapping, Quantity};

use crate::mcap_log::{sim_log_time_ns, McapLog};
use crate::wire::{daq_messages, setpoint_message, WireGeometry};
use crate::BridgeError;

/// Name of the metadata record of an imported trace.
pub const TRACE_METADATA: &str = "trace";

/// A time step longer than this many median steps is a gap (warned about).
const GAP_FACTOR: f64 = 1.5;

#[derive(Args, Debug)]
pub struct ImportArgs {
    /// The DAQ export: CSV, a header row naming the columns (units as SI suffixes, e.g.
    /// film_thickness_m), one row per sample.
    pub csv: PathBuf,
    /// The trace to write (MCAP).
    #[arg(long)]
    pub out: PathBuf,
    /// Column mapping (TOML); default: the shared traces' layout (recordings/columns.toml).
    #[arg(long, value_name = "MAP.toml")]
    pub map: Option<PathBuf>,
    /// Provenance stored in the `trace` record, e.g. --meta code="LIGGGHTS-PUBLIC 3.8.0".
    #[arg(long = "meta", value_name = "KEY=VALUE")]
    pub meta: Vec<String>,
    /// A text file (the provenance note) stored under `provenance`.
    #[arg(long, value_name = "FILE")]
    pub provenance: Option<PathBuf>,
}

/// What an import wrote.
#[derive(Debug, Clone)]
pub struct Imported {
    pub rows: usize,
    pub messages: u64,
    /// Gaps and the like: the trace is written, with these stored in it.
    pub warnings: Vec<String>,
}

pub fn run(args: &ImportArgs) -> Result<Imported, BridgeError> {
    let inputs = crate::outputs::given(&[
        ("CSV", Some(args.csv.as_path())),
        ("--map", args.map.as_deref()),
        ("--provenance", args.provenance.as_deref()),
    ]);
    crate::outputs::check(&[("--out", &args.out)], &inputs)?;
    let mapping = Mapping::load(args.map.as_deref())?;
    let meta = parse_meta(&args.meta)?;
    let provenance = match &args.provenance {
        Some(path) => Some(std::fs::read_to_string(path).map_err(|e| BridgeError::io(path, e))?),
        None => None,
    };
    let trace = read_trace(&args.csv, &mapping)?;
    let messages = write_trace(
        &trace,
        &args.out,
        &mapping,
        &trace_metadata(&args.csv, &trace, &mapping, &meta, provenance.as_deref()),
    )?;
    Ok(Imported {
        rows: trace.rows(),
        messages,
        warnings: trace.warnings.clone(),
    })
}

/// Keys of the `trace` record that the importer writes itself.
const RESERVED_KEYS: [&str; 10] = [
    "source",
    "column_mapping",
    "start_s",
    "sample_period_s",
    "rows",
    "warnings",
    "provenance",
    "namespace",
    "log_time",
    "publish_time",
];

/// `--meta key=value` pairs, each key once and none of the importer's own.
pub fn parse_meta(pairs: &[String]) -> Result<BTreeMap<String, String>, BridgeError> {
    let mut meta = BTreeMap::new();
    for pair in pairs {
        let Some((key, value)) = pair.split_once('=') else {
            return Err(BridgeError::Usage(format!(
                "--meta `{pair}`: expected KEY=VALUE"
            )));
        };
        let key = key.trim();
        if key.is_empty() {
            return Err(BridgeError::Usage(format!("--meta `{pair}`: empty key")));
        }
        if RESERVED_KEYS.contains(&key) {
            return Err(BridgeError::Usage(format!(
                "--meta {key}: the importer writes `{key}` itself"
            )));
        }
        if meta.insert(key.to_string(), value.to_string()).is_some() {
            return Err(BridgeError::Usage(format!("--meta {key} given twice")));
        }
    }
    Ok(meta)
}

/// A trace read from CSV: every value in SI, rows in time order.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    pub time_s: Vec<f64>,
    /// `time_s` as log times.
    pub time_ns: Vec<u64>,
    /// One value per row for each mapped quantity but time.
    values: BTreeMap<Quantity, Vec<f64>>,
    /// The median time step.
    pub sample_period_ns: u64,
    pub warnings: Vec<String>,
}

impl Trace {
    pub fn rows(&self) -> usize {
        self.time_ns.len()
    }

    fn value(&self, q: Quantity, row: usize) -> Option<f64> {
        self.values.get(&q).map(|v| v[row])
    }

    /// When the first block began: `t[0] - (t[1] - t[0]) / 2`, at 0 at the earliest.
    pub fn start_ns(&self) -> u64 {
        let (t0, t1) = (self.time_ns[0], self.time_ns[1]);
        t0.saturating_sub((t1 - t0) / 2)
    }

    /// The boundary between the blocks of rows `row - 1` and `row`.
    pub fn boundary_ns(&self, row: usize) -> u64 {
        let (a, b) = (self.time_ns[row - 1], self.time_ns[row]);
        a + (b - a) / 2
    }
}

/// The separator of a header that reads as one column holding `;` or a tab, by name.
fn other_separator(header: &[String]) -> Option<&'static str> {
    match header {
        [only] if only.contains(';') => Some("semicolons"),
        [only] if only.contains('\t') => Some("tabs"),
        _ => None,
    }
}

fn ns_as_s(ns: u64) -> f64 {
    ns as f64 / 1e9
}

/// Reads and checks `path` under `mapping`: every failure names the file, and the row and
/// column where there is one.
pub fn read_trace(path: &Path, mapping: &Mapping) -> Result<Trace, BridgeError> {
    let bad = |reason: String| BridgeError::File {
        path: path.to_path_buf(),
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|e| BridgeError::io(path, e))?;
    if text.trim().is_empty() {
        return Err(bad("empty file: no header row and no data".to_string()));
    }
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let header: Vec<String> = reader
        .headers()
        .map_err(|e| bad(format!("unreadable header: {e}")))?
        .iter()
        .map(str::to_string)
        .collect();
    for (i, name) in header.iter().enumerate() {
        if name.is_empty() {
            return Err(bad(format!("header: column {} has no name", i + 1)));
        }
        if header[..i].contains(name) {
            return Err(bad(format!("header: column `{name}` appears twice")));
        }
    }
    let unknown: Vec<String> = header
        .iter()
        .filter(|h| mapping.columns.iter().all(|c| &c.column != *h) && !mapping.ignore.contains(h))
        .map(|h| format!("`{h}`"))
        .collect();
    if !unknown.is_empty() {
        // A lab's export in another CSV dialect reads as one column of joined names.
        if let Some(separator) = other_separator(&header) {
            return Err(bad(format!(
                "header: one column {:?}, its names separated by {separator}: sheartwin imports comma-separated CSV with `.` as the decimal point (export or convert it so)",
                header[0]
            )));
        }
        return Err(bad(format!(
            "unknown column {}: map it in a --map file or list it under `ignore`",
            unknown.join(", ")
        )));
    }
    let mut indexes = Vec::new();
    for c in &mapping.columns {
        let Some(index) = header.iter().position(|h| *h == c.column) else {
            return Err(bad(format!(
                "missing required column `{}` (columns.{} of the mapping)",
                c.column,
                c.quantity.key()
            )));
        };
        indexes.push((c, index));
    }

    let mut time_s = Vec::new();
    let mut time_ns: Vec<u64> = Vec::new();
    let mut values: BTreeMap<Quantity, Vec<f64>> = BTreeMap::new();
    for (i, record) in reader.records().enumerate() {
        let row = i + 1;
        let record = record.map_err(|e| bad(format!("row {row}: {e}")))?;
        let line = record
            .position()
            .map_or(row as u64 + 1, csv::Position::line);
        let at = |column: &str, reason: String| {
            bad(format!(
                "row {row} (line {line}), column `{column}`: {reason}"
            ))
        };
        for (c, index) in &indexes {
            let cell = record.get(*index).unwrap_or_default();
            let value = mapping::parse_si(cell, c.unit).map_err(|r| at(&c.column, r))?;
            match c.quantity {
                Quantity::Time => {
                    if value < 0.0 {
                        return Err(at(
                            &c.column,
                            format!("negative time {value} s (trace time 0 is the Unix epoch)"),
                        ));
                    }
                    // ROS 2 stamps hold seconds in an int32.
                    if value >= f64::from(i32::MAX) {
                        return Err(at(
                            &c.column,
                            format!("time {value} s is past what a ROS 2 stamp holds (2^31 s)"),
                        ));
                    }
                    let ns = sim_log_time_ns(value);
                    if let Some(&previous) = time_ns.last().filter(|&&p| ns <= p) {
                        return Err(at(
                            &c.column,
                            format!(
                                "time {value} s is not after the previous row's {} s once rounded to the nanosecond (log times are whole nanoseconds; times must strictly increase)",
                                ns_as_s(previous)
                            ),
                        ));
                    }
                    time_s.push(value);
                    time_ns.push(ns);
                    continue;
                }
                Quantity::TroughSpeed => check_input(value, SPEED_RANGE_M_S, "m/s", "speed")
                    .map_err(|r| at(&c.column, r))?,
                Quantity::LoadSetpoint => {
                    check_input(value, LOAD_RANGE_PA, "Pa", "load").map_err(|r| at(&c.column, r))?
                }
                // A lid height: never below the floor, and a float32 on the wire
                // (sensor_msgs/Range), which turns anything beyond 3.4e38 into inf.
                Quantity::FilmThickness if value < 0.0 => {
                    return Err(at(
                        &c.column,
                        format!("negative film thickness {value} m (a lid height above the floor)"),
                    ))
                }
                Quantity::FilmThickness if value > f64::from(f32::MAX) => {
                    return Err(at(
                        &c.column,
                        format!(
                            "film thickness {value} m is beyond what the channel carries (a float32, at most 3.4e38)"
                        ),
                    ))
                }
                _ => {}
            }
            values.entry(c.quantity).or_default().push(value);
        }
    }
    match time_ns.len() {
        0 => return Err(bad("header only: no data rows".to_string())),
        1 => {
            return Err(bad(
                "only one data row: a trace needs two to have a sample period".to_string(),
            ))
        }
        _ => {}
    }
    let steps: Vec<u64> = time_ns.windows(2).map(|w| w[1] - w[0]).collect();
    let mut sorted = steps.clone();
    sorted.sort_unstable();
    let sample_period_ns = sorted[sorted.len() / 2];
    let warnings = steps
        .iter()
        .enumerate()
        .filter(|(_, &step)| step as f64 > GAP_FACTOR * sample_period_ns as f64)
        .map(|(i, &step)| {
            format!(
                "gap: rows {} and {} (t = {} s and {} s) are {} s apart, {:.1} x the median step {} s; an input change across it is placed at the midpoint",
                i + 1,
                i + 2,
                time_s[i],
                time_s[i + 1],
                ns_as_s(step),
                step as f64 / sample_period_ns as f64,
                ns_as_s(sample_period_ns)
            )
        })
        .collect();
    Ok(Trace {
        time_s,
        time_ns,
        values,
        sample_period_ns,
        warnings,
    })
}

/// An input inside the range the node accepts for its setpoint.
fn check_input(value: f64, (lo, hi): (f64, f64), unit: &str, name: &str) -> Result<(), String> {
    if (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(format!(
            "{name} {value} {unit} is outside the node's setpoint range [{lo}, {hi}] {unit}"
        ))
    }
}

/// The `trace` record: `source` (the CSV's file name), `column_mapping` (the resolved mapping
/// as TOML), `start_s`, `sample_period_s` (the median step), `rows`, `warnings` (one a line,
/// empty if none), `namespace`, what `log_time` and `publish_time` mean, `provenance` when
/// given, and every `--meta` pair (e.g. `code`, `settings`, `date`, `scene`,
/// `conditioning_s`: never guessed, absent unless given).
pub fn trace_metadata(
    csv: &Path,
    trace: &Trace,
    mapping: &Mapping,
    meta: &BTreeMap<String, String>,
    provenance: Option<&str>,
) -> BTreeMap<String, String> {
    let source = csv
        .file_name()
        .map_or_else(|| csv.display().to_string(), |n| n.to_string_lossy().into());
    let mut record = meta.clone();
    for (key, value) in [
        ("source", source),
        ("column_mapping", mapping.resolved_toml.clone()),
        ("start_s", format!("{:?}", ns_as_s(trace.start_ns()))),
        (
            "sample_period_s",
            format!("{:?}", ns_as_s(trace.sample_period_ns)),
        ),
        ("rows", trace.rows().to_string()),
        ("warnings", trace.warnings.join("\n")),
        ("namespace", DEFAULT_NAMESPACE.to_string()),
        (
            "log_time",
            "trace time in ns since the Unix epoch (trace time 0 = 1970-01-01T00:00:00Z)".into(),
        ),
        (
            "publish_time",
            "equal to log_time (an import is reproducible)".into(),
        ),
    ] {
        record.insert(key.to_string(), value);
    }
    if let Some(text) = provenance {
        record.insert("provenance".to_string(), text.to_string());
    }
    record
}

/// Writes `trace` to `out` with the `trace` record `metadata`; returns the message count.
pub fn write_trace(
    trace: &Trace,
    out: &Path,
    mapping: &Mapping,
    metadata: &BTreeMap<String, String>,
) -> Result<u64, BridgeError> {
    let g = mapping.geometry;
    let wire = WireGeometry {
        mean_radius_m: g.mean_radius_m,
        max_film_m: g.film_gauge_max_m,
    };
    let area_m2 = g.section_area_m2();
    let has = |q: Quantity| mapping.get(q).is_some();
    // The channels a row fills: what the mapping has data for.
    let carries = |id: ChannelId| match id {
        ChannelId::TroughVelocity | ChannelId::Clock => true,
        ChannelId::FilmThickness => has(Quantity::FilmThickness),
        ChannelId::LidLoadCell => has(Quantity::SupportingLoad),
        ChannelId::BottomNormalStress
        | ChannelId::BottomShearStress
        | ChannelId::SectionBottomForce => has(Quantity::BottomNormalForce),
        ChannelId::LidNormalStress | ChannelId::LidShearStress | ChannelId::SectionLidForce => {
            has(Quantity::LidNormalForce)
        }
        // Never in a trace: model state, health, and the inputs (written above).
        ChannelId::SolidFraction
        | ChannelId::GranularTemperature
        | ChannelId::Diagnostics
        | ChannelId::Rosout
        | ChannelId::SpeedSetpoint
        | ChannelId::LoadSetpoint => false,
    };
    let mut log = McapLog::create_with(
        out,
        DEFAULT_NAMESPACE,
        vec![(TRACE_METADATA, metadata.clone())],
        true,
    )?;
    for row in 0..trace.rows() {
        let v = |q: Quantity| trace.value(q, row).unwrap_or(0.0);
        let (speed, load) = (v(Quantity::TroughSpeed), v(Quantity::LoadSetpoint));
        let changed = |q: Quantity| row == 0 || trace.value(q, row) != trace.value(q, row - 1);
        let at_ns = if row == 0 {
            trace.start_ns()
        } else {
            trace.boundary_ns(row)
        };
        for (kind, q, value) in [
            (SetpointKind::Speed, Quantity::TroughSpeed, speed),
            (SetpointKind::Load, Quantity::LoadSetpoint, load),
        ] {
            if changed(q) {
                let (id, m) = setpoint_message(&Setpoint {
                    kind,
                    value,
                    stamp_ns: at_ns as i64,
                });
                log.write(id, at_ns, at_ns, &m)?;
            }
        }

        // The row as a twin sample, so the node's own mapping gives its messages.
        let wall = |normal_n: f64, shear_n: f64| WallReading {
            normal_pa: normal_n / area_m2,
            shear_pa: shear_n / area_m2,
            normal_sd_pa: 0.0,
            shear_sd_pa: 0.0,
        };
        let sample = DaqSample {
            time_s: trace.time_s[row],
            trough_speed_m_s: speed,
            load_setpoint_pa: load,
            film_thickness_m: v(Quantity::FilmThickness),
            bottom: wall(
                v(Quantity::BottomNormalForce),
                v(Quantity::BottomShearForce),
            ),
            top: wall(v(Quantity::LidNormalForce), v(Quantity::LidShearForce)),
            lid_normal_force_n: v(Quantity::LidNormalForce),
            lid_shear_force_n: v(Quantity::LidShearForce),
            bottom_normal_force_n: v(Quantity::BottomNormalForce),
            bottom_shear_force_n: v(Quantity::BottomShearForce),
            supporting_load_n: v(Quantity::SupportingLoad),
            frictional_torque_n_m: v(Quantity::FrictionalTorque),
            ..DaqSample::default()
        };
        let t = trace.time_ns[row];
        for (id, m) in daq_messages(&sample, &wire).messages {
            if carries(id) {
                log.write(id, t, t, &m)?;
            }
        }
    }
    log.finish()
}
