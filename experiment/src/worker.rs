//! Worker requests: what `infer generate` and `infer sweep` ask of the worker processes they
//! start (local processes or Ray tasks). Each worker is `infer worker WHAT`, reading one
//! [`WorkerRequest`] as JSON on its stdin: typed and versioned, so the library never spells
//! the command line's flags, and a flag renamed in the CLI cannot change what a sweep asks.
//! `WHAT` is the job in words (`generate shard 3 of /data/out`), so `ps` and a failure say which
//! worker it is; the worker checks it against the request it reads.

use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};

use infer_exec::Task;
use infer_sim::synth::shard::{self, ShardEntry, write_atomic};
use infer_sim::synth::{Scenario, SumoInstall};

use crate::evaluation::EvalRequest;

/// The request format this build writes and reads. Raised when a job's meaning changes, so a
/// worker of another build refuses a request it would read differently.
pub const VERSION: u32 = 1;

/// The subcommand that runs a request (the binary's only name the library knows).
pub const SUBCOMMAND: &str = "worker";

/// One job for one worker process.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkerRequest {
    /// [`VERSION`] of the build that wrote it.
    pub version: u32,
    /// What to do.
    pub job: Job,
}

/// The kinds of work a worker does.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
// One job per worker process, made once and serialised: its size does not matter.
#[allow(clippy::large_enum_variant)]
pub enum Job {
    /// Score one sweep cell; its ADE report and per-track results are written to these files
    /// (atomically: a killed worker leaves neither).
    Eval {
        /// The scoring job.
        request: EvalRequest,
        /// Where the report goes (JSON).
        report: PathBuf,
        /// Where the per-track results go (JSON).
        tracks: PathBuf,
    },
    /// Simulate shard `shard` of the dataset being made in `out` (its scenario copy is there);
    /// progress and the shard's entry are printed as JSON lines on stdout.
    GenerateShard {
        /// The dataset folder (absolute: a Ray worker may run elsewhere).
        out: PathBuf,
        /// Shard index.
        shard: u32,
    },
}

impl Job {
    /// The job in words: `generate shard 3 of /data/out`, `score cv on kitti (lht, 5hz)`.
    pub fn describe(&self) -> String {
        match self {
            Job::Eval { request, report, .. } => {
                let shifts: Vec<String> = request.data.domains.iter().map(|d| d.name()).collect();
                let shifts = if shifts.is_empty() { String::new() } else { format!(" ({})", shifts.join(", ")) };
                let data = match &request.data.source {
                    crate::evaluation::DataSource::Kitti { root, .. } => format!("KITTI at {}", root.display()),
                    crate::evaluation::DataSource::Synthetic(dir) => dir.display().to_string(),
                };
                format!("score {} on {data}{shifts} into {}", request.model.label(), report.display())
            }
            Job::GenerateShard { out, shard } => format!("generate shard {shard} of {}", out.display()),
        }
    }
}

impl WorkerRequest {
    /// `job` in this build's format.
    pub fn new(job: Job) -> Self {
        Self { version: VERSION, job }
    }

    /// The request as one line of JSON (an error for a path that is not UTF-8).
    pub fn to_json(&self) -> anyhow::Result<String> {
        serde_json::to_string(self).context("writing a worker request (a path in it is not UTF-8?)")
    }

    /// Reads a request; one of another format version is refused before its job is read.
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        let value: serde_json::Value = serde_json::from_str(text).context("a worker request is one JSON object")?;
        let version = value.get("version").and_then(serde_json::Value::as_u64);
        anyhow::ensure!(
            version == Some(u64::from(VERSION)),
            "a worker request of format version {}, and this build reads version {VERSION} (a worker of another build?)",
            version.map_or("(none)".to_string(), |v| v.to_string())
        );
        serde_json::from_value(value).context("reading the worker request")
    }

    /// The task that runs this request in a process of `worker` (the `infer` binary).
    pub fn task(&self, worker: &Path) -> anyhow::Result<Task> {
        Ok(Task::new(worker, vec![SUBCOMMAND.to_string(), self.job.describe()])?.with_input(self.to_json()?))
    }

    /// Does the job in this process (what `infer worker` runs), networks on `device`. `what`
    /// is the description the worker was started with, which must be this job's.
    pub fn run(&self, what: &str, device: burn::tensor::Device) -> anyhow::Result<()> {
        anyhow::ensure!(
            what == self.job.describe(),
            "the worker was started for {what:?} and its request is for {:?}",
            self.job.describe()
        );
        match &self.job {
            Job::Eval { request, report, tracks } => {
                let (ade, per_track) = request.run(device, &|| {})?;
                write_atomic(tracks, per_track.to_json().as_bytes())?;
                write_atomic(report, ade.to_json().as_bytes())?;
                Ok(())
            }
            Job::GenerateShard { out, shard } => run_shard(out, *shard),
        }
    }
}

/// What a shard worker prints, one JSON object per line, for `crate::generation`.
#[derive(Serialize, Deserialize)]
pub(crate) enum WorkerMessage {
    /// Simulated seconds so far.
    Progress(f64),
    /// The shard is written (its entry, and the SUMO that made it).
    Done(ShardEntry, String),
}

/// The worker: simulates shard `index` of the dataset in `out` (reading its scenario copy),
/// writes it atomically, and prints its progress and entry as JSON lines on stdout for
/// `crate::generation::Generation::run`.
fn run_shard(out: &Path, index: u32) -> anyhow::Result<()> {
    let scenario = Scenario::load(&out.join(shard::SCENARIO_COPY))?;
    let install = SumoInstall::locate()?;
    let work = out.join(format!(".work-{index:05}"));
    let emit = |m: &WorkerMessage| println!("{}", serde_json::to_string(m).expect("serialisable"));
    let result = shard::generate_shard(&install, &scenario, index, &work, &mut |t| emit(&WorkerMessage::Progress(t)));
    let _ = std::fs::remove_dir_all(&work);
    let file = result?;
    let entry = shard::write_shard(out, &file)?;
    emit(&WorkerMessage::Done(entry, format!("{} (eclipse-sumo {})", file.sumo_version, install.version())));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluation::{Baseline, DataSource, ModelSpec, Scoring, TestData};

    fn request() -> WorkerRequest {
        let mut data = TestData::new(DataSource::Kitti { root: "/data/kitti".into(), raw_drives: false });
        data.domains = vec!["lht".parse().unwrap(), "5hz".parse().unwrap()];
        data.drop = vec![infer_sim::StaticChannel::Road];
        let mut scoring = Scoring::new(infer_eval::Protocol::Strict);
        scoring.only_fold = Some(2);
        WorkerRequest::new(Job::Eval {
            request: EvalRequest::new(ModelSpec::Baseline(Baseline::Kalman), data, scoring),
            report: "cache/a.json.tmp".into(),
            tracks: "cache/a.tracks.tmp.json".into(),
        })
    }

    #[test]
    fn a_request_reads_back_as_itself() {
        let r = request();
        assert_eq!(WorkerRequest::parse(&r.to_json().unwrap()).unwrap(), r);
        let shard = WorkerRequest::new(Job::GenerateShard { out: "/tmp/d".into(), shard: 3 });
        assert_eq!(WorkerRequest::parse(&shard.to_json().unwrap()).unwrap(), shard);
        // Domains and baselines are spelled as on the command line, so a request reads plainly.
        let text = r.to_json().unwrap();
        assert!(text.contains(r#""domains":["lht","5hz"]"#) && text.contains(r#""baseline":"kalman""#), "{text}");
    }

    #[test]
    fn another_version_or_an_unknown_field_is_refused() {
        let text = request().to_json().unwrap().replace(&format!(r#""version":{VERSION}"#), r#""version":99"#);
        let e = WorkerRequest::parse(&text).unwrap_err().to_string();
        assert!(e.contains("version 99") && e.contains("another build"), "{e}");
        let text = request().to_json().unwrap().replace(r#""rollouts":5"#, r#""rollouts":5,"rolouts":3"#);
        let e = format!("{:#}", WorkerRequest::parse(&text).unwrap_err());
        assert!(e.contains("rolouts"), "{e}");
    }

    #[test]
    fn the_task_runs_the_worker_subcommand_with_the_request_on_stdin() {
        let r = request();
        let t = r.task(Path::new("/bin/infer")).unwrap();
        assert_eq!(t.args, vec!["worker".to_string(), r.job.describe()]);
        assert_eq!(t.input.as_deref(), Some(r.to_json().unwrap().as_str()));
        let shard = Job::GenerateShard { out: "/data/out".into(), shard: 3 };
        assert_eq!(shard.describe(), "generate shard 3 of /data/out");
        assert!(r.job.describe().starts_with("score kalman on KITTI at /data/kitti (lht, 5hz) into cache/"));
    }

    #[test]
    fn a_worker_refuses_a_request_that_is_not_the_one_it_was_started_for() {
        let r = WorkerRequest::new(Job::GenerateShard { out: "/data/out".into(), shard: 3 });
        let e = r.run("generate shard 4 of /data/out", burn::tensor::Device::flex()).unwrap_err().to_string();
        assert!(e.contains("started for \"generate shard 4") && e.contains("shard 3"), "{e}");
    }
}
