//! Looking at data: the per-sequence summaries of `infer data summary`, renders of chosen
//! frames, the map registration's self-check and the validation of scene files.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

use infer_eval::kitti::KittiDataset;
use infer_eval::{DRIVING_MPS, EpisodeFilter, course_turn, select_episodes, window_frames};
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

/// How a dataset's vehicles move, sampled per vehicle-frame: what `infer data summary --compare`
/// sets beside another dataset (synthetic traffic beside KITTI's), so the gap between simulation
/// and a recording is a number. Every quantity comes from positions, with one definition for
/// every dataset whatever its frame rate or sensor: speed over a 0.5 s window centred on the
/// frame, acceleration and yaw rate (of the course, the direction of travel) as the change over
/// 1 s, the headway as the time to reach the vehicle ahead in the same corridor.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MotionSamples {
    /// Speed of every vehicle-frame, m/s (parked vehicles included).
    pub speed: Vec<f64>,
    /// Longitudinal acceleration where the vehicle moves (at least 1 m/s at either end), m/s^2.
    pub acceleration: Vec<f64>,
    /// Yaw rate of the course where the vehicle drives (at least 2 m/s at both ends), rad/s.
    pub yaw_rate: Vec<f64>,
    /// Time headway to the nearest vehicle ahead (within 80 m ahead and 1.75 m sideways of
    /// the course) where the vehicle drives at least 2 m/s, seconds.
    pub headway: Vec<f64>,
}

impl MotionSamples {
    /// The samples of every vehicle of `scenes`.
    pub fn of(scenes: &[Scene]) -> Self {
        let mut out = MotionSamples::default();
        for scene in scenes {
            let fps = scene.frame_rate;
            let (half, whole) = (infer_sim::frames_in(0.25, fps).max(1), infer_sim::frames_in(0.5, fps).max(1));
            for track in scene.tracks().iter().filter(|t| t.class.is_vehicle()) {
                for run in track.contiguous_runs() {
                    let at = |i: usize| run[i].1.position;
                    // Velocity over the window centred on run index i, when the run covers it.
                    let velocity = |i: usize| -> Option<nalgebra::Vector2<f64>> {
                        let (a, b) = (i.checked_sub(half)?, i + half);
                        (b < run.len()).then(|| (at(b) - at(a)) * fps / (b - a) as f64)
                    };
                    for (i, (frame_index, _)) in run.iter().enumerate() {
                        let Some(v) = velocity(i) else { continue };
                        let speed = v.norm();
                        out.speed.push(speed);
                        if let (Some(a), Some(b)) = (i.checked_sub(whole).and_then(velocity), velocity(i + whole)) {
                            let dt = 2.0 * whole as f64 / fps;
                            if a.norm().max(b.norm()) >= 1.0 {
                                out.acceleration.push((b.norm() - a.norm()) / dt);
                            }
                            if let Some(turn) = course_turn(a, b) {
                                out.yaw_rate.push(turn / dt);
                            }
                        }
                        if speed >= DRIVING_MPS {
                            let frame = &scene.frames[*frame_index];
                            let (dir, me) = (v / speed, at(i));
                            let ahead = frame
                                .agents
                                .iter()
                                .filter(|o| o.id != track.id && o.class.is_vehicle())
                                .filter_map(|o| {
                                    let d = o.position - me;
                                    let (forward, side) = (d.dot(&dir), dir.x * d.y - dir.y * d.x);
                                    (forward > 0.0 && forward <= 80.0 && side.abs() <= 1.75).then_some(forward)
                                })
                                .fold(f64::INFINITY, f64::min);
                            if ahead.is_finite() {
                                out.headway.push(ahead / speed);
                            }
                        }
                    }
                }
            }
        }
        out
    }
}

/// A distribution in brief.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Quantiles {
    /// Samples.
    pub n: usize,
    /// 10th, 50th and 90th percentiles.
    pub p10: f64,
    /// The median.
    pub p50: f64,
    /// The 90th percentile.
    pub p90: f64,
}

/// One quantity of [`MotionComparison`].
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct MotionRow {
    /// What is compared (`speed`, ...).
    pub quantity: &'static str,
    /// Its unit.
    pub unit: &'static str,
    /// The dataset's distribution.
    pub data: Option<Quantiles>,
    /// The reference's.
    pub reference: Option<Quantiles>,
    /// The Wasserstein-1 (earth mover's) distance between the two, in the quantity's unit:
    /// the mean shift that turns one distribution into the other.
    pub wasserstein: Option<f64>,
}

/// How a dataset's motion differs from a reference's ([`MotionSamples`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct MotionComparison {
    /// The dataset.
    pub data: String,
    /// The reference (KITTI, say).
    pub reference: String,
    /// Share of vehicle-frames driving at least 2 m/s: the dataset's, the reference's.
    pub driving_share: (f64, f64),
    /// Speed, acceleration, yaw rate, headway.
    pub rows: Vec<MotionRow>,
}

impl MotionComparison {
    /// `data` (named `data_name`) against `reference`.
    pub fn new(data_name: &str, data: &MotionSamples, reference_name: &str, reference: &MotionSamples) -> Self {
        let share = |s: &MotionSamples| {
            if s.speed.is_empty() {
                0.0
            } else {
                s.speed.iter().filter(|v| **v >= DRIVING_MPS).count() as f64 / s.speed.len() as f64
            }
        };
        let row = |quantity, unit, a: &[f64], b: &[f64]| {
            let (a, b) = (sorted(a), sorted(b));
            MotionRow { quantity, unit, data: quantiles(&a), reference: quantiles(&b), wasserstein: distance(&a, &b) }
        };
        MotionComparison {
            data: data_name.to_string(),
            reference: reference_name.to_string(),
            driving_share: (share(data), share(reference)),
            rows: vec![
                row("speed", "m/s", &data.speed, &reference.speed),
                row("acceleration", "m/s^2", &data.acceleration, &reference.acceleration),
                row("yaw rate", "rad/s", &data.yaw_rate, &reference.yaw_rate),
                row("headway", "s", &data.headway, &reference.headway),
            ],
        }
    }

    /// The comparison as a table.
    pub fn to_table(&self) -> String {
        let q = |q: &Option<Quantiles>| {
            q.map_or("-".to_string(), |q| format!("{:.2} / {:.2} / {:.2} (n={})", q.p10, q.p50, q.p90, q.n))
        };
        let mut out = format!(
            "this dataset: {}\nreference:    {}\nvehicle-frames, p10 / median / p90 (samples)\n{:<22} {:>32} {:>32} {:>12}\n",
            self.data, self.reference, "quantity", "this dataset", "reference", "Wasserstein"
        );
        for r in &self.rows {
            out += &format!(
                "{:<22} {:>32} {:>32} {:>12}\n",
                format!("{} ({})", r.quantity, r.unit),
                q(&r.data),
                q(&r.reference),
                r.wasserstein.map_or("-".to_string(), |w| format!("{w:.3}"))
            );
        }
        out += &format!(
            "driving (>= 2 m/s): {:.0}% of this dataset's vehicle-frames, {:.0}% of the reference's; acceleration where moving, yaw rate and headway where driving\n",
            100.0 * self.driving_share.0,
            100.0 * self.driving_share.1,
        );
        out
    }
}

/// The value below which a share `p` of the sorted `v` lies (linear between order statistics).
fn quantile(sorted: &[f64], p: f64) -> f64 {
    let x = p * (sorted.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x - x.floor());
    let j = (i + 1).min(sorted.len() - 1);
    sorted[i] + f * (sorted[j] - sorted[i])
}

fn sorted(v: &[f64]) -> Vec<f64> {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    s.sort_by(f64::total_cmp);
    s
}

/// The quantiles of a sorted sample.
fn quantiles(s: &[f64]) -> Option<Quantiles> {
    (!s.is_empty()).then(|| Quantiles {
        n: s.len(),
        p10: quantile(s, 0.1),
        p50: quantile(s, 0.5),
        p90: quantile(s, 0.9),
    })
}

/// The Wasserstein-1 distance between two samples: the mean absolute difference of their
/// quantile functions, on 1,000 levels.
pub fn wasserstein(a: &[f64], b: &[f64]) -> Option<f64> {
    distance(&sorted(a), &sorted(b))
}

/// [`wasserstein`] of two sorted samples.
fn distance(a: &[f64], b: &[f64]) -> Option<f64> {
    if a.is_empty() || b.is_empty() {
        return None;
    }
    const LEVELS: usize = 1000;
    let sum: f64 = (0..LEVELS)
        .map(|k| {
            let p = (k as f64 + 0.5) / LEVELS as f64;
            (quantile(a, p) - quantile(b, p)).abs()
        })
        .sum();
    Some(sum / LEVELS as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_distance_of_a_shifted_sample_is_the_shift_and_of_itself_zero() {
        let a: Vec<f64> = (0..500).map(|i| i as f64 / 50.0).collect();
        let b: Vec<f64> = a.iter().map(|x| x + 1.5).collect();
        assert!((wasserstein(&a, &b).unwrap() - 1.5).abs() < 1e-9);
        assert_eq!(wasserstein(&a, &a), Some(0.0));
        assert_eq!(wasserstein(&a, &[]), None);
    }

    #[test]
    fn a_convoy_at_ten_metres_a_second_has_that_speed_no_turn_and_its_headway() {
        // Cars 1 and 2 drive along +x at 10 m/s, car 2 20 m ahead of car 1 in the same lane.
        let mut scene = crate::testing::convoy("c", 10.0, 6.0, 2, 0.0);
        for f in &mut scene.frames {
            f.agents[1].position.x += 20.0;
        }
        let s = MotionSamples::of(&[scene]);
        assert!(!s.speed.is_empty() && s.speed.iter().all(|v| (v - 10.0).abs() < 1e-9), "{:?}", &s.speed[..3]);
        assert!(s.acceleration.iter().all(|a| a.abs() < 1e-9));
        assert!(s.yaw_rate.iter().all(|w| w.abs() < 1e-9));
        // Only car 1 has a leader: 20 m at 10 m/s.
        assert!(!s.headway.is_empty() && s.headway.iter().all(|h| (h - 2.0).abs() < 1e-9), "{:?}", s.headway);
        let c = MotionComparison::new("c", &s, "c", &s);
        assert!(c.rows.iter().all(|r| r.wasserstein == Some(0.0)));
        assert_eq!(c.driving_share, (1.0, 1.0));
        assert!(c.to_table().contains("headway (s)"), "{}", c.to_table());
    }
}
