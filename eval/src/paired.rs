//! Paired comparison of two predictors on the same tracks.
//!
//! Two ADE tables side by side say little when their intervals overlap: most of a track's
//! error comes from the track (a parked car is easy for everyone), not the predictor. Scoring
//! both on the same tracks and resampling the per-track *differences* removes that shared part,
//! so "A beats B" means the paired interval of `ADE(A) - ADE(B)` lies below zero.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use infer_sim::Scene;

use crate::episodes::Episode;
use crate::error::{EvalError, Result};
use crate::metrics::{Estimate, TrackErrors, bootstrap_paired, track_horizon};
use crate::predictor::{Predictor, Protocol};
use crate::setup::SuiteConfig;
use crate::suite::track_errors;

/// One horizon of a paired comparison (top-1 ADE, metres).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairedRow {
    /// Horizon in seconds.
    pub horizon_s: f64,
    /// Tracks scored at this horizon (the same for both).
    pub n_tracks: usize,
    /// The sequences (drives) those tracks come from.
    pub n_sequences: usize,
    /// Whether the interval resamples sequences (two or more) rather than tracks (one).
    pub clustered: bool,
    /// Mean top-1 ADE of A.
    pub ade_a: f64,
    /// Mean top-1 ADE of B.
    pub ade_b: f64,
    /// Mean over tracks of `ADE(A) - ADE(B)` with its paired bootstrap 95% interval, which
    /// resamples whole sequences when the tracks come from several ([`bootstrap_paired`];
    /// negative: A is better).
    pub difference: Estimate,
    /// Tracks where A's ADE is lower than B's.
    pub wins_a: usize,
    /// Tracks where B's ADE is lower than A's.
    pub wins_b: usize,
}

impl PairedRow {
    /// Which predictor the interval favours: `Some(true)` when it lies wholly below zero (A
    /// better), `Some(false)` when wholly above (B better), `None` when it straddles zero.
    pub fn verdict(&self) -> Option<bool> {
        if self.difference.ci_high < 0.0 {
            Some(true)
        } else if self.difference.ci_low > 0.0 {
            Some(false)
        } else {
            None
        }
    }
}

/// `A` against `B` on the same tracks.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairedComparison {
    /// Name of A.
    pub a: String,
    /// Name of B.
    pub b: String,
    /// Dataset label.
    pub dataset: String,
    /// Protocol both were scored under.
    pub protocol: Protocol,
    /// Bootstrap resamples of the intervals.
    pub bootstrap: usize,
    /// One row per horizon reached by at least one track.
    pub rows: Vec<PairedRow>,
}

/// Paired rows from per-track errors of A and B on the same episodes (same order).
pub fn paired_rows(
    a: &[TrackErrors],
    b: &[TrackErrors],
    episodes: &[Episode],
    scenes: &[Scene],
    cfg: &SuiteConfig,
) -> Result<Vec<PairedRow>> {
    if a.len() != b.len() || a.len() != episodes.len() {
        return Err(EvalError::Request(format!(
            "a paired comparison needs both predictors on the same tracks ({} and {} results for {} tracks)",
            a.len(),
            b.len(),
            episodes.len()
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut rows = Vec::new();
    for &h in &cfg.horizons_s {
        let mut pairs = Vec::new();
        let mut sequences = Vec::new();
        for ((ea, eb), ep) in a.iter().zip(b).zip(episodes) {
            let n = infer_sim::frames_in(h, scenes[ep.scene].frame_rate);
            if let (Some(x), Some(y)) = (track_horizon(ea, n), track_horizon(eb, n)) {
                pairs.push((x.ade, y.ade));
                sequences.push(ep.sequence.as_str());
            }
        }
        if pairs.is_empty() {
            continue;
        }
        let n = pairs.len() as f64;
        let diffs: Vec<f64> = pairs.iter().map(|(x, y)| x - y).collect();
        let (difference, clustered) = bootstrap_paired(&diffs, &sequences, cfg.bootstrap, &mut rng);
        rows.push(PairedRow {
            horizon_s: h,
            n_tracks: pairs.len(),
            n_sequences: sequences.iter().collect::<std::collections::HashSet<_>>().len(),
            clustered,
            ade_a: pairs.iter().map(|p| p.0).sum::<f64>() / n,
            ade_b: pairs.iter().map(|p| p.1).sum::<f64>() / n,
            difference,
            // Differences below a micrometre are ties (the same cell under paper quantisation).
            wins_a: diffs.iter().filter(|d| **d < -1e-6).count(),
            wins_b: diffs.iter().filter(|d| **d > 1e-6).count(),
        });
    }
    Ok(rows)
}

/// Scores `a` and `b` on the same `episodes` and compares them track by track.
#[allow(clippy::too_many_arguments)]
pub fn compare(
    a: &dyn Predictor,
    b: &dyn Predictor,
    scenes: &[Scene],
    observed: &[Scene],
    episodes: &[Episode],
    dataset: &str,
    cfg: &SuiteConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<PairedComparison> {
    if episodes.is_empty() {
        return Err(EvalError::Request(
            "no trajectories to compare on (check the data folder and the episode filter)".into(),
        ));
    }
    let ea = track_errors(a, scenes, observed, episodes, cfg, progress)?;
    let eb = track_errors(b, scenes, observed, episodes, cfg, progress)?;
    Ok(PairedComparison {
        a: a.name(),
        b: b.name(),
        dataset: dataset.to_string(),
        protocol: cfg.protocol,
        bootstrap: cfg.bootstrap,
        rows: paired_rows(&ea, &eb, episodes, scenes, cfg)?,
    })
}

impl PairedComparison {
    /// A plain-text table: per horizon both ADEs, the mean difference with its interval, the
    /// wins of each and the verdict.
    pub fn to_table(&self) -> String {
        let mut out = format!(
            "{} (A) vs {} (B) on {}, protocol {}: top-1 ADE, paired over the same tracks; intervals resample the tracks' sequences (all tracks of a drawn sequence together; over tracks where they share one), {} bootstrap resamples\n",
            self.a,
            self.b,
            self.dataset,
            self.protocol.name(),
            self.bootstrap
        );
        out += &format!(
            "{:>7}  {:>6}  {:>9}  {:>8}  {:>8}  {:>26}  {:>6}  {:>6}  verdict\n",
            "horizon", "tracks", "sequences", "A (m)", "B (m)", "A - B (m) [95% CI]", "A wins", "B wins"
        );
        for r in &self.rows {
            let verdict = match r.verdict() {
                Some(true) => format!("{} better", self.a),
                Some(false) => format!("{} better", self.b),
                None => "no clear difference".to_string(),
            };
            let ci = format!("{:+.3} [{:+.3}, {:+.3}]", r.difference.mean, r.difference.ci_low, r.difference.ci_high);
            out += &format!(
                "{:>6} s  {:>6}  {:>9}  {:>8.3}  {:>8.3}  {:>26}  {:>6}  {:>6}  {verdict}\n",
                r.horizon_s, r.n_tracks, r.n_sequences, r.ade_a, r.ade_b, ci, r.wins_a, r.wins_b
            );
        }
        out
    }

    /// A Markdown table (for model cards and the README).
    pub fn to_markdown(&self) -> String {
        let mut out = format!(
            "{} (A) vs {} (B), {}, protocol {}, top-1 ADE paired over the same tracks, intervals resampling their sequences\n\n| horizon | tracks (sequences) | A (m) | B (m) | A - B (m) [95% CI] | A wins | B wins |\n|---|---|---|---|---|---|---|\n",
            self.a,
            self.b,
            self.dataset,
            self.protocol.name()
        );
        for r in &self.rows {
            out += &format!(
                "| {} s | {} ({}) | {:.2} | {:.2} | {:+.2} [{:+.2}, {:+.2}] | {} | {} |\n",
                r.horizon_s,
                r.n_tracks,
                r.n_sequences,
                r.ade_a,
                r.ade_b,
                r.difference.mean,
                r.difference.ci_low,
                r.difference.ci_high,
                r.wins_a,
                r.wins_b
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn errors(per_step: &[f64]) -> TrackErrors {
        TrackErrors { top1: per_step.to_vec(), topk: per_step.to_vec(), trajectories: vec![per_step.to_vec()] }
    }

    fn setup(n: usize) -> (Vec<Scene>, Vec<Episode>) {
        let scene = Scene {
            provenance: infer_sim::Provenance::new("t", "s"),
            frame_rate: 10.0,
            handedness: infer_sim::Handedness::Right,
            frames: vec![],
            map: vec![],
        };
        let ep = |i: usize| Episode {
            scene: 0,
            sequence: "s".into(),
            voi: infer_sim::AgentId(i as u32),
            first_frame: 0,
            observed: 20,
            future: 40,
        };
        (vec![scene], (0..n).map(ep).collect())
    }

    #[test]
    fn a_consistent_small_gain_is_significant_though_the_tracks_vary_a_lot() {
        // Tracks differ by metres (shared by both predictors); A is 0.1 m better on every one.
        let (scenes, eps) = setup(20);
        let b: Vec<TrackErrors> = (0..20).map(|i| errors(&[1.0 + i as f64; 40])).collect();
        let a: Vec<TrackErrors> = (0..20).map(|i| errors(&[0.9 + i as f64; 40])).collect();
        let cfg = SuiteConfig::new(Protocol::Paper);
        let rows = paired_rows(&a, &b, &eps, &scenes, &cfg).unwrap();
        assert_eq!(rows.len(), 4);
        for r in &rows {
            assert!((r.difference.mean + 0.1).abs() < 1e-9, "{r:?}");
            assert_eq!((r.wins_a, r.wins_b, r.n_tracks), (20, 0, 20));
            assert_eq!(r.verdict(), Some(true));
        }
    }

    #[test]
    fn tracks_of_a_few_drives_give_the_interval_of_a_few_drives() {
        // 20 tracks in 2 sequences: A is 0.1 m better on one drive and 0.05 m worse on the other.
        let (scenes, mut eps) = setup(20);
        for (i, e) in eps.iter_mut().enumerate() {
            e.sequence = if i < 10 { "s1".into() } else { "s2".into() };
        }
        let b: Vec<TrackErrors> = (0..20).map(|i| errors(&[1.0 + 0.01 * i as f64; 40])).collect();
        let a: Vec<TrackErrors> =
            (0..20).map(|i| errors(&[1.0 + 0.01 * i as f64 + if i < 10 { -0.1 } else { 0.05 }; 40])).collect();
        let rows = paired_rows(&a, &b, &eps, &scenes, &SuiteConfig::new(Protocol::Paper)).unwrap();
        let r = &rows[3];
        assert!((r.n_tracks, r.n_sequences, r.clustered) == (20, 2, true), "{r:?}");
        // Over 20 tracks -0.025 m would look clear of zero; over two drives it is not.
        assert!(r.difference.ci_low < 0.0 && r.difference.ci_high > 0.0, "{r:?}");
        assert_eq!(r.verdict(), None);
    }

    #[test]
    fn mixed_results_straddle_zero_and_count_wins() {
        let (scenes, eps) = setup(10);
        let b: Vec<TrackErrors> = (0..10).map(|_| errors(&[1.0; 40])).collect();
        // Half the tracks 0.5 m better, half 0.5 m worse.
        let a: Vec<TrackErrors> = (0..10).map(|i| errors(&[if i % 2 == 0 { 0.5 } else { 1.5 }; 40])).collect();
        let rows = paired_rows(&a, &b, &eps, &scenes, &SuiteConfig::new(Protocol::Paper)).unwrap();
        let r = &rows[3];
        assert!(r.difference.mean.abs() < 1e-9);
        assert!(r.difference.ci_low < 0.0 && r.difference.ci_high > 0.0, "{r:?}");
        assert_eq!((r.wins_a, r.wins_b), (5, 5));
        assert_eq!(r.verdict(), None);
        // Swapping A and B swaps the wins (equal here).
        let swapped = paired_rows(&b, &a, &eps, &scenes, &SuiteConfig::new(Protocol::Paper)).unwrap();
        assert_eq!((swapped[3].wins_a, swapped[3].wins_b), (5, 5));
    }

    #[test]
    fn horizons_a_track_does_not_reach_are_left_out_and_mismatches_refused() {
        let (scenes, eps) = setup(3);
        let short = vec![errors(&[1.0; 15]), errors(&[1.0; 15]), errors(&[1.0; 40])];
        let rows = paired_rows(&short, &short, &eps, &scenes, &SuiteConfig::new(Protocol::Paper)).unwrap();
        assert_eq!(rows.iter().map(|r| r.n_tracks).collect::<Vec<_>>(), [3, 1, 1, 1]);
        // One track at a horizon: no interval claimed.
        assert_eq!(rows[1].difference.ci_low, f64::NEG_INFINITY);
        assert_eq!(rows[1].verdict(), None);
        assert!(paired_rows(&short[..2], &short, &eps, &scenes, &SuiteConfig::new(Protocol::Paper)).is_err());
    }
}
