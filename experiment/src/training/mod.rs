//! Training as an experiment: the named recipes, which tracks train and validate, what a
//! fine-tune may change, and the run folder's life cycle. `infer train` maps its flags onto
//! these.

mod request;
pub use request::{DropChannel, Position, TrainRequest, in_parallel, train};

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};

use infer_eval::{Episode, EpisodeFilter, SplitKind, assign_folds, select_episodes, select_windows};
use infer_model::checkpoint;
use infer_model::training::{DataRecord, Loss};
use infer_model::{Feedback, MapKind, ModelConfig, Upsampling};
use infer_sim::{AgentId, GridSpec, Scene};

/// A named set of training defaults: the recipes whose checkpoints are committed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Recipe {
    /// The default recipe (`models/infer-skip-mean-position-w0-ensemble7-kitti-128`): prior channels
    /// without a log-prior, the aligned decoder, the soft-argmax position, every run of at
    /// least 3 s, on 128 x 128 cells of 1 m.
    MeanPosition,
    /// The same at 64 x 64 cells of 2 m, four times faster (`models/infer-skip-mean-position-kitti-64`,
    /// the network CI gates and the demo shows).
    MeanPosition64,
    /// Beyond the paper: `mean-position-64` with an offset head beside the heatmap
    /// ([`infer_model::network::OffsetHead`]): each position regressed from the
    /// constant-velocity extrapolation, in the target's frame.
    OffsetHead64,
    /// The paper's network (its five channels, transposed-convolution decoder) trained the way
    /// that works here (`models/infer-skip-paper-network-kitti-64`).
    PaperNetwork,
    /// Prior channels and the constant-velocity log-prior on the output
    /// (`models/infer-skip-cv-prior-kitti-64`; it ties constant velocity).
    CvPrior,
    /// The official training as its saved arguments show it (`models/infer-skip-paper-kitti-64`).
    Paper,
}

/// What a recipe sets (every one of them a flag of `infer train`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecipeDefaults {
    /// Grid cells per side.
    pub grid_size: usize,
    /// Metres per cell.
    pub resolution: f64,
    /// Standard deviation of the target and label Gaussians, metres.
    pub target_sigma: f64,
    /// Read the prior channels.
    pub prior: bool,
    /// The constant-turn-rate channel too.
    pub turn_channel: bool,
    /// What the output map is.
    pub map: MapKind,
    /// Decode (and train) the spatial softmax's mean rather than its peak.
    pub mean_position: bool,
    /// What the rollout feeds back.
    pub feedback: Feedback,
    /// Start the classifier at zero.
    pub zero_classifier: bool,
    /// An offset head beside the heatmap.
    pub offset_head: bool,
    /// Weight of the constant-velocity log-prior on the output logits.
    pub prior_gain: f64,
    /// How the decoder upsamples.
    pub upsampling: Upsampling,
    /// Adam's learning rate.
    pub lr: f64,
    /// Tracks per batch.
    pub batch_size: usize,
    /// Epochs.
    pub epochs: usize,
    /// Epochs of one-step prediction before the rollout.
    pub curriculum_epochs: usize,
    /// Which runs give training windows.
    pub train_filter: EpisodeFilter,
    /// Seconds between training windows along a run (0: one window per scored track).
    pub window_stride_s: f64,
    /// Probability of mirroring a training track.
    pub mirror_prob: f64,
    /// Observed steps that only warm the state up.
    pub warmup_steps: usize,
    /// Networks trained (training seeds `--seed` onwards), made one ensemble when more than one.
    pub seeds: usize,
    /// The ensemble averages each network with its prediction on the mirrored scene.
    pub mirror_average: bool,
    /// The ensemble is blended with this baseline, by weights fitted on validation
    /// ([`crate::ensemble::fit_blend`]).
    pub blend: Option<crate::evaluation::Baseline>,
}

impl infer_sim::Named for Recipe {
    const ALL: &'static [Self] = &[
        Recipe::MeanPosition,
        Recipe::MeanPosition64,
        Recipe::OffsetHead64,
        Recipe::PaperNetwork,
        Recipe::CvPrior,
        Recipe::Paper,
    ];

    fn name(self) -> &'static str {
        match self {
            Recipe::MeanPosition => "mean-position",
            Recipe::MeanPosition64 => "mean-position-64",
            Recipe::OffsetHead64 => "offset-head-64",
            Recipe::PaperNetwork => "paper-network",
            Recipe::CvPrior => "cv-prior",
            Recipe::Paper => "paper",
        }
    }

    fn about(self) -> &'static str {
        match self {
            Recipe::MeanPosition => {
                "the default: seven 128 x 128 INFER-Skip networks averaged with their mirror images and blended with cv (--seeds 1: one)"
            }
            Recipe::MeanPosition64 => "one mean-position network at 64 x 64 cells of 2 m, 3 epochs of about 10 minutes",
            Recipe::OffsetHead64 => {
                "mean-position-64 with a head regressing each position as an offset from constant velocity"
            }
            Recipe::PaperNetwork => "the paper's network and five channels, trained as mean-position, 9 epochs",
            Recipe::CvPrior => "prior channels and the constant-velocity log-prior on the output (it ties cv)",
            Recipe::Paper => "the official training as its saved arguments show it (MSE on likelihood maps, 60 epochs)",
        }
    }
}

impl Recipe {
    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        infer_sim::Named::name(self)
    }

    /// The recipe's settings.
    pub fn defaults(self) -> RecipeDefaults {
        match self {
            Recipe::MeanPosition => RecipeDefaults {
                grid_size: 128,
                resolution: 1.0,
                target_sigma: 1.0,
                // The epoch-1 model was the best on validation in every run of this recipe.
                epochs: 2,
                // Seven seeds averaged, each with its mirror image: on validation better than
                // any one of them; with the blend, the best of 3, 5 and 7 seeds on validation
                // tracks left out of the blend's fit (README, "Seeds and ensembles").
                seeds: 7,
                mirror_average: true,
                // Then blended with constant velocity where the two err differently: better
                // than the average alone on validation (fold 0 is spent: no choice rests on it;
                // `infer benchmark` is the measure).
                blend: Some(crate::evaluation::Baseline::Cv),
                ..Recipe::MeanPosition64.defaults()
            },
            Recipe::MeanPosition64 => RecipeDefaults {
                prior_gain: 0.0,
                mean_position: true,
                upsampling: Upsampling::NearestConv,
                lr: 1e-3,
                train_filter: EpisodeFilter::LOOSE,
                window_stride_s: 4.0,
                // Every observed step trains: with the first 15 as warm-up only, the network's
                // one-step predictions from the true input were 0.5 m off (its first future
                // step worse than its second); with none, 0.25 m (README, "Its first step").
                warmup_steps: 0,
                ..Recipe::CvPrior.defaults()
            },
            Recipe::OffsetHead64 => RecipeDefaults { offset_head: true, ..Recipe::MeanPosition64.defaults() },
            Recipe::PaperNetwork => RecipeDefaults {
                prior: false,
                turn_channel: false,
                upsampling: Upsampling::Transposed,
                epochs: 9,
                // As its committed checkpoint was trained (before the warm-up change).
                warmup_steps: 15,
                ..Recipe::MeanPosition64.defaults()
            },
            Recipe::CvPrior => RecipeDefaults {
                grid_size: 64,
                resolution: 2.0,
                target_sigma: 2.0,
                prior: true,
                turn_channel: true,
                map: MapKind::Logits,
                mean_position: false,
                feedback: Feedback::Peak,
                zero_classifier: true,
                offset_head: false,
                prior_gain: 1.0,
                upsampling: Upsampling::Transposed,
                lr: 3e-4,
                batch_size: 4,
                epochs: 3,
                curriculum_epochs: 0,
                train_filter: EpisodeFilter::PAPER,
                window_stride_s: 0.0,
                mirror_prob: 0.5,
                warmup_steps: 15,
                seeds: 1,
                mirror_average: false,
                blend: None,
            },
            Recipe::Paper => RecipeDefaults {
                grid_size: 64,
                resolution: 2.0,
                target_sigma: 2.0,
                prior: false,
                turn_channel: false,
                map: MapKind::Likelihood,
                mean_position: false,
                feedback: Feedback::MinMax,
                zero_classifier: false,
                offset_head: false,
                prior_gain: 1.0,
                upsampling: Upsampling::Transposed,
                lr: 1e-4,
                batch_size: 1,
                epochs: 60,
                curriculum_epochs: 10,
                train_filter: EpisodeFilter::LOOSE,
                window_stride_s: 4.0,
                mirror_prob: 0.0,
                warmup_steps: 0,
                seeds: 1,
                mirror_average: false,
                blend: None,
            },
        }
    }
}

/// The loss a model trains with: MSE on labels times `label_scale` (default H x W, the
/// official code) for likelihood maps, the soft-argmax distance plus `ce_weight` times the
/// cross-entropy for mean-decoding logits, the cross-entropy for the others. A fine-tune keeps
/// its checkpoint's loss (`init_loss`) unless a scale is given.
pub fn loss_for(
    model: &ModelConfig,
    label_scale: Option<f64>,
    ce_weight: f64,
    init_loss: Option<Loss>,
) -> anyhow::Result<Loss> {
    Ok(match model.map_kind() {
        MapKind::Likelihood => match (label_scale, init_loss) {
            (Some(label_scale), _) => Loss::Mse { label_scale },
            (None, Some(loss)) => loss,
            (None, None) => Loss::Mse { label_scale: (model.grid_size * model.grid_size) as f64 },
        },
        MapKind::Logits => {
            anyhow::ensure!(label_scale.is_none(), "--label-scale is for --map likelihood (MSE)");
            if model.decodes_mean() {
                anyhow::ensure!(ce_weight.is_finite() && ce_weight >= 0.0, "--ce-weight must be >= 0, got {ce_weight}");
                Loss::SoftArgmax { ce_weight }
            } else {
                Loss::SoftmaxCe
            }
        }
    })
}

/// A model setting a fine-tune keeps from its checkpoint, by the flag that sets it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelFlag {
    /// `--architecture`.
    Architecture,
    /// `--grid-size`.
    GridSize,
    /// `--resolution`.
    Resolution,
    /// `--target-sigma`.
    TargetSigma,
    /// `--drop`.
    Drop,
    /// `--prior`.
    Prior,
    /// `--history-s`.
    HistoryS,
    /// `--turn-channel`.
    TurnChannel,
    /// `--map`.
    Map,
    /// `--position`.
    Position,
    /// `--feedback`.
    Feedback,
    /// `--zero-classifier`.
    ZeroClassifier,
    /// `--upsampling`.
    Upsampling,
    /// `--offset-head`.
    OffsetHead,
    /// `--view`.
    View,
}

impl ModelFlag {
    /// The flag.
    pub fn flag(self) -> &'static str {
        match self {
            ModelFlag::Architecture => "--architecture",
            ModelFlag::GridSize => "--grid-size",
            ModelFlag::Resolution => "--resolution",
            ModelFlag::TargetSigma => "--target-sigma",
            ModelFlag::Drop => "--drop",
            ModelFlag::Prior => "--prior",
            ModelFlag::HistoryS => "--history-s",
            ModelFlag::TurnChannel => "--turn-channel",
            ModelFlag::Map => "--map",
            ModelFlag::Position => "--position",
            ModelFlag::Feedback => "--feedback",
            ModelFlag::ZeroClassifier => "--zero-classifier",
            ModelFlag::Upsampling => "--upsampling",
            ModelFlag::OffsetHead => "--offset-head",
            ModelFlag::View => "--view",
        }
    }

    /// Whether `a` and `b` agree on what this flag sets.
    fn agrees(self, a: &ModelConfig, b: &ModelConfig) -> bool {
        let history = |m: &ModelConfig| m.prior.as_ref().map(|p| p.history_s);
        let turn = |m: &ModelConfig| m.prior.as_ref().map(|p| p.turn_channel);
        match self {
            ModelFlag::Architecture => a.net.architecture == b.net.architecture,
            ModelFlag::GridSize => a.grid_size == b.grid_size,
            ModelFlag::Resolution => a.resolution == b.resolution,
            ModelFlag::TargetSigma => a.target_sigma == b.target_sigma,
            ModelFlag::Drop => a.channels == b.channels,
            ModelFlag::Prior => a.prior.is_some() == b.prior.is_some(),
            ModelFlag::HistoryS => history(a) == history(b),
            ModelFlag::TurnChannel => turn(a) == turn(b),
            ModelFlag::Map => a.map_kind() == b.map_kind(),
            ModelFlag::Position => a.decodes_mean() == b.decodes_mean(),
            ModelFlag::Feedback => a.feedback_kind() == b.feedback_kind(),
            ModelFlag::ZeroClassifier => a.net.zero_classifier == b.net.zero_classifier,
            ModelFlag::Upsampling => a.net.upsampling == b.net.upsampling,
            ModelFlag::OffsetHead => a.net.has_offset_head() == b.net.has_offset_head(),
            ModelFlag::View => a.view_kind() == b.view_kind(),
        }
    }
}

/// The model a fine-tune of the checkpoint in `init` trains, and that checkpoint's loss.
/// Fine-tuning keeps the checkpoint's network, grids, prior, map and feedback: `asked` is the
/// model the flags describe, and every flag in `given` (the ones the user set) must agree
/// with the checkpoint, or the run would silently train another network than the one asked
/// for. `prior_gain`, which leaves the weights' shapes alone, replaces the checkpoint's.
pub fn fine_tune_model(
    init: &Path,
    asked: &ModelConfig,
    given: &[ModelFlag],
    prior_gain: Option<f64>,
) -> anyhow::Result<(ModelConfig, Loss)> {
    let cfg =
        checkpoint::load_config(init).with_context(|| format!("--init {}: reading its config.json", init.display()))?;
    // Its own loss (runs from before the knob: MSE on plain labels), so fine-tuning does not
    // rescale what the network regresses onto.
    let loss = cfg.loss.unwrap_or(Loss::default_for(cfg.model.map_kind()));
    let mut model = cfg.model;
    for f in given {
        anyhow::ensure!(
            f.agrees(asked, &model),
            "{} differs from the --init checkpoint {}: fine-tuning keeps its network, grids, prior, map and \
             feedback (leave {} out, or train from scratch without --init)",
            f.flag(),
            init.display(),
            f.flag()
        );
    }
    if let Some(gain) = prior_gain {
        let prior = model.prior.as_mut().with_context(|| {
            format!("--prior-gain: the --init checkpoint {} has no prior to weight", init.display())
        })?;
        prior.residual_gain = gain;
    }
    Ok((model, loss))
}

/// Makes `out` ready for a new run: a folder already holding a run is refused unless `force`,
/// which deletes it (nothing is deleted before the refusal).
pub fn start_fresh(out: &Path, force: bool) -> anyhow::Result<()> {
    let held: Vec<PathBuf> =
        [checkpoint::last(out), checkpoint::best(out)].into_iter().filter(|p| p.exists()).collect();
    if !held.is_empty() && !force {
        anyhow::bail!(
            "{} already holds a training run ({}): --resume continues it, --force deletes it and starts over",
            out.display(),
            held.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
        );
    }
    for dir in held {
        std::fs::remove_dir_all(&dir).with_context(|| format!("--force: deleting {}", dir.display()))?;
    }
    Ok(())
}

/// Which windows of a dataset train, which episodes validate, and which are held out for the
/// test, as one run's [`DataRecord`] selects them.
#[derive(Clone, Debug, PartialEq)]
pub struct Split {
    /// Training windows (runs passing the training filter, after the held-out rule and the
    /// training share).
    pub train: Vec<Episode>,
    /// The validation fold's scored episodes.
    pub validation: Vec<Episode>,
    /// The test fold's scored episodes.
    pub test: Vec<Episode>,
}

/// The split `rec` selects on `scenes`: folds are assigned over the scored episodes
/// (`rec.filter`, as `infer eval` does), validation and test are those folds' episodes, and
/// training windows come from runs passing `rec.train_filter`, minus everything the split kind
/// holds out: under a trajectory split every window of a vehicle that has an episode in the
/// validation or test fold, under a sequence split every window of every vehicle of a sequence
/// that has one (its short runs and the runs the scoring filter drops included, so a held-out
/// sequence's streets and traffic never train).
pub fn split(scenes: &[Scene], rec: &DataRecord) -> anyhow::Result<Split> {
    let visible = GridSpec::PAPER;
    let episodes = select_episodes(scenes, &rec.filter, &visible);
    let folds = assign_folds(&episodes, rec.folds, rec.split, rec.fold_seed)?;
    let in_fold = |fold: Option<usize>| -> Vec<Episode> {
        episodes.iter().zip(&folds).filter(|(_, f)| Some(**f) == fold).map(|(e, _)| e.clone()).collect()
    };
    let (validation, test) = (in_fold(rec.val_fold), in_fold(rec.test_fold));
    let held = HeldOut::of(rec.split, validation.iter().chain(&test));
    let windows = match (rec.train_filter, rec.window_stride_s) {
        (None, None) => episodes.clone(),
        (filter, stride) => select_windows(scenes, &filter.unwrap_or(rec.filter), &visible, stride),
    };
    let windows: Vec<Episode> = windows.into_iter().filter(|e| !held.holds(e)).collect();
    // Subsets (--train-fraction) are of vehicles, so a vehicle's windows stay together.
    let mut seen = HashSet::new();
    let vehicles: Vec<(usize, AgentId)> =
        windows.iter().map(|e| (e.scene, e.voi)).filter(|v| seen.insert(*v)).collect();
    let kept: HashSet<_> = rec.training_subset(&vehicles).into_iter().collect();
    let train = windows.into_iter().filter(|e| kept.contains(&(e.scene, e.voi))).collect();
    Ok(Split { train, validation, test })
}

/// Training windows and validation episodes of `rec` ([`split`] without its test fold).
pub fn training_split(scenes: &[Scene], rec: &DataRecord) -> anyhow::Result<(Vec<Episode>, Vec<Episode>)> {
    let Split { train, validation, .. } = split(scenes, rec)?;
    Ok((train, validation))
}

/// What a split kind keeps away from training, given the held-out episodes: their vehicles
/// (trajectory split) or their whole sequences (sequence split).
enum HeldOut {
    Vehicles(HashSet<(String, AgentId)>),
    Sequences(HashSet<String>),
}

impl HeldOut {
    fn of<'a>(kind: SplitKind, held: impl Iterator<Item = &'a Episode>) -> Self {
        match kind {
            SplitKind::Trajectories => HeldOut::Vehicles(held.map(|e| (e.sequence.clone(), e.voi)).collect()),
            SplitKind::Sequences => HeldOut::Sequences(held.map(|e| e.sequence.clone()).collect()),
        }
    }

    fn holds(&self, e: &Episode) -> bool {
        match self {
            HeldOut::Vehicles(v) => v.contains(&(e.sequence.clone(), e.voi)),
            HeldOut::Sequences(s) => s.contains(&e.sequence),
        }
    }
}

/// One entry of `split.json`: a training window or a scored episode.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct SplitEntry {
    /// Its sequence (scene name).
    pub sequence: String,
    /// The vehicle's track id.
    pub vehicle: u32,
    /// First observed frame.
    pub first_frame: usize,
}

impl SplitEntry {
    fn of(e: &Episode) -> Self {
        Self { sequence: e.sequence.clone(), vehicle: e.voi.0, first_frame: e.first_frame }
    }
}

/// The training windows a mixed dataset contributed (before weighting).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MixedSplit {
    /// The folder, as the run's config records it.
    pub path: String,
    /// Its windows.
    pub train: Vec<SplitEntry>,
}

/// `split.json`: what a training run trained on, validated on and held out, window by window,
/// so a reader can check that no held-out sequence or vehicle trained without rerunning it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SplitRecord {
    /// `trajectories` or `sequences`.
    pub split: SplitKind,
    /// The dataset, as the run's config names it.
    pub dataset: String,
    /// Folds and the seed of their assignment.
    pub folds: usize,
    /// The fold assignment's seed.
    pub fold_seed: u64,
    /// The validation fold.
    pub validation_fold: Option<usize>,
    /// The held-out test fold.
    pub test_fold: Option<usize>,
    /// Every training window of the dataset (a window per entry: a vehicle may have several).
    pub train: Vec<SplitEntry>,
    /// Every validation episode.
    pub validation: Vec<SplitEntry>,
    /// Every test episode.
    pub test: Vec<SplitEntry>,
    /// Windows of the datasets mixed into training (never validated or scored).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub mixed: Vec<MixedSplit>,
}

/// The file name beside a run's checkpoints and in every committed model folder.
pub const SPLIT_FILE: &str = "split.json";

impl SplitRecord {
    /// The record of `split` made by `rec`; `mixed` are the mixed datasets' paths and windows.
    pub fn new(rec: &DataRecord, split: &Split, mixed: Vec<(String, &[Episode])>) -> Self {
        let entries = |es: &[Episode]| es.iter().map(SplitEntry::of).collect::<Vec<_>>();
        SplitRecord {
            split: rec.split,
            dataset: rec.dataset.clone(),
            folds: rec.folds,
            fold_seed: rec.fold_seed,
            validation_fold: rec.val_fold,
            test_fold: rec.test_fold,
            train: entries(&split.train),
            validation: entries(&split.validation),
            test: entries(&split.test),
            mixed: mixed.into_iter().map(|(path, w)| MixedSplit { path, train: entries(w) }).collect(),
        }
    }

    /// The training windows that break the split kind's rule: a window of a held-out sequence
    /// (sequence split) or of a held-out vehicle (trajectory split). Empty for a clean split.
    pub fn leaks(&self) -> Vec<&SplitEntry> {
        let held = self.validation.iter().chain(&self.test);
        let (sequences, vehicles): (HashSet<&str>, HashSet<(&str, u32)>) = match self.split {
            SplitKind::Sequences => (held.map(|e| e.sequence.as_str()).collect(), HashSet::new()),
            SplitKind::Trajectories => (HashSet::new(), held.map(|e| (e.sequence.as_str(), e.vehicle)).collect()),
        };
        self.train
            .iter()
            .filter(|e| sequences.contains(e.sequence.as_str()) || vehicles.contains(&(e.sequence.as_str(), e.vehicle)))
            .collect()
    }

    /// Writes `dir/split.json` (a temporary file renamed into place).
    pub fn write(&self, dir: &Path) -> anyhow::Result<PathBuf> {
        let path = dir.join(SPLIT_FILE);
        let tmp = dir.join(format!(".{SPLIT_FILE}.tmp"));
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        std::fs::write(&tmp, serde_json::to_string_pretty(self)? + "\n")
            .with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, &path).with_context(|| format!("writing {}", path.display()))?;
        Ok(path)
    }

    /// Reads `dir/split.json`.
    pub fn read(dir: &Path) -> anyhow::Result<Self> {
        let path = dir.join(SPLIT_FILE);
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{}: not a split record", path.display()))
    }
}

/// The [`SplitRecord`] of `split` (made by `rec`), with its mixed datasets loaded as
/// `(path, scenes)` (their windows selected as [`mix_training`] selects them, before weighting).
pub fn split_record(split: &Split, rec: &DataRecord, mixes: &[(String, &[Scene])]) -> SplitRecord {
    let filter = rec.train_filter.unwrap_or(rec.filter);
    let windows: Vec<(String, Vec<Episode>)> = mixes
        .iter()
        .map(|(path, mix)| (path.clone(), select_windows(mix, &filter, &GridSpec::PAPER, rec.window_stride_s)))
        .collect();
    SplitRecord::new(rec, split, windows.iter().map(|(p, w)| (p.clone(), w.as_slice())).collect())
}

/// Writes `split.json` into a model folder (and into each member of an ensemble) from its
/// config's data record: for checkpoints trained before runs wrote one. `scenes` are the
/// dataset it trained on, named `dataset` (checked against the record), and `mixes` each
/// mixed dataset the record lists, by path, with its name. Returns the files written.
pub fn write_model_split(
    dir: &Path,
    scenes: &[Scene],
    dataset: &str,
    mixes: &[(String, Vec<Scene>, String)],
) -> anyhow::Result<Vec<PathBuf>> {
    let members = if infer_model::ensemble::is_ensemble(dir) {
        infer_model::ensemble::load(dir).with_context(|| format!("reading the ensemble {}", dir.display()))?.1
    } else {
        vec![dir.to_path_buf()]
    };
    let mut written = Vec::new();
    let mut first = None;
    for m in &members {
        let cfg = checkpoint::load_config(m).with_context(|| format!("{}: reading its config.json", m.display()))?;
        let rec = cfg.data.with_context(|| format!("{}: its config records no data selection", m.display()))?;
        anyhow::ensure!(
            rec.dataset == dataset,
            "{} was trained on {}, but the data given is {dataset}",
            m.display(),
            rec.dataset
        );
        let mut named = Vec::new();
        for mix in &rec.mix {
            let (_, scenes, name) = mixes.iter().find(|(p, _, _)| *p == mix.path).with_context(|| {
                format!("{} mixed {} ({}) into training: load it too", m.display(), mix.path, mix.dataset)
            })?;
            anyhow::ensure!(
                *name == mix.dataset,
                "{}: it mixed in {} as {}, the folder now holds {name}",
                m.display(),
                mix.path,
                mix.dataset
            );
            named.push((mix.path.clone(), scenes.as_slice()));
        }
        let record = split_record(&split(scenes, &rec)?, &rec, &named);
        // The counts the run recorded (after weighting) must come out again, or these are not
        // the data it trained on.
        let uses = |n: usize, w: f64| n * w.floor() as usize + ((w - w.floor()) * n as f64).round() as usize;
        let counted = uses(record.train.len(), rec.weight)
            + rec.mix.iter().zip(&record.mixed).map(|(m, w)| uses(w.train.len(), m.weight)).sum::<usize>();
        anyhow::ensure!(
            rec.train_tracks == 0 || counted == rec.train_tracks,
            "{}: its config counts {} training windows, the split rebuilt from it {counted}: not the data it trained on",
            m.display(),
            rec.train_tracks,
        );
        written.push(record.write(m)?);
        first.get_or_insert(record);
    }
    if members.len() > 1 || members[0] != dir {
        written.push(first.expect("an ensemble has members").write(dir)?);
    }
    Ok(written)
}

/// A training set of several datasets: the primary's scenes first (its training windows and
/// validation episodes index them unchanged), then each mixed dataset's.
pub struct MixedTraining {
    /// Every scene, the primary's first.
    pub scenes: Vec<Scene>,
    /// The training windows after weighting, indexing `scenes`.
    pub train: Vec<Episode>,
    /// Windows contributed by the primary and by each mixed dataset, after weighting.
    pub contributed: Vec<usize>,
}

/// Mixes the primary dataset's training windows (from [`training_split`]) with every window of
/// each `mixes` dataset (runs passing `rec`'s training filter, stride as `rec`'s, no folds:
/// none of it validates or is scored), each set used its weight's times per epoch
/// ([`weighted`]; the primary's is `rec.weight`, each mix's its record's).
pub fn mix_training(
    primary: Vec<Scene>,
    train: Vec<Episode>,
    rec: &DataRecord,
    mixes: Vec<(Vec<Scene>, f64)>,
) -> anyhow::Result<MixedTraining> {
    let salt = |i: usize| rec.fold_seed ^ 0x6d69_785f_7765_6967 ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let train = weighted(train, rec.weight, salt(0))?;
    let mut contributed = vec![train.len()];
    let (mut scenes, mut all) = (primary, train);
    let filter = rec.train_filter.unwrap_or(rec.filter);
    for (i, (mix, weight)) in mixes.into_iter().enumerate() {
        let offset = scenes.len();
        let windows: Vec<Episode> = select_windows(&mix, &filter, &GridSpec::PAPER, rec.window_stride_s)
            .into_iter()
            .map(|e| Episode { scene: e.scene + offset, ..e })
            .collect();
        let windows = weighted(windows, weight, salt(i + 1))?;
        contributed.push(windows.len());
        all.extend(windows);
        scenes.extend(mix);
    }
    Ok(MixedTraining { scenes, train: all, contributed })
}

/// `windows` used `weight` times per epoch: each repeated for the whole part, plus a subset of
/// the fractional share drawn with `seed` (the same subset every epoch).
pub fn weighted(windows: Vec<Episode>, weight: f64, seed: u64) -> anyhow::Result<Vec<Episode>> {
    anyhow::ensure!(weight.is_finite() && weight > 0.0, "a dataset weight must be a positive number, not {weight}");
    let whole = weight.floor() as usize;
    let extra = ((weight - whole as f64) * windows.len() as f64).round() as usize;
    let mut out = Vec::with_capacity(windows.len() * whole + extra);
    for _ in 0..whole {
        out.extend(windows.iter().cloned());
    }
    if extra > 0 {
        use rand::SeedableRng;
        use rand::seq::SliceRandom;
        let mut order: Vec<usize> = (0..windows.len()).collect();
        order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
        let mut pick = order[..extra].to_vec();
        pick.sort_unstable();
        out.extend(pick.into_iter().map(|i| windows[i].clone()));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::convoy;
    use infer_model::InferNetConfig;

    fn record(window_stride_s: Option<f64>, train_fraction: f64) -> DataRecord {
        DataRecord {
            dataset: "t".into(),
            filter: EpisodeFilter::PAPER,
            folds: 5,
            val_fold: Some(1),
            test_fold: Some(0),
            split: SplitKind::Trajectories,
            fold_seed: 0,
            train_fraction,
            train_filter: window_stride_s.map(|_| EpisodeFilter::LOOSE),
            window_stride_s,
            train_tracks: 0,
            val_tracks: 0,
            weight: 1.0,
            mix: Vec::new(),
        }
    }

    #[test]
    fn no_training_window_belongs_to_a_validation_or_test_vehicle() {
        let scenes = vec![convoy("a", 10.0, 14.0, 10, 3.0)];
        let rec = record(Some(4.0), 1.0);
        let (train, val) = training_split(&scenes, &rec).unwrap();
        let episodes = select_episodes(&scenes, &rec.filter, &GridSpec::PAPER);
        let folds = assign_folds(&episodes, 5, SplitKind::Trajectories, 0).unwrap();
        let held: HashSet<AgentId> =
            episodes.iter().zip(&folds).filter(|(_, f)| **f <= 1).map(|(e, _)| e.voi).collect();
        assert_eq!(val.len(), folds.iter().filter(|f| **f == 1).count());
        assert!(!train.is_empty() && train.iter().all(|e| !held.contains(&e.voi)));
        let vehicles: HashSet<AgentId> = train.iter().map(|e| e.voi).collect();
        assert!(train.len() > vehicles.len(), "windows every 4 s give several per 14 s run");
        // A fraction keeps whole vehicles: every kept vehicle keeps all its windows.
        let (half, _) = training_split(&scenes, &record(Some(4.0), 0.5)).unwrap();
        let kept: HashSet<AgentId> = half.iter().map(|e| e.voi).collect();
        assert!(kept.len() < vehicles.len());
        assert_eq!(half.len(), train.iter().filter(|e| kept.contains(&e.voi)).count());
    }

    /// Six sequences, each of two cars seen for 10 s and one seen for 4 s only: the short runs
    /// are never scored (the paper filter wants 6 s) but train under the loose training filter.
    fn sequences_with_short_runs() -> Vec<Scene> {
        (0..6)
            .map(|i| {
                let mut s = convoy(&format!("seq{i}"), 10.0, 10.0, 3, 3.0);
                for f in s.frames.iter_mut().skip(40) {
                    f.agents.retain(|a| a.id != AgentId(3));
                }
                s
            })
            .collect()
    }

    #[test]
    fn a_sequence_split_holds_out_every_window_of_its_validation_and_test_sequences() {
        let scenes = sequences_with_short_runs();
        let rec = DataRecord { split: SplitKind::Sequences, ..record(Some(4.0), 1.0) };
        let s = split(&scenes, &rec).unwrap();
        let held: HashSet<&str> = s.validation.iter().chain(&s.test).map(|e| e.sequence.as_str()).collect();
        assert!(!held.is_empty() && !s.train.is_empty());
        let leaked: Vec<_> = s.train.iter().filter(|e| held.contains(e.sequence.as_str())).collect();
        assert!(leaked.is_empty(), "windows of held-out sequences train: {leaked:?}");
        // The short runs of the training sequences do train.
        assert!(s.train.iter().any(|e| e.voi == AgentId(3)));
        let record = SplitRecord::new(&rec, &s, vec![]);
        assert!(record.leaks().is_empty());
        // The record's own check sees a leak that is put back in.
        let mut bad = record.clone();
        bad.train.push(SplitEntry { sequence: held.iter().next().unwrap().to_string(), vehicle: 3, first_frame: 0 });
        assert_eq!(bad.leaks().len(), 1);
        // split.json round-trips.
        let dir = tempfile::tempdir().unwrap();
        record.write(dir.path()).unwrap();
        assert_eq!(SplitRecord::read(dir.path()).unwrap(), record);
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join(SPLIT_FILE)).unwrap()).unwrap();
        assert_eq!(json["split"], "sequences");
        assert!(json["train"][0]["sequence"].is_string() && json["train"][0]["vehicle"].is_number());
    }

    #[test]
    fn a_trajectory_split_holds_out_every_window_of_its_held_out_vehicles_only() {
        let scenes = sequences_with_short_runs();
        let rec = record(Some(4.0), 1.0);
        let s = split(&scenes, &rec).unwrap();
        let held: HashSet<(&str, AgentId)> =
            s.validation.iter().chain(&s.test).map(|e| (e.sequence.as_str(), e.voi)).collect();
        assert!(s.train.iter().all(|e| !held.contains(&(e.sequence.as_str(), e.voi))));
        // Other vehicles of a held-out vehicle's sequence still train (that is the split kind).
        let held_sequences: HashSet<&str> = held.iter().map(|h| h.0).collect();
        assert!(s.train.iter().any(|e| held_sequences.contains(e.sequence.as_str())));
        assert!(SplitRecord::new(&rec, &s, vec![]).leaks().is_empty());
    }

    #[test]
    fn a_mix_appends_every_window_of_its_datasets_by_weight_after_the_primary_scenes() {
        let primary = vec![convoy("a", 10.0, 14.0, 10, 3.0)];
        let rec = record(Some(4.0), 1.0);
        let (train, val) = training_split(&primary, &rec).unwrap();
        let synth = vec![convoy("s1", 10.0, 14.0, 4, 3.0), convoy("s2", 10.0, 14.0, 4, 3.0)];
        let per_synth = select_windows(&synth, &EpisodeFilter::LOOSE, &GridSpec::PAPER, Some(4.0)).len();
        let m = mix_training(primary.clone(), train.clone(), &rec, vec![(synth.clone(), 0.5)]).unwrap();
        assert_eq!(m.scenes.len(), 3);
        assert_eq!(m.contributed, [train.len(), (per_synth as f64 * 0.5).round() as usize]);
        assert_eq!(&m.train[..train.len()], &train[..], "the primary's windows come first, unchanged");
        assert!(m.train[train.len()..].iter().all(|e| e.scene >= 1), "mixed windows index the mixed scenes");
        assert!(val.iter().all(|e| e.scene == 0), "validation stays on the primary");
        // Weight 2 uses every window twice; the same seed draws the same half.
        let twice = mix_training(primary.clone(), train.clone(), &rec, vec![(synth.clone(), 2.0)]).unwrap();
        assert_eq!(twice.contributed[1], 2 * per_synth);
        let again = mix_training(primary, train, &rec, vec![(synth, 0.5)]).unwrap();
        assert_eq!(again.train, m.train);
        assert!(weighted(vec![], 0.0, 0).unwrap_err().to_string().contains("positive number"));
    }

    #[test]
    fn a_fine_tune_refuses_flags_that_disagree_with_its_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let model = ModelConfig::new(InferNetConfig::new(infer_model::Architecture::InferSkip))
            .with_grid_size(16)
            .with_resolution(4.0)
            .with_prior(Some(infer_model::PriorConfig::new()))
            .with_map(Some(MapKind::Logits));
        let model = ModelConfig { net: model.net.clone().with_in_channels(model.input_channels()), ..model };
        let cfg = infer_model::TrainingConfig::new(model.clone()).with_loss(Some(Loss::SoftmaxCe));
        // Only its config.json is read.
        let init = checkpoint::best(dir.path());
        std::fs::create_dir_all(&init).unwrap();
        std::fs::write(init.join("config.json"), serde_json::to_string(&cfg).unwrap()).unwrap();
        let (same, loss) = fine_tune_model(&init, &model, &[ModelFlag::GridSize, ModelFlag::Map], None).unwrap();
        assert_eq!((same, loss), (model.clone(), Loss::SoftmaxCe));
        let other = model.clone().with_grid_size(32);
        let e = fine_tune_model(&init, &other, &[ModelFlag::GridSize], None).unwrap_err().to_string();
        assert!(e.contains("--grid-size differs from the --init checkpoint"), "{e}");
        // A flag not given does not count: the checkpoint's value is kept.
        assert_eq!(fine_tune_model(&init, &other, &[], None).unwrap().0.grid_size, 16);
        let (fused, _) = fine_tune_model(&init, &model, &[], Some(2.0)).unwrap();
        assert_eq!(fused.prior.unwrap().residual_gain, 2.0);
    }

    #[test]
    fn a_folder_holding_a_run_is_refused_and_force_clears_it() {
        let dir = tempfile::tempdir().unwrap();
        start_fresh(dir.path(), false).unwrap();
        std::fs::create_dir_all(checkpoint::last(dir.path())).unwrap();
        let e = start_fresh(dir.path(), false).unwrap_err().to_string();
        assert!(e.contains("already holds a training run") && e.contains("--force"), "{e}");
        assert!(checkpoint::last(dir.path()).exists(), "refused: nothing deleted");
        start_fresh(dir.path(), true).unwrap();
        assert!(!checkpoint::last(dir.path()).exists());
    }

    #[test]
    fn the_default_recipe_is_the_best_networks() {
        let d = Recipe::MeanPosition.defaults();
        assert!(d.mean_position && d.prior && d.prior_gain == 0.0 && d.upsampling == Upsampling::NearestConv);
        assert_eq!((d.grid_size, d.resolution, d.target_sigma), (128, 1.0, 1.0), "1 m cells, the same 128 m view");
        let fast = Recipe::MeanPosition64.defaults();
        assert_eq!(
            RecipeDefaults {
                grid_size: 128,
                resolution: 1.0,
                target_sigma: 1.0,
                epochs: 2,
                seeds: 7,
                mirror_average: true,
                blend: Some(crate::evaluation::Baseline::Cv),
                ..fast
            },
            d
        );
        assert_eq!((fast.seeds, Recipe::PaperNetwork.defaults().seeds), (1, 1), "one network unless asked");
        assert_eq!(Recipe::PaperNetwork.defaults().grid_size, 64);
        assert_eq!(
            (d.warmup_steps, Recipe::PaperNetwork.defaults().warmup_steps),
            (0, 15),
            "every observed step trains"
        );
        let m = ModelConfig::new(InferNetConfig::new(infer_model::Architecture::InferSkip))
            .with_map(Some(MapKind::Logits))
            .with_soft_argmax(Some(true));
        assert_eq!(loss_for(&m, None, 0.1, None).unwrap(), Loss::SoftArgmax { ce_weight: 0.1 });
        assert!(loss_for(&m, Some(2.0), 0.1, None).is_err(), "a label scale is for MSE");
        let p = ModelConfig::new(InferNetConfig::new(infer_model::Architecture::InferSkip))
            .with_grid_size(64)
            .with_map(Some(MapKind::Likelihood));
        assert_eq!(loss_for(&p, None, 0.1, None).unwrap(), Loss::Mse { label_scale: 4096.0 });
    }
}
