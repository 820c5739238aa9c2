//! A learned predictor without the grid: ridge regression on the observed track.

use nalgebra::{DMatrix, DVector, Point2, Rotation2, Vector2};
use serde::{Deserialize, Serialize};

use infer_sim::{AgentState, Scene};

use crate::episodes::Episode;
use crate::error::{EvalError, Result};
use crate::predictor::{Prediction, Predictor, Query};

use super::observed_velocity;

/// Seconds between the track samples it reads and the positions it predicts.
const STEP_S: f64 = 0.1;
/// Observed seconds read before the last observed position (the paper's 2 s of 10 Hz frames
/// reach 1.9 s back).
const HISTORY_S: f64 = 1.9;
/// Furthest prediction, seconds.
const HORIZON_S: f64 = 4.0;
/// Below this speed (m/s) the direction of motion is noise: the track's own heading is used.
const MIN_SPEED: f64 = 1.0;

/// The regularisation strengths [`RidgeTrack::fit`] chooses from on validation tracks.
pub const LAMBDAS: [f64; 7] = [0.01, 0.1, 1.0, 10.0, 100.0, 1_000.0, 10_000.0];

/// Ridge regression from the observed track to the future one, in the target's own frame
/// (origin at its last observed position, x along its direction of motion): it reads the
/// positions of the last 1.9 s every 0.1 s and predicts the offset of each future position,
/// every 0.1 s out to 4 s, from the constant-velocity extrapolation. No map, no other
/// vehicle, no ego: the learned model the grid must beat for the BEV representation to be
/// what helps. Infinite regularisation is constant velocity; trained on the same windows as
/// the networks ([`RidgeTrack::fit`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RidgeTrack {
    /// The regularisation it was fitted with.
    pub lambda: f64,
    /// One regression per predicted time (0.1 s, 0.2 s, ...).
    pub outputs: Vec<RidgeOutput>,
}

/// The regression of one predicted time: `offset = mean_y + W^T (features - mean_x)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RidgeOutput {
    /// Feature means of its training rows.
    pub mean_x: Vec<f64>,
    /// Mean offset (forward, left) of its training rows.
    pub mean_y: [f64; 2],
    /// Weights, feature-major: `weights[2 * i + j]` maps feature `i` to output `j`.
    pub weights: Vec<f64>,
    /// Training rows (windows whose future reaches this time).
    pub rows: usize,
}

/// A fitted [`RidgeTrack`] with how it was chosen.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RidgeFit {
    /// The model.
    pub model: RidgeTrack,
    /// Validation mean error (over every future step of every validation track) at each of
    /// [`LAMBDAS`], metres.
    pub validation_error_m: Vec<f64>,
}

/// What the regression reads and predicts of one window, in the target's frame.
struct Frame {
    origin: Point2<f64>,
    rotation: Rotation2<f64>,
    /// Constant-velocity velocity, local.
    velocity: Vector2<f64>,
    features: Vec<f64>,
}

/// A window as the fit reads it: what it observes, and its true future (seconds after the
/// last observed frame, world position).
type Row = (Frame, Vec<(f64, Point2<f64>)>);

fn frame_of(states: &[AgentState], fps: f64) -> Frame {
    let last = states.last().expect("episodes observe at least one frame");
    let v = observed_velocity(states, fps, 0.5);
    let heading = if v.norm() >= MIN_SPEED { v.y.atan2(v.x) } else { last.heading };
    let rotation = Rotation2::new(heading);
    let to_local = |p: Point2<f64>| rotation.inverse() * (p - last.position);
    let n = states.len();
    let samples = (HISTORY_S / STEP_S).round() as usize;
    let mut features = Vec::with_capacity(2 * samples);
    for j in 1..=samples {
        // Linear interpolation between observed frames at `j` steps back (clamped to the first).
        let idx = ((n - 1) as f64 - j as f64 * STEP_S * fps).max(0.0);
        let (i, frac) = (idx.floor() as usize, idx.fract());
        let a = states[i].position;
        let b = states[(i + 1).min(n - 1)].position;
        let p = to_local(a + (b - a) * frac);
        features.extend([p.x, p.y]);
    }
    Frame { origin: last.position, rotation, velocity: rotation.inverse() * v, features }
}

fn outputs_len() -> usize {
    (HORIZON_S / STEP_S).round() as usize
}

impl RidgeTrack {
    /// Fits one model per strength of [`LAMBDAS`] on `train` windows of `scenes` and keeps the
    /// one with the lowest mean error on the `validation` episodes (world positions, every
    /// future step; the training windows' error when there is no validation track).
    pub fn fit(scenes: &[Scene], train: &[Episode], validation: &[Episode]) -> Result<RidgeFit> {
        let rows = |eps: &[Episode]| -> Vec<Row> {
            eps.iter()
                .map(|e| {
                    let s = &scenes[e.scene];
                    let at = |f: usize| *s.frames[f].agent(e.voi).expect("windows cover runs where the VoI is present");
                    let states: Vec<AgentState> = (e.first_frame..=e.last_observed()).map(at).collect();
                    let future = (0..e.future)
                        .map(|k| ((k + 1) as f64 / s.frame_rate, at(e.future_frame(k)).position))
                        .collect();
                    (frame_of(&states, s.frame_rate), future)
                })
                .collect()
        };
        let (train_rows, val_rows) = (rows(train), rows(validation));
        if train_rows.is_empty() {
            return Err(EvalError::Request("the ridge baseline needs training windows".into()));
        }
        let scored = if val_rows.is_empty() { &train_rows } else { &val_rows };
        let mut best: Option<(f64, RidgeTrack)> = None;
        let mut validation_error_m = Vec::new();
        for lambda in LAMBDAS {
            let model = Self::fit_lambda(&train_rows, lambda)?;
            let err = mean_error(&model, scored);
            validation_error_m.push(err);
            if best.as_ref().is_none_or(|(b, _)| err < *b) {
                best = Some((err, model));
            }
        }
        let model = best.expect("LAMBDAS is not empty").1;
        Ok(RidgeFit { model, validation_error_m })
    }

    fn fit_lambda(rows: &[Row], lambda: f64) -> Result<Self> {
        let d = rows[0].0.features.len();
        let mut outputs = Vec::with_capacity(outputs_len());
        for k in 1..=outputs_len() {
            let tau = k as f64 * STEP_S;
            // Rows whose future reaches tau (interpolated between their frames).
            let data: Vec<(&[f64], Vector2<f64>)> = rows
                .iter()
                .filter_map(|(fr, fut)| {
                    let p = interpolate(fut, tau)?;
                    let local = fr.rotation.inverse() * (p - fr.origin);
                    Some((fr.features.as_slice(), local - fr.velocity * tau))
                })
                .collect();
            if data.is_empty() {
                // No training window reaches this far: the offset of the last fitted time holds.
                let last = outputs
                    .last()
                    .cloned()
                    .ok_or_else(|| EvalError::Request("the ridge baseline's training windows have no future".into()))?;
                outputs.push(last);
                continue;
            }
            let n = data.len() as f64;
            let mean_x: Vec<f64> = (0..d).map(|i| data.iter().map(|(x, _)| x[i]).sum::<f64>() / n).collect();
            let mean_y = data.iter().fold(Vector2::zeros(), |a, (_, y)| a + y) / n;
            let x = DMatrix::from_fn(data.len(), d, |r, c| data[r].0[c] - mean_x[c]);
            let mut gram = x.transpose() * &x;
            for i in 0..d {
                gram[(i, i)] += lambda;
            }
            let chol = gram.cholesky().ok_or_else(|| EvalError::Request("ridge: singular system".into()))?;
            let mut weights = vec![0.0; 2 * d];
            for j in 0..2 {
                let y = DVector::from_fn(data.len(), |r, _| data[r].1[j] - mean_y[j]);
                let w = chol.solve(&(x.transpose() * y));
                for i in 0..d {
                    weights[2 * i + j] = w[i];
                }
            }
            outputs.push(RidgeOutput { mean_x, mean_y: [mean_y.x, mean_y.y], weights, rows: data.len() });
        }
        Ok(RidgeTrack { lambda, outputs })
    }

    /// The predicted offset from constant velocity at `tau` seconds (local metres).
    fn offset(&self, features: &[f64], tau: f64) -> Vector2<f64> {
        let at = |k: usize| -> Vector2<f64> {
            let o = &self.outputs[k];
            let mut y = Vector2::new(o.mean_y[0], o.mean_y[1]);
            for (i, x) in features.iter().enumerate() {
                let dx = x - o.mean_x[i];
                y += Vector2::new(o.weights[2 * i], o.weights[2 * i + 1]) * dx;
            }
            y
        };
        // Between the fitted times linearly, from zero offset at tau = 0; beyond the last, the last.
        let pos = (tau / STEP_S).min(self.outputs.len() as f64);
        let (k, frac) = (pos.floor() as usize, pos.fract());
        let lo = if k == 0 { Vector2::zeros() } else { at(k - 1) };
        if k >= self.outputs.len() || frac == 0.0 {
            return lo;
        }
        lo + (at(k) - lo) * frac
    }

    fn world(&self, fr: &Frame, tau: f64) -> Point2<f64> {
        fr.origin + fr.rotation * (fr.velocity * tau + self.offset(&fr.features, tau))
    }
}

/// The true position at `tau` seconds from `(time, position)` samples, linearly between them
/// (`None` past the last).
fn interpolate(future: &[(f64, Point2<f64>)], tau: f64) -> Option<Point2<f64>> {
    let i = future.iter().position(|(t, _)| *t >= tau - 1e-9)?;
    let (t1, p1) = future[i];
    if (t1 - tau).abs() < 1e-9 || i == 0 {
        return ((t1 - tau).abs() < 1e-9).then_some(p1);
    }
    let (t0, p0) = future[i - 1];
    Some(p0 + (p1 - p0) * ((tau - t0) / (t1 - t0)))
}

fn mean_error(model: &RidgeTrack, rows: &[Row]) -> f64 {
    let per_track: Vec<f64> = rows
        .iter()
        .map(|(fr, fut)| {
            fut.iter().map(|(t, p)| (model.world(fr, *t) - p).norm()).sum::<f64>() / fut.len().max(1) as f64
        })
        .collect();
    per_track.iter().sum::<f64>() / per_track.len().max(1) as f64
}

impl Predictor for RidgeTrack {
    fn name(&self) -> String {
        "ridge".into()
    }

    fn predict(&self, q: &Query) -> Result<Prediction> {
        let fps = q.frame_rate();
        let fr = frame_of(&q.observed_states(), fps);
        let traj = (0..q.future_len()).map(|k| q.to_scoring(k, self.world(&fr, (k + 1) as f64 / fps))).collect();
        Ok(Prediction { trajectories: vec![traj], heatmaps: None })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::testing::scene_with_path;
    use crate::predictor::Protocol;

    /// Windows of many cars, each on a circle of its own radius (a learnable turn that constant
    /// velocity misses), as one scene per car.
    fn turning(n: usize) -> (Vec<Scene>, Vec<Episode>) {
        (0..n)
            .map(|i| {
                let (radius, speed) = (20.0 + 3.0 * i as f64, 8.0 + 0.2 * i as f64);
                let (scene, mut ep) = scene_with_path(60, move |t| {
                    let a = speed * t / radius;
                    (radius * a.sin(), radius * (1.0 - a.cos()))
                });
                ep.scene = i;
                (scene, ep)
            })
            .unzip()
    }

    #[test]
    fn it_learns_a_turn_constant_velocity_misses_and_is_cv_when_regularised_away() {
        let (scenes, eps) = turning(24);
        let (train, val) = eps.split_at(16);
        let val: Vec<Episode> = val.to_vec();
        let fit = RidgeTrack::fit(&scenes, train, &val).unwrap();
        assert_eq!(fit.validation_error_m.len(), LAMBDAS.len());
        let err = |p: &dyn Predictor| -> f64 {
            val.iter()
                .map(|e| {
                    let q = Query::new(&scenes[e.scene], e, Protocol::Strict);
                    let t = &p.predict(&q).unwrap().trajectories[0];
                    let truth = scenes[e.scene].frames[e.future_frame(e.future - 1)].agents[0].position;
                    (q.last_pose().to_local(truth) - t[e.future - 1]).norm()
                })
                .sum::<f64>()
                / val.len() as f64
        };
        let cv = crate::baselines::ConstantVelocity::default();
        let (ridge_err, cv_err) = (err(&fit.model), err(&cv));
        assert!(ridge_err < 0.25 * cv_err, "ridge {ridge_err:.3} m, cv {cv_err:.3} m at 4 s");
        // With an enormous strength the offsets are their means: straight tracks give cv.
        let (scenes, eps) = (0..6)
            .map(|i| {
                let (s, mut e) = scene_with_path(60, move |t| (5.0 + (6.0 + i as f64) * t, 1.0));
                e.scene = i;
                (s, e)
            })
            .unzip::<_, _, Vec<_>, Vec<_>>();
        let rows: Vec<_> = eps
            .iter()
            .map(|e| {
                let s = &scenes[e.scene];
                let states: Vec<AgentState> = (0..20).map(|f| s.frames[f].agents[0]).collect();
                let fut = (0..e.future)
                    .map(|k| ((k + 1) as f64 / 10.0, s.frames[e.future_frame(k)].agents[0].position))
                    .collect();
                (frame_of(&states, 10.0), fut)
            })
            .collect::<Vec<_>>();
        let straight = RidgeTrack::fit_lambda(&rows, 1e12).unwrap();
        let q = Query::new(&scenes[0], &eps[0], Protocol::Strict);
        let (a, b) = (&straight.predict(&q).unwrap().trajectories[0], &cv.predict(&q).unwrap().trajectories[0]);
        assert!(a.iter().zip(b).all(|(x, y)| (x - y).norm() < 1e-6));
        // The fitted model round-trips through JSON.
        let json = serde_json::to_string(&fit).unwrap();
        assert_eq!(serde_json::from_str::<RidgeFit>(&json).unwrap(), fit);
    }
}
