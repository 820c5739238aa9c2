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

    use infer_sim::{AgentClass, AgentId, AgentState, Frame, Handedness, Pose2, Provenance, Scene};
    use nalgebra::Point2;

    /// `n` cars driving along +x at 10 m/s from x = 5 m, `spacing_m` apart sideways (car `i`
    /// at y = i x spacing), beside an ego standing at the origin; `seconds` long at `fps`, no map.
    pub fn convoy(name: &str, fps: f64, seconds: f64, n: u32, spacing_m: f64) -> Scene {
        Scene {
            provenance: Provenance::new("t", name),
            frame_rate: fps,
            handedness: Handedness::Right,
            frames: (0..infer_sim::frames_in(seconds, fps))
                .map(|f| Frame {
                    time: f as f64 / fps,
                    ego: Pose2::new(0.0, 0.0, 0.0),
                    agents: (0..n)
                        .map(|i| AgentState {
                            id: AgentId(i + 1),
                            class: AgentClass::Car,
                            position: Point2::new(5.0 + 10.0 * f as f64 / fps, spacing_m * i as f64),
                            heading: 0.0,
                            length: 4.0,
                            width: 2.0,
                            speed: Some(10.0),
                        })
                        .collect(),
                })
                .collect(),
            map: vec![],
        }
    }
}
