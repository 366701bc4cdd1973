//! Hostile input (issue 16): every file and text a user or another lab can hand the twin,
//! fuzzed with proptest. Scene files and `--set` overrides, import CSVs and column maps,
//! tolerance specs, MCAP bytes given to the readers behind `replay`, `export`, `hil
//! --compare-log` and `recover`, and raw bytes on the setpoint topics' CDR decoder.
//!
//! Each property: no panic (proptest reports one as a failing case and shrinks it), resident
//! memory at its peak within a stated bound ([`bound_bytes`]), and an error that names what
//! was wrong (the file, the field). Each test runs its stated number of cases from a fixed
//! seed (the whole module takes a few seconds); `SHEARTWIN_FUZZ_SCALE=N` runs N times as
//! many from a random seed, for a longer run by hand (`SHEARTWIN_FUZZ_SCALE=30 cargo test -p
//! sheartwin --lib hostile_input`). Failing cases proptest finds are kept in
//! `bridge/proptest-regressions/hostile_input.txt` and tried first on every run; the
//! hand-made hostile files are under `bridge/tests/data/hostile/` (its README says what each
//! is).

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use proptest::test_runner::{Config, FileFailurePersistence, RngSeed};

use crate::BridgeError;

/// The repository root.
fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// `cases` for CI from a fixed seed (the same cases every run, so CI does not turn red on a
/// change that did not cause it); times `SHEARTWIN_FUZZ_SCALE`, from a random seed, when set
/// (a longer run by hand explores new cases).
fn config(cases: u32) -> Config {
    let scale = std::env::var("SHEARTWIN_FUZZ_SCALE")
        .ok()
        .and_then(|s| s.parse::<u32>().ok());
    Config {
        cases: cases.saturating_mul(scale.unwrap_or(1).max(1)),
        rng_seed: match scale {
            None => RngSeed::Fixed(16),
            Some(_) => RngSeed::Random,
        },
        failure_persistence: Some(Box::new(FileFailurePersistence::SourceParallel(
            "proptest-regressions",
        ))),
        ..Config::default()
    }
}

/// A scratch folder of this test process for `what`.
fn scratch(what: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sheartwin-hostile-{what}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// What a reader may hold at its peak for an input of `len` bytes: the input a few times
/// over (a reader that loads it), two of the longest records the MCAP readers take from it
/// ([`record_limit_bytes`]: 8 MiB for these inputs), plus a fixed 16 MiB (the CSV writers,
/// zstd's tables). Nothing a hostile length field declares beyond that.
///
/// [`record_limit_bytes`]: crate::mcap_log::read::record_limit_bytes
fn bound_bytes(len: usize) -> u64 {
    let record = crate::mcap_log::read::record_limit_bytes(len as u64) as u64;
    16 * 1024 * 1024 + 2 * record + 8 * len as u64
}

/// Asserts the error names `what` (a path or a field) in its message.
fn names(e: &BridgeError, what: &str) -> Result<(), TestCaseError> {
    let text = e.to_string();
    prop_assert!(
        text.contains(what),
        "the error does not name {what:?}: {text}"
    );
    Ok(())
}

/// This process's resident memory now and at its peak since the last [`reset_peak`], bytes.
fn resident_bytes() -> (u64, u64) {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            .unwrap_or_else(|| panic!("no {name} in /proc/self/status"))
            * 1024
    };
    (field("VmRSS:"), field("VmHWM:"))
}

/// Resets the peak of [`resident_bytes`] to the resident memory now (Linux's clear_refs).
fn reset_peak() {
    std::fs::write("/proc/self/clear_refs", "5").unwrap();
}

/// The hostile-input tests one at a time, so that each one's peak is its own.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Runs `f` and checks the peak resident memory it added against [`bound_bytes`]. Resident,
/// not allocated: mcap's record parser (binrw 0.15's `count`) reserves a string's declared
/// length, up to 4 GiB, before it finds the record too short; Linux backs none of it, so it
/// costs nothing resident, and what is written is what this bounds.
fn bounded<T>(input_len: usize, what: &str, f: impl FnOnce() -> T) -> Result<T, TestCaseError> {
    reset_peak();
    let (before, _) = resident_bytes();
    let out = f();
    let held = resident_bytes().1.saturating_sub(before);
    prop_assert!(
        held <= bound_bytes(input_len),
        "{what} held {held} bytes for an input of {input_len} bytes (bound {})",
        bound_bytes(input_len)
    );
    Ok(out)
}

// ---------------------------------------------------------------------------------------
// Byte mutations, for MCAP files and CDR messages.

/// Lengths a hostile file declares: the limits of the integer types, just past the file, zero.
const HOSTILE_LENGTHS: [u64; 8] = [
    u64::MAX,
    u64::MAX / 2,
    1 << 40,
    1 << 32,
    u32::MAX as u64,
    1 << 20,
    0,
    1,
];

#[derive(Debug, Clone)]
enum Mutation {
    /// Cut the file at this fraction of its length.
    Truncate(f64),
    /// Replace the byte at this fraction of the length.
    Byte(f64, u8),
    /// Write a hostile little-endian length (u64, or its low u32) at this fraction.
    Length(f64, u64, bool),
    /// Insert bytes at this fraction.
    Insert(f64, Vec<u8>),
    /// Remove this many bytes at this fraction.
    Remove(f64, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let at = 0.0..1.0f64;
    prop_oneof![
        at.clone().prop_map(Mutation::Truncate),
        (at.clone(), any::<u8>()).prop_map(|(a, b)| Mutation::Byte(a, b)),
        (
            at.clone(),
            prop::sample::select(&HOSTILE_LENGTHS[..]),
            any::<bool>()
        )
            .prop_map(|(a, v, wide)| Mutation::Length(a, v, wide)),
        (at.clone(), prop::collection::vec(any::<u8>(), 1..64))
            .prop_map(|(a, b)| Mutation::Insert(a, b)),
        (at, 1..256usize).prop_map(|(a, n)| Mutation::Remove(a, n)),
    ]
}

fn apply(bytes: &mut Vec<u8>, m: &Mutation) {
    let at = |f: f64, len: usize| ((f * len as f64) as usize).min(len.saturating_sub(1));
    match m {
        Mutation::Truncate(f) => bytes.truncate((f * bytes.len() as f64) as usize),
        Mutation::Byte(f, b) if !bytes.is_empty() => {
            let i = at(*f, bytes.len());
            bytes[i] = *b;
        }
        Mutation::Length(f, v, wide) => {
            let le = v.to_le_bytes();
            let n = if *wide { 8 } else { 4 };
            let i = at(*f, bytes.len());
            let end = (i + n).min(bytes.len());
            bytes[i..end].copy_from_slice(&le[..end - i]);
        }
        Mutation::Insert(f, extra) => {
            let i = at(*f, bytes.len() + 1);
            bytes.splice(i..i, extra.iter().copied());
        }
        Mutation::Remove(f, n) if !bytes.is_empty() => {
            let i = at(*f, bytes.len());
            let end = (i + n).min(bytes.len());
            bytes.drain(i..end);
        }
        _ => {}
    }
}

fn mutated(seed: &[u8], mutations: &[Mutation]) -> Vec<u8> {
    let mut bytes = seed.to_vec();
    for m in mutations {
        apply(&mut bytes, m);
    }
    bytes
}

// ---------------------------------------------------------------------------------------
// MCAP: the readers behind replay, export, hil --compare-log (and hil --trace), recover.

/// The committed logs the mutations start from: a run log of the small scene and an
/// imported trace (each about 30 to 45 kB, several chunks).
const MCAP_SEEDS: [&str; 2] = [
    "bridge/tests/data/small.mcap",
    "bridge/tests/data/traceA_excerpt.mcap",
];

/// Every reader on `path`: each either reads it or refuses it naming the file; `recover`'s
/// output, when it writes one, is a complete log every reader opens.
fn every_reader(path: &Path, dir: &Path) -> Result<(), TestCaseError> {
    let len = std::fs::metadata(path).map_or(0, |m| m.len() as usize);
    let shown = path.display().to_string();
    let check = |r: Result<(), BridgeError>| match r {
        Ok(()) => Ok(()),
        Err(e) => names(&e, &shown),
    };
    let opened = bounded(len, "Log::open", || {
        let mut log = crate::mcap_log::read::Log::open(path)?;
        log.metadata(crate::mcap_log::RUN_METADATA)?;
        Ok(log)
    })?;
    match opened {
        Ok(log) => {
            let in_order = bounded(len, "Log::messages", || {
                log.messages()?.try_for_each(|m| m.map(|_| ()))
            })?;
            check(in_order)?;
            let by_time = bounded(len, "Log::messages_by_log_time", || {
                log.messages_by_log_time()?.try_for_each(|m| m.map(|_| ()))
            })?;
            check(by_time)?;
        }
        Err(e) => names(&e, &shown)?,
    }
    for wide in [false, true] {
        let csv = dir.join(if wide { "wide" } else { "csv" });
        let exported = bounded(len, "export", || {
            crate::export::export(path, &csv, wide).map(|_| ())
        })?;
        check(exported)?;
        let _ = std::fs::remove_dir_all(&csv);
    }
    let trace = bounded(len, "hil's trace reader", || {
        crate::hil::trace::Trace::read(path).map(|_| ())
    })?;
    check(trace)?;
    let args = crate::replay::ReplayArgs {
        file: path.to_path_buf(),
        rate: 1.0,
        repeat: false,
        start: 0.0,
        topics: Vec::new(),
        remaps: Vec::new(),
        delay: 0.0,
        wait_for_subscribers: false,
        foxglove: None,
    };
    let planned = bounded(len, "replay's plan", || {
        crate::replay::plan(path, &args).map(|_| ())
    })?;
    check(planned)?;
    let out = dir.join("recovered.mcap");
    let _ = std::fs::remove_file(&out);
    let recovered = bounded(len, "recover", || crate::mcap_log::recover(path, &out))?;
    match recovered {
        Ok(_) => {
            let mut log = crate::mcap_log::read::Log::open(&out).map_err(|e| {
                TestCaseError::fail(format!("recover wrote an unreadable log: {e}"))
            })?;
            log.metadata(crate::mcap_log::RUN_METADATA)
                .and_then(|_| log.messages()?.try_for_each(|m| m.map(|_| ())))
                .map_err(|e| TestCaseError::fail(format!("recover wrote a bad log: {e}")))?;
        }
        Err(e) => names(&e, &shown)?,
    }
    Ok(())
}

proptest! {
    #![proptest_config(config(256))]

    /// Up to four mutations (cuts, bytes, hostile lengths, inserted and removed bytes) of a
    /// committed log, to every reader. Input size: at most 64 kB.
    #[test]
    fn mcap_readers_refuse_damaged_logs_naming_the_file(
        seed in prop::sample::select(&MCAP_SEEDS[..]),
        mutations in prop::collection::vec(mutation(), 1..5),
    ) {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let dir = scratch("mcap");
        let bytes = mutated(&std::fs::read(repo().join(seed)).unwrap(), &mutations);
        let path = dir.join("damaged.mcap");
        std::fs::write(&path, &bytes).unwrap();
        every_reader(&path, &dir)?;
    }

    /// Arbitrary bytes, with or without the MCAP magic in front. At most 4 kB.
    #[test]
    fn mcap_readers_refuse_noise_naming_the_file(
        magic in any::<bool>(),
        noise in prop::collection::vec(any::<u8>(), 0..4096),
    ) {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let dir = scratch("noise");
        let mut bytes = if magic { mcap::MAGIC.to_vec() } else { Vec::new() };
        bytes.extend_from_slice(&noise);
        let path = dir.join("noise.mcap");
        std::fs::write(&path, &bytes).unwrap();
        every_reader(&path, &dir)?;
    }
}

// ---------------------------------------------------------------------------------------
// Text files: scenes, column maps, tolerance specs, import CSVs.

/// Values a hostile file puts where a number, a name or a table belongs.
const HOSTILE_VALUES: [&str; 22] = [
    "nan",
    "inf",
    "-inf",
    "0",
    "-0.0",
    "-1",
    "1e308",
    "-1e308",
    "5e-324",
    "1e400",
    "18446744073709551616",
    "9223372036854775807",
    "-9223372036854775808",
    "\"\"",
    "\"x\"",
    "true",
    "[]",
    "{}",
    "[[1, 2], {a = 1}]",
    "\"\u{0}\u{ffff}\"",
    "1970-01-01T00:00:00Z",
    "=",
];

#[derive(Debug, Clone)]
enum Edit {
    /// The value of line `line` (after its `=`, or the whole line) replaced.
    Value(usize, &'static str),
    /// Line `line` removed.
    Delete(usize),
    /// Line `line` repeated.
    Repeat(usize),
    /// A line of random characters inserted before line `line`.
    Insert(usize, String),
    /// The text cut at this fraction of its length (at a character boundary).
    Cut(f64),
}

fn edit() -> impl Strategy<Value = Edit> {
    let line = 0..200usize;
    prop_oneof![
        (line.clone(), prop::sample::select(&HOSTILE_VALUES[..]))
            .prop_map(|(l, v)| Edit::Value(l, v)),
        line.clone().prop_map(Edit::Delete),
        line.clone().prop_map(Edit::Repeat),
        (line, "\\PC{0,80}").prop_map(|(l, s)| Edit::Insert(l, s)),
        (0.0..1.0f64).prop_map(Edit::Cut),
    ]
}

/// `text` with `edits`, for a file whose values follow `separator` on their line (`=` in
/// TOML, `,` between CSV cells: there a random cell is replaced).
fn edited(text: &str, edits: &[Edit], separator: char) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for e in edits {
        let n = lines.len().max(1);
        match e {
            Edit::Value(l, v) if !lines.is_empty() => {
                let line = &mut lines[l % n];
                let cells: Vec<&str> = line.split(separator).collect();
                *line = if separator == '=' {
                    match line.split_once('=') {
                        Some((key, _)) => format!("{key}= {v}"),
                        None => v.to_string(),
                    }
                } else {
                    let k = l / n % cells.len();
                    let mut cells: Vec<String> = cells.iter().map(|c| c.to_string()).collect();
                    cells[k] = v.to_string();
                    cells.join(",")
                };
            }
            Edit::Delete(l) if !lines.is_empty() => {
                lines.remove(l % n);
            }
            Edit::Repeat(l) if !lines.is_empty() => {
                let copy = lines[l % n].clone();
                lines.insert(l % n, copy);
            }
            Edit::Insert(l, s) => lines.insert(l % (lines.len() + 1), s.clone()),
            Edit::Cut(f) => {
                let mut joined = lines.join("\n");
                let mut at = (f * joined.len() as f64) as usize;
                while !joined.is_char_boundary(at) {
                    at -= 1;
                }
                joined.truncate(at);
                lines = joined.lines().map(str::to_string).collect();
            }
            _ => {}
        }
    }
    lines.join("\n")
}

fn read_repo(path: &str) -> String {
    std::fs::read_to_string(repo().join(path)).unwrap()
}

/// Every dotted key of the default scene that holds a number: the `--set` paths.
fn numeric_scene_keys() -> Vec<String> {
    fn walk(prefix: &str, v: &toml::Value, out: &mut Vec<String>) {
        match v {
            toml::Value::Table(t) => t.iter().for_each(|(k, v)| {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                walk(&key, v, out);
            }),
            toml::Value::Integer(_) | toml::Value::Float(_) => out.push(prefix.to_string()),
            _ => {}
        }
    }
    let tree = toml::Value::try_from(twin::Scene::default()).unwrap();
    let mut keys = Vec::new();
    walk("", &tree, &mut keys);
    keys
}

/// What every scene the twin accepts must keep to, whatever the file said: the engines
/// allocate per bead and per grid cell, so both are bounded before anything is built.
fn accepted_scene_is_bounded(scene: &twin::Scene) -> Result<(), TestCaseError> {
    prop_assert!(
        scene.bead_count() as f64 <= twin::scene::MAX_BEADS,
        "accepted a scene of {} beads",
        scene.bead_count()
    );
    let cells = scene.grid_cells_bound();
    prop_assert!(
        cells <= twin::scene::MAX_GRID_CELLS,
        "accepted a scene of {cells} neighbour-grid cells"
    );
    Ok(())
}

proptest! {
    #![proptest_config(config(256))]

    /// A scene file (`scenes/small.toml`) with up to six line edits: hostile values, lines
    /// removed, repeated, inserted, the file cut. At most 4 kB.
    #[test]
    fn scene_files_are_refused_naming_the_file(
        edits in prop::collection::vec(edit(), 1..7),
    ) {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let path = scratch("scene").join("scene.toml");
        let text = edited(&read_repo("scenes/small.toml"), &edits, '=');
        std::fs::write(&path, &text).unwrap();
        match bounded(text.len(), "a scene file", || crate::scene_file::load_scene(Some(&path), &[]))? {
            Ok(scene) => accepted_scene_is_bounded(&scene)?,
            Err(e) => names(&e, &path.display().to_string())?,
        }
    }

    /// Up to four `--set` overrides of numeric scene keys with hostile numbers (or any
    /// text), on `scenes/small.toml`: refused naming a scene field, or a bounded scene.
    #[test]
    fn set_overrides_are_refused_naming_the_field(
        sets in prop::collection::vec(
            (
                0..1000usize,
                prop_oneof![
                    prop::sample::select(&HOSTILE_VALUES[..]).prop_map(str::to_string),
                    any::<f64>().prop_map(|x| format!("{x:e}")),
                    (-12i32..12, 0.5..10.0f64).prop_map(|(e, m)| format!("{m}e{e}")),
                    "\\PC{0,40}",
                ],
            ),
            1..5,
        ),
    ) {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let keys = numeric_scene_keys();
        let sets: Vec<String> = sets
            .iter()
            .map(|(k, v)| format!("{}={v}", keys[k % keys.len()]))
            .collect();
        let scene = repo().join("scenes/small.toml");
        match bounded(0, "--set", || crate::scene_file::load_scene(Some(&scene), &sets))? {
            Ok(scene) => accepted_scene_is_bounded(&scene)?,
            Err(e) => {
                let text = e.to_string();
                prop_assert!(
                    keys.iter().any(|k| text.contains(k.as_str())),
                    "the error names no scene field: {text}"
                );
            }
        }
    }

    /// The shared traces' column map with up to six line edits, given to `import --map` with
    /// the trace A excerpt. At most 4 kB.
    #[test]
    fn column_maps_are_refused_naming_the_file(
        edits in prop::collection::vec(edit(), 1..7),
    ) {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let dir = scratch("map");
        let map = dir.join("columns.toml");
        let text = edited(&read_repo("recordings/columns.toml"), &edits, '=');
        std::fs::write(&map, &text).unwrap();
        let out = dir.join("trace.mcap");
        let _ = std::fs::remove_file(&out);
        let args = crate::import::ImportArgs {
            csv: repo().join("bridge/tests/data/traceA_excerpt.csv"),
            out: out.clone(),
            map: Some(map.clone()),
            meta: Vec::new(),
            provenance: None,
        };
        match bounded(text.len(), "import --map", || crate::import::run(&args))? {
            Ok(_) => {
                crate::hil::trace::Trace::read(&out)
                    .map_err(|e| TestCaseError::fail(format!("import wrote an unreadable trace: {e}")))?;
            }
            // Named: the map, or the CSV where the map does not fit it (a column left
            // unmapped).
            Err(e) if e.to_string().contains("trace.csv") || e.to_string().contains("traceA_excerpt.csv") => {}
            Err(e) => names(&e, &map.display().to_string())?,
        }
    }

    /// The trace A excerpt (45 rows) with up to six edits: hostile cells, rows removed,
    /// repeated (time not increasing), inserted, the file cut. At most 8 kB.
    #[test]
    fn import_csvs_are_refused_naming_the_file(
        edits in prop::collection::vec(edit(), 1..7),
    ) {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let dir = scratch("csv");
        let csv = dir.join("trace.csv");
        let text = edited(&read_repo("bridge/tests/data/traceA_excerpt.csv"), &edits, ',');
        std::fs::write(&csv, &text).unwrap();
        let out = dir.join("trace.mcap");
        let _ = std::fs::remove_file(&out);
        let args = crate::import::ImportArgs {
            csv: csv.clone(),
            out: out.clone(),
            map: None,
            meta: Vec::new(),
            provenance: None,
        };
        match bounded(text.len(), "import", || crate::import::run(&args))? {
            Ok(_) => {
                crate::hil::trace::Trace::read(&out)
                    .map_err(|e| TestCaseError::fail(format!("import wrote an unreadable trace: {e}")))?;
            }
            Err(e) => names(&e, &csv.display().to_string())?,
        }
    }

    /// Trace A's tolerance spec with up to six line edits. At most 4 kB.
    #[test]
    fn tolerance_specs_are_refused_naming_the_file(
        edits in prop::collection::vec(edit(), 1..7),
    ) {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let path = scratch("tolerance").join("spec.toml");
        let text = edited(&read_repo("recordings/traceA_speed_steps.tolerance.toml"), &edits, '=');
        std::fs::write(&path, &text).unwrap();
        if let Err(e) = bounded(text.len(), "a tolerance spec", || crate::hil::spec::Tolerance::read(&path))? {
            names(&e, &path.display().to_string())?;
        }
    }
}

// ---------------------------------------------------------------------------------------
// CDR: what arrives on the setpoint topics (and what replay decodes from a log).

/// One message of each channel of the committed run log, as its type and CDR bytes.
fn cdr_seeds() -> Vec<(String, Vec<u8>)> {
    let log =
        crate::mcap_log::read::Log::open(&repo().join("bridge/tests/data/small.mcap")).unwrap();
    let mut seeds: std::collections::BTreeMap<String, Vec<u8>> = Default::default();
    for m in log.messages().unwrap() {
        let m = m.unwrap();
        let ty = m.channel.schema.as_ref().unwrap().name.clone();
        seeds.entry(ty).or_insert_with(|| m.data.to_vec());
    }
    seeds.into_iter().collect()
}

proptest! {
    #![proptest_config(config(512))]

    /// A logged message of every type (the setpoints' included), mutated, or noise, decoded
    /// as every type of the channel table; a setpoint that decodes goes through the node's
    /// first check. At most 1 kB.
    #[test]
    fn cdr_bytes_decode_or_are_refused(
        seed in 0..64usize,
        mutations in prop::collection::vec(mutation(), 0..4),
        noise in prop::option::of(prop::collection::vec(any::<u8>(), 0..1024)),
    ) {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let seeds = cdr_seeds();
        let bytes = match noise {
            Some(noise) => noise,
            None => mutated(&seeds[seed % seeds.len()].1, &mutations),
        };
        bounded(bytes.len(), "the CDR decoder", || {
            for ty in msgs::AnyMessage::TYPE_NAMES {
                match msgs::AnyMessage::from_cdr(ty, &bytes) {
                    Ok(m) => {
                        for id in [msgs::channels::ChannelId::SpeedSetpoint, msgs::channels::ChannelId::LoadSetpoint] {
                            if let Some(s) = crate::wire::setpoint_of(id, &m) {
                                let _ = s.check();
                            }
                        }
                    }
                    Err(e) => assert!(!e.to_string().is_empty()),
                }
            }
        })?;
    }
}

// ---------------------------------------------------------------------------------------
// The hand-made hostile files (bridge/tests/data/hostile, made by its make.py).

fn hostile(name: &str) -> PathBuf {
    repo().join("bridge/tests/data/hostile").join(name)
}

/// Each hand-made log to every reader, and what `Log::open` (which all of them but recover
/// start with) says of it; `None` where it opens and the damage is inside.
#[test]
fn hand_made_hostile_logs_are_refused_by_every_reader() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cases = [
        ("empty.mcap", Some("empty file, not an MCAP log")),
        ("only_magic.mcap", Some("truncated MCAP")),
        ("wrong_magic.mcap", Some("not an MCAP file")),
        ("truncated.mcap", Some("truncated MCAP")),
        ("huge_record_length.mcap", Some("truncated MCAP")),
        ("huge_string_length.mcap", Some("truncated MCAP")),
        ("huge_length_inside_chunk.mcap", Some("truncated MCAP")),
        ("huge_chunk_size.mcap", Some("truncated MCAP")),
        ("summary_past_end.mcap", Some("unreadable MCAP")),
        ("log_with_huge_chunk_size.mcap", None),
    ];
    let dir = scratch("corpus");
    for (name, refusal) in cases {
        let path = hostile(name);
        let opened = crate::mcap_log::read::Log::open(&path);
        match (refusal, opened) {
            (Some(text), Err(e)) => assert!(e.to_string().contains(text), "{name}: {e}"),
            (None, Ok(_)) => {}
            (expected, got) => panic!("{name}: expected {expected:?}, got {:?}", got.err()),
        }
        every_reader(&path, &dir).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    // The chunk whose inner record declares 2^62 bytes: recover skips it and says so.
    let out = dir.join("inside.mcap");
    let _ = std::fs::remove_file(&out);
    let recovered =
        crate::mcap_log::recover(&hostile("huge_length_inside_chunk.mcap"), &out).unwrap();
    assert_eq!((recovered.messages, recovered.skipped_chunks), (0, 1));
}

/// A 10 m cell of micron beads (it aborted `simulate` on an allocation of 2.7e18 bytes) is
/// refused naming the field; TOML nested 100000 deep is refused, not a stack overflow.
#[test]
fn hand_made_hostile_scenes_are_refused_naming_the_field() {
    let e = crate::scene_file::load_scene(Some(&hostile("huge_cell.toml")), &[]).unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("huge_cell.toml") && text.contains("beads.diameter_m"),
        "{text}"
    );
    let e = crate::scene_file::load_scene(Some(&hostile("deep_nesting.toml")), &[]).unwrap_err();
    assert!(e.to_string().contains("deep_nesting.toml"), "{e}");
}
