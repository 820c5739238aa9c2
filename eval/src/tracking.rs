//! Multi-object-tracking use of a predictor (paper Table V): the vehicle of interest's
//! predicted position picks the nearest detection of each next frame (gated); the pick is
//! right when it is the detection of the VoI itself, as label_02 identifies it.

use nalgebra::Point2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use infer_sim::Scene;

use crate::episodes::Episode;
use crate::error::{EvalError, Result};
use crate::metrics::{Estimate, bootstrap_mean};
use crate::predictor::{Predictor, Protocol, Query};

/// Knobs of the association experiment.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct AssociationConfig {
    /// Future information given to the predictor.
    pub protocol: Protocol,
    /// Frames after the last observed one that are associated, seconds.
    pub horizon_s: f64,
    /// A detection farther than this from the predicted position is never picked, metres.
    pub gate_m: f64,
    /// The VoI's own detection is the one nearest its label, if within this distance, metres;
    /// frames where the detector missed the VoI are not scored.
    pub truth_match_m: f64,
    /// Bootstrap resamples (over tracks) and their seed.
    pub bootstrap: usize,
    /// Seed of the bootstrap.
    pub seed: u64,
}

impl Default for AssociationConfig {
    fn default() -> Self {
        Self { protocol: Protocol::Strict, horizon_s: 1.0, gate_m: 2.0, truth_match_m: 1.0, bootstrap: 1000, seed: 0 }
    }
}

/// The outcome for one predictor.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AssociationReport {
    /// Predictor name.
    pub predictor: String,
    /// Settings.
    pub config: AssociationConfig,
    /// Tracks with at least one scored frame.
    pub tracks: usize,
    /// Frames scored (the VoI was detected).
    pub frames: usize,
    /// Frames where the VoI's own detection was picked.
    pub correct: usize,
    /// Frames where no detection was inside the gate.
    pub lost: usize,
    /// Frames skipped because the detector missed the VoI.
    pub undetected: usize,
    /// `correct / frames`.
    pub accuracy: f64,
    /// Mean per-track accuracy with its 95% bootstrap interval.
    pub per_track: Estimate,
}

/// Per track: `(scored, correct, lost, undetected)`.
fn associate_track(
    predictor: &dyn Predictor,
    scene: &Scene,
    ep: &Episode,
    detections: &[Vec<Point2<f64>>],
    cfg: &AssociationConfig,
) -> Result<(usize, usize, usize, usize)> {
    let query = Query::new(scene, ep, cfg.protocol);
    let pred = predictor.predict(&query)?;
    pred.validate(&query, &predictor.name())?;
    let steps = infer_sim::frames_in(cfg.horizon_s, scene.frame_rate).min(ep.future);
    let (mut scored, mut correct, mut lost, mut undetected) = (0, 0, 0, 0);
    for s in 0..steps {
        let frame = ep.future_frame(s);
        let Some(dets) = detections.get(frame) else { continue };
        let truth = scene.frames[frame].agent(ep.voi).expect("episodes cover the VoI's run").position;
        let nearest = |to: Point2<f64>, pts: &[Point2<f64>]| {
            pts.iter().enumerate().map(|(i, d)| (i, (d - to).norm())).min_by(|a, b| a.1.total_cmp(&b.1))
        };
        let Some((own, d_own)) = nearest(truth, dets) else {
            undetected += 1;
            continue;
        };
        if d_own > cfg.truth_match_m {
            undetected += 1;
            continue;
        }
        scored += 1;
        let local: Vec<Point2<f64>> = dets.iter().map(|d| query.to_scoring(s, *d)).collect();
        match nearest(pred.trajectories[0][s], &local) {
            Some((pick, d)) if d <= cfg.gate_m => correct += (pick == own) as usize,
            _ => lost += 1,
        }
    }
    Ok((scored, correct, lost, undetected))
}

/// Detections made from a scene's own labels, for data recorded without a detector (synthetic
/// or imported): every vehicle of every frame, its position perturbed by isotropic Gaussian
/// noise of `noise_m` metres from `seed` ([`noisy_scene`](crate::observation::noisy_scene);
/// none at 0, a perfect detector).
pub fn label_detections(scene: &Scene, noise_m: f64, seed: u64) -> Vec<Vec<Point2<f64>>> {
    crate::observation::noisy_scene(scene, noise_m, seed)
        .frames
        .iter()
        .map(|f| f.agents.iter().filter(|a| a.class.is_vehicle()).map(|a| a.position).collect())
        .collect()
}

/// Runs the association experiment for `predictor` on the episodes whose scene has detections.
pub fn association(
    predictor: &dyn Predictor,
    scenes: &[Scene],
    detections: &[Option<Vec<Vec<Point2<f64>>>>],
    episodes: &[Episode],
    cfg: &AssociationConfig,
) -> Result<AssociationReport> {
    let rows: Vec<(usize, usize, usize, usize)> = episodes
        .par_iter()
        .filter_map(|ep| detections.get(ep.scene).and_then(|d| d.as_ref()).map(|d| (ep, d)))
        .map(|(ep, d)| associate_track(predictor, &scenes[ep.scene], ep, d, cfg))
        .collect::<Result<_>>()?;
    let scored: Vec<&(usize, usize, usize, usize)> = rows.iter().filter(|r| r.0 > 0).collect();
    if scored.is_empty() {
        return Err(EvalError::Request("no track with detections of the vehicle of interest to associate".into()));
    }
    let frames: usize = scored.iter().map(|r| r.0).sum();
    let correct: usize = scored.iter().map(|r| r.1).sum();
    let per: Vec<f64> = scored.iter().map(|r| r.1 as f64 / r.0 as f64).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    Ok(AssociationReport {
        predictor: predictor.name(),
        config: *cfg,
        tracks: scored.len(),
        frames,
        correct,
        lost: rows.iter().map(|r| r.2).sum(),
        undetected: rows.iter().map(|r| r.3).sum(),
        accuracy: correct as f64 / frames as f64,
        per_track: bootstrap_mean(&per, cfg.bootstrap, &mut rng),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::ConstantVelocity;

    #[test]
    fn label_detections_are_the_vehicles_of_each_frame_noisy_when_asked() {
        use infer_sim::{AgentClass, AgentId, AgentState, Pose2};
        let agent = |id, class, x| AgentState {
            id: AgentId(id),
            class,
            position: Point2::new(x, 1.0),
            heading: 0.0,
            length: 4.0,
            width: 2.0,
            speed: None,
        };
        let scene = infer_sim::testing::SceneBuilder::new("s")
            .frames(
                3,
                |_| Pose2::new(0.0, 0.0, 0.0),
                |f| vec![agent(1, AgentClass::Car, 5.0 + f as f64), agent(2, AgentClass::Pedestrian, 9.0)],
            )
            .build();
        let exact = label_detections(&scene, 0.0, 0);
        assert_eq!(exact, (0..3).map(|f| vec![Point2::new(5.0 + f as f64, 1.0)]).collect::<Vec<_>>());
        let noisy = label_detections(&scene, 0.3, 7);
        assert_eq!(noisy, label_detections(&scene, 0.3, 7), "seeded");
        let moved: Vec<f64> = noisy.iter().zip(&exact).map(|(a, b)| (a[0] - b[0]).norm()).collect();
        assert!(moved.iter().all(|d| *d > 0.0 && *d < 1.5), "{moved:?}");
    }
    use crate::episodes::{EpisodeFilter, select_episodes};
    use infer_sim::{AgentState, GridSpec, Pose2};

    /// Car 1 drives at 10 m/s along y = 0 for 8 s; a decoy detection sits `decoy_offset` m
    /// beside its true position in every frame, and the detector misses it at frame 25.
    fn scene_and_detections(decoy_offset: f64) -> (Scene, Vec<Vec<Point2<f64>>>) {
        let car = |i: usize| AgentState { width: 1.8, speed: Some(10.0), ..infer_sim::testing::car(1, i as f64, 0.0) };
        let scene = infer_sim::testing::SceneBuilder::new("t")
            .frames(80, |_| Pose2::new(0.0, -10.0, 0.0), |i| vec![car(i)])
            .build();
        let dets = (0..80)
            .map(|i| {
                let mut d = if i == 25 { vec![] } else { vec![Point2::new(i as f64 + 0.1, 0.0)] };
                d.push(Point2::new(i as f64, decoy_offset));
                d
            })
            .collect();
        (scene, dets)
    }

    #[test]
    fn constant_velocity_picks_the_vois_own_detection_and_misses_are_not_scored() {
        let (scene, dets) = scene_and_detections(1.2);
        let eps = select_episodes(std::slice::from_ref(&scene), &EpisodeFilter::PAPER, &GridSpec::PAPER);
        let cfg = AssociationConfig { bootstrap: 10, ..Default::default() };
        let r = association(&ConstantVelocity::default(), &[scene], &[Some(dets)], &eps, &cfg).unwrap();
        assert!(r.frames > 0);
        assert_eq!(r.correct, r.frames, "exact constant velocity always picks the VoI: {r:?}");
        assert_eq!(r.accuracy, 1.0);
        assert_eq!((r.frames, r.undetected, r.lost), (9, 1, 0), "10 frames in 1 s, the missed one not scored");
    }

    #[test]
    fn a_decoy_nearer_the_prediction_is_a_wrong_pick() {
        // A predictor that is 1 m off to the left picks a decoy 1.2 m left of the truth.
        struct Off;
        impl Predictor for Off {
            fn name(&self) -> String {
                "off".into()
            }
            fn predict(&self, q: &Query) -> Result<crate::Prediction> {
                let mut p = ConstantVelocity::default().predict(q)?;
                for t in &mut p.trajectories {
                    for x in t.iter_mut() {
                        x.y += 1.0;
                    }
                }
                Ok(p)
            }
        }
        let (scene, dets) = scene_and_detections(1.2);
        let eps = select_episodes(std::slice::from_ref(&scene), &EpisodeFilter::PAPER, &GridSpec::PAPER);
        let cfg = AssociationConfig { bootstrap: 10, ..Default::default() };
        let r = association(&Off, &[scene], &[Some(dets)], &eps, &cfg).unwrap();
        assert_eq!(r.correct, 0, "the decoy is nearer the shifted prediction in every frame: {r:?}");
    }
}
