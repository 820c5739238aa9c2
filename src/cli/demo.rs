//! `infer demo`: the main job, end to end on the KITTI folder and small synthetic sets.

use std::path::PathBuf;

use clap::{Args, Parser};

use super::eval::{EvalArgs, PredictorName, ProtocolArg, score};
use super::{KittiArgs, write_atomic};
use infer_experiment::LoadedScenes;

#[derive(Args, Debug)]
pub struct DemoArgs {
    #[command(flatten)]
    kitti: KittiArgs,
    /// Output folder (summary, PNG renderings, one JSON + Markdown report per run, and
    /// `baselines.md` with every table).
    #[arg(long, value_name = "DIR", default_value = "out/demo")]
    out: PathBuf,
    /// Bootstrap resamples for the intervals.
    #[arg(long, default_value_t = 1000, value_parser = super::at_least_one)]
    bootstrap: usize,
    /// Folder of the shipped scenarios (the synthetic part uses town-grid-rht and -lht).
    #[arg(long, value_name = "DIR", default_value = "scenarios")]
    scenarios: PathBuf,
    /// Skip the synthetic part (no SUMO needed).
    #[arg(long)]
    no_synthetic: bool,
    /// The committed INFER-Skip checkpoint, fine-tuned briefly on the right-hand synthetic set.
    #[arg(long, value_name = "DIR", default_value = "models/infer-skip-cv-prior-kitti-64")]
    checkpoint: PathBuf,
    /// Learned models the sweep and its report score beside the baselines (repeatable). All
    /// of them were trained with KITTI fold 0 held out, so the sweep scores fold 0 only.
    #[arg(
        long,
        value_name = "CHECKPOINT",
        default_values = ["models/infer-skip-mean-position-kitti-64", "models/infer-skip-paper-network-kitti-64"]
    )]
    learned: Vec<PathBuf>,
    /// Results of the experiments (each a `results.json` of `infer sweep`, committed with the
    /// README's tables) shown as sections of the report below the demo's own sweep: their
    /// best models and verdicts. Every `*.json` of the folder, by name; `none` for none.
    #[arg(long, value_name = "DIR|none", default_value = "experiments/results")]
    experiments: PathBuf,
}

pub fn run(args: DemoArgs) -> anyhow::Result<i32> {
    let data = args.kitti.load()?;
    let summary = super::data::summary_table(&data);
    print!("{summary}");
    write_atomic(&args.out.join("summary.txt"), &summary)?;

    // A few grids to look at: the middle frame of the first three scenes with a map, with a
    // vehicle of that frame as VoI, and the same frame mirrored (left-hand traffic).
    let renders = args.out.join("renders");
    std::fs::create_dir_all(&renders)?;
    let raster = infer_sim::Rasterizer::new(infer_sim::GridSpec::PAPER);
    for scene in data.scenes.iter().filter(|s| !s.map.is_empty()).take(3) {
        let f = scene.frames.len() / 2;
        let voi = scene.frames[f].agents.iter().find(|a| a.class.is_vehicle()).map(|a| a.id);
        for (s, tag) in [(scene.clone(), ""), (scene.mirrored(), "_mirrored")] {
            let g = raster.render(&s, f, voi);
            let p = renders.join(format!("{}_{f:04}{tag}.png", s.provenance.sequence));
            infer_sim::render::save_png(&infer_sim::render::to_rgb(&g), &p)?;
        }
    }

    let base = EvalArgs::defaults();
    let kitti = LoadedScenes { scenes: data.scenes, name: "kitti".into(), ..Default::default() };
    let mut all = String::from("# Baselines on the KITTI folder\n\n");
    for protocol in [ProtocolArg::Paper, ProtocolArg::Strict] {
        for predictor in [PredictorName::Cv, PredictorName::Ctrv, PredictorName::Markov, PredictorName::Frozen] {
            let mut run = EvalArgs { predictor, protocol, bootstrap: args.bootstrap, ..base.clone() };
            run.data.kitti = args.kitti.clone();
            let report = score(&run, &kitti, super::eval::build_predictor(&run)?.as_ref())?.0;
            print!("\n{}", report.to_table());
            let stem = format!("{}_{}", report.predictor, report.protocol.name());
            write_atomic(&args.out.join(format!("{stem}.json")), &report.to_json())?;
            write_atomic(&args.out.join(format!("{stem}.md")), &report.to_markdown())?;
            all += &report.to_markdown();
            all.push('\n');
        }
    }
    if !args.no_synthetic {
        all += &synthetic(&args, &base, &raster)?;
    }
    write_atomic(&args.out.join("baselines.md"), &all)?;

    // The gate and the report, as a user would run them: the left/right transfer gate on
    // KITTI, then a sweep of the baselines over KITTI and the synthetic sets in both
    // handednesses at 10 and 5 Hz, and its HTML report.
    println!();
    let kitti_root = args.kitti.kitti_root.display().to_string();
    let gate = run_cli(&[
        "check",
        "transfer",
        "--kitti-root",
        &kitti_root,
        "--model",
        "cv",
        "--train-domain",
        "rht",
        "--test-domain",
        "lht",
        "--max-ratio",
        "1.05",
        "--max-gap-m",
        "0.05",
    ])?;
    let sweep_file = args.out.join("sweep.toml");
    write_atomic(&sweep_file, &sweep_toml(&args))?;
    let sweep_out = args.out.join("sweep");
    let (sweep_s, sweep_out_s) = (sweep_file.display().to_string(), sweep_out.display().to_string());
    run_cli(&["sweep", &sweep_s, "--out", &sweep_out_s])?;
    let report = args.out.join("report");
    let (results, report_s) = (sweep_out.join("results.json").display().to_string(), report.display().to_string());
    let (experiments, benchmark) = experiment_results(&args.experiments)?;
    let mut argv = vec!["report", &results];
    argv.extend(experiments.iter().map(String::as_str));
    argv.extend(["--out", &report_s]);
    if let Some(b) = &benchmark {
        argv.extend(["--benchmark", b.as_str()]);
    }
    run_cli(&argv)?;
    if !args.no_synthetic {
        finetune(&args, &kitti_root)?;
    }
    println!("\nbaseline tables: {}", args.out.join("baselines.md").display());
    println!("report: {}", report.join("index.html").display());
    Ok(gate)
}

/// The sweeps' `results.json` files of the experiments the report shows, sorted by name, and
/// the benchmark's results (`benchmark.json`, shown first) when there are any; `none`: none.
fn experiment_results(dir: &std::path::Path) -> anyhow::Result<(Vec<String>, Option<String>)> {
    use anyhow::Context;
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
            benchmark = Some(path.display().to_string());
        } else if path.extension().is_some_and(|x| x == "json") {
            files.push(path.display().to_string());
        }
    }
    files.sort();
    println!(
        "experiments shown in the report: {}",
        if files.is_empty() { "none".to_string() } else { files.join(", ") }
    );
    Ok((files, benchmark))
}

/// The benchmark's results among the experiments' (`infer benchmark --results`).
const BENCHMARK_FILE: &str = "benchmark.json";

/// Runs an `infer` subcommand in this process, as if from the command line.
fn run_cli(argv: &[&str]) -> anyhow::Result<i32> {
    let cli = super::Cli::try_parse_from(std::iter::once("infer").chain(argv.iter().copied()))?;
    super::run(cli)
}

/// The demo's sweep: the baselines and the learned models on KITTI and, unless skipped, the
/// synthetic sets; fold 0 only when there are learned models (the fold they were trained
/// without), so every model is scored on the same tracks.
fn sweep_toml(args: &DemoArgs) -> String {
    let abs = |p: &std::path::Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf()).display().to_string();
    let mut t = format!(
        "# Written by `infer demo`.\nname = \"demo\"\nfilter = \"loose\"\nbootstrap = {}\nkitti_root = {:?}\n",
        args.bootstrap.min(500),
        abs(&args.kitti.kitti_root)
    );
    if !args.learned.is_empty() {
        t += "only_fold = 0\n";
    }
    for m in ["cv", "ctrv", "markov", "frozen"] {
        t += &format!("\n[[model]]\nname = \"{m}\"\nbaseline = \"{m}\"\ndomain = \"rht 10hz\"\n");
    }
    for dir in &args.learned {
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
/// (resumed if already there), rendered, and scored by constant velocity.
fn synthetic(args: &DemoArgs, base: &EvalArgs, raster: &infer_sim::Rasterizer) -> anyhow::Result<String> {
    let mut md = String::new();
    for name in ["town-grid-rht", "town-grid-lht"] {
        let scenario = args.scenarios.join(format!("{name}.toml"));
        let out = args.out.join("synthetic").join(name);
        println!("\ngenerating {} into {}", scenario.display(), out.display());
        super::generate::generate_dataset(&scenario, &out, super::generate::default_jobs(), None)?;
        let mut run = EvalArgs {
            predictor: PredictorName::Cv,
            protocol: ProtocolArg::Paper,
            bootstrap: args.bootstrap,
            folds: 2,
            filter: super::eval::FilterArg::Loose,
            ..base.clone()
        };
        run.data.data = out.display().to_string();
        let loaded: LoadedScenes = super::eval::load_scenes(&run)?;
        let scenes = &loaded.scenes;
        if let Some(scene) = scenes.first() {
            let f = scene.frames.len() / 2;
            let voi = scene.frames[f].agents.first().map(|a| a.id);
            let p = args.out.join("renders").join(format!("{}_{f:04}.png", scene.provenance.sequence));
            infer_sim::render::save_png(&infer_sim::render::to_rgb(&raster.render(scene, f, voi)), &p)?;
        }
        let report = score(&run, &loaded, super::eval::build_predictor(&run)?.as_ref())?.0;
        print!("\n{}", report.to_table());
        md += &format!("\n# Constant velocity on synthetic {name}\n\n{}", report.to_markdown());
    }
    Ok(md)
}

/// Fine-tunes the committed checkpoint for one epoch on the right-hand synthetic set, scores it
/// on the KITTI fold it was trained without, and shows its left/right transfer (informational:
/// the demo's verdict is the baseline gate above).
fn finetune(args: &DemoArgs, kitti_root: &str) -> anyhow::Result<()> {
    use anyhow::Context;
    let cfg = infer_model::checkpoint::load_config(&args.checkpoint)
        .with_context(|| format!("reading the committed checkpoint {}", args.checkpoint.display()))?;
    let m = &cfg.model;
    let data = args.out.join("synthetic").join("town-grid-rht").display().to_string();
    let run = args.out.join("finetune");
    let (ckpt, run_s) = (args.checkpoint.display().to_string(), run.display().to_string());
    let (size, res, sigma) = (m.grid_size.to_string(), m.resolution.to_string(), m.target_sigma.to_string());
    println!("\nfine-tuning {ckpt} for one epoch on {data}");
    run_cli(&[
        "train",
        "--init",
        &ckpt,
        "--data",
        &data,
        "--out",
        &run_s,
        // The demo fine-tunes afresh on every run.
        "--force",
        "--epochs",
        "1",
        "--curriculum-epochs",
        "0",
        "--grid-size",
        &size,
        "--resolution",
        &res,
        "--target-sigma",
        &sigma,
        "--batch-size",
        "4",
        "--lr",
        "1e-4",
        "--filter",
        "loose",
        // One window per run keeps the demo's epoch short.
        "--window-stride-s",
        "0",
        "--folds",
        "3",
        "--val-fold",
        "1",
        "--test-fold",
        "0",
    ])?;
    let best = run.join("best").display().to_string();
    let json = args.out.join("finetuned_kitti_fold0.json").display().to_string();
    println!();
    run_cli(&[
        "eval",
        "--kitti-root",
        kitti_root,
        "--predictor",
        "infer-skip",
        "--checkpoint",
        &best,
        "--only-fold",
        "0",
        "--bootstrap",
        "200",
        "--json",
        &json,
    ])?;
    println!();
    let verdict = run_cli(&[
        "check",
        "transfer",
        "--kitti-root",
        kitti_root,
        "--model",
        &best,
        "--only-fold",
        "0",
        "--max-ratio",
        "1.25",
    ])?;
    println!("(fine-tuned network's gate: exit {verdict}; informational)");
    Ok(())
}
