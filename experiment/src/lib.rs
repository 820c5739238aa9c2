//! The experiment layer of `infer`: what the commands run, as a library with its own tests.
//! The binary parses arguments and calls these.

pub mod sweep;

pub use sweep::{Sweep, SweepEvent, SweepFile, SweepOutcome, SweepResults};
