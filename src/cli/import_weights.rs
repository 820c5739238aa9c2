//! `infer import-weights FILE --out DIR`: official PyTorch INFER / INFER-Skip weights as a
//! checkpoint every command reads.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

#[derive(Args, Debug)]
pub struct ImportWeightsArgs {
    /// The weights, a safetensors file under the official parameter names (`conv1.weight`,
    /// `convlstm.conv.weight`, `skip1.conv.weight`, ...). From a `.pth`: `python -c "import
    /// torch, safetensors.torch as s; s.save_file({k: v.float().contiguous() for k, v in
    /// torch.load('model.pth', map_location='cpu').items()}, 'model.safetensors')"`.
    #[arg(value_name = "FILE")]
    weights: PathBuf,
    /// Checkpoint folder to write (config.json, model.bpk); refused if it exists.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Cells per side of the grids the network will read (the official runs: 256).
    #[arg(long, default_value_t = 256)]
    grid_size: usize,
    /// Metres per cell (the official runs: 0.5).
    #[arg(long, default_value_t = 0.5)]
    resolution: f64,
    /// Standard deviation of the target channel's Gaussian, metres.
    #[arg(long, default_value_t = 1.0)]
    target_sigma: f64,
}

pub fn run(args: ImportWeightsArgs) -> anyhow::Result<i32> {
    anyhow::ensure!(!args.out.exists(), "{} exists: name a new checkpoint folder", args.out.display());
    let model = infer_model::import::import_checkpoint(
        &args.weights,
        &args.out,
        args.grid_size,
        args.resolution,
        args.target_sigma,
    )
    .with_context(|| format!("importing {}", args.weights.display()))?;
    println!(
        "imported {} ({} input channels, reordered to the grid's channel order) into {} for {} x {} grids of {} m;\n\
         score it with: infer eval --predictor {} --checkpoint {}",
        model.net.architecture.name(),
        model.net.in_channels,
        args.out.display(),
        model.grid_size,
        model.grid_size,
        model.resolution,
        model.net.architecture.name(),
        args.out.display()
    );
    Ok(0)
}
