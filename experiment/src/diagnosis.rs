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
