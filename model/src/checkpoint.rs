//! Checkpoints: a folder with `config.json` (the full training configuration), `model.bpk`
//! (burn's burnpack record of the weights), and, for training checkpoints, `optim.bpk` (Adam's
//! moments) and `progress.json` (where training stands). Folders are written under a
//! temporary name and renamed into place, so an interrupted save never leaves a half
//! checkpoint behind.

use std::path::{Path, PathBuf};

use burn::config::Config;
use burn::module::Module;
use burn::store::RecordError;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::config::TrainingConfig;
use crate::error::{ModelError, Result};
use crate::network::InferNet;

/// The file that makes a folder an ensemble (`crate::ensemble`) rather than one network.
pub const ENSEMBLE_FILE: &str = "ensemble.json";

/// Whether `dir` is an ensemble folder.
pub fn is_ensemble(dir: &Path) -> bool {
    dir.join(ENSEMBLE_FILE).is_file()
}

/// One epoch's record in `progress.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    /// Epoch index (0-based).
    pub epoch: usize,
    /// Mean training loss.
    pub train_loss: f64,
    /// Validation top-1 ADE per horizon (metres), empty without validation data.
    pub val_ade: Vec<f64>,
    /// Wall-clock seconds of the epoch.
    pub seconds: f64,
}

/// Where a training run stands.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// The epoch to run next.
    pub epoch: usize,
    /// The batch of that epoch to run next.
    pub batch: usize,
    /// Optimiser steps taken so far.
    pub steps: usize,
    /// Finished epochs.
    pub history: Vec<EpochRecord>,
    /// Epoch of the best model so far: lowest validation ADE at the longest horizon, or the
    /// latest epoch when there is no validation data.
    pub best_epoch: Option<usize>,
    /// That model's validation ADE at the longest horizon.
    pub best_val_ade: Option<f64>,
    /// Sum of the training losses of the current epoch's finished batches, so an epoch resumed
    /// halfway reports the mean over all its batches (absent in older files: 0).
    #[serde(default)]
    pub epoch_loss_sum: f64,
    /// How many batches that sum holds.
    #[serde(default)]
    pub epoch_loss_batches: usize,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ModelError + '_ {
    move |source| ModelError::Io { path: path.into(), source }
}

fn record_error(path: &Path, e: RecordError) -> ModelError {
    match e {
        RecordError::Io(m) => ModelError::Corrupt { path: path.into(), format: "burnpack", message: m },
        RecordError::Validation(m) => ModelError::Mismatch {
            path: path.into(),
            name: "weights".into(),
            expected: "the shapes of the network in config.json".into(),
            found: m,
        },
    }
}

/// Writes a checkpoint folder atomically.
pub fn save(
    dir: &Path,
    config: &TrainingConfig,
    net: &InferNet,
    optim: Option<&burn::optim::ModuleOptimizer>,
    progress: Option<&Progress>,
) -> Result<()> {
    let tmp = dir.with_extension("tmp");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    let model = tmp.join("model.bpk");
    net.clone().save_file(&model).map_err(|e| record_error(&model, e))?;
    let weights = std::fs::read(&model).map_err(io(&model))?;
    let mut config = config.clone();
    config.checkpoint_seal = Some(seal(&config, &weights));
    let cfg = tmp.join("config.json");
    config.save(&cfg).map_err(io(&cfg))?;
    if let Some(o) = optim {
        let p = tmp.join("optim.bpk");
        o.save(&p).map_err(|e| record_error(&p, e))?;
    }
    if let Some(p) = progress {
        let path = tmp.join("progress.json");
        std::fs::write(&path, serde_json::to_string_pretty(p).expect("progress serialises")).map_err(io(&path))?;
    }
    let old = dir.with_extension("old");
    if dir.exists() {
        std::fs::rename(dir, &old).map_err(io(dir))?;
    }
    std::fs::rename(&tmp, dir).map_err(io(dir))?;
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(io(&old))?;
    }
    Ok(())
}

/// Optional model settings added after the first sealed checkpoints, by their JSON names
/// (unique within the model config).
const LATER_SETTINGS: [&str; 2] = ["offset_head", "view"];

/// SHA-256 of the weights file's bytes and the JSON of the network and grids they were saved with.
fn seal(config: &TrainingConfig, weights: &[u8]) -> String {
    let mut model = serde_json::to_string(&config.model).expect("a model config serialises");
    // Settings added after checkpoints were first sealed are left out while unset, so that the
    // seals of the checkpoints made before them still hold (burn's configs write None as null;
    // the compact form writes each, after the other optional settings of its struct, so).
    for later in LATER_SETTINGS {
        model = model.replacen(&format!(r#","{later}":null"#), "", 1);
    }
    let model = model.into_bytes();
    infer_sim::synth::shard::sha256_hex(&[weights, &model].concat())
}

/// Reads `config.json` of a checkpoint folder.
pub fn load_config(dir: &Path) -> Result<TrainingConfig> {
    let path = dir.join("config.json");
    if !path.exists() && is_ensemble(dir) {
        return Err(ModelError::Request(format!(
            "{} is an ensemble ({}), not one network: this needs one of its members (its sub-folders)",
            dir.display(),
            ENSEMBLE_FILE
        )));
    }
    let text = std::fs::read_to_string(&path).map_err(io(&path))?;
    let config: TrainingConfig = serde_json::from_str(&text).map_err(|e| ModelError::Corrupt {
        path: path.clone(),
        format: "config JSON",
        message: e.to_string(),
    })?;
    config.model.validate().map_err(|m| ModelError::Corrupt { path, format: "config JSON", message: m })?;
    Ok(config)
}

/// Loads the network of a checkpoint folder (on `device`), checking it against its config.
pub fn load_net(dir: &Path, device: &Device) -> Result<(TrainingConfig, InferNet)> {
    let config = load_config(dir)?;
    let model = dir.join("model.bpk");
    if !model.exists() {
        return Err(ModelError::Io { path: model, source: std::io::Error::from(std::io::ErrorKind::NotFound) });
    }
    let net = config.model.net.init(0, device).try_load_file(&model).map_err(|e| record_error(&model, e))?;
    // After the shape check (which names the tensor that differs): what shapes cannot show.
    // A config without a seal is refused too: a deleted seal must not switch the check off.
    let Some(expected) = &config.checkpoint_seal else {
        return Err(ModelError::Unsealed { path: dir.join("config.json") });
    };
    let weights = std::fs::read(&model).map_err(io(&model))?;
    if seal(&config, &weights) != *expected {
        return Err(ModelError::Unpaired {
            path: model,
            message: "checkpoint_seal differs: weights from another checkpoint, or the network or grids in \
                      config.json edited"
                .into(),
        });
    }
    Ok((config, net))
}

/// Seals a checkpoint folder saved without a seal (before seals existed): checks that its
/// weights load into the network its `config.json` describes, then writes the seal into it
/// (a temporary file renamed into place). Only for a config known to be the one the weights
/// were trained with: sealing an edited config would certify the edit. A sealed folder is
/// left as it is. Returns whether it sealed.
pub fn seal_unsealed(dir: &Path, device: &Device) -> Result<bool> {
    let mut config = load_config(dir)?;
    if config.checkpoint_seal.is_some() {
        return Ok(false);
    }
    let model = dir.join("model.bpk");
    config.model.net.init(0, device).try_load_file(&model).map_err(|e| record_error(&model, e))?;
    let weights = std::fs::read(&model).map_err(io(&model))?;
    config.checkpoint_seal = Some(seal(&config, &weights));
    let (path, tmp) = (dir.join("config.json"), dir.join(".config.json.tmp"));
    config.save(&tmp).map_err(io(&tmp))?;
    std::fs::rename(&tmp, &path).map_err(io(&path))?;
    Ok(true)
}

/// Reads the progress of a training checkpoint (epochs finished, their losses and times).
pub fn load_progress(dir: &Path) -> Result<Progress> {
    let path = dir.join("progress.json");
    let text = std::fs::read_to_string(&path).map_err(io(&path))?;
    serde_json::from_str(&text).map_err(|e| ModelError::Corrupt {
        path,
        format: "progress JSON",
        message: e.to_string(),
    })
}

/// Loads the optimiser state and progress of a training checkpoint.
pub fn load_training_state(
    dir: &Path,
    optim: burn::optim::ModuleOptimizer,
) -> Result<(burn::optim::ModuleOptimizer, Progress)> {
    let p = dir.join("optim.bpk");
    let optim = optim.load(&p).map_err(|e| record_error(&p, e))?;
    Ok((optim, load_progress(dir)?))
}

/// The conventional sub-folders of a training output folder.
pub fn last(out: &Path) -> PathBuf {
    out.join("last")
}

/// Where the best model (by validation ADE) of a run is kept.
pub fn best(out: &Path) -> PathBuf {
    out.join("best")
}
