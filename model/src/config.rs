//! Configurations saved beside every checkpoint (`config.json`): what network, on which
//! grids ([`ModelConfig`]), and how it was trained ([`TrainingConfig`]). They live apart from
//! the trainer and the checkpoint code, which both read them.

use burn::config::Config;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use infer_eval::{EpisodeFilter, Protocol, SplitKind};
use infer_sim::{Channel, GridSpec};

use crate::network::InferNetConfig;
use crate::prior::PriorConfig;

/// What the network's output map is, which decides how it is trained and decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MapKind {
    /// The paper: a likelihood map regressed onto the label Gaussian (MSE), decoded by the
    /// argmax of its bilinear upsampling to 0.25 m (the ADE suite does this under `paper`).
    Likelihood,
    /// Logits of a spatial softmax, trained by cross-entropy against the normalised label
    /// Gaussian (no empty-map optimum), decoded at the argmax refined below the cell size by a
    /// parabola through its neighbours (exact for a Gaussian, whose log is a parabola).
    Logits,
}

/// What the network's own previous output becomes when it is fed back as the next step's
/// target channel during the autoregressive rollout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Feedback {
    /// The paper: the raw map, min-max normalised to [0, 1] (a haze unlike the observed
    /// target channel whenever the map's background is uneven).
    MinMax,
    /// A clean target Gaussian at the map's decoded position: exactly what the observed
    /// frames' target channel looks like.
    Peak,
}

/// Where the network's grids are centred (every input, label and output of a track in it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum View {
    /// The paper: each frame in its ego's view under `paper` (the last observed ego's under
    /// `strict`), ego at the middle of the left edge facing +column.
    #[default]
    Ego,
    /// Beyond the paper: one view for the whole track, at the target's last observed position
    /// and heading, set back by a quarter of the grid so that three quarters lie ahead of it
    /// (as MultiPath and Trajectron++ rasterise): a fast target stays on the grid, and what the
    /// network sees does not depend on where the ego is or goes.
    Target,
}

impl infer_sim::Named for View {
    const ALL: &'static [Self] = &[View::Ego, View::Target];

    fn name(self) -> &'static str {
        match self {
            View::Ego => "ego",
            View::Target => "target",
        }
    }

    fn about(self) -> &'static str {
        match self {
            View::Ego => "each frame in its ego's view (the paper)",
            View::Target => "one view at the target's last observed pose, three quarters of the grid ahead of it",
        }
    }
}

impl infer_sim::Named for MapKind {
    const ALL: &'static [Self] = &[MapKind::Likelihood, MapKind::Logits];

    fn name(self) -> &'static str {
        match self {
            MapKind::Likelihood => "likelihood",
            MapKind::Logits => "logits",
        }
    }

    fn about(self) -> &'static str {
        match self {
            MapKind::Likelihood => {
                "a likelihood map regressed with MSE, decoded by the argmax of its 0.25 m upsampling (the paper)"
            }
            MapKind::Logits => "spatial-softmax logits trained by cross-entropy, decoded at the refined argmax",
        }
    }
}

impl infer_sim::Named for Feedback {
    const ALL: &'static [Self] = &[Feedback::MinMax, Feedback::Peak];

    fn name(self) -> &'static str {
        match self {
            Feedback::MinMax => "min-max",
            Feedback::Peak => "peak",
        }
    }

    fn about(self) -> &'static str {
        match self {
            Feedback::MinMax => "the raw output, min-max normalised (the paper)",
            Feedback::Peak => "a clean target Gaussian at the output's decoded position",
        }
    }
}

/// A network together with the grids it reads: enough to rebuild a predictor from a checkpoint.
#[derive(Config, Debug, PartialEq)]
pub struct ModelConfig {
    /// The network.
    pub net: InferNetConfig,
    /// Cells per side of the input grid (divisible by 8; 256 in the paper, 128 for CPU runs).
    #[config(default = 128)]
    pub grid_size: usize,
    /// Metres per cell (0.5 in the paper at 256; 1.0 at 128 covers the same 128 m x 128 m).
    #[config(default = 1.0)]
    pub resolution: f64,
    /// Channels read, target first.
    #[config(default = "ChannelSet::all()")]
    pub channels: ChannelSet,
    /// Standard deviation of the target / label Gaussian, metres (the rasteriser's default is
    /// 1 m; coarse grids want about one cell so the blob is more than a single pixel).
    #[config(default = 1.0)]
    pub target_sigma: f64,
    /// Extra input channels beyond the paper: the constant-velocity prior and the observed
    /// track (None: the paper's network).
    pub prior: Option<PriorConfig>,
    /// What the output map is (None: [`MapKind::Likelihood`], the paper).
    pub map: Option<MapKind>,
    /// What the rollout feeds back (None: [`Feedback::MinMax`], the paper).
    pub feedback: Option<Feedback>,
    /// Logits maps: the predicted position is the spatial softmax's expected position (the
    /// soft-argmax, trained by its distance to the truth: [`Loss::SoftArgmax`])
    /// instead of the refined peak (None: the peak).
    pub soft_argmax: Option<bool>,
    /// Where the grids are centred (None: [`View::Ego`], the paper).
    pub view: Option<View>,
}

impl ModelConfig {
    /// The input grid.
    pub fn grid(&self) -> GridSpec {
        GridSpec::square(self.grid_size, self.resolution)
    }

    /// The rasteriser of this model's inputs and labels.
    pub fn rasterizer(&self) -> infer_sim::Rasterizer {
        let mut r = infer_sim::Rasterizer::new(self.grid());
        r.params.target_sigma = self.target_sigma;
        r
    }

    /// The output map's kind.
    pub fn map_kind(&self) -> MapKind {
        self.map.unwrap_or(MapKind::Likelihood)
    }

    /// Whether positions are the softmax's expected position (logits maps only).
    pub fn decodes_mean(&self) -> bool {
        self.map_kind() == MapKind::Logits && self.soft_argmax == Some(true)
    }

    /// Where the grids are centred.
    pub fn view_kind(&self) -> View {
        self.view.unwrap_or_default()
    }

    /// What the rollout feeds back.
    pub fn feedback_kind(&self) -> Feedback {
        self.feedback.unwrap_or(Feedback::MinMax)
    }

    /// Channels the network reads: the grid channels, then the prior's.
    pub fn input_channels(&self) -> usize {
        self.channels.len() + self.prior.as_ref().map_or(0, PriorConfig::extra_channels)
    }

    /// Checks what `init` cannot: grid divisible by 8, channel count matching the network.
    pub fn validate(&self) -> Result<(), String> {
        if self.grid_size == 0 || !self.grid_size.is_multiple_of(8) {
            return Err(format!("grid_size {} must be a positive multiple of 8 (three 2x2 poolings)", self.grid_size));
        }
        if self.resolution.is_nan() || self.resolution <= 0.0 {
            return Err(format!("resolution {} must be positive", self.resolution));
        }
        if self.target_sigma.is_nan() || self.target_sigma <= 0.0 {
            return Err(format!("target_sigma {} must be positive", self.target_sigma));
        }
        if self.input_channels() != self.net.in_channels {
            return Err(format!(
                "{} channels listed ({} grid, {} prior) but the network reads {}",
                self.input_channels(),
                self.channels.len(),
                self.input_channels() - self.channels.len(),
                self.net.in_channels
            ));
        }
        if let Some(p) = &self.prior {
            p.validate()?;
        }
        if self.soft_argmax == Some(true) && self.map_kind() != MapKind::Logits {
            return Err("soft_argmax decodes logits maps only (map: logits)".into());
        }
        if self.view_kind() == View::Target && self.map_kind() != MapKind::Logits {
            // The suite decodes likelihood maps itself, in the scoring frames.
            return Err("view target needs a logits map (map: logits), decoded by the network".into());
        }
        if self.net.has_offset_head() && !(self.prior.is_some() && self.decodes_mean()) {
            return Err("the offset head needs the prior channels (its anchor is their constant-velocity position) \
                        and a soft-argmax map (map: logits, soft_argmax: true)"
                .into());
        }
        if self.channels.0.first() != Some(&infer_sim::Channel::Target) {
            return Err("the channel list must start with the target".into());
        }
        Ok(())
    }
}

/// Data augmentation, each switchable.
#[derive(Config, Debug, PartialEq)]
pub struct AugmentConfig {
    /// Probability of mirroring a track's scene (right-hand traffic becomes left-hand).
    #[config(default = 0.0)]
    pub mirror: f64,
    /// Largest random rotation of the view, degrees (uniform in ±).
    #[config(default = 0.0)]
    pub rotation_deg: f64,
    /// Largest random shift of the view along each axis, metres (uniform in ±).
    #[config(default = 0.0)]
    pub shift_m: f64,
    /// Probability of blanking each context channel (vehicles, road, lane, obstacles) of a track.
    #[config(default = 0.0)]
    pub channel_dropout: f64,
}

/// What the run was trained on (recorded for reproducibility; chosen by the caller).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DataRecord {
    /// Dataset label (`kitti`, a shard folder).
    pub dataset: String,
    /// Episode filter.
    pub filter: EpisodeFilter,
    /// Number of folds.
    pub folds: usize,
    /// The fold used for validation and best-model selection, if any.
    pub val_fold: Option<usize>,
    /// The fold held out of training and validation (the test fold), if any.
    pub test_fold: Option<usize>,
    /// Fold split.
    pub split: SplitKind,
    /// Seed of the fold assignment.
    pub fold_seed: u64,
    /// Share of the training folds' tracks used (a seeded subset for learning curves: the
    /// tracks are shuffled with `fold_seed` and a prefix kept, so smaller shares are subsets of
    /// larger ones).
    #[serde(default = "full_share")]
    pub train_fraction: f64,
    /// Where training windows come from: runs passing this filter (None: the scored episodes
    /// of the training folds, one per run). Runs of a vehicle that has an episode in the
    /// validation or test fold never train, whatever the filter.
    #[serde(default)]
    pub train_filter: Option<EpisodeFilter>,
    /// A further training window every this many seconds along each run (None: one per run).
    #[serde(default)]
    pub window_stride_s: Option<f64>,
    /// Training tracks (windows).
    pub train_tracks: usize,
    /// Validation tracks.
    pub val_tracks: usize,
    /// How many times per epoch each of this dataset's training windows is used beside the
    /// mix (see [`MixRecord::weight`]).
    #[serde(default = "full_share")]
    pub weight: f64,
    /// Further datasets whose windows train beside this one's: never validated or scored, and
    /// not split into folds (every run of their vehicles passing `train_filter` trains).
    #[serde(default)]
    pub mix: Vec<MixRecord>,
}

/// A dataset mixed into the training windows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MixRecord {
    /// Its folder (a dataset made by `infer generate` or `infer data import`).
    pub path: String,
    /// Its one-line name, as reports give it (checked again on resume).
    pub dataset: String,
    /// How many times per epoch each of its windows is used: whole parts repeat every window,
    /// a fraction adds a seeded subset of them (the same subset every epoch), so `0.5` trains
    /// on half its windows and `2` on each twice.
    pub weight: f64,
    /// Training windows it contributes after weighting.
    pub train_tracks: usize,
}

fn full_share() -> f64 {
    1.0
}

impl DataRecord {
    /// The training subset of `train` this record selects (all of it at `train_fraction` 1).
    pub fn training_subset<T: Clone>(&self, train: &[T]) -> Vec<T> {
        if self.train_fraction >= 1.0 {
            return train.to_vec();
        }
        let mut order: Vec<usize> = (0..train.len()).collect();
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(self.fold_seed ^ 0x7472_6169_6e5f_7375));
        let keep = ((self.train_fraction * train.len() as f64).ceil() as usize).clamp(1, train.len().max(1));
        let mut kept: Vec<usize> = order.into_iter().take(keep).collect();
        kept.sort_unstable();
        kept.into_iter().map(|i| train[i].clone()).collect()
    }
}

/// Every knob of a training run; saved as `config.json` in each checkpoint.
#[derive(Config, Debug)]
pub struct TrainingConfig {
    /// The network and its grids.
    pub model: ModelConfig,
    /// Future-information protocol used to build inputs (and to validate).
    #[config(default = "Protocol::Paper")]
    pub protocol: Protocol,
    /// Epochs.
    #[config(default = 60)]
    pub epochs: usize,
    /// Epochs of one-step prediction from ground truth before autoregressive rollout.
    #[config(default = 10)]
    pub curriculum_epochs: usize,
    /// Epochs over which the rollout phase is phased in after the curriculum (scheduled
    /// sampling): in the `k`-th rollout epoch each future step feeds back the network's output
    /// with probability `(k + 1) / (rollout_ramp_epochs + 1)`, the ground truth otherwise.
    /// None or 0 is the paper: full rollout from the first epoch after the curriculum (an
    /// `Option` so that checkpoints from before this knob still load).
    pub rollout_ramp_epochs: Option<usize>,
    /// Tracks per batch.
    #[config(default = 1)]
    pub batch_size: usize,
    /// Steps between truncated-BPTT updates.
    #[config(default = 5)]
    pub tbptt: usize,
    /// Adam learning rate.
    #[config(default = 1e-4)]
    pub learning_rate: f64,
    /// Global gradient-norm clip.
    #[config(default = 10.0)]
    pub grad_clip: f64,
    /// Weight of the safety loss (predicted mass on obstacle cells). The official runs left it
    /// out of the loss (commented out in `train.py`).
    #[config(default = 0.0)]
    pub safety_weight: f64,
    /// The first this many steps of each track only warm the recurrent state up: no loss, no
    /// backpropagation (about a third of the cost of a trained step). Capped at the observed
    /// frames but one. None or 0: the paper, every step trains.
    pub warmup_steps: Option<usize>,
    /// Adam's epsilon. None: burn's default 1e-5 (what runs before this knob used); PyTorch's,
    /// and the official code's, is 1e-8. With a mean-over-cells MSE of order 1e-4 the
    /// gradients' second moments are tiny and 1e-5 damps every step.
    pub adam_epsilon: Option<f64>,
    /// The training loss (None: MSE with labels scaled by 1, what runs before this knob used).
    pub loss: Option<Loss>,
    /// Seed of the initial weights, shuffles and augmentation.
    #[config(default = 0)]
    pub seed: u64,
    /// Augmentation.
    #[config(default = "AugmentConfig::new()")]
    pub augment: AugmentConfig,
    /// Save `last/` every this many optimiser steps (and at every epoch end).
    #[config(default = 200)]
    pub checkpoint_every: usize,
    /// Freeze the encoder (fine-tuning).
    #[config(default = false)]
    pub freeze_encoder: bool,
    /// The data it was trained on.
    pub data: Option<DataRecord>,
    /// Written by [`checkpoint::save`]: SHA-256 of `model.bpk` and of this file's `model`
    /// section together, so [`checkpoint::load_net`] refuses weights from another checkpoint or
    /// a network or grid edited after training (None: written before the seal existed).
    pub checkpoint_seal: Option<String>,
}

/// The loss between an output map and its label.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Loss {
    /// Mean over cells of the squared error to the label Gaussian times `label_scale` (the
    /// official code: `nn.MSELoss` with labels most likely multiplied by H x W, see the
    /// protocol notes). An all-zero map is a strong local optimum when the scale is small.
    Mse {
        /// Factor on the label (1: the plain Gaussian of peak 1).
        label_scale: f64,
    },
    /// Cross-entropy of the map's spatial softmax against the label Gaussian normalised to
    /// sum 1, reported as the KL divergence (0 for a perfect map). For
    /// [`MapKind::Logits`] networks.
    SoftmaxCe,
    /// The distance (metres) from the spatial softmax's expected position to the label's
    /// centre, plus `ce_weight` times [`Loss::SoftmaxCe`] to keep the map a distribution shaped
    /// like the label (DSNT, Nibali et al. 2018). Cross-entropy alone rewards a map that hedges
    /// over where constant velocity errs, which moves its peak on the tracks it got right; this
    /// loss is the ADE itself. For logits networks decoding their mean
    /// ([`ModelConfig::soft_argmax`](crate::ModelConfig::soft_argmax)).
    SoftArgmax {
        /// Weight of the cross-entropy term.
        ce_weight: f64,
    },
}

impl Loss {
    /// The loss of a model whose maps are `kind`.
    pub fn default_for(kind: MapKind) -> Self {
        match kind {
            MapKind::Likelihood => Loss::Mse { label_scale: 1.0 },
            MapKind::Logits => Loss::SoftmaxCe,
        }
    }
}

/// The grid channels a network reads, always starting with the target; a subset of the five
/// for channel ablations.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChannelSet(pub Vec<Channel>);

impl ChannelSet {
    /// All five channels in grid order.
    pub fn all() -> Self {
        Self(Channel::ALL.to_vec())
    }

    /// All channels but `removed` (the target cannot be removed).
    pub fn without(removed: &[Channel]) -> Self {
        Self(Channel::ALL.iter().copied().filter(|c| *c == Channel::Target || !removed.contains(c)).collect())
    }

    /// Number of channels.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Whether no channel is listed (a valid set always holds the target).
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The context channels (all but the target), in order.
    pub fn context(&self) -> impl Iterator<Item = Channel> + '_ {
        self.0.iter().copied().filter(|c| *c != Channel::Target)
    }
}
