//! `infer generate` end to end: SUMO through the worker processes, shards, manifest, resume,
//! determinism, and the synthetic data read by the same commands as KITTI.

mod common;

use std::path::{Path, PathBuf};

use common::*;
use infer_sim::synth::load_dataset;
use infer_sim::{Handedness, Scene};

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios").join(format!("{name}.toml"))
}

fn generate(name: &str, out: &Path, extra: &[&str]) -> String {
    let path = scenario(name);
    let mut args = vec!["generate", path.to_str().unwrap(), "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    let o = infer(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    stderr(&o) + &stdout(&o)
}

/// Waits until shard 0's worker of the run into `out` simulates (its process and its work
/// folder exist); returns its `pgrep -af` line's first word, the PID.
fn wait_for_first_worker(out: &Path) -> String {
    let worker = format!("worker generate shard 0 of {}", out.display());
    let started = std::time::Instant::now();
    loop {
        if let Some(line) = processes_mentioning(&worker).first().filter(|_| out.join(".work-00000").exists()) {
            return line.split_whitespace().next().unwrap().to_string();
        }
        assert!(started.elapsed().as_secs() < 120, "the worker never started");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// What an interrupted or failed run left in `out`: work folders and temporary files.
fn leftovers(out: &Path) -> Vec<String> {
    std::fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(".work-") || n.contains(".tmp"))
        .collect()
}

/// Signed lateral offsets (ego-left positive) of oncoming vehicles within 40 m ahead.
fn oncoming_offsets(scenes: &[Scene]) -> Vec<f64> {
    let mut out = Vec::new();
    for s in scenes {
        for f in &s.frames {
            for a in &f.agents {
                let local = f.ego.to_local(a.position);
                let dh = f.ego.heading_to_local(a.heading);
                if dh.cos() < -0.95 && (3.0..40.0).contains(&local.x) && local.y.abs() < 12.0 {
                    out.push(local.y);
                }
            }
        }
    }
    out
}

#[test]
fn left_and_right_hand_datasets_come_out_driving_on_their_side_and_evaluate_like_kitti() {
    let dir = tempfile::tempdir().unwrap();
    for (name, hand) in [("town-grid-rht", Handedness::Right), ("town-grid-lht", Handedness::Left)] {
        let out = dir.path().join(name);
        generate(name, &out, &["--shards", "1"]);
        let (manifest, scenes) = load_dataset(&out).unwrap();
        assert_eq!(manifest.handedness, hand);
        assert!(manifest.sumo_version.contains("1.28.0"), "{}", manifest.sumo_version);
        assert_eq!(scenes.len(), 2);
        assert!(scenes.iter().all(|s| s.handedness == hand && s.frames.len() == 200 && !s.map.is_empty()));
        // Oncoming traffic passes on the ego's left in right-hand traffic, on its right in left-hand.
        let off = oncoming_offsets(&scenes);
        assert!(off.len() > 20, "{name}: {} oncoming samples", off.len());
        let on_left = off.iter().filter(|y| **y > 0.0).count() as f64 / off.len() as f64;
        match hand {
            Handedness::Right => assert!(on_left > 0.95, "{name}: {on_left}"),
            Handedness::Left => assert!(on_left < 0.05, "{name}: {on_left}"),
        }

        let o =
            infer(&["eval", "--data", out.to_str().unwrap(), "--predictor", "cv", "--folds", "2", "--filter", "loose"]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(stdout(&o).contains(&format!("synthetic {name}")), "{}", stdout(&o));
        assert!(stdout(&o).contains("ADE top-1 (m)"));

        let png = dir.path().join(format!("{name}-png"));
        let seq = &scenes[0].provenance.sequence;
        let o = infer(&[
            "data",
            "render",
            "--data",
            out.to_str().unwrap(),
            "--sequence",
            seq,
            "--frames",
            "50",
            "--out",
            png.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let img = image::open(png.join(format!("{seq}_0050.png"))).unwrap().to_rgb8();
        let road = img.pixels().filter(|p| p.0 == [0, 150, 160]).count();
        assert!(road > 2000, "{name}: only {road} road pixels in the rendering");
    }
}

#[test]
fn shards_are_byte_identical_across_worker_counts_and_an_interrupted_run_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    generate("arterial-lht", &a, &["--shards", "2", "--jobs", "2"]);
    generate("arterial-lht", &b, &["--shards", "2", "--jobs", "1"]);
    let read = |d: &Path, f: &str| std::fs::read(d.join(f)).unwrap();
    for f in ["shard-00000.json.gz", "shard-00001.json.gz", "manifest.json", "scenario.toml"] {
        assert!(read(&a, f) == read(&b, f), "{f} differs between --jobs 2 and --jobs 1");
    }
    // Interrupt: a shard lost after the manifest listed it, and a temporary file left behind.
    std::fs::remove_file(b.join("shard-00001.json.gz")).unwrap();
    std::fs::write(b.join("shard-00002.json.tmp999"), b"partial").unwrap();
    let log = generate("arterial-lht", &b, &["--shards", "2", "--jobs", "1"]);
    assert!(log.contains("resuming: 1 of 2 shards already made"), "{log}");
    assert!(read(&a, "shard-00001.json.gz") == read(&b, "shard-00001.json.gz"));
    assert!(!b.join("shard-00002.json.tmp999").exists());
    // A finished dataset reruns as a no-op.
    let log = generate("arterial-lht", &b, &["--shards", "2"]);
    assert!(log.contains("2 shards (0 new)"), "{log}");
    // Another scenario in the same folder is refused unless forced.
    let o =
        infer(&["generate", scenario("arterial-rht").to_str().unwrap(), "--out", b.to_str().unwrap(), "--shards", "1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("holds a dataset of another scenario"), "{}", stderr(&o));
    // Fewer shards than the folder holds is refused, not a silently smaller dataset; --force
    // shrinks it.
    let lht = scenario("arterial-lht");
    let o = infer(&["generate", lht.to_str().unwrap(), "--out", b.to_str().unwrap(), "--shards", "1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("holds 2 shards; making 1 would drop shards 1"), "{}", stderr(&o));
    assert_eq!(load_dataset(&b).unwrap().0.shards.len(), 2);
    let log = generate("arterial-lht", &b, &["--shards", "1", "--force"]);
    assert!(log.contains("shrinking to 1 shards") && log.contains("1 shards (0 new)"), "{log}");
    assert!(!b.join("shard-00001.json.gz").exists());
    // A corrupt manifest is an error that says how to recover; --force starts over.
    std::fs::write(b.join("manifest.json"), b"{\"format\": 1, \"na").unwrap();
    let o = infer(&["generate", lht.to_str().unwrap(), "--out", b.to_str().unwrap(), "--shards", "1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("not a manifest") && stderr(&o).contains("--force deletes"), "{}", stderr(&o));
    let log = generate("arterial-lht", &b, &["--shards", "1", "--force"]);
    assert!(log.contains("--force: starting over") && log.contains("1 shards (1 new)"), "{log}");
    assert!(read(&a, "shard-00000.json.gz") == read(&b, "shard-00000.json.gz"));
}

#[test]
fn a_killed_worker_stops_its_sumo_tools_cleans_up_and_says_so_in_one_line() {
    assert_sigint_is_not_ignored();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("killed");
    let path = scenario("town-grid-rht");
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_infer"))
        .args(["generate", path.to_str().unwrap(), "--out", out.to_str().unwrap(), "--shards", "2", "--jobs", "1"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the first worker to be simulating, then kill it as the out-of-memory killer would.
    let pid = wait_for_first_worker(&out);
    assert!(std::process::Command::new("kill").args(["-KILL", &pid]).status().unwrap().success());
    let o = run.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    let message: Vec<&str> = err.lines().filter(|l| l.contains("failed")).collect();
    assert_eq!(message.len(), 1, "{err}");
    assert!(
        message[0].contains("shard 0 failed (killed by signal 9)") && message[0].contains("rerun to resume"),
        "{err}"
    );
    assert!(!err.contains("Traceback"), "{err}");
    assert_eq!(leftovers(&out), Vec::<String>::new(), "left behind");
    std::thread::sleep(std::time::Duration::from_millis(200));
    assert_eq!(processes_mentioning(&out.display().to_string()), Vec::<String>::new(), "processes left running");
    // An interrupted run (Ctrl-C, SIGTERM) stops its workers too, though they have their own
    // process groups; the rerun clears what they left and makes both shards.
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_infer"))
        .args(["generate", path.to_str().unwrap(), "--out", out.to_str().unwrap(), "--shards", "2", "--jobs", "1"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_first_worker(&out);
    assert!(std::process::Command::new("kill").args(["-INT", &run.id().to_string()]).status().unwrap().success());
    let o = run.wait_with_output().unwrap();
    // Exit status 130, or ended by the SIGINT itself: a shell reports both as 130. A crash or
    // any other signal fails, and so does a worker left running (seen in fresh-clone runs
    // before the executor kept its group list locked across each spawn).
    use std::os::unix::process::ExitStatusExt;
    assert!(o.status.code() == Some(130) || o.status.signal() == Some(2), "{:?}: {}", o.status, stderr(&o));
    std::thread::sleep(std::time::Duration::from_millis(200));
    assert_eq!(processes_mentioning(&out.display().to_string()), Vec::<String>::new(), "workers left running");
    let log = generate("town-grid-rht", &out, &["--shards", "2", "--jobs", "1"]);
    assert!(log.contains("2 shards (2 new)"), "{log}");
}

#[test]
fn output_frame_rates_are_exact_and_horizons_stay_in_seconds() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("fast");
    generate("town-grid-rht-15hz", &out, &["--shards", "1"]);
    let (_, scenes) = load_dataset(&out).unwrap();
    for s in &scenes {
        assert_eq!(s.frame_rate, 15.0);
        assert_eq!(s.frames.len(), 300, "20 s at 15 Hz");
        for (i, f) in s.frames.iter().enumerate() {
            assert_eq!(f.time, i as f64 / 15.0);
        }
        // Distance covered between consecutive frames matches SUMO's speeds over 1/15 s
        // (in aggregate: single steps differ in turns, where the centre cuts the corner).
        let (mut moved, mut expected) = (0.0, 0.0);
        for t in s.tracks() {
            for w in t.states.windows(2).filter(|w| w[1].0 == w[0].0 + 1) {
                moved += (w[1].1.position - w[0].1.position).norm();
                expected += (w[0].1.speed.unwrap() + w[1].1.speed.unwrap()) / 2.0 / 15.0;
            }
        }
        assert!(expected > 100.0, "{expected} m of motion");
        assert!((moved / expected - 1.0).abs() < 0.03, "moved {moved} m, speeds say {expected} m");
    }
    // A dataset at two rates holds the same vehicles twice: eval refuses to pool it and scores
    // one rate when asked, printing the rate exactly.
    let two = dir.path().join("two-rates.toml");
    let text = std::fs::read_to_string(scenario("town-grid-rht-5hz")).unwrap();
    std::fs::write(&two, text.replace("frame_rates_hz = [5]", "frame_rates_hz = [5, 12.5]")).unwrap();
    let both = dir.path().join("both");
    let o = infer(&["generate", two.to_str().unwrap(), "--out", both.to_str().unwrap(), "--shards", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = infer(&["eval", "--data", both.to_str().unwrap(), "--filter", "loose"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("scenes at 5, 12.5 Hz") && stderr(&o).contains("--frame-rate"), "{}", stderr(&o));
    let o = infer(&[
        "eval",
        "--data",
        both.to_str().unwrap(),
        "--filter",
        "loose",
        "--frame-rate",
        "12.5",
        "--bootstrap",
        "10",
    ]);
    assert!(o.status.success() && stdout(&o).contains("(12.5 Hz,"), "{}{}", stdout(&o), stderr(&o));
    every_data_command_refuses_to_pool_rates(&both, dir.path());
}

/// The subcommand paths (`["data", "split"]`, `["eval"]`) whose help offers `--data`, read
/// from the help pages themselves, so a new subcommand is walked without being listed here.
fn commands_taking_data() -> Vec<Vec<String>> {
    fn walk(path: Vec<String>, found: &mut Vec<Vec<String>>) {
        let mut args = path.clone();
        args.push("--help".into());
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let help = stdout(&infer(&args));
        if help.contains("--data <") {
            found.push(path.clone());
        }
        let Some(list) = help.split("Commands:\n").nth(1) else { return };
        for line in list.lines().take_while(|l| !l.trim().is_empty()) {
            // A command's line starts with two spaces and its name; wrapped text has more.
            let Some(name) = line.strip_prefix("  ").filter(|l| !l.starts_with(' ')) else { continue };
            let name = name.split_whitespace().next().unwrap_or_default();
            if name != "help" {
                let mut sub = path.clone();
                sub.push(name.to_string());
                walk(sub, found);
            }
        }
    }
    let mut found = Vec::new();
    walk(Vec::new(), &mut found);
    found
}

/// Every subcommand that reads `--data` refuses a dataset of two frame rates (it holds each
/// vehicle once per rate: pooled, a vehicle counts twice and can sit in two folds), except
/// the two that only describe or draw named scenes.
fn every_data_command_refuses_to_pool_rates(both: &Path, scratch: &Path) {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/infer-skip-mean-position-w0-kitti-64");
    let model = model.to_str().unwrap();
    let results = scratch.join("b.json");
    let commands = commands_taking_data();
    assert!(commands.len() >= 12, "{commands:?}");
    for (i, path) in commands.iter().enumerate() {
        let name = path.join(" ");
        // A folder of its own: some commands refuse an --out that exists.
        let out = scratch.join(format!("out-{i}"));
        let out = out.to_str().unwrap();
        // What each needs besides --data to reach its data.
        let extra: &[&str] = match name.as_str() {
            "data summary" => &[],
            "data render" => &["--sequence", "none", "--out", out],
            "data split" => &["--model", model],
            "eval" | "track" => &[],
            "compare" => &["cv", "ctrv"],
            "train" | "export" => &["--out", out],
            "benchmark" => &["--no-train", "--out", out, "--results", results.to_str().unwrap()],
            "ensemble" => &["--blend", "cv", "--out", out, model],
            "diagnose" => &["--out", out, model],
            "check transfer" => {
                &["--model", "cv", "--train-domain", "rht", "--test-domain", "lht", "--max-ratio", "1.1"]
            }
            other => panic!("`infer {other}` takes --data: add what it needs here, and make it refuse two rates"),
        };
        let mut args: Vec<&str> = path.iter().map(String::as_str).collect();
        args.extend(["--data", both.to_str().unwrap()]);
        args.extend_from_slice(extra);
        let o = infer(&args);
        match name.as_str() {
            // Describes every rate the dataset holds.
            "data summary" => {
                assert!(o.status.success(), "{name}: {}", stderr(&o));
                assert!(stdout(&o).contains("5hz") && stdout(&o).contains("12.5hz"), "{name}: {}", stdout(&o));
            }
            // Draws one scene, named with its rate: refused for the unknown name only.
            "data render" => assert!(stderr(&o).contains("none"), "{name}: {}", stderr(&o)),
            _ => {
                assert_eq!(o.status.code(), Some(2), "{name}: {}{}", stdout(&o), stderr(&o));
                assert!(stderr(&o).contains("scenes at 5, 12.5 Hz"), "{name}: {}", stderr(&o));
            }
        }
    }
}

#[test]
fn a_missing_sumo_install_is_reported_with_the_command_that_installs_it() {
    let dir = tempfile::tempdir().unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_infer"))
        .args([
            "generate",
            scenario("town-grid-rht").to_str().unwrap(),
            "--out",
            dir.path().join("x").to_str().unwrap(),
        ])
        .env("INFER_VENV", dir.path().join("no-venv"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("SUMO is not installed") && e.contains("pip install eclipse-sumo==1.28.0 libsumo==1.28.0"),
        "{e}"
    );
}

#[test]
fn a_bad_scenario_is_an_error_naming_the_file_and_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(scenario("town-grid-rht")).unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, text.replace("lanes = 2", "lanes = 2\nlane_count = 3")).unwrap();
    let o = infer(&["generate", bad.to_str().unwrap(), "--out", dir.path().join("x").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("bad.toml") && stderr(&o).contains("lane_count"), "{}", stderr(&o));
    std::fs::write(&bad, text.replace("range_m = 60", "range_m = -1")).unwrap();
    let o = infer(&["generate", bad.to_str().unwrap(), "--out", dir.path().join("x").to_str().unwrap()]);
    assert!(stderr(&o).contains("`sensor.range_m` = -1 is out of range"), "{}", stderr(&o));
    assert!(!dir.path().join("x").exists(), "nothing is written for a bad scenario");
}

#[test]
fn every_shipped_scenario_is_valid() {
    // The shipped ones and the pretraining mixes' folders below them.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let mut folders = vec![dir.clone()];
    let mut n = 0;
    while let Some(folder) = folders.pop() {
        for e in std::fs::read_dir(&folder).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                folders.push(p);
            } else if p.extension().is_some_and(|x| x == "toml") {
                let s = infer_sim::synth::Scenario::load(&p).unwrap_or_else(|e| panic!("{e}"));
                assert_eq!(p.file_stem().unwrap().to_str().unwrap(), s.name, "file name = scenario name");
                n += 1;
            }
        }
    }
    assert!(n >= 8 + 10 + 8, "{n} scenarios");
}

#[test]
fn infer_train_reads_a_synthetic_dataset_and_resume_refuses_other_data() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("syn");
    generate("town-grid-rht", &data, &["--shards", "1"]);
    // The same traffic at 5 and 10 Hz, mixed into training at both rates (a mix gives only
    // training windows, so the one-rate rule of folds and scores does not apply to it).
    let two_rates = dir.path().join("two-rates.toml");
    let text = std::fs::read_to_string(scenario("town-grid-rht")).unwrap();
    let text =
        text.replace("frame_rates_hz = [10]", "frame_rates_hz = [5, 10]").replace("\nshards = 2", "\nshards = 1");
    std::fs::write(&two_rates, text.replace("name = \"town-grid-rht\"", "name = \"two-rates\"")).unwrap();
    let mixed = dir.path().join("mixed");
    let o = infer(&["generate", two_rates.to_str().unwrap(), "--out", mixed.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let run = dir.path().join("run");
    let (data_s, run_s) = (data.to_str().unwrap(), run.to_str().unwrap());
    let o = infer(&["train", "--data", mixed.to_str().unwrap(), "--out", run_s, "--epochs", "1"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("make one dataset per rate"), "{}", stderr(&o));
    let o = infer(&[
        "train",
        "--data",
        data_s,
        "--mix",
        mixed.to_str().unwrap(),
        "--out",
        run_s,
        "--epochs",
        "1",
        "--curriculum-epochs",
        "1",
        "--grid-size",
        "32",
        "--resolution",
        "4",
        "--filter",
        "loose",
        "--folds",
        "3",
        "--val-fold",
        "1",
        "--test-fold",
        "0",
        "--seeds",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("done: 1 epoch,"), "{}", stdout(&o));
    assert!(stderr(&o).contains("  + ") && stderr(&o).contains("two-rates"), "{}", stderr(&o));
    let cfg = std::fs::read_to_string(run.join("best/config.json")).unwrap();
    assert!(cfg.contains("synthetic town-grid-rht"), "the data is recorded beside the weights: {cfg}");
    let o = infer(&["train", "--out", run_s, "--resume"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("was trained on synthetic town-grid-rht"), "{}", stderr(&o));
}

#[test]
fn a_relative_output_folder_works_from_any_working_directory() {
    let dir = tempfile::tempdir().unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_infer"))
        .args(["generate", scenario("roundabout-lht").to_str().unwrap(), "--out", "data/rel", "--shards", "1"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(dir.path().join("data/rel/shard-00000.json.gz").exists());
    assert!(!dir.path().join("data/rel/.work-00000").exists(), "SUMO's scratch files are removed");
}

#[test]
fn a_demand_too_thin_for_any_scene_is_an_error_not_an_empty_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let thin = dir.path().join("thin.toml");
    let text = std::fs::read_to_string(scenario("town-grid-rht")).unwrap();
    assert!(text.contains("vehicles_per_hour = 6000"));
    std::fs::write(&thin, text.replace("vehicles_per_hour = 6000", "vehicles_per_hour = 1")).unwrap();
    let out = dir.path().join("thin");
    let o = infer(&["generate", thin.to_str().unwrap(), "--out", out.to_str().unwrap(), "--shards", "1"]);
    assert_eq!(o.status.code(), Some(2), "{}{}", stdout(&o), stderr(&o));
    assert!(
        stderr(&o).contains("hold no scene") && stderr(&o).contains("demand.vehicles_per_hour (now 1)"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn sigterm_to_a_generate_started_under_nohup_leaves_no_process_and_no_work_folder() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d");
    let path = scenario("town-grid-rht");
    // As `nohup infer generate ... &` from a script: SIGHUP and SIGINT ignored, which once
    // kept the handler from being installed at all (SIGTERM then orphaned the workers).
    let run = std::process::Command::new("sh")
        .args(["-c", "trap '' INT HUP; exec nohup \"$0\" \"$@\""])
        .arg(env!("CARGO_BIN_EXE_infer"))
        .args(["generate", path.to_str().unwrap(), "--out", out.to_str().unwrap(), "--shards", "4", "--jobs", "2"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_first_worker(&out);
    assert!(std::process::Command::new("kill").args(["-TERM", &run.id().to_string()]).status().unwrap().success());
    let o = run.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{:?}: {}", o.status, stderr(&o));
    std::thread::sleep(std::time::Duration::from_millis(200));
    assert_eq!(processes_mentioning(&out.display().to_string()), Vec::<String>::new(), "processes left running");
    assert_eq!(leftovers(&out), Vec::<String>::new(), "left behind");
}

#[test]
fn a_second_run_on_a_folder_in_use_is_refused_and_the_first_finishes_intact() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d");
    let path = scenario("town-grid-rht");
    let first = spawn_infer(&[
        "generate",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--shards",
        "2",
        "--jobs",
        "1",
    ]);
    let started = std::time::Instant::now();
    while !out.join(".work-00000").exists() {
        assert!(started.elapsed().as_secs() < 120, "the first run never started a worker");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let o =
        infer(&["generate", path.to_str().unwrap(), "--out", out.to_str().unwrap(), "--shards", "2", "--jobs", "1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains(&format!("in use by PID {} (infer generate)", first.id())), "{}", stderr(&o));
    let o = first.wait_with_output().unwrap();
    assert!(o.status.success(), "the first run was disturbed: {}", stderr(&o));
    let (manifest, _) = load_dataset(&out).unwrap();
    assert_eq!(manifest.shards.len(), 2);
    assert!(!out.join(".infer-lock").exists(), "the lock is released");
}
