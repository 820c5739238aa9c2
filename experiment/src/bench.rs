//! The speed figures of `infer bench`, each beside its goal or its peer: the rasteriser in
//! frames per second, one shard's generation against libsumo's raw stepping, and the
//! network's training step against the PyTorch reference run back to back.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use anyhow::Context;

use infer_model::{Architecture, InferNetConfig};
use infer_sim::synth::shard::{self, StageTimes};
use infer_sim::synth::{Scenario, SumoInstall};
use infer_sim::{AgentId, Grid, GridSpec, Rasterizer, Scene};

/// Whole-shard generation time over libsumo's raw stepping: goal, stretch goal.
pub const GENERATION_RATIO_GOAL: (f64, f64) = (1.5, 1.2);
/// Training step time over PyTorch's at the same shape: goal, stretch goal.
pub const TRAIN_RATIO_GOAL: (f64, f64) = (1.0, 0.7);
/// Rasterised frames per second per thread at 256 x 256 (the goal at other sizes scales with
/// the cell count).
pub const RASTER_GOAL_256: f64 = 10_000.0;

/// `goal at most 1.5 (stretch 1.2): met` for a ratio where lower is better.
pub fn at_most(value: f64, (goal, stretch): (f64, f64)) -> String {
    let verdict = if value <= stretch {
        "stretch goal met"
    } else if value <= goal {
        "met"
    } else {
        "not met"
    };
    format!("goal at most {goal} (stretch {stretch}): {verdict}")
}

/// One grid size's rasterising speed.
#[derive(Clone, Debug)]
pub struct RasterFigure {
    /// The grid.
    pub spec: GridSpec,
    /// Frames rendered.
    pub frames: usize,
    /// Seconds they took.
    pub seconds: f64,
}

impl RasterFigure {
    /// Frames per second.
    pub fn rate(&self) -> f64 {
        self.frames as f64 / self.seconds
    }

    /// The goal at this grid's cell count, frames per second per thread.
    pub fn goal(&self) -> f64 {
        RASTER_GOAL_256 * (256.0 * 256.0) / (self.spec.rows * self.spec.cols) as f64
    }
}

/// Renders `frames` frames cycling over `scenes` (every channel, the frame's first agent as
/// VoI) at the paper's grid and the network's, on one thread, after 20 frames of warm-up.
pub fn raster(scenes: &[&Scene], frames: usize) -> anyhow::Result<Vec<RasterFigure>> {
    anyhow::ensure!(!scenes.is_empty(), "no scene to benchmark on");
    let work: Vec<(&Scene, usize, Option<AgentId>)> = scenes
        .iter()
        .flat_map(|s| (0..s.frames.len()).map(move |f| (*s, f, s.frames[f].agents.first().map(|a| a.id))))
        .cycle()
        .take(frames.max(1))
        .collect();
    Ok([GridSpec::PAPER, GridSpec::NETWORK]
        .into_iter()
        .map(|spec| {
            let r = Rasterizer::new(spec);
            let mut grid = Grid::zeros(spec);
            for (s, f, v) in work.iter().take(20) {
                r.render_into(&mut grid, s, *f, *v);
            }
            let t = Instant::now();
            for (s, f, v) in &work {
                r.render_into(&mut grid, s, *f, *v);
            }
            RasterFigure { spec, frames: work.len(), seconds: t.elapsed().as_secs_f64() }
        })
        .collect())
}

/// One shard's generation, stage by stage, beside libsumo stepping the same simulation.
#[derive(Clone, Debug)]
pub struct GenerationFigures {
    /// The scenario's name.
    pub scenario: String,
    /// Scenes made.
    pub scenes: usize,
    /// Frames made.
    pub frames: usize,
    /// Bytes of the encoded shard.
    pub bytes: usize,
    /// Each stage's seconds.
    pub stages: StageTimes,
    /// Encoding the shard, seconds.
    pub encode_s: f64,
    /// The whole shard (tools, simulation, layout, scenes, encoding), seconds.
    pub total_s: f64,
    /// Rasterising every frame at the paper's grid, seconds.
    pub raster_s: f64,
    /// libsumo stepping the same simulation without reading anything, seconds.
    pub raw_s: f64,
    /// Its steps.
    pub raw_steps: usize,
    /// Seconds simulated.
    pub simulated_s: f64,
}

impl GenerationFigures {
    /// The whole shard's time over libsumo's raw stepping (the harness's overhead).
    pub fn ratio(&self) -> f64 {
        self.total_s / self.raw_s
    }
}

/// Makes shard `index` of the scenario at `path` in a scratch folder, timing each stage,
/// rasterises its frames, and runs libsumo's raw stepping on the same simulation.
pub fn generation(path: &Path, index: u32) -> anyhow::Result<GenerationFigures> {
    let scenario = Scenario::load(path)?;
    let install = SumoInstall::locate()?;
    let work = tempfile::tempdir().context("making a scratch folder")?;
    let started = Instant::now();
    let (file, stages, req) = shard::generate_shard_timed(&install, &scenario, index, work.path(), &mut |_| {})?;
    let clock = Instant::now();
    let bytes = shard::encode_shard(&file).len();
    let encode_s = clock.elapsed().as_secs_f64();
    let total_s = started.elapsed().as_secs_f64();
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
    let (raw_s, raw_steps) = infer_sim::synth::sumo::raw_stepping(&install, &req)?;
    Ok(GenerationFigures {
        scenario: scenario.name.clone(),
        scenes: file.scenes.len(),
        frames,
        bytes,
        stages,
        encode_s,
        total_s,
        raster_s,
        raw_s,
        raw_steps,
        simulated_s: req.end_s,
    })
}

/// The PyTorch peer's milliseconds per frame-sample: `python script SIZE BATCH SEQ MODE` on one
/// thread (`OMP_NUM_THREADS=1`), read from its `ms_per_frame_sample=` line.
pub fn torch_peer(
    python: &Path,
    script: &Path,
    size: usize,
    batch: usize,
    seq: usize,
    mode: &str,
) -> anyhow::Result<f64> {
    let out = Command::new(python)
        .env("OMP_NUM_THREADS", "1")
        .arg(script)
        .args([size.to_string(), batch.to_string(), seq.to_string(), mode.to_string()])
        .output()
        .with_context(|| format!("running {} {}", python.display(), script.display()))?;
    anyhow::ensure!(out.status.success(), "the PyTorch peer failed: {}", String::from_utf8_lossy(&out.stderr));
    peer_figure(&String::from_utf8_lossy(&out.stdout))
}

/// The last `ms_per_frame_sample=` value the peer printed.
fn peer_figure(stdout: &str) -> anyhow::Result<f64> {
    stdout
        .lines()
        .filter_map(|l| l.strip_prefix("ms_per_frame_sample="))
        .next_back()
        .and_then(|v| v.trim().parse().ok())
        .context("the PyTorch peer printed no ms_per_frame_sample= line")
}

/// Shapes and repetitions of the network benchmarks.
#[derive(clap::Args, Debug, Clone)]
pub struct NetBenchArgs {
    /// `SIZExBATCH` shapes to measure (the peer's reference shapes by default).
    #[arg(long, value_delimiter = ',', default_value = "256x1,128x4")]
    pub shapes: Vec<String>,
    /// Frames per truncated-BPTT window.
    #[arg(long, default_value_t = 5)]
    pub seq: usize,
    /// Iterations per shape (the first is warm-up; the median of the rest is reported).
    #[arg(long, default_value_t = 5)]
    pub iters: usize,
    /// Python interpreter with torch to run `../shared/bench/infer_skip_torch.py` back to back
    /// (with OMP_NUM_THREADS=1) and print the ratio; e.g. ~/.cache/torch-ref/bin/python.
    #[arg(long, value_name = "PYTHON")]
    pub torch: Option<std::path::PathBuf>,
    /// The peer script.
    #[arg(long, value_name = "FILE", default_value = "../shared/bench/infer_skip_torch.py")]
    pub torch_script: std::path::PathBuf,
    /// Compute device.
    #[arg(long, value_enum, default_value_t = crate::options::DeviceArg::Flex)]
    pub device: crate::options::DeviceArg,
}

/// `infer bench train` / `infer bench infer`: one line per shape, beside the PyTorch peer
/// when asked.
pub fn network(args: &NetBenchArgs, train: bool) -> anyhow::Result<()> {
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
        let layers = infer_model::bench::layer_products(&InferNetConfig::new(Architecture::InferSkip), size);
        let achieved = infer_model::bench::frame_flops(&layers, train) / (ours * 1e-3) / 1e9;
        let mut line = format!(
            "burn {mode} {size}x{size} batch {batch} seq {}: {ours:.1} ms per frame-sample, {achieved:.1} GFLOP/s",
            args.seq
        );
        if args.device == crate::options::DeviceArg::Flex {
            line += &roofline(&layers, batch, achieved);
        }
        if let Some(py) = &args.torch {
            let theirs = torch_peer(py, &args.torch_script, size, batch, args.seq, mode)?;
            let ratio = ours / theirs;
            line += &format!("; pytorch {theirs:.1} ms; ratio burn/pytorch {ratio:.2}");
            if train {
                line += &format!(" ({})", at_most(ratio, TRAIN_RATIO_GOAL));
            }
        }
        println!("{line}");
    }
    Ok(())
}

/// `; GEMM of the same shapes 150.2 GFLOP/s on 1 thread, 290.1 on 2 (the step at 40% of it)`:
/// the rate the step's products reach on their own, timed here, on one thread and on the
/// threads the step ran on (rayon's pool).
fn roofline(layers: &[infer_model::bench::LayerProduct], batch: usize, achieved: f64) -> String {
    let threads = infer_model::cpu::compute_threads();
    let one = infer_model::bench::gemm_rate(layers, batch, 1, 5);
    let mut text = format!("; GEMM of the same shapes {one:.1} GFLOP/s on 1 thread");
    let limit = if threads > 1 {
        let all = infer_model::bench::gemm_rate(layers, batch, threads, 5);
        text += &format!(", {all:.1} on {threads}");
        all
    } else {
        one
    };
    text + &format!(" (the step at {:.0}% of it)", 100.0 * achieved / limit)
}

/// `infer bench raster`: `frames` frames per grid size on the KITTI scenes with a map, printed.
pub fn print_raster(kitti: &crate::options::KittiArgs, frames: usize) -> anyhow::Result<()> {
    let data = kitti.load()?;
    // Scenes with a raster map exercise every code path (boxes, Gaussian, map resampling).
    let scenes: Vec<&Scene> = data.scenes.iter().filter(|s| !s.map.is_empty()).collect();
    anyhow::ensure!(!scenes.is_empty(), "no KITTI scene with a map to benchmark on");
    for f in raster(&scenes, frames)? {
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
    Ok(())
}

/// `infer bench generate`: shard `index` of the scenario at `path`, its figures printed.
pub fn print_generation(path: &Path, index: u32) -> anyhow::Result<()> {
    let g = generation(path, index)?;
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
        at_most(g.ratio(), GENERATION_RATIO_GOAL)
    );
    Ok(())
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

    #[test]
    fn the_peers_last_figure_is_read_and_a_missing_one_is_an_error() {
        assert_eq!(peer_figure("warm-up\nms_per_frame_sample=9.5\nms_per_frame_sample= 8.25\n").unwrap(), 8.25);
        assert!(peer_figure("nothing\n").unwrap_err().to_string().contains("no ms_per_frame_sample= line"));
    }

    #[test]
    fn the_raster_goal_scales_with_the_cells() {
        let scene = crate::testing::convoy("a", 10.0, 3.0, 2, 4.0);
        let figures = raster(&[&scene], 30).unwrap();
        assert_eq!(figures.len(), 2);
        assert!(figures.iter().all(|f| f.frames == 30 && f.rate() > 0.0));
        assert_eq!(figures[0].goal(), RASTER_GOAL_256 / 4.0, "512 x 512 has four times the cells of 256 x 256");
    }
}
