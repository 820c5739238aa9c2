//! `infer data summary`, `infer data render` and `infer data import`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Subcommand;

use infer_sim::import::TracksCsvOptions;
use infer_sim::{GridSpec, Handedness};

use infer_experiment::inspect;

use super::DataArgs;

#[derive(Subcommand, Debug)]
pub enum DataCommand {
    /// Per sequence: frames, vehicle tracks, trajectories kept by each filter, map and
    /// registration residual.
    #[command(
        after_help = "Examples:\n  infer data summary                                # the KITTI folder, one line per sequence\n  infer data summary --data out/lht --json\n  infer data summary --data out/lht --compare kitti   # its motion beside KITTI's, with distances"
    )]
    Summary {
        #[command(flatten)]
        data: DataArgs,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Instead, set the motion of --data's vehicles beside this dataset's (`kitti` or a
        /// folder): speed, acceleration, yaw rate and headway, each with its Wasserstein
        /// distance, so the gap between simulation and a recording is a number.
        #[arg(long, value_name = "kitti|DIR")]
        compare: Option<String>,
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
        DataCommand::Summary { data, json, compare: Some(reference) } => {
            let (scenes, name) = data.source().load_all_rates()?;
            let (ref_scenes, ref_name) = DataArgs::named(&reference, &data)
                .source()
                .load_all_rates()
                .with_context(|| format!("--compare {reference}"))?;
            let c = inspect::MotionComparison::new(
                &name,
                &inspect::MotionSamples::of(&scenes),
                &ref_name,
                &inspect::MotionSamples::of(&ref_scenes),
            );
            if json {
                println!("{}", serde_json::to_string_pretty(&c)?);
            } else {
                print!("{}", c.to_table());
            }
            Ok(0)
        }
        DataCommand::Summary { data, json, .. } if !data.is_kitti() => {
            // A summary describes every rate a dataset holds.
            let (scenes, name) = data.source().load_all_rates()?;
            if json {
                let rows: Vec<_> = scenes.iter().map(inspect::scene_row).collect();
                println!("{}", serde_json::to_string_pretty(&rows)?);
            } else {
                print!("{}", inspect::synthetic_table(&name, &scenes));
            }
            Ok(0)
        }
        DataCommand::Summary { data, json, .. } => {
            let data = data.kitti.load()?;
            if json {
                println!("{}", serde_json::to_string_pretty(&data.info)?);
            } else {
                print!("{}", inspect::summary_table(&data));
            }
            Ok(0)
        }
        DataCommand::Render { data, sequence, frames, voi, size, resolution, mirror, out } => {
            let grid =
                GridSpec::checked_square(size, resolution).map_err(|e| anyhow::anyhow!("--size/--resolution: {e}"))?;
            let (scenes, _) = data.source().load_all_rates()?; // a scene is named with its rate
            let written = inspect::render(&scenes, &sequence, &frames, voi, grid, mirror, &out)?;
            for p in written {
                println!("{}", p.display());
            }
            Ok(0)
        }
        DataCommand::Registration { kitti, per_track } => {
            print!("{}", inspect::registration_text(&kitti.kitti_root, per_track)?);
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
        DataCommand::Validate { paths } => inspect::validate(&paths),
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
            print!(
                "{}",
                inspect::synthetic_table(&infer_experiment::dataset_name(&i.manifest, i.scenes.len()), &i.scenes)
            );
            println!("wrote {} ({} scenes, {} frames)", out.display(), i.manifest.scenes, i.manifest.frames);
            Ok(0)
        }
    }
}
