//! From episodes to network inputs and training targets, through the shared rasteriser.
//!
//! Inputs come from an [`infer_eval::Query`] so that training and evaluation read the grids
//! the same way and a predictor sees only what its protocol allows:
//!
//! * observed step `i`: the full grid of observed frame `i` (target = the ground-truth
//!   Gaussian), in the protocol's input view;
//! * future step `k >= 1` (autoregressive): the network's previous output, min-max normalised,
//!   as the target channel; other vehicles frozen at the last observed frame (the pixels of
//!   its grid, as the official code); road, lane and obstacles from
//!   [`Query::future_static_grid`] (the future frame's own layers under `paper`, the last
//!   observed frame's under `strict`).
//!
//! Step `s` of an episode predicts frame `s + 1`; its label is that frame's Gaussian in the
//! frame's scoring view.

use infer_eval::{Episode, Protocol, Query};
use infer_sim::{Channel, Grid, Pose2, Rasterizer, Scene};

use crate::config::{ChannelSet, ModelConfig};
use crate::prior::PriorConfig;

fn copy_channels(grid: &Grid, channels: impl Iterator<Item = Channel>, out: &mut Vec<f32>) {
    for c in channels {
        out.extend_from_slice(grid.channel(c));
    }
}

/// The inputs of one episode, host-side and flattened (`channels x rows x cols`, row-major).
#[derive(Clone, Debug)]
pub struct EpisodeInputs {
    /// One full input per observed frame.
    pub observed: Vec<Vec<f32>>,
    /// The context channels (no target) for future steps 1.., one per future frame but the
    /// last: input `k - 1` feeds the step that predicts future frame `k`.
    pub future_context: Vec<Vec<f32>>,
    /// The frame each predicted map is in (the scoring pose of each future step).
    pub output_views: Vec<Pose2>,
    /// Per step (`observed + future - 1`), what is added to the network's output: the prior's
    /// log-prior ([`crate::prior`]); empty for networks without one.
    pub residual: Vec<Vec<f32>>,
}

/// Builds inputs at one grid size for one channel set.
#[derive(Clone, Debug)]
pub struct InputBuilder {
    /// The rasteriser at the network's grid size.
    pub rasterizer: Rasterizer,
    /// The channels read.
    pub channels: ChannelSet,
    /// The prior channels appended after the grid channels, if any.
    pub prior: Option<PriorConfig>,
}

impl InputBuilder {
    /// A builder drawing with `rasterizer` (its grid is the network's input) and reading `channels`.
    pub fn new(rasterizer: Rasterizer, channels: ChannelSet) -> Self {
        Self { rasterizer, channels, prior: None }
    }

    /// The builder of `model`'s inputs (grid channels and, if configured, prior channels).
    pub fn for_model(model: &ModelConfig) -> Self {
        Self { rasterizer: model.rasterizer(), channels: model.channels.clone(), prior: model.prior.clone() }
    }

    /// Cells per channel.
    pub fn cells(&self) -> usize {
        self.rasterizer.spec.cells()
    }

    /// Everything a predictor may use for `query`, drawn as network inputs.
    pub fn inputs(&self, q: &Query) -> EpisodeInputs {
        let n_obs = q.observed_len();
        let grids: Vec<Grid> =
            (0..n_obs).map(|i| q.observed_grid_from(i, &q.input_view(i), &self.rasterizer)).collect();
        let mut observed: Vec<Vec<f32>> = grids
            .iter()
            .map(|g| {
                let mut v = Vec::with_capacity(self.channels.len() * self.cells());
                copy_channels(g, self.channels.0.iter().copied(), &mut v);
                v
            })
            .collect();
        let frozen = &grids[n_obs - 1];
        let mut future_context: Vec<Vec<f32>> = (0..q.future_len().saturating_sub(1))
            .map(|k| {
                let mut g = q.future_static_grid(k, &self.rasterizer);
                g.channel_mut(Channel::Vehicles).copy_from_slice(frozen.channel(Channel::Vehicles));
                let mut v = Vec::with_capacity((self.channels.len() - 1) * self.cells());
                copy_channels(&g, self.channels.context(), &mut v);
                v
            })
            .collect();
        let mut residual = Vec::new();
        if let Some(p) = &self.prior {
            // Step s's prior channels go after its grid channels: observed steps 0..n_obs, then
            // the future steps the context inputs feed (future context k feeds step n_obs + k).
            let maps = p.channels(q, &self.rasterizer);
            residual = maps.residual;
            for (s, e) in maps.extra.iter().enumerate() {
                match s.checked_sub(n_obs) {
                    None => observed[s].extend_from_slice(e),
                    Some(k) => future_context[k].extend_from_slice(e),
                }
            }
        }
        EpisodeInputs {
            observed,
            future_context,
            residual,
            output_views: (0..q.future_len()).map(|k| q.scoring_pose(k)).collect(),
        }
    }
}

/// What training needs beyond the inputs: labels, obstacle masks for the safety loss and the
/// ground-truth target channel of future steps (for teacher forcing).
#[derive(Clone, Debug)]
pub struct EpisodeTargets {
    /// Label of step `s` (the Gaussian of frame `s + 1` in its view), `observed + future - 1` of them.
    pub labels: Vec<Vec<f32>>,
    /// Obstacle channel of the static layers in the label's view, same count.
    pub obstacles: Vec<Vec<f32>>,
    /// Ground-truth target channel of the inputs of future steps 1.. (same indexing as
    /// [`EpisodeInputs::future_context`]).
    pub future_targets: Vec<Vec<f32>>,
}

impl EpisodeTargets {
    /// Builds the targets of `ep` (ground truth: training only).
    pub fn build(scene: &Scene, ep: &Episode, protocol: Protocol, rasterizer: &Rasterizer) -> Self {
        let steps = ep.observed + ep.future - 1;
        let mut labels = Vec::with_capacity(steps);
        let mut obstacles = Vec::with_capacity(steps);
        let mut g = Grid::zeros(rasterizer.spec);
        // Each label is drawn in the view its step predicts in, the one place that says which.
        let q = Query::new(scene, ep, protocol);
        for s in 0..steps {
            let frame = ep.first_frame + s + 1;
            let view = q.prediction_view(s);
            labels.push(
                rasterizer.label(scene, frame, ep.voi, &view).expect("episodes cover runs where the VoI is present"),
            );
            g.clear();
            let static_frame = if protocol == Protocol::Strict { ep.last_observed() } else { frame };
            rasterizer.draw_static(&mut g, scene, static_frame, Some(ep.voi), &view);
            obstacles.push(g.channel(Channel::Obstacles).to_vec());
        }
        // Future input k - 1 is drawn in the view of future frame k - 1, i.e. episode frame
        // observed + k - 1: the view the step before it predicted in.
        let future_targets = (0..ep.future.saturating_sub(1))
            .map(|k| {
                let frame = ep.first_frame + ep.observed + k;
                let view = q.prediction_view(ep.observed - 1 + k);
                rasterizer.label(scene, frame, ep.voi, &view).expect("episodes cover runs where the VoI is present")
            })
            .collect();
        Self { labels, obstacles, future_targets }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use infer_sim::{AgentId, GridSpec};

    fn scene() -> Scene {
        use infer_sim::testing::{SceneBuilder, car};
        SceneBuilder::new("s")
            .frames(
                12,
                |f| Pose2::new(f as f64, 0.0, 0.0),
                |f| vec![car(1, 20.0 + 2.0 * f as f64, 0.0), car(2, 10.0 + f as f64, 6.0)],
            )
            .build()
    }

    #[test]
    fn inputs_and_labels_line_up_step_by_step() {
        let s = scene();
        let ep = Episode { scene: 0, sequence: "s".into(), voi: AgentId(1), first_frame: 0, observed: 4, future: 6 };
        let b = InputBuilder::new(Rasterizer::new(GridSpec::square(64, 1.0)), ChannelSet::without(&[Channel::Lane]));
        for protocol in [Protocol::Paper, Protocol::Strict] {
            let q = Query::new(&s, &ep, protocol);
            let inp = b.inputs(&q);
            let t = EpisodeTargets::build(&s, &ep, protocol, &b.rasterizer);
            assert_eq!(inp.observed.len(), 4);
            assert_eq!(inp.observed[0].len(), 4 * 64 * 64);
            assert_eq!(inp.future_context.len(), 5);
            assert_eq!(inp.future_context[0].len(), 3 * 64 * 64);
            assert_eq!(t.labels.len(), 9);
            assert_eq!(t.future_targets.len(), 5);
            // The label of the last observed step is the first scored frame in its scoring view.
            let want = b.rasterizer.label(&s, 4, AgentId(1), &q.scoring_pose(0)).unwrap();
            assert_eq!(t.labels[3], want);
            // The label of observed step s is the target channel of observed input s + 1
            // under paper (both in frame s + 1's ego view).
            if protocol == Protocol::Paper {
                assert_eq!(&inp.observed[2][..64 * 64], &t.labels[1][..]);
            }
            // Vehicles are frozen: every future context carries the last observed vehicle channel.
            let last_vehicles = &inp.observed[3][64 * 64..2 * 64 * 64];
            assert!(last_vehicles.iter().any(|v| *v > 0.0));
            assert!(inp.future_context.iter().all(|c| &c[..64 * 64] == last_vehicles));
        }
    }
}
