//! Constant turn rate and velocity.

use infer_sim::wrap_angle;
use nalgebra::Point2;

use crate::error::Result;
use crate::predictor::{Prediction, Predictor, Query};

use super::observed_velocity;

/// Propagates the last observed state on a circular arc: speed and heading of motion from the
/// last `window_s` seconds, turn rate from the change of the heading of motion over the last
/// `turn_window_s` seconds.
#[derive(Clone, Debug)]
pub struct ConstantTurnRate {
    /// Baseline of the speed and heading estimate, seconds.
    pub window_s: f64,
    /// Baseline of the turn-rate estimate, seconds.
    pub turn_window_s: f64,
    /// Below this speed (m/s) the heading of motion is noise: no turning.
    pub min_turn_speed: f64,
    /// Turn rates are clamped to this magnitude (rad/s); 0.6 rad/s is a 90-degree turn in 2.6 s.
    pub max_turn_rate: f64,
}

impl Default for ConstantTurnRate {
    fn default() -> Self {
        Self { window_s: 0.5, turn_window_s: 1.0, min_turn_speed: 2.0, max_turn_rate: 0.6 }
    }
}

impl Predictor for ConstantTurnRate {
    fn name(&self) -> String {
        "ctrv".into()
    }

    fn predict(&self, q: &Query) -> Result<Prediction> {
        let arc = self.arc(&q.observed_states(), q.frame_rate());
        let fps = q.frame_rate();
        let traj = (0..q.future_len()).map(|k| q.to_scoring(k, arc.at((k + 1) as f64 / fps))).collect();
        Ok(Prediction { trajectories: vec![traj], heatmaps: None })
    }
}

/// The motion [`ConstantTurnRate`] extrapolates: a circular arc (or a line) from the last state.
#[derive(Clone, Copy, Debug)]
pub struct Arc {
    /// Last observed position, world.
    pub start: Point2<f64>,
    /// Heading of motion at the start, radians.
    pub heading: f64,
    /// Speed, m/s.
    pub speed: f64,
    /// Turn rate, rad/s.
    pub omega: f64,
}

impl Arc {
    /// World position `t` seconds after the start.
    pub fn at(&self, t: f64) -> Point2<f64> {
        if self.omega.abs() < 1e-6 {
            self.start + nalgebra::Vector2::new(self.heading.cos(), self.heading.sin()) * self.speed * t
        } else {
            let r = self.speed / self.omega;
            let h1 = self.heading + self.omega * t;
            Point2::new(
                self.start.x + r * (h1.sin() - self.heading.sin()),
                self.start.y + r * (self.heading.cos() - h1.cos()),
            )
        }
    }
}

impl ConstantTurnRate {
    /// The arc extrapolated from `states` (oldest first, at `fps`).
    pub fn arc(&self, states: &[infer_sim::AgentState], fps: f64) -> Arc {
        let n = states.len();
        let v = observed_velocity(states, fps, self.window_s);
        let speed = v.norm();
        let last = states[n - 1];
        let heading = if speed > 0.5 { v.y.atan2(v.x) } else { last.heading };
        let m = infer_sim::frames_in(self.window_s, fps).max(1);
        let w = infer_sim::frames_in(self.turn_window_s, fps).max(1);
        let omega = if speed >= self.min_turn_speed && n > w + m {
            let earlier = observed_velocity(&states[..n - w], fps, self.window_s);
            let dh = wrap_angle(heading - earlier.y.atan2(earlier.x));
            (dh * fps / w as f64).clamp(-self.max_turn_rate, self.max_turn_rate)
        } else {
            0.0
        };
        // A chord's direction is the tangent at its midpoint: advance it to the last frame.
        Arc { start: last.position, heading: heading + omega * m as f64 / (2.0 * fps), speed, omega }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::testing::scene_with_path;
    use crate::predictor::Protocol;

    #[test]
    fn a_circular_path_is_followed() {
        // Radius 30 m at 9 m/s: 0.3 rad/s, counter-clockwise around (20, 40).
        let (scene, ep) = scene_with_path(60, |t| {
            let a = 0.3 * t - std::f64::consts::FRAC_PI_2;
            (20.0 + 30.0 * a.cos(), 40.0 + 30.0 * a.sin())
        });
        let q = Query::new(&scene, &ep, Protocol::Strict);
        let p = ConstantTurnRate::default().predict(&q).unwrap();
        let truth = scene.frames[59].agents[0].position;
        let err = (p.trajectories[0][39] - truth).norm();
        assert!(err < 0.5, "CTRV end error {err}");
        // Constant velocity drifts off the circle by metres over 4 s.
        let cv = crate::baselines::ConstantVelocity::default().predict(&q).unwrap();
        assert!((cv.trajectories[0][39] - truth).norm() > 5.0);
    }
}
