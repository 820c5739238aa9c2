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

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use plotters::prelude::*;

use infer_eval::baselines::{ConstantVelocity, Frozen};
use infer_eval::{Predictor, track_errors};

use infer_experiment::diagnosis::{mean_offsets, one_step_errors, per_step};
use infer_experiment::report::{plot, strips};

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
    plot::register_font(args.font.as_deref())?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let net = strips::load_network(&args.network, &args.eval.device.device()?)?;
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
        let at = |t: f64| o.get(infer_sim::frames_in(t, fps).max(1) - 1).copied().unwrap_or([f64::NAN; 2]);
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
    plot::save(&args.out.join("per-step.png"), |root| {
        let mut chart = plot::xy_chart(root, &title, 0.0..xmax + 0.1, 0.0..ymax, "time ahead (s)", "error (m)")?;
        for (i, (name, c)) in curves.iter().enumerate() {
            let pts = c.iter().enumerate().map(|(k, v)| ((k + 1) as f64 / fps, *v)).collect();
            plot::add_line(&mut chart, i, name.clone(), pts)?;
        }
        plot::draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)
    })?;
    println!("per-step errors: {}", args.out.join("per-step.png").display());

    // Strips of the tracks that travel furthest: where copying and constant velocity differ most.
    let mut order: Vec<&infer_eval::Episode> = episodes.iter().collect();
    order.sort_by(|a, b| b.travel(scenes).total_cmp(&a.travel(scenes)));
    order.truncate(args.strips);
    let files =
        strips::rollout_strips(&net, scenes, &order, suite.protocol, |n| args.out.join(format!("rollout-{n}.png")))?;
    for (file, ep) in files.iter().zip(&order) {
        println!("rollout strip: {} (track {} of {})", file.display(), ep.voi.0, ep.sequence);
    }
    Ok(0)
}
