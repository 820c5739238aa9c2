//! SUMO: where it is installed, and running one simulation through libsumo (embedded CPython
//! via pyo3, behind the `sumo` feature).
//!
//! libsumo holds one simulation per process (a second `start` silently replaces the first), so
//! a process-wide lock serialises simulations here, and parallel generation uses worker
//! processes.

use std::path::{Path, PathBuf};

use crate::error::{Result, SimError};
use crate::synth::traffic::TrafficLog;

/// The command that installs SUMO where the harness looks for it.
pub const INSTALL_HINT: &str = "python3 -m venv .venv && .venv/bin/python -m pip install eclipse-sumo==1.28.0 libsumo==1.28.0 \
     (or run `bash .ci/setup` in the repository)";

/// A SUMO installation inside a Python virtual environment.
#[derive(Clone, Debug, PartialEq)]
pub struct SumoInstall {
    /// The venv folder.
    pub venv: PathBuf,
    /// Its interpreter.
    pub python: PathBuf,
    /// Its `site-packages`.
    pub site_packages: PathBuf,
    /// SUMO's home (binaries in `bin/`, tools in `tools/`).
    pub sumo_home: PathBuf,
}

/// Where the project's Python venv may be, in order: `$INFER_VENV` if set, else `.venv` in the
/// working directory or any parent, else beside the running executable's ancestors (a cargo
/// `target/` folder). SUMO and Ray are both looked for here.
pub fn venv_candidates() -> Vec<PathBuf> {
    if let Some(v) = std::env::var_os("INFER_VENV") {
        return vec![PathBuf::from(v)];
    }
    let mut candidates = Vec::new();
    if let Ok(cwd) = std::env::current_dir() {
        candidates.extend(cwd.ancestors().map(|a| a.join(".venv")));
    }
    if let Ok(exe) = std::env::current_exe() {
        candidates.extend(exe.ancestors().skip(1).map(|a| a.join(".venv")));
    }
    candidates
}

/// The Python of the first venv that has the `ray` package, or what was tried.
pub fn ray_python() -> std::result::Result<PathBuf, String> {
    let mut tried = Vec::new();
    for venv in venv_candidates() {
        let has_ray = std::fs::read_dir(venv.join("lib"))
            .into_iter()
            .flatten()
            .flatten()
            .any(|e| e.path().join("site-packages").join("ray").join("__init__.py").exists());
        let python = venv.join("bin").join("python");
        if has_ray && python.exists() {
            return Ok(python);
        }
        tried.push(venv.display().to_string());
    }
    Err(format!(
        "no Python venv with the ray package found (looked in {}); `bash .ci/setup` installs it into .venv, or point INFER_VENV at a venv that has it",
        tried.join(", ")
    ))
}

impl SumoInstall {
    /// Finds the venv (see [`venv_candidates`]).
    pub fn locate() -> Result<Self> {
        let mut tried = Vec::new();
        for venv in venv_candidates() {
            match Self::at(&venv) {
                Some(found) => return Ok(found),
                None => tried.push(venv.display().to_string()),
            }
        }
        Err(SimError::SumoMissing(format!(
            "SUMO is not installed: no Python venv with eclipse-sumo and libsumo found (looked in {}). Install it with:\n  {INSTALL_HINT}\nor point INFER_VENV at a venv that has them.",
            tried.join(", ")
        )))
    }

    /// The installation in `venv`, if it has SUMO and libsumo.
    pub fn at(venv: &Path) -> Option<Self> {
        let python = venv.join("bin").join("python");
        let lib = std::fs::read_dir(venv.join("lib")).ok()?;
        let site_packages = lib
            .filter_map(|e| e.ok())
            .map(|e| e.path().join("site-packages"))
            .find(|p| p.join("sumo").join("bin").join("sumo").exists() && p.join("libsumo").exists())?;
        let sumo_home = site_packages.join("sumo");
        python.exists().then(|| SumoInstall { venv: venv.to_path_buf(), python, site_packages, sumo_home })
    }

    /// A SUMO binary (`netgenerate`, `netconvert`, `sumo`).
    pub fn bin(&self, name: &str) -> PathBuf {
        self.sumo_home.join("bin").join(name)
    }

    /// The installed eclipse-sumo version, from its package metadata.
    pub fn version(&self) -> String {
        std::fs::read_dir(&self.site_packages)
            .ok()
            .into_iter()
            .flatten()
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().to_string();
                name.strip_prefix("eclipse_sumo-").and_then(|r| r.strip_suffix(".dist-info")).map(str::to_string)
            })
            .next()
            .unwrap_or_else(|| "unknown".into())
    }
}

/// libsumo keeps one simulation per process: every use holds this lock.
#[cfg(feature = "sumo")]
static ONE_SIMULATION: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// What to simulate.
#[derive(Clone, Debug)]
pub struct SimulationRequest {
    /// The `.net.xml`.
    pub net: PathBuf,
    /// The routes (with vehicle types).
    pub routes: PathBuf,
    /// SUMO's random seed.
    pub seed: u64,
    /// Step length, seconds.
    pub step_s: f64,
    /// Steps before this time are simulated but not recorded.
    pub record_from_s: f64,
    /// Simulated seconds in all.
    pub end_s: f64,
}

/// Runs one simulation and records the road geometry and every vehicle at every step from
/// `record_from_s`; step 0 of the log is the first step at or after `record_from_s` (and after 0). `progress` gets the simulated time.
#[cfg(feature = "sumo")]
pub fn simulate(
    install: &SumoInstall,
    req: &SimulationRequest,
    handedness: crate::scene::Handedness,
    progress: &mut dyn FnMut(f64),
) -> Result<TrafficLog> {
    let _guard = ONE_SIMULATION.lock().unwrap_or_else(|p| p.into_inner());
    pyo3::Python::initialize();
    pyo3::Python::attach(|py| run_libsumo(py, install, req, handedness, progress))
        .map_err(|e: pyo3::PyErr| SimError::Sumo(e.to_string()))
}

/// libsumo's own stepping rate on `req`: seconds for all steps to `end_s` with nothing read
/// (the floor under any harness), returned with the step count.
#[cfg(feature = "sumo")]
pub fn raw_stepping(install: &SumoInstall, req: &SimulationRequest) -> Result<(f64, usize)> {
    use pyo3::prelude::*;
    let _guard = ONE_SIMULATION.lock().unwrap_or_else(|p| p.into_inner());
    pyo3::Python::initialize();
    pyo3::Python::attach(|py| -> PyResult<(f64, usize)> {
        let ts = start(py, install, req)?;
        let step = ts.getattr("simulationStep")?;
        let steps = (req.end_s / req.step_s).round() as usize;
        let t = std::time::Instant::now();
        for _ in 0..steps {
            step.call0()?;
        }
        let secs = t.elapsed().as_secs_f64();
        ts.call_method0("close")?;
        Ok((secs, steps))
    })
    .map_err(|e| SimError::Sumo(e.to_string()))
}

/// Without the `sumo` feature there is no simulator to run.
#[cfg(not(feature = "sumo"))]
pub fn raw_stepping(_install: &SumoInstall, _req: &SimulationRequest) -> Result<(f64, usize)> {
    Err(SimError::SumoMissing("this build of infer has no SUMO support".into()))
}

/// Without the `sumo` feature there is no simulator to run.
#[cfg(not(feature = "sumo"))]
pub fn simulate(
    _install: &SumoInstall,
    _req: &SimulationRequest,
    _handedness: crate::scene::Handedness,
    _progress: &mut dyn FnMut(f64),
) -> Result<TrafficLog> {
    Err(SimError::SumoMissing(
        "this build of infer has no SUMO support: rebuild with the `sumo` cargo feature (on by default)".into(),
    ))
}

/// Imports libsumo from the venv and starts `req`'s simulation.
#[cfg(feature = "sumo")]
fn start<'py>(
    py: pyo3::Python<'py>,
    install: &SumoInstall,
    req: &SimulationRequest,
) -> pyo3::PyResult<pyo3::Bound<'py, pyo3::types::PyModule>> {
    use pyo3::prelude::*;
    py.import("site")?.call_method1("addsitedir", (install.site_packages.display().to_string(),))?;
    let os = py.import("os")?;
    os.getattr("environ")?.set_item("SUMO_HOME", install.sumo_home.display().to_string())?;
    let ts = py.import("libsumo")?;
    let args: Vec<String> = vec![
        "sumo".into(),
        "-n".into(),
        req.net.display().to_string(),
        "-r".into(),
        req.routes.display().to_string(),
        "--step-length".into(),
        format!("{}", req.step_s),
        "--seed".into(),
        (req.seed % (1 << 31)).to_string(),
        "--no-step-log".into(),
        "true".into(),
        "--no-warnings".into(),
        "true".into(),
        "--duration-log.disable".into(),
        "true".into(),
    ];
    ts.call_method1("start", (args,))?;
    Ok(ts)
}

#[cfg(feature = "sumo")]
fn run_libsumo(
    py: pyo3::Python<'_>,
    install: &SumoInstall,
    req: &SimulationRequest,
    handedness: crate::scene::Handedness,
    progress: &mut dyn FnMut(f64),
) -> pyo3::PyResult<TrafficLog> {
    use std::collections::HashMap;

    use nalgebra::Point2;
    use pyo3::prelude::*;

    use crate::scene::AgentClass;
    use crate::synth::traffic::{EdgeGeom, LaneGeom, RoadGeometry, VehicleSample};

    let ts = start(py, install, req)?;
    let result = (|| -> PyResult<TrafficLog> {
        let version: (i64, String) = ts.call_method0("getVersion")?.extract()?;
        let pt = |p: (f64, f64)| Point2::new(p.0, p.1);
        let lane_api = ts.getattr("lane")?;
        let edge_api = ts.getattr("edge")?;
        let junction_api = ts.getattr("junction")?;
        let mut roads = RoadGeometry::default();
        let mut edge_index: HashMap<String, usize> = HashMap::new();
        let mut edge_ids: Vec<String> = edge_api.call_method0("getIDList")?.extract()?;
        edge_ids.sort();
        for id in edge_ids.iter().filter(|e| !e.starts_with(':')) {
            let from: String = edge_api.call_method1("getFromJunction", (id,))?.extract()?;
            let to: String = edge_api.call_method1("getToJunction", (id,))?.extract()?;
            let from: (f64, f64) = junction_api.call_method1("getPosition", (from,))?.extract()?;
            let to: (f64, f64) = junction_api.call_method1("getPosition", (to,))?.extract()?;
            edge_index.insert(id.clone(), roads.edges.len());
            roads.edges.push(EdgeGeom { id: id.clone(), from: pt(from), to: pt(to), lanes: Vec::new() });
        }
        let mut lane_ids: Vec<String> = lane_api.call_method0("getIDList")?.extract()?;
        lane_ids.sort();
        for id in lane_ids.iter().filter(|l| !l.starts_with(':')) {
            let edge: String = lane_api.call_method1("getEdgeID", (id,))?.extract()?;
            let Some(&e) = edge_index.get(&edge) else { continue };
            let index: u32 = id.rsplit('_').next().and_then(|s| s.parse().ok()).unwrap_or(0);
            let shape: Vec<(f64, f64)> = lane_api.call_method1("getShape", (id,))?.extract()?;
            let width: f64 = lane_api.call_method1("getWidth", (id,))?.extract()?;
            roads.edges[e].lanes.push(roads.lanes.len());
            roads.lanes.push(LaneGeom { edge: e, index, shape: shape.into_iter().map(pt).collect(), width });
        }
        for e in &mut roads.edges {
            let lanes = &roads.lanes;
            e.lanes.sort_by_key(|&l| lanes[l].index);
        }
        let mut junction_ids: Vec<String> = junction_api.call_method0("getIDList")?.extract()?;
        junction_ids.sort();
        for id in junction_ids.iter().filter(|j| !j.starts_with(':')) {
            let shape: Vec<(f64, f64)> = junction_api.call_method1("getShape", (id,))?.extract()?;
            if shape.len() >= 3 {
                roads.junctions.push(shape.into_iter().map(pt).collect());
            }
        }

        let simulation_step = ts.getattr("simulationStep")?;
        let vehicle = ts.getattr("vehicle")?;
        let (get_ids, get_pos, get_angle, get_speed, get_road) = (
            vehicle.getattr("getIDList")?,
            vehicle.getattr("getPosition")?,
            vehicle.getattr("getAngle")?,
            vehicle.getattr("getSpeed")?,
            vehicle.getattr("getRoadID")?,
        );
        let mut dense: HashMap<String, (u32, AgentClass, f32, f32)> = HashMap::new();
        let steps_total = (req.end_s / req.step_s).round() as usize;
        let first = ((req.record_from_s / req.step_s).round() as usize).max(1);
        let mut steps = Vec::with_capacity(steps_total.saturating_sub(first) + 1);
        for k in 1..=steps_total {
            simulation_step.call0()?;
            if k < first {
                if k % 200 == 0 {
                    progress(k as f64 * req.step_s);
                }
                continue;
            }
            let ids: Vec<String> = get_ids.call0()?.extract()?;
            let mut now = Vec::with_capacity(ids.len());
            for id in ids {
                let next = dense.len() as u32;
                let info = match dense.get(&id) {
                    Some(i) => *i,
                    None => {
                        let type_id: String = vehicle.call_method1("getTypeID", (&id,))?.extract()?;
                        let class = match type_id.as_str() {
                            "truck" => AgentClass::Truck,
                            "van" => AgentClass::Van,
                            _ => AgentClass::Car,
                        };
                        let length: f64 = vehicle.call_method1("getLength", (&id,))?.extract()?;
                        let width: f64 = vehicle.call_method1("getWidth", (&id,))?.extract()?;
                        let i = (next, class, length as f32, width as f32);
                        dense.insert(id.clone(), i);
                        i
                    }
                };
                let front: (f64, f64) = get_pos.call1((&id,))?.extract()?;
                let angle: f64 = get_angle.call1((&id,))?.extract()?;
                let speed: f64 = get_speed.call1((&id,))?.extract()?;
                let road: String = get_road.call1((&id,))?.extract()?;
                // SUMO: angle in degrees clockwise from north, position at the front bumper.
                let heading = crate::geometry::wrap_angle((90.0 - angle).to_radians());
                let half = info.2 as f64 / 2.0;
                now.push(VehicleSample {
                    vehicle: info.0,
                    class: info.1,
                    position: Point2::new(front.0 - half * heading.cos(), front.1 - half * heading.sin()),
                    heading,
                    speed,
                    length: info.2,
                    width: info.3,
                    edge: edge_index.get(&road).map(|&e| e as u32),
                });
            }
            now.sort_by_key(|v| v.vehicle);
            steps.push(now);
            if k % 200 == 0 {
                progress(k as f64 * req.step_s);
            }
        }
        Ok(TrafficLog { step_s: req.step_s, handedness, roads, steps, sumo_version: version.1 })
    })();
    ts.call_method0("close")?;
    result
}
