//! Beyond the paper: what the network is told about the target's motion.
//!
//! Under the `paper` protocol every output is in its own future frame's ego view, so a parked
//! car moves in the grid only because the ego moves, and nothing in the paper's five channels
//! says where the view went (most KITTI sequences have no map that would show it). A network
//! that copies its target channel then scores like the `frozen` baseline. Two extra channels,
//! both drawn in the view of the frame being predicted, close that gap:
//!
//! * **prior**: a target Gaussian at the constant-velocity extrapolation for the frame being
//!   predicted (one step ahead from the latest observed state during the observed frames; `k`
//!   steps ahead of the last observed state in the rollout): exactly the `cv` baseline's
//!   position, so the network only has to learn corrections (braking, turns, parked cars whose
//!   velocity estimate is noise);
//! * **turn** (optional): a target Gaussian at the constant-turn-rate extrapolation (the
//!   `ctrv` baseline's position), a second hypothesis for vehicles in a turn;
//! * **history** (optional): the observed positions of the last 2 s drawn in the same view,
//!   brighter towards the latest, so speed, heading and curvature are visible in the frame of
//!   the output whatever the ego did.
//!
//! With `residual_gain > 0` a log-prior is also added to the network's output logits: `gain`
//! times `-d^2 / (2 sigma^2)` (floored at [`RESIDUAL_FLOOR`]), `d` the distance to the
//! constant-velocity position and `sigma` the label's. Its spatial softmax is the label
//! Gaussian itself at gain 1, so with a zero-initialised classifier the untrained network *is*
//! constant velocity, loss included, and what it learns is a correction in log space (the floor
//! lets a correction put mass anywhere, a few tens of logits away).

use burn::config::Config;
use burn::tensor::activation::softmax;
use burn::tensor::{Tensor, TensorData};
use nalgebra::Point2;

use infer_eval::Query;
use infer_eval::baselines::{ConstantTurnRate, observed_velocity};
use infer_sim::{Pose2, Rasterizer};

use crate::network::{HEAD_CHANNELS, InferNet, MOTION_INPUTS, NetState};

/// The extra channels and the output residual.
#[derive(Config, Debug, PartialEq)]
pub struct PriorConfig {
    /// Baseline of the velocity estimate, seconds (0.5: the `cv` baseline's).
    #[config(default = 0.5)]
    pub window_s: f64,
    /// Also draw the observed track of the last `history_s` seconds (0: no history channel).
    #[config(default = 2.0)]
    pub history_s: f64,
    /// Also draw the constant-turn-rate (`ctrv` baseline) position as a channel: a second
    /// hypothesis the network can learn to prefer on turning vehicles (None: no).
    pub turn_channel: Option<bool>,
    /// Weight of the log-prior added to the output logits (0: input channels only; 1: the
    /// label's own sharpness).
    #[config(default = 1.0)]
    pub residual_gain: f64,
}

impl PriorConfig {
    /// Input channels it adds.
    pub fn extra_channels(&self) -> usize {
        1 + usize::from(self.history_s > 0.0) + usize::from(self.turns())
    }

    /// Whether the turn channel is drawn.
    pub fn turns(&self) -> bool {
        self.turn_channel == Some(true)
    }

    /// Refuses knobs that would silently draw nothing.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.window_s.is_finite() && self.window_s > 0.0) {
            return Err(format!("prior window_s {} must be a positive number of seconds", self.window_s));
        }
        if !(self.history_s.is_finite() && self.history_s >= 0.0) {
            return Err(format!("prior history_s {} must be a non-negative number of seconds", self.history_s));
        }
        if !(self.residual_gain.is_finite() && self.residual_gain >= 0.0) {
            return Err(format!("prior residual_gain {} must be non-negative", self.residual_gain));
        }
        Ok(())
    }

    /// The extra channels of every step of `q` (`observed + future - 1` of them; step `s`
    /// predicts episode frame `s + 1`), each `extra_channels() x rows x cols`, drawn in the
    /// view that step's output is in, and each step's output residual (empty without one).
    pub fn channels(&self, q: &Query, rasterizer: &Rasterizer, views: &[Pose2]) -> PriorMaps {
        let states = q.observed_states();
        let fps = q.frame_rate();
        let (observed, future) = (q.observed_len(), q.future_len());
        let last = observed - 1;
        let cells = rasterizer.spec.cells();
        let history_frames = infer_sim::frames_in(self.history_s, fps);
        let mut residual = Vec::new();
        let mut anchors = Vec::new();
        let extra = (0..observed + future - 1)
            .map(|s| {
                // The latest state the step may use, how far ahead it predicts, and its view.
                let (m, ahead) = if s < last { (s, 1) } else { (last, s - last + 1) };
                let view = views[s];
                let mut out = vec![0.0f32; self.extra_channels() * cells];
                let v = observed_velocity(&states[..=m], fps, self.window_s);
                let at = states[m].position + v * (ahead as f64 / fps);
                rasterizer.draw_gaussian(&mut out[..cells], at, &view);
                let motion = Motion::observed(&states[..=m], fps, self.window_s, ahead as f64 / fps);
                anchors.push(anchor(rasterizer, &view, at, v, states[m].heading, motion));
                if self.residual_gain > 0.0 {
                    residual.push(log_prior(rasterizer, view.to_local(at), self.residual_gain));
                }
                let mut next = cells;
                if history_frames > 0 {
                    let first = m.saturating_sub(history_frames - 1);
                    let n = (m - first + 1) as f32;
                    let channel = &mut out[next..next + cells];
                    for (i, st) in states[first..=m].iter().enumerate() {
                        rasterizer.draw_gaussian_scaled(channel, st.position, &view, (i + 1) as f32 / n);
                    }
                    next += cells;
                }
                if self.turns() {
                    let at = ConstantTurnRate::default().arc(&states[..=m], fps).at(ahead as f64 / fps);
                    rasterizer.draw_gaussian(&mut out[next..next + cells], at, &view);
                }
                out
            })
            .collect();
        PriorMaps { extra, residual, anchors }
    }
}

/// Speed below which the target's heading comes from its footprint rather than from its
/// observed velocity, m/s: the direction of a velocity estimate from 0.5 s of noisy positions
/// of a nearly stopped car is noise.
const HEADING_FROM_VELOCITY: f64 = 1.0;

/// The target's heading (world): the course of its observed velocity `v` at walking pace or
/// more, its footprint's `heading` below.
pub(crate) fn course(v: nalgebra::Vector2<f64>, heading: f64) -> f64 {
    if v.norm() >= HEADING_FROM_VELOCITY { v.y.atan2(v.x) } else { heading }
}

/// Floats in a step's anchor row ([`PriorMaps::anchors`]).
pub const ANCHOR_LEN: usize = 4 + MOTION_INPUTS;

/// What the offset head is told of the target's observed motion and of the step, each scaled
/// to be of order one: constant velocity errs in proportion to the acceleration and turn rate
/// it ignores and to how far ahead it extrapolates, which the map alone does not show the head.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motion {
    /// How far ahead the step extrapolates, seconds.
    pub ahead_s: f64,
    /// Observed speed, m/s.
    pub speed: f64,
    /// Change of the observed speed over the velocity window, m/s^2.
    pub acceleration: f64,
    /// Change of the observed course over the window, rad/s (0 below walking pace, where the
    /// course is noise).
    pub turn_rate: f64,
}

impl Motion {
    /// From `states` (observed, the latest last) at `fps`, velocities over `window_s`.
    pub fn observed(states: &[infer_sim::AgentState], fps: f64, window_s: f64, ahead_s: f64) -> Self {
        let lag = infer_sim::frames_in(window_s, fps).max(1);
        let v1 = observed_velocity(states, fps, window_s);
        let v0 = observed_velocity(&states[..states.len().saturating_sub(lag).max(1)], fps, window_s);
        let dt = lag as f64 / fps;
        let (s1, s0) = (v1.norm(), v0.norm());
        let acceleration = if states.len() > lag + 1 { (s1 - s0) / dt } else { 0.0 };
        let turn_rate = if states.len() > lag + 1 && s1.min(s0) >= HEADING_FROM_VELOCITY {
            infer_sim::wrap_angle(v1.y.atan2(v1.x) - v0.y.atan2(v0.x)) / dt
        } else {
            0.0
        };
        Self { ahead_s, speed: s1, acceleration, turn_rate }
    }

    /// The head's inputs: seconds ahead / 4, speed / 10 m/s, acceleration / 3 m/s^2, turn rate / 0.3 rad/s.
    pub fn scaled(&self) -> [f32; MOTION_INPUTS] {
        [self.ahead_s / 4.0, self.speed / 10.0, self.acceleration / 3.0, self.turn_rate / 0.3].map(|v| v as f32)
    }
}

/// A step's anchor for the [`crate::network::OffsetHead`]: the constant-velocity position `at`
/// (world) and the target's heading, as `[x, y, dx, dy]` in the grid's corner metres (cell
/// coordinates times the resolution, the frame the soft-argmax averages in), then the scaled
/// [`Motion`].
fn anchor(
    rasterizer: &Rasterizer,
    view: &Pose2,
    at: Point2<f64>,
    v: nalgebra::Vector2<f64>,
    heading: f64,
    motion: Motion,
) -> [f32; ANCHOR_LEN] {
    let spec = rasterizer.spec;
    let (u, w) = spec.local_to_cell_coords(view.to_local(at));
    let h = view.heading_to_local(course(v, heading));
    // Local (forward, left) to corner metres flips the second axis (rows grow to the right).
    let [a, b, c, d] = motion.scaled();
    [(u * spec.resolution) as f32, (w * spec.resolution) as f32, h.cos() as f32, -h.sin() as f32, a, b, c, d]
}

/// Per step of an episode: the prior's input channels and its output residual.
#[derive(Clone, Debug, Default)]
pub struct PriorMaps {
    /// `extra_channels() x rows x cols` per step.
    pub extra: Vec<Vec<f32>>,
    /// `rows x cols` per step, added to the output logits; empty without a residual.
    pub residual: Vec<Vec<f32>>,
    /// Per step, the constant-velocity anchor of the offset head (see [`Anchors`]).
    pub anchors: Vec<[f32; ANCHOR_LEN]>,
}

/// A batch's anchors for one step of a network with an [`crate::network::OffsetHead`].
#[derive(Clone, Debug)]
pub struct Anchors {
    /// Constant-velocity positions, `[batch, 2]`, grid corner metres.
    pub at: Tensor<2>,
    /// Unit headings of the targets, `[batch, 2]`, in the same axes.
    pub dir: Tensor<2>,
    /// The scaled [`Motion`], `[batch, MOTION_INPUTS]`.
    pub motion: Tensor<2>,
    /// Cell centres in corner metres, `[cells, 2]`: what the map's softmax averages.
    pub centres: Tensor<2>,
    /// Index of the prior's constant-velocity channel in the input (after the grid channels).
    pub cv_channel: usize,
}

impl Anchors {
    /// From anchor rows ([`PriorMaps::anchors`]).
    pub fn new(rows: &[[f32; ANCHOR_LEN]], centres: Tensor<2>, cv_channel: usize) -> Self {
        let device = centres.device();
        let take = |from: usize, n: usize| {
            let v: Vec<f32> = rows.iter().flat_map(|r| r[from..from + n].to_vec()).collect();
            Tensor::<2>::from_data(TensorData::new(v, [rows.len(), n]), &device)
        };
        Self { at: take(0, 2), dir: take(2, 2), motion: take(4, MOTION_INPUTS), centres, cv_channel }
    }

    /// The row of a batch slot with no track (masked out of the loss): any unit heading will do.
    pub const EMPTY: [f32; ANCHOR_LEN] = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0];
}

/// Centres of the cells of an `n x n` grid as `(col, row)` in metres from the grid's corner,
/// row-major, `[n * n, 2]`: what a map's spatial softmax averages into its expected position.
pub fn cell_centres(n: usize, resolution: f64) -> Vec<f32> {
    (0..n * n)
        .flat_map(|i| [((i % n) as f64 + 0.5) * resolution, ((i / n) as f64 + 0.5) * resolution])
        .map(|v| v as f32)
        .collect()
}

/// The log-prior's floor, in logits: beyond about 6 sigmas of the prior the map is flat, so a
/// correction needs only about this many logits to move the mass there, while the floor's
/// cells together still hold a negligible share (4096 cells x e^-20 ~ 1e-5).
pub const RESIDUAL_FLOOR: f32 = -20.0;

/// `gain * max(-d^2 / (2 sigma^2), floor)` over the grid, `d` the distance of each cell centre
/// to `centre` (grid-local metres) and `sigma` the rasteriser's target sigma.
fn log_prior(rasterizer: &Rasterizer, centre: Point2<f64>, gain: f64) -> Vec<f32> {
    let spec = rasterizer.spec;
    let inv = 1.0 / (2.0 * rasterizer.params.target_sigma * rasterizer.params.target_sigma);
    let mut out = Vec::with_capacity(spec.cells());
    for r in 0..spec.rows {
        for c in 0..spec.cols {
            let d2 = (spec.cell_centre(r, c) - centre).norm_squared();
            out.push(((-d2 * inv) as f32).max(RESIDUAL_FLOOR) * gain as f32);
        }
    }
    out
}

/// One step of `net`: its map, plus the prior's log-prior `residual` when there is one
/// (`[batch, 1, height, width]`, see [`PriorConfig::channels`]), and with an offset head and
/// `anchors` the positions it regresses (`[batch, 2]`, corner metres).
///
/// # Shapes
/// - `x`: `[batch, model.input_channels(), height, width]`; map `[batch, 1, height, width]`
pub fn forward(
    net: &InferNet,
    x: Tensor<4>,
    residual: Option<Tensor<4>>,
    anchors: Option<&Anchors>,
    state: &NetState,
) -> (Tensor<4>, Option<Tensor<2>>, NetState) {
    let (out, features, next) = net.forward_features(x.clone(), state);
    let out = match residual {
        Some(r) => out + r,
        None => out,
    };
    let (Some(head), Some(anchors)) = (net.offset_head(), anchors) else {
        return (out, None, next);
    };
    let [b, _, h, w] = out.dims();
    let (cells, c) = (h * w, HEAD_CHANNELS);
    let q = softmax(out.clone().reshape([b, cells]), 1);
    let mean = q.clone().matmul(anchors.centres.clone());
    let features = features.reshape([b, c, cells]);
    let pooled_q = features.clone().matmul(q.reshape([b, cells, 1])).reshape([b, c]);
    let k = anchors.cv_channel;
    let g = x.slice([0..b, k..k + 1]).reshape([b, cells]);
    // Off the grid the anchor's Gaussian is empty and so is what it pools.
    let g = g.clone() / (g.sum_dim(1) + 1e-6);
    let pooled_cv = features.matmul(g.reshape([b, cells, 1])).reshape([b, c]);
    let dir = anchors.dir.clone();
    // The target's left in corner metres: (forward, left) -> (x, -y) turns left by (dy, -dx).
    let left = Tensor::cat(vec![dir.clone().slice([0..b, 1..2]), dir.clone().slice([0..b, 0..1]).neg()], 1);
    let rel = mean - anchors.at.clone();
    // In tens of metres, so that the head's inputs are of order one.
    let along = (rel.clone() * dir.clone()).sum_dim(1) * 0.1;
    let across = (rel * left.clone()).sum_dim(1) * 0.1;
    let offset = head.forward(Tensor::cat(vec![along, across, anchors.motion.clone(), pooled_q, pooled_cv], 1));
    let position = anchors.at.clone() + dir * offset.clone().slice([0..b, 0..1]) + left * offset.slice([0..b, 1..2]);
    (out, Some(position), next)
}

/// A target Gaussian at each position of `positions` (`[x, y]` pairs in corner metres), one
/// map after another: the offset head's [`crate::config::Feedback::Peak`].
pub fn gaussians_at(rasterizer: &Rasterizer, positions: &[f32]) -> Vec<f32> {
    let res = rasterizer.spec.resolution;
    positions.chunks(2).flat_map(|p| gaussian_at_cell(rasterizer, p[0] as f64 / res, p[1] as f64 / res)).collect()
}

/// A target Gaussian at continuous cell coordinates `(col, row)` of `rasterizer`'s grid: the
/// clean map [`crate::config::Feedback::Peak`] feeds back.
pub fn gaussian_at_cell(rasterizer: &Rasterizer, col: f64, row: f64) -> Vec<f32> {
    let mut out = vec![0.0; rasterizer.spec.cells()];
    // The identity view makes grid-local coordinates world coordinates.
    let local: Point2<f64> = rasterizer.spec.cell_coords_to_local(col, row);
    rasterizer.draw_gaussian(&mut out, local, &Pose2::new(0.0, 0.0, 0.0));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use infer_eval::Episode;
    use infer_eval::baselines::ConstantVelocity;
    use infer_eval::{Predictor, Protocol};
    use infer_sim::{AgentClass, AgentId, AgentState, Frame, GridSpec, Handedness, Provenance, Scene};

    /// Car 1 accelerates along +x while the ego drives along +x at 5 m/s.
    fn scene() -> (Scene, Episode) {
        let scene = Scene {
            provenance: Provenance::new("t", "s"),
            frame_rate: 10.0,
            handedness: Handedness::Right,
            frames: (0..30)
                .map(|f| {
                    let t = f as f64 / 10.0;
                    Frame {
                        time: t,
                        ego: Pose2::new(5.0 * t, 0.0, 0.0),
                        agents: vec![AgentState {
                            id: AgentId(1),
                            class: AgentClass::Car,
                            position: Point2::new(20.0 + 4.0 * t + t * t, 3.0),
                            heading: 0.0,
                            length: 4.0,
                            width: 2.0,
                            speed: None,
                        }],
                    }
                })
                .collect(),
            map: vec![],
        };
        let ep = Episode { scene: 0, sequence: "s".into(), voi: AgentId(1), first_frame: 0, observed: 20, future: 10 };
        (scene, ep)
    }

    fn ego_views(q: &Query) -> Vec<Pose2> {
        (0..q.observed_len() + q.future_len() - 1).map(|s| q.prediction_view(s)).collect()
    }

    fn peak(map: &[f32], spec: &GridSpec) -> Point2<f64> {
        let i = (0..map.len()).max_by(|a, b| map[*a].total_cmp(&map[*b])).unwrap();
        spec.cell_centre(i / spec.cols, i % spec.cols)
    }

    #[test]
    fn the_prior_channel_is_the_cv_baseline_in_each_output_view() {
        let (scene, ep) = scene();
        let spec = GridSpec::square(256, 0.25);
        let r = Rasterizer::new(spec);
        let cfg = PriorConfig::new();
        for protocol in [Protocol::Paper, Protocol::Strict] {
            let q = Query::new(&scene, &ep, protocol);
            let maps = cfg.channels(&q, &r, &ego_views(&q));
            let ch = &maps.extra;
            assert_eq!(maps.residual.len(), 29);
            assert_eq!(ch.len(), 29);
            assert_eq!(ch[0].len(), 2 * spec.cells());
            let cv = ConstantVelocity::default().predict(&q).unwrap().trajectories.remove(0);
            for k in 0..10 {
                let got = peak(&ch[19 + k][..spec.cells()], &spec);
                assert!((got - cv[k]).norm() <= 0.25, "{protocol:?} step {k}: {got} vs {}", cv[k]);
            }
            // The history's brightest cell is the last observed position, in the output view.
            let hist = &ch[25][spec.cells()..];
            let last = q.to_scoring(6, q.observed_states()[19].position);
            assert!((peak(hist, &spec) - last).norm() <= 0.25);
            assert!((hist.iter().cloned().fold(0.0f32, f32::max) - 1.0).abs() < 0.05);
        }
    }

    #[test]
    fn observed_steps_extrapolate_one_frame_from_what_was_seen_so_far() {
        let (scene, ep) = scene();
        let spec = GridSpec::square(256, 0.25);
        let r = Rasterizer::new(spec);
        let q = Query::new(&scene, &ep, Protocol::Paper);
        let ch = PriorConfig::new().with_history_s(0.0).with_residual_gain(0.0).channels(&q, &r, &ego_views(&q));
        assert!(ch.residual.is_empty());
        let ch = ch.extra;
        assert_eq!(ch[0].len(), spec.cells(), "no history channel");
        // Step 10 sees frames 0..=10; velocity over frames 5..=10, one frame ahead, in frame 11's view.
        let states = q.observed_states();
        let v = (states[10].position - states[5].position) * 2.0;
        let want = scene.frames[11].ego.to_local(states[10].position + v * 0.1);
        assert!((peak(&ch[10], &spec) - want).norm() <= 0.25);
        // Step 0 has one state: no velocity, the car stays.
        let want0 = scene.frames[1].ego.to_local(states[0].position);
        assert!((peak(&ch[0], &spec) - want0).norm() <= 0.25);
    }

    #[test]
    fn the_offset_heads_anchor_is_the_cv_position_heading_and_motion_in_corner_metres() {
        let (scene, ep) = scene();
        let spec = GridSpec::square(64, 1.0);
        let r = Rasterizer::new(spec);
        let q = Query::new(&scene, &ep, Protocol::Paper);
        let maps = PriorConfig::new().channels(&q, &r, &ego_views(&q));
        assert_eq!(maps.anchors.len(), 29);
        // The last observed step (19) predicts the first future frame in its scoring view.
        let cv = ConstantVelocity::default().predict(&q).unwrap().trajectories.remove(0);
        let a = maps.anchors[19];
        let (u, v) = spec.local_to_cell_coords(cv[0]);
        assert!((a[0] as f64 - u).abs() < 1e-4 && (a[1] as f64 - v).abs() < 1e-4, "{a:?} vs {}", cv[0]);
        assert_eq!((a[2], a[3]), (1.0, -0.0), "the car heads along the ego's forward axis");
        // x = 20 + 4t + t^2: speed 4 + 2t, acceleration 2 m/s^2 (a 0.5 s difference of 0.5 s
        // chords, exact for a parabola), no turn; one step (0.1 s) ahead, then 10 at the end.
        let m = Motion::observed(&q.observed_states(), 10.0, 0.5, 0.1);
        assert!((m.speed - (4.0 + 2.0 * 1.65)).abs() < 1e-9, "{m:?}");
        assert!((m.acceleration - 2.0).abs() < 1e-9 && m.turn_rate == 0.0, "{m:?}");
        assert_eq!(&a[4..], &m.scaled()[..]);
        assert!((maps.anchors[28][4] - 0.25).abs() < 1e-6, "1 s ahead at the last step: 1 / 4");
        // One observed state: no velocity, so no motion either.
        let still = Motion::observed(&q.observed_states()[..1], 10.0, 0.5, 0.1);
        assert_eq!((still.speed, still.acceleration, still.turn_rate), (0.0, 0.0, 0.0));
    }

    #[test]
    fn the_residual_is_the_label_gaussians_log_at_gain_one() {
        let r = Rasterizer::new(GridSpec::square(64, 1.0));
        let centre = Point2::new(20.3, 4.6);
        let res = log_prior(&r, centre, 1.0);
        // Its softmax is the label's Gaussian (normalised): compare with the rasterised label.
        let mut label = vec![0.0; r.spec.cells()];
        r.draw_gaussian(&mut label, centre, &Pose2::new(0.0, 0.0, 0.0));
        let max = res.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let z: f32 = res.iter().map(|v| (v - max).exp()).sum();
        let zl: f32 = label.iter().sum();
        // The label is cut off at 3 sigma (about 1% of its mass), the log-prior is not.
        let peak = label.iter().copied().fold(0.0f32, f32::max) / zl;
        for (a, b) in res.iter().zip(&label) {
            assert!(((a - max).exp() / z - b / zl).abs() < 0.02 * peak);
        }
        assert_eq!(res.iter().copied().fold(0.0f32, f32::min), RESIDUAL_FLOOR);
        assert!(log_prior(&r, centre, 2.0).iter().zip(&res).all(|(a, b)| (a - 2.0 * b).abs() < 1e-4));
    }

    #[test]
    fn peak_feedback_is_a_target_gaussian_at_the_cell_coordinates() {
        let r = Rasterizer::new(GridSpec::square(64, 1.0));
        let g = gaussian_at_cell(&r, 10.5, 20.5);
        let i = (0..g.len()).max_by(|a, b| g[*a].total_cmp(&g[*b])).unwrap();
        assert_eq!((i / 64, i % 64), (20, 10));
        assert!((g[i] - 1.0).abs() < 1e-6);
    }
}
