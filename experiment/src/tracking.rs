//! Tracking by prediction (the paper's Table V) as an experiment: which detections, which
//! tracks, the association run for constant velocity and the model, and the table.

use nalgebra::Point2;

use infer_eval::tracking::{AssociationConfig, AssociationReport, association, label_detections};
use infer_eval::{Episode, EpisodeFilter, Predictor, SplitKind, assign_folds, select_episodes};
use infer_sim::{GridSpec, Scene};

use std::path::PathBuf;

use anyhow::Context;
use infer_eval::Protocol;

use crate::evaluation::DataSource;
use crate::evaluation::args::{EvalArgs, build_predictor};
use crate::options::{DataArgs, named, predictor_names, write_atomic};
use crate::{Baseline, ModelSpec, PredictorName};

/// Where the detections come from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Detections {
    /// The detector's output recorded with the data (KITTI's det_02_pointrcnn cars).
    Recorded,
    /// Every labelled vehicle of each frame moved by Gaussian noise of `noise_m` metres (a
    /// perfect detector at 0): for data without detector output.
    Labels {
        /// Standard deviation of the position noise, metres.
        noise_m: f64,
        /// Seed of the noise.
        seed: u64,
    },
}

/// One fold of the trajectory split.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FoldChoice {
    /// The fold kept.
    pub only: usize,
    /// Number of folds.
    pub folds: usize,
    /// Seed of the fold assignment (the same as training's).
    pub fold_seed: u64,
}

/// Scenes with detections per frame (`None` for a scene without any), and what they are.
pub struct TrackingData {
    /// The scenes, scored against their labels.
    pub scenes: Vec<Scene>,
    /// Per scene, per frame, the detected vehicle positions (world metres).
    pub detections: Vec<Option<Vec<Vec<Point2<f64>>>>>,
    /// What the detections are, for the table's header.
    pub described: String,
}

impl TrackingData {
    /// Loads `source` with `detections`.
    pub fn load(source: &DataSource, detections: Detections) -> anyhow::Result<Self> {
        match detections {
            Detections::Recorded => {
                anyhow::ensure!(
                    source.is_kitti(),
                    "only KITTI has recorded detections; use --detections labels for other data"
                );
                let data = source.kitti()?;
                Ok(Self { scenes: data.scenes, detections: data.detections, described: "det_02_pointrcnn cars".into() })
            }
            Detections::Labels { noise_m, seed } => {
                anyhow::ensure!(
                    noise_m.is_finite() && noise_m >= 0.0,
                    "--detection-noise must be a non-negative number of metres"
                );
                let (scenes, name) = source.load()?;
                Self::from_labels(scenes, &name, noise_m, seed)
            }
        }
    }

    /// Detections made from the labels of `scenes` (see [`Detections::Labels`]).
    pub fn from_labels(scenes: Vec<Scene>, name: &str, noise_m: f64, seed: u64) -> anyhow::Result<Self> {
        let detections = scenes.iter().map(|s| Some(label_detections(s, noise_m, seed))).collect();
        Ok(Self { scenes, detections, described: format!("the labelled vehicles of {name} with {noise_m} m of noise") })
    }

    /// The tracks to associate: those `filter` keeps, restricted to `fold` if given (a
    /// checkpoint is only tracked on the fold it was trained without, never on its training
    /// tracks; folds as `infer eval` assigns them, by trajectory).
    pub fn episodes(&self, filter: &EpisodeFilter, fold: Option<FoldChoice>) -> anyhow::Result<Vec<Episode>> {
        let mut episodes = select_episodes(&self.scenes, filter, &GridSpec::PAPER);
        if let Some(f) = fold {
            anyhow::ensure!(f.only < f.folds, "--only-fold {} must be below --folds {}", f.only, f.folds);
            let folds = assign_folds(&episodes, f.folds, SplitKind::Trajectories, f.fold_seed)?;
            episodes = episodes.into_iter().zip(folds).filter(|(_, k)| *k == f.only).map(|(e, _)| e).collect();
        }
        anyhow::ensure!(!episodes.is_empty(), "no tracks to associate (check the data, --filter and --only-fold)");
        Ok(episodes)
    }

    /// Associates each predictor's predicted position of every track's vehicle with the
    /// detections (see [`infer_eval::tracking::association`]), one report per predictor.
    pub fn associate(
        &self,
        predictors: &[&dyn Predictor],
        episodes: &[Episode],
        cfg: &AssociationConfig,
    ) -> anyhow::Result<Vec<AssociationReport>> {
        predictors.iter().map(|p| Ok(association(*p, &self.scenes, &self.detections, episodes, cfg)?)).collect()
    }

    /// The table `infer track` prints.
    pub fn table(&self, reports: &[AssociationReport], cfg: &AssociationConfig) -> String {
        let mut out = format!(
            "association of the VoI's predicted position with {} (nearest in L2, gate {} m) over the next {} s, scored against the labels ({} protocol)\n",
            self.described,
            cfg.gate_m,
            cfg.horizon_s,
            cfg.protocol.name()
        );
        out += &format!(
            "{:<12} {:>7} {:>7} {:>9} {:>6} {:>10}  per-track mean [95% CI]\n",
            "predictor", "tracks", "frames", "accuracy", "lost", "undetected"
        );
        for r in reports {
            out += &format!(
                "{:<12} {:>7} {:>7} {:>8.2}% {:>6} {:>10}  {:.2}% [{:.2}, {:.2}]\n",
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
        out
    }
}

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

/// A tracking job: a predictor associated with the detections of the next frames, beside
/// constant velocity (`infer track`'s flags are its fields).
#[derive(clap::Args, Debug)]
pub struct TrackArgs {
    /// The scenes tracked.
    #[command(flatten)]
    pub data: DataArgs,
    /// Detections to associate with: `recorded` (the default for KITTI) or `labels` (the
    /// default, and the only choice, for other data).
    #[arg(long, value_enum)]
    pub detections: Option<DetectionSource>,
    /// Standard deviation of the position noise of `--detections labels`, metres.
    #[arg(long, value_name = "METRES", default_value_t = 0.3)]
    pub detection_noise: f64,
    /// Seed of that noise.
    #[arg(long, default_value_t = 0)]
    pub noise_seed: u64,
    /// The model to associate with, named as everywhere: a baseline or a checkpoint folder
    /// (constant velocity is always run beside it).
    #[arg(long, value_name = "BASELINE|CHECKPOINT", conflicts_with_all = ["predictor", "checkpoint"])]
    pub model: Option<String>,
    /// The predictor to associate with (the long form of --model).
    #[arg(long, default_value = "cv", value_parser = predictor_names())]
    pub predictor: PredictorName,
    /// Checkpoint folder for a network predictor.
    #[arg(long, value_name = "DIR")]
    pub checkpoint: Option<PathBuf>,
    /// Future information: `strict` (predictions from the last observed frame only) or `paper`.
    /// Unlike `infer eval` (whose default is the paper's protocol) this defaults to `strict`:
    /// a tracker runs online, so it cannot know the ego's future poses or future maps.
    #[arg(long, default_value = "strict", value_parser = named::<Protocol>())]
    pub protocol: Protocol,
    /// Which trajectories are tracked.
    #[arg(long, default_value = "paper", value_parser = named::<infer_eval::EpisodeFilter>())]
    pub filter: infer_eval::EpisodeFilter,
    /// Seconds of next frames associated per track.
    #[arg(long, value_name = "SECONDS", default_value_t = 1.0, alias = "horizon")]
    pub horizon_s: f64,
    /// Detections farther than this from the prediction are never picked, metres.
    #[arg(long, value_name = "METRES", default_value_t = 2.0, alias = "gate")]
    pub gate_m: f64,
    /// The VoI's own detection must lie within this distance of its label, metres.
    #[arg(long, value_name = "METRES", default_value_t = 1.0, alias = "truth-match")]
    pub truth_match_m: f64,
    /// Track only this fold of the trajectory split. A checkpoint defaults to the fold it was
    /// trained without (its config.json says which), so it is never tracked on its training
    /// tracks; baselines default to every track.
    #[arg(long, value_name = "FOLD")]
    pub only_fold: Option<usize>,
    /// Folds of the trajectory split (as `infer eval --folds`).
    #[arg(long, default_value_t = 5)]
    pub folds: usize,
    /// Seed of the fold assignment (as `infer eval --fold-seed`, the same as training's).
    #[arg(long, default_value_t = 0)]
    pub fold_seed: u64,
    /// Also write both reports as JSON here.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

/// Runs the job, printing the table (and writing the JSON when asked).
pub fn run(mut args: TrackArgs) -> anyhow::Result<()> {
    if let Some(m) = args.model.take() {
        let mut e = EvalArgs::defaults();
        crate::evaluation::args::resolve_model(&m, &mut e)?;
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
    let episodes = data.episodes(&args.filter, fold)?;
    let reports = data.associate(&refs, &episodes, &cfg)?;
    print!("{}", data.table(&reports, &cfg));
    if let Some(p) = &args.json {
        write_atomic(p, &serde_json::to_string_pretty(&reports)?)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluation::Baseline;
    use crate::testing::convoy;
    use infer_eval::Protocol;

    #[test]
    fn constant_velocity_tracks_exact_label_detections_and_frozen_loses_them() {
        let data = TrackingData::from_labels(vec![convoy("a", 10.0, 7.0, 2, 6.0)], "t", 0.0, 0).unwrap();
        assert_eq!(data.described, "the labelled vehicles of t with 0 m of noise");
        let cfg = AssociationConfig { protocol: Protocol::Strict, horizon_s: 2.0, ..Default::default() };
        let (cv, frozen) = (Baseline::Cv.predictor(), Baseline::Frozen.predictor());
        let episodes = data.episodes(&EpisodeFilter::PAPER, None).unwrap();
        assert_eq!(episodes.len(), 2);
        let reports = data.associate(&[cv.as_ref(), frozen.as_ref()], &episodes, &cfg).unwrap();
        assert_eq!(reports.len(), 2);
        assert_eq!(reports[0].accuracy, 1.0, "constant velocity follows constant motion exactly");
        assert!(reports[1].accuracy < 1.0, "staying put loses a car moving 1 m per frame: {}", reports[1].accuracy);
        let table = data.table(&reports, &cfg);
        assert!(table.lines().nth(2).unwrap().starts_with("cv ") && table.contains("100.00%"), "{table}");
        // One fold of two keeps one of the two cars; a fold out of range is an error.
        let fold = |only| Some(FoldChoice { only, folds: 2, fold_seed: 0 });
        let (a, b) = (
            data.episodes(&EpisodeFilter::PAPER, fold(0)).unwrap(),
            data.episodes(&EpisodeFilter::PAPER, fold(1)).unwrap(),
        );
        assert_eq!((a.len(), b.len()), (1, 1));
        assert_ne!(a[0].voi, b[0].voi);
        assert!(
            data.episodes(&EpisodeFilter::PAPER, fold(2))
                .unwrap_err()
                .to_string()
                .contains("--only-fold 2 must be below")
        );
        let e = TrackingData::load(&DataSource::Synthetic("x".into()), Detections::Recorded).err().unwrap();
        assert!(e.to_string().contains("only KITTI has recorded detections"), "{e}");
        let e = TrackingData::load(&DataSource::Synthetic("x".into()), Detections::Labels { noise_m: -1.0, seed: 0 });
        assert!(e.err().unwrap().to_string().contains("--detection-noise"));
    }
}
