//! `infer sweep SWEEP.toml`: the arguments and the progress bar of
//! [`infer_experiment::Sweep::run`], which plans, caches and scores the cells.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use infer_experiment::{Sweep, SweepEvent};

#[derive(Args, Debug)]
pub struct SweepArgs {
    /// Sweep file (TOML; see the README).
    #[arg(value_name = "SWEEP.toml")]
    sweep: PathBuf,
    /// Output folder: results.json, results.md, cache/. Results record the minute they were
    /// made; set SOURCE_DATE_EPOCH (seconds since 1970) to fix it, so reruns give equal bytes.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Where the cells' `infer eval` processes run (each writes its report into --out/cache).
    #[command(flatten)]
    exec: super::ExecutorArgs,
    /// Ignore the cache and score every cell again (rarely needed: the cache key covers the
    /// sweep settings, the data's content, the checkpoint files and the running binary).
    #[arg(long)]
    recompute: bool,
}

pub fn run(args: SweepArgs) -> anyhow::Result<i32> {
    let sweep = Sweep::load(&args.sweep)?;
    let outcome = score(&sweep, &args.out, &args.exec.executor()?, args.recompute, "")
        .with_context(|| args.sweep.display().to_string())?;
    print!("{}", outcome.markdown);
    let (rows, cells) = (outcome.results.cells.len(), outcome.cells);
    // Seeds of one model are cells of their own, averaged into one row.
    let rows = if rows == cells { String::new() } else { format!("{rows} rows from ") };
    println!(
        "\n{rows}{cells} cells ({} computed, {} cached); results: {}",
        outcome.computed,
        cells - outcome.computed,
        args.out.join("results.json").display()
    );
    Ok(0)
}

/// Runs `sweep` into `out` through `executor` (every cell again with `recompute`) with a
/// progress bar over its cells, indented by `indent`.
pub fn score(
    sweep: &Sweep,
    out: &std::path::Path,
    executor: &infer_exec::Executor,
    recompute: bool,
    indent: &str,
) -> anyhow::Result<infer_experiment::SweepOutcome> {
    let worker = std::env::current_exe().context("locating the infer executable")?;
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{indent}cells [{{bar:30}}] {{pos}}/{{len}} {{msg}} eta {{eta}}"
        ))
        .expect("valid template")
        .progress_chars("=> "),
    );
    let outcome = sweep
        .run(out, &worker, executor, recompute, &mut |event| match event {
            SweepEvent::Planned { cells, cached } => {
                bar.set_length(cells as u64);
                bar.inc(cached as u64);
                bar.set_message(format!("({cached} cached)"));
            }
            SweepEvent::Ready(what) if matches!(executor, infer_exec::Executor::Ray(_)) => {
                // Read before `suspend`, which holds the bar's lock while its closure runs.
                let todo = bar.length().unwrap_or(0) - bar.position();
                bar.suspend(|| eprintln!("running {todo} cells on the {what}"));
            }
            SweepEvent::Ready(_) => {}
            SweepEvent::Retry(what) => bar.suspend(|| eprintln!("Ray: {what}")),
            SweepEvent::Scored(_) => bar.inc(1),
        })
        .inspect_err(|_| bar.abandon())?;
    bar.finish_and_clear();
    Ok(outcome)
}
