//! The option groups every job shares (where the scenes come from, the compute device, where
//! worker processes run) and the parsers of named values, in the form the command line reads.
//!
//! A job's request is also its command's argument set: clap derives the flags from the
//! request's fields and their doc comments, so a flag and the field it sets cannot drift apart
//! and the binary adds no flags of its own (it dispatches). Requests keep their typed library
//! form for callers that are not the command line (the demo, the benchmark, sweeps' workers).

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};

use infer_sim::Named;

/// A `--flag NAME` over a registry ([`Named`]): its names, each with its line in `--help`, are
/// the choices.
pub fn named<T: Named + std::fmt::Debug>() -> impl TypedValueParser<Value = T> {
    PossibleValuesParser::new(T::ALL.iter().map(|v| PossibleValue::new(v.name()).help(v.about())))
        .map(|name: String| T::named(&name).expect("a name the parser offered"))
}

/// `--predictor`'s choices, read from the registries (the baselines, then the architectures),
/// each listed with its line in `--help`.
pub fn predictor_names() -> impl TypedValueParser<Value = crate::PredictorName> {
    let names = crate::PredictorName::all().into_iter().map(|p| PossibleValue::new(p.name()).help(p.about()));
    PossibleValuesParser::new(names)
        .map(|name: String| crate::PredictorName::named(&name).expect("a name the parser offered"))
}

/// A request of type `T` with every option at its command-line default: what its command parses
/// from no flags at all (so the defaults are read from the one place that states them, the
/// `#[arg(default_value...)]` attributes). The `required` arguments, which have no default, get a
/// stand-in for the parse; the caller sets those fields itself.
pub fn defaults<T: clap::Args + clap::FromArgMatches>(required: &[&'static str]) -> T {
    let mut command = T::augment_args(clap::Command::new("defaults"));
    for id in required {
        command = command.mut_arg(*id, |a| a.required(false).default_value("."));
    }
    let matches = command.try_get_matches_from(["defaults"]).expect("every option has a default");
    T::from_arg_matches(&matches).expect("the defaults are valid values")
}

/// A count option that must be at least 1 (`--bootstrap 0` would print zero-width intervals,
/// `--jobs 0` run nothing): refused by the parser with the option's name.
pub fn at_least_one(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(e.to_string()),
    }
}

/// The CPUs of this machine (the default of every `--jobs`).
pub fn default_jobs() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Where the KITTI folder is.
#[derive(clap::Args, Debug, Clone)]
pub struct KittiArgs {
    /// Folder with the KITTI layout (tracking/training/{label_02,poses,...}, raw/trajectories.json,
    /// raw/maps). Relative paths are from the working directory; set INFER_KITTI_ROOT once to
    /// run from anywhere.
    #[arg(long, value_name = "DIR", env = "INFER_KITTI_ROOT", default_value = infer_eval::kitti::DEFAULT_ROOT)]
    pub kitti_root: PathBuf,
    /// Leave out the raw drives that have no tracking labels (ego = track_0).
    #[arg(long)]
    pub no_raw_drives: bool,
}

impl KittiArgs {
    /// The KITTI folder as a data source.
    pub fn source(&self) -> crate::DataSource {
        crate::DataSource::Kitti { root: self.kitti_root.clone(), raw_drives: !self.no_raw_drives }
    }

    /// The KITTI dataset with its detections and registration.
    pub fn load(&self) -> anyhow::Result<infer_eval::kitti::KittiDataset> {
        self.source().kitti()
    }
}

/// Which scenes a job reads: the KITTI folder or a synthetic dataset folder.
#[derive(clap::Args, Debug, Clone)]
pub struct DataArgs {
    /// `kitti` (the folder given by --kitti-root) or a synthetic dataset folder made by
    /// `infer generate` (read through its manifest.json, every shard hash-checked).
    #[arg(long, value_name = "kitti|DIR", default_value = "kitti")]
    pub data: String,
    /// Where the KITTI folder is.
    #[command(flatten)]
    pub kitti: KittiArgs,
}

impl DataArgs {
    /// `data` read with `like`'s KITTI options (another dataset named beside --data).
    pub fn named(data: &str, like: &DataArgs) -> DataArgs {
        DataArgs { data: data.to_string(), ..like.clone() }
    }

    /// Whether the KITTI folder is meant.
    pub fn is_kitti(&self) -> bool {
        self.data == "kitti"
    }

    /// Where the scenes come from.
    pub fn source(&self) -> crate::DataSource {
        crate::DataSource::named(&self.data, &self.kitti.kitti_root, !self.kitti.no_raw_drives)
    }

    /// The scenes, and a one-line name of the dataset for reports.
    pub fn load(&self) -> anyhow::Result<(Vec<infer_sim::Scene>, String)> {
        self.source().load()
    }
}

/// A compute device (`--device`): which burn backend runs the networks.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceArg {
    /// burn's pure-Rust CPU backend (always available).
    Flex,
    /// NVIDIA GPU through CUDA (build with `--features cuda`).
    Cuda,
    /// Any GPU through wgpu (build with `--features wgpu`).
    Wgpu,
}

impl DeviceArg {
    /// Its name on the command line (`flex`, `cuda`, `wgpu`).
    pub fn name(self) -> &'static str {
        match self {
            DeviceArg::Flex => "flex",
            DeviceArg::Cuda => "cuda",
            DeviceArg::Wgpu => "wgpu",
        }
    }

    /// The burn device, or an error saying how to build for it.
    pub fn device(self) -> anyhow::Result<burn::tensor::Device> {
        match self {
            DeviceArg::Flex => Ok(burn::tensor::Device::flex()),
            #[cfg(feature = "cuda")]
            DeviceArg::Cuda => Ok(burn::tensor::Device::cuda(0)),
            #[cfg(feature = "wgpu")]
            DeviceArg::Wgpu => Ok(burn::tensor::Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[allow(unreachable_patterns)]
            other => {
                let name = other.name();
                anyhow::bail!(
                    "--device {name} is not in this build: rebuild with `cargo build --release --features {name}`"
                )
            }
        }
    }

    /// `n` devices of this kind for data-parallel training: GPUs 0..n-1 (cuda, or wgpu's
    /// discrete GPUs), or `n` replicas sharing the one CPU device (flex has a single device, so
    /// that splits the work without speeding it up: it is there to check the wiring).
    pub fn devices(self, n: usize) -> anyhow::Result<Vec<burn::tensor::Device>> {
        anyhow::ensure!(n >= 1, "--devices must be at least 1");
        match self {
            DeviceArg::Flex => (0..n).map(|_| self.device()).collect(),
            #[cfg(feature = "cuda")]
            DeviceArg::Cuda => Ok((0..n).map(burn::tensor::Device::cuda).collect()),
            #[cfg(feature = "wgpu")]
            DeviceArg::Wgpu => {
                Ok((0..n).map(|i| burn::tensor::Device::wgpu(burn::tensor::DeviceKind::DiscreteGpu(i))).collect())
            }
            #[allow(unreachable_patterns)]
            _ => self.device().map(|d| vec![d]),
        }
    }
}

/// Where worker processes run (`infer generate`'s shards, `infer sweep`'s cells).
#[derive(clap::Args, Debug, Clone)]
pub struct ExecutorArgs {
    /// Worker processes at once with `--executor local`; the CPUs of a private cluster with
    /// `--executor ray --ray-address local`.
    #[arg(long, short, default_value_t = default_jobs(), value_parser = at_least_one)]
    pub jobs: usize,
    /// `local`: processes on this machine. `ray`: one Ray task per worker (one CPU each) on the
    /// cluster at --ray-address; outputs go to the same folder, so on a real cluster it must be
    /// on a file system every node mounts at the same path (NFS, a mounted bucket).
    #[arg(long, value_enum, default_value_t = ExecutorKind::Local)]
    pub executor: ExecutorKind,
    /// The Ray cluster: `host:port` of its head (`ray start --head` prints it), `auto` (the
    /// cluster this machine belongs to), or `local` (start a private one for this run).
    #[arg(long, value_name = "ADDRESS", env = "RAY_ADDRESS", default_value = "local")]
    pub ray_address: String,
    /// How often Ray retries a task whose worker process was killed (out of memory, a lost
    /// node); a worker that exits with an error is not retried.
    #[arg(long, value_name = "N", default_value_t = 3)]
    pub ray_retries: u32,
}

/// See [`ExecutorArgs::executor`].
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExecutorKind {
    /// Processes on this machine.
    Local,
    /// Tasks on a Ray cluster.
    Ray,
}

impl ExecutorArgs {
    /// The executor these options describe (for Ray, the venv that has the package).
    pub fn executor(&self) -> anyhow::Result<infer_exec::Executor> {
        Ok(match self.executor {
            ExecutorKind::Local => infer_exec::Executor::Local { jobs: self.jobs },
            ExecutorKind::Ray => infer_exec::Executor::Ray(infer_exec::RayCluster {
                address: self.ray_address.clone(),
                python: infer_sim::synth::sumo::ray_python().map_err(|e| anyhow::anyhow!("--executor ray: {e}"))?,
                local_cpus: self.jobs,
                max_retries: self.ray_retries,
            }),
        })
    }

    /// Local processes, `jobs` at a time.
    pub fn local(jobs: usize) -> Self {
        ExecutorArgs { jobs, executor: ExecutorKind::Local, ray_address: "local".into(), ray_retries: 3 }
    }
}

/// Writes `text` to `path` through a temporary file and a rename, so no partial file is left.
pub fn write_atomic(path: &Path, text: &str) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let tmp = path.with_extension("tmp");
    write_or_remove(&tmp, text, |p, t| std::fs::write(p, t))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
}

/// `write(tmp, text)`, removing `tmp` if it fails: a full disk leaves a short (often empty)
/// file behind, and no partial output is the rule.
fn write_or_remove(tmp: &Path, text: &str, write: impl Fn(&Path, &str) -> std::io::Result<()>) -> anyhow::Result<()> {
    write(tmp, text).or_else(|e| {
        let _ = std::fs::remove_file(tmp);
        Err(e).with_context(|| format!("writing {}", tmp.display()))
    })
}

/// `1 epoch`, `2 epochs`.
pub fn plural(n: usize, noun: &str) -> String {
    if n == 1 { format!("1 {noun}") } else { format!("{n} {noun}s") }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_write_that_fails_half_way_leaves_no_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let tmp = dir.path().join("r.tmp");
        let full_disk = |p: &std::path::Path, t: &str| {
            std::fs::write(p, &t[..t.len() / 2])?;
            Err(std::io::Error::from_raw_os_error(28)) // ENOSPC
        };
        let err = super::write_or_remove(&tmp, "{\"horizons\": []}", full_disk).unwrap_err();
        assert!(format!("{err:#}").contains("r.tmp"), "{err:#}");
        assert!(!tmp.exists());
    }

    /// The defaults are what the command parses from no flags: the recipe's name, the counts
    /// stated in the attributes, the required folder as given.
    #[test]
    fn a_requests_defaults_are_its_commands() {
        let t = crate::training::TrainRequest::defaults(std::path::Path::new("runs/x"));
        assert_eq!(t.out, std::path::Path::new("runs/x"));
        assert_eq!(
            (t.recipe, t.tbptt, t.folds, t.val_fold, t.test_fold),
            (crate::training::Recipe::MeanPosition, 5, 5, 1, 0)
        );
        assert!(t.seeds.is_none() && t.map.is_none() && !t.resume && t.data.is_kitti());
        let e = crate::evaluation::args::EvalArgs::defaults();
        assert_eq!((e.folds, e.k, e.bootstrap, e.rollouts), (5, 5, 1000, 5));
        assert_eq!(e.filter, infer_eval::EpisodeFilter::PAPER);
    }

    #[test]
    fn counts_must_be_at_least_one() {
        assert_eq!(super::at_least_one("3"), Ok(3));
        assert!(super::at_least_one("0").is_err());
        assert!(super::at_least_one("x").is_err());
    }
}
