//! `infer data summary` and `infer data render`.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Subcommand;

use infer_eval::kitti::KittiDataset;
use infer_eval::{EpisodeFilter, select_episodes};
use infer_sim::{AgentId, GridSpec, Rasterizer, Scene, StaticChannel};

use super::DataArgs;

#[derive(Subcommand, Debug)]
pub enum DataCommand {
    /// Per sequence: frames, vehicle tracks, trajectories kept by each filter, map and
    /// registration residual.
    Summary {
        #[command(flatten)]
        data: DataArgs,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Write PNGs of chosen frames (road teal, obstacles magenta, lanes grey, vehicles blue,
    /// target orange, ego white at the left middle).
    Render {
        #[command(flatten)]
        data: DataArgs,
        /// Sequence (0005), raw drive (2011_09_26_drive_0001_sync) or synthetic scene
        /// (town-grid-rht-s00000-c00-10hz; `infer data summary --data DIR` lists them) to render.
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
        DataCommand::Summary { data, json } if !data.is_kitti() => {
            let (scenes, name) = data.load()?;
            if json {
                let rows: Vec<_> = scenes.iter().map(scene_row).collect();
                println!("{}", serde_json::to_string_pretty(&rows)?);
            } else {
                print!("{}", synthetic_table(&name, &scenes));
            }
            Ok(0)
        }
        DataCommand::Summary { data, json } => {
            let data = data.kitti.load()?;
            if json {
                println!("{}", serde_json::to_string_pretty(&data.info)?);
            } else {
                print!("{}", summary_table(&data));
            }
            Ok(0)
        }
        DataCommand::Render { data, sequence, frames, voi, size, resolution, mirror, out } => {
            anyhow::ensure!(size > 0, "--size must be at least 1");
            anyhow::ensure!(resolution > 0.0, "--resolution must be positive");
            let (scenes, _) = data.load()?;
            let written = render(&scenes, &sequence, &frames, voi, GridSpec::square(size, resolution), mirror, &out)?;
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

/// One synthetic scene in `infer data summary --json`.
fn scene_row(s: &Scene) -> serde_json::Value {
    let paper = select_episodes(std::slice::from_ref(s), &EpisodeFilter::PAPER, &GridSpec::PAPER).len();
    serde_json::json!({
        "sequence": s.provenance.sequence,
        "frames": s.frames.len(),
        "frame_rate": s.frame_rate,
        "handedness": s.handedness,
        "vehicle_tracks": s.tracks().iter().filter(|t| t.class.is_vehicle()).count(),
        "trajectories_paper_filter": paper,
    })
}

/// The summary table of a synthetic dataset.
pub fn synthetic_table(name: &str, scenes: &[Scene]) -> String {
    let mut out =
        format!("{name}\n{:<40} {:>6} {:>5} {:>8} {:>6} {:>6}\n", "scene", "frames", "Hz", "vehicles", ">=6s", ">=3s");
    let (mut paper_all, mut loose_all) = (0, 0);
    for s in scenes {
        let one = std::slice::from_ref(s);
        let paper = select_episodes(one, &EpisodeFilter::PAPER, &GridSpec::PAPER).len();
        let loose = select_episodes(one, &EpisodeFilter::LOOSE, &GridSpec::PAPER).len();
        (paper_all, loose_all) = (paper_all + paper, loose_all + loose);
        out += &format!(
            "{:<40} {:>6} {:>5} {:>8} {:>6} {:>6}\n",
            s.provenance.sequence,
            s.frames.len(),
            infer_sim::synth::scenes::fmt_rate(s.frame_rate),
            s.tracks().iter().filter(|t| t.class.is_vehicle()).count(),
            paper,
            loose
        );
    }
    out += &format!(
        "\n{} scenes; trajectories kept: {paper_all} by the paper filter (>= 6 s), {loose_all} by the loose filter (>= 3 s).\n",
        scenes.len()
    );
    out
}

fn render(
    scenes: &[Scene],
    sequence: &str,
    frames: &[usize],
    voi: Option<u32>,
    spec: GridSpec,
    mirror: bool,
    out: &std::path::Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let Some(scene) = scenes.iter().find(|s| s.provenance.sequence == sequence) else {
        let names: Vec<&str> = scenes.iter().map(|s| s.provenance.sequence.as_str()).collect();
        bail!("no sequence named {sequence}; available: {}", names.join(", "));
    };
    // Every frame is checked before the first PNG is written: a bad list writes nothing.
    if let Some(f) = frames.iter().find(|f| **f >= scene.frames.len()) {
        bail!("frame {f} is past the end of {sequence} ({} frames)", scene.frames.len());
    }
    let scene = if mirror { scene.mirrored() } else { scene.clone() };
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let raster = Rasterizer::new(spec);
    let mut written = Vec::new();
    for &f in frames {
        let grid = raster.render(&scene, f, voi.map(AgentId));
        let suffix = if mirror { "_mirrored" } else { "" };
        let path = out.join(format!("{sequence}_{f:04}{suffix}.png"));
        infer_sim::render::save_png(&infer_sim::render::to_rgb(&grid), &path)
            .with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
    }
    Ok(written)
}
