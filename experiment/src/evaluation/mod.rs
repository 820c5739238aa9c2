//! What a command scores and how: the data it reads ([`DataSource`]), what is done to the
//! scenes before scoring ([`TestData`]), the scored tracks and folds ([`Scoring`]) and the
//! model, named the one way every command names one ([`ModelSpec`]). `infer eval`, `compare`,
//! `check`, `diagnose`, `export`, `track`, `report` and `demo` all go through here, so a
//! flag means the same in each of them.

pub mod args;

use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};

use infer_eval::baselines::{ConstantTurnRate, ConstantVelocity, Frozen, KalmanFilter, MarkovFilter, Stationary};
use infer_eval::kitti::KittiDataset;
use infer_eval::transfer::Domain;
use infer_eval::{
    AdeReport, DataDescription, Episode, EpisodeFilter, PairedComparison, Predictor, SplitKind, SuiteConfig,
    TrackResult, assign_folds, carry_folds, evaluate_observed, select_episodes,
};
use infer_model::Architecture;
use infer_sim::synth::scenes::fmt_rate;
use infer_sim::{GridSpec, Handedness, MapLayer, Named, Scene, StaticChannel};

/// Where the scenes come from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DataSource {
    /// The KITTI folder (`infer_eval::kitti` layout).
    Kitti {
        /// Its root.
        root: PathBuf,
        /// Also the raw drives that have no tracking labels (their ego is track 0).
        raw_drives: bool,
    },
    /// A dataset folder made by `infer generate` or `infer data import`, read through its
    /// manifest (every shard hash-checked).
    Synthetic(PathBuf),
}

impl DataSource {
    /// `kitti` names the KITTI folder at `kitti_root`; anything else a dataset folder.
    pub fn named(name: &str, kitti_root: &Path, raw_drives: bool) -> Self {
        if name == "kitti" {
            DataSource::Kitti { root: kitti_root.to_path_buf(), raw_drives }
        } else {
            DataSource::Synthetic(PathBuf::from(name))
        }
    }

    /// Whether this is the KITTI folder.
    pub fn is_kitti(&self) -> bool {
        matches!(self, DataSource::Kitti { .. })
    }

    /// The KITTI dataset with everything loaded beside the scenes (detections, registration);
    /// an error for a synthetic folder.
    pub fn kitti(&self) -> anyhow::Result<KittiDataset> {
        let DataSource::Kitti { root, raw_drives } = self else {
            anyhow::bail!("this needs the KITTI data, not a synthetic dataset");
        };
        let mut opts = infer_eval::kitti::KittiOptions::new(root);
        opts.include_raw_only = *raw_drives;
        infer_eval::kitti::load(&opts).with_context(|| format!("loading KITTI from {}", root.display()))
    }

    /// The scenes, and a one-line name of the dataset for reports. A dataset of several frame
    /// rates is refused: it holds the same vehicles once per rate, and anything that pooled
    /// them (training, folds, tracking, a transfer gate) would count each vehicle several times
    /// and leak across folds. `infer eval --frame-rate` scores one rate of such a dataset.
    pub fn load(&self) -> anyhow::Result<(Vec<Scene>, String)> {
        let (scenes, name) = self.load_all_rates()?;
        let rates = frame_rates(&scenes);
        anyhow::ensure!(
            rates.len() <= 1,
            "{name} has scenes at {} Hz, the same vehicles at each rate: infer eval and compare score one rate with --frame-rate HZ; for other commands make one dataset per rate",
            list_rates(&rates)
        );
        Ok((scenes, name))
    }

    /// [`DataSource::load`] without the one-rate rule, for what describes a dataset or
    /// selects one rate itself ([`TestData`]).
    pub fn load_all_rates(&self) -> anyhow::Result<(Vec<Scene>, String)> {
        match self {
            DataSource::Kitti { .. } => Ok((self.kitti()?.scenes, "kitti".into())),
            DataSource::Synthetic(dir) => {
                let (manifest, scenes) = infer_sim::synth::load_dataset(dir)
                    .with_context(|| format!("--data {}: reading the synthetic dataset", dir.display()))?;
                let name = dataset_name(&manifest, scenes.len());
                Ok((scenes, name))
            }
        }
    }
}

/// A dataset's name in reports: `synthetic town-grid-rht (12 scenes, right-hand)`.
pub fn dataset_name(m: &infer_sim::synth::Manifest, scenes: usize) -> String {
    let kind = if m.source.is_some() { "imported" } else { "synthetic" };
    let side = match m.handedness {
        Handedness::Right => "right",
        Handedness::Left => "left",
    };
    format!("{kind} {} ({scenes} scenes, {side}-hand)", m.name)
}

/// What the predictor observes (it is always scored against the labels).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Observation {
    /// The labelled boxes.
    #[default]
    Labels,
    /// KITTI's det_02_pointrcnn boxes, associated with the labels within the tracker's gate.
    Detections,
}

impl infer_sim::Named for Observation {
    const ALL: &'static [Self] = &[Observation::Labels, Observation::Detections];

    fn name(self) -> &'static str {
        match self {
            Observation::Labels => "labels",
            Observation::Detections => "detections",
        }
    }

    fn about(self) -> &'static str {
        match self {
            Observation::Labels => "the labelled boxes",
            Observation::Detections => "KITTI's det_02_pointrcnn boxes, associated with the labels within 2 m",
        }
    }
}

/// The scenes a command scores and what is done to them first, in this order: detections or
/// noise in what the predictor observes, one frame rate, mirroring, domain shifts, removed
/// static layers. Every transform is applied to the observed copy too, so both stay frame for
/// frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TestData {
    /// Where the scenes come from.
    pub source: DataSource,
    /// What the predictor observes.
    pub observation: Observation,
    /// Gaussian noise of this many metres on every observed position (a quarter of it, in
    /// radians, on headings).
    pub position_noise_m: f64,
    /// Seed of the noise draws.
    pub noise_seed: u64,
    /// Keep only the scenes recorded at this rate, Hz; `None` refuses a dataset of several rates.
    pub frame_rate: Option<f64>,
    /// Mirror every scene (right-hand traffic becomes left-hand).
    pub mirror: bool,
    /// Bring every scene to these domains, in order.
    pub domains: Vec<Domain>,
    /// Static layers removed from every scene (test-time channel ablation).
    pub drop: Vec<StaticChannel>,
}

impl TestData {
    /// The scenes of `source` as recorded.
    pub fn new(source: DataSource) -> Self {
        Self {
            source,
            observation: Observation::Labels,
            position_noise_m: 0.0,
            noise_seed: 0,
            frame_rate: None,
            mirror: false,
            domains: Vec::new(),
            drop: Vec::new(),
        }
    }

    /// Loads and transforms the scenes.
    pub fn load(&self) -> anyhow::Result<LoadedScenes> {
        // Checked before loading, so a typo costs nothing.
        self.check()?;
        let (scenes, name, observed) = match self.observation {
            Observation::Labels => {
                let (scenes, name) = self.source.load_all_rates()?;
                (scenes, name, None)
            }
            Observation::Detections => {
                anyhow::ensure!(self.source.is_kitti(), "--inputs detections needs the KITTI data (det_02_pointrcnn)");
                let data = self.source.kitti()?;
                let observed = detector_scenes(&data);
                (data.scenes, "kitti observed through det_02_pointrcnn".to_string(), Some(observed))
            }
        };
        self.apply(scenes, name, observed)
    }

    fn check(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.position_noise_m.is_finite() && self.position_noise_m >= 0.0,
            "--position-noise must be a distance in metres, got {}",
            self.position_noise_m
        );
        Ok(())
    }

    /// The transforms of this test set (all but loading and detections) on scenes already
    /// loaded, and on what the predictor observes of them, if that differs.
    pub fn apply(
        &self,
        mut scenes: Vec<Scene>,
        mut name: String,
        mut observed: Option<Vec<Scene>>,
    ) -> anyhow::Result<LoadedScenes> {
        anyhow::ensure!(
            observed.as_ref().is_none_or(|o| o.len() == scenes.len()),
            "the observed scenes must match the scored ones"
        );
        self.check()?;
        select_frame_rate(self.frame_rate, &name, &mut scenes, observed.as_mut())?;
        if self.position_noise_m > 0.0 {
            let base = observed.as_ref().unwrap_or(&scenes);
            observed = Some(
                base.iter()
                    .map(|s| infer_eval::observation::noisy_scene(s, self.position_noise_m, self.noise_seed))
                    .collect(),
            );
            name += &format!(" with {} m position noise", self.position_noise_m);
        }
        if self.mirror {
            scenes = scenes.iter().map(Scene::mirrored).collect();
            observed = observed.map(|o| o.iter().map(Scene::mirrored).collect());
            name += " (mirrored)";
        }
        let fold_reference = (!self.domains.is_empty()).then(|| scenes.clone());
        for d in &self.domains {
            scenes = d.apply(&scenes)?;
            observed = observed.map(|o| d.apply(&o)).transpose()?;
            name += &format!(" as {}", d.name());
        }
        let mapped = scenes.iter().map(|s| s.has_channel(StaticChannel::Road)).collect();
        if !self.drop.is_empty() {
            let strip = |s: &mut Scene| strip_layers(s, &self.drop);
            scenes.iter_mut().for_each(strip);
            if let Some(o) = observed.as_mut() {
                o.iter_mut().for_each(strip);
            }
            let names: Vec<&str> = self.drop.iter().map(|c| layer_name(*c)).collect();
            name += &format!(" without {}", names.join(", "));
        }
        Ok(LoadedScenes { scenes, name, fold_reference, observed, mapped })
    }
}

/// The scenes as the predictor sees them through KITTI's detector (sequences without
/// detections, the raw drives, keep their labels).
fn detector_scenes(data: &KittiDataset) -> Vec<Scene> {
    let gate = infer_eval::tracking::AssociationConfig::default().gate_m;
    data.scenes
        .iter()
        .zip(&data.detection_boxes)
        .map(|(s, b)| match b {
            Some(b) => infer_eval::observation::detector_scene(s, b, gate),
            None => s.clone(),
        })
        .collect()
}

/// Removes the `drop` layers from `scene`'s map.
fn strip_layers(scene: &mut Scene, drop: &[StaticChannel]) {
    scene.map.retain_mut(|layer| match layer {
        MapLayer::Vector(v) => !drop.contains(&v.channel),
        MapLayer::Raster(r) => {
            r.class_channels.retain(|(_, c)| !drop.contains(c));
            !r.class_channels.is_empty()
        }
    });
}

/// A static layer's name as the command line spells it.
pub fn layer_name(c: StaticChannel) -> &'static str {
    match c {
        StaticChannel::Road => "road",
        StaticChannel::Lane => "lane",
        StaticChannel::Obstacles => "obstacles",
    }
}

/// Scenes ready to score.
#[derive(Clone, Debug, Default)]
pub struct LoadedScenes {
    /// The scenes, transformed as the [`TestData`] says.
    pub scenes: Vec<Scene>,
    /// The dataset's name, with what was done to it.
    pub name: String,
    /// The scenes before domain shifts, when there were any: folds are assigned on them and
    /// carried over ([`infer_eval::carry_folds`]), so a fold is the same vehicles in every
    /// domain.
    pub fold_reference: Option<Vec<Scene>>,
    /// What the predictor observes instead of `scenes` (detections, noise), transformed like them.
    pub observed: Option<Vec<Scene>>,
    /// Whether each scene had a road map before any layer was dropped (empty: read the scenes),
    /// for [`Scoring::mapped_only`].
    pub mapped: Vec<bool>,
}

impl LoadedScenes {
    /// Whether scene `i` has a road map as recorded (a test-time `drop` does not change it).
    pub fn is_mapped(&self, i: usize) -> bool {
        self.mapped.get(i).copied().unwrap_or_else(|| self.scenes[i].has_channel(StaticChannel::Road))
    }
}

/// The distinct frame rates of `scenes`, ascending.
fn frame_rates(scenes: &[Scene]) -> Vec<f64> {
    let mut rates: Vec<f64> = scenes.iter().map(|s| s.frame_rate).collect();
    rates.sort_by(f64::total_cmp);
    rates.dedup();
    rates
}

/// `5, 10` (Hz).
fn list_rates(rates: &[f64]) -> String {
    rates.iter().map(|r| fmt_rate(*r)).collect::<Vec<_>>().join(", ")
}

/// Keeps the scenes at `rate` (and their observed copies), or refuses a dataset whose scenes
/// have several rates when none is named: the same vehicles would be pooled once per rate
/// under one header.
fn select_frame_rate(
    rate: Option<f64>,
    name: &str,
    scenes: &mut Vec<Scene>,
    observed: Option<&mut Vec<Scene>>,
) -> anyhow::Result<()> {
    let rates = frame_rates(scenes);
    let list = list_rates(&rates);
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

/// Which tracks are scored, in which folds, with which suite settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scoring {
    /// Which trajectories are scored.
    pub filter: EpisodeFilter,
    /// Folds by trajectory or by sequence.
    pub split: SplitKind,
    /// Number of folds.
    pub folds: usize,
    /// Seed of the fold assignment (the same as training's).
    pub fold_seed: u64,
    /// Score only this fold (a checkpoint's held-out fold).
    pub only_fold: Option<usize>,
    /// Score only the tracks of scenes with a road map (KITTI's sequences with a map; every
    /// synthetic scene has one): where a static layer can matter at all. Folds are assigned
    /// before this selection, so they stay the same vehicles.
    pub mapped_only: bool,
    /// Protocol, K, bootstrap.
    pub suite: SuiteConfig,
}

impl Scoring {
    /// `infer eval`'s defaults under `protocol`: the paper's filter, five folds by trajectory
    /// with fold seed 0, every fold and scene, the suite's own defaults.
    pub fn new(protocol: infer_eval::Protocol) -> Self {
        Self {
            filter: EpisodeFilter::PAPER,
            split: SplitKind::Trajectories,
            folds: 5,
            fold_seed: 0,
            only_fold: None,
            mapped_only: false,
            suite: SuiteConfig::new(protocol),
        }
    }

    /// The episodes scored on `loaded` and their folds (carried from its fold reference when
    /// the scenes were shifted to another domain), restricted to the one fold if asked.
    pub fn episodes(&self, loaded: &LoadedScenes) -> anyhow::Result<(Vec<Episode>, Vec<usize>)> {
        let (scenes, fold_reference) = (&loaded.scenes, loaded.fold_reference.as_deref());
        let episodes = select_episodes(scenes, &self.filter, &GridSpec::PAPER);
        // Sequence-wise folds depend only on the sequences, which no domain shift changes.
        let folds = match fold_reference.filter(|_| self.split == SplitKind::Trajectories) {
            Some(reference) => {
                let ref_episodes = select_episodes(reference, &self.filter, &GridSpec::PAPER);
                let ref_folds = assign_folds(&ref_episodes, self.folds, self.split, self.fold_seed)?;
                carry_folds(reference, &ref_episodes, &ref_folds, scenes, &episodes, self.folds)
            }
            None => assign_folds(&episodes, self.folds, self.split, self.fold_seed)?,
        };
        if let Some(only) = self.only_fold {
            anyhow::ensure!(only < self.folds, "--only-fold {only} must be below --folds {}", self.folds);
        }
        // Both selections after the folds are assigned, so they stay the same vehicles.
        let keep = |e: &Episode, f: usize| {
            self.only_fold.is_none_or(|only| f == only) && (!self.mapped_only || loaded.is_mapped(e.scene))
        };
        Ok(episodes.into_iter().zip(folds).filter(|(e, f)| keep(e, *f)).unzip())
    }

    /// What the report says about the data: its name (with the fold), filter and folds.
    pub fn description(&self, dataset: &str) -> DataDescription {
        let mut dataset = dataset.to_string();
        if let Some(f) = self.only_fold {
            dataset += &format!(", fold {f} only");
        }
        if self.mapped_only {
            dataset += ", mapped scenes only";
        }
        DataDescription {
            dataset,
            filter: self.filter,
            split: self.split,
            folds: self.folds,
            fold_seed: self.fold_seed,
        }
    }

    /// Scores `predictor` on `loaded`, calling `progress` once per track.
    /// Returns the report and every track's results.
    pub fn score(
        &self,
        loaded: &LoadedScenes,
        predictor: &dyn Predictor,
        progress: &(dyn Fn() + Sync),
    ) -> anyhow::Result<(AdeReport, Vec<TrackResult>)> {
        let (episodes, folds) = self.episodes(loaded)?;
        let data = self.description(&loaded.name);
        let observed = loaded.observed.as_deref().unwrap_or(&loaded.scenes);
        Ok(evaluate_observed(predictor, &loaded.scenes, observed, &episodes, &folds, &data, &self.suite, progress)?)
    }
}

impl Scoring {
    /// Scores `a` and `b` on the same tracks of `loaded` and pairs them per track, calling
    /// `progress` once per track and model.
    pub fn compare(
        &self,
        loaded: &LoadedScenes,
        a: &dyn Predictor,
        b: &dyn Predictor,
        progress: &(dyn Fn() + Sync),
    ) -> anyhow::Result<PairedComparison> {
        let (episodes, _) = self.episodes(loaded)?;
        let data = self.description(&loaded.name);
        let observed = loaded.observed.as_deref().unwrap_or(&loaded.scenes);
        Ok(infer_eval::compare(a, b, &loaded.scenes, observed, &episodes, &data.dataset, &self.suite, progress)?)
    }

    /// The number of tracks [`Scoring::score`] scores on `loaded` (for progress bars).
    pub fn tracks(&self, loaded: &LoadedScenes) -> anyhow::Result<usize> {
        Ok(self.episodes(loaded)?.0.len())
    }
}

/// Declares the baselines from one table: each line is a variant, its name, what it is, and
/// how its predictor is made. The enum, its list, names, help lines and predictors all come from
/// the table, so adding a baseline is its file in `eval/src/baselines/` and one line here.
macro_rules! baselines {
    ($($variant:ident = $name:literal, $about:literal, $make:expr;)+) => {
        /// A baseline predictor (serialised, and named on every command line, by its name).
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
        pub enum Baseline {
            $(#[doc = $about] #[serde(rename = $name)] $variant,)+
        }

        impl Named for Baseline {
            const ALL: &'static [Self] = &[$(Baseline::$variant),+];
            fn name(self) -> &'static str {
                match self { $(Baseline::$variant => $name,)+ }
            }
            fn about(self) -> &'static str {
                match self { $(Baseline::$variant => $about,)+ }
            }
        }

        impl Baseline {
            /// The predictor, with its default settings.
            pub fn predictor(self) -> Box<dyn Predictor> {
                match self { $(Baseline::$variant => Box::new($make),)+ }
            }
        }
    };
}

// The registry of baselines, in the order tables list them.
baselines! {
    Cv = "cv", "Constant velocity from the last 0.5 s.", ConstantVelocity::default();
    Ctrv = "ctrv", "Constant turn rate and velocity.", ConstantTurnRate::default();
    Kalman = "kalman", "Constant velocity from a Kalman filter over the whole observed track (smoothed velocity).", KalmanFilter::default();
    Stationary = "stationary", "The target stays at its last observed world position (drawn in each future view).", Stationary;
    Markov = "markov", "Grid Bayes filter with a constant-velocity motion model (the paper's Markov baseline).", MarkovFilter::default();
    Frozen = "frozen", "The copy solution: the target stays in its last observed cell of each future view (a diagnostic: a network that copies its input scores this).", Frozen;
}

impl Baseline {
    /// Every baseline, in the table's order.
    pub const ALL: &'static [Baseline] = <Baseline as Named>::ALL;

    /// Its name on the command line and in reports.
    pub fn name(self) -> &'static str {
        Named::name(self)
    }

    /// Every baseline's name, comma-separated (for messages and help).
    pub fn names() -> String {
        <Self as Named>::names()
    }

    /// The baseline called `name`, if one is.
    pub fn named(name: &str) -> Option<Self> {
        <Self as Named>::named(name)
    }
}

/// A predictor named without a file: a baseline, or a network architecture (whose weights a
/// checkpoint holds): what `--predictor` takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PredictorName {
    /// A baseline.
    Baseline(Baseline),
    /// A network of this architecture, from a checkpoint.
    Network(Architecture),
}

impl PredictorName {
    /// Every predictor name: the baselines, then the architectures.
    pub fn all() -> Vec<Self> {
        let baselines = Baseline::ALL.iter().map(|b| PredictorName::Baseline(*b));
        baselines.chain(<Architecture as Named>::ALL.iter().map(|a| PredictorName::Network(*a))).collect()
    }

    /// Its spelling.
    pub fn name(self) -> &'static str {
        match self {
            PredictorName::Baseline(b) => Named::name(b),
            PredictorName::Network(a) => Named::name(a),
        }
    }

    /// One line for help texts.
    pub fn about(self) -> &'static str {
        match self {
            PredictorName::Baseline(b) => b.about(),
            PredictorName::Network(a) => a.about(),
        }
    }

    /// The predictor spelled `name`, if one is.
    pub fn named(name: &str) -> Option<Self> {
        Self::all().into_iter().find(|p| p.name() == name)
    }

    /// The name of a model spec's predictor: its baseline, or the architecture of a
    /// checkpoint (`arch`); `None` for a predictions file.
    pub fn of(spec: &ModelSpec, arch: Option<Architecture>) -> Option<Self> {
        match (spec, arch) {
            (ModelSpec::Baseline(b), _) => Some(PredictorName::Baseline(*b)),
            (ModelSpec::Checkpoint(_), Some(a)) => Some(PredictorName::Network(a)),
            _ => None,
        }
    }
}

/// A model, named the one way every command names one.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelSpec {
    /// A baseline.
    Baseline(Baseline),
    /// A checkpoint folder; the architecture is read from its `config.json`. A folder with
    /// `ensemble.json` instead is an ensemble of checkpoints ([`infer_model::ensemble`]),
    /// optionally blended with a baseline, named and scored as one network.
    Checkpoint(PathBuf),
    /// Predictions made elsewhere (`.json` / `.csv`, the formats of `infer_eval::external`).
    Predictions(PathBuf),
}

/// How a network is run.
#[derive(Clone, Debug)]
pub struct NetworkOptions {
    /// Refine the argmax below the cell size, on top of the checkpoint's own decoding.
    pub refine: bool,
    /// Trajectory hypotheses (at least one).
    pub rollouts: usize,

    /// Compute device.
    pub device: burn::tensor::Device,
}

impl Default for NetworkOptions {
    fn default() -> Self {
        Self { refine: false, rollouts: 5, device: burn::tensor::Device::flex() }
    }
}

/// One scoring job: a model, the scenes and how they are scored. `infer eval` is this request
/// made from its arguments, and a sweep hands one per cell to a worker process serialised
/// (`crate::worker`), so what a sweep asks is checked by the compiler, not spelled as flags.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalRequest {
    /// The model.
    pub model: ModelSpec,
    /// The architecture the caller named for a checkpoint (checked against the checkpoint's
    /// own); `None` takes what the checkpoint holds.
    pub architecture: Option<Architecture>,
    /// The scenes and what is done to them.
    pub data: TestData,
    /// Which tracks are scored and how.
    pub scoring: Scoring,
    /// Networks: refine each argmax below the cell size.
    pub refine: bool,
    /// Networks: trajectory hypotheses (at least one).
    pub rollouts: usize,
}

impl EvalRequest {
    /// `model` on `data`, scored as `scoring` says, networks decoded with the defaults.
    pub fn new(model: ModelSpec, data: TestData, scoring: Scoring) -> Self {
        let net = NetworkOptions::default();
        Self { model, architecture: None, data, scoring, refine: net.refine, rollouts: net.rollouts }
    }

    /// How its networks run, on `device`.
    pub fn network_options(&self, device: burn::tensor::Device) -> NetworkOptions {
        NetworkOptions { refine: self.refine, rollouts: self.rollouts, device }
    }

    /// Loads the predictor, networks on `device`.
    pub fn predictor(&self, device: burn::tensor::Device) -> anyhow::Result<Box<dyn Predictor>> {
        anyhow::ensure!(self.rollouts >= 1, "rollouts must be at least 1");
        self.model.load(self.architecture, &self.network_options(device))
    }

    /// Loads the scenes, and checks that a predictions file predicts tracks of them.
    pub fn scenes(&self) -> anyhow::Result<LoadedScenes> {
        let loaded = self.data.load()?;
        if let ModelSpec::Predictions(path) = &self.model {
            infer_eval::external::ExternalPredictions::load(path)?.check_tracks(&loaded.scenes)?;
        }
        Ok(loaded)
    }

    /// The whole job: loads the model (networks on `device`) and the scenes and scores them,
    /// calling `progress` once per track. Returns the report and every track's results.
    pub fn run(
        &self,
        device: burn::tensor::Device,
        progress: &(dyn Fn() + Sync),
    ) -> anyhow::Result<(AdeReport, infer_eval::TrackResults)> {
        let predictor = self.predictor(device)?;
        let loaded = self.scenes()?;
        let (report, tracks) = self.scoring.score(&loaded, predictor.as_ref(), progress)?;
        let tracks = self.track_results(&report, tracks);
        Ok((report, tracks))
    }

    /// The per-track results of a run, with what scored them.
    pub fn track_results(&self, report: &AdeReport, tracks: Vec<TrackResult>) -> infer_eval::TrackResults {
        infer_eval::TrackResults {
            predictor: report.predictor.clone(),
            horizons_s: self.scoring.suite.horizons_s.clone(),
            tracks,
        }
    }
}

impl ModelSpec {
    /// Reads a model name: a baseline (`cv`, `ctrv`, `markov`, `frozen`), a `.json` / `.csv`
    /// predictions file, or a checkpoint folder (one with `config.json`).
    pub fn parse(spec: &str) -> anyhow::Result<Self> {
        if let Some(b) = Baseline::named(spec) {
            return Ok(ModelSpec::Baseline(b));
        }
        let path = PathBuf::from(spec);
        if path.is_file() && matches!(path.extension().and_then(|e| e.to_str()), Some("json" | "csv")) {
            return Ok(ModelSpec::Predictions(path));
        }
        anyhow::ensure!(
            path.join("config.json").exists() || infer_model::ensemble::is_ensemble(&path),
            "model {spec:?}: neither a baseline ({}), a checkpoint folder with config.json (or an ensemble's, with ensemble.json), nor a predictions file (.json or .csv)",
            Baseline::names()
        );
        Ok(ModelSpec::Checkpoint(path))
    }

    /// The architecture a checkpoint holds (read from its config), `None` for the others.
    pub fn architecture(&self) -> anyhow::Result<Option<Architecture>> {
        match self {
            ModelSpec::Checkpoint(dir) => Ok(Some(network_config(dir)?.model.net.architecture)),
            _ => Ok(None),
        }
    }

    /// Loads the predictor. A checkpoint is checked against `expect` (an architecture the
    /// caller named) and decoded the way its maps were trained for.
    pub fn load(&self, expect: Option<Architecture>, net: &NetworkOptions) -> anyhow::Result<Box<dyn Predictor>> {
        match self {
            ModelSpec::Baseline(b) => Ok(b.predictor()),
            ModelSpec::Predictions(path) => {
                let p = infer_eval::external::ExternalPredictions::load(path)?;
                anyhow::ensure!(!p.is_empty(), "{}: no tracks", path.display());
                Ok(Box::new(p))
            }
            ModelSpec::Checkpoint(dir) if infer_model::ensemble::is_ensemble(dir) => {
                let (cfg, members) =
                    infer_model::ensemble::load(dir).with_context(|| format!("loading {}", dir.display()))?;
                let members = members.iter().map(|m| load_network(m, expect, net)).collect::<anyhow::Result<_>>()?;
                let averaged: Box<dyn Predictor> = Box::new(infer_eval::Averaged::new(members, cfg.mirror_average));
                let Some(blend) = cfg.blend else { return Ok(averaged) };
                let file = dir.join(infer_model::ensemble::FILE);
                let baseline = Baseline::named(&blend.baseline).with_context(|| {
                    format!(
                        "{}: key \"blend.baseline\": {:?} is none of the baselines ({})",
                        file.display(),
                        blend.baseline,
                        Baseline::names()
                    )
                })?;
                let blended = infer_eval::Blended::new(averaged, baseline.predictor(), blend.weights_per_s)
                    .with_context(|| file.display().to_string())?;
                Ok(Box::new(blended))
            }
            ModelSpec::Checkpoint(dir) => load_network(dir, expect, net),
        }
    }

    /// The fold a checkpoint was trained without, when it was trained on `folds` folds (the
    /// tracks it may be scored on without seeing its training data); `None` otherwise.
    pub fn held_out_fold(&self, folds: usize) -> anyhow::Result<Option<usize>> {
        let ModelSpec::Checkpoint(dir) = self else { return Ok(None) };
        let cfg = network_config(dir)?;
        Ok(cfg.data.and_then(|d| d.test_fold.filter(|_| d.folds == folds)))
    }

    /// How reports name it: the baseline's name, the checkpoint's or file's path.
    pub fn label(&self) -> String {
        match self {
            ModelSpec::Baseline(b) => b.name().to_string(),
            ModelSpec::Checkpoint(p) | ModelSpec::Predictions(p) => p.display().to_string(),
        }
    }
}

/// The training config of a checkpoint folder, or of an ensemble's first member (whose data
/// split every member shares, and whose architecture names the ensemble).
pub fn network_config(dir: &Path) -> anyhow::Result<infer_model::TrainingConfig> {
    let cfg = if infer_model::ensemble::is_ensemble(dir) {
        infer_model::ensemble::first_member_config(dir)
    } else {
        infer_model::checkpoint::load_config(dir)
    };
    cfg.with_context(|| format!("reading {}", dir.display()))
}

/// One network checkpoint as a predictor, checked against `expect` (an architecture the caller
/// named) and decoded the way its maps were trained for.
fn load_network(dir: &Path, expect: Option<Architecture>, net: &NetworkOptions) -> anyhow::Result<Box<dyn Predictor>> {
    let (cfg, network) =
        infer_model::checkpoint::load_net(dir, &net.device).with_context(|| format!("loading {}", dir.display()))?;
    let arch = cfg.model.net.architecture;
    if let Some(wanted) = expect {
        anyhow::ensure!(
            arch == wanted,
            "{}: the checkpoint holds {}, not {}",
            dir.display(),
            arch.name(),
            wanted.name()
        );
    }
    let base = infer_model::Decoding::for_model(&cfg.model);
    let decoding = infer_model::Decoding { refine: base.refine || net.refine, rollouts: net.rollouts.max(1), ..base };
    Ok(Box::new(infer_model::InferPredictor::new(network, cfg.model, decoding, net.device.clone())))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::convoy;
    use infer_eval::Protocol;
    use infer_sim::{Polygon, VectorLayer};
    use nalgebra::Point2;

    /// `n` cars 4 m apart at 10 m/s, 7 s at `fps`, on a 200 m square of road.
    fn scene(name: &str, fps: f64, n: u32) -> Scene {
        let mut s = convoy(name, fps, 7.0, n, 4.0);
        s.map = vec![MapLayer::Vector(VectorLayer {
            channel: StaticChannel::Road,
            polygons: vec![Polygon {
                vertices: [(-100.0, -100.0), (100.0, -100.0), (100.0, 100.0), (-100.0, 100.0)]
                    .map(|(x, y)| Point2::new(x, y))
                    .to_vec(),
            }],
            polylines: vec![],
        })];
        s
    }

    fn scoring(folds: usize, only_fold: Option<usize>) -> Scoring {
        let mut suite = SuiteConfig::new(Protocol::Strict);
        suite.bootstrap = 20;
        Scoring {
            filter: EpisodeFilter::PAPER,
            split: SplitKind::Trajectories,
            folds,
            fold_seed: 0,
            only_fold,
            mapped_only: false,
            suite,
        }
    }

    fn test_data() -> TestData {
        TestData::new(DataSource::Synthetic("unused".into()))
    }

    #[test]
    fn a_dataset_of_several_rates_is_refused_unless_one_is_named() {
        let scenes = vec![scene("a", 10.0, 1), scene("b", 12.5, 1)];
        let e = test_data().apply(scenes.clone(), "mix".into(), None).unwrap_err().to_string();
        assert!(e.contains("10, 12.5 Hz") && e.contains("--frame-rate"), "{e}");
        let picked =
            TestData { frame_rate: Some(12.5), ..test_data() }.apply(scenes.clone(), "mix".into(), None).unwrap();
        assert_eq!(picked.scenes.len(), 1);
        assert_eq!(picked.scenes[0].frame_rate, 12.5);
        let e = TestData { frame_rate: Some(5.0), ..test_data() }.apply(scenes, "mix".into(), None).unwrap_err();
        assert!(e.to_string().contains("--frame-rate 5: mix has scenes at 10, 12.5 Hz"), "{e}");
    }

    #[test]
    fn transforms_apply_to_the_observed_copy_and_name_themselves() {
        let s = vec![scene("a", 10.0, 2)];
        let t = TestData { mirror: true, drop: vec![StaticChannel::Road], ..test_data() };
        let l = t.apply(s.clone(), "d".into(), Some(s.clone())).unwrap();
        assert_eq!(l.name, "d (mirrored) without road");
        let y = |v: &[Scene]| v[0].frames[0].agents[1].position.y;
        assert_eq!(y(&l.scenes), -4.0, "mirrored across the ego's x axis");
        assert_eq!(y(l.observed.as_ref().unwrap()), -4.0, "the observed copy too");
        assert!(l.scenes[0].map.is_empty() && l.observed.as_ref().unwrap()[0].map.is_empty());
        let e = TestData { position_noise_m: -1.0, ..test_data() }.apply(s, "d".into(), None).unwrap_err();
        assert!(e.to_string().contains("--position-noise"), "{e}");
    }

    #[test]
    fn a_domain_shift_keeps_each_vehicle_in_its_fold() {
        let s: Vec<Scene> = (0..4).map(|i| scene(&format!("s{i}"), 10.0, 3)).collect();
        let plain = test_data().apply(s.clone(), "d".into(), None).unwrap();
        let shifted =
            TestData { domains: vec!["5hz".parse().unwrap()], ..test_data() }.apply(s, "d".into(), None).unwrap();
        assert_eq!(shifted.name, "d as 5hz");
        assert!(shifted.fold_reference.is_some());
        let key = |l: &LoadedScenes, e: &Episode| (l.scenes[e.scene].provenance.sequence.clone(), e.voi);
        for fold in 0..3 {
            let sc = scoring(3, Some(fold));
            let mut a: Vec<_> = sc.episodes(&plain).unwrap().0.iter().map(|e| key(&plain, e)).collect();
            let mut b: Vec<_> = sc.episodes(&shifted).unwrap().0.iter().map(|e| key(&shifted, e)).collect();
            a.sort();
            b.sort();
            assert!(!a.is_empty());
            assert_eq!(a, b, "fold {fold}: the same vehicles at 10 and 5 Hz");
        }
        let e = scoring(3, Some(3)).episodes(&plain).unwrap_err().to_string();
        assert!(e.contains("--only-fold 3 must be below --folds 3"), "{e}");
    }

    #[test]
    fn mapped_only_keeps_the_mapped_scenes_tracks_in_their_folds_whatever_is_dropped() {
        let mut s: Vec<Scene> = (0..4).map(|i| scene(&format!("s{i}"), 10.0, 3)).collect();
        s[1].map.clear();
        s[3].map.clear();
        let all = scoring(3, None).episodes(&test_data().apply(s.clone(), "d".into(), None).unwrap()).unwrap();
        let mapped = Scoring { mapped_only: true, ..scoring(3, None) };
        let expected: Vec<(usize, usize)> =
            all.0.iter().zip(&all.1).filter(|(e, _)| e.scene % 2 == 0).map(|(e, f)| (e.scene, *f)).collect();
        assert!(!expected.is_empty() && expected.len() < all.0.len());
        for drop in [vec![], vec![StaticChannel::Road]] {
            let l = TestData { drop, ..test_data() }.apply(s.clone(), "d".into(), None).unwrap();
            let (episodes, folds) = mapped.episodes(&l).unwrap();
            let got: Vec<(usize, usize)> = episodes.iter().map(|e| e.scene).zip(folds).collect();
            assert_eq!(got, expected, "the mapped scenes' tracks, each in the fold it has without the selection");
        }
        assert_eq!(mapped.description("d").dataset, "d, mapped scenes only");
    }

    #[test]
    fn scoring_constant_velocity_on_constant_motion_is_exact_and_compares_with_itself() {
        let l = test_data().apply(vec![scene("a", 10.0, 2)], "d".into(), None).unwrap();
        let sc = scoring(1, Some(0));
        assert_eq!(sc.tracks(&l).unwrap(), 2);
        let cv = Baseline::Cv.predictor();
        let (report, tracks) = sc.score(&l, cv.as_ref(), &|| {}).unwrap();
        assert_eq!(tracks.len(), 2);
        assert_eq!(report.dataset, "d, fold 0 only");
        assert!(report.horizons.iter().all(|h| h.ade.mean < 1e-9), "{:?}", report.horizons);
        let frozen = Baseline::Frozen.predictor();
        let cmp = sc.compare(&l, cv.as_ref(), frozen.as_ref(), &|| {}).unwrap();
        assert!(cmp.rows.iter().all(|r| r.wins_a == 2 && r.difference.ci_high < 0.0), "{:?}", cmp.rows);
    }

    #[test]
    fn models_are_named_one_way() {
        for &b in Baseline::ALL {
            assert_eq!(ModelSpec::parse(b.name()).unwrap(), ModelSpec::Baseline(b));
            assert_eq!(b.predictor().name(), b.name());
        }
        let dir = tempfile::tempdir().unwrap();
        let e = ModelSpec::parse(dir.path().to_str().unwrap()).unwrap_err().to_string();
        assert!(e.contains("neither a baseline") && e.contains("checkpoint folder with config.json"), "{e}");
        let csv = dir.path().join("p.csv");
        std::fs::write(&csv, "").unwrap();
        assert_eq!(ModelSpec::parse(csv.to_str().unwrap()).unwrap(), ModelSpec::Predictions(csv.clone()));
        assert_eq!(ModelSpec::Baseline(Baseline::Cv).held_out_fold(5).unwrap(), None);
        assert_eq!(ModelSpec::Baseline(Baseline::Markov).label(), "markov");
    }
}
