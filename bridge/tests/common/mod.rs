//! Helpers shared by the bridge's integration tests and the DDS benchmark (`#[path]` from
//! benches/): the repository, the `sheartwin` binary, scratch files, refusals.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The repository root (commands run there, so relative paths in tests are the repo's).
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("bridge/ is inside the repository")
        .to_path_buf()
}

/// `sheartwin ARGS` in the repository root, with `envs` set.
pub fn sheartwin_with(args: &[&str], envs: &[(&str, &str)]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sheartwin"))
        .args(args)
        .current_dir(repo())
        .envs(envs.iter().copied())
        .output()
        .expect("sheartwin runs")
}

/// `sheartwin ARGS` in the repository root.
pub fn sheartwin(args: &[&str]) -> Output {
    sheartwin_with(args, &[])
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A path in this test process's scratch folder for `suite` (the folder is created).
pub fn scratch(suite: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sheartwin-{suite}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

pub fn path_str(p: &Path) -> &str {
    p.to_str().expect("scratch paths are UTF-8")
}

/// The command was refused as bad input: exit status 2, no panic, and each of `needles`
/// in its message.
pub fn assert_refused(o: &Output, needles: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    for needle in needles {
        assert!(e.contains(needle), "`{needle}` missing from: {e}");
    }
}

/// DDS must never leave the machine: refuse to run outside a private network namespace
/// (`unshare -n` with only loopback up; tests/run.sh and tests/ros/bench.sh start them so).
pub fn require_private_netns() {
    // /proc/net/dev lists the interfaces of this process's network namespace.
    let interfaces: Vec<String> = std::fs::read_to_string("/proc/net/dev")
        .expect("/proc/net/dev is readable")
        .lines()
        .skip(2)
        .filter_map(|l| l.split(':').next().map(|n| n.trim().to_string()))
        .collect();
    assert_eq!(
        interfaces,
        ["lo"],
        "DDS runs only inside `unshare -n` (found interfaces {interfaces:?}); use tests/run.sh or tests/ros/bench.sh"
    );
}
