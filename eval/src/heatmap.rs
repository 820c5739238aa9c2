//! Likelihood maps over a grid, and how positions are decoded from them.

use nalgebra::Point2;

use infer_sim::{GridSpec, Pose2};

/// A single-channel map over a grid attached to a viewpoint (the grid convention of
/// `infer_sim::grid`), such as a network's output or a Bayes filter's belief.
#[derive(Clone, Debug, PartialEq)]
pub struct Heatmap {
    /// Grid shape.
    pub spec: GridSpec,
    /// The pose the grid is attached to (world frame).
    pub view: Pose2,
    /// `rows * cols` values, row-major.
    pub data: Vec<f32>,
}

impl Heatmap {
    /// World position of the centre of cell `index` (row-major).
    pub fn cell_world(&self, index: usize) -> Point2<f64> {
        self.view.to_world(self.spec.cell_centre(index / self.spec.cols, index % self.spec.cols))
    }

    /// Bilinear resampling by an integer factor with half-pixel centres (PyTorch's
    /// `interpolate(mode="bilinear", align_corners=False)`), as the paper upsamples the
    /// network's map to 512 x 512 before taking its argmax. The covered area is unchanged.
    pub fn upsampled(&self, factor: usize) -> Heatmap {
        if factor <= 1 {
            return self.clone();
        }
        let (rows, cols) = (self.spec.rows, self.spec.cols);
        let spec =
            GridSpec { rows: rows * factor, cols: cols * factor, resolution: self.spec.resolution / factor as f64 };
        let f = factor as f64;
        // Source coordinate and blend weight for each output index along one axis.
        let axis = |n: usize, out: usize| -> Vec<(usize, usize, f32)> {
            (0..out)
                .map(|i| {
                    let s = ((i as f64 + 0.5) / f - 0.5).max(0.0);
                    let i0 = (s.floor() as usize).min(n - 1);
                    let i1 = (i0 + 1).min(n - 1);
                    (i0, i1, (s - i0 as f64) as f32)
                })
                .collect()
        };
        let (ax_r, ax_c) = (axis(rows, spec.rows), axis(cols, spec.cols));
        let mut data = vec![0.0f32; spec.cells()];
        for (r, &(r0, r1, wr)) in ax_r.iter().enumerate() {
            let (a, b) = (&self.data[r0 * cols..(r0 + 1) * cols], &self.data[r1 * cols..(r1 + 1) * cols]);
            let row = &mut data[r * spec.cols..(r + 1) * spec.cols];
            for (c, &(c0, c1, wc)) in ax_c.iter().enumerate() {
                let top = a[c0] * (1.0 - wc) + a[c1] * wc;
                let bottom = b[c0] * (1.0 - wc) + b[c1] * wc;
                row[c] = top * (1.0 - wr) + bottom * wr;
            }
        }
        Heatmap { spec, view: self.view, data }
    }

    /// Indices of the `k` largest cells, largest first; ties go to the lower index (the cell
    /// nearer row 0, then column 0), so decoding is deterministic. Fewer when the map is smaller.
    pub fn top_k(&self, k: usize) -> Vec<usize> {
        let mut idx: Vec<usize> = (0..self.data.len()).collect();
        let cmp = |a: &usize, b: &usize| self.data[*b].total_cmp(&self.data[*a]).then(a.cmp(b));
        let k = k.min(idx.len());
        if k == 0 {
            return Vec::new();
        }
        if k < idx.len() {
            idx.select_nth_unstable_by(k - 1, cmp);
            idx.truncate(k);
        }
        idx.sort_by(cmp);
        idx
    }

    /// The cell with the largest value (ties: lowest index).
    pub fn argmax(&self) -> usize {
        self.top_k(1)[0]
    }

    /// The map read as logits, as probabilities (a spatial softmax): for peak finding and display.
    pub fn softmax(&self) -> Heatmap {
        let max = self.data.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut data: Vec<f32> = self.data.iter().map(|v| (v - max).exp()).collect();
        let sum: f32 = data.iter().sum();
        data.iter_mut().for_each(|v| *v /= sum);
        Heatmap { spec: self.spec, view: self.view, data }
    }

    /// Expected world position under the map's spatial softmax, the map read as logits (the
    /// "soft-argmax": differentiable, so a network can be trained on its distance to the truth).
    pub fn softmax_mean_world(&self) -> Point2<f64> {
        let max = self.data.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
        let (mut sum, mut u, mut v) = (0.0, 0.0, 0.0);
        for (i, x) in self.data.iter().enumerate() {
            let w = (*x as f64 - max).exp();
            sum += w;
            u += w * ((i % self.spec.cols) as f64 + 0.5);
            v += w * ((i / self.spec.cols) as f64 + 0.5);
        }
        self.view.to_world(self.spec.cell_coords_to_local(u / sum, v / sum))
    }

    /// World position of cell `index` refined below the cell size: a parabola through the
    /// cell and its two neighbours along each axis puts the peak between cell centres (offset
    /// clamped to half a cell; edges and flat neighbourhoods keep the centre).
    pub fn refined_world(&self, index: usize) -> Point2<f64> {
        let (rows, cols) = (self.spec.rows, self.spec.cols);
        let (r, c) = (index / cols, index % cols);
        let v = |r: usize, c: usize| self.data[r * cols + c] as f64;
        let offset = |l: f64, m: f64, h: f64| {
            let curv = l - 2.0 * m + h;
            if curv < -1e-12 { (0.5 * (l - h) / curv).clamp(-0.5, 0.5) } else { 0.0 }
        };
        let du = if c > 0 && c + 1 < cols { offset(v(r, c - 1), v(r, c), v(r, c + 1)) } else { 0.0 };
        let dv = if r > 0 && r + 1 < rows { offset(v(r - 1, c), v(r, c), v(r + 1, c)) } else { 0.0 };
        self.view.to_world(self.spec.cell_coords_to_local(c as f64 + 0.5 + du, r as f64 + 0.5 + dv))
    }

    /// Up to `k` local maxima, strongest first, each at least `radius` metres from every
    /// stronger one kept (greedy non-maximum suppression). World positions, refined below the
    /// cell size ([`Heatmap::refined_world`]).
    pub fn peaks(&self, k: usize, radius: f64) -> Vec<Point2<f64>> {
        let mut order: Vec<usize> = (0..self.data.len()).filter(|i| self.data[*i] > 0.0).collect();
        order.sort_by(|a, b| self.data[*b].total_cmp(&self.data[*a]).then(a.cmp(b)));
        let mut kept: Vec<Point2<f64>> = Vec::new();
        for i in order {
            if kept.len() == k {
                break;
            }
            let p = self.refined_world(i);
            if kept.iter().all(|q| (p - q).norm() >= radius) {
                kept.push(p);
            }
        }
        if kept.is_empty() && k > 0 && !self.data.is_empty() {
            kept.push(self.refined_world(self.argmax()));
        }
        kept
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(rows: usize, cols: usize, values: &[(usize, f32)]) -> Heatmap {
        let mut data = vec![0.0; rows * cols];
        for (i, v) in values {
            data[*i] = *v;
        }
        Heatmap { spec: GridSpec { rows, cols, resolution: 0.5 }, view: Pose2::new(0.0, 0.0, 0.0), data }
    }

    #[test]
    fn top_k_ranks_and_breaks_ties_by_index() {
        let h = map(4, 4, &[(5, 0.7), (9, 0.9), (2, 0.7), (14, 0.1)]);
        assert_eq!(h.top_k(3), vec![9, 2, 5]);
        assert_eq!(h.argmax(), 9);
        // K larger than the map: every cell, ranked.
        assert_eq!(h.top_k(100).len(), 16);
        assert_eq!(h.top_k(0), Vec::<usize>::new());
        let flat = map(2, 2, &[]);
        assert_eq!(flat.argmax(), 0);
    }

    #[test]
    fn upsampling_matches_pytorch_half_pixel_bilinear() {
        // Row [0, 1] upsampled x2 with align_corners=False: [0, 0.25, 0.75, 1].
        let h = Heatmap {
            spec: GridSpec { rows: 1, cols: 2, resolution: 0.5 },
            view: Pose2::new(0.0, 0.0, 0.0),
            data: vec![0.0, 1.0],
        };
        let u = h.upsampled(2);
        assert_eq!(u.spec, GridSpec { rows: 2, cols: 4, resolution: 0.25 });
        assert_eq!(&u.data[..4], &[0.0, 0.25, 0.75, 1.0]);
        assert_eq!(&u.data[4..], &[0.0, 0.25, 0.75, 1.0]);
        // The same world point stays under the peak.
        let p = map(8, 8, &[(3 * 8 + 5, 1.0)]);
        let up = p.upsampled(2);
        assert!((p.cell_world(p.argmax()) - up.cell_world(up.argmax())).norm() <= 0.25 * 2f64.sqrt() / 2.0 + 1e-9);
    }

    #[test]
    fn refinement_finds_a_gaussian_between_cell_centres() {
        // A Gaussian centred at column 4.8, row 2.3 (continuous cell coordinates).
        let mut h = map(6, 10, &[]);
        for r in 0..6 {
            for c in 0..10 {
                let (du, dv) = (c as f64 + 0.5 - 4.8, r as f64 + 0.5 - 2.3);
                h.data[r * 10 + c] = (-(du * du + dv * dv) / 2.0).exp() as f32;
            }
        }
        let truth = h.view.to_world(h.spec.cell_coords_to_local(4.8, 2.3));
        let coarse = (h.cell_world(h.argmax()) - truth).norm();
        let fine = (h.refined_world(h.argmax()) - truth).norm();
        assert!(fine < 0.1 * h.spec.resolution && fine < coarse, "{fine} vs {coarse}");
    }

    #[test]
    fn the_soft_argmax_of_gaussian_logits_is_their_centre() {
        // Logits of a Gaussian centred at column 6.3, row 4.6 of a 12 x 14 grid, in a turned view.
        let mut h = map(12, 14, &[]);
        h.view = Pose2::new(3.0, -2.0, 0.7);
        for r in 0..12 {
            for c in 0..14 {
                let (du, dv) = (c as f64 + 0.5 - 6.3, r as f64 + 0.5 - 4.6);
                h.data[r * 14 + c] = (-(du * du + dv * dv) / 2.0) as f32 + 40.0;
            }
        }
        let truth = h.view.to_world(h.spec.cell_coords_to_local(6.3, 4.6));
        assert!((h.softmax_mean_world() - truth).norm() < 1e-3, "{} vs {truth}", h.softmax_mean_world());
        // Two equal modes: the mean lies half way.
        let two = map(1, 10, &[(2, 30.0), (6, 30.0)]);
        let mid = two.view.to_world(two.spec.cell_coords_to_local(4.5, 0.5));
        assert!((two.softmax_mean_world() - mid).norm() < 1e-9);
    }

    #[test]
    fn peaks_suppress_neighbours() {
        let h = map(1, 10, &[(2, 1.0), (3, 0.9), (7, 0.5)]);
        let p = h.peaks(3, 1.0);
        assert_eq!(p.len(), 2); // cell 3 is 0.5 m from cell 2
        // Cell 2 (centre 1.25 m) leans towards its strong neighbour; cell 7 (3.75 m) is isolated.
        let lean = 0.5 * 0.9 / (0.9 - 2.0) * -0.5; // parabola offset in cells, times 0.5 m
        assert!((p[0].x - (1.25 + lean)).abs() < 1e-6, "{p:?}");
        assert!((p[1].x - 3.75).abs() < 1e-12);
    }
}
