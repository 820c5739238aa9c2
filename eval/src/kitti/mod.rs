//! Real scenes from the KITTI layout of `../shared/data/kitti` (see its README).
//!
//! * Tracking sequences: vehicles from `label_02` in each frame's camera frame, ego motion from
//!   `poses`. The ground plane is the camera's `(x, z)`: with `y` pointing down that pair is
//!   right-handed seen from above, so world `(X, Z)` of the pose frame is the scene's world
//!   frame unchanged.
//! * Raw drives (`raw/trajectories.json`): image axes (`y` down) are mirrored, so the scene's
//!   world is `(x, -y)`. A drive that records the same run as a tracking sequence is found by
//!   registration and lends that sequence its semantic map; the others become scenes of their
//!   own with `track_0` as the ego.
//! * Maps (`raw/maps`): class 1 fills the road channel, classes 2-4 (sidewalk, building,
//!   vegetation) the obstacle channel. There are no lane markings in real KITTI data: the lane
//!   channel of every real grid is empty.

pub mod files;
pub mod registration;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::{Matrix2, Point2, Vector2};
use serde::Serialize;

use infer_sim::{
    Affine2, AgentClass, AgentId, AgentState, ClassRaster, Frame, Georef, Handedness, Interpolation, MapLayer, Pose2,
    Provenance, RasterLayer, Scene, StaticChannel,
};

use crate::error::{EvalError, Result};
use files::{LabelRow, RawDrives, RawTrack};
use registration::{PointPair, RegistrationParameters, ResidualStats, register};

/// Frame rate of every KITTI recording.
pub const KITTI_FPS: f64 = 10.0;

/// The default data folder, relative to the working directory.
pub const DEFAULT_ROOT: &str = "../shared/data/kitti";

/// How to load the KITTI folder.
#[derive(Clone, Debug)]
pub struct KittiOptions {
    /// The folder with `tracking/` and `raw/`.
    pub root: PathBuf,
    /// Registration knobs.
    pub registration: RegistrationParameters,
    /// Also build scenes from raw drives that match no tracking sequence.
    pub include_raw_only: bool,
    /// A raw drive is accepted as the same recording as a tracking sequence when the median
    /// residual of the global fit is below this (metres).
    pub max_pairing_residual: f64,
}

impl KittiOptions {
    /// Defaults for a given root.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self {
            root: root.into(),
            registration: RegistrationParameters::default(),
            include_raw_only: true,
            max_pairing_residual: 3.0,
        }
    }
}

/// Registration of a tracking sequence onto a raw drive's map.
#[derive(Clone, Debug, Serialize)]
pub struct MapRegistration {
    /// The raw drive whose map was used.
    pub drive: String,
    /// Global fit: median / p90 residual, metres.
    pub global: ResidualStats,
    /// Per-frame windowed fit: median / p90 residual, metres.
    pub windowed: ResidualStats,
    /// Scale of the global fit (raw metres per pose metre).
    pub scale: f64,
    /// Whether the map's image axes are a mirror image of the pose frame (true on KITTI).
    pub reflected: bool,
    /// Pairs kept after outlier rejection / pairs matched.
    pub pairs: (usize, usize),
}

/// What was loaded for one scene.
#[derive(Clone, Debug, Serialize)]
pub struct SequenceInfo {
    /// Sequence (`0005`) or drive (`2011_09_26_drive_0001_sync`) name.
    pub name: String,
    /// `kitti-tracking` or `kitti-raw`.
    pub dataset: String,
    /// Number of frames.
    pub frames: usize,
    /// Number of Car/Van/Truck tracks.
    pub vehicle_tracks: usize,
    /// Map source, if any, with its registration (tracking sequences only).
    pub map: Option<String>,
    /// The registration of the map, for tracking sequences with one.
    pub registration: Option<MapRegistration>,
    /// Number of detections in `det_02_pointrcnn`, when the file exists.
    pub detections: Option<usize>,
}

/// All real scenes, with what was learnt while loading them.
#[derive(Clone, Debug)]
pub struct KittiDataset {
    /// Scenes in load order: tracking sequences by name, then raw-only drives by name.
    pub scenes: Vec<Scene>,
    /// One entry per scene, same order.
    pub info: Vec<SequenceInfo>,
    /// Car detections (`det_02_pointrcnn`, type 2) per scene and frame: footprint centres in
    /// the scene's world frame; `None` for scenes without a detection file.
    pub detections: Vec<Option<Vec<Vec<Point2<f64>>>>>,
    /// The same detections as boxes (centre, heading, length, width; class Car, id 0): what a
    /// detector gives a predictor instead of labelled boxes ([`crate::observation`]).
    pub detection_boxes: Vec<Option<Vec<Vec<AgentState>>>>,
}

struct Paths {
    labels: PathBuf,
    poses: PathBuf,
    detections: PathBuf,
    trajectories: PathBuf,
    maps: PathBuf,
}

impl Paths {
    fn new(root: &Path) -> Self {
        let t = root.join("tracking").join("training");
        Self {
            labels: t.join("label_02"),
            poses: t.join("poses"),
            detections: t.join("det_02_pointrcnn"),
            trajectories: root.join("raw").join("trajectories.json"),
            maps: root.join("raw").join("maps"),
        }
    }
}

/// Loads every tracking sequence and raw drive under `opts.root`.
pub fn load(opts: &KittiOptions) -> Result<KittiDataset> {
    let paths = Paths::new(&opts.root);
    if !opts.root.is_dir() {
        return Err(EvalError::invalid(&opts.root, "KITTI folder not found (set --kitti-root)"));
    }
    let sequences = list_sequences(&paths)?;
    let drives =
        if paths.trajectories.exists() { files::parse_raw_drives(&paths.trajectories)? } else { RawDrives::new() };
    let mut used_drives = std::collections::BTreeSet::new();
    let mut scenes = Vec::new();
    let mut info = Vec::new();
    let mut all_detections = Vec::new();
    let mut all_boxes = Vec::new();
    for name in &sequences {
        let labels = files::parse_labels(&paths.labels.join(format!("{name}.txt")))?;
        let pose_path = paths.poses.join(format!("{name}.txt"));
        let poses = files::parse_poses(&pose_path)?;
        let needed = labels.iter().map(|r| r.frame + 1).max().unwrap_or(0);
        if poses.len() < needed {
            return Err(EvalError::invalid(
                &pose_path,
                format!("{} poses, but label_02/{name}.txt has frames up to {}", poses.len(), needed - 1),
            ));
        }
        let mut scene = tracking_scene(name, &labels, &poses);
        let det_path = paths.detections.join(format!("{name}.txt"));
        let (detections, cars, boxes) = if det_path.exists() {
            let rows = files::parse_detections(&det_path)?;
            let mut per_frame = vec![Vec::new(); poses.len()];
            let mut boxes = vec![Vec::new(); poses.len()];
            for r in rows.iter().filter(|r| r.class_code == 2 && r.frame < poses.len()) {
                let m = &poses[r.frame];
                per_frame[r.frame].push(ground_point(m, r.xyz));
                boxes[r.frame].push(AgentState {
                    id: AgentId(0),
                    class: AgentClass::Car,
                    position: ground_point(m, r.xyz),
                    heading: ground_heading(m, r.ry),
                    length: r.hwl[2] as f32,
                    width: r.hwl[1] as f32,
                    speed: None,
                });
            }
            (Some(rows.len()), Some(per_frame), Some(boxes))
        } else {
            (None, None, None)
        };
        all_detections.push(cars);
        all_boxes.push(boxes);
        let mut registration = None;
        if let Some((drive, reg)) = pair_with_drive(&scene, &labels, &drives, opts) {
            let map_path = paths.maps.join(format!("{drive}_map.png"));
            if map_path.exists() {
                let classes = Arc::new(files::load_class_map(&map_path)?);
                let pixel = raw_world_to_pixel();
                let georef = |r: &registration::Registration| {
                    Georef::PerFrame(r.per_frame.iter().map(|t| pixel.compose(t)).collect())
                };
                // Every vehicle that can be a target gets the map registered without its own
                // track, so its grids never encode where it went.
                let tracks = &drives[&drive];
                let mut vehicles: Vec<u32> = labels
                    .iter()
                    .filter(|r| AgentClass::from_kitti(&r.class).is_some_and(|c| c.is_vehicle()))
                    .map(|r| r.track_id)
                    .collect();
                vehicles.sort_unstable();
                vehicles.dedup();
                let n = scene.frames.len();
                let target_georefs = vehicles
                    .into_iter()
                    .map(|id| {
                        let pairs = drive_pairs(&scene, &labels, tracks, Some(id));
                        let without = register(&pairs, n, &opts.registration).unwrap_or_else(|| reg.clone());
                        (id, georef(&without))
                    })
                    .collect();
                scene.map.push(map_layer(classes, georef(&reg), target_georefs));
                registration = Some(MapRegistration {
                    drive: drive.clone(),
                    global: reg.global_residual,
                    windowed: reg.windowed_residual,
                    scale: reg.global.scale(),
                    reflected: pixel.compose(&reg.global).is_reflection(),
                    pairs: reg.pairs_used,
                });
            }
            used_drives.insert(drive);
        }
        info.push(SequenceInfo {
            name: name.clone(),
            dataset: "kitti-tracking".into(),
            frames: scene.frames.len(),
            vehicle_tracks: scene.tracks().iter().filter(|t| t.class.is_vehicle()).count(),
            map: registration.as_ref().map(|r| r.drive.clone()),
            registration,
            detections,
        });
        scenes.push(scene);
    }
    if opts.include_raw_only {
        for (drive, tracks) in drives.iter().filter(|(d, _)| !used_drives.contains(*d)) {
            let map_path = paths.maps.join(format!("{drive}_map.png"));
            let classes = if map_path.exists() { Some(Arc::new(files::load_class_map(&map_path)?)) } else { None };
            let scene = raw_scene(drive, tracks, classes);
            info.push(SequenceInfo {
                name: drive.clone(),
                dataset: "kitti-raw".into(),
                frames: scene.frames.len(),
                vehicle_tracks: scene.tracks().iter().filter(|t| t.class.is_vehicle()).count(),
                map: map_path.exists().then(|| format!("{drive} (own frame)")),
                registration: None,
                detections: None,
            });
            scenes.push(scene);
            all_detections.push(None);
            all_boxes.push(None);
        }
    }
    Ok(KittiDataset { scenes, info, detections: all_detections, detection_boxes: all_boxes })
}

/// The `NNNN` of every `NNNN.txt` in `dir` (none if `dir` is missing).
fn sequence_files(dir: &Path) -> Result<std::collections::BTreeSet<String>> {
    if !dir.is_dir() {
        return Ok(Default::default());
    }
    let entries = std::fs::read_dir(dir).map_err(|e| EvalError::io(dir, e))?;
    Ok(entries
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().to_str().and_then(|n| n.strip_suffix(".txt")).map(str::to_string))
        .collect())
}

/// The tracking sequences of the folder: every sequence any of its per-sequence folders
/// names. Each needs its labels and poses, and its detections where the folder has
/// detections at all: a sequence missing one would otherwise drop out (or lose its
/// detections) without a word, and change every result that pools it.
fn list_sequences(paths: &Paths) -> Result<Vec<String>> {
    let labels = sequence_files(&paths.labels)?;
    let poses = sequence_files(&paths.poses)?;
    let detections = sequence_files(&paths.detections)?;
    let calib = sequence_files(&paths.labels.with_file_name("calib"))?;
    let named: std::collections::BTreeSet<&String> =
        labels.iter().chain(&poses).chain(&detections).chain(&calib).collect();
    if labels.is_empty() {
        return Err(EvalError::invalid(&paths.labels, "no label files (NNNN.txt) found"));
    }
    let mut missing = Vec::new();
    for name in &named {
        let mut lacks = Vec::new();
        for (set, dir) in [(&labels, "label_02"), (&poses, "poses")] {
            if !set.contains(*name) {
                lacks.push(format!("{dir}/{name}.txt"));
            }
        }
        if !detections.is_empty() && !detections.contains(*name) {
            lacks.push(format!("det_02_pointrcnn/{name}.txt"));
        }
        if !lacks.is_empty() {
            missing.push(format!("sequence {name} has no {}", lacks.join(" and no ")));
        }
    }
    if !missing.is_empty() {
        return Err(EvalError::invalid(
            paths.labels.parent().unwrap_or(&paths.labels),
            format!(
                "incomplete KITTI folder: {} (restore the files, or remove the sequence everywhere)",
                missing.join("; ")
            ),
        ));
    }
    Ok(labels.into_iter().collect())
}

/// Ground-plane pose of a camera-to-world matrix: position `(t_x, t_z)`, heading of the
/// camera's forward axis projected onto `(x, z)`.
fn ground_pose(m: &[f64; 12]) -> Pose2 {
    Pose2::new(m[3], m[11], m[10].atan2(m[2]))
}

/// A camera-frame point mapped to the ground plane of the world frame.
fn ground_point(m: &[f64; 12], p: [f64; 3]) -> Point2<f64> {
    let x = m[0] * p[0] + m[1] * p[1] + m[2] * p[2] + m[3];
    let z = m[8] * p[0] + m[9] * p[1] + m[10] * p[2] + m[11];
    Point2::new(x, z)
}

/// World heading of a KITTI box yaw: the box's length axis is `(cos ry, 0, -sin ry)` in the camera.
fn ground_heading(m: &[f64; 12], ry: f64) -> f64 {
    let d = [ry.cos(), 0.0, -ry.sin()];
    let x = m[0] * d[0] + m[1] * d[1] + m[2] * d[2];
    let z = m[8] * d[0] + m[9] * d[1] + m[10] * d[2];
    z.atan2(x)
}

fn tracking_scene(name: &str, labels: &[LabelRow], poses: &[[f64; 12]]) -> Scene {
    let mut frames: Vec<Frame> = poses
        .iter()
        .enumerate()
        .map(|(i, m)| Frame { time: i as f64 / KITTI_FPS, ego: ground_pose(m), agents: Vec::new() })
        .collect();
    let mut by_track: BTreeMap<(u32, usize), Point2<f64>> = BTreeMap::new();
    for r in labels {
        by_track.insert((r.track_id, r.frame), ground_point(&poses[r.frame], r.xyz));
    }
    for r in labels {
        let m = &poses[r.frame];
        let position = by_track[&(r.track_id, r.frame)];
        let prev = r.frame.checked_sub(1).and_then(|f| by_track.get(&(r.track_id, f)).map(|p| (f, *p)));
        let next = by_track.get(&(r.track_id, r.frame + 1)).map(|p| (r.frame + 1, *p));
        let speed = match (prev, next) {
            (Some((fa, a)), Some((fb, b))) => Some((b - a).norm() / ((fb - fa) as f64 / KITTI_FPS)),
            (Some((fa, a)), None) => Some((position - a).norm() / ((r.frame - fa) as f64 / KITTI_FPS)),
            (None, Some((fb, b))) => Some((b - position).norm() / ((fb - r.frame) as f64 / KITTI_FPS)),
            (None, None) => None,
        };
        frames[r.frame].agents.push(AgentState {
            id: AgentId(r.track_id),
            class: AgentClass::from_kitti(&r.class).unwrap_or(AgentClass::Misc),
            position,
            heading: ground_heading(m, r.ry),
            length: r.hwl[2] as f32,
            width: r.hwl[1] as f32,
            speed,
        });
    }
    Scene {
        provenance: Provenance::new("kitti-tracking", name),
        frame_rate: KITTI_FPS,
        handedness: Handedness::Right,
        frames,
        map: Vec::new(),
    }
}

/// Raw-drive world point `(x, y_image)` -> the right-handed scene world `(x, -y)`.
fn raw_point(t: &RawTrack, frame: usize) -> Option<Point2<f64>> {
    let i = frame.checked_sub(t.start)?;
    Some(Point2::new(*t.trajectory[0].get(i)?, -*t.trajectory[1].get(i)?))
}

/// Scene world -> map pixel: pixel `(col, row) = (2x, 2y_image) = (2x, -2y)`.
fn raw_world_to_pixel() -> Affine2 {
    Affine2 { linear: Matrix2::new(2.0, 0.0, 0.0, -2.0), translation: Vector2::zeros() }
}

fn map_layer(classes: Arc<ClassRaster>, georef: Georef, target_georefs: BTreeMap<u32, Georef>) -> MapLayer {
    MapLayer::Raster(RasterLayer {
        classes,
        class_channels: vec![
            (1, StaticChannel::Road),
            (2, StaticChannel::Obstacles),
            (3, StaticChannel::Obstacles),
            (4, StaticChannel::Obstacles),
        ],
        georef,
        target_georefs,
        interpolation: Interpolation::Nearest,
    })
}

/// Finds the raw drive recording the same run as `scene` (same frame count, lowest residual
/// under [`KittiOptions::max_pairing_residual`]) and registers it.
fn pair_with_drive(
    scene: &Scene,
    labels: &[LabelRow],
    drives: &RawDrives,
    opts: &KittiOptions,
) -> Option<(String, registration::Registration)> {
    let n = scene.frames.len();
    let mut best: Option<(String, registration::Registration)> = None;
    for (drive, tracks) in drives {
        let ego = &tracks["track_0"];
        if ego.start != 0 || ego.end + 1 != n {
            continue;
        }
        let pairs = drive_pairs(scene, labels, tracks, None);
        let Some(reg) = register(&pairs, n, &opts.registration) else { continue };
        if reg.global_residual.median <= opts.max_pairing_residual
            && best.as_ref().is_none_or(|(_, b)| reg.global_residual.median < b.global_residual.median)
        {
            best = Some((drive.clone(), reg));
        }
    }
    best
}

/// The matched points of a tracking scene and a raw drive of the same run: the ego path and
/// every labelled object at every frame both record it, less the track `exclude`.
fn drive_pairs(
    scene: &Scene,
    labels: &[LabelRow],
    tracks: &BTreeMap<String, RawTrack>,
    exclude: Option<u32>,
) -> Vec<PointPair> {
    let ego = &tracks["track_0"];
    let mut pairs: Vec<PointPair> = (0..scene.frames.len())
        .filter_map(|f| {
            raw_point(ego, f).map(|q| PointPair { frame: f, source: scene.frames[f].ego.position, target: q })
        })
        .collect();
    for r in labels.iter().filter(|r| Some(r.track_id) != exclude) {
        let raw = tracks.get(&format!("track_{}", r.track_id + 1)).and_then(|t| raw_point(t, r.frame));
        if let (Some(q), Some(a)) = (raw, scene.frames[r.frame].agent(AgentId(r.track_id))) {
            pairs.push(PointPair { frame: r.frame, source: a.position, target: q });
        }
    }
    pairs
}

/// How far a scored vehicle's own track moves the map under its future positions.
///
/// A tracking sequence's map is registered with every labelled object's positions. Fitted
/// that way, the map drawn for a vehicle of interest would be aligned partly by its own
/// future positions, which the grids must not encode; so every vehicle's grids use the
/// registration fitted without its track ([`infer_sim::RasterLayer::target_georefs`]). This
/// measures what that removes: for each scored episode (`filter`) of each sequence with a
/// map, the distance between where the two registrations put the vehicle's true position in
/// the map, at each future frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SelfRegistrationShift {
    /// The sequence.
    pub sequence: String,
    /// The vehicle of interest.
    pub vehicle: u32,
    /// The largest displacement over its future frames, metres.
    pub max_m: f64,
    /// The mean displacement over its future frames, metres.
    pub mean_m: f64,
}

/// [`SelfRegistrationShift`] of every scored episode (`filter`) of every sequence with a map.
pub fn self_registration_shifts(
    opts: &KittiOptions,
    filter: &crate::EpisodeFilter,
) -> Result<Vec<SelfRegistrationShift>> {
    let paths = Paths::new(&opts.root);
    let drives =
        if paths.trajectories.exists() { files::parse_raw_drives(&paths.trajectories)? } else { RawDrives::new() };
    let mut out = Vec::new();
    for name in list_sequences(&paths)? {
        let labels = files::parse_labels(&paths.labels.join(format!("{name}.txt")))?;
        let poses = files::parse_poses(&paths.poses.join(format!("{name}.txt")))?;
        let scene = tracking_scene(&name, &labels, &poses);
        let Some((drive, full)) = pair_with_drive(&scene, &labels, &drives, opts) else { continue };
        let n = scene.frames.len();
        let scenes = std::slice::from_ref(&scene);
        for e in crate::select_episodes(scenes, filter, &infer_sim::GridSpec::PAPER) {
            let pairs = drive_pairs(&scene, &labels, &drives[&drive], Some(e.voi.0));
            let Some(without) = register(&pairs, n, &opts.registration) else { continue };
            let shifts: Vec<f64> = (0..e.future)
                .map(|k| {
                    let f = e.future_frame(k);
                    let p =
                        scene.frames[f].agent(e.voi).expect("episodes cover runs where the VoI is present").position;
                    (full.per_frame[f].apply(p) - without.per_frame[f].apply(p)).norm()
                })
                .collect();
            out.push(SelfRegistrationShift {
                sequence: name.clone(),
                vehicle: e.voi.0,
                max_m: shifts.iter().copied().fold(0.0, f64::max),
                mean_m: shifts.iter().sum::<f64>() / shifts.len().max(1) as f64,
            });
        }
    }
    Ok(out)
}

/// Headings from motion: direction of the displacement over a centred window of about 0.4 s;
/// where the object moves less than 0.3 m over it, the nearest valid heading is kept (0 if the
/// object never moves).
pub fn headings_from_motion(points: &[Point2<f64>], half_window: usize) -> Vec<f64> {
    let n = points.len();
    let mut out: Vec<Option<f64>> = (0..n)
        .map(|i| {
            let a = points[i.saturating_sub(half_window)];
            let b = points[(i + half_window).min(n - 1)];
            let d = b - a;
            (d.norm() >= 0.3).then(|| d.y.atan2(d.x))
        })
        .collect();
    let first = out.iter().flatten().next().copied().unwrap_or(0.0);
    let mut last = first;
    for h in out.iter_mut() {
        match h {
            Some(v) => last = *v,
            None => *h = Some(last),
        }
    }
    out.into_iter().map(|h| h.unwrap_or(first)).collect()
}

fn raw_scene(drive: &str, tracks: &BTreeMap<String, RawTrack>, classes: Option<Arc<ClassRaster>>) -> Scene {
    let ego = &tracks["track_0"];
    let n = ego.end + 1;
    let pts = |t: &RawTrack| (t.start..=t.end).filter_map(|f| raw_point(t, f)).collect::<Vec<_>>();
    let ego_pts = pts(ego);
    let ego_h = headings_from_motion(&ego_pts, 2);
    let mut frames: Vec<Frame> = (0..n)
        .map(|f| {
            let i = f.saturating_sub(ego.start).min(ego_pts.len() - 1);
            Frame { time: f as f64 / KITTI_FPS, ego: Pose2 { position: ego_pts[i], heading: ego_h[i] }, agents: vec![] }
        })
        .collect();
    for (name, t) in tracks.iter().filter(|(k, _)| k.as_str() != "track_0") {
        let Some(id) = name.strip_prefix("track_").and_then(|k| k.parse::<u32>().ok()) else { continue };
        let class = AgentClass::from_kitti(&t.cls).unwrap_or(AgentClass::Misc);
        let (length, width) = class.default_size();
        let p = pts(t);
        let h = headings_from_motion(&p, 2);
        for (i, f) in (t.start..=t.end).enumerate().filter(|(_, f)| *f < n) {
            let speed = if p.len() > 1 {
                let (a, b) = (i.saturating_sub(1), (i + 1).min(p.len() - 1));
                Some((p[b] - p[a]).norm() / ((b - a) as f64 / KITTI_FPS))
            } else {
                None
            };
            frames[f].agents.push(AgentState {
                id: AgentId(id),
                class,
                position: p[i],
                heading: h[i],
                length,
                width,
                speed,
            });
        }
    }
    let map =
        classes.map(|c| vec![map_layer(c, Georef::Fixed(raw_world_to_pixel()), BTreeMap::new())]).unwrap_or_default();
    Scene {
        provenance: Provenance::new("kitti-raw", drive),
        frame_rate: KITTI_FPS,
        handedness: Handedness::Right,
        frames,
        map,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_ground_plane_is_right_handed_from_above() {
        // Identity pose: the camera looks along world +Z, i.e. heading +90 degrees in (X, Z).
        let id = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        let ego = ground_pose(&id);
        assert!((ego.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // A point 2 m to the camera's left (x = -2) and 10 m ahead is (forward 10, left 2).
        let p = ground_point(&id, [-2.0, 1.5, 10.0]);
        let local = ego.to_local(p);
        assert!((local.x - 10.0).abs() < 1e-12 && (local.y - 2.0).abs() < 1e-12);
        // ry = -pi/2: the box points away from the camera, along the ego's heading.
        assert!(infer_sim::wrap_angle(ground_heading(&id, -std::f64::consts::FRAC_PI_2) - ego.heading).abs() < 1e-12);
        // ry = 0: the box's length runs along camera +x, the ego's right: heading 0 in (X, Z).
        assert!(ground_heading(&id, 0.0).abs() < 1e-12);
    }

    #[test]
    fn headings_from_motion_hold_through_stops() {
        let pts: Vec<Point2<f64>> = (0..10).map(|i| Point2::new(if i < 5 { i as f64 } else { 4.0 }, 0.0)).collect();
        let h = headings_from_motion(&pts, 1);
        assert!(h.iter().all(|v| v.abs() < 1e-12));
        let up: Vec<Point2<f64>> = (0..5).map(|i| Point2::new(0.0, -(i as f64))).collect();
        assert!(headings_from_motion(&up, 1).iter().all(|v| (v + std::f64::consts::FRAC_PI_2).abs() < 1e-12));
    }
}
