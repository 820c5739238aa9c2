//! What a traffic simulation leaves behind: the road geometry, read once, and every vehicle's
//! state at every simulation step; plus exact resampling to output frame rates and the map
//! layers (road surface, lane markings) derived from the geometry.

use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};

use crate::geometry::wrap_angle;
use crate::scene::{AgentClass, Handedness, Polygon, Polyline, StaticChannel, VectorLayer};

/// One lane: its centre line and width.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LaneGeom {
    /// Index of the lane's edge in [`RoadGeometry::edges`].
    pub edge: usize,
    /// SUMO's lane index within the edge (0 = outermost lane on the traffic side).
    pub index: u32,
    /// Centre line, metres, in driving direction.
    pub shape: Vec<Point2<f64>>,
    /// Width, metres.
    pub width: f64,
}

/// One directed road (a SUMO edge).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EdgeGeom {
    /// SUMO's edge id.
    pub id: String,
    /// Centre of the junction the edge leaves.
    pub from: Point2<f64>,
    /// Centre of the junction the edge enters.
    pub to: Point2<f64>,
    /// Its lanes in [`RoadGeometry::lanes`], by increasing SUMO index.
    pub lanes: Vec<usize>,
}

/// The static road network.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RoadGeometry {
    /// Normal (non-junction) edges.
    pub edges: Vec<EdgeGeom>,
    /// Their lanes.
    pub lanes: Vec<LaneGeom>,
    /// Junction outlines.
    pub junctions: Vec<Vec<Point2<f64>>>,
}

/// One vehicle at one simulation step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct VehicleSample {
    /// Dense id of the vehicle within the simulation.
    pub vehicle: u32,
    /// Class from the vehicle type.
    pub class: AgentClass,
    /// Centre of the footprint (SUMO reports the front bumper), metres.
    pub position: Point2<f64>,
    /// Heading, radians counter-clockwise from `+x`.
    pub heading: f64,
    /// Speed, m/s.
    pub speed: f64,
    /// Length, metres.
    pub length: f32,
    /// Width, metres.
    pub width: f32,
    /// The normal edge it is on (`None` inside a junction).
    pub edge: Option<u32>,
}

/// The record of one simulation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrafficLog {
    /// Seconds per step; step `k` is at time `k * step_s` after the start.
    pub step_s: f64,
    /// The network's traffic side.
    pub handedness: Handedness,
    /// Road geometry.
    pub roads: RoadGeometry,
    /// Vehicles per step, sorted by id.
    pub steps: Vec<Vec<VehicleSample>>,
    /// SUMO's version string.
    pub sumo_version: String,
}

impl TrafficLog {
    /// Seconds covered by the log.
    pub fn duration(&self) -> f64 {
        self.steps.len().saturating_sub(1) as f64 * self.step_s
    }

    /// Every vehicle at time `t`, linearly interpolated between the two steps around it; a
    /// vehicle is present when it is in both (or `t` falls on a step and it is in that one).
    /// Output frames are taken at exact times `k / fps` this way, whatever the step.
    pub fn at_time(&self, t: f64) -> Vec<VehicleSample> {
        let x = t / self.step_s;
        let k = (x + 1e-9).floor().max(0.0) as usize;
        let alpha = x - k as f64;
        if k >= self.steps.len() {
            return Vec::new();
        }
        if alpha.abs() < 1e-9 || k + 1 >= self.steps.len() {
            return if alpha.abs() < 1e-9 { self.steps[k].clone() } else { Vec::new() };
        }
        let (a, b) = (&self.steps[k], &self.steps[k + 1]);
        let mut out = Vec::with_capacity(a.len());
        for s in a {
            if let Ok(j) = b.binary_search_by_key(&s.vehicle, |v| v.vehicle) {
                let e = &b[j];
                let dh = wrap_angle(e.heading - s.heading);
                out.push(VehicleSample {
                    position: s.position + (e.position - s.position) * alpha,
                    heading: wrap_angle(s.heading + dh * alpha),
                    speed: s.speed + (e.speed - s.speed) * alpha,
                    edge: if alpha < 0.5 { s.edge } else { e.edge },
                    ..*s
                });
            }
        }
        out
    }
}

/// Width of a painted line, metres.
const MARKING_WIDTH: f64 = 0.15;
/// Dash pattern of lines between lanes of one direction, metres (on, off).
const DASH: (f64, f64) = (3.0, 6.0);

/// Offsets a polyline sideways by `d` metres (positive = to the left of its direction), with
/// mitred joints (clamped so sharp turns do not spike).
pub fn offset_polyline(points: &[Point2<f64>], d: f64) -> Vec<Point2<f64>> {
    let n = points.len();
    if n < 2 {
        return points.to_vec();
    }
    let normal = |a: Point2<f64>, b: Point2<f64>| {
        let t = (b - a).try_normalize(1e-12).unwrap_or(Vector2::x());
        Vector2::new(-t.y, t.x)
    };
    (0..n)
        .map(|i| {
            let n_in = if i > 0 { Some(normal(points[i - 1], points[i])) } else { None };
            let n_out = if i + 1 < n { Some(normal(points[i], points[i + 1])) } else { None };
            let m = match (n_in, n_out) {
                (Some(a), Some(b)) => {
                    let sum = a + b;
                    let len2 = sum.norm_squared();
                    if len2 < 1e-6 { a } else { sum * (2.0 / len2).min(4.0 / sum.norm().max(1e-6)) }
                }
                (Some(a), None) | (None, Some(a)) => a,
                (None, None) => Vector2::zeros(),
            };
            points[i] + m * d
        })
        .collect()
}

impl RoadGeometry {
    /// The drivable surface: one polygon per lane (its centre line widened) and per junction.
    pub fn road_layer(&self) -> VectorLayer {
        let mut polygons: Vec<Polygon> = self
            .lanes
            .iter()
            .filter(|l| l.shape.len() >= 2)
            .map(|l| {
                let mut v = offset_polyline(&l.shape, l.width / 2.0);
                v.extend(offset_polyline(&l.shape, -l.width / 2.0).into_iter().rev());
                Polygon { vertices: v }
            })
            .collect();
        polygons.extend(self.junctions.iter().filter(|j| j.len() >= 3).map(|j| Polygon { vertices: j.clone() }));
        VectorLayer { channel: StaticChannel::Road, polygons, polylines: Vec::new() }
    }

    /// An edge's drawable lanes by SUMO index, and the side (+1 left, -1 right of lane 0's
    /// direction) on which the next index lies. SUMO numbers lanes from the traffic-side edge,
    /// so that is "left" in right-hand nets and "right" in left-hand ones.
    fn edge_lanes(&self, edge: &EdgeGeom) -> Option<(Vec<&LaneGeom>, f64)> {
        let lanes: Vec<&LaneGeom> = edge.lanes.iter().map(|&i| &self.lanes[i]).filter(|l| l.shape.len() >= 2).collect();
        let first = lanes.first()?;
        let side = if lanes.len() > 1 { side_of(&first.shape, lanes[1].shape[0]) } else { 1.0 };
        Some((lanes, side))
    }

    /// An edge's two outer boundaries (kerb side, then centre side), each with the side of
    /// its lane it lies on.
    fn outer_boundaries(lanes: &[&LaneGeom], side: f64) -> [(Vec<Point2<f64>>, f64); 2] {
        let (first, last) = (lanes[0], lanes[lanes.len() - 1]);
        [
            (offset_polyline(&first.shape, -side * first.width / 2.0), -side),
            (offset_polyline(&last.shape, side * last.width / 2.0), side),
        ]
    }

    /// Lane markings from lane boundaries: dashed between lanes of one direction, solid at the
    /// edges of each directed road (its kerb side and its centre side).
    pub fn lane_layer(&self) -> VectorLayer {
        let mut polylines = Vec::new();
        for edge in &self.edges {
            let Some((lanes, side)) = self.edge_lanes(edge) else { continue };
            let [kerb, centre] = Self::outer_boundaries(&lanes, side);
            polylines.push(Polyline { points: kerb.0, width: MARKING_WIDTH, dash: None });
            for l in &lanes[..lanes.len() - 1] {
                polylines.push(Polyline {
                    points: offset_polyline(&l.shape, side * l.width / 2.0),
                    width: MARKING_WIDTH,
                    dash: Some(DASH),
                });
            }
            polylines.push(Polyline { points: centre.0, width: MARKING_WIDTH, dash: None });
        }
        VectorLayer { channel: StaticChannel::Lane, polygons: Vec::new(), polylines }
    }

    /// The outer road boundaries (kerb lines): for each edge, the boundary of its lanes on each
    /// side, with the outward normal side (+1 left, -1 right of the lane).
    pub fn kerb_lines(&self) -> Vec<(Vec<Point2<f64>>, f64)> {
        self.edges
            .iter()
            .filter_map(|e| self.edge_lanes(e))
            .flat_map(|(lanes, side)| Self::outer_boundaries(&lanes, side))
            .collect()
    }

    /// Axis-aligned bounds of all geometry: `(min, max)`.
    pub fn bounds(&self) -> Option<(Point2<f64>, Point2<f64>)> {
        let pts = self.lanes.iter().flat_map(|l| l.shape.iter()).chain(self.junctions.iter().flatten());
        bounds_of(pts)
    }
}

/// Axis-aligned bounds of points.
pub fn bounds_of<'a>(pts: impl IntoIterator<Item = &'a Point2<f64>>) -> Option<(Point2<f64>, Point2<f64>)> {
    let mut it = pts.into_iter().peekable();
    it.peek()?;
    let (mut lo, mut hi) =
        (Point2::new(f64::INFINITY, f64::INFINITY), Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY));
    for p in it {
        lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
        hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
    }
    Some((lo, hi))
}

/// +1 when `p` lies left of the polyline's first segment, -1 when right.
fn side_of(line: &[Point2<f64>], p: Point2<f64>) -> f64 {
    let d = line[1] - line[0];
    let q = p - line[0];
    if d.x * q.y - d.y * q.x >= 0.0 { 1.0 } else { -1.0 }
}

/// Signed lateral offset of `p` from the directed line `a -> b` (positive = left).
pub fn lateral_offset(a: Point2<f64>, b: Point2<f64>, p: Point2<f64>) -> f64 {
    let d = (b - a).try_normalize(1e-12).unwrap_or(Vector2::x());
    let q = p - a;
    d.x * q.y - d.y * q.x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(vehicle: u32, x: f64, heading: f64) -> VehicleSample {
        VehicleSample {
            vehicle,
            class: AgentClass::Car,
            position: Point2::new(x, 0.0),
            heading,
            speed: 10.0,
            length: 4.5,
            width: 1.8,
            edge: None,
        }
    }

    fn log() -> TrafficLog {
        // Vehicle 0 at 10 m/s along x for 1 s at 0.05 s steps; vehicle 1 only in step 0.
        let steps = (0..=20)
            .map(|k| {
                let mut v = vec![sample(0, k as f64 * 0.5, 0.0)];
                if k == 0 {
                    v.push(sample(1, 0.0, 0.0));
                }
                v
            })
            .collect();
        TrafficLog {
            step_s: 0.05,
            handedness: Handedness::Right,
            roads: RoadGeometry::default(),
            steps,
            sumo_version: "test".into(),
        }
    }

    #[test]
    fn resampling_at_15_hz_interpolates_exactly_between_steps() {
        let log = log();
        for i in 0..15 {
            let t = i as f64 / 15.0;
            let v = log.at_time(t);
            assert!((v[0].position.x - 10.0 * t).abs() < 1e-9, "t = {t}: {}", v[0].position.x);
        }
        // Vehicle 1 exists only at step 0: present at t = 0, absent between steps 0 and 1.
        assert_eq!(log.at_time(0.0).len(), 2);
        assert_eq!(log.at_time(0.02).len(), 1);
        assert!(log.at_time(5.0).is_empty());
    }

    #[test]
    fn headings_interpolate_across_the_wrap() {
        let mut log = log();
        log.steps[0][0].heading = 3.1;
        log.steps[1][0].heading = -3.1;
        let h = log.at_time(0.025)[0].heading;
        assert!((h.abs() - std::f64::consts::PI).abs() < 1e-6, "{h}");
    }

    #[test]
    fn offsets_of_a_right_angle_keep_their_distance() {
        let line = [Point2::new(0.0, 0.0), Point2::new(10.0, 0.0), Point2::new(10.0, 10.0)];
        let left = offset_polyline(&line, 1.0);
        assert!((left[0] - Point2::new(0.0, 1.0)).norm() < 1e-9);
        assert!((left[1] - Point2::new(9.0, 1.0)).norm() < 1e-9, "{:?}", left[1]);
        assert!((left[2] - Point2::new(9.0, 10.0)).norm() < 1e-9);
    }

    #[test]
    fn two_lane_edges_get_solid_outer_and_dashed_inner_lines() {
        let roads = RoadGeometry {
            edges: vec![EdgeGeom {
                id: "e".into(),
                from: Point2::new(0.0, 0.0),
                to: Point2::new(100.0, 0.0),
                lanes: vec![0, 1],
            }],
            lanes: vec![
                LaneGeom {
                    edge: 0,
                    index: 0,
                    shape: vec![Point2::new(0.0, -4.8), Point2::new(100.0, -4.8)],
                    width: 3.2,
                },
                LaneGeom {
                    edge: 0,
                    index: 1,
                    shape: vec![Point2::new(0.0, -1.6), Point2::new(100.0, -1.6)],
                    width: 3.2,
                },
            ],
            junctions: vec![],
        };
        let lines = roads.lane_layer().polylines;
        let ys: Vec<(f64, bool)> = lines.iter().map(|l| (l.points[0].y, l.dash.is_some())).collect();
        assert_eq!(ys.len(), 3);
        for (want, dashed) in [(-6.4, false), (-3.2, true), (0.0, false)] {
            assert!(ys.iter().any(|(y, d)| (y - want).abs() < 1e-9 && *d == dashed), "{want} {dashed}: {ys:?}");
        }
        let kerbs = roads.kerb_lines();
        assert!(kerbs.iter().any(|(l, side)| (l[0].y + 6.4).abs() < 1e-9 && *side < 0.0));
    }
}
