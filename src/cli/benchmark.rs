//! `infer benchmark`: a training recipe by nested cross-validation, against every baseline.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use infer_eval::{EpisodeFilter, Protocol};
use infer_experiment::benchmark::{self, BenchmarkConfig, FoldRun};
use infer_experiment::evaluation::NetworkOptions;
use infer_experiment::lock::FolderLock;

use super::DataArgs;
use infer_eval::SplitKind;
use infer_experiment::training::{self, Recipe, TrainRequest};

/// Evaluate a training recipe the way a paper would (nested cross-validation).
///
/// For each split kind and each outer fold k of --folds, `--seeds` networks train on the other
/// folds, with fold k + 1 (mod F) from among them validating (best epoch, blend weights); the
/// fitted baselines (the Kalman filter's noise, the ridge regression on the observed track)
/// are fitted on the same training windows and validation tracks; then fold k is scored once,
/// under both protocols. The predictions pool over every track, and every interval resamples
/// sequences. Finished networks are kept in `--out` and reused: an interrupted benchmark goes
/// on where it stopped, and `--no-train` scores whatever folds are finished (the baselines on
/// all of them).
///
/// Examples:
///
/// `infer benchmark --recipe mean-position-64 --seeds 3 --out out/benchmark`
///
/// `infer benchmark --out out/benchmark --no-train --results experiments/results/benchmark.json`
#[derive(Args, Debug)]
pub struct BenchmarkArgs {
    /// Folder of the trained networks (`<split>/fold-<k>/seed-<s>/`).
    #[arg(long, value_name = "DIR", default_value = "out/benchmark")]
    out: PathBuf,
    /// The results (JSON; the Markdown table is written beside it).
    #[arg(long, value_name = "FILE", default_value = "out/benchmark/benchmark.json")]
    results: PathBuf,
    #[command(flatten)]
    data: DataArgs,
    /// The recipe whose networks are benchmarked (`infer train --recipe`).
    #[arg(long, default_value = "mean-position-64", value_parser = super::named::<Recipe>())]
    recipe: Recipe,
    /// Networks per outer fold (training seeds --seed onwards); with more than one, their
    /// ensemble and its blend with constant velocity are scored too.
    #[arg(long, default_value_t = 3, value_parser = super::at_least_one)]
    seeds: usize,
    /// The first training seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Outer folds.
    #[arg(long, default_value_t = 5)]
    folds: usize,
    /// Seed of the fold assignment.
    #[arg(long, default_value_t = 0)]
    fold_seed: u64,
    /// Split kinds, each benchmarked on its own.
    #[arg(long, value_delimiter = ',', default_value = "trajectories,sequences", value_parser = super::named::<SplitKind>())]
    splits: Vec<SplitKind>,
    /// The scored tracks.
    #[arg(long, default_value = "paper", value_parser = super::named::<EpisodeFilter>())]
    filter: EpisodeFilter,
    /// Score what is trained; train nothing.
    #[arg(long)]
    no_train: bool,
    /// Networks trained at once (about one core and 1.5 GB each).
    #[arg(long, short, default_value_t = super::default_jobs(), value_parser = super::at_least_one)]
    jobs: usize,
    /// Bootstrap resamples of every interval.
    #[arg(long, default_value_t = 1000, value_parser = super::at_least_one)]
    bootstrap: usize,
    /// Train every network (and fit the fitted baselines) on this share (0-1] of its folds'
    /// training vehicles: nested subsets seeded by --fold-seed, as `infer train
    /// --train-fraction` (one point of a learning curve).
    #[arg(long, default_value_t = 1.0)]
    train_fraction: f64,
    /// Fine-tune every network from this checkpoint, `{seed}` standing for its training seed
    /// (e.g. `models/pretrained-seed{seed}`: seed N of each fold starts from pretrained seed N).
    #[arg(long, value_name = "CHECKPOINT")]
    init: Option<String>,
    /// Epochs of every network (default: the recipe's).
    #[arg(long, value_parser = super::at_least_one)]
    epochs: Option<usize>,
    /// Another benchmark's results (JSON) on the same folds and tracks: its networks are set
    /// against these, paired by track and by seed (e.g. fine-tuned from pretraining against
    /// trained on KITTI alone), in the tables as `network - network of FILE`.
    #[arg(long, value_name = "FILE")]
    against: Option<PathBuf>,
}

pub fn run(args: BenchmarkArgs) -> anyhow::Result<i32> {
    let recipe = args.recipe.defaults();
    let filter = args.filter;
    let stride = recipe.window_stride_s;
    // The data record `infer train` writes for this recipe (see train::config).
    let train_filter: Option<EpisodeFilter> = Some(recipe.train_filter).filter(|f| stride > 0.0 || *f != filter);
    let cfg = BenchmarkConfig {
        folds: args.folds,
        fold_seed: args.fold_seed,
        filter,
        train_filter,
        window_stride_s: (stride > 0.0).then_some(stride),
        splits: args.splits.clone(),
        protocols: vec![Protocol::Paper, Protocol::Strict],
        seeds: args.seeds,
        first_seed: args.seed,
        ensemble: args.seeds > 1,
        mirror_average: recipe.mirror_average,
        horizons_s: vec![1.0, 2.0, 3.0, 4.0],
        bootstrap: args.bootstrap,
        bootstrap_seed: 0,
        train_fraction: args.train_fraction,
        init: args.init.clone(),
        epochs: args.epochs,
    };
    anyhow::ensure!(args.folds >= 3, "--folds must be at least 3 (a test fold, a validation fold, training)");
    anyhow::ensure!(
        args.train_fraction > 0.0 && args.train_fraction <= 1.0,
        "--train-fraction {} is not a share in (0, 1]",
        args.train_fraction
    );
    for seed in (0..args.seeds as u64).map(|i| args.seed + i) {
        if let Some(init) = cfg.init_of(seed) {
            anyhow::ensure!(
                init.join("config.json").exists(),
                "--init: {} (seed {seed}) is not a checkpoint folder (no config.json)",
                init.display()
            );
        }
    }
    // Read before hours of training, so that a wrong file fails now.
    let against = args
        .against
        .as_ref()
        .map(|p| benchmark::BenchmarkResults::read(p).map(|r| (p.display().to_string(), r)))
        .transpose()?;
    let runs = cfg.runs(&args.out);
    // Scoring alone only reads the networks: it may run beside a training benchmark.
    let _lock = (!args.no_train).then(|| FolderLock::acquire(&args.out, "infer benchmark")).transpose()?;
    if !args.no_train {
        train_all(&args, &cfg, &runs)?;
    }
    let (scenes, dataset) = args.data.load()?;
    let bar = indicatif::ProgressBar::new_spinner();
    let mut results =
        benchmark::score(&cfg, args.recipe.name(), &scenes, &dataset, &runs, &NetworkOptions::default(), &|m| {
            bar.set_message(m.to_string());
            bar.tick();
        })?;
    bar.finish_and_clear();
    if let Some((name, other)) = &against {
        results.pair_networks(other, name)?;
    }
    results.write(&args.results)?;
    let md = args.results.with_extension("md");
    let table = results.to_markdown();
    infer_experiment::options::write_atomic(&md, &table)?;
    print!("{table}");
    println!("\nresults: {} and {}", args.results.display(), md.display());
    Ok(0)
}

/// Trains every unfinished network, `--jobs` at once (each resumes where it stopped).
fn train_all(args: &BenchmarkArgs, cfg: &BenchmarkConfig, runs: &[FoldRun]) -> anyhow::Result<()> {
    let todo: Vec<&FoldRun> = runs.iter().filter(|r| !r.finished()).collect();
    eprintln!(
        "benchmark: {} of {} networks to train ({} at once)",
        todo.len(),
        runs.len(),
        args.jobs.min(todo.len().max(1))
    );
    training::in_parallel(todo.len(), args.jobs, |i| {
        let run = todo[i];
        let label = format!("{}/fold-{}/seed-{}", benchmark::split_name(run.split), run.test_fold, run.seed);
        eprintln!("benchmark: training {label} in {}", run.dir.display());
        let request = TrainRequest::fold_run(args.recipe, cfg, run, &args.data, &label, args.jobs > 1)?;
        training::train(request).with_context(|| format!("training {label}"))
    })
}
