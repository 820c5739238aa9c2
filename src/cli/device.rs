//! `--device`: which burn backend runs the networks.

use clap::ValueEnum;

/// A compute device.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceArg {
    /// burn's pure-Rust CPU backend (always available).
    Flex,
    /// NVIDIA GPU through CUDA (build with `--features cuda`).
    Cuda,
    /// Any GPU through wgpu (build with `--features wgpu`).
    Wgpu,
}

impl DeviceArg {
    /// The burn device, or an error saying how to build for it.
    pub fn device(self) -> anyhow::Result<burn::tensor::Device> {
        match self {
            DeviceArg::Flex => Ok(burn::tensor::Device::flex()),
            #[cfg(feature = "cuda")]
            DeviceArg::Cuda => Ok(burn::tensor::Device::cuda(0)),
            #[cfg(feature = "wgpu")]
            DeviceArg::Wgpu => Ok(burn::tensor::Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[allow(unreachable_patterns)]
            other => anyhow::bail!(
                "--device {other:?} is not in this build: rebuild with `cargo build --release --features {}`",
                format!("{other:?}").to_lowercase()
            ),
        }
    }
}
