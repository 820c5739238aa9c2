//! The INFER networks in burn, their PyTorch-checkpoint import, training and decoding.

pub mod error;
pub mod import;
pub mod network;

pub use network::{Architecture, ConvLstm, InferNet, InferNetConfig, LstmState, NetState};
