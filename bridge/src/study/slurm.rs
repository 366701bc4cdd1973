//! `sheartwin study --emit slurm`: the tasks a study still needs as two Slurm job arrays,
//! one array task per task: the measuring runs, then (after they all succeed) the timing
//! runs, one at a time on a whole node so that none is timed beside another. Each array task
//! is the same `sheartwin study FILE --out DIR --task K` that `--jobs` runs; its result file
//! lands in DIR, which must be on a file system the nodes share. `--collect` reads them.

use std::path::Path;

use super::local::missing;
use super::plan::{Plan, Task};
use super::task::Layout;
use crate::BridgeError;

/// What `emit` wrote.
pub struct Emitted {
    pub submit: std::path::PathBuf,
    pub runs: usize,
    pub timings: usize,
}

/// Writes `ROOT/slurm/{runs,timing}.sbatch` and `ROOT/slurm/submit.sh` for the missing tasks.
pub fn emit(
    exe: &Path,
    study_file: &Path,
    name: &str,
    plan: &Plan,
    layout: &Layout,
) -> Result<Emitted, BridgeError> {
    layout.create()?;
    let dir = layout.root.join("slurm");
    std::fs::create_dir_all(&dir).map_err(|e| BridgeError::io(&dir, e))?;
    let absolute = |p: &Path| std::path::absolute(p).map_err(|e| BridgeError::io(p, e));
    let (exe, study_file, root) = (
        absolute(exe)?,
        absolute(study_file)?,
        absolute(&layout.root)?,
    );
    let todo = missing(plan, layout);
    let (runs, timings): (Vec<usize>, Vec<usize>) = todo
        .iter()
        .partition(|&&k| matches!(plan.task(k), Some(Task::Run(_))));
    let job = |kind: &str, tasks: &[usize], extra: &str| {
        format!(
            "#!/bin/bash\n\
             # sheartwin study {name}: {count} {kind} task(s), written by `sheartwin study --emit slurm`.\n\
             #SBATCH --job-name=sheartwin-{name}-{kind}\n\
             #SBATCH --array={array}{extra}\n\
             #SBATCH --output={logs}/slurm-%A_%a.log\n\
             set -euo pipefail\n\
             exec {exe} study {study} --out {root} --task \"$SLURM_ARRAY_TASK_ID\" --plan-hash {hash}\n",
            hash = plan.hash(),
            count = tasks.len(),
            array = ranges(tasks),
            logs = quote(&root.join("logs")),
            exe = quote(&exe),
            study = quote(&study_file),
            root = quote(&root),
        )
    };
    let mut submit = String::from(
        "#!/bin/bash\n# Submits the study's Slurm arrays: the timing array starts after every run succeeded.\nset -euo pipefail\ncd \"$(dirname \"$0\")\"\n",
    );
    let mut after = String::new();
    if !runs.is_empty() {
        write(
            &dir.join("runs.sbatch"),
            &job("runs", &runs, "\n#SBATCH --cpus-per-task=1"),
        )?;
        submit.push_str("runs=$(sbatch --parsable \"$@\" runs.sbatch)\necho \"runs: job $runs\"\n");
        after = " --dependency=afterok:$runs".into();
    }
    if !timings.is_empty() {
        // `%1`: one timing task at a time; `--exclusive`: nothing else on its node.
        write(
            &dir.join("timing.sbatch"),
            &job("timing", &timings, "%1\n#SBATCH --exclusive"),
        )?;
        submit.push_str(&format!(
            "timing=$(sbatch --parsable{after} \"$@\" timing.sbatch)\necho \"timing: job $timing\"\n"
        ));
    }
    let path = dir.join("submit.sh");
    write(&path, &submit)?;
    Ok(Emitted {
        submit: path,
        runs: runs.len(),
        timings: timings.len(),
    })
}

fn write(path: &Path, text: &str) -> Result<(), BridgeError> {
    std::fs::write(path, text).map_err(|e| BridgeError::io(path, e))?;
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755))
        .map_err(|e| BridgeError::io(path, e))
}

/// A path as one shell word.
fn quote(path: &Path) -> String {
    format!("'{}'", path.display().to_string().replace('\'', r"'\''"))
}

/// `0-3,7,9-10`: Slurm's array syntax for sorted indices.
pub fn ranges(indices: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut k = 0;
    while k < indices.len() {
        let start = indices[k];
        let mut end = start;
        while k + 1 < indices.len() && indices[k + 1] == end + 1 {
            k += 1;
            end = indices[k];
        }
        parts.push(if start == end {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        k += 1;
    }
    parts.join(",")
}

#[cfg(test)]
mod tests {
    use super::ranges;

    #[test]
    fn indices_become_slurm_array_ranges() {
        assert_eq!(ranges(&[0, 1, 2, 3, 7, 9, 10]), "0-3,7,9-10");
        assert_eq!(ranges(&[5]), "5");
        assert_eq!(ranges(&[]), "");
    }
}
