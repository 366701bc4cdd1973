//! Where a long command stands, for the front end to show (library code draws nothing).

/// Sim time run so far of all a command will run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimProgress {
    /// Sim time run so far, and in all, s (summed over the runs of a command of several).
    pub done_s: f64,
    pub total_s: f64,
    /// Runs done and in all, for a command of several runs.
    pub runs: Option<(usize, usize)>,
}

impl SimProgress {
    /// `done_s` of `total_s`, in one run.
    pub fn of_one(done_s: f64, total_s: f64) -> SimProgress {
        SimProgress {
            done_s,
            total_s,
            runs: None,
        }
    }
}
