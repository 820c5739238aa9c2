//! Every committed model folder says what it trained on (`split.json`), and none trained on a
//! vehicle (trajectory split) or sequence (sequence split) it is validated or tested on.

use std::path::{Path, PathBuf};

use infer_experiment::training::{SPLIT_FILE, SplitRecord};

/// Model folders under `models/`, and the members of each ensemble.
fn model_folders() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let mut out = Vec::new();
    for entry in std::fs::read_dir(&root).unwrap() {
        let dir = entry.unwrap().path();
        if !dir.is_dir() {
            continue;
        }
        if infer_model::ensemble::is_ensemble(&dir) {
            out.extend(infer_model::ensemble::load(&dir).unwrap().1);
        }
        out.push(dir);
    }
    out.sort();
    out
}

#[test]
fn every_committed_model_records_a_clean_split() {
    let folders = model_folders();
    assert!(folders.len() >= 15, "{folders:?}");
    for dir in folders {
        let record = SplitRecord::read(&dir).unwrap_or_else(|e| panic!("{}: {e:#}", dir.display()));
        assert!(!record.train.is_empty() && !record.validation.is_empty(), "{}", dir.display());
        let leaks = record.leaks();
        assert!(
            leaks.is_empty(),
            "{}: {} training windows of held-out data: {:?}",
            dir.display(),
            leaks.len(),
            &leaks[..leaks.len().min(3)]
        );
        // The record is the one of the config's data selection.
        let cfg = infer_experiment::evaluation::network_config(&dir).unwrap();
        let data = cfg.data.unwrap();
        assert_eq!(
            (record.dataset.as_str(), record.split, record.test_fold, record.validation_fold),
            (data.dataset.as_str(), data.split, data.test_fold, data.val_fold),
            "{}",
            dir.join(SPLIT_FILE).display()
        );
    }
}
