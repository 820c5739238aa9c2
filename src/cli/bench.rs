//! `infer bench`: speed figures.

use std::path::PathBuf;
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
    /// Synthetic generation of one shard: scenes/s and rasterised frames/s, each stage's
    /// time, and libsumo's raw stepping rate on the same simulation (the harness's overhead
    /// over SUMO itself as a ratio).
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
    Raster {
        #[command(flatten)]
        kitti: KittiArgs,
        /// Frames rendered per grid size.
        #[arg(long, default_value_t = 400)]
        frames: usize,
    },
}

/// Whole-shard generation time over libsumo's raw stepping: goal, stretch goal.
const GENERATION_RATIO_GOAL: (f64, f64) = (1.5, 1.2);
/// Training step time over PyTorch's at the same shape: goal, stretch goal.
const TRAIN_RATIO_GOAL: (f64, f64) = (1.0, 0.7);
/// Rasterised frames per second per thread at 256 x 256 (the goal at other sizes scales with
/// the cell count).
const RASTER_GOAL_256: f64 = 10_000.0;

/// `goal at most 1.5 (stretch 1.2): met` for a ratio where lower is better.
fn at_most(value: f64, (goal, stretch): (f64, f64)) -> String {
    let verdict = if value <= stretch {
        "stretch goal met"
    } else if value <= goal {
        "met"
    } else {
        "not met"
    };
    format!("goal at most {goal} (stretch {stretch}): {verdict}")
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
            let ratio = ours / theirs;
            line += &format!("; pytorch {theirs:.1} ms; ratio burn/pytorch {ratio:.2}");
            if train {
                line += &format!(" ({})", at_most(ratio, TRAIN_RATIO_GOAL));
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
                let rate = work.len() as f64 / secs;
                // The goal scales with the cells a frame has: 10,000 frames/s at 256 x 256.
                let goal = RASTER_GOAL_256 * (256.0 * 256.0) / (spec.rows * spec.cols) as f64;
                println!(
                    "raster {}x{} @ {} m: {} frames in {:.3} s = {rate:.0} frames/s ({:.2} ms/frame); goal at least {goal:.0} frames/s per thread: {}",
                    spec.rows,
                    spec.cols,
                    spec.resolution,
                    work.len(),
                    secs,
                    1e3 * secs / work.len() as f64,
                    if rate >= goal { "met" } else { "not met" }
                );
            }
            Ok(0)
        }
    }
}

fn generate(path: &std::path::Path, index: u32) -> anyhow::Result<i32> {
    use infer_sim::synth::{Scenario, SumoInstall, shard};
    let scenario = Scenario::load(path)?;
    let install = SumoInstall::locate()?;
    let work = tempfile::tempdir().context("making a scratch folder")?;
    let started = Instant::now();
    let (file, times, req) = shard::generate_shard_timed(&install, &scenario, index, work.path(), &mut |_| {})?;
    let clock = Instant::now();
    let bytes = shard::encode_shard(&file);
    let encode_s = clock.elapsed().as_secs_f64();
    let total = started.elapsed().as_secs_f64();
    let frames: usize = file.scenes.iter().map(|s| s.frames.len()).sum();

    // Rasterise every frame of every scene at the paper's grid, the first agent as VoI.
    let raster = Rasterizer::new(GridSpec::PAPER);
    let mut grid = Grid::zeros(GridSpec::PAPER);
    let clock = Instant::now();
    for s in &file.scenes {
        for f in 0..s.frames.len() {
            raster.render_into(&mut grid, s, f, s.frames[f].agents.first().map(|a| a.id));
        }
    }
    let raster_s = clock.elapsed().as_secs_f64();

    let (raw_s, steps) = infer_sim::synth::sumo::raw_stepping(&install, &req)?;
    let sim_seconds = req.end_s;
    println!(
        "scenario {} shard {index}: {} scenes, {frames} frames, {} bytes",
        scenario.name,
        file.scenes.len(),
        bytes.len()
    );
    println!(
        "stages: network+demand {:.2} s, simulation (reading every vehicle each step) {:.2} s, layout {:.3} s, scenes (interpolation, rays, randomisation) {:.2} s, encoding {:.3} s",
        times.network_s, times.simulate_s, times.layout_s, times.scenes_s, encode_s
    );
    println!(
        "generation: {:.2} scenes/s, {:.0} frames/s ({:.2} s for the shard)",
        file.scenes.len() as f64 / (total + encode_s),
        frames as f64 / (total + encode_s),
        total + encode_s
    );
    println!(
        "rasterising at 512x512 @ 0.25 m: {:.0} frames/s ({frames} frames in {raster_s:.2} s)",
        frames as f64 / raster_s
    );
    println!(
        "libsumo raw stepping: {:.0} steps/s ({steps} steps, {sim_seconds:.0} s simulated, in {raw_s:.2} s); harness recording {:.0} steps/s",
        steps as f64 / raw_s,
        steps as f64 / times.simulate_s
    );
    let whole = (total + encode_s) / raw_s;
    println!(
        "overhead ratios: simulation with reading / raw stepping = {:.2}; whole shard (tools, simulation, layout, scenes, encoding) / raw stepping = {whole:.2} ({})",
        times.simulate_s / raw_s,
        at_most(whole, GENERATION_RATIO_GOAL)
    );
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ratios_are_judged_against_the_goal_and_the_stretch_goal() {
        assert_eq!(at_most(2.44, GENERATION_RATIO_GOAL), "goal at most 1.5 (stretch 1.2): not met");
        assert!(at_most(1.3, GENERATION_RATIO_GOAL).ends_with(": met"));
        assert!(at_most(0.7, TRAIN_RATIO_GOAL).ends_with("stretch goal met"));
    }
}
