//! Same scene and seed give the same numbers whatever the thread count, bit for bit.

mod common;

use common::*;
use twin::Twin;

fn run(
    threads: usize,
    file: &str,
    sets: &[&str],
    steps: u64,
) -> (twin::TwinState, serde_json::Value) {
    let s = scene(file, sets);
    let mut twin = Twin::new(&s).unwrap();
    twin.set_threads(threads).unwrap();
    outcome(twin, steps)
}

/// The state and the summary (timings left out) after `steps` more steps.
fn outcome(mut twin: Twin, steps: u64) -> (twin::TwinState, serde_json::Value) {
    let samples = twin.advance(steps);
    let mut summary = serde_json::to_value(twin.summary()).unwrap();
    // Everything but the timing fields must agree.
    for key in [
        "wall_time_s",
        "particle_steps_per_s",
        "real_time_factor",
        "stage_times",
    ] {
        summary.as_object_mut().unwrap().remove(key);
    }
    summary["samples"] = serde_json::to_value(samples).unwrap();
    (twin.state(), summary)
}

#[test]
fn one_and_two_threads_give_identical_results() {
    // The small sheared cell with every effect on (servo lid), and the inertial lid.
    for sets in [
        &[][..],
        &[
            "effects.floating_lid.mode=\"inertial\"",
            "effects.radial_speed_gradient=true",
        ][..],
    ] {
        let (state1, summary1) = run(1, "small.toml", sets, 3000);
        let (state2, summary2) = run(2, "small.toml", sets, 3000);
        assert_eq!(
            state1, state2,
            "bead states differ between 1 and 2 threads ({sets:?})"
        );
        assert_eq!(
            summary1, summary2,
            "summaries differ between 1 and 2 threads ({sets:?})"
        );
    }
}

#[test]
fn the_paper_scene_is_identical_on_one_two_and_three_threads() {
    // Big enough for the parallel solve (thousands of contacts per step); three threads
    // split each parity's slabs unevenly.
    let (state1, summary1) = run(1, "paper.toml", &[], 300);
    let (state2, summary2) = run(2, "paper.toml", &[], 300);
    let (state3, summary3) = run(3, "paper.toml", &[], 300);
    assert!(summary1["solver"]["contacts_per_bead"].as_f64().unwrap() * 5315.0 > 4000.0);
    assert_eq!(state1, state2, "bead states differ between 1 and 2 threads");
    assert_eq!(summary1, summary2);
    assert_eq!(state1, state3, "bead states differ between 1 and 3 threads");
    assert_eq!(summary1, summary3);
}

#[test]
fn chained_impacts_are_identical_on_one_and_three_threads() {
    // Further restitution rounds are further passes of the team, in the same order.
    let sets = ["contact.restitution_rounds=4"];
    let (state1, summary1) = run(1, "paper.toml", &sets, 300);
    let (state3, summary3) = run(3, "paper.toml", &sets, 300);
    assert_eq!(state1, state3, "bead states differ between 1 and 3 threads");
    assert_eq!(summary1, summary3);
}

#[test]
fn the_sheared_paper_bed_under_its_lid_is_identical_on_one_and_two_threads() {
    // From the pre-sheared checkpoint: thousands of contacts, hundreds of them with the
    // inertial lid, which one thread of the parallel solve sweeps while the other waits.
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/paper_step2us_presheared_0.25s.json"
    );
    let file: twin::engine::CheckpointFile =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let checkpoint = file.into_checkpoint();
    let s = scene("paper.toml", &["measure.warmup_s=0"]);
    let runs: Vec<_> = [1, 2]
        .into_iter()
        .map(|threads| {
            let mut twin = Twin::from_checkpoint(&s, &checkpoint).unwrap();
            twin.set_threads(threads).unwrap();
            outcome(twin, 200)
        })
        .collect();
    assert!(runs[0].1["solver"]["contacts_per_bead"].as_f64().unwrap() * 5315.0 > 4000.0);
    assert_eq!(
        runs[0].0, runs[1].0,
        "bead states differ between 1 and 2 threads"
    );
    assert_eq!(runs[0].1, runs[1].1);
}

#[test]
fn the_seed_changes_the_run() {
    let (a, _) = run(2, "small.toml", &[], 200);
    let (b, _) = run(2, "small.toml", &["seed=4"], 200);
    assert_ne!(a.beads, b.beads);
}
