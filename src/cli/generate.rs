//! `infer generate`: a synthetic dataset from a scenario file, one worker process per shard
//! (the logic is `infer_experiment::generation`; this is its arguments and progress bar).
//!
//! libsumo runs one simulation per process, so the parent never embeds Python: it runs
//! `infer worker` processes through an executor (local processes, at most `--jobs` at a
//! time, or Ray tasks), each simulating one shard and writing it atomically into the output
//! folder, and records each finished shard in the manifest. Shard `i` depends only on the
//! scenario and `i`, so the dataset is the same bytes whatever `--jobs` or the executor is, and
//! a rerun after an interruption makes only the shards the manifest lacks.

use std::path::PathBuf;

use clap::Args;

use infer_experiment::generation::{self, Generation};

use super::ExecutorArgs;

#[derive(Args, Debug)]
pub struct GenerateArgs {
    /// Scenario file (TOML; see scenarios/ and the README for the schema).
    #[arg(value_name = "SCENARIO.toml")]
    scenario: PathBuf,
    /// Dataset folder (created; an existing one of the same scenario is resumed).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    #[command(flatten)]
    exec: ExecutorArgs,
    /// Make this many shards instead of the scenario's `output.shards` (a quick look). Fewer
    /// than --out already holds is refused unless --force (which deletes the extra shards).
    #[arg(long, value_name = "N")]
    shards: Option<u32>,
    /// Replace a dataset of a different scenario found in --out, start over where its manifest
    /// is unreadable, or shrink it to --shards.
    #[arg(long)]
    force: bool,
}

pub fn run(args: GenerateArgs) -> anyhow::Result<i32> {
    let generation = Generation { scenario: args.scenario, out: args.out, shards: args.shards, force: args.force };
    generation::generate_with_progress(&generation, &args.exec.executor()?)?;
    Ok(0)
}
