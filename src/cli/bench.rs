//! `infer bench`: speed figures.

use std::path::PathBuf;

use clap::Subcommand;

use infer_experiment::bench::{self, NetBenchArgs};

use super::KittiArgs;

#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// INFER-Skip training step (forward, backward, clip, Adam) in ms per frame-sample, its
    /// GFLOP/s (the convolutions' arithmetic), and on `flex` the rate a plain f32 GEMM of the
    /// same product shapes reaches alone on 1 and on all compute threads (the roofline).
    #[command(
        after_help = "Examples:\n  infer bench train --shapes 256x1,128x4\n  infer bench train --torch ~/.cache/torch-ref/bin/python   # PyTorch's step beside burn's, as a ratio"
    )]
    Train(NetBenchArgs),
    /// INFER-Skip inference in ms per frame-sample, with its GFLOP/s and roofline as `train`.
    #[command(after_help = "Examples:\n  infer bench infer --shapes 128x4")]
    Infer(NetBenchArgs),
    /// Synthetic generation of one shard: scenes/s and rasterised frames/s, each stage's
    /// time, and libsumo's raw stepping rate on the same simulation (the harness's overhead
    /// over SUMO itself as a ratio).
    #[command(after_help = "Examples:\n  infer bench generate scenarios/town-grid-rht.toml")]
    Generate {
        /// Scenario file.
        #[arg(value_name = "SCENARIO.toml", default_value = "scenarios/town-grid-rht.toml")]
        scenario: PathBuf,
        /// Which shard of the scenario to make.
        #[arg(long, default_value_t = 0)]
        shard: u32,
    },
    /// Rasterised frames per second at 512 x 512 (0.25 m) and 256 x 256 (0.5 m) on real
    /// KITTI scenes with maps: every channel, one VoI per frame, one thread.
    #[command(after_help = "Examples:\n  infer bench raster")]
    Raster {
        #[command(flatten)]
        kitti: KittiArgs,
        /// Frames rendered per grid size.
        #[arg(long, default_value_t = 400)]
        frames: usize,
    },
}

pub fn run(cmd: BenchCommand) -> anyhow::Result<i32> {
    match cmd {
        BenchCommand::Train(a) => bench::network(&a, true)?,
        BenchCommand::Infer(a) => bench::network(&a, false)?,
        BenchCommand::Generate { scenario, shard } => bench::print_generation(&scenario, shard)?,
        BenchCommand::Raster { kitti, frames } => bench::print_raster(&kitti, frames)?,
    }
    Ok(0)
}
