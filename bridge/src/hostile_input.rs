//! Hostile input (issue 16): every file and text a user or another lab can hand the twin,
//! fuzzed with proptest. Scene files and `--set` overrides, import CSVs and column maps,
//! tolerance specs, MCAP bytes given to the readers behind `replay`, `export`, `hil
//! --compare-log` and `recover`, and raw bytes on the setpoint topics' CDR decoder.
//!
//! Each property: no panic (proptest reports one as a failing case and shrinks it), resident
//! memory at its peak within a stated bound ([`bound_bytes`]), and an
//! error that names what was wrong (the file, the field, the key). The number of cases is
//! each test's default (the whole module takes a few seconds), times `SHEARTWIN_FUZZ_SCALE`
//! for a longer run by hand (`SHEARTWIN_FUZZ_SCALE=100 cargo test -p sheartwin --lib
//! hostile_input`). Failing cases proptest finds are kept in
//! `bridge/proptest-regressions/hostile_input.txt` and tried first on every run; the hand-made
//! hostile files are under `bridge/tests/data/hostile/` (its README says what each is).

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use proptest::test_runner::{Config, FileFailurePersistence};

use crate::BridgeError;

/// The repository root.
fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// `cases` for CI, times `SHEARTWIN_FUZZ_SCALE` when set.
fn config(cases: u32) -> Config {
    let scale = std::env::var("SHEARTWIN_FUZZ_SCALE")
        .ok()
        .and_then(|s| s.parse::<u32>().ok())
        .unwrap_or(1)
        .max(1);
    Config {
        cases: cases.saturating_mul(scale),
        failure_persistence: Some(Box::new(FileFailurePersistence::SourceParallel(
            "proptest-regressions",
        ))),
        ..Config::default()
    }
}

/// A scratch folder of this test process for `what`.
fn scratch(what: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "sheartwin-hostile-{what}-{}",
        std::process::id()
    ));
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
        (at.clone(), prop::sample::select(&HOSTILE_LENGTHS[..]), any::<bool>())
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
            let mut log = crate::mcap_log::read::Log::open(&out)
                .map_err(|e| TestCaseError::fail(format!("recover wrote an unreadable log: {e}")))?;
            log.metadata(crate::mcap_log::RUN_METADATA)
                .and_then(|_| log.messages()?.try_for_each(|m| m.map(|_| ())))
                .map_err(|e| TestCaseError::fail(format!("recover wrote a bad log: {e}")))?;
        }
        Err(e) => names(&e, &shown)?,
    }
    Ok(())
}

proptest! {
    #![proptest_config(config(48))]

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
