//! One rule for every command that writes files: its outputs are checked before any work
//! starts. A file's directory must exist (nothing is created silently, except the default
//! `runs/` of `run` and the directory `export --csv` is asked to fill), an output is not a
//! directory, and no output is one of the command's inputs, compared as files (device and
//! inode), not as strings, so `./a.mcap`, a hard link or a symlink to the input are caught.

use std::os::unix::fs::MetadataExt;
use std::path::Path;

use crate::BridgeError;

/// The paths of optional arguments that were given, by flag: what [`check`] takes.
pub fn given<'a>(paths: &[(&'static str, Option<&'a Path>)]) -> Vec<(&'static str, &'a Path)> {
    paths
        .iter()
        .filter_map(|(flag, p)| p.map(|p| (*flag, p)))
        .collect()
}

/// Checks each output `(flag, path)` against the inputs `(flag, path)`.
pub fn check(outputs: &[(&str, &Path)], inputs: &[(&str, &Path)]) -> Result<(), BridgeError> {
    for (flag, out) in outputs {
        if out.is_dir() {
            return Err(BridgeError::Usage(format!(
                "{flag} {}: is a directory, not a file",
                out.display()
            )));
        }
        if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
            if !dir.is_dir() {
                return Err(BridgeError::Usage(format!(
                    "{flag} {}: the directory {} does not exist (create it first)",
                    out.display(),
                    dir.display()
                )));
            }
        }
        for (input_flag, input) in inputs {
            if same_file(out, input) {
                return Err(BridgeError::Usage(format!(
                    "{flag} {} is the input {input_flag} {}: refusing to overwrite it",
                    out.display(),
                    input.display()
                )));
            }
        }
    }
    for (k, (flag_a, a)) in outputs.iter().enumerate() {
        for (flag_b, b) in &outputs[k + 1..] {
            if same_file(a, b) || a == b {
                return Err(BridgeError::Usage(format!(
                    "{flag_a} {} and {flag_b} {} are the same file",
                    a.display(),
                    b.display()
                )));
            }
        }
    }
    Ok(())
}

/// Whether `a` and `b` are the same existing file (an output that does not exist yet is no
/// input).
fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_input_is_caught_whatever_its_spelling() {
        let dir = std::env::temp_dir().join(format!("sheartwin-outputs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let input = dir.join("trace.csv");
        std::fs::write(&input, "t\n").unwrap();
        let link = dir.join("link.csv");
        let _ = std::fs::remove_file(&link);
        std::fs::hard_link(&input, &link).unwrap();
        let dotted = dir.join(".").join("trace.csv");
        for out in [&input, &link, &dotted] {
            let e = check(&[("--out", out)], &[("CSV", &input)]).unwrap_err();
            assert!(e.to_string().contains("refusing to overwrite"), "{e}");
        }
        assert!(check(&[("--out", &dir.join("new.mcap"))], &[("CSV", &input)]).is_ok());
        let e = check(&[("--out", &dir.join("no/such/x.mcap"))], &[]).unwrap_err();
        assert!(e.to_string().contains("does not exist"), "{e}");
        let e = check(&[("--out", &dir)], &[]).unwrap_err();
        assert!(e.to_string().contains("is a directory"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
