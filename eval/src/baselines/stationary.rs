//! The target stays where it was last seen, in the world.

use crate::error::Result;
use crate::predictor::{Prediction, Predictor, Query};

/// Predicts, for every future step, the target's last observed world position, drawn in each
/// step's scoring frame: the vehicle stands still on the road while the ego moves on. Unlike
/// [`super::Frozen`] (the target keeps its cell of the last observed view, so under `paper` it
/// moves with the ego), this is the honest "it does not move" reference; the two agree under
/// `strict`.
#[derive(Clone, Debug, Default)]
pub struct Stationary;

impl Predictor for Stationary {
    fn name(&self) -> String {
        "stationary".into()
    }

    fn predict(&self, q: &Query) -> Result<Prediction> {
        let last = q.observed_states().last().expect("episodes observe at least one frame").position;
        let traj = (0..q.future_len()).map(|k| q.to_scoring(k, last)).collect();
        Ok(Prediction { trajectories: vec![traj], heatmaps: None })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::Frozen;
    use crate::baselines::testing::scene_with_path;
    use crate::predictor::Protocol;

    #[test]
    fn the_target_keeps_its_world_position_in_every_future_view() {
        let (mut scene, ep) = scene_with_path(60, |t| (10.0 + 8.0 * t, 3.0));
        // The ego drives at 5 m/s: under `paper` each future view has moved on.
        for (f, frame) in scene.frames.iter_mut().enumerate() {
            frame.ego.position.x = 0.5 * f as f64;
        }
        let last_world = 10.0 + 8.0 * 1.9;
        let q = Query::new(&scene, &ep, Protocol::Paper);
        let p = Stationary.predict(&q).unwrap();
        for (k, step) in p.trajectories[0].iter().enumerate() {
            let ego_x = 0.5 * (20 + k) as f64;
            assert!((step.x - (last_world - ego_x)).abs() < 1e-9 && (step.y - 3.0).abs() < 1e-9, "{k}: {step}");
        }
        // Under strict it is the copy solution.
        let q = Query::new(&scene, &ep, Protocol::Strict);
        assert_eq!(Stationary.predict(&q).unwrap(), Frozen.predict(&q).unwrap());
    }
}
