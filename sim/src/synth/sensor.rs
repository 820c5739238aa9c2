//! The sensor model: rays from the ego through rapier's query pipeline, so synthetic grids look
//! like grids built from real perception. Static layers appear only where a ray reached them
//! (accumulated over a scene's scans, as KITTI's maps accumulate LiDAR over a drive), other
//! vehicles occlude what is behind them, and vehicles no ray reaches are not perceived.
//! Range errors grow linearly and dropout quadratically with distance.

use std::collections::BTreeSet;
use std::sync::Arc;

use nalgebra::{Matrix2, Point2, Vector2};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use rapier2d::prelude::{ColliderBuilder, ColliderHandle, PhysicsWorld, Ray, Vector};

use crate::geometry::{Affine2, Pose2};
use crate::grid::{Channel, Grid, GridSpec};
use crate::raster::Rasterizer;
use crate::scene::{
    AgentId, AgentState, ClassRaster, Frame, Georef, Handedness, Interpolation, MapLayer, Provenance, RasterLayer,
    Scene, StaticChannel, VectorLayer,
};
use crate::synth::layout::{Layout, pose};
use crate::synth::scenario::SensorSpec;

/// Class ids of the accumulated map.
pub const SEEN_ROAD: u8 = 1;
/// A lane marking on the road.
pub const SEEN_LANE: u8 = 2;
/// An obstacle surface.
pub const SEEN_OBSTACLE: u8 = 3;

/// `user_data` of vehicle colliders: the agent id in the low bits, this flag above.
const VEHICLE: u128 = 1 << 64;

/// What a ray hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Hit {
    /// A static object (building, tree, parked car).
    Static,
    /// A moving vehicle.
    Vehicle(AgentId),
}

/// The occluders of a scene: the layout's tall objects (fixed) and the current vehicles.
pub struct SensorWorld {
    world: PhysicsWorld,
    vehicles: Vec<ColliderHandle>,
}

impl SensorWorld {
    /// A world holding the occluding objects of `layout` (kerbs are too low to block rays).
    pub fn new(layout: &Layout) -> Self {
        let mut world = PhysicsWorld::new();
        for o in layout.objects.iter().filter(|o| o.kind.occludes()) {
            world.insert_collider(o.collider(0.0), None);
        }
        world.detect_collisions(&(), &());
        SensorWorld { world, vehicles: Vec::new() }
    }

    /// Replaces the vehicle colliders with the footprints of `agents`.
    pub fn set_vehicles(&mut self, agents: &[AgentState]) {
        for h in self.vehicles.drain(..) {
            self.world.remove_collider(h);
        }
        for a in agents {
            let c = ColliderBuilder::cuboid(a.length / 2.0, a.width / 2.0)
                .position(pose(a.position, a.heading))
                .user_data(VEHICLE | a.id.0 as u128);
            self.vehicles.push(self.world.insert_collider(c, None));
        }
        self.world.detect_collisions(&(), &());
    }

    /// The first thing a ray from `origin` in direction `angle` meets within `range` metres.
    pub fn cast(&self, origin: Point2<f64>, angle: f64, range: f64) -> Option<(Hit, f64)> {
        let ray = Ray::new(
            Vector::new(origin.x as f32, origin.y as f32),
            Vector::new(angle.cos() as f32, angle.sin() as f32),
        );
        let qp = self.world.query_pipeline();
        let (h, toi) = qp.cast_ray(&ray, range as f32, true)?;
        let data = self.world.colliders.get(h).map_or(0, |c| c.user_data);
        let hit = if data & VEHICLE != 0 { Hit::Vehicle(AgentId(data as u32)) } else { Hit::Static };
        Some((hit, toi as f64))
    }

    /// Ray directions of one scan from `ego`: the field of view centred on its heading.
    fn angles(ego: &Pose2, spec: &SensorSpec) -> impl Iterator<Item = f64> {
        let n = (spec.fov_deg / spec.angular_resolution_deg).round().max(1.0) as usize;
        let fov = spec.fov_deg.to_radians();
        let step = fov / n as f64;
        let start = ego.heading - fov / 2.0 + step / 2.0;
        (0..n).map(move |k| start + step * k as f64)
    }

    /// The agents (among the current vehicles) that at least one ray of a scan reaches.
    pub fn visible_agents(&self, ego: &Pose2, spec: &SensorSpec) -> BTreeSet<AgentId> {
        Self::angles(ego, spec)
            .filter_map(|a| match self.cast(ego.position, a, spec.range_m) {
                Some((Hit::Vehicle(id), _)) => Some(id),
                _ => None,
            })
            .collect()
    }
}

/// A world-aligned map of what the sensor has seen so far.
pub struct MapAccumulator {
    spec: GridSpec,
    view: Pose2,
    truth: Vec<u8>,
    seen: Vec<u8>,
}

impl MapAccumulator {
    /// Rasterises the true static layers over `bounds` (min, max) at `cell` metres.
    pub fn new(layers: &[VectorLayer], bounds: (Point2<f64>, Point2<f64>), cell: f64) -> Self {
        let (lo, hi) = bounds;
        let spec = GridSpec {
            rows: ((hi.y - lo.y) / cell).ceil().max(1.0) as usize,
            cols: ((hi.x - lo.x) / cell).ceil().max(1.0) as usize,
            resolution: cell,
        };
        // A grid facing +x from the middle of the bounds' left edge is world-aligned: column
        // = (x - lo.x) / cell, row 0 at the top (largest y).
        let view = Pose2::new(lo.x, lo.y + spec.rows as f64 * cell / 2.0, 0.0);
        let scene = Scene {
            provenance: Provenance::new("truth", "truth"),
            frame_rate: 1.0,
            handedness: Handedness::Right,
            frames: vec![Frame { time: 0.0, ego: view, agents: Vec::new() }],
            map: layers.iter().cloned().map(MapLayer::Vector).collect(),
        };
        let mut grid = Grid::zeros(spec);
        Rasterizer::new(spec).draw_static(&mut grid, &scene, 0, None, &view);
        let (road, lane, obst) =
            (grid.channel(Channel::Road), grid.channel(Channel::Lane), grid.channel(Channel::Obstacles));
        let truth = (0..spec.cells())
            .map(|i| {
                if obst[i] > 0.0 {
                    SEEN_OBSTACLE
                } else if lane[i] > 0.0 {
                    SEEN_LANE
                } else if road[i] > 0.0 {
                    SEEN_ROAD
                } else {
                    0
                }
            })
            .collect();
        MapAccumulator { spec, view, truth, seen: vec![0; spec.cells()] }
    }

    fn index(&self, p: Point2<f64>) -> Option<usize> {
        let (r, c) = self.spec.cell_of(self.view.to_local(p))?;
        Some(r * self.spec.cols + c)
    }

    /// One scan from `ego` against `world`: marks the ground cells each ray crosses (with
    /// range-dependent dropout) and the obstacle surface it ends on (at a noisy range).
    pub fn scan(&mut self, world: &SensorWorld, ego: &Pose2, spec: &SensorSpec, rng: &mut impl Rng) {
        let step = self.spec.resolution * 0.7;
        for angle in SensorWorld::angles(ego, spec) {
            let hit = world.cast(ego.position, angle, spec.range_m);
            let d_true = hit.map_or(spec.range_m, |(_, d)| d);
            let sigma = spec.range_noise_m * d_true / spec.range_m;
            let noise = if sigma > 0.0 { Normal::new(0.0, sigma).expect("finite sigma").sample(rng) } else { 0.0 };
            let d = (d_true + noise).clamp(0.0, spec.range_m);
            let dir = Vector2::new(angle.cos(), angle.sin());
            let mut s = step / 2.0;
            while s < d {
                let p_drop = spec.dropout_at_range * (s / spec.range_m).powi(2);
                let kept = p_drop <= 0.0 || !rng.random_bool(p_drop.min(1.0));
                if let Some(i) = self.index(ego.position + dir * s).filter(|&i| kept && self.truth[i] != 0) {
                    self.seen[i] = self.truth[i];
                }
                s += step;
            }
            if let Some((Hit::Static, _)) = hit {
                let p_drop = spec.dropout_at_range * (d / spec.range_m).powi(2);
                if !rng.random_bool(p_drop.min(1.0)) {
                    // The surface point, nudged half a cell inside so it lands in the object.
                    if let Some(i) = self.index(ego.position + dir * (d + self.spec.resolution / 2.0)) {
                        self.seen[i] = SEEN_OBSTACLE;
                    }
                }
            }
        }
    }

    /// The fraction of true road cells seen so far.
    pub fn road_coverage(&self) -> f64 {
        let truth = self.truth.iter().filter(|&&t| t == SEEN_ROAD || t == SEEN_LANE).count();
        let seen = self.seen.iter().filter(|&&t| t == SEEN_ROAD || t == SEEN_LANE).count();
        if truth == 0 { 0.0 } else { seen as f64 / truth as f64 }
    }

    /// The accumulated map as a georeferenced class raster.
    pub fn into_layer(self) -> RasterLayer {
        let cell = self.spec.resolution;
        // Pixel centres at integer coordinates: col = (x - x0)/cell - 0.5, row = rows/2 - (y - y0)/cell - 0.5.
        let georef = Affine2 {
            linear: Matrix2::new(1.0 / cell, 0.0, 0.0, -1.0 / cell),
            translation: Vector2::new(
                -self.view.position.x / cell - 0.5,
                self.spec.rows as f64 / 2.0 + self.view.position.y / cell - 0.5,
            ),
        };
        RasterLayer {
            classes: Arc::new(ClassRaster { width: self.spec.cols, height: self.spec.rows, data: self.seen }),
            class_channels: vec![
                (SEEN_ROAD, StaticChannel::Road),
                (SEEN_LANE, StaticChannel::Road),
                (SEEN_LANE, StaticChannel::Lane),
                (SEEN_OBSTACLE, StaticChannel::Obstacles),
            ],
            georef: Georef::Fixed(georef),
            target_georefs: Default::default(),
            interpolation: Interpolation::Nearest,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{AgentClass, Polygon};
    use crate::synth::layout::{LayoutObject, ObjectKind};
    use rand::SeedableRng;

    fn car(id: u32, x: f64, y: f64) -> AgentState {
        AgentState {
            id: AgentId(id),
            class: AgentClass::Car,
            position: Point2::new(x, y),
            heading: 0.0,
            length: 4.5,
            width: 1.8,
            speed: None,
        }
    }

    fn spec() -> SensorSpec {
        SensorSpec { range_noise_m: 0.0, dropout_at_range: 0.0, ..Default::default() }
    }

    #[test]
    fn a_car_hides_a_smaller_car_straight_behind_it_but_not_one_beside() {
        let mut world = SensorWorld::new(&Layout::default());
        // Car 1 at 10 m blocks +-0.9 m; at 25 m its shadow is +-2.25 m wide, so car 2 (also
        // +-0.9 m wide, narrower than the shadow) is hidden; car 3 at 8 m to the side is seen.
        world.set_vehicles(&[car(1, 10.0, 0.0), car(2, 25.0, 0.0), car(3, 25.0, 8.0)]);
        let seen = world.visible_agents(&Pose2::new(0.0, 0.0, 0.0), &spec());
        assert_eq!(seen, [AgentId(1), AgentId(3)].into_iter().collect());
        // Seen from the side, car 2 is no longer behind car 1.
        let seen = world.visible_agents(&Pose2::new(25.0, -20.0, 1.57), &spec());
        assert!(seen.contains(&AgentId(2)));
    }

    #[test]
    fn a_camera_cone_sees_only_ahead_and_range_limits_sight() {
        let mut world = SensorWorld::new(&Layout::default());
        world.set_vehicles(&[car(1, 20.0, 0.0), car(2, -20.0, 0.0), car(3, 90.0, 0.0)]);
        let cone = SensorSpec { fov_deg: 90.0, ..spec() };
        let seen = world.visible_agents(&Pose2::new(0.0, 0.0, 0.0), &cone);
        assert_eq!(seen, [AgentId(1)].into_iter().collect(), "range 60 m, forward cone");
    }

    #[test]
    fn a_building_hides_the_road_behind_it_and_shows_its_facade() {
        let road = VectorLayer {
            channel: StaticChannel::Road,
            polygons: vec![Polygon {
                vertices: vec![
                    Point2::new(-5.0, -2.0),
                    Point2::new(60.0, -2.0),
                    Point2::new(60.0, 2.0),
                    Point2::new(-5.0, 2.0),
                ],
            }],
            polylines: vec![],
        };
        let building = LayoutObject {
            kind: ObjectKind::Building,
            centre: Point2::new(30.0, 0.0),
            angle: 0.0,
            half: (2.0, 4.0),
            round: false,
        };
        let layout = Layout { objects: vec![building] };
        let mut acc = MapAccumulator::new(
            &[road, layout.obstacle_layer()],
            (Point2::new(-10.0, -10.0), Point2::new(70.0, 10.0)),
            0.25,
        );
        let world = SensorWorld::new(&layout);
        acc.scan(&world, &Pose2::new(0.0, 0.0, 0.0), &spec(), &mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
        let at = |x: f64, y: f64| acc.seen[acc.index(Point2::new(x, y)).unwrap()];
        assert_eq!(at(10.0, 0.1), SEEN_ROAD, "road in front of the building is seen");
        assert_eq!(at(45.0, 0.1), 0, "road behind the building is hidden");
        assert_eq!(at(28.1, 0.1), SEEN_OBSTACLE, "the facade facing the ego is seen");
        assert_eq!(at(31.5, 0.1), 0, "the inside and back of the building are not");
        let layer = acc.into_layer();
        // The raster's georeference puts the facade cell where the world point is.
        let g = layer.georef.at(0).apply(Point2::new(28.1, 0.1));
        assert_eq!(layer.classes.get(g.x.round() as i64, g.y.round() as i64), Some(SEEN_OBSTACLE));
    }
}
