//! `infer sweep SWEEP.toml`: every model on every test set under every perturbation, one
//! `infer eval` process per cell (local processes `--jobs` at a time, or Ray tasks), each cell cached by the hash of what it
//! depends on, so a rerun computes only what changed. Writes `results.json` and `results.md`
//! with ADE per horizon, 95% intervals and N for every cell, and a transfer matrix.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use serde::{Deserialize, Serialize};

use infer_sim::synth::shard::sha256_hex;

use super::write_atomic;

#[derive(Args, Debug)]
pub struct SweepArgs {
    /// Sweep file (TOML; see the README).
    #[arg(value_name = "SWEEP.toml")]
    sweep: PathBuf,
    /// Output folder: results.json, results.md, cache/.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Where the cells' `infer eval` processes run (each writes its report into --out/cache).
    #[command(flatten)]
    exec: super::ExecutorArgs,
    /// Ignore the cache and score every cell again (rarely needed: the cache key covers the
    /// sweep settings, the data's content, the checkpoint files and the running binary).
    #[arg(long)]
    recompute: bool,
}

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
    /// Folds of the trajectory split.
    #[serde(default = "five")]
    pub folds: usize,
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
}

fn paper() -> String {
    "paper".into()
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
    /// The domain it was trained on (`rht`, `lht`, `10hz`, ...): the transfer matrix's row.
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

/// The `infer eval` flags of one `axes.inputs` value.
fn inputs_args(value: &str) -> anyhow::Result<Vec<String>> {
    let mut args = Vec::new();
    for part in value.split('+') {
        if part == "labels" {
            continue;
        } else if part == "detections" {
            args.extend(["--inputs".to_string(), "detections".to_string()]);
        } else if let Some(m) = part.strip_prefix("noise-").and_then(|m| m.parse::<f64>().ok()).filter(|m| *m >= 0.0) {
            args.extend(["--position-noise".to_string(), m.to_string()]);
        } else {
            bail!("`axes.inputs`: {value:?} is not labels, detections, noise-<metres> or detections+noise-<metres>");
        }
    }
    Ok(args)
}

/// One cell's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// Model label.
    pub model: String,
    /// Its training domain.
    pub model_domain: String,
    /// Test-set label.
    pub test_set: String,
    /// Handedness the test data was brought to (`as is` when not perturbed).
    pub handedness: String,
    /// Test frame rate (`as is` when not perturbed).
    pub frame_rate: String,
    /// Channel ablation.
    pub channels: String,
    /// What the predictor observed (`labels`, `detections`, `noise-0.3`).
    #[serde(default = "labelled")]
    pub inputs: String,
    /// The `infer eval` arguments.
    pub args: Vec<String>,
    /// Hash of everything the result depends on.
    pub key: String,
}

impl Cell {
    /// Column names of a cell's settings in the result tables.
    pub const COLUMNS: [&'static str; 6] = ["model", "test set", "handedness", "rate", "channels", "inputs"];

    /// The cell's settings in [`Cell::COLUMNS`] order.
    pub fn labels(&self) -> [&str; 6] {
        [&self.model, &self.test_set, &self.handedness, &self.frame_rate, &self.channels, &self.inputs]
    }
}

impl SweepResults {
    /// The horizons every cell reports, seconds.
    pub fn horizons(&self) -> Vec<f64> {
        self.cells.first().map(|c| c.horizons.iter().map(|h| h.horizon_s).collect()).unwrap_or_default()
    }
}

/// One horizon of a cell's result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellHorizon {
    /// Seconds.
    pub horizon_s: f64,
    /// Tracks scored.
    pub n: u64,
    /// Top-1 ADE, metres.
    pub ade: f64,
    /// 95% interval.
    pub ci: (f64, f64),
}

/// A cell with its result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellResult {
    /// What was run.
    pub cell: Cell,
    /// Whether the result came from the cache.
    pub cached: bool,
    /// Per horizon.
    pub horizons: Vec<CellHorizon>,
    /// Per-step top-1 errors: bin width (metres) and counts.
    pub step_errors: (f64, Vec<u64>),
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
    /// Transfer matrix: mean top-1 ADE at the longest common horizon, rows = train domains,
    /// columns = test domains (`handedness` and rate of the test data).
    pub transfer_matrix: TransferMatrix,
}

/// Train domain x test domain.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TransferMatrix {
    /// Horizon of the entries, seconds.
    pub horizon_s: f64,
    /// Row labels.
    pub train_domains: Vec<String>,
    /// Column labels.
    pub test_domains: Vec<String>,
    /// `values[row][col]`, `None` where no cell exists.
    pub values: Vec<Vec<Option<f64>>>,
}

pub fn run(args: SweepArgs) -> anyhow::Result<i32> {
    let text = std::fs::read_to_string(&args.sweep).with_context(|| format!("reading {}", args.sweep.display()))?;
    let sweep: SweepFile = toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {}", args.sweep.display(), e))?;
    let cells = plan(&sweep, args.sweep.parent().unwrap_or(Path::new(".")))
        .with_context(|| format!("{}", args.sweep.display()))?;
    let cache = args.out.join("cache");
    std::fs::create_dir_all(&cache).with_context(|| format!("creating {}", cache.display()))?;
    let exe = std::env::current_exe().context("locating the infer executable")?;
    let bar = indicatif::ProgressBar::new(cells.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("cells [{bar:30}] {pos}/{len} {msg} eta {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let todo: Vec<&Cell> =
        cells.iter().filter(|c| args.recompute || !cache.join(format!("{}.json", c.key)).exists()).collect();
    bar.inc((cells.len() - todo.len()) as u64);
    bar.set_message(format!("({} cached)", cells.len() - todo.len()));
    let tmp_of = |c: &Cell| cache.join(format!("{}.json.tmp", c.key));
    let tasks = todo
        .iter()
        .map(|c| {
            let tmp = tmp_of(c);
            let tmp = tmp.to_str().with_context(|| format!("{} is not UTF-8", tmp.display()))?;
            let args =
                std::iter::once("eval".to_string()).chain(c.args.iter().cloned()).chain(["--json".into(), tmp.into()]);
            infer_exec::Task::new(&exe, args.collect())
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let executor = args.exec.executor()?;
    let result = executor.run(&tasks, &mut |event| {
        match event {
            infer_exec::Event::Ready(what) if matches!(executor, infer_exec::Executor::Ray(_)) => {
                bar.suspend(|| eprintln!("running {} cells on the {what}", tasks.len()));
            }
            infer_exec::Event::Retry(what) => bar.suspend(|| eprintln!("Ray: {what}")),
            infer_exec::Event::Done(k) => {
                let c = todo[k];
                std::fs::rename(tmp_of(c), cache.join(format!("{}.json", c.key)))
                    .with_context(|| format!("keeping cell {}'s report", c.key))?;
                bar.inc(1);
            }
            _ => {}
        }
        Ok(())
    });
    if let Err(e) = result {
        bar.abandon();
        for c in &todo {
            let _ = std::fs::remove_file(tmp_of(c));
        }
        let Some(f) = e.downcast_ref::<infer_exec::TaskFailure>() else { return Err(e) };
        let c = todo[f.task];
        bail!(
            "cell {} on {} ({}, {}, {}) failed ({}): infer eval {}\n{}",
            c.model,
            c.test_set,
            c.handedness,
            c.frame_rate,
            c.channels,
            f.exit,
            c.args.join(" "),
            f.stderr.trim_end()
        );
    }
    bar.finish_and_clear();
    let mut results = Vec::new();
    for c in &cells {
        let path = cache.join(format!("{}.json", c.key));
        let report: infer_eval::AdeReport = serde_json::from_str(&std::fs::read_to_string(&path)?)
            .with_context(|| format!("reading {} (an ADE report)", path.display()))?;
        let horizons = report
            .horizons
            .iter()
            .map(|h| CellHorizon {
                horizon_s: h.horizon_s,
                n: h.n_tracks as u64,
                ade: h.ade.mean,
                ci: (h.ade.ci_low, h.ade.ci_high),
            })
            .collect();
        let step_errors = (report.step_errors.bin_m, report.step_errors.counts);
        let cached = !todo.iter().any(|t| t.key == c.key);
        results.push(CellResult { cell: c.clone(), cached, horizons, step_errors });
    }
    let matrix = transfer_matrix(&results);
    let out = SweepResults {
        name: sweep.name.clone(),
        protocol: sweep.protocol.clone(),
        cells: results,
        transfer_matrix: matrix,
    };
    write_atomic(&args.out.join("results.json"), &serde_json::to_string_pretty(&out)?)?;
    let md = to_markdown(&out);
    write_atomic(&args.out.join("results.md"), &md)?;
    print!("{md}");
    println!(
        "\n{} cells ({} computed, {} cached); results: {}",
        cells.len(),
        todo.len(),
        cells.len() - todo.len(),
        args.out.join("results.json").display()
    );
    Ok(0)
}

fn labelled() -> String {
    "labels".into()
}

/// Every cell of the sweep with its `infer eval` arguments and cache key.
pub fn plan(sweep: &SweepFile, base: &Path) -> anyhow::Result<Vec<Cell>> {
    anyhow::ensure!(!sweep.models.is_empty(), "`model`: a sweep needs at least one [[model]]");
    anyhow::ensure!(sweep.bootstrap >= 1, "`bootstrap`: must be at least 1 (zero resamples give zero-width intervals)");
    anyhow::ensure!(!sweep.test_sets.is_empty(), "`test_set`: a sweep needs at least one [[test_set]]");
    anyhow::ensure!(
        ["paper", "strict"].contains(&sweep.protocol.as_str()),
        "`protocol` = {:?}: paper or strict",
        sweep.protocol
    );
    anyhow::ensure!(
        ["paper", "loose"].contains(&sweep.filter.as_str()),
        "`filter` = {:?}: paper or loose",
        sweep.filter
    );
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
        anyhow::ensure!(
            ["all", "no-road", "no-lane", "no-obstacles"].contains(&c.as_str()),
            "`axes.channels`: {c:?} is not all, no-road, no-lane or no-obstacles"
        );
    }
    let inputs = if sweep.axes.inputs.is_empty() { vec!["labels".to_string()] } else { sweep.axes.inputs.clone() };
    let inputs: Vec<(String, Vec<String>)> =
        inputs.into_iter().map(|v| inputs_args(&v).map(|a| (v, a))).collect::<anyhow::Result<_>>()?;
    let build = build_hash()?;
    // Each model's arguments and content hash, checked before any test set.
    let models = sweep
        .models
        .iter()
        .map(|m| -> anyhow::Result<(&ModelEntry, Vec<String>, String)> {
            let (args, hash) = match (&m.baseline, &m.checkpoint) {
                (Some(b), None) => {
                    anyhow::ensure!(
                        ["cv", "ctrv", "markov", "frozen"].contains(&b.as_str()),
                        "model {}: baseline {b:?} is not cv, ctrv, markov or frozen",
                        m.name
                    );
                    (vec!["--predictor".to_string(), b.clone()], b.clone())
                }
                (None, Some(c)) => {
                    let dir = if c.is_absolute() { c.clone() } else { base.join(c) };
                    let cfg = std::fs::read(dir.join("config.json"))
                        .with_context(|| format!("model {}: {}", m.name, dir.display()))?;
                    let weights = std::fs::read(dir.join("model.bpk"))
                        .with_context(|| format!("model {}: {}", m.name, dir.display()))?;
                    // The architecture the checkpoint's typed config names (an unreadable or
                    // unknown one is an error naming the model, never a default).
                    let arch = infer_model::checkpoint::load_config(&dir)
                        .with_context(|| format!("model {}", m.name))?
                        .model
                        .net
                        .architecture
                        .name()
                        .to_string();
                    let args = vec!["--predictor".into(), arch, "--checkpoint".into(), dir.display().to_string()];
                    (args, sha256_hex(&[cfg, weights].concat()))
                }
                _ => bail!("model {}: give exactly one of `baseline` or `checkpoint`", m.name),
            };
            Ok((m, args, hash))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    // Each test set's data arguments and content hash, once (the KITTI folder is read whole).
    let test_sets = sweep
        .test_sets
        .iter()
        .map(|t| -> anyhow::Result<(&TestSet, Vec<String>, String)> {
            let (args, hash) = if t.data == "kitti" {
                let root = if Path::new(&sweep.kitti_root).is_absolute() {
                    PathBuf::from(&sweep.kitti_root)
                } else {
                    base.join(&sweep.kitti_root)
                };
                let hash =
                    tree_hash(&root).with_context(|| format!("test set {}: hashing {}", t.name, root.display()))?;
                let root = root.display().to_string();
                (vec!["--data".into(), "kitti".into(), "--kitti-root".into(), root], format!("kitti:{hash}"))
            } else {
                let dir = if Path::new(&t.data).is_absolute() { PathBuf::from(&t.data) } else { base.join(&t.data) };
                let manifest = std::fs::read(dir.join("manifest.json"))
                    .with_context(|| format!("test set {}: {} is not a dataset folder", t.name, dir.display()))?;
                (vec!["--data".into(), dir.display().to_string()], sha256_hex(&manifest))
            };
            Ok((t, args, hash))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut cells = Vec::new();
    for (m, model_args, model_hash) in &models {
        for (t, data_args, data_hash) in &test_sets {
            for h in opt(&sweep.axes.handedness) {
                for r in &rates {
                    for (c, (input, input_args)) in channels.iter().flat_map(|c| inputs.iter().map(move |i| (c, i))) {
                        let mut args = model_args.clone();
                        args.extend(data_args.clone());
                        for (k, v) in [
                            ("--protocol", sweep.protocol.clone()),
                            ("--filter", sweep.filter.clone()),
                            ("--folds", sweep.folds.to_string()),
                            ("--fold-seed", sweep.fold_seed.to_string()),
                            ("--bootstrap-seed", sweep.bootstrap_seed.to_string()),
                            ("--bootstrap", sweep.bootstrap.to_string()),
                        ] {
                            args.extend([k.to_string(), v]);
                        }
                        if let Some(f) = sweep.only_fold {
                            args.extend(["--only-fold".into(), f.to_string()]);
                        }
                        if let Some(h) = &h {
                            args.extend(["--domain".into(), h.clone()]);
                        }
                        if let Some(r) = r {
                            args.extend(["--domain".into(), r.clone()]);
                        }
                        if let Some(layer) = c.strip_prefix("no-") {
                            args.extend(["--drop".into(), layer.to_string()]);
                        }
                        args.extend(input_args.iter().cloned());
                        let key = sha256_hex(format!("{build}|{model_hash}|{data_hash}|{}", args.join(" ")).as_bytes())
                            [..24]
                            .to_string();
                        cells.push(Cell {
                            model: m.name.clone(),
                            model_domain: m.domain.clone(),
                            test_set: t.name.clone(),
                            handedness: h.clone().unwrap_or_else(|| "as is".into()),
                            frame_rate: r.clone().unwrap_or_else(|| "as is".into()),
                            channels: c.clone(),
                            inputs: input.clone(),
                            args,
                            key,
                        });
                    }
                }
            }
        }
    }
    Ok(cells)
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

/// The running binary's content hash: cached cells are only reused by the build that made them.
fn build_hash() -> anyhow::Result<String> {
    let exe = std::env::current_exe().context("locating the running binary")?;
    Ok(sha256_hex(&std::fs::read(&exe).with_context(|| format!("reading {}", exe.display()))?))
}

/// Mean ADE at the longest horizon every cell reaches, by model domain and test domain (the
/// test set with its handedness and rate), over the cells with all channels.
fn transfer_matrix(cells: &[CellResult]) -> TransferMatrix {
    let horizon = cells
        .iter()
        .filter_map(|c| c.horizons.iter().filter(|h| h.n > 0).map(|h| h.horizon_s).reduce(f64::max))
        .reduce(f64::min)
        .unwrap_or(0.0);
    let mut acc: BTreeMap<(String, String), Vec<f64>> = BTreeMap::new();
    for c in cells.iter().filter(|c| c.cell.channels == "all") {
        let test = format!("{} {} {} {}", c.cell.test_set, c.cell.handedness, c.cell.frame_rate, c.cell.inputs)
            .replace(" as is", "")
            .replace(" labels", "");
        if let Some(h) = c.horizons.iter().find(|h| h.horizon_s == horizon && h.n > 0) {
            acc.entry((c.cell.model_domain.clone(), test)).or_default().push(h.ade);
        }
    }
    let rows: Vec<String> =
        acc.keys().map(|k| k.0.clone()).collect::<std::collections::BTreeSet<_>>().into_iter().collect();
    let cols: Vec<String> =
        acc.keys().map(|k| k.1.clone()).collect::<std::collections::BTreeSet<_>>().into_iter().collect();
    let values = rows
        .iter()
        .map(|r| {
            cols.iter()
                .map(|c| acc.get(&(r.clone(), c.clone())).map(|v| v.iter().sum::<f64>() / v.len() as f64))
                .collect()
        })
        .collect();
    TransferMatrix { horizon_s: horizon, train_domains: rows, test_domains: cols, values }
}

/// The results as Markdown tables.
pub fn to_markdown(r: &SweepResults) -> String {
    let mut md = format!(
        "# Sweep {} (protocol {})\n\nTop-1 ADE in metres [95% bootstrap interval] (N tracks).\n\n",
        r.name, r.protocol
    );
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
            md += &if h.n > 0 {
                format!(" {:.2} [{:.2}, {:.2}] ({}) |", h.ade, h.ci.0, h.ci.1, h.n)
            } else {
                " - |".into()
            };
        }
        md.push('\n');
    }
    let m = &r.transfer_matrix;
    md += &format!(
        "\n## Transfer matrix: ADE at {} s (rows: training domain, columns: test data)\n\n| train \\ test |",
        m.horizon_s
    );
    for c in &m.test_domains {
        md += &format!(" {c} |");
    }
    md += "\n|---|";
    md += &"---|".repeat(m.test_domains.len());
    md.push('\n');
    for (row, vals) in m.train_domains.iter().zip(&m.values) {
        md += &format!("| {row} |");
        for v in vals {
            md += &v.map_or(" - |".into(), |v| format!(" {v:.2} |"));
        }
        md.push('\n');
    }
    md
}
