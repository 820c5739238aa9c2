//! `infer demo`: its flags are [`DemoArgs`]'s fields; the job is the library's.

pub use infer_experiment::demo::{DemoArgs, run};
