//! The subcommands that are front ends only: they drive the twin's library (`twin`) and
//! print, with nothing the rest of the crate reuses.

pub mod continuum;
pub mod figure;
pub mod progress;
pub mod simulate;
pub mod study;
