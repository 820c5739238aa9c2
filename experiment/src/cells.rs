//! A sweep's cells and their results: what one scoring worker of the sweep ran and what it
//! measured, track by track. The sweep (`crate::sweep`) plans and runs them; the verdicts
//! (`crate::verdicts`) compare them; both read these types, which depend on neither.

use serde::{Deserialize, Serialize};

/// One cell's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// Model label.
    pub model: String,
    /// Its training domain.
    pub model_domain: String,
    /// Test-set label.
    pub test_set: String,
    /// Handedness the test data was brought to (`as is` when not perturbed).
    pub handedness: String,
    /// Test frame rate (`as is` when not perturbed).
    pub frame_rate: String,
    /// Channel ablation.
    pub channels: String,
    /// What the predictor observed (`labels`, `detections`, `noise-0.3`).
    #[serde(default = "labelled")]
    pub inputs: String,
    /// Which of the model's `checkpoints` (seeds) this cell scores; `None` for a model of one
    /// network, and for the seed average the results report.
    #[serde(default)]
    pub seed: Option<usize>,
    /// What the cell's worker was asked (of the first seed, for a seed average).
    pub request: crate::evaluation::EvalRequest,
    /// Hash of everything the result depends on.
    pub key: String,
}

impl Cell {
    /// Column names of a cell's settings in the result tables.
    pub const COLUMNS: [&'static str; 6] = ["model", "test set", "handedness", "rate", "channels", "inputs"];

    /// The cell's settings in [`Cell::COLUMNS`] order.
    pub fn labels(&self) -> [&str; 6] {
        [&self.model, &self.test_set, &self.handedness, &self.frame_rate, &self.channels, &self.inputs]
    }
}

/// One horizon of a cell's result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellHorizon {
    /// Seconds.
    pub horizon_s: f64,
    /// Tracks scored.
    pub n: u64,
    /// Top-1 ADE, metres.
    pub ade: f64,
    /// 95% interval.
    pub ci: (f64, f64),
    /// Each training seed's own ADE, for a model of several seeds (empty for one network).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub seeds: Vec<f64>,
}

impl CellHorizon {
    /// The lowest and highest ADE over the training seeds, when there are several.
    pub fn seed_range(&self) -> Option<(f64, f64)> {
        let lo = self.seeds.iter().copied().reduce(f64::min)?;
        Some((lo, self.seeds.iter().copied().fold(lo, f64::max)))
    }

    /// `0.94 [0.54, 1.51] (20)`, with `, 3 seeds 0.92-0.96` for a seed average: the table text.
    pub fn text(&self) -> String {
        if self.n == 0 {
            return "-".into();
        }
        let seeds = match self.seed_range() {
            Some((lo, hi)) => format!(", {} seeds {lo:.2}-{hi:.2}", self.seeds.len()),
            None => String::new(),
        };
        format!("{:.2} [{:.2}, {:.2}] ({}{seeds})", self.ade, self.ci.0, self.ci.1, self.n)
    }
}

/// A cell with its result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellResult {
    /// What was run.
    pub cell: Cell,
    /// Whether the result came from the cache.
    pub cached: bool,
    /// Per horizon.
    pub horizons: Vec<CellHorizon>,
    /// Per-step top-1 errors: bin width (metres) and counts.
    pub step_errors: (f64, Vec<u64>),
    /// Every scored track's top-1 ADE per horizon, for paired verdicts across cells.
    #[serde(default)]
    pub tracks: Vec<CellTrack>,
    /// Mean top-1 error at every future step over the tracks that reach it, metres, with the
    /// frame rate of the steps (Hz): the per-step curve of the report.
    #[serde(default)]
    pub step_curve: StepCurve,
}

/// Mean top-1 error per future step.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepCurve {
    /// Frames per second of the steps (0 when the cell scored no track).
    pub frame_rate: f64,
    /// Metres, step `k` being `(k + 1) / frame_rate` seconds ahead.
    pub mean_error_m: Vec<f64>,
}

impl StepCurve {
    /// The curve of a cell's per-track results.
    pub fn of(tracks: &[infer_eval::TrackResult]) -> Self {
        let mean_error_m = crate::diagnosis::mean_per_step(tracks.iter().map(|t| t.step_errors_m.as_slice()));
        StepCurve { frame_rate: tracks.first().map_or(0.0, |t| t.frame_rate), mean_error_m }
    }
}

/// One scored track of a cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellTrack {
    /// Its sequence.
    pub sequence: String,
    /// The vehicle's track id.
    pub vehicle: u32,
    /// When its observation starts, seconds into the scene (the same vehicle's track starts
    /// within a frame of this at every rate).
    pub start_s: f64,
    /// Top-1 ADE per horizon of the cell (None where the track does not reach it).
    pub ade_m: Vec<Option<f64>>,
}

impl From<infer_eval::TrackResult> for CellTrack {
    fn from(t: infer_eval::TrackResult) -> Self {
        CellTrack {
            sequence: t.sequence,
            vehicle: t.vehicle,
            start_s: t.first_frame as f64 / t.frame_rate,
            ade_m: t.ade_m,
        }
    }
}

impl CellResult {
    /// A cell's row from its ADE report.
    pub fn from_report(cell: Cell, cached: bool, report: infer_eval::AdeReport) -> Self {
        let horizons = report
            .horizons
            .iter()
            .map(|h| CellHorizon {
                horizon_s: h.horizon_s,
                n: h.n_tracks as u64,
                ade: h.ade.mean,
                ci: (h.ade.ci_low, h.ade.ci_high),
                seeds: Vec::new(),
            })
            .collect();
        CellResult {
            cell,
            cached,
            horizons,
            step_errors: (report.step_errors.bin_m, report.step_errors.counts),
            tracks: Vec::new(),
            step_curve: StepCurve::default(),
        }
    }
}

fn labelled() -> String {
    "labels".into()
}
