//! Checkpoints: a twin's own state restores exactly; a corrupted one is refused with a
//! reason, never trusted.

use glam::DVec3;
use twin::{Scene, Twin, TwinError, TwinState};

fn small_scene() -> Scene {
    Scene::from_toml(include_str!("../../scenes/small.toml")).unwrap()
}

/// A short-run state of the small scene (servo lid, side walls).
fn saved() -> (Scene, TwinState) {
    let scene = small_scene();
    let mut twin = Twin::new(&scene).unwrap();
    twin.advance(50);
    let state = twin.state();
    (scene, state)
}

fn refusal(scene: &Scene, state: &TwinState) -> String {
    match Twin::from_state(scene, state) {
        Err(e @ TwinError::State(_)) => e.to_string(),
        Err(e) => panic!("refused, but not as a bad state: {e}"),
        Ok(_) => panic!("a corrupted checkpoint was accepted"),
    }
}

#[test]
fn a_saved_state_restores_exactly_and_goes_on_from_its_time() {
    let scene = small_scene();
    let mut straight = Twin::new(&scene).unwrap();
    straight.advance(50);
    let state = straight.state();
    assert_eq!(state.time_s, Some(straight.time_s()));
    let json = serde_json::to_string(&state).unwrap();
    let read: TwinState = serde_json::from_str(&json).unwrap();
    assert!(read == state, "the JSON round trip changed the state");
    // A restored twin has no contact history (warm starts) yet, so it is compared with
    // another restore of the same file, not with the run that wrote it.
    let mut a = Twin::from_state(&scene, &read).unwrap();
    let mut b = Twin::from_state(&scene, &read).unwrap();
    assert_eq!(a.time_s(), straight.time_s());
    a.advance(20);
    b.advance(20);
    assert!(
        a.state() == b.state(),
        "two restores of one checkpoint diverged"
    );
    assert_eq!(a.step_count(), 70);
}

#[test]
fn an_old_checkpoint_without_its_time_resumes_at_steps_times_the_step() {
    let (scene, mut state) = saved();
    state.time_s = None;
    state.step_s = None;
    let twin = Twin::from_state(&scene, &state).unwrap();
    assert_eq!(twin.step_count(), state.steps);
}

#[test]
fn under_another_step_the_sim_time_goes_on_from_the_nearest_whole_step() {
    let (scene, state) = saved();
    let coarser = scene
        .with_overrides(&["time.step_s=1e-5".parse().unwrap()])
        .unwrap();
    let twin = Twin::from_state(&coarser, &state).unwrap();
    let t = state.time_s.unwrap();
    assert_eq!(twin.step_count(), (t / 1e-5).round() as u64);
    assert!((twin.time_s() - t).abs() <= 0.5e-5);
}

#[test]
fn corrupted_checkpoints_are_refused_with_the_reason() {
    let (scene, good) = saved();
    type Corruption = Box<dyn Fn(&mut TwinState)>;
    let cases: Vec<(&str, Corruption, &str)> = vec![
        (
            "a bead far outside the cell",
            Box::new(|s| s.beads.position_m[7] = DVec3::new(1.0, 1.0, 1.0)),
            "outside",
        ),
        (
            "two coincident beads",
            Box::new(|s| s.beads.position_m[1] = s.beads.position_m[0]),
            "overlap by 100.0 %",
        ),
        (
            "a lid below the floor",
            Box::new(|s| s.lid.as_mut().unwrap().height_m = -1.0),
            "the lid is at -1 m",
        ),
        (
            "a bead count that disagrees with the arrays",
            Box::new(|s| {
                s.beads.position_m.pop();
            }),
            "bead_count is 336 but the arrays hold 335 positions",
        ),
        (
            "a repeated bead id",
            Box::new(|s| s.beads.id[3] = s.beads.id[4]),
            "each once",
        ),
        (
            "a step count near 2^64",
            Box::new(|s| {
                s.steps = u64::MAX - 3;
                s.time_s = None;
                s.step_s = None;
            }),
            "longest run",
        ),
        (
            "a sim time the stamps cannot carry",
            Box::new(|s| {
                s.steps = 2_000_000_000_000_000;
                s.time_s = None;
                s.step_s = None;
            }),
            "longest run",
        ),
        (
            "a time that disagrees with its steps",
            Box::new(|s| s.time_s = Some(1.0)),
            "not time_s = 1 s",
        ),
        (
            "a bead faster than any drive",
            Box::new(|s| s.beads.velocity_m_s[2] = DVec3::new(1e6, 0.0, 0.0)),
            "moves at 1e6 m/s",
        ),
        (
            "a NaN spin",
            Box::new(|s| s.beads.spin_rad_s[2].y = f64::NAN),
            "non-finite",
        ),
        (
            "a speed outside the setpoint range",
            Box::new(|s| s.speed_m_s = 1e300),
            "speed_m_s = 1e300",
        ),
    ];
    for (what, corrupt, says) in cases {
        let mut state = good.clone();
        corrupt(&mut state);
        let e = refusal(&scene, &state);
        assert!(e.contains(says), "{what}: {e}");
    }
}

#[test]
fn a_fixed_gap_checkpoint_must_sit_at_the_scenes_gap() {
    let scene = Scene::from_toml(
        "[cell]\nlength_m = 6e-3\nwidth_m = 6e-3\n[beads]\nsolid_fraction = 0.45\n[time]\nstep_s = 2e-6\n[effects]\nfloating_lid = false\n",
    )
    .unwrap();
    let state = Twin::new(&scene).unwrap().state();
    let same_count = scene
        .with_overrides(&[
            "cell.gap_m=4.5e-3".parse().unwrap(),
            format!("beads.count={}", scene.bead_count())
                .parse()
                .unwrap(),
        ])
        .unwrap();
    let e = refusal(&same_count, &state);
    assert!(e.contains("fixed gap is cell.gap_m = 0.0045 m"), "{e}");
}

#[test]
fn a_state_taken_after_any_step_restores() {
    // Large steps push beads across x = 0 in the overlap projection, the last stage of a
    // step; the state must still lie in the box.
    let mut scene = small_scene();
    scene.time.step_s = 5.0e-5;
    let mut twin = Twin::new(&scene).unwrap();
    for _ in 0..400 {
        twin.advance(1);
        if let Err(e) = Twin::from_state(&scene, &twin.state()) {
            panic!("after step {}: {e}", twin.step_count());
        }
    }
}
