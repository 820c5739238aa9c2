//! `infer data summary` and `infer data render`.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Subcommand;

use infer_eval::kitti::KittiDataset;
use infer_eval::{EpisodeFilter, select_episodes};
use infer_sim::{AgentId, GridSpec, Rasterizer, StaticChannel};

use super::KittiArgs;

#[derive(Subcommand, Debug)]
pub enum DataCommand {
    /// Per sequence: frames, vehicle tracks, trajectories kept by each filter, map and
    /// registration residual.
    Summary {
        #[command(flatten)]
        kitti: KittiArgs,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Write PNGs of chosen frames (road teal, obstacles magenta, lanes grey, vehicles blue,
    /// target orange, ego white at the left middle).
    Render {
        #[command(flatten)]
        kitti: KittiArgs,
        /// Sequence (0005) or raw drive (2011_09_26_drive_0001_sync) to render.
        #[arg(long, value_name = "NAME")]
        sequence: String,
        /// Frames to render, comma-separated.
        #[arg(long, value_name = "F,F,...", value_delimiter = ',', default_value = "0")]
        frames: Vec<usize>,
        /// Track id of the vehicle of interest drawn in the target channel (none if absent).
        #[arg(long, value_name = "ID")]
        voi: Option<u32>,
        /// Cells per side.
        #[arg(long, default_value_t = 512)]
        size: usize,
        /// Metres per cell.
        #[arg(long, default_value_t = 0.25)]
        resolution: f64,
        /// Mirror the scene across the ego's forward axis (a left-hand-traffic version).
        #[arg(long)]
        mirror: bool,
        /// Output folder.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
}

pub fn run(cmd: DataCommand) -> anyhow::Result<i32> {
    match cmd {
        DataCommand::Summary { kitti, json } => {
            let data = kitti.load()?;
            if json {
                println!("{}", serde_json::to_string_pretty(&data.info)?);
            } else {
                print!("{}", summary_table(&data));
            }
            Ok(0)
        }
        DataCommand::Render { kitti, sequence, frames, voi, size, resolution, mirror, out } => {
            anyhow::ensure!(size > 0, "--size must be at least 1");
            anyhow::ensure!(resolution > 0.0, "--resolution must be positive");
            let data = kitti.load()?;
            let written = render(&data, &sequence, &frames, voi, GridSpec::square(size, resolution), mirror, &out)?;
            for p in written {
                println!("{}", p.display());
            }
            Ok(0)
        }
    }
}

/// The summary table printed by `infer data summary`.
pub fn summary_table(data: &KittiDataset) -> String {
    let paper = select_episodes(&data.scenes, &EpisodeFilter::PAPER, &GridSpec::PAPER);
    let loose = select_episodes(&data.scenes, &EpisodeFilter::LOOSE, &GridSpec::PAPER);
    let count = |eps: &[infer_eval::Episode], i: usize| eps.iter().filter(|e| e.scene == i).count();
    let mut out = format!(
        "{:<28} {:>6} {:>8} {:>6} {:>6}  {:<30} {:>17} {:>17} {:>6}\n",
        "sequence", "frames", "vehicles", ">=6s", ">=3s", "map", "global med/p90 m", "window med/p90 m", "dets"
    );
    for (i, info) in data.info.iter().enumerate() {
        let (g, w) = match &info.registration {
            Some(r) => (
                format!("{:.2} / {:.2}", r.global.median, r.global.p90),
                format!("{:.2} / {:.2}", r.windowed.median, r.windowed.p90),
            ),
            None => ("-".into(), "-".into()),
        };
        out += &format!(
            "{:<28} {:>6} {:>8} {:>6} {:>6}  {:<30} {:>17} {:>17} {:>6}\n",
            info.name,
            info.frames,
            info.vehicle_tracks,
            count(&paper, i),
            count(&loose, i),
            info.map.clone().unwrap_or_else(|| "none".into()),
            g,
            w,
            info.detections.map_or("-".into(), |d| d.to_string())
        );
    }
    let with_map = data.scenes.iter().filter(|s| s.has_channel(StaticChannel::Road)).count();
    out += &format!(
        "\n{} scenes ({} with a road/obstacle map); trajectories kept: {} by the paper filter (>= 6 s), {} by the loose filter (>= 3 s).\n",
        data.scenes.len(),
        with_map,
        paper.len(),
        loose.len()
    );
    out += "Lane channel: empty on all real KITTI grids (the data has no lane markings).\n";
    out += "Residuals: distance between matched positions after mapping the tracking pose frame onto the raw drive (global similarity vs per-frame windowed fit).\n";
    out
}

fn render(
    data: &KittiDataset,
    sequence: &str,
    frames: &[usize],
    voi: Option<u32>,
    spec: GridSpec,
    mirror: bool,
    out: &std::path::Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let Some(scene) = data.scenes.iter().find(|s| s.provenance.sequence == sequence) else {
        let names: Vec<&str> = data.scenes.iter().map(|s| s.provenance.sequence.as_str()).collect();
        bail!("no sequence named {sequence}; available: {}", names.join(", "));
    };
    let scene = if mirror { scene.mirrored() } else { scene.clone() };
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let raster = Rasterizer::new(spec);
    let mut written = Vec::new();
    for &f in frames {
        if f >= scene.frames.len() {
            bail!("frame {f} is past the end of {sequence} ({} frames)", scene.frames.len());
        }
        let grid = raster.render(&scene, f, voi.map(AgentId));
        let suffix = if mirror { "_mirrored" } else { "" };
        let path = out.join(format!("{sequence}_{f:04}{suffix}.png"));
        infer_sim::render::save_png(&infer_sim::render::to_rgb(&grid), &path)
            .with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
    }
    Ok(written)
}
