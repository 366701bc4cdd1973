//! Stamps the binary with `git describe` (the version its MCAP logs record; outside a git
//! checkout, or without git, the crate version) and with the hash of the physics code.

use std::process::Command;

fn main() {
    // A commit moves the branch ref; re-describe then. In a worktree `.git` is a file, and
    // HEAD and the refs live in the directories git names.
    let git_dir = |flag: &str| {
        Command::new("git")
            .args(["rev-parse", "--path-format=absolute", flag])
            .output()
            .ok()
            .filter(|o| o.status.success())
            .and_then(|o| String::from_utf8(o.stdout).ok())
            .map(|s| s.trim().to_string())
    };
    let head_dir = git_dir("--git-dir").unwrap_or_else(|| "../.git".into());
    let refs_dir = git_dir("--git-common-dir").unwrap_or_else(|| "../.git".into());
    println!("cargo:rerun-if-changed={head_dir}/HEAD");
    println!("cargo:rerun-if-changed={refs_dir}/refs/heads");
    println!("cargo:rerun-if-env-changed=SHEARTWIN_GIT_DESCRIBE");
    let describe = std::env::var("SHEARTWIN_GIT_DESCRIBE").ok().or_else(|| {
        Command::new("git")
            .args(["describe", "--always", "--tags"])
            .output()
            .ok()
            .filter(|o| o.status.success())
            .and_then(|o| String::from_utf8(o.stdout).ok())
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
    });
    let version =
        describe.unwrap_or_else(|| std::env::var("CARGO_PKG_VERSION").unwrap_or_default());
    println!("cargo:rustc-env=SHEARTWIN_GIT_DESCRIBE={version}");
    println!("cargo:rustc-env=SHEARTWIN_PHYSICS_HASH={}", physics_hash());
}

/// SHA-256 (first 8 bytes, hex) of every file under `twin/src`, by path in sorted order:
/// a surrogate calibration records the physics code its particle runs came from.
fn physics_hash() -> String {
    use sha2::{Digest, Sha256};
    let root = std::path::Path::new("../twin/src");
    println!("cargo:rerun-if-changed=../twin/src");
    let mut files = Vec::new();
    let mut dirs = vec![root.to_path_buf()];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir)
            .expect("twin/src is readable")
            .flatten()
        {
            let path = entry.path();
            if path.is_dir() {
                dirs.push(path);
            } else {
                files.push(path);
            }
        }
    }
    files.sort();
    let mut hasher = Sha256::new();
    for path in files {
        let relative = path.strip_prefix(root).expect("under twin/src");
        hasher.update(relative.to_string_lossy().as_bytes());
        hasher.update([0]);
        hasher.update(std::fs::read(&path).expect("twin/src files are readable"));
    }
    hasher.finalize()[..8]
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}
