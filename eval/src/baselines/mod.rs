//! Classical predictors, scored through the same [`Predictor`](crate::Predictor) interface as
//! the networks.

mod ctrv;
mod cv;
mod frozen;
mod kalman;
mod markov;
mod ridge;
mod stationary;

pub use ctrv::{Arc, ConstantTurnRate};
pub use cv::ConstantVelocity;
pub use frozen::Frozen;
pub use kalman::KalmanFilter;
pub use markov::MarkovFilter;
pub use ridge::{RidgeFit, RidgeTrack};
pub use stationary::Stationary;

use nalgebra::{Point2, Vector2};

use infer_sim::AgentState;

use crate::predictor::{Prediction, Query};

/// World velocity (m/s) from the displacement over the last `window_s` seconds of `states`
/// (or over all of them when shorter). Zero for a single state.
pub fn observed_velocity(states: &[AgentState], fps: f64, window_s: f64) -> Vector2<f64> {
    let n = states.len();
    let m = infer_sim::frames_in(window_s, fps).clamp(1, n.max(2) - 1);
    if n < 2 {
        return Vector2::zeros();
    }
    (states[n - 1].position - states[n - 1 - m].position) * fps / m as f64
}

/// The prediction of a vehicle moving on from world point `start` at the constant world
/// velocity `velocity` (m/s): one trajectory, each future step in its scoring frame.
pub(crate) fn straight_line(q: &Query, start: Point2<f64>, velocity: Vector2<f64>) -> Prediction {
    let fps = q.frame_rate();
    let traj = (0..q.future_len()).map(|k| q.to_scoring(k, start + velocity * ((k + 1) as f64 / fps))).collect();
    Prediction { trajectories: vec![traj], heatmaps: None }
}

#[cfg(test)]
pub(crate) mod testing {
    use infer_sim::testing::{SceneBuilder, car};
    use infer_sim::{AgentId, AgentState, Pose2, Scene};

    use crate::episodes::Episode;

    /// A scene with a static ego at the origin facing +x and car 1 at `path(t)`, `frames` long.
    pub fn scene_with_path(frames: usize, path: impl Fn(f64) -> (f64, f64)) -> (Scene, Episode) {
        let scene = SceneBuilder::new("s")
            .frames(
                frames,
                |_| Pose2::new(0.0, 0.0, 0.0),
                |f| {
                    let t = f as f64 / 10.0;
                    let ((x, y), (x2, y2)) = (path(t), path(t + 0.01));
                    vec![AgentState { heading: (y2 - y).atan2(x2 - x), ..car(1, x, y) }]
                },
            )
            .build();
        let ep = Episode {
            scene: 0,
            sequence: "s".into(),
            voi: AgentId(1),
            first_frame: 0,
            observed: 20,
            future: frames - 20,
        };
        (scene, ep)
    }
}
