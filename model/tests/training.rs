//! Training end to end on tiny synthetic scenes: it learns, it resumes exactly, it fine-tunes
//! with a frozen encoder, and bad checkpoints say what is wrong.

use std::path::Path;

use burn::module::Module;
use burn::tensor::Device;
use nalgebra::Point2;

use infer_eval::{Episode, Protocol};
use infer_model::checkpoint::{self, Progress};
use infer_model::training::Event;
use infer_model::{Architecture, InferNetConfig, ModelConfig, Trainer, TrainingConfig, TrainingData};
use infer_sim::{AgentClass, AgentId, AgentState, Frame, Handedness, Pose2, Provenance, Scene};

/// Cars driving straight ahead of a static ego at different speeds and lateral offsets.
fn scenes() -> (Vec<Scene>, Vec<Episode>) {
    let mut scenes = Vec::new();
    let mut eps = Vec::new();
    for i in 0..4 {
        let speed = 4.0 + 2.0 * i as f64;
        let lateral = -6.0 + 4.0 * i as f64;
        scenes.push(Scene {
            provenance: Provenance::new("t", format!("s{i}")),
            frame_rate: 10.0,
            handedness: Handedness::Right,
            frames: (0..14)
                .map(|f| Frame {
                    time: f as f64 / 10.0,
                    ego: Pose2::new(0.0, 0.0, 0.0),
                    agents: vec![AgentState {
                        id: AgentId(1),
                        class: AgentClass::Car,
                        position: Point2::new(8.0 + speed * f as f64 / 10.0, lateral),
                        heading: 0.0,
                        length: 4.0,
                        width: 2.0,
                        speed: Some(speed),
                    }],
                })
                .collect(),
            map: vec![],
        });
        eps.push(Episode {
            scene: i,
            sequence: format!("s{i}"),
            voi: AgentId(1),
            first_frame: 0,
            observed: 4,
            future: 10,
        });
    }
    (scenes, eps)
}

fn config(arch: Architecture, epochs: usize) -> TrainingConfig {
    let model = ModelConfig::new(InferNetConfig::new(arch)).with_grid_size(32).with_resolution(1.0);
    TrainingConfig::new(model)
        .with_epochs(epochs)
        .with_curriculum_epochs(1)
        .with_batch_size(2)
        .with_learning_rate(3e-3)
        .with_checkpoint_every(1)
        .with_protocol(Protocol::Paper)
}

fn weights(dir: &Path) -> Vec<f32> {
    let (_, net) = checkpoint::load_net(dir, &Device::flex()).unwrap();
    let mut v = Vec::new();
    struct Collect<'a>(&'a mut Vec<f32>);
    impl burn::module::ModuleVisitor for Collect<'_> {
        fn visit_float<const D: usize>(&mut self, p: &burn::module::Param<burn::tensor::Tensor<D>>) {
            self.0.extend(p.val().into_data().try_to_vec::<f32>().unwrap());
        }
    }
    net.visit(&mut Collect(&mut v));
    v
}

#[test]
fn training_lowers_the_loss_and_writes_checkpoints() {
    let (scenes, eps) = scenes();
    let dir = tempfile::tempdir().unwrap();
    let data = TrainingData { scenes: &scenes, train: eps.clone(), val: eps[..2].to_vec() };
    let mut t = Trainer::new(config(Architecture::InferSkip, 6), None, &Device::flex()).unwrap();
    let mut losses = Vec::new();
    let progress = t
        .run(&data, dir.path(), &mut |e| {
            if let Event::Epoch(r) = e {
                losses.push(r.train_loss);
            }
        })
        .unwrap();
    assert_eq!(progress.history.len(), 6);
    assert!(losses[5] < 0.7 * losses[0], "{losses:?}");
    assert_eq!(progress.history[0].val_ade.len(), 1, "one horizon (1 s) fits a 10-step future");
    for f in ["config.json", "model.bpk", "optim.bpk", "progress.json"] {
        assert!(dir.path().join("last").join(f).exists(), "{f}");
    }
    assert!(dir.path().join("best/model.bpk").exists());
    assert!(!dir.path().join("last.tmp").exists());
}

/// Runs `cfg` into `dir`, interrupted at the first checkpoint after the first batch of `epoch`,
/// and returns the trainer resumed from there.
fn interrupted(cfg: TrainingConfig, data: &TrainingData, dir: &Path, epoch: usize) -> Trainer {
    let mut t = Trainer::new(cfg, None, &Device::flex()).unwrap();
    let mut stop = false;
    let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        t.run(data, dir, &mut |e| {
            if let Event::Saved(p) = &e
                && stop
                && p.ends_with("last")
            {
                panic!("simulated interruption");
            }
            if let Event::Batch { epoch: at, batch: 0, .. } = e
                && at == epoch
            {
                stop = true;
            }
        })
    }));
    Trainer::resume(&dir.join("last"), &Device::flex()).unwrap()
}

#[test]
fn a_resumed_run_matches_an_uninterrupted_one() {
    let (scenes, eps) = scenes();
    let data = TrainingData { scenes: &scenes, train: eps, val: vec![] };
    let full = tempfile::tempdir().unwrap();
    Trainer::new(config(Architecture::Infer, 3), None, &Device::flex())
        .unwrap()
        .run(&data, full.path(), &mut |_| {})
        .unwrap();
    // Interrupt after the first batch of epoch 1: run with an event hook that stops there.
    let part = tempfile::tempdir().unwrap();
    let mut resumed = interrupted(config(Architecture::Infer, 3), &data, part.path(), 1);
    assert_eq!((resumed.progress.epoch, resumed.progress.batch), (1, 1));
    let resumed_progress = resumed.run(&data, part.path(), &mut |_| {}).unwrap();
    assert_eq!(weights(&full.path().join("last")), weights(&part.path().join("last")));
    // The epoch cut in two reports the mean loss over all its batches, as the uninterrupted run.
    let full_progress = Trainer::resume(&full.path().join("last"), &Device::flex()).unwrap().progress;
    let losses = |p: &Progress| p.history.iter().map(|r| r.train_loss).collect::<Vec<_>>();
    assert_eq!(losses(&full_progress), losses(&resumed_progress));
}

#[test]
fn fine_tuning_with_a_frozen_encoder_keeps_the_encoder() {
    let (scenes, eps) = scenes();
    let data = TrainingData { scenes: &scenes, train: eps, val: vec![] };
    let base = tempfile::tempdir().unwrap();
    Trainer::new(config(Architecture::InferSkip, 1), None, &Device::flex())
        .unwrap()
        .run(&data, base.path(), &mut |_| {})
        .unwrap();
    let tuned = tempfile::tempdir().unwrap();
    let cfg = config(Architecture::InferSkip, 1).with_freeze_encoder(true).with_seed(5);
    Trainer::new(cfg, Some(&base.path().join("last")), &Device::flex())
        .unwrap()
        .run(&data, tuned.path(), &mut |_| {})
        .unwrap();
    let (a, b) = (weights(&base.path().join("last")), weights(&tuned.path().join("last")));
    // Parameters are visited in declaration order: conv1, conv2, conv3 first.
    let encoder = (16 * 5 * 9 + 16) + (32 * 16 * 9 + 32) + (64 * 32 * 9 + 64);
    assert_eq!(a[..encoder], b[..encoder]);
    assert_ne!(a[encoder..], b[encoder..]);
    // A checkpoint of another architecture is refused for --init.
    let err =
        Trainer::new(config(Architecture::Infer, 1), Some(&base.path().join("last")), &Device::flex()).err().unwrap();
    assert!(err.to_string().contains("differ from this run's"), "{err}");
}

#[test]
fn broken_checkpoints_say_which_file_and_what() {
    let (scenes, eps) = scenes();
    let data = TrainingData { scenes: &scenes, train: eps, val: vec![] };
    let dir = tempfile::tempdir().unwrap();
    Trainer::new(config(Architecture::InferSkip, 1), None, &Device::flex())
        .unwrap()
        .run(&data, dir.path(), &mut |_| {})
        .unwrap();
    let last = dir.path().join("last");
    let dev = Device::flex();
    // Truncated weights.
    let model = last.join("model.bpk");
    let bytes = std::fs::read(&model).unwrap();
    std::fs::write(&model, &bytes[..bytes.len() / 2]).unwrap();
    let err = checkpoint::load_net(&last, &dev).err().unwrap().to_string();
    assert!(err.contains("model.bpk") && err.contains("corrupt or truncated burnpack"), "{err}");
    std::fs::write(&model, &bytes).unwrap();
    // Weights of another architecture than config.json says.
    let cfg_path = last.join("config.json");
    let cfg = std::fs::read_to_string(&cfg_path).unwrap();
    std::fs::write(&cfg_path, cfg.replace("InferSkip", "Infer")).unwrap();
    let err = checkpoint::load_net(&last, &dev).err().unwrap().to_string();
    assert!(err.contains("model.bpk") && err.contains("shapes of the network in config.json"), "{err}");
    // A sealed config edited after training (a grid the weights were not trained on, which
    // no shape check can see), or weights from another checkpoint: refused.
    std::fs::write(&cfg_path, cfg.replace("\"grid_size\": 32", "\"grid_size\": 64")).unwrap();
    let err = checkpoint::load_net(&last, &dev).err().unwrap().to_string();
    assert!(err.contains("model.bpk") && err.contains("not the weights its config.json was saved with"), "{err}");
    // The same edit with the seal deleted: refused as unsealed, not scored with the wrong grid.
    let mut unsealed: serde_json::Value =
        serde_json::from_str(&cfg.replace("\"grid_size\": 32", "\"grid_size\": 64")).unwrap();
    unsealed.as_object_mut().unwrap().remove("checkpoint_seal");
    std::fs::write(&cfg_path, serde_json::to_string_pretty(&unsealed).unwrap()).unwrap();
    let err = checkpoint::load_net(&last, &dev).err().unwrap().to_string();
    assert!(err.contains("config.json") && err.contains("no checkpoint_seal"), "{err}");
    // Sealing is explicit (it trusts the config it is given: no shape shows a grid edit).
    let mut original: serde_json::Value = serde_json::from_str(&cfg).unwrap();
    original.as_object_mut().unwrap().remove("checkpoint_seal");
    std::fs::write(&cfg_path, serde_json::to_string_pretty(&original).unwrap()).unwrap();
    assert!(checkpoint::seal_unsealed(&last, &dev).unwrap());
    assert!(checkpoint::load_net(&last, &dev).is_ok(), "sealed again, it loads");
    assert!(!checkpoint::seal_unsealed(&last, &dev).unwrap(), "a sealed checkpoint is left as it is");
    std::fs::write(&cfg_path, &cfg).unwrap();
    assert!(checkpoint::load_net(&last, &dev).is_ok(), "the untouched checkpoint loads");
    // One weight changed (the last byte is inside the last tensor's data).
    let mut changed = bytes.clone();
    *changed.last_mut().unwrap() ^= 0x10;
    std::fs::write(&model, &changed).unwrap();
    let err = checkpoint::load_net(&last, &dev).err().unwrap().to_string();
    assert!(err.contains("not the weights its config.json was saved with"), "{err}");
    std::fs::write(&model, &bytes).unwrap();
    // A corrupt config.
    std::fs::write(&cfg_path, "{ not json").unwrap();
    let err = checkpoint::load_net(&last, &dev).err().unwrap().to_string();
    assert!(err.contains("config.json: corrupt or truncated config JSON"), "{err}");
}

/// Trains `cfg` into `dir`; returns the trainer and each epoch's training loss.
fn epoch_losses(cfg: TrainingConfig, data: &TrainingData, dir: &Path) -> (Trainer, Vec<f64>) {
    let mut t = Trainer::new(cfg, None, &Device::flex()).unwrap();
    let mut losses = Vec::new();
    t.run(data, dir, &mut |e| {
        if let Event::Epoch(r) = e {
            losses.push(r.train_loss);
        }
    })
    .unwrap();
    (t, losses)
}

/// The `cv-prior` recipe's settings on the tiny grids.
fn prior_config(epochs: usize) -> TrainingConfig {
    use infer_model::training::Loss;
    use infer_model::{Feedback, MapKind, PriorConfig};
    let net = InferNetConfig::new(Architecture::InferSkip).with_in_channels(7).with_zero_classifier(Some(true));
    let model = ModelConfig::new(net)
        .with_grid_size(32)
        .with_resolution(1.0)
        .with_prior(Some(PriorConfig::new()))
        .with_map(Some(MapKind::Logits))
        .with_feedback(Some(Feedback::Peak));
    let mut cfg = config(Architecture::InferSkip, epochs);
    cfg.model = model;
    cfg.with_loss(Some(Loss::SoftmaxCe)).with_adam_epsilon(Some(1e-8)).with_warmup_steps(Some(2))
}

#[test]
fn the_cv_prior_network_starts_at_constant_velocity_and_learns() {
    use infer_eval::baselines::ConstantVelocity;
    use infer_eval::{Predictor, Query};
    let (scenes, eps) = scenes();
    let data = TrainingData { scenes: &scenes, train: eps.clone(), val: eps[..2].to_vec() };
    // Before any update, the zero classifier leaves the prior residual alone: the network's
    // refined peaks are constant velocity's positions.
    let t = Trainer::new(prior_config(1), None, &Device::flex()).unwrap();
    let p = infer_model::InferPredictor::new(
        t.net.valid(),
        t.config.model.clone(),
        infer_model::Decoding { rollouts: 1, ..infer_model::Decoding::for_model(&t.config.model) },
        Device::flex(),
    );
    for ep in &eps {
        let q = Query::new(&scenes[ep.scene], ep, Protocol::Paper);
        let net = p.predict(&q).unwrap();
        assert!(net.heatmaps.is_none(), "logits maps are decoded by the predictor, not re-decoded by the suite");
        let cv = ConstantVelocity::default().predict(&q).unwrap();
        for (a, b) in net.trajectories[0].iter().zip(&cv.trajectories[0]) {
            assert!((a - b).norm() < 0.1, "{a} vs {b}");
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let (t, losses) = epoch_losses(prior_config(4), &data, dir.path());
    assert!(losses.iter().all(|l| l.is_finite() && *l >= 0.0), "a KL divergence: {losses:?}");
    assert!(losses[3] < losses[0], "{losses:?}");
    let saved = checkpoint::load_config(&dir.path().join("best")).unwrap();
    assert_eq!(saved.model, t.config.model, "the prior, map kind and feedback are saved with the weights");
}

#[test]
fn a_resumed_cv_prior_run_matches_an_uninterrupted_one() {
    let (scenes, eps) = scenes();
    let data = TrainingData { scenes: &scenes, train: eps, val: vec![] };
    let full = tempfile::tempdir().unwrap();
    Trainer::new(prior_config(3), None, &Device::flex()).unwrap().run(&data, full.path(), &mut |_| {}).unwrap();
    let part = tempfile::tempdir().unwrap();
    let mut resumed = interrupted(prior_config(3), &data, part.path(), 2);
    resumed.run(&data, part.path(), &mut |_| {}).unwrap();
    assert_eq!(weights(&full.path().join("last")), weights(&part.path().join("last")));
}

#[test]
fn a_soft_argmax_network_starts_at_constant_velocity_and_learns() {
    use infer_eval::baselines::ConstantVelocity;
    use infer_eval::{Predictor, Query};
    use infer_model::training::Loss;
    let (scenes, eps) = scenes();
    let data = TrainingData { scenes: &scenes, train: eps.clone(), val: eps[..2].to_vec() };
    let cfg = |epochs| {
        let mut c = prior_config(epochs).with_loss(Some(Loss::SoftArgmax { ce_weight: 0.1 }));
        c.model.soft_argmax = Some(true);
        c
    };
    // The residual alone: its softmax's mean is constant velocity's position.
    let t = Trainer::new(cfg(1), None, &Device::flex()).unwrap();
    let decoding = infer_model::Decoding { rollouts: 1, ..infer_model::Decoding::for_model(&t.config.model) };
    assert!(decoding.mean);
    let p = infer_model::InferPredictor::new(t.net.valid(), t.config.model.clone(), decoding, Device::flex());
    for ep in &eps {
        let q = Query::new(&scenes[ep.scene], ep, Protocol::Paper);
        let (net, cv) = (p.predict(&q).unwrap(), ConstantVelocity::default().predict(&q).unwrap());
        for (a, b) in net.trajectories[0].iter().zip(&cv.trajectories[0]) {
            assert!((a - b).norm() < 0.1, "{a} vs {b}");
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let (_, losses) = epoch_losses(cfg(4), &data, dir.path());
    assert!(losses.iter().all(|l| l.is_finite() && *l >= 0.0) && losses[3] < losses[0], "{losses:?}");
    // A soft-argmax loss on a network that decodes its peak is refused.
    let err = Trainer::new(prior_config(1).with_loss(Some(Loss::SoftArgmax { ce_weight: 0.1 })), None, &Device::flex())
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("decoded by their mean"), "{err}");
}

#[test]
fn an_offset_head_starts_at_constant_velocity_off_the_grid_too_and_learns() {
    use infer_eval::baselines::ConstantVelocity;
    use infer_eval::{Predictor, Query};
    use infer_model::training::Loss;
    // The cars accelerate, so constant velocity errs and the head has something to learn.
    let (mut scenes, eps) = scenes();
    for frame in scenes.iter_mut().flat_map(|s| s.frames.iter_mut()) {
        let t = frame.time;
        frame.agents[0].position.x += 1.5 * t * t;
    }
    let data = TrainingData { scenes: &scenes, train: eps.clone(), val: eps[..2].to_vec() };
    // No log-prior and the official classifier init: the map alone is not constant velocity,
    // so matching it below is the head's doing.
    let cfg = |epochs| {
        let mut c = prior_config(epochs).with_loss(Some(Loss::SoftArgmax { ce_weight: 0.1 }));
        c.model.soft_argmax = Some(true);
        c.model.prior.as_mut().unwrap().residual_gain = 0.0;
        c.model.net.zero_classifier = None;
        c.model.net.offset_head = Some(true);
        c
    };
    let predictor = |t: &Trainer| {
        let decoding = infer_model::Decoding { rollouts: 1, ..infer_model::Decoding::for_model(&t.config.model) };
        infer_model::InferPredictor::new(t.net.valid(), t.config.model.clone(), decoding, Device::flex())
    };
    // In either view: positions regressed in a view centred on the target go back to the
    // scoring frames as those in the ego's view do.
    for view in [infer_model::View::Ego, infer_model::View::Target] {
        let mut c = cfg(1);
        c.model.view = Some(view);
        let p = predictor(&Trainer::new(c, None, &Device::flex()).unwrap());
        for protocol in [Protocol::Paper, Protocol::Strict] {
            for ep in &eps {
                let q = Query::new(&scenes[ep.scene], ep, protocol);
                let (net, cv) = (p.predict(&q).unwrap(), ConstantVelocity::default().predict(&q).unwrap());
                for (a, b) in net.trajectories[0].iter().zip(&cv.trajectories[0]) {
                    assert!((a - b).norm() < 1e-3, "{view:?}, {protocol:?}: {a} vs {b}");
                }
            }
        }
    }
    // Under strict on a grid of 10 m the cars leave it: the head still follows them.
    let mut small = cfg(1);
    small.model.grid_size = 8;
    small.model.resolution = 1.25;
    let t8 = Trainer::new(small, None, &Device::flex()).unwrap();
    let (p8, ep) = (predictor(&t8), &eps[3]);
    let q = Query::new(&scenes[ep.scene], ep, Protocol::Strict);
    let (net, cv) = (p8.predict(&q).unwrap(), ConstantVelocity::default().predict(&q).unwrap());
    let last = cv.trajectories[0].last().unwrap();
    assert!(last.x > 10.0, "the car is off the grid by the last step: {last}");
    assert!((net.trajectories[0].last().unwrap() - last).norm() < 1e-3);
    // Training moves the head off constant velocity and lowers the loss.
    let dir = tempfile::tempdir().unwrap();
    let (t, losses) = epoch_losses(cfg(4), &data, dir.path());
    assert!(losses.iter().all(|l| l.is_finite() && *l >= 0.0) && losses[3] < losses[0], "{losses:?}");
    let q = Query::new(&scenes[eps[0].scene], &eps[0], Protocol::Paper);
    let trained = predictor(&t).predict(&q).unwrap();
    let cv = ConstantVelocity::default().predict(&q).unwrap();
    let moved =
        trained.trajectories[0].iter().zip(&cv.trajectories[0]).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
    assert!(moved > 1e-2, "the head moved {moved} m off constant velocity");
    // The head is saved with the network and loads with it.
    let (saved, net) = checkpoint::load_net(&dir.path().join("last"), &Device::flex()).unwrap();
    assert!(saved.model.net.has_offset_head());
    let decoding = infer_model::Decoding { rollouts: 1, ..infer_model::Decoding::for_model(&saved.model) };
    let loaded = infer_model::InferPredictor::new(net, saved.model, decoding, Device::flex());
    assert_eq!(loaded.predict(&q).unwrap(), trained);
    // A head without the prior channels it anchors on is refused.
    let mut bare = cfg(1);
    bare.model.prior = None;
    bare.model.net.in_channels = 5;
    let err = Trainer::new(bare, None, &Device::flex()).err().unwrap().to_string();
    assert!(err.contains("offset head needs the prior channels"), "{err}");
}

#[test]
fn a_loss_that_does_not_fit_the_map_kind_is_refused() {
    use infer_model::training::Loss;
    let cfg = prior_config(1).with_loss(Some(Loss::Mse { label_scale: 1.0 }));
    let err = Trainer::new(cfg, None, &Device::flex()).err().unwrap().to_string();
    // Named as config.json spells it, not as Rust's debug format.
    assert!(err.contains("does not train logits maps") && !err.contains("Mse {"), "{err}");
}

#[test]
fn validation_is_described_with_the_runs_own_filter() {
    use infer_eval::EpisodeFilter;
    use infer_model::training::DataRecord;
    let (scenes, eps) = scenes();
    let record = |filter| DataRecord {
        dataset: "t".into(),
        filter,
        folds: 2,
        val_fold: Some(1),
        test_fold: Some(0),
        split: infer_eval::SplitKind::Trajectories,
        fold_seed: 0,
        train_fraction: 1.0,
        train_filter: None,
        window_stride_s: None,
        train_tracks: 0,
        val_tracks: 0,
        weight: 1.0,
        mix: Vec::new(),
    };
    let short = EpisodeFilter { observed_s: 0.4, future_s: 1.0, min_total_s: 1.4 };
    for filter in [short, EpisodeFilter::LOOSE] {
        let cfg = config(Architecture::InferSkip, 1).with_data(Some(record(filter)));
        let trainer = Trainer::new(cfg, None, &Device::flex()).unwrap();
        let report = trainer.validation_report(&scenes, &eps).unwrap();
        assert_eq!(report.filter, filter, "validation used to say `loose` whatever the run selected");
    }
}

/// Data parallelism: a batch split over two replicas (here both on the one CPU device, which is
/// all the flex backend has) trains the same network as one device with the same batch, up to
/// float rounding, on the plain and the most involved recipe (cv prior, fed-back peaks,
/// soft-argmax loss, warm-up); a last batch smaller than the replica count runs unsplit.
#[test]
fn a_batch_split_over_replicas_trains_like_one_device() {
    use infer_model::training::Loss;
    let (scenes, eps) = scenes();
    let data = TrainingData { scenes: &scenes, train: eps, val: vec![] };
    let soft_argmax = || {
        let mut c = prior_config(2).with_loss(Some(Loss::SoftArgmax { ce_weight: 0.1 }));
        c.model.soft_argmax = Some(true);
        // Adam divides by the root of the squared gradient: a parameter whose true gradient is
        // zero (the zero-initialised classifier under the prior) steps by about ±lr on rounding
        // noise alone, which would hide real differences; a large epsilon keeps steps
        // proportional to the gradient.
        c.with_curriculum_epochs(0).with_batch_size(3).with_adam_epsilon(Some(1.0))
    };
    for (name, cfg) in
        [("plain", config(Architecture::InferSkip, 2).with_batch_size(3)), ("soft-argmax", soft_argmax())]
    {
        let (one, two) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let single =
            Trainer::new(cfg.clone(), None, &Device::flex()).unwrap().run(&data, one.path(), &mut |_| {}).unwrap();
        let mut split = Trainer::new(cfg, None, &Device::flex()).unwrap().with_replicas(vec![Device::flex()]);
        assert_eq!(split.parallelism(), 2);
        let parallel = split.run(&data, two.path(), &mut |_| {}).unwrap();
        let (a, b) = (weights(&one.path().join("last")), weights(&two.path().join("last")));
        let scale = a.iter().map(|v| v.abs()).fold(0.0f32, f32::max);
        let worst = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        assert!(worst <= 1e-4 * scale.max(1.0), "{name}: weights differ by up to {worst} (largest {scale})");
        assert_ne!(single.history[0].train_loss, single.history[1].train_loss, "{name}: it trained");
        for (x, y) in single.history.iter().zip(&parallel.history) {
            assert!(
                (x.train_loss - y.train_loss).abs() <= 1e-4 * x.train_loss.abs().max(1.0),
                "{name}: {x:?} vs {y:?}"
            );
        }
    }
}

#[test]
fn a_learning_rate_or_clip_that_is_not_a_positive_number_is_refused() {
    for lr in [f64::NAN, -1e-3, 0.0, f64::INFINITY] {
        let cfg = config(Architecture::InferSkip, 1).with_learning_rate(lr);
        let err = Trainer::new(cfg, None, &Device::flex()).err().expect("refused").to_string();
        assert!(err.contains("learning_rate") && err.contains("must be finite and > 0"), "{lr}: {err}");
    }
    let cfg = config(Architecture::InferSkip, 1).with_grad_clip(f64::NAN);
    assert!(Trainer::new(cfg, None, &Device::flex()).err().unwrap().to_string().contains("grad_clip"));
    let cfg = config(Architecture::InferSkip, 1).with_safety_weight(-1.0);
    assert!(Trainer::new(cfg, None, &Device::flex()).err().unwrap().to_string().contains("safety_weight"));
}

#[test]
fn a_run_whose_loss_stops_being_finite_stops_and_says_where() {
    let (scenes, eps) = scenes();
    let dir = tempfile::tempdir().unwrap();
    let data = TrainingData { scenes: &scenes, train: eps.clone(), val: eps[..2].to_vec() };
    // A rate so high the first update throws the weights to ~1e30 and the next loss overflows.
    let cfg = config(Architecture::InferSkip, 2).with_learning_rate(1e30);
    let mut t = Trainer::new(cfg, None, &Device::flex()).unwrap();
    let err = t.run(&data, dir.path(), &mut |_| {}).expect_err("a diverged run is an error");
    let message = err.to_string();
    assert!(matches!(err, infer_model::ModelError::Diverged { .. }), "{message}");
    assert!(message.contains("epoch 0") && message.contains("lower learning rate"), "{message}");
    // Nothing non-finite was saved: whatever `last/` holds loads.
    if dir.path().join("last/config.json").exists() {
        checkpoint::load_net(&dir.path().join("last"), &Device::flex()).unwrap();
    }
    assert!(!dir.path().join("best").exists(), "no epoch finished, so no best checkpoint");
}
