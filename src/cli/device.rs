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
            other => {
                let name = other.name();
                anyhow::bail!(
                    "--device {name} is not in this build: rebuild with `cargo build --release --features {name}`"
                )
            }
        }
    }
}

impl DeviceArg {
    /// Its name on the command line (`flex`, `cuda`, `wgpu`).
    pub fn name(self) -> &'static str {
        match self {
            DeviceArg::Flex => "flex",
            DeviceArg::Cuda => "cuda",
            DeviceArg::Wgpu => "wgpu",
        }
    }

    /// `n` devices of this kind for data-parallel training: GPUs 0..n-1 (cuda, or wgpu's
    /// discrete GPUs), or `n` replicas sharing the one CPU device (flex has a single device, so
    /// that splits the work without speeding it up: it is there to check the wiring).
    pub fn devices(self, n: usize) -> anyhow::Result<Vec<burn::tensor::Device>> {
        anyhow::ensure!(n >= 1, "--devices must be at least 1");
        match self {
            DeviceArg::Flex => (0..n).map(|_| self.device()).collect(),
            #[cfg(feature = "cuda")]
            DeviceArg::Cuda => Ok((0..n).map(burn::tensor::Device::cuda).collect()),
            #[cfg(feature = "wgpu")]
            DeviceArg::Wgpu => {
                Ok((0..n).map(|i| burn::tensor::Device::wgpu(burn::tensor::DeviceKind::DiscreteGpu(i))).collect())
            }
            #[allow(unreachable_patterns)]
            _ => self.device().map(|d| vec![d]),
        }
    }
}
