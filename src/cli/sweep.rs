//! `infer sweep SWEEP.toml`: the arguments and the progress bar of
//! [`infer_experiment::Sweep::run`], which plans, caches and scores the cells.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use infer_experiment::Sweep;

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
    /// Score nothing: recompute the verdicts, standings and transfer matrix of this
    /// results.json of the sweep (written by an older build, say) from the per-track results
    /// its cells keep, into --out. How committed results take up new statistics.
    #[arg(long, value_name = "RESULTS.json", conflicts_with = "recompute")]
    refresh: Option<PathBuf>,
}

pub fn run(args: SweepArgs) -> anyhow::Result<i32> {
    let sweep = Sweep::load(&args.sweep)?;
    if let Some(results) = &args.refresh {
        let outcome = sweep.refresh(results, &args.out)?;
        print!("{}", outcome.markdown);
        println!("\n{} cells, none scored; results: {}", outcome.cells, args.out.join("results.json").display());
        return Ok(0);
    }
    let outcome =
        infer_experiment::sweep::run_with_progress(&sweep, &args.out, &args.exec.executor()?, args.recompute, "")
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
