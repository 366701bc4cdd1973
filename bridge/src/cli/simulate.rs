//! `sheartwin simulate`: an offline run of any tier (no ROS), the particle simulation by
//! default.

use std::path::PathBuf;

use clap::Args;
use twin::engine::Summary;

use super::progress::{SimBar, SHOW_AFTER};
use bridge::progress::SimProgress;
use bridge::scene_file::SceneArgs;
use bridge::tiers::TierName;
use bridge::BridgeError;

#[derive(Args)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Simulated time to run, seconds.
    #[arg(long, default_value_t = 0.01)]
    pub sim_time: f64,
    /// Write the JSON summary here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write a checkpoint at the end of the run.
    #[arg(long)]
    pub save_state: Option<PathBuf>,
    /// Print every data-acquisition sample (the apparatus's channels).
    #[arg(long)]
    pub print_samples: bool,
}

/// Runs the simulation. A signal stops it between periods: what ran is summarised and
/// written as asked, and the result is [`BridgeError::Interrupted`].
pub fn run(args: SimulateArgs) -> Result<(), BridgeError> {
    let stop = bridge::stop::install()?;
    let scene = args.scene.scene()?;
    bridge::scene_file::check_sim_time("--sim-time", args.sim_time)?;
    let outputs = bridge::outputs::given(&[
        ("--json", args.json.as_deref()),
        ("--save-state", args.save_state.as_deref()),
    ]);
    bridge::outputs::check(&outputs, &args.scene.inputs())?;
    let (mut engine, choice) = args.scene.engine(&scene, TierName::Reference)?;
    let steps = bridge::scene_file::periods_in("--sim-time", args.sim_time, engine.period_s())?;
    eprintln!(
        "{}; {}: {} periods of {:e} s",
        twin::engine::describe(engine.as_ref()),
        choice.describe(),
        steps,
        engine.period_s()
    );
    let period_s = engine.period_s();
    let total_s = steps as f64 * period_s;
    let bar = SimBar::new("simulate", SHOW_AFTER);
    if args.print_samples {
        println!(
            "{:>10} {:>8} {:>10} {:>11} {:>11} {:>11} {:>11} {:>9} {:>9}",
            "time_s",
            "speed",
            "film_mm",
            "bot_sig_Pa",
            "bot_tau_Pa",
            "lid_sig_Pa",
            "lid_tau_Pa",
            "load_N",
            "torque_Nm"
        );
    }
    let tick = (steps / 200).max(1);
    let mut ran = 0;
    let mut interrupted = stop.signal();
    // In the engine's own context, so no step pays for a hand-over between threads.
    engine.within(&mut |engine| while ran < steps && interrupted.is_none() {
        if let Some(s) = engine.step() {
            if args.print_samples {
                bar.suspend(|| {
                    println!(
                        "{:>10.4} {:>8.3} {:>10.4} {:>11.1} {:>11.1} {:>11.1} {:>11.1} {:>9.2} {:>9.4}",
                        s.time_s,
                        s.trough_speed_m_s,
                        s.film_thickness_m * 1e3,
                        s.bottom.normal_pa,
                        s.bottom.shear_pa,
                        s.top.normal_pa,
                        s.top.shear_pa,
                        s.supporting_load_n,
                        s.frictional_torque_n_m
                    )
                });
            }
        }
        if ran % tick == 0 {
            bar.set(SimProgress::of_one(ran as f64 * period_s, total_s));
        }
        ran += 1;
        interrupted = stop.signal();
    });
    bar.finish();
    let summary = engine.summary();
    match &summary {
        Summary::Particles(summary) => {
            eprintln!(
            "{:.3e} particle-steps/s, real-time factor {:.2e}; film {:.4} mm; stresses bottom {:.0}/{:.0} Pa, lid {:.0}/{:.0} Pa; overlap mean {:.4} % max {:.3} % of D",
            summary.particle_steps_per_s,
            summary.real_time_factor,
            summary.film_thickness_m.mean * 1e3,
            summary.normal_stress_pa.bottom.mean,
            summary.shear_stress_pa.bottom.mean,
            summary.normal_stress_pa.top.mean,
            summary.shear_stress_pa.top.mean,
            100.0 * summary.overlap.mean_fraction_of_d,
            100.0 * summary.overlap.max_fraction_of_d
        );
            let c = &summary.solver.convergence;
            eprintln!(
                "solver: {:.1} % of steps at the sweep cap, {:.1} sweeps a step; after the solve, of the speed scale (largest per step / RMS): normal {:.1e} / {:.1e}, slip {:.1e} / {:.1e}, cone {:.1e}; contacts that keep the sweeps going: {:.1} % normal, {:.1} % slip",
                100.0 * c.at_sweep_cap_fraction,
                c.mean_sweeps,
                c.normal.mean_max,
                c.normal.rms,
                c.slip.mean_max,
                c.slip.rms,
                c.cone.mean_max,
                100.0 * c.normal.over_tolerance_fraction,
                100.0 * c.slip.over_tolerance_fraction
            );
        }
        Summary::Model(summary) => {
            let c = &summary.channels;
            eprintln!(
                "real-time factor {:.3e}; film {:.4} mm; stresses bottom {:.0}/{:.0} Pa, lid {:.0}/{:.0} Pa",
                summary.real_time_factor,
                c.film_thickness_m.mean * 1e3,
                c.normal_stress_pa.bottom.mean,
                c.shear_stress_pa.bottom.mean,
                c.normal_stress_pa.top.mean,
                c.shear_stress_pa.top.mean
            );
        }
    }
    for w in summary.warnings() {
        eprintln!("warning: {w}");
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&summary).expect("summary serialises");
        std::fs::write(path, text).map_err(|e| BridgeError::io(path, e))?;
    }
    if let Some(path) = &args.save_state {
        bridge::scene_file::save_checkpoint(engine.as_ref(), path)?;
    }
    match interrupted {
        None => Ok(()),
        Some(signal) => {
            let written: Vec<String> = outputs
                .iter()
                .map(|(flag, p)| format!("{flag} {}", p.display()))
                .collect();
            Err(BridgeError::Interrupted {
                signal,
                what: format!(
                    "stopped after {ran} of {steps} periods (sim time {} s){}",
                    twin::number(engine.time_s()),
                    if written.is_empty() {
                        String::new()
                    } else {
                        format!("; {} hold what ran", written.join(" and "))
                    }
                ),
            })
        }
    }
}
