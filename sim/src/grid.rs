//! Grid specification and multi-channel grids.
//!
//! # The grid convention (used by every module)
//!
//! A grid of `rows x cols` cells of `resolution` metres is attached to a viewpoint pose (the
//! ego pose of a frame, unless said otherwise). The viewpoint sits at the **middle of the left
//! edge** and faces **+column**; the viewpoint's **left is towards row 0**. In local
//! `(forward, left)` metres:
//!
//! ```text
//! column = forward / resolution          row = rows / 2 - left / resolution
//! ```
//!
//! so cell `(r, c)` covers `forward ∈ [c, c+1) * res` and `left ∈ (rows/2 - r - 1, rows/2 - r] * res`,
//! and its centre is at `((c + 0.5) * res, (rows/2 - r - 0.5) * res)`. The default 512 x 512 at
//! 0.25 m sees 128 m ahead and 64 m to each side; the network input is 256 x 256 at 0.5 m over
//! the same area. Seen as an image (row 0 on top) this is an unmirrored top view with the ego
//! driving to the right.

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

/// Rows, columns and cell size of a grid.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridSpec {
    /// Number of rows (across the viewpoint's lateral axis).
    pub rows: usize,
    /// Number of columns (along the viewpoint's forward axis).
    pub cols: usize,
    /// Cell edge in metres.
    pub resolution: f64,
}

impl GridSpec {
    /// The paper's stored grid: 512 x 512 at 0.25 m.
    pub const PAPER: GridSpec = GridSpec { rows: 512, cols: 512, resolution: 0.25 };
    /// The paper's network input: 256 x 256 at 0.5 m (same area as [`GridSpec::PAPER`]).
    pub const NETWORK: GridSpec = GridSpec { rows: 256, cols: 256, resolution: 0.5 };

    /// A square grid of `size x size` cells.
    pub fn square(size: usize, resolution: f64) -> Self {
        Self { rows: size, cols: size, resolution }
    }

    /// The largest side a user-chosen grid may have: 8192 x 8192 cells of five f32 channels
    /// are 1.3 GB, and a mistyped size (100000: 200 GB) must be an error, not an abort.
    pub const MAX_SIDE: usize = 8192;

    /// [`GridSpec::square`] for sizes and resolutions given by a user: 1 to
    /// [`GridSpec::MAX_SIDE`] cells per side, a finite positive cell edge.
    pub fn checked_square(size: usize, resolution: f64) -> Result<Self, String> {
        if !(1..=Self::MAX_SIDE).contains(&size) {
            return Err(format!("a grid of {size} cells per side: it must be 1 to {} cells", Self::MAX_SIDE));
        }
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(format!("a cell edge of {resolution} m: it must be a positive number of metres"));
        }
        Ok(Self::square(size, resolution))
    }

    /// How far the grid reaches ahead of its view, metres (its columns times the cell size).
    pub fn forward_extent_m(&self) -> f64 {
        self.cols as f64 * self.resolution
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.rows * self.cols
    }

    /// Continuous `(col, row)` coordinates of a local `(forward, left)` point; cell `(r, c)`
    /// spans `[c, c+1) x [r, r+1)`.
    pub fn local_to_cell_coords(&self, local: Point2<f64>) -> (f64, f64) {
        (local.x / self.resolution, self.rows as f64 / 2.0 - local.y / self.resolution)
    }

    /// The cell `(row, col)` containing a local point, or `None` outside the grid.
    pub fn cell_of(&self, local: Point2<f64>) -> Option<(usize, usize)> {
        let (u, v) = self.local_to_cell_coords(local);
        let (c, r) = (u.floor(), v.floor());
        if c < 0.0 || r < 0.0 || c >= self.cols as f64 || r >= self.rows as f64 {
            return None;
        }
        Some((r as usize, c as usize))
    }

    /// Local `(forward, left)` coordinates of the centre of cell `(row, col)`.
    pub fn cell_centre(&self, row: usize, col: usize) -> Point2<f64> {
        self.cell_coords_to_local(col as f64 + 0.5, row as f64 + 0.5)
    }

    /// The grid convention as one affine map: continuous cell coordinates `(col, row)` to local
    /// metres `(forward, left)` (column 0 at the ego, row 0 at its far left). The rasteriser
    /// walks it across a raster layer's georeference.
    pub fn cell_to_local(&self) -> crate::Affine2 {
        crate::Affine2 {
            linear: nalgebra::Matrix2::new(self.resolution, 0.0, 0.0, -self.resolution),
            translation: nalgebra::Vector2::new(0.0, self.rows as f64 / 2.0 * self.resolution),
        }
    }

    /// Local point at continuous cell coordinates `(col, row)`.
    pub fn cell_coords_to_local(&self, col: f64, row: f64) -> Point2<f64> {
        Point2::new(col * self.resolution, (self.rows as f64 / 2.0 - row) * self.resolution)
    }
}

/// The five channels of a BEV grid, in storage order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Channel {
    /// The vehicle of interest (a Gaussian around its centre).
    Target = 0,
    /// Every other vehicle (oriented footprints).
    Vehicles = 1,
    /// Road surface.
    Road = 2,
    /// Lane markings.
    Lane = 3,
    /// Obstacles.
    Obstacles = 4,
}

impl Channel {
    /// All channels in storage order.
    pub const ALL: [Channel; 5] =
        [Channel::Target, Channel::Vehicles, Channel::Road, Channel::Lane, Channel::Obstacles];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Channel::Target => "target",
            Channel::Vehicles => "vehicles",
            Channel::Road => "road",
            Channel::Lane => "lane",
            Channel::Obstacles => "obstacles",
        }
    }
}

/// A five-channel grid, channel-major (`[channel][row][col]`), values in `[0, 1]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    /// Its shape.
    pub spec: GridSpec,
    /// `5 * rows * cols` values.
    pub data: Vec<f32>,
}

impl Grid {
    /// An all-zero grid.
    pub fn zeros(spec: GridSpec) -> Self {
        Self { spec, data: vec![0.0; Channel::ALL.len() * spec.cells()] }
    }

    /// One channel's cells, row-major.
    pub fn channel(&self, c: Channel) -> &[f32] {
        let n = self.spec.cells();
        &self.data[c as usize * n..(c as usize + 1) * n]
    }

    /// One channel's cells, mutable.
    pub fn channel_mut(&mut self, c: Channel) -> &mut [f32] {
        let n = self.spec.cells();
        &mut self.data[c as usize * n..(c as usize + 1) * n]
    }

    /// The value of channel `c` at `(row, col)`.
    pub fn at(&self, c: Channel, row: usize, col: usize) -> f32 {
        self.channel(c)[row * self.spec.cols + col]
    }

    /// Sets every cell to zero, keeping the allocation.
    pub fn clear(&mut self) {
        self.data.fill(0.0);
    }

    /// The grid mirrored across the viewpoint's forward axis (rows reversed).
    pub fn flipped_rows(&self) -> Grid {
        let (rows, cols) = (self.spec.rows, self.spec.cols);
        let mut out = Grid::zeros(self.spec);
        for c in 0..Channel::ALL.len() {
            for r in 0..rows {
                let src = (c * rows + r) * cols;
                let dst = (c * rows + rows - 1 - r) * cols;
                out.data[dst..dst + cols].copy_from_slice(&self.data[src..src + cols]);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn user_grids_are_bounded_and_their_cells_positive() {
        assert_eq!(GridSpec::checked_square(512, 0.25), Ok(GridSpec::PAPER));
        for (size, res) in [(0, 0.25), (100_000, 0.25), (64, 0.0), (64, -1.0), (64, f64::NAN)] {
            assert!(GridSpec::checked_square(size, res).is_err(), "{size} {res}");
        }
    }

    #[test]
    fn ego_sits_at_middle_of_left_edge() {
        let s = GridSpec::PAPER;
        // Just ahead and just left of the ego: column 0, the row above the middle.
        assert_eq!(s.cell_of(Point2::new(0.1, 0.1)), Some((255, 0)));
        assert_eq!(s.cell_of(Point2::new(0.1, -0.1)), Some((256, 0)));
        // 10 m ahead, 5 m left: col 40, row 256 - 20 = 236.
        assert_eq!(s.cell_of(Point2::new(10.1, 5.1)), Some((235, 40)));
        assert_eq!(s.cell_of(Point2::new(-0.1, 0.0)), None);
        assert_eq!(s.cell_of(Point2::new(128.0, 0.0)), None);
        assert_eq!(s.cell_of(Point2::new(50.0, 64.0)), Some((0, 200)));
        assert_eq!(s.cell_of(Point2::new(50.0, 64.01)), None);
        let c = s.cell_centre(235, 40);
        assert!((c.x - 10.125).abs() < 1e-12 && (c.y - 5.125).abs() < 1e-12);
    }

    #[test]
    fn network_grid_covers_the_same_area() {
        let (a, b) = (GridSpec::PAPER, GridSpec::NETWORK);
        assert_eq!(a.cols as f64 * a.resolution, b.cols as f64 * b.resolution);
        assert_eq!(b.cell_of(Point2::new(10.1, 5.1)), Some((117, 20)));
    }
}
