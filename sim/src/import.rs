//! Your recordings in: a plain tracks table and GeoJSON map layers, read into [`Scene`]s and
//! written as a dataset folder that every command taking `--data DIR` reads like a synthetic one
//! (`infer data import --format tracks-csv`).
//!
//! # The tracks table (CSV)
//! A header naming the columns (any order), then one row per agent per frame, comma-separated,
//! no quoting. Units are metres and radians in one metric world frame per scene (x east or
//! forward, y 90 degrees counter-clockwise from x, as in every [`Scene`]); headings are
//! counter-clockwise from +x.
//!
//! | column | required | meaning |
//! |---|---|---|
//! | `scene` | yes | scene (sequence) name; rows of one scene need not be contiguous |
//! | `frame` or `time` | one of them | frame index, or seconds (must fall on the `--frame-rate` grid) |
//! | `agent` | yes | agent id, an integer unique within the scene |
//! | `ego` | yes | `1`/`true` on the row that is the ego (sensor) vehicle, `0`/`false` otherwise |
//! | `class` | agents | `car`, `van`, `truck`, `bus`, `pedestrian`, `cyclist`, `tram`, `misc` (or KITTI's names) |
//! | `x`, `y` | yes | footprint centre, metres |
//! | `heading` | yes | radians counter-clockwise from +x |
//! | `length`, `width` | no | footprint, metres (empty or absent: the class's typical size) |
//! | `speed` | no | m/s (empty or absent: unknown) |
//!
//! Every frame of a scene from its first to its last row needs exactly one ego row; frames are
//! counted from the scene's first row (scene frame 0), at `--frame-rate` Hz. Unknown columns,
//! a missing column, a bad number or a duplicate agent in a frame are errors naming the line.
//!
//! # Map layers (GeoJSON)
//! A `FeatureCollection` whose coordinates are metres in the tracks' world frame (not
//! longitude / latitude). Each feature's `properties` name its `layer` (`road`, `lane` or
//! `obstacles`), optionally the `scene` it belongs to (absent: every scene), and for lines
//! their stroke `width` in metres (required) and an optional `dash` `[on, off]` in metres.
//! Geometries: `Polygon` and `MultiPolygon` (outer rings; holes are refused, split such
//! polygons), `LineString` and `MultiLineString`. Errors name the feature and key.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use nalgebra::Point2;
use serde_json::Value;

use crate::error::{Result, SimError, io_err};
use crate::geometry::Pose2;
use crate::scene::{
    AgentClass, AgentId, AgentState, Frame, Handedness, MapLayer, Polygon, Polyline, Provenance, Scene, StaticChannel,
    VectorLayer,
};
use crate::synth::shard::{
    FORMAT, Manifest, ShardEntry, ShardFile, sha256_hex, write_atomic, write_manifest, write_shard,
};

/// What the tracks table does not say itself.
#[derive(Clone, Debug, PartialEq)]
pub struct TracksCsvOptions {
    /// Dataset name (the manifest's name and every scene's provenance dataset).
    pub dataset: String,
    /// Frames per second of every scene.
    pub frame_rate: f64,
    /// Which side traffic keeps to in the recordings.
    pub handedness: Handedness,
}

// The manifest's record of the sources, defined with the manifest it is part of.
pub use crate::synth::shard::{ImportSource, SourceFile};

fn bad(path: &Path, message: impl Into<String>) -> SimError {
    SimError::Input { path: path.to_path_buf(), message: message.into() }
}

/// The columns the table may have.
const COLUMNS: [&str; 12] =
    ["scene", "frame", "time", "agent", "ego", "class", "x", "y", "heading", "length", "width", "speed"];

/// Parses a tracks table into scenes (without map layers), in order of first appearance.
pub fn parse_tracks_csv(path: &Path, text: &str, opts: &TracksCsvOptions) -> Result<Vec<Scene>> {
    if !(opts.frame_rate.is_finite() && opts.frame_rate > 0.0) {
        return Err(bad(path, format!("frame rate {} Hz must be a positive number", opts.frame_rate)));
    }
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let (header_at, header) = lines.next().ok_or_else(|| bad(path, "empty file: expected a header line"))?;
    let hl = header_at + 1;
    let names: Vec<String> = header.split(',').map(|s| s.trim().to_ascii_lowercase()).collect();
    let mut col: HashMap<&str, usize> = HashMap::new();
    for (i, n) in names.iter().enumerate() {
        let Some(known) = COLUMNS.iter().find(|c| **c == n.as_str()) else {
            return Err(bad(path, format!("line {hl}: unknown column `{n}` (columns: {})", COLUMNS.join(", "))));
        };
        if col.insert(known, i).is_some() {
            return Err(bad(path, format!("line {hl}: column `{n}` given twice")));
        }
    }
    for need in ["scene", "agent", "ego", "x", "y", "heading"] {
        if !col.contains_key(need) {
            return Err(bad(path, format!("line {hl}: missing column `{need}`")));
        }
    }
    let by_time = match (col.contains_key("frame"), col.contains_key("time")) {
        (true, false) => false,
        (false, true) => true,
        (true, true) => return Err(bad(path, format!("line {hl}: give `frame` or `time`, not both"))),
        (false, false) => return Err(bad(path, format!("line {hl}: missing column `frame` (or `time`, in seconds)"))),
    };

    struct Row {
        line: usize,
        frame: i64,
        agent: u32,
        ego: bool,
        class: Option<AgentClass>,
        x: f64,
        y: f64,
        heading: f64,
        size: Option<(f32, f32)>,
        speed: Option<f64>,
    }
    let mut order: Vec<String> = Vec::new();
    let mut rows: HashMap<String, Vec<Row>> = HashMap::new();
    for (i, line) in lines {
        let n = i + 1;
        if line.contains('"') {
            return Err(bad(path, format!("line {n}: quoted fields are not supported")));
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != names.len() {
            return Err(bad(path, format!("line {n}: {} fields, the header has {}", fields.len(), names.len())));
        }
        let get = |c: &str| col.get(c).map(|&i| fields[i]);
        let num = |c: &str| -> Result<f64> {
            let s = get(c).unwrap_or("");
            match s.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(bad(path, format!("line {n}: `{c}` is `{s}`, not a finite number"))),
            }
        };
        let opt_num = |c: &str| -> Result<Option<f64>> {
            match get(c) {
                None | Some("") => Ok(None),
                Some(_) => num(c).map(Some),
            }
        };
        let scene = get("scene").unwrap_or("").to_string();
        if scene.is_empty() {
            return Err(bad(path, format!("line {n}: empty `scene`")));
        }
        let frame = if by_time {
            let t = num("time")?;
            let f = t * opts.frame_rate;
            if (f - f.round()).abs() > 0.05 {
                return Err(bad(path, format!("line {n}: time {t} s is not on the {} Hz frame grid", opts.frame_rate)));
            }
            f.round() as i64
        } else {
            let s = get("frame").unwrap_or("");
            s.parse::<i64>().map_err(|_| bad(path, format!("line {n}: `frame` is `{s}`, not an integer")))?
        };
        let s = get("agent").unwrap_or("");
        let agent = s
            .parse::<u32>()
            .map_err(|_| bad(path, format!("line {n}: `agent` is `{s}`, not a non-negative integer")))?;
        let ego = match get("ego").unwrap_or("").to_ascii_lowercase().as_str() {
            "1" | "true" => true,
            "0" | "false" => false,
            other => return Err(bad(path, format!("line {n}: `ego` is `{other}`; use 1/true or 0/false"))),
        };
        let class = match get("class") {
            None | Some("") if ego => None,
            None | Some("") => return Err(bad(path, format!("line {n}: agent row without a `class`"))),
            Some(c) => Some(parse_class(c).ok_or_else(|| {
                bad(
                    path,
                    format!("line {n}: unknown class `{c}` (car, van, truck, bus, pedestrian, cyclist, tram, misc)"),
                )
            })?),
        };
        let size = match (opt_num("length")?, opt_num("width")?) {
            (None, None) => None,
            (Some(l), Some(w)) if l > 0.0 && w > 0.0 => Some((l as f32, w as f32)),
            (Some(l), Some(w)) => {
                return Err(bad(path, format!("line {n}: length {l} and width {w} must both be positive")));
            }
            _ => return Err(bad(path, format!("line {n}: give both `length` and `width`, or neither"))),
        };
        let row = Row {
            line: n,
            frame,
            agent,
            ego,
            class,
            x: num("x")?,
            y: num("y")?,
            heading: num("heading")?,
            size,
            speed: opt_num("speed")?,
        };
        if !rows.contains_key(&scene) {
            order.push(scene.clone());
        }
        rows.entry(scene).or_default().push(row);
    }
    if order.is_empty() {
        return Err(bad(path, "no rows after the header"));
    }

    let mut scenes = Vec::with_capacity(order.len());
    for name in order {
        let rows = &rows[&name];
        let first = rows.iter().map(|r| r.frame).min().expect("a scene has rows");
        let last = rows.iter().map(|r| r.frame).max().expect("a scene has rows");
        // Every frame of the span needs an ego row: find a missing one before allocating the
        // span (frames 0 and 10^9 would otherwise ask for a billion frames).
        let ego_frames: std::collections::HashSet<i64> = rows.iter().filter(|r| r.ego).map(|r| r.frame).collect();
        if let Some(f) = (first..=last).find(|f| !ego_frames.contains(f)) {
            return Err(bad(path, format!("scene {name} frame {f}: no ego row")));
        }
        let len = (last - first + 1) as usize;
        let mut egos: Vec<Option<(usize, Pose2)>> = vec![None; len];
        let mut agents: Vec<BTreeMap<u32, (usize, AgentState)>> = vec![BTreeMap::new(); len];
        let mut ego_id: Option<(u32, usize)> = None;
        for r in rows {
            let f = (r.frame - first) as usize;
            if r.ego {
                match ego_id {
                    Some((id, line)) if id != r.agent => {
                        return Err(bad(
                            path,
                            format!(
                                "line {}: scene {name}: ego is agent {}, but line {line} made agent {id} the ego",
                                r.line, r.agent
                            ),
                        ));
                    }
                    _ => ego_id = Some((r.agent, r.line)),
                }
                if let Some((line, _)) = egos[f] {
                    return Err(bad(
                        path,
                        format!(
                            "line {}: scene {name} frame {}: a second ego row (first on line {line})",
                            r.line, r.frame
                        ),
                    ));
                }
                egos[f] = Some((r.line, Pose2::new(r.x, r.y, r.heading)));
                continue;
            }
            let class = r.class.expect("agent rows have a class");
            let (length, width) = r.size.unwrap_or_else(|| class.default_size());
            let state = AgentState {
                id: AgentId(r.agent),
                class,
                position: Point2::new(r.x, r.y),
                heading: r.heading,
                length,
                width,
                speed: r.speed,
            };
            if let Some((line, _)) = agents[f].insert(r.agent, (r.line, state)) {
                return Err(bad(
                    path,
                    format!(
                        "line {}: scene {name} frame {}: agent {} listed twice (also line {line})",
                        r.line, r.frame, r.agent
                    ),
                ));
            }
        }
        if let Some((id, line)) = ego_id
            && let Some((l, _)) = agents.iter().find_map(|a| a.get(&id))
        {
            return Err(bad(
                path,
                format!("line {l}: scene {name}: agent {id} is the ego on line {line} and an agent here"),
            ));
        }
        let mut frames = Vec::with_capacity(len);
        for (f, (ego, agents)) in egos.into_iter().zip(agents).enumerate() {
            let (_, ego) = ego.expect("every frame of the span has an ego row (checked above)");
            frames.push(Frame {
                time: f as f64 / opts.frame_rate,
                ego,
                agents: agents.into_values().map(|(_, s)| s).collect(),
            });
        }
        scenes.push(Scene {
            provenance: Provenance::new(&opts.dataset, &name),
            frame_rate: opts.frame_rate,
            handedness: opts.handedness,
            frames,
            map: Vec::new(),
        });
    }
    Ok(scenes)
}

fn parse_class(s: &str) -> Option<AgentClass> {
    AgentClass::from_kitti(s).or(match s.to_ascii_lowercase().as_str() {
        "car" => Some(AgentClass::Car),
        "van" => Some(AgentClass::Van),
        "truck" | "bus" => Some(AgentClass::Truck),
        "pedestrian" | "person" => Some(AgentClass::Pedestrian),
        "cyclist" | "bicycle" => Some(AgentClass::Cyclist),
        "tram" => Some(AgentClass::Tram),
        "misc" => Some(AgentClass::Misc),
        _ => None,
    })
}

/// Map layers of a GeoJSON file: per scene name (`None`: every scene) and channel.
pub type SceneLayers = BTreeMap<Option<String>, Vec<VectorLayer>>;

/// Parses a GeoJSON `FeatureCollection` of map layers (see the module docs).
pub fn parse_geojson_map(path: &Path, text: &str) -> Result<SceneLayers> {
    let doc: Value = serde_json::from_str(text).map_err(|e| bad(path, format!("line {}: not JSON: {e}", e.line())))?;
    if doc.get("type").and_then(Value::as_str) != Some("FeatureCollection") {
        return Err(bad(path, "`type`: expected \"FeatureCollection\""));
    }
    let features = doc
        .get("features")
        .and_then(Value::as_array)
        .ok_or_else(|| bad(path, "`features`: expected an array of features"))?;
    let mut out: SceneLayers = BTreeMap::new();
    for (i, f) in features.iter().enumerate() {
        let at = |key: &str| format!("features[{i}].{key}");
        let props = f
            .get("properties")
            .and_then(Value::as_object)
            .ok_or_else(|| bad(path, format!("{}: expected an object with `layer`", at("properties"))))?;
        let channel = match props.get("layer").and_then(Value::as_str) {
            Some("road") => StaticChannel::Road,
            Some("lane") => StaticChannel::Lane,
            Some("obstacles") => StaticChannel::Obstacles,
            other => {
                return Err(bad(
                    path,
                    format!("{}: {other:?}; expected \"road\", \"lane\" or \"obstacles\"", at("properties.layer")),
                ));
            }
        };
        let scene = match props.get("scene") {
            None | Some(Value::Null) => None,
            Some(Value::String(s)) => Some(s.clone()),
            Some(Value::Number(n)) => Some(n.to_string()),
            Some(_) => return Err(bad(path, format!("{}: expected a scene name", at("properties.scene")))),
        };
        let geometry = f.get("geometry").ok_or_else(|| bad(path, format!("{}: missing", at("geometry"))))?;
        let kind = geometry.get("type").and_then(Value::as_str).unwrap_or("");
        let coords =
            geometry.get("coordinates").ok_or_else(|| bad(path, format!("{}: missing", at("geometry.coordinates"))))?;
        let key = at("geometry.coordinates");
        let mut layer = VectorLayer { channel, polygons: Vec::new(), polylines: Vec::new() };
        let mut polygon = |rings: &Value, key: &str| -> Result<()> {
            let rings = rings.as_array().ok_or_else(|| bad(path, format!("{key}: expected an array of rings")))?;
            if rings.len() != 1 {
                return Err(bad(
                    path,
                    format!("{key}: {} rings; holes are not supported, split the polygon", rings.len()),
                ));
            }
            let mut vertices = points(path, &rings[0], &format!("{key}[0]"))?;
            if vertices.len() > 1 && vertices.first() == vertices.last() {
                vertices.pop();
            }
            if vertices.len() < 3 {
                return Err(bad(path, format!("{key}[0]: a ring needs at least 3 distinct vertices")));
            }
            layer.polygons.push(Polygon { vertices });
            Ok(())
        };
        match kind {
            "Polygon" => polygon(coords, &key)?,
            "MultiPolygon" => {
                for (j, p) in coords.as_array().into_iter().flatten().enumerate() {
                    polygon(p, &format!("{key}[{j}]"))?;
                }
            }
            "LineString" | "MultiLineString" => {
                let width = match props.get("width").and_then(Value::as_f64) {
                    Some(w) if w > 0.0 && w.is_finite() => w,
                    _ => {
                        return Err(bad(
                            path,
                            format!("{}: lines need a positive width in metres", at("properties.width")),
                        ));
                    }
                };
                let dash = match props.get("dash") {
                    None | Some(Value::Null) => None,
                    Some(d) => match d.as_array().map(|a| a.iter().map(Value::as_f64).collect::<Vec<_>>()).as_deref() {
                        Some([Some(on), Some(off)]) if *on > 0.0 && *off >= 0.0 => Some((*on, *off)),
                        _ => {
                            return Err(bad(path, format!("{}: expected [on, off] in metres", at("properties.dash"))));
                        }
                    },
                };
                let lines: Vec<(String, &Value)> = if kind == "LineString" {
                    vec![(key.clone(), coords)]
                } else {
                    coords
                        .as_array()
                        .into_iter()
                        .flatten()
                        .enumerate()
                        .map(|(j, l)| (format!("{key}[{j}]"), l))
                        .collect()
                };
                for (k, l) in lines {
                    let pts = points(path, l, &k)?;
                    if pts.len() < 2 {
                        return Err(bad(path, format!("{k}: a line needs at least 2 points")));
                    }
                    layer.polylines.push(Polyline { points: pts, width, dash });
                }
            }
            other => {
                return Err(bad(
                    path,
                    format!(
                        "{}: `{other}`; expected Polygon, MultiPolygon, LineString or MultiLineString",
                        at("geometry.type")
                    ),
                ));
            }
        }
        let layers = out.entry(scene).or_default();
        match layers.iter_mut().find(|l| l.channel == channel) {
            Some(l) => {
                l.polygons.extend(layer.polygons);
                l.polylines.extend(layer.polylines);
            }
            None => layers.push(layer),
        }
    }
    Ok(out)
}

fn points(path: &Path, v: &Value, key: &str) -> Result<Vec<Point2<f64>>> {
    let arr = v.as_array().ok_or_else(|| bad(path, format!("{key}: expected an array of [x, y] positions")))?;
    arr.iter()
        .enumerate()
        .map(|(i, p)| match p.as_array().map(|c| c.iter().map(Value::as_f64).collect::<Vec<_>>()).as_deref() {
            Some([Some(x), Some(y), ..]) if x.is_finite() && y.is_finite() => Ok(Point2::new(*x, *y)),
            _ => Err(bad(path, format!("{key}[{i}]: expected [x, y] in metres"))),
        })
        .collect()
}

/// Adds map layers to the scenes they name (or to all), refusing a layer for an unknown scene.
pub fn attach_layers(path: &Path, scenes: &mut [Scene], layers: SceneLayers) -> Result<()> {
    for (scene, layers) in layers {
        let targets: Vec<&mut Scene> = match &scene {
            None => scenes.iter_mut().collect(),
            Some(name) => {
                let t: Vec<&mut Scene> = scenes.iter_mut().filter(|s| &s.provenance.sequence == name).collect();
                if t.is_empty() {
                    return Err(bad(path, format!("layers for scene `{name}`, which the tracks table does not have")));
                }
                t
            }
        };
        for s in targets {
            s.map.extend(layers.iter().cloned().map(MapLayer::Vector));
        }
    }
    Ok(())
}

/// What an import wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct Imported {
    /// The manifest written.
    pub manifest: Manifest,
    /// The scenes, as the shard holds them.
    pub scenes: Vec<Scene>,
}

/// The tracks table's name inside an imported dataset folder.
const TRACKS_COPY: &str = "tracks.csv";

/// Reads a tracks table and map files and writes them as a dataset folder `out` (a manifest,
/// one shard, the sources copied). The folder is built under a temporary name and renamed, so
/// a failed import leaves nothing; an existing `out` is refused unless `replace`.
pub fn import_tracks_csv(
    tracks: &Path,
    maps: &[PathBuf],
    opts: &TracksCsvOptions,
    out: &Path,
    replace: bool,
) -> Result<Imported> {
    let csv = std::fs::read(tracks).map_err(io_err(tracks))?;
    let text = std::str::from_utf8(&csv).map_err(|_| bad(tracks, "not UTF-8 text"))?;
    let mut scenes = parse_tracks_csv(tracks, text, opts)?;
    let mut sources = vec![(String::from(TRACKS_COPY), csv)];
    for (i, m) in maps.iter().enumerate() {
        let bytes = std::fs::read(m).map_err(io_err(m))?;
        let text = std::str::from_utf8(&bytes).map_err(|_| bad(m, "not UTF-8 text"))?;
        attach_layers(m, &mut scenes, parse_geojson_map(m, text)?)?;
        sources.push((format!("map-{i}.geojson"), bytes));
    }
    if out.exists() && !replace {
        return Err(bad(out, "exists; pass --force to replace it"));
    }
    let parent = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(io_err(parent))?;
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "dataset".into());
    let tmp = parent.join(format!(".{name}.import-{}", std::process::id()));
    let result = (|| -> Result<Imported> {
        std::fs::create_dir_all(&tmp).map_err(io_err(&tmp))?;
        for (file, bytes) in &sources {
            write_atomic(&tmp.join(file), bytes)?;
        }
        let shard = ShardFile {
            format: FORMAT,
            scenario: opts.dataset.clone(),
            shard: 0,
            seed: 0,
            sumo_version: String::new(),
            cuts: Vec::new(),
            scenes,
        };
        let entry: ShardEntry = write_shard(&tmp, &shard)?;
        let files: Vec<SourceFile> =
            sources.iter().map(|(f, b)| SourceFile { file: f.clone(), sha256: sha256_hex(b) }).collect();
        let mut manifest = Manifest {
            format: FORMAT,
            name: opts.dataset.clone(),
            scenario_file: TRACKS_COPY.into(),
            scenario_sha256: files[0].sha256.clone(),
            seed: 0,
            handedness: opts.handedness,
            frame_rates_hz: vec![opts.frame_rate],
            sumo_version: "none (imported)".into(),
            generator: format!("infer-sim {} tracks-csv import", env!("CARGO_PKG_VERSION")),
            shards_planned: 1,
            shards: Vec::new(),
            scenes: 0,
            frames: 0,
            source: Some(ImportSource { format: "tracks-csv".into(), files }),
        };
        manifest.record(entry);
        write_manifest(&tmp, &manifest)?;
        Ok(Imported { manifest, scenes: shard.scenes })
    })();
    let imported = match result {
        Ok(i) => i,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e);
        }
    };
    if out.exists() {
        std::fs::remove_dir_all(out).map_err(io_err(out))?;
    }
    std::fs::rename(&tmp, out).map_err(io_err(out))?;
    Ok(imported)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts() -> TracksCsvOptions {
        TracksCsvOptions { dataset: "mine".into(), frame_rate: 10.0, handedness: Handedness::Left }
    }

    const TABLE: &str = "scene,frame,agent,ego,class,x,y,heading,length,width\n\
        a,5,0,1,,0,0,0,,\n\
        a,5,7,0,car,10,-3,3.14159,4.5,1.9\n\
        a,6,7,0,Car,9,-3,3.14159,4.5,1.9\n\
        a,6,0,1,,1,0,0,,\n\
        b,0,0,1,,0,0,0,,\n";

    #[test]
    fn rows_become_scenes_with_frames_from_the_first_row() {
        let scenes = parse_tracks_csv(Path::new("t.csv"), TABLE, &opts()).unwrap();
        assert_eq!(scenes.len(), 2);
        let a = &scenes[0];
        assert_eq!((a.provenance.sequence.as_str(), a.frames.len(), a.handedness), ("a", 2, Handedness::Left));
        assert_eq!(a.frames[1].time, 0.1);
        assert_eq!(a.frames[1].ego.position, Point2::new(1.0, 0.0));
        let car = a.frames[1].agent(AgentId(7)).unwrap();
        assert_eq!((car.position, car.length, car.class), (Point2::new(9.0, -3.0), 4.5, AgentClass::Car));
    }

    #[test]
    fn errors_name_the_line_and_column() {
        let cases = [
            (TABLE.replace("10,-3", "ten,-3"), "line 3: `x` is `ten`"),
            (TABLE.replace("a,6,0,1,,1,0,0,,\n", ""), "scene a frame 6: no ego row"),
            (
                TABLE.replace("a,6,7,0,Car", "a,5,7,0,Car"),
                "line 4: scene a frame 5: agent 7 listed twice (also line 3)",
            ),
            (TABLE.replace("class", "klass"), "line 1: unknown column `klass`"),
            (TABLE.replace("Car", "boat"), "line 4: unknown class `boat`"),
            (TABLE.replace("4.5,1.9\na,6", ",1.9\na,6"), "line 3: give both `length` and `width`"),
        ];
        for (text, want) in cases {
            let e = parse_tracks_csv(Path::new("t.csv"), &text, &opts()).unwrap_err().to_string();
            assert!(e.starts_with("t.csv: ") && e.contains(want), "{e} should contain {want}");
        }
    }

    #[test]
    fn times_must_fall_on_the_frame_grid() {
        let t = "scene,time,agent,ego,x,y,heading\ns,0.0,1,1,0,0,0\ns,0.1,1,1,1,0,0\n";
        assert_eq!(parse_tracks_csv(Path::new("t.csv"), t, &opts()).unwrap()[0].frames.len(), 2);
        let e = parse_tracks_csv(Path::new("t.csv"), &t.replace("0.1,", "0.13,"), &opts()).unwrap_err();
        assert!(e.to_string().contains("line 3: time 0.13 s is not on the 10 Hz frame grid"), "{e}");
    }

    const MAP: &str = r#"{"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"layer": "road"},
         "geometry": {"type": "Polygon", "coordinates": [[[0, -5], [50, -5], [50, 5], [0, 5], [0, -5]]]}},
        {"type": "Feature", "properties": {"layer": "lane", "scene": "a", "width": 0.15, "dash": [3, 6]},
         "geometry": {"type": "LineString", "coordinates": [[0, 0], [50, 0]]}}]}"#;

    #[test]
    fn geojson_layers_attach_to_their_scenes() {
        let mut scenes = parse_tracks_csv(Path::new("t.csv"), TABLE, &opts()).unwrap();
        let layers = parse_geojson_map(Path::new("m.geojson"), MAP).unwrap();
        attach_layers(Path::new("m.geojson"), &mut scenes, layers).unwrap();
        assert_eq!((scenes[0].map.len(), scenes[1].map.len()), (2, 1));
        let MapLayer::Vector(road) = &scenes[1].map[0] else { panic!("a vector layer") };
        assert_eq!((road.channel, road.polygons[0].vertices.len()), (StaticChannel::Road, 4));
    }

    #[test]
    fn geojson_errors_name_the_feature_and_key() {
        let cases = [
            (MAP.replace("\"road\"", "\"grass\""), "features[0].properties.layer"),
            (MAP.replace("\"width\": 0.15, ", ""), "features[1].properties.width"),
            (MAP.replace("[[[0, -5]", "[[[0, -5]], [[1, 1], [2, 2], [1, 2]], [[0, -5]"), "holes are not supported"),
            (MAP.replace("[[0, 0], [50, 0]]", "[[0, 0], [50]]"), "features[1].geometry.coordinates[1]"),
        ];
        for (text, want) in cases {
            let e = parse_geojson_map(Path::new("m.geojson"), &text).unwrap_err().to_string();
            assert!(e.starts_with("m.geojson: ") && e.contains(want), "{e} should contain {want}");
        }
        let mut scenes = parse_tracks_csv(Path::new("t.csv"), TABLE, &opts()).unwrap();
        let layers =
            parse_geojson_map(Path::new("m.geojson"), &MAP.replace("\"scene\": \"a\"", "\"scene\": \"z\"")).unwrap();
        let e = attach_layers(Path::new("m.geojson"), &mut scenes, layers).unwrap_err();
        assert!(e.to_string().contains("scene `z`, which the tracks table does not have"), "{e}");
    }

    #[test]
    fn a_failed_import_leaves_nothing_and_a_good_one_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("t.csv");
        std::fs::write(&csv, TABLE).unwrap();
        let out = dir.path().join("ds");
        let missing = [dir.path().join("none.geojson")];
        assert!(import_tracks_csv(&csv, &missing, &opts(), &out, false).is_err());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "only the table is left");
        let map = dir.path().join("m.geojson");
        std::fs::write(&map, MAP).unwrap();
        let s = import_tracks_csv(&csv, std::slice::from_ref(&map), &opts(), &out, false).unwrap();
        assert_eq!((s.manifest.scenes, s.manifest.frames), (2, 3));
        let (m, scenes) = crate::synth::load_dataset(&out).unwrap();
        assert_eq!(m, s.manifest);
        assert_eq!(scenes, s.scenes, "what the import returns is what the shard holds");
        assert_eq!(scenes[0].map.len(), 2);
        let e = import_tracks_csv(&csv, &[map], &opts(), &out, false).unwrap_err();
        assert!(e.to_string().contains("exists; pass --force"), "{e}");
    }
}
