//! The error type of the simulation crate.

use std::path::PathBuf;

/// What can go wrong while reading scenarios, running SUMO or reading and writing shards. The
/// variants carry the offending file (and key) so a message always says where to look.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A scenario file does not parse, has an unknown key, a wrong type or a value out of range.
    #[error("{path}: {message}")]
    Scenario {
        /// The scenario file.
        path: PathBuf,
        /// What is wrong, naming the key.
        message: String,
    },
    /// SUMO is not installed where the harness looks for it.
    #[error("{0}")]
    SumoMissing(String),
    /// A SUMO tool or libsumo failed.
    #[error("SUMO: {0}")]
    Sumo(String),
    /// A file brought in by the user (a tracks table, a map, a scene) is malformed.
    #[error("{path}: {message}")]
    Input {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the line, column or key.
        message: String,
    },
    /// A shard or manifest is unreadable or inconsistent.
    #[error("{path}: {message}")]
    Shard {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// Result alias of the crate.
pub type Result<T, E = SimError> = std::result::Result<T, E>;

/// Attaches the path to an I/O error.
pub(crate) fn io_err(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> SimError {
    let path = path.into();
    move |source| SimError::Io { path, source }
}
