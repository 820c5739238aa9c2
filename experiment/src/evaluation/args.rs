//! The evaluation job in the form the command line states it ([`EvalArgs`]), and scoring
//! with a progress bar.

use std::path::PathBuf;

use anyhow::Context;

use infer_eval::{AdeReport, EpisodeFilter, Predictor, Protocol, SplitKind, SuiteConfig};
use infer_model::Architecture;
use infer_sim::StaticChannel;

use super::{EvalRequest, LoadedScenes, ModelSpec, NetworkOptions, Observation, PredictorName, Scoring, TestData};
use crate::options::{DataArgs, DeviceArg, at_least_one, named, predictor_names};
use crate::progress::ItemProgress;

/// An evaluation job as the command line states it: `infer eval`'s flags are its fields, and
/// `compare`, `check`, `track` and `diagnose` read the same set. [`EvalArgs::request`] is its
/// typed form.
#[derive(clap::Args, Debug, Clone)]
pub struct EvalArgs {
    /// The scenes scored.
    #[command(flatten)]
    pub data: DataArgs,
    /// The model, named as every command names one: a baseline (`cv`, `ctrv`, `markov`,
    /// `frozen`), a checkpoint folder, whose architecture is read from its config.json, or a
    /// predictions file (`.json` / `.csv`, as --predictions).
    #[arg(long, value_name = "BASELINE|CHECKPOINT|PREDICTIONS", conflicts_with_all = ["predictor", "checkpoint", "predictions"])]
    pub model: Option<String>,
    /// Which predictor (the long form of --model: a baseline, or an architecture with
    /// --checkpoint, checked against the checkpoint's own).
    #[arg(long, default_value = "cv", value_parser = predictor_names())]
    pub predictor: PredictorName,
    /// What the predictor may see of the future (see `infer eval --help`).
    ///
    /// `paper`: future ego poses and future static layers are given, each step is scored in
    /// its own ego frame, positions are quantised to 0.25 m cells (the official code).
    /// `strict`: nothing of the future; all steps in the last observed ego frame.
    #[arg(long, default_value = "paper", value_parser = named::<Protocol>())]
    pub protocol: Protocol,
    /// Number of cross-validation folds (per-fold ADE and their mean are reported).
    #[arg(long, default_value_t = 5)]
    pub folds: usize,
    /// Fold by trajectories (the paper) or keep sequences whole.
    #[arg(long, default_value = "trajectories", value_parser = named::<SplitKind>())]
    pub split: SplitKind,
    /// Which trajectories are scored: `paper` needs >= 6 s (2 s observed + 4 s future),
    /// `loose` >= 3 s (horizons a track does not reach are not scored for it).
    #[arg(long, default_value = "paper", value_parser = named::<EpisodeFilter>())]
    pub filter: EpisodeFilter,
    /// K of the top-K metrics (per-step top-K as the paper; minADE_K/minFDE_K over trajectories).
    #[arg(long, short, default_value_t = 5, value_parser = at_least_one)]
    pub k: usize,
    /// Seed of the fold assignment (the same as `infer train --fold-seed`).
    #[arg(long, default_value_t = 0)]
    pub fold_seed: u64,
    /// Seed of the bootstrap resampling of the intervals.
    #[arg(long, default_value_t = 0)]
    pub bootstrap_seed: u64,
    /// Seed of the --position-noise draws.
    #[arg(long, default_value_t = 0)]
    pub noise_seed: u64,
    /// Bootstrap resamples for the 95% intervals.
    #[arg(long, default_value_t = 1000, value_parser = at_least_one)]
    pub bootstrap: usize,
    /// Score only the scenes recorded at this frame rate, Hz (a synthetic dataset made at
    /// several rates holds the same vehicles at each, so it is scored one rate at a time).
    #[arg(long, value_name = "HZ")]
    pub frame_rate: Option<f64>,
    /// Mirror every scene (right-hand KITTI becomes left-hand traffic).
    #[arg(long)]
    pub mirror: bool,
    /// Score predictions made elsewhere instead of a predictor: a `.json` or `.csv` file of
    /// ranked world positions per track and future step (formats in the README, "Bring your
    /// own model"; `infer export` writes the tracks with their keys).
    #[arg(long, value_name = "FILE", conflicts_with = "checkpoint")]
    pub predictions: Option<PathBuf>,
    /// Checkpoint folder of a trained network (`--predictor infer|infer-skip|encoder-decoder`).
    #[arg(long, value_name = "DIR")]
    pub checkpoint: Option<PathBuf>,
    /// Score only the tracks of this fold (the test fold a checkpoint was trained without).
    #[arg(long, value_name = "FOLD")]
    pub only_fold: Option<usize>,
    /// Score only the tracks of scenes with a road map (on KITTI the sequences that have a
    /// map, about half; synthetic scenes all have one): where a map layer can matter. Folds are
    /// assigned first, so `--only-fold` is still the same vehicles.
    #[arg(long)]
    pub mapped_only: bool,
    /// Networks: refine each argmax below the cell size (parabola through its neighbours).
    #[arg(long)]
    pub refine: bool,
    /// Networks: trajectory hypotheses (the plain rollout plus one per further first-step peak).
    #[arg(long, default_value_t = 5, value_parser = at_least_one)]
    pub rollouts: usize,
    /// Networks: compute device.
    #[arg(long, value_enum, default_value_t = DeviceArg::Flex)]
    pub device: DeviceArg,
    /// Bring every scene to this domain first: `rht` / `lht` (scenes of the other handedness
    /// are mirrored) or a frame rate such as `5hz` or `7.5hz` (scenes resampled to it);
    /// repeatable.
    #[arg(long, value_name = "rht|lht|RATEhz")]
    pub domain: Vec<infer_eval::transfer::Domain>,
    /// Test-time channel ablation: remove these static layers from every scene.
    #[arg(long, value_parser = named::<StaticChannel>(), value_delimiter = ',', value_name = "LAYER,...")]
    pub drop: Vec<StaticChannel>,
    /// What the predictor observes (it is always scored against the labels): `labels`, or
    /// `detections`: KITTI's det_02_pointrcnn boxes, each labelled vehicle associated with its
    /// nearest detection within 2 m (missed ones coast on their label; unmatched detections
    /// are extra vehicles; raw drives, which have no detections, keep their labels).
    #[arg(long, default_value = "labels", value_parser = named::<Observation>())]
    pub inputs: Observation,
    /// Sensor noise: Gaussian noise of this many metres on every observed agent position
    /// (and a quarter of it, in radians, on headings), per frame, seeded by --noise-seed.
    #[arg(long, default_value_t = 0.0, value_name = "METRES")]
    pub position_noise: f64,
    /// Also write the report as JSON here.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Also write the report as Markdown here.
    #[arg(long, value_name = "FILE")]
    pub markdown: Option<PathBuf>,
    /// Also write every scored track's results here, for statistics of your own: `.csv` (one
    /// row per track: sequence, vehicle, first frame, fold, frame rate, ADE and FDE per
    /// horizon) or `.json` (the same plus the error at every future step).
    #[arg(long, value_name = "FILE.csv|FILE.json")]
    pub per_track: Option<PathBuf>,
    /// Also write every scored track's predicted positions (world metres, ranked) as the JSON
    /// that `--predictions` reads, to rescore, ensemble or plot them elsewhere. (For networks
    /// with likelihood maps the suite scores the maps; the file holds the network's decoding.)
    #[arg(long, value_name = "FILE.json")]
    pub save_predictions: Option<PathBuf>,
}

impl EvalArgs {
    /// The defaults of `infer eval` (which the gate and tracking start from).
    pub fn defaults() -> Self {
        crate::options::defaults(&[])
    }
}

impl EvalArgs {
    /// The model the arguments name (`--model`, `--predictions`, a baseline `--predictor`, or
    /// a network `--predictor` with `--checkpoint`), and the architecture the caller named.
    pub fn model_spec(&self) -> anyhow::Result<(ModelSpec, Option<Architecture>)> {
        if let Some(m) = &self.model {
            return Ok((ModelSpec::parse(m)?, None));
        }
        if let Some(path) = &self.predictions {
            return Ok((ModelSpec::Predictions(path.clone()), None));
        }
        if let PredictorName::Baseline(b) = self.predictor {
            anyhow::ensure!(self.checkpoint.is_none(), "--checkpoint is for networks, not the {} baseline", b.name());
            return Ok((ModelSpec::Baseline(b), None));
        }
        let dir = self
            .checkpoint
            .as_ref()
            .context("networks need --checkpoint DIR (a folder with config.json and model.bpk)")?;
        let arch = match self.predictor {
            PredictorName::Network(a) => Some(a),
            PredictorName::Baseline(_) => None,
        };
        Ok((ModelSpec::Checkpoint(dir.clone()), arch))
    }

    /// The scoring job the arguments ask for (what a sweep's worker is handed too).
    pub fn request(&self) -> anyhow::Result<EvalRequest> {
        let (model, architecture) = self.model_spec()?;
        Ok(EvalRequest {
            model,
            architecture,
            data: self.test_data(),
            scoring: self.scoring(),
            refine: self.refine,
            rollouts: self.rollouts,
        })
    }

    /// How networks are run.
    pub fn network_options(&self) -> anyhow::Result<NetworkOptions> {
        Ok(NetworkOptions { refine: self.refine, rollouts: self.rollouts, device: self.device.device()? })
    }

    /// The scenes scored and what is done to them.
    pub fn test_data(&self) -> TestData {
        TestData {
            source: self.data.source(),
            observation: self.inputs,
            position_noise_m: self.position_noise,
            noise_seed: self.noise_seed,
            frame_rate: self.frame_rate,
            mirror: self.mirror,
            domains: self.domain.clone(),
            drop: self.drop.clone(),
        }
    }

    /// Which tracks are scored and how.
    pub fn scoring(&self) -> Scoring {
        let mut suite = SuiteConfig::new(self.protocol);
        suite.k = self.k;
        suite.bootstrap = self.bootstrap;
        suite.seed = self.bootstrap_seed;
        Scoring {
            filter: self.filter,
            split: self.split,
            folds: self.folds,
            fold_seed: self.fold_seed,
            only_fold: self.only_fold,
            mapped_only: self.mapped_only,
            suite,
        }
    }
}

/// The predictor the arguments ask for: a baseline, a predictions file, or a network loaded
/// from its checkpoint.
pub fn build_predictor(args: &EvalArgs) -> anyhow::Result<Box<dyn Predictor>> {
    let (spec, arch) = args.model_spec()?;
    spec.load(arch, &args.network_options()?)
}

/// A model named the one way every command names it (see [`ModelSpec::parse`]). Sets
/// `eval.predictor` (and `eval.checkpoint`) to match and builds the predictor.
pub fn predictor_from_spec(spec: &str, eval: &mut EvalArgs) -> anyhow::Result<Box<dyn Predictor>> {
    resolve_model(spec, eval)?;
    build_predictor(eval)
}

/// Sets `eval.predictor`, `eval.checkpoint` and `eval.predictions` to what the model name
/// `spec` means, without loading anything but a checkpoint's config.
pub fn resolve_model(spec: &str, eval: &mut EvalArgs) -> anyhow::Result<()> {
    let spec = ModelSpec::parse(spec)?;
    eval.model = None;
    if let Some(name) = PredictorName::of(&spec, spec.architecture()?) {
        eval.predictor = name;
    }
    (eval.checkpoint, eval.predictions) = match spec {
        ModelSpec::Baseline(_) => (None, None),
        ModelSpec::Checkpoint(dir) => (Some(dir), None),
        ModelSpec::Predictions(file) => (None, Some(file)),
    };
    Ok(())
}

/// The scenes the arguments score, transformed as they say.
pub fn load_scenes(args: &EvalArgs) -> anyhow::Result<LoadedScenes> {
    args.test_data().load()
}

/// Runs the suite for one predictor on already loaded scenes, with a progress bar.
/// Returns the report and every track's results.
pub fn score(
    args: &EvalArgs,
    loaded: &LoadedScenes,
    predictor: &dyn Predictor,
) -> anyhow::Result<(AdeReport, Vec<infer_eval::TrackResult>)> {
    let scoring = args.scoring();
    let (episodes, _) = scoring.episodes(loaded)?;
    let bar = tracks_bar(episodes.len(), &predictor.name());
    let scored = scoring.score(loaded, predictor, &|| bar.inc());
    bar.finish();
    scored
}

/// A progress bar over tracks (a line a minute without a terminal).
pub fn tracks_bar(n: usize, label: &str) -> ItemProgress {
    ItemProgress::new(n, label, "tracks")
}
