//! The one interface every predictor implements, and what it may see.

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

use infer_sim::{AgentId, AgentState, Frame, Grid, Pose2, Rasterizer, Scene};

use crate::episodes::Episode;
use crate::error::{EvalError, Result};
use crate::heatmap::Heatmap;

/// What a predictor may know of the future, and where each future step is scored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    /// As the official code: the future ego poses and the future static layers (road, lane,
    /// obstacles) are given, and each future step is scored in its own frame's ego coordinates.
    Paper,
    /// Nothing of the future is given: every step is predicted and scored in the ego frame of
    /// the last observed frame, with that frame's static layers.
    Strict,
}

impl Protocol {
    /// The sentence every report states.
    pub fn future_information(self) -> &'static str {
        match self {
            Protocol::Paper => {
                "paper: predictors see the future ego poses and future static layers (road, lane, obstacles); each future step is scored in its own frame's ego coordinates"
            }
            Protocol::Strict => {
                "strict: predictors see nothing of the future; every step is scored in the ego frame of the last observed frame, with that frame's static layers"
            }
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        infer_sim::Named::name(self)
    }
}

impl infer_sim::Named for Protocol {
    const ALL: &'static [Self] = &[Protocol::Paper, Protocol::Strict];

    fn name(self) -> &'static str {
        match self {
            Protocol::Paper => "paper",
            Protocol::Strict => "strict",
        }
    }

    fn about(self) -> &'static str {
        match self {
            Protocol::Paper => {
                "future ego poses and static layers known; each step scored in its own ego view (the official code)"
            }
            Protocol::Strict => "nothing of the future known; every step scored in the last observed ego view",
        }
    }
}

/// The observed history of one vehicle of interest, and the future information its protocol
/// allows. It exposes no future agent state, so a predictor cannot peek at the answer.
pub struct Query<'a> {
    scene: &'a Scene,
    /// What the predictor sees of the observed frames (the scene itself, or a degraded copy).
    observed: &'a Scene,
    episode: &'a Episode,
    protocol: Protocol,
}

impl<'a> Query<'a> {
    /// The query for `episode` of `scene` under `protocol`.
    pub fn new(scene: &'a Scene, episode: &'a Episode, protocol: Protocol) -> Self {
        Self { scene, observed: scene, episode, protocol }
    }

    /// The query for `episode` of `scene` when the predictor observes `observed` (the same
    /// frames with other agent states: detections, noise) instead of the labels. Future static
    /// layers and scoring frames still come from `scene`.
    pub fn observing(scene: &'a Scene, observed: &'a Scene, episode: &'a Episode, protocol: Protocol) -> Self {
        Self { scene, observed, episode, protocol }
    }

    /// The same query on other scenes (the same frames, transformed: see
    /// [`Query::mirrored_scenes`]); `observed` is what the predictor sees of the observed frames.
    pub fn with_scenes<'b>(&self, scene: &'b Scene, observed: &'b Scene) -> Query<'b>
    where
        'a: 'b,
    {
        Query { scene, observed, episode: self.episode, protocol: self.protocol }
    }

    /// The mirror images of the scene and, when the predictor observes other states than the
    /// labels, of what it observes (`None`: the observed frames are the scene's).
    pub fn mirrored_scenes(&self) -> (Scene, Option<Scene>) {
        let observed = (!std::ptr::eq(self.scene, self.observed)).then(|| self.observed.mirrored());
        (self.scene.mirrored(), observed)
    }

    /// The scene scored against (future static layers and scoring frames come from it).
    pub fn scene(&self) -> &'a Scene {
        self.scene
    }

    /// What the predictor sees of the observed frames: the scene itself, or a degraded copy.
    pub fn observed_scene(&self) -> &'a Scene {
        self.observed
    }

    /// The protocol in force.
    pub fn protocol(&self) -> Protocol {
        self.protocol
    }

    /// Frames per second of the scene.
    pub fn frame_rate(&self) -> f64 {
        self.scene.frame_rate
    }

    /// The episode being predicted (its sequence, vehicle and first frame identify it).
    pub fn episode(&self) -> &'a Episode {
        self.episode
    }

    /// The vehicle of interest.
    pub fn voi(&self) -> AgentId {
        self.episode.voi
    }

    /// Number of observed frames.
    pub fn observed_len(&self) -> usize {
        self.episode.observed
    }

    /// Number of future steps to predict.
    pub fn future_len(&self) -> usize {
        self.episode.future
    }

    /// Observed frame `i` (0 = first observed): ego pose and every agent, world coordinates.
    pub fn observed_frame(&self, i: usize) -> &'a Frame {
        assert!(i < self.episode.observed, "observed frame {i} out of {}", self.episode.observed);
        &self.observed.frames[self.episode.first_frame + i]
    }

    /// The VoI's observed states, oldest first, world coordinates.
    pub fn observed_states(&self) -> Vec<AgentState> {
        (0..self.episode.observed)
            .map(|i| {
                *self.observed_frame(i).agent(self.episode.voi).expect("episodes cover runs where the VoI is present")
            })
            .collect()
    }

    /// The ego pose of the last observed frame.
    pub fn last_pose(&self) -> Pose2 {
        self.observed_frame(self.episode.observed - 1).ego
    }

    /// The frame in which future step `k` is predicted and scored: that future frame's ego
    /// pose under `paper`, the last observed ego pose under `strict`.
    pub fn scoring_pose(&self, k: usize) -> Pose2 {
        match self.protocol {
            Protocol::Paper => self.scene.frames[self.episode.future_frame(k)].ego,
            Protocol::Strict => self.last_pose(),
        }
    }

    /// The view of the frame that step `s` of a recurrent predictor predicts, steps counted from
    /// the first observed frame (step `s` reads frame `s` and predicts frame `s + 1`): the next
    /// observed frame's ego pose under `paper` (the last observed pose under `strict`) while
    /// observing, then [`Query::scoring_pose`] of future step `s + 1 - observed`.
    pub fn prediction_view(&self, s: usize) -> Pose2 {
        let last = self.episode.observed - 1;
        match (s < last, self.protocol) {
            (true, Protocol::Paper) => self.observed_frame(s + 1).ego,
            (true, Protocol::Strict) => self.last_pose(),
            (false, _) => self.scoring_pose(s - last),
        }
    }

    /// A world point in the scoring frame of step `k` (local `(forward, left)` metres).
    pub fn to_scoring(&self, k: usize, world: Point2<f64>) -> Point2<f64> {
        self.scoring_pose(k).to_local(world)
    }

    /// The full grid of observed frame `i` in its own ego view (target = the VoI).
    pub fn observed_grid(&self, i: usize, rasterizer: &Rasterizer) -> Grid {
        self.observed_grid_from(i, &self.observed_frame(i).ego, rasterizer)
    }

    /// The full grid of observed frame `i` seen from any `view` (the last observed ego pose
    /// under `strict`, say): observed information only.
    pub fn observed_grid_from(&self, i: usize, view: &Pose2, rasterizer: &Rasterizer) -> Grid {
        let mut g = Grid::zeros(rasterizer.spec);
        rasterizer.render_from(&mut g, self.observed, self.episode.first_frame + i, Some(self.episode.voi), view);
        g
    }

    /// The view an input grid of observed frame `i` is drawn in: its own ego pose under
    /// `paper`, the last observed ego pose under `strict` (where everything shares one frame).
    pub fn input_view(&self, i: usize) -> Pose2 {
        match self.protocol {
            Protocol::Paper => self.observed_frame(i).ego,
            Protocol::Strict => self.last_pose(),
        }
    }

    /// The static layers available for future step `k`, drawn in its scoring frame: the future
    /// frame's own layers under `paper`, the last observed frame's under `strict`.
    pub fn future_static_grid(&self, k: usize, rasterizer: &Rasterizer) -> Grid {
        self.future_static_grid_from(k, &self.scoring_pose(k), rasterizer)
    }

    /// [`Query::future_static_grid`] seen from any `view` (a view centred on the target, say).
    pub fn future_static_grid_from(&self, k: usize, view: &Pose2, rasterizer: &Rasterizer) -> Grid {
        let frame = match self.protocol {
            Protocol::Paper => self.episode.future_frame(k),
            Protocol::Strict => self.episode.last_observed(),
        };
        let mut g = Grid::zeros(rasterizer.spec);
        rasterizer.draw_static(&mut g, self.scene, frame, Some(self.episode.voi), view);
        g
    }
}

/// What a predictor returns for one query.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Prediction {
    /// Ranked trajectory hypotheses (best first), each one position per future step in that
    /// step's scoring frame (local `(forward, left)` metres, see [`Query::scoring_pose`]).
    pub trajectories: Vec<Vec<Point2<f64>>>,
    /// Optional likelihood map per future step. Under `paper` the suite decodes these like the
    /// official code (bilinear upsampling to 0.25 m, argmax for top-1, the K largest cells
    /// for top-K); trajectories are still used for the strict trajectory-level metrics.
    pub heatmaps: Option<Vec<Heatmap>>,
}

impl Prediction {
    /// Checks the shape against the query.
    pub fn validate(&self, query: &Query, predictor: &str) -> Result<()> {
        let n = query.future_len();
        if self.trajectories.is_empty() {
            return Err(EvalError::Request(format!("predictor {predictor} returned no trajectory")));
        }
        if let Some(t) = self.trajectories.iter().find(|t| t.len() != n) {
            return Err(EvalError::Request(format!(
                "predictor {predictor} returned a trajectory of {} steps, {n} expected",
                t.len()
            )));
        }
        // A position no vehicle can be at would print as a finite, absurd ADE (1e30 gave
        // 7.07e28 m) or as inf, and pass every gate compared with it: refuse it by name.
        for (r, t) in self.trajectories.iter().enumerate() {
            if let Some((k, p)) = t.iter().enumerate().find(|(_, p)| {
                let d = p.coords.norm();
                d.is_nan() || d > MAX_DISTANCE_FROM_EGO_M
            }) {
                return Err(EvalError::Request(format!(
                    "predictor {predictor} put rank {r} step {k} at ({}, {}) m in its scoring view, farther than {} km from the ego (or not a number): no vehicle is there (world metres of another frame?)",
                    p.x,
                    p.y,
                    MAX_DISTANCE_FROM_EGO_M / 1000.0
                )));
            }
        }
        if let Some(h) = self.heatmaps.as_ref().filter(|h| h.len() != n) {
            return Err(EvalError::Request(format!(
                "predictor {predictor} returned {} heatmaps, {n} expected",
                h.len()
            )));
        }
        Ok(())
    }
}

/// How far from the ego of its scoring view a predicted position may be (metres). Grids span
/// 128 m and a vehicle covers at most a few hundred metres over a horizon; 10 km allows any
/// wrong but real prediction and refuses numbers that are not positions.
pub const MAX_DISTANCE_FROM_EGO_M: f64 = 10_000.0;

/// Anything that predicts future positions of a vehicle of interest.
pub trait Predictor: Sync {
    /// Short name for reports (`cv`, `markov`, `infer-skip`).
    fn name(&self) -> String;
    /// Predicts the future of one query.
    fn predict(&self, query: &Query) -> Result<Prediction>;

    /// Predicts several queries, in order: the same predictions as [`Predictor::predict`] on
    /// each. The default predicts them one at a time, in parallel; a network overrides it to
    /// run them as one batch, whose larger matrix products keep the cores busy (a batch-1
    /// rollout spends most of its time outside the multiplications).
    fn predict_batch(&self, queries: &[Query]) -> Vec<Result<Prediction>> {
        use rayon::prelude::*;
        queries.par_iter().map(|q| self.predict(q)).collect()
    }

    /// How many queries [`Predictor::predict_batch`] should be given at once for full speed (1:
    /// batching gains nothing, and the suite predicts its tracks in parallel instead).
    fn batch_size(&self) -> usize {
        1
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use infer_sim::{Channel, GridSpec, MapLayer, Polygon, StaticChannel, VectorLayer};
    use nalgebra::Point2;

    /// Ego drives +x at 10 m/s and turns slowly; a square of road sits at x in [30, 40].
    fn scene() -> Scene {
        let road = VectorLayer {
            channel: StaticChannel::Road,
            polygons: vec![Polygon {
                vertices: vec![
                    Point2::new(30.0, -5.0),
                    Point2::new(40.0, -5.0),
                    Point2::new(40.0, 5.0),
                    Point2::new(30.0, 5.0),
                ],
            }],
            polylines: vec![],
        };
        infer_sim::testing::SceneBuilder::new("s")
            .frames(
                30,
                |f| Pose2::new(f as f64, 0.0, 0.01 * f as f64),
                |f| vec![infer_sim::testing::car(1, 50.0 + f as f64, 0.0)],
            )
            .map(vec![MapLayer::Vector(road)])
            .build()
    }

    #[test]
    fn protocols_differ_only_in_what_the_future_reveals() {
        let s = scene();
        let ep = Episode { scene: 0, sequence: "s".into(), voi: AgentId(1), first_frame: 0, observed: 20, future: 10 };
        let r = Rasterizer::new(GridSpec::square(64, 1.0));
        let paper = Query::new(&s, &ep, Protocol::Paper);
        let strict = Query::new(&s, &ep, Protocol::Strict);
        assert_eq!(paper.scoring_pose(5), s.frames[25].ego);
        assert_eq!(strict.scoring_pose(5), s.frames[19].ego);
        assert_eq!(paper.observed_states().len(), 20);
        // Static layers of a future step: drawn in the future ego frame under paper, in the
        // last observed frame under strict.
        let mut expect_paper = Grid::zeros(r.spec);
        r.draw_static(&mut expect_paper, &s, 25, Some(AgentId(1)), &s.frames[25].ego);
        assert_eq!(paper.future_static_grid(5, &r), expect_paper);
        let mut expect_strict = Grid::zeros(r.spec);
        r.draw_static(&mut expect_strict, &s, 19, Some(AgentId(1)), &s.frames[19].ego);
        assert_eq!(strict.future_static_grid(5, &r), expect_strict);
        assert_ne!(expect_paper, expect_strict);
        // Neither grid shows any agent.
        assert!(expect_paper.channel(Channel::Vehicles).iter().all(|v| *v == 0.0));
        // Scoring coordinates follow the pose.
        let w = Point2::new(60.0, 0.0);
        assert_eq!(strict.to_scoring(9, w), s.frames[19].ego.to_local(w));
        assert_eq!(paper.to_scoring(9, w), s.frames[29].ego.to_local(w));
    }

    #[test]
    fn positions_no_vehicle_can_be_at_are_refused_by_name() {
        let s = scene();
        let ep = Episode { scene: 0, sequence: "s".into(), voi: AgentId(1), first_frame: 0, observed: 20, future: 10 };
        let q = Query::new(&s, &ep, Protocol::Paper);
        let with = |p: Point2<f64>| {
            let mut t = vec![Point2::new(30.0, 0.0); 10];
            t[3] = p;
            Prediction { trajectories: vec![t], heatmaps: None }
        };
        assert!(with(Point2::new(9_000.0, 0.0)).validate(&q, "far").is_ok(), "wrong but real");
        for bad in [1e30, f64::INFINITY, f64::NAN] {
            let err = with(Point2::new(bad, 0.0)).validate(&q, "broken").unwrap_err().to_string();
            assert!(err.contains("predictor broken put rank 0 step 3") && err.contains("10 km"), "{err}");
        }
    }
}
