//! `infer eval`: the ADE suite from the command line.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use infer_eval::baselines::{ConstantTurnRate, ConstantVelocity, Frozen, MarkovFilter};
use infer_eval::{
    AdeReport, DataDescription, EpisodeFilter, Predictor, Protocol, SplitKind, SuiteConfig, assign_folds, carry_folds,
    evaluate_observed, select_episodes,
};
use infer_sim::{GridSpec, Scene};

use super::device::DeviceArg;
use super::{DataArgs, write_atomic};

#[derive(Args, Debug, Clone)]
pub struct EvalArgs {
    #[command(flatten)]
    pub data: DataArgs,
    /// The model, named as every command names one: a baseline (`cv`, `ctrv`, `markov`,
    /// `frozen`), a checkpoint folder, whose architecture is read from its config.json, or a
    /// predictions file (`.json` / `.csv`, as --predictions).
    #[arg(long, value_name = "BASELINE|CHECKPOINT|PREDICTIONS", conflicts_with_all = ["predictor", "checkpoint", "predictions"])]
    pub model: Option<String>,
    /// Which predictor (the long form of --model: a baseline, or an architecture with
    /// --checkpoint, checked against the checkpoint's own).
    #[arg(long, value_enum, default_value_t = PredictorName::Cv)]
    pub predictor: PredictorName,
    /// What the predictor may see of the future (see `infer eval --help`).
    ///
    /// `paper`: future ego poses and future static layers are given, each step is scored in
    /// its own ego frame, positions are quantised to 0.25 m cells (the official code).
    /// `strict`: nothing of the future; all steps in the last observed ego frame.
    #[arg(long, value_enum, default_value_t = ProtocolArg::Paper)]
    pub protocol: ProtocolArg,
    /// Number of cross-validation folds (per-fold ADE and their mean are reported).
    #[arg(long, default_value_t = 5)]
    pub folds: usize,
    /// Fold by trajectories (the paper) or keep sequences whole.
    #[arg(long, value_enum, default_value_t = SplitArg::Trajectories)]
    pub split: SplitArg,
    /// Which trajectories are scored: `paper` needs >= 6 s (2 s observed + 4 s future),
    /// `loose` >= 3 s (horizons a track does not reach are not scored for it).
    #[arg(long, value_enum, default_value_t = FilterArg::Paper)]
    pub filter: FilterArg,
    /// K of the top-K metrics (per-step top-K as the paper; minADE_K/minFDE_K over trajectories).
    #[arg(long, short, default_value_t = 5, value_parser = super::at_least_one)]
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
    #[arg(long, default_value_t = 1000, value_parser = super::at_least_one)]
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
    /// Networks: refine each argmax below the cell size (parabola through its neighbours).
    #[arg(long)]
    pub refine: bool,
    /// Networks: trajectory hypotheses (the plain rollout plus one per further first-step peak).
    #[arg(long, default_value_t = 5)]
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
    #[arg(long, value_enum, value_delimiter = ',', value_name = "LAYER,...")]
    pub drop: Vec<DropLayer>,
    /// What the predictor observes (it is always scored against the labels): `labels`, or
    /// `detections`: KITTI's det_02_pointrcnn boxes, each labelled vehicle associated with its
    /// nearest detection within 2 m (missed ones coast on their label; unmatched detections
    /// are extra vehicles; raw drives, which have no detections, keep their labels).
    #[arg(long, value_enum, default_value_t = InputsArg::Labels)]
    pub inputs: InputsArg,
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

/// What `--inputs` shows the predictor.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputsArg {
    /// The labelled boxes.
    Labels,
    /// KITTI's det_02_pointrcnn boxes.
    Detections,
}

/// A static layer removed by `--drop`.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropLayer {
    /// The road surface.
    Road,
    /// Lane markings.
    Lane,
    /// Obstacles.
    Obstacles,
}

impl DropLayer {
    fn channel(self) -> infer_sim::StaticChannel {
        match self {
            DropLayer::Road => infer_sim::StaticChannel::Road,
            DropLayer::Lane => infer_sim::StaticChannel::Lane,
            DropLayer::Obstacles => infer_sim::StaticChannel::Obstacles,
        }
    }
}

#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum PredictorName {
    /// Constant velocity from the last 0.5 s.
    Cv,
    /// Constant turn rate and velocity.
    Ctrv,
    /// The copy solution: the target stays in its last observed cell of each future view (a
    /// network that copies its target channel scores this).
    Frozen,
    /// Grid Bayes filter with a constant-velocity motion model (the paper's Markov baseline).
    Markov,
    /// INFER from --checkpoint.
    Infer,
    /// INFER-Skip from --checkpoint.
    InferSkip,
    /// The encoder-decoder without LSTM from --checkpoint.
    EncoderDecoder,
}

#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProtocolArg {
    /// Future ego poses and static layers known; per-frame scoring (official code).
    Paper,
    /// Nothing of the future known; scoring in the last observed ego frame.
    Strict,
}

#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum SplitArg {
    /// Shuffle trajectories into folds.
    Trajectories,
    /// Keep each sequence in one fold.
    Sequences,
}

#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum FilterArg {
    /// >= 60 frames at 10 Hz.
    Paper,
    /// >= 30 frames at 10 Hz.
    Loose,
}

impl EvalArgs {
    /// `infer eval`'s arguments as parsed from `argv` (without the program name): how the
    /// demo, the gate, tracking and the report reuse the command's own defaults.
    pub fn from_argv<I: IntoIterator<Item = S>, S: Into<std::ffi::OsString> + Clone>(argv: I) -> anyhow::Result<Self> {
        #[derive(clap::Parser)]
        struct EvalCli {
            #[command(flatten)]
            eval: EvalArgs,
        }
        use clap::Parser;
        let argv = std::iter::once(std::ffi::OsString::from("eval")).chain(argv.into_iter().map(Into::into));
        Ok(EvalCli::try_parse_from(argv)?.eval)
    }

    /// The defaults of `infer eval`.
    pub fn defaults() -> Self {
        Self::from_argv(std::iter::empty::<&str>()).expect("the defaults parse")
    }
}

impl PredictorName {
    /// A baseline (no checkpoint needed).
    pub fn baseline(self) -> Option<Box<dyn Predictor>> {
        Some(match self {
            PredictorName::Cv => Box::new(ConstantVelocity::default()),
            PredictorName::Ctrv => Box::new(ConstantTurnRate::default()),
            PredictorName::Frozen => Box::new(Frozen),
            PredictorName::Markov => Box::new(MarkovFilter::default()),
            _ => return None,
        })
    }
}

/// The predictor the arguments ask for: a baseline, or a network loaded from --checkpoint.
pub fn build_predictor(args: &EvalArgs) -> anyhow::Result<Box<dyn Predictor>> {
    if let Some(m) = &args.model {
        return predictor_from_spec(m, &mut EvalArgs { model: None, ..args.clone() });
    }
    if let Some(path) = &args.predictions {
        let p = infer_eval::external::ExternalPredictions::load(path)?;
        anyhow::ensure!(!p.is_empty(), "{}: no tracks", path.display());
        return Ok(Box::new(p));
    }
    if let Some(p) = args.predictor.baseline() {
        anyhow::ensure!(
            args.checkpoint.is_none(),
            "--checkpoint is for networks, not the {} baseline",
            args.predictor.to_possible_value().expect("no skipped variants").get_name()
        );
        return Ok(p);
    }
    let dir =
        args.checkpoint.as_ref().context("networks need --checkpoint DIR (a folder with config.json and model.bpk)")?;
    let device = args.device.device()?;
    let (cfg, net) =
        infer_model::checkpoint::load_net(dir, &device).with_context(|| format!("loading {}", dir.display()))?;
    let arch = cfg.model.net.architecture;
    let wanted = match args.predictor {
        PredictorName::Infer => infer_model::Architecture::Infer,
        PredictorName::InferSkip => infer_model::Architecture::InferSkip,
        _ => infer_model::Architecture::EncoderDecoder,
    };
    anyhow::ensure!(arch == wanted, "{}: the checkpoint holds {}, not {}", dir.display(), arch.name(), wanted.name());
    // The decoding the checkpoint's maps were trained for; --refine adds refinement to the paper's.
    let base = infer_model::Decoding::for_model(&cfg.model);
    let decoding = infer_model::Decoding { refine: base.refine || args.refine, rollouts: args.rollouts.max(1), ..base };
    Ok(Box::new(infer_model::InferPredictor::new(net, cfg.model, decoding, device)))
}

/// A model named the one way every command names it: a baseline (`cv`, `ctrv`, `markov`,
/// `frozen`), a checkpoint folder, whose architecture is read from its `config.json`, or a file
/// of predictions made elsewhere (`.json` / `.csv`, see `--predictions`).
/// Sets `eval.predictor` (and `eval.checkpoint`) to match and builds the predictor.
pub fn predictor_from_spec(spec: &str, eval: &mut EvalArgs) -> anyhow::Result<Box<dyn Predictor>> {
    resolve_model(spec, eval)?;
    build_predictor(eval)
}

/// Sets `eval.predictor`, `eval.checkpoint` and `eval.predictions` to what the model name
/// `spec` means (see [`predictor_from_spec`]), without loading anything but a checkpoint's
/// config.
pub fn resolve_model(spec: &str, eval: &mut EvalArgs) -> anyhow::Result<()> {
    eval.model = None;
    if let Some(b) = PredictorName::from_str(spec, false).ok().filter(|p| p.baseline().is_some()) {
        eval.predictor = b;
        eval.checkpoint = None;
        return Ok(());
    }
    let dir = PathBuf::from(spec);
    if dir.is_file() && matches!(dir.extension().and_then(|e| e.to_str()), Some("json" | "csv")) {
        eval.predictions = Some(dir);
        eval.checkpoint = None;
        return Ok(());
    }
    anyhow::ensure!(
        dir.join("config.json").exists(),
        "model {spec:?}: neither a baseline (cv, ctrv, markov, frozen), a checkpoint folder with config.json, nor a predictions file (.json or .csv)"
    );
    let cfg = infer_model::checkpoint::load_config(&dir).with_context(|| format!("reading {}", dir.display()))?;
    eval.predictor = match cfg.model.net.architecture {
        infer_model::Architecture::Infer => PredictorName::Infer,
        infer_model::Architecture::InferSkip => PredictorName::InferSkip,
        infer_model::Architecture::EncoderDecoder => PredictorName::EncoderDecoder,
    };
    eval.checkpoint = Some(dir);
    Ok(())
}

pub fn filter_of(f: FilterArg) -> EpisodeFilter {
    match f {
        FilterArg::Paper => EpisodeFilter::PAPER,
        FilterArg::Loose => EpisodeFilter::LOOSE,
    }
}

pub fn split_of(s: SplitArg) -> SplitKind {
    match s {
        SplitArg::Trajectories => SplitKind::Trajectories,
        SplitArg::Sequences => SplitKind::Sequences,
    }
}

impl From<ProtocolArg> for Protocol {
    fn from(p: ProtocolArg) -> Self {
        match p {
            ProtocolArg::Paper => Protocol::Paper,
            ProtocolArg::Strict => Protocol::Strict,
        }
    }
}

pub fn run(mut args: EvalArgs) -> anyhow::Result<i32> {
    // The file name is checked before scoring, so a typo costs nothing.
    let per_track = match &args.per_track {
        None => None,
        Some(p) => match p.extension().and_then(|e| e.to_str()) {
            Some(ext @ ("csv" | "json")) => Some((p.clone(), ext == "csv")),
            _ => anyhow::bail!("--per-track {}: name a .csv or .json file", p.display()),
        },
    };
    // `--model` resolves into --predictor / --checkpoint here, so what follows (the report's
    // description, the checkpoint's fold) reads the architecture the checkpoint holds.
    let predictor = match args.model.take() {
        Some(m) => predictor_from_spec(&m, &mut args)?,
        None => build_predictor(&args)?,
    };
    let loaded = load_scenes(&args)?;
    // Predictions are kept only when asked for: the recorder converts and stores every one.
    let recorder = args.save_predictions.as_ref().map(|_| infer_eval::external::Recorder::new(predictor.as_ref()));
    let (report, tracks) = score(
        &args,
        &loaded.name,
        &loaded.scenes,
        loaded.fold_reference.as_deref(),
        loaded.observed.as_deref(),
        recorder.as_ref().map_or(predictor.as_ref(), |r| r as &dyn Predictor),
    )?;
    print!("{}", report.to_table());
    write_outputs(&args, &report)?;
    if let (Some(path), Some(r)) = (&args.save_predictions, &recorder) {
        write_atomic(path, &r.to_json())?;
    }
    if let Some((path, csv)) = per_track {
        let horizons = suite_config(&args).horizons_s;
        let text = if csv {
            infer_eval::tracks_csv(&tracks, &horizons)
        } else {
            serde_json::to_string_pretty(&serde_json::json!({
                "predictor": report.predictor,
                "horizons_s": horizons,
                "tracks": tracks,
            }))?
        };
        write_atomic(&path, &text)?;
    }
    Ok(0)
}

/// Scenes ready to score.
pub struct LoadedScenes {
    /// The scenes `--data` names, mirrored, shifted to `--domain`s and stripped of `--drop`
    /// layers as asked.
    pub scenes: Vec<Scene>,
    /// The dataset's name, with what was done to it.
    pub name: String,
    /// The scenes before `--domain` shifts, when there were any: folds are assigned on them
    /// and carried over ([`infer_eval::carry_folds`]), so a fold is the same vehicles in every
    /// domain.
    pub fold_reference: Option<Vec<Scene>>,
    /// What the predictor observes instead of `scenes` (`--inputs detections`,
    /// `--position-noise`), transformed like them.
    pub observed: Option<Vec<Scene>>,
}

/// The scenes `--data` names (mirrored with `--mirror`) and the dataset's name.
pub fn load_scenes(args: &EvalArgs) -> anyhow::Result<LoadedScenes> {
    anyhow::ensure!(
        args.position_noise.is_finite() && args.position_noise >= 0.0,
        "--position-noise must be a distance in metres, got {}",
        args.position_noise
    );
    let (mut scenes, mut name, mut observed) = match args.inputs {
        InputsArg::Labels => {
            let (scenes, name) = args.data.load()?;
            (scenes, name, None)
        }
        InputsArg::Detections => {
            anyhow::ensure!(args.data.is_kitti(), "--inputs detections needs the KITTI data (det_02_pointrcnn)");
            let data = args.data.kitti.load()?;
            let observed = data
                .scenes
                .iter()
                .zip(&data.detection_boxes)
                .map(|(s, b)| match b {
                    // The association gate of `infer track`.
                    Some(b) => infer_eval::observation::detector_scene(
                        s,
                        b,
                        infer_eval::tracking::AssociationConfig::default().gate_m,
                    ),
                    None => s.clone(),
                })
                .collect();
            (data.scenes, "kitti observed through det_02_pointrcnn".to_string(), Some(observed))
        }
    };
    select_frame_rate(args.frame_rate, &name, &mut scenes, observed.as_mut())?;
    if args.position_noise > 0.0 {
        let base = observed.as_ref().unwrap_or(&scenes);
        observed = Some(
            base.iter()
                .map(|s| infer_eval::observation::noisy_scene(s, args.position_noise, args.noise_seed))
                .collect(),
        );
        name += &format!(" with {} m position noise", args.position_noise);
    }
    // Every transform below is applied to the observed copy too, so both stay frame for frame.
    if args.mirror {
        scenes = scenes.iter().map(Scene::mirrored).collect();
        observed = observed.map(|o| o.iter().map(Scene::mirrored).collect());
        name += " (mirrored)";
    }
    let fold_reference = (!args.domain.is_empty()).then(|| scenes.clone());
    for d in &args.domain {
        scenes = d.apply(&scenes)?;
        observed = observed.map(|o| d.apply(&o)).transpose()?;
        name += &format!(" as {}", d.name());
    }
    if !args.drop.is_empty() {
        let drop: Vec<infer_sim::StaticChannel> = args.drop.iter().map(|d| d.channel()).collect();
        let strip = |s: &mut Scene| {
            s.map.retain_mut(|layer| match layer {
                infer_sim::MapLayer::Vector(v) => !drop.contains(&v.channel),
                infer_sim::MapLayer::Raster(r) => {
                    r.class_channels.retain(|(_, c)| !drop.contains(c));
                    !r.class_channels.is_empty()
                }
            });
        };
        scenes.iter_mut().for_each(strip);
        if let Some(o) = observed.as_mut() {
            o.iter_mut().for_each(strip);
        }
        let names: Vec<String> = args.drop.iter().map(|d| format!("{d:?}").to_lowercase()).collect();
        name += &format!(" without {}", names.join(", "));
    }
    Ok(LoadedScenes { scenes, name, fold_reference, observed })
}

/// Keeps the scenes at `--frame-rate` (and their observed copies), or refuses a dataset whose
/// scenes have several rates: the same vehicles would be pooled once per rate under one header.
fn select_frame_rate(
    rate: Option<f64>,
    name: &str,
    scenes: &mut Vec<Scene>,
    observed: Option<&mut Vec<Scene>>,
) -> anyhow::Result<()> {
    use infer_sim::synth::scenes::fmt_rate;
    let mut rates: Vec<f64> = scenes.iter().map(|s| s.frame_rate).collect();
    rates.sort_by(f64::total_cmp);
    rates.dedup();
    let list = rates.iter().map(|r| fmt_rate(*r)).collect::<Vec<_>>().join(", ");
    let Some(want) = rate else {
        anyhow::ensure!(
            rates.len() <= 1,
            "{name} has scenes at {list} Hz, the same vehicles at each rate: score one rate with --frame-rate HZ"
        );
        return Ok(());
    };
    let keep: Vec<bool> = scenes.iter().map(|s| (s.frame_rate - want).abs() < 1e-9).collect();
    anyhow::ensure!(keep.iter().any(|k| *k), "--frame-rate {}: {name} has scenes at {list} Hz", fmt_rate(want));
    let filter = |v: &mut Vec<Scene>| {
        let mut k = keep.iter();
        v.retain(|_| *k.next().expect("one flag per scene"));
    };
    filter(scenes);
    if let Some(o) = observed {
        filter(o);
    }
    Ok(())
}

/// Runs the suite for one predictor on already loaded scenes. With `fold_reference` (the same
/// scenes before a domain shift) folds are assigned there and carried over.
/// Returns the report and every track's results.
pub fn score(
    args: &EvalArgs,
    dataset: &str,
    scenes: &[Scene],
    fold_reference: Option<&[Scene]>,
    observed: Option<&[Scene]>,
    predictor: &dyn Predictor,
) -> anyhow::Result<(AdeReport, Vec<infer_eval::TrackResult>)> {
    let (filter, split) = (filter_of(args.filter), split_of(args.split));
    let (episodes, folds) = scored_episodes(args, scenes, fold_reference)?;
    let cfg = suite_config(args);
    let mut dataset = dataset.to_string();
    if let Some(f) = args.only_fold {
        dataset += &format!(", fold {f} only");
    }
    let data = DataDescription { dataset, filter, split, folds: args.folds, fold_seed: args.fold_seed };
    let bar = tracks_bar(episodes.len(), &predictor.name());
    let observed = observed.unwrap_or(scenes);
    let scored = evaluate_observed(predictor, scenes, observed, &episodes, &folds, &data, &cfg, &|| bar.inc(1))?;
    bar.finish_and_clear();
    Ok(scored)
}

/// The suite's settings from the arguments.
pub fn suite_config(args: &EvalArgs) -> SuiteConfig {
    let mut cfg = SuiteConfig::new(args.protocol.into());
    cfg.k = args.k;
    cfg.bootstrap = args.bootstrap;
    cfg.seed = args.bootstrap_seed;
    cfg
}

/// A progress bar over tracks.
pub fn tracks_bar(n: usize, label: &str) -> ProgressBar {
    let bar = ProgressBar::new(n as u64).with_message(label.to_string());
    bar.set_style(
        ProgressStyle::with_template("{msg:>8} [{bar:40}] {pos}/{len} tracks {per_sec} eta {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar
}

/// The episodes the arguments score and their folds (carried from `fold_reference` when the
/// scenes were shifted to another domain), restricted to `--only-fold`.
pub fn scored_episodes(
    args: &EvalArgs,
    scenes: &[Scene],
    fold_reference: Option<&[Scene]>,
) -> anyhow::Result<(Vec<infer_eval::Episode>, Vec<usize>)> {
    let (filter, split) = (filter_of(args.filter), split_of(args.split));
    let mut episodes = select_episodes(scenes, &filter, &GridSpec::PAPER);
    // Sequence-wise folds depend only on the sequences, which no domain shift changes.
    let mut folds = match fold_reference.filter(|_| split == SplitKind::Trajectories) {
        Some(reference) => {
            let ref_episodes = select_episodes(reference, &filter, &GridSpec::PAPER);
            let ref_folds = assign_folds(&ref_episodes, args.folds, split, args.fold_seed)?;
            carry_folds(reference, &ref_episodes, &ref_folds, scenes, &episodes, args.folds)
        }
        None => assign_folds(&episodes, args.folds, split, args.fold_seed)?,
    };
    if let Some(only) = args.only_fold {
        anyhow::ensure!(only < args.folds, "--only-fold {only} must be below --folds {}", args.folds);
        let keep: Vec<bool> = folds.iter().map(|f| *f == only).collect();
        episodes = episodes.into_iter().zip(&keep).filter(|(_, k)| **k).map(|(e, _)| e).collect();
        folds.retain(|f| *f == only);
    }
    Ok((episodes, folds))
}

fn write_outputs(args: &EvalArgs, report: &AdeReport) -> anyhow::Result<()> {
    if let Some(p) = &args.json {
        write_atomic(p, &report.to_json())?;
    }
    if let Some(p) = &args.markdown {
        write_atomic(p, &report.to_markdown())?;
    }
    Ok(())
}
