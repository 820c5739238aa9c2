//! `infer worker`: one job of `generate` or `sweep`, read as a typed request on stdin.

use std::io::Read;

use anyhow::Context;
use clap::Args;

use infer_experiment::worker::WorkerRequest;

#[derive(Args, Debug)]
pub struct WorkerArgs {
    /// The job in words, as the starting command wrote it (checked against the request).
    what: String,
}

pub fn run(args: WorkerArgs) -> anyhow::Result<i32> {
    let mut text = String::new();
    std::io::stdin().read_to_string(&mut text).context("reading the worker request on stdin")?;
    WorkerRequest::parse(&text)?.run(&args.what, burn::tensor::Device::flex())?;
    Ok(0)
}
