//! `infer check transfer`: the CI gate for handedness and frame-rate shifts, on the real folder.

mod common;

use common::*;

#[test]
fn constant_velocity_passes_the_mirror_gate_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("check.json");
    let o = infer(&[
        "check",
        "transfer",
        "--kitti-root",
        KITTI,
        "--model",
        "cv",
        "--train-domain",
        "rht",
        "--test-domain",
        "lht",
        "--max-ratio",
        "1.0",
        "--max-gap-m",
        "0.0",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}{}", stdout(&o), stderr(&o));
    assert!(stdout(&o).contains("PASS"), "{}", stdout(&o));
    let check: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    let rows = check["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    // Constant velocity is mirror-invariant: identical ADE on both handednesses.
    assert!(rows.iter().all(|r| r["reference_ade"] == r["shifted_ade"]));
}

#[test]
fn a_bound_exceeded_at_any_horizon_exits_1_with_the_reason() {
    let o = infer(&[
        "check",
        "transfer",
        "--kitti-root",
        KITTI,
        "--model",
        "markov",
        "--train-domain",
        "10hz",
        "--test-domain",
        "5hz",
        "--max-ratio",
        "1.0",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}{}", stdout(&o), stderr(&o));
    assert!(stdout(&o).contains("FAIL: at 1 s ADE is"), "{}", stdout(&o));
}

#[test]
fn unusable_requests_are_errors_not_verdicts() {
    for (args, msg) in [
        (vec!["--model", "cv", "--test-domain", "0hz", "--max-ratio", "1"], "not a domain"),
        (vec!["--model", "cv"], "give a bound"),
        (vec!["--model", "nope", "--max-ratio", "1"], "neither a baseline"),
        (vec!["--model", "cv", "--test-domain", "sideways", "--max-ratio", "1"], "not a domain"),
        // A NaN bound passed every model; 0 or a negative one failed as if measured.
        (vec!["--model", "cv", "--test-domain", "5hz", "--max-ratio", "nan"], "finite number above 0"),
        (vec!["--model", "cv", "--test-domain", "5hz", "--max-gap-m", "nan"], "finite number of metres"),
        (vec!["--model", "cv", "--test-domain", "5hz", "--max-ratio", "0"], "finite number above 0"),
        (vec!["--model", "cv", "--test-domain", "5hz", "--max-ratio=-1"], "finite number above 0"),
    ] {
        let mut a = vec!["check", "transfer", "--kitti-root", KITTI];
        a.extend(args);
        let o = infer(&a);
        assert_eq!(o.status.code(), Some(2), "{a:?}");
        assert!(stderr(&o).contains(msg), "{a:?}: {}", stderr(&o));
    }
}

/// The bounds `.ci/run` gates the committed learned model with.
const CI_GATE: [&str; 4] = ["--max-ratio", "1.15", "--max-gap-m", "0.08"];

#[test]
fn the_ci_gate_passes_the_learned_model_and_fails_a_right_hand_biased_one() {
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/models/infer-skip-mean-position-kitti-64");
    let gate = |m: &str| {
        let mut a = vec!["check", "transfer", "--kitti-root", KITTI, "--model", m, "--only-fold", "0"];
        a.extend_from_slice(&["--train-domain", "rht", "--test-domain", "lht"]);
        a.extend_from_slice(&CI_GATE);
        infer(&a)
    };
    let o = gate(model);
    assert_eq!(o.status.code(), Some(0), "{}{}", stdout(&o), stderr(&o));
    // A model with right-hand habits: the network's right-hand predictions, replayed on the
    // left-hand (mirrored) scenes. The gate must fail it, with the reason.
    let dir = tempfile::tempdir().unwrap();
    let habits = dir.path().join("right-hand-habits.json");
    let o = infer(
        &["eval", "--kitti-root", KITTI, "--model", model, "--only-fold", "0", "--save-predictions"]
            .into_iter()
            .chain([habits.to_str().unwrap()])
            .collect::<Vec<_>>(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = gate(habits.to_str().unwrap());
    assert_eq!(o.status.code(), Some(1), "{}{}", stdout(&o), stderr(&o));
    assert!(stdout(&o).contains("FAIL: at 1 s ADE is"), "{}", stdout(&o));
}
