//! Configurations saved beside every checkpoint: what network, on which grids.

use burn::config::Config;

use infer_sim::GridSpec;

use crate::data::ChannelSet;
use crate::network::InferNetConfig;

/// A network together with the grids it reads: enough to rebuild a predictor from a checkpoint.
#[derive(Config, Debug, PartialEq)]
pub struct ModelConfig {
    /// The network.
    pub net: InferNetConfig,
    /// Cells per side of the input grid (divisible by 8; 256 in the paper, 128 for CPU runs).
    #[config(default = 128)]
    pub grid_size: usize,
    /// Metres per cell (0.5 in the paper at 256; 1.0 at 128 covers the same 128 m x 128 m).
    #[config(default = 1.0)]
    pub resolution: f64,
    /// Channels read, target first.
    #[config(default = "ChannelSet::all()")]
    pub channels: ChannelSet,
    /// Standard deviation of the target / label Gaussian, metres (the rasteriser's default is
    /// 1 m; coarse grids want about one cell so the blob is more than a single pixel).
    #[config(default = 1.0)]
    pub target_sigma: f64,
}

impl ModelConfig {
    /// The input grid.
    pub fn grid(&self) -> GridSpec {
        GridSpec::square(self.grid_size, self.resolution)
    }

    /// The rasteriser of this model's inputs and labels.
    pub fn rasterizer(&self) -> infer_sim::Rasterizer {
        let mut r = infer_sim::Rasterizer::new(self.grid());
        r.params.target_sigma = self.target_sigma;
        r
    }

    /// Checks what `init` cannot: grid divisible by 8, channel count matching the network.
    pub fn validate(&self) -> Result<(), String> {
        if self.grid_size == 0 || !self.grid_size.is_multiple_of(8) {
            return Err(format!("grid_size {} must be a positive multiple of 8 (three 2x2 poolings)", self.grid_size));
        }
        if self.resolution.is_nan() || self.resolution <= 0.0 {
            return Err(format!("resolution {} must be positive", self.resolution));
        }
        if self.target_sigma.is_nan() || self.target_sigma <= 0.0 {
            return Err(format!("target_sigma {} must be positive", self.target_sigma));
        }
        if self.channels.len() != self.net.in_channels {
            return Err(format!(
                "{} channels listed but the network reads {}",
                self.channels.len(),
                self.net.in_channels
            ));
        }
        if self.channels.0.first() != Some(&infer_sim::Channel::Target) {
            return Err("the channel list must start with the target".into());
        }
        Ok(())
    }
}
