//! `infer train`: its flags are the fields of [`TrainRequest`]; the job is the library's.

pub use infer_experiment::training::TrainRequest as TrainArgs;

pub fn run(args: TrainArgs) -> anyhow::Result<i32> {
    infer_experiment::training::train(args)?;
    Ok(0)
}
