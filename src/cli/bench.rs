//! `infer bench`: speed figures.

use std::path::PathBuf;

use anyhow::Context;
use clap::Subcommand;

use infer_experiment::bench;
use infer_sim::Scene;

use super::KittiArgs;

/// Shapes and repetitions of the network benchmarks.
#[derive(clap::Args, Debug, Clone)]
pub struct NetBenchArgs {
    /// `SIZExBATCH` shapes to measure (the peer's reference shapes by default).
    #[arg(long, value_delimiter = ',', default_value = "256x1,128x4")]
    shapes: Vec<String>,
    /// Frames per truncated-BPTT window.
    #[arg(long, default_value_t = 5)]
    seq: usize,
    /// Iterations per shape (the first is warm-up; the median of the rest is reported).
    #[arg(long, default_value_t = 5)]
    iters: usize,
    /// Python interpreter with torch to run `../shared/bench/infer_skip_torch.py` back to back
    /// (with OMP_NUM_THREADS=1) and print the ratio; e.g. ~/.cache/torch-ref/bin/python.
    #[arg(long, value_name = "PYTHON")]
    torch: Option<std::path::PathBuf>,
    /// The peer script.
    #[arg(long, value_name = "FILE", default_value = "../shared/bench/infer_skip_torch.py")]
    torch_script: std::path::PathBuf,
    /// Compute device.
    #[arg(long, value_enum, default_value_t = super::device::DeviceArg::Flex)]
    device: super::device::DeviceArg,
}

#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// INFER-Skip training step (forward, backward, clip, Adam) in ms per frame-sample.
    #[command(
        after_help = "Examples:\n  infer bench train --shapes 256x1,128x4\n  infer bench train --torch ~/.cache/torch-ref/bin/python   # PyTorch's step beside burn's, as a ratio"
    )]
    Train(NetBenchArgs),
    /// INFER-Skip inference in ms per frame-sample.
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

fn network(args: &NetBenchArgs, train: bool) -> anyhow::Result<i32> {
    let device = args.device.device()?;
    let mode = if train { "train" } else { "infer" };
    for shape in &args.shapes {
        let (size, batch) = shape
            .split_once('x')
            .and_then(|(s, b)| Some((s.parse::<usize>().ok()?, b.parse::<usize>().ok()?)))
            .with_context(|| format!("--shapes: '{shape}' is not SIZExBATCH"))?;
        anyhow::ensure!(
            size % 8 == 0 && size > 0 && batch > 0,
            "--shapes: '{shape}': size must be a positive multiple of 8"
        );
        let times = infer_model::bench::infer_skip(size, batch, args.seq, args.iters.max(2), train, &device);
        let ours = infer_model::bench::median_after_warmup(&times);
        let mut line =
            format!("burn {mode} {size}x{size} batch {batch} seq {}: {ours:.1} ms per frame-sample", args.seq);
        if let Some(py) = &args.torch {
            let theirs = bench::torch_peer(py, &args.torch_script, size, batch, args.seq, mode)?;
            let ratio = ours / theirs;
            line += &format!("; pytorch {theirs:.1} ms; ratio burn/pytorch {ratio:.2}");
            if train {
                line += &format!(" ({})", bench::at_most(ratio, bench::TRAIN_RATIO_GOAL));
            }
        }
        println!("{line}");
    }
    Ok(0)
}

pub fn run(cmd: BenchCommand) -> anyhow::Result<i32> {
    match cmd {
        BenchCommand::Train(a) => network(&a, true),
        BenchCommand::Infer(a) => network(&a, false),
        BenchCommand::Generate { scenario, shard } => generate(&scenario, shard),
        BenchCommand::Raster { kitti, frames } => {
            let data = kitti.load()?;
            // Scenes with a raster map exercise every code path (boxes, Gaussian, map resampling).
            let scenes: Vec<&Scene> = data.scenes.iter().filter(|s| !s.map.is_empty()).collect();
            anyhow::ensure!(!scenes.is_empty(), "no KITTI scene with a map to benchmark on");
            for f in bench::raster(&scenes, frames)? {
                let (rate, goal) = (f.rate(), f.goal());
                println!(
                    "raster {}x{} @ {} m: {} frames in {:.3} s = {rate:.0} frames/s ({:.2} ms/frame); goal at least {goal:.0} frames/s per thread: {}",
                    f.spec.rows,
                    f.spec.cols,
                    f.spec.resolution,
                    f.frames,
                    f.seconds,
                    1e3 * f.seconds / f.frames as f64,
                    if rate >= goal { "met" } else { "not met" }
                );
            }
            Ok(0)
        }
    }
}

fn generate(path: &std::path::Path, index: u32) -> anyhow::Result<i32> {
    let g = bench::generation(path, index)?;
    let t = &g.stages;
    println!("scenario {} shard {index}: {} scenes, {} frames, {} bytes", g.scenario, g.scenes, g.frames, g.bytes);
    println!(
        "stages: network+demand {:.2} s, simulation (reading every vehicle each step) {:.2} s, layout {:.3} s, scenes (interpolation, rays, randomisation) {:.2} s, encoding {:.3} s",
        t.network_s, t.simulate_s, t.layout_s, t.scenes_s, g.encode_s
    );
    println!(
        "generation: {:.2} scenes/s, {:.0} frames/s ({:.2} s for the shard)",
        g.scenes as f64 / g.total_s,
        g.frames as f64 / g.total_s,
        g.total_s
    );
    println!(
        "rasterising at 512x512 @ 0.25 m: {:.0} frames/s ({} frames in {:.2} s)",
        g.frames as f64 / g.raster_s,
        g.frames,
        g.raster_s
    );
    println!(
        "libsumo raw stepping: {:.0} steps/s ({} steps, {:.0} s simulated, in {:.2} s); harness recording {:.0} steps/s",
        g.raw_steps as f64 / g.raw_s,
        g.raw_steps,
        g.simulated_s,
        g.raw_s,
        g.raw_steps as f64 / t.simulate_s
    );
    println!(
        "overhead ratios: simulation with reading / raw stepping = {:.2}; whole shard (tools, simulation, layout, scenes, encoding) / raw stepping = {:.2} ({})",
        t.simulate_s / g.raw_s,
        g.ratio(),
        bench::at_most(g.ratio(), bench::GENERATION_RATIO_GOAL)
    );
    Ok(0)
}
