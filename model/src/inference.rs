//! An INFER network as a [`Predictor`]: autoregressive rollout and heatmap decoding.

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use nalgebra::Point2;

use infer_eval::{Heatmap, Prediction, Predictor, Query};
use infer_sim::Pose2;

use crate::config::{Feedback, MapKind, ModelConfig};
use crate::data::{EpisodeInputs, InputBuilder};
use crate::network::{InferNet, NetState};
use crate::prior;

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
}

impl InferPredictor {
    /// Wraps a network.
    pub fn new(net: InferNet, config: ModelConfig, decoding: Decoding, device: Device) -> Self {
        let builder = InputBuilder::for_model(&config);
        Self { net: net.valid(), config, decoding, builder, device }
    }

    /// The maps `self.config.feedback` feeds back for the batch of outputs `out`.
    fn feedback(&self, out: Tensor<4>) -> Tensor<4> {
        match self.config.feedback_kind() {
            Feedback::MinMax => min_max(out),
            Feedback::Peak => {
                let [b, _, _, _] = out.dims();
                let maps = self.maps(out);
                self.tensor(peak_feedback(&self.config, &self.decoding, &self.builder.rasterizer, &maps), 1, b)
            }
        }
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
        let n = self.config.grid_size;
        let channels = self.config.input_channels();
        let residual = |s: usize, k: usize| inputs.residual.get(s).map(|r| self.tensor(r.repeat(k), 1, k));
        let (mut outs, state) = self.observe(inputs);
        let out = outs.pop().expect("episodes observe at least one frame");
        let first = self.maps(out.clone()).remove(0);
        let first_map = self.heatmap(first.clone(), inputs.output_views[0]);
        // Peaks of a likelihood map are its positive cells; logits are made positive first.
        let peak_map = match self.config.map_kind() {
            MapKind::Likelihood => first_map.clone(),
            MapKind::Logits => first_map.softmax(),
        };
        let mut seeds = vec![self.maps(self.feedback(out)).remove(0)];
        for p in peak_map.peaks(self.decoding.rollouts, self.decoding.nms_radius).into_iter().skip(1) {
            let mut g = vec![0.0; n * n];
            self.builder.rasterizer.draw_gaussian(&mut g, p, &inputs.output_views[0]);
            seeds.push(g);
        }
        let k = seeds.len();
        let mut maps: Vec<Vec<Heatmap>> = vec![vec![first_map]];
        maps.extend(seeds.iter().skip(1).map(|s| vec![self.heatmap(s.clone(), inputs.output_views[0])]));
        let mut prev = self.tensor(seeds.concat(), 1, k);
        let mut state = repeat_state(&state, k);
        for step in 1..future {
            let ctx = &inputs.future_context[step - 1];
            let context = self.tensor(ctx.repeat(k), channels - 1, k);
            let r = residual(inputs.observed.len() - 1 + step, k);
            let (o, s) = prior::forward(&self.net, Tensor::cat(vec![prev, context], 1), r, &state);
            state = s;
            prev = self.feedback(o.clone());
            for (j, m) in self.maps(o).into_iter().enumerate() {
                maps[j].push(self.heatmap(m, inputs.output_views[step]));
            }
        }
        maps
    }

    /// Runs the observed frames from a zero state: every step's output and the state after the
    /// last (the first future step's output is the last output).
    fn observe(&self, inputs: &EpisodeInputs) -> (Vec<Tensor<4>>, NetState) {
        let n = self.config.grid_size;
        let channels = self.config.input_channels();
        let mut state = self.net.zero_state(1, n, n, &self.device);
        let mut outs = Vec::with_capacity(inputs.observed.len());
        for (i, x) in inputs.observed.iter().enumerate() {
            let residual = inputs.residual.get(i).map(|r| self.tensor(r.clone(), 1, 1));
            let (o, next) = prior::forward(&self.net, self.tensor(x.clone(), channels, 1), residual, &state);
            state = next;
            outs.push(o);
        }
        (outs, state)
    }

    /// The map of every observed step of `q`, each predicting the next frame from the true
    /// observed input (in [`Query::prediction_view`]); the last is the first future step's. Set
    /// beside the rollout's errors they tell a network that cannot predict one frame ahead
    /// from one that drifts on its own feedback.
    pub fn one_step_maps(&self, q: &Query) -> Vec<Heatmap> {
        let (outs, _) = self.observe(&self.builder.inputs(q));
        outs.into_iter().enumerate().map(|(s, o)| self.heatmap(self.maps(o).remove(0), q.prediction_view(s))).collect()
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
    let mut out = Vec::with_capacity(maps.len() * rasterizer.spec.cells());
    for m in maps {
        let map = Heatmap { spec: model.grid(), view: identity, data: m.clone() };
        let p = decoding.position(&map);
        let (col, row) = model.grid().local_to_cell_coords(p);
        out.extend(prior::gaussian_at_cell(rasterizer, col, row));
    }
    out
}

fn repeat_state(state: &NetState, k: usize) -> NetState {
    let rep = |s: &crate::network::LstmState| crate::network::LstmState {
        h: s.h.clone().repeat_dim(0, k),
        c: s.c.clone().repeat_dim(0, k),
    };
    NetState {
        mid: state.mid.as_ref().map(rep),
        skip1: state.skip1.as_ref().map(rep),
        skip2: state.skip2.as_ref().map(rep),
    }
}

impl Predictor for InferPredictor {
    fn name(&self) -> String {
        self.config.net.architecture.name().to_string()
    }

    fn predict(&self, q: &Query) -> infer_eval::Result<Prediction> {
        let inputs = self.builder.inputs(q);
        let maps = self.rollout(&inputs, q.future_len());
        let trajectories = maps
            .iter()
            .map(|hyp| hyp.iter().enumerate().map(|(step, m)| q.to_scoring(step, self.decoding.position(m))).collect())
            .collect();
        // The suite decodes heatmaps under `paper` the official way (cell-centre argmax after
        // upsampling); logits maps are decoded here, below the cell size, so only positions go.
        let heatmaps = match self.config.map_kind() {
            MapKind::Likelihood => maps.into_iter().next(),
            MapKind::Logits => None,
        };
        Ok(Prediction { trajectories, heatmaps })
    }
}
