//! The experiment layer of `infer`: what the commands run, as a library with its own tests.
//! The binary parses arguments and calls these.

pub mod bench;
pub mod benchmark;
pub mod cells;
pub mod demo;
pub mod diagnosis;
pub mod ensemble;
pub mod evaluation;
pub mod gates;
pub mod generation;
pub mod inspect;
pub mod lock;
pub mod options;
pub mod progress;
pub mod report;
pub mod sweep;
pub mod tracking;
pub mod training;
pub mod verdicts;
pub mod worker;

pub use evaluation::{
    Baseline, DataSource, EvalRequest, LoadedScenes, ModelSpec, NetworkOptions, Observation, PredictorName, Scoring,
    TestData, dataset_name,
};
pub use sweep::{Sweep, SweepEvent, SweepFile, SweepOutcome, SweepResults};

#[cfg(test)]
pub(crate) mod testing {
    /// Constant velocity on a dataset folder `d`, scored with the defaults: a cell's request
    /// where the test does not read it.
    pub fn cv_request() -> crate::EvalRequest {
        let data = crate::TestData::new(crate::DataSource::Synthetic("d".into()));
        crate::EvalRequest::new(
            crate::ModelSpec::Baseline(crate::Baseline::Cv),
            data,
            crate::Scoring::new(infer_eval::Protocol::Paper),
        )
    }

    pub use infer_sim::testing::convoy;
}
