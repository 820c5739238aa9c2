//! `infer import-weights`: official weights in, a checkpoint every command reads out.

mod common;

use common::*;

#[test]
fn official_weights_import_as_a_checkpoint_that_eval_scores() {
    let dir = tempfile::tempdir().unwrap();
    let weights = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/parity/infer_skip_64x64_3frames.safetensors");
    let out = dir.path().join("official");
    let out_s = out.to_str().unwrap();
    let args = ["import-weights", weights, "--out", out_s, "--grid-size", "64", "--resolution", "2"];
    let o = infer(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("imported infer-skip (5 input channels"), "{}", stdout(&o));
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["model"]["net"]["architecture"], "InferSkip");
    assert!(cfg["checkpoint_seal"].is_string());
    let o = infer(&[
        "eval",
        "--kitti-root",
        KITTI,
        "--predictor",
        "infer-skip",
        "--checkpoint",
        out_s,
        "--only-fold",
        "0",
        "-k",
        "1",
        "--rollouts",
        "1",
        "--bootstrap",
        "10",
    ]);
    assert!(o.status.success() && stdout(&o).contains("ADE top-1"), "{}", stderr(&o));
    // An existing folder is never overwritten; a file that is not official weights says so.
    let o = infer(&args);
    assert!(o.status.code() == Some(2) && stderr(&o).contains("exists"), "{}", stderr(&o));
    let junk = dir.path().join("junk.safetensors");
    std::fs::write(&junk, b"junk").unwrap();
    let o = infer(&["import-weights", junk.to_str().unwrap(), "--out", dir.path().join("j").to_str().unwrap()]);
    assert!(o.status.code() == Some(2) && stderr(&o).contains("junk.safetensors"), "{}", stderr(&o));
    assert!(!dir.path().join("j").exists());
}
