//! Ensembles of trained networks: a folder holding `ensemble.json` and one checkpoint folder per
//! member (its own sub-folders, so the folder is whole when copied or committed).
//!
//! ```json
//! { "members": ["seed-0", "seed-1", "seed-2"], "mirror_average": true }
//! ```
//!
//! Its prediction is the members' average position at every step, each member's also averaged
//! with its prediction on the mirrored scene when `mirror_average` is set
//! ([`infer_eval::Averaged`]), then, with a `blend` key
//! (`{"baseline": "cv", "weights_per_s": [...], "fitted_on": "..."}`), pulled towards a
//! baseline's position by weights fitted on the members' validation tracks
//! ([`infer_eval::Blended`]). Every member must have been trained on the same data split with
//! the same held-out fold, so the ensemble has one fold it may be scored on.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::checkpoint;
use crate::config::{DataRecord, TrainingConfig};
use crate::error::{ModelError, Result};

// What makes a folder an ensemble is a question about model folders, answered where a
// checkpoint folder is read (which refuses an ensemble's by name).
pub use crate::checkpoint::{ENSEMBLE_FILE as FILE, is_ensemble};

/// The contents of `ensemble.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnsembleConfig {
    /// Member checkpoint folders, relative to the ensemble's folder and inside it.
    pub members: Vec<String>,
    /// Average each member with its own prediction on the mirrored scene.
    pub mirror_average: bool,
    /// The members' average blended with a baseline ([`infer_eval::Blended`]); none: the
    /// average alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub blend: Option<BlendConfig>,
}

/// A blend of the ensemble's positions with a baseline's, by weights fitted on validation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BlendConfig {
    /// The baseline's name as `infer eval --model` takes it (`cv`, `ctrv`, ...).
    pub baseline: String,
    /// The baseline's weight in each second ahead (the last one beyond), each in [0, 1].
    pub weights_per_s: Vec<f64>,
    /// Where the weights were fitted (the members' validation fold), for the record.
    pub fitted_on: String,
}

fn corrupt(path: &Path, message: String) -> ModelError {
    ModelError::Corrupt { path: path.into(), format: "ensemble JSON", message }
}

/// Reads and checks `ensemble.json` of `dir`: at least one member, each a sub-folder holding a
/// network checkpoint (not another ensemble), all trained on the same split and held-out fold
/// (their architectures and grids may differ). Returns the config and the members' folders.
pub fn load(dir: &Path) -> Result<(EnsembleConfig, Vec<PathBuf>)> {
    let (config, members) = read(dir)?;
    Ok((config, members.into_iter().map(|(d, _)| d).collect()))
}

/// [`load`], with each member's training config.
fn read(dir: &Path) -> Result<(EnsembleConfig, Vec<(PathBuf, TrainingConfig)>)> {
    let path = dir.join(FILE);
    let text = std::fs::read_to_string(&path).map_err(|source| ModelError::Io { path: path.clone(), source })?;
    let config: EnsembleConfig = serde_json::from_str(&text).map_err(|e| corrupt(&path, e.to_string()))?;
    let members = members(dir, &config, &path)?;
    Ok((config, members))
}

/// The members of `config` in `dir` with their training configs, checked (`path`: the file
/// errors name).
fn members(dir: &Path, config: &EnsembleConfig, path: &Path) -> Result<Vec<(PathBuf, TrainingConfig)>> {
    if config.members.is_empty() {
        return Err(corrupt(path, "key \"members\": an ensemble needs at least one member".into()));
    }
    if let Some(b) = &config.blend {
        infer_eval::ensemble::check_weights(&b.weights_per_s)
            .map_err(|e| corrupt(path, format!("key \"blend.weights_per_s\": {e}")))?;
    }
    let mut members: Vec<(PathBuf, TrainingConfig)> = Vec::with_capacity(config.members.len());
    for m in &config.members {
        let rel = Path::new(m);
        if rel.is_absolute() || rel.components().any(|c| !matches!(c, std::path::Component::Normal(_))) {
            return Err(corrupt(path, format!("member {m:?}: name a sub-folder of the ensemble's folder")));
        }
        let member = dir.join(rel);
        if is_ensemble(&member) {
            return Err(corrupt(path, format!("member {m:?} is itself an ensemble")));
        }
        let cfg = checkpoint::load_config(&member)?;
        if let Some((d0, c0)) = members.first()
            && let Some(why) = split_difference(c0.data.as_ref(), cfg.data.as_ref())
        {
            return Err(corrupt(
                path,
                format!("member {m:?} was trained on another split than {} ({why})", d0.display()),
            ));
        }
        members.push((member, cfg));
    }
    Ok(members)
}

/// What differs between two members' data records in what decides the fold they may be
/// scored on (`None`: nothing).
fn split_difference(a: Option<&DataRecord>, b: Option<&DataRecord>) -> Option<String> {
    let (a, b) = match (a, b) {
        (None, None) => return None,
        (Some(a), Some(b)) => (a, b),
        _ => return Some("one has no data record".into()),
    };
    let key = |d: &DataRecord| (d.dataset.clone(), d.folds, d.test_fold, d.split, d.fold_seed, d.filter);
    (key(a) != key(b)).then(|| {
        format!(
            "dataset {} / {}, folds {} / {}, held-out fold {:?} / {:?}, split {:?} / {:?}, fold seed {} / {}",
            a.dataset,
            b.dataset,
            a.folds,
            b.folds,
            a.test_fold,
            b.test_fold,
            a.split,
            b.split,
            a.fold_seed,
            b.fold_seed
        )
    })
}

/// The training config of an ensemble's first member: its data split is every member's
/// ([`load`] checks it), its architecture the one the ensemble is named by.
pub fn first_member_config(dir: &Path) -> Result<TrainingConfig> {
    let (_, members) = read(dir)?;
    Ok(members.into_iter().next().expect("checked: at least one member").1)
}

/// The files whose bytes define the network(s) of `dir`, a checkpoint folder or an ensemble:
/// what a cache of their results must key on.
pub fn defining_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let network = |d: &Path| [d.join("config.json"), d.join("model.bpk")];
    if !is_ensemble(dir) {
        return Ok(network(dir).to_vec());
    }
    let (_, members) = load(dir)?;
    Ok(std::iter::once(dir.join(FILE)).chain(members.iter().flat_map(|m| network(m))).collect())
}

/// Writes `ensemble.json` into `dir` (a temporary file renamed into place), after checking
/// its members as [`load`] will: they must already be there.
pub fn write(dir: &Path, config: &EnsembleConfig) -> Result<()> {
    let path = dir.join(FILE);
    members(dir, config, &path)?;
    let tmp = dir.join(format!("{FILE}.tmp"));
    let text = serde_json::to_string_pretty(config).expect("an ensemble config serialises") + "\n";
    std::fs::write(&tmp, text).map_err(|source| ModelError::Io { path: tmp.clone(), source })?;
    std::fs::rename(&tmp, &path).map_err(|source| ModelError::Io { path, source })
}

/// Makes an ensemble folder `out` of the network checkpoints `members`, copied into it as
/// `seed-S` (their training seeds; `member-I` when two share one). Written under a temporary
/// name and renamed into place; refuses an existing `out`.
pub fn create(
    out: &Path,
    members: &[PathBuf],
    mirror_average: bool,
    blend: Option<BlendConfig>,
) -> Result<EnsembleConfig> {
    if members.is_empty() {
        return Err(ModelError::Request("an ensemble needs at least one member checkpoint".into()));
    }
    if out.exists() {
        return Err(ModelError::Request(format!("{}: exists; name a new folder", out.display())));
    }
    let configs = members
        .iter()
        .map(|m| {
            if is_ensemble(m) {
                return Err(ModelError::Request(format!("{}: an ensemble, not a network checkpoint", m.display())));
            }
            // The weights load and match their config before they are copied.
            checkpoint::load_net(m, &burn::tensor::Device::flex()).map(|(c, _)| c)
        })
        .collect::<Result<Vec<_>>>()?;
    for (m, c) in members.iter().zip(&configs).skip(1) {
        if let Some(why) = split_difference(configs[0].data.as_ref(), c.data.as_ref()) {
            return Err(ModelError::Request(format!(
                "{}: trained on another split than {} ({why}); an ensemble's members share one held-out fold",
                m.display(),
                members[0].display()
            )));
        }
    }
    let seeds: Vec<u64> = configs.iter().map(|c| c.seed).collect();
    let distinct = seeds.iter().collect::<std::collections::BTreeSet<_>>().len() == seeds.len();
    let names: Vec<String> = (0..members.len())
        .map(|i| if distinct { format!("seed-{}", seeds[i]) } else { format!("member-{i}") })
        .collect();
    let tmp = out.with_extension("tmp");
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| ModelError::Io { path: p, source }
    };
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    for (m, name) in members.iter().zip(&names) {
        let dest = tmp.join(name);
        std::fs::create_dir_all(&dest).map_err(io(&dest))?;
        for file in ["config.json", "model.bpk", "progress.json", "MODEL_CARD.md"] {
            let src = m.join(file);
            if src.exists() {
                std::fs::copy(&src, dest.join(file)).map_err(io(&src))?;
            }
        }
    }
    let config = EnsembleConfig { members: names, mirror_average, blend };
    // The copy is checked as a reader will see it.
    if let Err(e) = write(&tmp, &config) {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, out).map_err(io(out))?;
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn committed(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../models").join(name)
    }

    #[test]
    fn an_ensemble_copies_its_members_and_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("e");
        let members = [committed("infer-skip-mean-position-kitti-64"), committed("infer-skip-cv-prior-kitti-64")];
        let blend = BlendConfig { baseline: "cv".into(), weights_per_s: vec![0.5, 0.25], fitted_on: "test".into() };
        let cfg = create(&out, &members, true, Some(blend.clone())).unwrap();
        assert_eq!(cfg.blend, Some(blend), "the blend is kept");
        // Both were trained with seed 0, so they are numbered, not named by seed.
        assert_eq!(cfg.members, vec!["member-0", "member-1"]);
        let (read, dirs) = load(&out).unwrap();
        assert_eq!(read, cfg);
        assert!(is_ensemble(&out) && !out.with_extension("tmp").exists());
        for (d, m) in dirs.iter().zip(&members) {
            assert_eq!(std::fs::read(d.join("model.bpk")).unwrap(), std::fs::read(m.join("model.bpk")).unwrap());
        }
        assert_eq!(defining_files(&out).unwrap().len(), 5, "ensemble.json and two files per member");
        let e = create(&out, &members, true, None).unwrap_err().to_string();
        assert!(e.contains("exists"), "{e}");
        let e = create(&dir.path().join("f"), std::slice::from_ref(&out), false, None).unwrap_err().to_string();
        assert!(e.contains("an ensemble, not a network checkpoint"), "{e}");
    }

    #[test]
    fn members_of_another_split_or_outside_the_folder_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        // A copy of a checkpoint that says it held out fold 3 (the seal covers the network and
        // the weights, not the data record, so it still loads).
        let other = dir.path().join("other");
        std::fs::create_dir(&other).unwrap();
        let src = committed("infer-skip-mean-position-kitti-64");
        std::fs::copy(src.join("model.bpk"), other.join("model.bpk")).unwrap();
        let mut cfg: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(src.join("config.json")).unwrap()).unwrap();
        cfg["data"]["test_fold"] = 3.into();
        std::fs::write(other.join("config.json"), cfg.to_string()).unwrap();
        let e = create(&dir.path().join("e"), &[src.clone(), other], false, None).unwrap_err().to_string();
        assert!(e.contains("another split") && e.contains("held-out fold Some(0) / Some(3)"), "{e}");
        assert!(!dir.path().join("e").exists() && !dir.path().join("e.tmp").exists());

        let e2 = dir.path().join("e2");
        std::fs::create_dir(&e2).unwrap();
        for (text, want) in [
            (r#"{"members": ["../other"], "mirror_average": false}"#, "name a sub-folder"),
            (r#"{"members": [], "mirror_average": false}"#, "at least one member"),
            (r#"{"members": ["a"], "mirror": false}"#, "unknown field `mirror`"),
            (
                r#"{"members": ["a"], "mirror_average": false, "blend": {"baseline": "cv", "weights_per_s": [1.5], "fitted_on": ""}}"#,
                "key \"blend.weights_per_s\"",
            ),
        ] {
            std::fs::write(e2.join(FILE), text).unwrap();
            let e = load(&e2).unwrap_err().to_string();
            assert!(e.contains("ensemble.json") && e.contains(want), "{e}");
        }
    }
}
