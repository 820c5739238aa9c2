//! `infer train` and `infer eval --checkpoint` end to end on a generated KITTI-layout folder.

mod common;

use common::*;

#[test]
fn train_then_score_the_held_out_fold_with_the_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let root = write_fixture(&dir.path().join("kitti"), 70);
    let root = root.to_str().unwrap();
    let out = dir.path().join("run");
    let out_s = out.to_str().unwrap();
    // One network (the default recipe trains seven and ensembles them).
    let small = ["--grid-size", "32", "--resolution", "4", "--folds", "4", "--seeds", "1"];
    let mut args = vec![
        "train",
        "--kitti-root",
        root,
        "--out",
        out_s,
        "--epochs",
        "2",
        "--curriculum-epochs",
        "1",
        "--batch-size",
        "2",
        "--val-fold",
        "1",
        "--test-fold",
        "0",
    ];
    args.extend_from_slice(&small);
    let o = infer(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("done: 2 epochs"), "{}", stdout(&o));
    // The default recipe trains on windows every 2 s of each run of the two training vehicles.
    assert!(stderr(&o).contains("windows of 2 vehicles"), "{}", stderr(&o));
    for f in ["best/config.json", "best/model.bpk", "last/optim.bpk", "last/progress.json"] {
        assert!(out.join(f).exists(), "{f}");
    }
    // Resuming a finished run trains nothing more.
    let o = infer(&["train", "--kitti-root", root, "--out", out_s, "--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("done: 2 epochs"), "{}", stdout(&o));
    // Training again into the finished run is refused; --force starts over.
    let before = std::fs::read(out.join("best/model.bpk")).unwrap();
    let o = infer(&args);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("already holds a training run") && stderr(&o).contains("--force"), "{}", stderr(&o));
    assert_eq!(std::fs::read(out.join("best/model.bpk")).unwrap(), before, "the refused run left the checkpoint alone");
    let mut forced = args.clone();
    forced.push("--force");
    let o = infer(&forced);
    assert!(o.status.success() && stdout(&o).contains("done: 2 epochs"), "{}", stderr(&o));
    assert!(std::fs::read(out.join("best/model.bpk")).unwrap() == before, "the same seed writes the same bytes");
    // A finished 1-epoch run extended by `--resume --epochs 2` is the 2-epoch run, byte for byte.
    let short = dir.path().join("short");
    let mut one = args.clone();
    (one[4], one[6]) = (short.to_str().unwrap(), "1");
    let o = infer(&one);
    assert!(o.status.success() && stdout(&o).contains("done: 1 epoch,"), "{}", stderr(&o));
    let short_s = short.to_str().unwrap();
    let o = infer(&["train", "--kitti-root", root, "--out", short_s, "--resume", "--epochs", "2"]);
    assert!(o.status.success() && stdout(&o).contains("done: 2 epochs"), "{}{}", stdout(&o), stderr(&o));
    // (Equal weights after the second epoch mean the Adam moments carried over too; the optimiser
    // file itself lists its tensors in hash-map order.)
    for f in ["last/model.bpk", "best/model.bpk"] {
        assert!(std::fs::read(short.join(f)).unwrap() == std::fs::read(out.join(f)).unwrap(), "{f} differs");
    }
    let o = infer(&["train", "--kitti-root", root, "--out", short_s, "--resume", "--epochs", "1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("has already finished 2 epochs"), "{}", stderr(&o));
    // Data-parallel over two replicas: the batch is split and the run finishes (the model
    // crate's tests show it equals one device up to rounding).
    let split = dir.path().join("split");
    let mut two = args.clone();
    two[4] = split.to_str().unwrap();
    two.extend(["--devices", "2"]);
    let o = infer(&two);
    assert!(o.status.success() && stdout(&o).contains("done: 2 epochs"), "{}", stderr(&o));
    assert!(stderr(&o).contains("batch 2 split over 2 flex devices"), "{}", stderr(&o));

    // Fine-tuning keeps the checkpoint's network: a model flag that disagrees with it is refused
    // (before any training), while --prior-gain, which leaves the weights' shapes alone, is taken.
    let best_s = out.join("best");
    let best_s = best_s.to_str().unwrap();
    let tuned = dir.path().join("tuned");
    let tuned_s = tuned.to_str().unwrap();
    let mut ft = vec!["train", "--kitti-root", root, "--out", tuned_s, "--init", best_s, "--epochs", "1"];
    ft.extend_from_slice(&["--batch-size", "2", "--val-fold", "1", "--test-fold", "0", "--folds", "4"]);
    let mut conflicting = ft.clone();
    conflicting.extend(["--drop", "road"]);
    let o = infer(&conflicting);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--drop differs from the --init checkpoint"), "{}", stderr(&o));
    assert!(!tuned.exists(), "a refused fine-tune leaves no run behind");
    let mut fused = ft.clone();
    fused.extend(["--prior-gain", "0.5"]);
    let o = infer(&fused);
    assert!(o.status.success() && stdout(&o).contains("done: 1 epoch,"), "{}", stderr(&o));
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tuned.join("best/config.json")).unwrap()).unwrap();
    assert_eq!(cfg["model"]["prior"]["residual_gain"], 0.5, "{cfg}");

    // Requests that would train nothing or sample with an impossible probability are refused.
    for (flag, value, message) in [
        ("--epochs", "0", "--epochs must be at least 1"),
        ("--mirror-prob", "1.5", "--mirror-prob must be a probability in [0, 1], got 1.5"),
        ("--channel-dropout", "2", "--channel-dropout must be a probability in [0, 1], got 2"),
        ("--data-weight", "0", "--data-weight must be a positive number of uses per epoch, got 0"),
    ] {
        let bad = dir.path().join("bad");
        let o = infer(&["train", "--kitti-root", root, "--out", bad.to_str().unwrap(), flag, value]);
        assert_eq!(o.status.code(), Some(2), "{flag} {value}: {}", stderr(&o));
        assert!(stderr(&o).contains(message), "{}", stderr(&o));
        assert!(!bad.exists(), "a refused run leaves nothing behind");
    }

    let best = out.join("best");
    let json = dir.path().join("r.json");
    for protocol in ["paper", "strict"] {
        let o = infer(&[
            "eval",
            "--kitti-root",
            root,
            "--predictor",
            "infer-skip",
            "--checkpoint",
            best.to_str().unwrap(),
            "--folds",
            "4",
            "--only-fold",
            "0",
            "--rollouts",
            "3",
            "--protocol",
            protocol,
            "--bootstrap",
            "10",
            "--json",
            json.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(r["predictor"], "infer-skip");
        assert_eq!(r["n_tracks"], 1);
        assert!(r["dataset"].as_str().unwrap().contains("fold 0 only"));
        assert!(r["horizons"][0]["ade"]["mean"].as_f64().unwrap().is_finite());
    }
    // The wrong network name for a checkpoint, and a checkpoint given to a baseline, are refused.
    let o = infer(&[
        "eval",
        "--kitti-root",
        root,
        "--predictor",
        "infer",
        "--checkpoint",
        best.to_str().unwrap(),
        "--folds",
        "4",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("holds infer-skip, not infer"), "{}", stderr(&o));
    let o = infer(&["eval", "--kitti-root", root, "--predictor", "cv", "--checkpoint", best.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let o = infer(&["eval", "--kitti-root", root, "--predictor", "infer-skip", "--folds", "4"]);
    assert!(stderr(&o).contains("networks need --checkpoint"), "{}", stderr(&o));
    // `--model DIR` (the spelling of compare and check) reads the architecture from the
    // checkpoint and prints the same table as the long form.
    let table = |model: &[&str]| {
        let mut a = vec!["eval", "--kitti-root", root, "--folds", "4", "--only-fold", "0", "--bootstrap", "10"];
        a.extend_from_slice(model);
        let o = infer(&a);
        assert!(o.status.success(), "{}", stderr(&o));
        stdout(&o)
    };
    let best_s = best.to_str().unwrap();
    assert_eq!(table(&["--model", best_s]), table(&["--predictor", "infer-skip", "--checkpoint", best_s]));
}

#[test]
fn a_mixed_dataset_trains_beside_kitti_with_its_weight_and_resumes_from_the_config() {
    let dir = tempfile::tempdir().unwrap();
    let root = write_fixture(&dir.path().join("kitti"), 70);
    let root = root.to_str().unwrap();
    // A user's right-hand recordings, imported as a dataset folder; at 5 Hz beside KITTI's 10,
    // so batches must each keep to one frame rate (their tracks step together).
    let synth = dir.path().join("recorded");
    let fixtures = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/import");
    let csv = std::fs::read_to_string(format!("{fixtures}/right-hand.csv")).unwrap();
    let every_other_frame: Vec<&str> = csv
        .lines()
        .enumerate()
        .filter(|(i, l)| {
            *i == 0 || (l.split(',').nth(1).unwrap().parse::<f64>().unwrap() * 10.0).round() as i64 % 2 == 0
        })
        .map(|(_, l)| l)
        .collect();
    let at_5hz = dir.path().join("right-hand-5hz.csv");
    std::fs::write(&at_5hz, every_other_frame.join("\n") + "\n").unwrap();
    let o = infer(&[
        "data",
        "import",
        "--format",
        "tracks-csv",
        at_5hz.to_str().unwrap(),
        "--frame-rate",
        "5",
        "--handedness",
        "right",
        "--out",
        synth.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.path().join("run");
    let mix = format!("{}:0.5", synth.display());
    let base =
        ["train", "--kitti-root", root, "--out", out.to_str().unwrap(), "--grid-size", "32", "--resolution", "4"];
    let rest =
        ["--folds", "4", "--batch-size", "2", "--epochs", "1", "--val-fold", "1", "--test-fold", "0", "--seeds", "1"];
    let o = infer(&[&base[..], &rest[..], &["--mix", &mix]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains(", weight 0.5)") && stderr(&o).contains("  + "), "{}", stderr(&o));
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("last/config.json")).unwrap()).unwrap();
    let m = &cfg["data"]["mix"][0];
    assert_eq!((m["path"].as_str(), m["weight"].as_f64()), (synth.to_str(), Some(0.5)), "{cfg}");
    let mixed = m["train_tracks"].as_u64().unwrap();
    assert!(mixed > 0, "{cfg}");
    assert!(cfg["data"]["train_tracks"].as_u64().unwrap() > mixed, "the KITTI windows and the mixed ones");
    // A resumed run reloads its mix from the config; naming one again is refused.
    let resume = ["train", "--kitti-root", root, "--out", out.to_str().unwrap(), "--resume", "--epochs", "2"];
    let o = infer(&resume);
    assert!(o.status.success() && stdout(&o).contains("done: 2 epochs"), "{}", stderr(&o));
    assert!(stderr(&o).contains(&format!("  + {mixed} of ")), "{}", stderr(&o));
    let o = infer(&[&resume[..], &["--mix", &mix]].concat());
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--resume takes its mix from the run's config.json"), "{}", stderr(&o));
    // A weight that is no number of uses is refused before anything is written.
    let bad = dir.path().join("bad");
    let o = infer(&[
        "train",
        "--kitti-root",
        root,
        "--out",
        bad.to_str().unwrap(),
        "--mix",
        &format!("{}:-1", synth.display()),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("the weight must be a positive number"), "{}", stderr(&o));
}

#[test]
fn several_seeds_train_into_one_ensemble_that_scores_as_one_model() {
    let dir = tempfile::tempdir().unwrap();
    let root = write_fixture(&dir.path().join("kitti"), 70);
    let root = root.to_str().unwrap();
    let out = dir.path().join("ens");
    let out_s = out.to_str().unwrap();
    let args = [
        "train",
        "--kitti-root",
        root,
        "--out",
        out_s,
        "--grid-size",
        "32",
        "--resolution",
        "4",
        "--folds",
        "4",
        "--batch-size",
        "2",
        "--epochs",
        "1",
        "--val-fold",
        "1",
        "--test-fold",
        "0",
        "--seed",
        "5",
        "--seeds",
        "2",
        "--mirror-average",
        "true",
        "--jobs",
        "2",
    ];
    let o = infer(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("ensemble of 2 networks") && stdout(&o).contains("mirror image"), "{}", stdout(&o));
    let e: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("ensemble.json")).unwrap()).unwrap();
    assert_eq!(
        (&e["members"], &e["mirror_average"]),
        (&serde_json::json!(["seed-5/best", "seed-6/best"]), &true.into())
    );
    // The recipe blends the ensemble with constant velocity, fitted on the validation fold.
    assert_eq!(e["blend"]["baseline"], "cv");
    assert!(e["blend"]["fitted_on"].as_str().unwrap().starts_with("validation fold 1"), "{e}");
    assert!(stdout(&o).contains("blend fitted on") && stdout(&o).contains("blended with cv"), "{}", stdout(&o));
    let seed = |s: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(out.join(s).join("best/config.json")).unwrap()).unwrap()
    };
    assert_eq!((seed("seed-5")["seed"].as_u64(), seed("seed-6")["seed"].as_u64()), (Some(5), Some(6)));
    // Each network is the run `--seed S` alone would have trained, byte for byte (two trained
    // at once included).
    let single = dir.path().join("single");
    let mut one = args[..args.len() - 8].to_vec();
    one[4] = single.to_str().unwrap();
    one.extend(["--seed", "6", "--seeds", "1"]);
    let o = infer(&one);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(single.join("best/model.bpk")).unwrap(),
        std::fs::read(out.join("seed-6/best/model.bpk")).unwrap()
    );
    // The ensemble is scored on the fold its networks were trained without, like one of them.
    let o = infer(&["eval", "--kitti-root", root, "--folds", "4", "--only-fold", "0", "--model", out_s]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("infer-skipx2+mirror"), "{}", stdout(&o));
    // Resuming the finished ensemble trains nothing; training into it again is refused.
    let o = infer(&[&args[..], &["--resume"]].concat());
    assert!(o.status.success() && stdout(&o).contains("ensemble of 2 networks"), "{}", stderr(&o));
    assert_eq!(stdout(&o).matches("done: 1 epoch").count(), 2, "{}", stdout(&o));
    assert!(stdout(&o).contains("seed-5: done"), "each line names its network: {}", stdout(&o));
    let o = infer(&args);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("already holds an ensemble"), "{}", stderr(&o));
    // A misspelt blend is refused before anything trains; one network has no ensemble to blend.
    let o = infer(&[&args[..], &["--force", "--blend", "cvv"]].concat());
    assert!(o.status.code() == Some(2) && stderr(&o).contains("--blend \"cvv\""), "{}", stderr(&o));
    assert!(out.join("seed-5/best/model.bpk").exists(), "nothing was deleted or trained");
    let o = infer(&[&one[..], &["--blend", "cv", "--force"]].concat());
    assert!(o.status.code() == Some(2) && stderr(&o).contains("infer ensemble --blend cv"), "{}", stderr(&o));
}
