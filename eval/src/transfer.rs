//! The transfer gate: a predictor's ADE on a shifted domain (other handedness, other frame
//! rate) against its ADE on the reference domain, with bounds that make a CI job fail; and the
//! [`Domain`]s data is brought to.

use infer_sim::{Handedness, Scene};
use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result};
use crate::report::AdeReport;

/// A domain data can be brought to: a traffic side (scenes of the other side are mirrored) or a
/// frame rate (scenes resampled). Spelled `rht` / `lht` (or `right` / `left`) and `RATEhz`
/// (`5hz`, `7.5hz`) on every command that takes one, and in serialised requests.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub enum Domain {
    /// Traffic keeps to this side.
    Traffic(Handedness),
    /// Frames per second.
    Rate(f64),
}

impl std::str::FromStr for Domain {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "rht" | "right" => Ok(Domain::Traffic(Handedness::Right)),
            "lht" | "left" => Ok(Domain::Traffic(Handedness::Left)),
            other => other
                .strip_suffix("hz")
                .and_then(|r| r.parse::<f64>().ok())
                .filter(|r| r.is_finite() && *r > 0.0)
                .map(Domain::Rate)
                .ok_or_else(|| format!("'{s}' is not a domain: use rht, lht or a rate such as 5hz")),
        }
    }
}

impl From<Domain> for String {
    fn from(d: Domain) -> String {
        d.name()
    }
}

impl TryFrom<String> for Domain {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl Domain {
    /// The domain's spelling (`rht`, `lht`, `12.5hz`).
    pub fn name(&self) -> String {
        match self {
            Domain::Traffic(Handedness::Right) => "rht".into(),
            Domain::Traffic(Handedness::Left) => "lht".into(),
            Domain::Rate(r) => format!("{}hz", infer_sim::synth::scenes::fmt_rate(*r)),
        }
    }

    /// The scenes of this domain made from `scenes`.
    pub fn apply(&self, scenes: &[Scene]) -> Result<Vec<Scene>> {
        let out: Vec<Scene> = match *self {
            Domain::Traffic(h) => {
                scenes.iter().map(|s| if s.handedness == h { s.clone() } else { s.mirrored() }).collect()
            }
            // Integer factors thin exactly; any other rate (faster too) interpolates.
            Domain::Rate(r) => scenes.iter().map(|s| s.resampled(r)).collect(),
        };
        if out.is_empty() {
            return Err(EvalError::Request(format!("no scene to bring to {}", self.name())));
        }
        Ok(out)
    }
}

/// Bounds on the degradation from the reference to the shifted domain, at every horizon.
/// Made by [`TransferBounds::new`], which refuses a bound that could not be measured against
/// (NaN compares false with everything, so a NaN bound would pass every model).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct TransferBounds {
    /// Shifted ADE may be at most this many times the reference ADE.
    max_ratio: Option<f64>,
    /// Shifted ADE may exceed the reference ADE by at most this many metres.
    max_gap_m: Option<f64>,
}

impl TransferBounds {
    /// Bounds of a gate: a ratio must be finite and above zero, a gap finite and at least zero
    /// (zero: no worse at all), and at least one must be given.
    pub fn new(max_ratio: Option<f64>, max_gap_m: Option<f64>) -> Result<Self> {
        if max_ratio.is_none() && max_gap_m.is_none() {
            return Err(EvalError::Request("give a bound: --max-ratio R and/or --max-gap-m METRES".into()));
        }
        if let Some(r) = max_ratio.filter(|r| !(r.is_finite() && *r > 0.0)) {
            return Err(EvalError::Request(format!("--max-ratio {r}: a ratio bound must be a finite number above 0")));
        }
        if let Some(g) = max_gap_m.filter(|g| !(g.is_finite() && *g >= 0.0)) {
            return Err(EvalError::Request(format!(
                "--max-gap-m {g}: a gap bound must be a finite number of metres, at least 0"
            )));
        }
        Ok(Self { max_ratio, max_gap_m })
    }

    /// The ratio bound, if any.
    pub fn max_ratio(&self) -> Option<f64> {
        self.max_ratio
    }

    /// The gap bound in metres, if any.
    pub fn max_gap_m(&self) -> Option<f64> {
        self.max_gap_m
    }
}

/// One horizon of a transfer check.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TransferRow {
    /// Horizon, seconds.
    pub horizon_s: f64,
    /// Top-1 ADE on the reference domain, metres.
    pub reference_ade: f64,
    /// Top-1 ADE on the shifted domain, metres.
    pub shifted_ade: f64,
    /// `shifted / reference` (infinite when the reference is 0 and the shifted is not).
    pub ratio: f64,
    /// `shifted - reference`, metres.
    pub gap_m: f64,
    /// Tracks scored on each domain at this horizon.
    pub n_tracks: (usize, usize),
    /// What this horizon violates, in words (empty when it passes).
    pub violations: Vec<String>,
}

/// The outcome of a transfer check.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TransferCheck {
    /// Predictor name.
    pub predictor: String,
    /// Name of the reference domain.
    pub reference: String,
    /// Name of the shifted domain.
    pub shifted: String,
    /// The bounds.
    pub bounds: TransferBounds,
    /// Per horizon.
    pub rows: Vec<TransferRow>,
}

impl TransferCheck {
    /// Compares two reports of the same predictor and horizons.
    pub fn new(
        reference: &AdeReport,
        shifted: &AdeReport,
        reference_name: &str,
        shifted_name: &str,
        bounds: TransferBounds,
    ) -> TransferCheck {
        let rows = reference
            .horizons
            .iter()
            .zip(&shifted.horizons)
            .filter(|(a, b)| a.n_tracks > 0 && b.n_tracks > 0)
            .map(|(a, b)| {
                let (r, s) = (a.ade.mean, b.ade.mean);
                let ratio = if r > 0.0 {
                    s / r
                } else if s > 0.0 {
                    f64::INFINITY
                } else {
                    1.0
                };
                let gap_m = s - r;
                let mut violations = Vec::new();
                let h = a.horizon_s;
                if let Some(max) = bounds.max_ratio.filter(|m| ratio > *m) {
                    violations.push(format!(
                        "at {h} s ADE is {s:.2} m on {shifted_name} vs {r:.2} m on {reference_name}: ratio {ratio:.3} > {max}"
                    ));
                }
                if let Some(max) = bounds.max_gap_m.filter(|m| gap_m > *m) {
                    violations.push(format!(
                        "at {h} s ADE is {s:.2} m on {shifted_name} vs {r:.2} m on {reference_name}: gap {gap_m:.3} m > {max} m"
                    ));
                }
                TransferRow {
                    horizon_s: h,
                    reference_ade: r,
                    shifted_ade: s,
                    ratio,
                    gap_m,
                    n_tracks: (a.n_tracks, b.n_tracks),
                    violations,
                }
            })
            .collect();
        TransferCheck {
            predictor: reference.predictor.clone(),
            reference: reference_name.into(),
            shifted: shifted_name.into(),
            bounds,
            rows,
        }
    }

    /// Whether every horizon is within the bounds (and at least one horizon was scored).
    pub fn passed(&self) -> bool {
        !self.rows.is_empty() && self.rows.iter().all(|r| r.violations.is_empty())
    }

    /// A table for people, ending with the verdict and every violation.
    pub fn to_table(&self) -> String {
        let mut out = format!(
            "transfer of {}: {} (reference) -> {} (shifted); bounds: ratio <= {}, gap <= {}\n",
            self.predictor,
            self.reference,
            self.shifted,
            self.bounds.max_ratio.map_or("-".into(), |v| v.to_string()),
            self.bounds.max_gap_m.map_or("-".into(), |v| format!("{v} m")),
        );
        out += &format!(
            "{:>8} {:>12} {:>12} {:>7} {:>8} {:>9}  status\n",
            "horizon", "reference m", "shifted m", "ratio", "gap m", "tracks"
        );
        for r in &self.rows {
            out += &format!(
                "{:>7}s {:>12.3} {:>12.3} {:>7.3} {:>8.3} {:>4}/{:<4}  {}\n",
                r.horizon_s,
                r.reference_ade,
                r.shifted_ade,
                r.ratio,
                r.gap_m,
                r.n_tracks.0,
                r.n_tracks.1,
                if r.violations.is_empty() { "ok" } else { "FAIL" }
            );
        }
        if self.rows.is_empty() {
            out += "FAIL: no horizon could be scored on both domains\n";
        } else if self.passed() {
            out += "PASS: within the bounds at every horizon\n";
        } else {
            for v in self.rows.iter().flat_map(|r| &r.violations) {
                out += &format!("FAIL: {v}\n");
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::Estimate;
    use crate::report::HorizonRow;
    use crate::{EpisodeFilter, Protocol, SplitKind};

    #[test]
    fn domains_have_one_spelling_each_way() {
        for (text, name) in [("rht", "rht"), ("Right", "rht"), ("left", "lht"), ("12.5Hz", "12.5hz"), ("5hz", "5hz")] {
            assert_eq!(text.parse::<Domain>().unwrap().name(), name);
        }
        for bad in ["up", "0hz", "-5hz", "fasthz"] {
            assert!(bad.parse::<Domain>().unwrap_err().contains("use rht, lht or a rate such as 5hz"), "{bad}");
        }
    }

    fn report(ades: &[f64]) -> AdeReport {
        let est = |mean| Estimate { mean, ci_low: mean, ci_high: mean };
        AdeReport {
            predictor: "cv".into(),
            protocol: Protocol::Paper,
            future_information: String::new(),
            dataset: "d".into(),
            frame_rate: 10.0,
            filter: EpisodeFilter::PAPER,
            split: SplitKind::Trajectories,
            folds: 1,
            fold_seed: 0,
            k: 5,
            bootstrap: 0,
            bootstrap_seed: 0,
            n_tracks: 10,
            horizons: ades
                .iter()
                .enumerate()
                .map(|(i, &a)| HorizonRow {
                    horizon_s: (i + 1) as f64,
                    n_tracks: 10,
                    ade: est(a),
                    ade_topk: est(a),
                    fde: est(a),
                    hit_1m: est(0.0),
                    hit_2m: est(0.0),
                    min_ade: est(a),
                    min_fde: est(a),
                    miss_2m: est(0.0),
                })
                .collect(),
            per_fold: vec![],
            fold_mean_ade: vec![],
            fold_mean_ade_topk: vec![],
            step_errors: crate::report::ErrorHistogram::new([], 0.25, 1),
        }
    }

    #[test]
    fn histogram_bins_are_half_open_and_the_last_is_open_ended() {
        let h = crate::report::ErrorHistogram::new([0.0, 0.24, 0.25, 0.6, 9.0], 0.25, 3);
        assert_eq!(h.counts, vec![2, 1, 2]);
    }

    #[test]
    fn every_horizon_is_held_to_both_bounds() {
        let bounds = TransferBounds::new(Some(1.2), Some(0.5)).unwrap();
        // A bound that cannot be measured against is refused, not a gate that always passes.
        for (r, g) in [
            (Some(f64::NAN), None),
            (None, Some(f64::NAN)),
            (Some(0.0), None),
            (Some(-1.0), None),
            (None, Some(-0.1)),
            (Some(f64::INFINITY), None),
            (None, None),
        ] {
            assert!(TransferBounds::new(r, g).is_err(), "{r:?} {g:?}");
        }
        let c = TransferCheck::new(&report(&[1.0, 2.0, 4.0]), &report(&[1.1, 2.5, 4.6]), "rht", "lht", bounds);
        // 1 s: 1.1x, +0.1 m ok. 2 s: 1.25x (fails ratio), +0.5 m (not > 0.5: ok). 3 s: 1.15x ok, +0.6 m fails gap.
        assert_eq!(c.rows[0].violations.len(), 0);
        assert_eq!(c.rows[1].violations.len(), 1);
        assert!(c.rows[1].violations[0].contains("ratio 1.250 > 1.2"), "{:?}", c.rows[1].violations);
        assert_eq!(c.rows[2].violations.len(), 1);
        assert!(c.rows[2].violations[0].contains("gap 0.600 m > 0.5 m"), "{:?}", c.rows[2].violations);
        assert!(!c.passed());
        let t = c.to_table();
        assert!(t.contains("FAIL: at 2 s ADE is 2.50 m on lht vs 2.00 m on rht"), "{t}");

        let same = TransferCheck::new(&report(&[1.0, 2.0]), &report(&[1.0, 2.0]), "rht", "lht", bounds);
        assert!(same.passed() && same.to_table().contains("PASS"));
    }

    #[test]
    fn a_zero_reference_gives_an_infinite_ratio_and_no_bounds_always_pass() {
        let c = TransferCheck::new(&report(&[0.0]), &report(&[0.3]), "a", "b", TransferBounds::default());
        assert!(c.rows[0].ratio.is_infinite());
        assert!(c.passed());
        let c = TransferCheck::new(
            &report(&[0.0]),
            &report(&[0.3]),
            "a",
            "b",
            TransferBounds::new(Some(2.0), None).unwrap(),
        );
        assert!(!c.passed());
    }
}
