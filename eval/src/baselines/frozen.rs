//! The copy solution: the target stays where its last observed grid put it.

use crate::error::Result;
use crate::predictor::{Prediction, Predictor, Query};

/// Predicts, for every future step, the target's last observed position in the last observed
/// ego view, i.e. the same grid cell of each future frame's view. This is what a network that
/// copies its target channel into its output scores, so a learned model that ties it has
/// learnt nothing. Under `strict` (one view for all steps) it is "the vehicle stands still".
#[derive(Clone, Debug, Default)]
pub struct Frozen;

impl Predictor for Frozen {
    fn name(&self) -> String {
        "frozen".into()
    }

    fn predict(&self, q: &Query) -> Result<Prediction> {
        let last = q.observed_states().last().expect("episodes observe at least one frame").position;
        // Its place in the grid of the last observed frame, which each future output reuses.
        let in_view = q.last_pose().to_local(last);
        let traj = (0..q.future_len()).map(|_| in_view).collect();
        Ok(Prediction { trajectories: vec![traj], heatmaps: None })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::testing::scene_with_path;
    use crate::predictor::Protocol;

    #[test]
    fn the_target_keeps_its_last_cell_of_the_view() {
        let (mut scene, ep) = scene_with_path(60, |t| (10.0 + 8.0 * t, 3.0));
        // The ego drives at 5 m/s: under `paper` each future view has moved on.
        for (f, frame) in scene.frames.iter_mut().enumerate() {
            frame.ego.position.x = 0.5 * f as f64;
        }
        let last_local = 10.0 + 8.0 * 1.9 - 0.5 * 19.0;
        for protocol in [Protocol::Paper, Protocol::Strict] {
            let q = Query::new(&scene, &ep, protocol);
            let p = Frozen.predict(&q).unwrap();
            assert_eq!(p.trajectories[0].len(), 40);
            for step in &p.trajectories[0] {
                assert!((step.x - last_local).abs() < 1e-9 && (step.y - 3.0).abs() < 1e-9, "{protocol:?} {step}");
            }
        }
        // Under `strict` the scoring view is the last observed one: the car stands still in the world.
        let q = Query::new(&scene, &ep, Protocol::Strict);
        let world = q.scoring_pose(39).to_world(Frozen.predict(&q).unwrap().trajectories[0][39]);
        assert!((world.x - (10.0 + 8.0 * 1.9)).abs() < 1e-9);
    }
}
