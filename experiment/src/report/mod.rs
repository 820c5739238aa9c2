//! `infer report`'s page as a library: one sweep's results (its plots, trajectory figures and
//! rolled-out maps, standings, verdicts and cells) with the committed benchmark first and further
//! sweeps as experiment sections below, written as `index.html` and its PNGs. The diagnosis
//! page's strips and the plots' common parts live beside it.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use plotters::prelude::*;

pub mod plot;
pub mod strips;

use crate::sweep::{Cell, CellResult, SweepResults};
use crate::{EvalRequest, ModelSpec};
use plot::{PALETTE, add_line, draw_legend, plot_err, register_font, save, save_sized, xy_chart};

/// `text` written to `path` through a temporary file.
fn write_atomic(path: &Path, text: &str) -> anyhow::Result<()> {
    Ok(infer_sim::synth::shard::write_atomic(path, text.as_bytes())?)
}

/// Writes the report of `results` (the first the page's own sweep, the others experiment
/// sections) into `out`, the benchmark's results first when given, the plots' text in `font`
/// (default: the built-in DejaVu Sans).
pub fn write(results: &[PathBuf], out: &Path, benchmark: Option<&Path>, font: Option<&Path>) -> anyhow::Result<()> {
    let mut all = Vec::new();
    for path in results {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let mut results: SweepResults = serde_json::from_str(&text)
            .with_context(|| format!("{}: not the results.json of `infer sweep`", path.display()))?;
        if results.standings.is_empty() {
            // Written before standings were recorded: ranked here from the cells.
            let (n, seed) = results.meta.as_ref().map_or((1000, 0), |m| (m.bootstrap, m.bootstrap_seed));
            results.standings = crate::verdicts::standings(&results.cells, n, seed);
        }
        all.push(results);
    }
    register_font(font)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;

    let results = &all[0];
    let mut sections = plots(results, "", out, true)?;
    sections.extend(trajectory_figures(results, out)?);
    let mut experiments = Vec::new();
    for (j, r) in all.iter().enumerate().skip(1) {
        experiments.push((r, plots(r, &format!("x{j}_"), out, false)?));
    }
    let benchmark = match benchmark {
        None => String::new(),
        Some(path) => crate::benchmark::BenchmarkResults::read(path)?.to_html(),
    };
    let html = page(results, &benchmark, &sections, &experiments);
    let index = out.join("index.html");
    write_atomic(&index, &html)?;
    Ok(())
}

/// The plots of one sweep, files named with `prefix`: ADE versus horizon per test set, with
/// `detail` the per-step curve and histogram too, then the transfer matrix.
fn plots(results: &SweepResults, prefix: &str, out: &Path, detail: bool) -> anyhow::Result<Vec<(String, String)>> {
    let mut sections = Vec::new();
    let mut test_sets: Vec<&str> = Vec::new();
    // One colour per model on every plot of the sweep: its place in the sweep's model order.
    let mut models: Vec<&str> = Vec::new();
    for c in &results.cells {
        if !test_sets.contains(&c.cell.test_set.as_str()) {
            test_sets.push(&c.cell.test_set);
        }
        if !models.contains(&c.cell.model.as_str()) {
            models.push(&c.cell.model);
        }
    }
    let colour = ModelColours(models);
    for (i, t) in test_sets.iter().enumerate() {
        // The sweep's own plots take the cells with all channels (the per-step curve reads one
        // setting); an experiment's ADE plot has a panel per channel set it blanked too.
        let cells: Vec<&CellResult> =
            results.cells.iter().filter(|c| c.cell.test_set == *t && (!detail || c.cell.channels == "all")).collect();
        let file = format!("{prefix}ade_{i}.png");
        ade_plot(&cells, &colour, &format!("ADE vs horizon on {t}"), &out.join(&file))?;
        sections.push((format!("ADE versus horizon: {t}"), file));
        if detail {
            let file = format!("{prefix}per_step_{i}.png");
            let setting = step_curve_plot(&cells, &colour, t, &out.join(&file))?;
            sections.push((format!("Per-step error: {t} ({setting})"), file));
            let file = format!("{prefix}errors_{i}.png");
            histogram_plot(&cells, &colour, &format!("Per-step error on {t} (all horizons)"), &out.join(&file))?;
            sections.push((format!("Per-step error histogram: {t}"), file));
        }
    }
    let file = format!("{prefix}transfer_matrix.png");
    matrix_plot(results, &out.join(&file))?;
    sections.push(("Transfer matrix".into(), file));
    Ok(sections)
}

/// The models of a sweep in order: a model's index is its colour on every plot.
struct ModelColours<'a>(Vec<&'a str>);

impl ModelColours<'_> {
    /// The palette index of `model`.
    fn of(&self, model: &str) -> usize {
        self.0.iter().position(|m| *m == model).unwrap_or(self.0.len())
    }
}

/// Series label of a cell within one test set.
fn label(c: &CellResult) -> String {
    let mut s = c.cell.model.clone();
    for part in [&c.cell.handedness, &c.cell.frame_rate, &c.cell.inputs] {
        if part != "as is" && part != "labels" {
            s += &format!(" {part}");
        }
    }
    s
}

/// What a cell was scored under besides its model: its facet of the ADE plot.
fn facet(c: &CellResult) -> String {
    let parts: Vec<&str> = [&c.cell.handedness, &c.cell.frame_rate, &c.cell.channels, &c.cell.inputs]
        .into_iter()
        .map(String::as_str)
        .filter(|p| !matches!(*p, "as is" | "labels" | "all"))
        .collect();
    if parts.is_empty() { "as recorded".into() } else { parts.join(", ") }
}

/// ADE versus horizon, one panel per setting (handedness, rate, channels, inputs), one colour
/// per model across all panels (dashed after the palette's ten), with the 95% intervals.
fn ade_plot(cells: &[&CellResult], colour: &ModelColours, title: &str, path: &Path) -> anyhow::Result<()> {
    let mut facets: Vec<String> = Vec::new();
    let mut models: Vec<&str> = Vec::new();
    for c in cells {
        let f = facet(c);
        if !facets.contains(&f) {
            facets.push(f);
        }
        if !models.contains(&c.cell.model.as_str()) {
            models.push(&c.cell.model);
        }
    }
    let ymax =
        cells.iter().flat_map(|c| c.horizons.iter().filter(|h| h.n > 0).map(|h| h.ci.1.max(h.ade))).fold(0.5, f64::max)
            * 1.1;
    let xmax = cells.iter().flat_map(|c| c.horizons.iter().map(|h| h.horizon_s)).fold(1.0, f64::max) + 0.5;
    let cols = facets.len().clamp(1, 2);
    let rows = facets.len().div_ceil(cols).max(1);
    let (pw, ph) = (620u32, 400u32);
    save_sized(path, (pw * cols as u32, ph * rows as u32 + 36), |root| {
        let (top, body) = root.split_vertically(36);
        top.titled(title, ("sans-serif", 22)).map_err(plot_err)?;
        let panels = body.split_evenly((rows, cols));
        for (f, panel) in facets.iter().zip(&panels) {
            let mut chart = xy_chart(panel, f, 0.0..xmax, 0.0..ymax, "horizon (s)", "top-1 ADE (m)")?;
            for c in cells.iter().filter(|c| facet(c) == *f) {
                let m = models.iter().position(|m| *m == c.cell.model).expect("every model is listed");
                // Small offsets keep the intervals of overlapping series apart.
                let dx = (m as f64 - models.len() as f64 / 2.0) * 0.03;
                let pts: Vec<(f64, f64)> =
                    c.horizons.iter().filter(|h| h.n > 0).map(|h| (h.horizon_s + dx, h.ade)).collect();
                let color = add_line(&mut chart, colour.of(&c.cell.model), c.cell.model.clone(), pts)?;
                chart
                    .draw_series(
                        c.horizons.iter().filter(|h| h.n > 0).map(|h| {
                            ErrorBar::new_vertical(h.horizon_s + dx, h.ci.0, h.ade, h.ci.1, color.filled(), 6)
                        }),
                    )
                    .map_err(plot_err)?;
            }
            draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        }
        Ok(())
    })
}

/// Mean top-1 error at every future step of each model, in the first setting the sweep scored
/// the test set under (so cv and frozen, where the sweep has them, are on the same tracks);
/// returns that setting.
fn step_curve_plot(
    cells: &[&CellResult],
    colour: &ModelColours,
    test_set: &str,
    path: &Path,
) -> anyhow::Result<String> {
    let Some(first) = cells.first() else { bail!("no cells of {test_set} with all channels") };
    let setting = facet(first);
    let shown: Vec<&&CellResult> = cells.iter().filter(|c| facet(c) == setting).collect();
    if shown.iter().all(|c| c.step_curve.mean_error_m.is_empty()) {
        bail!("the results hold no per-step curves (rerun the sweep with this version: `infer sweep --recompute`)");
    }
    let ymax = shown.iter().flat_map(|c| c.step_curve.mean_error_m.iter().copied()).fold(0.5, f64::max) * 1.1;
    let seconds = |c: &CellResult| c.step_curve.mean_error_m.len() as f64 / c.step_curve.frame_rate.max(1e-9);
    let xmax = shown.iter().map(|c| seconds(c)).fold(1.0, f64::max) + 0.1;
    let title = format!("Mean top-1 error per future step on {test_set} ({setting})");
    save(path, |root| {
        let mut chart = xy_chart(root, &title, 0.0..xmax, 0.0..ymax, "time ahead (s)", "mean top-1 error (m)")?;
        for c in &shown {
            let fps = c.step_curve.frame_rate;
            let pts = c.step_curve.mean_error_m.iter().enumerate().map(|(k, v)| ((k + 1) as f64 / fps, *v)).collect();
            add_line(&mut chart, colour.of(&c.cell.model), c.cell.model.clone(), pts)?;
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)
    })?;
    Ok(setting)
}

fn histogram_plot(cells: &[&CellResult], colour: &ModelColours, title: &str, path: &Path) -> anyhow::Result<()> {
    // One series per model: the first setting the sweep scored (as the per-step curve), so the
    // legend has a line per model in the model's colour.
    let Some(first) = cells.first() else { bail!("no cells for the histogram") };
    let setting = facet(first);
    let cells: Vec<&CellResult> = cells.iter().copied().filter(|c| facet(c) == setting).collect();
    let title = &format!("{title}, {setting}");
    let bins = cells.iter().map(|c| c.step_errors.1.len()).max().unwrap_or(0);
    if bins == 0 {
        bail!("the results hold no per-step errors (rerun the sweep with this version: `infer sweep --recompute`)");
    }
    let bin = cells[0].step_errors.0;
    let shares: Vec<Vec<f64>> = cells
        .iter()
        .map(|c| {
            let total = c.step_errors.1.iter().sum::<u64>().max(1) as f64;
            c.step_errors.1.iter().map(|n| *n as f64 / total).collect()
        })
        .collect();
    let ymax = shares.iter().flatten().copied().fold(0.05, f64::max) * 1.1;
    save(path, |root| {
        let x_desc = format!("top-1 error per future step (m; last bin: >= {:.0} m)", bin * (bins - 1) as f64);
        let mut chart = xy_chart(root, title, 0.0..bin * bins as f64, 0.0..ymax, &x_desc, "share of steps")?;
        for (c, s) in cells.iter().zip(&shares) {
            // A step outline per series, so several models stay readable on one plot.
            let pts = s.iter().enumerate().flat_map(|(k, v)| [(k as f64 * bin, *v), ((k + 1) as f64 * bin, *v)]);
            add_line(&mut chart, colour.of(&c.cell.model), label(c), pts.collect())?;
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight)
    })
}

/// The transfer matrix as a heatmap: a row per model (with its training domain), columns grouped
/// under their test set, each cell its ADE and ratio to the model's own domain on that test set,
/// coloured by the ratio on a log scale (white = 1, red = worse, blue = better) with a colour bar.
fn matrix_plot(results: &SweepResults, path: &Path) -> anyhow::Result<()> {
    let m = &results.transfer_matrix;
    let (rows, cols) = (m.rows.len().max(1), m.columns.len().max(1));
    let row_label = |r: &crate::sweep::MatrixRow| format!("{} (trained {})", r.model, r.train_domain);
    // About 8 px per character at 15 px: the labels decide the left margin.
    let left = 20 + 8 * m.rows.iter().map(|r| row_label(r).chars().count()).max().unwrap_or(10).max(10) as i32;
    let cw = 7 * m.columns.iter().map(|c| c.setting.chars().count()).max().unwrap_or(8).max(12) as i32;
    let (rh, head, title_h, bar_w) = (46, 54, 40, 120);
    let title = format!("Transfer matrix: top-1 ADE at {} s (m), x ratio to the model's own domain", m.horizon_s);
    let width = (left + cols as i32 * cw + bar_w).max(20 + 10 * title.chars().count() as i32) as u32;
    let height = (title_h + head + rows as i32 * rh + 20).max(260) as u32;
    let ratios = m.values.iter().flatten().flatten().filter_map(|e| e.ratio);
    // The colour scale spans the largest departure from 1 either way (at least 10%).
    let span = ratios.map(|q| q.ln().abs()).fold(0.1_f64.ln_1p(), f64::max);
    let shade = |q: f64| {
        let t = (q.ln() / span).clamp(-1.0, 1.0);
        let fade = |full: f64| (255.0 - (255.0 - full) * t.abs()) as u8;
        if t >= 0.0 {
            RGBColor(fade(200.0), fade(40.0), fade(40.0))
        } else {
            RGBColor(fade(40.0), fade(90.0), fade(200.0))
        }
    };
    save_sized(path, (width, height), |root| {
        let e = |e: DrawingAreaErrorKind<_>| anyhow::anyhow!("{e}");
        root.draw(&Text::new(title.clone(), (10, 10), ("sans-serif", 20))).map_err(e)?;
        let top = title_h + head;
        let x_of = |c: usize| left + c as i32 * cw;
        // Group headers: the test set over its columns, a rule between groups.
        let mut c = 0;
        while c < m.columns.len() {
            let group = &m.columns[c].test_set;
            let end = (c..m.columns.len()).find(|&k| &m.columns[k].test_set != group).unwrap_or(m.columns.len());
            root.draw(&Text::new(
                group.clone(),
                (x_of(c) + 4, title_h + 4),
                ("sans-serif", 16).into_font().style(FontStyle::Bold),
            ))
            .map_err(e)?;
            root.draw(&PathElement::new(
                vec![(x_of(c) + 2, title_h + 24), (x_of(end) - 4, title_h + 24)],
                BLACK.stroke_width(1),
            ))
            .map_err(e)?;
            if c > 0 {
                let x = x_of(c) - 1;
                root.draw(&PathElement::new(vec![(x, title_h), (x, top + rows as i32 * rh)], BLACK.stroke_width(2)))
                    .map_err(e)?;
            }
            c = end;
        }
        for (c, col) in m.columns.iter().enumerate() {
            root.draw(&Text::new(col.setting.clone(), (x_of(c) + 4, title_h + 30), ("sans-serif", 13))).map_err(e)?;
        }
        for (r, row) in m.rows.iter().enumerate() {
            let y = top + r as i32 * rh;
            root.draw(&Text::new(row_label(row), (10, y + rh / 2 - 8), ("sans-serif", 15))).map_err(e)?;
            for (c, v) in m.values[r].iter().enumerate() {
                let x = x_of(c);
                let fill = match v {
                    Some(entry) => entry.ratio.map_or(RGBColor(245, 245, 245), shade),
                    None => RGBColor(225, 225, 225),
                };
                root.draw(&Rectangle::new([(x + 1, y + 1), (x + cw - 3, y + rh - 3)], fill.filled())).map_err(e)?;
                let (ade, ratio) = match v {
                    None => ("-".to_string(), String::new()),
                    Some(entry) => {
                        (format!("{:.2} m", entry.ade), entry.ratio.map_or(String::new(), |q| format!("x{q:.2}")))
                    }
                };
                // White text on the darkest shades.
                let ink =
                    if v.and_then(|e| e.ratio).is_some_and(|q| q.ln().abs() > 0.6 * span) { WHITE } else { BLACK };
                root.draw(&Text::new(ade, (x + 8, y + 5), ("sans-serif", 15).into_font().color(&ink))).map_err(e)?;
                root.draw(&Text::new(ratio, (x + 8, y + 24), ("sans-serif", 13).into_font().color(&ink))).map_err(e)?;
            }
        }
        // The colour bar: ratio on a log scale from exp(-span) (bottom) to exp(span) (top).
        let (bx, by, bh) = (left + cols as i32 * cw + 24, top, (height as i32 - top - 30).max(120));
        root.draw(&Text::new("ratio", (bx - 4, by - 22), ("sans-serif", 13))).map_err(e)?;
        for k in 0..bh {
            let q = (span * (1.0 - 2.0 * k as f64 / (bh - 1) as f64)).exp();
            root.draw(&PathElement::new(vec![(bx, by + k), (bx + 18, by + k)], shade(q).stroke_width(1))).map_err(e)?;
        }
        root.draw(&Rectangle::new([(bx, by), (bx + 18, by + bh)], BLACK.stroke_width(1))).map_err(e)?;
        for t in [1.0, 0.5, 0.0, -0.5, -1.0] {
            let y = by + ((1.0 - t) / 2.0 * (bh - 1) as f64) as i32;
            root.draw(&PathElement::new(vec![(bx + 18, y), (bx + 24, y)], BLACK.stroke_width(1))).map_err(e)?;
            let label = format!("{:.2}", (t * span).exp());
            root.draw(&Text::new(label, (bx + 28, y - 7), ("sans-serif", 13))).map_err(e)?;
        }
        Ok(())
    })
}

/// What a cell's trajectory figures are re-predicted under: the cell's own request and
/// protocol, and for a checkpoint the fold it was trained without (never its training tracks).
fn figure_setup(request: &EvalRequest) -> anyhow::Result<(EvalRequest, infer_eval::Protocol)> {
    let mut request = request.clone();
    if request.scoring.only_fold.is_none() {
        request.scoring.only_fold = request.model.held_out_fold(request.scoring.folds)?;
    }
    let protocol = request.scoring.suite.protocol;
    Ok((request, protocol))
}

/// Paper-Fig.-3-style figures: for each model, the two test-set tracks that move farthest, drawn
/// on the grid of their last observed frame (paper grid, 0.25 m cells): past positions white,
/// the ground-truth future green, the top-K predicted trajectories in colour (top-1 thickest),
/// and a 10 m scale bar. Predictions are re-run from each model's first cell.
fn trajectory_figures(results: &SweepResults, out: &Path) -> anyhow::Result<Vec<(String, String)>> {
    use infer_eval::Query;
    use infer_sim::{GridSpec, Rasterizer};
    let spec = GridSpec::PAPER;
    let raster = Rasterizer::new(spec);
    let mut sections = Vec::new();
    let mut seen = Vec::new();
    for c in results.cells.iter().filter(|c| c.cell.channels == "all") {
        if seen.contains(&c.cell.model) {
            continue;
        }
        seen.push(c.cell.model.clone());
        let (request, protocol) = figure_setup(&c.cell.request)?;
        let loaded = request.scenes()?;
        let (scenes, dataset) = (&loaded.scenes, &loaded.name);
        let device = burn::tensor::Device::flex();
        let predictor = request.predictor(device.clone())?;
        // The tracks the cell was scored on.
        let (mut episodes, _) = request.scoring.episodes(&loaded)?;
        episodes.sort_by(|a, b| b.travel(scenes).total_cmp(&a.travel(scenes)));
        for (n, ep) in episodes.iter().take(2).enumerate() {
            let scene = &scenes[ep.scene];
            let query = Query::new(scene, ep, protocol);
            let pred = predictor.predict(&query)?;
            let last = ep.last_observed();
            let ego = scene.frames[last].ego;
            let mut img = infer_sim::render::to_rgb(&raster.render(scene, last, Some(ep.voi)));
            let (w, h) = img.dimensions();
            let px = |local: nalgebra::Point2<f64>| {
                let (u, v) = spec.local_to_cell_coords(local);
                (u as i32, v as i32)
            };
            let world_px = |p: nalgebra::Point2<f64>| px(ego.to_local(p));
            {
                let root = BitMapBackend::with_buffer(img.as_mut(), (w, h)).into_drawing_area();
                let e = |e: DrawingAreaErrorKind<_>| anyhow::anyhow!("{e}");
                let past: Vec<(i32, i32)> = (ep.first_frame..=last)
                    .filter_map(|f| scene.frames[f].agent(ep.voi).map(|a| world_px(a.position)))
                    .collect();
                let truth: Vec<(i32, i32)> = (0..ep.future)
                    .filter_map(|k| scene.frames[ep.future_frame(k)].agent(ep.voi).map(|a| world_px(a.position)))
                    .collect();
                for (j, t) in pred.trajectories.iter().enumerate().rev() {
                    let color = PALETTE[j % PALETTE.len()];
                    // Each step is in its own scoring view (the future ego's under `paper`).
                    let pts: Vec<(i32, i32)> =
                        t.iter().enumerate().map(|(k, p)| world_px(query.scoring_pose(k).to_world(*p))).collect();
                    root.draw(&PathElement::new(pts, color.stroke_width(if j == 0 { 3 } else { 1 }))).map_err(e)?;
                }
                root.draw(&PathElement::new(truth.clone(), RGBColor(60, 230, 60).stroke_width(3))).map_err(e)?;
                for p in past {
                    root.draw(&Circle::new(p, 2, WHITE.filled())).map_err(e)?;
                }
                // A 10 m scale bar in the lower left.
                let bar = (10.0 / spec.resolution) as i32;
                let y = h as i32 - 20;
                root.draw(&PathElement::new(vec![(15, y), (15 + bar, y)], WHITE.stroke_width(3))).map_err(e)?;
                root.draw(&Text::new("10 m", (15, y - 18), ("sans-serif", 14).into_font().color(&WHITE))).map_err(e)?;
                let label = format!("{} on {} (track {} of {})", c.cell.model, dataset, ep.voi.0, ep.sequence);
                root.draw(&Text::new(label, (10, 8), ("sans-serif", 14).into_font().color(&WHITE))).map_err(e)?;
                root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
            }
            let file = format!("trajectory_{}_{n}.png", seen.len() - 1);
            infer_sim::render::save_png(&img, &out.join(&file))?;
            sections.push((
                format!(
                    "Trajectories: {} (white: observed, green: ground truth, colours: top-K, thickest = top-1)",
                    c.cell.model
                ),
                file,
            ));
        }
        // A network's rolled-out maps on the same tracks.
        if let ModelSpec::Checkpoint(dir) = &request.model {
            // An ensemble has no maps of its own: its first network's are shown, and say so.
            let (dir, whose) = if infer_model::ensemble::is_ensemble(dir) {
                let (cfg, members) = infer_model::ensemble::load(dir)?;
                (members[0].clone(), format!(", its network {}", cfg.members[0]))
            } else {
                (dir.clone(), String::new())
            };
            let net = strips::load_network(&dir, &device)?;
            let tracks: Vec<&infer_eval::Episode> = episodes.iter().take(2).collect();
            let m = seen.len() - 1;
            let files =
                strips::rollout_strips(&net, scenes, &tracks, protocol, |n| out.join(format!("rollout_{m}_{n}.png")))?;
            for f in files {
                let file = f.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                sections.push((
                    format!(
                        "Rolled-out maps: {}{whose} (crops around the truth; green truth, red constant velocity, cyan the network's decoded position)",
                        c.cell.model
                    ),
                    file,
                ));
            }
        }
    }
    Ok(sections)
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

fn page(
    r: &SweepResults,
    benchmark: &str,
    sections: &[(String, String)],
    experiments: &[(&SweepResults, Vec<(String, String)>)],
) -> String {
    let mut html = format!(
        "<!doctype html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>infer report: {0}</title>\n<style>\nbody {{ font-family: sans-serif; margin: 2em; max-width: 1100px; }}\ntable {{ border-collapse: collapse; font-size: 13px; }}\ntd, th {{ border: 1px solid #ccc; padding: 3px 6px; text-align: right; }}\ntable.cells td:nth-child(-n+{1}), table.cells th:nth-child(-n+{1}) {{ text-align: left; }}\ntable.text td, table.text th {{ text-align: left; }}\ntd.name {{ text-align: left; }}\ntable.benchmark-differences {{ margin: 0.6em 0 1.2em; }}\nimg {{ max-width: 100%; border: 1px solid #ddd; }}\n</style>\n</head>\n<body>\n<h1 id=\"title\">infer report: {0}</h1>\n",
        escape(&r.name),
        Cell::COLUMNS.len()
    );
    html += benchmark;
    html += &format!(
        "<h2 id=\"sweep\">This sweep: {}</h2>\n<p>Protocol {}. Top-1 ADE in metres with 95% bootstrap intervals over tracks and the number of tracks (N) per horizon.</p>\n",
        escape(&r.name),
        escape(&r.protocol)
    );
    if let Some(meta) = &r.meta {
        html += &format!("<p id=\"meta\">{}</p>\n", escape(&meta.line()));
    }
    if !experiments.is_empty() {
        html += "<p>Experiments below the sweep: ";
        let links: Vec<String> = experiments
            .iter()
            .enumerate()
            .map(|(j, (x, _))| format!("<a href=\"#experiment-{}\">{}</a>", j + 1, escape(&x.name)))
            .collect();
        html += &links.join(", ");
        html += ".</p>\n";
    }
    html += &standings_table(r, "standings");
    html += &verdicts_table(r, "verdicts");
    html += &images(sections);
    html += "<h2>All cells</h2>\n";
    html += &cells_table(r, "cells");
    for (j, (x, plots)) in experiments.iter().enumerate() {
        let j = j + 1;
        html += &format!(
            "<h2 id=\"experiment-{j}\" class=\"experiment\">Experiment: {} (protocol {})</h2>\n",
            escape(&x.name),
            escape(&x.protocol)
        );
        if let Some(meta) = &x.meta {
            html += &format!("<p class=\"meta\">{}</p>\n", escape(&meta.line()));
        }
        html += &standings_table(x, &format!("standings-{j}"));
        html += &verdicts_table(x, &format!("verdicts-{j}"));
        html += &images(plots);
        html += &cells_table(x, &format!("cells-{j}"));
    }
    html += "</body>\n</html>\n";
    html
}

/// Which model is best on each test set and setting, and whether its lead is clear.
fn standings_table(r: &SweepResults, id: &str) -> String {
    if r.standings.is_empty() {
        return String::new();
    }
    let mut html = format!(
        "<h2>Best on each test set</h2>\n<p>The models of each test set and setting ranked by top-1 ADE at the longest horizon all of them reach; the lead is the best minus the next, paired over the same vehicles with its 95% bootstrap interval (resampling their sequences where they come from several).</p>\n<table id=\"{id}\" class=\"text\">\n<tr><th>test set</th><th>setting</th><th>horizon</th><th>best</th><th>verdict</th><th>lead (m) [95% CI]</th><th>ranking (ADE, m)</th></tr>\n"
    );
    for s in &r.standings {
        let lead = s.best_vs_next.as_ref().map_or("".to_string(), |v| {
            let seeds = if v.seed_difference.is_some() { format!("; {}", v.seed_text()) } else { String::new() };
            format!("{} ({} tracks){seeds}", v.difference_text(), v.n_tracks)
        });
        let ranking: Vec<String> = s.ranking.iter().map(|(m, a)| format!("{} {a:.2}", escape(m))).collect();
        html += &format!(
            "<tr><td>{}</td><td>{}</td><td>{} s</td><td><b>{}</b></td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
            escape(&s.test_set),
            escape(&s.setting),
            s.horizon_s,
            escape(s.best()),
            escape(&s.answer()),
            lead,
            ranking.join(" · ")
        );
    }
    html + "</table>\n"
}

/// One row per paired verdict of enough tracks.
fn verdicts_table(r: &SweepResults, id: &str) -> String {
    if r.verdicts.is_empty() {
        return String::new();
    }
    let mut html = format!(
        "<h2>Verdicts</h2>\n<p>Each row a paired comparison over the same vehicles, of one model in two settings (handedness, rate, channels: at the longest horizon both cells reach) or of two models in one (the sweep's <code>[[compare]]</code> entries: at every horizon): both ADEs, their ratio, and the mean per-track difference (compared minus reference) with its 95% bootstrap interval, which resamples the vehicles' sequences where they come from several (tracks of one drive are not independent); the verdict is what the interval says. A model of several training seeds enters as their per-track average, and the difference of the seeds' own ADEs gets a Welch interval beside it (a baseline or a single network counts as fixed): a verdict is clear only where both intervals exclude zero, so run-to-run variation is not called an effect.</p>\n<table id=\"{id}\" class=\"text\">\n<tr><th>model</th><th>compared</th><th>on</th><th>verdict</th><th>horizon</th><th>ADE (m)</th><th>ratio</th><th>difference (m) [95% CI]</th><th>tracks</th><th>over training seeds (m) [95% CI]</th></tr>\n"
    );
    let (shown, few): (Vec<_>, Vec<_>) = r.verdicts.iter().partition(|v| v.n_tracks >= crate::verdicts::MIN_TRACKS);
    for v in shown {
        html += &format!(
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{} s</td><td>{:.2} / {:.2}</td><td>{:.2}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
            escape(&v.model),
            escape(&v.subject()),
            escape(&v.context),
            escape(&v.answer()),
            v.horizon_s,
            v.ade.0,
            v.ade.1,
            v.ratio(),
            v.difference_text(),
            v.n_tracks,
            v.seed_text()
        );
    }
    html += "</table>\n";
    if !few.is_empty() {
        html += &format!(
            "<p>{} comparisons of fewer than {} paired tracks are left out (results.json lists them).</p>\n",
            few.len(),
            crate::verdicts::MIN_TRACKS
        );
    }
    html
}

fn images(sections: &[(String, String)]) -> String {
    let mut html = String::new();
    for (title, file) in sections {
        html += &format!("<h2>{}</h2>\n<img src=\"{}\" alt=\"{}\">\n", escape(title), file, escape(title));
    }
    html
}

/// Every cell with its ADE per horizon.
fn cells_table(r: &SweepResults, id: &str) -> String {
    let horizons = r.horizons();
    let mut html = format!("<table id=\"{id}\" class=\"cells\">\n<tr>");
    for name in Cell::COLUMNS {
        html += &format!("<th>{name}</th>");
    }
    for h in &horizons {
        html += &format!("<th>{h} s</th>");
    }
    html += "</tr>\n";
    for c in &r.cells {
        html += "<tr>";
        for label in c.cell.labels() {
            html += &format!("<td>{}</td>", escape(label));
        }
        for h in &c.horizons {
            html += &format!("<td>{}</td>", escape(&h.text()));
        }
        html += "</tr>\n";
    }
    html + "</table>\n"
}

#[cfg(test)]
mod tests {
    use super::*;
    use infer_eval::Protocol;

    #[test]
    fn figures_use_the_cells_protocol_and_a_checkpoints_held_out_fold() {
        let ckpt = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/infer-skip-mean-position-kitti-64");
        let data = || crate::TestData::new(crate::DataSource::Synthetic("d".into()));
        for want in [Protocol::Paper, Protocol::Strict] {
            let model = ModelSpec::Checkpoint(ckpt.into());
            let request = EvalRequest::new(model, data(), crate::Scoring::new(want));
            let (request, protocol) = figure_setup(&request).unwrap();
            assert_eq!(protocol, want);
            assert_eq!(request.scoring.only_fold, Some(0), "the checkpoint's held-out fold");
        }
        // A baseline has no training tracks: every fold stays.
        let cv = ModelSpec::Baseline(crate::Baseline::Cv);
        let request = EvalRequest::new(cv, data(), crate::Scoring::new(Protocol::Paper));
        assert_eq!(figure_setup(&request).unwrap().0.scoring.only_fold, None);
    }
}
