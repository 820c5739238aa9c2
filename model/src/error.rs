//! The error type of the model crate.

use std::path::PathBuf;

/// What can go wrong loading weights, checkpoints and configs, or training.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a valid safetensors / burnpack / JSON file (truncated or corrupt).
    #[error("{path}: corrupt or truncated {format} file: {message}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Which format was expected.
        format: &'static str,
        /// The parser's message.
        message: String,
    },
    /// A tensor the network needs is not in the file.
    #[error("{path}: no tensor named '{name}' (a checkpoint of another architecture?)")]
    Missing {
        /// The file.
        path: PathBuf,
        /// The parameter name.
        name: String,
    },
    /// A checkpoint's weights and config.json do not belong together.
    #[error(
        "{path}: not the weights its config.json was saved with ({message}); refusing to score a network its config does not describe"
    )]
    Unpaired {
        /// The weights file.
        path: PathBuf,
        /// What differs.
        message: String,
    },
    /// A checkpoint's config.json has no seal, so nothing ties it to its weights.
    #[error(
        "{path}: no checkpoint_seal, so its grids and network cannot be checked against its weights (an edited grid shows in no weight shape); refusing to score it. If this config.json is the one the weights were trained with, `infer seal` seals it"
    )]
    Unsealed {
        /// The config file.
        path: PathBuf,
    },
    /// A tensor has the wrong shape or type for this network.
    #[error("{path}: tensor '{name}' is {found}, this network needs {expected}")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// The parameter name.
        name: String,
        /// What the network needs.
        expected: String,
        /// What the file holds.
        found: String,
    },
    /// The training loss stopped being a finite number (too high a learning rate, usually).
    #[error(
        "training diverged: loss {loss} at epoch {epoch}, batch {batch} (optimiser step {step}); stopped before saving it (last/ holds the latest finite checkpoint); try a lower learning rate"
    )]
    Diverged {
        /// The epoch (from 0).
        epoch: usize,
        /// The batch within the epoch (from 0).
        batch: usize,
        /// The optimiser step, counted over the run (from 1).
        step: usize,
        /// The loss it reached.
        loss: f64,
    },
    /// Anything else that makes a request impossible.
    #[error("{0}")]
    Request(String),
    /// An error of the evaluation crate (data loading, episodes).
    #[error(transparent)]
    Eval(#[from] infer_eval::EvalError),
}

/// Result with [`ModelError`].
pub type Result<T, E = ModelError> = std::result::Result<T, E>;
