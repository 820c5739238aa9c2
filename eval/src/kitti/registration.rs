//! Registering a raw drive's map frame onto a tracking sequence's pose frame.
//!
//! The same vehicles are seen in both frames (the ego path, and label track `k` as raw track
//! `k+1`), so matched positions give point pairs. A 2D similarity (rotation, uniform scale,
//! translation, with or without a reflection) is fitted in closed form by least squares; a
//! windowed fit around each frame then follows the slow drift of the SLAM poses.

use nalgebra::{Point2, Vector2};
use serde::Serialize;

use infer_sim::Affine2;

/// A matched pair: the same object at the same frame in both frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointPair {
    /// Frame index.
    pub frame: usize,
    /// Position in the source (tracking world) frame.
    pub source: Point2<f64>,
    /// Position in the target (raw drive) frame.
    pub target: Point2<f64>,
}

/// Least-squares similarity mapping `source` onto `target`, proper or reflecting as asked.
///
/// Closed form in 2D: after centring, the best rotation angle is `atan2(Σ x×y, Σ x·y)` and the
/// scale `sqrt((Σ x·y)² + (Σ x×y)²) / Σ|x|²`; a reflection is fitted by mirroring `y` of the
/// source first. Returns `None` for fewer than two distinct source points. Weights scale each
/// pair's influence.
pub fn fit_similarity(pairs: &[PointPair], weights: Option<&[f64]>, reflect: bool) -> Option<Affine2> {
    let w = |i: usize| weights.map_or(1.0, |w| w[i]);
    let total: f64 = (0..pairs.len()).map(w).sum();
    if pairs.len() < 2 || total <= 0.0 {
        return None;
    }
    let flip = |p: Point2<f64>| if reflect { Vector2::new(p.x, -p.y) } else { p.coords };
    let (mut ms, mut mt) = (Vector2::zeros(), Vector2::zeros());
    for (i, p) in pairs.iter().enumerate() {
        ms += flip(p.source) * w(i);
        mt += p.target.coords * w(i);
    }
    ms /= total;
    mt /= total;
    let (mut dot, mut cross, mut norm) = (0.0, 0.0, 0.0);
    for (i, p) in pairs.iter().enumerate() {
        let x = flip(p.source) - ms;
        let y = p.target.coords - mt;
        dot += w(i) * x.dot(&y);
        cross += w(i) * (x.x * y.y - x.y * y.x);
        norm += w(i) * x.norm_squared();
    }
    if norm < 1e-9 {
        return None;
    }
    let angle = cross.atan2(dot);
    let scale = dot.hypot(cross) / norm;
    let lin = Affine2::similarity(scale, angle, reflect, Vector2::zeros()).linear;
    // The translation maps the (unflipped) source centroid onto the target centroid.
    let src_centroid = if reflect { Vector2::new(ms.x, -ms.y) } else { ms };
    Some(Affine2 { linear: lin, translation: mt - lin * src_centroid })
}

/// Residual distances of pairs under a transform.
pub fn residuals(pairs: &[PointPair], t: impl Fn(usize) -> Affine2) -> Vec<f64> {
    pairs.iter().map(|p| (t(p.frame).apply(p.source) - p.target).norm()).collect()
}

/// Median and 90th percentile of residuals, metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ResidualStats {
    /// Median.
    pub median: f64,
    /// 90th percentile.
    pub p90: f64,
}

impl ResidualStats {
    /// Statistics of a set of distances (`None` when empty).
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        let mut v = values.to_vec();
        v.sort_by(|a, b| a.total_cmp(b));
        let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        Some(Self { median: q(0.5), p90: q(0.9) })
    }
}

/// Knobs of [`register`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RegistrationParameters {
    /// Half-width of the window of frames used for each frame's local fit.
    pub window_frames: usize,
    /// A window whose source points spread less than this (RMS distance to their centroid,
    /// metres) falls back to the global fit: too little geometry to pin a rotation.
    pub min_spread: f64,
    /// Pairs farther than this from the global fit are treated as mismatches and dropped
    /// before refitting, as a multiple of the median residual (at least 1 m).
    pub outlier_factor: f64,
}

impl Default for RegistrationParameters {
    fn default() -> Self {
        Self { window_frames: 50, min_spread: 5.0, outlier_factor: 4.0 }
    }
}

/// The outcome of registering one sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct Registration {
    /// One global transform source -> target.
    pub global: Affine2,
    /// Per-frame transforms (the windowed fits), `frames` long.
    pub per_frame: Vec<Affine2>,
    /// Residuals of the global fit over all pairs.
    pub global_residual: ResidualStats,
    /// Residuals of the per-frame fits over all pairs.
    pub windowed_residual: ResidualStats,
    /// Pairs used (after outlier rejection) and pairs given.
    pub pairs_used: (usize, usize),
}

/// Fits a global similarity (choosing the orientation, proper or reflected, with the lower
/// residual), rejects gross mismatches, then fits one window per frame.
pub fn register(pairs: &[PointPair], frames: usize, params: &RegistrationParameters) -> Option<Registration> {
    let best = |ps: &[PointPair]| {
        [false, true]
            .into_iter()
            .filter_map(|r| fit_similarity(ps, None, r).map(|t| (r, t)))
            .map(|(r, t)| {
                let res = ResidualStats::of(&residuals(ps, |_| t)).map_or(f64::INFINITY, |s| s.median);
                (r, t, res)
            })
            .min_by(|a, b| a.2.total_cmp(&b.2))
    };
    let (_, first, med) = best(pairs)?;
    let cut = (med * params.outlier_factor).max(1.0);
    let inliers: Vec<PointPair> =
        pairs.iter().copied().filter(|p| (first.apply(p.source) - p.target).norm() <= cut).collect();
    let (reflect, global, _) = best(&inliers)?;
    let mut per_frame = Vec::with_capacity(frames);
    for f in 0..frames {
        let lo = f.saturating_sub(params.window_frames);
        let hi = f + params.window_frames;
        let window: Vec<PointPair> = inliers.iter().copied().filter(|p| p.frame >= lo && p.frame <= hi).collect();
        // Triangular weights: the frame itself counts most, the window's edges least.
        let weights: Vec<f64> =
            window.iter().map(|p| 1.0 + params.window_frames as f64 - (p.frame as f64 - f as f64).abs()).collect();
        let spread = {
            let n = window.len().max(1) as f64;
            let c = window.iter().fold(Vector2::zeros(), |a, p| a + p.source.coords) / n;
            (window.iter().map(|p| (p.source.coords - c).norm_squared()).sum::<f64>() / n).sqrt()
        };
        let local = if spread >= params.min_spread { fit_similarity(&window, Some(&weights), reflect) } else { None };
        per_frame.push(local.unwrap_or(global));
    }
    Some(Registration {
        global,
        global_residual: ResidualStats::of(&residuals(pairs, |_| global))?,
        windowed_residual: ResidualStats::of(&residuals(pairs, |f| per_frame[f.min(frames - 1)]))?,
        per_frame,
        pairs_used: (inliers.len(), pairs.len()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pairs_under(t: &Affine2, n: usize) -> Vec<PointPair> {
        (0..n)
            .map(|i| {
                let s = Point2::new(i as f64 * 1.7 - 20.0, (i as f64 * 0.37).sin() * 15.0);
                PointPair { frame: i, source: s, target: t.apply(s) }
            })
            .collect()
    }

    #[test]
    fn recovers_a_reflected_scaled_similarity_exactly() {
        let truth = Affine2::similarity(0.97, 2.1, true, Vector2::new(310.0, -45.0));
        let pairs = pairs_under(&truth, 40);
        let fit = fit_similarity(&pairs, None, true).unwrap();
        assert!((fit.linear - truth.linear).norm() < 1e-9 && (fit.translation - truth.translation).norm() < 1e-7);
        // A proper rotation cannot explain a mirrored frame.
        let wrong = fit_similarity(&pairs, None, false).unwrap();
        assert!(ResidualStats::of(&residuals(&pairs, |_| wrong)).unwrap().median > 1.0);
        let reg = register(&pairs, 40, &RegistrationParameters::default()).unwrap();
        assert!(reg.global.is_reflection());
        assert!(reg.global_residual.median < 1e-6 && reg.windowed_residual.p90 < 1e-6);
    }

    #[test]
    fn windowed_fit_follows_drift_and_outliers_are_dropped() {
        // The target frame drifts: rotation grows slowly with the frame index.
        let mut pairs = Vec::new();
        for f in 0..300 {
            let t = Affine2::similarity(1.0, 0.3 + f as f64 * 2e-4, false, Vector2::new(5.0 + f as f64 * 0.01, 0.0));
            for k in 0..3 {
                let s = Point2::new(f as f64 * 0.8 + k as f64 * 12.0, (k as f64 - 1.0) * 9.0);
                pairs.push(PointPair { frame: f, source: s, target: t.apply(s) });
            }
        }
        pairs[10].target.x += 40.0; // a mismatched pair
        let reg = register(&pairs, 300, &RegistrationParameters::default()).unwrap();
        assert!(reg.pairs_used.0 < reg.pairs_used.1);
        assert!(reg.windowed_residual.median < 0.5 * reg.global_residual.median, "{reg:?}");
        assert!(reg.windowed_residual.median < 0.3, "{:?}", reg.windowed_residual);
    }
}
