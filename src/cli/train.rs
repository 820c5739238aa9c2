//! `infer train`: the paper's training procedure on any scenes the project reads.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use infer_eval::{Episode, assign_folds, select_episodes};
use infer_model::data::ChannelSet;
use infer_model::training::{DataRecord, Event};
use infer_model::{AugmentConfig, InferNetConfig, ModelConfig, Trainer, TrainingConfig, TrainingData};
use infer_sim::Channel;

use super::DataArgs;
use super::device::DeviceArg;
use super::eval::{FilterArg, ProtocolArg, SplitArg, filter_of, split_of};

/// The networks `infer train` builds.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArchArg {
    /// INFER: one ConvLSTM, 1x1 convolution skips.
    Infer,
    /// INFER-Skip: ConvLSTMs on the skips too (the paper's best).
    InferSkip,
    /// Encoder-decoder without LSTM.
    EncoderDecoder,
}

impl From<ArchArg> for infer_model::Architecture {
    fn from(a: ArchArg) -> Self {
        match a {
            ArchArg::Infer => Self::Infer,
            ArchArg::InferSkip => Self::InferSkip,
            ArchArg::EncoderDecoder => Self::EncoderDecoder,
        }
    }
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Output folder: `last/` (resumable checkpoint) and `best/` (best validation ADE).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    #[command(flatten)]
    data: DataArgs,
    /// Network.
    #[arg(long, value_enum, default_value_t = ArchArg::InferSkip)]
    architecture: ArchArg,
    /// Input grid cells per side (multiple of 8). 256 is the paper's; 128 suits CPUs.
    #[arg(long, default_value_t = 128)]
    grid_size: usize,
    /// Metres per cell (128 x 1.0 m covers the paper's 128 m x 128 m).
    #[arg(long, default_value_t = 1.0)]
    resolution: f64,
    /// Standard deviation of the target and label Gaussian, metres.
    #[arg(long, default_value_t = 1.0)]
    target_sigma: f64,
    /// Channel ablation: drop the road channel.
    #[arg(long)]
    no_road: bool,
    /// Channel ablation: drop the lane channel.
    #[arg(long)]
    no_lane: bool,
    /// Channel ablation: drop the obstacle channel.
    #[arg(long)]
    no_obstacles: bool,
    /// Channel ablation: drop the other-vehicles channel.
    #[arg(long)]
    no_vehicles: bool,
    /// Future-information protocol the inputs are built under.
    #[arg(long, value_enum, default_value_t = ProtocolArg::Paper)]
    protocol: ProtocolArg,
    /// Epochs.
    #[arg(long, default_value_t = 60)]
    epochs: usize,
    /// Epochs of one-step prediction before autoregressive rollout.
    #[arg(long, default_value_t = 10)]
    curriculum_epochs: usize,
    /// Phase the rollout in over this many epochs after the curriculum (scheduled sampling: a
    /// future step feeds back the output with probability rising to 1); 0 = the paper.
    #[arg(long, default_value_t = 0)]
    rollout_ramp_epochs: usize,
    /// Tracks per batch (1 = the paper).
    #[arg(long, default_value_t = 1)]
    batch_size: usize,
    /// Steps per truncated-BPTT window.
    #[arg(long, default_value_t = 5)]
    tbptt: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-4)]
    lr: f64,
    /// Weight of the safety loss on obstacle cells.
    #[arg(long, default_value_t = 0.1)]
    safety_weight: f64,
    /// Seed of weights, shuffles and augmentation.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Probability of mirroring a track (left/right-hand traffic).
    #[arg(long, default_value_t = 0.0)]
    mirror_prob: f64,
    /// Largest random view rotation, degrees.
    #[arg(long, default_value_t = 0.0)]
    rotate_deg: f64,
    /// Largest random view shift, metres.
    #[arg(long, default_value_t = 0.0)]
    shift_m: f64,
    /// Probability of blanking each context channel of a track.
    #[arg(long, default_value_t = 0.0)]
    channel_dropout: f64,
    /// Folds (the ADE suite's assignment, same seed as `infer eval --seed`).
    #[arg(long, default_value_t = 5)]
    folds: usize,
    /// Fold used for validation and best-model selection.
    #[arg(long, default_value_t = 1)]
    val_fold: usize,
    /// Fold held out entirely (score it later with `infer eval --only-fold`).
    #[arg(long, default_value_t = 0)]
    test_fold: usize,
    /// Fold split.
    #[arg(long, value_enum, default_value_t = SplitArg::Trajectories)]
    split: SplitArg,
    /// Episode filter.
    #[arg(long, value_enum, default_value_t = FilterArg::Paper)]
    filter: FilterArg,
    /// Seed of the fold assignment.
    #[arg(long, default_value_t = 0)]
    fold_seed: u64,
    /// Train on this share (0-1] of the training folds' tracks: a subset seeded by
    /// --fold-seed, smaller shares nested in larger ones (learning curves at equal data).
    #[arg(long, default_value_t = 1.0)]
    train_fraction: f64,
    /// Start from this checkpoint's weights (fine-tuning).
    #[arg(long, value_name = "CHECKPOINT")]
    init: Option<PathBuf>,
    /// Freeze the encoder while fine-tuning.
    #[arg(long)]
    freeze_encoder: bool,
    /// Continue the interrupted run in --out (its `last/` checkpoint; other options are ignored).
    #[arg(long)]
    resume: bool,
    /// Save `last/` every N optimiser steps.
    #[arg(long, default_value_t = 200)]
    checkpoint_every: usize,
    /// Compute device.
    #[arg(long, value_enum, default_value_t = DeviceArg::Flex)]
    device: DeviceArg,
}

pub fn run(args: TrainArgs) -> anyhow::Result<i32> {
    let device = args.device.device()?;
    let (scenes, dataset) = args.data.load()?;
    let mut trainer = if args.resume {
        Trainer::resume(&args.out.join("last"), &device)
            .with_context(|| format!("resuming from {}", args.out.join("last").display()))?
    } else {
        Trainer::new(config(&args, &dataset)?, args.init.as_deref(), &device)?
    };
    let cfg = &trainer.config;
    let rec = cfg.data.clone().context("the checkpoint records no data selection")?;
    anyhow::ensure!(
        rec.dataset == dataset,
        "the checkpoint was trained on {}, but --data gives {dataset}",
        rec.dataset
    );
    let episodes = select_episodes(&scenes, &rec.filter, &infer_sim::GridSpec::PAPER);
    let folds = assign_folds(&episodes, rec.folds, rec.split, rec.fold_seed)?;
    let pick = |keep: &dyn Fn(usize) -> bool| -> Vec<Episode> {
        episodes.iter().zip(&folds).filter(|(_, f)| keep(**f)).map(|(e, _)| e.clone()).collect()
    };
    let (val_fold, test_fold) = (rec.val_fold, rec.test_fold);
    let train = rec.training_subset(&pick(&|f| Some(f) != val_fold && Some(f) != test_fold));
    let val = pick(&|f| Some(f) == val_fold);
    if !args.resume {
        let d = trainer.config.data.as_mut().expect("set by config()");
        (d.train_tracks, d.val_tracks) = (train.len(), val.len());
    }
    let cfg = &trainer.config;
    eprintln!(
        "training {} on {} tracks (validation: {} tracks of fold {:?}; fold {:?} held out), grid {}x{} @ {} m, batch {}, {} epochs",
        cfg.model.net.architecture.name(),
        train.len(),
        val.len(),
        val_fold,
        test_fold,
        cfg.model.grid_size,
        cfg.model.grid_size,
        cfg.model.resolution,
        cfg.batch_size,
        cfg.epochs
    );
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("epoch {prefix} [{bar:30}] {pos}/{len} batches  loss {msg}  eta {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let data = TrainingData { scenes: &scenes, train, val };
    let progress = trainer.run(&data, &args.out, &mut |e| match e {
        Event::Batch { epoch, batch, batches, loss, frames_per_s } => {
            bar.set_length(batches as u64);
            bar.set_position(batch as u64 + 1);
            bar.set_prefix(epoch.to_string());
            bar.set_message(format!("{loss:.5}  {frames_per_s:.1} frame-samples/s"));
        }
        Event::Epoch(r) => {
            let ade: Vec<String> = r.val_ade.iter().map(|a| format!("{a:.2}")).collect();
            let line = format!(
                "epoch {:>3}: loss {:.5}, validation ADE top-1 [{}] m, {:.0} s",
                r.epoch,
                r.train_loss,
                ade.join(", "),
                r.seconds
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
    println!(
        "done: {} epochs, {} steps; best epoch {:?} (validation ADE at the longest horizon {:?}); checkpoints in {}",
        progress.history.len(),
        progress.steps,
        progress.best_epoch,
        progress.best_val_ade,
        args.out.display()
    );
    Ok(0)
}

fn config(args: &TrainArgs, dataset: &str) -> anyhow::Result<TrainingConfig> {
    let mut removed = Vec::new();
    for (flag, ch) in [
        (args.no_road, Channel::Road),
        (args.no_lane, Channel::Lane),
        (args.no_obstacles, Channel::Obstacles),
        (args.no_vehicles, Channel::Vehicles),
    ] {
        if flag {
            removed.push(ch);
        }
    }
    let channels = ChannelSet::without(&removed);
    let net = InferNetConfig::new(args.architecture.into()).with_in_channels(channels.len());
    let model = ModelConfig::new(net)
        .with_grid_size(args.grid_size)
        .with_resolution(args.resolution)
        .with_channels(channels)
        .with_target_sigma(args.target_sigma);
    model.validate().map_err(anyhow::Error::msg)?;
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
    let augment = AugmentConfig::new()
        .with_mirror(args.mirror_prob)
        .with_rotation_deg(args.rotate_deg)
        .with_shift_m(args.shift_m)
        .with_channel_dropout(args.channel_dropout);
    Ok(TrainingConfig::new(model)
        .with_protocol(args.protocol.into())
        .with_epochs(args.epochs)
        .with_curriculum_epochs(args.curriculum_epochs)
        .with_rollout_ramp_epochs(Some(args.rollout_ramp_epochs))
        .with_batch_size(args.batch_size)
        .with_tbptt(args.tbptt)
        .with_learning_rate(args.lr)
        .with_safety_weight(args.safety_weight)
        .with_seed(args.seed)
        .with_augment(augment)
        .with_checkpoint_every(args.checkpoint_every)
        .with_freeze_encoder(args.freeze_encoder)
        .with_data(Some(DataRecord {
            dataset: dataset.into(),
            filter: filter_of(args.filter),
            folds: args.folds,
            val_fold: Some(args.val_fold),
            test_fold: Some(args.test_fold),
            split: split_of(args.split),
            fold_seed: args.fold_seed,
            train_fraction: args.train_fraction,
            train_tracks: 0,
            val_tracks: 0,
        })))
}
