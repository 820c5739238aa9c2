//! `infer report RESULTS... --out DIR`: an HTML page with PNG plots of a sweep's results, and
//! of further sweeps (experiments) below it.

use std::path::PathBuf;

use clap::Args;

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// `results.json` written by `infer sweep`; more than one: the first is the page's own sweep
    /// (every plot and figure), each further one an experiment section below it (its standings,
    /// verdicts, ADE plots, transfer matrix and cells; no figures, which re-run the models).
    #[arg(value_name = "RESULTS", required = true, num_args = 1..)]
    results: Vec<PathBuf>,
    /// Output folder: index.html and its PNGs.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// The results of `infer benchmark` (its JSON), shown first on the page.
    #[arg(long, value_name = "FILE")]
    benchmark: Option<PathBuf>,
    /// A TrueType font for the plots' text (default: DejaVu Sans, built into the binary).
    #[arg(long, value_name = "FILE")]
    font: Option<PathBuf>,
}

pub fn run(args: ReportArgs) -> anyhow::Result<i32> {
    infer_experiment::report::write(&args.results, &args.out, args.benchmark.as_deref(), args.font.as_deref())?;
    println!("report: {}", args.out.join("index.html").display());
    Ok(0)
}
