//! `infer track`: its flags are [`TrackArgs`]'s fields; the job is the library's.

pub use infer_experiment::tracking::TrackArgs;

pub fn run(args: TrackArgs) -> anyhow::Result<i32> {
    infer_experiment::tracking::run(args)?;
    Ok(0)
}
