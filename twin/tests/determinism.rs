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
fn the_seed_changes_the_run() {
    let (a, _) = run(2, "small.toml", &[], 200);
    let (b, _) = run(2, "small.toml", &["seed=4"], 200);
    assert_ne!(a.beads, b.beads);
}
