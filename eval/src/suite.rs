//! The ADE suite: runs a predictor over episodes and scores it the same way for everyone.

use nalgebra::Point2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use infer_sim::{GridSpec, Scene};

use crate::episodes::Episode;
use crate::error::{EvalError, Result};
use crate::heatmap::Heatmap;
use crate::metrics::{TrackErrors, TrackHorizon, bootstrap_mean, track_horizon};
use crate::predictor::{Prediction, Predictor, Protocol, Query};
use crate::report::{AdeReport, ErrorHistogram, FoldRow, HorizonRow};
use crate::setup::{DataDescription, SuiteConfig};

/// Scores `predictor` on `episodes` (with fold index `folds[i]` for episode `i`).
///
/// `progress` is called once per finished episode (episodes run in parallel).
pub fn evaluate(
    predictor: &dyn Predictor,
    scenes: &[Scene],
    episodes: &[Episode],
    folds: &[usize],
    data: &DataDescription,
    cfg: &SuiteConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<AdeReport> {
    Ok(evaluate_observed(predictor, scenes, scenes, episodes, folds, data, cfg, progress)?.0)
}

/// One scored track's results, for statistics of one's own (`infer eval --per-track`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrackResult {
    /// Its sequence (KITTI sequence, raw drive or synthetic scene).
    pub sequence: String,
    /// Track id of the vehicle of interest.
    pub vehicle: u32,
    /// Index of the first observed frame in the scene.
    pub first_frame: usize,
    /// Its fold.
    pub fold: usize,
    /// The scene's frame rate, Hz.
    pub frame_rate: f64,
    /// Top-1 ADE at each of the suite's horizons (None where the track does not reach it).
    pub ade_m: Vec<Option<f64>>,
    /// Top-1 error at each horizon's last step (FDE).
    pub fde_m: Vec<Option<f64>>,
    /// Top-1 error at every future step, metres.
    pub step_errors_m: Vec<f64>,
}

/// [`evaluate`] where the predictor observes `observed[i]` (a degraded copy of `scenes[i]`, see
/// [`crate::observation`]) while it is scored against `scenes[i]`; also returns each track's
/// results (in the order of `episodes`).
#[allow(clippy::too_many_arguments)]
pub fn evaluate_observed(
    predictor: &dyn Predictor,
    scenes: &[Scene],
    observed: &[Scene],
    episodes: &[Episode],
    folds: &[usize],
    data: &DataDescription,
    cfg: &SuiteConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<(AdeReport, Vec<TrackResult>)> {
    if episodes.is_empty() {
        return Err(EvalError::Request(
            "no trajectories to score (check the data folder and the episode filter)".into(),
        ));
    }
    let name = predictor.name();
    let errors = track_errors(predictor, scenes, observed, episodes, cfg, progress)?;
    // Per track and horizon, once: horizons are seconds, converted with each track's own frame
    // rate, so scenes of different rates can be scored together.
    let per_track: Vec<Vec<Option<TrackHorizon>>> = errors
        .iter()
        .zip(episodes)
        .map(|(e, ep)| {
            let fps = scenes[ep.scene].frame_rate;
            cfg.horizons_s.iter().map(|h| track_horizon(e, infer_sim::frames_in(*h, fps))).collect()
        })
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut horizons = Vec::new();
    for (hi, h) in cfg.horizons_s.iter().enumerate() {
        let rows: Vec<TrackHorizon> = per_track.iter().filter_map(|t| t[hi]).collect();
        if rows.is_empty() {
            continue;
        }
        let mut est = |f: fn(&TrackHorizon) -> f64| {
            bootstrap_mean(&rows.iter().map(f).collect::<Vec<_>>(), cfg.bootstrap, &mut rng)
        };
        horizons.push(HorizonRow {
            horizon_s: *h,
            n_tracks: rows.len(),
            ade: est(|r| r.ade),
            ade_topk: est(|r| r.ade_topk),
            fde: est(|r| r.fde),
            hit_1m: est(|r| r.hit_1m),
            hit_2m: est(|r| r.hit_2m),
            min_ade: est(|r| r.min_ade),
            min_fde: est(|r| r.min_fde),
            miss_2m: est(|r| r.miss_2m),
        });
    }
    let fold_rows: Vec<FoldRow> = (0..data.folds)
        .map(|f| {
            let mine: Vec<&Vec<Option<TrackHorizon>>> =
                per_track.iter().zip(folds).filter(|(_, g)| **g == f).map(|(t, _)| t).collect();
            let per = |pick: fn(&TrackHorizon) -> f64| -> Vec<Option<f64>> {
                (0..cfg.horizons_s.len())
                    .map(|hi| {
                        let v: Vec<f64> = mine.iter().filter_map(|t| t[hi]).map(|r| pick(&r)).collect();
                        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
                    })
                    .collect()
            };
            FoldRow { fold: f, n_tracks: mine.len(), ade: per(|r| r.ade), ade_topk: per(|r| r.ade_topk) }
        })
        .collect();
    let longest = cfg.horizons_s.iter().copied().fold(0.0, f64::max);
    let steps = errors.iter().zip(episodes).flat_map(|(e, ep)| {
        let n = infer_sim::frames_in(longest, scenes[ep.scene].frame_rate);
        e.top1.iter().take(n).copied()
    });
    let fps = scenes[episodes[0].scene].frame_rate;
    let mut report = AdeReport::new(name, cfg, data, episodes.len(), fps, horizons, fold_rows);
    report.step_errors = ErrorHistogram::new(steps, 0.25, 41);
    let tracks = episodes
        .iter()
        .zip(folds)
        .zip(errors.iter().zip(&per_track))
        .map(|((ep, fold), (e, rows))| TrackResult {
            sequence: ep.sequence.clone(),
            vehicle: ep.voi.0,
            first_frame: ep.first_frame,
            fold: *fold,
            frame_rate: scenes[ep.scene].frame_rate,
            ade_m: rows.iter().map(|r| r.map(|r| r.ade)).collect(),
            fde_m: rows.iter().map(|r| r.map(|r| r.fde)).collect(),
            step_errors_m: e.top1.clone(),
        })
        .collect();
    Ok((report, tracks))
}

/// Every scored track's results and what scored them: the JSON form of `infer eval
/// --per-track`, which the sweeps' workers write and their verdicts read.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrackResults {
    /// The predictor's name, as its report gives it.
    pub predictor: String,
    /// The horizons of `ade_m` and `fde_m`, seconds.
    pub horizons_s: Vec<f64>,
    /// The tracks, in the order they were scored.
    pub tracks: Vec<TrackResult>,
}

impl TrackResults {
    /// The file's text (pretty JSON).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("track results serialise")
    }
}

/// Per-track results as CSV: one row per track, its ADE and FDE at each horizon (empty where
/// the track does not reach it); per-step errors are in the JSON form only.
pub fn tracks_csv(tracks: &[TrackResult], horizons_s: &[f64]) -> String {
    let mut out = String::from("sequence,vehicle,first_frame,fold,frame_rate_hz");
    for h in horizons_s {
        out += &format!(",ade_{h}s_m");
    }
    for h in horizons_s {
        out += &format!(",fde_{h}s_m");
    }
    out.push('\n');
    let cell = |v: &Option<f64>| v.map_or(String::new(), |v| format!("{v:.6}"));
    for t in tracks {
        out += &format!("{},{},{},{},{}", t.sequence, t.vehicle, t.first_frame, t.fold, t.frame_rate);
        for v in t.ade_m.iter().chain(&t.fde_m) {
            out += &format!(",{}", cell(v));
        }
        out.push('\n');
    }
    out
}

/// The per-step errors of `predictor` on each of `episodes` (in order), observed through
/// `observed` and scored against `scenes`: what [`evaluate_observed`] aggregates, and what a
/// paired comparison of two predictors on the same tracks needs ([`crate::paired`]).
pub fn track_errors(
    predictor: &dyn Predictor,
    scenes: &[Scene],
    observed: &[Scene],
    episodes: &[Episode],
    cfg: &SuiteConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<TrackErrors>> {
    if observed.len() != scenes.len() || observed.iter().zip(scenes).any(|(o, s)| o.frames.len() != s.frames.len()) {
        return Err(EvalError::Request("observed scenes must match the scored scenes frame for frame".into()));
    }
    if cfg.k == 0 {
        return Err(EvalError::Request("K must be at least 1".into()));
    }
    let queries: Vec<Query> =
        episodes.iter().map(|ep| Query::observing(&scenes[ep.scene], &observed[ep.scene], ep, cfg.protocol)).collect();
    predicted(predictor, &queries, |q, pred| {
        let ep = q.episode();
        let e = score(q, &scenes[ep.scene], ep, &pred, cfg);
        progress();
        e
    })
}

/// `then` of each of `queries` with `predictor`'s validated prediction of it, in order. A
/// predictor that batches ([`Predictor::batch_size`] above 1) gets its batches one after
/// another (each runs in parallel inside); any other predicts the queries one at a time in
/// parallel. Predictions are dropped batch by batch, so a long run never holds every map.
pub(crate) fn predicted<T: Send>(
    predictor: &dyn Predictor,
    queries: &[Query],
    then: impl Fn(&Query, Prediction) -> T + Sync,
) -> Result<Vec<T>> {
    let name = predictor.name();
    let checked = |q: &Query, pred: Result<Prediction>| -> Result<T> {
        let pred = pred?;
        pred.validate(q, &name)?;
        Ok(then(q, pred))
    };
    let batch = predictor.batch_size();
    if batch <= 1 {
        return queries.par_iter().map(|q| checked(q, predictor.predict(q))).collect();
    }
    let mut out = Vec::with_capacity(queries.len());
    for chunk in queries.chunks(batch) {
        let preds = predictor.predict_batch(chunk);
        if preds.len() != chunk.len() {
            return Err(EvalError::Request(format!(
                "predictor {name} returned {} predictions for a batch of {} tracks",
                preds.len(),
                chunk.len()
            )));
        }
        // Scoring decodes maps (upsampled under `paper`): in parallel, as the unbatched path.
        let scored: Vec<T> = chunk.par_iter().zip(preds).map(|(q, pred)| checked(q, pred)).collect::<Result<_>>()?;
        out.extend(scored);
    }
    Ok(out)
}

/// Snaps a point to the centre of its scoring-grid cell (points off the grid stay as they are).
fn snap(spec: &GridSpec, p: Point2<f64>) -> Point2<f64> {
    spec.cell_of(p).map_or(p, |(r, c)| spec.cell_centre(r, c))
}

fn decode(h: &Heatmap, scoring_res: f64) -> Heatmap {
    let factor = (h.spec.resolution / scoring_res).round().max(1.0) as usize;
    h.upsampled(factor)
}

/// The errors of `pred` for `ep`, scored as the suite scores every predictor.
pub(crate) fn score(query: &Query, scene: &Scene, ep: &Episode, pred: &Prediction, cfg: &SuiteConfig) -> TrackErrors {
    let paper = cfg.protocol == Protocol::Paper;
    let q = |p: Point2<f64>| if paper { snap(&cfg.scoring_grid, p) } else { p };
    let k = cfg.k;
    let trajs = &pred.trajectories[..pred.trajectories.len().min(k)];
    let mut e = TrackErrors { top1: vec![], topk: vec![], trajectories: vec![Vec::new(); trajs.len()] };
    for step in 0..ep.future {
        let truth = scene.frames[ep.future_frame(step)]
            .agent(ep.voi)
            .expect("episodes cover runs where the VoI is present")
            .position;
        let gt = q(query.to_scoring(step, truth));
        let dist = |p: Point2<f64>| (q(p) - gt).norm();
        match pred.heatmaps.as_ref().filter(|_| paper) {
            Some(maps) => {
                let up = decode(&maps[step], cfg.scoring_grid.resolution);
                let best: Vec<f64> =
                    up.top_k(k).into_iter().map(|i| dist(query.to_scoring(step, up.cell_world(i)))).collect();
                e.top1.push(best[0]);
                e.topk.push(best.iter().copied().fold(f64::INFINITY, f64::min));
            }
            None => {
                let d: Vec<f64> = trajs.iter().map(|t| dist(t[step])).collect();
                e.top1.push(d[0]);
                e.topk.push(d.iter().copied().fold(f64::INFINITY, f64::min));
            }
        }
        for (i, t) in trajs.iter().enumerate() {
            e.trajectories[i].push(dist(t[step]));
        }
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episodes::{EpisodeFilter, SplitKind, select_episodes};
    use infer_sim::{AgentState, Pose2};

    /// A car driving along +x at 10 m/s from x = 10 while the ego drives along +x at 5 m/s.
    fn scene() -> Scene {
        scene_at(10.0)
    }

    /// The same motion per frame at `fps` frames per second, 6 s long.
    fn scene_at(fps: f64) -> Scene {
        infer_sim::testing::SceneBuilder::new(&format!("s{fps}"))
            .rate(fps)
            .frames(
                (6.0 * fps) as usize,
                |f| Pose2::new(0.5 * f as f64, 0.0, 0.0),
                |f| vec![AgentState { speed: Some(10.0), ..infer_sim::testing::car(1, 10.0 + f as f64, 2.0) }],
            )
            .build()
    }

    /// Predicts the truth shifted by a fixed world offset (knows the answer: tests only).
    struct Offset(f64);
    impl Predictor for Offset {
        fn name(&self) -> String {
            "offset".into()
        }
        fn predict(&self, q: &Query) -> Result<Prediction> {
            let last = q.observed_states().last().unwrap().position;
            let t = (0..q.future_len())
                .map(|k| q.to_scoring(k, Point2::new(last.x + (k + 1) as f64 + self.0, last.y)))
                .collect();
            Ok(Prediction { trajectories: vec![t], heatmaps: None })
        }
    }

    fn run(offset: f64, protocol: Protocol) -> AdeReport {
        let s = scene();
        let eps = select_episodes(std::slice::from_ref(&s), &EpisodeFilter::PAPER, &GridSpec::PAPER);
        let data = DataDescription {
            dataset: "t".into(),
            filter: EpisodeFilter::PAPER,
            split: SplitKind::Trajectories,
            folds: 1,
            fold_seed: 0,
        };
        evaluate(&Offset(offset), &[s], &eps, &[0], &data, &SuiteConfig::new(protocol), &|| {}).unwrap()
    }

    #[test]
    fn a_constant_offset_gives_that_error_at_every_horizon() {
        for protocol in [Protocol::Paper, Protocol::Strict] {
            let r = run(1.5, protocol);
            assert_eq!(r.horizons.len(), 4);
            for h in &r.horizons {
                // Paper mode quantises to 0.25 m cells: 1.5 m is a whole number of cells.
                assert!((h.ade.mean - 1.5).abs() < 1e-9, "{protocol:?} {h:?}");
                assert_eq!(h.hit_2m.mean, 1.0);
                assert_eq!(h.hit_1m.mean, 0.0);
                assert_eq!(h.miss_2m.mean, 0.0);
            }
        }
        assert!(run(0.0, Protocol::Strict).horizons.iter().all(|h| h.ade.mean == 0.0));
    }

    #[test]
    fn a_report_reads_back_from_its_json() {
        // The sweep reads each cell's report back as an AdeReport, not field by field.
        let r = run(1.5, Protocol::Paper);
        let back: AdeReport = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(back, r);
    }

    #[test]
    fn horizons_use_each_tracks_own_frame_rate() {
        let scenes = [scene_at(10.0), scene_at(5.0)];
        let eps = select_episodes(&scenes, &EpisodeFilter::PAPER, &GridSpec::PAPER);
        assert_eq!(eps.len(), 2);
        let data = DataDescription {
            dataset: "t".into(),
            filter: EpisodeFilter::PAPER,
            split: SplitKind::Trajectories,
            folds: 1,
            fold_seed: 0,
        };
        let r =
            evaluate(&Offset(1.5), &scenes, &eps, &[0, 0], &data, &SuiteConfig::new(Protocol::Strict), &|| {}).unwrap();
        for h in &r.horizons {
            assert_eq!(h.n_tracks, 2, "{h:?}");
            assert!((h.ade.mean - 1.5).abs() < 1e-9);
        }
    }
}
