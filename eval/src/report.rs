//! [`AdeReport`]: the suite's result, as a table for people, JSON for machines and Markdown.

use serde::{Deserialize, Serialize};

use crate::episodes::{EpisodeFilter, SplitKind};
use crate::metrics::Estimate;
use crate::predictor::Protocol;
use crate::setup::{DataDescription, SuiteConfig};

/// Pooled metrics at one horizon, with 95% bootstrap intervals over tracks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HorizonRow {
    /// Horizon in seconds.
    pub horizon_s: f64,
    /// Tracks long enough to be scored at this horizon.
    pub n_tracks: usize,
    /// Cumulative top-1 ADE, metres.
    pub ade: Estimate,
    /// The paper's per-step top-K ADE, metres.
    pub ade_topk: Estimate,
    /// Top-1 final displacement, metres.
    pub fde: Estimate,
    /// Share of steps within 1 m.
    pub hit_1m: Estimate,
    /// Share of steps within 2 m.
    pub hit_2m: Estimate,
    /// Trajectory-level minADE_K, metres.
    pub min_ade: Estimate,
    /// Trajectory-level minFDE_K, metres.
    pub min_fde: Estimate,
    /// Share of tracks whose best trajectory ends more than 2 m off.
    pub miss_2m: Estimate,
}

/// Per-fold means (no intervals: folds are small).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FoldRow {
    /// Fold index.
    pub fold: usize,
    /// Tracks in the fold.
    pub n_tracks: usize,
    /// Top-1 ADE per horizon (`None` when no track of the fold reaches it).
    pub ade: Vec<Option<f64>>,
    /// Paper top-K ADE per horizon.
    pub ade_topk: Vec<Option<f64>>,
}

/// The result of one run of the ADE suite.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdeReport {
    /// Predictor name.
    pub predictor: String,
    /// Protocol.
    pub protocol: Protocol,
    /// What the predictor could see of the future.
    pub future_information: String,
    /// Dataset label.
    pub dataset: String,
    /// Frames per second of the scored data (of its first track when rates are mixed; each
    /// track's horizons use its own rate).
    pub frame_rate: f64,
    /// Episode filter.
    pub filter: EpisodeFilter,
    /// Fold split.
    pub split: SplitKind,
    /// Number of folds.
    pub folds: usize,
    /// Seed of the fold assignment.
    pub fold_seed: u64,
    /// K of the top-K metrics.
    pub k: usize,
    /// Bootstrap resamples.
    pub bootstrap: usize,
    /// Seed of the bootstrap.
    pub bootstrap_seed: u64,
    /// Tracks scored.
    pub n_tracks: usize,
    /// Pooled metrics per horizon.
    pub horizons: Vec<HorizonRow>,
    /// Per-fold ADE.
    pub per_fold: Vec<FoldRow>,
    /// Mean over folds of the per-fold top-1 ADE (the paper reports this).
    pub fold_mean_ade: Vec<Option<f64>>,
    /// Mean over folds of the per-fold top-K ADE.
    pub fold_mean_ade_topk: Vec<Option<f64>>,
    /// Top-1 errors of every scored future step up to the longest horizon (paper Fig. 4b).
    pub step_errors: ErrorHistogram,
}

/// A histogram of per-step errors in bins of `bin_m` metres from 0; the last bin holds
/// everything at or beyond `bin_m * (counts.len() - 1)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ErrorHistogram {
    /// Bin width, metres.
    pub bin_m: f64,
    /// Steps per bin.
    pub counts: Vec<u64>,
}

impl ErrorHistogram {
    /// Bins `errors` at `bin_m` metres into `bins` bins (the last one open-ended).
    pub fn new(errors: impl IntoIterator<Item = f64>, bin_m: f64, bins: usize) -> Self {
        let mut counts = vec![0; bins.max(1)];
        for e in errors {
            let i = ((e / bin_m).floor().max(0.0) as usize).min(counts.len() - 1);
            counts[i] += 1;
        }
        ErrorHistogram { bin_m, counts }
    }
}

fn fold_mean(rows: &[FoldRow], pick: fn(&FoldRow) -> &Vec<Option<f64>>, h: usize) -> Option<f64> {
    let v: Vec<f64> = rows.iter().filter_map(|r| pick(r).get(h).copied().flatten()).collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

impl AdeReport {
    pub(crate) fn new(
        predictor: String,
        cfg: &SuiteConfig,
        data: &DataDescription,
        n_tracks: usize,
        frame_rate: f64,
        horizons: Vec<HorizonRow>,
        per_fold: Vec<FoldRow>,
    ) -> Self {
        let nh = cfg.horizons_s.len();
        Self {
            predictor,
            protocol: cfg.protocol,
            future_information: cfg.protocol.future_information().into(),
            dataset: data.dataset.clone(),
            frame_rate,
            filter: data.filter,
            split: data.split,
            folds: data.folds,
            fold_seed: data.fold_seed,
            k: cfg.k,
            bootstrap: cfg.bootstrap,
            bootstrap_seed: cfg.seed,
            n_tracks,
            fold_mean_ade: (0..nh).map(|h| fold_mean(&per_fold, |r| &r.ade, h)).collect(),
            fold_mean_ade_topk: (0..nh).map(|h| fold_mean(&per_fold, |r| &r.ade_topk, h)).collect(),
            horizons,
            per_fold,
            step_errors: ErrorHistogram::new([], 0.25, 1),
        }
    }

    fn rows(&self) -> Vec<(String, Vec<String>)> {
        let est = |e: &Estimate, pct: bool| {
            if pct {
                format!("{:.0}% [{:.0}, {:.0}]", e.mean * 100.0, e.ci_low * 100.0, e.ci_high * 100.0)
            } else {
                format!("{:.2} [{:.2}, {:.2}]", e.mean, e.ci_low, e.ci_high)
            }
        };
        let k = self.k;
        let metric = |name: String, f: &dyn Fn(&HorizonRow) -> String| (name, self.horizons.iter().map(f).collect());
        let opt = |v: &Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.2}"));
        let mut rows = vec![
            metric("tracks".into(), &|h| h.n_tracks.to_string()),
            metric("ADE top-1 (m)".into(), &|h| est(&h.ade, false)),
            metric(format!("ADE top-{k}, per step (m)"), &|h| est(&h.ade_topk, false)),
            metric("FDE top-1 (m)".into(), &|h| est(&h.fde, false)),
            metric("hit rate 1 m".into(), &|h| est(&h.hit_1m, true)),
            metric("hit rate 2 m".into(), &|h| est(&h.hit_2m, true)),
            metric(format!("minADE_{k} (m)"), &|h| est(&h.min_ade, false)),
            metric(format!("minFDE_{k} (m)"), &|h| est(&h.min_fde, false)),
            metric("miss rate 2 m".into(), &|h| est(&h.miss_2m, true)),
        ];
        for f in &self.per_fold {
            rows.push((
                format!("fold {} ADE top-1 (n={})", f.fold, f.n_tracks),
                f.ade.iter().take(self.horizons.len()).map(opt).collect(),
            ));
        }
        rows.push((
            "mean over folds, top-1".into(),
            self.fold_mean_ade.iter().take(self.horizons.len()).map(opt).collect(),
        ));
        rows.push((
            format!("mean over folds, top-{k}"),
            self.fold_mean_ade_topk.iter().take(self.horizons.len()).map(opt).collect(),
        ));
        rows
    }

    fn heading(&self) -> String {
        format!(
            "{} on {} ({} Hz, {} tracks of >= {:.0} s, {} folds by {}, seed {}), protocol {}, K = {}, 95% bootstrap CI over tracks ({} resamples)",
            self.predictor,
            self.dataset,
            infer_sim::synth::scenes::fmt_rate(self.frame_rate),
            self.n_tracks,
            self.filter.min_total_s,
            self.folds,
            match self.split {
                SplitKind::Trajectories => "trajectory",
                SplitKind::Sequences => "sequence",
            },
            self.fold_seed,
            self.protocol.name(),
            self.k,
            self.bootstrap
        )
    }

    /// A plain-text table for a terminal.
    pub fn to_table(&self) -> String {
        let rows = self.rows();
        let head: Vec<String> = self.horizons.iter().map(|h| format!("{} s", h.horizon_s)).collect();
        let w0 = rows.iter().map(|r| r.0.len()).max().unwrap_or(0).max(6);
        let wc = rows.iter().flat_map(|r| r.1.iter().map(|c| c.len())).max().unwrap_or(0).max(4);
        let mut out = format!("{}\nfuture information: {}\n", self.heading(), self.future_information);
        out += &format!("{:<w0$}", "metric");
        for h in &head {
            out += &format!("  {h:>wc$}");
        }
        out.push('\n');
        for (name, cells) in rows {
            out += &format!("{name:<w0$}");
            for c in cells {
                out += &format!("  {c:>wc$}");
            }
            out.push('\n');
        }
        out
    }

    /// A Markdown section.
    pub fn to_markdown(&self) -> String {
        let mut out = format!(
            "### {}\n\n{}.\n\nFuture information: {}.\n\n| metric |",
            self.predictor,
            self.heading(),
            self.future_information
        );
        for h in &self.horizons {
            out += &format!(" {} s |", h.horizon_s);
        }
        out += "\n|---|";
        out += &"---|".repeat(self.horizons.len());
        out.push('\n');
        for (name, cells) in self.rows() {
            out += &format!("| {name} | {} |\n", cells.join(" | "));
        }
        out
    }

    /// Pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("reports serialise")
    }
}
