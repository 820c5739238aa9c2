//! A training job: [`TrainRequest`] (what `infer train` is told) and [`train`], which runs it:
//! one network, or several seeds trained a few at once and written as one ensemble (optionally
//! blended with a baseline), each run resumable, with a progress bar or, beside others, one
//! line per epoch.

use std::path::{Path, PathBuf};

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use infer_eval::{EpisodeFilter, Protocol, SplitKind};
use infer_model::checkpoint;
use infer_model::config::ChannelSet;
use infer_model::training::{DataRecord, Event, MixRecord};
use infer_model::{
    AugmentConfig, Feedback, InferNetConfig, MapKind, ModelConfig, PriorConfig, Trainer, TrainingConfig, TrainingData,
    Upsampling, View,
};
use infer_sim::{Channel, Named};

use super::{ModelFlag, Recipe, Split, fine_tune_model, loss_for, mix_training, split, split_record, start_fresh};
use crate::lock::FolderLock;
use crate::options::{DataArgs, DeviceArg, at_least_one, default_jobs, named, plural};

/// An input channel a network is trained without (`infer train --drop`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropChannel {
    /// The road surface.
    Road,
    /// Lane markings.
    Lane,
    /// Obstacles.
    Obstacles,
    /// The other vehicles.
    Vehicles,
}

impl Named for DropChannel {
    const ALL: &'static [Self] = &[DropChannel::Road, DropChannel::Lane, DropChannel::Obstacles, DropChannel::Vehicles];

    fn name(self) -> &'static str {
        self.channel().name()
    }

    fn about(self) -> &'static str {
        match self {
            DropChannel::Road => "the road surface",
            DropChannel::Lane => "lane markings",
            DropChannel::Obstacles => "obstacles",
            DropChannel::Vehicles => "the other vehicles",
        }
    }
}

impl DropChannel {
    /// The grid channel it is.
    pub fn channel(self) -> Channel {
        match self {
            DropChannel::Road => Channel::Road,
            DropChannel::Lane => Channel::Lane,
            DropChannel::Obstacles => Channel::Obstacles,
            DropChannel::Vehicles => Channel::Vehicles,
        }
    }
}

/// How a logits map becomes a position, and so what trains it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Position {
    /// The map's peak refined below the cell size; trained by cross-entropy to the label.
    Peak,
    /// The spatial softmax's expected position (soft-argmax); trained by its distance to the
    /// truth (plus the cross-entropy, weighted).
    Mean,
}

impl Named for Position {
    const ALL: &'static [Self] = &[Position::Peak, Position::Mean];

    fn name(self) -> &'static str {
        match self {
            Position::Peak => "peak",
            Position::Mean => "mean",
        }
    }

    fn about(self) -> &'static str {
        match self {
            Position::Peak => "the map's peak refined below the cell size; trained by cross-entropy to the label",
            Position::Mean => {
                "the spatial softmax's expected position (soft-argmax); trained by its distance to the truth (plus --ce-weight times the cross-entropy)"
            }
        }
    }
}

/// Everything a training job is told: the network, its recipe and the options the recipe
/// leaves open, the data and its split, the output folder. `infer train`'s flags are its fields.
#[derive(clap::Args, Debug, Clone)]
pub struct TrainRequest {
    /// Output folder: `last/` (resumable checkpoint) and `best/` (best validation ADE).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The scenes that train, validate and are held out.
    #[command(flatten)]
    pub data: DataArgs,
    /// Mix another dataset into the training windows (repeatable): `DIR` or `DIR:WEIGHT`, a
    /// folder made by `infer generate` or `infer data import`. Every run of its vehicles passing
    /// --train-filter trains, windowed as --window-stride-s; none of it validates or is scored
    /// (validation and the held-out fold stay on --data). WEIGHT (default 1) is how many times
    /// per epoch each of its windows is used: `2` twice, `0.5` a seeded half. Example:
    /// `--mix data/pretraining/grid-rht-10hz-rays:0.5`.
    #[arg(long, value_name = "DIR[:WEIGHT]")]
    pub mix: Vec<String>,
    /// How many times per epoch each of --data's own training windows is used beside a --mix
    /// (as a mix's WEIGHT).
    #[arg(long, value_name = "WEIGHT", default_value_t = 1.0)]
    pub data_weight: f64,
    /// The set of defaults for the options marked "recipe".
    #[arg(long, default_value = "mean-position", value_parser = named::<Recipe>())]
    pub recipe: Recipe,
    /// Network [default: infer-skip].
    #[arg(long, value_parser = named::<infer_model::Architecture>())]
    pub architecture: Option<infer_model::Architecture>,
    /// Recipe: input grid cells per side (multiple of 8). 256 is the paper's (x 0.5 m);
    /// mean-position uses 128 x 1 m, the others 64 x 2 m: the same 128 m x 128 m view.
    #[arg(long)]
    pub grid_size: Option<usize>,
    /// Recipe: metres per cell.
    #[arg(long)]
    pub resolution: Option<f64>,
    /// Recipe: standard deviation of the target and label Gaussian, metres (about one cell).
    #[arg(long)]
    pub target_sigma: Option<f64>,
    /// Recipe: read the constant-velocity prior and observed-track channels (`true`/`false`).
    #[arg(long, value_name = "BOOL")]
    pub prior: Option<bool>,
    /// Recipe: weight of the constant-velocity log-prior added to the output logits (0: input
    /// channels only; 1: as sharp as the label). With --init it replaces the checkpoint's gain
    /// (fine-tuning the network's map fused with constant velocity's).
    #[arg(long)]
    pub prior_gain: Option<f64>,
    /// Seconds of observed track drawn in the history channel (0: no history channel)
    /// [default: 2].
    #[arg(long)]
    pub history_s: Option<f64>,
    /// Recipe: also read the constant-turn-rate position as a channel (a second motion
    /// hypothesis; `true`/`false`).
    #[arg(long, value_name = "BOOL", num_args = 0..=1, default_missing_value = "true")]
    pub turn_channel: Option<bool>,
    /// Recipe: what the output map is.
    #[arg(long, value_parser = named::<MapKind>())]
    pub map: Option<MapKind>,
    /// Recipe: how a logits map becomes a position (and what loss trains it).
    #[arg(long, value_parser = named::<Position>())]
    pub position: Option<Position>,
    /// --position mean: weight of the cross-entropy beside the distance.
    #[arg(long, default_value_t = 0.1)]
    pub ce_weight: f64,
    /// Likelihood maps: factor on the MSE's label (default: cells per map, H x W, as the official code).
    #[arg(long)]
    pub label_scale: Option<f64>,
    /// Recipe: what the rollout feeds back.
    #[arg(long, value_parser = named::<Feedback>())]
    pub feedback: Option<Feedback>,
    /// Recipe: start the classifier at zero instead of the official init (`true`/`false`).
    #[arg(long, value_name = "BOOL")]
    pub zero_classifier: Option<bool>,
    /// Recipe: how the decoder upsamples.
    #[arg(long, value_parser = named::<Upsampling>())]
    pub upsampling: Option<Upsampling>,
    /// Recipe: a head beside the heatmap that regresses each position as an offset from the
    /// constant-velocity extrapolation, in the target's frame (`true`/`false`; needs the prior
    /// channels and `--position mean`).
    #[arg(long, value_name = "BOOL")]
    pub offset_head: Option<bool>,
    /// Where the grids are centred: on the ego, frame by frame (the paper), or once on the
    /// target's last observed pose with three quarters of the grid ahead of it (needs `--map logits`).
    #[arg(long, value_parser = named::<View>())]
    pub view: Option<View>,
    /// Adam's epsilon (PyTorch's and the official code's; burn's own default is 1e-5).
    #[arg(long, default_value_t = 1e-8)]
    pub adam_epsilon: f64,
    /// Channel ablation: train without these input channels (the network does not read them),
    /// comma-separated; the same spelling as `infer eval --drop`.
    #[arg(long, value_parser = named::<DropChannel>(), value_delimiter = ',', value_name = "CHANNEL,...")]
    pub drop: Vec<DropChannel>,
    /// Future-information protocol the inputs are built under.
    #[arg(long, default_value = "paper", value_parser = named::<Protocol>())]
    pub protocol: Protocol,
    /// Recipe: epochs.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Recipe: epochs of one-step prediction before autoregressive rollout.
    #[arg(long)]
    pub curriculum_epochs: Option<usize>,
    /// Phase the rollout in over this many epochs after the curriculum (scheduled sampling: a
    /// future step feeds back the output with probability rising to 1); 0 = the paper.
    #[arg(long, default_value_t = 0)]
    pub rollout_ramp_epochs: usize,
    /// Recipe: tracks per batch (1 = the paper).
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Steps per truncated-BPTT window.
    #[arg(long, default_value_t = 5)]
    pub tbptt: usize,
    /// Recipe: the first N steps of each track only warm the state up (no loss, no
    /// backpropagation; at most the observed frames but one).
    #[arg(long)]
    pub warmup_steps: Option<usize>,
    /// Recipe: Adam learning rate.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Weight of the safety loss on obstacle cells (the official runs left it out).
    #[arg(long, default_value_t = 0.0)]
    pub safety_weight: f64,
    /// Seed of weights, shuffles and augmentation (of the first network with --seeds).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Recipe: train this many networks, seeds --seed, --seed + 1, ..., each a run of its own
    /// in OUT/seed-S (--resume continues them), and make OUT an ensemble of their best
    /// models (`ensemble.json`: their positions averaged, `infer ensemble`), which every
    /// command reads as one model. 1: one network, its run in OUT itself.
    #[arg(long, value_parser = at_least_one)]
    pub seeds: Option<usize>,
    /// Recipe: with several --seeds, average each network with its prediction on the mirrored
    /// scene too (`true`/`false`; twice the inference time).
    #[arg(long)]
    pub mirror_average: Option<bool>,
    /// Recipe: with several --seeds, blend the ensemble with this baseline (`cv`, `ctrv`,
    /// `markov`, `frozen`; `none`: no blend), one weight per second ahead fitted on the
    /// networks' validation fold once they are trained (`infer ensemble --blend`).
    #[arg(long, value_name = "BASELINE|none")]
    pub blend: Option<String>,
    /// With several --seeds, train this many networks at once, a thread each (the flex backend
    /// keeps about one core busy per network, so on 2 cores two at once halve the time; each
    /// network is the same bytes either way; about 1.5 GB of memory each on KITTI). Their
    /// progress bars give way to one line per epoch, named by the network's folder. Default:
    /// the CPUs.
    #[arg(long, short, default_value_t = default_jobs(), value_parser = at_least_one)]
    pub jobs: usize,
    /// Set for a network trained beside others: no progress bar, epoch lines prefixed by it.
    #[arg(skip)]
    pub label: Option<String>,
    /// Recipe: probability of mirroring a track (left/right-hand traffic).
    #[arg(long)]
    pub mirror_prob: Option<f64>,
    /// Largest random view rotation, degrees.
    #[arg(long, default_value_t = 0.0)]
    pub rotate_deg: f64,
    /// Largest random view shift, metres.
    #[arg(long, default_value_t = 0.0)]
    pub shift_m: f64,
    /// Probability of blanking each context channel of a track.
    #[arg(long, default_value_t = 0.0)]
    pub channel_dropout: f64,
    /// Folds (the ADE suite's assignment, same seed as `infer eval --seed`).
    #[arg(long, default_value_t = 5)]
    pub folds: usize,
    /// Fold used for validation and best-model selection.
    #[arg(long, default_value_t = 1)]
    pub val_fold: usize,
    /// Fold held out entirely (score it later with `infer eval --only-fold`).
    #[arg(long, default_value_t = 0)]
    pub test_fold: usize,
    /// Fold split.
    #[arg(long, default_value = "trajectories", value_parser = named::<SplitKind>())]
    pub split: SplitKind,
    /// The scored episodes that folds are assigned over and validation uses (the filter
    /// `infer eval` scores with, so its `--only-fold` is the held-out fold).
    #[arg(long, default_value = "paper", value_parser = named::<EpisodeFilter>())]
    pub filter: EpisodeFilter,
    /// Recipe: runs that training windows come from (`loose`: every run of at least 3 s).
    /// Vehicles with an episode in the validation or test fold never train.
    #[arg(long, value_parser = named::<EpisodeFilter>())]
    pub train_filter: Option<EpisodeFilter>,
    /// Recipe: seconds between training windows along a run (0: one window per run).
    #[arg(long)]
    pub window_stride_s: Option<f64>,
    /// Seed of the fold assignment.
    #[arg(long, default_value_t = 0)]
    pub fold_seed: u64,
    /// Train on this share (0-1] of the training vehicles: a subset seeded by --fold-seed,
    /// smaller shares nested in larger ones (learning curves at equal data).
    #[arg(long, default_value_t = 1.0)]
    pub train_fraction: f64,
    /// Start from this checkpoint's weights (fine-tuning): its network, grids, prior, map and
    /// feedback are kept (but --prior-gain, if given); the recipe still sets the training options.
    #[arg(long, value_name = "CHECKPOINT")]
    pub init: Option<PathBuf>,
    /// Freeze the encoder while fine-tuning.
    #[arg(long)]
    pub freeze_encoder: bool,
    /// Continue the interrupted run in --out (its `last/` checkpoint). Every other option is
    /// taken from the run, except `--epochs`, which extends it (a finished run included:
    /// `--resume --epochs 8` trains a 3-epoch run's epochs 3 to 7, exactly as an 8-epoch run
    /// would have, Adam state and best model carried over).
    #[arg(long)]
    pub resume: bool,
    /// Start over in an --out that already holds a run: its `last/` and `best/` are deleted
    /// first (without it such an --out is refused, so a finished run is never overwritten).
    #[arg(long, conflicts_with = "resume")]
    pub force: bool,
    /// Save `last/` every N optimiser steps.
    #[arg(long, default_value_t = 200)]
    pub checkpoint_every: usize,
    /// Compute device.
    #[arg(long, value_enum, default_value_t = DeviceArg::Flex)]
    pub device: DeviceArg,
    /// Data-parallel training over this many devices of --device's kind (GPUs 0..N-1): each
    /// batch is split between them, gradients are summed on the first every step and the
    /// weights sent back, which trains the same network as one device with the same
    /// --batch-size up to float rounding. With flex the replicas share the one CPU device
    /// (no faster; a check of the wiring).
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = at_least_one)]
    pub devices: usize,
}

impl TrainRequest {
    /// A job for `out` with every other option at its default (what `infer train` does given
    /// only its output folder).
    pub fn defaults(out: &Path) -> Self {
        TrainRequest { out: out.to_path_buf(), ..crate::options::defaults(&["out"]) }
    }

    /// One network of `infer benchmark`: `run`'s split, folds and seed, the benchmark's share
    /// of the training vehicles, starting checkpoint and epochs where it sets them, the
    /// recipe's settings otherwise, resuming it when it has started; `label` names it in its
    /// epoch lines when it trains beside others (`quiet`: no progress bar).
    pub fn fold_run(
        recipe: Recipe,
        cfg: &crate::benchmark::BenchmarkConfig,
        run: &crate::benchmark::FoldRun,
        data: &DataArgs,
        label: &str,
        quiet: bool,
    ) -> anyhow::Result<Self> {
        Ok(TrainRequest {
            data: data.clone(),
            recipe,
            seeds: Some(1),
            seed: run.seed,
            split: run.split,
            folds: cfg.folds,
            fold_seed: cfg.fold_seed,
            filter: cfg.filter,
            test_fold: run.test_fold,
            val_fold: run.val_fold,
            train_fraction: cfg.train_fraction,
            init: cfg.init_of(run.seed),
            epochs: cfg.epochs,
            resume: checkpoint::last(&run.dir).exists(),
            label: quiet.then(|| label.to_string()),
            jobs: 1,
            ..TrainRequest::defaults(&run.dir)
        })
    }

    /// The demo's fine-tune: `init` (a committed checkpoint) trained one short epoch on `data`
    /// (a synthetic set, one window per run) into `out`, afresh, on the checkpoint's own grid,
    /// with folds 3 (validation fold 1, fold 0 held out).
    pub fn short_fine_tune(init: &Path, data: DataArgs, out: &Path) -> anyhow::Result<Self> {
        let cfg = checkpoint::load_config(init)
            .with_context(|| format!("reading the committed checkpoint {}", init.display()))?;
        let m = &cfg.model;
        Ok(TrainRequest {
            init: Some(init.to_path_buf()),
            data,
            force: true,
            epochs: Some(1),
            curriculum_epochs: Some(0),
            grid_size: Some(m.grid_size),
            resolution: Some(m.resolution),
            target_sigma: Some(m.target_sigma),
            batch_size: Some(4),
            lr: Some(1e-4),
            filter: EpisodeFilter::LOOSE,
            window_stride_s: Some(0.0),
            folds: 3,
            val_fold: 1,
            test_fold: 0,
            ..TrainRequest::defaults(out)
        })
    }
}

/// Runs the job: one network in `request.out`, or with several seeds each network in
/// `OUT/seed-S` and their ensemble in `OUT`. Progress goes to the terminal.
pub fn train(args: TrainRequest) -> anyhow::Result<()> {
    let recipe = args.recipe.defaults();
    // Fine-tuning continues one network: one, unless more are asked for.
    let seeds = args.seeds.unwrap_or(if args.init.is_some() { 1 } else { recipe.seeds });
    // A run of one network in OUT resumes as one, whatever the recipe's seed count.
    if seeds == 1 || (args.resume && checkpoint::last(&args.out).exists()) {
        anyhow::ensure!(
            args.blend.as_deref().is_none_or(|b| b == "none"),
            "--blend blends an ensemble of several --seeds; for one network, `infer ensemble --blend {} --out DIR CKPT`",
            args.blend.as_deref().unwrap_or_default()
        );
        return train_one(args);
    }
    // The ensemble's folder; each network locks its own seed-N folder as it trains.
    let _lock = FolderLock::acquire(&args.out, "infer train")?;
    // Read before the networks train (hours), so a misspelt baseline is refused at once.
    let blend = match (&args.blend, recipe.blend) {
        (Some(name), _) if name == "none" => None,
        (Some(name), _) => Some(crate::ensemble::parse_baseline(name)?),
        (None, recipe) => recipe,
    };
    anyhow::ensure!(
        args.resume || args.force || !infer_model::ensemble::is_ensemble(&args.out),
        "{} already holds an ensemble: --resume continues its networks, --force trains them again",
        args.out.display()
    );
    if !args.resume {
        start_fresh(&args.out, args.force)?;
        let file = args.out.join(infer_model::ensemble::FILE);
        if file.exists() {
            std::fs::remove_file(&file).with_context(|| format!("--force: deleting {}", file.display()))?;
        }
    }
    let names: Vec<String> = (0..seeds as u64).map(|i| format!("seed-{}", args.seed + i)).collect();
    let member = |i: usize| -> anyhow::Result<()> {
        let seed = args.seed + i as u64;
        let out = args.out.join(&names[i]);
        // A network a resumed ensemble has not started yet starts now.
        let resume = args.resume && checkpoint::last(&out).exists();
        eprintln!("network {} of {seeds} (--seed {seed}) in {}", i + 1, out.display());
        let label = (args.jobs > 1).then(|| names[i].clone());
        train_one(TrainRequest { seed, seeds: Some(1), out, resume, label, ..args.clone() })
            .with_context(|| format!("network {} (--seed {seed})", names[i]))
    };
    in_parallel(seeds, args.jobs, member)?;
    let members: Vec<String> = names.iter().map(|n| format!("{n}/best")).collect();
    let mirror_average = args.mirror_average.unwrap_or(recipe.mirror_average);
    let blend = match blend {
        None => None,
        Some(baseline) => {
            let dirs: Vec<PathBuf> = members.iter().map(|m| args.out.join(m)).collect();
            Some(crate::ensemble::fit_and_show(&dirs, mirror_average, baseline, &args.data.source())?)
        }
    };
    // Every member trained on the same split: the ensemble's folder carries it too.
    super::SplitRecord::read(&args.out.join(&names[0]))?.write(&args.out)?;
    let config = infer_model::ensemble::EnsembleConfig { members, mirror_average, blend };
    infer_model::ensemble::write(&args.out, &config)
        .with_context(|| format!("writing the ensemble of {}", args.out.display()))?;
    println!(
        "ensemble of {} in {}{}: score it with `infer eval --model {}`",
        plural(seeds, "network"),
        args.out.display(),
        match (config.mirror_average, &config.blend) {
            (true, Some(b)) => format!(", each averaged with its mirror image, blended with {}", b.baseline),
            (false, Some(b)) => format!(", blended with {}", b.baseline),
            (true, None) => ", each averaged with its mirror image".to_string(),
            (false, None) => String::new(),
        },
        args.out.display()
    );
    Ok(())
}

/// Runs `job(0..n)`, `jobs` at once on threads that each take the next index until none is
/// left; the first error is returned once every thread has stopped.
pub fn in_parallel(n: usize, jobs: usize, job: impl Fn(usize) -> anyhow::Result<()> + Sync) -> anyhow::Result<()> {
    if jobs <= 1 {
        return (0..n).try_for_each(job);
    }
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<anyhow::Result<()>> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..jobs.min(n))
            .map(|_| {
                scope.spawn(|| -> anyhow::Result<()> {
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                        if i >= n {
                            return Ok(());
                        }
                        job(i)?;
                    }
                })
            })
            .collect();
        workers.into_iter().map(|w| w.join().expect("a training thread panicked")).collect()
    });
    results.into_iter().collect()
}

/// Trains one network in `args.out`.
fn train_one(args: TrainRequest) -> anyhow::Result<()> {
    anyhow::ensure!(
        !args.resume || args.mix.is_empty(),
        "--resume takes its mix from the run's config.json; leave out --mix"
    );
    anyhow::ensure!(
        args.data_weight.is_finite() && args.data_weight > 0.0,
        "--data-weight must be a positive number of uses per epoch, got {}",
        args.data_weight
    );
    let flagged_mix: Vec<(String, f64)> = args.mix.iter().map(|m| parse_mix(m)).collect::<anyhow::Result<_>>()?;
    let mut devices = args.device.devices(args.devices)?;
    let device = devices.remove(0);
    let (scenes, dataset) = args.data.load()?;
    // Before --force deletes anything, and failing at once on an --out it cannot write.
    let _lock = FolderLock::acquire(&args.out, "infer train")?;
    if !args.resume {
        start_fresh(&args.out, args.force)?;
    }
    let mut trainer = if args.resume {
        Trainer::resume(&checkpoint::last(&args.out), &device)
            .with_context(|| format!("resuming from {}", checkpoint::last(&args.out).display()))?
    } else {
        Trainer::new(args.config(&dataset)?, args.init.as_deref(), &device)?
    }
    .with_replicas(devices);
    if let (true, Some(n)) = (args.resume, args.epochs) {
        let done = trainer.progress.epoch;
        anyhow::ensure!(
            n >= done,
            "--resume --epochs {n}: the run in {} has already finished {}",
            args.out.display(),
            plural(done, "epoch")
        );
        trainer.config.epochs = n;
    }
    let cfg = &trainer.config;
    let rec = cfg.data.clone().context("the checkpoint records no data selection")?;
    anyhow::ensure!(
        rec.dataset == dataset,
        "the checkpoint was trained on {}, but --data gives {dataset}",
        rec.dataset
    );
    let data_split = split(&scenes, &rec)?;
    let (val_fold, test_fold) = (rec.val_fold, rec.test_fold);
    // The mixed datasets: from the flags on a fresh run, from the config on a resumed one.
    let planned: Vec<(String, f64)> =
        if args.resume { rec.mix.iter().map(|m| (m.path.clone(), m.weight)).collect() } else { flagged_mix };
    let mut mixes = Vec::new();
    let mut labels = Vec::new();
    for (path, weight) in &planned {
        // A mixed set only gives training windows (no folds, nothing scored), so a set of
        // several rates trains at each of them, as augmentation: the one-rate rule of `load`
        // guards folds and scores, which a mix has none of.
        let (mix_scenes, label) =
            DataArgs::named(path, &args.data).source().load_all_rates().with_context(|| format!("--mix {path}"))?;
        if let Some(m) = rec.mix.iter().find(|m| &m.path == path).filter(|_| args.resume) {
            anyhow::ensure!(
                m.dataset == label,
                "--mix {path}: the run was trained on {}, the folder now holds {label}",
                m.dataset
            );
        }
        mixes.push((mix_scenes, *weight));
        labels.push(label);
    }
    // What trains, validates and is held out, window by window, beside the checkpoints.
    let mix_names: Vec<(String, &[infer_sim::Scene])> =
        planned.iter().zip(&mixes).map(|((path, _), (m, _))| (path.clone(), m.as_slice())).collect();
    split_record(&data_split, &rec, &mix_names).write(&args.out)?;
    let Split { train, validation: val, .. } = data_split;
    let mixed = mix_training(scenes, train, &rec, mixes)?;
    if !args.resume {
        let d = trainer.config.data.as_mut().expect("set by config()");
        (d.train_tracks, d.val_tracks) = (mixed.train.len(), val.len());
        d.mix = planned
            .iter()
            .zip(&labels)
            .zip(&mixed.contributed[1..])
            .map(|(((path, weight), dataset), n)| MixRecord {
                path: path.clone(),
                dataset: dataset.clone(),
                weight: *weight,
                train_tracks: *n,
            })
            .collect();
    }
    let cfg = &trainer.config;
    if !planned.is_empty() {
        eprintln!("training windows: {} of {dataset} (weight {})", mixed.contributed[0], rec.weight);
        for (((path, weight), label), n) in planned.iter().zip(&labels).zip(&mixed.contributed[1..]) {
            eprintln!("  + {n} of {label} ({path}, weight {weight})");
        }
    }
    let (scenes, train) = (mixed.scenes, mixed.train);
    eprintln!(
        "training {} on {} windows of {} vehicles (validation: {} tracks of {}; {} held out), grid {}x{} @ {} m, batch {}{}, {}",
        cfg.model.net.architecture.name(),
        train.len(),
        train.iter().map(|e| (e.scene, e.voi)).collect::<std::collections::HashSet<_>>().len(),
        val.len(),
        val_fold.map_or("no fold".to_string(), |f| format!("fold {f}")),
        test_fold.map_or("no fold".to_string(), |f| format!("fold {f}")),
        cfg.model.grid_size,
        cfg.model.grid_size,
        cfg.model.resolution,
        cfg.batch_size,
        match trainer.parallelism() {
            1 => String::new(),
            n => format!(" split over {n} {} devices", args.device.name()),
        },
        plural(cfg.epochs, "epoch")
    );
    let bar = if args.label.is_some() { ProgressBar::hidden() } else { ProgressBar::new(0) };
    let prefix = args.label.as_ref().map_or(String::new(), |l| format!("{l}: "));
    bar.set_style(
        ProgressStyle::with_template("epoch {prefix} [{bar:30}] {pos}/{len} batches  loss {msg}  eta {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let data = TrainingData { scenes: &scenes, train, val };
    let epochs = cfg.epochs;
    let mut pace = Pace::start();
    let progress = trainer.run(&data, &args.out, &mut |e| match e {
        Event::Batch { epoch, batch, batches, loss, frames_per_s } => {
            bar.set_length(batches as u64);
            bar.set_position(batch as u64 + 1);
            bar.set_prefix(epoch.to_string());
            bar.set_message(format!("{loss:.5}  {frames_per_s:.1} frame-samples/s"));
            pace.batch(batches);
            // Without a terminal (CI, logs, jobs run side by side) the bar draws nothing: a
            // line a minute instead, so a long run shows it is alive and when it will end.
            if bar.is_hidden() && pace.line_due() {
                eprintln!(
                    "{prefix}epoch {epoch}: batch {}/{batches}, loss {loss:.5}, {frames_per_s:.1} frame-samples/s{}",
                    batch + 1,
                    pace.left_text(epoch, batch + 1, epochs)
                );
            }
        }
        Event::Epoch(r) => {
            let ade: Vec<String> = r.val_ade.iter().map(|a| format!("{a:.2}")).collect();
            let line = format!(
                "{prefix}epoch {:>3}: loss {:.5}, validation ADE top-1 [{}] m, {:.0} s{}",
                r.epoch,
                r.train_loss,
                ade.join(", "),
                r.seconds,
                pace.left_text(r.epoch + 1, 0, epochs)
            );
            // A hidden bar (no terminal: CI, logs) swallows println; the epoch lines must reach the log.
            if bar.is_hidden() {
                eprintln!("{line}");
            } else {
                bar.println(line);
            }
        }
        Event::Saved(_) => {}
    })?;
    bar.finish_and_clear();
    let best = match (progress.best_epoch, progress.best_val_ade) {
        (Some(e), Some(a)) => format!("best epoch {e} (validation ADE at the longest horizon {a:.3} m)"),
        (Some(e), None) => format!("best epoch {e} (no validation data: the latest)"),
        _ => "no best epoch".to_string(),
    };
    println!(
        "{prefix}done: {}, {}; {best}; checkpoints in {}",
        plural(progress.history.len(), "epoch"),
        plural(progress.steps, "step"),
        args.out.display()
    );
    Ok(())
}

/// How fast a training goes in this process, for the time it has left.
struct Pace {
    started: std::time::Instant,
    lines: crate::progress::MinuteLines,
    /// Batches done since `started`.
    done: usize,
    /// Batches per epoch (from the latest batch).
    per_epoch: usize,
}

impl Pace {
    fn start() -> Self {
        Pace { started: std::time::Instant::now(), lines: crate::progress::MinuteLines::start(), done: 0, per_epoch: 0 }
    }

    fn batch(&mut self, per_epoch: usize) {
        self.done += 1;
        self.per_epoch = per_epoch;
    }

    /// Whether a minute has passed since the last progress line.
    fn line_due(&mut self) -> bool {
        self.lines.due()
    }

    /// `, about 12 min left` at batch `batch` of epoch `epoch` (0-based; `batch` done) of
    /// `epochs`, or nothing when nothing is left or no batch has been timed yet.
    fn left_text(&self, epoch: usize, batch: usize, epochs: usize) -> String {
        seconds_left(self.started.elapsed().as_secs_f64(), self.done, epoch, batch, self.per_epoch, epochs)
            .map_or(String::new(), |s| format!(", about {} left", crate::progress::duration_words(s)))
    }
}

/// Seconds a training has left at batch `batch` (done) of epoch `epoch` of `epochs`, at the
/// pace of the `done` batches that took `elapsed_s` (validation passes ride along in it once
/// an epoch has ended); `None` before any batch or when nothing is left.
fn seconds_left(
    elapsed_s: f64,
    done: usize,
    epoch: usize,
    batch: usize,
    per_epoch: usize,
    epochs: usize,
) -> Option<f64> {
    let left = (epochs.saturating_sub(epoch) * per_epoch).saturating_sub(batch);
    (done > 0 && left > 0).then(|| elapsed_s / done as f64 * left as f64)
}

/// `DIR` or `DIR:WEIGHT` of `--mix` (a trailing `:number` is the weight).
fn parse_mix(value: &str) -> anyhow::Result<(String, f64)> {
    let (path, weight) = match value.rsplit_once(':') {
        Some((p, w)) if w.parse::<f64>().is_ok() => (p, w.parse::<f64>().unwrap_or(1.0)),
        _ => (value, 1.0),
    };
    anyhow::ensure!(
        weight.is_finite() && weight > 0.0,
        "--mix {value}: the weight must be a positive number of uses per epoch"
    );
    anyhow::ensure!(!path.is_empty() && path != "kitti", "--mix {value}: name a dataset folder (KITTI is --data)");
    Ok((path.to_string(), weight))
}

impl TrainRequest {
    /// The training configuration of a fresh run on `dataset` (its recipe's defaults under the
    /// options given), checked; with `init`, the checkpoint's model under the options that may change.
    pub fn config(&self, dataset: &str) -> anyhow::Result<TrainingConfig> {
        let args = self;
        let recipe = args.recipe.defaults();
        let removed: Vec<Channel> = args.drop.iter().map(|d| d.channel()).collect();
        let channels = ChannelSet::without(&removed);
        let prior = args.prior.unwrap_or(recipe.prior).then(|| {
            PriorConfig::new()
                .with_residual_gain(args.prior_gain.unwrap_or(recipe.prior_gain))
                .with_history_s(args.history_s.unwrap_or(2.0))
                .with_turn_channel(Some(args.turn_channel.unwrap_or(recipe.turn_channel)))
        });
        let extra = prior.as_ref().map_or(0, PriorConfig::extra_channels);
        let net = InferNetConfig::new(args.architecture.unwrap_or(infer_model::Architecture::InferSkip))
            .with_in_channels(channels.len() + extra)
            .with_zero_classifier(Some(args.zero_classifier.unwrap_or(recipe.zero_classifier)))
            .with_upsampling(Some(args.upsampling.unwrap_or(recipe.upsampling)))
            // Unset rather than false without a head: the configs (and seals) of the networks
            // made before heads existed stay as they were.
            .with_offset_head(args.offset_head.unwrap_or(recipe.offset_head).then_some(true));
        let model = ModelConfig::new(net)
            .with_grid_size(args.grid_size.unwrap_or(recipe.grid_size))
            .with_resolution(args.resolution.unwrap_or(recipe.resolution))
            .with_channels(channels)
            .with_target_sigma(args.target_sigma.unwrap_or(recipe.target_sigma))
            .with_prior(prior)
            .with_map(Some(args.map.unwrap_or(recipe.map)))
            .with_feedback(Some(args.feedback.unwrap_or(recipe.feedback)))
            .with_soft_argmax(Some(args.position.map_or(recipe.mean_position, |p| p == Position::Mean)))
            // Unset for the ego view, as for the offset head.
            .with_view(args.view.filter(|v| *v != View::Ego));
        // Fine-tuning continues the checkpoint's network on its own grids (the recipe's model
        // defaults do not apply); model flags given explicitly must agree with it.
        let (model, init_loss) = match &args.init {
            None => (model, None),
            Some(dir) => {
                let given: Vec<ModelFlag> = [
                    (ModelFlag::Architecture, args.architecture.is_some()),
                    (ModelFlag::GridSize, args.grid_size.is_some()),
                    (ModelFlag::Resolution, args.resolution.is_some()),
                    (ModelFlag::TargetSigma, args.target_sigma.is_some()),
                    (ModelFlag::Drop, !args.drop.is_empty()),
                    (ModelFlag::Prior, args.prior.is_some()),
                    (ModelFlag::HistoryS, args.history_s.is_some()),
                    (ModelFlag::TurnChannel, args.turn_channel.is_some()),
                    (ModelFlag::Map, args.map.is_some()),
                    (ModelFlag::Position, args.position.is_some()),
                    (ModelFlag::Feedback, args.feedback.is_some()),
                    (ModelFlag::ZeroClassifier, args.zero_classifier.is_some()),
                    (ModelFlag::Upsampling, args.upsampling.is_some()),
                    (ModelFlag::OffsetHead, args.offset_head.is_some()),
                    (ModelFlag::View, args.view.is_some()),
                ]
                .into_iter()
                .filter_map(|(f, given)| given.then_some(f))
                .collect();
                let (model, loss) = fine_tune_model(dir, &model, &given, args.prior_gain)?;
                (model, Some(loss))
            }
        };
        model.validate().map_err(anyhow::Error::msg)?;
        let loss = loss_for(&model, args.label_scale, args.ce_weight, init_loss)?;
        let stride = args.window_stride_s.unwrap_or(recipe.window_stride_s);
        anyhow::ensure!(stride.is_finite() && stride >= 0.0, "--window-stride-s must be >= 0 seconds, got {stride}");
        let mirror = args.mirror_prob.unwrap_or(recipe.mirror_prob);
        anyhow::ensure!((0.0..=1.0).contains(&mirror), "--mirror-prob must be a probability in [0, 1], got {mirror}");
        anyhow::ensure!(
            (0.0..=1.0).contains(&args.channel_dropout),
            "--channel-dropout must be a probability in [0, 1], got {}",
            args.channel_dropout
        );
        anyhow::ensure!(
            args.val_fold < args.folds && args.test_fold < args.folds,
            "--val-fold and --test-fold must be below --folds {}",
            args.folds
        );
        anyhow::ensure!(args.val_fold != args.test_fold, "--val-fold and --test-fold must differ");
        anyhow::ensure!(
            args.train_fraction > 0.0 && args.train_fraction <= 1.0,
            "--train-fraction must be in (0, 1], got {}",
            args.train_fraction
        );
        let epochs = args.epochs.unwrap_or(recipe.epochs);
        anyhow::ensure!(epochs > 0, "--epochs must be at least 1");
        let augment = AugmentConfig::new()
            .with_mirror(mirror)
            .with_rotation_deg(args.rotate_deg)
            .with_shift_m(args.shift_m)
            .with_channel_dropout(args.channel_dropout);
        Ok(TrainingConfig::new(model)
            .with_protocol(args.protocol)
            .with_epochs(epochs)
            .with_curriculum_epochs(args.curriculum_epochs.unwrap_or(recipe.curriculum_epochs))
            .with_rollout_ramp_epochs(Some(args.rollout_ramp_epochs))
            .with_batch_size(args.batch_size.unwrap_or(recipe.batch_size))
            .with_tbptt(args.tbptt)
            .with_warmup_steps(Some(args.warmup_steps.unwrap_or(recipe.warmup_steps)))
            .with_learning_rate(args.lr.unwrap_or(recipe.lr))
            .with_safety_weight(args.safety_weight)
            .with_adam_epsilon(Some(args.adam_epsilon))
            .with_loss(Some(loss))
            .with_seed(args.seed)
            .with_augment(augment)
            .with_checkpoint_every(args.checkpoint_every)
            .with_freeze_encoder(args.freeze_encoder)
            .with_data(Some(DataRecord {
                dataset: dataset.into(),
                filter: args.filter,
                folds: args.folds,
                val_fold: Some(args.val_fold),
                test_fold: Some(args.test_fold),
                split: args.split,
                fold_seed: args.fold_seed,
                train_fraction: args.train_fraction,
                // The scored episodes themselves (one window per run) are recorded as no choice,
                // as runs from before these knobs were.
                train_filter: Some(args.train_filter.unwrap_or(recipe.train_filter))
                    .filter(|f| stride > 0.0 || *f != args.filter),
                window_stride_s: (stride > 0.0).then_some(stride),
                train_tracks: 0,
                val_tracks: 0,
                weight: args.data_weight,
                mix: Vec::new(),
            })))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_time_left_counts_the_batches_left_at_the_pace_so_far() {
        // 10 batches in 20 s, at batch 10 of 50 of the first of 3 epochs: 140 left, 280 s.
        assert_eq!(seconds_left(20.0, 10, 0, 10, 50, 3), Some(280.0));
        // An epoch just ended (the next one's batch 0): two epochs of 50 left.
        assert_eq!(seconds_left(100.0, 50, 1, 0, 50, 3), Some(200.0));
        // The last batch, or nothing timed yet: nothing to say.
        assert_eq!(seconds_left(100.0, 150, 2, 50, 50, 3), None);
        assert_eq!(seconds_left(0.0, 0, 0, 0, 50, 3), None);
    }
}
