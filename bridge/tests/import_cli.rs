//! `sheartwin import` as a lab meets it: a DAQ CSV becomes a trace in the node's channel table
//! that `export --wide` turns back into the same numbers; setpoints sit at the block
//! boundaries; the committed traces are exactly what the importer makes; bad input is refused
//! (exit status 2) naming the row and column; another lab's column names and units import
//! through a mapping file alone.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use mcap::{MessageStream, Summary};
use msgs::cdr::from_cdr;
use msgs::types::{FluidPressure, Range, TwistStamped, WrenchStamped};

use common::{path_str, repo, sheartwin, stderr};

fn scratch(name: &str) -> PathBuf {
    common::scratch("import", name)
}

const EXCERPT_A: &str = "bridge/tests/data/traceA_excerpt.csv";
const EXCERPT_B: &str = "bridge/tests/data/traceB_excerpt.csv";
const TRACE_A: &str = "recordings/traceA_speed_steps.csv";

/// Imports `csv` (relative to the repo) to a scratch file named `name`, with `extra` args.
fn import(csv: &str, name: &str, extra: &[&str]) -> PathBuf {
    let out = scratch(name);
    let mut args = vec!["import", csv, "--out", path_str(&out)];
    args.extend_from_slice(extra);
    let o = sheartwin(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    out
}

/// A CSV file as its header and rows of text cells.
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let mut r = csv::Reader::from_path(path).unwrap();
    let header = r.headers().unwrap().iter().map(str::to_string).collect();
    let rows = r
        .records()
        .map(|rec| rec.unwrap().iter().map(str::to_string).collect())
        .collect();
    (header, rows)
}

/// Every message of an MCAP file: topic, log time, publish time, data.
fn messages(path: &Path) -> Vec<(String, u64, u64, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (
                m.channel.topic.clone(),
                m.log_time,
                m.publish_time,
                m.data.to_vec(),
            )
        })
        .collect()
}

fn on<'a>(
    all: &'a [(String, u64, u64, Vec<u8>)],
    topic: &'a str,
) -> impl Iterator<Item = &'a (String, u64, u64, Vec<u8>)> {
    all.iter().filter(move |m| m.0 == topic)
}

fn metadata(path: &Path, name: &str) -> BTreeMap<String, String> {
    let bytes = std::fs::read(path).unwrap();
    let summary = Summary::read(&bytes).unwrap().unwrap();
    let index = summary
        .metadata_indexes
        .iter()
        .find(|i| i.name == name)
        .unwrap_or_else(|| panic!("no `{name}` record"));
    mcap::read::metadata(&bytes, index).unwrap().metadata
}

/// `export --wide` of the import of `csv` holds the CSV's numbers: exact f64, the film
/// thickness to float32 (its wire type).
fn assert_round_trip(csv: &str, name: &str) {
    let mcap = import(csv, &format!("{name}.mcap"), &[]);
    let dir = scratch(&format!("{name}-export"));
    let o = sheartwin(&["export", path_str(&mcap), "--csv", path_str(&dir), "--wide"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (header_in, rows_in) = read_csv(&repo().join(csv));
    let (header_out, rows_out) = read_csv(&dir.join("wide.csv"));
    assert_eq!(header_in, header_out);
    assert_eq!(rows_in.len(), rows_out.len());
    for (i, (a, b)) in rows_in.iter().zip(&rows_out).enumerate() {
        for (column, (x, y)) in header_in.iter().zip(a.iter().zip(b)) {
            let (x, y): (f64, f64) = (x.parse().unwrap(), y.parse().unwrap());
            let expected = if column == "film_thickness_m" {
                f64::from(x as f32)
            } else {
                x
            };
            assert_eq!(y, expected, "row {} column {column}", i + 1);
        }
    }
}

#[test]
fn import_then_export_wide_gives_back_the_trace() {
    assert_round_trip(TRACE_A, "trace-a");
}

#[test]
fn import_then_export_wide_gives_back_the_excerpt() {
    assert_round_trip(EXCERPT_B, "excerpt-b");
}

#[test]
fn setpoints_sit_at_the_block_boundaries() {
    let decode_speed = |d: &[u8]| from_cdr::<TwistStamped>(d).unwrap();
    let decode_load = |d: &[u8]| from_cdr::<FluidPressure>(d).unwrap();
    // Excerpt A: rows 0.0605 ... 0.0995 s, speed 0.4 -> 0.8 between 0.0795 and 0.0805.
    let all = messages(&import(EXCERPT_A, "setpoints-a.mcap", &[]));
    let speed: Vec<(u64, i64, f64)> = on(&all, "/sheartwin/setpoint/speed")
        .map(|m| {
            assert_eq!(m.1, m.2, "publish_time = log_time");
            let s = decode_speed(&m.3);
            (m.1, s.header.stamp.as_ns(), s.twist.linear.x)
        })
        .collect();
    assert_eq!(
        speed,
        [(60_000_000, 60_000_000, 0.4), (80_000_000, 80_000_000, 0.8)]
    );
    let load: Vec<(u64, i64, f64)> = on(&all, "/sheartwin/setpoint/load")
        .map(|m| {
            let l = decode_load(&m.3);
            (m.1, l.header.stamp.as_ns(), l.fluid_pressure)
        })
        .collect();
    assert_eq!(load, [(60_000_000, 60_000_000, 5000.0)]);
    // The step is logged between the last row at 0.4 and the first at 0.8.
    let order: Vec<&str> = all
        .iter()
        .filter(|m| m.0 == "/clock" || m.0.ends_with("setpoint/speed"))
        .map(|m| m.0.as_str())
        .collect();
    assert_eq!(
        order[20..23],
        ["/clock", "/sheartwin/setpoint/speed", "/clock"]
    );

    // Excerpt B: load 2.5 -> 5.0 kPa at 0.08 s, speed constant.
    let all = messages(&import(EXCERPT_B, "setpoints-b.mcap", &[]));
    let load: Vec<(u64, f64)> = on(&all, "/sheartwin/setpoint/load")
        .map(|m| (m.1, decode_load(&m.3).fluid_pressure))
        .collect();
    assert_eq!(load, [(60_000_000, 2500.0), (80_000_000, 5000.0)]);
    assert_eq!(on(&all, "/sheartwin/setpoint/speed").count(), 1);

    // A whole trace starts at t = 0 (first row 0.0005 s, step 1 ms).
    let all = messages(&import(TRACE_A, "setpoints-trace-a.mcap", &[]));
    let starts: Vec<u64> = on(&all, "/sheartwin/setpoint/speed").map(|m| m.1).collect();
    assert_eq!(
        starts,
        [0, 80, 160, 240, 320, 400, 480].map(|ms| ms * 1_000_000)
    );
}

#[test]
fn measurements_are_the_node_channels_with_the_twins_signs() {
    let all = messages(&import(EXCERPT_A, "signs.mcap", &[]));
    let (_, rows) = read_csv(&repo().join(EXCERPT_A));
    let row: Vec<f64> = rows[0].iter().map(|c| c.parse().unwrap()).collect();
    let (t_ns, speed, film) = (60_500_000u64, row[1], row[3]);
    let (lid_n, lid_s, bot_n, bot_s, torque, load) =
        (row[4], row[5], row[6], row[7], row[8], row[9]);
    let area = 0.030 * 0.019;
    let first = |topic: &str| {
        let m = on(&all, topic).next().unwrap_or_else(|| panic!("{topic}"));
        assert_eq!((m.1, m.2), (t_ns, t_ns), "{topic}");
        m.3.clone()
    };
    let v: TwistStamped = from_cdr(&first("/sheartwin/trough/velocity")).unwrap();
    assert_eq!(v.header.stamp.as_ns(), t_ns as i64);
    assert_eq!(v.twist.linear.x, speed);
    assert_eq!(v.twist.angular.z, speed / 0.0762);
    let f: Range = from_cdr(&first("/sheartwin/film/thickness")).unwrap();
    assert_eq!(f.range, film as f32);
    let w: WrenchStamped = from_cdr(&first("/sheartwin/lid/load_cell")).unwrap();
    assert_eq!((w.wrench.force.z, w.wrench.torque.z), (load, torque));
    let w: WrenchStamped = from_cdr(&first("/sheartwin/section/lid_force")).unwrap();
    assert_eq!((w.wrench.force.x, w.wrench.force.z), (lid_s, lid_n));
    let w: WrenchStamped = from_cdr(&first("/sheartwin/section/bottom_force")).unwrap();
    assert_eq!((w.wrench.force.x, w.wrench.force.z), (-bot_s, -bot_n));
    for (topic, force) in [
        ("lid/normal_stress", lid_n),
        ("lid/shear_stress", lid_s),
        ("bottom/normal_stress", bot_n),
        ("bottom/shear_stress", bot_s),
    ] {
        let p: FluidPressure = from_cdr(&first(&format!("/sheartwin/{topic}"))).unwrap();
        assert_eq!(
            (p.fluid_pressure, p.variance),
            (force / area, 0.0),
            "{topic}"
        );
        assert!(p.fluid_pressure > 0.0, "{topic}: positive as the twin's");
    }
    assert_eq!(on(&all, "/clock").count(), 40);
    for absent in [
        "/sheartwin/bulk/solid_fraction",
        "/sheartwin/bulk/granular_temperature",
        "/diagnostics",
        "/rosout",
    ] {
        assert_eq!(on(&all, absent).count(), 0, "{absent}");
    }
}

#[test]
fn trace_metadata_has_the_documented_keys() {
    let mcap = import(
        EXCERPT_A,
        "metadata.mcap",
        &[
            "--meta",
            "code=LIGGGHTS-PUBLIC 3.8.0",
            "--meta",
            "settings=servo lid, soft contacts",
            "--meta",
            "scene=scenes/paper.toml",
            "--meta",
            "conditioning_s=0.04",
            "--provenance",
            "recordings/PROVENANCE.md",
        ],
    );
    let trace = metadata(&mcap, "trace");
    assert_eq!(trace["source"], "traceA_excerpt.csv");
    assert_eq!(trace["code"], "LIGGGHTS-PUBLIC 3.8.0");
    assert_eq!(trace["settings"], "servo lid, soft contacts");
    assert_eq!(trace["scene"], "scenes/paper.toml");
    assert_eq!(trace["conditioning_s"], "0.04");
    assert!(!trace.contains_key("date"), "never guessed");
    assert_eq!(trace["start_s"], "0.06");
    assert_eq!(trace["sample_period_s"], "0.001");
    assert_eq!(trace["rows"], "40");
    assert_eq!(trace["warnings"], "");
    assert_eq!(trace["namespace"], "/sheartwin");
    assert_eq!(
        trace["provenance"],
        std::fs::read_to_string(repo().join("recordings/PROVENANCE.md")).unwrap()
    );
    let mapping: toml::Table = trace["column_mapping"].parse().unwrap();
    assert_eq!(
        mapping["columns"]["film_thickness"]["column"].as_str(),
        Some("film_thickness_m")
    );
    assert_eq!(
        mapping["columns"]["frictional_torque"]["unit"].as_str(),
        Some("N*m")
    );
    assert_eq!(
        mapping["geometry"]["section_width_m"].as_float(),
        Some(0.019)
    );
    assert_eq!(metadata(&mcap, "rosbag2")["ROS_DISTRO"], "kilted");
}

#[test]
fn committed_traces_are_what_import_makes() {
    let out = scratch("committed");
    let o = Command::new("bash")
        .arg("recordings/import.sh")
        .arg(env!("CARGO_BIN_EXE_sheartwin"))
        .arg(&out)
        .current_dir(repo())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    for file in [
        "recordings/traceA_speed_steps.mcap",
        "recordings/traceB_load_steps.mcap",
        "recordings/traceC_speed_ramp.mcap",
        "bridge/tests/data/traceA_excerpt.mcap",
        "bridge/tests/data/traceB_excerpt.mcap",
    ] {
        let made = std::fs::read(out.join(file)).unwrap();
        let committed = std::fs::read(repo().join(file)).unwrap();
        assert!(
            made == committed,
            "{file} is not what `bash recordings/import.sh` makes from its CSV ({} vs {} bytes); if the change is meant, rerun it",
            made.len(),
            committed.len()
        );
    }
}

/// A CSV in scratch: the excerpt's text changed by `edit`.
fn edited_excerpt(name: &str, edit: impl Fn(&str) -> String) -> PathBuf {
    let text = std::fs::read_to_string(repo().join(EXCERPT_A)).unwrap();
    let path = scratch(name);
    std::fs::write(&path, edit(&text)).unwrap();
    path
}

/// Import of `csv` is refused as bad input (exit status 2), naming each of `needles`.
fn assert_refused(csv: &Path, extra: &[&str], needles: &[&str]) {
    let out = scratch("refused.mcap");
    let mut args = vec!["import", path_str(csv), "--out", path_str(&out)];
    args.extend_from_slice(extra);
    common::assert_refused(&sheartwin(&args), needles);
}

/// Replaces the `column`-th field of data row `row` (1-based) in CSV text.
fn set_cell(text: &str, row: usize, column: usize, value: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let mut cells: Vec<&str> = lines[row].split(',').collect();
    cells[column] = value;
    lines[row] = cells.join(",");
    lines.join("\n") + "\n"
}

#[test]
fn bad_csvs_are_refused_naming_row_and_column() {
    let missing = edited_excerpt("missing.csv", |t| {
        t.lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string() + "\n")
            .collect()
    });
    assert_refused(
        &missing,
        &[],
        &["missing required column", "supporting_load_n"],
    );

    let unknown = edited_excerpt("unknown.csv", |t| {
        t.lines()
            .enumerate()
            .map(|(i, l)| format!("{l},{}\n", if i == 0 { "lab_temp_c" } else { "21.5" }))
            .collect()
    });
    assert_refused(&unknown, &[], &["unknown column", "lab_temp_c", "ignore"]);
    let ignoring = scratch("ignore.toml");
    let default_map = std::fs::read_to_string(repo().join("recordings/columns.toml")).unwrap();
    std::fs::write(
        &ignoring,
        default_map.replace("ignore = []", "ignore = [\"lab_temp_c\"]"),
    )
    .unwrap();
    let o = sheartwin(&[
        "import",
        path_str(&unknown),
        "--out",
        path_str(&scratch("ignored.mcap")),
        "--map",
        path_str(&ignoring),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));

    let mismatch = scratch("mismatch.toml");
    std::fs::write(
        &mismatch,
        default_map.replace(
            "column = \"film_thickness_m\", unit = \"m\"",
            "column = \"film_thickness_m\", unit = \"mm\"",
        ),
    )
    .unwrap();
    let plain = repo().join(EXCERPT_A);
    assert_refused(
        &plain,
        &["--map", path_str(&mismatch)],
        &["film_thickness_m", "contradicts", "mm"],
    );
    let unknown_unit = scratch("unknown-unit.toml");
    std::fs::write(
        &unknown_unit,
        default_map.replace("unit = \"N*m\"", "unit = \"ft*lbf\""),
    )
    .unwrap();
    assert_refused(
        &plain,
        &["--map", path_str(&unknown_unit)],
        &["unknown unit", "ft*lbf", "frictional_torque_n_m"],
    );

    let backwards = edited_excerpt("backwards.csv", |t| set_cell(t, 5, 0, "0.0630"));
    assert_refused(
        &backwards,
        &[],
        &["row 5 (line 6)", "time_s", "not after", "strictly increase"],
    );
    // After row 4's 0.0635 s by 0.1 ns: the same nanosecond.
    let same_ns = edited_excerpt("same-ns.csv", |t| set_cell(t, 5, 0, "0.0635000001"));
    assert_refused(
        &same_ns,
        &[],
        &[
            "row 5 (line 6)",
            "time 0.0635000001 s is not after the previous row's 0.0635 s",
            "rounded to the nanosecond",
        ],
    );
    // Another locale's CSV dialect: semicolons (and decimal commas), or tabs.
    let semicolons = edited_excerpt("semicolons.csv", |t| t.replace(',', ";").replace('.', ","));
    assert_refused(
        &semicolons,
        &[],
        &[
            "header: one column",
            "separated by semicolons",
            "comma-separated",
        ],
    );
    let tabs = edited_excerpt("tabs.csv", |t| t.replace(',', "\t"));
    assert_refused(
        &tabs,
        &[],
        &[
            "header: one column",
            "time_s\\ttrough_speed_m_s",
            "separated by tabs",
        ],
    );
    let negative = edited_excerpt("negative.csv", |t| set_cell(t, 1, 0, "-0.0005"));
    assert_refused(&negative, &[], &["row 1 (line 2)", "time_s", "negative"]);
    let nan = edited_excerpt("nan.csv", |t| set_cell(t, 7, 3, "NaN"));
    assert_refused(
        &nan,
        &[],
        &["row 7 (line 8)", "film_thickness_m", "not a finite number"],
    );
    // A film thickness the wire's float32 turns into inf, and one below the floor.
    for (name, value, needle) in [
        ("huge.csv", "3.5e38", "float32"),
        ("huger.csv", "1e308", "float32"),
        ("below.csv", "-0.004", "negative film thickness"),
    ] {
        let bad = edited_excerpt(name, |t| set_cell(t, 7, 3, value));
        assert_refused(&bad, &[], &["row 7 (line 8)", "film_thickness_m", needle]);
    }
    let garbage = edited_excerpt("garbage.csv", |t| set_cell(t, 3, 5, "0.3x"));
    assert_refused(
        &garbage,
        &[],
        &["row 3 (line 4)", "lid_shear_force_n", "not a number"],
    );

    let empty = edited_excerpt("empty.csv", |_| String::new());
    assert_refused(&empty, &[], &["empty file"]);
    let header_only = edited_excerpt("header-only.csv", |t| {
        t.lines().next().unwrap().to_string() + "\n"
    });
    assert_refused(&header_only, &[], &["header only", "no data rows"]);

    let fast = edited_excerpt("fast.csv", |t| set_cell(t, 2, 1, "12.0"));
    assert_refused(
        &fast,
        &[],
        &["row 2 (line 3)", "trough_speed_m_s", "12", "[0, 10]"],
    );
    let light = edited_excerpt("light.csv", |t| set_cell(t, 4, 2, "0.5"));
    assert_refused(
        &light,
        &[],
        &["row 4 (line 5)", "load_setpoint_pa", "0.5", "[1, 100000]"],
    );
}

#[test]
fn a_gap_is_a_warning_stored_in_the_trace() {
    // Rows 11 and 12 (0.0705 s and 0.0715 s) removed: a 3 ms step after row 10.
    let gap = edited_excerpt("gap.csv", |t| {
        t.lines()
            .enumerate()
            .filter(|(i, _)| !(11..=12).contains(i))
            .map(|(_, l)| format!("{l}\n"))
            .collect()
    });
    let out = scratch("gap.mcap");
    let o = sheartwin(&["import", path_str(&gap), "--out", path_str(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let warnings = &metadata(&out, "trace")["warnings"];
    for needle in ["gap", "rows 10 and 11", "0.0695 s and 0.0725 s", "3.0 x"] {
        assert!(warnings.contains(needle), "`{needle}` missing: {warnings}");
    }
    assert!(stderr(&o).contains("warning"), "{}", stderr(&o));
}

/// `text` (a decimal, maybe with an exponent) times 10^shift, as a plain decimal.
fn shift_decimal(text: &str, shift: i32) -> String {
    let (mantissa, exponent) = match text.split_once(['e', 'E']) {
        Some((m, e)) => (m, e.parse::<i32>().unwrap()),
        None => (text, 0),
    };
    let (sign, mantissa) = match mantissa.strip_prefix('-') {
        Some(m) => ("-", m),
        None => ("", mantissa),
    };
    let (int, frac) = mantissa.split_once('.').unwrap_or((mantissa, ""));
    let digits = format!("{int}{frac}");
    let point = int.len() as i32 + exponent + shift;
    let padded = if point <= 0 {
        format!("{}{digits}", "0".repeat((1 - point) as usize))
    } else if point as usize > digits.len() {
        format!("{digits}{}", "0".repeat(point as usize - digits.len()))
    } else {
        digits
    };
    let point = point.max(1) as usize;
    let int = padded[..point].trim_start_matches('0');
    let int = if int.is_empty() { "0" } else { int };
    format!("{sign}{int}.{}", &padded[point..])
}

#[test]
fn shift_decimal_moves_the_point() {
    assert_eq!(shift_decimal("4.0638300e-03", 3), "4.0638300");
    assert_eq!(shift_decimal("2500.0", -3), "2.5000");
    assert_eq!(shift_decimal("0.0605", 3), "60.5");
    assert_eq!(shift_decimal("2.0000", 3), "2000.0");
    assert_eq!(shift_decimal("-1.5e-1", -3), "-0.00015");
}

#[test]
fn another_labs_columns_and_units_import_through_a_mapping_alone() {
    // The excerpt with other names, units, order and an extra column.
    let (_, rows) = read_csv(&repo().join(EXCERPT_A));
    // (CSV column, the excerpt's column, power of ten from SI to the lab's unit)
    let layout = [
        ("load_kpa", 2, -3),
        ("t_ms", 0, 3),
        ("belt_speed_mm_s", 1, 3),
        ("film_mm", 3, 3),
        ("lid_fn", 4, 3),
        ("lid_ft", 5, 3),
        ("floor_normal_n", 6, 0),
        ("floor_drag_kn", 7, -3),
        ("torque", 8, 0),
        ("support", 9, 0),
    ];
    let mut text = layout.map(|l| l.0).join(",") + ",lab_temp_c\n";
    for row in &rows {
        let cells: Vec<String> = layout
            .iter()
            .map(|&(_, i, shift)| shift_decimal(&row[i], shift))
            .collect();
        text += &format!("{},21.5\n", cells.join(","));
    }
    let csv = scratch("lab.csv");
    std::fs::write(&csv, text).unwrap();
    let map = scratch("lab.toml");
    std::fs::write(
        &map,
        r#"ignore = ["lab_temp_c"]

[columns]
time = { column = "t_ms" }
trough_speed = { column = "belt_speed_mm_s" }
load_setpoint = { column = "load_kpa", unit = "kPa" }
film_thickness = { column = "film_mm", unit = "mm" }
lid_normal_force = { column = "lid_fn", unit = "mN" }
lid_shear_force = { column = "lid_ft", unit = "mN" }
bottom_normal_force = { column = "floor_normal_n" }
bottom_shear_force = { column = "floor_drag_kn" }
frictional_torque = { column = "torque", unit = "N m" }
supporting_load = { column = "support", unit = "N" }
"#,
    )
    .unwrap();
    let lab = import(path_str(&csv), "lab.mcap", &["--map", path_str(&map)]);
    let si = import(EXCERPT_A, "si.mcap", &[]);
    assert_eq!(messages(&lab), messages(&si));
    let mapping = &metadata(&lab, "trace")["column_mapping"];
    assert!(mapping.contains("unit = \"mm/s\""), "{mapping}");
}

#[test]
fn tolerance_specs_name_only_known_channels_and_keys() {
    let channels = [
        "trough_speed_m_s",
        "film_thickness_m",
        "lid_normal_stress_pa",
        "lid_shear_stress_pa",
        "bottom_normal_stress_pa",
        "bottom_shear_stress_pa",
        "frictional_torque_n_m",
        "supporting_load_n",
    ];
    for name in [
        "traceA_speed_steps",
        "traceB_load_steps",
        "traceC_speed_ramp",
    ] {
        let path = repo().join(format!("recordings/{name}.tolerance.toml"));
        let spec: toml::Table = std::fs::read_to_string(&path).unwrap().parse().unwrap();
        let keys: Vec<&str> = spec.keys().map(String::as_str).collect();
        assert_eq!(keys, ["channels", "settle_s"], "{name}");
        assert!(spec["settle_s"].as_float().unwrap() >= 0.0);
        for (channel, band) in spec["channels"].as_table().unwrap() {
            assert!(channels.contains(&channel.as_str()), "{name}: {channel}");
            let band = band.as_table().unwrap();
            for key in ["band_rel", "band_abs", "spread_k"] {
                assert!(
                    band[key].as_float().unwrap() >= 0.0,
                    "{name}: {channel}.{key}"
                );
            }
            for key in band.keys() {
                assert!(
                    ["band_rel", "band_abs", "spread_k", "settle_s"].contains(&key.as_str()),
                    "{name}: {channel}.{key}"
                );
            }
        }
    }
}
