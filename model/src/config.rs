//! Configurations saved beside every checkpoint: what network, on which grids.

use burn::config::Config;

use infer_sim::GridSpec;

use crate::data::ChannelSet;
use crate::network::InferNetConfig;
use crate::prior::PriorConfig;

/// What the network's output map is, which decides how it is trained and decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MapKind {
    /// The paper: a likelihood map regressed onto the label Gaussian (MSE), decoded by the
    /// argmax of its bilinear upsampling to 0.25 m (the ADE suite does this under `paper`).
    Likelihood,
    /// Logits of a spatial softmax, trained by cross-entropy against the normalised label
    /// Gaussian (no empty-map optimum), decoded at the argmax refined below the cell size by a
    /// parabola through its neighbours (exact for a Gaussian, whose log is a parabola).
    Logits,
}

/// What the network's own previous output becomes when it is fed back as the next step's
/// target channel during the autoregressive rollout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Feedback {
    /// The paper: the raw map, min-max normalised to [0, 1] (a haze unlike the observed
    /// target channel whenever the map's background is uneven).
    MinMax,
    /// A clean target Gaussian at the map's decoded position: exactly what the observed
    /// frames' target channel looks like.
    Peak,
}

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
    /// Extra input channels beyond the paper: the constant-velocity prior and the observed
    /// track (None: the paper's network).
    pub prior: Option<PriorConfig>,
    /// What the output map is (None: [`MapKind::Likelihood`], the paper).
    pub map: Option<MapKind>,
    /// What the rollout feeds back (None: [`Feedback::MinMax`], the paper).
    pub feedback: Option<Feedback>,
    /// Logits maps: the predicted position is the spatial softmax's expected position (the
    /// soft-argmax, trained by its distance to the truth: [`crate::training::Loss::SoftArgmax`])
    /// instead of the refined peak (None: the peak).
    pub soft_argmax: Option<bool>,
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

    /// The output map's kind.
    pub fn map_kind(&self) -> MapKind {
        self.map.unwrap_or(MapKind::Likelihood)
    }

    /// Whether positions are the softmax's expected position (logits maps only).
    pub fn decodes_mean(&self) -> bool {
        self.map_kind() == MapKind::Logits && self.soft_argmax == Some(true)
    }

    /// What the rollout feeds back.
    pub fn feedback_kind(&self) -> Feedback {
        self.feedback.unwrap_or(Feedback::MinMax)
    }

    /// Channels the network reads: the grid channels, then the prior's.
    pub fn input_channels(&self) -> usize {
        self.channels.len() + self.prior.as_ref().map_or(0, PriorConfig::extra_channels)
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
        if self.input_channels() != self.net.in_channels {
            return Err(format!(
                "{} channels listed ({} grid, {} prior) but the network reads {}",
                self.input_channels(),
                self.channels.len(),
                self.input_channels() - self.channels.len(),
                self.net.in_channels
            ));
        }
        if let Some(p) = &self.prior {
            p.validate()?;
        }
        if self.soft_argmax == Some(true) && self.map_kind() != MapKind::Logits {
            return Err("soft_argmax decodes logits maps only (map: logits)".into());
        }
        if self.channels.0.first() != Some(&infer_sim::Channel::Target) {
            return Err("the channel list must start with the target".into());
        }
        Ok(())
    }
}
