//! Static scene layout around the roads, placed with rapier2d: kerbs, parked cars, buildings
//! and vegetation as colliders, each accepted only when rapier's shape query finds it clear of
//! the road surface and of everything placed before it.

use nalgebra::{Point2, Vector2};
use rand::Rng;
use rapier2d::prelude::{ColliderBuilder, PhysicsWorld, Pose, Vector};
use serde::{Deserialize, Serialize};

use crate::scene::{Polygon, StaticChannel, VectorLayer};
use crate::synth::scenario::LayoutSpec;
use crate::synth::traffic::RoadGeometry;

/// What a layout object is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ObjectKind {
    /// A building footprint.
    Building,
    /// A tree or bush.
    Vegetation,
    /// A parked car.
    ParkedCar,
    /// A kerb strip along a road edge (low: rays pass over it).
    Kerb,
}

impl ObjectKind {
    /// Whether the object blocks a sensor ray (kerbs are too low to).
    pub fn occludes(self) -> bool {
        self != ObjectKind::Kerb
    }
}

/// One placed object: an oriented rectangle or a disc.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LayoutObject {
    /// What it is.
    pub kind: ObjectKind,
    /// Centre, metres.
    pub centre: Point2<f64>,
    /// Orientation of the first half-extent, radians.
    pub angle: f64,
    /// Half-extents of a rectangle, or `(radius, radius)` with `round` set.
    pub half: (f64, f64),
    /// A disc rather than a rectangle.
    pub round: bool,
}

impl LayoutObject {
    /// The outline as a polygon (discs as 12-gons).
    pub fn outline(&self) -> Vec<Point2<f64>> {
        if self.round {
            return (0..12)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / 12.0;
                    self.centre + Vector2::new(a.cos(), a.sin()) * self.half.0
                })
                .collect();
        }
        let (ax, ay) =
            (Vector2::new(self.angle.cos(), self.angle.sin()), Vector2::new(-self.angle.sin(), self.angle.cos()));
        let (hx, hy) = self.half;
        [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
            .iter()
            .map(|(sx, sy)| self.centre + ax * (sx * hx) + ay * (sy * hy))
            .collect()
    }

    /// The rapier collider of the object, shrunk by `shrink` metres on every side.
    pub fn collider(&self, shrink: f64) -> ColliderBuilder {
        let b = if self.round {
            ColliderBuilder::ball((self.half.0 - shrink).max(0.01) as f32)
        } else {
            ColliderBuilder::cuboid((self.half.0 - shrink).max(0.01) as f32, (self.half.1 - shrink).max(0.01) as f32)
        };
        b.position(pose(self.centre, self.angle))
    }
}

/// The rapier pose of a 2D position and angle.
pub fn pose(p: Point2<f64>, angle: f64) -> Pose {
    Pose::new(Vector::new(p.x as f32, p.y as f32), angle as f32)
}

/// Everything placed around a network.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Layout {
    /// The objects, in placement order.
    pub objects: Vec<LayoutObject>,
}

/// `user_data` tag of road colliders in the placement world.
const ROAD: u128 = u128::MAX;

impl Layout {
    /// Places the layout of `spec` around `roads`, drawing every random choice from `rng`.
    ///
    /// Walks each outer road boundary: kerbs follow it, parked cars stand just outside it,
    /// buildings (when a frontage draw succeeds) and trees stand further back; a candidate is
    /// kept only when rapier finds no collider (road or earlier object) overlapping it.
    pub fn place(roads: &RoadGeometry, spec: &LayoutSpec, rng: &mut impl Rng) -> Layout {
        let mut world = PhysicsWorld::new();
        for lane in &roads.lanes {
            for w in lane.shape.windows(2) {
                let (a, b) = (w[0], w[1]);
                let len = (b - a).norm();
                if len < 1e-6 {
                    continue;
                }
                let d = b - a;
                let road = ColliderBuilder::cuboid((len / 2.0) as f32, (lane.width / 2.0) as f32)
                    .position(pose(a + d / 2.0, d.y.atan2(d.x)))
                    .user_data(ROAD);
                world.insert_collider(road, None);
            }
        }
        for j in roads.junctions.iter().filter(|j| j.len() >= 3) {
            let pts: Vec<Vector> = j.iter().map(|p| Vector::new(p.x as f32, p.y as f32)).collect();
            if let Some(c) = ColliderBuilder::convex_hull(&pts) {
                world.insert_collider(c.user_data(ROAD), None);
            }
        }
        world.detect_collisions(&(), &());

        let mut layout = Layout::default();
        let try_place = |world: &mut PhysicsWorld, obj: LayoutObject, layout: &mut Layout| -> bool {
            // Shrink the probe a little so objects may touch the road edge but not cross it.
            let probe = obj.collider(0.02).build();
            let clear = world.query_pipeline().intersect_shape(*probe.position(), probe.shape()).next().is_none();
            if clear {
                world.insert_collider(obj.collider(0.0).user_data(layout.objects.len() as u128), None);
                world.detect_collisions(&(), &());
                layout.objects.push(obj);
            }
            clear
        };
        for (line, side) in roads.kerb_lines() {
            for w in line.windows(2) {
                let (a, b) = (w[0], w[1]);
                let len = (b - a).norm();
                if len < 1.0 {
                    continue;
                }
                let t = (b - a) / len;
                let out = Vector2::new(-t.y, t.x) * side;
                let angle = t.y.atan2(t.x);
                let at = |s: f64, off: f64| a + t * s + out * off;
                let kerb_w = if spec.kerbs { spec.kerb_width_m } else { 0.0 };
                if spec.kerbs {
                    // Kerbs in pieces of at most 10 m, so one blocked spot drops only a piece.
                    let pieces = (len / 10.0).ceil() as usize;
                    for k in 0..pieces {
                        let piece = len / pieces as f64;
                        let obj = LayoutObject {
                            kind: ObjectKind::Kerb,
                            centre: at(piece * (k as f64 + 0.5), kerb_w / 2.0 + 0.05),
                            angle,
                            half: (piece / 2.0, kerb_w / 2.0),
                            round: false,
                        };
                        try_place(&mut world, obj, &mut layout);
                    }
                }
                let n_parked = poisson(rng, spec.parked_cars_per_100m * len / 100.0);
                for _ in 0..n_parked {
                    let obj = LayoutObject {
                        kind: ObjectKind::ParkedCar,
                        centre: at(rng.random_range(0.0..len), kerb_w + 0.3 + 0.9),
                        angle,
                        half: (2.25, 0.9),
                        round: false,
                    };
                    try_place(&mut world, obj, &mut layout);
                }
                let mut s = rng.random_range(0.0..5.0);
                while s < len {
                    let width = rng.random_range(spec.building_width_m[0]..=spec.building_width_m[1]);
                    if rng.random_bool(spec.building_frontage) {
                        let setback = rng.random_range(spec.building_setback_m[0]..=spec.building_setback_m[1]);
                        let depth = rng.random_range(spec.building_depth_m[0]..=spec.building_depth_m[1]);
                        let obj = LayoutObject {
                            kind: ObjectKind::Building,
                            centre: at(s + width / 2.0, kerb_w + setback + depth / 2.0),
                            angle,
                            half: (width / 2.0, depth / 2.0),
                            round: false,
                        };
                        try_place(&mut world, obj, &mut layout);
                    }
                    s += width + rng.random_range(2.0..10.0);
                }
                let n_trees = poisson(rng, spec.vegetation_per_100m * len / 100.0);
                for _ in 0..n_trees {
                    let r = rng.random_range(1.0..3.0);
                    let obj = LayoutObject {
                        kind: ObjectKind::Vegetation,
                        centre: at(rng.random_range(0.0..len), kerb_w + 0.5 + r + rng.random_range(0.0..4.0)),
                        angle: 0.0,
                        half: (r, r),
                        round: true,
                    };
                    try_place(&mut world, obj, &mut layout);
                }
            }
        }
        layout
    }

    /// The obstacles channel of the layout: every object's outline.
    pub fn obstacle_layer(&self) -> VectorLayer {
        VectorLayer {
            channel: StaticChannel::Obstacles,
            polygons: self.objects.iter().map(|o| Polygon { vertices: o.outline() }).collect(),
            polylines: Vec::new(),
        }
    }
}

/// A Poisson draw (Knuth's method; the means here are small).
pub fn poisson(rng: &mut impl Rng, mean: f64) -> usize {
    if mean <= 0.0 {
        return 0;
    }
    if mean > 30.0 {
        // Normal approximation for large means.
        let z: f64 = (0..12).map(|_| rng.random::<f64>()).sum::<f64>() - 6.0;
        return (mean + z * mean.sqrt()).round().max(0.0) as usize;
    }
    let l = (-mean).exp();
    let (mut k, mut p) = (0, 1.0);
    loop {
        p *= rng.random::<f64>();
        if p <= l {
            return k;
        }
        k += 1;
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::synth::traffic::{EdgeGeom, LaneGeom};
    use crate::{GridSpec, Pose2, Rasterizer, Scene};
    use rand::SeedableRng;

    /// A cross of two two-way roads (one lane per direction) through a square junction.
    pub(crate) fn crossroads() -> RoadGeometry {
        let mut roads = RoadGeometry::default();
        let w = 3.2;
        let mut add = |id: &str, a: Point2<f64>, b: Point2<f64>| {
            let d = (b - a).normalize();
            let right = Vector2::new(d.y, -d.x) * (w / 2.0);
            let e = roads.edges.len();
            roads.lanes.push(LaneGeom { edge: e, index: 0, shape: vec![a + right, b + right], width: w });
            roads.edges.push(EdgeGeom { id: id.into(), from: a, to: b, lanes: vec![roads.lanes.len() - 1] });
        };
        let p = Point2::new;
        add("we", p(-100.0, 0.0), p(-4.0, 0.0));
        add("ew", p(-4.0, 0.0), p(-100.0, 0.0));
        add("ew2", p(100.0, 0.0), p(4.0, 0.0));
        add("we2", p(4.0, 0.0), p(100.0, 0.0));
        add("sn", p(0.0, -100.0), p(0.0, -4.0));
        add("ns", p(0.0, -4.0), p(0.0, -100.0));
        add("ns2", p(0.0, 100.0), p(0.0, 4.0));
        add("sn2", p(0.0, 4.0), p(0.0, 100.0));
        roads.junctions.push(vec![p(-4.0, -4.0), p(4.0, -4.0), p(4.0, 4.0), p(-4.0, 4.0)]);
        roads
    }

    #[test]
    fn layouts_never_overlap_roads_or_each_other() {
        let roads = crossroads();
        let spec = LayoutSpec {
            building_frontage: 0.9,
            parked_cars_per_100m: 8.0,
            vegetation_per_100m: 8.0,
            ..Default::default()
        };
        let layout = Layout::place(&roads, &spec, &mut rand_chacha::ChaCha8Rng::seed_from_u64(5));
        let count = |k| layout.objects.iter().filter(|o| o.kind == k).count();
        for k in [ObjectKind::Building, ObjectKind::Vegetation, ObjectKind::ParkedCar, ObjectKind::Kerb] {
            assert!(count(k) > 3, "{k:?}: {}", count(k));
        }
        // Rasterise road and obstacles separately on one world-aligned grid: no cell is both.
        let spec = GridSpec { rows: 1000, cols: 1000, resolution: 0.25 };
        let view = Pose2::new(-125.0, 0.0, 0.0);
        let scene = |layer| Scene {
            provenance: crate::Provenance::new("t", "t"),
            frame_rate: 10.0,
            handedness: crate::Handedness::Right,
            frames: vec![crate::Frame { time: 0.0, ego: view, agents: vec![] }],
            map: vec![crate::MapLayer::Vector(layer)],
        };
        let r = Rasterizer::new(spec);
        let road = r.render(&scene(roads.road_layer()), 0, None);
        let obst = r.render(&scene(layout.obstacle_layer()), 0, None);
        let (road, obst) = (road.channel(crate::Channel::Road), obst.channel(crate::Channel::Obstacles));
        let both = road.iter().zip(obst).filter(|(a, b)| **a > 0.0 && **b > 0.0).count();
        assert!(obst.iter().filter(|v| **v > 0.0).count() > 1000);
        assert_eq!(both, 0, "{both} cells are road and obstacle at once");
        // Pairwise: no two objects overlap (outline vertices strictly inside another rectangle).
        for (i, a) in layout.objects.iter().enumerate() {
            for b in &layout.objects[i + 1..] {
                if a.round || b.round {
                    continue;
                }
                let inside = |o: &LayoutObject, p: Point2<f64>| {
                    let d = p - o.centre;
                    let (ax, ay) =
                        (Vector2::new(o.angle.cos(), o.angle.sin()), Vector2::new(-o.angle.sin(), o.angle.cos()));
                    d.dot(&ax).abs() < o.half.0 - 0.05 && d.dot(&ay).abs() < o.half.1 - 0.05
                };
                assert!(!b.outline().iter().any(|p| inside(a, *p)), "{a:?} overlaps {b:?}");
            }
        }
    }

    #[test]
    fn the_same_seed_places_the_same_layout() {
        let roads = crossroads();
        let a = Layout::place(&roads, &LayoutSpec::default(), &mut rand_chacha::ChaCha8Rng::seed_from_u64(9));
        let b = Layout::place(&roads, &LayoutSpec::default(), &mut rand_chacha::ChaCha8Rng::seed_from_u64(9));
        let c = Layout::place(&roads, &LayoutSpec::default(), &mut rand_chacha::ChaCha8Rng::seed_from_u64(10));
        assert_eq!(a, b);
        assert_ne!(a, c);
    }
}
