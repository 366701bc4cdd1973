//! The paper's comparison (its Figs. 9 and 10) from a study's points: wall normal and shear
//! stress against the shear rate U/H on log-log axes, with fitted slopes. Under load control
//! the normal stress is the setpoint, so the collisional (Bagnold) scaling shows in the film
//! thickness H; on a fixed gap it shows in the stresses directly. Beside the particle runs:
//! the continuum tier solved at every point, and a soft-sphere DEM's points where the study
//! names a file of them (`benches/liggghts/comparison.json`).
//!
//! A slope is a weighted least-squares fit of ln(stress) on ln(U/H), each point weighted by
//! its relative standard error (the stress's, and the slope times the shear rate's, from
//! the film's); its standard error is the fit's, scaled up by the reduced chi-square when
//! the points scatter more than their errors say.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::prelude::*;
use serde::{Deserialize, Serialize};
use twin::continuum::engine::ContinuumTier;
use twin::engine::Tier;
use twin::scene::Effect;
use twin::Scene;

use super::file::StudyFile;
use super::plan::Plan;
use super::report::read;
use super::task::{Layout, RunResult, TimingResult};
use crate::BridgeError;

/// The stresses compared: lid first (what the figure draws), then floor.
pub const STRESSES: [&str; 4] = [
    "normal_stress_pa.top",
    "shear_stress_pa.top",
    "normal_stress_pa.bottom",
    "shear_stress_pa.bottom",
];

/// A mean and its standard error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Value {
    pub mean: f64,
    pub sem: f64,
}

/// How the lid is held.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Control {
    /// A floating lid under the load setpoint.
    Load,
    /// A fixed gap.
    Gap,
}

/// One point of one source.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub point: String,
    /// `particle` (the study's reference), `particle step=1e-5` (a knob setting),
    /// `continuum`, or the DEM's code.
    pub source: String,
    pub control: Control,
    pub speed_m_s: f64,
    /// The load setpoint (load control only).
    pub load_pa: Option<f64>,
    pub film_thickness_m: Value,
    /// U / H with the measured H.
    pub shear_rate_1_s: Value,
    /// By [`STRESSES`] path; magnitudes.
    pub stresses: BTreeMap<String, Value>,
    /// One thread, where the study timed it.
    pub real_time_factor: Option<f64>,
}

/// A fitted log-log slope.
#[derive(Debug, Clone, Serialize)]
pub struct Fit {
    pub source: String,
    /// `load control, P = 5 kPa`, or `fixed gap`.
    pub series: String,
    pub channel: String,
    /// What it is fitted against: `U/H` (the stresses) or `U` (the film thickness).
    pub against: &'static str,
    pub slope: f64,
    pub slope_sem: f64,
    pub points: usize,
    /// Chi-square per degree of freedom (NaN with two points or without errors).
    pub reduced_chi_square: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    pub study: String,
    pub rows: Vec<Row>,
    pub fits: Vec<Fit>,
    /// The DEM file's description (every field but its points), when the study names one.
    pub dem: Option<serde_json::Value>,
    /// CPU time of the particle runs drawn (their beds included), s.
    pub particle_cpu_s: f64,
    pub notes: Vec<String>,
}

/// A DEM point as `benches/liggghts/comparison.py` writes it: values as `[mean, sem]`.
#[derive(Debug, Deserialize)]
struct DemPoint {
    control: Control,
    speed_m_s: f64,
    #[serde(default)]
    load_pa: Option<f64>,
    film_thickness_m: (f64, f64),
    normal_stress_pa: BTreeMap<String, (f64, f64)>,
    shear_stress_pa: BTreeMap<String, (f64, f64)>,
}

/// Reads the study's results (and the DEM file, relative to `base`) and fits the slopes.
pub fn collect(
    study: &StudyFile,
    plan: &Plan,
    layout: &Layout,
    base: &Path,
) -> Result<Comparison, BridgeError> {
    let Some(settings) = &study.comparison else {
        return Err(BridgeError::Usage(format!(
            "study {}: has no [comparison] table",
            study.name
        )));
    };
    let mut rows = Vec::new();
    let mut notes = Vec::new();
    let mut particle_cpu_s = 0.0;
    let mut reference_wall = BTreeMap::new();
    for case in plan
        .cases
        .iter()
        .filter(|c| c.seed == study.reference.seeds[0])
    {
        let run = plan.run(&case.run);
        let result: RunResult = read(&layout.run_result(&run.key))?;
        let scene = Scene::from_toml(&run.scene_toml)?;
        let source = if case.is_reference() {
            "particle".to_string()
        } else {
            format!("particle {}", case.label())
        };
        let real_time_factor = plan
            .timings
            .iter()
            .filter(|t| t.run == run.key && t.threads == 1)
            .find_map(|t| read::<TimingResult>(&layout.timing_result(&t.key)).ok())
            .map(|t| t.real_time_factor);
        let wall_s = result.summary["wall_time_s"].as_f64().unwrap_or(0.0);
        particle_cpu_s += wall_s;
        if case.is_reference() {
            reference_wall.insert(case.point.clone(), wall_s / (run.warmup_s + run.window_s));
        }
        rows.push(row(
            &case.point,
            source,
            &scene,
            &result.summary,
            real_time_factor,
        )?);
        if settings.continuum && case.is_reference() {
            match continuum_row(&case.point, &scene) {
                Ok(r) => rows.push(r),
                Err(e) => notes.push(format!("continuum at {}: not solved: {e}", case.point)),
            }
        }
    }
    // Beds are prepared at the reference settings: charge them at their point's
    // reference run's wall time per simulated second.
    for bed in plan.beds.iter().filter(|b| layout.bed(&b.key).exists()) {
        if let Some(wall_per_sim_s) = reference_wall.get(&bed.point) {
            particle_cpu_s += bed.prepare_s * wall_per_sim_s;
        }
    }
    let dem = match &settings.dem {
        Some(path) => Some(dem_rows(&base.join(path), &mut rows, &mut notes)?),
        None => None,
    };
    let fits = fits(&rows);
    Ok(Comparison {
        study: study.name.clone(),
        rows,
        fits,
        dem,
        particle_cpu_s,
        notes,
    })
}

fn control_of(scene: &Scene) -> Control {
    match scene.effects.floating_lid {
        Effect::On(_) => Control::Load,
        Effect::Off => Control::Gap,
    }
}

/// A run's (or a tier's) summary as a row.
fn row(
    point: &str,
    source: String,
    scene: &Scene,
    summary: &serde_json::Value,
    real_time_factor: Option<f64>,
) -> Result<Row, BridgeError> {
    let value = |path: &str| -> Result<Value, BridgeError> {
        let mut v = summary;
        for key in path.split('.') {
            v = &v[key];
        }
        match (v["mean"].as_f64(), v["sem"].as_f64()) {
            (Some(mean), sem) => Ok(Value {
                mean: mean.abs(),
                // Unknown (too few blocks to estimate it): NaN, written as null.
                sem: sem.unwrap_or(f64::NAN),
            }),
            _ => Err(BridgeError::Usage(format!(
                "point {point} ({source}): its summary has no {path}"
            ))),
        }
    };
    let control = control_of(scene);
    let film = value("film_thickness_m")?;
    // What the run was driven at (a bed started from a checkpoint must not keep its speed).
    let speed_m_s = summary["trough_speed_m_s"]
        .as_f64()
        .unwrap_or(scene.drive.speed_m_s);
    let load_pa = summary["load_setpoint_pa"]
        .as_f64()
        .unwrap_or(scene.drive.load_pa);
    let stresses = STRESSES
        .iter()
        .map(|p| Ok((p.to_string(), value(p)?)))
        .collect::<Result<BTreeMap<_, _>, BridgeError>>()?;
    Ok(Row {
        point: point.to_string(),
        source,
        control,
        speed_m_s,
        load_pa: (control == Control::Load).then_some(load_pa),
        film_thickness_m: film,
        shear_rate_1_s: shear_rate(speed_m_s, film),
        stresses,
        real_time_factor,
    })
}

fn shear_rate(speed_m_s: f64, film: Value) -> Value {
    let rate = speed_m_s / film.mean;
    Value {
        mean: rate,
        sem: rate * film.sem / film.mean,
    }
}

/// The continuum tier at the point's scene: it starts at its solved steady state, so two
/// DAQ samples of it, measured from the start, are that state.
fn continuum_row(point: &str, scene: &Scene) -> Result<Row, BridgeError> {
    let mut scene = scene.clone();
    scene.measure.warmup_s = 0.0;
    let tier = Tier::Continuum(Box::new(ContinuumTier::for_scene(&scene)));
    let mut engine = twin::engine::build(&scene, &tier, None)?;
    engine.advance_to(2.0 * scene.measure.sample_s);
    let scene = &scene;
    let summary = serde_json::to_value(engine.summary()).expect("summaries serialise");
    row(point, "continuum".into(), scene, &summary, None)
}

/// The DEM file's points that match a study point (same control, speed and load), as rows;
/// returns the file's description.
fn dem_rows(
    path: &Path,
    rows: &mut Vec<Row>,
    notes: &mut Vec<String>,
) -> Result<serde_json::Value, BridgeError> {
    let bad = |reason: String| BridgeError::File {
        path: path.to_path_buf(),
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|e| BridgeError::io(path, e))?;
    let mut file: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let points: Vec<DemPoint> =
        serde_json::from_value(file["points"].take()).map_err(|e| bad(format!("points: {e}")))?;
    // Its `source` names it in the table and legend (else the first words of its `code`).
    let source = match (file["source"].as_str(), file["code"].as_str()) {
        (Some(name), _) => name.to_string(),
        (None, Some(code)) => code.split(" (").next().unwrap_or(code).to_string(),
        (None, None) => "DEM".to_string(),
    };
    let particle: Vec<Row> = rows
        .iter()
        .filter(|r| r.source == "particle")
        .cloned()
        .collect();
    for p in &particle {
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs());
        let found = points.iter().find(|d| {
            d.control == p.control
                && close(d.speed_m_s, p.speed_m_s)
                && match (d.load_pa, p.load_pa) {
                    (Some(a), Some(b)) => close(a, b),
                    (None, None) => true,
                    _ => p.control == Control::Gap,
                }
        });
        let Some(d) = found else {
            notes.push(format!("{source}: no point at {}", p.point));
            continue;
        };
        let film = Value {
            mean: d.film_thickness_m.0,
            sem: d.film_thickness_m.1,
        };
        let mut stresses = BTreeMap::new();
        for path in STRESSES {
            let (kind, wall) = path.split_once('.').expect("a stress path has a wall");
            let table = if kind == "normal_stress_pa" {
                &d.normal_stress_pa
            } else {
                &d.shear_stress_pa
            };
            let &(mean, sem) = table
                .get(wall)
                .ok_or_else(|| bad(format!("a point has no {path}")))?;
            stresses.insert(
                path.to_string(),
                Value {
                    mean: mean.abs(),
                    sem,
                },
            );
        }
        rows.push(Row {
            point: p.point.clone(),
            source: source.clone(),
            control: p.control,
            speed_m_s: p.speed_m_s,
            load_pa: p.load_pa,
            film_thickness_m: film,
            shear_rate_1_s: shear_rate(p.speed_m_s, film),
            stresses,
            real_time_factor: None,
        });
    }
    Ok(file)
}

/// Per source and load: the film thickness against the speed (the dilation; under load
/// control the normal stress is the setpoint, so the collisional scaling can only show
/// there) and the shear stresses against U/H; on the fixed gap every stress against U/H.
fn fits(rows: &[Row]) -> Vec<Fit> {
    let mut out = Vec::new();
    for source in sources(rows) {
        let mine: Vec<&Row> = rows.iter().filter(|r| r.source == source).collect();
        let mut series: Vec<(String, Vec<&Row>, &[&str])> = loads(rows)
            .into_iter()
            .map(|load| {
                (
                    format!("load control, P = {}", kilopascals(load)),
                    mine.iter()
                        .filter(|r| r.load_pa == Some(load))
                        .copied()
                        .collect(),
                    &[
                        "film_thickness_m",
                        "shear_stress_pa.top",
                        "shear_stress_pa.bottom",
                    ][..],
                )
            })
            .collect();
        series.push((
            "fixed gap".into(),
            mine.iter()
                .filter(|r| r.control == Control::Gap)
                .copied()
                .collect(),
            &STRESSES,
        ));
        for (name, members, channels) in series {
            for channel in channels {
                let points: Vec<(Value, Value)> =
                    members.iter().map(|r| r.fitted(channel)).collect();
                if let Some((slope, slope_sem, reduced_chi_square)) = log_slope(&points) {
                    out.push(Fit {
                        source: source.to_string(),
                        series: name.clone(),
                        channel: channel.to_string(),
                        against: if *channel == "film_thickness_m" {
                            "U"
                        } else {
                            "U/H"
                        },
                        slope,
                        slope_sem,
                        points: points.len(),
                        reduced_chi_square,
                    });
                }
            }
        }
    }
    out
}

impl Row {
    /// The (x, y) a fit of `channel` takes: the film against the speed, a stress against U/H.
    fn fitted(&self, channel: &str) -> (Value, Value) {
        if channel == "film_thickness_m" {
            let speed = Value {
                mean: self.speed_m_s,
                sem: 0.0,
            };
            (speed, self.film_thickness_m)
        } else {
            (self.shear_rate_1_s, self.stresses[channel])
        }
    }
}

/// The rows' sources, in their first row's order.
fn sources(rows: &[Row]) -> Vec<&str> {
    let mut sources: Vec<&str> = Vec::new();
    for r in rows {
        if !sources.contains(&r.source.as_str()) {
            sources.push(&r.source);
        }
    }
    sources
}

/// The load setpoints of the load-controlled rows, ascending.
fn loads(rows: &[Row]) -> Vec<f64> {
    let mut loads: Vec<f64> = rows.iter().filter_map(|r| r.load_pa).collect();
    loads.sort_by(f64::total_cmp);
    loads.dedup();
    loads
}

fn kilopascals(load_pa: f64) -> String {
    format!("{} kPa", twin::number(load_pa / 1e3))
}

/// The slope of ln y on ln x, its standard error and the reduced chi-square; `None` with
/// fewer than two points or a single shear rate.
pub fn log_slope(points: &[(Value, Value)]) -> Option<(f64, f64, f64)> {
    let n = points.len();
    if n < 2 || points.iter().any(|(x, y)| !(x.mean > 0.0 && y.mean > 0.0)) {
        return None;
    }
    let xs: Vec<f64> = points.iter().map(|(x, _)| x.mean.ln()).collect();
    let ys: Vec<f64> = points.iter().map(|(_, y)| y.mean.ln()).collect();
    let sx: Vec<f64> = points.iter().map(|(x, _)| x.sem / x.mean).collect();
    let sy: Vec<f64> = points.iter().map(|(_, y)| y.sem / y.mean).collect();
    // Weighted only when every error is known and one is not zero; otherwise the scatter
    // about the line is the error.
    let weighted =
        sy.iter().chain(&sx).all(|s| s.is_finite()) && sy.iter().chain(&sx).any(|s| *s > 0.0);
    let mut slope = 0.0;
    let mut result = None;
    // The shear rate's error enters through the slope: iterate to its fixed point.
    for _ in 0..4 {
        let w: Vec<f64> = (0..n)
            .map(|i| {
                let var = sy[i].powi(2) + (slope * sx[i]).powi(2);
                if weighted {
                    1.0 / var.max(1e-300)
                } else {
                    1.0
                }
            })
            .collect();
        let s: f64 = w.iter().sum();
        let sxm: f64 = (0..n).map(|i| w[i] * xs[i]).sum();
        let sym: f64 = (0..n).map(|i| w[i] * ys[i]).sum();
        let sxx: f64 = (0..n).map(|i| w[i] * xs[i] * xs[i]).sum();
        let sxy: f64 = (0..n).map(|i| w[i] * xs[i] * ys[i]).sum();
        let delta = s * sxx - sxm * sxm;
        if delta <= 1e-12 * s * sxx.abs().max(1e-300) {
            return None;
        }
        slope = (s * sxy - sxm * sym) / delta;
        let intercept = (sxx * sym - sxm * sxy) / delta;
        let chi2: f64 = (0..n)
            .map(|i| w[i] * (ys[i] - intercept - slope * xs[i]).powi(2))
            .sum();
        let dof = n as f64 - 2.0;
        let reduced = if dof > 0.0 { chi2 / dof } else { f64::NAN };
        let var = if weighted {
            s / delta * if reduced > 1.0 { reduced } else { 1.0 }
        } else if dof > 0.0 {
            // No errors (the continuum, or a window too short for them): the scatter.
            s / delta * reduced
        } else {
            f64::NAN
        };
        result = Some((slope, var.sqrt(), if weighted { reduced } else { f64::NAN }));
    }
    result
}

/// The comparison as Markdown: the slopes, then every point.
pub fn markdown(c: &Comparison) -> String {
    let mut text = format!(
        "# {}: the paper's comparison\n\nLog-log slopes of the wall stresses against the shear rate U/H, and of the film thickness against the speed U under load control (weighted least squares; ± one standard error, scaled by the reduced chi-square where the points scatter more than their errors).\n\n| source | series | channel | against | slope | points | reduced chi-square |\n|---|---|---|---|---|---|---|\n",
        c.study
    );
    for f in &c.fits {
        text += &format!(
            "| {} | {} | {} | {} | {:.3} ± {:.3} | {} | {} |\n",
            f.source,
            f.series,
            f.channel,
            f.against,
            f.slope,
            f.slope_sem,
            f.points,
            if f.reduced_chi_square.is_finite() {
                format!("{:.2}", f.reduced_chi_square)
            } else {
                "-".into()
            }
        );
    }
    text += "\n| point | source | U (m/s) | P (Pa) | H (mm) | U/H (1/s) | lid normal (Pa) | lid shear (Pa) | floor normal (Pa) | floor shear (Pa) | real-time factor |\n|---|---|---|---|---|---|---|---|---|---|---|\n";
    for r in &c.rows {
        let s = |p: &str| plus_minus(&r.stresses[p], 1.0, 0);
        text += &format!(
            "| {} | {} | {} | {} | {} | {:.0} | {} | {} | {} | {} | {} |\n",
            r.point,
            r.source,
            r.speed_m_s,
            r.load_pa
                .map_or("fixed gap".to_string(), |p| format!("{p:.0}")),
            plus_minus(&r.film_thickness_m, 1e3, 4),
            r.shear_rate_1_s.mean,
            s("normal_stress_pa.top"),
            s("shear_stress_pa.top"),
            s("normal_stress_pa.bottom"),
            s("shear_stress_pa.bottom"),
            r.real_time_factor
                .map_or("-".to_string(), |x| format!("{x:.2e}"))
        );
    }
    text += &format!(
        "\nCPU time of the particle runs and their beds: {:.0} s (one thread each).\n",
        c.particle_cpu_s
    );
    for n in &c.notes {
        text += &format!("\nNote: {n}\n");
    }
    text
}

/// `mean ± sem` at `decimals`, the error left out where it is unknown.
fn plus_minus(v: &Value, scale: f64, decimals: usize) -> String {
    if v.sem.is_finite() {
        format!(
            "{:.*} ± {:.*}",
            decimals,
            v.mean * scale,
            decimals,
            v.sem * scale
        )
    } else {
        format!("{:.*}", decimals, v.mean * scale)
    }
}

const SERIES_COLOURS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(90, 90, 90),
];

/// `comparison.png`: lid normal and shear stress against U/H, colour by load (grey: the
/// fixed gap), marker by source; the particle reference's fits drawn through its points.
pub fn figure(c: &Comparison, path: &Path) -> Result<PathBuf, BridgeError> {
    draw(c, path).map_err(|reason| BridgeError::File {
        path: path.to_path_buf(),
        reason,
    })?;
    Ok(path.to_path_buf())
}

fn draw(c: &Comparison, path: &Path) -> Result<(), String> {
    let e = |err: &dyn std::fmt::Display| err.to_string();
    let root = BitMapBackend::new(path, (2400, 850)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let (title, body) = root.split_vertically(50);
    title
        .titled(
            &format!(
                "{}: the lid's stresses against U/H, and the film against U (colour: load; grey: fixed gap; dashed: the particle tier's fits)",
                c.study
            ),
            ("sans-serif", 26),
        )
        .map_err(|x| e(&x))?;
    let panels = body.split_evenly((1, 3));
    let loads = loads(&c.rows);
    let colour_of_load = |load: Option<f64>| match load {
        Some(p) => SERIES_COLOURS[loads.iter().position(|l| *l == p).unwrap_or(0) % 3],
        None => SERIES_COLOURS[3],
    };
    let sources = sources(&c.rows);
    for (panel, channel, y_desc, x_desc) in [
        (
            &panels[0],
            "normal_stress_pa.top",
            "lid normal stress (Pa)",
            "shear rate U/H (1/s)",
        ),
        (
            &panels[1],
            "shear_stress_pa.top",
            "lid shear stress (Pa)",
            "shear rate U/H (1/s)",
        ),
        (
            &panels[2],
            "film_thickness_m",
            "film thickness H (mm)",
            "trough speed U (m/s)",
        ),
    ] {
        let film = channel == "film_thickness_m";
        // The film of a fixed gap is its input, not a response: not drawn.
        let drawn: Vec<&Row> = c
            .rows
            .iter()
            .filter(|r| !(film && r.control == Control::Gap))
            .collect();
        let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) =
            (f64::INFINITY, 0.0f64, f64::INFINITY, 0.0f64);
        for r in &drawn {
            let (x, y) = r.fitted(channel);
            x_lo = x_lo.min(x.mean);
            x_hi = x_hi.max(x.mean);
            y_lo = y_lo.min(y.mean);
            y_hi = y_hi.max(y.mean);
        }
        if !(x_lo.is_finite() && y_lo.is_finite() && x_lo > 0.0 && y_lo > 0.0) {
            return Err("no positive points to draw".into());
        }
        // Log axes drawn as log10 coordinates: a range inside one decade still gets ticks.
        let lg = |v: f64| v.log10();
        let (y_pad, y_scale) = if film { (1.01, 1e3) } else { (1.5, 1.0) };
        let (x0, x1) = (lg(x_lo / 1.25), lg(x_hi * 1.25));
        let (y0, y1) = (lg(y_lo / y_pad), lg(y_hi * y_pad));
        let mut chart = ChartBuilder::on(panel)
            .margin(20)
            .x_label_area_size(60)
            .y_label_area_size(90)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc(format!("{x_desc}, log scale"))
            .y_desc(format!("{y_desc}, log scale"))
            .label_style(("sans-serif", 18))
            .axis_desc_style(("sans-serif", 20))
            .x_labels(8)
            .y_labels(8)
            .x_label_formatter(&|x| {
                let v = 10f64.powf(*x);
                if v < 10.0 {
                    format!("{v:.2}")
                } else {
                    format!("{v:.0}")
                }
            })
            .y_label_formatter(&|y| {
                let v = 10f64.powf(*y) * y_scale;
                if film {
                    format!("{v:.3}")
                } else {
                    format!("{v:.0}")
                }
            })
            .draw()
            .map_err(|x| e(&x))?;
        for source in &sources {
            let mine: Vec<&Row> = drawn
                .iter()
                .filter(|r| r.source == *source)
                .copied()
                .collect();
            // Error bars: one standard error.
            chart
                .draw_series(
                    mine.iter()
                        .filter(|r| r.fitted(channel).1.sem.is_finite())
                        .map(|r| {
                            let (x, y) = r.fitted(channel);
                            PathElement::new(
                                vec![
                                    (lg(x.mean), lg((y.mean - y.sem).max(y_lo / y_pad))),
                                    (lg(x.mean), lg(y.mean + y.sem)),
                                ],
                                colour_of_load(r.load_pa).stroke_width(2),
                            )
                        }),
                )
                .map_err(|x| e(&x))?;
            let kind = Marker::of(source);
            chart
                .draw_series(mine.iter().map(|r| {
                    let (x, y) = r.fitted(channel);
                    kind.at((lg(x.mean), lg(y.mean)), colour_of_load(r.load_pa))
                }))
                .map_err(|x| e(&x))?
                .label(source.to_string())
                .legend(move |(x, y)| kind.at((x + 10, y), BLACK));
        }
        for fit in c
            .fits
            .iter()
            .filter(|f| f.source == "particle" && f.channel == channel)
        {
            let load = loads
                .iter()
                .copied()
                .find(|l| fit.series == format!("load control, P = {}", kilopascals(*l)));
            let members: Vec<(f64, f64)> = c
                .rows
                .iter()
                .filter(|r| r.source == "particle" && r.load_pa == load)
                .filter(|r| load.is_some() || r.control == Control::Gap)
                .map(|r| {
                    let (x, y) = r.fitted(channel);
                    (x.mean, y.mean)
                })
                .collect();
            let Some(line) = fit_line(&members, fit.slope) else {
                continue;
            };
            let colour = colour_of_load(load);
            chart
                .draw_series(DashedLineSeries::new(
                    line.into_iter().map(|(x, y)| (lg(x), lg(y))),
                    8,
                    6,
                    colour.stroke_width(2),
                ))
                .map_err(|x| e(&x))?
                .label(format!(
                    "particle, {}: slope {:.3} ± {:.3}",
                    fit.series, fit.slope, fit.slope_sem
                ))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(if film {
                SeriesLabelPosition::UpperLeft
            } else {
                SeriesLabelPosition::LowerRight
            })
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 16))
            .draw()
            .map_err(|x| e(&x))?;
    }
    root.present().map_err(|x| e(&x))
}

/// The fitted line through the points' geometric mean, over their x range.
fn fit_line(points: &[(f64, f64)], slope: f64) -> Option<Vec<(f64, f64)>> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let mx = points.iter().map(|(x, _)| x.ln()).sum::<f64>() / n;
    let my = points.iter().map(|(_, y)| y.ln()).sum::<f64>() / n;
    let (lo, hi) = points
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), (x, _)| {
            (lo.min(*x), hi.max(*x))
        });
    Some(
        [lo, hi]
            .iter()
            .map(|x| (*x, (my + slope * (x.ln() - mx)).exp()))
            .collect(),
    )
}

/// How a source is drawn: the particle reference filled circles, a knob setting hollow
/// circles, the continuum crosses, a DEM filled triangles.
#[derive(Clone, Copy)]
enum Marker {
    Reference,
    Setting,
    Continuum,
    Dem,
}

impl Marker {
    fn of(source: &str) -> Marker {
        match source {
            "particle" => Marker::Reference,
            "continuum" => Marker::Continuum,
            s if s.starts_with("particle ") => Marker::Setting,
            _ => Marker::Dem,
        }
    }

    fn at<DB: DrawingBackend, C: Clone + 'static>(
        self,
        at: C,
        colour: RGBColor,
    ) -> DynElement<'static, DB, C> {
        match self {
            Marker::Reference => Circle::new(at, 7, colour.filled()).into_dyn(),
            Marker::Setting => Circle::new(at, 7, colour.stroke_width(2)).into_dyn(),
            Marker::Continuum => Cross::new(at, 8, colour.stroke_width(3)).into_dyn(),
            Marker::Dem => TriangleMarker::new(at, 9, colour.filled()).into_dyn(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(mean: f64, sem: f64) -> Value {
        Value { mean, sem }
    }

    #[test]
    fn a_power_law_gives_its_exponent_back() {
        let points: Vec<(Value, Value)> = [100.0, 200.0, 400.0, 800.0]
            .iter()
            .map(|&x: &f64| (v(x, 0.0), v(3.0 * x.powf(1.8), 0.01 * 3.0 * x.powf(1.8))))
            .collect();
        let (slope, sem, chi2) = log_slope(&points).unwrap();
        assert!((slope - 1.8).abs() < 1e-12, "{slope}");
        // Exact points: the fit's own error (1 % each), not scaled down by a zero chi-square.
        assert!(sem > 0.005 && sem < 0.05, "{sem}");
        assert!(chi2 < 1e-20);
    }

    #[test]
    fn scatter_beyond_the_errors_widens_the_slope_error() {
        let tight = [(100.0, 1.0e4), (200.0, 4.4e4), (400.0, 1.5e5)];
        let points = |rel: f64| -> Vec<(Value, Value)> {
            tight
                .iter()
                .map(|&(x, y)| (v(x, 0.0), v(y, rel * y)))
                .collect()
        };
        let (_, small_errors, chi2_small) = log_slope(&points(1e-4)).unwrap();
        let (_, large_errors, chi2_large) = log_slope(&points(0.5)).unwrap();
        assert!(chi2_small > 1.0 && chi2_large < 1.0);
        // With tiny errors the scatter sets the slope error; it does not vanish.
        assert!(small_errors > 0.01, "{small_errors}");
        assert!(large_errors > small_errors);
    }

    #[test]
    fn the_shear_rate_error_enters_through_the_slope() {
        let base = [(100.0, 1.0e4), (200.0, 4.0e4), (400.0, 1.6e5)];
        let with = |sx: f64| -> Vec<(Value, Value)> {
            base.iter()
                .map(|&(x, y)| (v(x, sx * x), v(y, 0.01 * y)))
                .collect()
        };
        let (s0, e0, _) = log_slope(&with(0.0)).unwrap();
        let (s1, e1, _) = log_slope(&with(0.02)).unwrap();
        assert!((s0 - 2.0).abs() < 1e-12 && (s1 - 2.0).abs() < 1e-12);
        // 2 % in x at slope 2 is 4 % in y: the error grows by about sqrt(1 + 16).
        assert!(e1 / e0 > 3.5 && e1 / e0 < 4.5, "{}", e1 / e0);
    }

    #[test]
    fn an_unknown_error_makes_the_fit_unweighted() {
        let points = [
            (v(100.0, 0.0), v(1.0e4, 1.0)),
            (v(200.0, 0.0), v(4.4e4, f64::NAN)),
            (v(400.0, 0.0), v(1.5e5, 1.0)),
        ];
        let (slope, sem, chi2) = log_slope(&points).unwrap();
        let unweighted: Vec<(Value, Value)> =
            points.iter().map(|(x, y)| (*x, v(y.mean, 0.0))).collect();
        assert_eq!((slope, sem), {
            let (s, e, _) = log_slope(&unweighted).unwrap();
            (s, e)
        });
        assert!(sem > 0.0 && chi2.is_nan());
    }

    #[test]
    fn one_shear_rate_or_one_point_fits_nothing() {
        assert!(log_slope(&[(v(100.0, 0.0), v(1.0, 0.1))]).is_none());
        assert!(log_slope(&[(v(100.0, 0.0), v(1.0, 0.1)), (v(100.0, 0.0), v(2.0, 0.1))]).is_none());
        assert!(
            log_slope(&[(v(100.0, 0.0), v(-1.0, 0.1)), (v(200.0, 0.0), v(2.0, 0.1))]).is_none()
        );
    }
}
