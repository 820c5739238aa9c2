//! `infer bench`: speed figures.

use std::time::Instant;

use clap::Subcommand;

use infer_sim::{AgentId, Grid, GridSpec, Rasterizer, Scene};

use super::KittiArgs;

#[derive(Subcommand, Debug)]
pub enum BenchCommand {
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

pub fn run(cmd: BenchCommand) -> anyhow::Result<i32> {
    match cmd {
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
