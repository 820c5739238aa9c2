//! Road networks and demand with SUMO's own tools: `netgenerate` for grids and spiders,
//! `netconvert` from plain node/edge files for arterials, highways and roundabouts (left-hand
//! nets are generated left-handed, never converted), `randomTrips.py` for seeded demand.

use std::f64::consts::TAU;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::error::{Result, SimError, io_err};
use crate::scene::Handedness;
use crate::synth::scenario::{JunctionControl, NetworkKind, Scenario};
use crate::synth::sumo::SumoInstall;

/// Writes the scenario's network into `dir` and returns the `.net.xml` path.
pub fn build_network(install: &SumoInstall, scenario: &Scenario, dir: &Path) -> Result<PathBuf> {
    let n = &scenario.network;
    let net = dir.join("net.net.xml");
    let speed = format!("{:.3}", n.speed_limit_kmh / 3.6);
    let mut common: Vec<String> = vec![
        "--no-turnarounds".into(),
        "true".into(),
        "--default.lanewidth".into(),
        format!("{}", n.lane_width_m),
        "-o".into(),
        net.display().to_string(),
    ];
    if scenario.handedness == Handedness::Left {
        common.push("--lefthand".into());
    }
    // Given only where it differs from the tools' own default, so that the networks of files
    // without the key are the ones they always were.
    if n.junctions != JunctionControl::Priority {
        common.extend(["--default.junctions.type".into(), n.junctions.sumo_name().into()]);
    }
    match n.kind {
        NetworkKind::Grid | NetworkKind::Spider => {
            let mut args: Vec<String> =
                vec!["--default.lanenumber".into(), n.lanes.to_string(), "--default.speed".into(), speed];
            if n.kind == NetworkKind::Grid {
                let g = scenario.grid_net();
                args.extend([
                    "--grid".into(),
                    "--grid.x-number".into(),
                    (g.blocks_x + 1).to_string(),
                    "--grid.y-number".into(),
                    (g.blocks_y + 1).to_string(),
                    "--grid.length".into(),
                    format!("{}", g.block_length_m),
                ]);
            } else {
                let s = scenario.spider_net();
                args.extend([
                    "--spider".into(),
                    "--spider.arm-number".into(),
                    s.arms.to_string(),
                    "--spider.circle-number".into(),
                    s.rings.to_string(),
                    "--spider.space-radius".into(),
                    format!("{}", s.ring_spacing_m),
                    "--spider.omit-center".into(),
                    "true".into(),
                ]);
            }
            args.extend(common);
            run_tool(install, &install.bin("netgenerate"), &args, dir)?;
        }
        NetworkKind::Arterial | NetworkKind::Highway | NetworkKind::Roundabout => {
            let (nodes, edges) = plain_network(scenario);
            let (nod, edg) = (dir.join("net.nod.xml"), dir.join("net.edg.xml"));
            std::fs::write(&nod, nodes).map_err(io_err(&nod))?;
            std::fs::write(&edg, edges).map_err(io_err(&edg))?;
            let mut args: Vec<String> = vec![
                "--node-files".into(),
                nod.display().to_string(),
                "--edge-files".into(),
                edg.display().to_string(),
                "--roundabouts.guess".into(),
                "true".into(),
            ];
            args.extend(common);
            run_tool(install, &install.bin("netconvert"), &args, dir)?;
        }
    }
    Ok(net)
}

/// Plain-XML node and edge files being written.
#[derive(Default)]
struct PlainNet {
    nodes: String,
    edges: String,
}

impl PlainNet {
    fn node(&mut self, id: &str, x: f64, y: f64) {
        let _ = writeln!(self.nodes, r#"  <node id="{id}" x="{x:.2}" y="{y:.2}"/>"#);
    }

    /// A one-way edge `from_to`, optionally following `shape`.
    fn edge(&mut self, from: &str, to: &str, lanes: u32, kmh: f64, priority: u32, shape: Option<&[(f64, f64)]>) {
        let shape = shape
            .map(|s| {
                let pts: Vec<String> = s.iter().map(|(x, y)| format!("{x:.2},{y:.2}")).collect();
                format!(r#" shape="{}""#, pts.join(" "))
            })
            .unwrap_or_default();
        let _ = writeln!(
            self.edges,
            r#"  <edge id="{from}_{to}" from="{from}" to="{to}" numLanes="{lanes}" speed="{:.3}" priority="{priority}"{shape}/>"#,
            kmh / 3.6
        );
    }

    /// A two-way road: an edge each way.
    fn both(&mut self, a: &str, b: &str, lanes: u32, kmh: f64, priority: u32) {
        self.edge(a, b, lanes, kmh, priority, None);
        self.edge(b, a, lanes, kmh, priority, None);
    }
}

/// Plain-XML nodes and edges of the networks netgenerate does not make.
fn plain_network(scenario: &Scenario) -> (String, String) {
    let n = &scenario.network;
    let mut net = PlainNet::default();
    match n.kind {
        NetworkKind::Arterial => {
            let a = scenario.arterial_net();
            let segments = a.side_streets + 1;
            for i in 0..=segments {
                let x = a.length_m * i as f64 / segments as f64;
                net.node(&format!("a{i}"), x, 0.0);
                if i > 0 && i < segments {
                    net.node(&format!("n{i}"), x, a.side_street_length_m);
                    net.node(&format!("s{i}"), x, -a.side_street_length_m);
                }
            }
            for i in 0..segments {
                net.both(&format!("a{i}"), &format!("a{}", i + 1), n.lanes, n.speed_limit_kmh, 3);
            }
            for i in 1..segments {
                for side in ["n", "s"] {
                    net.both(&format!("a{i}"), &format!("{side}{i}"), a.side_street_lanes, a.side_street_speed_kmh, 1);
                }
            }
        }
        NetworkKind::Highway => {
            let h = scenario.highway_net();
            let half_ramp = 60.0;
            let mut xs = vec![0.0];
            for j in 1..=h.interchanges {
                let x = h.length_m * j as f64 / (h.interchanges + 1) as f64;
                xs.extend([x - half_ramp, x + half_ramp]);
            }
            xs.push(h.length_m);
            for (i, x) in xs.iter().enumerate() {
                net.node(&format!("h{i}"), *x, 0.0);
            }
            for i in 0..xs.len() - 1 {
                net.both(&format!("h{i}"), &format!("h{}", i + 1), n.lanes, n.speed_limit_kmh, 5);
            }
            // Interchange j joins main nodes 2j-1 (upstream eastbound) and 2j: on the south
            // side an off-ramp leaves eastbound traffic and an on-ramp joins it, on the north
            // side the same for westbound, each ramp ending at a local-road node.
            for j in 1..=h.interchanges as usize {
                let x = (xs[2 * j - 1] + xs[2 * j]) / 2.0;
                net.node(&format!("ls{j}"), x, -h.ramp_length_m);
                net.node(&format!("ln{j}"), x, h.ramp_length_m);
                let (up, down) = (format!("h{}", 2 * j - 1), format!("h{}", 2 * j));
                net.edge(&up, &format!("ls{j}"), 1, h.ramp_speed_kmh, 2, None);
                net.edge(&format!("ls{j}"), &down, 1, h.ramp_speed_kmh, 2, None);
                net.edge(&down, &format!("ln{j}"), 1, h.ramp_speed_kmh, 2, None);
                net.edge(&format!("ln{j}"), &up, 1, h.ramp_speed_kmh, 2, None);
            }
        }
        NetworkKind::Roundabout => {
            let r = scenario.roundabout_net();
            let k = r.arms as usize;
            for i in 0..k {
                let a = TAU * i as f64 / k as f64;
                net.node(&format!("r{i}"), r.radius_m * a.cos(), r.radius_m * a.sin());
                let far = r.radius_m + r.arm_length_m;
                net.node(&format!("o{i}"), far * a.cos(), far * a.sin());
            }
            // Traffic circulates counter-clockwise in right-hand countries, clockwise in
            // left-hand ones; the ring edges follow the arc.
            for i in 0..k {
                let j = (i + 1) % k;
                let (a0, a1) = (TAU * i as f64 / k as f64, TAU * (i + 1) as f64 / k as f64);
                let arc: Vec<(f64, f64)> = (0..=8)
                    .map(|s| {
                        let a = a0 + (a1 - a0) * s as f64 / 8.0;
                        (r.radius_m * a.cos(), r.radius_m * a.sin())
                    })
                    .collect();
                let ring_kmh = n.speed_limit_kmh.min(30.0);
                if scenario.handedness == Handedness::Right {
                    net.edge(&format!("r{i}"), &format!("r{j}"), 1, ring_kmh, 4, Some(&arc));
                } else {
                    let rev: Vec<(f64, f64)> = arc.into_iter().rev().collect();
                    net.edge(&format!("r{j}"), &format!("r{i}"), 1, ring_kmh, 4, Some(&rev));
                }
                net.both(&format!("o{i}"), &format!("r{i}"), n.lanes, n.speed_limit_kmh, 2);
            }
        }
        NetworkKind::Grid | NetworkKind::Spider => unreachable!("made by netgenerate"),
    }
    (format!("<nodes>\n{}</nodes>\n", net.nodes), format!("<edges>\n{}</edges>\n", net.edges))
}

/// Writes the vehicle types and seeded random trips for `end_s` seconds; returns the route file.
pub fn build_demand(
    install: &SumoInstall,
    scenario: &Scenario,
    net: &Path,
    dir: &Path,
    seed: u64,
    end_s: f64,
) -> Result<PathBuf> {
    let d = &scenario.demand;
    let total = d.mix.car + d.mix.van + d.mix.truck;
    let speed = format!("normc({:.3},{:.3},0.2,2.0)", d.speed_factor_mean, d.speed_factor_std);
    // Only where the scenario sets them, so that files without the keys give the types they
    // always did.
    let dynamics = [("accel", d.accel_mps2), ("decel", d.decel_mps2)]
        .iter()
        .filter_map(|(k, v)| v.map(|v| format!(r#" {k}="{v}""#)))
        .collect::<String>();
    let mut vtypes = String::from("<additional>\n  <vTypeDistribution id=\"mix\">\n");
    for (id, vclass, len, wid, max_kmh, p) in [
        ("car", "passenger", 4.5, 1.8, 180.0, d.mix.car),
        ("van", "delivery", 5.5, 2.0, 140.0, d.mix.van),
        ("truck", "truck", 9.0, 2.5, 100.0, d.mix.truck),
    ] {
        if p > 0.0 {
            let _ = writeln!(
                vtypes,
                r#"    <vType id="{id}" vClass="{vclass}" length="{len}" width="{wid}" maxSpeed="{:.2}" speedFactor="{speed}" sigma="{}"{dynamics} probability="{:.6}"/>"#,
                max_kmh / 3.6,
                d.imperfection,
                p / total
            );
        }
    }
    vtypes.push_str("  </vTypeDistribution>\n</additional>\n");
    let add = dir.join("vtypes.add.xml");
    std::fs::write(&add, vtypes).map_err(io_err(&add))?;
    let routes = dir.join("routes.rou.xml");
    let script = install.sumo_home.join("tools").join("randomTrips.py");
    let args: Vec<String> = vec![
        script.display().to_string(),
        "-n".into(),
        net.display().to_string(),
        "-o".into(),
        dir.join("trips.trips.xml").display().to_string(),
        "-r".into(),
        routes.display().to_string(),
        "--additional-file".into(),
        add.display().to_string(),
        "--trip-attributes".into(),
        r#"type="mix" departLane="best" departSpeed="max""#.into(),
        "--seed".into(),
        (seed % (1 << 31)).to_string(),
        "-b".into(),
        "0".into(),
        "-e".into(),
        format!("{end_s:.1}"),
        "--period".into(),
        format!("{:.6}", 3600.0 / d.vehicles_per_hour),
        "--fringe-factor".into(),
        format!("{}", d.fringe_factor),
        "--min-distance".into(),
        format!("{}", d.min_trip_m),
        "--validate".into(),
    ];
    run_tool(install, &install.python, &args, dir)?;
    Ok(routes)
}

/// Runs a SUMO tool; a failure reports the command and the end of its output.
fn run_tool(install: &SumoInstall, program: &Path, args: &[String], dir: &Path) -> Result<()> {
    let out = Command::new(program)
        .args(args)
        .current_dir(dir)
        .env("SUMO_HOME", &install.sumo_home)
        .output()
        .map_err(|e| SimError::Sumo(format!("cannot run {}: {e}", program.display())))?;
    if !out.status.success() {
        let mut text = String::from_utf8_lossy(&out.stderr).to_string();
        text += &String::from_utf8_lossy(&out.stdout);
        let tail: String =
            text.lines().rev().take(12).collect::<Vec<_>>().into_iter().rev().collect::<Vec<_>>().join("\n");
        return Err(SimError::Sumo(format!(
            "{} {} failed ({}):\n{tail}",
            program.display(),
            args.join(" "),
            out.status
        )));
    }
    Ok(())
}

/// Writes the network and demand of `scenario` for one shard seed into `work`, and returns
/// the simulation to run: warm-up unrecorded, then `duration_s` recorded.
pub fn prepare_traffic(
    install: &SumoInstall,
    scenario: &Scenario,
    seed: u64,
    work: &Path,
) -> Result<crate::synth::sumo::SimulationRequest> {
    std::fs::create_dir_all(work).map_err(io_err(work))?;
    // SUMO's tools run inside `work`: hand them absolute paths.
    let work = &std::fs::canonicalize(work).map_err(io_err(work))?;
    let sim = &scenario.simulation;
    let end_s = sim.warmup_s + sim.duration_s + sim.step_s;
    let net = build_network(install, scenario, work)?;
    let routes = build_demand(install, scenario, &net, work, seed, end_s)?;
    Ok(crate::synth::sumo::SimulationRequest {
        net,
        routes,
        seed,
        step_s: sim.step_s,
        record_from_s: sim.warmup_s,
        end_s,
    })
}

/// [`prepare_traffic`], then the simulation.
pub fn run_traffic(
    install: &SumoInstall,
    scenario: &Scenario,
    seed: u64,
    work: &Path,
    progress: &mut dyn FnMut(f64),
) -> Result<crate::synth::TrafficLog> {
    let req = prepare_traffic(install, scenario, seed, work)?;
    crate::synth::sumo::simulate(install, &req, scenario.handedness, progress)
}

#[cfg(all(test, feature = "sumo"))]
mod tests {
    use super::*;
    use crate::synth::traffic::lateral_offset;

    pub(crate) fn scenario(kind: &str, handedness: &str) -> Scenario {
        let text = format!(
            r#"
name = "t"
seed = 3
handedness = "{handedness}"
[network]
kind = "{kind}"
lanes = 2
speed_limit_kmh = 50
[demand]
vehicles_per_hour = 1800
min_trip_m = 100
[simulation]
warmup_s = 20
duration_s = 20
[output]
frame_rates_hz = [10]
scene_length_s = 10
scenes_per_shard = 1
shards = 1
"#
        );
        Scenario::parse(&text, Path::new("test.toml")).unwrap()
    }

    /// Signed offsets of vehicles from their straight edge's junction-to-junction line.
    fn offsets(log: &crate::synth::TrafficLog) -> Vec<f64> {
        let mut out = Vec::new();
        for step in log.steps.iter().step_by(10) {
            for v in step {
                let Some(e) = v.edge else { continue };
                let e = &log.roads.edges[e as usize];
                out.push(lateral_offset(e.from, e.to, v.position));
            }
        }
        out
    }

    #[test]
    fn signalled_junctions_make_traffic_stop_where_priority_ones_let_it_flow() {
        let install = SumoInstall::locate().expect("SUMO installed by the set-up command");
        let stopped = |junctions: JunctionControl| {
            let dir = tempfile::tempdir().unwrap();
            let mut s = scenario("grid", "right");
            s.network.junctions = junctions;
            let log = run_traffic(&install, &s, 11, dir.path(), &mut |_| {}).unwrap();
            let net = std::fs::read_to_string(dir.path().join("net.net.xml")).unwrap();
            let states: Vec<f64> =
                log.steps.iter().step_by(10).flatten().filter(|v| v.edge.is_some()).map(|v| v.speed).collect();
            let share = states.iter().filter(|&&v| v < 0.1).count() as f64 / states.len() as f64;
            (net.contains("<tlLogic"), share)
        };
        let (lights_p, flowing) = stopped(JunctionControl::Priority);
        let (lights_t, signalled) = stopped(JunctionControl::TrafficLight);
        assert!(!lights_p && lights_t, "signals only where asked for");
        // Measured: 2.7% standing with priority junctions, 41.5% with signals.
        assert!(signalled > flowing + 0.05, "standing share: priority {flowing:.3}, traffic lights {signalled:.3}");
    }

    #[test]
    fn a_gentler_deceleration_makes_the_hardest_braking_gentler() {
        let install = SumoInstall::locate().expect("SUMO installed by the set-up command");
        // The 5th percentile of the speed change over 1 s, m/s^2, on signalled junctions.
        let hardest = |decel: Option<f64>| {
            let dir = tempfile::tempdir().unwrap();
            let mut s = scenario("grid", "right");
            s.network.junctions = JunctionControl::TrafficLight;
            s.demand.decel_mps2 = decel;
            let log = run_traffic(&install, &s, 11, dir.path(), &mut |_| {}).unwrap();
            let speed = |k: usize, id: u32| log.steps[k].iter().find(|v| v.vehicle == id).map(|v| v.speed);
            let mut a: Vec<f64> = (0..log.steps.len() - 20)
                .step_by(10)
                .flat_map(|k| log.steps[k].iter().map(move |v| (k, v.vehicle, v.speed)))
                .filter_map(|(k, id, v0)| Some(speed(k + 20, id)? - v0))
                .collect();
            a.sort_by(f64::total_cmp);
            a[a.len() / 20]
        };
        let (sumo, gentle) = (hardest(None), hardest(Some(1.5)));
        // Measured: -4.49 with SUMO's car (4.5), -3.00 with 1.5 (Krauss may brake beyond it
        // where a signal turns, and the driver's imperfection adds to it).
        assert!(gentle > sumo + 1.0, "5th percentile of acceleration: SUMO's decel {sumo:.2}, 1.5 m/s^2 {gentle:.2}");
    }

    #[test]
    fn vehicles_keep_right_in_right_hand_nets_and_left_in_left_hand_ones() {
        let install = SumoInstall::locate().expect("SUMO installed by the set-up command");
        for (kind, side) in [("grid", "right"), ("grid", "left"), ("arterial", "right"), ("arterial", "left")] {
            let dir = tempfile::tempdir().unwrap();
            let s = scenario(kind, side);
            let log = run_traffic(&install, &s, 11, dir.path(), &mut |_| {}).unwrap();
            let off = offsets(&log);
            assert!(off.len() > 200, "{kind}/{side}: only {} samples", off.len());
            let wrong = off.iter().filter(|o| if side == "right" { **o > 0.0 } else { **o < 0.0 }).count();
            assert_eq!(wrong, 0, "{kind}/{side}: {wrong} of {} vehicle states on the wrong side", off.len());
            let mean = off.iter().sum::<f64>() / off.len() as f64;
            // Two lanes of 3.2 m: centres at 1.6 and 4.8 m from the centre line.
            assert!((1.0..5.5).contains(&mean.abs()), "{kind}/{side}: mean offset {mean}");
        }
    }
}
