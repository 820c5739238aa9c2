//! `infer seal`: seal a checkpoint saved before checkpoints were sealed.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

/// Seal checkpoints saved without a `checkpoint_seal` (before seals existed), so they load.
///
/// Every command refuses a checkpoint whose `config.json` has no seal: without one, an edited
/// grid or network (which no weight shape shows) would be scored silently. Seal only a folder
/// whose `config.json` is the one its weights were trained with: sealing certifies it. A
/// sealed folder is left as it is. For an ensemble, name its members.
///
/// Example: `infer seal models/infer-skip-kitti-64`
#[derive(Args, Debug)]
pub struct SealArgs {
    /// Checkpoint folders (`config.json` and `model.bpk`).
    #[arg(value_name = "CHECKPOINT", required = true)]
    dirs: Vec<PathBuf>,
}

pub fn run(args: SealArgs) -> anyhow::Result<i32> {
    let device = burn::tensor::Device::flex();
    for dir in &args.dirs {
        let sealed = infer_model::checkpoint::seal_unsealed(dir, &device)
            .with_context(|| format!("sealing {}", dir.display()))?;
        println!("{}: {}", dir.display(), if sealed { "sealed" } else { "already sealed, left as it is" });
    }
    Ok(0)
}
