//! Constant velocity.

use crate::error::Result;
use crate::predictor::{Prediction, Predictor, Query};

use super::observed_velocity;

/// Extrapolates the last observed position with the velocity of the last `window_s` seconds.
#[derive(Clone, Debug)]
pub struct ConstantVelocity {
    /// Length of the velocity estimate's baseline, seconds (longer = smoother, slower to react).
    pub window_s: f64,
}

impl Default for ConstantVelocity {
    fn default() -> Self {
        Self { window_s: 0.5 }
    }
}

impl Predictor for ConstantVelocity {
    fn name(&self) -> String {
        "cv".into()
    }

    fn predict(&self, q: &Query) -> Result<Prediction> {
        let states = q.observed_states();
        let fps = q.frame_rate();
        let v = observed_velocity(&states, fps, self.window_s);
        let last = states.last().expect("episodes observe at least one frame").position;
        Ok(super::straight_line(q, last, v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::testing::scene_with_path;
    use crate::predictor::Protocol;

    #[test]
    fn straight_constant_speed_motion_is_predicted_exactly() {
        let (scene, ep) = scene_with_path(60, |t| (10.0 + 8.0 * t, 3.0 - 1.0 * t));
        let q = Query::new(&scene, &ep, Protocol::Strict);
        let p = ConstantVelocity::default().predict(&q).unwrap();
        let last = p.trajectories[0].last().unwrap();
        // Step 40 is t = 5.9 s.
        assert!((last.x - (10.0 + 8.0 * 5.9)).abs() < 1e-9 && (last.y - (3.0 - 5.9)).abs() < 1e-9);
    }
}
