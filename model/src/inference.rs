//! An INFER network as a [`Predictor`]: autoregressive rollout and heatmap decoding.

use std::collections::BTreeMap;

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use nalgebra::Point2;
use rayon::prelude::*;

use infer_eval::{Heatmap, Prediction, Predictor, Query};
use infer_sim::Pose2;

use crate::config::{Feedback, MapKind, ModelConfig};
use crate::data::{EpisodeInputs, InputBuilder};
use crate::network::{InferNet, NetState};
use crate::prior::{self, Anchors};

/// How maps become positions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decoding {
    /// Cell size the maps are bilinearly upsampled to before the argmax (0.25 m: the paper).
    pub upsample_to: f64,
    /// Refine the argmax below the cell size with a parabola through its neighbours.
    pub refine: bool,
    /// Number of trajectory hypotheses: the plain rollout plus one rollout conditioned on each
    /// further distinct peak of the first predicted map.
    pub rollouts: usize,
    /// Minimum distance between the first-step peaks that seed the hypotheses, metres.
    pub nms_radius: f64,
    /// Decode the expected position of the map's spatial softmax (the soft-argmax) instead of
    /// its argmax (the other knobs then do not apply but to hypotheses).
    pub mean: bool,
}

impl Default for Decoding {
    fn default() -> Self {
        Self { upsample_to: 0.25, refine: false, rollouts: 5, nms_radius: 2.0, mean: false }
    }
}

impl Decoding {
    /// The decoding `model`'s maps were trained for: the paper's (0.25 m upsampling, plain
    /// argmax) for likelihood maps; for logits, the argmax at the map's own cells refined by a
    /// parabola (on logits of a Gaussian it is exact, while bilinear upsampling would pin the
    /// peak to a cell centre); the expected position for soft-argmax models.
    pub fn for_model(model: &ModelConfig) -> Self {
        match model.map_kind() {
            MapKind::Likelihood => Self::default(),
            MapKind::Logits => {
                Self { upsample_to: model.resolution, refine: true, mean: model.decodes_mean(), ..Self::default() }
            }
        }
    }

    /// The decoded position of `map` (world coordinates of its view).
    pub fn position(&self, map: &Heatmap) -> Point2<f64> {
        if self.mean {
            return map.softmax_mean_world();
        }
        let factor = (map.spec.resolution / self.upsample_to).round().max(1.0) as usize;
        let up = map.upsampled(factor);
        let i = up.argmax();
        if self.refine { up.refined_world(i) } else { up.cell_world(i) }
    }
}

/// Per-sample min-max normalisation to `[0, 1]`, as the official code feeds outputs back.
///
/// # Shapes
/// - `x`: `[batch, 1, height, width]`
pub fn min_max(x: Tensor<4>) -> Tensor<4> {
    let [b, _, h, w] = x.dims();
    let flat = x.clone().reshape([b, h * w]);
    let lo = flat.clone().min_dim(1).reshape([b, 1, 1, 1]);
    let hi = flat.max_dim(1).reshape([b, 1, 1, 1]);
    (x - lo.clone()) / (hi - lo + 1e-6)
}

/// One episode's rollout: per hypothesis, a map per future step, and with an offset head the
/// position it regressed at each (world coordinates).
#[derive(Clone, Debug)]
pub struct Rolled {
    /// Per hypothesis, one map per future step.
    pub maps: Vec<Vec<Heatmap>>,
    /// Per hypothesis, the offset head's position per future step (None without a head).
    pub positions: Option<Vec<Vec<Point2<f64>>>>,
}

/// A trained network ready to predict.
pub struct InferPredictor {
    /// The network (inference device, no autodiff).
    pub net: InferNet,
    /// Its configuration.
    pub config: ModelConfig,
    /// Decoding knobs.
    pub decoding: Decoding,
    builder: InputBuilder,
    device: Device,
    /// The cell centres the offset head's softmax averages (None without a head).
    centres: Option<Tensor<2>>,
}

impl InferPredictor {
    /// Wraps a network.
    pub fn new(net: InferNet, config: ModelConfig, decoding: Decoding, device: Device) -> Self {
        let builder = InputBuilder::for_model(&config);
        let n = config.grid_size;
        let centres = config.net.has_offset_head().then(|| {
            Tensor::<2>::from_data(TensorData::new(prior::cell_centres(n, config.resolution), [n * n, 2]), &device)
        });
        Self { net: net.valid(), config, decoding, builder, device, centres }
    }

    /// The maps `self.config.feedback` feeds back for the batch of outputs `out`, and with an
    /// offset head the positions it regressed (a clean Gaussian at each).
    fn feedback(&self, out: Tensor<4>, positions: Option<&Tensor<2>>) -> Tensor<4> {
        let [b, _, _, _] = out.dims();
        match (self.config.feedback_kind(), positions) {
            (Feedback::MinMax, _) => min_max(out),
            (Feedback::Peak, Some(p)) => {
                let p = p.clone().into_data().try_to_vec::<f32>().expect("network outputs are f32");
                self.tensor(prior::gaussians_at(&self.builder.rasterizer, &p), 1, b)
            }
            (Feedback::Peak, None) => {
                let maps = self.maps(out);
                self.tensor(peak_feedback(&self.config, &self.decoding, &self.builder.rasterizer, &maps), 1, b)
            }
        }
    }

    /// The offset head's anchors of one step for the batch rows `rows` (None without a head).
    fn anchors(&self, rows: impl Iterator<Item = [f32; prior::ANCHOR_LEN]>) -> Option<Anchors> {
        let centres = self.centres.as_ref()?;
        Some(Anchors::new(&rows.collect::<Vec<_>>(), centres.clone(), self.config.channels.len()))
    }

    /// World positions of a batch of head outputs (`[batch, 2]`, corner metres), row `r` in
    /// `views[r]`.
    fn world_positions(&self, positions: Tensor<2>, views: &[Pose2]) -> Vec<Point2<f64>> {
        let spec = self.config.grid();
        let p = positions.into_data().try_to_vec::<f32>().expect("network outputs are f32");
        p.chunks(2)
            .zip(views)
            .map(|(p, view)| {
                view.to_world(spec.cell_coords_to_local(p[0] as f64 / spec.resolution, p[1] as f64 / spec.resolution))
            })
            .collect()
    }

    fn tensor(&self, values: Vec<f32>, channels: usize, batch: usize) -> Tensor<4> {
        let n = self.config.grid_size;
        Tensor::from_data(TensorData::new(values, [batch, channels, n, n]), &self.device)
    }

    fn maps(&self, out: Tensor<4>) -> Vec<Vec<f32>> {
        let [b, _, h, w] = out.dims();
        let values = out.into_data().try_to_vec::<f32>().expect("network outputs are f32");
        values.chunks(h * w).take(b).map(<[f32]>::to_vec).collect()
    }

    fn heatmap(&self, data: Vec<f32>, view: Pose2) -> Heatmap {
        Heatmap { spec: self.config.grid(), view, data }
    }

    /// Runs the observed frames, then rolls out every hypothesis in one batch. Hypothesis 0
    /// feeds back the network's own first map; hypothesis `j` a Gaussian at the first map's
    /// `j`-th peak. Returns, per hypothesis, one map per future step.
    pub fn rollout(&self, inputs: &EpisodeInputs, future: usize) -> Vec<Vec<Heatmap>> {
        self.rollout_batch(&[inputs], future).remove(0).maps
    }

    /// [`InferPredictor::rollout`] of several episodes at once, every hypothesis of every
    /// episode one row of the same batch: the same maps as one episode at a time (each row's
    /// arithmetic does not depend on the others), from larger matrix products. The episodes
    /// must observe as many frames as each other.
    pub fn rollout_batch(&self, inputs: &[&EpisodeInputs], future: usize) -> Vec<Rolled> {
        let channels = self.config.input_channels();
        let n = self.config.grid_size;
        let observed = inputs.first().map_or(0, |i| i.observed.len());
        assert!(inputs.iter().all(|i| i.observed.len() == observed), "a batch observes one number of frames");
        let (mut outs, state) = self.observe(inputs);
        let (out, position) = outs.pop().expect("episodes observe at least one frame");
        let firsts = self.maps(out.clone());
        let fed = self.maps(self.feedback(out, position.as_ref()));
        let first_views: Vec<Pose2> = inputs.iter().map(|i| i.output_views[0]).collect();
        let first_positions = position.map(|p| self.world_positions(p, &first_views));
        // Row r of the rollout batch is hypothesis `slot[r].1` of episode `slot[r].0`.
        let (mut seeds, mut slot, mut rolled) = (Vec::new(), Vec::new(), Vec::with_capacity(inputs.len()));
        for (e, (inp, (first, fed))) in inputs.iter().zip(firsts.into_iter().zip(fed)).enumerate() {
            let view = inp.output_views[0];
            let first_map = self.heatmap(first, view);
            // Peaks of a likelihood map are its positive cells; logits are made positive first.
            let peak_map = match self.config.map_kind() {
                MapKind::Likelihood => first_map.clone(),
                MapKind::Logits => first_map.softmax(),
            };
            let mut hyps = vec![vec![first_map]];
            let mut positions = first_positions.as_ref().map(|p| vec![vec![p[e]]]);
            seeds.push(fed);
            slot.push((e, 0));
            for p in peak_map.peaks(self.decoding.rollouts, self.decoding.nms_radius).into_iter().skip(1) {
                let mut g = vec![0.0; n * n];
                self.builder.rasterizer.draw_gaussian(&mut g, p, &view);
                slot.push((e, hyps.len()));
                hyps.push(vec![self.heatmap(g.clone(), view)]);
                if let Some(positions) = positions.as_mut() {
                    positions.push(vec![p]);
                }
                seeds.push(g);
            }
            rolled.push(Rolled { maps: hyps, positions });
        }
        let rows = seeds.len();
        let owners: Vec<usize> = slot.iter().map(|&(e, _)| e).collect();
        let mut prev = self.tensor(seeds.concat(), 1, rows);
        let mut state = select_state(&state, &owners, &self.device);
        for step in 1..future {
            let gather = |of: &dyn Fn(&EpisodeInputs) -> &[f32]| -> Vec<f32> {
                owners.iter().flat_map(|&e| of(inputs[e]).iter().copied()).collect()
            };
            let context = self.tensor(gather(&|i| &i.future_context[step - 1]), channels - 1, rows);
            let s = observed - 1 + step;
            let residual =
                inputs[0].residual.get(s).is_some().then(|| self.tensor(gather(&|i| &i.residual[s]), 1, rows));
            let anchors = self.anchors(owners.iter().map(|&e| inputs[e].anchors[s]));
            let x = Tensor::cat(vec![prev, context], 1);
            let (o, position, next) = prior::forward(&self.net, x, residual, anchors.as_ref(), &state);
            state = next;
            prev = self.feedback(o.clone(), position.as_ref());
            let views: Vec<Pose2> = owners.iter().map(|&e| inputs[e].output_views[step]).collect();
            let positions = position.map(|p| self.world_positions(p, &views));
            for (r, (&(e, j), m)) in slot.iter().zip(self.maps(o)).enumerate() {
                rolled[e].maps[j].push(self.heatmap(m, views[r]));
                if let (Some(all), Some(p)) = (rolled[e].positions.as_mut(), positions.as_ref()) {
                    all[j].push(p[r]);
                }
            }
        }
        rolled
    }

    /// Runs the observed frames of every episode (one batch row each) from a zero state: every
    /// step's output (and offset-head positions) and the state after the last (the first future
    /// step's output is the last output).
    fn observe(&self, inputs: &[&EpisodeInputs]) -> (Vec<(Tensor<4>, Option<Tensor<2>>)>, NetState) {
        let n = self.config.grid_size;
        let channels = self.config.input_channels();
        let b = inputs.len();
        let steps = inputs.first().map_or(0, |i| i.observed.len());
        let mut state = self.net.zero_state(b, n, n, &self.device);
        let mut outs = Vec::with_capacity(steps);
        for s in 0..steps {
            let x: Vec<f32> = inputs.iter().flat_map(|i| i.observed[s].iter().copied()).collect();
            let residual = inputs[0]
                .residual
                .get(s)
                .is_some()
                .then(|| self.tensor(inputs.iter().flat_map(|i| i.residual[s].iter().copied()).collect(), 1, b));
            let anchors = self.anchors(inputs.iter().map(|i| i.anchors[s]));
            let x = self.tensor(x, channels, b);
            let (o, position, next) = prior::forward(&self.net, x, residual, anchors.as_ref(), &state);
            state = next;
            outs.push((o, position));
        }
        (outs, state)
    }

    /// The prediction of `q` from its rolled-out maps (per hypothesis, one per future step).
    fn prediction(&self, q: &Query, rolled: Rolled) -> Prediction {
        let trajectories = self
            .positions(&rolled)
            .iter()
            .map(|hyp| hyp.iter().enumerate().map(|(step, p)| q.to_scoring(step, *p)).collect())
            .collect();
        let maps = rolled.maps;
        // The suite decodes heatmaps under `paper` the official way (cell-centre argmax after
        // upsampling); logits maps are decoded here, below the cell size, so only positions go.
        let heatmaps = match self.config.map_kind() {
            MapKind::Likelihood => maps.into_iter().next(),
            MapKind::Logits => None,
        };
        Prediction { trajectories, heatmaps }
    }

    /// The predicted positions of a rollout (world coordinates), per hypothesis and step: the
    /// offset head's, or without one the maps' decoded positions.
    pub fn positions(&self, rolled: &Rolled) -> Vec<Vec<Point2<f64>>> {
        match &rolled.positions {
            Some(p) => p.clone(),
            None => rolled.maps.iter().map(|hyp| hyp.iter().map(|m| self.decoding.position(m)).collect()).collect(),
        }
    }

    /// The predicted position (world) of every observed step of `q` from the true observed
    /// input, as [`InferPredictor::one_step_maps`] gives their maps: the offset head's, or the
    /// maps' decoded positions.
    pub fn one_step_positions(&self, q: &Query) -> Vec<Point2<f64>> {
        let (outs, _) = self.observe(&[&self.builder.inputs(q)]);
        let views = self.builder.views(q).prediction;
        outs.into_iter()
            .zip(views)
            .map(|((o, position), view)| match position {
                Some(p) => self.world_positions(p, &[view]).remove(0),
                None => self.decoding.position(&self.heatmap(self.maps(o).remove(0), view)),
            })
            .collect()
    }

    /// The map of every observed step of `q`, each predicting the next frame from the true
    /// observed input (in the network's view of the frame it predicts); the last is the first future step's. Set
    /// beside the rollout's errors they tell a network that cannot predict one frame ahead
    /// from one that drifts on its own feedback.
    pub fn one_step_maps(&self, q: &Query) -> Vec<Heatmap> {
        let (outs, _) = self.observe(&[&self.builder.inputs(q)]);
        let views = self.builder.views(q).prediction;
        outs.into_iter().zip(views).map(|((o, _), view)| self.heatmap(self.maps(o).remove(0), view)).collect()
    }

    /// The inputs of `q` as this network reads them (for diagnostics that roll out by hand).
    pub fn inputs(&self, q: &Query) -> EpisodeInputs {
        self.builder.inputs(q)
    }
}

/// For each output map, a clean target Gaussian at its decoded position (in the same grid): what
/// [`Feedback::Peak`] feeds back.
pub fn peak_feedback(
    model: &ModelConfig,
    decoding: &Decoding,
    rasterizer: &infer_sim::Rasterizer,
    maps: &[Vec<f32>],
) -> Vec<f32> {
    let identity = Pose2::new(0.0, 0.0, 0.0);
    // In parallel over the batch's maps: a rollout step of 32 rows decodes 32 maps.
    let gaussians: Vec<Vec<f32>> = maps
        .par_iter()
        .map(|m| {
            let map = Heatmap { spec: model.grid(), view: identity, data: m.clone() };
            let p = decoding.position(&map);
            let (col, row) = model.grid().local_to_cell_coords(p);
            prior::gaussian_at_cell(rasterizer, col, row)
        })
        .collect();
    gaussians.concat()
}

/// The state of batch row `rows[r]` of `state` in each row `r` (an episode's state given to
/// each of its hypotheses).
fn select_state(state: &NetState, rows: &[usize], device: &Device) -> NetState {
    let index = Tensor::<1, burn::tensor::Int>::from_data(
        TensorData::new(rows.iter().map(|&r| r as i64).collect::<Vec<_>>(), [rows.len()]),
        device,
    );
    let pick = |s: &crate::network::LstmState| crate::network::LstmState {
        h: s.h.clone().select(0, index.clone()),
        c: s.c.clone().select(0, index.clone()),
    };
    NetState {
        mid: state.mid.as_ref().map(pick),
        skip1: state.skip1.as_ref().map(pick),
        skip2: state.skip2.as_ref().map(pick),
    }
}

impl Predictor for InferPredictor {
    fn name(&self) -> String {
        self.config.net.architecture.name().to_string()
    }

    fn predict(&self, q: &Query) -> infer_eval::Result<Prediction> {
        let rolled = self.rollout_batch(&[&self.builder.inputs(q)], q.future_len()).remove(0);
        Ok(self.prediction(q, rolled))
    }

    /// The queries in batches of equal observed and future lengths, rasterised in parallel.
    fn predict_batch(&self, queries: &[Query]) -> Vec<infer_eval::Result<Prediction>> {
        let inputs: Vec<EpisodeInputs> = queries.par_iter().map(|q| self.builder.inputs(q)).collect();
        let mut groups: BTreeMap<(usize, usize), Vec<usize>> = BTreeMap::new();
        for (i, q) in queries.iter().enumerate() {
            groups.entry((q.observed_len(), q.future_len())).or_default().push(i);
        }
        // One sub-batch per core, rolled out side by side: most of a step's element-wise
        // passes (burn's additions, activations, concatenations) run on one thread, so a
        // single batch would leave the other core idle through them.
        let threads = crate::cpu::compute_threads().max(1);
        let mut rolled: Vec<(usize, Rolled)> = Vec::with_capacity(queries.len());
        for ((_, future), members) in groups {
            let part = members.len().div_ceil(threads);
            let parts: Vec<Vec<(usize, Rolled)>> = members
                .par_chunks(part)
                .map(|chunk| {
                    let batch: Vec<&EpisodeInputs> = chunk.iter().map(|&i| &inputs[i]).collect();
                    chunk.iter().copied().zip(self.rollout_batch(&batch, future)).collect()
                })
                .collect();
            rolled.extend(parts.into_iter().flatten());
        }
        drop(inputs);
        rolled.sort_by_key(|(i, _)| *i);
        rolled.into_par_iter().map(|(i, r)| Ok(self.prediction(&queries[i], r))).collect()
    }

    /// About 32 rows of 128 x 128 cells (their patch matrices take some 300 MB), fewer for larger
    /// grids; the hypotheses of an episode are rows of its own.
    fn batch_size(&self) -> usize {
        let cells = self.config.grid_size * self.config.grid_size;
        (BATCH_CELLS / (cells * self.decoding.rollouts.max(1))).max(1)
    }
}

/// Grid cells of one rollout batch (see [`InferPredictor::batch_size`]).
const BATCH_CELLS: usize = 32 * 128 * 128;
