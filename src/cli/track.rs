//! `infer track`: the multi-object-tracking use of a predictor, on KITTI's real detections or,
//! for any dataset, detections made from its labels (exact or with noise).

use std::path::PathBuf;

use clap::Args;

use infer_eval::tracking::{AssociationConfig, AssociationReport, association};
use infer_eval::{EpisodeFilter, select_episodes};

use super::eval::{EvalArgs, FilterArg, PredictorName, ProtocolArg, build_predictor, filter_of};
use super::{DataArgs, write_atomic};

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
    #[arg(long, value_enum, default_value_t = PredictorName::Cv)]
    predictor: PredictorName,
    /// Checkpoint folder for a network predictor.
    #[arg(long, value_name = "DIR")]
    checkpoint: Option<PathBuf>,
    /// Future information: `strict` (predictions from the last observed frame only) or `paper`.
    #[arg(long, value_enum, default_value_t = ProtocolArg::Strict)]
    protocol: ProtocolArg,
    /// Which trajectories are tracked.
    #[arg(long, value_enum, default_value_t = FilterArg::Paper)]
    filter: FilterArg,
    /// Seconds of next frames associated per track.
    #[arg(long, default_value_t = 1.0)]
    horizon: f64,
    /// Detections farther than this from the prediction are never picked, metres.
    #[arg(long, default_value_t = 2.0)]
    gate: f64,
    /// The VoI's own detection must lie within this distance of its label, metres.
    #[arg(long, default_value_t = 1.0)]
    truth_match: f64,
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
        args.horizon > 0.0 && args.gate > 0.0 && args.truth_match > 0.0,
        "--horizon, --gate and --truth-match must be positive"
    );
    anyhow::ensure!(
        args.detection_noise.is_finite() && args.detection_noise >= 0.0,
        "--detection-noise must be a non-negative number of metres"
    );
    let source = args.detections.unwrap_or(if args.data.is_kitti() {
        DetectionSource::Recorded
    } else {
        DetectionSource::Labels
    });
    let (scenes, detections, described) = match source {
        DetectionSource::Recorded => {
            anyhow::ensure!(
                args.data.is_kitti(),
                "--data {}: only KITTI has recorded detections; use --detections labels",
                args.data.data
            );
            let data = args.data.kitti.load()?;
            (data.scenes, data.detections, "det_02_pointrcnn cars".to_string())
        }
        DetectionSource::Labels => {
            let (scenes, name) = args.data.load()?;
            let dets = scenes
                .iter()
                .map(|s| Some(infer_eval::tracking::label_detections(s, args.detection_noise, args.noise_seed)))
                .collect();
            (scenes, dets, format!("the labelled vehicles of {name} with {} m of noise", args.detection_noise))
        }
    };
    let filter: EpisodeFilter = filter_of(args.filter);
    let episodes = select_episodes(&scenes, &filter, &infer_sim::GridSpec::PAPER);
    let cfg = AssociationConfig {
        protocol: args.protocol.into(),
        horizon_s: args.horizon,
        gate_m: args.gate,
        truth_match_m: args.truth_match,
        ..Default::default()
    };
    let mut names = vec![PredictorName::Cv];
    if args.predictor != PredictorName::Cv {
        names.push(args.predictor);
    }
    let mut reports: Vec<AssociationReport> = Vec::new();
    for name in names {
        let mut e = EvalArgs::defaults();
        e.predictor = name;
        e.checkpoint = if name == args.predictor { args.checkpoint.clone() } else { None };
        let predictor = build_predictor(&e)?;
        reports.push(association(predictor.as_ref(), &scenes, &detections, &episodes, &cfg)?);
    }
    println!(
        "association of the VoI's predicted position with {described} (nearest in L2, gate {} m) over the next {} s, scored against the labels ({} protocol)",
        cfg.gate_m,
        cfg.horizon_s,
        cfg.protocol.name()
    );
    println!(
        "{:<12} {:>7} {:>7} {:>9} {:>6} {:>10}  per-track mean [95% CI]",
        "predictor", "tracks", "frames", "accuracy", "lost", "undetected"
    );
    for r in &reports {
        println!(
            "{:<12} {:>7} {:>7} {:>8.2}% {:>6} {:>10}  {:.2}% [{:.2}, {:.2}]",
            r.predictor,
            r.tracks,
            r.frames,
            100.0 * r.accuracy,
            r.lost,
            r.undetected,
            100.0 * r.per_track.mean,
            100.0 * r.per_track.ci_low,
            100.0 * r.per_track.ci_high
        );
    }
    if let Some(p) = &args.json {
        write_atomic(p, &serde_json::to_string_pretty(&reports)?)?;
    }
    Ok(0)
}
