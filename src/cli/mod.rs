//! Argument definitions and dispatch.

mod bench;
mod benchmark;
mod check;
mod compare;
mod data;
mod demo;
mod device;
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

use std::path::PathBuf;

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
        after_help = "Examples:\n  infer benchmark --recipe mean-position-64 --seeds 3 --out out/benchmark\n  infer benchmark --out out/benchmark --no-train --results out/benchmark/benchmark.json"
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
        after_help = "Examples:\n  infer sweep sweeps/frame-rate.toml --out out/frame-rate --jobs 2\n  infer report out/frame-rate/results.json --out out/frame-rate/report   # its HTML page"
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

/// Where worker processes run (`infer generate`'s shards, `infer sweep`'s cells).
#[derive(clap::Args, Debug, Clone)]
pub struct ExecutorArgs {
    /// Worker processes at once with `--executor local`; the CPUs of a private cluster with
    /// `--executor ray --ray-address local`.
    #[arg(long, short, default_value_t = generate::default_jobs(), value_parser = at_least_one)]
    pub jobs: usize,
    /// `local`: processes on this machine. `ray`: one Ray task per worker (one CPU each) on the
    /// cluster at --ray-address; outputs go to the same folder, so on a real cluster it must be
    /// on a file system every node mounts at the same path (NFS, a mounted bucket).
    #[arg(long, value_enum, default_value_t = ExecutorKind::Local)]
    pub executor: ExecutorKind,
    /// The Ray cluster: `host:port` of its head (`ray start --head` prints it), `auto` (the
    /// cluster this machine belongs to), or `local` (start a private one for this run).
    #[arg(long, value_name = "ADDRESS", env = "RAY_ADDRESS", default_value = "local")]
    pub ray_address: String,
    /// How often Ray retries a task whose worker process was killed (out of memory, a lost
    /// node); a worker that exits with an error is not retried.
    #[arg(long, value_name = "N", default_value_t = 3)]
    pub ray_retries: u32,
}

/// See [`ExecutorArgs::executor`].
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExecutorKind {
    /// Processes on this machine.
    Local,
    /// Tasks on a Ray cluster.
    Ray,
}

impl ExecutorArgs {
    /// The executor these options describe (for Ray, the venv that has the package).
    pub fn executor(&self) -> anyhow::Result<infer_exec::Executor> {
        Ok(match self.executor {
            ExecutorKind::Local => infer_exec::Executor::Local { jobs: self.jobs },
            ExecutorKind::Ray => infer_exec::Executor::Ray(infer_exec::RayCluster {
                address: self.ray_address.clone(),
                python: infer_sim::synth::sumo::ray_python().map_err(|e| anyhow::anyhow!("--executor ray: {e}"))?,
                local_cpus: self.jobs,
                max_retries: self.ray_retries,
            }),
        })
    }

    /// Local processes, `jobs` at a time.
    pub fn local(jobs: usize) -> Self {
        ExecutorArgs { jobs, executor: ExecutorKind::Local, ray_address: "local".into(), ray_retries: 3 }
    }
}

/// Where the KITTI folder is.
#[derive(clap::Args, Debug, Clone)]
pub struct KittiArgs {
    /// Folder with the KITTI layout (tracking/training/{label_02,poses,...}, raw/trajectories.json,
    /// raw/maps). Relative paths are from the working directory; set INFER_KITTI_ROOT once to
    /// run from anywhere.
    #[arg(long, value_name = "DIR", env = "INFER_KITTI_ROOT", default_value = infer_eval::kitti::DEFAULT_ROOT)]
    pub kitti_root: PathBuf,
    /// Leave out the raw drives that have no tracking labels (ego = track_0).
    #[arg(long)]
    no_raw_drives: bool,
}

/// Which scenes a command reads: the KITTI folder or a synthetic dataset folder.
#[derive(clap::Args, Debug, Clone)]
pub struct DataArgs {
    /// `kitti` (the folder given by --kitti-root) or a synthetic dataset folder made by
    /// `infer generate` (read through its manifest.json, every shard hash-checked).
    #[arg(long, value_name = "kitti|DIR", default_value = "kitti")]
    pub data: String,
    #[command(flatten)]
    pub kitti: KittiArgs,
}

impl DataArgs {
    /// `data` read with `like`'s KITTI options (another dataset named beside --data).
    pub fn named(data: &str, like: &DataArgs) -> DataArgs {
        DataArgs { data: data.to_string(), ..like.clone() }
    }

    /// Whether the KITTI folder is meant.
    pub fn is_kitti(&self) -> bool {
        self.data == "kitti"
    }

    /// Where the scenes come from.
    pub fn source(&self) -> infer_experiment::DataSource {
        infer_experiment::DataSource::named(&self.data, &self.kitti.kitti_root, !self.kitti.no_raw_drives)
    }

    /// The scenes, and a one-line name of the dataset for reports.
    pub fn load(&self) -> anyhow::Result<(Vec<infer_sim::Scene>, String)> {
        self.source().load()
    }
}

impl KittiArgs {
    /// The KITTI dataset with its detections and registration.
    pub fn load(&self) -> anyhow::Result<infer_eval::kitti::KittiDataset> {
        infer_experiment::DataSource::named("kitti", &self.kitti_root, !self.no_raw_drives).kitti()
    }
}

/// `--predictor`'s choices, read from the registries (the baselines, then the architectures),
/// each listed with its line in `--help`.
pub fn predictor_names() -> impl clap::builder::TypedValueParser<Value = infer_experiment::PredictorName> {
    use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
    let names =
        infer_experiment::PredictorName::all().into_iter().map(|p| PossibleValue::new(p.name()).help(p.about()));
    PossibleValuesParser::new(names)
        .map(|name: String| infer_experiment::PredictorName::named(&name).expect("a name the parser offered"))
}

/// A `--flag NAME` over a registry ([`infer_sim::Named`]): its names, each with its line in
/// `--help`, are the choices.
pub fn named<T: infer_sim::Named + std::fmt::Debug>() -> impl clap::builder::TypedValueParser<Value = T> {
    use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
    PossibleValuesParser::new(T::ALL.iter().map(|v| PossibleValue::new(v.name()).help(v.about())))
        .map(|name: String| T::named(&name).expect("a name the parser offered"))
}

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

/// A count option that must be at least 1 (`--bootstrap 0` would print zero-width intervals,
/// `--jobs 0` run nothing): refused by the parser with the option's name.
pub fn at_least_one(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(e.to_string()),
    }
}

/// Writes `text` to `path` through a temporary file and a rename, so no partial file is left.
pub fn write_atomic(path: &std::path::Path, text: &str) -> anyhow::Result<()> {
    use anyhow::Context;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let tmp = path.with_extension("tmp");
    write_or_remove(&tmp, text, |p, t| std::fs::write(p, t))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
}

/// `write(tmp, text)`, removing `tmp` if it fails: a full disk leaves a short (often empty)
/// file behind, and no partial output is the rule.
fn write_or_remove(
    tmp: &std::path::Path,
    text: &str,
    write: impl Fn(&std::path::Path, &str) -> std::io::Result<()>,
) -> anyhow::Result<()> {
    use anyhow::Context;
    write(tmp, text).or_else(|e| {
        let _ = std::fs::remove_file(tmp);
        Err(e).with_context(|| format!("writing {}", tmp.display()))
    })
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
        for recipe in ["mean-position", "mean-position-64", "cv-prior", "paper-network", "paper"] {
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

    #[test]
    fn a_write_that_fails_half_way_leaves_no_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let tmp = dir.path().join("r.tmp");
        let full_disk = |p: &std::path::Path, t: &str| {
            std::fs::write(p, &t[..t.len() / 2])?;
            Err(std::io::Error::from_raw_os_error(28)) // ENOSPC
        };
        let err = super::write_or_remove(&tmp, "{\"horizons\": []}", full_disk).unwrap_err();
        assert!(format!("{err:#}").contains("r.tmp"), "{err:#}");
        assert!(!tmp.exists());
    }
}
