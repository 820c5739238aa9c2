//! Vehicles of interest, their observed/future windows, and cross-validation folds.
//!
//! An [`Episode`] is one scored trajectory: a Car/Van/Truck observed for 2 s from the first
//! frame of a run of consecutive frames, then followed for up to 4 s. Windows are given in
//! seconds and converted with each scene's frame rate, so other frame rates work unchanged.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use infer_sim::{AgentId, GridSpec, Scene};

use crate::error::{EvalError, Result};

/// Which trajectories are scored.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeFilter {
    /// Observed history, seconds (the paper: 2 s).
    pub observed_s: f64,
    /// Longest scored future, seconds (the paper: 4 s).
    pub future_s: f64,
    /// Shortest track kept, seconds including the observed part (the paper: 6 s = 60 frames;
    /// the looser filter: 3 s = 30 frames).
    pub min_total_s: f64,
}

impl EpisodeFilter {
    /// The paper's filter: at least 60 frames at 10 Hz (2 s observed + 4 s future).
    pub const PAPER: EpisodeFilter = EpisodeFilter { observed_s: 2.0, future_s: 4.0, min_total_s: 6.0 };
    /// The looser filter: at least 30 frames at 10 Hz (2 s observed + 1 s future).
    pub const LOOSE: EpisodeFilter = EpisodeFilter { observed_s: 2.0, future_s: 4.0, min_total_s: 3.0 };

    fn frames(s: f64, fps: f64) -> usize {
        infer_sim::frames_in(s, fps)
    }
}

/// The two named filters (`paper`, `loose`); any other filter is named `custom`.
impl infer_sim::Named for EpisodeFilter {
    const ALL: &'static [Self] = &[EpisodeFilter::PAPER, EpisodeFilter::LOOSE];

    fn name(self) -> &'static str {
        if self == EpisodeFilter::PAPER {
            "paper"
        } else if self == EpisodeFilter::LOOSE {
            "loose"
        } else {
            "custom"
        }
    }

    fn about(self) -> &'static str {
        match self.name() {
            "paper" => "tracks of at least 6 s: 2 s observed + 4 s future (60 frames at 10 Hz)",
            "loose" => "tracks of at least 3 s (horizons a track does not reach are not scored for it)",
            _ => "a filter of its own",
        }
    }
}

/// One scored trajectory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// Index of its scene in the list given to [`select_episodes`].
    pub scene: usize,
    /// Name of the scene's sequence (for reports and sequence-wise folds).
    pub sequence: String,
    /// The vehicle of interest.
    pub voi: AgentId,
    /// First observed frame.
    pub first_frame: usize,
    /// Number of observed frames.
    pub observed: usize,
    /// Number of future frames scored (at most the filter's future).
    pub future: usize,
}

impl Episode {
    /// Index of the last observed frame.
    pub fn last_observed(&self) -> usize {
        self.first_frame + self.observed - 1
    }

    /// Frame index of future step `k` (0-based: step 0 is the frame after the last observed).
    pub fn future_frame(&self, k: usize) -> usize {
        self.first_frame + self.observed + k
    }

    /// How far the vehicle travels from its last observed to its last scored position, metres
    /// (`scenes` as given to [`select_episodes`]): the tracks where copying and extrapolating
    /// differ most, which figures draw first.
    pub fn travel(&self, scenes: &[Scene]) -> f64 {
        let s = &scenes[self.scene];
        let at = |f: usize| s.frames[f].agent(self.voi).map(|a| a.position);
        match (at(self.last_observed()), at(self.future_frame(self.future - 1))) {
            (Some(a), Some(b)) => (b - a).norm(),
            _ => 0.0,
        }
    }
}

/// A scored track, as tables and prediction files name it: its sequence, vehicle and first
/// observed frame.
pub type TrackKey = (String, u32, usize);

impl Episode {
    /// The episode's [`TrackKey`].
    pub fn track_key(&self) -> TrackKey {
        (self.sequence.clone(), self.voi.0, self.first_frame)
    }
}

/// Speed below which a course is not defined (a parked car's position jitter), m/s.
pub const DRIVING_MPS: f64 = 2.0;

/// The signed turn of the course from velocity `a` to velocity `b`, radians; `None` where the
/// vehicle moves below [`DRIVING_MPS`] at either (no course to turn).
pub fn course_turn(a: nalgebra::Vector2<f64>, b: nalgebra::Vector2<f64>) -> Option<f64> {
    (a.norm().min(b.norm()) >= DRIVING_MPS).then(|| infer_sim::wrap_angle(b.y.atan2(b.x) - a.y.atan2(a.x)))
}

/// How the vehicle of an episode moved over its observed history: what a predictor knows
/// before it predicts, so a subset chosen by it is chosen without looking at the outcome
/// (selecting tracks by a predictor's *future* error favours any other predictor by regression
/// to the mean).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObservedMotion {
    /// Speed over the last 0.5 s observed, m/s.
    pub speed: f64,
    /// Magnitude of the course's turn rate between the first and the last 0.5 s observed,
    /// rad/s; 0 where the vehicle moves below 2 m/s at either end (no course to turn).
    pub yaw_rate: f64,
    /// Speed lost per second between the first and the last 0.5 s observed, m/s^2 (negative:
    /// it sped up).
    pub deceleration: f64,
}

impl Episode {
    /// The vehicle's [`ObservedMotion`] (`scenes` as given to [`select_episodes`]); `None`
    /// where its observed history is shorter than two half-second windows or has a gap.
    pub fn observed_motion(&self, scenes: &[Scene]) -> Option<ObservedMotion> {
        let s = &scenes[self.scene];
        let half = infer_sim::frames_in(0.5, s.frame_rate).max(1);
        if self.observed < 2 * half + 1 {
            return None;
        }
        let at = |f: usize| s.frames.get(f)?.agent(self.voi).map(|a| a.position);
        let velocity = |from: usize| Some((at(from + half)? - at(from)?) * s.frame_rate / half as f64);
        let (first, last) = (self.first_frame, self.last_observed() - half);
        let (a, b) = (velocity(first)?, velocity(last)?);
        // Between the two windows' centres.
        let dt = (last - first) as f64 / s.frame_rate;
        let yaw_rate = course_turn(a, b).map_or(0.0, |turn| turn.abs() / dt);
        Some(ObservedMotion { speed: b.norm(), yaw_rate, deceleration: (a.norm() - b.norm()) / dt })
    }
}

/// Selects one episode per run of consecutive frames of each Car/Van/Truck track: the first
/// `observed_s` observed, then up to `future_s` scored. Runs shorter than `min_total_s` are
/// dropped, and so are runs in which the vehicle leaves the `visible` grid of any frame's ego
/// view (its position could not be drawn or decoded there).
pub fn select_episodes(scenes: &[Scene], filter: &EpisodeFilter, visible: &GridSpec) -> Vec<Episode> {
    select_windows(scenes, filter, visible, None)
}

/// [`select_episodes`], and with `stride_s` further windows along each run: one starting every
/// `stride_s` seconds for as long as the rest of the run still passes the filter. For
/// training, where a 30 s run is five 6 s examples, not one. The first window of each run is
/// the episode [`select_episodes`] gives; windows of one run share its vehicle, so a fold
/// assignment by vehicle keeps them together.
pub fn select_windows(
    scenes: &[Scene],
    filter: &EpisodeFilter,
    visible: &GridSpec,
    stride_s: Option<f64>,
) -> Vec<Episode> {
    let mut out = Vec::new();
    for (si, scene) in scenes.iter().enumerate() {
        let fps = scene.frame_rate;
        let observed = EpisodeFilter::frames(filter.observed_s, fps);
        let future_max = EpisodeFilter::frames(filter.future_s, fps);
        let min_total = EpisodeFilter::frames(filter.min_total_s, fps).max(observed + 1);
        for track in scene.tracks().into_iter().filter(|t| t.class.is_vehicle()) {
            let stride = stride_s.map(|s| EpisodeFilter::frames(s, fps).max(1));
            for run in track.contiguous_runs() {
                let mut start = 0;
                while start + min_total <= run.len() {
                    let rest = &run[start..];
                    let future = (rest.len() - observed).min(future_max);
                    let window = &rest[..observed + future];
                    let inside = window
                        .iter()
                        .all(|(f, s)| visible.cell_of(scene.frames[*f].ego.to_local(s.position)).is_some());
                    if inside {
                        out.push(Episode {
                            scene: si,
                            sequence: scene.provenance.sequence.clone(),
                            voi: track.id,
                            first_frame: rest[0].0,
                            observed,
                            future,
                        });
                    }
                    match stride {
                        Some(k) => start += k,
                        None => break,
                    }
                }
            }
        }
    }
    out
}

/// Vehicle-frames that training windows of `filter` can be cut from in `scenes`: every frame of
/// a vehicle covered by some window of a run passing `filter` whose positions all lie in the
/// `visible` grid (the windows [`select_windows`] gives at any stride). The measure of how much
/// training a dataset holds, comparable between synthetic sets and KITTI (counted per vehicle,
/// not per scene frame).
pub fn window_frames(scenes: &[Scene], filter: &EpisodeFilter, visible: &GridSpec) -> usize {
    let mut covered = std::collections::HashSet::new();
    for e in select_windows(scenes, filter, visible, Some(0.0)) {
        for f in e.first_frame..e.first_frame + e.observed + e.future {
            covered.insert((e.scene, e.voi, f));
        }
    }
    covered.len()
}

/// How episodes are split into folds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SplitKind {
    /// Shuffle trajectories, deal them round-robin (the paper's protocol).
    Trajectories,
    /// Keep each sequence in one fold: largest sequences first, each to the smallest fold.
    Sequences,
}

impl infer_sim::Named for SplitKind {
    const ALL: &'static [Self] = &[SplitKind::Trajectories, SplitKind::Sequences];

    fn name(self) -> &'static str {
        match self {
            SplitKind::Trajectories => "trajectories",
            SplitKind::Sequences => "sequences",
        }
    }

    fn about(self) -> &'static str {
        match self {
            SplitKind::Trajectories => "trajectories dealt to folds (the paper's split)",
            SplitKind::Sequences => "each sequence whole in one fold: held-out folds are unseen streets",
        }
    }
}

/// Assigns each episode to one of `folds` folds, reproducibly from `seed`.
pub fn assign_folds(episodes: &[Episode], folds: usize, kind: SplitKind, seed: u64) -> Result<Vec<usize>> {
    if folds == 0 {
        return Err(EvalError::Request("--folds must be at least 1".into()));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut fold = vec![0; episodes.len()];
    match kind {
        SplitKind::Trajectories => {
            if episodes.len() < folds {
                return Err(EvalError::Request(format!("{} trajectories cannot fill {folds} folds", episodes.len())));
            }
            let mut order: Vec<usize> = (0..episodes.len()).collect();
            order.shuffle(&mut rng);
            for (k, i) in order.into_iter().enumerate() {
                fold[i] = k % folds;
            }
        }
        SplitKind::Sequences => {
            let mut seqs: Vec<(String, usize)> = Vec::new();
            for e in episodes {
                match seqs.iter_mut().find(|(s, _)| *s == e.sequence) {
                    Some((_, n)) => *n += 1,
                    None => seqs.push((e.sequence.clone(), 1)),
                }
            }
            if seqs.len() < folds {
                return Err(EvalError::Request(format!("{} sequences cannot fill {folds} folds", seqs.len())));
            }
            // Shuffle first so equal-sized sequences land in seed-dependent folds.
            seqs.shuffle(&mut rng);
            seqs.sort_by_key(|s| std::cmp::Reverse(s.1));
            let mut load = vec![0usize; folds];
            let mut of_seq = std::collections::HashMap::new();
            for (s, n) in seqs {
                let f = (0..folds).min_by_key(|f| (load[*f], *f)).unwrap();
                load[f] += n;
                of_seq.insert(s, f);
            }
            for (i, e) in episodes.iter().enumerate() {
                fold[i] = of_seq[&e.sequence];
            }
        }
    }
    Ok(fold)
}

/// Folds for `episodes` of `scenes` (a shifted domain: resampled, mirrored) carried over from
/// the fold assignment of the same trajectories in the unshifted data, so "fold F" names the
/// same vehicles in every domain (a checkpoint's held-out fold stays held out at 5 Hz).
///
/// Scenes correspond by index. An episode takes the fold of the reference episode of the same
/// scene and vehicle that starts nearest in time; a trajectory the reference did not select
/// (it qualifies only at the other rate) gets a fold from a hash of its identity.
pub fn carry_folds(
    reference_scenes: &[Scene],
    reference: &[Episode],
    reference_folds: &[usize],
    scenes: &[Scene],
    episodes: &[Episode],
    folds: usize,
) -> Vec<usize> {
    let start = |scenes: &[Scene], e: &Episode| scenes[e.scene].frames[e.first_frame].time;
    episodes
        .iter()
        .map(|e| {
            let t = start(scenes, e);
            reference
                .iter()
                .zip(reference_folds)
                .filter(|(r, _)| r.scene == e.scene && r.voi == e.voi)
                .min_by(|(a, _), (b, _)| {
                    (start(reference_scenes, a) - t).abs().total_cmp(&(start(reference_scenes, b) - t).abs())
                })
                .map(|(_, f)| *f)
                .unwrap_or_else(|| {
                    // FNV-1a over the sequence name and the vehicle id: stable across runs.
                    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
                    for b in e.sequence.bytes().chain(e.voi.0.to_le_bytes()) {
                        h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
                    }
                    (h % folds.max(1) as u64) as usize
                })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use infer_sim::{AgentClass, AgentState, Frame, Handedness, Pose2, Provenance};
    use nalgebra::Point2;

    /// A scene at `fps` with one car present in the given frames, 20 m ahead of a static ego.
    fn scene(fps: f64, frames: usize, present: impl Fn(usize) -> bool, class: AgentClass) -> Scene {
        Scene {
            provenance: Provenance::new("t", "s"),
            frame_rate: fps,
            handedness: Handedness::Right,
            frames: (0..frames)
                .map(|f| Frame {
                    time: f as f64 / fps,
                    ego: Pose2::new(0.0, 0.0, 0.0),
                    agents: present(f)
                        .then(|| AgentState {
                            id: AgentId(3),
                            class,
                            position: Point2::new(20.0, 0.0),
                            heading: 0.0,
                            length: 4.0,
                            width: 2.0,
                            speed: None,
                        })
                        .into_iter()
                        .collect(),
                })
                .collect(),
            map: vec![],
        }
    }

    #[test]
    fn training_windows_slide_along_each_run_while_the_rest_passes_the_filter() {
        // A 100-frame run: windows start at 0, 20, 40 (the rest is 100, 80, 60 frames); at 60
        // only 40 frames are left, under the paper's 60.
        let s = scene(10.0, 100, |_| true, AgentClass::Car);
        let w = select_windows(std::slice::from_ref(&s), &EpisodeFilter::PAPER, &GridSpec::PAPER, Some(2.0));
        assert_eq!(w.iter().map(|e| (e.first_frame, e.future)).collect::<Vec<_>>(), [(0, 40), (20, 40), (40, 40)]);
        assert_eq!(w[0], select_episodes(std::slice::from_ref(&s), &EpisodeFilter::PAPER, &GridSpec::PAPER)[0]);
        // The loose filter keeps shorter futures at the end of the run.
        let l = select_windows(&[s], &EpisodeFilter::LOOSE, &GridSpec::PAPER, Some(2.0));
        assert_eq!(
            l.iter().map(|e| (e.first_frame, e.future)).collect::<Vec<_>>(),
            [(0, 40), (20, 40), (40, 40), (60, 20)]
        );
        // A stride that jumps past the end of the run stops there (it once underflowed).
        let s = scene(10.0, 100, |_| true, AgentClass::Car);
        let w = select_windows(&[s], &EpisodeFilter::LOOSE, &GridSpec::PAPER, Some(6.0));
        assert_eq!(w.iter().map(|e| e.first_frame).collect::<Vec<_>>(), [0, 60]);
    }

    #[test]
    fn training_frames_count_each_vehicle_frame_a_window_can_cover_once() {
        // Runs of 25 and 60 frames (a gap of 5): the loose filter (3 s) covers all 60 of the
        // second run, once however many windows overlap it, and none of the first.
        let s = scene(10.0, 90, |f| !(25..30).contains(&f), AgentClass::Car);
        assert_eq!(window_frames(std::slice::from_ref(&s), &EpisodeFilter::LOOSE, &GridSpec::PAPER), 60);
        // A car outside the grid covers nothing; pedestrians never count.
        let far = GridSpec::square(4, 1.0);
        assert_eq!(window_frames(std::slice::from_ref(&s), &EpisodeFilter::LOOSE, &far), 0);
        let p = scene(10.0, 90, |_| true, AgentClass::Pedestrian);
        assert_eq!(window_frames(&[p], &EpisodeFilter::LOOSE, &GridSpec::PAPER), 0);
    }

    #[test]
    fn paper_filter_keeps_60_frame_runs_and_caps_the_future() {
        let s = scene(10.0, 100, |_| true, AgentClass::Car);
        let e = select_episodes(&[s], &EpisodeFilter::PAPER, &GridSpec::PAPER);
        assert_eq!(e.len(), 1);
        assert_eq!((e[0].first_frame, e[0].observed, e[0].future), (0, 20, 40));
        let short = scene(10.0, 59, |_| true, AgentClass::Car);
        assert!(select_episodes(std::slice::from_ref(&short), &EpisodeFilter::PAPER, &GridSpec::PAPER).is_empty());
        let loose = select_episodes(&[short], &EpisodeFilter::LOOSE, &GridSpec::PAPER);
        assert_eq!(loose[0].future, 39);
    }

    #[test]
    fn gaps_split_tracks_and_pedestrians_are_not_vois() {
        // Present 0..35 and 40..100: only the second run is long enough for the paper filter.
        let s = scene(10.0, 100, |f| !(35..40).contains(&f), AgentClass::Car);
        let e = select_episodes(&[s], &EpisodeFilter::PAPER, &GridSpec::PAPER);
        assert_eq!(e.len(), 1);
        assert_eq!(e[0].first_frame, 40);
        let p = scene(10.0, 100, |_| true, AgentClass::Pedestrian);
        assert!(select_episodes(&[p], &EpisodeFilter::LOOSE, &GridSpec::PAPER).is_empty());
    }

    #[test]
    fn carried_folds_follow_the_trajectories_not_their_positions_in_the_list() {
        // Six scenes at 10 Hz, one car each; the same data at 5 Hz loses scene 2's car (too
        // short at 5 Hz) and adds nothing. Every remaining car keeps its 10 Hz fold, although
        // a fresh assignment over the shorter list would reshuffle them.
        let reference: Vec<Scene> =
            (0..6).map(|i| scene(10.0, if i == 2 { 60 } else { 100 }, |_| true, AgentClass::Car)).collect();
        let ref_eps = select_episodes(&reference, &EpisodeFilter::PAPER, &GridSpec::PAPER);
        let ref_folds = assign_folds(&ref_eps, 3, SplitKind::Trajectories, 4).unwrap();
        let shifted: Vec<Scene> = reference
            .iter()
            .enumerate()
            .map(|(i, s)| if i == 2 { scene(5.0, 29, |_| true, AgentClass::Car) } else { s.subsampled(2) })
            .collect();
        let eps = select_episodes(&shifted, &EpisodeFilter::PAPER, &GridSpec::PAPER);
        assert_eq!(eps.len(), 5);
        let carried = carry_folds(&reference, &ref_eps, &ref_folds, &shifted, &eps, 3);
        for (e, f) in eps.iter().zip(&carried) {
            let r = ref_eps.iter().position(|r| r.scene == e.scene).unwrap();
            assert_eq!(*f, ref_folds[r], "scene {}", e.scene);
        }
        // A trajectory unknown to the reference gets a stable fold of its own.
        let unknown =
            Episode { scene: 0, sequence: "s".into(), voi: AgentId(99), first_frame: 0, observed: 10, future: 20 };
        let a = carry_folds(&reference, &ref_eps, &ref_folds, &shifted, std::slice::from_ref(&unknown), 3);
        let b = carry_folds(&reference, &ref_eps, &ref_folds, &shifted, std::slice::from_ref(&unknown), 3);
        assert_eq!(a, b);
        assert!(a[0] < 3);
    }

    #[test]
    fn observed_motion_reads_the_turn_and_the_braking_of_the_observed_history_only() {
        use infer_sim::testing::{SceneBuilder, car, convoy};
        let at_rest = |_| Pose2::new(0.0, 0.0, 0.0);
        // 10 m/s on a circle of 50 m: the course turns at 0.2 rad/s; a chord's direction is its
        // middle tangent's, so the two half-second windows see exactly 0.2 x 1.4 s of turn.
        let turning = SceneBuilder::new("turn")
            .frames(80, at_rest, |f| {
                let a = 0.2 * f as f64 / 10.0;
                vec![AgentState {
                    position: Point2::new(5.0 + 50.0 * a.sin(), 50.0 * (1.0 - a.cos())),
                    ..car(3, 0.0, 0.0)
                }]
            })
            .build();
        // From 15 m/s, braking at 2 m/s^2; then, after the observed 2 s, a sharp turn nobody saw.
        let braking = SceneBuilder::new("brake")
            .frames(70, at_rest, |f| {
                let t = f as f64 / 10.0;
                let y = if t > 2.0 { 3.0 * (t - 2.0) } else { 0.0 };
                vec![car(3, 5.0 + 15.0 * t - t * t, y)]
            })
            .build();
        let scenes = [turning, braking, convoy("straight", 10.0, 7.0, 1, 4.0)];
        let eps = select_episodes(&scenes, &EpisodeFilter::PAPER, &GridSpec::PAPER);
        assert_eq!(eps.len(), 3);
        let m: Vec<ObservedMotion> = eps.iter().map(|e| e.observed_motion(&scenes).unwrap()).collect();
        assert!((m[0].yaw_rate - 0.2).abs() < 1e-9 && m[0].deceleration.abs() < 1e-9, "{:?}", m[0]);
        assert!((m[1].deceleration - 2.0).abs() < 1e-9 && m[1].yaw_rate == 0.0, "{:?}", m[1]);
        // Over frames 14-19, the last half second of the 20 observed: 15 - 2 x 1.65 s.
        assert!((m[1].speed - 11.7).abs() < 1e-9, "{:?}", m[1]);
        assert!(m[2].yaw_rate == 0.0 && m[2].deceleration.abs() < 1e-9 && (m[2].speed - 10.0).abs() < 1e-9);
        // Too short a history to hold two windows.
        assert_eq!(Episode { observed: 10, ..eps[0].clone() }.observed_motion(&scenes), None);
    }

    #[test]
    fn windows_are_in_seconds_at_any_frame_rate() {
        let s = scene(5.0, 40, |_| true, AgentClass::Van);
        let e = select_episodes(&[s], &EpisodeFilter::PAPER, &GridSpec::PAPER);
        assert_eq!((e[0].observed, e[0].future), (10, 20));
    }

    #[test]
    fn folds_are_balanced_and_reproducible() {
        let eps: Vec<Episode> = (0..23)
            .map(|i| Episode {
                scene: 0,
                sequence: format!("s{}", i % 7),
                voi: AgentId(i),
                first_frame: 0,
                observed: 20,
                future: 40,
            })
            .collect();
        let a = assign_folds(&eps, 5, SplitKind::Trajectories, 1).unwrap();
        assert_eq!(a, assign_folds(&eps, 5, SplitKind::Trajectories, 1).unwrap());
        assert_ne!(a, assign_folds(&eps, 5, SplitKind::Trajectories, 2).unwrap());
        let counts: Vec<usize> = (0..5).map(|f| a.iter().filter(|x| **x == f).count()).collect();
        assert!(counts.iter().all(|c| *c == 4 || *c == 5), "{counts:?}");
        let b = assign_folds(&eps, 5, SplitKind::Sequences, 1).unwrap();
        for (i, e) in eps.iter().enumerate() {
            for (j, f) in eps.iter().enumerate() {
                if e.sequence == f.sequence {
                    assert_eq!(b[i], b[j]);
                }
            }
        }
        assert!(assign_folds(&eps[..3], 5, SplitKind::Trajectories, 1).is_err());
    }
}
