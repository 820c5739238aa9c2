//! Pictures of grids for people: channels coloured as in the paper's figures.

use std::path::Path;

use image::{Rgb, RgbImage};

use crate::grid::{Channel, Grid};

/// Colour of each channel, painted in this order over a black background (later ones on top).
pub const PALETTE: [(Channel, [u8; 3]); 5] = [
    (Channel::Road, [0, 150, 160]),       // cyan-teal road
    (Channel::Obstacles, [190, 40, 190]), // magenta obstacles
    (Channel::Lane, [150, 150, 150]),     // grey lane markings
    (Channel::Vehicles, [60, 110, 255]),  // blue other vehicles
    (Channel::Target, [255, 170, 0]),     // orange vehicle of interest
];

/// Paints a grid as an RGB image, one pixel per cell (row 0 on top, ego at the left middle).
/// Each channel's value is its opacity over what lies below.
pub fn to_rgb(grid: &Grid) -> RgbImage {
    let (rows, cols) = (grid.spec.rows, grid.spec.cols);
    let mut img = RgbImage::new(cols as u32, rows as u32);
    for (ch, colour) in PALETTE {
        let values = grid.channel(ch);
        for (i, v) in values.iter().enumerate() {
            let a = v.clamp(0.0, 1.0);
            if a > 0.0 {
                let px = img.get_pixel_mut((i % cols) as u32, (i / cols) as u32);
                for (channel, target) in px.0.iter_mut().zip(colour) {
                    *channel = (*channel as f32 * (1.0 - a) + target as f32 * a).round() as u8;
                }
            }
        }
    }
    // Mark the ego: a small white triangle at the middle of the left edge pointing right.
    let mid = rows as i64 / 2;
    for d in 0..(rows as i64 / 64).max(2) {
        for r in (mid - d)..(mid + d) {
            let c = (rows as i64 / 64).max(2) - d;
            if r >= 0 && (r as usize) < rows && (c as usize) < cols {
                img.put_pixel(c as u32, r as u32, Rgb([255, 255, 255]));
            }
        }
    }
    img
}

/// Writes `img` as PNG to `path` atomically (temporary name, then rename).
pub fn save_png(img: &RgbImage, path: &Path) -> std::io::Result<()> {
    let tmp = path.with_extension("png.tmp");
    img.save_with_format(&tmp, image::ImageFormat::Png).map_err(std::io::Error::other)?;
    std::fs::rename(&tmp, path)
}
