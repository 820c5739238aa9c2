//! Parsers for the KITTI tracking files (labels, poses, detections) and the raw drives.
//!
//! Each parser checks the column count and number syntax of every line and reports the file
//! and line of the first problem.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use crate::error::{EvalError, Result};

/// A KITTI file's text. An empty one is refused: every file of the layout lists something
/// (an emptied detection file read as "nothing detected" changed `infer track` silently).
fn read(path: &Path) -> Result<String> {
    let text = std::fs::read_to_string(path).map_err(|e| EvalError::io(path, e))?;
    if text.trim().is_empty() {
        return Err(EvalError::invalid(path, "empty file (no rows): a truncated copy?"));
    }
    Ok(text)
}

fn num(path: &Path, line: usize, col: usize, s: &str) -> Result<f64> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| EvalError::parse(path, line, format!("column {}: '{s}' is not a number", col + 1)))?;
    if !v.is_finite() {
        return Err(EvalError::parse(path, line, format!("column {}: '{s}' is not finite", col + 1)));
    }
    Ok(v)
}

fn int(path: &Path, line: usize, col: usize, s: &str) -> Result<i64> {
    s.trim().parse().map_err(|_| EvalError::parse(path, line, format!("column {}: '{s}' is not an integer", col + 1)))
}

/// One object of a `label_02` file (DontCare lines are dropped by the parser).
#[derive(Clone, Debug, PartialEq)]
pub struct LabelRow {
    /// Frame index.
    pub frame: usize,
    /// Track id, unique within the sequence.
    pub track_id: u32,
    /// KITTI class name.
    pub class: String,
    /// Box height, width, length in metres.
    pub hwl: [f64; 3],
    /// Bottom centre in camera-2 coordinates (x right, y down, z forward), metres.
    pub xyz: [f64; 3],
    /// Yaw around the camera's y axis; 0 = length along +x.
    pub ry: f64,
}

/// Parses a KITTI tracking label file (`frame track_id type truncated occluded alpha x1 y1 x2
/// y2 h w l x y z ry`, 17 columns, an 18th score column allowed).
pub fn parse_labels(path: &Path) -> Result<Vec<LabelRow>> {
    let text = read(path)?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let ln = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let cols: Vec<&str> = line.split_whitespace().collect();
        if cols.len() != 17 && cols.len() != 18 {
            return Err(EvalError::parse(path, ln, format!("expected 17 columns, found {}", cols.len())));
        }
        if cols[2] == "DontCare" {
            continue;
        }
        let frame = int(path, ln, 0, cols[0])?;
        let track = int(path, ln, 1, cols[1])?;
        if frame < 0 || track < 0 {
            return Err(EvalError::parse(path, ln, "negative frame or track id on an object that is not DontCare"));
        }
        let f = |c: usize| num(path, ln, c, cols[c]);
        rows.push(LabelRow {
            frame: frame as usize,
            track_id: track as u32,
            class: cols[2].to_string(),
            hwl: [f(10)?, f(11)?, f(12)?],
            xyz: [f(13)?, f(14)?, f(15)?],
            ry: f(16)?,
        });
    }
    Ok(rows)
}

/// Parses a pose file: one row-major 3x4 camera-to-world matrix `[R | t]` per line.
pub fn parse_poses(path: &Path) -> Result<Vec<[f64; 12]>> {
    let text = read(path)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let cols: Vec<&str> = line.split_whitespace().collect();
        if cols.len() != 12 {
            return Err(EvalError::parse(path, i + 1, format!("expected 12 numbers, found {}", cols.len())));
        }
        let mut m = [0.0; 12];
        for (k, c) in cols.iter().enumerate() {
            m[k] = num(path, i + 1, k, c)?;
        }
        out.push(m);
    }
    Ok(out)
}

/// One detection of a `det_02_pointrcnn` file.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectionRow {
    /// Frame index.
    pub frame: usize,
    /// Detector class code (2 = Car).
    pub class_code: i64,
    /// Detector confidence.
    pub score: f64,
    /// Box height, width, length.
    pub hwl: [f64; 3],
    /// Bottom centre in camera-2 coordinates.
    pub xyz: [f64; 3],
    /// Yaw around the camera's y axis.
    pub ry: f64,
}

/// Parses a detection file (`frame, type, x1, y1, x2, y2, score, h, w, l, x, y, z, ry, alpha`).
pub fn parse_detections(path: &Path) -> Result<Vec<DetectionRow>> {
    let text = read(path)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let ln = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let cols: Vec<&str> = line.split(',').collect();
        if cols.len() != 15 {
            return Err(EvalError::parse(
                path,
                ln,
                format!("expected 15 comma-separated values, found {}", cols.len()),
            ));
        }
        let frame = int(path, ln, 0, cols[0])?;
        if frame < 0 {
            return Err(EvalError::parse(path, ln, "negative frame"));
        }
        let f = |c: usize| num(path, ln, c, cols[c]);
        out.push(DetectionRow {
            frame: frame as usize,
            class_code: int(path, ln, 1, cols[1])?,
            score: f(6)?,
            hwl: [f(7)?, f(8)?, f(9)?],
            xyz: [f(10)?, f(11)?, f(12)?],
            ry: f(13)?,
        });
    }
    Ok(out)
}

/// The `trajectory` field: `[[x...], [y...]]`, or a bare `[x, y]` for a one-frame track
/// (both occur in the file).
#[derive(Clone, Debug, Deserialize)]
#[serde(untagged)]
enum RawTrajectory {
    Series([Vec<f64>; 2]),
    Point([f64; 2]),
}

impl From<RawTrajectory> for [Vec<f64>; 2] {
    fn from(t: RawTrajectory) -> Self {
        match t {
            RawTrajectory::Series(s) => s,
            RawTrajectory::Point([x, y]) => [vec![x], vec![y]],
        }
    }
}

/// One track of a raw drive in `trajectories.json`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTrack {
    /// `[[x...], [y...]]` in the drive's world frame (image axes: y grows downwards).
    #[serde(deserialize_with = "trajectory")]
    pub trajectory: [Vec<f64>; 2],
    /// Class name.
    pub cls: String,
    /// First frame.
    pub start: usize,
    /// Last frame, inclusive.
    pub end: usize,
}

fn trajectory<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<[Vec<f64>; 2], D::Error> {
    RawTrajectory::deserialize(d).map(Into::into)
}

/// `trajectories.json`: drive -> track name -> track.
pub type RawDrives = BTreeMap<String, BTreeMap<String, RawTrack>>;

/// Parses and checks `trajectories.json` (every track needs `end - start + 1` points per axis
/// and a `track_0` ego per drive).
pub fn parse_raw_drives(path: &Path) -> Result<RawDrives> {
    let text = read(path)?;
    let drives: RawDrives = serde_json::from_str(&text)
        .map_err(|e| EvalError::parse(path, e.line(), format!("column {}: {e}", e.column())))?;
    for (drive, tracks) in &drives {
        if !tracks.contains_key("track_0") {
            return Err(EvalError::invalid(path, format!("drive {drive} has no track_0 (the ego vehicle)")));
        }
        for (name, t) in tracks {
            let n = t.end.checked_sub(t.start).map(|d| d + 1);
            if n != Some(t.trajectory[0].len()) || n != Some(t.trajectory[1].len()) {
                return Err(EvalError::invalid(
                    path,
                    format!(
                        "{drive}/{name}: frames {}..={} need {} points per axis, found {} and {}",
                        t.start,
                        t.end,
                        n.map_or("a non-negative number of".to_string(), |n| n.to_string()),
                        t.trajectory[0].len(),
                        t.trajectory[1].len()
                    ),
                ));
            }
            if t.trajectory.iter().flatten().any(|v| !v.is_finite()) {
                return Err(EvalError::invalid(path, format!("{drive}/{name}: non-finite coordinate")));
            }
        }
    }
    Ok(drives)
}

/// Loads an 8-bit single-channel class map.
pub fn load_class_map(path: &Path) -> Result<infer_sim::ClassRaster> {
    let img = image::open(path).map_err(|e| match e {
        image::ImageError::IoError(io) => EvalError::io(path, io),
        other => EvalError::invalid(path, format!("not a readable PNG: {other}")),
    })?;
    let image::DynamicImage::ImageLuma8(gray) = img else {
        return Err(EvalError::invalid(
            path,
            format!("expected an 8-bit single-channel class map, found {:?}", img.color()),
        ));
    };
    Ok(infer_sim::ClassRaster { width: gray.width() as usize, height: gray.height() as usize, data: gray.into_raw() })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &tempfile::TempDir, name: &str, text: &str) -> std::path::PathBuf {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn labels_skip_dontcare_and_parse_boxes() {
        let d = tempfile::tempdir().unwrap();
        let p = write(
            &d,
            "l.txt",
            "0 -1 DontCare -1 -1 -10 1 2 3 4 -1000 -1000 -1000 -10 -1 -1 -1\n\
             3 5 Van 0 0 -1.79 296.7 161.7 455.2 292.3 2.0 1.82 4.43 -4.55 1.85 13.41 -2.11\n",
        );
        let rows = parse_labels(&p).unwrap();
        assert_eq!(rows.len(), 1);
        assert_eq!((rows[0].frame, rows[0].track_id, rows[0].class.as_str()), (3, 5, "Van"));
        assert_eq!(rows[0].xyz, [-4.55, 1.85, 13.41]);
        assert_eq!(rows[0].hwl, [2.0, 1.82, 4.43]);
    }

    #[test]
    fn malformed_lines_name_file_line_and_column() {
        let d = tempfile::tempdir().unwrap();
        let p = write(&d, "0003.txt", "0 1 Car 0 0 0 1 2 3 4 1 1 1 1 1 1 1\n0 2 Car 0 0 0 1 2 3 4 1 1 x 1 1 1 1\n");
        let msg = parse_labels(&p).unwrap_err().to_string();
        assert!(msg.ends_with("0003.txt:2: column 13: 'x' is not a number"), "{msg}");
        let p = write(&d, "p.txt", "1 0 0 0 0 1 0 0 0 0 1\n");
        let msg = parse_poses(&p).unwrap_err().to_string();
        assert!(msg.ends_with("p.txt:1: expected 12 numbers, found 11"), "{msg}");
        let p = write(&d, "det.txt", "0,2,1,2,3,4,0.9,1,1,1,1,1,1,1\n");
        assert!(parse_detections(&p).unwrap_err().to_string().contains("det.txt:1: expected 15"));
        let p = write(&d, "0007.txt", "\n");
        let msg = parse_labels(&p).unwrap_err().to_string();
        assert!(msg.contains("0007.txt") && msg.contains("empty file"), "{msg}");
        // An emptied detection file is no "nothing detected".
        let p = write(&d, "0008.txt", "");
        assert!(parse_detections(&p).unwrap_err().to_string().contains("0008.txt: empty file"));
        let missing = d.path().join("nope.txt");
        assert!(
            parse_poses(&missing).unwrap_err().to_string().starts_with(&format!("cannot read {}", missing.display()))
        );
    }

    #[test]
    fn raw_drives_check_point_counts() {
        let d = tempfile::tempdir().unwrap();
        let ok = r#"{"d": {"track_0": {"trajectory": [[0, 1], [0, 0]], "cls": "Car", "start": 3, "end": 4},
                             "track_1": {"trajectory": [7.5, 2.5], "cls": "Van", "start": 4, "end": 4}}}"#;
        let drives = parse_raw_drives(&write(&d, "ok.json", ok)).unwrap();
        assert_eq!(drives["d"]["track_0"].start, 3);
        assert_eq!(drives["d"]["track_1"].trajectory, [vec![7.5], vec![2.5]]);
        let bad = r#"{"d": {"track_0": {"trajectory": [[0, 1], [0]], "cls": "Car", "start": 3, "end": 4}}}"#;
        let msg = parse_raw_drives(&write(&d, "bad.json", bad)).unwrap_err().to_string();
        assert!(msg.contains("d/track_0: frames 3..=4 need 2 points per axis, found 2 and 1"), "{msg}");
        let broken = "{\"d\": {\n  \"track_0\": {\"trajectory\": 5}}}";
        let msg = parse_raw_drives(&write(&d, "broken.json", broken)).unwrap_err().to_string();
        assert!(msg.contains("broken.json:2:"), "{msg}");
        let no_ego = r#"{"d": {"track_3": {"trajectory": [[0], [0]], "cls": "Car", "start": 0, "end": 0}}}"#;
        assert!(parse_raw_drives(&write(&d, "e.json", no_ego)).unwrap_err().to_string().contains("no track_0"));
    }
}
