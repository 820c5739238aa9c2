//! `infer export --out DIR`: the scored episodes of any dataset as tensors for PyTorch (and
//! the keys and metric states to score predictions made from them).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use infer_model::{InferNetConfig, ModelConfig};

use super::eval::{EvalArgs, load_scenes};

#[derive(Args, Debug)]
pub struct ExportArgs {
    /// Output folder: `episodes.safetensors` and `index.json` (formats in the README).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Cells per side of the exported grids.
    #[arg(long, default_value_t = 64)]
    grid_size: usize,
    /// Metres per cell.
    #[arg(long, default_value_t = 2.0)]
    resolution: f64,
    /// Standard deviation of the target and label Gaussians, metres.
    #[arg(long, default_value_t = 2.0)]
    target_sigma: f64,
    /// Which episodes and under which protocol: the options of `infer eval` (`--data`,
    /// `--only-fold`, `--filter`, `--protocol`, `--folds`, `--seed`, ...).
    #[command(flatten)]
    eval: EvalArgs,
}

pub fn run(args: ExportArgs) -> anyhow::Result<i32> {
    let model = ModelConfig::new(InferNetConfig::new(infer_model::Architecture::InferSkip))
        .with_grid_size(args.grid_size)
        .with_resolution(args.resolution)
        .with_target_sigma(args.target_sigma);
    model.validate().map_err(|m| anyhow::anyhow!("--grid-size / --resolution / --target-sigma: {m}"))?;
    let loaded = load_scenes(&args.eval)?;
    let (episodes, folds) = args.eval.scoring().episodes(&loaded)?;
    anyhow::ensure!(!episodes.is_empty(), "no episodes to export (check --only-fold and --filter)");
    let protocol: infer_eval::Protocol = args.eval.protocol;
    let bytes = infer_model::export::export_episodes(&loaded.scenes, &episodes, &folds, &model, protocol, &args.out)
        .with_context(|| format!("exporting to {}", args.out.display()))?;
    println!(
        "exported {} episodes of {} ({} x {} cells of {} m, protocol {}): {} ({:.1} MB) and {}",
        episodes.len(),
        loaded.name,
        args.grid_size,
        args.grid_size,
        args.resolution,
        protocol.name(),
        args.out.join("episodes.safetensors").display(),
        bytes as f64 / 1e6,
        args.out.join("index.json").display()
    );
    Ok(0)
}
