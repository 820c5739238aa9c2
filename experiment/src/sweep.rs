//! Sweeps: every model on every test set under every perturbation, one scoring worker per cell
//! (an [`EvalRequest`] in a [`WorkerRequest`]) run through an [`Executor`] (local processes or
//! Ray tasks), each cell cached by the hash of what it depends on (the worker binary, the
//! cell's request, the data's and the checkpoint's content), so a rerun computes only what changed. Writes
//! `results.json` and `results.md` with ADE per horizon, 95% intervals and N for every cell,
//! and a transfer matrix of training domain against test data.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};

pub use crate::cells::{Cell, CellHorizon, CellResult, CellTrack, StepCurve};
use infer_eval::transfer::Domain;
use infer_eval::{EpisodeFilter, Protocol, SplitKind, SuiteConfig};
use infer_exec::{Event, Executor, TaskFailure};
use infer_sim::StaticChannel;
use infer_sim::synth::shard::{sha256_hex, write_atomic};

use crate::evaluation::{DataSource, EvalRequest, ModelSpec, Observation, Scoring, TestData};
use crate::worker::{Job, WorkerRequest};

/// A sweep file.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// Name of the sweep.
    pub name: String,
    /// `paper` or `strict`.
    #[serde(default = "paper")]
    pub protocol: String,
    /// `paper` or `loose`.
    #[serde(default = "paper")]
    pub filter: String,
    /// Folds.
    #[serde(default = "five")]
    pub folds: usize,
    /// `trajectories` (the paper's split) or `sequences` (each sequence in one fold: the
    /// held-out fold is unseen streets); a checkpoint must be scored with the split it was
    /// trained with.
    #[serde(default = "trajectories")]
    pub split: String,
    /// Score only this fold (a checkpoint's held-out fold).
    pub only_fold: Option<usize>,
    /// Seed of the fold assignment of every cell.
    #[serde(default)]
    pub fold_seed: u64,
    /// Seed of the bootstrap of every cell.
    #[serde(default)]
    pub bootstrap_seed: u64,
    /// Bootstrap resamples.
    #[serde(default = "bootstrap")]
    pub bootstrap: usize,
    /// KITTI folder for test sets with `data = "kitti"`.
    #[serde(default = "kitti_root")]
    pub kitti_root: String,
    /// Models.
    #[serde(rename = "model")]
    pub models: Vec<ModelEntry>,
    /// Test sets.
    #[serde(rename = "test_set")]
    pub test_sets: Vec<TestSet>,
    /// Perturbation axes.
    #[serde(default)]
    pub axes: Axes,
    /// Models compared with each other, paired on every setting both were scored on.
    #[serde(default, rename = "compare")]
    pub comparisons: Vec<crate::verdicts::Comparison>,
}

fn paper() -> String {
    "paper".into()
}
fn trajectories() -> String {
    "trajectories".into()
}
fn five() -> usize {
    5
}
fn bootstrap() -> usize {
    200
}
fn kitti_root() -> String {
    infer_eval::kitti::DEFAULT_ROOT.into()
}

/// A model of the sweep: a baseline or a checkpoint.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ModelEntry {
    /// Row label.
    pub name: String,
    /// `cv`, `ctrv`, `markov` or `frozen`.
    pub baseline: Option<String>,
    /// Checkpoint folder (config.json + model.bpk).
    pub checkpoint: Option<PathBuf>,
    /// One checkpoint per training seed of the same recipe, instead of `checkpoint`: each is
    /// scored on every cell, and the model's row is their average per track, with each seed's
    /// ADE beside it (the spread over seeds next to the bootstrap interval over tracks).
    #[serde(default)]
    pub checkpoints: Vec<PathBuf>,
    /// The domain it was trained on (`rht`, `lht`, `10hz`, or several words: `rht 10hz`): the
    /// transfer matrix's row label and the test setting its ratios are taken against.
    #[serde(default = "any_domain")]
    pub domain: String,
}

fn any_domain() -> String {
    "-".into()
}

/// A test set.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TestSet {
    /// Column label.
    pub name: String,
    /// `kitti` or a synthetic dataset folder.
    pub data: String,
    /// Score only the tracks of scenes with a road map (`infer eval --mapped-only`).
    #[serde(default)]
    pub mapped_only: bool,
}

/// Perturbation axes; every combination is a cell.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Axes {
    /// Traffic handedness to bring the test data to (`rht`, `lht`); empty = as is.
    #[serde(default)]
    pub handedness: Vec<String>,
    /// Test frame rates (`5`, `7.5`, `15`): scenes resampled to them; empty = as is.
    #[serde(default)]
    pub frame_rate_hz: Vec<f64>,
    /// Channel ablations: `all`, `no-road`, `no-lane`, `no-obstacles`; empty = `all`.
    #[serde(default)]
    pub channels: Vec<String>,
    /// What the predictor observes: `labels`, `detections` (KITTI's det_02_pointrcnn boxes),
    /// `noise-<metres>` (labels with that much position noise: a sensor noise level), or
    /// `detections+noise-<metres>`; empty = `labels`.
    #[serde(default)]
    pub inputs: Vec<String>,
}

/// What the predictor observes for one `axes.inputs` value: labels or detections, and the
/// position noise on them (metres).
fn observation_of(value: &str) -> anyhow::Result<(Observation, f64)> {
    let mut seen = (Observation::Labels, 0.0);
    for part in value.split('+') {
        if let Some(o) = <Observation as infer_sim::Named>::named(part) {
            // `labels` is the default: it never undoes a `detections` beside it.
            if o != Observation::Labels {
                seen.0 = o;
            }
        } else if let Some(m) = part.strip_prefix("noise-").and_then(|m| m.parse::<f64>().ok()).filter(|m| *m >= 0.0) {
            seen.1 = m;
        } else {
            bail!("`axes.inputs`: {value:?} is not labels, detections, noise-<metres> or detections+noise-<metres>");
        }
    }
    Ok(seen)
}

/// The layer a `axes.channels` value removes (`None` for `all`).
fn dropped_layer(channels: &str) -> anyhow::Result<Option<StaticChannel>> {
    if channels == "all" {
        return Ok(None);
    }
    match channels.strip_prefix("no-").and_then(<StaticChannel as infer_sim::Named>::named) {
        Some(layer) => Ok(Some(layer)),
        None => bail!("`axes.channels`: {channels:?} is not all, no-road, no-lane or no-obstacles"),
    }
}

/// How every cell of the sweep is scored (the test set adds whether only mapped scenes are).
fn scoring_of(sweep: &SweepFile) -> anyhow::Result<Scoring> {
    // Each key names a registry value; the message lists the registry's names.
    fn named<T: infer_sim::Named>(key: &str, value: &str) -> anyhow::Result<T> {
        T::named(value).with_context(|| format!("`{key}` = {value:?}: one of {}", T::names()))
    }
    let protocol = named::<Protocol>("protocol", &sweep.protocol)?;
    let mut scoring = Scoring::new(protocol);
    scoring.filter = named::<EpisodeFilter>("filter", &sweep.filter)?;
    scoring.split = named::<SplitKind>("split", &sweep.split)?;
    scoring.folds = sweep.folds;
    scoring.fold_seed = sweep.fold_seed;
    scoring.only_fold = sweep.only_fold;
    scoring.suite =
        SuiteConfig { bootstrap: sweep.bootstrap, seed: sweep.bootstrap_seed, ..SuiteConfig::new(protocol) };
    Ok(scoring)
}

impl SweepResults {
    /// The horizons every cell reports, seconds.
    pub fn horizons(&self) -> Vec<f64> {
        self.cells.first().map(|c| c.horizons.iter().map(|h| h.horizon_s).collect()).unwrap_or_default()
    }
}

/// `results.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SweepResults {
    /// Sweep name.
    pub name: String,
    /// Protocol of every cell.
    pub protocol: String,
    /// Cells.
    pub cells: Vec<CellResult>,
    /// Transfer matrix: top-1 ADE at the longest common horizon, rows = models with their
    /// training domain, columns = test domains grouped by test set.
    pub transfer_matrix: TransferMatrix,
    /// One paired verdict per question the cells answer (left-hand transfer, frame rate,
    /// channels), see [`crate::verdicts`].
    #[serde(default)]
    pub verdicts: Vec<crate::verdicts::Verdict>,
    /// Which model is best on each test set and setting, see [`crate::verdicts::standings`]
    /// (empty in results written before it was recorded).
    #[serde(default)]
    pub standings: Vec<crate::verdicts::Standing>,
    /// What the results were computed from, by which build, when (`None` in results written
    /// before it was recorded).
    #[serde(default)]
    pub meta: Option<SweepMeta>,
}

/// The provenance of a sweep's results: the report's header.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepMeta {
    /// Track filter: `paper` (at least 2 s observed and 4 s future) or `loose` (3 s in all).
    pub filter: String,
    /// Folds.
    pub folds: usize,
    /// What the folds split: `trajectories` or `sequences` (results written before it was
    /// recorded were all by trajectories).
    #[serde(default = "trajectories")]
    pub split: String,
    /// The one fold scored, if not all.
    pub only_fold: Option<usize>,
    /// Bootstrap resamples of every interval, and their seed.
    pub bootstrap: usize,
    /// Seed of the bootstrap.
    pub bootstrap_seed: u64,
    /// Each test set's name and folder (the KITTI folder for `data = "kitti"`).
    pub data: Vec<(String, String)>,
    /// The commit the binary was built from (`git rev-parse HEAD` at build time).
    pub commit: String,
    /// When the results were assembled, UTC, `YYYY-MM-DD HH:MM` (`SOURCE_DATE_EPOCH` when set).
    pub created_utc: String,
    /// The commit whose statistics computed the verdicts, standings and transfer matrix, when
    /// not the cells' own ([`Sweep::refresh`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub answered_by: Option<String>,
}

impl SweepMeta {
    /// The provenance of `sweep`'s results, made now, or at `SOURCE_DATE_EPOCH` where that is
    /// set (the reproducible-builds convention): then the same sweep gives the same bytes at any
    /// time, which comparisons of results files (local against Ray, a rerun) rely on.
    fn of(sweep: &SweepFile, base: &Path) -> anyhow::Result<Self> {
        let secs = creation_time(std::env::var("SOURCE_DATE_EPOCH").ok().as_deref())?;
        Ok(SweepMeta {
            filter: sweep.filter.clone(),
            folds: sweep.folds,
            split: sweep.split.clone(),
            only_fold: sweep.only_fold,
            bootstrap: sweep.bootstrap,
            bootstrap_seed: sweep.bootstrap_seed,
            data: sweep
                .test_sets
                .iter()
                .map(|t| (t.name.clone(), data_folder(t, sweep, base).display().to_string()))
                .collect(),
            commit: env!("INFER_COMMIT").to_string(),
            created_utc: utc_minute(secs),
            answered_by: None,
        })
    }

    /// One line for a page or table header.
    pub fn line(&self) -> String {
        let data: Vec<String> = self.data.iter().map(|(n, d)| format!("{n} = {d}")).collect();
        let folds = match self.only_fold {
            Some(f) => format!("fold {f} of {} by {}", self.folds, self.split),
            None => format!("all {} folds by {}", self.folds, self.split),
        };
        let answered = self.answered_by.as_ref().map_or(String::new(), |c| format!("; verdicts by commit {c}"));
        format!(
            "Data: {}; filter {}; {folds}; {} bootstrap resamples (seed {}); commit {}; made {} UTC{answered}.",
            data.join(", "),
            self.filter,
            self.bootstrap,
            self.bootstrap_seed,
            self.commit,
            self.created_utc
        )
    }
}

/// Seconds since 1970 of the results' creation: `source_date_epoch` (the variable's value) when
/// given, else now. A value that is not a count of seconds is an error naming the variable, not
/// a silent fall back to the clock.
fn creation_time(source_date_epoch: Option<&str>) -> anyhow::Result<u64> {
    match source_date_epoch {
        Some(v) => v.trim().parse().map_err(|_| {
            anyhow::anyhow!("SOURCE_DATE_EPOCH={v:?} is not a count of seconds since 1970 (unset it to use the clock)")
        }),
        None => Ok(std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs())),
    }
}

/// `YYYY-MM-DD HH:MM` of a UNIX time (proleptic Gregorian, UTC; Hinnant's days-to-civil).
fn utc_minute(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let (hour, minute) = (secs % 86_400 / 3600, secs % 3600 / 60);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02} {hour:02}:{minute:02}")
}

/// Models against test data at one horizon: does a model keep its accuracy away from the
/// domain it was trained on?
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TransferMatrix {
    /// Horizon of the entries, seconds: the longest every cell reaches.
    pub horizon_s: f64,
    /// One row per model, in the sweep's order.
    pub rows: Vec<MatrixRow>,
    /// Grouped by test set (the sweep's order), then the settings in the order the axes list them.
    pub columns: Vec<MatrixColumn>,
    /// `values[row][col]`, `None` where no cell exists.
    pub values: Vec<Vec<Option<MatrixEntry>>>,
}

/// A row of the transfer matrix.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MatrixRow {
    /// Model label.
    pub model: String,
    /// The domain it was trained on (`-` when not stated).
    pub train_domain: String,
}

/// A column of the transfer matrix.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MatrixColumn {
    /// Test-set label: the column's group.
    pub test_set: String,
    /// Handedness, rate and inputs the test data was brought to, space-separated
    /// (`as recorded` when unperturbed).
    pub setting: String,
}

/// One entry of the transfer matrix.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MatrixEntry {
    /// Mean top-1 ADE, metres.
    pub ade: f64,
    /// `ade` over the same row's ADE on its reference column of the same test set
    /// ([`TransferMatrix::reference_column`]: the model's own training domain, other settings
    /// alike). `None` where the row has no entry on that column.
    pub ratio: Option<f64>,
}

impl TransferMatrix {
    /// The reference column of `row` for column `col` (see [`MatrixEntry::ratio`]): among the
    /// columns of `col`'s test set whose setting names the row's training domain (every word of
    /// it that some column is set to: `rht`, or `rht 10hz`), the one that shares most of `col`'s
    /// other settings (so `lht 5hz` of an `rht` model is compared with `rht 5hz`, of an
    /// `rht 10hz` model with `rht 10hz`); the group's first column where none names it.
    pub fn reference_column(&self, row: usize, col: usize) -> usize {
        let group = &self.columns[col].test_set;
        let in_group: Vec<usize> = (0..self.columns.len()).filter(|&c| &self.columns[c].test_set == group).collect();
        let parts = |c: usize| self.columns[c].setting.split(' ').collect::<Vec<_>>();
        // The domain's words that some column of the group is set to (`rht 10hz` names both).
        let domain: Vec<&str> = self.rows[row]
            .train_domain
            .split_whitespace()
            .filter(|d| in_group.iter().any(|&c| parts(c).contains(d)))
            .collect();
        let shared = |c: usize| parts(c).iter().filter(|p| parts(col).contains(p)).count();
        let mut best: Option<(usize, usize)> = None;
        let own = |c: &&usize| !domain.is_empty() && domain.iter().all(|d| parts(**c).contains(d));
        for &c in in_group.iter().filter(own) {
            if best.is_none_or(|(_, s)| shared(c) > s) {
                best = Some((c, shared(c)));
            }
        }
        best.map_or(in_group[0], |(c, _)| c)
    }
}

/// A test set's folder: the KITTI folder for `data = "kitti"`, else the dataset folder, relative
/// paths taken from `base`.
fn data_folder(t: &TestSet, sweep: &SweepFile, base: &Path) -> PathBuf {
    let path = if t.data == "kitti" { &sweep.kitti_root } else { &t.data };
    if Path::new(path).is_absolute() { PathBuf::from(path) } else { base.join(path) }
}

/// One network (or baseline) of a model: what it is, the hash of its content, and which of the
/// model's seeds it is.
type Member = (ModelSpec, String, Option<usize>);

/// Every cell of the sweep with its scoring request and cache key; relative paths are
/// read from `base`, and `worker` (the binary that scores the cells) is part of every key.
pub fn plan(sweep: &SweepFile, base: &Path, worker: &Path) -> anyhow::Result<Vec<Cell>> {
    anyhow::ensure!(!sweep.models.is_empty(), "`model`: a sweep needs at least one [[model]]");
    anyhow::ensure!(sweep.bootstrap >= 1, "`bootstrap`: must be at least 1 (zero resamples give zero-width intervals)");
    anyhow::ensure!(!sweep.test_sets.is_empty(), "`test_set`: a sweep needs at least one [[test_set]]");
    let scoring = scoring_of(sweep)?;
    // Rows and columns are keyed by name: two models of one name would be averaged into one row.
    for (key, names) in [
        ("model", sweep.models.iter().map(|m| m.name.as_str()).collect::<Vec<_>>()),
        ("test_set", sweep.test_sets.iter().map(|t| t.name.as_str()).collect()),
    ] {
        for (i, name) in names.iter().enumerate() {
            if let Some(j) = names[..i].iter().position(|n| n == name) {
                bail!(
                    "`{key}`: entries {} and {} are both named {name:?}; every {key} needs its own name",
                    j + 1,
                    i + 1
                );
            }
        }
    }
    for r in &sweep.axes.frame_rate_hz {
        anyhow::ensure!(r.is_finite() && *r > 0.0, "`axes.frame_rate_hz`: {r} is not a positive frame rate in Hz");
    }
    let opt = |v: &[String]| if v.is_empty() { vec![None] } else { v.iter().cloned().map(Some).collect() };
    let rates: Vec<Option<String>> = if sweep.axes.frame_rate_hz.is_empty() {
        vec![None]
    } else {
        sweep.axes.frame_rate_hz.iter().map(|r| Some(format!("{}hz", infer_sim::synth::scenes::fmt_rate(*r)))).collect()
    };
    for h in &sweep.axes.handedness {
        anyhow::ensure!(h == "rht" || h == "lht", "`axes.handedness`: {h:?} is not rht or lht");
    }
    let channels = if sweep.axes.channels.is_empty() { vec!["all".to_string()] } else { sweep.axes.channels.clone() };
    for c in &channels {
        dropped_layer(c)?;
    }
    let inputs = if sweep.axes.inputs.is_empty() { vec!["labels".to_string()] } else { sweep.axes.inputs.clone() };
    let inputs: Vec<(String, (Observation, f64))> =
        inputs.into_iter().map(|v| observation_of(&v).map(|o| (v, o))).collect::<anyhow::Result<_>>()?;
    let build = build_hash(worker)?;
    // Each model and its content hash, checked before any test set.
    let models = sweep
        .models
        .iter()
        .map(|m| -> anyhow::Result<(&ModelEntry, Vec<Member>)> {
            let checkpoint = |c: &PathBuf| -> anyhow::Result<(ModelSpec, String)> {
                let dir = if c.is_absolute() { c.clone() } else { base.join(c) };
                // The checkpoint's (or an ensemble's members') typed config is read now, so an
                // unreadable one is an error naming the model before anything runs.
                crate::evaluation::network_config(&dir).with_context(|| format!("model {}", m.name))?;
                let mut bytes = Vec::new();
                for f in infer_model::ensemble::defining_files(&dir).with_context(|| format!("model {}", m.name))? {
                    bytes.extend(std::fs::read(&f).with_context(|| format!("model {}: {}", m.name, f.display()))?);
                }
                Ok((ModelSpec::Checkpoint(dir), sha256_hex(&bytes)))
            };
            let members = match (&m.baseline, &m.checkpoint, m.checkpoints.as_slice()) {
                (Some(b), None, []) => {
                    let baseline = crate::evaluation::Baseline::named(b).with_context(|| {
                        format!("model {}: baseline {b:?} is none of {}", m.name, crate::evaluation::Baseline::names())
                    })?;
                    vec![(ModelSpec::Baseline(baseline), b.clone(), None)]
                }
                (None, Some(c), []) => {
                    let (spec, hash) = checkpoint(c)?;
                    vec![(spec, hash, None)]
                }
                (None, None, seeds) if !seeds.is_empty() => {
                    let members: Vec<_> = seeds
                        .iter()
                        .enumerate()
                        .map(|(i, c)| checkpoint(c).map(|(spec, hash)| (spec, hash, Some(i))))
                        .collect::<anyhow::Result<_>>()?;
                    // The same weights twice would count one network as two seeds.
                    for (i, (_, hash, _)) in members.iter().enumerate() {
                        if let Some(j) = members[..i].iter().position(|(_, h, _)| h == hash) {
                            bail!(
                                "model {}: `checkpoints` {} and {} are the same network ({} and {})",
                                m.name,
                                j + 1,
                                i + 1,
                                seeds[j].display(),
                                seeds[i].display()
                            );
                        }
                    }
                    members
                }
                _ => bail!("model {}: give exactly one of `baseline`, `checkpoint` or `checkpoints`", m.name),
            };
            Ok((m, members))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    // Each test set's scenes and content hash, once (the KITTI folder is read whole).
    let test_sets = sweep
        .test_sets
        .iter()
        .map(|t| -> anyhow::Result<(&TestSet, DataSource, String)> {
            let dir = data_folder(t, sweep, base);
            Ok(if t.data == "kitti" {
                let hash =
                    tree_hash(&dir).with_context(|| format!("test set {}: hashing {}", t.name, dir.display()))?;
                // The raw drives too, as `infer eval --data kitti` reads the folder.
                (t, DataSource::Kitti { root: dir, raw_drives: true }, format!("kitti:{hash}"))
            } else {
                let manifest = std::fs::read(dir.join("manifest.json"))
                    .with_context(|| format!("test set {}: {} is not a dataset folder", t.name, dir.display()))?;
                (t, DataSource::Synthetic(dir), sha256_hex(&manifest))
            })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let domain = |d: &str| d.parse::<Domain>().map_err(anyhow::Error::msg);
    let mut cells = Vec::new();
    for (m, model, model_hash, seed) in
        models.iter().flat_map(|(m, members)| members.iter().map(move |(a, h, s)| (m, a, h, *s)))
    {
        for (t, source, data_hash) in &test_sets {
            for h in opt(&sweep.axes.handedness) {
                for r in &rates {
                    for (c, (input, seen)) in channels.iter().flat_map(|c| inputs.iter().map(move |i| (c, i))) {
                        let mut data = TestData::new(source.clone());
                        (data.observation, data.position_noise_m) = *seen;
                        data.domains = h.iter().chain(r).map(|d| domain(d)).collect::<anyhow::Result<_>>()?;
                        data.drop = dropped_layer(c)?.into_iter().collect();
                        let scoring = Scoring { mapped_only: t.mapped_only, ..scoring.clone() };
                        let request = EvalRequest::new(model.clone(), data, scoring);
                        let what = serde_json::to_string(&request).context("a path of the sweep is not UTF-8")?;
                        let key =
                            sha256_hex(format!("{build}|{model_hash}|{data_hash}|{what}").as_bytes())[..24].to_string();
                        cells.push(Cell {
                            model: m.name.clone(),
                            model_domain: m.domain.clone(),
                            test_set: t.name.clone(),
                            handedness: h.clone().unwrap_or_else(|| "as is".into()),
                            frame_rate: r.clone().unwrap_or_else(|| "as is".into()),
                            channels: c.clone(),
                            inputs: input.clone(),
                            seed,
                            request,
                            key,
                        });
                    }
                }
            }
        }
    }
    Ok(cells)
}

/// What a sweep run reports as it goes.
#[derive(Debug)]
pub enum SweepEvent<'a> {
    /// The cells are planned; `cached` of them are in the cache already.
    Planned {
        /// Cells in all.
        cells: usize,
        /// Of them, found in the cache.
        cached: usize,
    },
    /// The executor is up (its words).
    Ready(String),
    /// The executor reran a cell whose worker was killed (its words).
    Retry(String),
    /// A cell was scored.
    Scored(&'a Cell),
}

/// What a finished sweep wrote.
#[derive(Clone, Debug)]
pub struct SweepOutcome {
    /// `results.json`'s content.
    pub results: SweepResults,
    /// `results.md`'s content.
    pub markdown: String,
    /// Cells planned (one per seed of a model of several: more than the results' rows then).
    pub cells: usize,
    /// Cells scored in this run.
    pub computed: usize,
}

/// A sweep file and the folder its relative paths are read from.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// The parsed file.
    pub file: SweepFile,
    /// The folder relative paths in it are taken from (the file's own).
    pub base: PathBuf,
}

impl Sweep {
    /// Reads a sweep file (TOML); errors name the file and the key.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let file: SweepFile = toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {}", path.display(), e))?;
        Ok(Sweep { file, base: path.parent().unwrap_or(Path::new(".")).to_path_buf() })
    }

    /// Scores every cell not in `out/cache` (every cell with `recompute`) by running a `worker`
    /// process on its request through `executor`, then writes `out/results.json` and `out/results.md`. A
    /// failed cell stops the sweep with an error naming the cell, its arguments and the
    /// worker's stderr; the cells finished before it stay cached.
    pub fn run(
        &self,
        out: &Path,
        worker: &Path,
        executor: &Executor,
        recompute: bool,
        on_event: &mut dyn FnMut(SweepEvent),
    ) -> anyhow::Result<SweepOutcome> {
        let cells = plan(&self.file, &self.base, worker)?;
        let _lock = crate::lock::FolderLock::acquire(out, "infer sweep")?;
        let cache = out.join("cache");
        std::fs::create_dir_all(&cache).with_context(|| format!("creating {}", cache.display()))?;
        let cached_file = |c: &Cell| cache.join(format!("{}.json", c.key));
        let tmp_of = |c: &Cell| cache.join(format!("{}.json.tmp", c.key));
        // Each cell's per-track results beside its report (the paired verdicts read them).
        let tracks_file = |c: &Cell| cache.join(format!("{}.tracks.json", c.key));
        let tracks_tmp = |c: &Cell| cache.join(format!("{}.tracks.tmp.json", c.key));
        let todo: Vec<&Cell> =
            cells.iter().filter(|c| recompute || !cached_file(c).exists() || !tracks_file(c).exists()).collect();
        on_event(SweepEvent::Planned { cells: cells.len(), cached: cells.len() - todo.len() });
        let tasks = todo
            .iter()
            .map(|c| {
                WorkerRequest::new(Job::Eval { request: c.request.clone(), report: tmp_of(c), tracks: tracks_tmp(c) })
                    .task(worker)
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let result = executor.run(&tasks, &mut |event| {
            match event {
                Event::Ready(what) => on_event(SweepEvent::Ready(what)),
                Event::Retry(what) => on_event(SweepEvent::Retry(what)),
                Event::Done(k) => {
                    let c = todo[k];
                    std::fs::rename(tracks_tmp(c), tracks_file(c))
                        .with_context(|| format!("keeping cell {}'s tracks", c.key))?;
                    std::fs::rename(tmp_of(c), cached_file(c))
                        .with_context(|| format!("keeping cell {}'s report", c.key))?;
                    on_event(SweepEvent::Scored(c));
                }
                Event::Line(..) => {}
            }
            Ok(())
        });
        if let Err(e) = result {
            for c in &todo {
                let _ = std::fs::remove_file(tmp_of(c));
                let _ = std::fs::remove_file(tracks_tmp(c));
            }
            let Some(f) = e.downcast_ref::<TaskFailure>() else { return Err(e) };
            let c = todo[f.task];
            bail!(
                "cell {} on {} ({}, {}, {}) failed ({}): {}\n{}",
                c.model,
                c.test_set,
                c.handedness,
                c.frame_rate,
                c.channels,
                f.exit,
                c.request.model.label(),
                f.stderr.trim_end()
            );
        }
        let computed: std::collections::HashSet<&str> = todo.iter().map(|c| c.key.as_str()).collect();
        let mut results = Vec::new();
        for c in &cells {
            let path = cached_file(c);
            let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
            let report: infer_eval::AdeReport =
                serde_json::from_str(&text).with_context(|| format!("reading {} (an ADE report)", path.display()))?;
            let mut result = CellResult::from_report(c.clone(), !computed.contains(c.key.as_str()), report);
            let path = tracks_file(c);
            let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
            let tracks: infer_eval::TrackResults = serde_json::from_str(&text)
                .with_context(|| format!("reading {} (per-track results)", path.display()))?;
            result.step_curve = StepCurve::of(&tracks.tracks);
            result.tracks = tracks.tracks.into_iter().map(CellTrack::from).collect();
            results.push(result);
        }
        let results = average_seeds(results, self.file.bootstrap, self.file.bootstrap_seed)?;
        let matrix = transfer_matrix(&results);
        let mut results = SweepResults {
            name: self.file.name.clone(),
            protocol: self.file.protocol.clone(),
            cells: results,
            transfer_matrix: matrix,
            verdicts: Vec::new(),
            standings: Vec::new(),
            meta: Some(SweepMeta::of(&self.file, &self.base)?),
        };
        self.answer(&mut results)?;
        let markdown = write_results(&results, out)?;
        Ok(SweepOutcome { results, markdown, cells: cells.len(), computed: todo.len() })
    }

    /// The standings and verdicts of `results`' cells (the sweep's comparisons included), by
    /// this build's statistics.
    fn answer(&self, results: &mut SweepResults) -> anyhow::Result<()> {
        let (bootstrap, seed) = (self.file.bootstrap, self.file.bootstrap_seed);
        results.standings = crate::verdicts::standings(&results.cells, bootstrap, seed);
        results.verdicts = crate::verdicts::verdicts(&results.cells, bootstrap, seed);
        results.verdicts.extend(crate::verdicts::comparisons(&results.cells, &self.file.comparisons, bootstrap, seed)?);
        Ok(())
    }

    /// Recomputes the transfer matrix, standings and verdicts of this sweep's `results` (a
    /// `results.json` it wrote, maybe with an older build) from the per-track results its cells
    /// keep, without scoring anything, and writes `out/results.json` and `out/results.md`: how
    /// committed results take up a change to the statistics (intervals resampling sequences)
    /// without their models and data being scored again. The cells are kept as they were, with
    /// their provenance; `meta.answered_by` records this build.
    pub fn refresh(&self, results: &Path, out: &Path) -> anyhow::Result<SweepOutcome> {
        let text = std::fs::read_to_string(results).with_context(|| format!("reading {}", results.display()))?;
        let mut r: SweepResults = serde_json::from_str(&text)
            .with_context(|| format!("{}: not the results.json of `infer sweep`", results.display()))?;
        anyhow::ensure!(
            r.name == self.file.name,
            "{}: the results of sweep {:?}, not of this sweep file ({:?})",
            results.display(),
            r.name,
            self.file.name
        );
        anyhow::ensure!(
            r.cells.iter().all(|c| !c.tracks.is_empty() || c.horizons.iter().all(|h| h.n == 0)),
            "{}: its cells keep no per-track results (written before they were recorded); rerun the sweep",
            results.display()
        );
        r.transfer_matrix = transfer_matrix(&r.cells);
        self.answer(&mut r)?;
        if let Some(meta) = r.meta.as_mut() {
            meta.answered_by = Some(env!("INFER_COMMIT").to_string());
        }
        let markdown = write_results(&r, out)?;
        let cells = r.cells.len();
        Ok(SweepOutcome { results: r, markdown, cells, computed: 0 })
    }
}

/// Writes `out/results.json` and `out/results.md`; returns the Markdown.
fn write_results(results: &SweepResults, out: &Path) -> anyhow::Result<String> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let json = serde_json::to_string_pretty(results).context("serialising the results")?;
    write_atomic(&out.join("results.json"), json.as_bytes())?;
    let markdown = to_markdown(results);
    write_atomic(&out.join("results.md"), markdown.as_bytes())?;
    Ok(markdown)
}

/// One result per model and setting, in the planned order: the cells of a model's seeds
/// (`checkpoints`) become their average.
fn average_seeds(results: Vec<CellResult>, bootstrap: usize, seed: u64) -> anyhow::Result<Vec<CellResult>> {
    let mut groups: Vec<Vec<CellResult>> = Vec::new();
    for r in results {
        let same = |g: &Vec<CellResult>| {
            g[0].cell.seed.is_some() && g[0].cell.model == r.cell.model && g[0].cell.labels() == r.cell.labels()
        };
        match groups.iter_mut().find(|g| r.cell.seed.is_some() && same(g)) {
            Some(g) => g.push(r),
            None => groups.push(vec![r]),
        }
    }
    groups
        .into_iter()
        .map(|g| {
            if g[0].cell.seed.is_none() { Ok(g.into_iter().next().unwrap()) } else { seed_average(g, bootstrap, seed) }
        })
        .collect()
}

/// The seeds of one model on one setting as one result: each track's ADE is its mean over the
/// seeds, so the interval is over tracks of the seed-averaged errors and the paired verdicts
/// compare seed averages; each seed's own ADE stays beside it.
fn seed_average(members: Vec<CellResult>, bootstrap: usize, seed: u64) -> anyhow::Result<CellResult> {
    use rand::SeedableRng;
    let first = &members[0];
    let track_key = |t: &CellTrack| (t.sequence.clone(), t.vehicle, (t.start_s * 1e6).round() as i64);
    for m in &members[1..] {
        anyhow::ensure!(
            m.tracks.len() == first.tracks.len()
                && m.tracks.iter().map(track_key).eq(first.tracks.iter().map(track_key)),
            "model {}: seed {} scored other tracks than seed 0 on {} ({}, {}, {}): the seeds' checkpoints must share their folds",
            first.cell.model,
            m.cell.seed.unwrap_or(0),
            first.cell.test_set,
            first.cell.handedness,
            first.cell.frame_rate,
            first.cell.channels
        );
    }
    let n = members.len() as f64;
    let tracks: Vec<CellTrack> = first
        .tracks
        .iter()
        .enumerate()
        .map(|(i, t)| CellTrack {
            ade_m: (0..t.ade_m.len())
                .map(|h| members.iter().map(|m| m.tracks[i].ade_m[h]).sum::<Option<f64>>().map(|s| s / n))
                .collect(),
            ..t.clone()
        })
        .collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let horizons = first
        .horizons
        .iter()
        .enumerate()
        .map(|(h, fh)| {
            let values: Vec<f64> = tracks.iter().filter_map(|t| t.ade_m.get(h).copied().flatten()).collect();
            let e = infer_eval::metrics::bootstrap_mean(&values, bootstrap, &mut rng);
            CellHorizon {
                horizon_s: fh.horizon_s,
                n: values.len() as u64,
                ade: e.mean,
                ci: (e.ci_low, e.ci_high),
                seeds: members.iter().map(|m| m.horizons[h].ade).collect(),
            }
        })
        .collect();
    let mut counts = first.step_errors.1.clone();
    for m in &members[1..] {
        for (c, x) in counts.iter_mut().zip(&m.step_errors.1) {
            *c += x;
        }
    }
    let steps = members.iter().map(|m| m.step_curve.mean_error_m.len()).min().unwrap_or(0);
    let step_curve = StepCurve {
        frame_rate: first.step_curve.frame_rate,
        mean_error_m: (0..steps)
            .map(|k| members.iter().map(|m| m.step_curve.mean_error_m[k]).sum::<f64>() / n)
            .collect(),
    };
    let key = sha256_hex(members.iter().map(|m| m.cell.key.as_str()).collect::<Vec<_>>().join("|").as_bytes())[..24]
        .to_string();
    Ok(CellResult {
        cell: Cell { seed: None, key, ..first.cell.clone() },
        cached: members.iter().all(|m| m.cached),
        horizons,
        step_errors: (first.step_errors.0, counts),
        tracks,
        step_curve,
    })
}

/// SHA-256 over every file under `root` (relative paths and contents, in sorted order): the
/// content a cached cell was computed from, so an edited KITTI folder recomputes its cells.
fn tree_hash(root: &Path) -> anyhow::Result<String> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
        for entry in std::fs::read_dir(dir)? {
            let path = entry?.path();
            if path.is_dir() { walk(&path, out)? } else { out.push(path) }
        }
        Ok(())
    }
    let mut files = Vec::new();
    walk(root, &mut files).with_context(|| format!("reading {}", root.display()))?;
    files.sort();
    let mut all = Vec::new();
    for f in files {
        all.extend_from_slice(f.strip_prefix(root).unwrap_or(&f).to_string_lossy().as_bytes());
        all.push(0);
        all.extend(std::fs::read(&f).with_context(|| format!("reading {}", f.display()))?);
    }
    Ok(sha256_hex(&all))
}

/// The worker binary's content hash: cached cells are only reused by the build that made them.
fn build_hash(worker: &Path) -> anyhow::Result<String> {
    Ok(sha256_hex(&std::fs::read(worker).with_context(|| format!("reading {}", worker.display()))?))
}

/// ADE at the longest horizon every cell reaches, per model and test domain (the test set with
/// its handedness, rate and inputs), over the cells with all channels; rows and columns keep the
/// order the sweep planned them in.
fn transfer_matrix(cells: &[CellResult]) -> TransferMatrix {
    let horizon = cells
        .iter()
        .filter_map(|c| c.horizons.iter().filter(|h| h.n > 0).map(|h| h.horizon_s).reduce(f64::max))
        .reduce(f64::min)
        .unwrap_or(0.0);
    let mut rows: Vec<MatrixRow> = Vec::new();
    let mut columns: Vec<MatrixColumn> = Vec::new();
    let mut acc: Vec<(usize, usize, f64)> = Vec::new();
    for c in cells.iter().filter(|c| c.cell.channels == "all") {
        let row = MatrixRow { model: c.cell.model.clone(), train_domain: c.cell.model_domain.clone() };
        let parts: Vec<&str> = [&c.cell.handedness, &c.cell.frame_rate, &c.cell.inputs]
            .into_iter()
            .map(String::as_str)
            .filter(|p| !matches!(*p, "as is" | "labels"))
            .collect();
        let setting = if parts.is_empty() { "as recorded".to_string() } else { parts.join(" ") };
        let column = MatrixColumn { test_set: c.cell.test_set.clone(), setting };
        let r = rows.iter().position(|x| *x == row).unwrap_or_else(|| {
            rows.push(row);
            rows.len() - 1
        });
        let col = columns.iter().position(|x| *x == column).unwrap_or_else(|| {
            columns.push(column);
            columns.len() - 1
        });
        if let Some(h) = c.horizons.iter().find(|h| h.horizon_s == horizon && h.n > 0) {
            acc.push((r, col, h.ade));
        }
    }
    // Group the columns by test set, keeping the planned order within each group.
    let mut order: Vec<usize> = (0..columns.len()).collect();
    let group_of = |c: usize| columns.iter().position(|x| x.test_set == columns[c].test_set).unwrap_or(c);
    order.sort_by_key(|&c| (group_of(c), c));
    let at = |r: usize, col: usize| {
        let v: Vec<f64> = acc.iter().filter(|(ar, ac, _)| (*ar, *ac) == (r, col)).map(|a| a.2).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let mut m = TransferMatrix {
        horizon_s: horizon,
        values: vec![vec![None; columns.len()]; rows.len()],
        columns: order.iter().map(|&c| columns[c].clone()).collect(),
        rows,
    };
    for r in 0..m.rows.len() {
        for (k, &col) in order.iter().enumerate() {
            m.values[r][k] = at(r, col).map(|ade| MatrixEntry { ade, ratio: None });
        }
        for k in 0..m.columns.len() {
            let reference = m.reference_column(r, k);
            let base = m.values[r][reference].map(|e| e.ade);
            if let Some(e) = m.values[r][k].as_mut() {
                e.ratio = base.filter(|b| *b > 0.0).map(|b| e.ade / b);
            }
        }
    }
    m
}

/// The results as Markdown tables.
pub fn to_markdown(r: &SweepResults) -> String {
    let mut md = format!(
        "# Sweep {} (protocol {})\n\nTop-1 ADE in metres [95% bootstrap interval over tracks] (N tracks; for a model of several \
         training seeds, the range of the seeds' own ADE: the row is their per-track average).\n\n",
        r.name, r.protocol
    );
    if let Some(meta) = &r.meta {
        md += &format!("{}\n\n", meta.line());
    }
    if !r.standings.is_empty() {
        md += "## Best on each test set (ranked by top-1 ADE; the lead paired over the same vehicles)\n\n";
        for s in &r.standings {
            md += &format!("- {}\n", s.line());
        }
        md.push('\n');
    }
    if !r.verdicts.is_empty() {
        md += "## Verdicts (paired over the same vehicles, 95% bootstrap intervals resampling their sequences)\n\n";
        let few = r.verdicts.iter().filter(|v| v.n_tracks < crate::verdicts::MIN_TRACKS).count();
        for v in r.verdicts.iter().filter(|v| v.n_tracks >= crate::verdicts::MIN_TRACKS) {
            md += &format!("- {}\n", v.line());
        }
        if few > 0 {
            md += &format!(
                "\n({few} comparisons of fewer than {} paired tracks left out; results.json lists them.)\n",
                crate::verdicts::MIN_TRACKS
            );
        }
        md.push('\n');
    }
    let horizons = r.horizons();
    md += &format!("| {} |", Cell::COLUMNS.join(" | "));
    for h in &horizons {
        md += &format!(" {h} s |");
    }
    md += "\n|";
    md += &"---|".repeat(Cell::COLUMNS.len() + horizons.len());
    md.push('\n');
    for c in &r.cells {
        md += &format!("| {} |", c.cell.labels().join(" | "));
        for h in &c.horizons {
            md += &format!(" {} |", h.text());
        }
        md.push('\n');
    }
    let m = &r.transfer_matrix;
    md += &format!(
        "\n## Transfer matrix: ADE at {} s in metres (x the ratio to the model's own training domain on that test set)\n\n| model (trained on) |",
        m.horizon_s
    );
    for c in &m.columns {
        md += &format!(" {}: {} |", c.test_set, c.setting);
    }
    md += "\n|---|";
    md += &"---|".repeat(m.columns.len());
    md.push('\n');
    for (row, vals) in m.rows.iter().zip(&m.values) {
        md += &format!("| {} ({}) |", row.model, row.train_domain);
        for v in vals {
            md += &match v {
                None => " - |".into(),
                Some(MatrixEntry { ade, ratio: Some(q) }) => format!(" {ade:.2} (x{q:.2}) |"),
                Some(MatrixEntry { ade, ratio: None }) => format!(" {ade:.2} |"),
            };
        }
        md.push('\n');
    }
    md
}

/// Runs `sweep` into `out` through `executor` (every cell again with `recompute`) with a
/// progress bar over its cells, indented by `indent`.
pub fn run_with_progress(
    sweep: &Sweep,
    out: &std::path::Path,
    executor: &infer_exec::Executor,
    recompute: bool,
    indent: &str,
) -> anyhow::Result<SweepOutcome> {
    let worker = std::env::current_exe().context("locating the infer executable")?;
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{indent}cells [{{bar:30}}] {{pos}}/{{len}} {{msg}} eta {{eta}}"
        ))
        .expect("valid template")
        .progress_chars("=> "),
    );
    let outcome = sweep
        .run(out, &worker, executor, recompute, &mut |event| match event {
            SweepEvent::Planned { cells, cached } => {
                bar.set_length(cells as u64);
                bar.inc(cached as u64);
                bar.set_message(format!("({cached} cached)"));
            }
            SweepEvent::Ready(what) if matches!(executor, infer_exec::Executor::Ray(_)) => {
                // Read before `suspend`, which holds the bar's lock while its closure runs.
                let todo = bar.length().unwrap_or(0) - bar.position();
                bar.suspend(|| eprintln!("running {todo} cells on the {what}"));
            }
            SweepEvent::Ready(_) => {}
            SweepEvent::Retry(what) => bar.suspend(|| eprintln!("Ray: {what}")),
            SweepEvent::Scored(_) => bar.inc(1),
        })
        .inspect_err(|_| bar.abandon())?;
    bar.finish_and_clear();
    Ok(outcome)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sweep over a dataset folder (only its manifest is read when planning) with baselines.
    fn sweep(dir: &Path, extra: &str) -> SweepFile {
        std::fs::write(dir.join("manifest.json"), b"{\"stand-in\": true}").unwrap();
        // Top-level keys go before the tables, `[axes]` after them.
        let (top, axes) = if extra.starts_with('[') { ("", extra) } else { (extra, "") };
        let text = format!(
            "name = \"t\"\n{top}[[model]]\nname = \"cv\"\nbaseline = \"cv\"\ndomain = \"rht\"\n\
             [[model]]\nname = \"frozen\"\nbaseline = \"frozen\"\n\
             [[test_set]]\nname = \"syn\"\ndata = \"{}\"\n{axes}",
            dir.display()
        );
        toml::from_str(&text).unwrap()
    }

    fn domain(d: &str) -> Domain {
        d.parse().unwrap()
    }

    fn worker(dir: &Path, bytes: &[u8]) -> PathBuf {
        let p = dir.join("worker");
        std::fs::write(&p, bytes).unwrap();
        p
    }

    #[test]
    fn two_models_or_test_sets_of_one_name_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = sweep(dir.path(), "");
        s.models[1].name = "cv".into();
        let err = plan(&s, dir.path(), &worker(dir.path(), b"v1")).unwrap_err().to_string();
        assert!(err.contains("`model`: entries 1 and 2 are both named \"cv\""), "{err}");
        let mut s = sweep(dir.path(), "");
        s.test_sets.push(s.test_sets[0].clone());
        let err = plan(&s, dir.path(), &worker(dir.path(), b"v1")).unwrap_err().to_string();
        assert!(err.contains("`test_set`: entries 1 and 2 are both named \"syn\""), "{err}");
    }

    #[test]
    fn a_frame_rate_that_is_not_positive_is_refused_before_any_cell_runs() {
        let dir = tempfile::tempdir().unwrap();
        for bad in ["-5", "0", "nan"] {
            let s = sweep(dir.path(), &format!("[axes]\nframe_rate_hz = [10, {bad}]\n"));
            let err = plan(&s, dir.path(), &worker(dir.path(), b"v1")).unwrap_err().to_string();
            assert!(err.contains("`axes.frame_rate_hz`") && err.contains("not a positive frame rate"), "{bad}: {err}");
        }
    }

    #[test]
    fn every_combination_is_a_cell_with_the_request_that_makes_it() {
        let dir = tempfile::tempdir().unwrap();
        let s = sweep(
            dir.path(),
            "[axes]\nhandedness = [\"rht\", \"lht\"]\nframe_rate_hz = [10, 5]\nchannels = [\"all\", \"no-road\"]\n",
        );
        let cells = plan(&s, dir.path(), &worker(dir.path(), b"v1")).unwrap();
        assert_eq!(cells.len(), 2 * 2 * 2 * 2);
        let c = cells
            .iter()
            .find(|c| c.model == "cv" && c.handedness == "lht" && c.frame_rate == "5hz" && c.channels == "no-road")
            .unwrap();
        let r = &c.request;
        assert_eq!(r.model, ModelSpec::Baseline(crate::evaluation::Baseline::Cv));
        assert_eq!(r.data.domains, vec![domain("lht"), domain("5hz")]);
        assert_eq!(r.data.drop, vec![StaticChannel::Road]);
        assert_eq!((r.scoring.suite.protocol, r.scoring.suite.bootstrap), (Protocol::Paper, 200));
        assert_eq!(cells.iter().filter(|c| c.model_domain == "-").count(), 8, "frozen has no domain: `-`");
        let keys: std::collections::HashSet<&str> = cells.iter().map(|c| c.key.as_str()).collect();
        assert_eq!(keys.len(), cells.len(), "one key per cell");
    }

    #[test]
    fn keys_change_with_the_settings_the_data_and_the_worker_only() {
        let dir = tempfile::tempdir().unwrap();
        let w = worker(dir.path(), b"v1");
        let key = |s: &SweepFile, w: &Path| plan(s, dir.path(), w).unwrap()[0].key.clone();
        let base = key(&sweep(dir.path(), ""), &w);
        assert_eq!(base, key(&sweep(dir.path(), ""), &w), "planning is deterministic");
        assert_ne!(base, key(&sweep(dir.path(), "bootstrap = 50\n"), &w), "a setting");
        assert_ne!(base, key(&sweep(dir.path(), ""), &worker(dir.path(), b"v2")), "another build");
        let s = sweep(dir.path(), "");
        std::fs::write(dir.path().join("manifest.json"), b"{\"other\": 1}").unwrap();
        assert_ne!(base, key(&s, &w), "other data");
    }

    #[test]
    fn bad_values_are_errors_naming_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let w = worker(dir.path(), b"v1");
        for (extra, message) in [
            ("[axes]\nchannels = [\"no-sky\"]\n", "`axes.channels`: \"no-sky\""),
            ("[axes]\nhandedness = [\"up\"]\n", "`axes.handedness`: \"up\""),
            ("[axes]\ninputs = [\"radar\"]\n", "`axes.inputs`: \"radar\""),
            ("protocol = \"loose\"\n", "`protocol` = \"loose\""),
            ("bootstrap = 0\n", "`bootstrap`: must be at least 1"),
            ("split = \"cities\"\n", "`split` = \"cities\": one of trajectories, sequences"),
        ] {
            let err = plan(&sweep(dir.path(), extra), dir.path(), &w).unwrap_err().to_string();
            assert!(err.contains(message), "{extra}: {err}");
        }
        let mut s = sweep(dir.path(), "");
        s.models[0].baseline = Some("oracle".into());
        assert!(
            plan(&s, dir.path(), &w)
                .unwrap_err()
                .to_string()
                .contains("baseline \"oracle\" is none of cv, ctrv, kalman")
        );
        let mut s = sweep(dir.path(), "");
        s.models[0].checkpoints = vec!["seed-0".into()];
        assert!(
            plan(&s, dir.path(), &w)
                .unwrap_err()
                .to_string()
                .contains("exactly one of `baseline`, `checkpoint` or `checkpoints`")
        );
    }

    fn result(
        model: &str,
        model_domain: &str,
        test_set: &str,
        handedness: &str,
        channels: &str,
        ade: f64,
    ) -> CellResult {
        CellResult {
            cell: Cell {
                model: model.into(),
                model_domain: model_domain.into(),
                test_set: test_set.into(),
                handedness: handedness.into(),
                frame_rate: "as is".into(),
                channels: channels.into(),
                inputs: "labels".into(),
                seed: None,
                request: crate::testing::cv_request(),
                key: format!("{model}{test_set}{handedness}{channels}"),
            },
            cached: false,
            horizons: [1.0, 2.0]
                .map(|h| CellHorizon { horizon_s: h, n: 10, ade: ade * h, ci: (0.0, 9.0), seeds: vec![] })
                .to_vec(),
            step_errors: (0.1, vec![]),
            tracks: vec![],
            step_curve: StepCurve::default(),
        }
    }

    #[test]
    fn a_models_seeds_become_one_row_of_their_per_track_average_with_each_seeds_ade() {
        let member = |seed: usize, ades: &[f64]| {
            let mut r = result("net", "rht", "kitti", "as is", "all", 0.0);
            r.cell.seed = Some(seed);
            r.cell.key = format!("k{seed}");
            r.tracks = ades
                .iter()
                .enumerate()
                .map(|(i, a)| CellTrack {
                    sequence: "0001".into(),
                    vehicle: i as u32,
                    start_s: 0.0,
                    ade_m: vec![Some(a / 2.0), Some(*a)],
                })
                .collect();
            let mean = ades.iter().sum::<f64>() / ades.len() as f64;
            for h in &mut r.horizons {
                h.ade = mean * h.horizon_s / 2.0;
            }
            r
        };
        let cv = result("cv", "rht", "kitti", "as is", "all", 1.0);
        let out =
            average_seeds(vec![member(0, &[1.0, 2.0, 3.0]), cv.clone(), member(1, &[3.0, 4.0, 5.0])], 200, 0).unwrap();
        assert_eq!(out.len(), 2, "one row for the model's two seeds, one for cv");
        let (net, rest) = (&out[0], &out[1]);
        assert_eq!((net.cell.model.as_str(), net.cell.seed), ("net", None), "in the planned place, as one model");
        assert_eq!(rest, &cv, "a model of one network is left as it is");
        let at_2s: Vec<f64> = net.tracks.iter().map(|t| t.ade_m[1].unwrap()).collect();
        assert_eq!(at_2s, [2.0, 3.0, 4.0], "each track's error is its mean over the seeds");
        let h = &net.horizons[1];
        assert_eq!((h.n, h.ade, h.seeds.clone()), (3, 3.0, vec![2.0, 4.0]));
        assert!(h.ci.0 >= 2.0 && h.ci.1 <= 4.0 && h.ci.0 < h.ci.1, "over tracks of the averages: {:?}", h.ci);
        assert_eq!(h.seed_range(), Some((2.0, 4.0)));
        assert_eq!(h.text(), format!("3.00 [{:.2}, {:.2}] (3, 2 seeds 2.00-4.00)", h.ci.0, h.ci.1));
        let err = average_seeds(vec![member(0, &[1.0, 2.0, 3.0]), member(1, &[3.0, 4.0])], 200, 0).unwrap_err();
        assert!(err.to_string().contains("seed 1 scored other tracks than seed 0"), "{err}");
    }

    #[test]
    fn utc_minutes_are_calendar_dates() {
        assert_eq!(utc_minute(0), "1970-01-01 00:00");
        assert_eq!(utc_minute(951_782_400 + 3_660), "2000-02-29 01:01", "a leap day");
        assert_eq!(utc_minute(1_797_292_800 + 86_399), "2026-12-15 23:59");
    }

    #[test]
    fn source_date_epoch_fixes_the_creation_time_and_a_bad_one_is_named() {
        assert_eq!(creation_time(Some("1797292800")).unwrap(), 1_797_292_800);
        let e = creation_time(Some("yesterday")).unwrap_err().to_string();
        assert!(e.contains("SOURCE_DATE_EPOCH=\"yesterday\""), "{e}");
        assert!(creation_time(None).unwrap() > 1_797_292_800, "the clock, after the day this was written");
    }

    #[test]
    fn a_rows_reference_is_its_own_domain_with_the_other_settings_alike() {
        let column = |setting: &str| MatrixColumn { test_set: "kitti".into(), setting: setting.into() };
        let row = |domain: &str| MatrixRow { model: "m".into(), train_domain: domain.into() };
        let m = TransferMatrix {
            horizon_s: 4.0,
            rows: vec![row("rht"), row("rht 10hz"), row("10hz"), row("-")],
            columns: ["rht 10hz", "rht 5hz", "lht 10hz", "lht 5hz"].map(column).to_vec(),
            values: vec![],
        };
        let reference =
            |r: usize| (0..4).map(|c| m.columns[m.reference_column(r, c)].setting.clone()).collect::<Vec<_>>();
        assert_eq!(reference(0), ["rht 10hz", "rht 5hz", "rht 10hz", "rht 5hz"], "handedness transfer at each rate");
        assert_eq!(reference(1), ["rht 10hz"; 4], "both settings named");
        assert_eq!(reference(2), ["rht 10hz", "rht 10hz", "lht 10hz", "lht 10hz"], "rate transfer per handedness");
        assert_eq!(reference(3), ["rht 10hz"; 4], "no domain: the group's first column");
    }

    #[test]
    fn the_transfer_matrix_has_a_row_per_model_columns_grouped_by_test_set_and_ratios_to_the_own_domain() {
        let cells = vec![
            // Planned order: models, then test sets, then the axes' values as listed.
            result("a", "rht", "kitti", "rht", "all", 1.0),
            result("a", "rht", "kitti", "lht", "all", 1.5),
            result("a", "rht", "synth", "lht", "all", 2.0),
            result("b", "lht", "kitti", "rht", "all", 1.3),
            result("b", "lht", "kitti", "lht", "all", 1.1),
            result("b", "lht", "synth", "lht", "all", 1.2),
            result("b", "lht", "synth", "rht", "all", 1.8),
            // Channel ablations stay out of the matrix.
            result("a", "rht", "kitti", "rht", "no-road", 9.0),
        ];
        let m = transfer_matrix(&cells);
        assert_eq!(m.horizon_s, 2.0);
        let rows: Vec<(&str, &str)> = m.rows.iter().map(|r| (r.model.as_str(), r.train_domain.as_str())).collect();
        assert_eq!(rows, [("a", "rht"), ("b", "lht")]);
        let cols: Vec<String> = m.columns.iter().map(|c| format!("{} {}", c.test_set, c.setting)).collect();
        assert_eq!(cols, ["kitti rht", "kitti lht", "synth lht", "synth rht"], "grouped, in planned order");
        let entry = |r: usize, c: usize| {
            m.values[r][c].map(|e| ((e.ade * 100.0).round(), e.ratio.map(|q| (q * 100.0).round())))
        };
        // Row a (right-hand): its reference is the rht column of each group; it was not scored
        // on synth rht, so its synth entry has no ratio.
        assert_eq!(entry(0, 0), Some((200.0, Some(100.0))));
        assert_eq!(entry(0, 1), Some((300.0, Some(150.0))));
        assert_eq!(entry(0, 2), Some((400.0, None)));
        assert_eq!(entry(0, 3), None);
        // Row b (left-hand): ratios to its lht columns.
        assert_eq!(entry(1, 0), Some((260.0, Some(118.0))));
        assert_eq!(entry(1, 1), Some((220.0, Some(100.0))));
        assert_eq!(entry(1, 3), Some((360.0, Some(150.0))));
        let md = to_markdown(&SweepResults {
            name: "t".into(),
            protocol: "paper".into(),
            cells,
            transfer_matrix: m,
            verdicts: vec![],
            standings: vec![],
            meta: None,
        });
        assert!(
            md.contains("| a | kitti | lht | as is | all | labels | 1.50 [0.00, 9.00] (10) | 3.00 [0.00, 9.00] (10) |"),
            "{md}"
        );
        assert!(md.contains("| model (trained on) | kitti: rht | kitti: lht | synth: lht | synth: rht |"), "{md}");
        assert!(md.contains("| b (lht) | 2.60 (x1.18) | 2.20 (x1.00) | 2.40 (x1.00) | 3.60 (x1.50) |"), "{md}");
        assert!(md.contains("| a (rht) | 2.00 (x1.00) | 3.00 (x1.50) | 4.00 | - |"), "{md}");
    }
}
