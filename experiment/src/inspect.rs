//! Looking at data: the per-sequence summaries of `infer data summary`, renders of chosen
//! frames, the map registration's self-check and the validation of scene files.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

use infer_eval::kitti::KittiDataset;
use infer_eval::{EpisodeFilter, select_episodes, window_frames};
use infer_sim::{AgentId, GridSpec, Rasterizer, Scene, StaticChannel};

/// `infer data validate`: every problem of every path, then the exit code (1 if any).
pub fn validate(paths: &[PathBuf]) -> anyhow::Result<i32> {
    let mut failed = 0;
    for path in paths {
        let r = infer_sim::validate::validate_path(path)?;
        if r.problems.is_empty() {
            println!("{}: ok ({})", path.display(), crate::options::plural(r.scenes, "scene"));
            continue;
        }
        failed += 1;
        for (at, p) in &r.problems {
            let sep = if at.is_empty() { String::new() } else { format!("{at}: ") };
            println!("{}: {sep}{p}", path.display());
        }
    }
    Ok(if failed == 0 { 0 } else { 1 })
}

/// The summary table printed by `infer data summary`.
pub fn summary_table(data: &KittiDataset) -> String {
    let paper = select_episodes(&data.scenes, &EpisodeFilter::PAPER, &GridSpec::PAPER);
    let loose = select_episodes(&data.scenes, &EpisodeFilter::LOOSE, &GridSpec::PAPER);
    let count = |eps: &[infer_eval::Episode], i: usize| eps.iter().filter(|e| e.scene == i).count();
    let mut out = format!(
        "{:<28} {:>6} {:>8} {:>6} {:>6} {:>10}  {:<30} {:>17} {:>17} {:>6}\n",
        "sequence",
        "frames",
        "vehicles",
        ">=6s",
        ">=3s",
        "train-frms",
        "map",
        "global med/p90 m",
        "window med/p90 m",
        "dets"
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
            "{:<28} {:>6} {:>8} {:>6} {:>6} {:>10}  {:<30} {:>17} {:>17} {:>6}\n",
            info.name,
            info.frames,
            info.vehicle_tracks,
            count(&paper, i),
            count(&loose, i),
            window_frames(std::slice::from_ref(&data.scenes[i]), &EpisodeFilter::LOOSE, &GridSpec::PAPER),
            info.map.clone().unwrap_or_else(|| "none".into()),
            g,
            w,
            info.detections.map_or("-".into(), |d| d.to_string())
        );
    }
    let with_map = data.scenes.iter().filter(|s| s.has_channel(StaticChannel::Road)).count();
    out += &format!(
        "\n{} scenes ({} with a road/obstacle map); trajectories kept: {} by the paper filter (>= 6 s), {} by the loose filter (>= 3 s); {}.\n",
        data.scenes.len(),
        with_map,
        paper.len(),
        loose.len(),
        training_frames_text(&data.scenes)
    );
    out += "Lane channel: empty on all real KITTI grids (the data has no lane markings).\n";
    out += "Residuals: distance between matched positions after mapping the tracking pose frame onto the raw drive (global similarity vs per-frame windowed fit).\n";
    out
}

/// One synthetic scene in `infer data summary --json`.
pub fn scene_row(s: &Scene) -> serde_json::Value {
    let paper = select_episodes(std::slice::from_ref(s), &EpisodeFilter::PAPER, &GridSpec::PAPER).len();
    serde_json::json!({
        "sequence": s.provenance.sequence,
        "frames": s.frames.len(),
        "frame_rate": s.frame_rate,
        "handedness": s.handedness,
        "vehicle_tracks": s.tracks().iter().filter(|t| t.class.is_vehicle()).count(),
        "trajectories_paper_filter": paper,
        "trajectories_loose_filter": select_episodes(std::slice::from_ref(s), &EpisodeFilter::LOOSE, &GridSpec::PAPER).len(),
        "training_vehicle_frames": window_frames(std::slice::from_ref(s), &EpisodeFilter::LOOSE, &GridSpec::PAPER),
    })
}

/// The summary table of a synthetic dataset.
pub fn synthetic_table(name: &str, scenes: &[Scene]) -> String {
    let mut out = format!(
        "{name}\n{:<40} {:>6} {:>5} {:>8} {:>6} {:>6} {:>10}\n",
        "scene", "frames", "Hz", "vehicles", ">=6s", ">=3s", "train-frms"
    );
    let (mut paper_all, mut loose_all) = (0, 0);
    for s in scenes {
        let one = std::slice::from_ref(s);
        let paper = select_episodes(one, &EpisodeFilter::PAPER, &GridSpec::PAPER).len();
        let loose = select_episodes(one, &EpisodeFilter::LOOSE, &GridSpec::PAPER).len();
        (paper_all, loose_all) = (paper_all + paper, loose_all + loose);
        out += &format!(
            "{:<40} {:>6} {:>5} {:>8} {:>6} {:>6} {:>10}\n",
            s.provenance.sequence,
            s.frames.len(),
            infer_sim::synth::scenes::fmt_rate(s.frame_rate),
            s.tracks().iter().filter(|t| t.class.is_vehicle()).count(),
            paper,
            loose,
            window_frames(one, &EpisodeFilter::LOOSE, &GridSpec::PAPER)
        );
    }
    out += &format!(
        "\n{} scenes, {} frames; trajectories kept: {paper_all} by the paper filter (>= 6 s), {loose_all} by the loose filter (>= 3 s); {}.\n",
        scenes.len(),
        scenes.iter().map(|s| s.frames.len()).sum::<usize>(),
        training_frames_text(scenes)
    );
    out
}

/// The footer's measure of training material (see [`window_frames`]).
fn training_frames_text(scenes: &[Scene]) -> String {
    format!(
        "{} vehicle-frames in windows of >= 3 s inside the grid (train-frms: what training windows are cut from)",
        window_frames(scenes, &EpisodeFilter::LOOSE, &GridSpec::PAPER)
    )
}

/// PNGs of `frames` of the scene named `sequence` (mirrored if asked) in `out`, the vehicle
/// `voi` as target; every frame is checked before the first is written.
pub fn render(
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

/// `infer data registration`: how far registering each map without the scored track itself
/// moves it under the track's future positions (per track when `per_track`), as text.
pub fn registration_text(kitti_root: &Path, per_track: bool) -> anyhow::Result<String> {
    let mut opts = infer_eval::kitti::KittiOptions::new(kitti_root);
    opts.include_raw_only = false;
    let shifts = infer_eval::kitti::self_registration_shifts(&opts, &EpisodeFilter::PAPER)?;
    anyhow::ensure!(!shifts.is_empty(), "no scored track of a sequence with a map");
    let mut out = String::new();
    if per_track {
        for s in &shifts {
            out += &format!("{} vehicle {:>3}: max {:.4} m, mean {:.4} m\n", s.sequence, s.vehicle, s.max_m, s.mean_m);
        }
    }
    let mut max: Vec<f64> = shifts.iter().map(|s| s.max_m).collect();
    max.sort_by(f64::total_cmp);
    let mean = shifts.iter().map(|s| s.mean_m).sum::<f64>() / shifts.len() as f64;
    out += &format!(
        "{} scored tracks on mapped sequences: registering the map without the track itself (as its grids are drawn) moves the map under its future positions by {:.3} m on average; largest shift per track: median {:.3} m, 90th percentile {:.3} m, max {:.3} m\n",
        shifts.len(),
        mean,
        max[max.len() / 2],
        max[(max.len() - 1) * 9 / 10],
        max[max.len() - 1]
    );
    Ok(out)
}
