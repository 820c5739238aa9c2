//! Averaged predictions: several predictors (an ensemble of training seeds), each optionally
//! averaged with its own mirror image (test-time mirroring), and a model blended with a
//! baseline by weights fitted on validation tracks.
//!
//! A network trained with mirror augmentation has no reason to prefer either side, yet each
//! trained network's positions carry a small error of its own (a fraction of a cell); averaging
//! it with the prediction made on the mirrored scene, and several seeds with each other, cancels
//! the part of that error that differs between them. Positions are averaged, not maps, so any
//! [`Predictor`] can be a member.

use nalgebra::Point2;

use infer_sim::Scene;

use crate::episodes::Episode;
use crate::error::{EvalError, Result};
use crate::heatmap::Heatmap;
use crate::predictor::{Prediction, Predictor, Query};
use crate::setup::SuiteConfig;
use crate::suite::{predicted, score};

/// The average of several predictors' positions.
///
/// The top-1 hypothesis is the per-step mean of every member's top-1 (of both the query and
/// its mirror image, when mirroring); the further hypotheses are the members'
/// own further hypotheses, interleaved member by member, so top-K metrics keep as many as
/// the members give. Likelihood maps are averaged too when every member returns them, so
/// the paper protocol's map decoding still applies.
pub struct Averaged {
    members: Vec<Box<dyn Predictor>>,
    mirror: bool,
    name: String,
}

impl Averaged {
    /// Averages `members` (at least one).
    pub fn new(members: Vec<Box<dyn Predictor>>, mirror: bool) -> Self {
        assert!(!members.is_empty(), "an average of no predictors");
        let name = match (members.len(), mirror) {
            (1, true) => format!("{}+mirror", members[0].name()),
            (n, m) => format!("{}x{n}{}", members[0].name(), if m { "+mirror" } else { "" }),
        };
        Self { members, mirror, name }
    }
}

impl Predictor for Averaged {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn predict(&self, q: &Query) -> Result<Prediction> {
        one(self.predict_batch(std::slice::from_ref(q)), &self.name)
    }

    /// Each member predicts every query and its mirror image in one batch (a member that does
    /// not batch predicts them one at a time), then each query's predictions are averaged,
    /// member by member, the query's before its mirror image's.
    fn predict_batch(&self, queries: &[Query]) -> Vec<Result<Prediction>> {
        // Which query first saw each scene (and degraded observation of it), and the mirror
        // images made for it; the other queries of that scene share them.
        let mut firsts: Vec<usize> = Vec::new();
        let mut images: Vec<(Scene, Option<Scene>)> = Vec::new();
        let mut which = Vec::with_capacity(queries.len());
        if self.mirror {
            for q in queries {
                let same = |&f: &usize| {
                    std::ptr::eq(queries[f].scene(), q.scene())
                        && std::ptr::eq(queries[f].observed_scene(), q.observed_scene())
                };
                let i = firsts.iter().position(same).unwrap_or_else(|| {
                    firsts.push(which.len());
                    images.push(q.mirrored_scenes());
                    images.len() - 1
                });
                which.push(i);
            }
        }
        let mut all: Vec<Query> = queries.iter().map(|q| q.with_scenes(q.scene(), q.observed_scene())).collect();
        for (q, &i) in queries.iter().zip(&which) {
            let (scene, observed) = &images[i];
            all.push(q.with_scenes(scene, observed.as_ref().unwrap_or(scene)));
        }
        let n = queries.len();
        let mut per_query: Vec<Result<Vec<Prediction>>> = (0..n).map(|_| Ok(Vec::new())).collect();
        for m in &self.members {
            let name = m.name();
            let mut preds: Vec<Option<Result<Prediction>>> = m.predict_batch(&all).into_iter().map(Some).collect();
            let mut take = |j: usize| {
                let p = preds.get_mut(j).and_then(Option::take).unwrap_or_else(|| Err(missing(&name)));
                p.and_then(|p| p.validate(&all[j], &name).map(|()| p))
            };
            for (i, slot) in per_query.iter_mut().enumerate() {
                let Ok(list) = slot else { continue };
                let both = take(i).and_then(|p| {
                    let mirrored = if self.mirror { Some(unmirror(take(n + i)?, &queries[i])) } else { None };
                    Ok((p, mirrored))
                });
                match both {
                    Ok((p, mirrored)) => {
                        list.push(p);
                        list.extend(mirrored);
                    }
                    Err(e) => *slot = Err(e),
                }
            }
        }
        per_query.into_iter().map(|p| p.map(average)).collect()
    }

    fn batch_size(&self) -> usize {
        let members = self.members.iter().map(|m| m.batch_size()).max().unwrap_or(1);
        (members / if self.mirror { 2 } else { 1 }).max(1)
    }
}

/// The prediction of a batch of one.
fn one(mut batch: Vec<Result<Prediction>>, predictor: &str) -> Result<Prediction> {
    batch.pop().unwrap_or_else(|| Err(missing(predictor)))
}

/// The error for a member that returned fewer predictions than it was asked for.
fn missing(member: &str) -> EvalError {
    EvalError::Request(format!("predictor {member} returned fewer predictions than the batch held"))
}

/// A prediction made on the mirror image of `q`'s scene, brought back to `q`'s frames: a
/// reflection of the world flips every ego frame's left, so positions negate their `left`
/// coordinate and maps flip their rows (row 0 is ego-left), keeping the view of `q`.
pub fn unmirror(p: Prediction, q: &Query) -> Prediction {
    let trajectories =
        p.trajectories.into_iter().map(|t| t.into_iter().map(|x| Point2::new(x.x, -x.y)).collect()).collect();
    let heatmaps = p.heatmaps.map(|maps| {
        maps.into_iter()
            .enumerate()
            .map(|(k, m)| {
                let cols = m.spec.cols;
                let data = m.data.chunks(cols).rev().flatten().copied().collect();
                Heatmap { spec: m.spec, view: q.scoring_pose(k), data }
            })
            .collect()
    });
    Prediction { trajectories, heatmaps }
}

/// The average of predictions of the same query (see [`Averaged`]).
pub fn average(predictions: Vec<Prediction>) -> Prediction {
    let n = predictions.len() as f64;
    let steps = predictions[0].trajectories[0].len();
    let top1 = (0..steps)
        .map(|k| {
            let sum = predictions.iter().fold(nalgebra::Vector2::zeros(), |s, p| s + p.trajectories[0][k].coords);
            Point2::from(sum / n)
        })
        .collect();
    let hypotheses = predictions.iter().map(|p| p.trajectories.len()).max().unwrap_or(1);
    // The members' further hypotheses, rank by rank, member by member.
    let further = (1..hypotheses).flat_map(|j| predictions.iter().filter_map(move |p| p.trajectories.get(j)));
    let trajectories = std::iter::once(top1).chain(further.take(hypotheses - 1).cloned()).collect();
    let heatmaps = if predictions.iter().all(|p| p.heatmaps.is_some()) {
        let mut it = predictions.into_iter().map(|p| p.heatmaps.expect("checked"));
        let mut acc = it.next().expect("at least one prediction");
        for maps in it {
            for (a, b) in acc.iter_mut().zip(maps) {
                a.data.iter_mut().zip(b.data).for_each(|(x, y)| *x += y);
            }
        }
        acc.iter_mut().for_each(|m| m.data.iter_mut().for_each(|x| *x /= n as f32));
        Some(acc)
    } else {
        None
    };
    Prediction { trajectories, heatmaps }
}

/// A model's top-1 positions pulled towards a baseline's: `t` seconds ahead the position is
/// `(1 - w) * model + w * baseline`, `w` the weight of the second `t` falls in
/// (`weights_per_s[0]` up to 1 s, `[1]` up to 2 s, ...; the last one beyond).
///
/// Why: a network and constant velocity err in different places (the network by a fraction of
/// a metre of speed on straight roads, where constant velocity is nearly exact; constant
/// velocity in turns, where the network is not), and distance is convex, so a weighted mean of
/// the two is never worse than the same mean of their errors and usually better than either.
/// The weights are fitted on the model's validation tracks ([`fit_blend`]), never on the tracks
/// it is scored on. The further hypotheses are the model's own; there are no likelihood maps
/// (the blended position is no map's argmax, and the suite would decode a map instead).
pub struct Blended {
    model: Box<dyn Predictor>,
    baseline: Box<dyn Predictor>,
    weights_per_s: Vec<f64>,
}

impl Blended {
    /// `model` blended with `baseline` by `weights_per_s` (at least one, each in [0, 1]).
    pub fn new(model: Box<dyn Predictor>, baseline: Box<dyn Predictor>, weights_per_s: Vec<f64>) -> Result<Self> {
        check_weights(&weights_per_s)?;
        Ok(Self { model, baseline, weights_per_s })
    }
}

/// Checks blend weights: at least one, each a number in [0, 1].
pub fn check_weights(weights_per_s: &[f64]) -> Result<()> {
    if weights_per_s.is_empty() {
        return Err(EvalError::Request("a blend needs at least one weight".into()));
    }
    if let Some((i, w)) = weights_per_s.iter().enumerate().find(|(_, w)| !(0.0..=1.0).contains(*w)) {
        return Err(EvalError::Request(format!("blend weight {} (second {}) is {w}, not in [0, 1]", i, i + 1)));
    }
    Ok(())
}

/// The baseline's weight at future step `step` (0: the first future frame) at `fps`.
pub fn blend_weight(weights_per_s: &[f64], step: usize, fps: f64) -> f64 {
    weights_per_s[second_of(step, fps, weights_per_s.len())]
}

/// The second (0-based, at most `seconds - 1`) future step `step` at `fps` falls in; a step
/// exactly at a whole second belongs to the second it ends.
fn second_of(step: usize, fps: f64, seconds: usize) -> usize {
    let t = (step + 1) as f64 / fps;
    ((t - 1e-9).ceil().max(1.0) as usize - 1).min(seconds - 1)
}

impl Predictor for Blended {
    fn name(&self) -> String {
        format!("{}+{}", self.model.name(), self.baseline.name())
    }

    fn predict(&self, q: &Query) -> Result<Prediction> {
        one(self.predict_batch(std::slice::from_ref(q)), &self.name())
    }

    fn predict_batch(&self, queries: &[Query]) -> Vec<Result<Prediction>> {
        let (model, baseline) = (self.model.name(), self.baseline.name());
        let models = self.model.predict_batch(queries);
        let baselines = self.baseline.predict_batch(queries);
        if models.len() != queries.len() || baselines.len() != queries.len() {
            return queries.iter().map(|_| Err(missing(&self.name()))).collect();
        }
        queries
            .iter()
            .zip(models.into_iter().zip(baselines))
            .map(|(q, (m, b))| {
                let m = m?;
                m.validate(q, &model)?;
                let b = b?;
                b.validate(q, &baseline)?;
                Ok(blend(m, &b, &self.weights_per_s, q.frame_rate()))
            })
            .collect()
    }

    fn batch_size(&self) -> usize {
        self.model.batch_size()
    }
}

/// `model`'s prediction with its top-1 blended with `baseline`'s (see [`Blended`]).
fn blend(model: Prediction, baseline: &Prediction, weights_per_s: &[f64], fps: f64) -> Prediction {
    let mut trajectories = model.trajectories;
    for (k, p) in trajectories[0].iter_mut().enumerate() {
        let w = blend_weight(weights_per_s, k, fps);
        *p = Point2::from(p.coords * (1.0 - w) + baseline.trajectories[0][k].coords * w);
    }
    Prediction { trajectories, heatmaps: None }
}

/// Blend weights fitted on a set of tracks, and the top-1 ADE they give there.
#[derive(Clone, Debug, PartialEq)]
pub struct BlendFit {
    /// The baseline's weight in each second ahead (see [`Blended`]).
    pub weights_per_s: Vec<f64>,
    /// Tracks fitted on.
    pub tracks: usize,
    /// Top-1 ADE (m) at 1, 2, ... s of the model alone.
    pub model_ade: Vec<f64>,
    /// The same of the baseline alone.
    pub baseline_ade: Vec<f64>,
    /// The same of the blend (fitted on these tracks, so optimistic).
    pub blend_ade: Vec<f64>,
    /// The same with each track scored by weights fitted on the other tracks (leave one
    /// out): what the blend is worth on tracks it was not fitted on. `None` for one track.
    pub left_out_ade: Option<Vec<f64>>,
}

/// Fits [`Blended`]'s weights for `model` and `baseline` on `episodes` (a model's validation
/// tracks), one per second up to `seconds`: each the weight in 0, 0.05, ..., 1 that gives the
/// smallest mean top-1 error over that second's steps of every track, scored as the suite
/// scores (`cfg`'s protocol); a tie goes to the smaller weight (the model). Both predict once.
/// The fit's own ADE is optimistic on the tracks it was fitted on; it also reports each
/// track scored with weights fitted on the others ([`BlendFit::left_out_ade`]).
pub fn fit_blend(
    model: &dyn Predictor,
    baseline: &dyn Predictor,
    scenes: &[Scene],
    episodes: &[Episode],
    cfg: &SuiteConfig,
    seconds: usize,
    progress: &(dyn Fn() + Sync),
) -> Result<BlendFit> {
    if episodes.is_empty() || seconds == 0 {
        return Err(EvalError::Request("fitting a blend needs tracks and at least one second".into()));
    }
    let queries: Vec<Query> = episodes.iter().map(|ep| Query::new(&scenes[ep.scene], ep, cfg.protocol)).collect();
    let models = predicted(model, &queries, |_, p| {
        progress();
        p
    })?;
    let baselines = predicted(baseline, &queries, |_, p| p)?;
    let predictions: Vec<(Prediction, Prediction)> = models.into_iter().zip(baselines).collect();
    // The top-1 errors of every track with the baseline's weight `w` at every step.
    let errors = |w: f64| -> Vec<Vec<f64>> {
        predictions
            .iter()
            .zip(episodes)
            .map(|((m, b), ep)| {
                let scene = &scenes[ep.scene];
                let q = Query::new(scene, ep, cfg.protocol);
                score(&q, scene, ep, &blend(m.clone(), b, &[w], scene.frame_rate), cfg).top1
            })
            .collect()
    };
    // Second (0-based; the last takes every later step) of track `t`'s step `k`.
    let second = |t: usize, k: usize| second_of(k, scenes[episodes[t].scene].frame_rate, seconds);
    let grid: Vec<f64> = (0..=20).map(|i| i as f64 / 20.0).collect();
    let by_weight: Vec<Vec<Vec<f64>>> = grid.iter().map(|&w| errors(w)).collect();
    // Track `t`'s errors with grid weight `g[s]` in each second `s`: a blend's error at a step
    // depends only on that step's weight, so the scores at each grid weight are all it needs.
    let under = |t: usize, g: &[usize]| -> Vec<f64> {
        (0..by_weight[0][t].len()).map(|k| by_weight[g[second(t, k)]][t][k]).collect()
    };
    // The grid index of second `s`'s weight fitted on every track but `left_out`.
    let fit_second = |s: usize, left_out: Option<usize>| -> usize {
        let cost = |g: usize| -> f64 {
            by_weight[g]
                .iter()
                .enumerate()
                .filter(|(t, _)| Some(*t) != left_out)
                .flat_map(|(t, e)| e.iter().enumerate().filter(move |(k, _)| second(t, *k) == s).map(|(_, x)| x))
                .sum()
        };
        let costs: Vec<f64> = (0..grid.len()).map(cost).collect();
        (0..grid.len()).fold(0, |b, g| if costs[g] < costs[b] { g } else { b })
    };
    let fitted: Vec<usize> = (0..seconds).map(|s| fit_second(s, None)).collect();
    // Mean over tracks of each track's mean error up to each whole second.
    let ade = |errors: &[Vec<f64>]| -> Vec<f64> {
        (1..=seconds)
            .map(|h| {
                let per_track = errors.iter().zip(episodes).map(|(e, ep)| {
                    let n = infer_sim::frames_in(h as f64, scenes[ep.scene].frame_rate).clamp(1, e.len());
                    e[..n].iter().sum::<f64>() / n as f64
                });
                per_track.sum::<f64>() / episodes.len() as f64
            })
            .collect()
    };
    // Each track scored with the weights fitted on the others.
    let left_out_ade = (episodes.len() > 1).then(|| {
        let errors: Vec<Vec<f64>> = (0..episodes.len())
            .map(|t| under(t, &(0..seconds).map(|s| fit_second(s, Some(t))).collect::<Vec<_>>()))
            .collect();
        ade(&errors)
    });
    Ok(BlendFit {
        model_ade: ade(&by_weight[0]),
        baseline_ade: ade(&by_weight[grid.len() - 1]),
        blend_ade: ade(&(0..episodes.len()).map(|t| under(t, &fitted)).collect::<Vec<_>>()),
        left_out_ade,
        tracks: episodes.len(),
        weights_per_s: fitted.iter().map(|&g| grid[g]).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::{ConstantVelocity, testing};
    use crate::episodes::Episode;
    use crate::predictor::Protocol;
    use infer_sim::{Pose2, Scene};

    /// A car overtaking the ego while drifting left, its lateral speed growing (so constant
    /// velocity's sideways extrapolation is not symmetric in time), the ego turning slowly.
    fn query_parts() -> (Scene, Episode) {
        let (mut s, ep) = testing::scene_with_path(70, |t| (10.0 + 12.0 * t, 3.0 + 0.2 * t * t));
        for f in &mut s.frames {
            f.ego = Pose2::new(8.0 * f.time, 0.5 * f.time, 0.02 * f.time);
        }
        (s, ep)
    }

    /// A predictor that says what it was asked in world terms, offset to the world's left, so a
    /// prediction made on the mirror image differs from one made on the scene itself.
    struct LeftBiased;
    impl Predictor for LeftBiased {
        fn name(&self) -> String {
            "left".into()
        }
        fn predict(&self, q: &Query) -> Result<Prediction> {
            let last = q.observed_states().last().unwrap().position;
            let t = (0..q.future_len()).map(|k| q.to_scoring(k, last + nalgebra::Vector2::new(0.0, 1.0))).collect();
            Ok(Prediction { trajectories: vec![t], heatmaps: None })
        }
    }

    #[test]
    fn mirror_averaging_keeps_a_symmetric_predictor_and_cancels_a_one_sided_bias() {
        let (s, ep) = query_parts();
        let q = Query::new(&s, &ep, Protocol::Paper);
        // Constant velocity commutes with mirroring: the average is cv itself.
        let cv = ConstantVelocity::default().predict(&q).unwrap();
        let avg = Averaged::new(vec![Box::new(ConstantVelocity::default())], true).predict(&q).unwrap();
        for (a, b) in cv.trajectories[0].iter().zip(&avg.trajectories[0]) {
            assert!((a - b).norm() < 1e-9, "{a} vs {b}");
        }
        // A bias towards the world's +y becomes a bias towards -y on the mirror image: the
        // average has none, so it sits on the last observed position.
        let last = q.observed_states().last().unwrap().position;
        let avg = Averaged::new(vec![Box::new(LeftBiased)], true).predict(&q).unwrap();
        for (k, p) in avg.trajectories[0].iter().enumerate() {
            assert!((p - q.to_scoring(k, last)).norm() < 1e-9, "step {k}: {p}");
        }
        let plain = Averaged::new(vec![Box::new(LeftBiased)], false).predict(&q).unwrap();
        assert!((plain.trajectories[0][0] - q.to_scoring(0, last)).norm() > 0.99);
    }

    #[test]
    fn likelihood_maps_average_and_a_mirrored_map_flips_its_rows() {
        let (s, ep) = query_parts();
        let q = Query::new(&s, &ep, Protocol::Paper);
        let n = q.future_len();
        let spec = infer_sim::GridSpec { rows: 4, cols: 3, resolution: 1.0 };
        let maps = |v: Vec<f32>| Some(vec![Heatmap { spec, view: Pose2::new(0.0, 0.0, 0.0), data: v }; n]);
        let p = Prediction {
            trajectories: vec![vec![Point2::new(1.0, 2.0); n]],
            heatmaps: maps((0..12).map(|i| i as f32).collect()),
        };
        let u = unmirror(p.clone(), &q);
        assert_eq!(u.trajectories[0][0], Point2::new(1.0, -2.0));
        let m = &u.heatmaps.unwrap()[3];
        assert_eq!(m.data[..3], [9.0, 10.0, 11.0], "row 0 (ego-left) is the mirror's last row");
        assert_eq!(m.view, q.scoring_pose(3), "in the query's own view");
        let twos = Prediction { heatmaps: maps(vec![2.0; 12]), ..p.clone() };
        assert_eq!(average(vec![p.clone(), twos]).heatmaps.unwrap()[0].data[..2], [1.0, 1.5]);
        let none = Prediction { heatmaps: None, ..p.clone() };
        assert!(average(vec![p, none]).heatmaps.is_none(), "maps only when every member gives them");
    }

    #[test]
    fn members_average_their_top1_and_keep_their_other_hypotheses() {
        let at = |x: f64| vec![Point2::new(x, 0.0); 3];
        let p = |xs: &[f64]| Prediction { trajectories: xs.iter().map(|&x| at(x)).collect(), heatmaps: None };
        let avg = average(vec![p(&[1.0, 10.0, 11.0]), p(&[3.0, 20.0])]);
        let firsts: Vec<f64> = avg.trajectories.iter().map(|t| t[0].x).collect();
        // Top-1 is the mean; then member 0's second, member 1's second, member 0's third.
        assert_eq!(firsts, vec![2.0, 10.0, 20.0]);
        assert_eq!(avg.trajectories.len(), 3, "as many hypotheses as the most a member gave");
    }

    #[test]
    fn a_blend_weight_belongs_to_the_second_its_step_falls_in() {
        let w = [0.1, 0.2, 0.3];
        let at = |step| blend_weight(&w, step, 10.0);
        assert_eq!((at(0), at(9), at(10), at(19), at(20), at(29), at(39)), (0.1, 0.1, 0.2, 0.2, 0.3, 0.3, 0.3));
        assert_eq!(blend_weight(&w, 4, 5.0), 0.1, "1 s at 5 Hz");
        assert_eq!(blend_weight(&w, 5, 5.0), 0.2);
        assert!(Blended::new(Box::new(LeftBiased), Box::new(ConstantVelocity::default()), vec![1.2]).is_err());
        assert!(Blended::new(Box::new(LeftBiased), Box::new(ConstantVelocity::default()), vec![]).is_err());
    }

    /// Constant velocity moved sideways in every scoring frame by `left` metres.
    struct Sideways(f64);
    impl Predictor for Sideways {
        fn name(&self) -> String {
            format!("sideways {}", self.0)
        }
        fn predict(&self, q: &Query) -> Result<Prediction> {
            let mut p = ConstantVelocity::default().predict(q)?;
            p.trajectories[0].iter_mut().for_each(|x| x.y += self.0);
            Ok(p)
        }
    }

    #[test]
    fn a_fitted_blend_finds_the_mix_that_cancels_two_opposite_errors() {
        // A car at constant velocity: constant velocity is exact, so two predictors 1 m and
        // 3 m off on either side are best mixed a quarter of the way towards the far one.
        let (s, ep) = testing::scene_with_path(60, |t| (10.0 + 8.0 * t, 2.0));
        let scenes = [s];
        let cfg = SuiteConfig::new(Protocol::Strict);
        let fit =
            fit_blend(&Sideways(-1.0), &Sideways(3.0), &scenes, std::slice::from_ref(&ep), &cfg, 4, &|| {}).unwrap();
        assert_eq!(fit.weights_per_s, vec![0.25; 4]);
        assert_eq!(fit.tracks, 1);
        for h in 0..4 {
            assert!((fit.model_ade[h] - 1.0).abs() < 1e-6 && (fit.baseline_ade[h] - 3.0).abs() < 1e-6, "{fit:?}");
            assert!(fit.blend_ade[h] < 1e-6, "{fit:?}");
        }
        // The fitted predictor scores as the fit said.
        let blended = Blended::new(Box::new(Sideways(-1.0)), Box::new(Sideways(3.0)), fit.weights_per_s).unwrap();
        let p = blended.predict(&Query::new(&scenes[0], &ep, Protocol::Strict)).unwrap();
        let cv = ConstantVelocity::default().predict(&Query::new(&scenes[0], &ep, Protocol::Strict)).unwrap();
        for (a, b) in p.trajectories[0].iter().zip(&cv.trajectories[0]) {
            assert!((a - b).norm() < 1e-9);
        }
        assert!(p.heatmaps.is_none());
        // A baseline that is the truth takes every second; one that is worse everywhere none.
        let exact = fit_blend(&Sideways(-1.0), &Sideways(0.0), &scenes, std::slice::from_ref(&ep), &cfg, 2, &|| {});
        assert_eq!(exact.unwrap().weights_per_s, vec![1.0, 1.0]);
        let worse = fit_blend(&Sideways(0.0), &Sideways(2.0), &scenes, std::slice::from_ref(&ep), &cfg, 2, &|| {});
        assert_eq!(worse.unwrap().weights_per_s, vec![0.0, 0.0]);
        assert_eq!(fit.left_out_ade, None, "one track leaves nothing to fit on");
    }

    /// Constant velocity moved sideways by `above` metres for a target on the world's left
    /// (`y > 0`), by `below` for one on its right.
    struct BySide {
        above: f64,
        below: f64,
    }
    impl Predictor for BySide {
        fn name(&self) -> String {
            "by side".into()
        }
        fn predict(&self, q: &Query) -> Result<Prediction> {
            let y = q.observed_states().last().expect("observed").position.y;
            let mut p = ConstantVelocity::default().predict(q)?;
            let d = if y > 0.0 { self.above } else { self.below };
            p.trajectories[0].iter_mut().for_each(|x| x.y += d);
            Ok(p)
        }
    }

    #[test]
    fn the_left_out_score_shows_a_blend_that_does_not_carry_over() {
        // Three cars at constant velocity (cv exact): on the two on the left the baseline is
        // exact and the model 1 m off, on the one on the right the model is exact and the
        // baseline 1.5 m off. Fitted on all three the baseline takes all (2 - w / 2 m of error
        // in all at weight w): 0.5 m in-sample. Left out, each left car is scored by a fit on
        // one left and the right car (1 + w / 2: all model, 1 m off), and the right car by a fit
        // on the two left cars (all baseline, 1.5 m off): 7/6 m.
        let (left, ep) = testing::scene_with_path(60, |t| (10.0 + 8.0 * t, 2.0));
        let (right, _) = testing::scene_with_path(60, |t| (10.0 + 8.0 * t, -2.0));
        let scenes = [left, right];
        let right_ep = Episode { scene: 1, ..ep.clone() };
        let episodes = [ep.clone(), ep, right_ep];
        let cfg = SuiteConfig::new(Protocol::Strict);
        let model = BySide { above: -1.0, below: 0.0 };
        let baseline = BySide { above: 0.0, below: 1.5 };
        let fit = fit_blend(&model, &baseline, &scenes, &episodes, &cfg, 2, &|| {}).unwrap();
        assert_eq!(fit.weights_per_s, vec![1.0, 1.0]);
        let left_out = fit.left_out_ade.clone().expect("three tracks");
        for (blend, left_out) in fit.blend_ade.iter().zip(&left_out) {
            assert!((blend - 0.5).abs() < 1e-6 && (left_out - 7.0 / 6.0).abs() < 1e-6, "{fit:?}");
        }
        assert_eq!(left_out.len(), 2);
    }
}
