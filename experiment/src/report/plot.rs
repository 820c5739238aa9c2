//! The plots' common parts, for the report and the diagnosis pages: the embedded font, one
//! palette, PNG rendering, titled x/y charts with their legends.

use std::path::Path;

use anyhow::Context;
use plotters::prelude::*;

/// DejaVu Sans (assets/, with its licence), so plots look the same on every machine.
const EMBEDDED_FONT: &[u8] = include_bytes!("../../../assets/DejaVuSans.ttf");

/// Makes `font` (or the embedded DejaVu Sans) the plots' "sans-serif".
pub fn register_font(font: Option<&Path>) -> anyhow::Result<()> {
    let bytes: &'static [u8] = match font {
        None => EMBEDDED_FONT,
        Some(f) => {
            let b = std::fs::read(f).with_context(|| format!("reading the font {}", f.display()))?;
            Box::leak(b.into_boxed_slice())
        }
    };
    let name = font.map_or("the embedded DejaVu Sans".to_string(), |f| f.display().to_string());
    plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
        .map_err(|_| anyhow::anyhow!("{name}: not a TrueType font"))
}

/// A plot's default width in pixels.
pub const W: u32 = 760;
/// A plot's default height in pixels.
pub const H: u32 = 440;
/// Tableau's ten; series past the tenth repeat a colour with a dashed line (and legend sample).
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Series `i` as a line with a legend entry: solid in its palette colour, dashed (legend sample
/// too) once the palette has been used up.
pub fn add_line<'a, 'b: 'a>(
    chart: &mut Chart<'a, 'b>,
    i: usize,
    name: String,
    pts: Vec<(f64, f64)>,
) -> anyhow::Result<RGBColor> {
    let color = PALETTE[i % PALETTE.len()];
    let style = color.stroke_width(2);
    if i < PALETTE.len() {
        chart
            .draw_series(LineSeries::new(pts, style))
            .map_err(plot_err)?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
    } else {
        chart.draw_series(DashedLineSeries::new(pts, 6, 4, style)).map_err(plot_err)?.label(name).legend(
            move |(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(0, 0), (6, 0)], style)
                    + PathElement::new(vec![(10, 0), (16, 0)], style)
            },
        );
    }
    Ok(color)
}

/// Renders into an RGB buffer with plotters and writes it as PNG.
pub fn save(
    path: &Path,
    draw: impl FnOnce(&DrawingArea<BitMapBackend, plotters::coord::Shift>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    save_sized(path, (W, H), draw)
}

/// [`save`] at another size, pixels.
pub fn save_sized(
    path: &Path,
    (w, h): (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend, plotters::coord::Shift>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
        draw(&root)?;
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).expect("buffer of the right size");
    infer_sim::render::save_png(&img, path).with_context(|| format!("writing {}", path.display()))
}

/// A chart with metre-valued axes on a bitmap.
pub type Chart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// A plotting error as an `anyhow` error.
pub fn plot_err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

/// A titled x/y chart with a mesh and axis descriptions.
pub fn xy_chart<'a, 'b>(
    root: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    title: &str,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
    x_desc: &str,
    y_desc: &str,
) -> anyhow::Result<Chart<'a, 'b>> {
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(x, y)
        .map_err(plot_err)?;
    chart.configure_mesh().x_desc(x_desc).y_desc(y_desc).draw().map_err(plot_err)?;
    Ok(chart)
}

/// The legend, boxed, at `position`.
pub fn draw_legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>, position: SeriesLabelPosition) -> anyhow::Result<()> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(plot_err)
}
