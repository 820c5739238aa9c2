//! `infer data summary`, `infer data render` and `infer data import`.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Subcommand;

use infer_eval::kitti::KittiDataset;
use infer_eval::{EpisodeFilter, select_episodes, window_frames};
use infer_sim::import::TracksCsvOptions;
use infer_sim::{AgentId, GridSpec, Handedness, Rasterizer, Scene, StaticChannel};

use super::DataArgs;

#[derive(Subcommand, Debug)]
pub enum DataCommand {
    /// Per sequence: frames, vehicle tracks, trajectories kept by each filter, map and
    /// registration residual.
    #[command(
        after_help = "Examples:\n  infer data summary                                # the KITTI folder, one line per sequence\n  infer data summary --data out/lht --json"
    )]
    Summary {
        #[command(flatten)]
        data: DataArgs,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Write PNGs of chosen frames (road teal, obstacles magenta, lanes grey, vehicles blue,
    /// target orange, ego white at the left middle).
    #[command(
        after_help = "Examples:\n  infer data render --sequence 0005 --frames 0,50,100 --voi 3 --out out/png\n  infer data render --data out/lht --sequence town-grid-lht-s00000-c00-10hz --size 256 --resolution 0.5 --out out/png"
    )]
    Render {
        #[command(flatten)]
        data: DataArgs,
        /// Sequence (0005), raw drive (2011_09_26_drive_0001_sync) or synthetic scene
        /// (town-grid-rht-s00000-c00-10hz; `infer data summary --data DIR` lists them) to render.
        #[arg(long, value_name = "NAME")]
        sequence: String,
        /// Frames to render, comma-separated.
        #[arg(long, value_name = "F,F,...", value_delimiter = ',', default_value = "0")]
        frames: Vec<usize>,
        /// Track id of the vehicle of interest drawn in the target channel (none if absent).
        #[arg(long, value_name = "ID")]
        voi: Option<u32>,
        /// Cells per side.
        #[arg(long, default_value_t = 512)]
        size: usize,
        /// Metres per cell.
        #[arg(long, default_value_t = 0.25)]
        resolution: f64,
        /// Mirror the scene across the ego's forward axis (a left-hand-traffic version).
        #[arg(long)]
        mirror: bool,
        /// Output folder.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
    /// Bring your own recordings: a tracks table and optional GeoJSON map layers become a
    /// dataset folder (manifest, hash-checked shard, the sources copied) that every command
    /// taking `--data DIR` reads as a synthetic one.
    ///
    /// The table: a header, then one row per agent per frame with columns scene, frame (or
    /// time, seconds), agent, ego (1 on the ego's row), class, x, y, heading (metres and
    /// radians counter-clockwise from +x, one world frame per scene), optional length, width,
    /// speed. Map features: Polygon / LineString with properties layer (road, lane, obstacles),
    /// optional scene, and width in metres for lines. Full format: README, "Bring your own data".
    ///
    /// Example: `infer data import --format tracks-csv tests/fixtures/import/left-hand.csv
    /// --map tests/fixtures/import/left-hand.geojson --frame-rate 10 --handedness left --out out/mine`
    #[command(
        after_help = "Examples:\n  infer data import --format tracks-csv tests/fixtures/import/left-hand.csv --map tests/fixtures/import/left-hand.geojson --frame-rate 10 --handedness left --out out/mine"
    )]
    Import {
        /// What the input is (`tracks-csv`: the table above).
        #[arg(long, value_enum)]
        format: ImportFormat,
        /// The tracks table.
        #[arg(value_name = "TRACKS.csv")]
        tracks: PathBuf,
        /// A GeoJSON FeatureCollection of map layers; repeat for several files.
        #[arg(long = "map", value_name = "FILE.geojson")]
        maps: Vec<PathBuf>,
        /// Frames per second of the recordings (frame indices count at this rate; times must
        /// fall on its grid).
        #[arg(long, value_name = "HZ")]
        frame_rate: f64,
        /// Which side traffic keeps to in the recordings: `right` or `left` (`rht` / `lht`).
        #[arg(long, value_name = "right|left", value_parser = parse_handedness)]
        handedness: Handedness,
        /// Dataset name in the manifest and reports (default: the output folder's name).
        #[arg(long)]
        name: Option<String>,
        /// Output dataset folder (built under a temporary name, then renamed).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Replace an existing output folder.
        #[arg(long)]
        force: bool,
    },
    /// Check scene documents against the scene format (`schemas/scene.schema.json`) and what a
    /// schema cannot say (times increase, agent ids unique per frame, sizes positive); every
    /// problem is printed with its path inside the document. Exit 1 if any.
    ///
    /// Each PATH is a scene as JSON (`.json`), a shard (`.json.gz`) or a dataset folder
    /// (manifest and every shard, hash-checked).
    #[command(
        after_help = "Examples:\n  infer data validate out/mine                       # a dataset folder\n  infer data validate scene.json out/lht/shard-00000.json.gz"
    )]
    Validate {
        /// Files or dataset folders.
        #[arg(value_name = "PATH", required = true)]
        paths: Vec<PathBuf>,
    },
    /// Print the JSON Schema of a scene document (the committed `schemas/scene.schema.json`).
    #[command(after_help = "Examples:\n  infer data schema > scene.schema.json")]
    Schema,
    /// How much each scored vehicle's own track moves the KITTI map under its future
    /// positions: the registration fitted with and without that track, per episode. A
    /// vehicle's grids use the map registered without its track, so this is the leak of the
    /// target's future into its map that those registrations remove.
    #[command(
        after_help = "Examples:\n  infer data registration\n  infer data registration --per-track     # every episode, not only the summary"
    )]
    Registration {
        #[command(flatten)]
        kitti: super::KittiArgs,
        /// Print every episode, not only the summary.
        #[arg(long)]
        per_track: bool,
    },
    /// Write a model folder's `split.json` (every training window, validation and test episode
    /// by sequence and vehicle) from its config, for checkpoints trained before `infer train`
    /// wrote one. `--data` is the dataset it trained on; mixed datasets are read from the
    /// paths its config records.
    ///
    /// Example: `infer data split --model models/infer-skip-mean-position-w0-kitti-64`
    #[command(
        after_help = "Examples:\n  infer data split --model models/infer-skip-mean-position-kitti-64\n  infer data split --model runs/mixed/best --data kitti"
    )]
    Split {
        #[command(flatten)]
        data: DataArgs,
        /// The checkpoint or ensemble folder.
        #[arg(long, value_name = "DIR")]
        model: PathBuf,
    },
}

/// Input formats of `infer data import`.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImportFormat {
    /// One row per agent per frame (see `infer data import --help`).
    TracksCsv,
}

fn parse_handedness(s: &str) -> Result<Handedness, String> {
    match s {
        "right" | "rht" => Ok(Handedness::Right),
        "left" | "lht" => Ok(Handedness::Left),
        _ => Err(format!("`{s}`: expected right or left")),
    }
}

pub fn run(cmd: DataCommand) -> anyhow::Result<i32> {
    match cmd {
        DataCommand::Summary { data, json } if !data.is_kitti() => {
            // A summary describes every rate a dataset holds.
            let (scenes, name) = data.source().load_all_rates()?;
            if json {
                let rows: Vec<_> = scenes.iter().map(scene_row).collect();
                println!("{}", serde_json::to_string_pretty(&rows)?);
            } else {
                print!("{}", synthetic_table(&name, &scenes));
            }
            Ok(0)
        }
        DataCommand::Summary { data, json } => {
            let data = data.kitti.load()?;
            if json {
                println!("{}", serde_json::to_string_pretty(&data.info)?);
            } else {
                print!("{}", summary_table(&data));
            }
            Ok(0)
        }
        DataCommand::Render { data, sequence, frames, voi, size, resolution, mirror, out } => {
            let grid =
                GridSpec::checked_square(size, resolution).map_err(|e| anyhow::anyhow!("--size/--resolution: {e}"))?;
            let (scenes, _) = data.source().load_all_rates()?; // a scene is named with its rate
            let written = render(&scenes, &sequence, &frames, voi, grid, mirror, &out)?;
            for p in written {
                println!("{}", p.display());
            }
            Ok(0)
        }
        DataCommand::Registration { kitti, per_track } => {
            let mut opts = infer_eval::kitti::KittiOptions::new(&kitti.kitti_root);
            opts.include_raw_only = false;
            let shifts = infer_eval::kitti::self_registration_shifts(&opts, &EpisodeFilter::PAPER)?;
            anyhow::ensure!(!shifts.is_empty(), "no scored track of a sequence with a map");
            if per_track {
                for s in &shifts {
                    println!("{} vehicle {:>3}: max {:.4} m, mean {:.4} m", s.sequence, s.vehicle, s.max_m, s.mean_m);
                }
            }
            let mut max: Vec<f64> = shifts.iter().map(|s| s.max_m).collect();
            max.sort_by(f64::total_cmp);
            let mean = shifts.iter().map(|s| s.mean_m).sum::<f64>() / shifts.len() as f64;
            println!(
                "{} scored tracks on mapped sequences: registering the map without the track itself (as its grids are drawn) moves the map under its future positions by {:.3} m on average; largest shift per track: median {:.3} m, 90th percentile {:.3} m, max {:.3} m",
                shifts.len(),
                mean,
                max[max.len() / 2],
                max[(max.len() - 1) * 9 / 10],
                max[max.len() - 1]
            );
            Ok(0)
        }
        DataCommand::Split { data, model } => {
            let (scenes, name) = data.load()?;
            let rec = infer_experiment::evaluation::network_config(&model)?
                .data
                .with_context(|| format!("{}: its config records no data selection", model.display()))?;
            let mut mixes = Vec::new();
            for m in &rec.mix {
                let (scenes, name) =
                    DataArgs::named(&m.path, &data).load().with_context(|| format!("mixed dataset {}", m.path))?;
                mixes.push((m.path.clone(), scenes, name));
            }
            for p in infer_experiment::training::write_model_split(&model, &scenes, &name, &mixes)? {
                println!("{}", p.display());
            }
            Ok(0)
        }
        DataCommand::Validate { paths } => validate(&paths),
        DataCommand::Schema => {
            print!("{}", infer_sim::validate::scene_schema());
            Ok(0)
        }
        DataCommand::Import {
            format: ImportFormat::TracksCsv,
            tracks,
            maps,
            frame_rate,
            handedness,
            name,
            out,
            force,
        } => {
            let dataset = match name {
                Some(n) => n,
                None => out
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .with_context(|| format!("--out {}: name the dataset with --name", out.display()))?,
            };
            let opts = TracksCsvOptions { dataset, frame_rate, handedness };
            let i = infer_sim::import::import_tracks_csv(&tracks, &maps, &opts, &out, force)?;
            print!("{}", synthetic_table(&infer_experiment::dataset_name(&i.manifest, i.scenes.len()), &i.scenes));
            println!("wrote {} ({} scenes, {} frames)", out.display(), i.manifest.scenes, i.manifest.frames);
            Ok(0)
        }
    }
}

/// `infer data validate`: every problem of every path, then the exit code (1 if any).
fn validate(paths: &[PathBuf]) -> anyhow::Result<i32> {
    let mut failed = 0;
    for path in paths {
        let r = infer_sim::validate::validate_path(path)?;
        if r.problems.is_empty() {
            println!("{}: ok ({})", path.display(), super::train::plural(r.scenes, "scene"));
            continue;
        }
        failed += 1;
        for (at, p) in &r.problems {
            let sep = if at.is_empty() { String::new() } else { format!("{at}: ") };
            println!("{}: {sep}{p}", path.display());
        }
    }
    Ok(if failed == 0 { 0 } else { 1 })
}

/// The summary table printed by `infer data summary`.
pub fn summary_table(data: &KittiDataset) -> String {
    let paper = select_episodes(&data.scenes, &EpisodeFilter::PAPER, &GridSpec::PAPER);
    let loose = select_episodes(&data.scenes, &EpisodeFilter::LOOSE, &GridSpec::PAPER);
    let count = |eps: &[infer_eval::Episode], i: usize| eps.iter().filter(|e| e.scene == i).count();
    let mut out = format!(
        "{:<28} {:>6} {:>8} {:>6} {:>6} {:>10}  {:<30} {:>17} {:>17} {:>6}\n",
        "sequence",
        "frames",
        "vehicles",
        ">=6s",
        ">=3s",
        "train-frms",
        "map",
        "global med/p90 m",
        "window med/p90 m",
        "dets"
    );
    for (i, info) in data.info.iter().enumerate() {
        let (g, w) = match &info.registration {
            Some(r) => (
                format!("{:.2} / {:.2}", r.global.median, r.global.p90),
                format!("{:.2} / {:.2}", r.windowed.median, r.windowed.p90),
            ),
            None => ("-".into(), "-".into()),
        };
        out += &format!(
            "{:<28} {:>6} {:>8} {:>6} {:>6} {:>10}  {:<30} {:>17} {:>17} {:>6}\n",
            info.name,
            info.frames,
            info.vehicle_tracks,
            count(&paper, i),
            count(&loose, i),
            window_frames(std::slice::from_ref(&data.scenes[i]), &EpisodeFilter::LOOSE, &GridSpec::PAPER),
            info.map.clone().unwrap_or_else(|| "none".into()),
            g,
            w,
            info.detections.map_or("-".into(), |d| d.to_string())
        );
    }
    let with_map = data.scenes.iter().filter(|s| s.has_channel(StaticChannel::Road)).count();
    out += &format!(
        "\n{} scenes ({} with a road/obstacle map); trajectories kept: {} by the paper filter (>= 6 s), {} by the loose filter (>= 3 s); {}.\n",
        data.scenes.len(),
        with_map,
        paper.len(),
        loose.len(),
        training_frames_text(&data.scenes)
    );
    out += "Lane channel: empty on all real KITTI grids (the data has no lane markings).\n";
    out += "Residuals: distance between matched positions after mapping the tracking pose frame onto the raw drive (global similarity vs per-frame windowed fit).\n";
    out
}

/// One synthetic scene in `infer data summary --json`.
fn scene_row(s: &Scene) -> serde_json::Value {
    let paper = select_episodes(std::slice::from_ref(s), &EpisodeFilter::PAPER, &GridSpec::PAPER).len();
    serde_json::json!({
        "sequence": s.provenance.sequence,
        "frames": s.frames.len(),
        "frame_rate": s.frame_rate,
        "handedness": s.handedness,
        "vehicle_tracks": s.tracks().iter().filter(|t| t.class.is_vehicle()).count(),
        "trajectories_paper_filter": paper,
        "trajectories_loose_filter": select_episodes(std::slice::from_ref(s), &EpisodeFilter::LOOSE, &GridSpec::PAPER).len(),
        "training_vehicle_frames": window_frames(std::slice::from_ref(s), &EpisodeFilter::LOOSE, &GridSpec::PAPER),
    })
}

/// The summary table of a synthetic dataset.
pub fn synthetic_table(name: &str, scenes: &[Scene]) -> String {
    let mut out = format!(
        "{name}\n{:<40} {:>6} {:>5} {:>8} {:>6} {:>6} {:>10}\n",
        "scene", "frames", "Hz", "vehicles", ">=6s", ">=3s", "train-frms"
    );
    let (mut paper_all, mut loose_all) = (0, 0);
    for s in scenes {
        let one = std::slice::from_ref(s);
        let paper = select_episodes(one, &EpisodeFilter::PAPER, &GridSpec::PAPER).len();
        let loose = select_episodes(one, &EpisodeFilter::LOOSE, &GridSpec::PAPER).len();
        (paper_all, loose_all) = (paper_all + paper, loose_all + loose);
        out += &format!(
            "{:<40} {:>6} {:>5} {:>8} {:>6} {:>6} {:>10}\n",
            s.provenance.sequence,
            s.frames.len(),
            infer_sim::synth::scenes::fmt_rate(s.frame_rate),
            s.tracks().iter().filter(|t| t.class.is_vehicle()).count(),
            paper,
            loose,
            window_frames(one, &EpisodeFilter::LOOSE, &GridSpec::PAPER)
        );
    }
    out += &format!(
        "\n{} scenes, {} frames; trajectories kept: {paper_all} by the paper filter (>= 6 s), {loose_all} by the loose filter (>= 3 s); {}.\n",
        scenes.len(),
        scenes.iter().map(|s| s.frames.len()).sum::<usize>(),
        training_frames_text(scenes)
    );
    out
}

/// The footer's measure of training material (see [`window_frames`]).
fn training_frames_text(scenes: &[Scene]) -> String {
    format!(
        "{} vehicle-frames in windows of >= 3 s inside the grid (train-frms: what training windows are cut from)",
        window_frames(scenes, &EpisodeFilter::LOOSE, &GridSpec::PAPER)
    )
}

fn render(
    scenes: &[Scene],
    sequence: &str,
    frames: &[usize],
    voi: Option<u32>,
    spec: GridSpec,
    mirror: bool,
    out: &std::path::Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let Some(scene) = scenes.iter().find(|s| s.provenance.sequence == sequence) else {
        let names: Vec<&str> = scenes.iter().map(|s| s.provenance.sequence.as_str()).collect();
        bail!("no sequence named {sequence}; available: {}", names.join(", "));
    };
    // Every frame is checked before the first PNG is written: a bad list writes nothing.
    if let Some(f) = frames.iter().find(|f| **f >= scene.frames.len()) {
        bail!("frame {f} is past the end of {sequence} ({} frames)", scene.frames.len());
    }
    let scene = if mirror { scene.mirrored() } else { scene.clone() };
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let raster = Rasterizer::new(spec);
    let mut written = Vec::new();
    for &f in frames {
        let grid = raster.render(&scene, f, voi.map(AgentId));
        let suffix = if mirror { "_mirrored" } else { "" };
        let path = out.join(format!("{sequence}_{f:04}{suffix}.png"));
        infer_sim::render::save_png(&infer_sim::render::to_rgb(&grid), &path)
            .with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
    }
    Ok(written)
}
