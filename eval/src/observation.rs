//! What a predictor observes, as opposed to what it is scored against.
//!
//! The suite scores against the scene's labels; a predictor may observe a degraded copy of the
//! same scene instead (same frames, ego poses and map; other agent states), passed to
//! [`crate::evaluate_observed`]. Both models here build that copy once per scene, so it goes
//! through mirroring and resampling exactly like the labelled scene.
//!
//! * [`detector_scene`]: a detector's boxes (KITTI's `det_02_pointrcnn`) in place of the labels,
//!   with identities from a tracker that associates each labelled vehicle with its nearest
//!   detection. Unmatched detections are false positives with identities of their own; a
//!   labelled vehicle the detector missed keeps its labelled state for that frame (the tracker
//!   coasts), so every vehicle of interest has a complete history.
//! * [`noisy_scene`]: every agent's position and heading perturbed frame by frame (a sensor
//!   noise level), seeded.

use infer_sim::{AgentId, AgentState, Scene};
use nalgebra::Vector2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Identities of unmatched detections start here (KITTI track ids are small).
pub const FALSE_POSITIVE_IDS: u32 = 1 << 30;

/// `scene` as a detector sees it: `boxes[f]` are frame `f`'s detections (world coordinates).
/// Labelled vehicles are matched to detections greedily, closest pair first, within `gate_m`;
/// a match takes the detection's position, heading and size under the label's identity and
/// class.
pub fn detector_scene(scene: &Scene, boxes: &[Vec<AgentState>], gate_m: f64) -> Scene {
    let mut out = scene.clone();
    for (f, frame) in out.frames.iter_mut().enumerate() {
        let dets = boxes.get(f).map(Vec::as_slice).unwrap_or(&[]);
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (a, agent) in frame.agents.iter().enumerate().filter(|(_, a)| a.class.is_vehicle()) {
            for (d, det) in dets.iter().enumerate() {
                let dist = (det.position - agent.position).norm();
                if dist <= gate_m {
                    pairs.push((dist, a, d));
                }
            }
        }
        pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
        let (mut agent_used, mut det_used) = (vec![false; frame.agents.len()], vec![false; dets.len()]);
        for (_, a, d) in pairs {
            if agent_used[a] || det_used[d] {
                continue;
            }
            (agent_used[a], det_used[d]) = (true, true);
            let label = &mut frame.agents[a];
            let det = &dets[d];
            *label = AgentState {
                position: det.position,
                heading: det.heading,
                length: det.length,
                width: det.width,
                ..*label
            };
        }
        for (k, det) in dets.iter().enumerate().filter(|(k, _)| !det_used[*k]) {
            frame.agents.push(AgentState { id: AgentId(FALSE_POSITIVE_IDS + (f * 1000 + k) as u32), ..*det });
        }
    }
    out.provenance.transforms.push(format!("observed through detections (gate {gate_m} m)"));
    out
}

/// `scene` with every agent's position perturbed by isotropic Gaussian noise of `sigma_m` and
/// its heading by `sigma_m / 4` radians per metre (a box's orientation is about as uncertain
/// as its centre over a car length), independently per frame, from `seed`.
pub fn noisy_scene(scene: &Scene, sigma_m: f64, seed: u64) -> Scene {
    let mut out = scene.clone();
    if sigma_m <= 0.0 {
        return out;
    }
    let position = Normal::new(0.0, sigma_m).expect("finite sigma");
    let heading = Normal::new(0.0, sigma_m / 4.0).expect("finite sigma");
    // One stream per scene, so a scene's noise does not depend on which other scenes are loaded.
    let stream = scene.provenance.sequence.bytes().fold(0u64, |h, b| h.wrapping_mul(131).wrapping_add(b as u64));
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ stream);
    for frame in &mut out.frames {
        for a in &mut frame.agents {
            a.position += Vector2::new(position.sample(&mut rng), position.sample(&mut rng));
            a.heading = infer_sim::geometry::wrap_angle(a.heading + heading.sample(&mut rng));
        }
    }
    out.provenance.transforms.push(format!("position noise {sigma_m} m"));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point2;

    fn car(id: u32, x: f64, y: f64) -> AgentState {
        AgentState { width: 1.8, speed: Some(5.0), ..infer_sim::testing::car(id, x, y) }
    }

    fn scene(agents: Vec<AgentState>) -> Scene {
        infer_sim::testing::SceneBuilder::new("s").frame(agents).build()
    }

    #[test]
    fn detections_replace_labels_under_their_identities() {
        // Labels 1 and 2 close together, 3 missed; detections near 1 and 2 (the closer pair
        // wins), one false positive far away.
        let labels = scene(vec![car(1, 10.0, 0.0), car(2, 12.0, 0.0), car(3, 40.0, 0.0)]);
        let mut d1 = car(0, 10.5, 0.2);
        d1.length = 4.6;
        let dets = vec![vec![car(0, 11.8, 0.1), d1, car(0, 70.0, 5.0)]];
        let seen = detector_scene(&labels, &dets, 2.0);
        let f = &seen.frames[0];
        let one = f.agent(AgentId(1)).unwrap();
        assert_eq!((one.position, one.length, one.speed), (Point2::new(10.5, 0.2), 4.6, Some(5.0)));
        assert_eq!(f.agent(AgentId(2)).unwrap().position, Point2::new(11.8, 0.1));
        assert_eq!(f.agent(AgentId(3)).unwrap().position, Point2::new(40.0, 0.0), "missed: the tracker coasts");
        let fp: Vec<&AgentState> = f.agents.iter().filter(|a| a.id.0 >= FALSE_POSITIVE_IDS).collect();
        assert_eq!(fp.len(), 1);
        assert_eq!(fp[0].position, Point2::new(70.0, 5.0));
        assert_eq!(labels.frames[0].agents.len(), 3, "the labelled scene is untouched");
    }

    #[test]
    fn position_noise_has_the_asked_spread_and_repeats_for_a_seed() {
        let agents: Vec<AgentState> = (0..2000).map(|i| car(i, 0.0, 0.0)).collect();
        let s = scene(agents);
        let a = noisy_scene(&s, 0.5, 3);
        let b = noisy_scene(&s, 0.5, 3);
        assert_eq!(a, b);
        assert_ne!(a, noisy_scene(&s, 0.5, 4));
        let xs: Vec<f64> = a.frames[0].agents.iter().map(|a| a.position.x).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64).sqrt();
        assert!(mean.abs() < 0.05 && (sd - 0.5).abs() < 0.05, "mean {mean} sd {sd}");
        assert_eq!(noisy_scene(&s, 0.0, 3), s);
    }
}
