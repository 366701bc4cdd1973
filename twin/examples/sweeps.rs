//! The contact conditions after the solve against the sweep cap (issue 11, item 2): from a
//! checkpoint, runs the same stretch once per cap and prints, per cap, the share of steps
//! at the cap, the mean sweeps, the residuals of the normal and friction conditions
//! (fractions of the flow's speed scale; `over`: share of contacts above the solver
//! tolerance) and the wall stresses.
//!
//! `cargo run --release -p sheartwin-twin --example sweeps -- SCENE.toml STATE.json STEPS
//! CAPS [KEY=VALUE ...]`, CAPS e.g. `16,32,64,128`; e.g. the paper scene from the
//! pre-sheared checkpoint at 2 us:
//! `... -- scenes/paper.toml docs/paper_step2us_presheared_0.25s.json 5000 16,32,64,128
//! time.step_s=2e-6`

use twin::engine::{CheckpointFile, Payload};
use twin::scene::Override;
use twin::{Scene, Twin};

/// Steps after the restore that rebuild the warm-start memory a checkpoint lacks: left out
/// of every figure.
const SETTLE_STEPS: u64 = 20;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [file, state, steps, caps, sets @ ..] = args.as_slice() else {
        return Err("usage: sweeps SCENE.toml STATE.json STEPS CAPS [KEY=VALUE ...]".into());
    };
    let steps: u64 = steps.parse()?;
    let caps = caps
        .split(',')
        .map(str::parse)
        .collect::<Result<Vec<u32>, _>>()?;
    let checkpoint: CheckpointFile = serde_json::from_str(&std::fs::read_to_string(state)?)?;
    let Payload::Particles(state) = checkpoint.into_checkpoint().payload else {
        return Err(format!("{}: not a particle checkpoint", args[1]).into());
    };
    let base = Scene::from_toml(&std::fs::read_to_string(file)?)?;
    let sets: Vec<Override> = sets.iter().map(|s| s.parse()).collect::<Result<_, _>>()?;
    let scene = base.with_overrides(&sets)?;
    let warmup = format!(
        "measure.warmup_s={:e}",
        SETTLE_STEPS as f64 * scene.time.step_s
    );
    println!(
        "{} steps of {:e} s after {SETTLE_STEPS}; residuals: mean over measured steps of the \
         step's largest (max), RMS over contacts (rms), share of contacts above the tolerance \
         (over), all / speed scale",
        steps, scene.time.step_s
    );
    println!(
        "{:>4} {:>6} {:>6} | {:>9} {:>9} {:>6} | {:>9} {:>9} {:>6} | {:>9} | {:>8} {:>8} {:>8} {:>8} {:>7}",
        "cap", "at_cap", "sweeps", "n_max", "n_rms", "n_over", "s_max", "s_rms", "s_over",
        "cone_max", "lid_sig", "lid_tau", "bot_sig", "bot_tau", "film_mm"
    );
    for cap in caps {
        let cap_set: Override = format!("contact.solver_iterations={cap}").parse()?;
        let scene = scene.with_overrides(&[cap_set, warmup.parse()?])?;
        let mut t = Twin::from_state(&scene, &state)?;
        t.advance(SETTLE_STEPS);
        let before = t.convergence();
        t.advance(steps);
        let r = t.convergence().since(&before).report();
        let s = t.summary();
        println!(
            "{cap:>4} {:>6.3} {:>6.2} | {:>9.3e} {:>9.3e} {:>6.3} | {:>9.3e} {:>9.3e} {:>6.3} | {:>9.1e} | {:>8.0} {:>8.0} {:>8.0} {:>8.0} {:>7.4}",
            r.at_sweep_cap_fraction,
            r.mean_sweeps,
            r.normal.mean_max,
            r.normal.rms,
            r.normal.over_tolerance_fraction,
            r.slip.mean_max,
            r.slip.rms,
            r.slip.over_tolerance_fraction,
            r.cone.mean_max,
            s.normal_stress_pa.top.mean,
            s.shear_stress_pa.top.mean,
            s.normal_stress_pa.bottom.mean,
            s.shear_stress_pa.bottom.mean,
            1e3 * s.film_thickness_m.mean
        );
        println!(
            "{:>21} +- {:.0} {:.0} {:.0} {:.0} Pa (standard errors of the stresses)",
            "",
            s.normal_stress_pa.top.sem,
            s.shear_stress_pa.top.sem,
            s.normal_stress_pa.bottom.sem,
            s.shear_stress_pa.bottom.sem
        );
    }
    Ok(())
}
