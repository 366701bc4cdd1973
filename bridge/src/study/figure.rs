//! The study's figures (PNG): per channel, |relative error| against real-time factor on
//! log-log axes, every case a point (coloured by operating point, hollow when within
//! noise: drawn at its resolution, an upper bound), each point's Pareto front drawn and its
//! cases labelled; and per operating point the profiles of the front's cases beside the
//! reference's.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::report::{judged, short, CaseRow, Report, CHANNELS};
use crate::BridgeError;

const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
    RGBColor(127, 127, 127),
];

/// Smallest error drawn: a log axis has no zero.
const FLOOR: f64 = 1e-4;

/// Writes `error_<channel>.png`, `error_worst.png` and `profiles_<point>.png` into `dir`.
pub fn draw_all(report: &Report, dir: &Path) -> Result<Vec<PathBuf>, BridgeError> {
    let mut written = Vec::new();
    let mut channels: Vec<Option<&str>> = CHANNELS
        .iter()
        .filter(|c| report.cases.iter().any(|r| r.channels.contains_key(**c)))
        .map(|c| Some(*c))
        .collect();
    channels.push(None);
    for channel in channels {
        let name = channel.map_or("worst".to_string(), |c| c.replace('.', "_"));
        let path = dir.join(format!("error_{name}.png"));
        error_figure(report, channel, &path).map_err(|reason| BridgeError::File {
            path: path.clone(),
            reason,
        })?;
        written.push(path);
    }
    for (k, r) in report.references.iter().enumerate() {
        let path = dir.join(format!("profiles_{}.png", file_safe(&r.point)));
        profile_figure(report, k, &path).map_err(|reason| BridgeError::File {
            path: path.clone(),
            reason,
        })?;
        written.push(path);
    }
    Ok(written)
}

fn file_safe(label: &str) -> String {
    label
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// `(rtf, error, within noise)` of a case for a channel, or for its worst channel among
/// those the reference resolves at the loosest band `judged_band` (a channel the reference
/// cannot resolve would put every case at its noise bound); `None` where nothing is judged.
fn error_of(case: &CaseRow, channel: Option<&str>, judged_band: f64) -> Option<(f64, f64, bool)> {
    if !case.real_time_factor.is_finite() || case.label == "reference" {
        return None;
    }
    let (error, noise) = match channel {
        Some(c) => {
            let e = case.channels.get(c)?;
            (e.bound(), e.within_noise)
        }
        None => {
            let judged = || {
                case.channels
                    .values()
                    .filter(|e| judged(e.resolution_floor, judged_band))
            };
            // A case with no channel judged has no point to draw.
            judged().next()?;
            (
                judged().map(|e| e.bound()).fold(0.0, f64::max),
                judged().all(|e| e.within_noise),
            )
        }
    };
    Some((case.real_time_factor, error.max(FLOOR), noise))
}

/// The widest of the report's bands: the worst-channel figure judges the channels the
/// reference resolves at it.
fn loosest_band(report: &Report) -> f64 {
    report.bands.iter().fold(0.0, |a: f64, b| a.max(*b))
}

/// A relative error as a percentage with as many digits as it needs (`20 %`, `0.5 %`).
fn percent(fraction: f64) -> String {
    let p = 100.0 * fraction;
    if p >= 1.0 {
        format!("{p:.0} %")
    } else {
        format!("{p:.1} %")
    }
}

/// The cases not beaten by another at least as fast and at least as accurate.
fn pareto<'a>(cases: &[(&'a CaseRow, (f64, f64, bool))]) -> Vec<(&'a CaseRow, (f64, f64, bool))> {
    let mut front: Vec<_> = cases
        .iter()
        .filter(|(_, (rtf, err, _))| {
            !cases
                .iter()
                .any(|(_, (r, e, _))| r >= rtf && e <= err && (r > rtf || e < err))
        })
        .cloned()
        .collect();
    front.sort_by(|a, b| a.1 .0.total_cmp(&b.1 .0));
    front
}

fn error_figure(report: &Report, channel: Option<&str>, path: &Path) -> Result<(), String> {
    let e = |err: &dyn std::fmt::Display| err.to_string();
    let judged_band = loosest_band(report);
    let all: Vec<(usize, &CaseRow, (f64, f64, bool))> = report
        .cases
        .iter()
        .filter_map(|c| {
            let k = report.references.iter().position(|r| r.point == c.point)?;
            error_of(c, channel, judged_band).map(|p| (k, c, p))
        })
        .collect();
    let (mut x_lo, mut x_hi) = (f64::INFINITY, 0.0f64);
    let (mut y_lo, mut y_hi) = (report.bands.iter().fold(1.0, |a: f64, b| a.min(*b)), 0.0f64);
    for (_, _, (x, y, _)) in &all {
        x_lo = x_lo.min(*x);
        x_hi = x_hi.max(*x);
        y_lo = y_lo.min(*y);
        y_hi = y_hi.max(*y);
    }
    let y_lo = (y_lo / 2.0).max(FLOOR);
    let y_hi = y_hi.max(judged_band);
    if all.is_empty() {
        (x_lo, x_hi) = (1e-4, 1.0);
    }
    let title = match channel {
        Some(c) => format!("{}: {}", report.study, short(c)),
        None => format!(
            "{}: worst channel the reference resolves at {:.0} %",
            report.study,
            100.0 * judged_band
        ),
    };
    let root = BitMapBackend::new(path, (1400, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(20)
        .x_label_area_size(60)
        .y_label_area_size(110)
        .build_cartesian_2d(
            (x_lo / 2.0..x_hi * 2.0).log_scale(),
            (y_lo..y_hi * 2.0).log_scale(),
        )
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc("real-time factor (one thread)")
        .y_desc("|relative error| against the reference")
        .label_style(("sans-serif", 18))
        .axis_desc_style(("sans-serif", 20))
        .x_label_formatter(&|x| format!("{x:.0e}"))
        .y_label_formatter(&|y| percent(*y))
        .draw()
        .map_err(|x| e(&x))?;
    for band in &report.bands {
        chart
            .draw_series(LineSeries::new(
                [(x_lo / 2.0, *band), (x_hi * 2.0, *band)],
                BLACK.mix(0.3).stroke_width(1),
            ))
            .map_err(|x| e(&x))?;
    }
    for (k, r) in report.references.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        let mine: Vec<(&CaseRow, (f64, f64, bool))> = all
            .iter()
            .filter(|(j, _, _)| *j == k)
            .map(|(_, c, p)| (*c, *p))
            .collect();
        chart
            .draw_series(mine.iter().map(|(_, (x, y, noise))| {
                let style = if *noise {
                    colour.stroke_width(2)
                } else {
                    colour.filled()
                };
                Circle::new((*x, *y), 6, style)
            }))
            .map_err(|x| e(&x))?
            .label(r.point.clone())
            .legend(move |(x, y)| Circle::new((x + 10, y), 6, colour.filled()));
        let front = pareto(&mine);
        chart
            .draw_series(LineSeries::new(
                front.iter().map(|(_, (x, y, _))| (*x, *y)),
                colour.stroke_width(2),
            ))
            .map_err(|x| e(&x))?;
        chart
            .draw_series(front.iter().map(|(c, (x, y, _))| {
                Text::new(
                    format!(" {}", c.label),
                    (*x, *y),
                    ("sans-serif", 14).into_font().color(&colour),
                )
            }))
            .map_err(|x| e(&x))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 18))
        .draw()
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))
}

/// Velocity and solid-fraction profiles across the film at a point: the reference and the
/// cases on the worst-channel Pareto front.
fn profile_figure(report: &Report, k: usize, path: &Path) -> Result<(), String> {
    let e = |err: &dyn std::fmt::Display| err.to_string();
    let reference = &report.references[k];
    let judged_band = loosest_band(report);
    let mine: Vec<(&CaseRow, (f64, f64, bool))> = report
        .cases
        .iter()
        .filter(|c| c.point == reference.point)
        .filter_map(|c| error_of(c, None, judged_band).map(|p| (c, p)))
        .collect();
    let front = pareto(&mine);
    let series = |p: &serde_json::Value, key: &str| -> Vec<(f64, f64)> {
        let get =
            |k: &str| -> Vec<f64> { serde_json::from_value(p[k].clone()).unwrap_or_default() };
        get(key)
            .into_iter()
            .zip(get("y_m"))
            .filter(|(v, _)| v.is_finite())
            .map(|(v, y)| (v, y * 1e3))
            .collect()
    };
    let mut profiles = vec![("reference".to_string(), &reference.profiles)];
    profiles.extend(front.iter().map(|(c, _)| (c.label.clone(), &c.profiles)));
    let root = BitMapBackend::new(path, (1400, 760)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let root = root
        .titled(
            &format!(
                "{}, {}: reference and Pareto-front profiles",
                report.study, reference.point
            ),
            ("sans-serif", 22),
        )
        .map_err(|x| e(&x))?;
    let panels = root.split_evenly((1, 2));
    for (panel, (key, desc)) in panels.iter().zip([
        ("velocity_m_s", "streamwise velocity (m/s)"),
        ("solid_fraction", "solid fraction"),
    ]) {
        let points: Vec<Vec<(f64, f64)>> = profiles.iter().map(|(_, p)| series(p, key)).collect();
        let (mut x_lo, mut x_hi, mut y_hi) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64);
        for (x, y) in points.iter().flatten() {
            x_lo = x_lo.min(*x);
            x_hi = x_hi.max(*x);
            y_hi = y_hi.max(*y);
        }
        if !x_lo.is_finite() {
            (x_lo, x_hi, y_hi) = (0.0, 1.0, 1.0);
        }
        let pad = 0.05 * (x_hi - x_lo).max(1e-9);
        let mut chart = ChartBuilder::on(panel)
            .margin(20)
            .x_label_area_size(55)
            .y_label_area_size(65)
            .build_cartesian_2d(x_lo - pad..x_hi + pad, 0.0..y_hi * 1.04 + 1e-9)
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc(desc)
            .y_desc("height above the floor (mm)")
            .label_style(("sans-serif", 16))
            .axis_desc_style(("sans-serif", 18))
            .draw()
            .map_err(|x| e(&x))?;
        for (j, ((label, _), pts)) in profiles.iter().zip(&points).enumerate() {
            let colour = if j == 0 {
                BLACK
            } else {
                COLOURS[(j - 1) % COLOURS.len()]
            };
            let width = if j == 0 { 3 } else { 2 };
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(width)))
                .map_err(|x| e(&x))?
                .label(label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(width))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(|x| e(&x))?;
    }
    root.present().map_err(|x| e(&x))
}
