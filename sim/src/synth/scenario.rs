//! Scenario files: what a synthetic dataset is made of, in TOML a person can read and diff.
//!
//! The schema is the set of structs below (every table rejects unknown keys); the README lists
//! it with units and defaults, and `scenarios/*.toml` are commented examples. A scenario names
//! a road network, traffic handedness, demand, simulation length, output frame rates and scene
//! cutting, the static layout around the roads, the sensor model, domain-randomisation ranges
//! and one seed from which every random choice of the dataset flows.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::scene::Handedness;

/// A whole scenario file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name, used in provenance and file names.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Seed of everything random in the dataset (demand, SUMO, layout, sensor noise, ...).
    pub seed: u64,
    /// Which side traffic keeps to; left-hand networks are generated left-handed by SUMO.
    pub handedness: Handedness,
    /// The road network.
    pub network: NetworkSpec,
    /// Traffic demand.
    pub demand: DemandSpec,
    /// Simulation clock.
    pub simulation: SimulationSpec,
    /// Frame rates and how scenes are cut.
    pub output: OutputSpec,
    /// Buildings, vegetation, parked cars and kerbs around the roads.
    #[serde(default)]
    pub layout: LayoutSpec,
    /// What the ego perceives.
    #[serde(default)]
    pub sensor: SensorSpec,
    /// Per-scene randomisation of the static channels.
    #[serde(default)]
    pub randomization: RandomizationSpec,
}

/// The kinds of road network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NetworkKind {
    /// A town grid of square blocks (`netgenerate --grid`).
    Grid,
    /// Radial arms and rings (`netgenerate --spider`).
    Spider,
    /// A main road with side streets (`netconvert` from plain nodes and edges).
    Arterial,
    /// A divided multi-lane highway with on- and off-ramps.
    Highway,
    /// A roundabout with arms.
    Roundabout,
}

impl NetworkKind {
    /// The name used in files.
    pub fn name(self) -> &'static str {
        match self {
            NetworkKind::Grid => "grid",
            NetworkKind::Spider => "spider",
            NetworkKind::Arterial => "arterial",
            NetworkKind::Highway => "highway",
            NetworkKind::Roundabout => "roundabout",
        }
    }
}

/// `[network]`: shared keys, and one optional sub-table for the chosen kind.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkSpec {
    /// Which network.
    pub kind: NetworkKind,
    /// Lanes per direction of the main roads.
    pub lanes: u32,
    /// Speed limit of the main roads, km/h.
    pub speed_limit_kmh: f64,
    /// Lane width, metres.
    #[serde(default = "default_lane_width")]
    pub lane_width_m: f64,
    /// How junctions without a type of their own are controlled.
    #[serde(default)]
    pub junctions: JunctionControl,
    /// `[network.grid]` (kind = "grid").
    pub grid: Option<GridNet>,
    /// `[network.spider]` (kind = "spider").
    pub spider: Option<SpiderNet>,
    /// `[network.arterial]` (kind = "arterial").
    pub arterial: Option<ArterialNet>,
    /// `[network.highway]` (kind = "highway").
    pub highway: Option<HighwayNet>,
    /// `[network.roundabout]` (kind = "roundabout").
    pub roundabout: Option<RoundaboutNet>,
}

/// `network.junctions`: SUMO's default junction type, which decides where traffic stops.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JunctionControl {
    /// Main roads have way; side roads yield (SUMO's default).
    #[default]
    Priority,
    /// Fixed-time signals at every junction: braking to a stop, queues and starts from rest.
    TrafficLight,
    /// Every arm stops before entering.
    AllwayStop,
}

impl JunctionControl {
    /// SUMO's name of the junction type (`--default.junctions.type`).
    pub fn sumo_name(self) -> &'static str {
        match self {
            JunctionControl::Priority => "priority",
            JunctionControl::TrafficLight => "traffic_light",
            JunctionControl::AllwayStop => "allway_stop",
        }
    }
}

fn default_lane_width() -> f64 {
    3.2
}

/// `[network.grid]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GridNet {
    /// Blocks along x.
    pub blocks_x: u32,
    /// Blocks along y.
    pub blocks_y: u32,
    /// Block edge, metres.
    pub block_length_m: f64,
}

impl Default for GridNet {
    fn default() -> Self {
        Self { blocks_x: 4, blocks_y: 4, block_length_m: 120.0 }
    }
}

/// `[network.spider]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpiderNet {
    /// Radial arms.
    pub arms: u32,
    /// Rings.
    pub rings: u32,
    /// Distance between rings, metres.
    pub ring_spacing_m: f64,
}

impl Default for SpiderNet {
    fn default() -> Self {
        Self { arms: 6, rings: 3, ring_spacing_m: 80.0 }
    }
}

/// `[network.arterial]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArterialNet {
    /// Length of the main road, metres.
    pub length_m: f64,
    /// Side-street junctions along the main road (each with a street on both sides).
    pub side_streets: u32,
    /// Length of each side street, metres.
    pub side_street_length_m: f64,
    /// Lanes per direction of the side streets.
    pub side_street_lanes: u32,
    /// Speed limit of the side streets, km/h.
    pub side_street_speed_kmh: f64,
}

impl Default for ArterialNet {
    fn default() -> Self {
        Self {
            length_m: 900.0,
            side_streets: 5,
            side_street_length_m: 150.0,
            side_street_lanes: 1,
            side_street_speed_kmh: 30.0,
        }
    }
}

/// `[network.highway]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HighwayNet {
    /// Length of the carriageway, metres.
    pub length_m: f64,
    /// Interchanges (an off-ramp and an on-ramp per direction each).
    pub interchanges: u32,
    /// Length of a ramp, metres.
    pub ramp_length_m: f64,
    /// Ramp speed limit, km/h.
    pub ramp_speed_kmh: f64,
}

impl Default for HighwayNet {
    fn default() -> Self {
        Self { length_m: 2000.0, interchanges: 2, ramp_length_m: 200.0, ramp_speed_kmh: 60.0 }
    }
}

/// `[network.roundabout]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoundaboutNet {
    /// Radius of the ring, metres.
    pub radius_m: f64,
    /// Arms.
    pub arms: u32,
    /// Length of each arm, metres.
    pub arm_length_m: f64,
}

impl Default for RoundaboutNet {
    fn default() -> Self {
        Self { radius_m: 25.0, arms: 4, arm_length_m: 200.0 }
    }
}

/// `[demand]`: seeded random trips (SUMO's `randomTrips.py`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemandSpec {
    /// Vehicles inserted per hour over the whole network.
    pub vehicles_per_hour: f64,
    /// Vehicle-type mix (relative weights).
    #[serde(default)]
    pub mix: VehicleMix,
    /// Mean of the drivers' speed factor (1 = drive at the limit).
    #[serde(default = "one")]
    pub speed_factor_mean: f64,
    /// Standard deviation of the speed factor.
    #[serde(default = "default_speed_std")]
    pub speed_factor_std: f64,
    /// Driver imperfection (SUMO's Krauss `sigma`, 0..1).
    #[serde(default = "default_imperfection")]
    pub imperfection: f64,
    /// Shortest trip, metres (beeline).
    #[serde(default = "default_min_trip")]
    pub min_trip_m: f64,
    /// How much more often trips start and end at the network's fringe.
    #[serde(default = "default_fringe")]
    pub fringe_factor: f64,
    /// Largest acceleration of every vehicle type, m/s^2 (unset: SUMO's default per type,
    /// 2.6 for cars).
    #[serde(default)]
    pub accel_mps2: Option<f64>,
    /// Largest comfortable deceleration of every vehicle type, m/s^2 (unset: SUMO's default
    /// per type, 4.5 for cars; KITTI's drivers brake at under 1.1 m/s^2 nine times in ten).
    #[serde(default)]
    pub decel_mps2: Option<f64>,
}

fn one() -> f64 {
    1.0
}
fn default_speed_std() -> f64 {
    0.1
}
fn default_imperfection() -> f64 {
    0.5
}
fn default_min_trip() -> f64 {
    200.0
}
fn default_fringe() -> f64 {
    5.0
}

/// `[demand.mix]`: relative weights of the vehicle types.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleMix {
    /// Passenger cars (4.5 x 1.8 m).
    pub car: f64,
    /// Vans (5.5 x 2.0 m).
    pub van: f64,
    /// Trucks (9 x 2.5 m).
    pub truck: f64,
}

impl Default for VehicleMix {
    fn default() -> Self {
        Self { car: 0.85, van: 0.1, truck: 0.05 }
    }
}

/// `[simulation]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationSpec {
    /// Seconds simulated before scenes are cut (traffic fills the network).
    pub warmup_s: f64,
    /// Seconds simulated after the warm-up.
    pub duration_s: f64,
    /// SUMO step, seconds. Output frames are interpolated from these steps at exact times.
    #[serde(default = "default_step")]
    pub step_s: f64,
}

fn default_step() -> f64 {
    0.05
}

/// `[output]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    /// Frame rates of the output scenes, Hz: each simulation gives every scene at each rate.
    pub frame_rates_hz: Vec<f64>,
    /// Length of a scene, seconds.
    pub scene_length_s: f64,
    /// Scenes cut from each simulation (each with its own ego vehicle).
    pub scenes_per_shard: u32,
    /// Simulations (one shard each, each with its own seed).
    pub shards: u32,
    /// Agents farther than this from the ego are left out of a frame, metres.
    #[serde(default = "default_radius")]
    pub radius_m: f64,
    /// Choose egos that drive and prefer those with moving vehicles of interest around
    /// (`false`: any ego with vehicles of interest, queued or parked ones included).
    #[serde(default = "default_prefer_moving")]
    pub prefer_moving: bool,
}

fn default_prefer_moving() -> bool {
    true
}

fn default_radius() -> f64 {
    150.0
}

/// `[layout]`: static objects placed around the roads with rapier2d.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LayoutSpec {
    /// Fraction of road frontage with a building (0..1).
    pub building_frontage: f64,
    /// Distance from the road edge to a building, metres `[min, max]`.
    pub building_setback_m: [f64; 2],
    /// Building depth away from the road, metres `[min, max]`.
    pub building_depth_m: [f64; 2],
    /// Building width along the road, metres `[min, max]`.
    pub building_width_m: [f64; 2],
    /// Trees and bushes per 100 m of road side.
    pub vegetation_per_100m: f64,
    /// Parked cars per 100 m of road side.
    pub parked_cars_per_100m: f64,
    /// Kerbs along the road edges.
    pub kerbs: bool,
    /// Kerb width, metres.
    pub kerb_width_m: f64,
}

impl Default for LayoutSpec {
    fn default() -> Self {
        Self {
            building_frontage: 0.5,
            building_setback_m: [3.0, 8.0],
            building_depth_m: [8.0, 20.0],
            building_width_m: [8.0, 25.0],
            vegetation_per_100m: 3.0,
            parked_cars_per_100m: 2.0,
            kerbs: true,
            kerb_width_m: 0.3,
        }
    }
}

/// How the static channels are perceived.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorMode {
    /// Everything is drawn: the whole map and every vehicle near the ego.
    Oracle,
    /// Rays from the ego: only what is visible appears (accumulated over the scene, like
    /// KITTI's maps built from LiDAR), vehicles no ray reaches are left out of the frame.
    Rays,
}

/// `[sensor]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSpec {
    /// `oracle` or `rays`.
    pub mode: SensorMode,
    /// Field of view centred on the ego's heading, degrees (360 = a spinning LiDAR, about 90
    /// = a forward camera).
    pub fov_deg: f64,
    /// Maximum range, metres.
    pub range_m: f64,
    /// Angle between rays, degrees.
    pub angular_resolution_deg: f64,
    /// Seconds between scans (the map accumulates every scan of the scene).
    pub scan_period_s: f64,
    /// Standard deviation of the range error at maximum range, metres (grows linearly).
    pub range_noise_m: f64,
    /// Probability that a ray returns nothing at maximum range (grows quadratically).
    pub dropout_at_range: f64,
    /// Cell size of the accumulated map, metres.
    pub map_cell_m: f64,
    /// A vehicle hidden for at most this long between two sightings stays perceived (as
    /// annotated tracks bridge short occlusions), seconds; longer occlusions split its track.
    pub track_gap_s: f64,
}

impl Default for SensorSpec {
    fn default() -> Self {
        Self {
            mode: SensorMode::Rays,
            fov_deg: 360.0,
            range_m: 60.0,
            angular_resolution_deg: 0.4,
            scan_period_s: 0.5,
            range_noise_m: 0.1,
            dropout_at_range: 0.3,
            map_cell_m: 0.25,
            track_gap_s: 1.0,
        }
    }
}

/// `[randomization]`: each scene draws a value uniformly from each `[min, max]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RandomizationSpec {
    /// Probability that a lane-marking line is left out.
    pub lane_dropout: [f64; 2],
    /// Standard deviation of obstacle displacement, metres.
    pub obstacle_jitter_m: [f64; 2],
    /// Standard deviation of road-edge vertex displacement, metres.
    pub road_edge_noise_m: [f64; 2],
}

impl Default for RandomizationSpec {
    fn default() -> Self {
        Self { lane_dropout: [0.0, 0.2], obstacle_jitter_m: [0.0, 0.3], road_edge_noise_m: [0.0, 0.2] }
    }
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Scenario> {
        let text = std::fs::read_to_string(path).map_err(crate::error::io_err(path))?;
        Self::parse(&text, path)
    }

    /// Parses and validates scenario text; `path` names it in errors. Every problem of the
    /// file is reported at once: unknown keys and wrong types (each offending key is set aside
    /// and the rest parsed again), then the ranges of what parsed.
    pub fn parse(text: &str, path: &Path) -> Result<Scenario> {
        let err = |message: String| SimError::Scenario { path: path.to_path_buf(), message };
        let mut value: toml::Table = toml::from_str(text).map_err(|e| err(e.to_string().trim_end().to_string()))?;
        let mut problems = Vec::new();
        // A required key of the wrong type is set aside and stood in for by a value of some
        // type that parses, so the rest of the file is still checked (and the stand-in is not).
        let stand_ins = [
            toml::Value::Integer(1),
            toml::Value::Float(1.0),
            toml::Value::String(String::new()),
            toml::Value::Boolean(false),
            toml::Value::Array(Vec::new()),
        ];
        let mut standing: std::collections::HashMap<Vec<String>, usize> = Default::default();
        let mut set_aside: Vec<Vec<String>> = Vec::new();
        let scenario = loop {
            match serde_path_to_error::deserialize::<_, Scenario>(toml::Value::Table(value.clone())) {
                Ok(s) => break Some(s),
                Err(e) => {
                    let message = e.inner().to_string();
                    let mut keys: Vec<String> = e.path().iter().map(|s| s.to_string()).collect();
                    let named = |prefix: &str| message.strip_prefix(prefix).and_then(|m| m.split('`').next());
                    if let Some(k) = named("unknown field `").or(named("missing field `"))
                        && keys.last().is_none_or(|last| last != k)
                    {
                        keys.push(k.to_string());
                    }
                    let next = standing.get(&keys).copied().or(set_aside.contains(&keys).then_some(0));
                    if let Some(i) = next
                        && i < stand_ins.len()
                    {
                        insert_key(&mut value, &keys, stand_ins[i].clone());
                        standing.insert(keys, i + 1);
                        continue;
                    }
                    let line = line_of(text, &keys).map_or(String::new(), |n| format!(" (line {n})"));
                    problems.push(format!("`{}`{line}: {}", keys.join("."), message.lines().next().unwrap_or("")));
                    if message.starts_with("missing field") || problems.len() >= 100 || !remove_key(&mut value, &keys) {
                        break None;
                    }
                    set_aside.push(keys);
                }
            }
        };
        if let Some(s) = &scenario
            && let Err(ranges) = s.validate()
        {
            let stood_in: Vec<String> = standing.keys().map(|k| format!("`{}`", k.join("."))).collect();
            problems
                .extend(ranges.split("; ").filter(|p| !stood_in.iter().any(|k| p.starts_with(k))).map(String::from));
        }
        match scenario {
            Some(s) if problems.is_empty() => Ok(s),
            _ => Err(err(problems.join("; "))),
        }
    }

    /// Checks every value's range and the consistency between keys; the message names the key.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let mut c = Checker::default();
        c.check(!self.name.trim().is_empty(), "name", "must not be empty");
        c.check(
            self.name.chars().all(|ch| ch.is_ascii_alphanumeric() || "-_.".contains(ch)),
            "name",
            "may only contain letters, digits, '-', '_' and '.'",
        );
        let n = &self.network;
        c.range_u("network.lanes", n.lanes, 1, 6);
        c.range("network.speed_limit_kmh", n.speed_limit_kmh, 5.0, 160.0);
        c.range("network.lane_width_m", n.lane_width_m, 2.0, 5.0);
        let given = [
            ("grid", n.grid.is_some()),
            ("spider", n.spider.is_some()),
            ("arterial", n.arterial.is_some()),
            ("highway", n.highway.is_some()),
            ("roundabout", n.roundabout.is_some()),
        ];
        for (table, present) in given {
            c.check(
                !present || table == n.kind.name(),
                &format!("network.{table}"),
                &format!("is given but network.kind is \"{}\"", n.kind.name()),
            );
        }
        if let Some(g) = &n.grid {
            c.range_u("network.grid.blocks_x", g.blocks_x, 1, 20);
            c.range_u("network.grid.blocks_y", g.blocks_y, 1, 20);
            c.range("network.grid.block_length_m", g.block_length_m, 40.0, 1000.0);
        }
        if let Some(s) = &n.spider {
            c.range_u("network.spider.arms", s.arms, 3, 16);
            c.range_u("network.spider.rings", s.rings, 1, 10);
            c.range("network.spider.ring_spacing_m", s.ring_spacing_m, 30.0, 500.0);
        }
        if let Some(a) = &n.arterial {
            c.range("network.arterial.length_m", a.length_m, 100.0, 10000.0);
            c.range_u("network.arterial.side_streets", a.side_streets, 0, 50);
            c.range("network.arterial.side_street_length_m", a.side_street_length_m, 20.0, 2000.0);
            c.range_u("network.arterial.side_street_lanes", a.side_street_lanes, 1, 4);
            c.range("network.arterial.side_street_speed_kmh", a.side_street_speed_kmh, 5.0, 160.0);
            c.check(
                a.length_m / (a.side_streets as f64 + 1.0) >= 30.0,
                "network.arterial.side_streets",
                "leaves less than 30 m between junctions",
            );
        }
        if let Some(h) = &n.highway {
            c.range("network.highway.length_m", h.length_m, 300.0, 20000.0);
            c.range_u("network.highway.interchanges", h.interchanges, 0, 20);
            c.range("network.highway.ramp_length_m", h.ramp_length_m, 50.0, 1000.0);
            c.range("network.highway.ramp_speed_kmh", h.ramp_speed_kmh, 10.0, 160.0);
            c.check(
                h.length_m / (h.interchanges as f64 + 1.0) >= 150.0,
                "network.highway.interchanges",
                "leaves less than 150 m between interchanges",
            );
        }
        if let Some(r) = &n.roundabout {
            c.range("network.roundabout.radius_m", r.radius_m, 8.0, 200.0);
            c.range_u("network.roundabout.arms", r.arms, 3, 8);
            c.range("network.roundabout.arm_length_m", r.arm_length_m, 30.0, 2000.0);
        }
        let d = &self.demand;
        c.range("demand.vehicles_per_hour", d.vehicles_per_hour, 1.0, 36000.0);
        for (k, v) in [("car", d.mix.car), ("van", d.mix.van), ("truck", d.mix.truck)] {
            c.range(&format!("demand.mix.{k}"), v, 0.0, 1e6);
        }
        c.check(d.mix.car + d.mix.van + d.mix.truck > 0.0, "demand.mix", "needs a positive weight");
        c.range("demand.speed_factor_mean", d.speed_factor_mean, 0.3, 2.0);
        c.range("demand.speed_factor_std", d.speed_factor_std, 0.0, 0.5);
        c.range("demand.imperfection", d.imperfection, 0.0, 1.0);
        c.range("demand.min_trip_m", d.min_trip_m, 0.0, 100000.0);
        c.range("demand.fringe_factor", d.fringe_factor, 1.0, 1000.0);
        if let Some(a) = d.accel_mps2 {
            c.range("demand.accel_mps2", a, 0.3, 6.0);
        }
        if let Some(b) = d.decel_mps2 {
            c.range("demand.decel_mps2", b, 0.5, 9.0);
        }
        let s = &self.simulation;
        c.range("simulation.warmup_s", s.warmup_s, 0.0, 36000.0);
        c.range("simulation.duration_s", s.duration_s, 1.0, 36000.0);
        c.range("simulation.step_s", s.step_s, 0.001, 1.0);
        let o = &self.output;
        c.check(!o.frame_rates_hz.is_empty(), "output.frame_rates_hz", "needs at least one rate");
        for (i, &r) in o.frame_rates_hz.iter().enumerate() {
            let key = format!("output.frame_rates_hz[{i}]");
            c.range(&key, r, 0.5, 100.0);
            // Scenes are named by rate: two rates of one name would be two scenes of one name.
            let name = fmt_rate(r);
            if let Some(j) = o.frame_rates_hz[..i].iter().position(|&q| fmt_rate(q) == name) {
                c.check(false, &key, &format!("= {r} Hz repeats output.frame_rates_hz[{j}] (each rate once)"));
            }
            c.check(
                1.0 / r >= s.step_s - 1e-12,
                &key,
                &format!("= {r} Hz is faster than the simulation step (simulation.step_s = {})", s.step_s),
            );
        }
        c.range("output.scene_length_s", o.scene_length_s, 1.0, 3600.0);
        c.check(
            o.scene_length_s <= s.duration_s,
            "output.scene_length_s",
            &format!("= {} is longer than simulation.duration_s = {}", o.scene_length_s, s.duration_s),
        );
        c.range_u("output.scenes_per_shard", o.scenes_per_shard, 1, 1000);
        c.range_u("output.shards", o.shards, 1, 100000);
        c.range("output.radius_m", o.radius_m, 10.0, 1000.0);
        let l = &self.layout;
        c.range("layout.building_frontage", l.building_frontage, 0.0, 1.0);
        c.pair("layout.building_setback_m", l.building_setback_m, 0.0, 100.0);
        c.pair("layout.building_depth_m", l.building_depth_m, 1.0, 200.0);
        c.pair("layout.building_width_m", l.building_width_m, 1.0, 200.0);
        c.range("layout.vegetation_per_100m", l.vegetation_per_100m, 0.0, 100.0);
        c.range("layout.parked_cars_per_100m", l.parked_cars_per_100m, 0.0, 30.0);
        c.range("layout.kerb_width_m", l.kerb_width_m, 0.05, 2.0);
        let z = &self.sensor;
        c.range("sensor.fov_deg", z.fov_deg, 1.0, 360.0);
        c.range("sensor.range_m", z.range_m, 5.0, 300.0);
        c.range("sensor.angular_resolution_deg", z.angular_resolution_deg, 0.05, 10.0);
        c.range("sensor.scan_period_s", z.scan_period_s, 0.01, 60.0);
        c.range("sensor.range_noise_m", z.range_noise_m, 0.0, 10.0);
        c.range("sensor.dropout_at_range", z.dropout_at_range, 0.0, 1.0);
        c.range("sensor.map_cell_m", z.map_cell_m, 0.05, 2.0);
        c.range("sensor.track_gap_s", z.track_gap_s, 0.0, 60.0);
        let r = &self.randomization;
        c.pair("randomization.lane_dropout", r.lane_dropout, 0.0, 1.0);
        c.pair("randomization.obstacle_jitter_m", r.obstacle_jitter_m, 0.0, 10.0);
        c.pair("randomization.road_edge_noise_m", r.road_edge_noise_m, 0.0, 10.0);
        c.finish()
    }

    /// The network table of the chosen kind, with defaults where the file has none.
    pub fn grid_net(&self) -> GridNet {
        self.network.grid.clone().unwrap_or_default()
    }
    /// See [`Scenario::grid_net`].
    pub fn spider_net(&self) -> SpiderNet {
        self.network.spider.clone().unwrap_or_default()
    }
    /// See [`Scenario::grid_net`].
    pub fn arterial_net(&self) -> ArterialNet {
        self.network.arterial.clone().unwrap_or_default()
    }
    /// See [`Scenario::grid_net`].
    pub fn highway_net(&self) -> HighwayNet {
        self.network.highway.clone().unwrap_or_default()
    }
    /// See [`Scenario::grid_net`].
    pub fn roundabout_net(&self) -> RoundaboutNet {
        self.network.roundabout.clone().unwrap_or_default()
    }
}

/// The 1-based line where `path`'s key is written: under its table's `[header]` (or at the top
/// level), the first line starting with the key; `None` where it cannot be found that way
/// (dotted or inline-table keys).
fn line_of(text: &str, path: &[String]) -> Option<usize> {
    let (last, parents) = path.split_last()?;
    let table = parents.join(".");
    let mut current = String::new();
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        if let Some(h) = l.strip_prefix('[').and_then(|h| h.strip_suffix(']')) {
            current = h.trim().to_string();
        } else if current == table
            && l.strip_prefix(last.as_str()).is_some_and(|rest| rest.trim_start().starts_with('='))
        {
            return Some(i + 1);
        }
    }
    None
}

/// The table holding the key at `path`, and that key (table keys only; `None` through an
/// array or a missing table).
fn parent_table<'a>(table: &'a mut toml::Table, path: &'a [String]) -> Option<(&'a mut toml::Table, &'a String)> {
    let (last, parents) = path.split_last()?;
    let mut here = table;
    for k in parents {
        match here.get_mut(k) {
            Some(toml::Value::Table(t)) => here = t,
            _ => return None,
        }
    }
    Some((here, last))
}

/// Sets the key at `path` of `table` to `v` (its parent tables must exist).
fn insert_key(table: &mut toml::Table, path: &[String], v: toml::Value) {
    if let Some((t, k)) = parent_table(table, path) {
        t.insert(k.clone(), v);
    }
}

/// Removes the key at `path` from `table`; whether it was there.
fn remove_key(table: &mut toml::Table, path: &[String]) -> bool {
    parent_table(table, path).is_some_and(|(t, k)| t.remove(k).is_some())
}

/// Collects every violation so one run reports them all.
#[derive(Default)]
struct Checker {
    problems: Vec<String>,
}

impl Checker {
    fn check(&mut self, ok: bool, key: &str, what: &str) {
        if !ok {
            self.problems.push(format!("`{key}` {what}"));
        }
    }

    fn range(&mut self, key: &str, v: f64, lo: f64, hi: f64) {
        self.check(v.is_finite() && (lo..=hi).contains(&v), key, &format!("= {v} is out of range [{lo}, {hi}]"));
    }

    fn range_u(&mut self, key: &str, v: u32, lo: u32, hi: u32) {
        self.check((lo..=hi).contains(&v), key, &format!("= {v} is out of range [{lo}, {hi}]"));
    }

    fn pair(&mut self, key: &str, v: [f64; 2], lo: f64, hi: f64) {
        self.range(&format!("{key}[0]"), v[0], lo, hi);
        self.range(&format!("{key}[1]"), v[1], lo, hi);
        self.check(v[0] <= v[1], key, &format!("= [{}, {}] has min above max", v[0], v[1]));
    }

    fn finish(self) -> std::result::Result<(), String> {
        if self.problems.is_empty() { Ok(()) } else { Err(self.problems.join("; ")) }
    }
}

/// Rate as used in scene and domain names: `10`, `12.5` (three decimals at most, so two rates
/// that print alike are one rate to every name built from them).
pub fn fmt_rate(fps: f64) -> String {
    let s = format!("{fps:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
name = "t"
seed = 1
handedness = "left"
[network]
kind = "grid"
lanes = 2
speed_limit_kmh = 50
[network.grid]
blocks_x = 2
[demand]
vehicles_per_hour = 600
[simulation]
warmup_s = 10
duration_s = 30
[output]
frame_rates_hz = [10, 15]
scene_length_s = 8
scenes_per_shard = 2
shards = 1
"#;

    fn parse(text: &str) -> Result<Scenario> {
        Scenario::parse(text, Path::new("scenarios/t.toml"))
    }

    #[test]
    fn a_minimal_file_parses_with_documented_defaults() {
        let s = parse(MINIMAL).unwrap();
        assert_eq!(s.handedness, Handedness::Left);
        assert_eq!(s.grid_net().blocks_x, 2);
        assert_eq!(s.grid_net().blocks_y, 4);
        assert_eq!(s.network.lane_width_m, 3.2);
        assert_eq!(s.simulation.step_s, 0.05);
        assert_eq!(s.sensor, SensorSpec::default());
    }

    #[test]
    fn unknown_keys_are_errors_naming_key_file_and_line() {
        let text = MINIMAL.replace("[demand]\n", "[demand]\nvehicles_per_minute = 3\n");
        let e = parse(&text).unwrap_err().to_string();
        assert!(e.contains("scenarios/t.toml"), "{e}");
        assert!(e.contains("vehicles_per_minute"), "{e}");
        assert!(e.contains("line"), "{e}");
    }

    #[test]
    fn every_problem_of_a_file_is_reported_at_once() {
        let text = MINIMAL
            .replace("[demand]\n", "[demand]\nvehicles_per_minute = 3\n")
            .replace("lanes = 2", "lanes = \"two\"")
            .replace("scenes_per_shard = 2", "scenes_per_shard = 2\nshard = 4")
            .replace("duration_s = 30", "duration_s = -30");
        let e = parse(&text).unwrap_err().to_string();
        for want in [
            "`network.lanes` (line 7): invalid type: string \"two\"",
            "`demand.vehicles_per_minute` (line 12): unknown field `vehicles_per_minute`",
            "`output.shard` (line 21): unknown field `shard`",
            "`simulation.duration_s` = -30 is out of range",
        ] {
            assert!(e.contains(want), "{want} missing from: {e}");
        }
    }

    #[test]
    fn wrong_types_are_errors_naming_the_key() {
        let e = parse(&MINIMAL.replace("lanes = 2", "lanes = \"two\"")).unwrap_err().to_string();
        assert!(e.contains("lanes"), "{e}");
    }

    #[test]
    fn out_of_range_values_are_errors_naming_every_key() {
        let text = MINIMAL.replace("lanes = 2", "lanes = 9").replace("[10, 15]", "[10, 0]");
        let e = parse(&text).unwrap_err().to_string();
        assert!(e.contains("`network.lanes` = 9 is out of range [1, 6]"), "{e}");
        assert!(e.contains("`output.frame_rates_hz[1]`"), "{e}");
    }

    #[test]
    fn a_frame_rate_given_twice_is_an_error() {
        let e = parse(&MINIMAL.replace("[10, 15]", "[10, 10]")).unwrap_err().to_string();
        assert!(e.contains("`output.frame_rates_hz[1]` = 10 Hz repeats output.frame_rates_hz[0]"), "{e}");
    }

    #[test]
    fn a_sub_table_of_another_network_kind_is_an_error() {
        let text = MINIMAL.replace("[network.grid]", "[network.spider]").replace("blocks_x = 2", "arms = 5");
        let e = parse(&text).unwrap_err().to_string();
        assert!(e.contains("`network.spider` is given but network.kind is \"grid\""), "{e}");
    }

    #[test]
    fn a_frame_rate_faster_than_the_step_is_an_error() {
        let text = MINIMAL.replace("duration_s = 30", "duration_s = 30\nstep_s = 0.2");
        let e = parse(&text).unwrap_err().to_string();
        assert!(e.contains("faster than the simulation step"), "{e}");
    }
}
