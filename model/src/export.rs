//! Episodes as tensors a PyTorch user can load (`infer export`): the same inputs, labels and
//! views the trainer builds ([`InputBuilder`], [`EpisodeTargets`]), in one safetensors file
//! with an index.
//!
//! `episodes.safetensors` holds, for episode `i` (zero-padded to five digits, `ep00007/...`):
//! * `observed`: `[observed, 5, H, W]` f32, the full grids of the observed frames (channels
//!   target, vehicles, road, lane, obstacles), each in its input view;
//! * `future_context`: `[future - 1, 4, H, W]`, the context channels (no target) the rollout
//!   step predicting future frame `k >= 1` reads (vehicles frozen at the last observed frame,
//!   static layers of each future frame under `paper`);
//! * `labels`: `[observed + future - 1, H, W]`, the target Gaussian of the frame each step
//!   predicts, in that step's view (steps `observed - 1..` are the future).
//!
//! `index.json` lists every episode with its key (sequence, vehicle, first frame), fold, frame
//! rate, the observed states and the ground-truth future in world metres, and the scoring pose of
//! every future step (world `x, y, heading`): enough to score predictions made elsewhere
//! (`infer eval --predictions`).

use std::path::Path;

use serde::Serialize;

use infer_eval::{Episode, Protocol, Query};
use infer_sim::Scene;

use crate::config::ModelConfig;
use crate::data::{EpisodeTargets, InputBuilder};
use crate::error::{ModelError, Result};

/// One episode's entry in `index.json`.
#[derive(Serialize)]
struct IndexEntry {
    tensors: String,
    sequence: String,
    vehicle: u32,
    first_frame: usize,
    fold: usize,
    frame_rate: f64,
    observed: usize,
    future: usize,
    /// `[x, y, heading]` per observed frame, world metres and radians.
    observed_states: Vec<[f64; 3]>,
    /// `[x, y]` per future step, world metres.
    future_positions: Vec<[f64; 2]>,
    /// `[x, y, heading]` of the view each future step is scored in.
    scoring_poses: Vec<[f64; 3]>,
}

/// Writes `episodes` (with their `folds`) of `scenes` into `out` (created; files are written
/// under temporary names and renamed). Returns the number of bytes of tensors written.
pub fn export_episodes(
    scenes: &[Scene],
    episodes: &[Episode],
    folds: &[usize],
    model: &ModelConfig,
    protocol: Protocol,
    out: &Path,
) -> Result<usize> {
    std::fs::create_dir_all(out).map_err(|source| ModelError::Io { path: out.into(), source })?;
    let builder = InputBuilder::for_model(model);
    let (n, c) = (model.grid_size, builder.channels.len());
    // Name, shape and little-endian bytes of every tensor (the safetensors payload).
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    let mut index = Vec::new();
    for (i, (ep, fold)) in episodes.iter().zip(folds).enumerate() {
        let scene = &scenes[ep.scene];
        let q = Query::new(scene, ep, protocol);
        let inputs = builder.inputs(&q);
        let targets = EpisodeTargets::build(scene, ep, protocol, &builder.rasterizer, builder.view);
        let key = format!("ep{i:05}");
        let mut push = |name: &str, frames: &[Vec<f32>], channels: Option<usize>| {
            let mut shape = vec![frames.len()];
            shape.extend(channels);
            shape.extend([n, n]);
            let bytes = frames.iter().flatten().flat_map(|x| x.to_le_bytes()).collect();
            tensors.push((format!("{key}/{name}"), shape, bytes));
        };
        push("observed", &inputs.observed, Some(c));
        push("future_context", &inputs.future_context, Some(c - 1));
        push("labels", &targets.labels, None);
        let pose = |p: &infer_sim::Pose2| [p.position.x, p.position.y, p.heading];
        index.push(IndexEntry {
            tensors: key,
            sequence: ep.sequence.clone(),
            vehicle: ep.voi.0,
            first_frame: ep.first_frame,
            fold: *fold,
            frame_rate: scene.frame_rate,
            observed: ep.observed,
            future: ep.future,
            observed_states: q.observed_states().iter().map(|s| [s.position.x, s.position.y, s.heading]).collect(),
            future_positions: (0..ep.future)
                .map(|k| {
                    let s = scene.frames[ep.future_frame(k)].agent(ep.voi).expect("episodes cover runs of the VoI");
                    [s.position.x, s.position.y]
                })
                .collect(),
            scoring_poses: (0..ep.future).map(|k| pose(&q.scoring_pose(k))).collect(),
        });
    }
    let views = tensors
        .iter()
        .map(|(name, shape, b)| {
            let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), b)
                .expect("shape and bytes agree by construction");
            (name.clone(), view)
        })
        .collect::<Vec<_>>();
    let file = out.join("episodes.safetensors");
    let written = safetensors::serialize(views, None)
        .map_err(|e| ModelError::Request(format!("serialising {}: {e}", file.display())))?;
    write_atomic(&file, &written)?;
    let json = serde_json::json!({
        "format": "infer episodes v1",
        "protocol": protocol.name(),
        "grid": {"size": n, "resolution_m": model.resolution, "target_sigma_m": model.target_sigma},
        "channels": builder.channels.0.iter().map(|c| c.name()).collect::<Vec<_>>(),
        "tensors": "episodes.safetensors",
        "episodes": index,
    });
    write_atomic(
        &out.join("index.json"),
        serde_json::to_string_pretty(&json).expect("the index serialises").as_bytes(),
    )?;
    Ok(written.len())
}

/// Writes `bytes` under a temporary name, then renames it into place.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(|source| ModelError::Io { path: tmp.clone(), source })?;
    std::fs::rename(&tmp, path).map_err(|source| ModelError::Io { path: path.into(), source })
}
