//! `infer generate`: a synthetic dataset from a scenario file, one worker process per shard.
//!
//! libsumo runs one simulation per process, so the parent never embeds Python: it spawns
//! `infer generate-shard` children (at most `--jobs` at a time), each simulating one shard
//! and writing it atomically, and records each finished shard in the manifest. Shard `i`
//! depends only on the scenario and `i`, so the dataset is the same whatever `--jobs` is, and a
//! rerun after an interruption makes only the shards the manifest lacks.

use std::io::BufRead;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Mutex, mpsc};
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use infer_sim::synth::shard::{self, Manifest, ShardEntry};
use infer_sim::synth::{Scenario, SumoInstall};

#[derive(Args, Debug)]
pub struct GenerateArgs {
    /// Scenario file (TOML; see scenarios/ and the README for the schema).
    #[arg(value_name = "SCENARIO.toml")]
    scenario: PathBuf,
    /// Dataset folder (created; an existing one of the same scenario is resumed).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Worker processes (one simulation each at a time).
    #[arg(long, short, default_value_t = default_jobs(), value_parser = super::at_least_one)]
    jobs: usize,
    /// Make this many shards instead of the scenario's `output.shards` (a quick look). Fewer
    /// than --out already holds is refused unless --force (which deletes the extra shards).
    #[arg(long, value_name = "N")]
    shards: Option<u32>,
    /// Replace a dataset of a different scenario found in --out, start over where its manifest
    /// is unreadable, or shrink it to --shards.
    #[arg(long)]
    force: bool,
}

/// Process groups of the running workers, for the interrupt handler.
static WORKER_GROUPS: Mutex<Vec<u32>> = Mutex::new(Vec::new());

/// Workers lead their own process groups, so that a failed one can be stopped with the SUMO
/// tools it started; that also keeps the terminal's Ctrl-C from reaching them, so the parent
/// forwards it (and SIGTERM). What they leave behind is cleared by the next run.
fn forward_interrupts() {
    let _ = ctrlc::try_set_handler(|| {
        for pgid in WORKER_GROUPS.lock().map(|g| g.clone()).unwrap_or_default() {
            kill_group(pgid);
        }
        std::process::exit(130);
    });
}

fn track_group(pgid: u32, running: bool) {
    if let Ok(mut g) = WORKER_GROUPS.lock() {
        g.retain(|p| *p != pgid);
        if running {
            g.push(pgid);
        }
    }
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
    generate(&GenerateArgs { scenario: scenario.to_path_buf(), out: out.to_path_buf(), jobs, shards, force: false })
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
    forward_interrupts();
    let (tx, rx) = mpsc::channel::<(u32, Option<WorkerMessage>)>();
    let exe = std::env::current_exe().context("locating the infer executable")?;
    let mut queue = pending.clone().into_iter();
    let mut running: Vec<(u32, std::process::Child, f64)> = Vec::new();
    let (mut new_scenes, mut new_frames, mut finished) = (0usize, 0usize, 0usize);
    let jobs = args.jobs.max(1);
    let update = |bar: &ProgressBar, finished: usize, scenes: usize, frames: usize| {
        let secs = started.elapsed().as_secs_f64().max(1e-3);
        bar.set_prefix(format!("shards {}/{}", finished + done.len(), scenario.output.shards));
        bar.set_message(format!("{scenes} scenes, {frames} frames, {:.0} frames/s", frames as f64 / secs));
    };
    update(&bar, 0, 0, 0);
    loop {
        while running.len() < jobs {
            let Some(i) = queue.next() else { break };
            // Each worker leads its own process group, so stopping it stops the SUMO tools
            // it started too.
            let mut child = Command::new(&exe)
                .args(["generate-shard", "--shard", &i.to_string(), "--out"])
                .arg(&args.out)
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .process_group(0)
                .spawn()
                .context("starting a generate worker")?;
            track_group(child.id(), true);
            let out = child.stdout.take().expect("piped");
            let tx = tx.clone();
            std::thread::spawn(move || {
                for line in std::io::BufReader::new(out).lines().map_while(Result::ok) {
                    if let Ok(m) = serde_json::from_str::<WorkerMessage>(&line) {
                        let _ = tx.send((i, Some(m)));
                    }
                }
                let _ = tx.send((i, None));
            });
            running.push((i, child, 0.0));
        }
        if running.is_empty() {
            break;
        }
        let (i, msg) = rx.recv().expect("a worker thread holds a sender");
        let slot = running.iter().position(|(j, _, _)| *j == i).expect("message from a running worker");
        match msg {
            Some(WorkerMessage::Progress(t)) => {
                bar.inc((t - running[slot].2).max(0.0) as u64);
                running[slot].2 = t.max(running[slot].2);
            }
            Some(WorkerMessage::Done(entry, sumo_version)) => {
                bar.inc((sim_per_shard - running[slot].2).max(0.0) as u64);
                running[slot].2 = sim_per_shard;
                new_scenes += entry.scenes;
                new_frames += entry.frames;
                finished += 1;
                manifest.sumo_version = sumo_version;
                manifest.record(entry);
                shard::write_manifest(&args.out, &manifest)?;
                update(&bar, finished, new_scenes, new_frames);
            }
            None => {
                let (_, child, _) = running.remove(slot);
                let pid = child.id();
                let output = child.wait_with_output().context("waiting for a generate worker")?;
                track_group(pid, false);
                if !output.status.success() {
                    // A worker that died (killed, out of memory) leaves the SUMO tools it
                    // started running in its group.
                    kill_group(pid);
                    bar.abandon();
                    for (_, mut c, _) in running {
                        kill_group(c.id());
                        // The worker itself directly too, so the wait cannot hang without kill(1).
                        let _ = c.kill();
                        let _ = c.wait();
                    }
                    // Every worker's .work-* folder and temporary files.
                    let _ = shard::remove_temporaries(&args.out);
                    bail!(
                        "shard {i} failed ({}){}; the {} finished shards are kept, rerun to resume",
                        describe_exit(&output.status),
                        last_line(&String::from_utf8_lossy(&output.stderr)).map_or(String::new(), |l| format!(": {l}")),
                        manifest.shards.len(),
                    );
                }
            }
        }
    }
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

/// Sends SIGKILL to the process group `pgid` (a worker and the SUMO tools it started), through
/// kill(1) since the crate has no unsafe code; a group that is gone is no error.
fn kill_group(pgid: u32) {
    let _ = Command::new("kill")
        .args(["-KILL", "--", &format!("-{pgid}")])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
}

/// How a worker ended, in words (`exit status 1`, `killed by signal 9`).
fn describe_exit(status: &std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(sig)) => format!("killed by signal {sig}"),
        _ => status.to_string(),
    }
}

/// The last non-empty line of a worker's stderr (an error's message, a traceback's exception).
fn last_line(stderr: &str) -> Option<String> {
    let line = stderr.lines().map(str::trim).rfind(|l| !l.is_empty())?;
    Some(line.strip_prefix("Error: ").unwrap_or(line).to_string())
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
