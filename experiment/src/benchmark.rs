//! `infer benchmark`: a training recipe evaluated the way a paper would, by nested
//! cross-validation.
//!
//! For each split kind and each outer test fold `k`, the networks train on the other folds
//! with fold `k + 1 (mod F)` taken from among them for validation: every choice (the best
//! epoch, the ridge baseline's strength, the blend's weights, the Kalman filter's noise) is
//! made on the training and validation folds, and the test fold is scored once. Every track of
//! the dataset is then a test track of exactly one fold, so the pooled table covers all of
//! them, and its intervals resample sequences (the tracks of one drive share its roads,
//! traffic and ego, so they are not independent draws).

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use anyhow::Context;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use infer_eval::baselines::{KalmanFilter, RidgeTrack};
use infer_eval::metrics::{Estimate, TrackErrors, bootstrap_clustered_mean, seed_interval, track_horizon};
use infer_eval::{
    Episode, EpisodeFilter, ObservedMotion, Predictor, Protocol, SplitKind, SuiteConfig, TrackKey, track_errors,
};
use infer_model::checkpoint;
use infer_model::training::DataRecord;
use infer_sim::{Named, Scene};

use crate::evaluation::{Baseline, ModelSpec, NetworkOptions};
use crate::training::split;

/// What the benchmark evaluates and how.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BenchmarkConfig {
    /// Outer folds (each one test fold once).
    pub folds: usize,
    /// Seed of the fold assignment.
    pub fold_seed: u64,
    /// The scored tracks (and what folds are assigned over).
    pub filter: EpisodeFilter,
    /// Which runs give training windows (the recipe's), `None`: the scored tracks.
    pub train_filter: Option<EpisodeFilter>,
    /// Seconds between training windows along a run (the recipe's).
    pub window_stride_s: Option<f64>,
    /// Split kinds, each a benchmark of its own.
    pub splits: Vec<SplitKind>,
    /// Protocols every model is scored under.
    pub protocols: Vec<Protocol>,
    /// Training seeds per fold (`first_seed` onwards).
    pub seeds: usize,
    /// The first training seed.
    pub first_seed: u64,
    /// Also score the seeds' ensemble (each with its mirror image when the recipe says so)
    /// and its blend with constant velocity fitted on the validation fold.
    pub ensemble: bool,
    /// The ensemble averages each network with its prediction on the mirrored scene.
    pub mirror_average: bool,
    /// Horizons, seconds.
    pub horizons_s: Vec<f64>,
    /// Bootstrap resamples of every interval.
    pub bootstrap: usize,
    /// Seed of the bootstrap.
    pub bootstrap_seed: u64,
    /// Share (0-1] of each fold's training vehicles the networks and the fitted baselines
    /// train on (`infer train --train-fraction`: nested subsets seeded by the fold seed).
    #[serde(default = "one")]
    pub train_fraction: f64,
    /// The checkpoint every network is fine-tuned from, `{seed}` standing for its training
    /// seed (`None`: trained from scratch).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init: Option<String>,
    /// Epochs of every network where not the recipe's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub epochs: Option<usize>,
}

fn one() -> f64 {
    1.0
}

/// One network the benchmark trains: a split kind, an outer fold and a seed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FoldRun {
    /// Split kind.
    pub split: SplitKind,
    /// The outer test fold (never read while training).
    pub test_fold: usize,
    /// The validation fold (one of the training folds).
    pub val_fold: usize,
    /// Training seed.
    pub seed: u64,
    /// Its run folder (`last/`, `best/`, `split.json`).
    pub dir: PathBuf,
}

impl FoldRun {
    /// Whether its training has finished (its last checkpoint has all its epochs).
    pub fn finished(&self) -> bool {
        let Ok(cfg) = checkpoint::load_config(&checkpoint::last(&self.dir)) else { return false };
        let Ok(p) = checkpoint::load_progress(&checkpoint::last(&self.dir)) else { return false };
        p.epoch >= cfg.epochs && checkpoint::best(&self.dir).join("config.json").exists()
    }
}

/// The name of a split kind in folder names and tables.
pub fn split_name(s: SplitKind) -> &'static str {
    match s {
        SplitKind::Trajectories => "trajectories",
        SplitKind::Sequences => "sequences",
    }
}

impl BenchmarkConfig {
    /// The validation fold of outer fold `test_fold`: the next one round.
    pub fn val_fold(&self, test_fold: usize) -> usize {
        (test_fold + 1) % self.folds
    }

    /// The checkpoint the network of `seed` is fine-tuned from, if any.
    pub fn init_of(&self, seed: u64) -> Option<PathBuf> {
        self.init.as_ref().map(|t| PathBuf::from(t.replace("{seed}", &seed.to_string())))
    }

    /// Every network to train, in `out/<split>/fold-<k>/seed-<s>`, fold by fold (so a partial
    /// run has whole folds first).
    pub fn runs(&self, out: &Path) -> Vec<FoldRun> {
        let mut runs = Vec::new();
        for &split in &self.splits {
            for test_fold in 0..self.folds {
                for i in 0..self.seeds as u64 {
                    let seed = self.first_seed + i;
                    runs.push(FoldRun {
                        split,
                        test_fold,
                        val_fold: self.val_fold(test_fold),
                        seed,
                        dir: out.join(split_name(split)).join(format!("fold-{test_fold}")).join(format!("seed-{seed}")),
                    });
                }
            }
        }
        runs
    }

    /// The data record a run of `split` and `test_fold` trains with on `dataset`: what the
    /// baselines that are fitted (Kalman, ridge) are fitted on too.
    pub fn record(&self, dataset: &str, split: SplitKind, test_fold: usize) -> DataRecord {
        DataRecord {
            dataset: dataset.to_string(),
            filter: self.filter,
            folds: self.folds,
            val_fold: Some(self.val_fold(test_fold)),
            test_fold: Some(test_fold),
            split,
            fold_seed: self.fold_seed,
            train_fraction: self.train_fraction,
            train_filter: self.train_filter,
            window_stride_s: self.window_stride_s,
            train_tracks: 0,
            val_tracks: 0,
            weight: 1.0,
            mix: Vec::new(),
        }
    }
}

/// What a model in the table is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// A fixed baseline.
    Baseline,
    /// A baseline fitted on the training folds (Kalman noise, the ridge regression).
    Fitted,
    /// One network per seed, per-track errors averaged over the seeds (what one trained
    /// network is expected to score).
    Network,
    /// The seeds' networks averaged into one predictor.
    Ensemble,
    /// The ensemble blended with constant velocity by weights fitted on validation.
    Blend,
}

/// One scored track of one model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackScore {
    /// Sequence (the bootstrap's cluster).
    pub sequence: String,
    /// Vehicle id.
    pub vehicle: u32,
    /// First observed frame.
    pub first_frame: usize,
    /// Its outer fold.
    pub fold: usize,
    /// Top-1 ADE at each horizon (`None` where the track is shorter).
    pub ade_m: Vec<Option<f64>>,
}

/// A model's pooled scores under one split kind and protocol.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelScores {
    /// Its name in the table.
    pub name: String,
    /// What it is.
    pub kind: ModelKind,
    /// Pooled top-1 ADE per horizon with its sequence-clustered interval.
    pub ade: Vec<Estimate>,
    /// Tracks per horizon.
    pub tracks: Vec<usize>,
    /// Mean ADE per fold and horizon (`None`: no track of that fold reaches it).
    pub per_fold: Vec<Vec<Option<f64>>>,
    /// For networks: each seed's pooled ADE per horizon.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub per_seed: Vec<Vec<f64>>,
    /// Every track.
    pub per_track: Vec<TrackScore>,
}

/// One horizon of a model against a reference on the same tracks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DifferenceRow {
    /// Horizon, seconds.
    pub horizon_s: f64,
    /// Tracks compared.
    pub tracks: usize,
    /// The sequences they come from (the bootstrap's draws: below [`FEW_SEQUENCES`] its
    /// interval is flagged as a rough guide).
    #[serde(default)]
    pub sequences: usize,
    /// Mean of the per-track `ADE(model) - ADE(reference)`, with the interval that resamples
    /// sequences.
    pub difference: Estimate,
    /// For networks: the same difference per seed, with the Student-t interval over seeds.
    pub over_seeds: Option<Estimate>,
    /// Tracks where the model is better, and where the reference is.
    pub wins: (usize, usize),
}

/// Below this many sequences a sequence-clustered interval is flagged in the tables: a
/// percentile bootstrap over so few draws covers less often than it says.
pub const FEW_SEQUENCES: usize = 10;

impl DifferenceRow {
    /// `{lead}seeds [-0.12, +0.05]`: the interval over training seeds, where there is one.
    fn seeds_text(&self, lead: &str) -> String {
        self.over_seeds.map_or(String::new(), |e| format!("{lead}seeds [{:+.2}, {:+.2}]", e.ci_low, e.ci_high))
    }

    /// `, N sequences only` where the interval rests on fewer than [`FEW_SEQUENCES`].
    fn few(&self) -> String {
        if self.sequences < FEW_SEQUENCES { format!(", {} sequences only", self.sequences) } else { String::new() }
    }

    /// "better" when every interval there is lies below zero, "worse" when above, otherwise
    /// "no difference shown".
    pub fn verdict(&self) -> &'static str {
        let all = std::iter::once(self.difference).chain(self.over_seeds);
        let below = all.clone().all(|e| e.ci_high < 0.0);
        let above = all.clone().all(|e| e.ci_low > 0.0);
        if below {
            "better"
        } else if above {
            "worse"
        } else {
            "no difference shown"
        }
    }
}

/// A learned model against one reference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Difference {
    /// The model.
    pub model: String,
    /// The reference.
    pub against: String,
    /// Per horizon.
    pub rows: Vec<DifferenceRow>,
}

/// The benchmark under one split kind and protocol.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Section {
    /// Split kind.
    pub split: SplitKind,
    /// Protocol.
    pub protocol: Protocol,
    /// The protocol's sentence.
    pub future_information: String,
    /// Scored tracks and the sequences they come from.
    pub tracks: usize,
    /// Distinct sequences (the bootstrap's clusters).
    pub sequences: usize,
    /// Outer folds whose networks were all trained and scored (the networks' rows pool only
    /// these; baselines pool every fold).
    pub network_folds: Vec<usize>,
    /// Every model.
    pub models: Vec<ModelScores>,
    /// Each learned model against each baseline (on the networks' folds).
    pub differences: Vec<Difference>,
}

/// What was fitted on each fold's training and validation data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FoldFit {
    /// Split kind.
    pub split: SplitKind,
    /// Outer fold.
    pub test_fold: usize,
    /// Training windows, validation and test tracks.
    pub windows: (usize, usize, usize),
    /// The Kalman filter's noise.
    pub kalman: KalmanFilter,
    /// The ridge baseline's strength and its validation errors at each strength tried.
    pub ridge_lambda: f64,
    /// Validation error of the ridge baseline at each strength.
    pub ridge_validation_m: Vec<f64>,
    /// The blend's weight of constant velocity per second, per protocol (when scored).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub blend_weights: Vec<(Protocol, Vec<f64>)>,
    /// Seconds of training of each network (its epochs' sum).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub training_s: Vec<f64>,
}

/// `experiments/results/benchmark.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BenchmarkResults {
    /// The dataset.
    pub dataset: String,
    /// The recipe the networks were trained with (its name).
    pub recipe: String,
    /// How it was run.
    pub config: BenchmarkConfig,
    /// One per split kind and protocol.
    pub sections: Vec<Section>,
    /// What each fold fitted.
    pub fits: Vec<FoldFit>,
    /// The same tables on the hard subsets ([`HardSubset`]), per split kind and protocol.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub subsets: Vec<SubsetSection>,
}

/// A subset of the scored tracks where constant velocity is expected to fail, chosen from what
/// is observed before the prediction ([`ObservedMotion`]), never from the outcome: selecting
/// the tracks where cv's *future* error is largest would favour any other predictor by
/// regression to the mean.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HardSubset {
    /// The quarter of the tracks whose course turns fastest over the observed 2 s.
    Turning,
    /// The quarter of the tracks that lose the most speed over the observed 2 s.
    Braking,
}

/// The subsets, named as the tables name them; `about` is how a subset's tracks are chosen.
impl Named for HardSubset {
    const ALL: &'static [Self] = &[HardSubset::Turning, HardSubset::Braking];

    fn name(self) -> &'static str {
        match self {
            HardSubset::Turning => "turning",
            HardSubset::Braking => "braking",
        }
    }

    fn about(self) -> &'static str {
        match self {
            HardSubset::Turning => {
                "the quarter of the tracks with the largest observed turn rate of the course (first against last 0.5 s of the 2 s observed, where the vehicle moves at 2 m/s or more)"
            }
            HardSubset::Braking => {
                "the quarter of the tracks with the largest observed deceleration (speed lost from the first to the last 0.5 s of the 2 s observed)"
            }
        }
    }
}

impl HardSubset {
    fn feature(self, m: &ObservedMotion) -> f64 {
        match self {
            HardSubset::Turning => m.yaw_rate,
            HardSubset::Braking => m.deceleration,
        }
    }

    /// The tracks of `motion` in the subset: the quarter (rounded up) with the largest
    /// feature, among those where it is above zero (a subset of straight tracks would not be
    /// hard); ties broken by the track, so the choice is the same on every run.
    pub fn choose(self, motion: &HashMap<TrackKey, ObservedMotion>) -> HashSet<TrackKey> {
        let mut ranked: Vec<(&TrackKey, f64)> =
            motion.iter().map(|(k, m)| (k, self.feature(m))).filter(|(_, v)| *v > 0.0).collect();
        ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then_with(|| a.0.cmp(b.0)));
        ranked.into_iter().take(motion.len().div_ceil(4)).map(|(k, _)| k.clone()).collect()
    }
}

/// What the hard subsets are, above their tables.
const SUBSETS_INTRO: &str = "The same models on the tracks where constant velocity is expected to fail, chosen from the observed 2 s only (never from the outcome, which would favour any other predictor by regression to the mean); intervals resample the subset's sequences.";

/// The baselines the learned models are set against on the hard subsets: the one that fails
/// there by construction and the two that drop its assumption.
const SUBSET_REFERENCES: &[&str] = &["cv", "ctrv", "kalman"];

/// The benchmark's tables on one hard subset of one split kind and protocol.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SubsetSection {
    /// Which subset.
    pub subset: HardSubset,
    /// How it was chosen.
    pub rule: String,
    /// The tables on its tracks only (intervals resample its sequences).
    pub section: Section,
}

/// Scores every model of the benchmark on `scenes` (named `dataset`): the baselines on every
/// fold, the networks of `runs` on the folds where every seed has finished.
#[allow(clippy::too_many_arguments)]
pub fn score(
    cfg: &BenchmarkConfig,
    recipe: &str,
    scenes: &[Scene],
    dataset: &str,
    runs: &[FoldRun],
    net: &NetworkOptions,
    progress: &(dyn Fn(&str) + Sync),
) -> anyhow::Result<BenchmarkResults> {
    let one = NetworkOptions { rollouts: 1, ..net.clone() };
    let mut sections = Vec::new();
    let mut subsets = Vec::new();
    let mut fits = Vec::new();
    for &split_kind in &cfg.splits {
        // What each test track's vehicle did while observed (the hard subsets' features).
        let mut motion: HashMap<TrackKey, ObservedMotion> = HashMap::new();
        // Per protocol: model name -> (kind, per-track scores, per-seed per-track scores).
        let mut pooled: Vec<HashMap<String, Pooled>> = vec![HashMap::new(); cfg.protocols.len()];
        let mut order: Vec<(String, ModelKind)> = Vec::new();
        let mut network_folds = Vec::new();
        for fold in 0..cfg.folds {
            let rec = cfg.record(dataset, split_kind, fold);
            let s = split(scenes, &rec)?;
            anyhow::ensure!(!s.test.is_empty(), "{} split, fold {fold}: no test tracks", split_name(split_kind));
            for ep in &s.test {
                if let Some(m) = ep.observed_motion(scenes) {
                    motion.insert(ep.track_key(), m);
                }
            }
            let kalman = KalmanFilter::fit(scenes, &s.train);
            let ridge = RidgeTrack::fit(scenes, &s.train, &s.validation)?;
            let fold_runs: Vec<&FoldRun> =
                runs.iter().filter(|r| r.split == split_kind && r.test_fold == fold).collect();
            let trained = !fold_runs.is_empty() && fold_runs.iter().all(|r| r.finished());
            let mut fit = FoldFit {
                split: split_kind,
                test_fold: fold,
                windows: (s.train.len(), s.validation.len(), s.test.len()),
                kalman,
                ridge_lambda: ridge.model.lambda,
                ridge_validation_m: ridge.validation_error_m.clone(),
                blend_weights: Vec::new(),
                training_s: Vec::new(),
            };
            if trained {
                network_folds.push(fold);
                for r in &fold_runs {
                    let p = checkpoint::load_progress(&checkpoint::last(&r.dir))?;
                    fit.training_s.push(p.history.iter().map(|e| e.seconds).sum());
                    // The run must have trained on the split the benchmark scores.
                    let recorded = crate::training::SplitRecord::read(&r.dir)?;
                    anyhow::ensure!(
                        recorded.train == crate::training::SplitRecord::new(&rec, &s, vec![]).train,
                        "{}: trained on other windows than the benchmark's {} split of fold {fold}",
                        r.dir.display(),
                        split_name(split_kind)
                    );
                }
            }
            for (pi, &protocol) in cfg.protocols.iter().enumerate() {
                let suite = SuiteConfig { horizons_s: cfg.horizons_s.clone(), ..SuiteConfig::new(protocol) };
                let label = format!("{} split, fold {fold}, {}", split_name(split_kind), protocol.name());
                let mut models: Vec<(String, ModelKind, Box<dyn Predictor>)> = Baseline::ALL
                    .iter()
                    .copied()
                    .filter(|b| *b != Baseline::Kalman)
                    .map(|b| (b.name().to_string(), ModelKind::Baseline, b.predictor()))
                    .collect();
                models.push(("kalman".into(), ModelKind::Fitted, Box::new(kalman)));
                models.push(("ridge".into(), ModelKind::Fitted, Box::new(ridge.model.clone())));
                for (name, kind, model) in models {
                    progress(&format!("{label}: {name}"));
                    let errs = track_errors(&*model, scenes, scenes, &s.test, &suite, &|| {})?;
                    add(&mut pooled[pi], &mut order, &name, kind, None, scores(&errs, &s.test, scenes, fold, cfg));
                }
                if !trained {
                    continue;
                }
                let load = || -> anyhow::Result<Vec<Box<dyn Predictor>>> {
                    fold_runs.iter().map(|r| ModelSpec::Checkpoint(checkpoint::best(&r.dir)).load(None, &one)).collect()
                };
                for (i, member) in load()?.into_iter().enumerate() {
                    progress(&format!("{label}: network seed {}", fold_runs[i].seed));
                    let errs = track_errors(&*member, scenes, scenes, &s.test, &suite, &|| {})?;
                    add(
                        &mut pooled[pi],
                        &mut order,
                        "network",
                        ModelKind::Network,
                        Some(i),
                        scores(&errs, &s.test, scenes, fold, cfg),
                    );
                }
                if cfg.ensemble && fold_runs.len() > 1 {
                    progress(&format!("{label}: ensemble"));
                    let averaged = infer_eval::Averaged::new(load()?, cfg.mirror_average);
                    let errs = track_errors(&averaged, scenes, scenes, &s.test, &suite, &|| {})?;
                    add(
                        &mut pooled[pi],
                        &mut order,
                        "ensemble",
                        ModelKind::Ensemble,
                        None,
                        scores(&errs, &s.test, scenes, fold, cfg),
                    );
                    progress(&format!("{label}: blend fitted on validation"));
                    let seconds = cfg.filter.future_s.ceil().max(1.0) as usize;
                    let averaged = infer_eval::Averaged::new(load()?, cfg.mirror_average);
                    let cv = Baseline::Cv.predictor();
                    let bf = infer_eval::fit_blend(&averaged, &*cv, scenes, &s.validation, &suite, seconds, &|| {})?;
                    fit.blend_weights.push((protocol, bf.weights_per_s.clone()));
                    let blended = infer_eval::Blended::new(Box::new(averaged), cv, bf.weights_per_s)?;
                    let errs = track_errors(&blended, scenes, scenes, &s.test, &suite, &|| {})?;
                    add(
                        &mut pooled[pi],
                        &mut order,
                        "ensemble + cv blend",
                        ModelKind::Blend,
                        None,
                        scores(&errs, &s.test, scenes, fold, cfg),
                    );
                }
            }
            fits.push(fit);
        }
        for (pi, &protocol) in cfg.protocols.iter().enumerate() {
            sections.push(section(cfg, split_kind, protocol, &pooled[pi], &order, &network_folds));
        }
        for &subset in HardSubset::ALL {
            let chosen = subset.choose(&motion);
            if chosen.is_empty() {
                continue;
            }
            for (pi, &protocol) in cfg.protocols.iter().enumerate() {
                let only = |tracks: &[TrackScore]| -> Vec<TrackScore> {
                    tracks.iter().filter(|t| chosen.contains(&key(t))).cloned().collect()
                };
                let kept: HashMap<String, Pooled> = pooled[pi]
                    .iter()
                    .map(|(name, p)| {
                        let seeds = p.seeds.iter().map(|s| only(s)).collect();
                        (name.clone(), Pooled { kind: p.kind, tracks: only(&p.tracks), seeds })
                    })
                    .collect();
                subsets.push(SubsetSection {
                    subset,
                    rule: subset.about().to_string(),
                    section: section(cfg, split_kind, protocol, &kept, &order, &network_folds),
                });
            }
        }
    }
    Ok(BenchmarkResults {
        dataset: dataset.to_string(),
        recipe: recipe.to_string(),
        config: cfg.clone(),
        sections,
        fits,
        subsets,
    })
}

/// A model's scores gathered over the folds.
#[derive(Clone, Debug, Default)]
struct Pooled {
    kind: Option<ModelKind>,
    tracks: Vec<TrackScore>,
    /// Networks: per seed index, its tracks.
    seeds: Vec<Vec<TrackScore>>,
}

fn add(
    pooled: &mut HashMap<String, Pooled>,
    order: &mut Vec<(String, ModelKind)>,
    name: &str,
    kind: ModelKind,
    seed: Option<usize>,
    tracks: Vec<TrackScore>,
) {
    if !order.iter().any(|(n, _)| n == name) {
        order.push((name.to_string(), kind));
    }
    let p = pooled.entry(name.to_string()).or_default();
    p.kind = Some(kind);
    match seed {
        None => p.tracks.extend(tracks),
        Some(i) => {
            if p.seeds.len() <= i {
                p.seeds.resize(i + 1, Vec::new());
            }
            p.seeds[i].extend(tracks);
        }
    }
}

fn scores(
    errs: &[TrackErrors],
    eps: &[Episode],
    scenes: &[Scene],
    fold: usize,
    cfg: &BenchmarkConfig,
) -> Vec<TrackScore> {
    errs.iter()
        .zip(eps)
        .map(|(e, ep)| TrackScore {
            sequence: ep.sequence.clone(),
            vehicle: ep.voi.0,
            first_frame: ep.first_frame,
            fold,
            ade_m: cfg
                .horizons_s
                .iter()
                .map(|h| track_horizon(e, infer_sim::frames_in(*h, scenes[ep.scene].frame_rate)).map(|t| t.ade))
                .collect(),
        })
        .collect()
}

/// Per-track mean over the seeds (the seeds score the same tracks in the same order).
fn seed_mean(seeds: &[Vec<TrackScore>]) -> Vec<TrackScore> {
    let mut out = seeds[0].clone();
    for (i, t) in out.iter_mut().enumerate() {
        for (h, a) in t.ade_m.iter_mut().enumerate() {
            *a = a.map(|_| seeds.iter().map(|s| s[i].ade_m[h].expect("same tracks")).sum::<f64>() / seeds.len() as f64);
        }
    }
    out
}

fn section(
    cfg: &BenchmarkConfig,
    split: SplitKind,
    protocol: Protocol,
    pooled: &HashMap<String, Pooled>,
    order: &[(String, ModelKind)],
    network_folds: &[usize],
) -> Section {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.bootstrap_seed);
    let mut models = Vec::new();
    for (name, kind) in order {
        let p = &pooled[name];
        let tracks = if *kind == ModelKind::Network { seed_mean(&p.seeds) } else { p.tracks.clone() };
        let per_seed_tracks: &[Vec<TrackScore>] = if *kind == ModelKind::Network { &p.seeds } else { &[] };
        let mut ade = Vec::new();
        let mut counts = Vec::new();
        for h in 0..cfg.horizons_s.len() {
            let (v, c): (Vec<f64>, Vec<&str>) =
                tracks.iter().filter_map(|t| t.ade_m[h].map(|a| (a, t.sequence.as_str()))).unzip();
            counts.push(v.len());
            ade.push(bootstrap_clustered_mean(&v, &c, cfg.bootstrap, &mut rng));
        }
        let per_fold = (0..cfg.folds)
            .map(|f| {
                (0..cfg.horizons_s.len())
                    .map(|h| {
                        let v: Vec<f64> = tracks.iter().filter(|t| t.fold == f).filter_map(|t| t.ade_m[h]).collect();
                        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
                    })
                    .collect()
            })
            .collect();
        let per_seed = per_seed_tracks
            .iter()
            .map(|s| {
                (0..cfg.horizons_s.len())
                    .map(|h| {
                        let v: Vec<f64> = s.iter().filter_map(|t| t.ade_m[h]).collect();
                        v.iter().sum::<f64>() / v.len().max(1) as f64
                    })
                    .collect()
            })
            .collect();
        models.push(ModelScores {
            name: name.clone(),
            kind: *kind,
            ade,
            tracks: counts,
            per_fold,
            per_seed,
            per_track: tracks,
        });
    }
    // Learned models against every baseline and the fitted ones, on the tracks both scored.
    let mut differences = Vec::new();
    let references: Vec<&ModelScores> =
        models.iter().filter(|m| matches!(m.kind, ModelKind::Baseline | ModelKind::Fitted)).collect();
    // The Kalman filter is a reference, not a learned model; frozen is a diagnostic of copying.
    for m in models.iter().filter(|m| m.kind != ModelKind::Baseline && m.name != "kalman") {
        for r in references.iter().filter(|r| r.name != m.name && r.name != "frozen") {
            let seeds = &pooled[&m.name].seeds;
            let rows = (0..cfg.horizons_s.len())
                .filter_map(|h| difference_row(cfg, h, m, r, seeds, &mut rng))
                .collect::<Vec<_>>();
            differences.push(Difference { model: m.name.clone(), against: r.name.clone(), rows });
        }
    }
    let tracks = models.first().map_or(0, |m| m.per_track.len());
    let sequences =
        models.first().map_or(0, |m| m.per_track.iter().map(|t| t.sequence.as_str()).collect::<HashSet<_>>().len());
    Section {
        split,
        protocol,
        future_information: protocol.future_information().to_string(),
        tracks,
        sequences,
        network_folds: network_folds.to_vec(),
        models,
        differences,
    }
}

fn key(t: &TrackScore) -> TrackKey {
    (t.sequence.clone(), t.vehicle, t.first_frame)
}

fn difference_row(
    cfg: &BenchmarkConfig,
    h: usize,
    m: &ModelScores,
    r: &ModelScores,
    seeds: &[Vec<TrackScore>],
    rng: &mut ChaCha8Rng,
) -> Option<DifferenceRow> {
    let reference: HashMap<TrackKey, f64> =
        r.per_track.iter().filter_map(|t| t.ade_m[h].map(|a| (key(t), a))).collect();
    let (d, c): (Vec<f64>, Vec<&str>) =
        m.per_track.iter().filter_map(|t| Some((t.ade_m[h]? - reference.get(&key(t))?, t.sequence.as_str()))).unzip();
    if d.is_empty() {
        return None;
    }
    let over_seeds = (seeds.len() > 1).then(|| {
        let per_seed: Vec<f64> = seeds
            .iter()
            .map(|s| {
                let v: Vec<f64> = s.iter().filter_map(|t| Some(t.ade_m[h]? - reference.get(&key(t))?)).collect();
                v.iter().sum::<f64>() / v.len().max(1) as f64
            })
            .collect();
        seed_interval(&per_seed)
    });
    Some(DifferenceRow {
        horizon_s: cfg.horizons_s[h],
        tracks: d.len(),
        sequences: c.iter().collect::<HashSet<_>>().len(),
        difference: bootstrap_clustered_mean(&d, &c, cfg.bootstrap, rng),
        over_seeds,
        wins: (d.iter().filter(|x| **x < -1e-6).count(), d.iter().filter(|x| **x > 1e-6).count()),
    })
}

/// How a pairing with another benchmark's networks names its reference: `network of FILE`.
const PAIRED: &str = "network of ";

/// One horizon of network `m` against network `r` of another benchmark (see
/// [`BenchmarkResults::pair_networks`]).
fn network_pair_row(
    cfg: &BenchmarkConfig,
    h: usize,
    m: &ModelScores,
    r: &ModelScores,
    rng: &mut ChaCha8Rng,
) -> Option<DifferenceRow> {
    let mut row = difference_row(cfg, h, m, r, &[], rng)?;
    let per_seed: Vec<f64> = m.per_seed.iter().zip(&r.per_seed).map(|(a, b)| a[h] - b[h]).collect();
    row.over_seeds = (per_seed.len() > 1 && m.per_seed.len() == r.per_seed.len()).then(|| seed_interval(&per_seed));
    Some(row)
}

impl BenchmarkResults {
    /// Reads results written by [`BenchmarkResults::write`].
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{}: not the results of `infer benchmark`", path.display()))
    }

    /// Sets this benchmark's networks against `other`'s (named `name` in the tables) in every
    /// section and hard subset both have: per horizon, the per-track difference of the seeds'
    /// means with the interval that resamples sequences, and the Student-t interval over the
    /// seeds' pooled differences, seed `i` against seed `i` (the same training seed, e.g. a
    /// fine-tune from pretrained seed `i` against seed `i` trained from scratch). Both must
    /// have scored the same tracks with the same seeds on the same folds.
    pub fn pair_networks(&mut self, other: &BenchmarkResults, name: &str) -> anyhow::Result<()> {
        let (a, b) = (&self.config, &other.config);
        anyhow::ensure!(
            (a.folds, a.fold_seed, a.filter, &a.horizons_s, a.seeds, a.first_seed)
                == (b.folds, b.fold_seed, b.filter, &b.horizons_s, b.seeds, b.first_seed)
                && self.dataset == other.dataset,
            "{name}: another benchmark design (dataset, folds, fold seed, filter, horizons or seeds differ), so its tracks cannot be paired"
        );
        let cfg = self.config.clone();
        let against = format!("{PAIRED}{name}");
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.bootstrap_seed ^ 0x5eed);
        let mut paired = 0;
        let theirs = |subset: Option<HardSubset>, split: SplitKind, protocol: Protocol| {
            let sections: Vec<&Section> = match subset {
                None => other.sections.iter().collect(),
                Some(x) => other.subsets.iter().filter(|s| s.subset == x).map(|s| &s.section).collect(),
            };
            sections.into_iter().find(|s| s.split == split && s.protocol == protocol)
        };
        let ours = self
            .sections
            .iter_mut()
            .map(|s| (None, s))
            .chain(self.subsets.iter_mut().map(|x| (Some(x.subset), &mut x.section)));
        for (subset, section) in ours {
            let Some(o) = theirs(subset, section.split, section.protocol) else { continue };
            let network = |s: &Section| s.models.iter().find(|m| m.kind == ModelKind::Network).cloned();
            let (Some(m), Some(r)) = (network(section), network(o)) else { continue };
            anyhow::ensure!(
                section.network_folds == o.network_folds,
                "{name}: its networks were scored on folds {:?} of the {} split, these on {:?}",
                o.network_folds,
                split_name(section.split),
                section.network_folds
            );
            let rows = (0..cfg.horizons_s.len()).filter_map(|h| network_pair_row(&cfg, h, &m, &r, &mut rng)).collect();
            section.differences.retain(|d| d.against != against);
            section.differences.push(Difference { model: m.name.clone(), against: against.clone(), rows });
            paired += 1;
        }
        anyhow::ensure!(paired > 0, "{name}: no section of it and of these results both has scored networks");
        Ok(())
    }

    /// Writes the results as JSON (a temporary file renamed into place).
    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        let tmp = path.with_extension("json.tmp");
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        std::fs::write(&tmp, serde_json::to_string_pretty(self)? + "\n")
            .with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))
    }

    /// The headline: per split kind and protocol, every model's pooled ADE with its
    /// sequence-clustered interval, then the learned models against the strongest baselines;
    /// then the hard subsets, against cv, ctrv and the Kalman filter.
    pub fn to_markdown(&self) -> String {
        let mut out = format!(
            "# Benchmark: {} on {}, nested {}-fold cross-validation\n\nTop-1 ADE in metres, pooled over every track of every outer fold, with 95% intervals that resample sequences ({} resamples). Networks: the mean over {} training seeds of each track's error; their differences also carry a Student-t interval over seeds. \"better\" only where every interval excludes zero.\n",
            self.recipe, self.dataset, self.config.folds, self.config.bootstrap, self.config.seeds
        );
        for s in &self.sections {
            let title = format!("## {} split, {} protocol", split_name(s.split), s.protocol.name());
            out += &self.section_markdown(s, &title, None);
        }
        if !self.subsets.is_empty() {
            out += &format!("\n## Hard subsets\n\n{SUBSETS_INTRO}\n");
            for &subset in HardSubset::ALL {
                let Some(first) = self.subsets.iter().find(|x| x.subset == subset) else { continue };
                out += &format!("\n### {}: {}\n", subset.name(), first.rule);
                for x in self.subsets.iter().filter(|x| x.subset == subset) {
                    let s = &x.section;
                    let title = format!(
                        "#### {}, {} split, {} protocol",
                        subset.name(),
                        split_name(s.split),
                        s.protocol.name()
                    );
                    out += &self.section_markdown(s, &title, Some(SUBSET_REFERENCES));
                }
            }
        }
        // What the nested folds chose, so every fitted number is on the page with its fold.
        out += "\n## What each fold fitted\n\n| split | outer fold | training windows / validation / test | kalman accel. density (m²/s³) | ridge strength | network training (s, per seed) |\n|---|---|---|---|---|---|\n";
        for f in &self.fits {
            let training = if f.training_s.is_empty() {
                "-".to_string()
            } else {
                f.training_s.iter().map(|t| format!("{t:.0}")).collect::<Vec<_>>().join(", ")
            };
            out += &format!(
                "| {} | {} | {} / {} / {} | {} | {} | {training} |\n",
                split_name(f.split),
                f.test_fold,
                f.windows.0,
                f.windows.1,
                f.windows.2,
                f.kalman.accel_psd,
                f.ridge_lambda
            );
        }
        out
    }
}

/// `1.23 [1.01, 1.45]` (`signed`: `+0.12 [-0.03, +0.27]`), the mean alone where the interval
/// is undefined (one sequence).
fn estimate_text(e: &Estimate, signed: bool) -> String {
    match (e.ci_low.is_finite(), signed) {
        (true, false) => format!("{:.2} [{:.2}, {:.2}]", e.mean, e.ci_low, e.ci_high),
        (true, true) => format!("{:+.2} [{:+.2}, {:+.2}]", e.mean, e.ci_low, e.ci_high),
        (false, false) => format!("{:.2}", e.mean),
        (false, true) => format!("{:+.2}", e.mean),
    }
}

impl Section {
    /// Sort key putting the headline first: the sequence split, then the paper protocol.
    fn headline_rank(&self) -> (bool, bool) {
        (self.split != SplitKind::Sequences, self.protocol != Protocol::Paper)
    }

    /// Its differences against the references named in `against` (all where `None`), and
    /// always the pairings with another benchmark's networks.
    fn differences_against(&self, against: Option<&[&str]>) -> Vec<&Difference> {
        self.differences
            .iter()
            .filter(|d| against.is_none_or(|a| a.contains(&d.against.as_str())) || d.against.starts_with(PAIRED))
            .collect()
    }
}

impl BenchmarkResults {
    /// One section's tables under `title`: every model's pooled ADE, then the learned models
    /// against each reference (or only those named in `against`).
    fn section_markdown(&self, s: &Section, title: &str, against: Option<&[&str]>) -> String {
        let hs: Vec<String> = self.config.horizons_s.iter().map(|h| format!("{h} s")).collect();
        let mut out = format!(
            "\n{title}\n\n{} tracks from {} sequences. {}. Networks scored on folds {:?}.\n\n| model | {} |\n|---|{}\n",
            s.tracks,
            s.sequences,
            s.future_information,
            s.network_folds,
            hs.join(" | "),
            "---|".repeat(hs.len())
        );
        for m in &s.models {
            let cells: Vec<String> =
                m.ade.iter().zip(&m.tracks).map(|(e, n)| format!("{} (n={n})", estimate_text(e, false))).collect();
            out += &format!("| {} | {} |\n", m.name, cells.join(" | "));
        }
        let shown = s.differences_against(against);
        if shown.is_empty() {
            return out;
        }
        out += &format!("\n| model minus reference | {} |\n|---|{}\n", hs.join(" | "), "---|".repeat(hs.len()));
        for d in shown {
            let cells: Vec<String> = d
                .rows
                .iter()
                .map(|r| {
                    format!(
                        "{}{}: {} ({}/{}{})",
                        estimate_text(&r.difference, true),
                        r.seeds_text(", "),
                        r.verdict(),
                        r.wins.0,
                        r.wins.1,
                        r.few()
                    )
                })
                .collect();
            out += &format!("| {} - {} | {} |\n", d.model, d.against, cells.join(" | "));
        }
        out
    }
}

/// The benchmark's answer in one line: the best learned model at the longest horizon against
/// the strongest baseline on the same tracks, under the sequence split and the paper protocol
/// (the headline section).
#[derive(Clone, Debug, PartialEq)]
pub struct Headline {
    /// Split kind of the section.
    pub split: SplitKind,
    /// Its protocol.
    pub protocol: Protocol,
    /// The learned model.
    pub model: String,
    /// The strongest baseline against it (the largest difference).
    pub against: String,
    /// The difference at the longest horizon.
    pub row: DifferenceRow,
}

impl Headline {
    /// `network - cv at 4 s: -0.06 [-0.28, +0.14] m, seeds [...]: no difference shown (80 tracks
    /// of 19 sequences, sequences split, paper protocol)`.
    pub fn sentence(&self) -> String {
        let r = &self.row;
        let e = r.difference;
        let seeds =
            r.over_seeds.map_or(String::new(), |s| format!(", over seeds [{:+.2}, {:+.2}]", s.ci_low, s.ci_high));
        format!(
            "{} - {} at {} s: {:+.2} [{:+.2}, {:+.2}] m{seeds}: {} ({} tracks of {} sequences, {} split, {} protocol)",
            self.model,
            self.against,
            r.horizon_s,
            e.mean,
            e.ci_low,
            e.ci_high,
            r.verdict(),
            r.tracks,
            r.sequences,
            split_name(self.split),
            self.protocol.name()
        )
    }
}

impl BenchmarkResults {
    /// The headline (see [`Headline`]); `None` before any network has been scored.
    pub fn headline(&self) -> Option<Headline> {
        let section = self.sections.iter().min_by_key(|s| s.headline_rank())?;
        let h = self.config.horizons_s.len().checked_sub(1)?;
        // Each learned model's strongest baseline: the one it trails most (or leads least).
        let mut best: Option<(&Difference, &DifferenceRow)> = None;
        let learned: Vec<&str> = section
            .models
            .iter()
            .filter(|m| matches!(m.kind, ModelKind::Network | ModelKind::Ensemble | ModelKind::Blend))
            .map(|m| m.name.as_str())
            .collect();
        for name in learned {
            let strongest = section
                .differences
                .iter()
                // Baselines only: a pairing with another benchmark's network is no baseline.
                .filter(|d| {
                    d.model == name && d.against != "frozen" && section.models.iter().any(|m| m.name == d.against)
                })
                .filter_map(|d| d.rows.get(h).map(|r| (d, r)))
                .max_by(|a, b| a.1.difference.mean.total_cmp(&b.1.difference.mean));
            if let Some((d, r)) = strongest
                && best.is_none_or(|(_, b)| r.difference.mean < b.difference.mean)
            {
                best = Some((d, r));
            }
        }
        let (d, r) = best?;
        Some(Headline {
            split: section.split,
            protocol: section.protocol,
            model: d.model.clone(),
            against: d.against.clone(),
            row: r.clone(),
        })
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

impl BenchmarkResults {
    /// The benchmark as the first section of a report page (`<section id="benchmark">`): one
    /// table of pooled ADE per split kind and protocol, the sequence split under `paper` first,
    /// and the learned models against each baseline with their verdicts.
    pub fn to_html(&self) -> String {
        let mut order: Vec<&Section> = self.sections.iter().collect();
        order.sort_by_key(|s| s.headline_rank());
        let mut html = format!(
            "<section id=\"benchmark\">\n<h2>Benchmark: {} on {}</h2>\n<p>Nested {}-fold cross-validation, precomputed by <code>infer benchmark</code> (committed results): every track of every outer fold scored once by models whose every choice was made inside the other folds. Top-1 ADE in metres, pooled, with 95% intervals that resample sequences; networks: {} seeds per fold (each track's error averaged over them), and their differences also carry a Student-t interval over seeds. \"better\" only where every interval excludes zero.</p>\n",
            escape(&self.recipe),
            escape(&self.dataset),
            self.config.folds,
            self.config.seeds
        );
        if let Some(h) = self.headline() {
            html += &format!(
                "<p id=\"headline\"><strong>The answer:</strong> {} (the best learned model against the strongest baseline on the same tracks, at the longest horizon).</p>\n",
                escape(&h.sentence())
            );
        }
        for (i, s) in order.iter().enumerate() {
            let title = format!("<h3>{} split, {} protocol</h3>", split_name(s.split), s.protocol.name());
            html += &self.section_html(s, &title, &format!("benchmark-{i}"), None);
        }
        if !self.subsets.is_empty() {
            html += &format!("<h3>Hard subsets</h3>\n<p>{}</p>\n", escape(SUBSETS_INTRO));
            for &subset in HardSubset::ALL {
                let mut of: Vec<&SubsetSection> = self.subsets.iter().filter(|x| x.subset == subset).collect();
                of.sort_by_key(|x| x.section.headline_rank());
                for (i, x) in of.iter().enumerate() {
                    let s = &x.section;
                    let title = format!(
                        "<h4>{}, {} split, {} protocol</h4>\n<p>{}.</p>",
                        subset.name(),
                        split_name(s.split),
                        s.protocol.name(),
                        escape(&x.rule)
                    );
                    let id = format!("benchmark-{}-{i}", subset.name());
                    html += &self.section_html(s, &title, &id, Some(SUBSET_REFERENCES));
                }
            }
        }
        html + "</section>\n"
    }
}

impl BenchmarkResults {
    /// One section on the report page under `title` (HTML): its models' table (`id`), then the
    /// learned models against each reference (or only those named in `against`).
    fn section_html(&self, s: &Section, title: &str, id: &str, against: Option<&[&str]>) -> String {
        let hs: Vec<String> = self.config.horizons_s.iter().map(|h| format!("<th>{h} s</th>")).collect();
        let mut html = format!(
            "{title}\n<p>{} tracks from {} sequences; {}; networks on folds {:?} of {}.</p>\n<table id=\"{id}\" class=\"benchmark\">\n<tr><th>model</th>{}</tr>\n",
            s.tracks,
            s.sequences,
            escape(&s.future_information),
            s.network_folds,
            self.config.folds,
            hs.join("")
        );
        for m in &s.models {
            // Networks pool only the folds they were scored on: every cell says how many tracks.
            let cells: Vec<String> = m
                .ade
                .iter()
                .zip(&m.tracks)
                .map(|(e, n)| format!("<td>{} <small>n={n}</small></td>", estimate_text(e, false)))
                .collect();
            html += &format!("<tr><td class=\"name\">{}</td>{}</tr>\n", escape(&m.name), cells.join(""));
        }
        html += "</table>\n";
        let shown = s.differences_against(against);
        if shown.is_empty() {
            return html;
        }
        html += &format!(
            "<table class=\"benchmark-differences\">\n<tr><th>model minus reference</th>{}</tr>\n",
            hs.join("")
        );
        for d in shown {
            let cells: Vec<String> = d
                .rows
                .iter()
                .map(|r| {
                    format!(
                        "<td>{}{}: {}{}</td>",
                        estimate_text(&r.difference, true),
                        r.seeds_text("; "),
                        r.verdict(),
                        r.few()
                    )
                })
                .collect();
            html += &format!(
                "<tr><td class=\"name\">{} - {}</td>{}</tr>\n",
                escape(&d.model),
                escape(&d.against),
                cells.join("")
            );
        }
        html + "</table>\n"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> BenchmarkConfig {
        BenchmarkConfig {
            folds: 3,
            fold_seed: 0,
            filter: EpisodeFilter::PAPER,
            train_filter: Some(EpisodeFilter::LOOSE),
            window_stride_s: Some(4.0),
            splits: vec![SplitKind::Trajectories, SplitKind::Sequences],
            protocols: vec![Protocol::Paper, Protocol::Strict],
            seeds: 2,
            first_seed: 0,
            ensemble: true,
            mirror_average: false,
            horizons_s: vec![1.0, 2.0],
            bootstrap: 200,
            bootstrap_seed: 0,
            train_fraction: 1.0,
            init: None,
            epochs: None,
        }
    }

    #[test]
    fn every_track_is_a_test_track_of_exactly_one_outer_fold_and_validation_is_inside_training() {
        let scenes: Vec<Scene> = (0..6).map(|i| crate::testing::convoy(&format!("s{i}"), 10.0, 8.0, 2, 4.0)).collect();
        let cfg = config();
        for &kind in &cfg.splits {
            let mut seen = HashSet::new();
            for fold in 0..cfg.folds {
                let s = split(&scenes, &cfg.record("t", kind, fold)).unwrap();
                assert_eq!(cfg.val_fold(fold), (fold + 1) % 3);
                for e in &s.test {
                    assert!(seen.insert((e.sequence.clone(), e.voi)), "{e:?} tested twice");
                }
            }
            let all = infer_eval::select_episodes(&scenes, &cfg.filter, &infer_sim::GridSpec::PAPER);
            assert_eq!(seen.len(), all.len());
        }
        let runs = cfg.runs(Path::new("b"));
        assert_eq!(runs.len(), 2 * 3 * 2);
        assert_eq!(runs[0].dir, Path::new("b/trajectories/fold-0/seed-0"));
        assert!(runs.iter().all(|r| r.val_fold != r.test_fold && !r.finished()));
    }

    #[test]
    fn baselines_are_scored_on_every_track_pooled_with_clustered_intervals() {
        let scenes: Vec<Scene> = (0..6).map(|i| crate::testing::convoy(&format!("s{i}"), 10.0, 8.0, 2, 4.0)).collect();
        let mut cfg = config();
        cfg.splits = vec![SplitKind::Sequences];
        let r = score(&cfg, "none", &scenes, "t", &[], &NetworkOptions::default(), &|_| {}).unwrap();
        assert_eq!(r.sections.len(), 2);
        let s = &r.sections[0];
        assert_eq!((s.tracks, s.sequences), (12, 6));
        let names: Vec<&str> = s.models.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(names, ["cv", "ctrv", "stationary", "markov", "frozen", "kalman", "ridge"]);
        // Straight constant-speed tracks: constant velocity is exact (to the paper's cells).
        assert!(s.models[0].ade[1].mean < 0.2, "{:?}", s.models[0].ade);
        // Ridge (the one learned model without networks) against every reference but frozen.
        let against: Vec<&str> = s.differences.iter().map(|d| d.against.as_str()).collect();
        assert!(s.differences.iter().all(|d| d.model == "ridge"));
        assert_eq!(against, ["cv", "ctrv", "stationary", "markov", "kalman"]);
        assert!(s.network_folds.is_empty());
        assert_eq!(r.fits.len(), 3);
        let html = r.to_html();
        assert!(
            html.starts_with("<section id=\"benchmark\">") && html.contains("<h3>sequences split, paper protocol</h3>")
        );
        let md = r.to_markdown();
        assert!(md.contains("## sequences split, paper protocol") && md.contains("| kalman |"), "{md}");
        assert_eq!(
            md.split("## What each fold fitted").nth(1).unwrap().lines().filter(|l| l.starts_with("| ")).count(),
            4
        );
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("b.json");
        r.write(&path).unwrap();
        let back: BenchmarkResults = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert_eq!(back.sections[0].models.len(), r.sections[0].models.len());
    }

    #[test]
    fn hard_subsets_are_chosen_from_the_observed_history_and_scored_like_the_whole() {
        use infer_sim::AgentState;
        use infer_sim::testing::{SceneBuilder, car};
        // Eight drives, each with a straight car (1), one turning at its own rate (2) and one
        // braking at its own rate (3).
        let scenes: Vec<Scene> = (0..8)
            .map(|i| {
                let (omega, decel) = (0.05 * (i + 1) as f64, 0.25 * (i + 1) as f64);
                SceneBuilder::new(&format!("s{i}"))
                    .frames(
                        61,
                        |_| infer_sim::Pose2::new(0.0, 0.0, 0.0),
                        |f| {
                            let t = f as f64 / 10.0;
                            let (r, a) = (10.0 / omega, omega * t);
                            vec![
                                car(1, 5.0 + 10.0 * t, 0.0),
                                AgentState {
                                    position: nalgebra::Point2::new(5.0 + r * a.sin(), 10.0 + r * (1.0 - a.cos())),
                                    ..car(2, 0.0, 0.0)
                                },
                                car(3, 5.0 + 20.0 * t - decel * t * t / 2.0, -10.0),
                            ]
                        },
                    )
                    .build()
            })
            .collect();
        let mut cfg = config();
        cfg.splits = vec![SplitKind::Sequences];
        let r = score(&cfg, "none", &scenes, "t", &[], &NetworkOptions::default(), &|_| {}).unwrap();
        assert_eq!(r.subsets.len(), 2 * 2, "two subsets under two protocols");
        for x in &r.subsets {
            let cv = &x.section.models[0];
            // A quarter of the 24 tracks, all of the kind the rule names, the fastest first.
            assert_eq!(cv.per_track.len(), 6);
            let vehicle = if x.subset == HardSubset::Turning { 2 } else { 3 };
            assert!(cv.per_track.iter().all(|t| t.vehicle == vehicle && !["s0", "s1"].contains(&t.sequence.as_str())));
            assert_eq!(x.section.sequences, 6);
            if x.subset == HardSubset::Turning {
                // Where the course turns, the turn-rate model leads constant velocity.
                let ctrv = x.section.models.iter().find(|m| m.name == "ctrv").unwrap();
                assert!(ctrv.ade[1].mean < cv.ade[1].mean, "{:?} {:?}", ctrv.ade, cv.ade);
            }
        }
        let md = r.to_markdown();
        assert!(md.contains("## Hard subsets") && md.contains("#### turning, sequences split, paper protocol"), "{md}");
        assert!(md.find("## Hard subsets").unwrap() < md.find("## What each fold fitted").unwrap());
        assert!(r.to_html().contains("id=\"benchmark-braking-0\""));
    }

    #[test]
    fn a_verdict_needs_every_interval_clear_of_zero() {
        let e = |lo: f64, hi: f64| Estimate { mean: (lo + hi) / 2.0, ci_low: lo, ci_high: hi };
        let row = |d, s| DifferenceRow {
            horizon_s: 1.0,
            tracks: 9,
            sequences: 3,
            difference: d,
            over_seeds: s,
            wins: (0, 0),
        };
        assert_eq!(row(e(-0.3, -0.1), None).verdict(), "better");
        assert_eq!(row(e(-0.3, -0.1), Some(e(-0.5, 0.1))).verdict(), "no difference shown");
        assert_eq!(row(e(0.1, 0.3), Some(e(0.05, 0.5))).verdict(), "worse");
        assert_eq!(row(e(0.1, 0.3), None).few(), ", 3 sequences only");
    }

    #[test]
    fn another_benchmarks_networks_pair_by_track_and_seed() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../experiments/results/benchmark.json");
        let base = BenchmarkResults::read(Path::new(path)).unwrap();
        let headline = base.headline();
        // The same networks, every track and seed 0.5 m worse.
        let mut worse = base.clone();
        for s in worse.sections.iter_mut().chain(worse.subsets.iter_mut().map(|x| &mut x.section)) {
            for m in s.models.iter_mut().filter(|m| m.kind == ModelKind::Network) {
                m.per_track.iter_mut().flat_map(|t| t.ade_m.iter_mut().flatten()).for_each(|a| *a += 0.5);
                m.per_seed.iter_mut().flatten().for_each(|a| *a += 0.5);
            }
        }
        let mut r = base.clone();
        r.pair_networks(&worse, "worse.json").unwrap();
        r.pair_networks(&worse, "worse.json").unwrap();
        for s in r.sections.iter().chain(r.subsets.iter().map(|x| &x.section)) {
            let paired: Vec<&Difference> =
                s.differences.iter().filter(|d| d.against == "network of worse.json").collect();
            assert_eq!(paired.len(), 1, "one pairing per section, however often it is made");
            for row in &paired[0].rows {
                assert!((row.difference.mean + 0.5).abs() < 1e-9 && (row.difference.ci_high + 0.5).abs() < 1e-9);
                assert!((row.over_seeds.unwrap().mean + 0.5).abs() < 1e-9);
                assert_eq!(row.verdict(), "better");
            }
        }
        assert_eq!(r.headline(), headline, "a pairing is no baseline of the headline");
        assert!(
            r.to_markdown()
                .contains("| network - network of worse.json | -0.50 [-0.50, -0.50], seeds [-0.50, -0.50]: better")
        );
        // Another design cannot be paired.
        let mut other = worse.clone();
        other.config.folds = 3;
        let e = base.clone().pair_networks(&other, "three.json").unwrap_err().to_string();
        assert!(e.contains("three.json") && e.contains("another benchmark design"), "{e}");
    }

    #[test]
    fn the_headline_is_the_best_learned_model_against_its_strongest_baseline_and_opens_the_page() {
        // The committed results: the sequence split under `paper`, at the longest horizon.
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../experiments/results/benchmark.json");
        let r: BenchmarkResults = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        let h = r.headline().expect("the committed benchmark has networks");
        assert_eq!((h.split, h.protocol), (SplitKind::Sequences, Protocol::Paper));
        assert_eq!(h.row.horizon_s, *r.config.horizons_s.last().unwrap());
        let section =
            &r.sections.iter().find(|s| s.split == SplitKind::Sequences && s.protocol == Protocol::Paper).unwrap();
        let learned = |name: &str| {
            section.models.iter().any(|m| m.name == name && !matches!(m.kind, ModelKind::Baseline | ModelKind::Fitted))
        };
        assert!(learned(&h.model) && h.against != "frozen", "{h:?}");
        // No learned model trails its own strongest baseline by less than the headline's.
        let last = r.config.horizons_s.len() - 1;
        for d in section.differences.iter().filter(|d| learned(&d.model) && d.against != "frozen") {
            let strongest = section
                .differences
                .iter()
                .filter(|e| e.model == d.model && e.against != "frozen")
                .map(|e| e.rows[last].difference.mean)
                .fold(f64::NEG_INFINITY, f64::max);
            assert!(strongest >= h.row.difference.mean, "{} beats the headline", d.model);
        }
        let html = r.to_html();
        let answer = html.find("<p id=\"headline\">").expect("no headline on the page");
        assert!(answer < html.find("<table").unwrap(), "the answer comes before the first table");
        assert!(html.contains(&h.sentence()) && h.sentence().contains("99 tracks of 23 sequences"), "{}", h.sentence());
    }
}
