//! The paper's Markov baseline: a discrete Bayes filter over a grid with a constant-velocity
//! motion model (Thrun et al., *Probabilistic Robotics*, ch. 4).

use nalgebra::{Point2, Vector2};

use infer_sim::{GridSpec, Pose2};

use crate::error::Result;
use crate::heatmap::Heatmap;
use crate::predictor::{Prediction, Predictor, Query};

use super::observed_velocity;

/// A histogram filter over the VoI's position.
///
/// The grid is laid along the VoI's expected path (from its first observed position to its
/// constant-velocity end point, with a margin), so it stays small at any speed. Each step
/// shifts the belief by the velocity (bilinear, sub-cell) and blurs it with Gaussian process
/// noise; observed steps multiply in a Gaussian measurement likelihood. As in the paper, the
/// filter uses no map (a road prior that down-weighted off-road cells each step was measured
/// on the KITTI folder and made every horizon worse: road rasters from accumulated LiDAR have
/// holes, and parked or turning vehicles sit on their edges).
#[derive(Clone, Debug)]
pub struct MarkovFilter {
    /// Cell size, metres.
    pub resolution: f64,
    /// Process noise: standard deviation added per square-root second, metres.
    pub process_noise: f64,
    /// Measurement noise of observed positions, metres.
    pub measurement_sigma: f64,
    /// Baseline of the velocity estimate, seconds.
    pub window_s: f64,
    /// Lateral half-width of the grid, metres.
    pub half_width: f64,
    /// Margin before the start and after the end of the expected path, metres.
    pub margin: f64,
    /// Suppression radius between the K peaks used as trajectory hypotheses, metres.
    pub nms_radius: f64,
    /// Number of hypotheses returned.
    pub k: usize,
}

impl Default for MarkovFilter {
    fn default() -> Self {
        Self {
            resolution: 0.5,
            process_noise: 1.0,
            measurement_sigma: 0.25,
            window_s: 0.5,
            half_width: 16.0,
            margin: 8.0,
            nms_radius: 2.0,
            k: 5,
        }
    }
}

/// A belief over the filter's grid.
struct Belief {
    spec: GridSpec,
    view: Pose2,
    p: Vec<f32>,
    scratch: Vec<f32>,
}

impl Belief {
    fn cell_coords(&self, world: Point2<f64>) -> (f64, f64) {
        self.spec.local_to_cell_coords(self.view.to_local(world))
    }

    fn normalise(&mut self) -> bool {
        let s: f64 = self.p.iter().map(|v| *v as f64).sum();
        if s <= 1e-30 || !s.is_finite() {
            return false;
        }
        let inv = (1.0 / s) as f32;
        self.p.iter_mut().for_each(|v| *v *= inv);
        true
    }

    /// Sets the belief to a Gaussian of `sigma` metres around `world`.
    fn gaussian(&mut self, world: Point2<f64>, sigma: f64) {
        let (u, v) = self.cell_coords(world);
        let s2 = 2.0 * (sigma / self.spec.resolution).powi(2);
        let cols = self.spec.cols;
        for (i, x) in self.p.iter_mut().enumerate() {
            let (du, dv) = ((i % cols) as f64 + 0.5 - u, (i / cols) as f64 + 0.5 - v);
            *x = (-(du * du + dv * dv) / s2).exp() as f32;
        }
        if !self.normalise() {
            // The point is off the grid: fall back to a uniform belief.
            let uniform = 1.0 / self.p.len() as f32;
            self.p.fill(uniform);
        }
    }

    /// Motion update: shift by a world displacement, then blur by `sigma` metres.
    fn predict(&mut self, displacement: Vector2<f64>, sigma: f64) {
        let (rows, cols) = (self.spec.rows, self.spec.cols);
        let du = displacement.dot(&self.view.forward()) / self.spec.resolution;
        let dv = -displacement.dot(&self.view.left()) / self.spec.resolution;
        // new(r, c) = old(r - dv, c - du), bilinear; mass shifted in from outside is zero.
        let (fu, fv) = (du.floor(), dv.floor());
        let (wu, wv) = ((du - fu) as f32, (dv - fv) as f32);
        let (iu, iv) = (fu as i64, fv as i64);
        let get = |p: &[f32], r: i64, c: i64| {
            if r < 0 || c < 0 || r >= rows as i64 || c >= cols as i64 { 0.0 } else { p[r as usize * cols + c as usize] }
        };
        for r in 0..rows as i64 {
            for c in 0..cols as i64 {
                let (r0, c0) = (r - iv, c - iu);
                let v = get(&self.p, r0, c0) * (1.0 - wu) * (1.0 - wv)
                    + get(&self.p, r0, c0 - 1) * wu * (1.0 - wv)
                    + get(&self.p, r0 - 1, c0) * (1.0 - wu) * wv
                    + get(&self.p, r0 - 1, c0 - 1) * wu * wv;
                self.scratch[r as usize * cols + c as usize] = v;
            }
        }
        std::mem::swap(&mut self.p, &mut self.scratch);
        self.blur(sigma / self.spec.resolution);
    }

    /// Separable Gaussian blur, `sigma` in cells.
    fn blur(&mut self, sigma: f64) {
        if sigma < 1e-3 {
            return;
        }
        let radius = (3.0 * sigma).ceil() as i64;
        let kernel: Vec<f32> =
            (-radius..=radius).map(|d| (-(d * d) as f64 / (2.0 * sigma * sigma)).exp() as f32).collect();
        let ksum: f32 = kernel.iter().sum();
        let kernel: Vec<f32> = kernel.iter().map(|k| k / ksum).collect();
        let (rows, cols) = (self.spec.rows as i64, self.spec.cols as i64);
        for pass in 0..2 {
            let (src, dst) = (&self.p, &mut self.scratch);
            for r in 0..rows {
                for c in 0..cols {
                    let mut acc = 0.0;
                    for (j, k) in kernel.iter().enumerate() {
                        let d = j as i64 - radius;
                        let (rr, cc) = if pass == 0 { (r, c + d) } else { (r + d, c) };
                        if rr >= 0 && cc >= 0 && rr < rows && cc < cols {
                            acc += k * src[(rr * cols + cc) as usize];
                        }
                    }
                    dst[(r * cols + c) as usize] = acc;
                }
            }
            std::mem::swap(&mut self.p, &mut self.scratch);
        }
    }
}

impl Predictor for MarkovFilter {
    fn name(&self) -> String {
        "markov".into()
    }

    fn predict(&self, q: &Query) -> Result<Prediction> {
        let states = q.observed_states();
        let fps = q.frame_rate();
        let dt = 1.0 / fps;
        let n = states.len();
        let v = observed_velocity(&states, fps, self.window_s);
        let start = states[0].position;
        let end = states[n - 1].position + v * (q.future_len() as f64 * dt);
        let path = end - start;
        let heading = if path.norm() > 1.0 { path.y.atan2(path.x) } else { states[n - 1].heading };
        let origin = Pose2::new(start.x, start.y, heading);
        let view = Pose2 { position: origin.to_world(Point2::new(-self.margin, 0.0)), heading };
        let rows = (2.0 * self.half_width / self.resolution).ceil() as usize;
        let cols = ((path.norm() + 2.0 * self.margin) / self.resolution).ceil() as usize;
        let spec = GridSpec { rows, cols, resolution: self.resolution };
        let mut b = Belief { spec, view, p: vec![0.0; spec.cells()], scratch: vec![0.0; spec.cells()] };
        let step_sigma = self.process_noise * dt.sqrt();

        // Observed frames: predict with the velocity known so far, then weigh by the measurement.
        b.gaussian(start, self.measurement_sigma);
        let mut likelihood = b.p.clone();
        for i in 1..n {
            let vi = observed_velocity(&states[..i], fps, self.window_s);
            b.predict(vi * dt, step_sigma);
            let mut lk = Belief { spec, view, p: std::mem::take(&mut likelihood), scratch: Vec::new() };
            lk.gaussian(states[i].position, self.measurement_sigma);
            b.p.iter_mut().zip(&lk.p).for_each(|(x, l)| *x *= l);
            if !b.normalise() {
                b.p.copy_from_slice(&lk.p);
            }
            likelihood = lk.p;
        }

        // Future: motion updates only.
        let mut heatmaps = Vec::with_capacity(q.future_len());
        let mut hyps: Vec<Vec<Point2<f64>>> = vec![Vec::new(); self.k];
        for k in 0..q.future_len() {
            b.predict(v * dt, step_sigma);
            let h = Heatmap { spec, view, data: b.p.clone() };
            let peaks = h.peaks(self.k, self.nms_radius);
            for (j, t) in hyps.iter_mut().enumerate() {
                t.push(q.to_scoring(k, peaks[j.min(peaks.len() - 1)]));
            }
            heatmaps.push(h);
        }
        Ok(Prediction { trajectories: hyps, heatmaps: Some(heatmaps) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::testing::scene_with_path;
    use crate::predictor::Protocol;

    #[test]
    fn belief_moves_with_constant_velocity_and_spreads() {
        let (scene, ep) = scene_with_path(60, |t| (10.0 + 10.0 * t, 4.0));
        let q = Query::new(&scene, &ep, Protocol::Strict);
        let p = MarkovFilter::default().predict(&q).unwrap();
        let maps = p.heatmaps.as_ref().unwrap();
        for (k, h) in maps.iter().enumerate() {
            let truth = scene.frames[20 + k].agents[0].position;
            let peak = h.cell_world(h.argmax());
            assert!((peak - truth).norm() < 0.8, "step {k}: peak {peak:?} truth {truth:?}");
            let mass: f32 = h.data.iter().sum();
            assert!((mass - 1.0).abs() < 1e-3);
        }
        // Uncertainty grows: the peak value falls with the horizon.
        let peak = |h: &Heatmap| h.data[h.argmax()];
        assert!(peak(&maps[39]) < 0.5 * peak(&maps[0]));
        assert_eq!(p.trajectories.len(), 5);
        assert!((p.trajectories[0][39] - q.to_scoring(39, scene.frames[59].agents[0].position)).norm() < 0.8);
    }
}
