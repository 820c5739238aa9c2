//! Argument definitions and dispatch.

mod bench;
mod benchmark;
mod check;
mod compare;
mod data;
mod demo;
mod diagnose;
mod ensemble;
mod eval;
mod export;
mod generate;
mod import_weights;
mod report;
mod seal;
mod sweep;
mod track;
mod train;
mod worker;

use clap::{Parser, Subcommand};

/// Vehicle trajectory prediction on bird's-eye-view grids: synthetic data from SUMO, real
/// KITTI grids, INFER networks, baselines and one ADE suite (INFER, IROS 2019).
///
/// Grids are 5 channels (target, vehicles, road, lane, obstacles) in the ego frame of each
/// time step: the ego sits at the middle of the left edge facing +column, its left towards
/// row 0; 512 x 512 cells of 0.25 m unless a size is given.
#[derive(Parser, Debug)]
#[command(name = "infer", version, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Inspect the data: per-sequence summary, or PNG renderings of grids.
    #[command(subcommand)]
    Data(data::DataCommand),
    /// Score a predictor with the ADE suite and print the table.
    #[command(
        after_help = "Examples:\n  infer eval --predictor cv                          # constant velocity on the KITTI folder, every fold\n  infer eval --model models/infer-skip-mean-position-kitti-64 --only-fold 0\n  infer eval --model kalman --data out/tour/lht --protocol strict --json out/kalman.json\n  infer eval --predictions my-model.json --per-track out/tracks.csv   # score predictions made elsewhere"
    )]
    Eval(eval::EvalArgs),
    /// Score two models on the same tracks: per horizon both ADEs, the mean per-track
    /// difference with a paired bootstrap 95% interval, and how many tracks each wins.
    ///
    /// Each model is a baseline (cv, ctrv, kalman, stationary, markov, frozen) or a checkpoint folder, e.g.
    /// `infer compare models/infer-skip-cv-prior-kitti-64 cv --only-fold 0`.
    #[command(
        after_help = "Examples:\n  infer compare ctrv cv\n  infer compare models/infer-skip-mean-position-kitti-64 cv --only-fold 0 --markdown out/vs-cv.md"
    )]
    Compare(compare::CompareArgs),
    /// Train an INFER network (the paper's curriculum, TBPTT, checkpoints, resume, fine-tune).
    #[command(
        after_help = "Examples:\n  infer train --out runs/default                     # the default recipe (an ensemble of seeds)\n  infer train --recipe mean-position-64 --seeds 1 --epochs 2 --out runs/small\n  infer train --out runs/ft --init models/infer-skip-mean-position-kitti-64 --data out/tour/lht --epochs 1\n  infer train --out runs/small --resume --epochs 4       # continue an interrupted or finished run"
    )]
    Train(train::TrainArgs),
    /// Evaluate a training recipe by nested cross-validation against every baseline: per
    /// split kind and outer fold, networks trained and validated inside the other folds, the
    /// outer fold scored once, pooled over every track with sequence-clustered intervals.
    #[command(
        after_help = "Examples:\n  infer benchmark --recipe mean-position-64 --seeds 3 --out out/benchmark\n  infer benchmark --out out/benchmark --no-train --results out/benchmark/benchmark.json\n  infer benchmark --train-fraction 0.25 --out out/b-kitti-25 --results out/kitti-25.json\n  infer benchmark --train-fraction 0.25 --init 'runs/pretrained/seed-{seed}/best' --out out/b-pre-25 --results out/pre-25.json --against out/kitti-25.json"
    )]
    Benchmark(benchmark::BenchmarkArgs),
    /// Make one model of several trained networks (e.g. training seeds): their positions
    /// averaged at every step, optionally each with its mirror image. Read like a checkpoint.
    #[command(
        after_help = "Examples:\n  infer ensemble --out runs/ens --mirror-average runs/a/seed-0/best runs/a/seed-1/best\n  infer ensemble --out runs/blend --blend cv runs/a/seed-0/best runs/a/seed-1/best"
    )]
    Ensemble(ensemble::EnsembleArgs),
    /// Generate a synthetic dataset from a scenario file: SUMO traffic, rapier2d layouts,
    /// the sensor model, written as hash-checked shards with a manifest (resumable).
    #[command(
        after_help = "Examples:\n  infer generate scenarios/town-grid-lht.toml --out out/lht\n  infer generate scenarios/highway-rht.toml --out out/hw --shards 8 --jobs 2   # resumes if interrupted\n  infer generate scenarios/town-grid-rht.toml --out out/big --executor ray --ray-address auto"
    )]
    Generate(generate::GenerateArgs),
    /// The worker process of `generate` and `sweep`: one job (a shard, a sweep cell), read as
    /// JSON from stdin. Started by those commands, locally or as Ray tasks; not for hand use.
    #[command(hide = true)]
    Worker(worker::WorkerArgs),
    /// Evaluate every model on every test set under every perturbation (cached cells in
    /// parallel processes): results.json, results.md and a transfer matrix.
    #[command(
        after_help = "Examples:\n  infer sweep sweeps/frame-rate.toml --out out/frame-rate --jobs 2\n  infer sweep sweeps/frame-rate.toml --refresh experiments/results/frame-rate.json --out out/frame-rate   # new statistics, nothing scored\n  infer report out/frame-rate/results.json --out out/frame-rate/report   # its HTML page"
    )]
    Sweep(sweep::SweepArgs),
    /// Multi-object-tracking use (paper Table V): associate each VoI's predicted position with
    /// the real detections of the next frames, scored against label_02, beside constant velocity.
    #[command(
        after_help = "Examples:\n  infer track --model ctrv\n  infer track --model models/infer-skip-mean-position-kitti-64 --detections labels --horizon-s 2 --protocol paper"
    )]
    Track(track::TrackArgs),
    /// Look at a trained network: per-step error curves against constant velocity and the copy
    /// solution (`frozen`), and strips of rolled-out maps of a few tracks (PNG).
    #[command(
        after_help = "Examples:\n  infer diagnose --out out/diag models/infer-skip-mean-position-kitti-64 --only-fold 0"
    )]
    Diagnose(diagnose::DiagnoseArgs),
    /// Import official PyTorch INFER / INFER-Skip weights (safetensors) as a checkpoint that
    /// `eval`, `compare`, `diagnose` and `train --init` read.
    #[command(
        after_help = "Examples:\n  infer import-weights ../shared/data/parity/infer_skip_64x64_3frames.safetensors --out runs/official --grid-size 64"
    )]
    ImportWeights(import_weights::ImportWeightsArgs),
    /// Seal checkpoints saved before checkpoints were sealed (every command refuses an unsealed one).
    #[command(after_help = "Examples:\n  infer seal runs/old-run/best runs/old-run/last")]
    Seal(seal::SealArgs),
    /// Write the scored episodes of a dataset as tensors for PyTorch (safetensors) with an
    /// index of their keys, metric states and scoring poses.
    #[command(after_help = "Examples:\n  infer export --out out/episodes --only-fold 0 --grid-size 128 --resolution 1")]
    Export(export::ExportArgs),
    /// Write an HTML page with PNG plots of a sweep's results.json.
    #[command(
        after_help = "Examples:\n  infer report out/sweep/results.json --out out/sweep/report\n  infer report out/sweep/results.json --benchmark experiments/results/benchmark.json --out out/report"
    )]
    Report(report::ReportArgs),
    /// Gates for CI: exit 1 with the reason when a bound is exceeded.
    #[command(subcommand)]
    Check(check::CheckCommand),
    /// Print speed figures (rasterised frames per second, ...).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Run the main job end to end: KITTI summary, renderings and baseline tables, small
    /// left- and right-hand synthetic sets, the transfer gate, a sweep with its HTML report,
    /// and a brief fine-tune of the committed checkpoint; prints where the report is.
    #[command(
        after_help = "Examples:\n  infer demo                                        # everything, into out/demo\n  infer demo --out out/demo2 --bootstrap 200"
    )]
    Demo(demo::DemoArgs),
}

pub use infer_experiment::options::{
    DataArgs, ExecutorArgs, KittiArgs, at_least_one, default_jobs, named, write_atomic,
};

/// Runs a parsed command; returns the exit code.
pub fn run(cli: Cli) -> anyhow::Result<i32> {
    match cli.command {
        Command::Data(c) => data::run(c),
        Command::Eval(a) => eval::run(a),
        Command::Compare(a) => compare::run(a),
        Command::Train(a) => train::run(a),
        Command::Benchmark(a) => benchmark::run(a),
        Command::Ensemble(a) => ensemble::run(a),
        Command::Generate(a) => generate::run(a),
        Command::Worker(a) => worker::run(a),
        Command::Sweep(a) => sweep::run(a),
        Command::Track(a) => track::run(a),
        Command::Report(a) => report::run(a),
        Command::Diagnose(a) => diagnose::run(a),
        Command::ImportWeights(a) => import_weights::run(a),
        Command::Export(a) => export::run(a),
        Command::Seal(a) => seal::run(a),
        Command::Check(c) => check::run(c),
        Command::Bench(c) => bench::run(c),
        Command::Demo(a) => demo::run(a),
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// clap checks an argument set (unique ids, valid conflicts) only in debug builds, and only
    /// when a subcommand is parsed; this walks every subcommand so a clash fails here instead of
    /// as a panic in the user's first run.
    #[test]
    fn every_subcommand_has_a_consistent_argument_set() {
        super::Cli::command().debug_assert();
    }

    /// The recipe names the README, the model cards and `experiments/` spell out: clap's
    /// derived names split words, not digits, so `MeanPosition64` needs its name stated.
    #[test]
    fn the_documented_recipe_names_parse() {
        use clap::Parser;
        for recipe in ["mean-position", "mean-position-64", "offset-head-64", "cv-prior", "paper-network", "paper"] {
            let parsed = super::Cli::try_parse_from(["infer", "train", "--out", "x", "--recipe", recipe]);
            assert!(parsed.is_ok(), "--recipe {recipe}: {}", parsed.err().unwrap());
        }
    }

    /// Every example in a subcommand's help parses: a renamed or removed flag fails here, not
    /// in the hands of a user who copied it.
    #[test]
    fn every_help_example_parses() {
        use clap::Parser;
        fn walk(cmd: &clap::Command, found: &mut Vec<String>) {
            if let Some(help) = cmd.get_after_help() {
                let text = help.to_string();
                let examples = text.split("Examples:").nth(1).unwrap_or_default();
                found.extend(examples.lines().map(str::trim).filter(|l| l.starts_with("infer ")).map(String::from));
            }
            cmd.get_subcommands().for_each(|c| walk(c, found));
        }
        let mut examples = Vec::new();
        walk(&super::Cli::command(), &mut examples);
        assert!(examples.len() >= 30, "{examples:?}");
        for line in examples {
            let words: Vec<&str> = line.split_whitespace().take_while(|w| !w.starts_with('#') && *w != ">").collect();
            if let Err(e) = super::Cli::try_parse_from(&words) {
                panic!("{line}: {e}");
            }
        }
    }
}
