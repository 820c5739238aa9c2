//! Cutting ego-centred [`Scene`]s out of a simulation: an ego vehicle driving in the traffic,
//! frames at exact times of each output rate, the map around its path (oracle vectors or the
//! sensor's accumulated raster), and per-scene randomisation of the static channels.

use nalgebra::{Point2, Vector2};
use rand::Rng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::geometry::Pose2;
use crate::grid::GridSpec;
use crate::scene::{AgentId, AgentState, Frame, MapLayer, Provenance, Scene, VectorLayer};
use crate::synth::layout::{Layout, LayoutObject};
use crate::synth::scenario::{Scenario, SensorMode};
use crate::synth::sensor::{MapAccumulator, SensorWorld};
use crate::synth::traffic::{RoadGeometry, TrafficLog, VehicleSample, bounds_of};

/// Where a scene is cut: which vehicle is the ego, from when.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneCut {
    /// The ego vehicle.
    pub ego: u32,
    /// Start, seconds into the recorded log.
    pub start_s: f64,
    /// Vehicles that stay in the ego's paper grid for the episode length (VoI candidates).
    pub vois: usize,
}

/// Seconds a vehicle must stay in view to be a vehicle of interest (2 s observed + 4 s future).
const VOI_SECONDS: f64 = 6.0;

/// Metres a vehicle must cover while in view (the ego: over the scene) to count as moving: 2 m/s
/// held for [`VOI_SECONDS`], or the same distance in a stop-and-go scene. A queued or parked
/// vehicle teaches a predictor nothing that copying its position would not.
const MOVING_METRES: f64 = 2.0 * VOI_SECONDS;

/// Picks one cut per scene slot: windows evenly spread over the log, each with an ego drawn
/// among the vehicles present throughout, preferring egos with vehicles of interest around and,
/// where `output.prefer_moving` is set, an ego that drives and vehicles of interest that move.
pub fn choose_cuts(log: &TrafficLog, scenario: &Scenario, rng: &mut impl Rng) -> Vec<SceneCut> {
    let o = &scenario.output;
    let n = o.scenes_per_shard as usize;
    let length = o.scene_length_s;
    let span = (log.duration() - length).max(0.0);
    let mut cuts = Vec::with_capacity(n);
    for i in 0..n {
        let start_s = ((span * (i as f64 + 0.5) / n as f64) / log.step_s).round() * log.step_s;
        let probes: Vec<Vec<VehicleSample>> =
            (0..=length.floor() as usize).map(|s| log.at_time(start_s + s as f64)).collect();
        let mut candidates: Vec<u32> = probes[0]
            .iter()
            .map(|v| v.vehicle)
            .filter(|id| probes.iter().all(|p| p.binary_search_by_key(id, |v| v.vehicle).is_ok()))
            .collect();
        candidates.shuffle(rng);
        // Ranked by (ego drives, moving vehicles of interest, vehicles of interest) when moving
        // is preferred, by the vehicles of interest alone otherwise (the rule of the sets made
        // before `prefer_moving`, kept so that their files still give the same bytes).
        let mut best: Option<(SceneCut, (bool, usize, usize))> = None;
        for &ego in candidates.iter().take(25) {
            let v = voi_count(&probes, ego, length.min(VOI_SECONDS));
            let rank = if o.prefer_moving {
                (ego_travel(&probes, ego) >= MOVING_METRES, v.moving, v.all)
            } else {
                (true, v.all, v.all)
            };
            if best.is_none_or(|(_, b)| rank > b) {
                best = Some((SceneCut { ego, start_s, vois: v.all }, rank));
            }
            if rank.0 && rank.1 > 0 {
                break;
            }
        }
        cuts.extend(best.map(|(cut, _)| cut));
    }
    cuts
}

/// Vehicles of interest around one candidate ego.
struct Vois {
    /// Vehicles inside the ego's paper grid for the required run of probes.
    all: usize,
    /// Those of them that covered [`MOVING_METRES`] while inside it.
    moving: usize,
}

/// Vehicles inside the ego's paper grid for at least `seconds` consecutive 1 s probes.
fn voi_count(probes: &[Vec<VehicleSample>], ego: u32, seconds: f64) -> Vois {
    #[derive(Default)]
    struct Run {
        now: usize,
        best: usize,
        travelled: f64,
        last: Option<Point2<f64>>,
    }
    let grid = GridSpec::PAPER;
    let mut runs: std::collections::BTreeMap<u32, Run> = Default::default();
    for p in probes {
        let Ok(e) = p.binary_search_by_key(&ego, |v| v.vehicle) else { continue };
        let pose = Pose2 { position: p[e].position, heading: p[e].heading };
        for v in p.iter().filter(|v| v.vehicle != ego) {
            let run = runs.entry(v.vehicle).or_default();
            if grid.cell_of(pose.to_local(v.position)).is_some() {
                run.now += 1;
                run.best = run.best.max(run.now);
                run.travelled += run.last.map_or(0.0, |l| (v.position - l).norm());
                run.last = Some(v.position);
            } else {
                run.now = 0;
                run.last = None;
            }
        }
    }
    let vois = runs.values().filter(|r| r.best as f64 >= seconds);
    Vois { all: vois.clone().count(), moving: vois.filter(|r| r.travelled >= MOVING_METRES).count() }
}

/// Path length of `ego` over the probes, metres.
fn ego_travel(probes: &[Vec<VehicleSample>], ego: u32) -> f64 {
    let at = |p: &[VehicleSample]| p.binary_search_by_key(&ego, |v| v.vehicle).ok().map(|i| p[i].position);
    probes.windows(2).filter_map(|w| Some((at(&w[1])? - at(&w[0])?).norm())).sum()
}

/// Everything that stays the same across the scenes of one simulation.
pub struct SceneSource<'a> {
    /// The simulation.
    pub log: &'a TrafficLog,
    /// The layout around its roads.
    pub layout: &'a Layout,
    /// The scenario.
    pub scenario: &'a Scenario,
    /// Shard index (names scenes).
    pub shard: u32,
    /// Seed of the shard.
    pub seed: u64,
}

impl SceneSource<'_> {
    /// The scene of `cut` (number `index` in the shard) at `fps` frames per second.
    pub fn build(&self, cut: &SceneCut, index: usize, fps: f64, rng: &mut ChaCha8Rng) -> Scene {
        let s = self.scenario;
        let n = (s.output.scene_length_s * fps + 1e-9).floor() as usize;
        let mut frames = Vec::with_capacity(n);
        for i in 0..n {
            let time = i as f64 / fps;
            let now = self.log.at_time(cut.start_s + time);
            let Ok(e) = now.binary_search_by_key(&cut.ego, |v| v.vehicle) else { break };
            let ego = Pose2 { position: now[e].position, heading: now[e].heading };
            let agents = now
                .iter()
                .filter(|v| v.vehicle != cut.ego && (v.position - ego.position).norm() <= s.output.radius_m)
                .map(|v| AgentState {
                    id: AgentId(v.vehicle),
                    class: v.class,
                    position: v.position,
                    heading: v.heading,
                    length: v.length,
                    width: v.width,
                    speed: Some(v.speed),
                })
                .collect();
            frames.push(Frame { time, ego, agents });
        }
        let path = frames.iter().map(|f| f.ego.position).collect::<Vec<_>>();
        let margin = GridSpec::PAPER.cols as f64 * GridSpec::PAPER.resolution + 10.0;
        let (lo, hi) = bounds_of(&path).unwrap_or((Point2::origin(), Point2::origin()));
        let bounds = (lo - Vector2::new(margin, margin), hi + Vector2::new(margin, margin));
        let (layers, objects) = self.static_layers(bounds, rng);
        let map = match s.sensor.mode {
            SensorMode::Oracle => layers.into_iter().map(MapLayer::Vector).collect(),
            SensorMode::Rays => {
                let mut acc = MapAccumulator::new(&layers, bounds, s.sensor.map_cell_m);
                let mut world = SensorWorld::new(&Layout { objects });
                let every = crate::frames_in(s.sensor.scan_period_s, fps).max(1);
                let mut seen_at: std::collections::BTreeMap<AgentId, Vec<usize>> = Default::default();
                for (i, f) in frames.iter_mut().enumerate() {
                    // Vehicles beyond the sensor's range cannot occlude anything it sees.
                    let near: Vec<AgentState> = f
                        .agents
                        .iter()
                        .filter(|a| (a.position - f.ego.position).norm() <= s.sensor.range_m + 10.0)
                        .copied()
                        .collect();
                    world.set_vehicles(&near);
                    for id in world.visible_agents(&f.ego, &s.sensor) {
                        seen_at.entry(id).or_default().push(i);
                    }
                    if i % every == 0 {
                        acc.scan(&world, &f.ego, &s.sensor, rng);
                    }
                }
                // Perceived = seen by a ray, or hidden for less than `track_gap_s` between two
                // sightings (annotated tracks bridge short occlusions; long ones split).
                let gap = crate::frames_in(s.sensor.track_gap_s, fps);
                let mut perceived = vec![std::collections::BTreeSet::new(); frames.len()];
                for (id, at) in &seen_at {
                    for w in at.windows(2) {
                        let until = if w[1] - w[0] <= gap + 1 { w[1] } else { w[0] + 1 };
                        for p in &mut perceived[w[0]..until] {
                            p.insert(*id);
                        }
                    }
                    perceived[*at.last().expect("non-empty")].insert(*id);
                }
                for (f, keep) in frames.iter_mut().zip(&perceived) {
                    f.agents.retain(|a| keep.contains(&a.id));
                }
                vec![MapLayer::Raster(acc.into_layer())]
            }
        };
        let mut provenance =
            Provenance::new(s.name.clone(), format!("{}-s{:05}-c{:02}-{}hz", s.name, self.shard, index, fmt_rate(fps)));
        provenance.seed = Some(self.seed);
        Scene { provenance, frame_rate: fps, handedness: s.handedness, frames, map }
    }

    /// Road, lane and obstacle layers inside `bounds`, randomised per the scenario's ranges,
    /// and the (jittered) layout objects behind the obstacle layer.
    fn static_layers(
        &self,
        bounds: (Point2<f64>, Point2<f64>),
        rng: &mut ChaCha8Rng,
    ) -> (Vec<VectorLayer>, Vec<LayoutObject>) {
        let r = &self.scenario.randomization;
        let draw = |rng: &mut ChaCha8Rng, range: [f64; 2]| {
            if range[1] > range[0] { rng.random_range(range[0]..=range[1]) } else { range[0] }
        };
        let (lane_dropout, jitter, edge_noise) =
            (draw(rng, r.lane_dropout), draw(rng, r.obstacle_jitter_m), draw(rng, r.road_edge_noise_m));
        let inside = |p: &Point2<f64>| p.x >= bounds.0.x && p.y >= bounds.0.y && p.x <= bounds.1.x && p.y <= bounds.1.y;
        let roads = crop_roads(self.log.roads.clone(), &inside);
        let mut road = roads.road_layer();
        if edge_noise > 0.0 {
            let normal = Normal::new(0.0, edge_noise).expect("finite");
            for p in &mut road.polygons {
                for v in &mut p.vertices {
                    *v += Vector2::new(normal.sample(rng), normal.sample(rng));
                }
            }
        }
        let mut lane = roads.lane_layer();
        lane.polylines.retain(|_| !rng.random_bool(lane_dropout));
        let mut objects: Vec<_> = self.layout.objects.iter().filter(|o| inside(&o.centre)).copied().collect();
        if jitter > 0.0 {
            let normal = Normal::new(0.0, jitter).expect("finite");
            for o in &mut objects {
                o.centre += Vector2::new(normal.sample(rng), normal.sample(rng));
            }
        }
        let layout = Layout { objects };
        (vec![road, lane, layout.obstacle_layer()], layout.objects)
    }
}

/// Rate as used in names (defined beside the scenario's `frame_rates_hz`, which it names).
pub use super::scenario::fmt_rate;

/// The part of the road geometry with a point inside.
fn crop_roads(mut roads: RoadGeometry, inside: &impl Fn(&Point2<f64>) -> bool) -> RoadGeometry {
    let keep: Vec<bool> = roads.lanes.iter().map(|l| l.shape.iter().any(inside)).collect();
    let mut new_index = vec![usize::MAX; roads.lanes.len()];
    let mut lanes = Vec::new();
    for (i, l) in roads.lanes.drain(..).enumerate() {
        if keep[i] {
            new_index[i] = lanes.len();
            lanes.push(l);
        }
    }
    for e in &mut roads.edges {
        e.lanes = e.lanes.iter().filter(|&&l| keep[l]).map(|&l| new_index[l]).collect();
    }
    roads.lanes = lanes;
    roads.junctions.retain(|j| j.iter().any(inside));
    roads
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::layout::tests::crossroads;
    use crate::synth::traffic::VehicleSample;
    use crate::{AgentClass, Handedness, StaticChannel};
    use rand::SeedableRng;

    /// Two cars driving east on the crossroads for 12 s, the second 20 m ahead.
    fn log() -> TrafficLog {
        let steps = (0..=240)
            .map(|k| {
                let t = k as f64 * 0.05;
                (0..2)
                    .map(|v| VehicleSample {
                        vehicle: v,
                        class: AgentClass::Car,
                        position: Point2::new(-90.0 + 20.0 * v as f64 + 8.0 * t, -1.6),
                        heading: 0.0,
                        speed: 8.0,
                        length: 4.5,
                        width: 1.8,
                        edge: Some(0),
                    })
                    .collect()
            })
            .collect();
        TrafficLog { step_s: 0.05, handedness: Handedness::Right, roads: crossroads(), steps, sumo_version: "t".into() }
    }

    fn scenario(extra: &str) -> Scenario {
        let text = format!(
            "name = \"t\"\nseed = 1\nhandedness = \"right\"\n[network]\nkind = \"grid\"\nlanes = 1\nspeed_limit_kmh = 50\n\
             [demand]\nvehicles_per_hour = 100\n[simulation]\nwarmup_s = 0\nduration_s = 12\n\
             [output]\nframe_rates_hz = [10]\nscene_length_s = 8\nscenes_per_shard = 1\nshards = 1\n{extra}"
        );
        Scenario::parse(&text, std::path::Path::new("t.toml")).unwrap()
    }

    fn build(extra: &str) -> Scene {
        let (log, s) = (log(), scenario(extra));
        let layout = Layout::place(&log.roads, &s.layout, &mut ChaCha8Rng::seed_from_u64(1));
        let cuts = choose_cuts(&log, &s, &mut ChaCha8Rng::seed_from_u64(2));
        assert_eq!(cuts.len(), 1);
        let source = SceneSource { log: &log, layout: &layout, scenario: &s, shard: 0, seed: 1 };
        source.build(&cuts[0], 0, 10.0, &mut ChaCha8Rng::seed_from_u64(3))
    }

    fn vector(scene: &Scene, c: StaticChannel) -> &VectorLayer {
        scene
            .map
            .iter()
            .find_map(|l| match l {
                MapLayer::Vector(v) if v.channel == c => Some(v),
                _ => None,
            })
            .unwrap()
    }

    #[test]
    fn the_ego_is_a_vehicle_present_throughout_and_the_other_is_a_voi() {
        let scene = build("[sensor]\nmode = \"oracle\"\n");
        assert_eq!(scene.frames.len(), 80);
        assert_eq!(scene.provenance.sequence, "t-s00000-c00-10hz");
        // Car 0 is behind car 1, so only car 0 as ego sees a vehicle in its grid: it is chosen.
        let f = &scene.frames[10];
        assert_eq!(f.agents.len(), 1);
        assert!((f.ego.to_local(f.agents[0].position).x - 20.0).abs() < 1e-9);
    }

    #[test]
    fn preferring_moving_egos_skips_a_parked_ego_with_vehicles_around() {
        // Two parked cars 20 m apart beside a road (the rear one sees the front one and the
        // traffic for the whole scene), and two cars driving 20 m apart on the road.
        let at = |v: u32, t: f64| match v {
            0 => Point2::new(-60.0, 30.0),
            1 => Point2::new(-90.0 + 8.0 * t, -1.6),
            2 => Point2::new(-40.0, 30.0),
            _ => Point2::new(-70.0 + 8.0 * t, -1.6),
        };
        let mut log = log();
        log.steps = (0..=240)
            .map(|k| {
                (0..4)
                    .map(|v| VehicleSample {
                        vehicle: v,
                        class: AgentClass::Car,
                        position: at(v, k as f64 * 0.05),
                        heading: 0.0,
                        speed: if v % 2 == 0 { 0.0 } else { 8.0 },
                        length: 4.5,
                        width: 1.8,
                        edge: Some(0),
                    })
                    .collect()
            })
            .collect();
        let egos = |prefer: bool| -> Vec<u32> {
            let s = scenario(&format!("prefer_moving = {prefer}\n"));
            (0..16).map(|seed| choose_cuts(&log, &s, &mut ChaCha8Rng::seed_from_u64(seed))[0].ego).collect()
        };
        // Only car 1 drives with a moving vehicle of interest (car 3) in its grid.
        assert!(egos(true).iter().all(|&e| e == 1), "{:?}", egos(true));
        // The older rule takes whichever ego with vehicles of interest comes first: sometimes
        // the parked car 0.
        assert!(egos(false).contains(&0), "{:?}", egos(false));
    }

    #[test]
    fn randomisation_ranges_apply_per_scene() {
        let none = "[sensor]\nmode = \"oracle\"\n[randomization]\nlane_dropout = [0, 0]\nobstacle_jitter_m = [0, 0]\nroad_edge_noise_m = [0, 0]\n";
        let all = "[sensor]\nmode = \"oracle\"\n[randomization]\nlane_dropout = [1, 1]\nobstacle_jitter_m = [1, 1]\nroad_edge_noise_m = [0.5, 0.5]\n";
        let (a, b) = (build(none), build(all));
        assert!(!vector(&a, StaticChannel::Lane).polylines.is_empty());
        assert!(vector(&b, StaticChannel::Lane).polylines.is_empty(), "dropout 1 removes every marking");
        let (ra, rb) = (vector(&a, StaticChannel::Road), vector(&b, StaticChannel::Road));
        assert_eq!(ra.polygons.len(), rb.polygons.len());
        let moved: f64 = ra
            .polygons
            .iter()
            .zip(&rb.polygons)
            .flat_map(|(p, q)| p.vertices.iter().zip(&q.vertices))
            .map(|(u, v)| (u - v).norm())
            .sum::<f64>()
            / ra.polygons.iter().map(|p| p.vertices.len()).sum::<usize>() as f64;
        assert!((0.3..1.0).contains(&moved), "mean road-edge displacement {moved} for sigma 0.5 (expected about 0.63)");
        let (oa, ob) = (vector(&a, StaticChannel::Obstacles), vector(&b, StaticChannel::Obstacles));
        assert_eq!(oa.polygons.len(), ob.polygons.len());
        assert_ne!(oa.polygons, ob.polygons, "jitter moves obstacles");
    }

    #[test]
    fn the_rays_mode_map_is_one_raster_with_road_only_where_seen() {
        let scene = build("");
        assert_eq!(scene.map.len(), 1);
        let MapLayer::Raster(r) = &scene.map[0] else { panic!("a raster map") };
        let road = r.classes.data.iter().filter(|&&c| c == crate::synth::sensor::SEEN_ROAD).count();
        assert!(road > 1000, "{road} road cells seen");
        // The ego drives from x = -74 to -10 m: the east arm's far end is over 100 m away, unseen,
        // while the road under the ego is seen.
        let at = |x: f64, y: f64| {
            let g = r.georef.at(0).apply(Point2::new(x, y));
            r.classes.get(g.x.round() as i64, g.y.round() as i64)
        };
        assert_eq!(at(-40.0, -2.5), Some(crate::synth::sensor::SEEN_ROAD));
        let g = r.georef.at(0).apply(Point2::new(95.0, 1.6));
        assert_ne!(r.classes.get(g.x.round() as i64, g.y.round() as i64), Some(crate::synth::sensor::SEEN_ROAD));
    }
}
