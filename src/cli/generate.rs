//! `infer generate`: a synthetic dataset from a scenario file, one worker process per shard.
//!
//! libsumo runs one simulation per process, so the parent never embeds Python: it runs
//! `infer generate-shard` workers through an executor (local processes, at most `--jobs` at a
//! time, or Ray tasks), each simulating one shard and writing it atomically into the output
//! folder, and records each finished shard in the manifest. Shard `i` depends only on the
//! scenario and `i`, so the dataset is the same bytes whatever `--jobs` or the executor is, and
//! a rerun after an interruption makes only the shards the manifest lacks.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use infer_exec::{Event, Executor, Task, TaskFailure};
use infer_sim::synth::shard::{self, Manifest, ShardEntry};
use infer_sim::synth::{Scenario, SumoInstall};

use super::ExecutorArgs;

#[derive(Args, Debug)]
pub struct GenerateArgs {
    /// Scenario file (TOML; see scenarios/ and the README for the schema).
    #[arg(value_name = "SCENARIO.toml")]
    scenario: PathBuf,
    /// Dataset folder (created; an existing one of the same scenario is resumed).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    #[command(flatten)]
    exec: ExecutorArgs,
    /// Make this many shards instead of the scenario's `output.shards` (a quick look). Fewer
    /// than --out already holds is refused unless --force (which deletes the extra shards).
    #[arg(long, value_name = "N")]
    shards: Option<u32>,
    /// Replace a dataset of a different scenario found in --out, start over where its manifest
    /// is unreadable, or shrink it to --shards.
    #[arg(long)]
    force: bool,
}

pub fn default_jobs() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// The hidden worker: one shard.
#[derive(Args, Debug)]
pub struct ShardArgs {
    /// Dataset folder holding scenario.toml.
    #[arg(long)]
    out: PathBuf,
    /// Shard index.
    #[arg(long)]
    shard: u32,
}

/// What a worker prints, one JSON object per line.
#[derive(Serialize, Deserialize)]
enum WorkerMessage {
    /// Simulated seconds so far.
    Progress(f64),
    /// The shard is written.
    Done(ShardEntry, String),
}

pub fn run(args: GenerateArgs) -> anyhow::Result<i32> {
    generate(&args)?;
    Ok(0)
}

/// Makes (or completes) the dataset `out` of `scenario`; the library face of `infer generate`.
pub fn generate_dataset(scenario: &Path, out: &Path, jobs: usize, shards: Option<u32>) -> anyhow::Result<()> {
    generate(&GenerateArgs {
        scenario: scenario.to_path_buf(),
        out: out.to_path_buf(),
        exec: ExecutorArgs::local(jobs),
        shards,
        force: false,
    })
}

fn generate(args: &GenerateArgs) -> anyhow::Result<()> {
    let bytes = std::fs::read(&args.scenario).with_context(|| format!("reading {}", args.scenario.display()))?;
    let mut scenario = Scenario::load(&args.scenario)?;
    if let Some(n) = args.shards {
        anyhow::ensure!(n >= 1, "--shards must be at least 1");
        scenario.output.shards = n;
    }
    let install = SumoInstall::locate()?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    shard::remove_temporaries(&args.out)?;
    let found = match shard::read_manifest(&args.out) {
        Ok(m) => m,
        Err(e) if args.force => {
            eprintln!("--force: starting over ({e})");
            None
        }
        Err(e) => bail!("{e}\nthe manifest is unreadable: --force deletes the dataset's shards and starts over"),
    };
    let mut manifest = match found {
        Some(m) if m.scenario_sha256 == shard::sha256_hex(&bytes) => m,
        Some(m) if !args.force => bail!(
            "{} holds a dataset of another scenario ({}, sha256 {}); use another --out, or --force to replace it",
            args.out.display(),
            m.name,
            &m.scenario_sha256[..12]
        ),
        _ => {
            remove_shard_files(&args.out, |_| true)?;
            Manifest::new(&scenario, &bytes, install.version())
        }
    };
    // Fewer shards than the folder holds would silently shrink the dataset.
    let planned = scenario.output.shards;
    let extra: Vec<u32> = manifest.shards.iter().map(|e| e.index).filter(|i| *i >= planned).collect();
    if !extra.is_empty() {
        if !args.force {
            bail!(
                "{} holds {} shards; making {planned} would drop shards {}: use another --out, or --force to shrink it",
                args.out.display(),
                manifest.shards.len(),
                fmt_indices(&extra)
            );
        }
        eprintln!("--force: shrinking to {planned} shards (deleting shards {})", fmt_indices(&extra));
        remove_shard_files(&args.out, |i| i >= planned)?;
    }
    manifest.shards_planned = planned;
    // Keep only listed shards whose file is there with the recorded hash.
    let listed = std::mem::take(&mut manifest.shards);
    for e in listed {
        let ok = std::fs::read(args.out.join(&e.file)).is_ok_and(|b| shard::sha256_hex(&b) == e.sha256);
        if ok && e.index < planned {
            manifest.record(e);
        }
    }
    shard::write_atomic(&args.out.join(shard::SCENARIO_COPY), &bytes)?;
    shard::write_manifest(&args.out, &manifest)?;
    let done: Vec<u32> = manifest.shards.iter().map(|e| e.index).collect();
    let pending: Vec<u32> = (0..scenario.output.shards).filter(|i| !done.contains(i)).collect();
    if !done.is_empty() {
        eprintln!("resuming: {} of {} shards already made", done.len(), scenario.output.shards);
    }

    let sim_per_shard = scenario.simulation.warmup_s + scenario.simulation.duration_s;
    let bar = ProgressBar::new((pending.len() as f64 * sim_per_shard).ceil() as u64);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} s simulated  {msg}  eta {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let started = Instant::now();
    let executor = args.exec.executor()?;
    let exe = std::env::current_exe().context("locating the infer executable")?;
    // Absolute, so a worker on another machine (Ray) writes to the same shared folder.
    let out_dir = std::path::absolute(&args.out).with_context(|| format!("resolving {}", args.out.display()))?;
    let out_arg = out_dir.to_str().with_context(|| format!("{} is not UTF-8", out_dir.display()))?.to_string();
    let tasks = pending
        .iter()
        .map(|i| {
            let args = ["generate-shard", "--shard", &i.to_string(), "--out", &out_arg].map(String::from).to_vec();
            Task::new(&exe, args)
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    // Simulated seconds reported so far, per task.
    let mut simulated = vec![0.0f64; tasks.len()];
    let (mut new_scenes, mut new_frames, mut finished) = (0usize, 0usize, 0usize);
    let update = |bar: &ProgressBar, finished: usize, scenes: usize, frames: usize| {
        let secs = started.elapsed().as_secs_f64().max(1e-3);
        bar.set_prefix(format!("shards {}/{}", finished + done.len(), scenario.output.shards));
        bar.set_message(format!("{scenes} scenes, {frames} frames, {:.0} frames/s", frames as f64 / secs));
    };
    update(&bar, 0, 0, 0);
    let result = executor.run(&tasks, &mut |event| {
        let (k, line) = match event {
            Event::Ready(what) => {
                if matches!(executor, Executor::Ray(_)) {
                    bar.suspend(|| eprintln!("running {} shards on the {what}", tasks.len()));
                }
                return Ok(());
            }
            Event::Retry(what) => {
                bar.suspend(|| eprintln!("Ray: {what}"));
                return Ok(());
            }
            Event::Line(k, line) => (k, line),
            Event::Done(_) => return Ok(()),
        };
        match serde_json::from_str::<WorkerMessage>(&line) {
            Ok(WorkerMessage::Progress(t)) => {
                bar.inc((t - simulated[k]).max(0.0) as u64);
                simulated[k] = t.max(simulated[k]);
            }
            Ok(WorkerMessage::Done(entry, sumo_version)) => {
                bar.inc((sim_per_shard - simulated[k]).max(0.0) as u64);
                simulated[k] = sim_per_shard;
                new_scenes += entry.scenes;
                new_frames += entry.frames;
                finished += 1;
                manifest.sumo_version = sumo_version;
                manifest.record(entry);
                shard::write_manifest(&args.out, &manifest)?;
                update(&bar, finished, new_scenes, new_frames);
            }
            // Not a message of ours (a library writing to stdout).
            Err(_) => {}
        }
        Ok(())
    });
    if let Err(e) = result {
        bar.abandon();
        // Every worker's .work-* folder and temporary files.
        let _ = shard::remove_temporaries(&args.out);
        let Some(f) = e.downcast_ref::<TaskFailure>() else { return Err(e) };
        bail!(
            "shard {} failed ({}){}; the {} finished shards are kept, rerun to resume",
            pending[f.task],
            f.exit,
            f.last_line().map_or(String::new(), |l| format!(": {l}")),
            manifest.shards.len(),
        );
    }
    // What killed attempts that Ray retried left behind.
    shard::remove_temporaries(&args.out)?;
    bar.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    println!(
        "{}: {} shards ({} new), {} scenes, {} frames; new work in {:.1} s = {:.2} scenes/s, {:.0} frames/s",
        args.out.display(),
        manifest.shards.len(),
        finished,
        manifest.scenes,
        manifest.frames,
        secs,
        new_scenes as f64 / secs.max(1e-9),
        new_frames as f64 / secs.max(1e-9)
    );
    Ok(())
}

pub fn run_shard(args: ShardArgs) -> anyhow::Result<i32> {
    let scenario = Scenario::load(&args.out.join(shard::SCENARIO_COPY))?;
    let install = SumoInstall::locate()?;
    let work = work_dir(&args.out, args.shard);
    let emit = |m: &WorkerMessage| println!("{}", serde_json::to_string(m).expect("serialisable"));
    let result =
        shard::generate_shard(&install, &scenario, args.shard, &work, &mut |t| emit(&WorkerMessage::Progress(t)));
    let _ = std::fs::remove_dir_all(&work);
    let file = result?;
    let entry = shard::write_shard(&args.out, &file)?;
    emit(&WorkerMessage::Done(entry, format!("{} (eclipse-sumo {})", file.sumo_version, install.version())));
    Ok(0)
}

/// Shard `1, 3` or `2-9`: a list of indices, ranges collapsed.
fn fmt_indices(v: &[u32]) -> String {
    match v {
        [] => String::new(),
        [one] => one.to_string(),
        _ if v.windows(2).all(|w| w[1] == w[0] + 1) => format!("{}-{}", v[0], v[v.len() - 1]),
        _ => v.iter().map(u32::to_string).collect::<Vec<_>>().join(", "),
    }
}

/// Deletes the shard files of `dir` whose index passes `pick`.
fn remove_shard_files(dir: &Path, pick: impl Fn(u32) -> bool) -> anyhow::Result<()> {
    for e in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))?.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let index = name.strip_prefix("shard-").and_then(|r| r.split('.').next()).and_then(|n| n.parse::<u32>().ok());
        if index.is_some_and(&pick) {
            std::fs::remove_file(e.path()).with_context(|| format!("deleting {}", e.path().display()))?;
        }
    }
    Ok(())
}

/// SUMO's scratch files for shard `i` (removed when it is done).
fn work_dir(out: &Path, i: u32) -> PathBuf {
    out.join(format!(".work-{i:05}"))
}
