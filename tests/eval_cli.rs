//! `infer eval` end to end on the real KITTI folder.

mod common;

use common::*;

fn eval_json(extra: &[&str]) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.json");
    let mut args = vec!["eval", "--kitti-root", KITTI, "--bootstrap", "100", "--json", path.to_str().unwrap()];
    args.extend_from_slice(extra);
    let o = infer(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("ADE top-1 (m)"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn ade(r: &serde_json::Value) -> Vec<f64> {
    r["horizons"].as_array().unwrap().iter().map(|h| h["ade"]["mean"].as_f64().unwrap()).collect()
}

#[test]
fn baselines_score_every_horizon_and_state_their_protocol() {
    let r = eval_json(&["--predictor", "cv", "--protocol", "paper"]);
    assert_eq!(r["protocol"], "paper");
    assert!(r["future_information"].as_str().unwrap().contains("future ego poses"));
    assert_eq!(r["horizons"].as_array().unwrap().len(), 4);
    let a = ade(&r);
    // Cumulative ADE grows with the horizon.
    assert!(a.windows(2).all(|w| w[0] < w[1]), "{a:?}");
    assert!(r["n_tracks"].as_u64().unwrap() >= 60);
    let h = &r["horizons"][3];
    assert!(h["ade"]["ci_low"].as_f64().unwrap() < a[3] && a[3] < h["ade"]["ci_high"].as_f64().unwrap());
    assert_eq!(r["per_fold"].as_array().unwrap().len(), 5);

    let m = eval_json(&["--predictor", "markov", "--protocol", "strict", "--filter", "loose"]);
    assert_eq!(m["protocol"], "strict");
    // Looser filter: more tracks at 1 s than at 4 s.
    let n: Vec<u64> = m["horizons"].as_array().unwrap().iter().map(|h| h["n_tracks"].as_u64().unwrap()).collect();
    assert!(n[0] > n[3], "{n:?}");
    // A grid filter's K peaks can only help: minADE_K <= its own top-1 trajectory's ADE.
    for h in m["horizons"].as_array().unwrap() {
        assert!(h["min_ade"]["mean"].as_f64().unwrap() <= h["ade"]["mean"].as_f64().unwrap() + 1e-9);
    }
}

#[test]
fn constant_velocity_scores_the_same_on_mirrored_kitti() {
    // Mirroring is a reflection of every ego frame; a predictor that knows no handedness must
    // score identically (the 0.25 m scoring grid is symmetric about the ego's axis).
    for protocol in ["paper", "strict"] {
        let a = ade(&eval_json(&["--predictor", "cv", "--protocol", protocol]));
        let b = eval_json(&["--predictor", "cv", "--protocol", protocol, "--mirror"]);
        assert!(b["dataset"].as_str().unwrap().contains("mirrored"));
        for (x, y) in a.iter().zip(ade(&b)) {
            assert!((x - y).abs() < 1e-9, "{protocol}: {a:?} vs mirrored");
        }
    }
}

#[test]
fn sequence_folds_and_bad_requests() {
    let r = eval_json(&["--predictor", "ctrv", "--split", "sequences", "--folds", "3"]);
    assert_eq!(r["split"], "sequences");
    assert_eq!(r["per_fold"].as_array().unwrap().len(), 3);
    let o = infer(&["eval", "--kitti-root", KITTI, "--folds", "0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--folds must be at least 1"));
    // Zero resamples would print zero-width intervals; zero jobs would run nothing.
    for args in [
        &["eval", "--bootstrap", "0"][..],
        &["compare", "cv", "frozen", "--bootstrap", "0"],
        &["eval", "-k", "0"],
        // Zero rollouts ran one, silently.
        &["eval", "--rollouts", "0"],
    ] {
        let o = infer(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains("must be at least 1"), "{}", stderr(&o));
    }
    // An output option of one model's eval must not be accepted and then silently not written.
    let o = infer(&["compare", "cv", "frozen", "--kitti-root", KITTI, "--per-track", "x.csv"]);
    assert!(!o.status.success() && stderr(&o).contains("does not take --per-track"), "{}", stderr(&o));
    let o = infer(&["generate", "scenarios/none.toml", "--out", "x", "--jobs", "0"]);
    assert!(o.status.code() == Some(2) && stderr(&o).contains("--jobs <JOBS>"), "{}", stderr(&o));
    let o = infer(&["eval", "--data", "shards/", "--kitti-root", KITTI]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--data shards/"));
    // A mistyped grid size aborted with a 200 GB allocation and a backtrace.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("png");
    let render = ["data", "render", "--kitti-root", KITTI, "--sequence", "0001", "--out", out.to_str().unwrap()];
    let o = infer(&[&render[..], &["--size", "100000"]].concat());
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("100000 cells per side: it must be 1 to 8192"), "{}", stderr(&o));
    assert!(!stderr(&o).contains("backtrace") && !out.exists(), "{}", stderr(&o));
    // An --out that cannot be written fails before any training, not after an epoch.
    let o = infer(&["train", "--kitti-root", KITTI, "--out", "/proc/infer-cannot-write-here", "--epochs", "1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("/proc/infer-cannot-write-here") && !stderr(&o).contains("epoch"), "{}", stderr(&o));
}

#[test]
fn the_same_seed_gives_the_same_bytes() {
    let a = eval_json(&["--predictor", "markov", "--fold-seed", "7"]);
    let b = eval_json(&["--predictor", "markov", "--fold-seed", "7"]);
    assert_eq!(a, b);
    let c = eval_json(&["--predictor", "markov", "--fold-seed", "8"]);
    assert_ne!(a["per_fold"], c["per_fold"]);
    // The bootstrap seed moves the intervals, not the folds or the means.
    let d = eval_json(&["--predictor", "markov", "--fold-seed", "7", "--bootstrap-seed", "3"]);
    assert_eq!(a["per_fold"], d["per_fold"]);
    assert_ne!(a["horizons"], d["horizons"]);
}

#[test]
fn the_demo_writes_summary_renders_synthetic_sets_and_every_baseline_table() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    // --full: the long parts too (the committed networks in the sweep, the fine-tune).
    let o = infer(&["demo", "--full", "--kitti-root", KITTI, "--out", out.to_str().unwrap(), "--bootstrap", "20"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let console = stdout(&o);
    assert!(console.contains(&format!("report: {}", out.join("report").join("index.html").display())));
    assert!(console.contains("PASS: within the bounds at every horizon"), "the transfer gate ran");
    // A numbered plan, a header and a time per step, and a summary that answers.
    assert!(console.starts_with("infer demo: 7 steps"), "{console}");
    for k in 1..=7 {
        assert!(console.contains(&format!("\n[{k}/7] ")), "no header of step {k}: {console}");
    }
    let summary = console.split("\nSummary (").nth(1).expect("no summary");
    assert!(summary.contains("benchmark (committed, nested cross-validation): ") && summary.contains(" at 4 s: "));
    assert!(summary.contains("sequences split, paper protocol") && summary.contains("transfer gate"), "{summary}");
    assert!(!console.contains("| --- |") && !console.contains("|---|"), "Markdown tables on the console: {console}");
    assert!(out.join("sweep").join("results.json").exists());
    // The committed checkpoint, fine-tuned on the synthetic set and scored on KITTI's fold 0.
    assert!(out.join("finetune").join("best").join("model.bpk").exists());
    let ft: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("finetuned_kitti_fold0.json")).unwrap()).unwrap();
    assert_eq!(ft["predictor"], "infer-skip");
    assert_eq!(ft["n_tracks"], 20);
    let page = std::fs::read_to_string(out.join("report").join("index.html")).unwrap();
    assert!(page.contains("transfer_matrix.png"));
    // The learned models are in the sweep and its report, each with its paired verdicts.
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep").join("results.json")).unwrap()).unwrap();
    let verdicts = results["verdicts"].as_array().unwrap();
    for m in ["infer-skip-mean-position-kitti-64", "infer-skip-paper-network-kitti-64", "cv"] {
        assert!(page.contains(m), "{m} missing from the report");
        let of = |q: &str| verdicts.iter().filter(|v| v["model"] == m && v["question"] == q).count();
        assert!(of("handedness") >= 1 && of("frame-rate") >= 1, "{m}: {verdicts:?}");
    }
    assert!(page.contains("<table id=\"verdicts\"") && page.contains("<td>rht to lht transfer</td>"), "no verdicts");
    // Which model is best on each test set, learned models among them.
    let best = page.split("<table id=\"standings\"").nth(1).expect("no standings").split("</table>").next().unwrap();
    assert!(best.contains("infer-skip-mean-position-kitti-64 ") && best.contains("<td>kitti</td>"), "{best}");
    // Every committed experiment below the sweep (the channel ablation among them), each with
    // its best models and verdicts.
    let mut names = Vec::new();
    for e in std::fs::read_dir("experiments/results").unwrap() {
        let path = e.unwrap().path();
        // The benchmark has a section of its own (below); its Markdown table is no sweep.
        if path.file_name().unwrap() == "benchmark.json" || path.extension().is_none_or(|x| x != "json") {
            continue;
        }
        let text = std::fs::read_to_string(path).unwrap();
        let r: serde_json::Value = serde_json::from_str(&text).unwrap();
        names.push(r["name"].as_str().unwrap().to_string());
    }
    assert!(names.iter().any(|n| n == "channel-ablation"), "{names:?}");
    for name in &names {
        let section = page.split(&format!("Experiment: {name} ")).nth(1).unwrap_or_else(|| panic!("no {name} section"));
        let section = section.split("class=\"experiment\"").next().unwrap();
        assert!(
            section.contains("Best on each test set") && section.contains("<h2>Verdicts</h2>"),
            "{name}: {section}"
        );
    }
    // The committed benchmark first, before the sweep's own tables: the sequence split under
    // the paper protocol leads, with every baseline in it.
    let at = |needle: &str| page.find(needle).unwrap_or_else(|| panic!("no {needle} in the report"));
    assert!(at("<section id=\"benchmark\">") < at("<table id=\"standings\""), "the benchmark is not first");
    // Its answer first: the best learned model against its strongest baseline, with the interval
    // and the tracks it rests on, above every table.
    assert!(at("<p id=\"headline\"><strong>The answer:</strong>") < at("<table"), "no answer on the first screen");
    assert!(page[at("<p id=\"headline\">")..].split("</p>").next().unwrap().contains(" tracks of "), "no track set");
    assert!(at("<h3>sequences split, paper protocol</h3>") < at("<h3>trajectories split, paper protocol</h3>"));
    let bench = page.split("<table id=\"benchmark-0\"").nth(1).unwrap().split("</table>").next().unwrap();
    for m in ["cv", "ctrv", "kalman", "stationary", "markov", "ridge"] {
        assert!(bench.contains(&format!("<td class=\"name\">{m}</td>")), "{m} missing from the benchmark table");
    }
    // Per-step curves beside cv and frozen, and each network's rolled-out maps.
    assert!(page.contains("<img src=\"per_step_0.png\""), "no per-step curves");
    for m in ["infer-skip-mean-position-kitti-64", "infer-skip-paper-network-kitti-64"] {
        assert!(page.contains(&format!("Rolled-out maps: {m}")), "no rollout strips of {m}");
    }
    // A transfer-matrix row per model, each entry with its ratio to the model's own domain.
    let rows = results["transfer_matrix"]["rows"].as_array().unwrap();
    assert!(rows.iter().any(|r| r["model"] == "infer-skip-mean-position-kitti-64" && r["train_domain"] == "rht 10hz"));
    assert!(results["transfer_matrix"]["values"][0][0]["ratio"].as_f64() == Some(1.0), "the own domain's ratio is 1");
    let tables = std::fs::read_to_string(out.join("baselines.md")).unwrap();
    for p in ["cv", "ctrv", "markov", "frozen"] {
        for protocol in ["paper", "strict"] {
            assert!(out.join(format!("{p}_{protocol}.json")).exists(), "{p} {protocol}");
            assert!(tables.contains(&format!("{p} on kitti")) && tables.contains(&format!("protocol {protocol}")));
        }
    }
    // Six KITTI renderings (three frames, each also mirrored) and one per synthetic set.
    let renders: Vec<_> = std::fs::read_dir(out.join("renders")).unwrap().collect();
    assert_eq!(renders.len(), 8);
    for name in ["town-grid-rht", "town-grid-lht"] {
        assert!(tables.contains(&format!("cv on synthetic {name}")), "{name} missing from baselines.md");
        assert!(out.join("synthetic").join(name).join("manifest.json").exists());
    }
    assert!(std::fs::read_to_string(out.join("data.txt")).unwrap().contains("Lane channel: empty"));
    assert!(std::fs::read_to_string(out.join("summary.txt")).unwrap().starts_with("Summary ("));
}

#[test]
fn tracking_association_on_real_detections_scores_the_predictor_beside_constant_velocity() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("t.json");
    let o = infer(&["track", "--kitti-root", KITTI, "--predictor", "ctrv", "--json", json.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("det_02_pointrcnn"));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    let names: Vec<&str> = r.as_array().unwrap().iter().map(|x| x["predictor"].as_str().unwrap()).collect();
    assert_eq!(names, ["cv", "ctrv"]);
    for x in r.as_array().unwrap() {
        let acc = x["accuracy"].as_f64().unwrap();
        assert!((0.8..=1.0).contains(&acc), "{acc}");
        assert!(x["frames"].as_u64().unwrap() > 300 && x["undetected"].as_u64().unwrap() > 0);
    }
}

#[test]
fn a_checkpoint_is_tracked_only_on_the_fold_it_was_trained_without() {
    let dir = tempfile::tempdir().unwrap();
    let json = |name: &str| dir.path().join(name);
    let tracks = |file: &std::path::Path| -> Vec<u64> {
        let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(file).unwrap()).unwrap();
        r.as_array().unwrap().iter().map(|x| x["tracks"].as_u64().unwrap()).collect()
    };
    let ckpt = concat!(env!("CARGO_MANIFEST_DIR"), "/models/infer-skip-mean-position-kitti-64");
    let o = infer(&["track", "--kitti-root", KITTI, "--model", ckpt, "--json", json("net.json").to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("tracking fold 0 only"), "{}", stdout(&o));
    let all = ["track", "--kitti-root", KITTI, "--model", "cv", "--json"];
    let o = infer(&[&all[..], &[json("all.json").to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let o = infer(&[&all[..], &[json("f0.json").to_str().unwrap(), "--only-fold", "0"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let (net, all, f0) = (tracks(&json("net.json")), tracks(&json("all.json")), tracks(&json("f0.json")));
    assert_eq!(net, [f0[0], f0[0]], "the network and cv on the held-out fold's tracks");
    assert!(f0[0] > 0 && f0[0] < all[0] / 2, "fold 0 of 5: {f0:?} of {all:?}");
}

#[test]
fn per_track_results_average_to_the_table() {
    let dir = tempfile::tempdir().unwrap();
    let (csv, json) = (dir.path().join("t.csv"), dir.path().join("t.json"));
    let r = eval_json(&["--predictor", "ctrv", "--only-fold", "0", "--per-track", csv.to_str().unwrap()]);
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header[..5], ["sequence", "vehicle", "first_frame", "fold", "frame_rate_hz"]);
    let col = header.iter().position(|h| *h == "ade_4s_m").unwrap();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len() as u64, r["n_tracks"].as_u64().unwrap());
    assert!(rows.iter().all(|r| r[3] == "0"), "only fold 0");
    let mean = rows.iter().map(|r| r[col].parse::<f64>().unwrap()).sum::<f64>() / rows.len() as f64;
    assert!((mean - ade(&r)[3]).abs() < 1e-5, "{mean} vs {}", ade(&r)[3]);
    // JSON adds every step's error; the 1 s ADE is the mean of the first ten.
    let o = infer(&[
        "eval",
        "--kitti-root",
        KITTI,
        "--predictor",
        "ctrv",
        "--only-fold",
        "0",
        "--per-track",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let t = &j["tracks"][0];
    let steps: Vec<f64> = t["step_errors_m"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert!((steps[..10].iter().sum::<f64>() / 10.0 - t["ade_m"][0].as_f64().unwrap()).abs() < 1e-9);
    // A file name that says neither format is refused before scoring.
    let o = infer(&["eval", "--kitti-root", KITTI, "--per-track", "t.txt"]);
    assert!(o.status.code() == Some(2) && stderr(&o).contains("name a .csv or .json file"), "{}", stderr(&o));
}

#[test]
fn the_kitti_folder_can_come_from_the_environment_and_any_working_directory() {
    let dir = tempfile::tempdir().unwrap();
    let root = std::fs::canonicalize(KITTI).unwrap();
    let run = |env: Option<&std::path::Path>| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_infer"));
        c.args(["eval", "--predictor", "cv", "--only-fold", "0", "--bootstrap", "10"]).current_dir(dir.path());
        if let Some(r) = env {
            c.env("INFER_KITTI_ROOT", r);
        }
        c.env_remove("RUST_LOG").output().unwrap()
    };
    let o = run(Some(&root));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("ADE top-1"), "{}", stdout(&o));
    // Without it, the relative default does not resolve from elsewhere: an error naming the folder.
    let o = run(None);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("shared/data/kitti"), "{}", stderr(&o));
}

#[test]
fn an_ensemble_predicts_the_average_of_its_members_and_their_mirror_images() {
    let dir = tempfile::tempdir().unwrap();
    let root = write_fixture(&dir.path().join("kitti"), 80);
    let models = concat!(env!("CARGO_MANIFEST_DIR"), "/models");
    let members =
        [format!("{models}/infer-skip-mean-position-kitti-64"), format!("{models}/infer-skip-cv-prior-kitti-64")];
    let ens = dir.path().join("ens");
    let o = infer(&["ensemble", "--out", ens.to_str().unwrap(), "--mirror-average", &members[0], &members[1]]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("2 members") && stdout(&o).contains("mirror image"), "{}", stdout(&o));
    // Every track's top-1 positions (world metres, as --save-predictions writes them).
    let top1 = |model: &str, mirror: bool| -> Vec<Vec<[f64; 2]>> {
        let file = dir.path().join("p.json");
        let mut args = vec![
            "eval",
            "--kitti-root",
            root.to_str().unwrap(),
            "--filter",
            "loose",
            "--folds",
            "2",
            "--rollouts",
            "1",
        ];
        args.extend(["--model", model, "--save-predictions", file.to_str().unwrap()]);
        if mirror {
            args.push("--mirror");
        }
        let o = infer(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
        j["tracks"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| {
                t["trajectories"][0]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
                    .collect()
            })
            .collect()
    };
    let got = top1(ens.to_str().unwrap(), false);
    assert!(!got.is_empty());
    // The mirror image is the world reflected across its x axis: y changes sign.
    let parts = [top1(&members[0], false), top1(&members[0], true), top1(&members[1], false), top1(&members[1], true)];
    for (t, track) in got.iter().enumerate() {
        for (k, p) in track.iter().enumerate() {
            let (x, y) = parts.iter().enumerate().fold((0.0, 0.0), |(x, y), (i, m)| {
                let q = m[t][k];
                let qy = if i % 2 == 1 { -q[1] } else { q[1] };
                (x + q[0] / 4.0, y + qy / 4.0)
            });
            assert!((p[0] - x).abs() < 1e-6 && (p[1] - y).abs() < 1e-6, "track {t} step {k}: {p:?} vs ({x}, {y})");
        }
    }
    // Commands that need one network say so.
    let o = infer(&["diagnose", ens.to_str().unwrap(), "--out", dir.path().join("d").to_str().unwrap()]);
    assert!(!o.status.success() && stderr(&o).contains("is an ensemble"), "{}", stderr(&o));
}

#[test]
fn a_blend_with_constant_velocity_is_fitted_on_validation_and_scored_as_fitted() {
    let dir = tempfile::tempdir().unwrap();
    // Cars at constant speed: constant velocity is exact, so the fit must lean on it wherever
    // the network is off, and the blend must score at most what either scores alone.
    let root = write_fixture(&dir.path().join("kitti"), 80);
    // The committed network, recorded as trained on 2 folds (the fixture has 4 vehicles, too
    // few for its 5); the checkpoint's seal covers the network and weights, not the split.
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/infer-skip-mean-position-kitti-64");
    let copy = dir.path().join("net");
    std::fs::create_dir(&copy).unwrap();
    std::fs::copy(src.join("model.bpk"), copy.join("model.bpk")).unwrap();
    let mut cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(src.join("config.json")).unwrap()).unwrap();
    cfg["data"]["folds"] = 2.into();
    std::fs::write(copy.join("config.json"), cfg.to_string()).unwrap();
    let member = copy.to_str().unwrap();
    let ens = dir.path().join("ens");
    let o = infer(&[
        "ensemble",
        "--kitti-root",
        root.to_str().unwrap(),
        "--out",
        ens.to_str().unwrap(),
        "--blend",
        "cv",
        member,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ens.join("ensemble.json")).unwrap()).unwrap();
    let blend = &text["blend"];
    assert_eq!(blend["baseline"], "cv");
    assert!(blend["fitted_on"].as_str().unwrap().starts_with("validation fold 1 of kitti"), "{blend}");
    let weights: Vec<f64> = blend["weights_per_s"].as_array().unwrap().iter().map(|w| w.as_f64().unwrap()).collect();
    assert_eq!(weights.len(), 4, "one per second of the 4 s future");
    assert!(weights.iter().all(|w| (0.5..=1.0).contains(w)), "cv is exact here: {weights:?}");
    // The printed fit: the blend is no worse than either part at any second.
    let out = stdout(&o);
    for line in out.lines().filter(|l| l.trim_start().chars().next().is_some_and(|c| c.is_ascii_digit())) {
        let v: Vec<f64> = line.split_whitespace().filter_map(|x| x.parse().ok()).collect();
        let (net, cv, blended) = (v[2], v[3], v[4]);
        assert!(blended <= net.min(cv) + 1e-9, "{line}");
        // Each track left out of the fit (the fixture's validation fold has several): with cv
        // exact, any weight on it can only help.
        assert_eq!(v.len(), 6, "{line}");
        assert!(v[5] <= net + 1e-9, "{line}");
    }
    assert!(out.contains("left out"), "{out}");
    // Scored under its own name; an unknown baseline in the file is an error naming the key.
    let (root_s, ens_s) = (root.to_str().unwrap(), ens.to_str().unwrap());
    let o = infer(&["eval", "--kitti-root", root_s, "--folds", "2", "--rollouts", "1", "--model", ens_s]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("+cv"), "{}", stdout(&o));
    let broken = text.to_string().replace(r#""baseline":"cv""#, r#""baseline":"cvv""#);
    std::fs::write(ens.join("ensemble.json"), broken).unwrap();
    let o = infer(&["eval", "--kitti-root", root_s, "--folds", "2", "--model", ens_s]);
    assert!(!o.status.success() && stderr(&o).contains("blend.baseline"), "{}", stderr(&o));
    let o = infer(&[
        "ensemble",
        "--kitti-root",
        root.to_str().unwrap(),
        "--out",
        dir.path().join("e2").to_str().unwrap(),
        "--blend",
        "cvv",
        member,
    ]);
    assert!(!o.status.success() && stderr(&o).contains("--blend \"cvv\""), "{}", stderr(&o));
}

#[test]
fn the_benchmark_scores_every_baseline_by_nested_folds_and_writes_its_tables() {
    let dir = tempfile::tempdir().unwrap();
    let root = write_fixture(&dir.path().join("kitti"), 80);
    let results = dir.path().join("b").join("benchmark.json");
    let o = infer(&[
        "benchmark",
        "--no-train",
        "--kitti-root",
        root.to_str().unwrap(),
        "--folds",
        "3",
        "--splits",
        "trajectories",
        "--bootstrap",
        "50",
        "--out",
        dir.path().join("runs").to_str().unwrap(),
        "--results",
        results.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&results).unwrap()).unwrap();
    let sections = r["sections"].as_array().unwrap();
    assert_eq!(sections.len(), 2, "one per protocol");
    let names: Vec<&str> =
        sections[0]["models"].as_array().unwrap().iter().map(|m| m["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["cv", "ctrv", "stationary", "markov", "frozen", "kalman", "ridge"]);
    // Every track of the folder is scored, each in exactly one outer fold.
    assert_eq!(sections[0]["tracks"], 4);
    assert_eq!(r["fits"].as_array().unwrap().len(), 3);
    // The fixture's cars drive straight at constant speed: constant velocity is exact to the cell.
    assert!(sections[1]["models"][0]["ade"][3]["mean"].as_f64().unwrap() < 0.05, "{}", sections[1]["models"][0]);
    let md = std::fs::read_to_string(results.with_extension("md")).unwrap();
    assert!(md.contains("## trajectories split, paper protocol") && stdout(&o).contains("| ridge |"));
    // No networks were asked for: the table says on which folds they were scored (none).
    assert!(md.contains("Networks scored on folds []"), "{md}");
}

#[test]
fn a_kitti_folder_missing_or_emptying_a_sequences_file_is_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let root = write_fixture(&dir.path().join("kitti"), 40);
    let t = root.join("tracking/training");
    for d in ["label_02", "poses", "det_02_pointrcnn"] {
        std::fs::copy(t.join(d).join("0000.txt"), t.join(d).join("0001.txt")).unwrap();
    }
    let summary = || infer(&["data", "summary", "--kitti-root", root.to_str().unwrap()]);
    let o = summary();
    assert!(o.status.success() && stdout(&o).contains("0001"), "{}", stderr(&o));
    // A deleted label file dropped the sequence (and let a raw drive stand in for it).
    std::fs::remove_file(t.join("label_02/0001.txt")).unwrap();
    let o = summary();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("incomplete KITTI folder: sequence 0001 has no label_02/0001.txt"), "{}", stderr(&o));
    // An emptied detection file read as "nothing detected".
    std::fs::copy(t.join("label_02/0000.txt"), t.join("label_02/0001.txt")).unwrap();
    std::fs::write(t.join("det_02_pointrcnn/0001.txt"), "").unwrap();
    let o = infer(&["track", "--kitti-root", root.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("det_02_pointrcnn/0001.txt: empty file"), "{}", stderr(&o));
}
