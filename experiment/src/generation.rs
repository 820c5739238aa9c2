//! Making a synthetic dataset: which shards a folder still needs, the worker processes that
//! simulate them (libsumo runs one simulation per process, so the parent never embeds Python)
//! and the manifest that records each as it lands. Shard `i` depends only on the scenario and
//! `i`, so the dataset is the same bytes whatever the executor, and a rerun after an
//! interruption makes only the shards the manifest lacks.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};

use infer_exec::{Event, Executor, TaskFailure};
use infer_sim::synth::shard::{self, Manifest, ShardEntry};
use infer_sim::synth::{Scenario, SumoInstall};

use crate::lock::FolderLock;
use crate::worker::{Job, WorkerMessage, WorkerRequest};

/// A dataset to make (or complete).
#[derive(Clone, Debug)]
pub struct Generation {
    /// The scenario file.
    pub scenario: PathBuf,
    /// The dataset folder.
    pub out: PathBuf,
    /// Make this many shards instead of the scenario's `output.shards`.
    pub shards: Option<u32>,
    /// Replace a dataset of another scenario, start over where the manifest is unreadable, or
    /// shrink the folder to fewer shards.
    pub force: bool,
}

/// What [`Generation::plan`] found and decided.
#[derive(Debug)]
pub struct GenerationPlan {
    /// The scenario, with the shard count asked for.
    pub scenario: Scenario,
    /// The manifest as it stands: the verified shards already made.
    pub manifest: Manifest,
    /// The shards still to make.
    pub pending: Vec<u32>,
    /// What was done to the folder to get here (`--force` starting over or shrinking it).
    pub notes: Vec<String>,
    /// The folder is this run's until the plan is run or dropped.
    lock: FolderLock,
}

/// What the run reports as it goes.
#[derive(Debug)]
pub enum GenerationEvent<'a> {
    /// The executor is ready (a Ray cluster's description).
    Ready(&'a str),
    /// Ray retried a task.
    Retry(&'a str),
    /// Simulated seconds advanced by this much in some shard.
    Simulated(f64),
    /// A shard landed and is in the manifest.
    Shard(&'a ShardEntry),
}

impl Generation {
    /// Reads the scenario and the folder, and decides which shards to make: an existing
    /// dataset of the same scenario resumes (only listed shards whose file has the recorded
    /// hash count as made); one of another scenario, an unreadable manifest, or fewer shards
    /// than the folder holds are refused unless `force`. Writes the scenario copy and the
    /// reconciled manifest.
    pub fn plan(&self) -> anyhow::Result<GenerationPlan> {
        let bytes = std::fs::read(&self.scenario).with_context(|| format!("reading {}", self.scenario.display()))?;
        let mut scenario = Scenario::load(&self.scenario)?;
        if let Some(n) = self.shards {
            anyhow::ensure!(n >= 1, "--shards must be at least 1");
            scenario.output.shards = n;
        }
        let install = SumoInstall::locate()?;
        let out = &self.out;
        // Before anything is cleared: the work folders may be another live run's.
        let lock = FolderLock::acquire(out, "infer generate")?;
        shard::remove_temporaries(out)?;
        let mut notes = Vec::new();
        let found = match shard::read_manifest(out) {
            Ok(m) => m,
            Err(e) if self.force => {
                notes.push(format!("--force: starting over ({e})"));
                None
            }
            Err(e) => bail!("{e}\nthe manifest is unreadable: --force deletes the dataset's shards and starts over"),
        };
        let mut manifest = match found {
            Some(m) if m.scenario_sha256 == shard::sha256_hex(&bytes) => m,
            Some(m) if !self.force => bail!(
                "{} holds a dataset of another scenario ({}, sha256 {}); use another --out, or --force to replace it",
                out.display(),
                m.name,
                &m.scenario_sha256[..12]
            ),
            _ => {
                remove_shard_files(out, |_| true)?;
                Manifest::new(&scenario, &bytes, install.version())
            }
        };
        // Fewer shards than the folder holds would silently shrink the dataset.
        let planned = scenario.output.shards;
        let extra: Vec<u32> = manifest.shards.iter().map(|e| e.index).filter(|i| *i >= planned).collect();
        if !extra.is_empty() {
            if !self.force {
                bail!(
                    "{} holds {} shards; making {planned} would drop shards {}: use another --out, or --force to shrink it",
                    out.display(),
                    manifest.shards.len(),
                    fmt_indices(&extra)
                );
            }
            notes.push(format!("--force: shrinking to {planned} shards (deleting shards {})", fmt_indices(&extra)));
            remove_shard_files(out, |i| i >= planned)?;
        }
        manifest.shards_planned = planned;
        // Keep only listed shards whose file is there with the recorded hash.
        let listed = std::mem::take(&mut manifest.shards);
        for e in listed {
            let ok = std::fs::read(out.join(&e.file)).is_ok_and(|b| shard::sha256_hex(&b) == e.sha256);
            if ok && e.index < planned {
                manifest.record(e);
            }
        }
        shard::write_atomic(&out.join(shard::SCENARIO_COPY), &bytes)?;
        shard::write_manifest(out, &manifest)?;
        let done: Vec<u32> = manifest.shards.iter().map(|e| e.index).collect();
        let pending = (0..planned).filter(|i| !done.contains(i)).collect();
        Ok(GenerationPlan { scenario, manifest, pending, notes, lock })
    }

    /// Makes the pending shards of `plan`, one `worker generate-shard` process each through
    /// `executor`, recording each in the manifest as it lands. On a failure the finished
    /// shards are kept and every worker's temporaries removed; the error names the shard.
    /// Returns the final manifest.
    pub fn run(
        &self,
        plan: GenerationPlan,
        executor: &Executor,
        worker: &Path,
        on_event: &mut dyn FnMut(GenerationEvent) -> anyhow::Result<()>,
    ) -> anyhow::Result<Manifest> {
        let GenerationPlan { scenario, mut manifest, pending, lock: _held, .. } = plan;
        // Absolute, so a worker on another machine (Ray) writes to the same shared folder.
        let out_dir = std::path::absolute(&self.out).with_context(|| format!("resolving {}", self.out.display()))?;
        let tasks = pending
            .iter()
            .map(|i| WorkerRequest::new(Job::GenerateShard { out: out_dir.clone(), shard: *i }).task(worker))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let sim_per_shard = scenario.simulation.warmup_s + scenario.simulation.duration_s;
        // Simulated seconds reported so far, per task.
        let mut simulated = vec![0.0f64; tasks.len()];
        // Interrupted, the killed workers' .work-* folders and temporary files go with them
        // (a dying SUMO may still write for a moment, so a few tries).
        let scratch = out_dir.clone();
        let cleanup = move || {
            for _ in 0..10 {
                if shard::remove_temporaries(&scratch).is_ok() {
                    return;
                }
                std::thread::sleep(std::time::Duration::from_millis(50));
            }
        };
        let result = executor.run_cleaning(&tasks, cleanup, &mut |event| {
            let (k, line) = match event {
                Event::Ready(what) => return on_event(GenerationEvent::Ready(&what)),
                Event::Retry(what) => return on_event(GenerationEvent::Retry(&what)),
                Event::Line(k, line) => (k, line),
                Event::Done(_) => return Ok(()),
            };
            match serde_json::from_str::<WorkerMessage>(&line) {
                Ok(WorkerMessage::Progress(t)) => {
                    let step = (t - simulated[k]).max(0.0);
                    simulated[k] = t.max(simulated[k]);
                    on_event(GenerationEvent::Simulated(step))
                }
                Ok(WorkerMessage::Done(entry, sumo_version)) => {
                    on_event(GenerationEvent::Simulated((sim_per_shard - simulated[k]).max(0.0)))?;
                    simulated[k] = sim_per_shard;
                    manifest.sumo_version = sumo_version;
                    manifest.record(entry.clone());
                    shard::write_manifest(&self.out, &manifest)?;
                    on_event(GenerationEvent::Shard(&entry))
                }
                // Not a message of ours (a library writing to stdout).
                Err(_) => Ok(()),
            }
        });
        if let Err(e) = result {
            // Every worker's .work-* folder and temporary files.
            let _ = shard::remove_temporaries(&self.out);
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
        shard::remove_temporaries(&self.out)?;
        // A scene needs a vehicle in view; too thin a demand makes none, and an empty dataset
        // would only fail later, in whatever reads it, without saying why.
        if manifest.scenes == 0 {
            bail!(
                "{}: its {} shards hold no scene (no vehicle in view of the ego long enough): raise demand.vehicles_per_hour (now {}) in {}",
                self.out.display(),
                manifest.shards.len(),
                scenario.demand.vehicles_per_hour,
                self.scenario.display()
            );
        }
        Ok(manifest)
    }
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

/// Makes (or completes) the dataset, its worker processes run by `executor`, with a progress
/// bar over the simulated seconds and a closing line of what was made.
pub fn generate_with_progress(generation: &Generation, executor: &infer_exec::Executor) -> anyhow::Result<()> {
    let plan = generation.plan()?;
    for note in &plan.notes {
        eprintln!("{note}");
    }
    let planned = plan.scenario.output.shards;
    let done = plan.manifest.shards.len();
    if done > 0 {
        eprintln!("resuming: {done} of {planned} shards already made");
    }
    let sim_per_shard = plan.scenario.simulation.warmup_s + plan.scenario.simulation.duration_s;
    let pending = plan.pending.len();
    let bar = ProgressBar::new((pending as f64 * sim_per_shard).ceil() as u64);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} s simulated  {msg}  eta {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let started = Instant::now();
    let exe = std::env::current_exe().context("locating the infer executable")?;
    let (mut new_scenes, mut new_frames, mut finished) = (0usize, 0usize, 0usize);
    let update = |bar: &ProgressBar, finished: usize, scenes: usize, frames: usize| {
        let secs = started.elapsed().as_secs_f64().max(1e-3);
        bar.set_prefix(format!("shards {}/{planned}", finished + done));
        bar.set_message(format!("{scenes} scenes, {frames} frames, {:.0} frames/s", frames as f64 / secs));
    };
    update(&bar, 0, 0, 0);
    let ray = matches!(executor, infer_exec::Executor::Ray(_));
    let result = generation.run(plan, executor, &exe, &mut |event| {
        match event {
            GenerationEvent::Ready(what) if ray => bar.suspend(|| eprintln!("running {pending} shards on the {what}")),
            GenerationEvent::Ready(_) => {}
            GenerationEvent::Retry(what) => bar.suspend(|| eprintln!("Ray: {what}")),
            GenerationEvent::Simulated(s) => bar.inc(s as u64),
            GenerationEvent::Shard(entry) => {
                new_scenes += entry.scenes;
                new_frames += entry.frames;
                finished += 1;
                update(&bar, finished, new_scenes, new_frames);
            }
        }
        Ok(())
    });
    let manifest = match result {
        Ok(m) => m,
        Err(e) => {
            bar.abandon();
            return Err(e);
        }
    };
    bar.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    println!(
        "{}: {} shards ({} new), {} scenes, {} frames; new work in {:.1} s = {:.2} scenes/s, {:.0} frames/s",
        generation.out.display(),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_lists_collapse_runs() {
        assert_eq!(fmt_indices(&[]), "");
        assert_eq!(fmt_indices(&[4]), "4");
        assert_eq!(fmt_indices(&[2, 3, 4, 5]), "2-5");
        assert_eq!(fmt_indices(&[1, 3]), "1, 3");
    }

    #[test]
    fn only_the_picked_shard_files_are_deleted() {
        let dir = tempfile::tempdir().unwrap();
        for f in ["shard-00000.json.gz", "shard-00001.json.gz", "shard-00002.json.gz", "manifest.json", "notes.txt"] {
            std::fs::write(dir.path().join(f), "x").unwrap();
        }
        remove_shard_files(dir.path(), |i| i >= 1).unwrap();
        let mut left: Vec<String> =
            std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        left.sort();
        assert_eq!(left, ["manifest.json", "notes.txt", "shard-00000.json.gz"]);
    }
}
