//! The one scene representation that synthetic and real data share.
//!
//! A [`Scene`] is a driving sequence over time in metric world coordinates: per-frame agent
//! states and the ego pose, static map layers, the frame rate, the traffic handedness and where
//! the data came from. Everything downstream (rasteriser, episodes, predictors, metrics)
//! reads scenes, so a difference in results between datasets is a difference in data.

use std::sync::Arc;

use nalgebra::Point2;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::geometry::{Affine2, Pose2, reflect_x_axis, wrap_angle};

/// Identifier of an agent, unique within a scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, JsonSchema)]
pub struct AgentId(pub u32);

/// Object class of an agent, following KITTI's vocabulary.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
pub enum AgentClass {
    /// Passenger car.
    Car,
    /// Van.
    Van,
    /// Truck or bus.
    Truck,
    /// Pedestrian (standing or sitting).
    Pedestrian,
    /// Cyclist.
    Cyclist,
    /// Tram.
    Tram,
    /// Anything else.
    Misc,
}

impl AgentClass {
    /// Car, Van and Truck: the classes drawn in the vehicle channel and eligible as VoI.
    pub fn is_vehicle(self) -> bool {
        matches!(self, AgentClass::Car | AgentClass::Van | AgentClass::Truck)
    }

    /// Parses KITTI's class names (`Person_sitting` and `Person (sitting)` are pedestrians).
    pub fn from_kitti(name: &str) -> Option<Self> {
        Some(match name {
            "Car" => AgentClass::Car,
            "Van" => AgentClass::Van,
            "Truck" => AgentClass::Truck,
            "Pedestrian" | "Person_sitting" | "Person (sitting)" | "Person" => AgentClass::Pedestrian,
            "Cyclist" => AgentClass::Cyclist,
            "Tram" => AgentClass::Tram,
            "Misc" => AgentClass::Misc,
            _ => return None,
        })
    }

    /// Typical footprint `(length, width)` in metres, for sources that give no box size.
    pub fn default_size(self) -> (f32, f32) {
        match self {
            AgentClass::Car => (4.3, 1.8),
            AgentClass::Van => (5.0, 2.0),
            AgentClass::Truck => (8.0, 2.5),
            AgentClass::Pedestrian => (0.6, 0.6),
            AgentClass::Cyclist => (1.8, 0.6),
            AgentClass::Tram => (15.0, 2.6),
            AgentClass::Misc => (2.0, 1.5),
        }
    }
}

/// The state of one agent in one frame, in world coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct AgentState {
    /// Which agent.
    pub id: AgentId,
    /// Object class.
    pub class: AgentClass,
    /// Centre of the footprint `[x, y]`, metres, world frame.
    #[schemars(with = "[f64; 2]")]
    pub position: Point2<f64>,
    /// Heading of the footprint's length axis, radians counter-clockwise from `+x`.
    pub heading: f64,
    /// Footprint length along the heading, metres.
    pub length: f32,
    /// Footprint width, metres.
    pub width: f32,
    /// Speed in m/s when the source knows it.
    pub speed: Option<f64>,
}

/// One time step: the ego pose and every agent present.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Frame {
    /// Seconds since the first frame of the scene.
    pub time: f64,
    /// The ego (sensor) pose; grids are centred on it.
    pub ego: Pose2,
    /// Agents present in this frame (the ego vehicle is not among them).
    pub agents: Vec<AgentState>,
}

impl Frame {
    /// The state of agent `id` in this frame.
    pub fn agent(&self, id: AgentId) -> Option<&AgentState> {
        self.agents.iter().find(|a| a.id == id)
    }
}

/// Which side of the road traffic keeps to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Handedness {
    /// Right-hand traffic (KITTI, most of the world).
    Right,
    /// Left-hand traffic (UK, Japan, ...).
    Left,
}

impl Handedness {
    /// The other side.
    pub fn flipped(self) -> Self {
        match self {
            Handedness::Right => Handedness::Left,
            Handedness::Left => Handedness::Right,
        }
    }
}

/// Where a scene came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Provenance {
    /// Dataset name (`kitti-tracking`, `kitti-raw`, a scenario name, ...).
    pub dataset: String,
    /// Sequence or drive name within the dataset.
    pub sequence: String,
    /// Seed of a synthetic scene.
    pub seed: Option<u64>,
    /// Transforms applied after loading, in order (for example `mirrored`).
    pub transforms: Vec<String>,
}

impl Provenance {
    /// The provenance of a sequence as loaded: no seed, no transforms yet.
    pub fn new(dataset: impl Into<String>, sequence: impl Into<String>) -> Self {
        Self { dataset: dataset.into(), sequence: sequence.into(), seed: None, transforms: Vec::new() }
    }
}

/// A static semantic layer of the map, i.e. a grid channel that does not move with agents.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
pub enum StaticChannel {
    /// Drivable road surface.
    Road,
    /// Lane markings.
    Lane,
    /// Obstacles: buildings, vegetation, sidewalks, kerbs, parked objects.
    Obstacles,
}

impl crate::Named for StaticChannel {
    const ALL: &'static [Self] = &[StaticChannel::Road, StaticChannel::Lane, StaticChannel::Obstacles];

    fn name(self) -> &'static str {
        match self {
            StaticChannel::Road => "road",
            StaticChannel::Lane => "lane",
            StaticChannel::Obstacles => "obstacles",
        }
    }

    fn about(self) -> &'static str {
        match self {
            StaticChannel::Road => "the road surface",
            StaticChannel::Lane => "lane markings",
            StaticChannel::Obstacles => "obstacles",
        }
    }
}

/// A closed polygon in world coordinates (vertices in order, not repeated at the end).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Polygon {
    /// Vertices `[x, y]`, metres, world frame.
    #[schemars(with = "Vec<[f64; 2]>")]
    pub vertices: Vec<Point2<f64>>,
}

/// A polyline with a stroke width, optionally dashed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Polyline {
    /// Points `[x, y]` along the line, metres, world frame.
    #[schemars(with = "Vec<[f64; 2]>")]
    pub points: Vec<Point2<f64>>,
    /// Stroke width in metres; strokes thinner than a grid cell are drawn one cell wide.
    pub width: f64,
    /// `(on, off)` lengths of a dash pattern in metres; `None` is a solid line.
    pub dash: Option<(f64, f64)>,
}

/// A layer given as geometry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct VectorLayer {
    /// The channel this layer fills.
    pub channel: StaticChannel,
    /// Filled areas.
    pub polygons: Vec<Polygon>,
    /// Stroked lines.
    pub polylines: Vec<Polyline>,
}

/// How a raster is sampled into the grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub enum Interpolation {
    /// Class of the nearest pixel: right for categorical maps at a finer or equal resolution.
    Nearest,
    /// Bilinear blend of the class indicators: soft edges, for grids finer than the map.
    Bilinear,
}

/// A class-id image: one byte per pixel, row-major. Serialised run-length encoded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(into = "RunLengthRaster", try_from = "RunLengthRaster")]
pub struct ClassRaster {
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `width * height` class ids.
    pub data: Vec<u8>,
}

impl ClassRaster {
    /// The class at integer pixel `(col, row)`, `None` outside the image.
    pub fn get(&self, col: i64, row: i64) -> Option<u8> {
        if col < 0 || row < 0 || col as usize >= self.width || row as usize >= self.height {
            return None;
        }
        Some(self.data[row as usize * self.width + col as usize])
    }
}

/// The stored form of a [`ClassRaster`]: `(class, run length)` pairs in row-major order.
#[derive(Serialize, Deserialize, JsonSchema)]
struct RunLengthRaster {
    width: usize,
    height: usize,
    runs: Vec<(u8, u32)>,
}

impl From<ClassRaster> for RunLengthRaster {
    fn from(r: ClassRaster) -> Self {
        let mut runs: Vec<(u8, u32)> = Vec::new();
        for &v in &r.data {
            match runs.last_mut() {
                Some((c, n)) if *c == v && *n < u32::MAX => *n += 1,
                _ => runs.push((v, 1)),
            }
        }
        RunLengthRaster { width: r.width, height: r.height, runs }
    }
}

impl TryFrom<RunLengthRaster> for ClassRaster {
    type Error = String;
    fn try_from(r: RunLengthRaster) -> Result<Self, String> {
        let total: u64 = r.runs.iter().map(|(_, n)| *n as u64).sum();
        if total != (r.width as u64) * (r.height as u64) {
            return Err(format!("raster runs cover {total} pixels, not {} x {}", r.width, r.height));
        }
        let mut data = Vec::with_capacity(total as usize);
        for (c, n) in r.runs {
            data.extend(std::iter::repeat_n(c, n as usize));
        }
        Ok(ClassRaster { width: r.width, height: r.height, data })
    }
}

/// How world coordinates map onto a raster's pixel coordinates. Pixel centres sit at integer
/// coordinates `(col, row)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub enum Georef {
    /// One map for the whole scene.
    Fixed(Affine2),
    /// One map per frame (a registration that follows drift).
    PerFrame(Vec<Affine2>),
}

impl Georef {
    /// The world -> pixel map for frame `frame` (the last one for frames past the end).
    pub fn at(&self, frame: usize) -> &Affine2 {
        match self {
            Georef::Fixed(a) => a,
            Georef::PerFrame(v) => &v[frame.min(v.len() - 1)],
        }
    }

    fn map(&self, f: impl Fn(&Affine2) -> Affine2) -> Georef {
        match self {
            Georef::Fixed(a) => Georef::Fixed(f(a)),
            Georef::PerFrame(v) => Georef::PerFrame(v.iter().map(f).collect()),
        }
    }
}

/// A layer given as a georeferenced class raster (such as KITTI's top-view semantic maps).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RasterLayer {
    /// The class image, shared between a scene and its transformed copies.
    pub classes: Arc<ClassRaster>,
    /// Which class ids fill which channel.
    pub class_channels: Vec<(u8, StaticChannel)>,
    /// World -> pixel coordinates.
    pub georef: Georef,
    /// Georeferences used instead of `georef` while a given vehicle (by track id) is the
    /// target: a registration fitted without that vehicle's own track, so the map drawn for
    /// it does not encode where it went (KITTI's maps are registered on every labelled
    /// object; see `infer data registration`). Empty for maps that need none.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub target_georefs: std::collections::BTreeMap<u32, Georef>,
    /// Sampling rule.
    pub interpolation: Interpolation,
}

impl RasterLayer {
    /// The georeference for a grid whose target is `target` (the layer's own without one).
    pub fn georef_for(&self, target: Option<AgentId>) -> &Georef {
        target.and_then(|t| self.target_georefs.get(&t.0)).unwrap_or(&self.georef)
    }

    /// Every georeference the layer holds, its own first.
    fn georefs_mut(&mut self) -> impl Iterator<Item = &mut Georef> {
        std::iter::once(&mut self.georef).chain(self.target_georefs.values_mut())
    }
}

/// A static map layer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub enum MapLayer {
    /// Polygons and polylines.
    Vector(VectorLayer),
    /// A georeferenced class raster.
    Raster(RasterLayer),
}

/// A driving scene over time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Scene {
    /// Where it came from.
    pub provenance: Provenance,
    /// Frames per second.
    pub frame_rate: f64,
    /// Which side traffic keeps to.
    pub handedness: Handedness,
    /// The frames, in time order.
    pub frames: Vec<Frame>,
    /// Static layers.
    pub map: Vec<MapLayer>,
}

/// One agent over time: its states in the frames where it is present.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    /// Which agent.
    pub id: AgentId,
    /// Its class (from its first state).
    pub class: AgentClass,
    /// `(frame index, state)` in increasing frame order.
    pub states: Vec<(usize, AgentState)>,
}

impl Track {
    /// Splits the track at missing frames into runs of consecutive frames.
    pub fn contiguous_runs(&self) -> Vec<&[(usize, AgentState)]> {
        let mut runs = Vec::new();
        let mut start = 0;
        for i in 1..=self.states.len() {
            if i == self.states.len() || self.states[i].0 != self.states[i - 1].0 + 1 {
                runs.push(&self.states[start..i]);
                start = i;
            }
        }
        runs.retain(|r| !r.is_empty());
        runs
    }
}

/// The frames `seconds` spans at `frame_rate` Hz, to the nearest frame: how every duration in
/// seconds (a horizon, a window, an observed history, a scan period) becomes steps, so a 4 s
/// horizon is 40 steps at 10 Hz and 20 at 5 Hz everywhere. Negative durations give 0; callers
/// clamp the count to what they need (at least one step, at most the track).
pub fn frames_in(seconds: f64, frame_rate: f64) -> usize {
    (seconds * frame_rate).round() as usize
}

impl Scene {
    /// Every agent's track, ordered by id.
    pub fn tracks(&self) -> Vec<Track> {
        let mut map: std::collections::BTreeMap<AgentId, Track> = Default::default();
        for (fi, frame) in self.frames.iter().enumerate() {
            for a in &frame.agents {
                map.entry(a.id)
                    .or_insert_with(|| Track { id: a.id, class: a.class, states: Vec::new() })
                    .states
                    .push((fi, *a));
            }
        }
        map.into_values().collect()
    }

    /// Whether any map layer fills `channel`.
    pub fn has_channel(&self, channel: StaticChannel) -> bool {
        self.map.iter().any(|l| match l {
            MapLayer::Vector(v) => v.channel == channel,
            MapLayer::Raster(r) => r.class_channels.iter().any(|(_, c)| *c == channel),
        })
    }

    /// Applies a world-frame affine map that preserves distances (a rigid motion, possibly
    /// with reflection) to everything in the scene.
    ///
    /// Headings follow the map; raster georeferences are composed with its inverse.
    pub fn transformed(&self, t: &Affine2, label: &str) -> Scene {
        let inv = t.inverse().expect("a rigid transform is invertible");
        let map_heading = |h: f64| {
            let d = t.linear * nalgebra::Vector2::new(h.cos(), h.sin());
            wrap_angle(d.y.atan2(d.x))
        };
        let frames = self
            .frames
            .iter()
            .map(|f| Frame {
                time: f.time,
                ego: Pose2 { position: t.apply(f.ego.position), heading: map_heading(f.ego.heading) },
                agents: f
                    .agents
                    .iter()
                    .map(|a| AgentState { position: t.apply(a.position), heading: map_heading(a.heading), ..*a })
                    .collect(),
            })
            .collect();
        let map = self
            .map
            .iter()
            .map(|layer| match layer {
                MapLayer::Vector(v) => MapLayer::Vector(VectorLayer {
                    channel: v.channel,
                    polygons: v
                        .polygons
                        .iter()
                        .map(|p| Polygon { vertices: p.vertices.iter().map(|q| t.apply(*q)).collect() })
                        .collect(),
                    polylines: v
                        .polylines
                        .iter()
                        .map(|l| Polyline { points: l.points.iter().map(|q| t.apply(*q)).collect(), ..l.clone() })
                        .collect(),
                }),
                MapLayer::Raster(r) => MapLayer::Raster(RasterLayer {
                    georef: r.georef.map(|g| g.compose(&inv)),
                    target_georefs: r.target_georefs.iter().map(|(k, v)| (*k, v.map(|g| g.compose(&inv)))).collect(),
                    ..r.clone()
                }),
            })
            .collect();
        let mut provenance = self.provenance.clone();
        provenance.transforms.push(label.to_string());
        let handedness = if t.is_reflection() { self.handedness.flipped() } else { self.handedness };
        Scene { provenance, frame_rate: self.frame_rate, handedness, frames, map }
    }

    /// The scene seen from ego poses moved by `offset` in each ego's own frame (forward, left,
    /// and a heading change): every grid rendered from it is the original grid shifted and
    /// rotated, which is how view augmentation is done without touching the world.
    pub fn with_ego_offset(&self, offset: &Pose2, label: &str) -> Scene {
        let mut s = self.clone();
        for f in &mut s.frames {
            f.ego = Pose2 {
                position: f.ego.to_world(offset.position),
                heading: wrap_angle(f.ego.heading + offset.heading),
            };
        }
        s.provenance.transforms.push(label.to_string());
        s
    }

    /// Every `k`-th frame (from the first): the same scene at `frame_rate / k`. Per-frame
    /// georeferences are thinned with the frames.
    pub fn subsampled(&self, k: usize) -> Scene {
        assert!(k >= 1, "a subsampling factor is at least 1");
        let mut s = self.clone();
        s.frames = self.frames.iter().step_by(k).cloned().collect();
        s.frame_rate = self.frame_rate / k as f64;
        for layer in &mut s.map {
            if let MapLayer::Raster(r) = layer {
                for g in r.georefs_mut() {
                    if let Georef::PerFrame(v) = g {
                        *v = v.iter().step_by(k).cloned().collect();
                    }
                }
            }
        }
        s.provenance.transforms.push(format!("every {k} frames"));
        s
    }

    /// The same scene at another frame rate (faster or slower, any ratio), by linear
    /// interpolation between the two recorded frames around each new time `j / rate`: ego pose
    /// and every agent present in both (heading along the shorter arc; footprint of the
    /// earlier frame). At a recorded time the frame is kept exactly; between frames an agent
    /// seen in only one of them is left out. A per-frame map georeference takes the nearer
    /// recorded frame's. This is the paper's frame-rate ablation (Fig. 5b: 60-150% of 10 Hz).
    pub fn resampled(&self, rate: f64) -> Scene {
        assert!(rate > 0.0 && rate.is_finite(), "a frame rate is positive");
        let k = self.frame_rate / rate;
        if (k - k.round()).abs() < 1e-9 && k.round() >= 1.0 {
            return self.subsampled(k.round() as usize);
        }
        let mut s = self.clone();
        let (Some(first), Some(last)) = (self.frames.first(), self.frames.last()) else {
            s.frame_rate = rate;
            return s;
        };
        let span = last.time - first.time;
        let count = (span * rate + 1e-9).floor() as usize + 1;
        let mut nearest = Vec::with_capacity(count);
        let mut frames = Vec::with_capacity(count);
        let mut i = 0;
        for j in 0..count {
            let t = first.time + j as f64 / rate;
            while i + 1 < self.frames.len() && self.frames[i + 1].time <= t + 1e-9 {
                i += 1;
            }
            let a = &self.frames[i];
            let Some(b) = self.frames.get(i + 1).filter(|_| t > a.time + 1e-9) else {
                nearest.push(i);
                frames.push(Frame { time: t, ..a.clone() });
                continue;
            };
            let w = (t - a.time) / (b.time - a.time);
            nearest.push(if w < 0.5 { i } else { i + 1 });
            let lerp = |p: Point2<f64>, q: Point2<f64>| p + (q - p) * w;
            let angle = |x: f64, y: f64| wrap_angle(x + wrap_angle(y - x) * w);
            let agents = a
                .agents
                .iter()
                .filter_map(|x| {
                    let y = b.agent(x.id)?;
                    Some(AgentState {
                        position: lerp(x.position, y.position),
                        heading: angle(x.heading, y.heading),
                        speed: x.speed.zip(y.speed).map(|(u, v)| u + (v - u) * w),
                        ..*x
                    })
                })
                .collect();
            let ego =
                Pose2 { position: lerp(a.ego.position, b.ego.position), heading: angle(a.ego.heading, b.ego.heading) };
            frames.push(Frame { time: t, ego, agents });
        }
        s.frames = frames;
        s.frame_rate = rate;
        for layer in &mut s.map {
            if let MapLayer::Raster(r) = layer {
                for g in r.georefs_mut() {
                    if let Georef::PerFrame(v) = g {
                        *v = nearest.iter().map(|&i| v[i.min(v.len() - 1)]).collect();
                    }
                }
            }
        }
        s.provenance.transforms.push(format!("resampled to {rate} Hz"));
        s
    }

    /// The mirror image of the scene: a right-hand scene becomes a geometrically valid
    /// left-hand one.
    ///
    /// A reflection of the whole world swaps left and right in every ego frame at once, so in
    /// each frame's grid the result is the original mirrored across the ego's forward axis
    /// (rows flipped), whatever line is reflected across; the world `x` axis is used.
    pub fn mirrored(&self) -> Scene {
        self.transformed(&reflect_x_axis(), "mirrored")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 10 Hz scene of `frames` with a one-pixel map whose georeference of frame `i` is a
    /// translation by `i` (so tests can see which frame's georeference a frame got).
    fn with_per_frame_map(frames: Vec<Frame>) -> Scene {
        let georefs = (0..frames.len())
            .map(|i| Affine2 { translation: nalgebra::Vector2::new(i as f64, 0.0), ..Affine2::identity() });
        let raster = RasterLayer {
            classes: Arc::new(ClassRaster { width: 1, height: 1, data: vec![1] }),
            class_channels: vec![(1, StaticChannel::Road)],
            georef: Georef::PerFrame(georefs.collect()),
            target_georefs: Default::default(),
            interpolation: Interpolation::Nearest,
        };
        Scene {
            provenance: Provenance::new("t", "t"),
            frame_rate: 10.0,
            handedness: Handedness::Right,
            frames,
            map: vec![MapLayer::Raster(raster)],
        }
    }

    #[test]
    fn resampling_interpolates_poses_and_agents_at_the_new_times() {
        // Ego along +x at 10 m/s, one agent turning from heading 170 deg to -170 deg (across
        // the wrap), another seen only in the first two frames; recorded at 10 Hz.
        let agent = |id: u32, x: f64, heading_deg: f64| AgentState {
            id: AgentId(id),
            class: AgentClass::Car,
            position: Point2::new(x, 5.0),
            heading: heading_deg.to_radians(),
            length: 4.0,
            width: 1.8,
            speed: Some(x),
        };
        let frames: Vec<Frame> = (0..5)
            .map(|i| {
                let mut agents = vec![agent(1, i as f64, 170.0 + 5.0 * i as f64)];
                if i < 2 {
                    agents.push(agent(2, 0.0, 0.0));
                }
                Frame { time: i as f64 / 10.0, ego: Pose2::new(i as f64, 0.0, 0.0), agents }
            })
            .collect();
        let scene = with_per_frame_map(frames);

        let fast = scene.resampled(25.0);
        assert_eq!(fast.frame_rate, 25.0);
        assert_eq!(fast.frames.len(), 11); // 0 .. 0.4 s every 0.04 s
        let f = &fast.frames[3]; // t = 0.12 s: 20% of the way from frame 1 to frame 2
        assert!((f.time - 0.12).abs() < 1e-12);
        assert!((f.ego.position.x - 1.2).abs() < 1e-9);
        let a = f.agent(AgentId(1)).unwrap();
        assert!((a.position.x - 1.2).abs() < 1e-9 && (a.speed.unwrap() - 1.2).abs() < 1e-9);
        assert!((a.heading.to_degrees() - 176.0).abs() < 1e-9, "{}", a.heading.to_degrees());
        assert!(f.agent(AgentId(2)).is_none(), "seen in frame 1 only: not interpolated");
        assert!(fast.frames[0].agent(AgentId(2)).is_some(), "recorded times keep every agent");
        // Across the wrap: frame 2 -> 3 goes 180 -> 185 (= -175) deg the short way.
        let across = fast.frames[6].agent(AgentId(1)).unwrap().heading.to_degrees(); // t = 0.24 s
        assert!((wrap_angle((across - 182.0).to_radians())).abs() < 1e-9, "{across}");

        let slow = scene.resampled(7.5);
        assert_eq!(slow.frames.len(), 4); // 0, 0.133, 0.267, 0.4 s
        assert!((slow.frames[1].ego.position.x - 4.0 / 3.0).abs() < 1e-9);
        let MapLayer::Raster(r) = &slow.map[0] else { unreachable!() };
        let nearest: Vec<f64> = (0..4).map(|j| r.georef.at(j).translation.x).collect();
        assert_eq!(nearest, vec![0.0, 1.0, 3.0, 4.0], "each frame takes the nearer recorded georeference");
        assert_eq!(scene.resampled(5.0), scene.subsampled(2), "integer factors thin exactly");
    }

    #[test]
    fn subsampling_keeps_every_kth_frame_its_time_and_its_georeference() {
        let frames: Vec<Frame> = (0..7)
            .map(|i| Frame { time: i as f64 / 10.0, ego: Pose2::new(i as f64, 0.0, 0.0), agents: vec![] })
            .collect();
        let scene = with_per_frame_map(frames);
        let s = scene.subsampled(3);
        assert_eq!(s.frame_rate, 10.0 / 3.0);
        let times: Vec<f64> = s.frames.iter().map(|f| f.time).collect();
        assert_eq!(times, vec![0.0, 0.3, 0.6]);
        let MapLayer::Raster(r) = &s.map[0] else { unreachable!() };
        assert_eq!(r.georef.at(2).translation.x, 6.0, "frame 2 of the thinned scene is frame 6");
        assert_eq!(s.provenance.transforms, vec!["every 3 frames".to_string()]);
    }
}
