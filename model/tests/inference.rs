//! Batched prediction: a batch of tracks (and an ensemble's members and mirror images) gives
//! exactly the predictions made one track at a time, which every score relies on.

use burn::tensor::Device;
use nalgebra::Point2;

use infer_eval::{Averaged, Episode, Predictor, Protocol, Query};
use infer_model::{
    Architecture, Decoding, Feedback, InferNetConfig, InferPredictor, MapKind, ModelConfig, PriorConfig,
};
use infer_sim::{AgentClass, AgentId, AgentState, Frame, Handedness, Pose2, Provenance, Scene};

/// Two cars passing a moving ego, one turning; tracks of two observed lengths and two scenes.
fn scenes() -> (Vec<Scene>, Vec<Episode>) {
    let car = |id: u32, x: f64, y: f64, heading: f64| AgentState {
        id: AgentId(id),
        class: AgentClass::Car,
        position: Point2::new(x, y),
        heading,
        length: 4.0,
        width: 2.0,
        speed: None,
    };
    let scenes: Vec<Scene> = (0..2)
        .map(|s| Scene {
            provenance: Provenance::new("t", format!("s{s}")),
            frame_rate: 10.0,
            handedness: Handedness::Right,
            frames: (0..16)
                .map(|f| {
                    let t = f as f64 / 10.0;
                    let turn = 0.3 * t;
                    Frame {
                        time: t,
                        ego: Pose2::new(2.0 * t, 0.5 * s as f64, 0.02 * f as f64),
                        agents: vec![
                            car(1, 6.0 + 6.0 * t, -3.0 + s as f64, 0.0),
                            car(2, 4.0 + 5.0 * turn.sin() * 4.0, 3.0 + 4.0 * (1.0 - turn.cos()), turn),
                        ],
                    }
                })
                .collect(),
            map: vec![],
        })
        .collect();
    let ep = |scene: usize, voi: u32, first_frame: usize, observed: usize| Episode {
        scene,
        sequence: format!("s{scene}"),
        voi: AgentId(voi),
        first_frame,
        observed,
        future: 8,
    };
    let eps = vec![ep(0, 1, 0, 4), ep(0, 2, 1, 4), ep(1, 1, 2, 3), ep(1, 2, 0, 4), ep(0, 1, 3, 3)];
    (scenes, eps)
}

/// An untrained network (random weights, so its maps differ from track to track) of `model`.
fn predictor(model: ModelConfig, seed: u64, rollouts: usize) -> InferPredictor {
    let net = model.net.init(seed, &Device::flex());
    let decoding = Decoding { rollouts, ..Decoding::for_model(&model) };
    InferPredictor::new(net, model, decoding, Device::flex())
}

fn paper_model() -> ModelConfig {
    ModelConfig::new(InferNetConfig::new(Architecture::InferSkip)).with_grid_size(32).with_resolution(1.0)
}

fn prior_model() -> ModelConfig {
    let net = InferNetConfig::new(Architecture::InferSkip).with_in_channels(7);
    ModelConfig::new(net)
        .with_grid_size(32)
        .with_resolution(1.0)
        .with_prior(Some(PriorConfig::new()))
        .with_map(Some(MapKind::Logits))
        .with_feedback(Some(Feedback::Peak))
}

fn one_at_a_time(p: &dyn Predictor, queries: &[Query]) -> Vec<infer_eval::Prediction> {
    queries.iter().map(|q| p.predict(q).unwrap()).collect()
}

fn batched(p: &dyn Predictor, queries: &[Query]) -> Vec<infer_eval::Prediction> {
    p.predict_batch(queries).into_iter().map(Result::unwrap).collect()
}

#[test]
fn a_batch_of_tracks_predicts_what_each_track_alone_does() {
    let (scenes, eps) = scenes();
    for protocol in [Protocol::Paper, Protocol::Strict] {
        let queries: Vec<Query> = eps.iter().map(|e| Query::new(&scenes[e.scene], e, protocol)).collect();
        for (model, rollouts) in [(paper_model(), 3), (prior_model(), 3), (prior_model(), 1)] {
            let p = predictor(model, 7, rollouts);
            let alone = one_at_a_time(&p, &queries);
            assert!(alone.iter().any(|a| a.trajectories.len() > 1) || rollouts == 1, "hypotheses are exercised");
            assert_eq!(batched(&p, &queries), alone, "{protocol:?}, {rollouts} rollouts");
        }
    }
}

#[test]
fn an_ensemble_with_mirror_images_batches_to_the_same_average() {
    let (scenes, eps) = scenes();
    let queries: Vec<Query> = eps.iter().map(|e| Query::new(&scenes[e.scene], e, Protocol::Paper)).collect();
    let members = || -> Vec<Box<dyn Predictor>> {
        (0..2).map(|seed| Box::new(predictor(prior_model(), seed, 1)) as Box<dyn Predictor>).collect()
    };
    let ensemble = Averaged::new(members(), true);
    assert!(ensemble.batch_size() > 1, "the ensemble batches its members' rows");
    let alone = one_at_a_time(&ensemble, &queries);
    assert_eq!(batched(&ensemble, &queries), alone);
    // Without mirror images as well.
    let plain = Averaged::new(members(), false);
    assert_ne!(one_at_a_time(&plain, &queries), alone, "mirror images change the average");
    assert_eq!(batched(&plain, &queries), one_at_a_time(&plain, &queries));
}
