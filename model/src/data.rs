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

use crate::config::{ChannelSet, ModelConfig, View};
use crate::prior::PriorConfig;

/// The view every grid of a track is drawn in, by step: the one place [`View`] is decided.
#[derive(Clone, Debug, PartialEq)]
pub struct Views {
    /// Observed frame `i`'s input view.
    pub input: Vec<Pose2>,
    /// The view of the frame step `s` predicts (`observed + future - 1` of them); future
    /// context `k` (feeding step `observed + k`) is drawn in step `observed - 1 + k`'s.
    pub prediction: Vec<Pose2>,
}

impl Views {
    /// The views of `q` for `view` on grids of `extent_m` metres a side.
    pub fn new(q: &Query, view: View, extent_m: f64) -> Self {
        let steps = q.observed_len() + q.future_len() - 1;
        match view {
            View::Ego => Self {
                input: (0..q.observed_len()).map(|i| q.input_view(i)).collect(),
                prediction: (0..steps).map(|s| q.prediction_view(s)).collect(),
            },
            View::Target => {
                let v = target_view(q, extent_m);
                Self { input: vec![v; q.observed_len()], prediction: vec![v; steps] }
            }
        }
    }
}

/// [`View::Target`]'s pose: the target's last observed position and heading (its observed
/// course at walking pace or more, its footprint's heading below), moved back a quarter of the
/// grid's extent, so that the grid convention (view at the middle of the left edge, facing
/// +column) puts three quarters of the grid ahead of the target.
fn target_view(q: &Query, extent_m: f64) -> Pose2 {
    let states = q.observed_states();
    let last = states.last().expect("episodes observe at least one frame");
    let v = infer_eval::baselines::observed_velocity(&states, q.frame_rate(), 0.5);
    let heading = crate::prior::course(v, last.heading);
    let back = 0.25 * extent_m;
    Pose2::new(last.position.x - back * heading.cos(), last.position.y - back * heading.sin(), heading)
}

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
    /// Per step, the offset head's constant-velocity anchor ([`crate::prior::Anchors`]);
    /// empty without prior channels.
    pub anchors: Vec<[f32; crate::prior::ANCHOR_LEN]>,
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
    /// Where the grids are centred.
    pub view: View,
}

impl InputBuilder {
    /// A builder drawing with `rasterizer` (its grid is the network's input) and reading `channels`.
    pub fn new(rasterizer: Rasterizer, channels: ChannelSet) -> Self {
        Self { rasterizer, channels, prior: None, view: View::Ego }
    }

    /// The builder of `model`'s inputs (grid channels and, if configured, prior channels).
    pub fn for_model(model: &ModelConfig) -> Self {
        Self {
            rasterizer: model.rasterizer(),
            channels: model.channels.clone(),
            prior: model.prior.clone(),
            view: model.view_kind(),
        }
    }

    /// Cells per channel.
    pub fn cells(&self) -> usize {
        self.rasterizer.spec.cells()
    }

    /// The views of `q`'s grids.
    pub fn views(&self, q: &Query) -> Views {
        Views::new(q, self.view, self.rasterizer.spec.forward_extent_m())
    }

    /// Everything a predictor may use for `query`, drawn as network inputs.
    pub fn inputs(&self, q: &Query) -> EpisodeInputs {
        let n_obs = q.observed_len();
        let views = self.views(q);
        let grids: Vec<Grid> = (0..n_obs).map(|i| q.observed_grid_from(i, &views.input[i], &self.rasterizer)).collect();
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
                let mut g = q.future_static_grid_from(k, &views.prediction[n_obs - 1 + k], &self.rasterizer);
                g.channel_mut(Channel::Vehicles).copy_from_slice(frozen.channel(Channel::Vehicles));
                let mut v = Vec::with_capacity((self.channels.len() - 1) * self.cells());
                copy_channels(&g, self.channels.context(), &mut v);
                v
            })
            .collect();
        let (mut residual, mut anchors) = (Vec::new(), Vec::new());
        if let Some(p) = &self.prior {
            // Step s's prior channels go after its grid channels: observed steps 0..n_obs, then
            // the future steps the context inputs feed (future context k feeds step n_obs + k).
            let maps = p.channels(q, &self.rasterizer, &views.prediction);
            residual = maps.residual;
            anchors = maps.anchors;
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
            anchors,
            output_views: views.prediction[n_obs - 1..].to_vec(),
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
    /// The true position of step `s`'s frame in its view, in the grid's corner metres (the
    /// axes of [`crate::prior::cell_centres`]), on the grid or off it: what the offset head is
    /// trained towards.
    pub positions: Vec<[f32; 2]>,
}

impl EpisodeTargets {
    /// Builds the targets of `ep` (ground truth: training only), in `view`.
    pub fn build(scene: &Scene, ep: &Episode, protocol: Protocol, rasterizer: &Rasterizer, view: View) -> Self {
        let steps = ep.observed + ep.future - 1;
        let mut labels = Vec::with_capacity(steps);
        let mut obstacles = Vec::with_capacity(steps);
        let mut positions = Vec::with_capacity(steps);
        let mut g = Grid::zeros(rasterizer.spec);
        // Each label is drawn in the view its step predicts in, the one place that says which.
        let q = Query::new(scene, ep, protocol);
        let views = Views::new(&q, view, rasterizer.spec.forward_extent_m());
        for s in 0..steps {
            let frame = ep.first_frame + s + 1;
            let view = views.prediction[s];
            labels.push(
                rasterizer.label(scene, frame, ep.voi, &view).expect("episodes cover runs where the VoI is present"),
            );
            let truth = scene.frames[frame].agent(ep.voi).expect("episodes cover runs where the VoI is present");
            let (u, v) = rasterizer.spec.local_to_cell_coords(view.to_local(truth.position));
            let res = rasterizer.spec.resolution;
            positions.push([(u * res) as f32, (v * res) as f32]);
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
                let view = views.prediction[ep.observed - 1 + k];
                rasterizer.label(scene, frame, ep.voi, &view).expect("episodes cover runs where the VoI is present")
            })
            .collect();
        Self { labels, obstacles, future_targets, positions }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use infer_sim::{AgentId, GridSpec};
    use nalgebra::Point2;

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
    fn the_target_view_puts_the_target_a_quarter_in_facing_its_course() {
        // Car 1 drives along +x, 2 m a frame, ahead of the ego (1 m a frame): the target view
        // does not move with the ego.
        let s = scene();
        let ep = Episode { scene: 0, sequence: "s".into(), voi: AgentId(1), first_frame: 0, observed: 4, future: 6 };
        let spec = GridSpec::square(64, 1.0);
        let model = ModelConfig::new(crate::InferNetConfig::new(crate::Architecture::InferSkip))
            .with_grid_size(64)
            .with_resolution(1.0)
            .with_map(Some(crate::MapKind::Logits))
            .with_view(Some(View::Target));
        let b = InputBuilder::for_model(&model);
        for protocol in [Protocol::Paper, Protocol::Strict] {
            let q = Query::new(&s, &ep, protocol);
            let views = b.views(&q);
            let v = views.input[0];
            assert!(views.input.iter().chain(&views.prediction).all(|w| *w == v), "one view for the track");
            // The last observed position (frame 3: x = 20 + 2 * 3 = 26, y = 0) is 16 m (a
            // quarter of 64) straight ahead of the view.
            let last = v.to_local(Point2::new(26.0, 0.0));
            assert!((last - Point2::new(16.0, 0.0)).norm() < 1e-9, "{last}");
            let inp = b.inputs(&q);
            let target = &inp.observed[3][..spec.cells()];
            // Its Gaussian's centroid in cell coordinates: a quarter in, on the middle row.
            let total: f32 = target.iter().sum();
            let col: f32 = target.iter().enumerate().map(|(i, w)| w * ((i % 64) as f32 + 0.5)).sum::<f32>() / total;
            let row: f32 = target.iter().enumerate().map(|(i, w)| w * ((i / 64) as f32 + 0.5)).sum::<f32>() / total;
            assert!((col - 16.0).abs() < 1e-3 && (row - 32.0).abs() < 1e-3, "({col}, {row})");
            assert!(inp.output_views.iter().all(|w| *w == v));
            let t = EpisodeTargets::build(&s, &ep, protocol, &b.rasterizer, View::Target);
            assert_eq!(t.positions[3], [(26.0 + 2.0 - 10.0) as f32, 32.0], "frame 4's position in the view");
        }
        // A likelihood map cannot be scored in a view the suite does not know.
        let err = model.clone().with_map(None).validate().unwrap_err();
        assert!(err.contains("view target needs a logits map"), "{err}");
    }

    #[test]
    fn inputs_and_labels_line_up_step_by_step() {
        let s = scene();
        let ep = Episode { scene: 0, sequence: "s".into(), voi: AgentId(1), first_frame: 0, observed: 4, future: 6 };
        let b = InputBuilder::new(Rasterizer::new(GridSpec::square(64, 1.0)), ChannelSet::without(&[Channel::Lane]));
        for protocol in [Protocol::Paper, Protocol::Strict] {
            let q = Query::new(&s, &ep, protocol);
            let inp = b.inputs(&q);
            let t = EpisodeTargets::build(&s, &ep, protocol, &b.rasterizer, View::Ego);
            assert_eq!(inp.observed.len(), 4);
            assert_eq!(inp.observed[0].len(), 4 * 64 * 64);
            assert_eq!(inp.future_context.len(), 5);
            assert_eq!(inp.future_context[0].len(), 3 * 64 * 64);
            assert_eq!(t.labels.len(), 9);
            assert_eq!(t.future_targets.len(), 5);
            // The label of the last observed step is the first scored frame in its scoring view.
            let want = b.rasterizer.label(&s, 4, AgentId(1), &q.scoring_pose(0)).unwrap();
            assert_eq!(t.labels[3], want);
            // The true position there in corner metres: car 1 at x = 28 in frame 4, seen from
            // frame 4's ego (x = 4) under paper and the last observed one (x = 3) under strict.
            let forward = if protocol == Protocol::Paper { 24.0 } else { 25.0 };
            assert_eq!(t.positions[3], [forward, 32.0]);
            assert_eq!(t.positions.len(), 9);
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
