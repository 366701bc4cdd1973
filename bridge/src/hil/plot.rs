//! The `hil` figure: for every compared channel, trace and twin against trace time, the
//! tolerance band of each hold (and each window of a ramp) shaded around the trace's mean;
//! then, for every channel with a ramp's quasi-steady curve, trace and twin bin means
//! against the input's setting, each bin's band shaded.

use std::collections::BTreeMap;
use std::path::Path;

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::compare::{Comparison, CurveBin, WindowStats};
use super::trace::{Quantity, Series, Trace};
use crate::BridgeError;

/// A channel's display unit: (scale from SI, label).
fn display(q: Quantity) -> (f64, &'static str) {
    match q {
        Quantity::TroughSpeed => (1.0, "trough speed (m/s)"),
        Quantity::FilmThickness => (1e3, "film thickness (mm)"),
        Quantity::LidNormalStress => (1e-3, "lid normal stress (kPa)"),
        Quantity::LidShearStress => (1e-3, "lid shear stress (kPa)"),
        Quantity::BottomNormalStress => (1e-3, "floor normal stress (kPa)"),
        Quantity::BottomShearStress => (1e-3, "floor shear stress (kPa)"),
        Quantity::FrictionalTorque => (1.0, "frictional torque (N m)"),
        Quantity::SupportingLoad => (1.0, "supporting load (N)"),
    }
}

fn points(s: &Series, scale: f64, from_s: f64, to_s: f64) -> Vec<(f64, f64)> {
    s.time_s
        .iter()
        .zip(&s.value)
        .filter(|(t, _)| **t >= from_s && **t <= to_s)
        .map(|(t, v)| (*t, v * scale))
        // A non-finite value has no place on an axis (and an infinite range never ends
        // drawing): it is left out of the figure; the comparison reports it.
        .filter(|(_, v)| v.is_finite())
        .collect()
}

fn plot_err(path: &Path, e: impl std::fmt::Display) -> BridgeError {
    BridgeError::File {
        path: path.to_path_buf(),
        reason: format!("drawing the figure: {e}"),
    }
}

/// A panel's chart on linear axes.
type Axes<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A panel's axes: `x` across, up the side the range of the finite `values` with a margin,
/// the caption and mesh drawn; `None` when no value is finite (nothing to show).
fn axes<'a, 'b>(
    path: &Path,
    panel: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    caption: String,
    (x, x_desc): (std::ops::Range<f64>, &str),
    values: impl Iterator<Item = f64>,
) -> Result<Option<Axes<'a, 'b>>, BridgeError> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !(lo.is_finite() && hi.is_finite()) {
        return Ok(None);
    }
    let pad = ((hi - lo) * 0.08).max(hi.abs().max(1e-12) * 1e-3);
    let mut chart = ChartBuilder::on(panel)
        .caption(caption, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(70)
        .build_cartesian_2d(x, (lo - pad)..(hi + pad))
        .map_err(|e| plot_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| plot_err(path, e))?;
    Ok(Some(chart))
}

pub fn draw(
    path: &Path,
    title: &str,
    trace: &Trace,
    twin: &BTreeMap<Quantity, Series>,
    comparison: &Comparison,
) -> Result<(), BridgeError> {
    let shown: Vec<Quantity> = Quantity::ALL
        .into_iter()
        .filter(|q| trace.series.contains_key(q) && twin.contains_key(q))
        .collect();
    // A ramp's quasi-steady curves: one more panel per channel that has one.
    let curved: Vec<(Quantity, &[CurveBin])> = shown
        .iter()
        .filter_map(|q| {
            let bins = comparison.curves.get(q.key())?;
            (!bins.is_empty()).then_some((*q, bins.as_slice()))
        })
        .collect();
    let rows = (shown.len() + curved.len()).div_ceil(2).max(1);
    let root = BitMapBackend::new(path, (1600, 120 + 330 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let root = root
        .titled(title, ("sans-serif", 24))
        .map_err(|e| plot_err(path, e))?;
    let panels = root.split_evenly((rows, 2));
    let (t0, t1) = (trace.start_s, trace.end_s);
    let trace_colour = RGBColor(40, 40, 40);
    let twin_colour = RGBColor(214, 39, 40);
    let band_colour = RGBColor(31, 119, 180);
    for (i, (q, panel)) in shown.iter().zip(panels.iter()).enumerate() {
        let (scale, label) = display(*q);
        let a = points(&trace.series[q], scale, t0, t1);
        let b = points(&twin[q], scale, t0, t1);
        let bands: Vec<(f64, f64, f64, f64)> = comparison
            .segments
            .iter()
            .filter_map(|s| {
                let c = s.channels.get(q.key())?;
                let (m, w) = (c.trace?.mean, c.band?);
                let from = c.compared_from_s.min(s.end_s);
                Some((from, s.end_s, (m - w) * scale, (m + w) * scale))
            })
            .chain(
                comparison
                    .windows
                    .get(q.key())
                    .into_iter()
                    .flatten()
                    .filter_map(|win| {
                        let (m, w) = (win.trace?.mean, win.band?);
                        Some((win.start_s, win.end_s, (m - w) * scale, (m + w) * scale))
                    }),
            )
            .collect();
        let verdict = comparison.channels.get(q.key()).map_or(String::new(), |v| {
            if v.comparisons.iter().all(|c| *c == "holds") {
                v.verdict.to_string()
            } else {
                format!("{} (by {})", v.verdict, v.comparisons.join(", "))
            }
        });
        let values = a
            .iter()
            .chain(&b)
            .map(|p| p.1)
            .chain(bands.iter().flat_map(|b| [b.2, b.3]));
        let caption = format!("{label}: {verdict}");
        let Some(mut chart) = axes(path, panel, caption, (t0..t1, "trace time (s)"), values)?
        else {
            continue;
        };
        chart
            .draw_series(bands.iter().map(|(x0, x1, y0, y1)| {
                Rectangle::new([(*x0, *y0), (*x1, *y1)], band_colour.mix(0.2).filled())
            }))
            .map_err(|e| plot_err(path, e))?
            .label("tolerance band")
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 16, y + 5)], band_colour.mix(0.2).filled())
            });
        chart
            .draw_series(LineSeries::new(a, trace_colour.stroke_width(1)))
            .map_err(|e| plot_err(path, e))?
            .label("trace")
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], trace_colour));
        chart
            .draw_series(LineSeries::new(b, twin_colour.stroke_width(1)))
            .map_err(|e| plot_err(path, e))?
            .label("twin")
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], twin_colour));
        // One legend, on the first panel, so that none hides the data of the others.
        if i == 0 {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 13))
                .draw()
                .map_err(|e| plot_err(path, e))?;
        }
    }
    for ((q, bins), panel) in curved.iter().zip(panels.iter().skip(shown.len())) {
        let verdict = comparison.channels.get(q.key()).map_or("", |v| v.verdict);
        draw_curve(
            path,
            panel,
            *q,
            bins,
            verdict,
            (trace_colour, twin_colour, band_colour),
        )?;
    }
    root.present().map_err(|e| plot_err(path, e))
}

/// One channel's quasi-steady curves: trace and twin bin means against the input's setting,
/// each bin's band shaded around the trace's mean.
fn draw_curve(
    path: &Path,
    panel: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    q: Quantity,
    bins: &[CurveBin],
    verdict: &str,
    (trace_colour, twin_colour, band_colour): (RGBColor, RGBColor, RGBColor),
) -> Result<(), BridgeError> {
    let (scale, label) = display(q);
    let input = bins[0].input;
    let (input_scale, input_label) = if input == "load" {
        (1e-3, "load setting (kPa)")
    } else {
        (1.0, "speed setting (m/s)")
    };
    let centre = |b: &CurveBin| 0.5 * (b.input_from + b.input_to) * input_scale;
    let bands: Vec<(f64, f64, f64, f64)> = bins
        .iter()
        .filter_map(|b| {
            let (m, w) = (b.trace?.mean, b.band?);
            Some((
                b.input_from * input_scale,
                b.input_to * input_scale,
                (m - w) * scale,
                (m + w) * scale,
            ))
        })
        .collect();
    let means = |side: fn(&CurveBin) -> Option<WindowStats>| -> Vec<(f64, f64)> {
        bins.iter()
            .filter_map(|b| Some((centre(b), side(b)?.mean * scale)))
            .filter(|(_, v)| v.is_finite())
            .collect()
    };
    let (a, b) = (means(|b| b.trace), means(|b| b.twin));
    let (x0, x1) = bins
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), b| {
            (
                lo.min(b.input_from * input_scale),
                hi.max(b.input_to * input_scale),
            )
        });
    if x1 <= x0 {
        return Ok(());
    }
    let values = a
        .iter()
        .chain(&b)
        .map(|p| p.1)
        .chain(bands.iter().flat_map(|b| [b.2, b.3]));
    let caption = format!("{label} against the {input}: {verdict}");
    let Some(mut chart) = axes(path, panel, caption, (x0..x1, input_label), values)? else {
        return Ok(());
    };
    chart
        .draw_series(bands.iter().map(|(x0, x1, y0, y1)| {
            Rectangle::new([(*x0, *y0), (*x1, *y1)], band_colour.mix(0.2).filled())
        }))
        .map_err(|e| plot_err(path, e))?;
    chart
        .draw_series(a.iter().map(|p| Circle::new(*p, 4, trace_colour.filled())))
        .map_err(|e| plot_err(path, e))?;
    chart
        .draw_series(b.iter().map(|p| Circle::new(*p, 4, twin_colour.filled())))
        .map_err(|e| plot_err(path, e))?;
    Ok(())
}
