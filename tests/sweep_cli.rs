//! `infer sweep`: cells, results, the transfer matrix and the cache.

mod common;

use common::*;

fn sweep_file(dir: &std::path::Path, bootstrap: usize) -> std::path::PathBuf {
    let kitti = std::fs::canonicalize(KITTI).unwrap();
    let text = format!(
        r#"
name = "t"
bootstrap = {bootstrap}
kitti_root = "{}"
[[model]]
name = "cv"
baseline = "cv"
domain = "rht"
[[model]]
name = "ctrv"
baseline = "ctrv"
domain = "rht"
[[test_set]]
name = "kitti"
data = "kitti"
[axes]
handedness = ["rht", "lht"]
frame_rate_hz = [10, 5]
"#,
        kitti.display()
    );
    let p = dir.join("s.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn a_sweep_scores_every_cell_builds_the_matrix_and_reruns_from_the_cache() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let file = sweep_file(dir.path(), 50);
    let run = || infer(&["sweep", file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--jobs", "2"]);
    let o = run();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("8 cells (8 computed, 0 cached)"), "{}", stdout(&o));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    let cells = r["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 8);
    for c in cells {
        let h = c["horizons"].as_array().unwrap();
        assert_eq!(h.len(), 4);
        assert!(h[0]["n"].as_u64().unwrap() >= 90 && h[3]["ade"].as_f64().unwrap() > h[0]["ade"].as_f64().unwrap());
    }
    let m = &r["transfer_matrix"];
    // One row per model (cv and ctrv share a domain, and are not averaged together).
    assert_eq!(
        m["rows"],
        serde_json::json!([{"model": "cv", "train_domain": "rht"}, {"model": "ctrv", "train_domain": "rht"}])
    );
    assert_eq!(m["columns"].as_array().unwrap().len(), 4);
    // cv is mirror-invariant: kitti rht and lht columns agree, and lht's ratio to the model's
    // own domain (rht) is about 1.
    let cols: Vec<String> = m["columns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| format!("{} {}", c["test_set"].as_str().unwrap(), c["setting"].as_str().unwrap()))
        .collect();
    let at = |name: &str| &m["values"][0][cols.iter().position(|c| c == name).unwrap()];
    assert!(
        (at("kitti lht 10hz")["ade"].as_f64().unwrap() - at("kitti rht 10hz")["ade"].as_f64().unwrap()).abs() < 0.05
    );
    assert!((at("kitti lht 10hz")["ratio"].as_f64().unwrap() - 1.0).abs() < 0.05);
    assert_eq!(at("kitti rht 10hz")["ratio"].as_f64(), Some(1.0));
    assert!(std::fs::read_to_string(out.join("results.md")).unwrap().contains("| cv | kitti | lht | 5hz | all |"));

    let o = run();
    assert!(stdout(&o).contains("8 cells (0 computed, 8 cached)"), "{}", stdout(&o));
    // Changing a setting recomputes.
    sweep_file(dir.path(), 60);
    let o = run();
    assert!(stdout(&o).contains("8 cells (8 computed, 0 cached)"), "{}", stdout(&o));
}

#[test]
fn the_inputs_axis_degrades_what_the_predictor_sees_not_what_it_is_scored_on() {
    let dir = tempfile::tempdir().unwrap();
    let kitti = std::fs::canonicalize(KITTI).unwrap();
    let file = dir.path().join("inputs.toml");
    std::fs::write(
        &file,
        format!(
            "name = \"i\"\nbootstrap = 20\nkitti_root = \"{}\"\n[[model]]\nname = \"cv\"\nbaseline = \"cv\"\ndomain = \"rht\"\n\
             [[test_set]]\nname = \"kitti\"\ndata = \"kitti\"\n[axes]\ninputs = [\"labels\", \"detections\", \"noise-0.3\"]\n",
            kitti.display()
        ),
    )
    .unwrap();
    let out = dir.path().join("out");
    let o = infer(&["sweep", file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    let ade = |inputs: &str| {
        let c = r["cells"].as_array().unwrap().iter().find(|c| c["cell"]["inputs"] == inputs).unwrap();
        (c["horizons"][0]["n"].as_u64().unwrap(), c["horizons"][0]["ade"].as_f64().unwrap())
    };
    let (labels, detections, noisy) = (ade("labels"), ade("detections"), ade("noise-0.3"));
    // The same tracks are scored (against the labels) in every cell; what the predictor saw
    // only makes it worse.
    assert!(labels.0 == detections.0 && labels.0 == noisy.0, "{labels:?} {detections:?} {noisy:?}");
    assert!(detections.1 > labels.1 && noisy.1 > detections.1, "{labels:?} {detections:?} {noisy:?}");
    assert!(std::fs::read_to_string(out.join("results.md")).unwrap().contains("| all | detections |"));
}

#[test]
fn a_bad_sweep_file_names_the_file_and_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.toml");
    std::fs::write(
        &p,
        "name = \"x\"\n[[model]]\nname = \"m\"\nbaseline = \"lstm\"\n[[test_set]]\nname = \"k\"\ndata = \"kitti\"\n",
    )
    .unwrap();
    let o = infer(&["sweep", p.to_str().unwrap(), "--out", dir.path().join("o").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("bad.toml") && stderr(&o).contains("baseline \"lstm\""), "{}", stderr(&o));
    std::fs::write(
        &p,
        "name = \"x\"\n[[model]]\nname = \"m\"\nbaseline = \"cv\"\ndomain = \"rht\"\n[[test_set]]\nname = \"k\"\ndata = \"kitti\"\n[axes]\ninputs = [\"radar\"]\n",
    )
    .unwrap();
    let o = infer(&["sweep", p.to_str().unwrap(), "--out", dir.path().join("o").to_str().unwrap()]);
    assert!(stderr(&o).contains("`axes.inputs`: \"radar\""), "{}", stderr(&o));
    std::fs::write(&p, "name = \"x\"\nmodels = []\n").unwrap();
    let o = infer(&["sweep", p.to_str().unwrap(), "--out", dir.path().join("o").to_str().unwrap()]);
    assert!(stderr(&o).contains("unknown field `models`"), "{}", stderr(&o));
    // A checkpoint of an architecture no network has is an error naming the model (it was
    // scored as the encoder-decoder), and zero bootstrap resamples are refused.
    let ckpt = dir.path().join("ckpt");
    std::fs::create_dir_all(&ckpt).unwrap();
    let cfg = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/models/infer-skip-kitti-64/config.json"))
        .unwrap();
    std::fs::write(ckpt.join("config.json"), cfg.replace("\"InferSkip\"", "\"Lstm\"")).unwrap();
    std::fs::write(ckpt.join("model.bpk"), b"").unwrap();
    let body = |bootstrap: usize| {
        format!(
            "name = \"x\"\nbootstrap = {bootstrap}\n[[model]]\nname = \"odd\"\ncheckpoint = \"{}\"\n[[test_set]]\nname = \"k\"\ndata = \"kitti\"\n",
            ckpt.display()
        )
    };
    std::fs::write(&p, body(10)).unwrap();
    let o = infer(&["sweep", p.to_str().unwrap(), "--out", dir.path().join("o").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("model odd") && stderr(&o).contains("config.json"), "{}", stderr(&o));
    std::fs::write(&p, body(0)).unwrap();
    let o = infer(&["sweep", p.to_str().unwrap(), "--out", dir.path().join("o").to_str().unwrap()]);
    assert!(stderr(&o).contains("`bootstrap`: must be at least 1"), "{}", stderr(&o));
}

#[test]
fn a_model_of_several_seeds_is_one_row_of_their_average_and_compare_pairs_it() {
    let dir = tempfile::tempdir().unwrap();
    let root = write_fixture(&dir.path().join("kitti"), 80);
    let models = concat!(env!("CARGO_MANIFEST_DIR"), "/models");
    // Two networks of one architecture stand in for two training seeds.
    let seeds = format!("[\"{models}/infer-skip-mean-position-kitti-64\", \"{models}/infer-skip-cv-prior-kitti-64\"]");
    let body = |seeds: &str| {
        format!(
            "name = \"s\"\nbootstrap = 20\nfilter = \"loose\"\nfolds = 2\nkitti_root = \"{}\"\n\
             [[model]]\nname = \"cv\"\nbaseline = \"cv\"\n[[model]]\nname = \"net\"\ncheckpoints = {seeds}\n\
             [[test_set]]\nname = \"kitti\"\ndata = \"kitti\"\n[[compare]]\nmodel = \"net\"\nagainst = \"cv\"\n",
            root.display()
        )
    };
    let file = dir.path().join("s.toml");
    std::fs::write(&file, body(&seeds)).unwrap();
    let out = dir.path().join("out");
    let o = infer(&["sweep", file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("2 rows from 3 cells (3 computed, 0 cached)"), "{}", stdout(&o));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    let net = &r["cells"][1];
    assert_eq!(net["cell"]["model"], "net");
    let h = &net["horizons"][0];
    let seeds_ade: Vec<f64> = h["seeds"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(seeds_ade.len(), 2, "{h}");
    let mean = (seeds_ade[0] + seeds_ade[1]) / 2.0;
    assert!((h["ade"].as_f64().unwrap() - mean).abs() < 1e-9, "the row is the seeds' average: {h}");
    let compared: Vec<&serde_json::Value> =
        r["verdicts"].as_array().unwrap().iter().filter(|v| v["question"] == "models").collect();
    assert_eq!(compared.len(), 4, "net against cv at each horizon: {}", r["verdicts"]);
    assert!(std::fs::read_to_string(out.join("results.md")).unwrap().contains("2 seeds"));
    // One network listed twice is not two seeds.
    let twice = format!("[\"{models}/infer-skip-cv-prior-kitti-64\", \"{models}/infer-skip-cv-prior-kitti-64\"]");
    std::fs::write(&file, body(&twice)).unwrap();
    let o = infer(&["sweep", file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(stderr(&o).contains("model net: `checkpoints` 1 and 2 are the same network"), "{}", stderr(&o));
    // An ensemble folder is a checkpoint like any other: one cell, one row.
    let ens = dir.path().join("ens");
    let o = infer(&[
        "ensemble",
        "--out",
        ens.to_str().unwrap(),
        &format!("{models}/infer-skip-mean-position-kitti-64"),
        &format!("{models}/infer-skip-cv-prior-kitti-64"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = body(&seeds).replace(&format!("checkpoints = {seeds}"), &format!("checkpoint = \"{}\"", ens.display()));
    std::fs::write(&file, text).unwrap();
    let o = infer(&["sweep", file.to_str().unwrap(), "--out", dir.path().join("out2").to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("2 cells (2 computed, 0 cached)"), "{}", stdout(&o));
    // Its report shows the rolled-out maps of its first network, and says whose they are.
    let report = dir.path().join("report");
    let results = dir.path().join("out2/results.json");
    let o = infer(&["report", results.to_str().unwrap(), "--out", report.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert!(html.contains("Rolled-out maps: net, its network member-0"), "{html}");
}

/// Chromium's flags for a headless run on a closed network (no background connections).
const CHROMIUM_FLAGS: [&str; 8] = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
];

#[test]
fn the_report_page_renders_with_its_plots_in_headless_chromium() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let file = sweep_file(dir.path(), 20);
    let o = infer(&["sweep", file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = dir.path().join("report");
    // A second results file is an experiment section below the sweep's own (here the same one).
    let results = out.join("results.json");
    let results = results.to_str().unwrap();
    let o = infer(&["report", results, results, "--out", report.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in [
        "index.html",
        "ade_0.png",
        "per_step_0.png",
        "errors_0.png",
        "transfer_matrix.png",
        "trajectory_0_0.png",
        "trajectory_1_1.png",
        "x1_ade_0.png",
        "x1_transfer_matrix.png",
    ] {
        assert!(report.join(f).exists(), "{f}");
    }
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert!(html.contains("<img src=\"ade_0.png\"") && html.contains("<td>cv</td>"));
    // Which model is best on the test set, with the next and the paired lead, on top.
    let best =
        html.split("<table id=\"standings\"").nth(1).expect("a standings table").split("</table>").next().unwrap();
    assert!(best.contains("<td>kitti</td>") && best.contains("<td><b>") && best.contains(" tracks)"), "{best}");
    assert!(html.find("id=\"standings\"").unwrap() < html.find("<img").unwrap(), "the standings come before the plots");
    assert!(
        html.contains("<h2 id=\"experiment-1\" class=\"experiment\">Experiment: ")
            && html.contains("id=\"standings-1\"")
    );
    // The provenance line: data, filter, folds, commit and date.
    let meta = html.split("<p id=\"meta\">").nth(1).expect("a metadata line").split("</p>").next().unwrap();
    assert!(meta.starts_with("Data: kitti = ") && meta.contains("filter ") && meta.contains(" UTC."), "{meta}");
    let commit = meta.split("commit ").nth(1).unwrap().split(';').next().unwrap();
    assert!(commit.len() == 12 && commit.chars().all(|c| c.is_ascii_hexdigit()), "{meta}");

    let chromium = std::path::Path::new("/usr/bin/chromium");
    if std::env::var_os("INFER_SKIP_BROWSER").is_some() {
        eprintln!("INFER_SKIP_BROWSER is set: not checking the page in a browser");
        return;
    }
    assert!(
        chromium.exists(),
        "the browser check needs Debian's chromium (`bash .ci/setup` installs it; INFER_SKIP_BROWSER=1 skips)"
    );
    let shot = dir.path().join("shot.png");
    let profile = dir.path().join("profile");
    let o = std::process::Command::new(chromium)
        .args(CHROMIUM_FLAGS)
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--screenshot={}", shot.display()))
        .arg("--window-size=1000,1400")
        .arg(format!("file://{}", report.join("index.html").display()))
        .output()
        .unwrap();
    assert!(shot.exists(), "chromium wrote no screenshot: {}", String::from_utf8_lossy(&o.stderr));
    let img = image::open(&shot).unwrap().to_rgb8();
    // The first plot's series colour (and its legend) only appears if the PNGs loaded and drew.
    let plot_blue = img.pixels().filter(|p| p.0 == [31, 119, 180]).count();
    assert!(plot_blue > 200, "{plot_blue} pixels of the plot colour in the screenshot");
    let dark = img.pixels().filter(|p| p.0.iter().all(|c| *c < 80)).count();
    assert!(dark > 2000, "the page's text rendered ({dark} dark pixels)");
}

#[test]
fn cached_cells_go_stale_when_the_kitti_folder_changes() {
    let dir = tempfile::tempdir().unwrap();
    let root = write_fixture(&dir.path().join("kitti"), 80);
    let file = dir.path().join("s.toml");
    let text = format!(
        "name = \"c\"\nbootstrap = 10\nfilter = \"loose\"\nfolds = 2\nkitti_root = \"{}\"\n[[model]]\nname = \"cv\"\nbaseline = \"cv\"\n\
         [[test_set]]\nname = \"kitti\"\ndata = \"kitti\"\n",
        root.display()
    );
    std::fs::write(&file, text).unwrap();
    let out = dir.path().join("out");
    let run = || infer(&["sweep", file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    let o = run();
    assert!(stdout(&o).contains("1 cells (1 computed, 0 cached)"), "{}{}", stdout(&o), stderr(&o));
    assert!(stdout(&run()).contains("(0 computed, 1 cached)"));
    // The same path with other content: the cached cell no longer stands for it.
    let labels = root.join("tracking/training/label_02/0000.txt");
    let mut text = std::fs::read_to_string(&labels).unwrap();
    text += "0 -1 DontCare -1 -1 -10 0 0 1 1 -1000 -1000 -1000 -10 -1 -1 -1\n";
    std::fs::write(&labels, text).unwrap();
    let o = run();
    assert!(stdout(&o).contains("(1 computed, 0 cached)"), "{}{}", stdout(&o), stderr(&o));
}

/// `--refresh` recomputes a committed results file's verdicts from the per-track results its
/// cells keep: nothing is scored (the sweep's data is not even read), the cells stay byte for
/// byte, the paired means are the same pairs' means, and the results name the build that
/// answered. A results file of another sweep is refused.
#[test]
fn refresh_recomputes_the_verdicts_of_committed_results_without_scoring() {
    let dir = tempfile::tempdir().unwrap();
    let root = env!("CARGO_MANIFEST_DIR");
    let committed = format!("{root}/experiments/results/frame-rate.json");
    let out = dir.path().join("o");
    let o = infer(&[
        "sweep",
        &format!("{root}/sweeps/frame-rate.toml"),
        "--refresh",
        &committed,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stdout(&o).contains("none scored"), "{}", stdout(&o));
    let old: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&committed).unwrap()).unwrap();
    let new: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(old["cells"], new["cells"]);
    assert!(new["meta"]["answered_by"].is_string(), "{}", new["meta"]);
    let verdicts = new["verdicts"].as_array().unwrap();
    assert_eq!(verdicts.len(), old["verdicts"].as_array().unwrap().len());
    for (a, b) in old["verdicts"].as_array().unwrap().iter().zip(verdicts) {
        assert_eq!(a["n_tracks"], b["n_tracks"]);
        let (m, lo, hi) = (
            b["difference"][0].as_f64().unwrap(),
            b["difference"][1].as_f64().unwrap(),
            b["difference"][2].as_f64().unwrap(),
        );
        assert!((m - a["difference"][0].as_f64().unwrap()).abs() < 1e-9, "{a} {b}");
        assert!(lo <= m && m <= hi, "{b}");
    }
    assert!(std::fs::read_to_string(out.join("results.md")).unwrap().contains("verdicts by commit"));
    let o = infer(&[
        "sweep",
        &format!("{root}/sweeps/zero-shot.toml"),
        "--refresh",
        &committed,
        "--out",
        dir.path().join("p").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("not of this sweep file"), "{}", stderr(&o));
}
