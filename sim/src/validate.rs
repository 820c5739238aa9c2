//! Checking scene documents a user wrote (`infer data validate`): the JSON form of a [`Scene`]
//! against its schema (`schemas/scene.schema.json`, generated from these types by
//! [`scene_schema`]), then what a schema cannot say (times in order, unique agent ids, positive
//! sizes, georeferences that cover every frame). Every problem names its path inside the
//! document, such as `frames[3].agents[0].length`.

use std::collections::HashSet;
use std::path::Path;

use serde_json::Value;

use crate::error::{Result, SimError};
use crate::scene::{Georef, MapLayer, Scene};

/// Version of the scene document (the shard format it is stored in).
pub const SCENE_FORMAT: u32 = crate::synth::shard::FORMAT;

/// The JSON Schema of a scene document, generated from the types so it cannot drift; the
/// committed `schemas/scene.schema.json` is this text (a test checks it).
pub fn scene_schema() -> String {
    let mut schema = schemars::schema_for!(Scene);
    schema.insert("title".into(), format!("infer scene document, format {SCENE_FORMAT}").into());
    let mut text = serde_json::to_string_pretty(&schema).expect("a schema serialises");
    text.push('\n');
    text
}

/// One thing wrong with a document: where (a JSON path such as `frames[2].ego.heading`) and what.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Problem {
    /// Path inside the document (`""` for the document itself).
    pub at: String,
    /// What is wrong.
    pub message: String,
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.at.is_empty() { write!(f, "{}", self.message) } else { write!(f, "{}: {}", self.at, self.message) }
    }
}

/// Parses a scene document: a type error is one problem at its path; keys the format does
/// not have (a typo would otherwise be ignored) are problems too.
pub fn parse_scene(path: &Path, text: &str) -> Result<std::result::Result<Scene, Vec<Problem>>> {
    let value: Value = serde_json::from_str(text)
        .map_err(|e| SimError::Input { path: path.into(), message: format!("line {}: not JSON: {e}", e.line()) })?;
    let scene: Scene = match serde_path_to_error::deserialize(&value) {
        Ok(s) => s,
        Err(e) => {
            let at = e.path().to_string();
            return Ok(Err(vec![Problem {
                at: if at == "." { String::new() } else { at },
                message: e.into_inner().to_string(),
            }]));
        }
    };
    let back = serde_json::to_value(&scene).expect("scenes serialise");
    let mut problems = Vec::new();
    unknown_keys(&value, &back, "", &mut problems);
    Ok(if problems.is_empty() { Ok(scene) } else { Err(problems) })
}

/// Keys of `given` that the re-serialised `known` lacks (the run-length raster is stored in its
/// own form, so both sides are compared as written).
fn unknown_keys(given: &Value, known: &Value, at: &str, out: &mut Vec<Problem>) {
    match (given, known) {
        (Value::Object(g), Value::Object(k)) => {
            for (key, v) in g {
                let here = if at.is_empty() { key.clone() } else { format!("{at}.{key}") };
                match k.get(key) {
                    Some(kv) => unknown_keys(v, kv, &here, out),
                    None if key == "$schema" && at.is_empty() => {}
                    None => out.push(Problem { at: here, message: "unknown key (not in the scene format)".into() }),
                }
            }
        }
        (Value::Array(g), Value::Array(k)) => {
            for (i, (gv, kv)) in g.iter().zip(k).enumerate() {
                unknown_keys(gv, kv, &format!("{at}[{i}]"), out);
            }
        }
        _ => {}
    }
}

/// What `infer data validate` reports for one path: how many scenes it holds and every problem,
/// each with where it is (`scene 3 (s1)`, `scenes[0]`, or nothing for a single document).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct PathReport {
    /// Scenes read.
    pub scenes: usize,
    /// `(where, problem)`, in order.
    pub problems: Vec<(String, Problem)>,
}

/// Validates a scene document (`.json`), a shard (`.json.gz`) or a dataset folder (its manifest
/// and every shard, hash-checked). An unreadable file is an error; a readable one with problems
/// is a report listing them.
pub fn validate_path(path: &Path) -> Result<PathReport> {
    let mut r = PathReport::default();
    let check = |at: String, scene: &Scene, r: &mut PathReport| {
        r.problems.extend(scene_problems(scene).into_iter().map(|p| (at.clone(), p)));
        r.scenes += 1;
    };
    if path.is_dir() {
        let (manifest, scenes) = crate::synth::load_dataset(path)?;
        for (i, s) in scenes.iter().enumerate() {
            check(format!("scene {i} ({})", s.provenance.sequence), s, &mut r);
        }
        if scenes.iter().any(|s| s.handedness != manifest.handedness) {
            let p = Problem { at: "manifest.handedness".into(), message: "differs from a scene's".into() };
            r.problems.push((String::new(), p));
        }
    } else if path.to_string_lossy().ends_with(".json.gz") {
        let shard = crate::synth::shard::read_shard(path, None)?;
        for (i, s) in shard.scenes.iter().enumerate() {
            check(format!("scenes[{i}]"), s, &mut r);
        }
    } else {
        let text = std::fs::read_to_string(path).map_err(crate::error::io_err(path))?;
        match parse_scene(path, &text)? {
            Ok(scene) => check(String::new(), &scene, &mut r),
            Err(p) => r.problems.extend(p.into_iter().map(|p| (String::new(), p))),
        }
    }
    Ok(r)
}

/// What the schema cannot check: every problem of `scene`, in document order.
pub fn scene_problems(scene: &Scene) -> Vec<Problem> {
    let mut out = Vec::new();
    let mut bad = |at: String, message: String| out.push(Problem { at, message });
    if !(scene.frame_rate.is_finite() && scene.frame_rate > 0.0) {
        bad("frame_rate".into(), format!("{} must be a positive number of frames per second", scene.frame_rate));
    }
    if scene.frames.is_empty() {
        bad("frames".into(), "a scene needs at least one frame".into());
    }
    let mut last_time = f64::NEG_INFINITY;
    for (i, f) in scene.frames.iter().enumerate() {
        if !f.time.is_finite() || f.time <= last_time {
            bad(format!("frames[{i}].time"), format!("{} s: times must be finite and increase", f.time));
        }
        last_time = f.time;
        if !(f.ego.position.iter().all(|v| v.is_finite()) && f.ego.heading.is_finite()) {
            bad(format!("frames[{i}].ego"), "the ego pose must be finite".into());
        }
        let mut seen = HashSet::new();
        for (j, a) in f.agents.iter().enumerate() {
            let at = format!("frames[{i}].agents[{j}]");
            if !seen.insert(a.id) {
                bad(format!("{at}.id"), format!("agent {} appears twice in this frame", a.id.0));
            }
            if !(a.position.iter().all(|v| v.is_finite()) && a.heading.is_finite()) {
                bad(format!("{at}.position"), "position and heading must be finite".into());
            }
            if !(a.length.is_finite() && a.length > 0.0 && a.width.is_finite() && a.width > 0.0) {
                bad(format!("{at}.length"), format!("footprint {} x {} m must be positive", a.length, a.width));
            }
            if a.speed.is_some_and(|s| !s.is_finite()) {
                bad(format!("{at}.speed"), "speed must be finite when given".into());
            }
        }
    }
    for (i, layer) in scene.map.iter().enumerate() {
        match layer {
            MapLayer::Vector(v) => {
                for (j, p) in v.polygons.iter().enumerate() {
                    if p.vertices.len() < 3 || p.vertices.iter().any(|q| !q.iter().all(|c| c.is_finite())) {
                        bad(
                            format!("map[{i}].Vector.polygons[{j}]"),
                            "a polygon needs 3 or more finite vertices".into(),
                        );
                    }
                }
                for (j, l) in v.polylines.iter().enumerate() {
                    let at = format!("map[{i}].Vector.polylines[{j}]");
                    if l.points.len() < 2 || l.points.iter().any(|q| !q.iter().all(|c| c.is_finite())) {
                        bad(at.clone(), "a polyline needs 2 or more finite points".into());
                    }
                    if !(l.width.is_finite() && l.width > 0.0) {
                        bad(format!("{at}.width"), format!("{} m must be positive", l.width));
                    }
                    if l.dash.is_some_and(|(on, off)| !(on > 0.0 && off >= 0.0)) {
                        bad(format!("{at}.dash"), "[on, off] must be positive lengths".into());
                    }
                }
            }
            MapLayer::Raster(r) => {
                if let Georef::PerFrame(v) = &r.georef
                    && v.len() < scene.frames.len()
                {
                    bad(
                        format!("map[{i}].Raster.georef.PerFrame"),
                        format!("{} georeferences for {} frames", v.len(), scene.frames.len()),
                    );
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn doc() -> Value {
        serde_json::json!({
            "provenance": {"dataset": "mine", "sequence": "0", "seed": null, "transforms": []},
            "frame_rate": 10.0, "handedness": "left", "map": [],
            "frames": [
                {"time": 0.0, "ego": {"position": [0.0, 0.0], "heading": 0.0},
                 "agents": [{"id": 3, "class": "Car", "position": [10.0, 2.0], "heading": 0.0,
                             "length": 4.5, "width": 1.9, "speed": 8.0}]},
                {"time": 0.1, "ego": {"position": [1.0, 0.0], "heading": 0.0}, "agents": []}
            ]
        })
    }

    fn problems(v: &Value) -> Vec<String> {
        let parsed = parse_scene(Path::new("s.json"), &v.to_string()).unwrap();
        match parsed {
            Ok(scene) => scene_problems(&scene).iter().map(ToString::to_string).collect(),
            Err(p) => p.iter().map(ToString::to_string).collect(),
        }
    }

    #[test]
    fn a_good_document_has_no_problems() {
        assert_eq!(problems(&doc()), Vec::<String>::new());
    }

    #[test]
    fn problems_name_their_path_in_the_document() {
        let mut v = doc();
        v["frames"][0]["agents"][0]["length"] = "long".into();
        assert_eq!(problems(&v), ["frames[0].agents[0].length: invalid type: string \"long\", expected f32"]);
        let mut v = doc();
        v["frames"][1]["ego"]["heding"] = 0.0.into();
        assert_eq!(problems(&v), ["frames[1].ego.heding: unknown key (not in the scene format)"]);
        let mut v = doc();
        v["frames"][1]["time"] = 0.0.into();
        v["frames"][0]["agents"][0]["width"] = 0.0.into();
        assert_eq!(
            problems(&v),
            [
                "frames[0].agents[0].length: footprint 4.5 x 0 m must be positive",
                "frames[1].time: 0 s: times must be finite and increase"
            ]
        );
    }

    #[test]
    fn the_committed_schema_is_the_generated_one() {
        let committed = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../schemas/scene.schema.json"))
            .expect("schemas/scene.schema.json is committed");
        assert!(
            committed == scene_schema(),
            "schemas/scene.schema.json is stale: regenerate it with `infer data schema > schemas/scene.schema.json`"
        );
    }
}
