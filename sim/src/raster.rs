//! The one rasteriser: scenes in metric coordinates -> five-channel grids in a viewpoint frame.

use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};

use crate::geometry::Pose2;
use crate::grid::{Channel, Grid, GridSpec};
use crate::scene::{
    AgentId, AgentState, Interpolation, MapLayer, Polyline, RasterLayer, Scene, StaticChannel, VectorLayer,
};

/// Knobs of the rasteriser.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RasterParameters {
    /// Standard deviation in metres of the Gaussian drawn for the vehicle of interest (target
    /// channel and label map). 1 m: about the half-width of a car, 4 cells at 0.25 m and 2 at
    /// 0.5 m, so the blob survives the network's 8x downsampling and its argmax is the centre.
    pub target_sigma: f64,
    /// The Gaussian is cut off (set to zero) beyond this many sigmas.
    pub target_cutoff: f64,
}

impl Default for RasterParameters {
    fn default() -> Self {
        Self { target_sigma: 1.0, target_cutoff: 3.0 }
    }
}

/// Renders scenes into grids of one [`GridSpec`].
#[derive(Clone, Debug)]
pub struct Rasterizer {
    /// Grid shape.
    pub spec: GridSpec,
    /// Knobs.
    pub params: RasterParameters,
}

impl Rasterizer {
    /// A rasteriser with default parameters.
    pub fn new(spec: GridSpec) -> Self {
        Self { spec, params: RasterParameters::default() }
    }

    /// Renders frame `frame` of `scene` for vehicle of interest `voi` in that frame's ego view.
    ///
    /// Channels: target = Gaussian at the VoI centre (empty if `voi` is `None` or absent),
    /// vehicles = every other Car/Van/Truck footprint, road / lane / obstacles from the map.
    pub fn render(&self, scene: &Scene, frame: usize, voi: Option<AgentId>) -> Grid {
        let mut grid = Grid::zeros(self.spec);
        self.render_into(&mut grid, scene, frame, voi);
        grid
    }

    /// As [`Rasterizer::render`], reusing `grid`'s allocation.
    pub fn render_into(&self, grid: &mut Grid, scene: &Scene, frame: usize, voi: Option<AgentId>) {
        self.render_from(grid, scene, frame, voi, &scene.frames[frame].ego);
    }

    /// Frame `frame` seen from any `view` (for instance another frame's ego pose).
    pub fn render_from(&self, grid: &mut Grid, scene: &Scene, frame: usize, voi: Option<AgentId>, view: &Pose2) {
        assert_eq!(grid.spec, self.spec, "grid shape differs from the rasteriser's");
        grid.clear();
        let f = &scene.frames[frame];
        self.draw_static(grid, scene, frame, voi, view);
        self.draw_vehicles(grid, &f.agents, voi, view);
        if let Some(state) = voi.and_then(|id| f.agent(id)) {
            self.draw_gaussian(grid.channel_mut(Channel::Target), state.position, view);
        }
    }

    /// The label map of `voi` at `frame`, seen from `view`: the Gaussian alone, one channel.
    pub fn label(&self, scene: &Scene, frame: usize, voi: AgentId, view: &Pose2) -> Option<Vec<f32>> {
        let state = scene.frames[frame].agent(voi)?;
        let mut out = vec![0.0; self.spec.cells()];
        self.draw_gaussian(&mut out, state.position, view);
        Some(out)
    }

    /// Draws the static layers of `frame` (road, lane, obstacles) seen from `view`, as they are
    /// for a grid whose target is `target` (a raster's georeference fitted without the
    /// target's own track, where the layer has one: [`crate::RasterLayer::georef_for`]).
    pub fn draw_static(&self, grid: &mut Grid, scene: &Scene, frame: usize, target: Option<AgentId>, view: &Pose2) {
        for layer in &scene.map {
            match layer {
                MapLayer::Vector(v) => self.draw_vector_layer(grid, v, view),
                MapLayer::Raster(r) => self.draw_raster_layer(grid, r, frame, target, view),
            }
        }
    }

    /// Draws vehicle footprints (Car/Van/Truck) except `exclude` into the vehicles channel.
    pub fn draw_vehicles(&self, grid: &mut Grid, agents: &[AgentState], exclude: Option<AgentId>, view: &Pose2) {
        let spec = self.spec;
        let out = grid.channel_mut(Channel::Vehicles);
        for a in agents.iter().filter(|a| a.class.is_vehicle() && Some(a.id) != exclude) {
            let centre = view.to_local(a.position);
            let h = view.heading_to_local(a.heading);
            fill_rectangle(
                out,
                &spec,
                centre,
                Vector2::new(h.cos(), h.sin()),
                a.length as f64 / 2.0,
                a.width as f64 / 2.0,
            );
        }
    }

    /// Draws the target Gaussian (peak 1) centred on world point `centre` into `out`.
    pub fn draw_gaussian(&self, out: &mut [f32], centre: Point2<f64>, view: &Pose2) {
        self.draw_gaussian_scaled(out, centre, view, 1.0);
    }

    /// [`Rasterizer::draw_gaussian`] with peak `amplitude`; each cell keeps the larger of its
    /// value and the Gaussian's, so several can share a channel (a drawn track history).
    pub fn draw_gaussian_scaled(&self, out: &mut [f32], centre: Point2<f64>, view: &Pose2, amplitude: f32) {
        let spec = self.spec;
        let local = view.to_local(centre);
        let (u, v) = spec.local_to_cell_coords(local);
        let sigma_cells = self.params.target_sigma / spec.resolution;
        let reach = self.params.target_cutoff * sigma_cells;
        let c0 = ((u - reach).floor().max(0.0)) as usize;
        let r0 = ((v - reach).floor().max(0.0)) as usize;
        let c1 = ((u + reach).ceil()).min(spec.cols as f64);
        let r1 = ((v + reach).ceil()).min(spec.rows as f64);
        if c1 <= 0.0 || r1 <= 0.0 {
            return;
        }
        let inv = 1.0 / (2.0 * sigma_cells * sigma_cells);
        let cut2 = reach * reach;
        for r in r0..r1 as usize {
            let dv = r as f64 + 0.5 - v;
            for c in c0..c1 as usize {
                let du = c as f64 + 0.5 - u;
                let d2 = du * du + dv * dv;
                if d2 <= cut2 {
                    let val = amplitude * (-d2 * inv).exp() as f32;
                    let cell = &mut out[r * spec.cols + c];
                    *cell = cell.max(val);
                }
            }
        }
    }

    fn draw_vector_layer(&self, grid: &mut Grid, layer: &VectorLayer, view: &Pose2) {
        let spec = self.spec;
        let out = grid.channel_mut(static_channel(layer.channel));
        for poly in &layer.polygons {
            let pts: Vec<(f64, f64)> =
                poly.vertices.iter().map(|p| spec.local_to_cell_coords(view.to_local(*p))).collect();
            fill_polygon(out, &spec, &pts);
        }
        for line in &layer.polylines {
            stroke_polyline(out, &spec, line, view);
        }
    }

    fn draw_raster_layer(
        &self,
        grid: &mut Grid,
        layer: &RasterLayer,
        frame: usize,
        target: Option<AgentId>,
        view: &Pose2,
    ) {
        let spec = self.spec;
        // One affine from continuous cell coordinates to pixel coordinates; walking a row adds
        // a constant step, so the per-cell work is two additions and a lookup.
        let cell_to_pixel =
            layer.georef_for(target).at(frame).compose(&view.local_to_world()).compose(&spec.cell_to_local());
        let step = cell_to_pixel.linear.column(0).into_owned();
        let mut lut = [None::<usize>; 256];
        for (class, ch) in &layer.class_channels {
            lut[*class as usize] = Some(static_channel(*ch) as usize);
        }
        let n = spec.cells();
        let raster = &layer.classes;
        for r in 0..spec.rows {
            let mut p = cell_to_pixel.apply(Point2::new(0.5, r as f64 + 0.5));
            for c in 0..spec.cols {
                let idx = r * spec.cols + c;
                match layer.interpolation {
                    Interpolation::Nearest => {
                        if let Some(ch) =
                            raster.get(p.x.round() as i64, p.y.round() as i64).and_then(|k| lut[k as usize])
                        {
                            grid.data[ch * n + idx] = 1.0;
                        }
                    }
                    Interpolation::Bilinear => {
                        let (x0, y0) = (p.x.floor(), p.y.floor());
                        let (fx, fy) = (p.x - x0, p.y - y0);
                        let mut acc = [0.0f64; 5];
                        for (dx, dy, w) in [
                            (0, 0, (1.0 - fx) * (1.0 - fy)),
                            (1, 0, fx * (1.0 - fy)),
                            (0, 1, (1.0 - fx) * fy),
                            (1, 1, fx * fy),
                        ] {
                            if let Some(ch) = raster.get(x0 as i64 + dx, y0 as i64 + dy).and_then(|k| lut[k as usize]) {
                                acc[ch] += w;
                            }
                        }
                        for (ch, a) in acc.iter().enumerate() {
                            if *a > 0.0 {
                                let cell = &mut grid.data[ch * n + idx];
                                *cell = cell.max(*a as f32);
                            }
                        }
                    }
                }
                p += step;
            }
        }
    }
}

fn static_channel(c: StaticChannel) -> Channel {
    match c {
        StaticChannel::Road => Channel::Road,
        StaticChannel::Lane => Channel::Lane,
        StaticChannel::Obstacles => Channel::Obstacles,
    }
}

/// Sets to 1 every cell whose centre lies in the oriented rectangle (local metres: centre,
/// unit axis, half-length, half-width). A rectangle smaller than a cell still marks the cell
/// holding its centre, so small or distant objects never vanish.
fn fill_rectangle(
    out: &mut [f32],
    spec: &GridSpec,
    centre: Point2<f64>,
    axis: Vector2<f64>,
    half_len: f64,
    half_wid: f64,
) {
    let side = Vector2::new(-axis.y, axis.x);
    let ext_x = (axis.x * half_len).abs() + (side.x * half_wid).abs();
    let ext_y = (axis.y * half_len).abs() + (side.y * half_wid).abs();
    let (u0, v1) = spec.local_to_cell_coords(Point2::new(centre.x - ext_x, centre.y - ext_y));
    let (u1, v0) = spec.local_to_cell_coords(Point2::new(centre.x + ext_x, centre.y + ext_y));
    let c0 = u0.floor().max(0.0) as i64;
    let c1 = (u1.ceil() as i64).min(spec.cols as i64);
    let r0 = v0.floor().max(0.0) as i64;
    let r1 = (v1.ceil() as i64).min(spec.rows as i64);
    for r in r0..r1 {
        for c in c0..c1 {
            let d = spec.cell_centre(r as usize, c as usize) - centre;
            if d.dot(&axis).abs() <= half_len && d.dot(&side).abs() <= half_wid {
                out[r as usize * spec.cols + c as usize] = 1.0;
            }
        }
    }
    if let Some((r, c)) = spec.cell_of(centre) {
        out[r * spec.cols + c] = 1.0;
    }
}

/// Even-odd scanline fill of a polygon given in continuous cell coordinates `(col, row)`:
/// a cell is filled when its centre is inside.
fn fill_polygon(out: &mut [f32], spec: &GridSpec, pts: &[(f64, f64)]) {
    if pts.len() < 3 {
        return;
    }
    let vmin = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let vmax = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    let r0 = (vmin - 0.5).ceil().max(0.0) as usize;
    let r1 = ((vmax - 0.5).floor() + 1.0).clamp(0.0, spec.rows as f64) as usize;
    let mut xs = Vec::new();
    for r in r0..r1 {
        let y = r as f64 + 0.5;
        xs.clear();
        for i in 0..pts.len() {
            let (a, b) = (pts[i], pts[(i + 1) % pts.len()]);
            // Half-open rule: each vertex belongs to exactly one of its edges.
            if (a.1 <= y) != (b.1 <= y) {
                xs.push(a.0 + (y - a.1) / (b.1 - a.1) * (b.0 - a.0));
            }
        }
        xs.sort_by(|a, b| a.total_cmp(b));
        for pair in xs.chunks_exact(2) {
            let c0 = (pair[0] - 0.5).ceil().max(0.0) as usize;
            let c1 = ((pair[1] - 0.5).ceil()).clamp(0.0, spec.cols as f64) as usize;
            for c in c0..c1 {
                out[r * spec.cols + c] = 1.0;
            }
        }
    }
}

/// Strokes a polyline as a chain of rectangles (dashes follow the arc length across vertices).
fn stroke_polyline(out: &mut [f32], spec: &GridSpec, line: &Polyline, view: &Pose2) {
    // Lines thinner than a cell are widened to a cell's half-diagonal so they stay connected.
    let half_wid = (line.width / 2.0).max(spec.resolution * std::f64::consts::FRAC_1_SQRT_2);
    let (on, off) = line.dash.unwrap_or((f64::INFINITY, 0.0));
    let period = on + off;
    let mut s = 0.0; // arc length at the segment start
    for w in line.points.windows(2) {
        let (a, b) = (view.to_local(w[0]), view.to_local(w[1]));
        let len = (b - a).norm();
        if len <= 0.0 {
            continue;
        }
        let axis = (b - a) / len;
        // Walk the dash pattern over [s, s + len).
        let mut t = 0.0;
        while t < len {
            let phase = if period.is_finite() { (s + t) % period } else { 0.0 };
            if phase < on {
                let piece = (on - phase).min(len - t);
                let mid = a + axis * (t + piece / 2.0);
                fill_rectangle(out, spec, mid, axis, piece / 2.0, half_wid);
                t += piece;
            } else {
                t += period - phase;
            }
        }
        s += len;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Affine2;
    use crate::scene::{AgentClass, Frame, Handedness, Polygon};

    fn spec() -> GridSpec {
        GridSpec::square(64, 0.5) // 32 m ahead, 16 m each side
    }

    fn scene_with(agents: Vec<AgentState>, map: Vec<MapLayer>, ego: Pose2) -> Scene {
        crate::testing::SceneBuilder::new("t").map(map).frames(1, |_| ego, |_| agents.clone()).build()
    }

    fn car(id: u32, x: f64, y: f64, heading: f64, length: f32, width: f32) -> AgentState {
        AgentState {
            id: AgentId(id),
            class: AgentClass::Car,
            position: Point2::new(x, y),
            heading,
            length,
            width,
            speed: None,
        }
    }

    fn on_cells(grid: &Grid, ch: Channel) -> Vec<(usize, usize)> {
        let cols = grid.spec.cols;
        grid.channel(ch).iter().enumerate().filter(|(_, v)| **v > 0.0).map(|(i, _)| (i / cols, i % cols)).collect()
    }

    #[test]
    fn axis_aligned_box_fills_exactly_its_cells() {
        // Ego at the origin facing +x. A 4 m x 2 m car 10 m ahead, 3 m to the left, parallel.
        let s = scene_with(vec![car(1, 10.0, 3.0, 0.0, 4.0, 2.0)], vec![], Pose2::new(0.0, 0.0, 0.0));
        let g = Rasterizer::new(spec()).render(&s, 0, None);
        let cells = on_cells(&g, Channel::Vehicles);
        // forward 8..12 m -> cols 16..24; left 2..4 m -> rows 32-8=24 .. 32-4=28.
        let expected: Vec<(usize, usize)> = (24..28).flat_map(|r| (16..24).map(move |c| (r, c))).collect();
        assert_eq!(cells, expected);
        assert!(on_cells(&g, Channel::Target).is_empty());
    }

    #[test]
    fn rotated_box_follows_its_heading() {
        // Ego facing +y (north) at (5, 5). A car at (5, 15) heading west (pi): 10 m ahead of the
        // ego, across its path. Long side (5 m) must span rows, the short side (1 m) columns.
        let s = scene_with(
            vec![car(1, 5.0, 15.0, std::f64::consts::PI, 5.0, 1.0)],
            vec![],
            Pose2::new(5.0, 5.0, std::f64::consts::FRAC_PI_2),
        );
        let g = Rasterizer::new(spec()).render(&s, 0, None);
        let cells = on_cells(&g, Channel::Vehicles);
        let rows: std::collections::BTreeSet<_> = cells.iter().map(|c| c.0).collect();
        let cols: std::collections::BTreeSet<_> = cells.iter().map(|c| c.1).collect();
        assert_eq!(cols.into_iter().collect::<Vec<_>>(), vec![19, 20]); // forward 9.5..10.5
        assert_eq!(rows.into_iter().collect::<Vec<_>>(), (27..37).collect::<Vec<_>>()); // left -2.5..2.5
    }

    #[test]
    fn diagonal_box_marks_centre_and_corners_inside() {
        let s = scene_with(
            vec![car(1, 20.0, 0.0, std::f64::consts::FRAC_PI_4, 4.0, 2.0)],
            vec![],
            Pose2::new(0.0, 0.0, 0.0),
        );
        let g = Rasterizer::new(spec()).render(&s, 0, None);
        let spec = spec();
        let at = |f: f64, l: f64| {
            let (r, c) = spec.cell_of(Point2::new(f, l)).unwrap();
            g.at(Channel::Vehicles, r, c)
        };
        assert_eq!(at(20.0, 0.0), 1.0);
        assert_eq!(at(21.2, 1.2), 1.0); // 1.7 m along the 45-degree axis
        assert_eq!(at(21.6, -1.6), 0.0); // 2.26 m to the side: outside the 1 m half-width
        assert_eq!(at(18.0, 2.0), 0.0);
        // Area check: 8 m^2 = 32 cells of 0.25 m^2, within rasterisation error.
        let n = on_cells(&g, Channel::Vehicles).len();
        assert!((26..=38).contains(&n), "{n} cells");
    }

    #[test]
    fn target_is_a_gaussian_peaking_at_the_voi_and_vehicle_channel_excludes_it() {
        let s = scene_with(
            vec![car(1, 10.25, 0.25, 0.0, 4.0, 2.0), car(2, 20.0, -5.0, 0.0, 4.0, 2.0)],
            vec![],
            Pose2::new(0.0, 0.0, 0.0),
        );
        let r = Rasterizer::new(spec());
        let g = r.render(&s, 0, Some(AgentId(1)));
        let t = g.channel(Channel::Target);
        let (argmax, max) = t.iter().enumerate().fold((0, 0.0f32), |b, (i, v)| if *v > b.1 { (i, *v) } else { b });
        assert_eq!((argmax / 64, argmax % 64), (31, 20)); // the cell whose centre is (10.25, 0.25)
        assert!((max - 1.0).abs() < 1e-6);
        // One sigma (1 m = 2 cells) away the value is exp(-1/2).
        assert!((g.at(Channel::Target, 31, 22) - (-0.5f32).exp()).abs() < 1e-5);
        // Beyond 3 sigma: zero.
        assert_eq!(g.at(Channel::Target, 31, 27), 0.0);
        // The VoI is not in the vehicles channel, the other car is.
        assert_eq!(g.at(Channel::Vehicles, 31, 20), 0.0);
        assert_eq!(g.at(Channel::Vehicles, 42, 40), 1.0);
        let label = r.label(&s, 0, AgentId(1), &s.frames[0].ego).unwrap();
        assert_eq!(label, t.to_vec());
    }

    #[test]
    fn polygon_and_dashed_polyline_fill_their_channels() {
        let road = VectorLayer {
            channel: StaticChannel::Road,
            polygons: vec![Polygon {
                vertices: vec![
                    Point2::new(0.0, -3.0),
                    Point2::new(30.0, -3.0),
                    Point2::new(30.0, 3.0),
                    Point2::new(0.0, 3.0),
                ],
            }],
            polylines: vec![],
        };
        let lane = VectorLayer {
            channel: StaticChannel::Lane,
            polygons: vec![],
            polylines: vec![Polyline {
                points: vec![Point2::new(0.0, 0.0), Point2::new(30.0, 0.0)],
                width: 0.15,
                dash: Some((3.0, 3.0)),
            }],
        };
        let s = scene_with(vec![], vec![MapLayer::Vector(road), MapLayer::Vector(lane)], Pose2::new(0.0, 0.0, 0.0));
        let g = Rasterizer::new(spec()).render(&s, 0, None);
        // Road: rows 26..38 (left 3..-3), cols 0..60.
        let road = on_cells(&g, Channel::Road);
        assert_eq!(road.len(), 12 * 60);
        assert!(road.iter().all(|(r, c)| (26..38).contains(r) && *c < 60));
        // Dashes: on 0-3 m, off 3-6 m, ... -> columns 0..6 on, 6..12 off, 12..18 on.
        let lane_cols: std::collections::BTreeSet<_> = on_cells(&g, Channel::Lane).into_iter().map(|c| c.1).collect();
        assert!(lane_cols.contains(&2) && lane_cols.contains(&14));
        assert!(!lane_cols.contains(&9) && !lane_cols.contains(&21));
    }

    #[test]
    fn raster_layer_is_resampled_into_the_ego_frame() {
        use crate::scene::{ClassRaster, Georef};
        use std::sync::Arc;
        // A 100 x 100 map at 1 m per pixel, pixel (col, row) = (x, -y) (image rows grow south).
        // Class 1 (road) fills world x in [40, 60), class 3 (building) fills x >= 80.
        let mut data = vec![0u8; 100 * 100];
        for row in 0..100 {
            for col in 0..100 {
                data[row * 100 + col] = if (40..60).contains(&col) {
                    1
                } else if col >= 80 {
                    3
                } else {
                    0
                };
            }
        }
        let layer = RasterLayer {
            classes: Arc::new(ClassRaster { width: 100, height: 100, data }),
            class_channels: vec![(1, StaticChannel::Road), (3, StaticChannel::Obstacles)],
            georef: Georef::Fixed(Affine2 {
                linear: nalgebra::Matrix2::new(1.0, 0.0, 0.0, -1.0),
                translation: Vector2::zeros(),
            }),
            target_georefs: Default::default(),
            interpolation: Interpolation::Nearest,
        };
        // Ego at (30, -50) facing +x: the road is 10..30 m ahead, buildings from 50 m (off a 32 m grid).
        let s = scene_with(vec![], vec![MapLayer::Raster(layer)], Pose2::new(30.0, -50.0, 0.0));
        let g = Rasterizer::new(spec()).render(&s, 0, None);
        let cols: std::collections::BTreeSet<_> = on_cells(&g, Channel::Road).into_iter().map(|c| c.1).collect();
        // Nearest pixel: world x = 30 + (c + 0.5) * 0.5 rounds into [40, 60) for c in 19..=58... : cells
        // whose centre is within [39.5, 59.5).
        assert_eq!(*cols.first().unwrap(), 19);
        assert_eq!(*cols.last().unwrap(), 58);
        assert!(on_cells(&g, Channel::Obstacles).is_empty());
        // Turn the ego to face -x from (90, -50): buildings x >= 80 are behind, road 30..50 m ahead
        // is off the grid; from (75, -50) facing +x buildings start 5 m ahead.
        let s2 = Scene { frames: vec![Frame { time: 0.0, ego: Pose2::new(75.0, -50.0, 0.0), agents: vec![] }], ..s };
        let g2 = Rasterizer::new(spec()).render(&s2, 0, None);
        let ob_cols: std::collections::BTreeSet<_> =
            on_cells(&g2, Channel::Obstacles).into_iter().map(|c| c.1).collect();
        // Centre 75.25 + 0.5 c rounds into [80, 100): c in 9..=48 (pixel 99 is the map's last).
        assert_eq!(*ob_cols.first().unwrap(), 9);
        assert_eq!(*ob_cols.last().unwrap(), 48);
        assert_eq!(on_cells(&g2, Channel::Obstacles).len(), 64 * 40);
        assert!(on_cells(&g2, Channel::Road).is_empty());
    }

    #[test]
    fn bilinear_sampling_blends_class_indicators_at_an_edge() {
        use crate::scene::{ClassRaster, Georef};
        use std::sync::Arc;
        // 1 m pixels, pixel (col, row) = (x, -y); road (class 1) for x >= 10. A 0.5 m grid
        // samples pixel centres and midpoints between them: the cell whose centre falls half-way
        // between pixel 9 (off-road) and pixel 10 (road) gets 0.5.
        let mut data = vec![0u8; 40 * 40];
        for row in 0..40 {
            for col in 10..40 {
                data[row * 40 + col] = 1;
            }
        }
        let layer = |interpolation| {
            MapLayer::Raster(RasterLayer {
                classes: Arc::new(ClassRaster { width: 40, height: 40, data: data.clone() }),
                class_channels: vec![(1, StaticChannel::Road)],
                georef: Georef::Fixed(Affine2 {
                    linear: nalgebra::Matrix2::new(1.0, 0.0, 0.0, -1.0),
                    translation: Vector2::zeros(),
                }),
                target_georefs: Default::default(),
                interpolation,
            })
        };
        // Ego at (0.25, -20) facing +x: cell c has its centre at x = 0.5 + 0.5 c.
        let spec = GridSpec::square(32, 0.5);
        let at = |interp| {
            let s = scene_with(vec![], vec![layer(interp)], Pose2::new(0.25, -20.0, 0.0));
            let g = Rasterizer::new(spec).render(&s, 0, None);
            (g.at(Channel::Road, 16, 18), g.at(Channel::Road, 16, 19), g.at(Channel::Road, 16, 17))
        };
        // c = 18: x = 9.5, half-way between pixels 9 and 10; c = 19: x = 10 (road); c = 17: x = 9.
        let (mid, road, off) = at(Interpolation::Bilinear);
        assert!((mid - 0.5).abs() < 1e-6 && (road - 1.0).abs() < 1e-6 && off == 0.0, "{mid} {road} {off}");
        // Nearest takes one pixel: x = 9.5 rounds to pixel 10 (road), x = 9 stays off-road.
        assert_eq!(at(Interpolation::Nearest), (1.0, 1.0, 0.0));
    }

    #[test]
    fn mirrored_scene_renders_as_row_flipped_grid() {
        let road = VectorLayer {
            channel: StaticChannel::Road,
            polygons: vec![Polygon {
                vertices: vec![Point2::new(2.0, 1.0), Point2::new(25.0, 4.0), Point2::new(12.0, 9.0)],
            }],
            polylines: vec![],
        };
        let s = scene_with(
            vec![car(1, 12.0, 4.0, 0.3, 4.0, 2.0), car(2, 20.0, 6.0, -0.7, 4.5, 1.8)],
            vec![MapLayer::Vector(road)],
            Pose2::new(1.0, 2.0, 0.2),
        );
        let m = s.mirrored();
        assert_eq!(m.handedness, Handedness::Left);
        let r = Rasterizer::new(spec());
        let a = r.render(&s, 0, Some(AgentId(1)));
        let b = r.render(&m, 0, Some(AgentId(1)));
        // Equal up to cells whose centre lies exactly on an edge (none here) and float noise in the Gaussian.
        let flipped = a.flipped_rows();
        let diff = flipped.data.iter().zip(&b.data).filter(|(x, y)| (*x - *y).abs() > 1e-4).count();
        assert_eq!(diff, 0);
        // Mirroring twice is the identity.
        let back = m.mirrored();
        for (x, y) in back.frames[0].agents.iter().zip(&s.frames[0].agents) {
            assert!((x.position - y.position).norm() < 1e-12);
            assert!(crate::geometry::wrap_angle(x.heading - y.heading).abs() < 1e-12);
        }
        assert_eq!(back.handedness, Handedness::Right);
    }
}
