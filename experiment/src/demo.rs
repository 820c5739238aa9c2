//! `infer demo`: the main job, end to end on the KITTI folder and two small synthetic sets, in
//! numbered steps with their times and a closing summary. Every step calls the library (or a
//! command's own function) with typed values; none goes through command-line strings.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;

use crate::benchmark::BenchmarkResults;
use crate::{Baseline, DataSource, EvalRequest, ModelSpec, Scoring, Sweep, TestData};
use infer_eval::{AdeReport, EpisodeFilter, Protocol};

use crate::options::{DataArgs, KittiArgs, at_least_one, default_jobs, write_atomic};

/// The main job, end to end: what `infer demo` is told (its flags are these fields).
#[derive(clap::Args, Debug)]
pub struct DemoArgs {
    /// Where the KITTI folder is.
    #[command(flatten)]
    pub kitti: KittiArgs,
    /// Output folder: summary.txt, data.txt, renders/, one JSON + Markdown report per baseline
    /// run, baselines.md, the sweep and its report.
    #[arg(long, value_name = "DIR", default_value = "out/demo")]
    pub out: PathBuf,
    /// Bootstrap resamples for the intervals.
    #[arg(long, default_value_t = 1000, value_parser = at_least_one)]
    pub bootstrap: usize,
    /// Folder of the shipped scenarios (the synthetic part uses town-grid-rht and -lht).
    #[arg(long, value_name = "DIR", default_value = "scenarios")]
    pub scenarios: PathBuf,
    /// Skip the synthetic part (no SUMO needed).
    #[arg(long)]
    pub no_synthetic: bool,
    /// Also the long parts (5-10 more minutes on 2 cores): the committed networks
    /// (--learned) in the sweep and its report, and a one-epoch fine-tune of --checkpoint on
    /// the right-hand synthetic set, scored on KITTI and gated.
    #[arg(long)]
    pub full: bool,
    /// With --full: the committed INFER-Skip checkpoint that is fine-tuned.
    #[arg(long, value_name = "DIR", default_value = "models/infer-skip-cv-prior-kitti-64")]
    pub checkpoint: PathBuf,
    /// With --full: learned models the sweep and its report score beside the baselines
    /// (repeatable). All of them were trained with KITTI fold 0 held out, so the sweep then
    /// scores fold 0 only.
    #[arg(
        long,
        value_name = "CHECKPOINT",
        default_values = ["models/infer-skip-mean-position-kitti-64", "models/infer-skip-paper-network-kitti-64"]
    )]
    pub learned: Vec<PathBuf>,
    /// Results of the experiments (each a `results.json` of `infer sweep`, committed with
    /// `docs/results.md`) shown as sections of the report below the demo's own sweep, and the
    /// benchmark's (`benchmark.json`) shown first. Every `*.json` of the folder; `none`: none.
    #[arg(long, value_name = "DIR|none", default_value = "experiments/results")]
    pub experiments: PathBuf,
}

/// The baselines the demo scores: every one, in the registry's order (frozen last: a
/// diagnostic of copying, not a predictor anyone would use).
const BASELINES: &[Baseline] = Baseline::ALL;

/// The demo's steps: numbered headers, each step's time, the total.
struct Steps {
    pub titles: Vec<String>,
    done: usize,
    pub started: Instant,
    step: Instant,
}

impl Steps {
    /// Prints the plan.
    fn plan(titles: Vec<String>, full: bool) -> Self {
        let estimate = if full { "about 10 minutes" } else { "about a minute" };
        println!("infer demo: {} steps, {estimate} on a 2-core machine after the build", titles.len());
        for (i, t) in titles.iter().enumerate() {
            println!("  {}. {t}", i + 1);
        }
        Steps { titles, done: 0, started: Instant::now(), step: Instant::now() }
    }

    /// Ends the step under way (if any) with its time, and starts the next.
    fn next(&mut self) {
        self.end();
        self.done += 1;
        self.step = Instant::now();
        println!("\n[{}/{}] {}", self.done, self.titles.len(), self.titles[self.done - 1]);
    }

    /// Ends the step under way with its time.
    fn end(&mut self) {
        if self.done > 0 {
            println!("  ({})", fmt_secs(self.step.elapsed().as_secs_f64()));
        }
    }
}

fn fmt_secs(s: f64) -> String {
    let whole = s.round() as u64;
    if s < 60.0 { format!("{s:.1} s") } else { format!("{} min {:02} s", whole / 60, whole % 60) }
}

/// Runs the demo, printing each step; returns the exit code (1 when the transfer gate fails).
pub fn run(args: DemoArgs) -> anyhow::Result<i32> {
    let synthetic = !args.no_synthetic;
    let mut titles = vec![
        "Data: the KITTI folder".to_string(),
        "Renders: bird's-eye grids of three mapped scenes, as recorded and mirrored".to_string(),
        "Baselines on KITTI: 5 folds by trajectory, both protocols".to_string(),
    ];
    if synthetic {
        titles.push("Synthetic sets: small right- and left-hand town grids from SUMO, scored by cv".into());
    }
    titles.push("Transfer gate: cv on KITTI as right- and as left-hand traffic".into());
    titles.push(if args.full {
        "Sweep and report: baselines and committed networks, rht/lht at 10/5 Hz".into()
    } else {
        "Sweep and report: the baselines on every test set, rht/lht at 10/5 Hz".into()
    });
    if args.full && synthetic {
        titles.push("Fine-tune: the committed network, one epoch on the right-hand synthetic set".into());
    }
    let mut steps = Steps::plan(titles, args.full);
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;

    steps.next();
    let data = args.kitti.load()?;
    let table = crate::inspect::summary_table(&data);
    write_atomic(&args.out.join("data.txt"), &table)?;
    let tracks = infer_eval::select_episodes(&data.scenes, &EpisodeFilter::PAPER, &infer_sim::GridSpec::PAPER).len();
    let mapped = data.scenes.iter().filter(|s| !s.map.is_empty()).count();
    let frames: usize = data.scenes.iter().map(|s| s.frames.len()).sum();
    println!(
        "  KITTI at {}: {} scenes ({mapped} with a road map), {frames} frames, {tracks} tracks of at least 6 s",
        args.kitti.kitti_root.display(),
        data.scenes.len()
    );
    println!("  per sequence: {}", args.out.join("data.txt").display());

    steps.next();
    let renders = args.out.join("renders");
    let n = render_examples(&data.scenes, &renders)?;
    println!("  {n} PNGs in {} (colour key: `infer data render --help`)", renders.display());

    steps.next();
    // The scenes read in step 1, not the folder a second time.
    let loaded = crate::LoadedScenes { scenes: data.scenes, name: "kitti".into(), ..Default::default() };
    let mut all = String::from("# Baselines on the KITTI folder\n\n");
    let mut paper_reports = Vec::new();
    for protocol in [Protocol::Paper, Protocol::Strict] {
        let mut reports = Vec::new();
        for &b in BASELINES {
            let mut scoring = Scoring::new(protocol);
            scoring.suite.bootstrap = args.bootstrap;
            let bar = crate::evaluation::args::tracks_bar(tracks, b.name());
            let (report, _) = scoring.score(&loaded, b.predictor().as_ref(), &|| bar.inc())?;
            bar.finish();
            let stem = format!("{}_{}", report.predictor, report.protocol.name());
            write_atomic(&args.out.join(format!("{stem}.json")), &report.to_json())?;
            write_atomic(&args.out.join(format!("{stem}.md")), &report.to_markdown())?;
            all += &report.to_markdown();
            all.push('\n');
            reports.push(report);
        }
        println!("  {}", reports[0].future_information);
        print!("{}", ade_table(&reports));
        if protocol == Protocol::Paper {
            paper_reports = reports;
        }
    }
    println!("  every metric (top-5, FDE, hit rates, per fold): {}", args.out.join("baselines.md").display());

    if synthetic {
        steps.next();
        all += &synthetic_sets(&args)?;
    }
    write_atomic(&args.out.join("baselines.md"), &all)?;

    steps.next();
    let check =
        crate::gates::gate(&crate::gates::TransferArgs::on_kitti("cv", &args.kitti, None, Some(1.05), Some(0.05)))?;
    for line in check.to_table().lines() {
        println!("  {line}");
    }
    let gate = if check.passed() { 0 } else { 1 };

    steps.next();
    let sweep_file = args.out.join("sweep.toml");
    write_atomic(&sweep_file, &sweep_toml(&args))?;
    let sweep_out = args.out.join("sweep");
    let results = run_sweep(&sweep_file, &sweep_out)?;
    let report = args.out.join("report");
    let (experiments, benchmark) = experiment_results(&args.experiments)?;
    let mut pages = vec![sweep_out.join("results.json")];
    pages.extend(experiments);
    crate::report::write(&pages, &report, benchmark.as_deref(), None)?;
    println!("  report: {} (the committed benchmark first, then this sweep)", report.join("index.html").display());

    let mut finetuned = None;
    if args.full && synthetic {
        steps.next();
        finetuned = Some(finetune(&args)?);
    }
    steps.end();

    // What was found, and where everything is.
    let mut summary = format!("\nSummary ({} in all)\n", fmt_secs(steps.started.elapsed().as_secs_f64()));
    let benchmark = benchmark.map(|p| BenchmarkResults::read(&p)).transpose()?;
    match benchmark.as_ref().and_then(BenchmarkResults::headline) {
        Some(h) => summary += &format!("  benchmark (committed, nested cross-validation): {}\n", h.sentence()),
        None => summary += "  benchmark: no committed benchmark results with networks (--experiments)\n",
    }
    if let Some(line) = best_baseline(&paper_reports) {
        summary += &format!("  this run, KITTI, paper protocol: {line}\n");
    }
    summary += &format!(
        "  transfer gate, cv rht -> lht on KITTI: {}\n",
        if check.passed() { "PASS (within 5% and 0.05 m at every horizon)" } else { "FAIL" }
    );
    if let Some(line) = &finetuned {
        summary += &format!("  fine-tuned network: {line}\n");
    }
    summary += &format!(
        "  sweep: {} cells over {} test sets, {} models; verdicts and standings in {}\n",
        results.cells.len(),
        results.cells.iter().map(|c| c.cell.test_set.as_str()).collect::<std::collections::HashSet<_>>().len(),
        results.cells.iter().map(|c| c.cell.model.as_str()).collect::<std::collections::HashSet<_>>().len(),
        sweep_out.join("results.md").display()
    );
    summary += &format!("\nreport: {}\n", report.join("index.html").display());
    summary += &format!("baseline tables: {}\n", args.out.join("baselines.md").display());
    summary += &format!("renders: {}\n", renders.display());
    print!("{summary}");
    write_atomic(&args.out.join("summary.txt"), summary.trim_start())?;
    Ok(gate)
}

/// Top-1 ADE per horizon with its interval, one row per report (the same tracks in each).
fn ade_table(reports: &[AdeReport]) -> String {
    let Some(first) = reports.first() else { return String::new() };
    let mut out = format!("  {:<11}", "ADE (m)");
    for h in &first.horizons {
        out += &format!(" {:>19}", format!("{} s (n={})", h.horizon_s, h.n_tracks));
    }
    out.push('\n');
    for r in reports {
        let note = if r.predictor == "frozen" { "  (copying: a diagnostic)" } else { "" };
        out += &format!("  {:<11}", r.predictor);
        for h in &r.horizons {
            let e = h.ade;
            out += &format!(" {:>19}", format!("{:.2} [{:.2}, {:.2}]", e.mean, e.ci_low, e.ci_high));
        }
        out += note;
        out.push('\n');
    }
    out
}

/// The best baseline at the longest horizon of `reports` (frozen aside), in words.
fn best_baseline(reports: &[AdeReport]) -> Option<String> {
    let best = reports
        .iter()
        .filter(|r| r.predictor != "frozen")
        .filter_map(|r| r.horizons.last().map(|h| (r, h)))
        .min_by(|a, b| a.1.ade.mean.total_cmp(&b.1.ade.mean))?;
    let (r, h) = best;
    Some(format!(
        "best baseline at {} s is {} with {:.2} [{:.2}, {:.2}] m ({} tracks, intervals over tracks)",
        h.horizon_s, r.predictor, h.ade.mean, h.ade.ci_low, h.ade.ci_high, h.n_tracks
    ))
}

/// The middle frame of the first three scenes with a map, a vehicle of that frame as target,
/// as recorded and mirrored (left-hand traffic). Returns the number of files written.
fn render_examples(scenes: &[infer_sim::Scene], dir: &Path) -> anyhow::Result<usize> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let raster = infer_sim::Rasterizer::new(infer_sim::GridSpec::PAPER);
    let mut n = 0;
    for scene in scenes.iter().filter(|s| !s.map.is_empty()).take(3) {
        let f = scene.frames.len() / 2;
        let voi = scene.frames[f].agents.iter().find(|a| a.class.is_vehicle()).map(|a| a.id);
        for (s, tag) in [(scene.clone(), ""), (scene.mirrored(), "_mirrored")] {
            let g = raster.render(&s, f, voi);
            let p = dir.join(format!("{}_{f:04}{tag}.png", s.provenance.sequence));
            infer_sim::render::save_png(&infer_sim::render::to_rgb(&g), &p)?;
            n += 1;
        }
    }
    Ok(n)
}

/// The sweep's cells through local worker processes, with a progress bar; a short account of
/// what it found (its Markdown is in the sweep folder, not on the console).
fn run_sweep(file: &Path, out: &Path) -> anyhow::Result<crate::SweepResults> {
    let sweep = Sweep::load(file)?;
    let executor = infer_exec::Executor::Local { jobs: default_jobs() };
    let outcome = crate::sweep::run_with_progress(&sweep, out, &executor, false, "  ")
        .with_context(|| file.display().to_string())?;
    println!(
        "  {} cells ({} computed, {} cached): {}",
        outcome.cells,
        outcome.computed,
        outcome.cells - outcome.computed,
        out.join("results.md").display()
    );
    // One standing per test set: its first setting (the data as recorded, or its first shift).
    let mut seen = std::collections::HashSet::new();
    for s in outcome.results.standings.iter().filter(|s| seen.insert(s.test_set.clone())) {
        println!("  best on {} ({}) at {} s: {}, {}", s.test_set, s.setting, s.horizon_s, s.best(), s.answer());
    }
    Ok(outcome.results)
}

/// The sweeps' `results.json` files of the experiments the report shows, sorted by name, and
/// the benchmark's results (`benchmark.json`, shown first) when there are any; `none`: none.
fn experiment_results(dir: &Path) -> anyhow::Result<(Vec<PathBuf>, Option<PathBuf>)> {
    if dir.as_os_str() == "none" {
        return Ok((Vec::new(), None));
    }
    let mut benchmark = None;
    let entries = std::fs::read_dir(dir)
        .with_context(|| format!("reading the experiments' results in {} (--experiments)", dir.display()))?;
    let mut files = Vec::new();
    for e in entries {
        let path = e.with_context(|| format!("listing {}", dir.display()))?.path();
        if path.file_name().is_some_and(|n| n == BENCHMARK_FILE) {
            benchmark = Some(path);
        } else if path.extension().is_some_and(|x| x == "json") {
            files.push(path);
        }
    }
    files.sort();
    Ok((files, benchmark))
}

/// The benchmark's results among the experiments' (`infer benchmark --results`).
const BENCHMARK_FILE: &str = "benchmark.json";

/// The demo's sweep: the baselines (and with --full the learned models) on KITTI and, unless
/// skipped, the synthetic sets; fold 0 only when there are learned models (the fold they were
/// trained without), so every model is scored on the same tracks.
fn sweep_toml(args: &DemoArgs) -> String {
    let abs = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf()).display().to_string();
    let learned: &[PathBuf] = if args.full { &args.learned } else { &[] };
    let mut t = format!(
        "# Written by `infer demo`.\nname = \"demo\"\nfilter = \"loose\"\nbootstrap = {}\nkitti_root = {:?}\n",
        args.bootstrap.min(500),
        abs(&args.kitti.kitti_root)
    );
    if !learned.is_empty() {
        t += "only_fold = 0\n";
    }
    for b in BASELINES {
        let m = b.name();
        t += &format!("\n[[model]]\nname = \"{m}\"\nbaseline = \"{m}\"\ndomain = \"rht 10hz\"\n");
    }
    for dir in learned {
        let name = dir.file_name().map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into_owned());
        t += &format!("\n[[model]]\nname = {name:?}\ncheckpoint = {:?}\ndomain = \"rht 10hz\"\n", abs(dir));
    }
    t += "\n[[test_set]]\nname = \"kitti\"\ndata = \"kitti\"\n";
    if !args.no_synthetic {
        for name in ["town-grid-rht", "town-grid-lht"] {
            let dir = abs(&args.out.join("synthetic").join(name));
            t += &format!("\n[[test_set]]\nname = \"{name}\"\ndata = {dir:?}\n");
        }
    }
    t += "\n[axes]\nhandedness = [\"rht\", \"lht\"]\nframe_rate_hz = [10, 5]\n";
    t
}

/// Small right- and left-hand synthetic sets from the shipped town-grid scenarios: generated
/// (resumed if already there), one grid rendered, and scored by constant velocity on two folds
/// of the loose filter. Returns their Markdown tables.
fn synthetic_sets(args: &DemoArgs) -> anyhow::Result<String> {
    let raster = infer_sim::Rasterizer::new(infer_sim::GridSpec::PAPER);
    let mut md = String::new();
    for name in ["town-grid-rht", "town-grid-lht"] {
        let scenario = args.scenarios.join(format!("{name}.toml"));
        let out = args.out.join("synthetic").join(name);
        println!("  generating {} into {}", scenario.display(), out.display());
        let generation = crate::generation::Generation { scenario, out: out.clone(), shards: None, force: false };
        crate::generation::generate_with_progress(&generation, &infer_exec::Executor::Local { jobs: default_jobs() })?;
        let mut scoring = Scoring::new(Protocol::Paper);
        scoring.filter = EpisodeFilter::LOOSE;
        scoring.folds = 2;
        scoring.suite.bootstrap = args.bootstrap;
        let request = EvalRequest::new(
            ModelSpec::Baseline(Baseline::Cv),
            TestData::new(DataSource::Synthetic(out.clone())),
            scoring,
        );
        let loaded = request.scenes()?;
        if let Some(scene) = loaded.scenes.first() {
            let f = scene.frames.len() / 2;
            let voi = scene.frames[f].agents.first().map(|a| a.id);
            let p = args.out.join("renders").join(format!("{}_{f:04}.png", scene.provenance.sequence));
            infer_sim::render::save_png(&infer_sim::render::to_rgb(&raster.render(scene, f, voi)), &p)?;
        }
        let predictor = request.predictor(burn::tensor::Device::flex())?;
        let (report, _) = request.scoring.score(&loaded, predictor.as_ref(), &|| {})?;
        let last = report.horizons.iter().rev().find(|h| h.n_tracks > 0);
        match last {
            Some(h) => println!(
                "  cv on {name}: {} scenes, ADE {:.2} [{:.2}, {:.2}] m at {} s over {} tracks{}",
                loaded.scenes.len(),
                h.ade.mean,
                h.ade.ci_low,
                h.ade.ci_high,
                h.horizon_s,
                h.n_tracks,
                if h.n_tracks < 20 { " (a smoke test: too few tracks to compare models)" } else { "" }
            ),
            None => println!("  cv on {name}: {} scenes, no track long enough to score", loaded.scenes.len()),
        }
        md += &format!("\n# Constant velocity on synthetic {name}\n\n{}", report.to_markdown());
    }
    Ok(md)
}

/// Fine-tunes the committed checkpoint for one epoch on the right-hand synthetic set, scores it
/// on the KITTI fold it was trained without, and shows its left/right transfer (informational:
/// the demo's verdict is the baseline gate). Returns the line for the summary.
fn finetune(args: &DemoArgs) -> anyhow::Result<String> {
    let data = args.out.join("synthetic").join("town-grid-rht");
    let run = args.out.join("finetune");
    println!("  fine-tuning {} on {}", args.checkpoint.display(), data.display());
    let data_args = DataArgs { data: data.display().to_string(), kitti: args.kitti.clone() };
    crate::training::train(crate::training::TrainRequest::short_fine_tune(&args.checkpoint, data_args, &run)?)?;
    let best = infer_model::checkpoint::best(&run);
    let kitti = args.kitti.source();
    let mut scoring = Scoring::new(Protocol::Paper);
    scoring.only_fold = Some(0);
    scoring.suite.bootstrap = 200;
    let request = EvalRequest::new(ModelSpec::Checkpoint(best.clone()), TestData::new(kitti), scoring);
    let (report, _) = request.run(burn::tensor::Device::flex(), &|| {})?;
    write_atomic(&args.out.join("finetuned_kitti_fold0.json"), &report.to_json())?;
    print!("{}", ade_table(std::slice::from_ref(&report)));
    let check = crate::gates::gate(&crate::gates::TransferArgs::on_kitti(
        &best.display().to_string(),
        &args.kitti,
        Some(0),
        Some(1.25),
        None,
    ))?;
    for line in check.to_table().lines() {
        println!("  {line}");
    }
    let h = report.horizons.last().context("the report has no horizon")?;
    Ok(format!(
        "{} on KITTI fold 0: ADE {:.2} [{:.2}, {:.2}] m at {} s ({} tracks); its rht -> lht gate {} (informational)",
        best.display(),
        h.ade.mean,
        h.ade.ci_low,
        h.ade.ci_high,
        h.horizon_s,
        h.n_tracks,
        if check.passed() { "passes" } else { "fails" }
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_times_read_as_seconds_then_minutes() {
        assert_eq!(fmt_secs(51.14), "51.1 s");
        assert_eq!(fmt_secs(119.6), "2 min 00 s");
        assert_eq!(fmt_secs(754.2), "12 min 34 s");
    }
}
