//! Real KITTI-derived scenes, vehicle-of-interest episodes, the [`Predictor`] interface, the
//! ADE suite and the classical baselines of the `infer` harness.
//!
//! Everything here reads [`infer_sim::Scene`]s and renders through [`infer_sim::Rasterizer`],
//! so real and synthetic data meet in the same types and code path.

pub mod baselines;
pub mod ensemble;
pub mod episodes;
pub mod error;
pub mod external;
pub mod heatmap;
pub mod kitti;
pub mod metrics;
pub mod observation;
pub mod paired;
pub mod predictor;
pub mod report;
pub mod setup;
pub mod suite;
pub mod tracking;
pub mod transfer;

pub use ensemble::{Averaged, BlendFit, Blended, fit_blend};
pub use episodes::{
    DRIVING_MPS, Episode, EpisodeFilter, ObservedMotion, SplitKind, TrackKey, assign_folds, carry_folds, course_turn,
    select_episodes, select_windows, window_frames,
};
pub use error::{EvalError, Result};
pub use heatmap::Heatmap;
pub use paired::{PairedComparison, PairedRow, compare};
pub use predictor::{Prediction, Predictor, Protocol, Query};
pub use report::AdeReport;
pub use setup::{DataDescription, SuiteConfig};
pub use suite::{TrackResult, TrackResults, evaluate, evaluate_observed, track_errors, tracks_csv};
pub use transfer::{TransferBounds, TransferCheck};
