//! `infer train`: the paper's procedure.
//!
//! * Ground-truth preconditioning: the observed 2 s always feed the ground-truth target.
//! * Curriculum: for the first `curriculum_epochs` every step is one-step prediction from
//!   ground-truth inputs; afterwards, from the first future step on, the network's previous
//!   output, min-max normalised (and detached: no gradient through the feedback), replaces
//!   the target channel, with vehicles frozen and static layers as the protocol allows.
//!   Optionally (`rollout_ramp_epochs`) the rollout is phased in step by step at random
//!   (scheduled sampling) instead of all at once.
//! * Truncated backpropagation through time every `tbptt` steps; loss = MSE to the label map
//!   plus `safety_weight` x mean(|prediction| on obstacle cells); Adam; global gradient-norm
//!   clipping as PyTorch's `clip_grad_norm_`.
//! * Batches of several tracks step together; tracks that have ended are masked out of the
//!   loss. Batch 1 is the paper's setting.
//!
//! Every random choice (shuffles, augmentation) is drawn from `seed`, the epoch and the batch
//! index, so a run resumed from a checkpoint continues exactly as an uninterrupted one.

use std::path::Path;
use std::time::Instant;

use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::optim::{AdamConfig, GradientsAccumulator, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use infer_eval::{DataDescription, Episode, EpisodeFilter, Query, SplitKind, SuiteConfig, evaluate};
use infer_sim::{Pose2, Scene};

use crate::checkpoint::{self, EpochRecord, Progress};
pub use crate::config::{AugmentConfig, DataRecord, Loss, MixRecord, TrainingConfig};
use crate::config::{Feedback, MapKind};
use crate::data::{EpisodeInputs, EpisodeTargets, InputBuilder};
use crate::error::{ModelError, Result};
use crate::inference::{Decoding, InferPredictor, min_max, peak_feedback};
use crate::network::{InferNet, NetState};
use crate::prior::{self, Anchors};

/// Burn's Adam epsilon, which runs saved before [`TrainingConfig::adam_epsilon`] used.
const BURN_ADAM_EPSILON: f64 = 1e-5;

fn adam(config: &TrainingConfig) -> ModuleOptimizer {
    AdamConfig::new().with_epsilon(config.adam_epsilon.unwrap_or(BURN_ADAM_EPSILON) as f32).init()
}

/// What the trainer reports while it runs.
#[derive(Clone, Debug)]
pub enum Event {
    /// A batch finished.
    Batch {
        /// Epoch.
        epoch: usize,
        /// Batch index in the epoch.
        batch: usize,
        /// Batches per epoch.
        batches: usize,
        /// Mean loss of the batch.
        loss: f64,
        /// Frame-samples per second over the batch.
        frames_per_s: f64,
    },
    /// An epoch finished (with its validation ADE).
    Epoch(EpochRecord),
    /// A checkpoint was written.
    Saved(std::path::PathBuf),
}

/// Scenes and the episodes to train and validate on.
pub struct TrainingData<'a> {
    /// The scenes episodes refer to.
    pub scenes: &'a [Scene],
    /// Training episodes.
    pub train: Vec<Episode>,
    /// Validation episodes (may be empty).
    pub val: Vec<Episode>,
}

/// Collects the squared gradient norm of every parameter.
struct GradNorm<'a> {
    grads: &'a GradientsParams,
    total: f64,
    ids: Vec<(ParamId, usize)>,
}

impl ModuleVisitor for GradNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            let s: f32 = g.clone().powf_scalar(2.0).sum().into_scalar();
            self.total += s as f64;
            self.ids.push((param.id, D));
        }
    }
}

/// Scales every gradient by `factor`.
struct Scale<'a> {
    grads: &'a mut GradientsParams,
    factor: f32,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register::<D>(param.id, g * self.factor);
        }
    }
}

/// Clips the global norm of all gradients to `max`, as `torch.nn.utils.clip_grad_norm_`;
/// returns the norm before clipping.
pub(crate) fn clip_global_norm(net: &InferNet, grads: &mut GradientsParams, max: f64) -> f64 {
    let mut v = GradNorm { grads, total: 0.0, ids: Vec::new() };
    net.visit(&mut v);
    let norm = v.total.sqrt();
    if norm > max {
        net.visit(&mut Scale { grads, factor: (max / (norm + 1e-6)) as f32 });
    }
    norm
}

/// Probability that a future step of `epoch` feeds back the network's own output: 0 during the
/// curriculum, then `(k + 1) / (ramp + 1)` in the `k`-th rollout epoch, capped at 1.
fn feedback_probability(epoch: usize, curriculum: usize, ramp: usize) -> f64 {
    match epoch.checked_sub(curriculum) {
        None => 0.0,
        Some(k) => ((k + 1) as f64 / (ramp + 1) as f64).min(1.0),
    }
}

/// The batch's maps side by side: each track's `pick`, or `len` zeros for a track that has
/// none at this step (it has ended; the loss mask leaves it out).
fn stacked<'a>(tracks: &'a [Track], len: usize, pick: impl Fn(&'a Track) -> Option<&'a Vec<f32>>) -> Vec<f32> {
    let mut v = Vec::with_capacity(tracks.len() * len);
    for t in tracks {
        match pick(t) {
            Some(m) => v.extend_from_slice(m),
            None => v.resize(v.len() + len, 0.0),
        }
    }
    v
}

/// The mean of each normalised label (`[batch, n * n]`, rows summing to 1 or all zero) in the
/// coordinates of [`prior::cell_centres`]: the truth the soft-argmax is trained towards (the label's
/// centre, up to its truncation at the grid's edge).
fn label_means(labels: &[f32], n: usize, resolution: f64) -> Vec<f32> {
    labels
        .chunks(n * n)
        .flat_map(|row| {
            let (mut u, mut v) = (0.0f64, 0.0f64);
            for (i, p) in row.iter().enumerate() {
                u += *p as f64 * ((i % n) as f64 + 0.5);
                v += *p as f64 * ((i / n) as f64 + 0.5);
            }
            [(u * resolution) as f32, (v * resolution) as f32]
        })
        .collect()
}

/// One training track, ready to step through.
struct Track {
    inputs: EpisodeInputs,
    targets: EpisodeTargets,
    observed: usize,
    steps: usize,
}

/// One device's share of a batch and its replica of the network.
struct Shard<'a> {
    tracks: &'a [Track],
    device: Device,
    net: InferNet,
    state: NetState,
    prev: Option<Tensor<4>>,
    /// The offset head's positions of the previous step (`[batch, 2]`, corner metres).
    prev_positions: Option<Tensor<2>>,
    /// The summed loss of the current TBPTT window.
    window: Option<Tensor<1>>,
    centres: Option<Tensor<2>>,
}

/// A `[batch, channels, n, n]` tensor of `values` on `device`.
fn grid_tensor(values: Vec<f32>, channels: usize, batch: usize, n: usize, device: &Device) -> Tensor<4> {
    Tensor::from_data(TensorData::new(values, [batch, channels, n, n]), device)
}

/// The trainer: network, optimiser and progress on an autodiff device.
pub struct Trainer {
    /// The configuration.
    pub config: TrainingConfig,
    /// The network being trained.
    pub net: InferNet,
    optim: ModuleOptimizer,
    /// Where training stands.
    pub progress: Progress,
    device: Device,
    /// Further devices a batch is split over ([`Trainer::with_replicas`]).
    replicas: Vec<Device>,
    builder: InputBuilder,
}

impl Trainer {
    /// A fresh run (weights from `config.seed`, or from the checkpoint `init` for fine-tuning).
    pub fn new(config: TrainingConfig, init: Option<&Path>, device: &Device) -> Result<Self> {
        config.model.validate().map_err(ModelError::Request)?;
        let loss = config.loss.unwrap_or(Loss::default_for(config.model.map_kind()));
        match (loss, config.model.map_kind()) {
            (Loss::Mse { .. }, MapKind::Likelihood) | (Loss::SoftmaxCe, MapKind::Logits) => {}
            (Loss::SoftArgmax { ce_weight }, MapKind::Logits) if config.model.decodes_mean() => {
                if !(ce_weight.is_finite() && ce_weight >= 0.0) {
                    return Err(ModelError::Request(format!("soft-argmax ce_weight {ce_weight} must be non-negative")));
                }
            }
            (Loss::SoftArgmax { .. }, _) => {
                return Err(ModelError::Request(
                    "the soft-argmax loss trains logits maps decoded by their mean (soft_argmax: true)".into(),
                ));
            }
            (loss, kind) => {
                let loss = serde_json::to_string(&loss).unwrap_or_default();
                let kind = match kind {
                    MapKind::Likelihood => "likelihood",
                    MapKind::Logits => "logits",
                };
                return Err(ModelError::Request(format!(
                    "loss {loss} does not train {kind} maps (likelihood maps take mse, logits softmax-ce)"
                )));
            }
        }
        // A NaN or negative rate trains to a NaN or exploding checkpoint that then fails to load:
        // refuse it here, where every path (CLI, sweep, benchmark, library) passes.
        for (name, v, zero_ok) in [
            ("learning_rate", config.learning_rate, false),
            ("grad_clip", config.grad_clip, false),
            ("safety_weight", config.safety_weight, true),
        ] {
            if !(v.is_finite() && (v > 0.0 || (zero_ok && v == 0.0))) {
                let want = if zero_ok { "finite and >= 0" } else { "finite and > 0" };
                return Err(ModelError::Request(format!("{name} {v} must be {want}")));
            }
        }
        if let Some(eps) = config.adam_epsilon.filter(|e| !(e.is_finite() && *e > 0.0)) {
            return Err(ModelError::Request(format!("adam_epsilon {eps} must be positive")));
        }
        for (name, v) in
            [("batch_size", config.batch_size), ("tbptt", config.tbptt), ("checkpoint_every", config.checkpoint_every)]
        {
            if v == 0 {
                return Err(ModelError::Request(format!("{name} must be at least 1")));
            }
        }
        let device = device.clone().autodiff();
        let mut net = match init {
            None => config.model.net.init(config.seed, &device),
            Some(dir) => {
                let (init_cfg, net) = checkpoint::load_net(dir, &device)?;
                // The log-prior's gain leaves the weights alone: a fine-tune may change it.
                let mut theirs = init_cfg.model.clone();
                if let (Some(t), Some(ours)) = (theirs.prior.as_mut(), config.model.prior.as_ref()) {
                    t.residual_gain = ours.residual_gain;
                }
                if theirs != config.model {
                    return Err(ModelError::Request(format!(
                        "{}: the checkpoint's network and grids differ from this run's: {}",
                        dir.display(),
                        json_differences(&theirs, &config.model).join(", ")
                    )));
                }
                net
            }
        };
        if config.freeze_encoder {
            net = net.with_frozen_encoder();
        }
        let builder = InputBuilder::for_model(&config.model);
        Ok(Self {
            optim: adam(&config),
            net,
            progress: Progress::default(),
            device,
            replicas: Vec::new(),
            builder,
            config,
        })
    }

    /// Continues the run saved in `dir` (its `last/` checkpoint).
    pub fn resume(dir: &Path, device: &Device) -> Result<Self> {
        let device = device.clone().autodiff();
        let (config, mut net) = checkpoint::load_net(dir, &device)?;
        if config.freeze_encoder {
            net = net.with_frozen_encoder();
        }
        let (optim, progress) = checkpoint::load_training_state(dir, adam(&config))?;
        let builder = InputBuilder::for_model(&config.model);
        Ok(Self { config, net, optim, progress, device, replicas: Vec::new(), builder })
    }

    fn rng(&self, epoch: usize, batch: usize, salt: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(
            self.config.seed
                ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ (batch as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
                ^ salt,
        )
    }

    /// The batches of `epoch`: indices into `train`, shuffled, one observed length a batch
    /// (see [`batches_by_length`]).
    fn batches(&self, epoch: usize, train: &[Episode]) -> Vec<Vec<usize>> {
        let mut order: Vec<usize> = (0..train.len()).collect();
        order.shuffle(&mut self.rng(epoch, usize::MAX, 1));
        batches_by_length(&order, |i| train[i].observed, self.config.batch_size.max(1))
    }

    fn prepare(&self, scene: &Scene, ep: &Episode, rng: &mut ChaCha8Rng) -> Track {
        let a = &self.config.augment;
        let mut scene = if a.mirror > 0.0 && rng.random::<f64>() < a.mirror { scene.mirrored() } else { scene.clone() };
        if a.rotation_deg > 0.0 || a.shift_m > 0.0 {
            let u = |rng: &mut ChaCha8Rng, r: f64| if r > 0.0 { rng.random_range(-r..=r) } else { 0.0 };
            let off = Pose2::new(u(rng, a.shift_m), u(rng, a.shift_m), u(rng, a.rotation_deg).to_radians());
            scene = scene.with_ego_offset(&off, "view-jitter");
        }
        let q = Query::new(&scene, ep, self.config.protocol);
        let mut inputs = self.builder.inputs(&q);
        if a.channel_dropout > 0.0 {
            let cells = self.builder.cells();
            let context = self.builder.channels.len() - 1;
            for c in 0..context {
                if rng.random::<f64>() < a.channel_dropout {
                    // Context channel c sits at index c + 1 of observed inputs and c of future ones.
                    for x in &mut inputs.observed {
                        x[(c + 1) * cells..(c + 2) * cells].fill(0.0);
                    }
                    for x in &mut inputs.future_context {
                        x[c * cells..(c + 1) * cells].fill(0.0);
                    }
                }
            }
        }
        let targets =
            EpisodeTargets::build(&scene, ep, self.config.protocol, &self.builder.rasterizer, self.builder.view);
        Track { steps: targets.labels.len(), observed: ep.observed, inputs, targets }
    }

    /// Splits each batch over this trainer's device and `others` (data parallelism): each
    /// step every device runs its replica of the network on its share of the batch, the
    /// gradients are moved to this trainer's device and summed there (burn's
    /// `GradientsParams::to_device` and `GradientsAccumulator`), the optimiser steps once, and the
    /// updated weights are forked to every device again. The loss is the same mean over all live
    /// frame-samples as on one device, so the run equals a single-device one with the same
    /// batch up to float rounding. A device may appear more than once (replicas share it).
    pub fn with_replicas(mut self, others: Vec<Device>) -> Self {
        self.replicas = others.into_iter().map(|d| d.autodiff()).collect();
        self
    }

    /// How many devices a batch is split over.
    pub fn parallelism(&self) -> usize {
        1 + self.replicas.len()
    }

    /// Trains on one batch of tracks, each future step feeding back the previous output with
    /// probability `feedback` (the ground truth otherwise); returns (mean loss, frame-samples).
    fn train_batch(&mut self, tracks: &[Track], feedback: f64, rng: &mut ChaCha8Rng) -> (f64, usize) {
        let n = self.config.model.grid_size;
        let resolution = self.config.model.resolution;
        let cells = n * n;
        let channels = self.config.model.input_channels();
        let loss_kind = self.config.loss.unwrap_or(Loss::default_for(self.config.model.map_kind()));
        let decoding = Decoding::for_model(&self.config.model);
        let steps = tracks.iter().map(|t| t.steps).max().unwrap_or(0);
        let observed = tracks[0].observed;
        // Never past the last observed step: the first future prediction always trains.
        let warmup = self.config.warmup_steps.unwrap_or(0).min(observed.saturating_sub(1));
        // One share of the batch per device (contiguous, sizes differing by at most one).
        let devices: Vec<Device> = std::iter::once(self.device.clone()).chain(self.replicas.iter().cloned()).collect();
        let parts = devices.len().min(tracks.len()).max(1);
        let mut shards: Vec<Shard> = (0..parts)
            .map(|k| {
                let (lo, hi) = (k * tracks.len() / parts, (k + 1) * tracks.len() / parts);
                let device = devices[k].clone();
                // The trainer's own network on the first device; forked replicas elsewhere.
                let net = if k == 0 { self.net.clone() } else { self.net.clone().fork(&device) };
                let state = net.zero_state(hi - lo, n, n, &device);
                // The cell centres the soft-argmax averages, once per batch rather than per step.
                let centres = matches!(loss_kind, Loss::SoftArgmax { .. }).then(|| {
                    Tensor::<2>::from_data(TensorData::new(prior::cell_centres(n, resolution), [n * n, 2]), &device)
                });
                Shard {
                    tracks: &tracks[lo..hi],
                    device,
                    net,
                    state,
                    prev: None,
                    prev_positions: None,
                    window: None,
                    centres,
                }
            })
            .collect();
        let mut window_frames = 0usize;
        let (mut total, mut frames, mut updates) = (0.0, 0usize, 0usize);
        for s in 0..steps {
            // Draw every future step (even at 0 or 1) so the stream does not depend on
            // `feedback`; one draw for the whole batch, whatever the devices.
            let fed_back = s >= observed && rng.random::<f64>() < feedback;
            let mut live_all = 0usize;
            for shard in &mut shards {
                let (tracks, device, b) = (shard.tracks, &shard.device, shard.tracks.len());
                let tensor = |values: Vec<f32>, channels: usize| grid_tensor(values, channels, b, n, device);
                let alive: Vec<f32> = tracks.iter().map(|t| if s < t.steps { 1.0 } else { 0.0 }).collect();
                let live = alive.iter().filter(|a| **a > 0.0).count();
                live_all += live;
                let x = if s < observed {
                    let mut v = Vec::with_capacity(b * channels * cells);
                    for t in tracks {
                        v.extend_from_slice(&t.inputs.observed[s]);
                    }
                    tensor(v, channels)
                } else {
                    let k = s - observed; // index into future inputs
                    let ctx = stacked(tracks, (channels - 1) * cells, |t| t.inputs.future_context.get(k));
                    let target = match (&shard.prev, &shard.prev_positions) {
                        (Some(_), Some(positions))
                            if fed_back && self.config.model.feedback_kind() == Feedback::Peak =>
                        {
                            let positions = positions.clone().into_data().try_to_vec::<f32>().expect("f32 positions");
                            tensor(prior::gaussians_at(&self.builder.rasterizer, &positions), 1)
                        }
                        (Some(prev), _) if fed_back => {
                            let prev = prev.clone().detach();
                            match self.config.model.feedback_kind() {
                                Feedback::MinMax => min_max(prev),
                                Feedback::Peak => {
                                    let values = prev.into_data().try_to_vec::<f32>().expect("network outputs are f32");
                                    let maps: Vec<Vec<f32>> = values.chunks(cells).map(<[f32]>::to_vec).collect();
                                    let rasterizer = &self.builder.rasterizer;
                                    tensor(peak_feedback(&self.config.model, &decoding, rasterizer, &maps), 1)
                                }
                            }
                        }
                        _ => tensor(stacked(tracks, cells, |t| t.targets.future_targets.get(k)), 1),
                    };
                    Tensor::cat(vec![target, tensor(ctx, channels - 1)], 1)
                };
                let residual = (!tracks[0].inputs.residual.is_empty())
                    .then(|| tensor(stacked(tracks, cells, |t| t.inputs.residual.get(s)), 1));
                let anchors = match (&shard.centres, self.config.model.net.has_offset_head()) {
                    (Some(centres), true) => {
                        let rows: Vec<[f32; prior::ANCHOR_LEN]> =
                            tracks.iter().map(|t| t.inputs.anchors.get(s).copied().unwrap_or(Anchors::EMPTY)).collect();
                        Some(Anchors::new(&rows, centres.clone(), self.config.model.channels.len()))
                    }
                    _ => None,
                };
                let (out, position, next) = prior::forward(&shard.net, x, residual, anchors.as_ref(), &shard.state);
                shard.state = next;
                if s < warmup {
                    // Warm-up: the state sees the frame, no loss and no graph kept.
                    shard.state = shard.state.detached();
                    shard.prev = Some(out.detach());
                    shard.prev_positions = position.map(Tensor::detach);
                    continue;
                }
                // Labels and obstacle masks have one entry per step each.
                let label = stacked(tracks, cells, |t| t.targets.labels.get(s));
                let obst = stacked(tracks, cells, |t| t.targets.obstacles.get(s));
                let mask = Tensor::<1>::from_data(TensorData::new(alive, [b]), device);
                let obst = tensor(obst, 1).reshape([b, cells]);
                let (err, safety) = match loss_kind {
                    Loss::Mse { label_scale } => {
                        let label = tensor(label, 1) * label_scale;
                        let err = (out.clone() - label).powf_scalar(2.0).reshape([b, cells]).mean_dim(1).reshape([b]);
                        (err, (out.clone().abs().reshape([b, cells]) * obst).mean_dim(1).reshape([b]))
                    }
                    Loss::SoftmaxCe | Loss::SoftArgmax { .. } => {
                        // Label as a distribution; a track that has ended has an all-zero label
                        // and so a zero loss (it is masked out as well).
                        let mut p = label;
                        for row in p.chunks_mut(cells) {
                            let sum: f32 = row.iter().sum();
                            if sum > 0.0 {
                                row.iter_mut().for_each(|v| *v /= sum);
                            }
                        }
                        // sum p log p, constant in the weights: reported loss is the KL divergence.
                        let entropy: Vec<f32> = p
                            .chunks(cells)
                            .map(|row| row.iter().filter(|v| **v > 0.0).map(|v| v * v.ln()).sum::<f32>())
                            .collect();
                        let truth =
                            matches!(loss_kind, Loss::SoftArgmax { .. }).then(|| label_means(&p, n, resolution));
                        let p = Tensor::<2>::from_data(TensorData::new(p, [b, cells]), device);
                        let log_q = burn::tensor::activation::log_softmax(out.clone().reshape([b, cells]), 1);
                        let neg_entropy = Tensor::<1>::from_data(TensorData::new(entropy, [b]), device);
                        let kl = neg_entropy - (p * log_q.clone()).sum_dim(1).reshape([b]);
                        let q = log_q.exp();
                        // Safety: the predicted probability mass on obstacle cells.
                        let safety = (q.clone() * obst).sum_dim(1).reshape([b]);
                        let err = match (loss_kind, truth) {
                            (Loss::SoftArgmax { ce_weight }, Some(truth)) => {
                                let truth = Tensor::<2>::from_data(TensorData::new(truth, [b, 2]), device);
                                let centres = shard.centres.clone().expect("built for the soft-argmax loss");
                                let mean = q.matmul(centres);
                                // sqrt(|d|^2 + eps): the distance, with a finite gradient at zero.
                                let dist = ((mean - truth).powf_scalar(2.0).sum_dim(1) + 1e-6).sqrt().reshape([b]);
                                match &position {
                                    // The head's distance to the true position (on the grid or
                                    // off it), beside the map's, which keeps the map a heatmap;
                                    // only on the predicted steps (the last observed one is the
                                    // first), as the observed ones are one frame ahead, where
                                    // constant velocity is all but exact and nothing is scored.
                                    Some(position) if s + 1 >= observed => {
                                        let exact: Vec<f32> = tracks
                                            .iter()
                                            .flat_map(|t| t.targets.positions.get(s).copied().unwrap_or([0.0; 2]))
                                            .collect();
                                        let exact = Tensor::<2>::from_data(TensorData::new(exact, [b, 2]), device);
                                        let head = ((position.clone() - exact).powf_scalar(2.0).sum_dim(1) + 1e-6)
                                            .sqrt()
                                            .reshape([b]);
                                        head + dist + kl * ce_weight
                                    }
                                    _ => dist + kl * ce_weight,
                                }
                            }
                            _ => kl,
                        };
                        (err, safety)
                    }
                };
                let per_sample = (err + safety * self.config.safety_weight) * mask;
                let step_loss = per_sample.sum();
                shard.window = Some(match shard.window.take() {
                    Some(w) => w + step_loss,
                    None => step_loss,
                });
                shard.prev = Some(out);
                shard.prev_positions = position;
            }
            if s < warmup {
                continue;
            }
            window_frames += live_all;
            frames += live_all;
            if (s + 1) % self.config.tbptt == 0 || s + 1 == steps {
                // The mean over every device's live frame-samples of the window: each device's
                // sum over the same denominator, so the summed gradients are the batch's.
                let mut value = 0.0f64;
                let mut summed = GradientsAccumulator::<InferNet>::new();
                let mut only = None;
                for (k, shard) in shards.iter_mut().enumerate() {
                    let loss = shard.window.take().expect("set above") / window_frames.max(1) as f64;
                    value += loss.clone().into_scalar::<f32>() as f64;
                    let g = GradientsParams::from_grads(loss.backward(), &shard.net);
                    match (k, parts) {
                        (_, 1) => only = Some(g),
                        (0, _) => summed.accumulate(&self.net, g),
                        _ => summed.accumulate(&self.net, g.to_device(&self.device, &self.net)),
                    }
                }
                let mut grads = only.unwrap_or_else(|| summed.grads());
                total += value;
                updates += 1;
                clip_global_norm(&self.net, &mut grads, self.config.grad_clip);
                self.net = self.optim.step(self.config.learning_rate, self.net.clone(), grads);
                for (k, shard) in shards.iter_mut().enumerate() {
                    shard.net = if k == 0 { self.net.clone() } else { self.net.clone().fork(&shard.device) };
                    shard.state = shard.state.detached();
                    shard.prev = shard.prev.take().map(|p| p.detach());
                    shard.prev_positions = shard.prev_positions.take().map(Tensor::detach);
                }
                window_frames = 0;
            }
        }
        (total / updates.max(1) as f64, frames)
    }

    /// Validation ADE (top-1, metres, per horizon) of the current network on `episodes`.
    pub fn validate(&self, scenes: &[Scene], episodes: &[Episode]) -> Result<Vec<f64>> {
        if episodes.is_empty() {
            return Ok(Vec::new());
        }
        Ok(self.validation_report(scenes, episodes)?.horizons.iter().map(|h| h.ade.mean).collect())
    }

    /// The suite's report of the current network on the validation `episodes` (top-1, no
    /// bootstrap), described with the filter the run selects its scored tracks by.
    pub fn validation_report(&self, scenes: &[Scene], episodes: &[Episode]) -> Result<infer_eval::AdeReport> {
        let net = self.net.valid();
        let predictor = InferPredictor::new(
            net,
            self.config.model.clone(),
            Decoding { rollouts: 1, ..Decoding::for_model(&self.config.model) },
            self.device.clone().inner(),
        );
        let mut cfg = SuiteConfig::new(self.config.protocol);
        cfg.k = 1;
        cfg.bootstrap = 0;
        let data = DataDescription {
            dataset: "validation".into(),
            // The filter the validation episodes were selected with (runs without a data
            // record: the loosest, which scores every horizon a track reaches).
            filter: self.config.data.as_ref().map_or(EpisodeFilter::LOOSE, |d| d.filter),
            split: SplitKind::Trajectories,
            folds: 1,
            fold_seed: 0,
        };
        let folds = vec![0; episodes.len()];
        Ok(evaluate(&predictor, scenes, episodes, &folds, &data, &cfg, &|| {})?)
    }

    /// Runs (or continues) training, writing `out/last` and `out/best`.
    pub fn run(&mut self, data: &TrainingData, out: &Path, on_event: &mut dyn FnMut(Event)) -> Result<Progress> {
        if data.train.is_empty() {
            return Err(ModelError::Request("no training tracks".into()));
        }
        while self.progress.epoch < self.config.epochs {
            let epoch = self.progress.epoch;
            let started = Instant::now();
            let epoch_batches = self.batches(epoch, &data.train);
            let batches = epoch_batches.len();
            let feedback = feedback_probability(
                epoch,
                self.config.curriculum_epochs,
                self.config.rollout_ramp_epochs.unwrap_or(0),
            );
            for (batch, members) in epoch_batches.iter().enumerate().skip(self.progress.batch) {
                let t0 = Instant::now();
                let mut rng = self.rng(epoch, batch, 2);
                let tracks: Vec<Track> = members
                    .iter()
                    .map(|&i| self.prepare(&data.scenes[data.train[i].scene], &data.train[i], &mut rng))
                    .collect();
                let (loss, frames) = self.train_batch(&tracks, feedback, &mut self.rng(epoch, batch, 3));
                if !loss.is_finite() {
                    // Stop before a checkpoint holds the diverged weights: `last/` keeps the
                    // latest finite state, which a lower learning rate can fine-tune from.
                    return Err(ModelError::Diverged { epoch, batch, step: self.progress.steps + 1, loss });
                }
                self.progress.epoch_loss_sum += loss;
                self.progress.epoch_loss_batches += 1;
                self.progress.batch = batch + 1;
                self.progress.steps += 1;
                on_event(Event::Batch {
                    epoch,
                    batch,
                    batches,
                    loss,
                    frames_per_s: frames as f64 / t0.elapsed().as_secs_f64(),
                });
                if self.progress.steps.is_multiple_of(self.config.checkpoint_every.max(1)) {
                    self.save_last(out, on_event)?;
                }
            }
            let val_ade = self.validate(data.scenes, &data.val)?;
            let record = EpochRecord {
                epoch,
                train_loss: self.progress.epoch_loss_sum / self.progress.epoch_loss_batches.max(1) as f64,
                val_ade: val_ade.clone(),
                seconds: started.elapsed().as_secs_f64(),
            };
            self.progress.history.push(record.clone());
            self.progress.epoch += 1;
            self.progress.batch = 0;
            (self.progress.epoch_loss_sum, self.progress.epoch_loss_batches) = (0.0, 0);
            on_event(Event::Epoch(record));
            let score = val_ade.last().copied();
            let improved = match (score, self.progress.best_val_ade) {
                (Some(s), Some(b)) => s < b,
                _ => true, // the first epoch, or no validation data: the latest model is the best we know
            };
            if improved {
                self.progress.best_epoch = Some(epoch);
                self.progress.best_val_ade = score;
                let best = checkpoint::best(out);
                checkpoint::save(&best, &self.config, &self.net.valid(), None, Some(&self.progress))?;
                on_event(Event::Saved(best));
            }
            self.save_last(out, on_event)?;
        }
        Ok(self.progress.clone())
    }

    fn save_last(&self, out: &Path, on_event: &mut dyn FnMut(Event)) -> Result<()> {
        let last = checkpoint::last(out);
        checkpoint::save(&last, &self.config, &self.net, Some(&self.optim), Some(&self.progress))?;
        on_event(Event::Saved(last));
        Ok(())
    }
}

/// `key: a -> b` for every leaf where the JSON of `a` and `b` differ (dotted keys), for
/// messages a person can read.
fn json_differences<T: serde::Serialize>(a: &T, b: &T) -> Vec<String> {
    fn walk(path: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<String>) {
        match (a, b) {
            (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
                let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
                for k in keys {
                    let null = serde_json::Value::Null;
                    let p = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
                    walk(&p, x.get(k).unwrap_or(&null), y.get(k).unwrap_or(&null), out);
                }
            }
            _ if a != b => out.push(format!("{path}: {a} -> {b}")),
            _ => {}
        }
    }
    let (a, b) = (serde_json::to_value(a), serde_json::to_value(b));
    let mut out = Vec::new();
    if let (Ok(a), Ok(b)) = (a, b) {
        walk("", &a, &b, &mut out);
    }
    out
}

/// Batches of `bs` from `order`, each of one observed length. Tracks of one batch step
/// together, so data mixed from several frame rates is bucketed: walking the order, each window
/// joins the open batch of its length, which is emitted when full; the partial ones close the
/// epoch. With one length these are the consecutive chunks of `order`.
fn batches_by_length(order: &[usize], observed: impl Fn(usize) -> usize, bs: usize) -> Vec<Vec<usize>> {
    let mut open: Vec<Vec<usize>> = Vec::new();
    let mut batches = Vec::with_capacity(order.len().div_ceil(bs));
    for &i in order {
        let k = match open.iter().position(|b| observed(b[0]) == observed(i)) {
            Some(k) => k,
            None => {
                open.push(Vec::with_capacity(bs));
                open.len() - 1
            }
        };
        open[k].push(i);
        if open[k].len() == bs {
            batches.push(open.remove(k));
        }
    }
    batches.extend(open);
    batches
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_hold_one_frame_rate_and_one_rate_keeps_the_plain_chunks() {
        let order = [4, 0, 3, 1, 2, 6, 5];
        assert_eq!(batches_by_length(&order, |_| 20, 3), vec![vec![4, 0, 3], vec![1, 2, 6], vec![5]]);
        // Even windows observed at 10 Hz (20 frames), odd ones at 5 Hz (10 frames).
        let rate = |i: usize| if i.is_multiple_of(2) { 20 } else { 10 };
        let b = batches_by_length(&order, rate, 2);
        assert_eq!(b, vec![vec![4, 0], vec![3, 1], vec![2, 6], vec![5]]);
        let mut every: Vec<usize> = b.concat();
        every.sort();
        assert_eq!(every, (0..7).collect::<Vec<_>>(), "every window once");
    }

    fn record(fraction: f64) -> DataRecord {
        DataRecord {
            dataset: "kitti".into(),
            filter: EpisodeFilter::PAPER,
            folds: 5,
            val_fold: Some(1),
            test_fold: Some(0),
            split: SplitKind::Trajectories,
            fold_seed: 7,
            train_fraction: fraction,
            train_filter: None,
            window_stride_s: None,
            train_tracks: 0,
            val_tracks: 0,
            weight: 1.0,
            mix: Vec::new(),
        }
    }

    #[test]
    fn the_soft_argmax_truth_is_the_label_centre() {
        use nalgebra::Point2;
        // A label Gaussian drawn by the rasteriser at a point between cell centres.
        let spec = infer_sim::GridSpec::square(16, 2.0);
        let mut r = infer_sim::Rasterizer::new(spec);
        r.params.target_sigma = 2.0;
        let mut label = vec![0.0f32; spec.cells()];
        let at = Point2::new(13.3, 2.9); // local (forward, left): column 6.65, row 6.55
        r.draw_gaussian(&mut label, at, &Pose2::new(0.0, 0.0, 0.0));
        let sum: f32 = label.iter().sum();
        label.iter_mut().for_each(|v| *v /= sum);
        let mean = label_means(&label, 16, 2.0);
        let (col, row) = spec.local_to_cell_coords(at);
        assert!((mean[0] as f64 - col * 2.0).abs() < 0.02 && (mean[1] as f64 - row * 2.0).abs() < 0.02, "{mean:?}");
        assert_eq!(label_means(&vec![0.0; 2 * 256], 16, 2.0), vec![0.0; 4], "ended tracks: zero");
        assert_eq!(&prior::cell_centres(16, 2.0)[..4], &[1.0, 1.0, 3.0, 1.0], "(col, row) of cells 0 and 1");
    }

    #[test]
    fn training_subsets_are_seeded_sized_and_nested() {
        let tracks: Vec<u32> = (0..40).collect();
        assert_eq!(record(1.0).training_subset(&tracks), tracks);
        let quarter = record(0.25).training_subset(&tracks);
        let half = record(0.5).training_subset(&tracks);
        assert_eq!((quarter.len(), half.len()), (10, 20));
        assert!(quarter.iter().all(|t| half.contains(t)), "smaller shares are subsets of larger ones");
        assert_eq!(quarter, record(0.25).training_subset(&tracks), "same seed, same subset");
        assert_ne!(quarter, (0..10).collect::<Vec<_>>(), "a shuffled subset, not the first tracks");
        assert_eq!(record(0.01).training_subset(&tracks).len(), 1, "never empty");
    }

    #[test]
    fn the_rollout_is_phased_in_after_the_curriculum() {
        let p = |epoch, ramp| feedback_probability(epoch, 3, ramp);
        assert_eq!([p(0, 0), p(2, 0), p(3, 0), p(9, 0)], [0.0, 0.0, 1.0, 1.0], "the paper: all at once");
        assert_eq!([p(2, 3), p(3, 3), p(4, 3), p(5, 3), p(6, 3), p(7, 3)], [0.0, 0.25, 0.5, 0.75, 1.0, 1.0]);
    }

    #[test]
    fn records_without_a_share_read_as_the_full_set() {
        let mut json = serde_json::to_value(record(0.5)).unwrap();
        json.as_object_mut().unwrap().remove("train_fraction");
        let back: DataRecord = serde_json::from_value(json).unwrap();
        assert_eq!(back.train_fraction, 1.0);
    }
}
