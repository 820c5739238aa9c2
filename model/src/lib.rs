//! The INFER networks in burn, their PyTorch-checkpoint import, training and decoding.
//!
//! Split as burn's examples: [`network`] (modules and their configs), [`data`] (episodes to
//! inputs and targets), [`training`], [`inference`] (the network as a
//! [`infer_eval::Predictor`]), plus [`checkpoint`] and [`import`].

pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod cpu;
pub mod data;
pub mod ensemble;
pub mod error;
pub mod export;
pub mod fused;
pub mod import;
pub mod inference;
pub mod network;
pub mod prior;
pub mod training;

pub use config::{Feedback, MapKind, ModelConfig, View};
pub use error::{ModelError, Result};
pub use inference::{Decoding, InferPredictor};
pub use network::{Architecture, ConvLstm, InferNet, InferNetConfig, LstmState, NetState, Upsampling};
pub use prior::PriorConfig;
pub use training::{AugmentConfig, Trainer, TrainingConfig, TrainingData};
