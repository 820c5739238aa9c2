//! Datasets on disk: one gzipped JSON shard per simulation, and a manifest.
//!
//! ```text
//! DIR/manifest.json          what was made: scenario hash, seed, SUMO version, counts, and
//!                            per shard its file, seed, scene and frame counts and SHA-256
//! DIR/scenario.toml          the scenario file, copied byte for byte
//! DIR/shard-00000.json.gz    ShardFile: the scene cuts and the Scenes of simulation 0
//! ```
//!
//! Shard `i` is a pure function of the scenario and `i` (its seed is drawn from the scenario
//! seed on stream `i`), so shards are byte-identical across runs and worker counts, and an
//! interrupted run resumes by making the shards the manifest does not list. Every file is
//! written to a temporary name and renamed.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use flate2::Compression;
use flate2::read::GzDecoder;
use flate2::write::GzEncoder;
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::error::{Result, SimError, io_err};
use crate::scene::{Handedness, Scene};
use crate::synth::layout::Layout;
use crate::synth::network::prepare_traffic;
use crate::synth::scenario::Scenario;
use crate::synth::scenes::{SceneCut, SceneSource, choose_cuts};
use crate::synth::sumo::{SimulationRequest, SumoInstall, simulate};

/// Version of the shard and manifest layout.
pub const FORMAT: u32 = 1;
/// Name of the manifest in a dataset folder.
pub const MANIFEST: &str = "manifest.json";
/// Name of the copied scenario in a dataset folder.
pub const SCENARIO_COPY: &str = "scenario.toml";

/// One shard: the scenes of one simulation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardFile {
    /// Layout version.
    pub format: u32,
    /// Scenario name.
    pub scenario: String,
    /// Shard index.
    pub shard: u32,
    /// Seed of the shard (demand, SUMO, layout, cuts, sensor noise).
    pub seed: u64,
    /// SUMO's version string.
    pub sumo_version: String,
    /// Where each scene was cut (one cut gives a scene per frame rate).
    pub cuts: Vec<SceneCut>,
    /// The scenes.
    pub scenes: Vec<Scene>,
}

/// A shard as listed in the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardEntry {
    /// Shard index.
    pub index: u32,
    /// File name inside the dataset folder.
    pub file: String,
    /// Seed of the shard.
    pub seed: u64,
    /// Scenes in it.
    pub scenes: usize,
    /// Frames over all its scenes.
    pub frames: usize,
    /// Vehicle-of-interest candidates over its cuts.
    pub vehicles_of_interest: usize,
    /// SHA-256 of the file, hex.
    pub sha256: String,
}

/// A source file of an imported dataset, as its manifest lists it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SourceFile {
    /// The copy's name inside the dataset folder.
    pub file: String,
    /// SHA-256 of its bytes, hex.
    pub sha256: String,
}

/// Where an imported dataset came from (`infer data import`; absent on generated datasets).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImportSource {
    /// The importer (`tracks-csv`).
    pub format: String,
    /// The tracks table and the map files, copied into the folder.
    pub files: Vec<SourceFile>,
}

/// The manifest of a dataset folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Layout version.
    pub format: u32,
    /// Scenario name.
    pub name: String,
    /// The copied scenario file.
    pub scenario_file: String,
    /// SHA-256 of the scenario file's bytes.
    pub scenario_sha256: String,
    /// Scenario seed.
    pub seed: u64,
    /// Traffic side.
    pub handedness: Handedness,
    /// Output frame rates.
    pub frame_rates_hz: Vec<f64>,
    /// SUMO version (eclipse-sumo package).
    pub sumo_version: String,
    /// The generator (`infer-sim` and its version).
    pub generator: String,
    /// Shards the scenario asks for.
    pub shards_planned: u32,
    /// Shards made so far, by index.
    pub shards: Vec<ShardEntry>,
    /// Scenes over all shards made.
    pub scenes: usize,
    /// Frames over all shards made.
    pub frames: usize,
    /// Where an imported dataset came from (`infer data import`); absent on generated ones.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<ImportSource>,
}

impl Manifest {
    /// A manifest with no shards yet.
    pub fn new(scenario: &Scenario, scenario_bytes: &[u8], sumo_version: String) -> Self {
        Manifest {
            format: FORMAT,
            name: scenario.name.clone(),
            scenario_file: SCENARIO_COPY.into(),
            scenario_sha256: sha256_hex(scenario_bytes),
            seed: scenario.seed,
            handedness: scenario.handedness,
            frame_rates_hz: scenario.output.frame_rates_hz.clone(),
            sumo_version,
            generator: format!("infer-sim {}", env!("CARGO_PKG_VERSION")),
            shards_planned: scenario.output.shards,
            shards: Vec::new(),
            scenes: 0,
            frames: 0,
            source: None,
        }
    }

    /// Adds (or replaces) a shard entry and updates the totals.
    pub fn record(&mut self, entry: ShardEntry) {
        self.shards.retain(|e| e.index != entry.index);
        self.shards.push(entry);
        self.shards.sort_by_key(|e| e.index);
        self.scenes = self.shards.iter().map(|e| e.scenes).sum();
        self.frames = self.shards.iter().map(|e| e.frames).sum();
    }

    /// Whether every planned shard is made.
    pub fn complete(&self) -> bool {
        self.shards.len() as u32 == self.shards_planned
    }
}

/// The seed of shard `index`: stream `index` of a generator seeded with the scenario seed.
pub fn shard_seed(scenario_seed: u64, index: u32) -> u64 {
    let mut rng = ChaCha8Rng::seed_from_u64(scenario_seed);
    rng.set_stream(index as u64);
    rng.next_u64()
}

/// The file name of shard `index`.
pub fn shard_file_name(index: u32) -> String {
    format!("shard-{index:05}.json.gz")
}

/// SHA-256 of bytes, lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// A generator on its own stream of the shard seed, so each use draws independently.
fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// Seconds spent in each stage of making one shard.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// SUMO's tools: network and demand.
    pub network_s: f64,
    /// The libsumo run, reading every vehicle each step.
    pub simulate_s: f64,
    /// Layout placement with rapier2d.
    pub layout_s: f64,
    /// Cutting scenes: interpolation, sensor rays, randomisation.
    pub scenes_s: f64,
}

/// Simulates shard `index` of `scenario` (SUMO work files under `work`) and cuts its scenes.
pub fn generate_shard(
    install: &SumoInstall,
    scenario: &Scenario,
    index: u32,
    work: &Path,
    progress: &mut dyn FnMut(f64),
) -> Result<ShardFile> {
    generate_shard_timed(install, scenario, index, work, progress).map(|(f, _, _)| f)
}

/// [`generate_shard`], also returning the time of each stage and the simulation it ran.
pub fn generate_shard_timed(
    install: &SumoInstall,
    scenario: &Scenario,
    index: u32,
    work: &Path,
    progress: &mut dyn FnMut(f64),
) -> Result<(ShardFile, StageTimes, SimulationRequest)> {
    let mut times = StageTimes::default();
    let clock = Instant::now();
    let seed = shard_seed(scenario.seed, index);
    let req = prepare_traffic(install, scenario, seed, work)?;
    times.network_s = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let log = simulate(install, &req, scenario.handedness, progress)?;
    times.simulate_s = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let layout = Layout::place(&log.roads, &scenario.layout, &mut stream(seed, 1));
    times.layout_s = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let cuts = choose_cuts(&log, scenario, &mut stream(seed, 2));
    let source = SceneSource { log: &log, layout: &layout, scenario, shard: index, seed };
    let mut scenes = Vec::new();
    for (ci, cut) in cuts.iter().enumerate() {
        for (ri, &fps) in scenario.output.frame_rates_hz.iter().enumerate() {
            let scene = source.build(cut, ci, fps, &mut stream(seed, 100 + ci as u64 * 64 + ri as u64));
            if scene.frames.len() >= 2 {
                scenes.push(scene);
            }
        }
    }
    times.scenes_s = clock.elapsed().as_secs_f64();
    let file = ShardFile {
        format: FORMAT,
        scenario: scenario.name.clone(),
        shard: index,
        seed,
        sumo_version: log.sumo_version.clone(),
        cuts,
        scenes,
    };
    Ok((file, times, req))
}

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    let mut f = std::fs::File::create(&tmp).map_err(io_err(&tmp))?;
    f.write_all(bytes).and_then(|_| f.sync_all()).map_err(io_err(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io_err(path))
}

/// The bytes of a shard file: compact JSON, gzipped with a fixed header (no time stamp).
pub fn encode_shard(shard: &ShardFile) -> Vec<u8> {
    let json = serde_json::to_vec(shard).expect("scenes serialise");
    let mut gz = GzEncoder::new(Vec::new(), Compression::new(6));
    gz.write_all(&json).expect("writing to memory");
    gz.finish().expect("writing to memory")
}

/// Writes shard `shard` into `dir` and returns its manifest entry.
pub fn write_shard(dir: &Path, shard: &ShardFile) -> Result<ShardEntry> {
    let bytes = encode_shard(shard);
    let file = shard_file_name(shard.shard);
    write_atomic(&dir.join(&file), &bytes)?;
    Ok(ShardEntry {
        index: shard.shard,
        file,
        seed: shard.seed,
        scenes: shard.scenes.len(),
        frames: shard.scenes.iter().map(|s| s.frames.len()).sum(),
        vehicles_of_interest: shard.cuts.iter().map(|c| c.vois).sum(),
        sha256: sha256_hex(&bytes),
    })
}

/// Reads one shard file, checking its hash when `sha256` is given.
pub fn read_shard(path: &Path, sha256: Option<&str>) -> Result<ShardFile> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let bad = |message: String| SimError::Shard { path: path.to_path_buf(), message };
    if let Some(want) = sha256 {
        let got = sha256_hex(&bytes);
        if got != want {
            return Err(bad(format!(
                "content hash {got} differs from the manifest's {want} (file changed or truncated)"
            )));
        }
    }
    let mut json = Vec::new();
    GzDecoder::new(&bytes[..]).read_to_end(&mut json).map_err(|e| bad(format!("not a gzip file: {e}")))?;
    let shard: ShardFile = serde_json::from_slice(&json).map_err(|e| bad(format!("not a shard: {e}")))?;
    if shard.format != FORMAT {
        return Err(bad(format!("shard format {} (this build reads {FORMAT})", shard.format)));
    }
    Ok(shard)
}

/// Reads `DIR/manifest.json`; `None` when there is none.
pub fn read_manifest(dir: &Path) -> Result<Option<Manifest>> {
    let path = dir.join(MANIFEST);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(SimError::Io { path, source: e }),
    };
    let m: Manifest = serde_json::from_str(&text)
        .map_err(|e| SimError::Shard { path: path.clone(), message: format!("not a manifest: {e}") })?;
    if m.format != FORMAT {
        return Err(SimError::Shard {
            path,
            message: format!("manifest format {} (this build reads {FORMAT})", m.format),
        });
    }
    Ok(Some(m))
}

/// Writes the manifest atomically.
pub fn write_manifest(dir: &Path, m: &Manifest) -> Result<()> {
    let mut text = serde_json::to_string_pretty(m).expect("manifest serialises");
    text.push('\n');
    write_atomic(&dir.join(MANIFEST), text.as_bytes())
}

/// Every scene of a dataset folder, shard by shard, each checked against its manifest hash.
pub fn load_dataset(dir: &Path) -> Result<(Manifest, Vec<Scene>)> {
    let manifest = read_manifest(dir)?.ok_or_else(|| SimError::Shard {
        path: dir.join(MANIFEST),
        message: "no manifest: not a dataset folder (make one with `infer generate SCENARIO.toml --out DIR`)".into(),
    })?;
    let mut scenes = Vec::with_capacity(manifest.scenes);
    // Scenes are keyed by name everywhere (folds, per-track results, predictions files): two
    // of one name would be scored twice under one key.
    let mut names = std::collections::HashMap::new();
    for e in &manifest.shards {
        for scene in read_shard(&dir.join(&e.file), Some(&e.sha256))?.scenes {
            if let Some(first) = names.insert(scene.provenance.sequence.clone(), e.file.clone()) {
                return Err(SimError::Shard {
                    path: dir.join(&e.file),
                    message: format!(
                        "scene {} is also in {first}: a dataset's scene names must be unique",
                        scene.provenance.sequence
                    ),
                });
            }
            scenes.push(scene);
        }
    }
    Ok((manifest, scenes))
}

/// Removes what a killed run left behind: temporary files and SUMO's `.work-*` folders.
pub fn remove_temporaries(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut removed = Vec::new();
    for e in std::fs::read_dir(dir).map_err(io_err(dir))?.flatten() {
        let p = e.path();
        if p.is_dir() && e.file_name().to_string_lossy().starts_with(".work-") {
            std::fs::remove_dir_all(&p).map_err(io_err(&p))?;
            removed.push(p);
        } else if p.extension().and_then(|x| x.to_str()).is_some_and(|x| x.starts_with("tmp")) {
            std::fs::remove_file(&p).map_err(io_err(&p))?;
            removed.push(p);
        }
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{ClassRaster, Frame, Georef, Interpolation, MapLayer, Provenance, RasterLayer, StaticChannel};
    use crate::{Affine2, Pose2};
    use std::sync::Arc;

    fn shard() -> ShardFile {
        let raster = RasterLayer {
            classes: Arc::new(ClassRaster { width: 3, height: 2, data: vec![0, 0, 1, 1, 1, 3] }),
            class_channels: vec![(1, StaticChannel::Road), (3, StaticChannel::Obstacles)],
            georef: Georef::Fixed(Affine2::identity()),
            target_georefs: Default::default(),
            interpolation: Interpolation::Nearest,
        };
        let scene = Scene {
            provenance: Provenance::new("t", "t-0"),
            frame_rate: 10.0,
            handedness: Handedness::Left,
            frames: vec![Frame { time: 0.0, ego: Pose2::new(1.0, 2.0, 0.5), agents: vec![] }],
            map: vec![MapLayer::Raster(raster)],
        };
        ShardFile {
            format: FORMAT,
            scenario: "t".into(),
            shard: 3,
            seed: 42,
            sumo_version: "x".into(),
            cuts: vec![],
            scenes: vec![scene],
        }
    }

    #[test]
    fn shards_round_trip_byte_for_byte_and_hashes_catch_changes() {
        let dir = tempfile::tempdir().unwrap();
        let s = shard();
        let entry = write_shard(dir.path(), &s).unwrap();
        assert_eq!(entry.file, "shard-00003.json.gz");
        let path = dir.path().join(&entry.file);
        assert_eq!(read_shard(&path, Some(&entry.sha256)).unwrap(), s);
        assert_eq!(encode_shard(&s), std::fs::read(&path).unwrap(), "encoding is deterministic");
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.truncate(bytes.len() - 5);
        std::fs::write(&path, bytes).unwrap();
        let e = read_shard(&path, Some(&entry.sha256)).unwrap_err().to_string();
        assert!(e.contains("shard-00003.json.gz") && e.contains("differs from the manifest"), "{e}");
        assert!(remove_temporaries(dir.path()).unwrap().is_empty());
        std::fs::create_dir(dir.path().join(".work-00003")).unwrap();
        std::fs::write(dir.path().join(".work-00003/net.net.xml"), b"x").unwrap();
        std::fs::write(dir.path().join("manifest.tmp77"), b"{").unwrap();
        assert_eq!(remove_temporaries(dir.path()).unwrap().len(), 2);
        assert!(path.exists(), "shards stay");
    }

    #[test]
    fn a_dataset_with_two_scenes_of_one_name_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut manifest = Manifest {
            format: FORMAT,
            name: "t".into(),
            scenario_file: SCENARIO_COPY.into(),
            scenario_sha256: String::new(),
            seed: 0,
            handedness: Handedness::Left,
            frame_rates_hz: vec![10.0, 10.0],
            sumo_version: "x".into(),
            generator: "test".into(),
            shards_planned: 2,
            shards: Vec::new(),
            scenes: 0,
            frames: 0,
            source: None,
        };
        for index in [3, 4] {
            // Both shards hold a scene named t-0, as two rates of one name once made.
            manifest.record(write_shard(dir.path(), &ShardFile { shard: index, ..shard() }).unwrap());
        }
        write_manifest(dir.path(), &manifest).unwrap();
        let e = load_dataset(dir.path()).unwrap_err().to_string();
        assert!(e.contains("shard-00004.json.gz") && e.contains("scene t-0 is also in shard-00003.json.gz"), "{e}");
    }

    #[test]
    fn shard_seeds_differ_per_shard_and_depend_only_on_the_scenario_seed() {
        assert_eq!(shard_seed(7, 2), shard_seed(7, 2));
        assert_ne!(shard_seed(7, 2), shard_seed(7, 3));
        assert_ne!(shard_seed(7, 2), shard_seed(8, 2));
    }

    #[test]
    fn a_corrupt_raster_is_an_error_not_a_panic() {
        let json = r#"{"width":2,"height":2,"runs":[[1,3]]}"#;
        let e = serde_json::from_str::<ClassRaster>(json).unwrap_err().to_string();
        assert!(e.contains("cover 3 pixels"), "{e}");
    }
}
