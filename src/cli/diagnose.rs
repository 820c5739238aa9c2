//! `infer diagnose CHECKPOINT --out DIR`: what a person looks at before believing a number.
//!
//! * `per-step.png` / `per-step.json`: mean top-1 error at every future step of the network,
//!   constant velocity and the copy solution (`frozen`), on the same tracks;
//! * per-step offsets in `per-step.json`: the mean of (top-1 position - truth) at every step, in
//!   the scoring view's metres (x forward, y to the ego's left): a misaligned decoder or a
//!   biased prior shows up here as a steady offset while the errors only say "worse";
//! * the network's one-step errors from the true observed input at every observed frame
//!   (`network_one_step_error_per_observed_step_m`; the last is future step 1): its precision
//!   where nothing of its own is fed back, beside the rollout's per-step errors;
//! * `rollout-N.png`: the rolled-out maps of a few tracks at 0.1, 1, 2, 3 and 4 s, each panel a
//!   crop around the ground truth (green) with constant velocity (red) and the network's
//!   decoded position (cyan).

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use image::{Rgb, RgbImage};
use plotters::prelude::*;

use infer_eval::baselines::{ConstantVelocity, Frozen};
use infer_eval::{Predictor, Query, track_errors};
use infer_model::{Decoding, InferPredictor, MapKind};

use infer_experiment::diagnosis::{mean_offsets, one_step_errors, per_step};

use super::eval::{EvalArgs, load_scenes};
use super::write_atomic;

#[derive(Args, Debug)]
pub struct DiagnoseArgs {
    /// Checkpoint folder of a trained network.
    // Not `checkpoint`: the flattened EvalArgs already has an argument of that id.
    #[arg(value_name = "CHECKPOINT")]
    network: PathBuf,
    /// Output folder for the PNGs and per-step.json.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Tracks to draw rollout strips of (those that travel furthest).
    #[arg(long, default_value_t = 4)]
    strips: usize,
    /// A TrueType font for the plots' text (default: DejaVu Sans, built into the binary).
    #[arg(long, value_name = "FILE")]
    font: Option<PathBuf>,
    #[command(flatten)]
    eval: EvalArgs,
}

pub fn run(args: DiagnoseArgs) -> anyhow::Result<i32> {
    anyhow::ensure!(args.eval.checkpoint.is_none(), "infer diagnose takes the checkpoint as its argument");
    super::plot::register_font(args.font.as_deref())?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let net = load_network(&args.network, &args.eval.device)?;
    let loaded = load_scenes(&args.eval)?;
    let scoring = args.eval.scoring();
    let (episodes, _) = scoring.episodes(&loaded)?;
    anyhow::ensure!(!episodes.is_empty(), "no tracks to diagnose (check --only-fold and --filter)");
    let suite = scoring.suite;
    let scenes = &loaded.scenes;
    let cv = ConstantVelocity::default();
    let predictors: [(&str, &dyn Predictor); 3] = [("network", &net), ("cv", &cv), ("frozen", &Frozen)];
    let mut curves = Vec::new();
    for (name, p) in predictors {
        let e = track_errors(p, scenes, scenes, &episodes, &suite, &|| {})?;
        curves.push((name.to_string(), per_step(&e)));
    }
    let mut offsets = Vec::new();
    for (name, p) in [("network", &net as &dyn Predictor), ("cv", &cv)] {
        offsets.push((name.to_string(), mean_offsets(p, scenes, &episodes, suite.protocol)?));
    }
    let one_step = one_step_errors(&net, scenes, &episodes, suite.protocol)?;
    let last: Vec<String> = one_step.iter().rev().take(5).rev().map(|e| format!("{e:.2}")).collect();
    println!(
        " network: one-step error from the true input at the last {} observed frames {} m (the last is future step 1)",
        last.len(),
        last.join(", ")
    );
    let fps = scenes[episodes[0].scene].frame_rate;
    for (name, o) in &offsets {
        let at = |t: f64| o.get(((t * fps).round() as usize).max(1) - 1).copied().unwrap_or([f64::NAN; 2]);
        let (a, b) = (at(1.0), at(4.0));
        println!(
            "{name:>8}: mean offset (forward, left) at 1 s ({:+.2}, {:+.2}) m, at 4 s ({:+.2}, {:+.2}) m",
            a[0], a[1], b[0], b[1]
        );
    }
    let json = serde_json::json!({
        "checkpoint": args.network.display().to_string(),
        "tracks": episodes.len(),
        "protocol": suite.protocol.name(),
        "frame_rate": fps,
        "mean_top1_error_per_step_m": curves.iter().map(|(n, c)| (n.clone(), serde_json::json!(c))).collect::<serde_json::Map<_, _>>(),
        "network_one_step_error_per_observed_step_m": one_step,
        "mean_top1_offset_per_step_m": offsets.iter().map(|(n, c)| (n.clone(), serde_json::json!(c))).collect::<serde_json::Map<_, _>>(),
    });
    write_atomic(&args.out.join("per-step.json"), &serde_json::to_string_pretty(&json)?)?;
    let title = format!("Mean top-1 error per future step ({} tracks, {})", episodes.len(), suite.protocol.name());
    let ymax = curves.iter().flat_map(|(_, c)| c.iter().copied()).fold(0.5, f64::max) * 1.1;
    let xmax = curves.iter().map(|(_, c)| c.len()).max().unwrap_or(1) as f64 / fps;
    super::plot::save(&args.out.join("per-step.png"), |root| {
        let mut chart = super::plot::xy_chart(root, &title, 0.0..xmax + 0.1, 0.0..ymax, "time ahead (s)", "error (m)")?;
        for (i, (name, c)) in curves.iter().enumerate() {
            let pts = c.iter().enumerate().map(|(k, v)| ((k + 1) as f64 / fps, *v)).collect();
            super::plot::add_line(&mut chart, i, name.clone(), pts)?;
        }
        super::plot::draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)
    })?;
    println!("per-step errors: {}", args.out.join("per-step.png").display());

    // Strips of the tracks that travel furthest: where copying and constant velocity differ most.
    let mut order: Vec<&infer_eval::Episode> = episodes.iter().collect();
    order.sort_by(|a, b| b.travel(scenes).total_cmp(&a.travel(scenes)));
    order.truncate(args.strips);
    let files = rollout_strips(&net, scenes, &order, suite.protocol, |n| args.out.join(format!("rollout-{n}.png")))?;
    for (file, ep) in files.iter().zip(&order) {
        println!("rollout strip: {} (track {} of {})", file.display(), ep.voi.0, ep.sequence);
    }
    Ok(0)
}

/// A checkpoint as `infer diagnose` and the report's strips look at it: its own decoding, one
/// rollout.
pub(super) fn load_network(dir: &Path, device: &super::device::DeviceArg) -> anyhow::Result<InferPredictor> {
    let device = device.device()?;
    let (cfg, net) =
        infer_model::checkpoint::load_net(dir, &device).with_context(|| format!("loading {}", dir.display()))?;
    let decoding = Decoding { rollouts: 1, ..Decoding::for_model(&cfg.model) };
    Ok(InferPredictor::new(net, cfg.model, decoding, device))
}

/// Rolls `net` out on each episode and draws its strip into `path_of(n)`; returns the files.
pub(super) fn rollout_strips(
    net: &InferPredictor,
    scenes: &[infer_sim::Scene],
    episodes: &[&infer_eval::Episode],
    protocol: infer_eval::Protocol,
    path_of: impl Fn(usize) -> PathBuf,
) -> anyhow::Result<Vec<PathBuf>> {
    let cv = ConstantVelocity::default();
    let mut files = Vec::new();
    for (n, ep) in episodes.iter().enumerate() {
        let scene = &scenes[ep.scene];
        let q = Query::new(scene, ep, protocol);
        let maps = net.rollout(&net.inputs(&q), q.future_len()).remove(0);
        let cv_traj = cv.predict(&q)?.trajectories.remove(0);
        let file = path_of(n);
        strip(&net.config, &net.decoding, &q, scene, ep, &maps, &cv_traj, &file)?;
        files.push(file);
    }
    Ok(files)
}

const PANEL: u32 = 220;
const CROP_M: f64 = 40.0;

/// One PNG: the rolled-out map at a few steps, each cropped around the ground truth.
#[allow(clippy::too_many_arguments)]
fn strip(
    model: &infer_model::ModelConfig,
    decoding: &Decoding,
    q: &Query,
    scene: &infer_sim::Scene,
    ep: &infer_eval::Episode,
    maps: &[infer_eval::Heatmap],
    cv: &[nalgebra::Point2<f64>],
    path: &std::path::Path,
) -> anyhow::Result<()> {
    let fps = scene.frame_rate;
    let steps: Vec<usize> = [0.1, 1.0, 2.0, 3.0, 4.0]
        .iter()
        .map(|t| ((t * fps).round() as usize).max(1) - 1)
        .filter(|k| *k < maps.len())
        .collect();
    let header = 46u32;
    let (w, h) = (PANEL * steps.len() as u32, PANEL + header);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let spec = model.grid();
    let crop = (CROP_M / spec.resolution).round() as i64;
    let mut marks = Vec::new();
    for (p, &k) in steps.iter().enumerate() {
        let map = &maps[k];
        let shown = match model.map_kind() {
            MapKind::Logits => map.softmax(),
            MapKind::Likelihood => map.clone(),
        };
        let truth = scene.frames[ep.future_frame(k)].agent(ep.voi).context("the VoI is in its future frames")?.position;
        let to_cell = |local: nalgebra::Point2<f64>| spec.local_to_cell_coords(local);
        let (tu, tv) = to_cell(q.to_scoring(k, truth));
        let (c0, r0) = (tu.round() as i64 - crop / 2, tv.round() as i64 - crop / 2);
        let (lo, hi) = shown.data.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(l, u), v| (l.min(*v), u.max(*v)));
        let scale = PANEL as f64 / crop as f64;
        for py in 0..PANEL {
            for px in 0..PANEL {
                let (c, r) = (c0 + (px as f64 / scale) as i64, r0 + (py as f64 / scale) as i64);
                let inside = c >= 0 && r >= 0 && (c as usize) < spec.cols && (r as usize) < spec.rows;
                let v = if inside {
                    let v = shown.data[r as usize * spec.cols + c as usize];
                    ((v - lo) / (hi - lo).max(1e-12)).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                // A black-red-yellow-white ramp ("hot").
                let ramp = |x: f32| (x.clamp(0.0, 1.0) * 255.0) as u8;
                img.put_pixel(
                    p as u32 * PANEL + px,
                    header + py,
                    Rgb([ramp(3.0 * v), ramp(3.0 * v - 1.0), ramp(3.0 * v - 2.0)]),
                );
            }
        }
        let to_px = |(u, v): (f64, f64)| {
            (
                p as i32 * PANEL as i32 + ((u - c0 as f64) * scale) as i32,
                header as i32 + ((v - r0 as f64) * scale) as i32,
            )
        };
        let decoded = decoding.position(map);
        marks.push((p, k, to_px((tu, tv)), to_px(to_cell(cv[k])), to_px(to_cell(map.view.to_local(decoded)))));
    }
    {
        let root = BitMapBackend::with_buffer(img.as_mut(), (w, h)).into_drawing_area();
        let e = |e: DrawingAreaErrorKind<_>| anyhow::anyhow!("{e}");
        let title = format!(
            "track {} of {}: rolled-out maps ({} m crops; green truth, red cv, cyan network)",
            ep.voi.0, ep.sequence, CROP_M
        );
        root.draw(&Text::new(title, (6, 4), ("sans-serif", 14).into_font())).map_err(e)?;
        for (p, k, truth, cvp, net) in marks {
            let label = format!("{:.1} s ahead", (k + 1) as f64 / fps);
            root.draw(&Text::new(label, (p as i32 * PANEL as i32 + 6, 24), ("sans-serif", 13).into_font()))
                .map_err(e)?;
            let inside = |(x, y): (i32, i32)| {
                x >= p as i32 * PANEL as i32 && x < (p as i32 + 1) * PANEL as i32 && y >= header as i32 && y < h as i32
            };
            for (pt, color) in
                [(truth, RGBColor(60, 230, 60)), (cvp, RGBColor(230, 40, 40)), (net, RGBColor(40, 220, 230))]
            {
                if inside(pt) {
                    root.draw(&Circle::new(pt, 5, color.stroke_width(2))).map_err(e)?;
                }
            }
        }
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    infer_sim::render::save_png(&img, path).with_context(|| format!("writing {}", path.display()))
}
