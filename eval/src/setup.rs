//! What a run of the ADE suite is asked: how it scores ([`SuiteConfig`]) and what data it
//! scores ([`DataDescription`]). The suite reads them and the report records them, so they
//! live apart from both.

use infer_sim::GridSpec;
use serde::{Deserialize, Serialize};

use crate::episodes::{EpisodeFilter, SplitKind};
use crate::predictor::Protocol;

/// How a run of the suite is set up.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SuiteConfig {
    /// Future-information protocol.
    pub protocol: Protocol,
    /// K of the top-K metrics.
    pub k: usize,
    /// Horizons in seconds (converted with each scene's frame rate).
    pub horizons_s: Vec<f64>,
    /// Bootstrap resamples for the confidence intervals.
    pub bootstrap: usize,
    /// Seed of the bootstrap (folds have their own).
    pub seed: u64,
    /// The grid positions are quantised to under `paper`, as the official code takes the argmax
    /// of a 512 x 512 map of 0.25 m cells for both prediction and ground truth.
    pub scoring_grid: GridSpec,
}

impl SuiteConfig {
    /// The defaults: top-5, horizons 1-4 s, 1000 resamples, the paper's scoring grid.
    pub fn new(protocol: Protocol) -> Self {
        Self {
            protocol,
            k: 5,
            horizons_s: vec![1.0, 2.0, 3.0, 4.0],
            bootstrap: 1000,
            seed: 0,
            scoring_grid: GridSpec::PAPER,
        }
    }
}

/// What the report says about the data scored.
#[derive(Clone, Debug)]
pub struct DataDescription {
    /// Dataset label (`kitti`, a shard folder, ...).
    pub dataset: String,
    /// The episode filter used.
    pub filter: EpisodeFilter,
    /// Fold split kind.
    pub split: SplitKind,
    /// Number of folds.
    pub folds: usize,
    /// Seed of the fold assignment.
    pub fold_seed: u64,
}
