//! `infer track`: the multi-object-tracking use of a predictor, on KITTI's real detections or,
//! for any dataset, detections made from its labels (exact or with noise).

use std::path::PathBuf;

use clap::Args;

use anyhow::Context;
use infer_eval::tracking::AssociationConfig;
use infer_experiment::ModelSpec;
use infer_experiment::tracking::{Detections, FoldChoice, TrackingData};

use super::eval::{EvalArgs, FilterArg, build_predictor, filter_of};
use super::{DataArgs, write_atomic};
use infer_eval::Protocol;
use infer_experiment::{Baseline, PredictorName};

/// Where the detections come from.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum DetectionSource {
    /// The detector's output recorded with the data (KITTI's det_02_pointrcnn cars).
    Recorded,
    /// Every labelled vehicle of each frame, moved by --detection-noise metres of Gaussian
    /// noise (a perfect detector at 0): for synthetic and imported data, which have no
    /// detector output.
    Labels,
}

#[derive(Args, Debug)]
pub struct TrackArgs {
    #[command(flatten)]
    data: DataArgs,
    /// Detections to associate with: `recorded` (the default for KITTI) or `labels` (the
    /// default, and the only choice, for other data).
    #[arg(long, value_enum)]
    detections: Option<DetectionSource>,
    /// Standard deviation of the position noise of `--detections labels`, metres.
    #[arg(long, value_name = "METRES", default_value_t = 0.3)]
    detection_noise: f64,
    /// Seed of that noise.
    #[arg(long, default_value_t = 0)]
    noise_seed: u64,
    /// The model to associate with, named as everywhere: a baseline or a checkpoint folder
    /// (constant velocity is always run beside it).
    #[arg(long, value_name = "BASELINE|CHECKPOINT", conflicts_with_all = ["predictor", "checkpoint"])]
    model: Option<String>,
    /// The predictor to associate with (the long form of --model).
    #[arg(long, default_value = "cv", value_parser = super::predictor_names())]
    predictor: PredictorName,
    /// Checkpoint folder for a network predictor.
    #[arg(long, value_name = "DIR")]
    checkpoint: Option<PathBuf>,
    /// Future information: `strict` (predictions from the last observed frame only) or `paper`.
    /// Unlike `infer eval` (whose default is the paper's protocol) this defaults to `strict`:
    /// a tracker runs online, so it cannot know the ego's future poses or future maps.
    #[arg(long, default_value = "strict", value_parser = super::named::<Protocol>())]
    protocol: Protocol,
    /// Which trajectories are tracked.
    #[arg(long, value_enum, default_value_t = FilterArg::Paper)]
    filter: FilterArg,
    /// Seconds of next frames associated per track.
    #[arg(long, value_name = "SECONDS", default_value_t = 1.0, alias = "horizon")]
    horizon_s: f64,
    /// Detections farther than this from the prediction are never picked, metres.
    #[arg(long, value_name = "METRES", default_value_t = 2.0, alias = "gate")]
    gate_m: f64,
    /// The VoI's own detection must lie within this distance of its label, metres.
    #[arg(long, value_name = "METRES", default_value_t = 1.0, alias = "truth-match")]
    truth_match_m: f64,
    /// Track only this fold of the trajectory split. A checkpoint defaults to the fold it was
    /// trained without (its config.json says which), so it is never tracked on its training
    /// tracks; baselines default to every track.
    #[arg(long, value_name = "FOLD")]
    only_fold: Option<usize>,
    /// Folds of the trajectory split (as `infer eval --folds`).
    #[arg(long, default_value_t = 5)]
    folds: usize,
    /// Seed of the fold assignment (as `infer eval --fold-seed`, the same as training's).
    #[arg(long, default_value_t = 0)]
    fold_seed: u64,
    /// Also write both reports as JSON here.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

pub fn run(mut args: TrackArgs) -> anyhow::Result<i32> {
    if let Some(m) = args.model.take() {
        let mut e = EvalArgs::defaults();
        super::eval::resolve_model(&m, &mut e)?;
        anyhow::ensure!(
            e.predictions.is_none(),
            "--model {m}: tracking re-predicts from each frame, a predictions file cannot"
        );
        (args.predictor, args.checkpoint) = (e.predictor, e.checkpoint);
    }
    anyhow::ensure!(
        args.horizon_s > 0.0 && args.gate_m > 0.0 && args.truth_match_m > 0.0,
        "--horizon-s, --gate-m and --truth-match-m must be positive"
    );
    let detections = match args.detections.unwrap_or(if args.data.is_kitti() {
        DetectionSource::Recorded
    } else {
        DetectionSource::Labels
    }) {
        DetectionSource::Recorded => Detections::Recorded,
        DetectionSource::Labels => Detections::Labels { noise_m: args.detection_noise, seed: args.noise_seed },
    };
    let data =
        TrackingData::load(&args.data.source(), detections).with_context(|| format!("--data {}", args.data.data))?;
    let cfg = AssociationConfig {
        protocol: args.protocol,
        horizon_s: args.horizon_s,
        gate_m: args.gate_m,
        truth_match_m: args.truth_match_m,
        ..Default::default()
    };
    // Constant velocity always runs beside the model.
    let cv = PredictorName::Baseline(Baseline::Cv);
    let mut names = vec![cv];
    if args.predictor != cv {
        names.push(args.predictor);
    }
    let predictors = names
        .into_iter()
        .map(|name| {
            let mut e = EvalArgs::defaults();
            e.predictor = name;
            e.checkpoint = if name == args.predictor { args.checkpoint.clone() } else { None };
            build_predictor(&e)
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let refs: Vec<&dyn infer_eval::Predictor> = predictors.iter().map(|p| p.as_ref()).collect();
    let only = match (args.only_fold, &args.checkpoint) {
        (Some(f), _) => Some(f),
        (None, Some(dir)) => {
            let held_out = ModelSpec::Checkpoint(dir.clone()).held_out_fold(args.folds)?;
            if let Some(f) = held_out {
                println!("tracking fold {f} only: the fold {} was trained without", dir.display());
            }
            held_out
        }
        (None, None) => None,
    };
    let fold = only.map(|only| FoldChoice { only, folds: args.folds, fold_seed: args.fold_seed });
    let episodes = data.episodes(&filter_of(args.filter), fold)?;
    let reports = data.associate(&refs, &episodes, &cfg)?;
    print!("{}", data.table(&reports, &cfg));
    if let Some(p) = &args.json {
        write_atomic(p, &serde_json::to_string_pretty(&reports)?)?;
    }
    Ok(0)
}
