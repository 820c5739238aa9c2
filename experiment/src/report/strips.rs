//! Rolled-out maps, drawn: what a person looks at before believing a network's number. A strip
//! shows the network's map at 0.1, 1, 2, 3 and 4 s, each panel a crop around the ground truth
//! (green) with constant velocity (red) and the network's decoded position (cyan). The report
//! shows two per network; `infer diagnose` writes its own.

use std::path::{Path, PathBuf};

use anyhow::Context;
use image::{Rgb, RgbImage};
use plotters::prelude::*;

use infer_eval::baselines::ConstantVelocity;
use infer_eval::{Predictor, Query};
use infer_model::{Decoding, InferPredictor, MapKind};

/// A checkpoint as `infer diagnose` and the report's strips look at it: its own decoding, one
/// rollout.
pub fn load_network(dir: &Path, device: &burn::tensor::Device) -> anyhow::Result<InferPredictor> {
    let device = device.clone();
    let (cfg, net) =
        infer_model::checkpoint::load_net(dir, &device).with_context(|| format!("loading {}", dir.display()))?;
    let decoding = Decoding { rollouts: 1, ..Decoding::for_model(&cfg.model) };
    Ok(InferPredictor::new(net, cfg.model, decoding, device))
}

/// Rolls `net` out on each episode and draws its strip into `path_of(n)`; returns the files.
pub fn rollout_strips(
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
        let rolled = net.rollout_batch(&[&net.inputs(&q)], q.future_len()).remove(0);
        let decoded = net.positions(&rolled).remove(0);
        let maps = rolled.maps.into_iter().next().expect("the plain rollout is hypothesis 0");
        let cv_traj = cv.predict(&q)?.trajectories.remove(0);
        let file = path_of(n);
        strip(&net.config, &q, scene, ep, &maps, &decoded, &cv_traj, &file)?;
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
    q: &Query,
    scene: &infer_sim::Scene,
    ep: &infer_eval::Episode,
    maps: &[infer_eval::Heatmap],
    decoded: &[nalgebra::Point2<f64>],
    cv: &[nalgebra::Point2<f64>],
    path: &std::path::Path,
) -> anyhow::Result<()> {
    let fps = scene.frame_rate;
    let steps: Vec<usize> = [0.1, 1.0, 2.0, 3.0, 4.0]
        .iter()
        .map(|t| infer_sim::frames_in(*t, fps).max(1) - 1)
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
        // Everything in the map's own view (the scoring frame, or the target's view).
        let to_cell = |world: nalgebra::Point2<f64>| spec.local_to_cell_coords(map.view.to_local(world));
        let (tu, tv) = to_cell(truth);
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
        let cv_world = q.scoring_pose(k).to_world(cv[k]);
        marks.push((p, k, to_px((tu, tv)), to_px(to_cell(cv_world)), to_px(to_cell(decoded[k]))));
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
