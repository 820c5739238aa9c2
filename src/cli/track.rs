//! `infer track`: the multi-object-tracking use of a predictor on KITTI's real detections.

use std::path::PathBuf;

use clap::Args;

use infer_eval::tracking::{AssociationConfig, AssociationReport, association};
use infer_eval::{EpisodeFilter, select_episodes};

use super::eval::{EvalArgs, FilterArg, PredictorName, ProtocolArg, build_predictor, filter_of};
use super::{KittiArgs, write_atomic};

#[derive(Args, Debug)]
pub struct TrackArgs {
    #[command(flatten)]
    kitti: KittiArgs,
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
    let data = args.kitti.load()?;
    let filter: EpisodeFilter = filter_of(args.filter);
    let episodes = select_episodes(&data.scenes, &filter, &infer_sim::GridSpec::PAPER);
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
        reports.push(association(predictor.as_ref(), &data.scenes, &data.detections, &episodes, &cfg)?);
    }
    println!(
        "association of the VoI's predicted position with det_02_pointrcnn cars (nearest in L2, gate {} m) over the next {} s, scored against label_02 ({} protocol)",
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
