//! For the crate's unit tests: an allocator that counts the bytes each thread holds, and long
//! run logs to read under it, so a test can bound what reading a log holds at its peak (issue
//! 17 item 8: a chunk or so, not the log).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use crate::mcap_log::{McapLog, RunInfo};
use crate::wire::{daq_messages, WireGeometry};

/// The system allocator, counting per thread: tests run in parallel threads, and each
/// measures only what its own thread holds.
struct Counting;

thread_local! {
    /// Bytes allocated minus bytes freed by this thread (negative when it freed what
    /// another thread allocated).
    static HELD_BYTES: Cell<i64> = const { Cell::new(0) };
    /// The most `HELD_BYTES` has been since [`peak_held_bytes`] began.
    static PEAK_BYTES: Cell<i64> = const { Cell::new(0) };
}

fn count(change_bytes: i64) {
    // `try_with`: an allocation while the thread's locals are torn down is not counted.
    let _ = HELD_BYTES.try_with(|held| {
        let now = held.get() + change_bytes;
        held.set(now);
        let _ = PEAK_BYTES.try_with(|peak| peak.set(peak.get().max(now)));
    });
}

// SAFETY: every call is passed on to `System` unchanged; only the counts are added.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller's guarantees for `layout` are System's.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            count(layout.size() as i64);
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: as for `alloc`.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            count(layout.size() as i64);
        }
        p
    }

    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        // SAFETY: `p` came from this allocator, that is from System, with `layout`.
        unsafe { System.dealloc(p, layout) };
        count(-(layout.size() as i64));
    }

    unsafe fn realloc(&self, p: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: `p` came from System with `layout`; the caller's guarantees for
        // `new_size` are System's.
        let q = unsafe { System.realloc(p, layout, new_size) };
        if !q.is_null() {
            count(new_size as i64 - layout.size() as i64);
        }
        q
    }
}

#[global_allocator]
static COUNTING: Counting = Counting;

/// Runs `f` on this thread; what it returns and the most bytes this thread held during it
/// beyond what it held before.
pub fn peak_held_bytes<T>(f: impl FnOnce() -> T) -> (T, u64) {
    let before = HELD_BYTES.with(Cell::get);
    PEAK_BYTES.with(|peak| peak.set(before));
    let out = f();
    let peak = PEAK_BYTES.with(Cell::get);
    (out, (peak - before).max(0) as u64)
}

/// What the chunk-at-a-time readers may hold at their peak, whatever the log's length: a
/// chunk, compressed and decompressed, with the readers' and writers' buffers. (They hold
/// about 0.3 MB: mcap's reader decompresses as it goes.)
pub const STREAMING_BOUND_BYTES: u64 = 2 * crate::mcap_log::CHUNK_SIZE_BYTES;

/// The samples of [`long_run_log`]: 25 s at 1 kHz, about 30 chunks.
pub const LONG_LOG_SAMPLES: usize = 25_000;

/// A run log of [`LONG_LOG_SAMPLES`] samples (see [`write_long_run_log`]), written once per
/// test process, and its size in bytes.
pub fn long_run_log() -> &'static (PathBuf, u64) {
    static LOG: OnceLock<(PathBuf, u64)> = OnceLock::new();
    LOG.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("sheartwin-long-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("long.mcap");
        let bytes = write_long_run_log(&path, LONG_LOG_SAMPLES);
        (path, bytes)
    })
}

/// Writes a run log of `scenes/small.toml` with `samples` DAQ samples at 1 kHz, as `record
/// --reproducible` writes one, and returns its size in bytes. The samples are the golden
/// file's five with noise in the low digits of every number, so the log compresses about as a
/// real one does (repeated samples would shrink to nothing).
pub fn write_long_run_log(path: &Path, samples: usize) -> u64 {
    write_run_log(path, samples, crate::mcap_log::SplitArgs::default());
    std::fs::metadata(path).unwrap().len()
}

/// As [`write_long_run_log`], split as `split` says (then `path` names the numbered files).
pub fn write_run_log(path: &Path, samples: usize, split: crate::mcap_log::SplitArgs) {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let scene =
        crate::scene_file::load_scene(Some(&Path::new(root).join("scenes/small.toml")), &[])
            .unwrap();
    let golden: Vec<serde_json::Value> = serde_json::from_str(
        &std::fs::read_to_string(Path::new(root).join("bridge/tests/data/small.samples.json"))
            .unwrap(),
    )
    .unwrap();
    let info = RunInfo::new(&scene, "fast", msgs::channels::DEFAULT_NAMESPACE, true)
        .unwrap()
        .with_split(split);
    let mut log = McapLog::create(path, &info).unwrap();
    let geometry = WireGeometry::from_scene(&scene);
    let mut state = 0x2545_f491_4f6c_dd1d_u64;
    for k in 0..samples {
        let mut sample = golden[k % golden.len()].clone();
        with_noise(&mut sample, &mut state);
        sample["time_s"] = serde_json::json!((k + 1) as f64 * 1e-3);
        let sample: twin::DaqSample = serde_json::from_value(sample).unwrap();
        log.write_daq(&daq_messages(&sample, &geometry), 0).unwrap();
    }
    log.finish().unwrap();
}

/// Every number of `value` times 1 + a few parts in a million (xorshift noise).
fn with_noise(value: &mut serde_json::Value, state: &mut u64) {
    match value {
        serde_json::Value::Number(n) => {
            *state ^= *state << 13;
            *state ^= *state >> 7;
            *state ^= *state << 17;
            let factor = 1.0 + (*state >> 11) as f64 / (1u64 << 53) as f64 * 1e-5;
            *value = serde_json::json!(n.as_f64().unwrap() * factor);
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(|v| with_noise(v, state)),
        serde_json::Value::Object(fields) => fields.values_mut().for_each(|v| with_noise(v, state)),
        _ => {}
    }
}
