//! Predictions made elsewhere, scored by the same suite (`infer eval --predictions FILE`).
//!
//! Positions are world metres (the scene's frame, as `infer export`'s `index.json` gives the
//! observed states); the suite moves each into its step's scoring view. Tracks are keyed by
//! `(sequence, vehicle, first_frame)`, as in `index.json` and `infer eval --per-track`.
//!
//! * JSON: `{"predictor": "name", "tracks": [{"sequence": "0001", "vehicle": 63,
//!   "first_frame": 217, "trajectories": [[[x, y], ...one per future step], ...ranked]}]}`
//! * CSV: a header `sequence,vehicle,first_frame,rank,step,x,y`, then one row per position
//!   (`rank` 0 is the top-1 hypothesis, `step` 0 the first future frame).
//!
//! [`Recorder`] writes any predictor's predictions in the JSON form (`infer eval
//! --save-predictions`), so a run can be rescored, ensembled or plotted elsewhere.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

use crate::episodes::TrackKey as Key;
use crate::error::{EvalError, Result};
use crate::predictor::{Prediction, Predictor, Query};

/// A file of predictions as a [`Predictor`].
pub struct ExternalPredictions {
    name: String,
    path: PathBuf,
    tracks: HashMap<Key, Vec<Vec<Point2<f64>>>>,
}

#[derive(Deserialize, Serialize)]
struct JsonFile {
    predictor: Option<String>,
    tracks: Vec<JsonTrack>,
}

#[derive(Deserialize, Serialize)]
struct JsonTrack {
    sequence: String,
    vehicle: u32,
    first_frame: usize,
    trajectories: Vec<Vec<[f64; 2]>>,
}

impl ExternalPredictions {
    /// Reads a `.json` or `.csv` file of predictions.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| EvalError::Io { path: path.into(), source: e })?;
        let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("external").to_string();
        let (name, tracks) = match path.extension().and_then(|e| e.to_str()) {
            Some("json") => {
                let f: JsonFile =
                    serde_json::from_str(&text).map_err(|e| EvalError::parse(path, e.line(), e.to_string()))?;
                let mut tracks = HashMap::new();
                for t in f.tracks {
                    let key = (t.sequence, t.vehicle, t.first_frame);
                    if tracks.contains_key(&key) {
                        return Err(EvalError::invalid(path, format!("track {} listed twice", show(&key))));
                    }
                    let trajs =
                        t.trajectories.iter().map(|h| h.iter().map(|p| Point2::new(p[0], p[1])).collect()).collect();
                    tracks.insert(key, trajs);
                }
                (f.predictor.unwrap_or(stem), tracks)
            }
            Some("csv") => (stem, parse_csv(path, &text)?),
            _ => return Err(EvalError::invalid(path, "predictions must be a .json or .csv file")),
        };
        Ok(Self { name, path: path.into(), tracks })
    }

    /// Whether the file holds no track.
    pub fn is_empty(&self) -> bool {
        self.tracks.is_empty()
    }

    /// Refuses a file with a track that is none of `scenes`' (an unknown sequence, or a
    /// vehicle absent from the track's first frame): such a track would be ignored silently,
    /// and it usually means the file was made for other data or another frame rate.
    pub fn check_tracks(&self, scenes: &[infer_sim::Scene]) -> Result<()> {
        let by_name: HashMap<&str, &infer_sim::Scene> =
            scenes.iter().map(|s| (s.provenance.sequence.as_str(), s)).collect();
        let mut unknown: Vec<&Key> = self
            .tracks
            .keys()
            .filter(|k| {
                let present = by_name
                    .get(k.0.as_str())
                    .and_then(|s| s.frames.get(k.2))
                    .and_then(|f| f.agent(infer_sim::AgentId(k.1)));
                present.is_none()
            })
            .collect();
        unknown.sort();
        match unknown.first() {
            None => Ok(()),
            Some(first) => Err(EvalError::invalid(
                &self.path,
                format!(
                    "{} of its {} tracks name no vehicle of the data scored (no such sequence, or the vehicle is not in that first frame), e.g. track {}: is it for other data or another frame rate?",
                    unknown.len(),
                    self.tracks.len(),
                    show(first)
                ),
            )),
        }
    }
}

fn show(key: &Key) -> String {
    format!("(sequence {}, vehicle {}, first frame {})", key.0, key.1, key.2)
}

fn parse_csv(path: &Path, text: &str) -> Result<HashMap<Key, Vec<Vec<Point2<f64>>>>> {
    const HEADER: &str = "sequence,vehicle,first_frame,rank,step,x,y";
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    match lines.next() {
        Some((_, h)) if h.trim() == HEADER => {}
        _ => return Err(EvalError::parse(path, 1, format!("expected the header {HEADER}"))),
    }
    let mut cells: HashMap<Key, Vec<Vec<Option<Point2<f64>>>>> = HashMap::new();
    for (i, line) in lines {
        let ln = i + 1;
        let c: Vec<&str> = line.split(',').map(str::trim).collect();
        if c.len() != 7 {
            return Err(EvalError::parse(path, ln, format!("expected 7 columns, found {}", c.len())));
        }
        let int = |j: usize| {
            c[j].parse::<usize>()
                .map_err(|_| EvalError::parse(path, ln, format!("column {}: '{}' is not a count", j + 1, c[j])))
        };
        let num = |j: usize| {
            c[j].parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| EvalError::parse(path, ln, format!("column {}: '{}' is not a number", j + 1, c[j])))
        };
        let vehicle = u32::try_from(int(1)?).map_err(|_| EvalError::parse(path, ln, "vehicle id too large"))?;
        let key = (c[0].to_string(), vehicle, int(2)?);
        let (rank, step) = (int(3)?, int(4)?);
        let hyps = cells.entry(key).or_default();
        if hyps.len() <= rank {
            hyps.resize(rank + 1, Vec::new());
        }
        if hyps[rank].len() <= step {
            hyps[rank].resize(step + 1, None);
        }
        if hyps[rank][step].replace(Point2::new(num(5)?, num(6)?)).is_some() {
            return Err(EvalError::parse(path, ln, format!("rank {rank} step {step} given twice for this track")));
        }
    }
    cells
        .into_iter()
        .map(|(key, hyps)| {
            let trajs = hyps
                .into_iter()
                .enumerate()
                .map(|(r, h)| {
                    h.into_iter()
                        .enumerate()
                        .map(|(s, p)| {
                            p.ok_or_else(|| {
                                EvalError::invalid(path, format!("track {}: rank {r} has no step {s}", show(&key)))
                            })
                        })
                        .collect::<Result<Vec<_>>>()
                })
                .collect::<Result<Vec<_>>>()?;
            Ok((key, trajs))
        })
        .collect()
}

impl Predictor for ExternalPredictions {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn predict(&self, q: &Query) -> Result<Prediction> {
        let ep = q.episode();
        let key = ep.track_key();
        let trajs = self.tracks.get(&key).ok_or_else(|| {
            EvalError::invalid(
                &self.path,
                format!("no predictions for track {} (every scored track needs one)", show(&key)),
            )
        })?;
        if trajs.is_empty() {
            return Err(EvalError::invalid(&self.path, format!("track {}: no trajectory", show(&key))));
        }
        let n = q.future_len();
        let trajectories = trajs
            .iter()
            .enumerate()
            .map(|(r, t)| {
                if t.len() != n {
                    return Err(EvalError::invalid(
                        &self.path,
                        format!("track {}: rank {r} has {} steps, the track has {n} future steps", show(&key), t.len()),
                    ));
                }
                Ok(t.iter().enumerate().map(|(k, p)| q.to_scoring(k, *p)).collect())
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Prediction { trajectories, heatmaps: None })
    }
}

/// A predictor that keeps what `inner` predicts, in world metres, for [`Recorder::to_json`].
pub struct Recorder<'a> {
    inner: &'a dyn Predictor,
    seen: Mutex<BTreeMap<Key, Vec<Vec<[f64; 2]>>>>,
}

impl<'a> Recorder<'a> {
    /// Records `inner`'s predictions.
    pub fn new(inner: &'a dyn Predictor) -> Self {
        Self { inner, seen: Mutex::new(BTreeMap::new()) }
    }

    /// The recorded predictions as the JSON that [`ExternalPredictions::load`] reads, tracks in
    /// key order.
    pub fn to_json(&self) -> String {
        let seen = self.seen.lock().expect("no panic while recording");
        let tracks = seen
            .iter()
            .map(|((sequence, vehicle, first_frame), t)| JsonTrack {
                sequence: sequence.clone(),
                vehicle: *vehicle,
                first_frame: *first_frame,
                trajectories: t.clone(),
            })
            .collect();
        let mut text = serde_json::to_string(&JsonFile { predictor: Some(self.inner.name()), tracks })
            .expect("predictions serialise");
        text.push('\n');
        text
    }
}

impl Predictor for Recorder<'_> {
    fn name(&self) -> String {
        self.inner.name()
    }

    fn predict(&self, q: &Query) -> Result<Prediction> {
        let p = self.inner.predict(q)?;
        self.record(q, &p);
        Ok(p)
    }

    fn predict_batch(&self, queries: &[Query]) -> Vec<Result<Prediction>> {
        let preds = self.inner.predict_batch(queries);
        for (q, p) in queries.iter().zip(&preds) {
            if let Ok(p) = p {
                self.record(q, p);
            }
        }
        preds
    }

    fn batch_size(&self) -> usize {
        self.inner.batch_size()
    }
}

impl Recorder<'_> {
    /// Keeps `p`'s positions (world metres) under `q`'s track key.
    fn record(&self, q: &Query, p: &Prediction) {
        let ep = q.episode();
        let world: Vec<Vec<[f64; 2]>> = p
            .trajectories
            .iter()
            .map(|t| {
                t.iter()
                    .enumerate()
                    .map(|(k, local)| {
                        let w = q.scoring_pose(k).to_world(*local);
                        [w.x, w.y]
                    })
                    .collect()
            })
            .collect();
        self.seen.lock().expect("no panic while recording").insert(ep.track_key(), world);
    }
}
