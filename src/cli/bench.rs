//! `infer bench`: speed figures.

use std::time::Instant;

use anyhow::Context;
use clap::Subcommand;

use infer_sim::{AgentId, Grid, GridSpec, Rasterizer, Scene};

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
    Train(NetBenchArgs),
    /// INFER-Skip inference in ms per frame-sample.
    Infer(NetBenchArgs),
    /// Rasterised frames per second at 512 x 512 (0.25 m) and 256 x 256 (0.5 m) on real
    /// KITTI scenes with maps: every channel, one VoI per frame, one thread.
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
            let out = std::process::Command::new(py)
                .env("OMP_NUM_THREADS", "1")
                .arg(&args.torch_script)
                .args([size.to_string(), batch.to_string(), args.seq.to_string(), mode.to_string()])
                .output()
                .with_context(|| format!("running {} {}", py.display(), args.torch_script.display()))?;
            anyhow::ensure!(out.status.success(), "the PyTorch peer failed: {}", String::from_utf8_lossy(&out.stderr));
            let text = String::from_utf8_lossy(&out.stdout);
            let theirs: f64 = text
                .lines()
                .filter_map(|l| l.strip_prefix("ms_per_frame_sample="))
                .next_back()
                .and_then(|v| v.trim().parse().ok())
                .context("the PyTorch peer printed no ms_per_frame_sample= line")?;
            line += &format!("; pytorch {theirs:.1} ms; ratio burn/pytorch {:.2}", ours / theirs);
        }
        println!("{line}");
    }
    Ok(0)
}

pub fn run(cmd: BenchCommand) -> anyhow::Result<i32> {
    match cmd {
        BenchCommand::Train(a) => network(&a, true),
        BenchCommand::Infer(a) => network(&a, false),
        BenchCommand::Raster { kitti, frames } => {
            let data = kitti.load()?;
            // Scenes with a raster map exercise every code path (boxes, Gaussian, map resampling).
            let scenes: Vec<&Scene> = data.scenes.iter().filter(|s| !s.map.is_empty()).collect();
            anyhow::ensure!(!scenes.is_empty(), "no KITTI scene with a map to benchmark on");
            let work: Vec<(&Scene, usize, Option<AgentId>)> = scenes
                .iter()
                .flat_map(|s| (0..s.frames.len()).map(move |f| (*s, f, s.frames[f].agents.first().map(|a| a.id))))
                .cycle()
                .take(frames.max(1))
                .collect();
            for spec in [GridSpec::PAPER, GridSpec::NETWORK] {
                let r = Rasterizer::new(spec);
                let mut grid = Grid::zeros(spec);
                for (s, f, v) in work.iter().take(20) {
                    r.render_into(&mut grid, s, *f, *v); // warm-up
                }
                let t = Instant::now();
                for (s, f, v) in &work {
                    r.render_into(&mut grid, s, *f, *v);
                }
                let secs = t.elapsed().as_secs_f64();
                println!(
                    "raster {}x{} @ {} m: {} frames in {:.3} s = {:.0} frames/s ({:.2} ms/frame)",
                    spec.rows,
                    spec.cols,
                    spec.resolution,
                    work.len(),
                    secs,
                    work.len() as f64 / secs,
                    1e3 * secs / work.len() as f64
                );
            }
            Ok(0)
        }
    }
}
