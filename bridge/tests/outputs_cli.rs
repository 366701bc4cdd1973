//! Outputs are checked before any work: an output that is one of the command's inputs (as a
//! file, whatever its spelling) is refused and the input left as it was; a file in a
//! directory that does not exist is refused before the simulation runs, and nothing is
//! created (exit status 2 each time).

mod common;

use common::{assert_refused, path_str, repo, scratch, sheartwin};

#[test]
fn an_output_that_is_an_input_is_refused_and_the_input_kept() {
    let csv = scratch("outputs", "lab.csv");
    std::fs::copy(repo().join("recordings/traceA_speed_steps.csv"), &csv).unwrap();
    let before = std::fs::read(&csv).unwrap();
    let dotted = csv.parent().unwrap().join(".").join("lab.csv");
    assert_refused(
        &sheartwin(&["import", path_str(&csv), "--out", path_str(&dotted)]),
        &["refusing to overwrite"],
    );
    assert_eq!(std::fs::read(&csv).unwrap(), before, "the CSV changed");

    let scene = scratch("outputs", "my.toml");
    std::fs::copy(repo().join("scenes/small.toml"), &scene).unwrap();
    let before = std::fs::read(&scene).unwrap();
    assert_refused(
        &sheartwin(&[
            "record",
            "--scene",
            path_str(&scene),
            "--sim-time",
            "0.001",
            "--mcap",
            path_str(&scene),
        ]),
        &["--mcap", "is the input --scene", "refusing to overwrite"],
    );
    assert_eq!(std::fs::read(&scene).unwrap(), before, "the scene changed");

    let log = scratch("outputs", "h.mcap");
    std::fs::write(&log, b"not even an mcap").unwrap();
    let again = log.parent().unwrap().join(".").join("h.mcap");
    assert_refused(
        &sheartwin(&["recover", path_str(&log), "--out", path_str(&again)]),
        &["refusing to overwrite"],
    );
    assert_eq!(std::fs::read(&log).unwrap(), b"not even an mcap");
}

#[test]
fn a_missing_output_directory_is_refused_before_the_work() {
    let dir = scratch("outputs", "nodir");
    let _ = std::fs::remove_dir_all(&dir);
    let state = dir.join("s.json");
    // A thousand seconds of the paper scene would take days: refused first.
    assert_refused(
        &sheartwin(&[
            "simulate",
            "--sim-time",
            "1000",
            "--save-state",
            path_str(&state),
        ]),
        &["--save-state", "does not exist"],
    );
    let mcap = dir.join("sub/r.mcap");
    assert_refused(
        &sheartwin(&[
            "record",
            "--scene",
            "scenes/small.toml",
            "--sim-time",
            "0.001",
            "--mcap",
            path_str(&mcap),
        ]),
        &["--mcap", "does not exist"],
    );
    assert!(!dir.exists(), "a directory was created");
}
