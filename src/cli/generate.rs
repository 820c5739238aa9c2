//! `infer generate`: a synthetic dataset from a scenario file, one worker process per shard
//! (the logic is `infer_experiment::generation`; this is its arguments and progress bar).
//!
//! libsumo runs one simulation per process, so the parent never embeds Python: it runs
//! `infer worker` processes through an executor (local processes, at most `--jobs` at a
//! time, or Ray tasks), each simulating one shard and writing it atomically into the output
//! folder, and records each finished shard in the manifest. Shard `i` depends only on the
//! scenario and `i`, so the dataset is the same bytes whatever `--jobs` or the executor is, and
//! a rerun after an interruption makes only the shards the manifest lacks.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use infer_experiment::generation::{Generation, GenerationEvent};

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

pub fn default_jobs() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

pub fn run(args: GenerateArgs) -> anyhow::Result<i32> {
    generate(&args)?;
    Ok(0)
}

/// Makes (or completes) the dataset `out` of `scenario`; the library face of `infer generate`.
pub fn generate_dataset(scenario: &Path, out: &Path, jobs: usize, shards: Option<u32>) -> anyhow::Result<()> {
    generate(&GenerateArgs {
        scenario: scenario.to_path_buf(),
        out: out.to_path_buf(),
        exec: ExecutorArgs::local(jobs),
        shards,
        force: false,
    })
}

fn generate(args: &GenerateArgs) -> anyhow::Result<()> {
    let generation =
        Generation { scenario: args.scenario.clone(), out: args.out.clone(), shards: args.shards, force: args.force };
    let plan = generation.plan()?;
    for note in &plan.notes {
        eprintln!("{note}");
    }
    let planned = plan.scenario.output.shards;
    let done = plan.manifest.shards.len();
    if done > 0 {
        eprintln!("resuming: {done} of {planned} shards already made");
    }
    let sim_per_shard = plan.scenario.simulation.warmup_s + plan.scenario.simulation.duration_s;
    let pending = plan.pending.len();
    let bar = ProgressBar::new((pending as f64 * sim_per_shard).ceil() as u64);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} s simulated  {msg}  eta {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let started = Instant::now();
    let executor = args.exec.executor()?;
    let exe = std::env::current_exe().context("locating the infer executable")?;
    let (mut new_scenes, mut new_frames, mut finished) = (0usize, 0usize, 0usize);
    let update = |bar: &ProgressBar, finished: usize, scenes: usize, frames: usize| {
        let secs = started.elapsed().as_secs_f64().max(1e-3);
        bar.set_prefix(format!("shards {}/{planned}", finished + done));
        bar.set_message(format!("{scenes} scenes, {frames} frames, {:.0} frames/s", frames as f64 / secs));
    };
    update(&bar, 0, 0, 0);
    let ray = matches!(executor, infer_exec::Executor::Ray(_));
    let result = generation.run(plan, &executor, &exe, &mut |event| {
        match event {
            GenerationEvent::Ready(what) if ray => bar.suspend(|| eprintln!("running {pending} shards on the {what}")),
            GenerationEvent::Ready(_) => {}
            GenerationEvent::Retry(what) => bar.suspend(|| eprintln!("Ray: {what}")),
            GenerationEvent::Simulated(s) => bar.inc(s as u64),
            GenerationEvent::Shard(entry) => {
                new_scenes += entry.scenes;
                new_frames += entry.frames;
                finished += 1;
                update(&bar, finished, new_scenes, new_frames);
            }
        }
        Ok(())
    });
    let manifest = match result {
        Ok(m) => m,
        Err(e) => {
            bar.abandon();
            return Err(e);
        }
    };
    bar.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    println!(
        "{}: {} shards ({} new), {} scenes, {} frames; new work in {:.1} s = {:.2} scenes/s, {:.0} frames/s",
        args.out.display(),
        manifest.shards.len(),
        finished,
        manifest.scenes,
        manifest.frames,
        secs,
        new_scenes as f64 / secs.max(1e-9),
        new_frames as f64 / secs.max(1e-9)
    );
    Ok(())
}
