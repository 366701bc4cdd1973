//! `sheartwin hil`: hardware-in-the-loop style testing of the twin against a recorded trace.
//!
//! The trace's inputs go into a running twin **over ROS 2**, as a rig controller would send
//! them: setpoints on the setpoint topics, each stamped with the sim time at which it takes
//! effect (the node applies a stamped setpoint exactly at its step, so the result does not
//! depend on how fast the twin runs). Before the trace's start the twin conditions the bed at
//! the trace's first setting for `conditioning_s` of sim time; trace time `t` is then twin
//! time `conditioning_s + (t - start)`. The twin's channels, recorded over ROS 2, are compared
//! with the trace's per hold segment (`compare`) against a tolerance spec (`spec`).

mod compare;
mod lag;
mod plot;
mod rig;
pub(crate) mod spec;
pub(crate) mod trace;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use clap::Args;
use msgs::channels::DEFAULT_NAMESPACE;
use serde::Serialize;
use twin::{Scene, SetpointKind};

use crate::progress::SimProgress;
use crate::scene_file::{load_scene, parse_overrides, SceneArgs};
use crate::tiers::TierName;
use crate::BridgeError;
use compare::Comparison;
use spec::Tolerance;
use trace::{Quantity, Series, Trace, TraceScene};

#[derive(Args, Debug)]
pub struct HilArgs {
    /// The trace: an imported recording (`sheartwin import`) or a run log of the twin. The
    /// twin runs `--scene` when given (so any tier can be held against any trace), else the
    /// scene the trace names, else the default; `--load-state` starts it from a prepared
    /// bed, conditioning then running from the checkpoint's time.
    #[arg(long, value_name = "FILE.mcap")]
    pub trace: PathBuf,
    /// The twin's scene and start (see `--trace`).
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Tolerance spec (default: NAME.tolerance.toml beside the trace; without one, every
    /// channel within three combined standard errors).
    #[arg(long, value_name = "FILE.toml")]
    pub tolerance: Option<PathBuf>,
    /// Sim time the twin runs at the trace's first setting before the trace's start
    /// (default: the trace's `conditioning_s`; 0 for a run log, which starts at sim time 0).
    #[arg(long, value_name = "SECONDS")]
    pub condition_s: Option<f64>,
    /// Write the report (every segment and channel) as JSON.
    #[arg(long, value_name = "OUT.json")]
    pub report: Option<PathBuf>,
    /// Draw twin and trace for every channel, tolerance bands shaded, as a PNG.
    #[arg(long, value_name = "OUT.png")]
    pub plot: Option<PathBuf>,
    /// The twin's own MCAP log of the run (default: `runs/<start>_<scene>.mcap`). It is a
    /// self-trace: `hil --trace` on it repeats the run.
    #[arg(long, value_name = "PATH")]
    pub mcap: Option<PathBuf>,
    /// ROS 2 namespace of the twin node.
    #[arg(long, default_value = DEFAULT_NAMESPACE)]
    pub namespace: String,
    /// Judge the run log of an earlier `hil` run (its `--mcap`) instead of running the twin:
    /// a new tolerance spec on a long run, at no cost. Give the same `--condition-s` (and
    /// `--load-state`).
    #[arg(long, value_name = "RUN.mcap", conflicts_with_all = ["scene", "sets", "mcap"])]
    pub compare_log: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
struct InputRow {
    kind: &'static str,
    value: f64,
    trace_time_s: f64,
    twin_time_s: f64,
}

#[derive(Debug, Serialize)]
struct TwinRun {
    sim_s: f64,
    /// Absent when an earlier run's log was judged (`--compare-log`).
    wall_s: Option<f64>,
    real_time_factor: Option<f64>,
    samples_expected: u64,
    samples_received: BTreeMap<&'static str, usize>,
}

/// The judgement of a run, as `--report` writes it.
#[derive(Debug, Serialize)]
pub struct Report {
    trace: String,
    trace_kind: &'static str,
    scene: String,
    scene_source: String,
    /// The twin's tier (`--tier`, the reference by default); absent when an earlier run's
    /// log was judged.
    #[serde(skip_serializing_if = "Option::is_none")]
    tier: Option<&'static str>,
    tolerance: String,
    /// The twin's run log: the one written (`--mcap`) or judged (`--compare-log`).
    twin_log: Option<String>,
    /// The checkpoint the twin started from, and its sim time (0 for a new bed).
    start_state: Option<String>,
    start_time_s: f64,
    conditioning_s: f64,
    trace_start_s: f64,
    trace_end_s: f64,
    twin: TwinRun,
    inputs: Vec<InputRow>,
    #[serde(flatten)]
    comparison: Comparison,
}

/// The scene the twin runs, and where it came from.
fn resolve_scene(args: &HilArgs, trace: &Trace) -> Result<(Scene, String), BridgeError> {
    let sets = &args.scene.sets;
    if let Some(p) = &args.scene.scene {
        return Ok((
            load_scene(Some(p), sets)?,
            format!("--scene {}", p.display()),
        ));
    }
    match &trace.scene {
        TraceScene::Resolved(scene) => Ok((
            scene.with_overrides(&parse_overrides(sets)?)?,
            "the run log's resolved scene".into(),
        )),
        TraceScene::File(p) => {
            // As written (from the repository root), else beside the trace's folder.
            let beside = trace
                .path
                .parent()
                .and_then(Path::parent)
                .map(|d| d.join(p));
            let found = std::iter::once(p.clone())
                .chain(beside)
                .find(|c| c.exists())
                .ok_or_else(|| BridgeError::File {
                    path: trace.path.clone(),
                    reason: format!(
                        "the trace names scene {}, which is not there (give --scene)",
                        p.display()
                    ),
                })?;
            Ok((
                load_scene(Some(&found), sets)?,
                format!("the trace's metadata: {}", p.display()),
            ))
        }
        TraceScene::Unnamed => Ok((load_scene(None, sets)?, "the default (paper) scene".into())),
    }
}

/// The trace's inputs as the twin gets them: the setting in force at the trace's start from
/// the twin's start (`start_time_s`: conditioning), every later input `start_time_s +
/// conditioning_s` after its trace time.
fn setpoint_plan(trace: &Trace, start_time_s: f64, conditioning_s: f64) -> Vec<InputRow> {
    let eps = 1e-12;
    let mut plan = Vec::new();
    for kind in [SetpointKind::Speed, SetpointKind::Load] {
        let first = trace
            .inputs
            .iter()
            .rfind(|i| i.kind == kind && i.time_s <= trace.start_s + eps);
        if let Some(i) = first {
            plan.push(InputRow {
                kind: kind.name(),
                value: i.value,
                trace_time_s: i.time_s,
                twin_time_s: start_time_s,
            });
        }
    }
    for i in trace
        .inputs
        .iter()
        .filter(|i| i.time_s > trace.start_s + eps && i.time_s < trace.end_s)
    {
        plan.push(InputRow {
            kind: i.kind.name(),
            value: i.value,
            trace_time_s: i.time_s,
            twin_time_s: start_time_s + conditioning_s + (i.time_s - trace.start_s),
        });
    }
    plan
}

/// The twin's samples (at sample centres, twin time) on the trace's clock: shifted by
/// `offset_s` (the twin's start and its conditioning); samples outside the trace's span
/// dropped.
fn on_trace_clock(
    twin: BTreeMap<Quantity, Series>,
    offset_s: f64,
    trace: &Trace,
) -> BTreeMap<Quantity, Series> {
    twin.into_iter()
        .map(|(q, s)| {
            let mut pairs: Vec<(f64, f64)> = s
                .time_s
                .iter()
                .zip(&s.value)
                .map(|(t, v)| (t - offset_s + trace.start_s, *v))
                .filter(|(t, _)| *t >= trace.start_s - 1e-12 && *t <= trace.end_s)
                .collect();
            pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut out = Series::default();
            for (t, v) in pairs {
                out.push(t, v);
            }
            (q, out)
        })
        .collect()
}

/// Runs the twin over ROS 2 under the trace's inputs: its samples at sample centres, and
/// the wall time.
fn run_twin(
    args: &HilArgs,
    scene: &Scene,
    tier: &str,
    inputs: &[InputRow],
    duration_s: f64,
    stop: crate::stop::Stop,
    progress: &mut dyn FnMut(SimProgress),
) -> Result<(BTreeMap<Quantity, Series>, f64), BridgeError> {
    let scene_file =
        std::env::temp_dir().join(format!("sheartwin-hil-{}.toml", std::process::id()));
    let scene_toml = toml::to_string(scene)
        .map_err(|e| BridgeError::Usage(format!("scene does not serialise to TOML: {e}")))?;
    std::fs::write(&scene_file, scene_toml).map_err(|e| BridgeError::io(&scene_file, e))?;
    let plan = rig::RigPlan {
        scene_file: scene_file.clone(),
        namespace: args.namespace.clone(),
        duration_s,
        setpoints: inputs
            .iter()
            .map(|i| {
                let kind = if i.kind == SetpointKind::Speed.name() {
                    SetpointKind::Speed
                } else {
                    SetpointKind::Load
                };
                (kind, i.value, i.twin_time_s)
            })
            .collect(),
        mcap: args.mcap.clone(),
        load_state: args.scene.load_state.clone(),
        tier: tier.to_string(),
        calibration: args.scene.tier.calibration.clone(),
    };
    let record = rig::drive(&plan, stop, progress);
    // On every way out of the run: its result, an error, a signal.
    let _ = std::fs::remove_file(&scene_file);
    let mut record = record?;
    // Stamps are sample ends.
    let half = 0.5 * scene.measure.sample_s;
    for s in record.series.values_mut() {
        for t in &mut s.time_s {
            *t -= half;
        }
    }
    Ok((record.series, record.wall_s))
}

/// `--compare-log`: the judged log's samples (twin clock, centres) span the twin's run of the
/// trace, from its start and conditioning on for the trace's span, to half a sample; else it
/// is the log of another run, or of other arguments.
fn covers(
    log: &Path,
    twin: &BTreeMap<Quantity, Series>,
    start_time_s: f64,
    conditioning_s: f64,
    trace: &Trace,
) -> Result<(), BridgeError> {
    let offset_s = start_time_s + conditioning_s;
    let times = twin
        .get(&Quantity::TroughSpeed)
        .map_or(&[][..], |s| s.time_s.as_slice());
    let half = 0.5 * trace.sample_period_s;
    let slack = half + 1e-9;
    let (want_from, want_to) = (offset_s, offset_s + (trace.end_s - trace.start_s));
    match (times.first(), times.last()) {
        (Some(first), Some(last))
            if first - half <= want_from + slack && last + half >= want_to - slack =>
        {
            Ok(())
        }
        (first, last) => Err(BridgeError::Usage(format!(
            "--compare-log {}: does not match the trace: its samples cover twin time {} s, the trace needs {} to {} s (start {} s + conditioning {} s + the trace's {} s); give the --condition-s and --load-state of the run it logged, or its own trace",
            log.display(),
            match (first, last) {
                (Some(a), Some(b)) => format!("{} to {}", ns(a - half), ns(b + half)),
                _ => "nothing".into(),
            },
            ns(want_from),
            ns(want_to),
            ns(start_time_s),
            ns(conditioning_s),
            ns(want_to - want_from),
        ))),
    }
}

/// Seconds rounded to the nanosecond, as the logs keep time, for messages.
fn ns(time_s: f64) -> String {
    twin::number((time_s * 1e9).round() / 1e9 + 0.0)
}

/// `--compare-log`: the judged run got every input of the trace's plan, each at its twin time
/// (to within `within_s`, a sample), as its log records the setpoints it received.
fn driven_by(
    log: &Path,
    logged: &[trace::Input],
    plan: &[InputRow],
    within_s: f64,
) -> Result<(), BridgeError> {
    for row in plan {
        let found = logged.iter().any(|i| {
            i.kind.name() == row.kind
                && i.value == row.value
                && (i.time_s - row.twin_time_s).abs() <= within_s
        });
        if !found {
            return Err(BridgeError::Usage(format!(
                "--compare-log {}: not a run of this trace: it has no {} setpoint {} at twin time {} s (the trace's input at {} s); give the --condition-s and --load-state of the run it logged, or its own trace",
                log.display(),
                row.kind,
                twin::number(row.value),
                ns(row.twin_time_s),
                ns(row.trace_time_s)
            )));
        }
    }
    Ok(())
}

/// A comparison that judged no channel, when that is the inputs' doing (exit 2): the spec's
/// channels have too few trace samples in every hold after settling and too few effective
/// samples in every window, or the judged log (`--compare-log`) has too few. A live twin that
/// sent too little is a failure instead.
fn nothing_to_judge(
    comparison: &Comparison,
    tolerance: &Tolerance,
    compare_log: Option<&Path>,
) -> Result<(), BridgeError> {
    if comparison
        .channels
        .values()
        .any(|v| v.verdict != "not judged")
    {
        return Ok(());
    }
    let enough = |w: Option<compare::WindowStats>| {
        w.is_some_and(|w| w.effective_samples >= tolerance.window_effective_samples)
    };
    let has = |hold: fn(&compare::SegmentChannel) -> bool,
               window: &dyn Fn(&compare::Window) -> bool| {
        tolerance.channels.keys().any(|q| {
            comparison
                .segments
                .iter()
                .filter_map(|s| s.channels.get(q.key()))
                .any(hold)
                || comparison
                    .windows
                    .get(q.key())
                    .is_some_and(|ws| ws.iter().any(window))
        })
    };
    if !has(|c| c.trace.is_some(), &|w| enough(w.trace)) {
        return Err(BridgeError::Usage(format!(
            "nothing to judge: no channel that the tolerance ({}) lists has two trace samples in any hold after its settle_s, nor {} effective trace samples in the span of any ramp (window_effective_samples)",
            tolerance.source,
            twin::number(tolerance.window_effective_samples)
        )));
    }
    match compare_log {
        Some(log) if !has(|c| c.twin.is_some(), &|w| enough(w.twin)) => {
            Err(BridgeError::Usage(format!(
                "--compare-log {}: nothing to judge: it has fewer than two samples in every hold of the trace, and too few effective samples in every ramp, on the channels the tolerance lists",
                log.display()
            )))
        }
        _ => Ok(()),
    }
}

/// Runs the twin under the trace's inputs (or reads an earlier run, `--compare-log`) and
/// judges it; writes `--report` and `--plot`. `note` gets a line on what is about to run
/// before the twin starts, `progress` how far the twin has run. A failed verdict is a report too: see [`Report::verdict_error`].
/// A signal while the twin runs stops it (its log finished) and gives no verdict:
/// [`BridgeError::Interrupted`].
pub fn run(
    args: &HilArgs,
    note: &mut dyn FnMut(&str),
    progress: &mut dyn FnMut(SimProgress),
) -> Result<Report, BridgeError> {
    let stop = crate::stop::install()?;
    crate::ros::check_namespace(&args.namespace)?;
    let outputs = crate::outputs::given(&[
        ("--report", args.report.as_deref()),
        ("--plot", args.plot.as_deref()),
        ("--mcap", args.mcap.as_deref()),
    ]);
    let mut inputs = args.scene.inputs();
    inputs.extend(crate::outputs::given(&[
        ("--trace", Some(args.trace.as_path())),
        ("--tolerance", args.tolerance.as_deref()),
        ("--compare-log", args.compare_log.as_deref()),
    ]));
    crate::outputs::check(&outputs, &inputs)?;
    let trace = Trace::read(&args.trace)?;
    let tolerance = match &args.tolerance {
        Some(p) => Tolerance::read(p)?,
        None => {
            let beside = Tolerance::beside(&args.trace);
            if beside.exists() {
                Tolerance::read(&beside)?
            } else {
                Tolerance::within_spread()
            }
        }
    };
    let earlier = args.compare_log.as_deref().map(Trace::read).transpose()?;
    let (scene, scene_source) = match &earlier {
        Some(Trace {
            scene: TraceScene::Resolved(scene),
            ..
        }) => (
            scene.as_ref().clone(),
            "the judged run log's resolved scene".to_string(),
        ),
        Some(_) => {
            return Err(BridgeError::Usage(
                "--compare-log: not a run log of the twin (no `sheartwin` metadata)".into(),
            ))
        }
        None => resolve_scene(args, &trace)?,
    };
    let conditioning_s = args.condition_s.or(trace.conditioning_s).unwrap_or(0.0);
    if !(conditioning_s.is_finite() && (0.0..=100.0).contains(&conditioning_s)) {
        return Err(BridgeError::Usage(format!(
            "--condition-s {conditioning_s}: must be in [0, 100] s"
        )));
    }
    // A checkpoint, and a tier other than the reference, are checked against the scene
    // here, before any DDS starts (the reference's bed is packed once, by the node).
    let asked = args.scene.tier.tier.unwrap_or(TierName::Reference);
    let (start_time_s, tier) =
        if args.scene.load_state.is_some() || (earlier.is_none() && asked != TierName::Reference) {
            let (engine, choice) = args.scene.engine(&scene, TierName::Reference)?;
            (engine.time_s(), choice.name())
        } else {
            (0.0, TierName::Reference.name())
        };
    let inputs = setpoint_plan(&trace, start_time_s, conditioning_s);
    let duration_s = conditioning_s + (trace.end_s - trace.start_s);
    let pieces = compare::pieces(&trace, &tolerance);
    let ramps = pieces
        .iter()
        .filter(|p| p.kind == compare::Piece::RAMP)
        .count();
    note(&format!(
        "sheartwin hil: trace {} ({}, {} holds{}, {:.3} s), scene `{}` from {scene_source}, tier {tier}, conditioning {conditioning_s} s, tolerance {}",
        args.trace.display(),
        if trace.is_run_log { "a run log" } else { "imported" },
        pieces.len() - ramps,
        match ramps {
            0 => String::new(),
            1 => " and a ramp judged in windows".into(),
            n => format!(" and {n} ramps judged in windows"),
        },
        trace.end_s - trace.start_s,
        scene.name,
        tolerance.source
    ));
    let (twin, wall_s) = match earlier {
        Some(t) => {
            let log = args.compare_log.as_deref().unwrap_or(Path::new(""));
            covers(log, &t.series, start_time_s, conditioning_s, &trace)?;
            driven_by(log, &t.inputs, &inputs, trace.sample_period_s)?;
            (t.series, None)
        }
        None => {
            if let Some(signal) = stop.signal() {
                return Err(BridgeError::Interrupted {
                    signal,
                    what: "before the twin started; no verdict".into(),
                });
            }
            let (series, wall_s) =
                run_twin(args, &scene, tier, &inputs, duration_s, stop, progress)?;
            (series, Some(wall_s))
        }
    };
    let samples_received = twin
        .iter()
        .map(|(q, s)| (q.key(), s.time_s.len()))
        .collect();
    let twin = on_trace_clock(twin, start_time_s + conditioning_s, &trace);
    let comparison = compare::compare(&trace, &twin, &tolerance);
    nothing_to_judge(&comparison, &tolerance, args.compare_log.as_deref())?;
    let run = TwinRun {
        sim_s: duration_s,
        wall_s,
        real_time_factor: wall_s.map(|w| duration_s / w.max(1e-9)),
        samples_expected: (duration_s / scene.measure.sample_s).round() as u64,
        samples_received,
    };
    let report = Report {
        trace: args.trace.display().to_string(),
        trace_kind: if trace.is_run_log {
            "run log"
        } else {
            "imported"
        },
        scene: scene.name.clone(),
        scene_source,
        tier: wall_s.is_some().then_some(tier),
        tolerance: tolerance.source.clone(),
        twin_log: args
            .compare_log
            .as_ref()
            .or(args.mcap.as_ref())
            .map(|p| p.display().to_string()),
        start_state: args
            .scene
            .load_state
            .as_ref()
            .map(|p| p.display().to_string()),
        start_time_s,
        conditioning_s,
        trace_start_s: trace.start_s,
        trace_end_s: trace.end_s,
        twin: run,
        inputs,
        comparison,
    };
    if let Some(p) = &args.report {
        let text = serde_json::to_string_pretty(&report)
            .map_err(|e| BridgeError::Usage(format!("report: {e}")))?;
        std::fs::write(p, text + "\n").map_err(|e| BridgeError::io(p, e))?;
    }
    if let Some(p) = &args.plot {
        let title = format!(
            "{} vs twin (scene {}): {}",
            args.trace.file_name().unwrap_or_default().to_string_lossy(),
            scene.name,
            report.comparison.verdict
        );
        plot::draw(p, &title, &trace, &twin, &report.comparison)?;
    }
    Ok(report)
}

/// Where a channel failed: `segments [..]`, `windows [..]`, `curve bins [..]`, `lags [..]`.
fn failed_where(v: &compare::ChannelVerdict) -> String {
    let mut parts = Vec::new();
    if !v.failed_segments.is_empty() {
        parts.push(format!("segments {:?}", v.failed_segments));
    }
    if !v.failed_windows.is_empty() {
        parts.push(format!("windows {:?}", v.failed_windows));
    }
    if !v.failed_bins.is_empty() {
        parts.push(format!("curve bins {:?}", v.failed_bins));
    }
    if !v.failed_lags.is_empty() {
        parts.push(format!("lags {:?}", v.failed_lags));
    }
    parts.join(", ")
}

impl Report {
    /// The failed verdict as an error (exit status 1), or `None` when the run passed.
    pub fn verdict_error(&self) -> Option<BridgeError> {
        let comparison = &self.comparison;
        if comparison.verdict == "pass" {
            return None;
        }
        let failed: Vec<String> = comparison
            .channels
            .iter()
            .filter(|(_, v)| v.verdict == "fail")
            .map(|(k, v)| format!("{k} ({})", failed_where(v)))
            .collect();
        Some(BridgeError::Verdict(if failed.is_empty() {
            "hil: FAIL: no channel could be judged".into()
        } else {
            format!("hil: FAIL: {}", failed.join(", "))
        }))
    }

    /// Channel by channel, samples lost, the verdict and the speed: the lines `hil` prints.
    pub fn summary_lines(&self) -> Vec<String> {
        let r = self;
        let mut lines = Vec::new();
        for (key, v) in &r.comparison.channels {
            let worst = match (v.max_abs_error, v.max_relative_error) {
                (Some(a), Some(rel)) => {
                    format!("max |error| {a:.3e} {} ({:.1} %)", v.unit, 100.0 * rel)
                }
                (Some(a), None) => format!("max |error| {a:.3e} {}", v.unit),
                _ => "no data".into(),
            };
            let exact = if v.exact { ", exact" } else { "" };
            let failed = if v.verdict == "fail" {
                format!(", failed in {}", failed_where(v))
            } else {
                String::new()
            };
            let compared = if v.comparisons.iter().any(|c| *c != "holds") {
                format!(" (by {})", v.comparisons.join(", "))
            } else {
                String::new()
            };
            // The lag on each ramp where the deviations from the curves correlate.
            let lags: String = r
                .comparison
                .lags
                .get(key)
                .into_iter()
                .flatten()
                .filter_map(|l| {
                    let e = l.estimate?;
                    Some(format!(
                        ", lag {:.2e} +- {:.1e} s (ramp {})",
                        e.lag_s, e.uncertainty_s, l.piece
                    ))
                })
                .collect();
            lines.push(format!(
                "  {key:<24} {:<10} {worst}{exact}{compared}{lags}{failed}",
                v.verdict
            ));
        }
        for w in &r.comparison.warnings {
            lines.push(format!("sheartwin hil: warning: {w}"));
        }
        let missing: Vec<String> = r
            .twin
            .samples_received
            .iter()
            .filter(|(_, n)| (**n as u64) < r.twin.samples_expected)
            .map(|(k, n)| format!("{k} {n}/{}", r.twin.samples_expected))
            .collect();
        if !missing.is_empty() {
            let lost = if r.twin.wall_s.is_some() {
                "samples lost over ROS 2"
            } else {
                "samples missing from the judged log"
            };
            lines.push(format!(
                "sheartwin hil: warning: {lost}: {}",
                missing.join(", ")
            ));
        }
        let speed = match (r.twin.real_time_factor, r.twin.wall_s) {
            (Some(f), Some(w)) => format!(
                "real-time factor {f:.3e} ({:.3} s sim in {w:.1} s wall)",
                r.twin.sim_s
            ),
            _ => "an earlier run judged (no real-time factor)".into(),
        };
        lines.push(format!(
            "sheartwin hil: verdict {}; twin followed every input: {}; {speed}",
            r.comparison.verdict.to_uppercase(),
            if r.comparison.followed_inputs {
                "yes"
            } else {
                "NO"
            },
        ));
        lines
    }
}
