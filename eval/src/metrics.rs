//! Displacement metrics per track and horizon, and bootstrap intervals over tracks.
//!
//! Every metric is first computed per track, then averaged over tracks, so a track counts once
//! whatever its length, and confidence intervals resample tracks.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// Per-step errors of one track, metres.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackErrors {
    /// Error of the top-1 position at each future step.
    pub top1: Vec<f64>,
    /// The paper's top-K: at each step, the smallest error among that step's K best positions
    /// (chosen per step, independently of the other steps).
    pub topk: Vec<f64>,
    /// Errors of each ranked trajectory hypothesis (at most K), per step.
    pub trajectories: Vec<Vec<f64>>,
}

/// One track's metrics at one horizon.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackHorizon {
    /// Mean top-1 error over the first `n` steps (the paper's cumulative ADE).
    pub ade: f64,
    /// Top-1 error at step `n`.
    pub fde: f64,
    /// Share of the first `n` steps with top-1 error <= 1 m.
    pub hit_1m: f64,
    /// Share of the first `n` steps with top-1 error <= 2 m.
    pub hit_2m: f64,
    /// Mean per-step top-K error over the first `n` steps (the paper's top-K ADE).
    pub ade_topk: f64,
    /// Smallest mean error of one whole trajectory hypothesis (minADE_K).
    pub min_ade: f64,
    /// Smallest final error of one whole trajectory hypothesis (minFDE_K).
    pub min_fde: f64,
    /// 1 when even the best hypothesis ends more than 2 m off (miss rate at 2 m), else 0.
    pub miss_2m: f64,
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Metrics of one track over its first `n` future steps; `None` when it has fewer steps
/// (a track shorter than a horizon is not scored at that horizon).
pub fn track_horizon(e: &TrackErrors, n: usize) -> Option<TrackHorizon> {
    if n == 0 || e.top1.len() < n {
        return None;
    }
    let top1 = &e.top1[..n];
    let share = |limit: f64| top1.iter().filter(|x| **x <= limit).count() as f64 / n as f64;
    let min_ade = e.trajectories.iter().map(|t| mean(&t[..n])).fold(f64::INFINITY, f64::min);
    let min_fde = e.trajectories.iter().map(|t| t[n - 1]).fold(f64::INFINITY, f64::min);
    Some(TrackHorizon {
        ade: mean(top1),
        fde: top1[n - 1],
        hit_1m: share(1.0),
        hit_2m: share(2.0),
        ade_topk: mean(&e.topk[..n]),
        min_ade,
        min_fde,
        miss_2m: if min_fde > 2.0 { 1.0 } else { 0.0 },
    })
}

/// A mean with its 95% bootstrap percentile interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct Estimate {
    /// Mean over tracks.
    pub mean: f64,
    /// 2.5th percentile of the bootstrap means.
    pub ci_low: f64,
    /// 97.5th percentile of the bootstrap means.
    pub ci_high: f64,
}

/// Mean of `values` with a percentile bootstrap interval from `resamples` resamples drawn
/// with `rng` (`resamples = 0` gives a zero-width interval).
pub fn bootstrap_mean(values: &[f64], resamples: usize, rng: &mut ChaCha8Rng) -> Estimate {
    let m = mean(values);
    if resamples == 0 || values.len() < 2 {
        return Estimate { mean: m, ci_low: m, ci_high: m };
    }
    let mut means: Vec<f64> = (0..resamples)
        .map(|_| {
            (0..values.len()).map(|_| values[rng.random_range(0..values.len())]).sum::<f64>() / values.len() as f64
        })
        .collect();
    means.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| means[((means.len() - 1) as f64 * p).round() as usize];
    Estimate { mean: m, ci_low: q(0.025), ci_high: q(0.975) }
}

/// Mean of `values` with a percentile bootstrap interval that resamples whole clusters
/// (`clusters[i]` names the cluster of `values[i]`: the sequence a track comes from), so tracks
/// of one drive, which share its roads, traffic and ego, count as the one draw they are. Each
/// resample draws as many clusters as there are, with replacement, and takes the mean over all
/// their values. Fewer than two clusters give an interval of (-inf, inf): one drive says
/// nothing about another.
pub fn bootstrap_clustered_mean<C: Eq + std::hash::Hash + Clone>(
    values: &[f64],
    clusters: &[C],
    resamples: usize,
    rng: &mut ChaCha8Rng,
) -> Estimate {
    assert_eq!(values.len(), clusters.len(), "one cluster per value");
    let m = mean(values);
    let mut index = std::collections::HashMap::new();
    let mut sums: Vec<(f64, usize)> = Vec::new();
    for (v, c) in values.iter().zip(clusters) {
        let i = *index.entry(c.clone()).or_insert_with(|| {
            sums.push((0.0, 0));
            sums.len() - 1
        });
        sums[i].0 += v;
        sums[i].1 += 1;
    }
    if sums.len() < 2 || resamples == 0 {
        return Estimate { mean: m, ci_low: f64::NEG_INFINITY, ci_high: f64::INFINITY };
    }
    let mut means: Vec<f64> = (0..resamples)
        .map(|_| {
            let (mut total, mut n) = (0.0, 0usize);
            for _ in 0..sums.len() {
                let (s, k) = sums[rng.random_range(0..sums.len())];
                total += s;
                n += k;
            }
            total / n as f64
        })
        .collect();
    means.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| means[((means.len() - 1) as f64 * p).round() as usize];
    Estimate { mean: m, ci_low: q(0.025), ci_high: q(0.975) }
}

/// The interval a paired comparison states: [`bootstrap_clustered_mean`] over the sequences
/// the values come from when there are two or more (tracks of one drive are not independent
/// draws), and the plain [`bootstrap_mean`] over tracks when they all come from one sequence
/// (the only spread there is then; `clustered` says which). Fewer than two values or no
/// resamples give (-inf, inf): no certainty is claimed that the data cannot give.
pub fn bootstrap_paired<C: Eq + std::hash::Hash + Clone>(
    values: &[f64],
    clusters: &[C],
    resamples: usize,
    rng: &mut ChaCha8Rng,
) -> (Estimate, bool) {
    assert_eq!(values.len(), clusters.len(), "one cluster per value");
    let distinct = clusters.iter().collect::<std::collections::HashSet<_>>().len();
    let e = if distinct >= 2 {
        bootstrap_clustered_mean(values, clusters, resamples, rng)
    } else {
        bootstrap_mean(values, resamples, rng)
    };
    if resamples == 0 || values.len() < 2 {
        return (Estimate { ci_low: f64::NEG_INFINITY, ci_high: f64::INFINITY, ..e }, distinct >= 2);
    }
    (e, distinct >= 2)
}

/// The mean of `values` (one per training seed) with a 95% Student-t interval, the interval
/// over seeds a trained model's claim needs beside the one over tracks. Fewer than two values
/// give (-inf, inf).
pub fn seed_interval(values: &[f64]) -> Estimate {
    let n = values.len();
    let m = mean(values);
    if n < 2 {
        return Estimate { mean: m, ci_low: f64::NEG_INFINITY, ci_high: f64::INFINITY };
    }
    let var = values.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (n - 1) as f64;
    // Two-sided 97.5% quantiles of Student's t for 1..=10 degrees of freedom, then 1.96.
    const T: [f64; 10] = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228];
    let t = T.get(n - 2).copied().unwrap_or(1.96);
    let half = t * (var / n as f64).sqrt();
    Estimate { mean: m, ci_low: m - half, ci_high: m + half }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn errs(top1: &[f64], topk: &[f64], trajs: &[&[f64]]) -> TrackErrors {
        TrackErrors {
            top1: top1.to_vec(),
            topk: topk.to_vec(),
            trajectories: trajs.iter().map(|t| t.to_vec()).collect(),
        }
    }

    #[test]
    fn cumulative_ade_fde_and_hit_rates_by_hand() {
        let e = errs(&[0.5, 1.0, 1.5, 3.0], &[0.5, 0.5, 1.0, 2.0], &[&[0.5, 1.0, 1.5, 3.0], &[1.0, 1.0, 1.0, 1.0]]);
        let h2 = track_horizon(&e, 2).unwrap();
        assert_eq!((h2.ade, h2.fde, h2.hit_1m, h2.hit_2m), (0.75, 1.0, 1.0, 1.0)); // 1.0 m counts as a hit
        assert_eq!(h2.ade_topk, 0.5);
        let h4 = track_horizon(&e, 4).unwrap();
        assert_eq!(h4.ade, 1.5);
        assert_eq!(h4.fde, 3.0);
        assert_eq!(h4.hit_1m, 0.5);
        assert_eq!(h4.hit_2m, 0.75);
        assert_eq!(h4.ade_topk, 1.0);
        // minADE over whole trajectories: min(1.5, 1.0); minFDE: min(3, 1); not a miss.
        assert_eq!((h4.min_ade, h4.min_fde, h4.miss_2m), (1.0, 1.0, 0.0));
    }

    #[test]
    fn trajectory_level_min_differs_from_per_step_min() {
        // Hypothesis A is good early, B late: per-step min would mix them, minADE may not.
        let e = errs(&[0.0, 4.0], &[0.0, 0.0], &[&[0.0, 4.0], &[4.0, 0.0]]);
        let h = track_horizon(&e, 2).unwrap();
        assert_eq!(h.ade_topk, 0.0);
        assert_eq!(h.min_ade, 2.0);
        assert_eq!(h.min_fde, 0.0);
        // With only hypothesis A, its final error of 4 m is a miss.
        let single = errs(&[0.0, 4.0], &[0.0, 4.0], &[&[0.0, 4.0]]);
        assert_eq!(track_horizon(&single, 2).unwrap().miss_2m, 1.0);
    }

    #[test]
    fn tracks_shorter_than_a_horizon_are_not_scored_there() {
        let e = errs(&[1.0; 15], &[1.0; 15], &[&[1.0; 15]]);
        assert!(track_horizon(&e, 10).is_some());
        assert!(track_horizon(&e, 20).is_none());
        assert!(track_horizon(&e, 0).is_none());
    }

    #[test]
    fn paired_intervals_resample_sequences_where_there_are_several() {
        // Per-track differences that agree within each drive and disagree across drives: the
        // tracks look like 30 independent draws, the drives are only 3.
        let values: Vec<f64> = (0..30).map(|i| [-0.3, -0.2, 0.1][i / 10] + 0.001 * (i % 10) as f64).collect();
        let drives: Vec<usize> = (0..30).map(|i| i / 10).collect();
        let (tracks, _) = bootstrap_paired(&values, &[0; 30], 2000, &mut ChaCha8Rng::seed_from_u64(1));
        let (seqs, clustered) = bootstrap_paired(&values, &drives, 2000, &mut ChaCha8Rng::seed_from_u64(1));
        assert!(clustered);
        assert!(tracks.ci_high < 0.0, "over tracks it looks clear of zero: {tracks:?}");
        assert!(seqs.ci_high > 0.0, "over the three drives it is not: {seqs:?}");
        let (one, clustered) = bootstrap_paired(&values[..1], &drives[..1], 100, &mut ChaCha8Rng::seed_from_u64(1));
        assert!(!clustered && one.ci_low == f64::NEG_INFINITY);
    }

    #[test]
    fn bootstrap_interval_brackets_the_mean_and_is_seeded() {
        let v: Vec<f64> = (0..50).map(|i| i as f64 / 10.0).collect();
        let a = bootstrap_mean(&v, 500, &mut ChaCha8Rng::seed_from_u64(3));
        let b = bootstrap_mean(&v, 500, &mut ChaCha8Rng::seed_from_u64(3));
        assert_eq!(a, b);
        assert!((a.mean - 2.45).abs() < 1e-12);
        assert!(a.ci_low < a.mean && a.mean < a.ci_high);
        // Standard error of the mean is about 1.44 / sqrt(50) = 0.2: the interval is about +-0.4.
        assert!((a.ci_high - a.ci_low - 0.8).abs() < 0.25, "{a:?}");
        let c = bootstrap_mean(&[2.0, 2.0, 2.0], 100, &mut ChaCha8Rng::seed_from_u64(1));
        assert_eq!((c.ci_low, c.ci_high), (2.0, 2.0));
    }

    #[test]
    fn a_clustered_interval_is_wider_when_tracks_of_one_drive_agree() {
        // Ten drives of ten tracks each: every track of a drive has its drive's value.
        let values: Vec<f64> = (0..100).map(|i| (i / 10) as f64).collect();
        let drives: Vec<usize> = (0..100).map(|i| i / 10).collect();
        let flat = bootstrap_mean(&values, 2000, &mut ChaCha8Rng::seed_from_u64(1));
        let clustered = bootstrap_clustered_mean(&values, &drives, 2000, &mut ChaCha8Rng::seed_from_u64(1));
        assert_eq!(flat.mean, clustered.mean);
        // Ten independent draws, not a hundred: about sqrt(10) times as wide.
        let ratio = (clustered.ci_high - clustered.ci_low) / (flat.ci_high - flat.ci_low);
        assert!(ratio > 2.5 && ratio < 4.0, "{ratio}");
        // One track per drive: the same as the plain bootstrap's width.
        let singles: Vec<usize> = (0..100).collect();
        let c = bootstrap_clustered_mean(&values, &singles, 2000, &mut ChaCha8Rng::seed_from_u64(1));
        assert!(((c.ci_high - c.ci_low) / (flat.ci_high - flat.ci_low) - 1.0).abs() < 0.15);
        let one = bootstrap_clustered_mean(&values[..10], &drives[..10], 100, &mut ChaCha8Rng::seed_from_u64(1));
        assert!(one.ci_low.is_infinite() && one.ci_high.is_infinite());
    }

    #[test]
    fn the_seed_interval_is_students() {
        let e = seed_interval(&[1.0, 2.0, 3.0]);
        // sd 1, n 3, t(2) = 4.303: half-width 4.303 / sqrt(3).
        assert!((e.mean - 2.0).abs() < 1e-12 && (e.ci_high - 2.0 - 4.303 / 3f64.sqrt()).abs() < 1e-9);
        assert!(seed_interval(&[1.0]).ci_low.is_infinite());
    }
}
