//! Constant velocity through a Kalman filter: the smoothed-velocity baseline.

use nalgebra::{Matrix2, Point2, Vector2};
use serde::{Deserialize, Serialize};

use infer_sim::Scene;

use crate::episodes::Episode;
use crate::error::Result;
use crate::predictor::{Prediction, Predictor, Query};

/// A constant-velocity Kalman filter run over the whole observed track, each axis on its own
/// (position and velocity; white-noise acceleration of spectral density `accel_psd`, position
/// measurements of standard deviation `position_std_m`), then extrapolated with its final
/// velocity estimate. Where [`super::ConstantVelocity`] differences the last 0.5 s, this
/// weighs every observed position by how much the noise model trusts it, so label jitter moves
/// the velocity less and a steady change of speed is followed. The noise is fitted to training
/// tracks by [`KalmanFilter::fit`] (`infer benchmark` fits it on each fold's training windows);
/// the defaults, which `--model kalman` uses, are its fit on the training windows of the
/// default split (KITTI, trajectories, fold seed 0, test fold 0, validation fold 1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct KalmanFilter {
    /// Spectral density of the white-noise acceleration, m^2/s^3 (larger: quicker to follow
    /// a change of velocity, noisier).
    pub accel_psd: f64,
    /// Standard deviation of an observed position, metres.
    pub position_std_m: f64,
}

impl Default for KalmanFilter {
    fn default() -> Self {
        Self { accel_psd: 100.0, position_std_m: FIT_POSITION_STD_M }
    }
}

/// The spectral densities [`KalmanFilter::fit`] tries, from a parked car's jitter to hard
/// braking. The predicted mean depends on the noise only through the ratio of the
/// acceleration's spectral density to the position variance (the filter's time constant), so
/// the fit varies the one at [`FIT_POSITION_STD_M`].
pub const ACCEL_PSD: [f64; 13] = [0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1_000.0, 3_000.0, 10_000.0];
/// The position noise the fit holds (about KITTI's label jitter).
pub const FIT_POSITION_STD_M: f64 = 0.3;

impl KalmanFilter {
    /// Final position and velocity estimates (world) after filtering `positions` taken `1 /
    /// fps` apart, oldest first.
    pub fn filter(&self, positions: &[Point2<f64>], fps: f64) -> (Point2<f64>, Vector2<f64>) {
        let dt = 1.0 / fps;
        let f = Matrix2::new(1.0, dt, 0.0, 1.0);
        let q = self.accel_psd * Matrix2::new(dt.powi(3) / 3.0, dt * dt / 2.0, dt * dt / 2.0, dt);
        let r = self.position_std_m * self.position_std_m;
        let mut out = [(0.0, 0.0); 2];
        for (axis, o) in out.iter_mut().enumerate() {
            let z = |i: usize| positions[i][axis];
            // Started at the first position and the first difference, with the variance that
            // difference has, so the first steps follow the data instead of a made-up prior.
            let v0 = if positions.len() > 1 { (z(1) - z(0)) * fps } else { 0.0 };
            let mut x = Vector2::new(z(0), v0);
            let mut p = Matrix2::new(r, 0.0, 0.0, 2.0 * r * fps * fps + self.accel_psd * dt);
            for i in 1..positions.len() {
                x = f * x;
                p = f * p * f.transpose() + q;
                let s = p[(0, 0)] + r;
                let k = Vector2::new(p[(0, 0)], p[(1, 0)]) / s;
                x += k * (z(i) - x[0]);
                p -= k * Vector2::new(p[(0, 0)], p[(0, 1)]).transpose();
            }
            *o = (x[0], x[1]);
        }
        (Point2::new(out[0].0, out[1].0), Vector2::new(out[0].1, out[1].1))
    }

    /// The noise, among a grid from a parked car's jitter to hard braking ([`ACCEL_PSD`] at
    /// [`FIT_POSITION_STD_M`]), whose extrapolation has the lowest mean error over every future
    /// step of `windows` (training windows of `scenes`, world positions; ties go to the first,
    /// smoothest setting).
    pub fn fit(scenes: &[Scene], windows: &[Episode]) -> Self {
        // Each window's observed and future positions (world) and its frame rate.
        type Track = (Vec<Point2<f64>>, Vec<Point2<f64>>, f64);
        let tracks: Vec<Track> = windows
            .iter()
            .map(|e| {
                let s = &scenes[e.scene];
                let at =
                    |f: usize| s.frames[f].agent(e.voi).expect("windows cover runs where the VoI is present").position;
                let observed = (e.first_frame..=e.last_observed()).map(at).collect();
                let future = (0..e.future).map(|k| at(e.future_frame(k))).collect();
                (observed, future, s.frame_rate)
            })
            .collect();
        let cost = |kf: &KalmanFilter| -> f64 {
            tracks
                .iter()
                .map(|(obs, fut, fps)| {
                    let (x, v) = kf.filter(obs, *fps);
                    let errs: f64 =
                        fut.iter().enumerate().map(|(k, p)| (x + v * ((k + 1) as f64 / fps) - p).norm()).sum();
                    errs / fut.len().max(1) as f64
                })
                .sum::<f64>()
        };
        let mut best = (f64::INFINITY, Self::default());
        for accel_psd in ACCEL_PSD {
            let kf = KalmanFilter { accel_psd, position_std_m: FIT_POSITION_STD_M };
            let c = cost(&kf);
            if c < best.0 {
                best = (c, kf);
            }
        }
        best.1
    }
}

impl Predictor for KalmanFilter {
    fn name(&self) -> String {
        "kalman".into()
    }

    fn predict(&self, q: &Query) -> Result<Prediction> {
        let positions: Vec<Point2<f64>> = q.observed_states().iter().map(|s| s.position).collect();
        let (x, v) = self.filter(&positions, q.frame_rate());
        Ok(super::straight_line(q, x, v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::testing::scene_with_path;
    use crate::predictor::Protocol;

    #[test]
    fn straight_constant_speed_motion_is_predicted_exactly() {
        let (scene, ep) = scene_with_path(60, |t| (10.0 + 8.0 * t, 3.0 - 1.0 * t));
        let q = Query::new(&scene, &ep, Protocol::Strict);
        let p = KalmanFilter::default().predict(&q).unwrap();
        let last = p.trajectories[0].last().unwrap();
        assert!((last.x - (10.0 + 8.0 * 5.9)).abs() < 1e-6 && (last.y - (3.0 - 5.9)).abs() < 1e-6, "{last}");
    }

    #[test]
    fn jitter_moves_its_velocity_less_than_a_difference() {
        // 10 m/s along x with +-0.3 m of alternating jitter: the last 0.5 s difference sees
        // 0 or 1.2 m/s of it, the filter far less.
        let (scene, ep) = scene_with_path(60, |t| {
            let f = (t * 10.0).round() as i64;
            (10.0 * t, if f % 2 == 0 { 0.3 } else { -0.3 })
        });
        let positions: Vec<Point2<f64>> = (0..20).map(|f| scene.frames[f].agents[0].position).collect();
        let (_, v) = KalmanFilter { accel_psd: 1.0, position_std_m: 0.3 }.filter(&positions, 10.0);
        let cv =
            super::super::observed_velocity(&(0..20).map(|f| scene.frames[f].agents[0]).collect::<Vec<_>>(), 10.0, 0.5);
        assert!((v.x - 10.0).abs() < 0.3, "{v}");
        assert!(v.y.abs() < 0.5 * cv.y.abs(), "kalman {v}, difference {cv}");
        let _ = ep;
    }

    #[test]
    fn the_fit_picks_heavy_smoothing_for_jittered_straight_tracks_and_a_quick_filter_for_braking() {
        let jitter = |t: f64| {
            let f = (t * 10.0).round() as i64;
            (10.0 * t, if f % 2 == 0 { 0.4 } else { -0.4 })
        };
        let (scene, ep) = scene_with_path(60, jitter);
        let smooth = KalmanFilter::fit(std::slice::from_ref(&scene), std::slice::from_ref(&ep));
        // Braking hard from 15 m/s at 4 m/s^2 over the observed part, then stopping.
        let brake = |t: f64| {
            let t = t.min(3.75);
            (15.0 * t - 2.0 * t * t, 0.0)
        };
        let (scene, ep) = scene_with_path(60, brake);
        let quick = KalmanFilter::fit(std::slice::from_ref(&scene), std::slice::from_ref(&ep));
        assert!(smooth.accel_psd < quick.accel_psd, "{smooth:?} {quick:?}");
    }
}
