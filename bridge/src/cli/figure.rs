//! `sheartwin continuum-figure`: continuum profiles of solid fraction and normalised
//! velocity across the gap for several speeds at one load, beside particle-simulation
//! profiles where given (the `profiles` of `sheartwin simulate --json`).

use std::path::{Path, PathBuf};

use clap::Args;
use plotters::prelude::*;
use twin::continuum::ContinuumState;

use super::continuum::{model, PosingArgs};
use bridge::BridgeError;

#[derive(Args)]
pub struct FigureArgs {
    /// Normal load on the lid, Pa.
    #[arg(long, value_name = "PA")]
    pub load: f64,
    /// Floor speeds, m/s, comma separated.
    #[arg(long, value_name = "M_S,...", value_delimiter = ',', required = true)]
    pub speeds: Vec<f64>,
    /// Fixed gap, m (default 4 mm: the paper's posing).
    #[arg(long, value_name = "M")]
    pub gap: Option<f64>,
    /// Bead inventory as a mean solid fraction over the nominal 4 mm gap: the film
    /// thickness is found at each speed (load control) instead of fixing the gap.
    #[arg(long, value_name = "V", conflicts_with = "gap")]
    pub solid_fraction: Option<f64>,
    /// A particle-simulation summary (`sheartwin simulate --json`) to draw beside the
    /// continuum; repeat for several runs.
    #[arg(long = "particle-json", value_name = "FILE")]
    pub particle_json: Vec<PathBuf>,
    /// Override a model parameter (as for `sheartwin continuum`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// The PNG to write.
    #[arg(long, value_name = "FILE.png")]
    pub out: PathBuf,
}

/// Profiles of one particle run.
#[derive(Debug, Clone, PartialEq)]
struct ParticleProfiles {
    label: String,
    speed_m_s: f64,
    /// Mean film thickness of the run, when the summary has it.
    film_thickness_m: Option<f64>,
    y_m: Vec<f64>,
    solid_fraction: Vec<f64>,
    velocity_m_s: Vec<f64>,
}

impl ParticleProfiles {
    /// `(v, y in mm)` of every bin (the solid fraction is volume-weighted, so bins next to
    /// a wall hold data too).
    fn solid_fraction_points(&self, _bead_radius_m: f64) -> Vec<(f64, f64)> {
        self.solid_fraction
            .iter()
            .zip(&self.y_m)
            .map(|(v, y)| (*v, y * 1e3))
            .collect()
    }

    /// `(u / U, y in mm)`, leaving out empty bins: a summary that averages the velocity
    /// over bead centres reports 0 within a bead radius of a wall, where no centre lies.
    fn velocity_points(&self, bead_radius_m: f64) -> Vec<(f64, f64)> {
        let top = self.film_thickness_m.unwrap_or(f64::INFINITY) - bead_radius_m;
        self.velocity_m_s
            .iter()
            .zip(&self.y_m)
            .filter(|(u, y)| **u != 0.0 || (**y >= bead_radius_m && **y <= top))
            .map(|(u, y)| (u / self.speed_m_s, y * 1e3))
            .collect()
    }
}

pub fn run(args: FigureArgs) -> Result<(), BridgeError> {
    let model = model(&args.sets)?;
    let posing = PosingArgs {
        load: Some(args.load),
        gap: args.gap,
        solid_fraction: args.solid_fraction,
    }
    .posing()?;
    let mut states: Vec<ContinuumState> = Vec::with_capacity(args.speeds.len());
    for &speed in &args.speeds {
        // Each speed starts from the last: the sweep is a continuation in speed.
        let state = match states.last() {
            Some(previous) => model.solve_from(speed, posing, previous)?,
            None => model.solve(speed, posing)?,
        };
        states.push(state);
    }
    let particles = args
        .particle_json
        .iter()
        .map(|p| read_particle_profiles(p))
        .collect::<Result<Vec<_>, _>>()?;
    let p = model.params();
    let setting = match args.solid_fraction {
        Some(v) => format!("inventory {v} over 4 mm (film found)"),
        None => format!("gap {:.2} mm", states[0].film_thickness_m * 1e3),
    };
    let friction = if p.bead_friction > 0.0 {
        format!(
            ", mu = {} so e_eff = {:.3}",
            p.bead_friction, states[0].effective_restitution
        )
    } else {
        String::new()
    };
    let title = format!(
        "Kinetic theory, P = {:.0} Pa, {setting}: e = {}{friction}, R = {} / {}, e_w = {} / {}, g0 {}",
        args.load,
        p.restitution_bead,
        p.bottom_wall.roughness,
        p.top_wall.roughness,
        p.bottom_wall.restitution,
        p.top_wall.restitution,
        serde_json::to_value(p.radial_distribution)
            .expect("an enum serialises")
            .as_str()
            .unwrap_or("?"),
    );
    draw(
        &args.out,
        &title,
        &states,
        &particles,
        p.bead_diameter_m / 2.0,
    )
    .map_err(|reason| BridgeError::File {
        path: args.out.clone(),
        reason,
    })?;
    println!("wrote {}", args.out.display());
    Ok(())
}

fn read_particle_profiles(path: &Path) -> Result<ParticleProfiles, BridgeError> {
    let text = std::fs::read_to_string(path).map_err(|e| BridgeError::io(path, e))?;
    let bad = |reason: &str| BridgeError::File {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    };
    let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(&e.to_string()))?;
    let array = |key: &str| -> Result<Vec<f64>, BridgeError> {
        value["profiles"][key]
            .as_array()
            .and_then(|a| a.iter().map(|x| x.as_f64()).collect::<Option<Vec<f64>>>())
            .ok_or_else(|| bad(&format!("no numeric array profiles.{key}")))
    };
    let speed_m_s = ["trough_speed_m_s", "speed_m_s"]
        .iter()
        .find_map(|k| value[k].as_f64())
        .filter(|s| *s > 0.0)
        .ok_or_else(|| bad("no positive trough_speed_m_s (needed to normalise the velocity)"))?;
    let film = &value["film_thickness_m"];
    let film_thickness_m = film["mean"].as_f64().or_else(|| film.as_f64());
    let label = match film_thickness_m {
        Some(h) => format!("particle, U = {speed_m_s} m/s, film {:.2} mm", h * 1e3),
        None => format!("particle, U = {speed_m_s} m/s"),
    };
    let profiles = ParticleProfiles {
        label,
        speed_m_s,
        film_thickness_m,
        y_m: array("y_m")?,
        solid_fraction: array("solid_fraction")?,
        velocity_m_s: array("velocity_m_s")?,
    };
    let n = profiles.y_m.len();
    if n == 0 || profiles.solid_fraction.len() != n || profiles.velocity_m_s.len() != n {
        return Err(bad(
            "profiles.y_m, solid_fraction and velocity_m_s must have the same, non-zero length",
        ));
    }
    Ok(profiles)
}

/// One panel: the quantity on the horizontal axis, from a continuum state or a particle run.
struct Panel {
    x_desc: &'static str,
    x_range: std::ops::Range<f64>,
    continuum: fn(&ContinuumState) -> Vec<f64>,
    /// `(x, y in mm)` points of a particle run, given the bead radius.
    particle: fn(&ParticleProfiles, f64) -> Vec<(f64, f64)>,
}

const COLOURS: [RGBColor; 8] = [
    RGBColor(0, 90, 181),
    RGBColor(220, 50, 32),
    RGBColor(0, 150, 60),
    RGBColor(150, 60, 170),
    RGBColor(230, 140, 0),
    RGBColor(0, 160, 170),
    RGBColor(120, 80, 40),
    RGBColor(90, 90, 90),
];

/// Continuum and particle runs share a colour when their speeds agree within 1 %.
fn colour_of(speed_m_s: f64, states: &[ContinuumState], extra: usize) -> RGBColor {
    let k = states
        .iter()
        .position(|s| (s.speed_m_s - speed_m_s).abs() <= 0.01 * speed_m_s)
        .unwrap_or(states.len() + extra);
    COLOURS[k % COLOURS.len()]
}

fn draw(
    out: &Path,
    title: &str,
    states: &[ContinuumState],
    particles: &[ParticleProfiles],
    bead_radius_m: f64,
) -> Result<(), String> {
    let e = |err: &dyn std::fmt::Display| err.to_string();
    let root = BitMapBackend::new(out, (1400, 760)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let root = root.titled(title, ("sans-serif", 19)).map_err(|x| e(&x))?;
    let panels = root.split_evenly((1, 2));

    let height_mm = states
        .iter()
        .map(|s| s.film_thickness_m * 1e3)
        .chain(particles.iter().flat_map(|p| p.y_m.iter().map(|y| y * 1e3)))
        .fold(0.0, f64::max);
    let fractions = states
        .iter()
        .flat_map(|s| s.profiles.solid_fraction.iter().copied())
        .chain(
            particles
                .iter()
                .flat_map(|p| p.solid_fraction.iter().copied()),
        );
    let (v_lo, v_hi) = fractions.fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    let v_range =
        ((v_lo - 0.05).max(0.0) * 20.0).floor() / 20.0..((v_hi + 0.05) * 20.0).ceil() / 20.0;

    let panels_spec = [
        Panel {
            x_desc: "solid fraction v",
            x_range: v_range,
            continuum: |s| s.profiles.solid_fraction.clone(),
            particle: ParticleProfiles::solid_fraction_points,
        },
        Panel {
            x_desc: "normalised velocity u / U",
            x_range: -0.05..1.05,
            continuum: |s| {
                s.profiles
                    .velocity_m_s
                    .iter()
                    .map(|u| u / s.speed_m_s)
                    .collect()
            },
            particle: ParticleProfiles::velocity_points,
        },
    ];
    for (k, (panel, spec)) in panels.iter().zip(panels_spec).enumerate() {
        let mut chart = ChartBuilder::on(panel)
            .margin(20)
            .x_label_area_size(55)
            .y_label_area_size(65)
            .build_cartesian_2d(spec.x_range, 0.0..height_mm * 1.04)
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc(spec.x_desc)
            .y_desc("height above the sliding floor y (mm)")
            .label_style(("sans-serif", 18))
            .axis_desc_style(("sans-serif", 20))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(|x| e(&x))?;
        for s in states {
            let colour = colour_of(s.speed_m_s, states, 0);
            let points: Vec<(f64, f64)> = (spec.continuum)(s)
                .into_iter()
                .zip(s.profiles.y_m.iter().map(|y| y * 1e3))
                .collect();
            chart
                .draw_series(LineSeries::new(points, colour.stroke_width(3)))
                .map_err(|x| e(&x))?
                .label(format!("continuum, U = {} m/s", s.speed_m_s))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3))
                });
        }
        for (j, p) in particles.iter().enumerate() {
            let colour = colour_of(p.speed_m_s, states, j);
            let points = (spec.particle)(p, bead_radius_m);
            chart
                .draw_series(LineSeries::new(
                    points.clone(),
                    colour.mix(0.5).stroke_width(1),
                ))
                .map_err(|x| e(&x))?;
            chart
                .draw_series(
                    points
                        .into_iter()
                        .map(|xy| Circle::new(xy, 5, colour.filled())),
                )
                .map_err(|x| e(&x))?
                .label(p.label.clone())
                .legend(move |(x, y)| Circle::new((x + 12, y), 5, colour.filled()));
        }
        // One legend, where the velocity panel is empty (slow fluid near the floor).
        if k == 1 {
            chart
                .configure_series_labels()
                .label_font(("sans-serif", 17))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .position(SeriesLabelPosition::LowerLeft)
                .draw()
                .map_err(|x| e(&x))?;
        }
    }
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn particle_summary_is_read_and_checked() {
        let dir = std::env::temp_dir().join(format!("sheartwin-figure-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("good.json");
        std::fs::write(
            &good,
            r#"{"trough_speed_m_s": 2.8, "film_thickness_m": {"mean": 0.0036},
                "profiles": {"y_m": [0.0002, 0.002, 0.0034], "solid_fraction": [0.3, 0.6, 0.3],
                "velocity_m_s": [2.8, 1.4, 0.0], "granular_temperature_m2_s2": [0.0, 0.1, 0.0]}}"#,
        )
        .unwrap();
        let p = read_particle_profiles(&good).unwrap();
        assert_eq!(
            (p.speed_m_s, p.y_m.len(), p.film_thickness_m),
            (2.8, 3, Some(0.0036))
        );
        // An empty bin within a bead radius of a wall is left out, a measured one kept.
        assert_eq!(p.velocity_points(0.0004), vec![(1.0, 0.2), (0.5, 2.0)]);
        assert_eq!(p.solid_fraction_points(0.0004).len(), 3);
        let bad = dir.join("bad.json");
        std::fs::write(
            &bad,
            r#"{"trough_speed_m_s": 2.8, "profiles": {"y_m": [0.001]}}"#,
        )
        .unwrap();
        let err = read_particle_profiles(&bad).unwrap_err().to_string();
        assert!(err.contains("solid_fraction"), "{err}");

        // The whole figure renders (fonts included).
        let out = dir.join("figure.png");
        run(FigureArgs {
            load: 5000.0,
            speeds: vec![1.0, 2.8],
            gap: None,
            solid_fraction: None,
            particle_json: vec![good],
            sets: Vec::new(),
            out: out.clone(),
        })
        .unwrap();
        let bytes = std::fs::read(&out).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
