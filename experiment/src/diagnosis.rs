//! What a person looks at before believing a number: per-step error curves and mean signed
//! offsets of a predictor on the tracks it is scored on (`infer diagnose` draws them).

use anyhow::Context;

use infer_eval::metrics::TrackErrors;
use infer_eval::{Episode, Predictor, Protocol, Query};
use infer_sim::Scene;

/// Mean top-1 error per future step over the tracks that reach it.
pub fn per_step(errors: &[TrackErrors]) -> Vec<f64> {
    mean_per_step(errors.iter().map(|e| e.top1.as_slice()))
}

/// Mean at every step index over the series that reach it (series of per-step errors).
pub fn mean_per_step<'a>(series: impl Iterator<Item = &'a [f64]> + Clone) -> Vec<f64> {
    let n = series.clone().map(<[f64]>::len).max().unwrap_or(0);
    (0..n)
        .map(|k| {
            let v: Vec<f64> = series.clone().filter_map(|e| e.get(k).copied()).collect();
            v.iter().sum::<f64>() / v.len() as f64
        })
        .collect()
}

/// Mean of (top-1 position - truth) at every future step, in the scoring view (x forward, y
/// left), over the tracks that reach the step: a misaligned decoder or a biased prior shows up
/// here as a steady offset while the errors only say "worse".
pub fn mean_offsets(
    p: &dyn Predictor,
    scenes: &[Scene],
    episodes: &[Episode],
    protocol: Protocol,
) -> anyhow::Result<Vec<[f64; 2]>> {
    let mut sums: Vec<[f64; 3]> = Vec::new();
    for ep in episodes {
        let scene = &scenes[ep.scene];
        let q = Query::new(scene, ep, protocol);
        let pred = p.predict(&q)?;
        let traj = pred.trajectories.first().context("a prediction without trajectories")?;
        for (k, at) in traj.iter().enumerate().take(q.future_len()) {
            let truth = scene.frames[ep.future_frame(k)].agent(ep.voi).context("the VoI is in its future frames")?;
            let d = at - q.to_scoring(k, truth.position);
            if sums.len() <= k {
                sums.resize(k + 1, [0.0; 3]);
            }
            sums[k] = [sums[k][0] + d.x, sums[k][1] + d.y, sums[k][2] + 1.0];
        }
    }
    Ok(sums.iter().map(|s| [s[0] / s[2], s[1] / s[2]]).collect())
}

/// Mean error of a network's one-step predictions from the true observed input, per observed
/// step (step `s` predicts frame `s + 1`; the last is the rollout's first future step): the
/// network's precision where nothing of its own is fed back. The decoding is the network's.
pub fn one_step_errors(
    net: &infer_model::InferPredictor,
    scenes: &[Scene],
    episodes: &[Episode],
    protocol: Protocol,
) -> anyhow::Result<Vec<f64>> {
    let mut series = Vec::new();
    for ep in episodes {
        let scene = &scenes[ep.scene];
        let q = Query::new(scene, ep, protocol);
        let errors = net
            .one_step_positions(&q)
            .iter()
            .enumerate()
            .map(|(s, p)| {
                let truth = scene.frames[ep.first_frame + s + 1].agent(ep.voi).context("the VoI is in its frames")?;
                Ok((p - truth.position).norm())
            })
            .collect::<anyhow::Result<Vec<f64>>>()?;
        series.push(errors);
    }
    Ok(mean_per_step(series.iter().map(Vec::as_slice)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::convoy;
    use infer_eval::{EpisodeFilter, select_episodes};
    use infer_sim::GridSpec;

    #[test]
    fn per_step_averages_over_the_tracks_that_reach_each_step() {
        let e = |v: Vec<f64>| TrackErrors { top1: v.clone(), topk: v, trajectories: vec![] };
        assert_eq!(per_step(&[e(vec![1.0, 2.0, 4.0]), e(vec![3.0])]), [2.0, 2.0, 4.0]);
        assert!(per_step(&[]).is_empty());
    }

    #[test]
    fn one_step_errors_cover_every_observed_step_and_end_at_the_rollouts_first() {
        let scenes = [convoy("a", 10.0, 7.0, 1, 0.0)];
        let eps = select_episodes(&scenes, &EpisodeFilter::PAPER, &GridSpec::PAPER);
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/infer-skip-mean-position-kitti-64");
        let device = burn::tensor::Device::default();
        let (cfg, net) = infer_model::checkpoint::load_net(std::path::Path::new(dir), &device).unwrap();
        let decoding = infer_model::Decoding { rollouts: 1, ..infer_model::Decoding::for_model(&cfg.model) };
        let net = infer_model::InferPredictor::new(net, cfg.model, decoding, device);
        let one = one_step_errors(&net, &scenes, &eps[..1], Protocol::Paper).unwrap();
        assert_eq!(one.len(), eps[0].observed, "one per observed frame");
        assert!(one.iter().all(|e| e.is_finite() && *e < 10.0), "{one:?}");
        // The last observed step's map is the first future step's: the same error.
        let q = Query::new(&scenes[0], &eps[0], Protocol::Paper);
        let first = net.predict(&q).unwrap().trajectories[0][0];
        let truth = q.to_scoring(0, scenes[0].frames[eps[0].future_frame(0)].agent(eps[0].voi).unwrap().position);
        assert!(((first - truth).norm() - one[one.len() - 1]).abs() < 1e-6, "{first} vs {truth}: {one:?}");
    }

    #[test]
    fn the_copy_solution_lags_a_car_driving_forward() {
        // One car at 10 m/s along the ego's heading; the ego stands still.
        let scene = convoy("a", 10.0, 7.0, 1, 0.0);
        let scenes = [scene];
        let eps = select_episodes(&scenes, &EpisodeFilter::PAPER, &GridSpec::PAPER);
        let cv = infer_eval::baselines::ConstantVelocity::default();
        let o = mean_offsets(&cv, &scenes, &eps, Protocol::Strict).unwrap();
        assert_eq!(o.len(), 40);
        assert!(o.iter().all(|d| d[0].abs() < 1e-9 && d[1].abs() < 1e-9), "cv is exact: {:?}", o[39]);
        let o = mean_offsets(&infer_eval::baselines::Frozen, &scenes, &eps, Protocol::Strict).unwrap();
        // Behind by 1 m per step (within a 0.25 m cell), never sideways.
        assert!((o[39][0] + 40.0).abs() <= 0.25 && o[39][1].abs() <= 0.25, "{:?}", o[39]);
    }
}
