//! `sheartwin study` end to end on a tiny study (`tests/studies/tiny.toml`: the small scene,
//! one point, two knobs, milliseconds of sim time): plan, runs, report, figures, cache hits,
//! resume after a killed run, refusals. The Slurm path is tested by tests/slurm/ on a real
//! one-node cluster.

mod common;

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{assert_refused, path_str, repo, scratch, sheartwin, stderr};

fn tiny() -> PathBuf {
    repo().join("bridge/tests/studies/tiny.toml")
}

fn study_dir(name: &str) -> PathBuf {
    let dir = scratch("study", name);
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn results(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir.join("results"))
        .map(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "json"))
                .collect()
        })
        .unwrap_or_default()
}

/// "sheartwin: N tasks run, M cached" of a study's output.
fn ran_and_cached(text: &str) -> (usize, usize) {
    let line = text
        .lines()
        .find(|l| l.contains("tasks run"))
        .unwrap_or_else(|| panic!("no task count in:\n{text}"));
    let numbers: Vec<usize> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter_map(|w| w.parse().ok())
        .collect();
    (numbers[0], numbers[1])
}

/// Starts the tiny study into `dir` one task at a time (`configure` sets the rest of the
/// command) and returns once its first result is on disk.
fn study_under_way(dir: &Path, configure: impl FnOnce(&mut Command)) -> Child {
    let mut command = Command::new(env!("CARGO_BIN_EXE_sheartwin"));
    command
        .args([
            "study",
            path_str(&tiny()),
            "--out",
            path_str(dir),
            "--jobs",
            "1",
        ])
        .stdout(Stdio::null());
    configure(&mut command);
    let child = command.spawn().unwrap();
    let started = Instant::now();
    while results(dir).is_empty() {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "no result appeared"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    child
}

/// Runs the study in `dir` again: it must run the tasks without a result and reuse the
/// `kept` ones.
fn resume_runs_only_the_rest(dir: &Path, kept: usize) {
    let resumed = sheartwin(&["study", path_str(&tiny()), "--out", path_str(dir)]);
    assert!(resumed.status.success(), "{}", stderr(&resumed));
    assert_eq!(ran_and_cached(&stderr(&resumed)), (9 - kept, kept));
}

#[test]
fn a_tiny_study_runs_reports_and_is_cached_the_second_time() {
    let dir = study_dir("whole");
    let plan = sheartwin(&[
        "study",
        path_str(&tiny()),
        "--out",
        path_str(&dir),
        "--plan",
    ]);
    assert!(plan.status.success(), "{}", stderr(&plan));
    let text = String::from_utf8_lossy(&plan.stdout).to_string();
    assert!(
        text.contains("5 measuring runs, 4 timing runs, 1 skipped"),
        "{text}"
    );
    assert!(text.contains("estimated CPU time"), "{text}");
    assert!(
        text.contains("effects=no side walls")
            && text.contains("effects.centripetal needs side walls"),
        "the refused combination is listed with its reason:\n{text}"
    );
    assert!(results(&dir).is_empty(), "--plan ran something");

    let first = sheartwin(&["study", path_str(&tiny()), "--out", path_str(&dir)]);
    assert!(first.status.success(), "{}", stderr(&first));
    assert_eq!(ran_and_cached(&stderr(&first)), (9, 0));
    assert_eq!(results(&dir).len(), 9);

    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report/study.json")).unwrap())
            .unwrap();
    let cases = report["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 4, "reference, two steps, one effect");
    for case in cases {
        let rtf = case["real_time_factor"].as_f64().unwrap();
        assert!(rtf > 0.0 && rtf.is_finite(), "{case}");
        let film = &case["channels"]["film_thickness_m"];
        // Relative to a reference of about 4.6 mm: an error, not a raw value.
        assert!(film["relative"].as_f64().unwrap().abs() < 0.5, "{film}");
        assert!(film["resolution"].as_f64().unwrap() > 0.0, "{film}");
    }
    // A coarser step costs less wall time per simulated second than the reference.
    let rtf_of = |label: &str| {
        cases.iter().find(|c| c["label"] == label).unwrap()["real_time_factor"]
            .as_f64()
            .unwrap()
    };
    assert!(rtf_of("step=1e-5") > rtf_of("reference"));
    let reference = &report["references"][0];
    assert_eq!(reference["seeds"], 2);
    assert!(
        reference["channels"]["shear_stress_pa.top"]["seed_sd"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    let md = std::fs::read_to_string(dir.join("report/study.md")).unwrap();
    assert!(
        md.contains("| step=5e-6 |") && md.contains("## Findings"),
        "{md}"
    );
    for png in [
        "error_worst.png",
        "error_shear_stress_pa_top.png",
        "profiles_U2.0.png",
    ] {
        let bytes = std::fs::read(dir.join("report").join(png)).unwrap();
        assert!(bytes.starts_with(b"\x89PNG"), "{png}");
    }

    let second = sheartwin(&["study", path_str(&tiny()), "--out", path_str(&dir)]);
    assert!(second.status.success(), "{}", stderr(&second));
    assert_eq!(ran_and_cached(&stderr(&second)), (0, 9));
    let again = std::fs::read_to_string(dir.join("report/study.json")).unwrap();
    let again: serde_json::Value = serde_json::from_str(&again).unwrap();
    assert_eq!(
        again["cases"], report["cases"],
        "a cached study reports the same"
    );
}

#[test]
fn a_killed_study_resumes_running_only_what_is_missing() {
    let dir = study_dir("killed");
    // In a process group of its own, so the kill takes its task processes too, as a
    // Ctrl-C on a terminal or a killed job does.
    let mut child = study_under_way(&dir, |c| {
        c.process_group(0).stderr(Stdio::null());
    });
    let group = format!("-{}", child.id());
    let killed = Command::new("kill")
        .args(["-KILL", "--", &group])
        .status()
        .unwrap();
    assert!(killed.success());
    child.wait().unwrap();
    let kept = results(&dir).len();
    assert!((1..9).contains(&kept), "{kept} results after the kill");
    resume_runs_only_the_rest(&dir, kept);
    assert!(dir.join("report/study.json").exists());
}

#[test]
fn sigterm_stops_a_study_and_its_tasks_and_a_rerun_goes_on() {
    let dir = study_dir("sigterm");
    let child = study_under_way(&dir, |c| {
        c.stderr(Stdio::piped());
    });
    // To the study alone, as `kill` or a supervisor sends it: its tasks are its to end.
    let sent = Instant::now();
    let killed = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let o = child.wait_with_output().unwrap();
    assert!(
        sent.elapsed() < Duration::from_secs(5),
        "took {:?} to stop",
        sent.elapsed()
    );
    assert_eq!(o.status.code(), Some(143), "{}", stderr(&o));
    assert!(stderr(&o).contains("run it again"), "{}", stderr(&o));
    // No task outlived it: nothing more is written.
    let kept = results(&dir).len();
    std::thread::sleep(Duration::from_secs(2));
    assert_eq!(
        results(&dir).len(),
        kept,
        "a task ran on after the study stopped"
    );
    resume_runs_only_the_rest(&dir, kept);
}

#[test]
fn single_tasks_run_as_a_scheduler_runs_them_and_collect_waits_for_all() {
    let dir = study_dir("tasks");
    let o = sheartwin(&[
        "study",
        path_str(&tiny()),
        "--out",
        path_str(&dir),
        "--task",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(results(&dir).len(), 1);
    assert_refused(
        &sheartwin(&[
            "study",
            path_str(&tiny()),
            "--out",
            path_str(&dir),
            "--collect",
        ]),
        &["not complete", "8 of 9 tasks"],
    );
    assert_refused(
        &sheartwin(&[
            "study",
            path_str(&tiny()),
            "--out",
            path_str(&dir),
            "--task",
            "9",
        ]),
        &["--task 9", "9 tasks"],
    );
    assert_refused(
        &sheartwin(&[
            "study",
            path_str(&tiny()),
            "--out",
            path_str(&dir),
            "--task",
            "0",
            "--plan-hash",
            "0000",
        ]),
        &["--plan-hash 0000", "changed since"],
    );
    let emitted = sheartwin(&[
        "study",
        path_str(&tiny()),
        "--out",
        path_str(&dir),
        "--emit",
        "slurm",
    ]);
    assert!(emitted.status.success(), "{}", stderr(&emitted));
    let runs = std::fs::read_to_string(dir.join("slurm/runs.sbatch")).unwrap();
    // Task 1 is done: the array holds the other measuring runs only.
    assert!(runs.contains("#SBATCH --array=0,2-4\n"), "{runs}");
    let timing = std::fs::read_to_string(dir.join("slurm/timing.sbatch")).unwrap();
    assert!(timing.contains("#SBATCH --array=5-8%1\n"), "{timing}");
    let submit = std::fs::read_to_string(dir.join("slurm/submit.sh")).unwrap();
    assert!(submit.contains("--dependency=afterok:$runs"), "{submit}");
}

#[test]
fn bad_study_files_name_the_field() {
    let cases: [(&str, &[&str]); 5] = [
        ("name = \"x\"\nfoo = 1\n", &["unknown field `foo`"]),
        (
            "name = \"x\"\npoints = []\n[reference]\nseeds = [1]\n[measure]\nprepare_s = 0\nwarmup_s = 0\nwindow_s = 0.01\n",
            &["points", "at least one"],
        ),
        (
            "name = \"x\"\n[reference]\nseeds = [1]\n[measure]\nprepare_s = 0\nwarmup_s = 0\nwindow_s = -1\n[[points]]\nlabel = \"a\"\n",
            &["measure.window_s", "(0, 100]"],
        ),
        (
            "name = \"x\"\n[reference]\nseeds = [1]\n[measure]\nprepare_s = 0\nwarmup_s = 0\nwindow_s = 0.01\n[[points]]\nlabel = \"a\"\n[[knobs]]\nname = \"step\"\nvalues = [1e-6]\n",
            &["knobs.step", "needs the knob's `field`"],
        ),
        (
            "name = \"x\"\ncross = [[\"step\", \"nope\"]]\n[reference]\nseeds = [1]\n[measure]\nprepare_s = 0\nwarmup_s = 0\nwindow_s = 0.01\n[[points]]\nlabel = \"a\"\n[[knobs]]\nname = \"step\"\nfield = \"time.step_s\"\nvalues = [1e-6]\n",
            &["no knob is named \"nope\""],
        ),
    ];
    for (k, (text, needles)) in cases.iter().enumerate() {
        let path = scratch("study", &format!("bad{k}.toml"));
        std::fs::write(&path, text).unwrap();
        assert_refused(&sheartwin(&["study", path_str(&path), "--plan"]), needles);
    }
    // A reference the scene refuses at a point is an error, not a skipped case.
    let path = scratch("study", "badpoint.toml");
    std::fs::write(
        &path,
        "name = \"x\"\n[reference]\nseeds = [1]\n[measure]\nprepare_s = 0\nwarmup_s = 0\nwindow_s = 0.01\n[[points]]\nlabel = \"fast\"\nset = [\"drive.speed_m_s=1e9\"]\n",
    )
    .unwrap();
    assert_refused(
        &sheartwin(&["study", path_str(&path), "--plan"]),
        &["point \"fast\"", "drive.speed_m_s"],
    );
}

/// `[comparison]`: the paper's comparison from a study's points. Beds start from a
/// checkpoint saved at 2 m/s, so each point's speed proves the point's setpoint won; the
/// continuum tier holds the load setpoint exactly under load control and scales as U^2 on
/// a fixed gap (no gravity in it, no other scale); a DEM file's points are matched by
/// control, speed and load (a stand-in file with made-up numbers: matching is tested
/// here, not physics).
#[test]
fn a_comparison_study_fits_stresses_against_the_shear_rate() {
    let dir = study_dir("comparison");
    std::fs::create_dir_all(&dir).unwrap();
    let start = dir.join("start.json");
    let o = sheartwin(&[
        "simulate",
        "--scene",
        "scenes/small.toml",
        "--set",
        "time.step_s=2e-6",
        "--set",
        "drive.speed_m_s=2.0",
        "--sim-time",
        "0.001",
        "--save-state",
        path_str(&start),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let dem = dir.join("dem.json");
    let stress = r#"{"top": [900.0, 9.0], "bottom": [950.0, 9.0]}"#;
    std::fs::write(
        &dem,
        format!(
            r#"{{"code": "Stand-in (test)", "points": [
              {{"control": "load", "speed_m_s": 1.4, "load_pa": 5000.0, "film_thickness_m": [0.0046, 1e-6],
                "normal_stress_pa": {stress}, "shear_stress_pa": {stress}}},
              {{"control": "gap", "speed_m_s": 2.8, "film_thickness_m": [0.004, 0.0],
                "normal_stress_pa": {stress}, "shear_stress_pa": {stress}}}]}}"#
        ),
    )
    .unwrap();
    let small = repo().join("scenes/small.toml");
    let gap = r#"["beads.solid_fraction=0.52", "effects.floating_lid=false""#;
    let study = dir.join("comparison.toml");
    std::fs::write(
        &study,
        format!(
            "name = \"tinycomparison\"\n\
             [reference]\nscene = {small:?}\nset = [\"time.step_s=2e-6\"]\nseeds = [1]\nstart = {start:?}\n\
             [measure]\nprepare_s = 0.001\nwarmup_s = 0.0005\nwindow_s = 0.002\n\
             [timing]\nsim_s = 0.0005\nrepeats = 1\n\
             [comparison]\ncontinuum = true\ndem = {dem:?}\n\
             [[points]]\nlabel = \"U1.4\"\nset = [\"drive.speed_m_s=1.4\"]\n\
             [[points]]\nlabel = \"U2.8\"\nset = [\"drive.speed_m_s=2.8\"]\n\
             [[points]]\nlabel = \"gap U1.4\"\nscene = {small:?}\nset = {gap}, \"drive.speed_m_s=1.4\"]\n\
             [[points]]\nlabel = \"gap U2.8\"\nscene = {small:?}\nset = {gap}, \"drive.speed_m_s=2.8\"]\n"
        ),
    )
    .unwrap();
    let o = sheartwin(&["study", path_str(&study), "--out", path_str(&dir)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report/comparison.json")).unwrap())
            .unwrap();
    let rows = c["rows"].as_array().unwrap();
    let of = |source: &str| -> Vec<&serde_json::Value> {
        rows.iter().filter(|r| r["source"] == source).collect()
    };
    assert_eq!(of("particle").len(), 4);
    assert_eq!(of("continuum").len(), 4);
    assert_eq!(of("Stand-in").len(), 2, "{rows:?}");
    for r in of("particle") {
        let asked = if r["point"].as_str().unwrap().ends_with("U1.4") {
            1.4
        } else {
            2.8
        };
        assert_eq!(
            r["speed_m_s"], asked,
            "the bed kept its checkpoint's speed: {r}"
        );
        let rate = r["shear_rate_1_s"]["mean"].as_f64().unwrap();
        let film = r["film_thickness_m"]["mean"].as_f64().unwrap();
        assert!((rate * film / asked - 1.0).abs() < 1e-12, "{r}");
    }
    for r in of("continuum").iter().filter(|r| r["control"] == "load") {
        let normal = r["stresses"]["normal_stress_pa.top"]["mean"]
            .as_f64()
            .unwrap();
        assert!((normal / 5000.0 - 1.0).abs() < 1e-6, "{r}");
    }
    let notes = c["notes"].as_array().unwrap();
    assert_eq!(
        notes.len(),
        2,
        "one per study point the DEM lacks: {notes:?}"
    );
    let fit = |source: &str, series: &str, channel: &str| -> (f64, f64) {
        let f = c["fits"]
            .as_array()
            .unwrap()
            .iter()
            .find(|f| f["source"] == source && f["series"] == series && f["channel"] == channel)
            .unwrap_or_else(|| panic!("no fit {source} {series} {channel}"));
        (
            f["slope"].as_f64().unwrap(),
            f["slope_sem"].as_f64().unwrap_or(f64::NAN),
        )
    };
    // Under load control the bed dilates as the speed rises (the continuum's film).
    let (dilation, _) = fit("continuum", "load control, P = 5 kPa", "film_thickness_m");
    assert!(dilation > 0.0 && dilation < 1.0, "{dilation}");
    // Rigid grains in a fixed gap without gravity: everything goes as U^2.
    let (slope, _) = fit("continuum", "fixed gap", "normal_stress_pa.top");
    assert!((slope - 2.0).abs() < 1e-3, "{slope}");
    // Two points with errors: the slope's error is theirs alone (no scatter to scale it by).
    let (slope, sem) = fit("particle", "fixed gap", "shear_stress_pa.top");
    assert!(
        slope.is_finite() && sem.is_finite() && sem > 0.0,
        "{slope} {sem}"
    );
    let md = std::fs::read_to_string(dir.join("report/comparison.md")).unwrap();
    assert!(
        md.contains("| particle | fixed gap | shear_stress_pa.top |"),
        "{md}"
    );
    let png = std::fs::read(dir.join("report/comparison.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG"));
}
