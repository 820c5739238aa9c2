//! `infer data import --format tracks-csv`: a user's recordings and GeoJSON maps become a
//! dataset every command reads, in left- and right-hand traffic.

mod common;

use std::path::{Path, PathBuf};

use common::*;

const FIXTURES: &str = "tests/fixtures/import";

/// `infer data import` of a tracks table (and a map) at 10 Hz in `side`-hand traffic.
fn import_table(csv: &str, map: Option<&str>, side: &str, out: &Path) -> std::process::Output {
    let mut args = vec!["data", "import", "--format", "tracks-csv", csv, "--frame-rate", "10", "--handedness", side];
    if let Some(m) = map {
        args.extend(["--map", m]);
    }
    args.extend(["--out", out.to_str().unwrap()]);
    infer(&args)
}

/// The committed fixture of `side`-hand traffic with its map.
fn import(side: &str, out: &Path) -> std::process::Output {
    let name = format!("{FIXTURES}/{side}-hand");
    import_table(&format!("{name}.csv"), Some(&format!("{name}.geojson")), side, out)
}

/// The ADE rows of `infer eval` (its table, without the header naming the dataset).
fn cv_table(data: &Path) -> String {
    let o = infer(&["eval", "--data", data.to_str().unwrap(), "--predictor", "cv", "--protocol", "strict"]);
    assert!(o.status.success(), "{}", stderr(&o));
    stdout(&o).lines().filter(|l| l.starts_with("ADE") || l.starts_with("fold")).collect::<Vec<_>>().join("\n")
}

#[test]
fn imported_recordings_are_a_dataset_that_every_command_reads() {
    let dir = tempfile::tempdir().unwrap();
    let (lh, rh): (PathBuf, PathBuf) = (dir.path().join("lh"), dir.path().join("rh"));
    for (side, out) in [("left", &lh), ("right", &rh)] {
        let o = import(side, out);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(
            stdout(&o)
                .contains(&format!("imported {} (4 scenes, {side}-hand)", out.file_name().unwrap().to_str().unwrap()))
        );
        assert!(stdout(&o).contains("12 by the paper filter"), "{}", stdout(&o));
        let manifest: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
        assert_eq!(manifest["handedness"], side);
        assert_eq!(manifest["source"]["files"].as_array().unwrap().len(), 2, "the table and the map are copied");
    }
    // The right-hand fixture is the left-hand one mirrored (and timed in seconds, not frames):
    // constant velocity, scored without the paper protocol's cell snapping, cannot tell them apart.
    let table = cv_table(&lh);
    assert!(table.contains("ADE top-1"), "{table}");
    assert_eq!(table, cv_table(&rh));
    // ... nor can the motion statistics, but for the sign of the turns: mirroring keeps every
    // speed, acceleration and headway and negates the yaw rate.
    let o = infer(&["data", "summary", "--data", lh.to_str().unwrap(), "--compare", rh.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let c: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let rows = c["rows"].as_array().unwrap();
    for r in rows.iter().filter(|r| r["quantity"] != "yaw rate") {
        assert!(r["wasserstein"].as_f64().unwrap() < 1e-6, "{r}");
        assert!(r["data"]["n"].as_u64().unwrap() > 0, "{r}");
    }
    let yaw = rows.iter().find(|r| r["quantity"] == "yaw rate").unwrap();
    let (p10, p90) = (yaw["data"]["p10"].as_f64().unwrap(), yaw["reference"]["p90"].as_f64().unwrap());
    assert!((p10 + p90).abs() < 1e-6, "{yaw}");

    // The map reaches the grids: the side road to the ego's left is drawn left of it in the
    // left-hand scene (ego-left is towards row 0), and to its right in the mirrored one.
    for (data, road_row) in [(&lh, 100), (&rh, 411)] {
        let png = dir.path().join("png");
        let o = infer(&[
            "data",
            "render",
            "--data",
            data.to_str().unwrap(),
            "--sequence",
            "s1",
            "--frames",
            "0",
            "--out",
            png.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let img = image::open(png.join("s1_0000.png")).unwrap().to_rgb8();
        // Side road at x 60..67 m, ego at x 10 m: 50..57 m ahead, columns 200..228.
        let (left, right) = (img.get_pixel(214, 100), img.get_pixel(214, 411));
        let teal = |p: &image::Rgb<u8>| p[1] > 100 && p[2] > 100 && p[0] < 50;
        assert!(teal(if road_row == 100 { left } else { right }), "road drawn at row {road_row}");
        assert!(!teal(if road_row == 100 { right } else { left }), "and not mirrored");
    }

    // Export and the paired comparison read it like any dataset.
    let ex = dir.path().join("export");
    let o = infer(&[
        "export",
        "--data",
        lh.to_str().unwrap(),
        "--grid-size",
        "16",
        "--resolution",
        "8",
        "--out",
        ex.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("exported 12 episodes"), "{}", stdout(&o));
    let o = infer(&["compare", "cv", "frozen", "--data", lh.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("cv better"), "{}", stdout(&o));

    // The dataset and a scene taken out of it as JSON validate; a typo in a key and a negative
    // size are each reported with their path inside the document (exit 1).
    let o = infer(&["data", "validate", lh.to_str().unwrap()]);
    assert!(o.status.success() && stdout(&o).contains("ok (4 scenes)"), "{}{}", stdout(&o), stderr(&o));
    let shard = std::fs::read(lh.join("shard-00000.json.gz")).unwrap();
    let mut json = String::new();
    std::io::Read::read_to_string(&mut flate2::read::GzDecoder::new(&shard[..]), &mut json).unwrap();
    let mut scene = serde_json::from_str::<serde_json::Value>(&json).unwrap()["scenes"][0].clone();
    let file = dir.path().join("scene.json");
    std::fs::write(&file, scene.to_string()).unwrap();
    let o = infer(&["data", "validate", file.to_str().unwrap()]);
    assert!(o.status.success(), "{}{}", stdout(&o), stderr(&o));
    scene["frames"][2]["agents"][1]["width"] = serde_json::json!(-1.0);
    scene["frames"][5]["ego"]["heding"] = serde_json::json!(0.0);
    std::fs::write(&file, scene.to_string()).unwrap();
    let o = infer(&["data", "validate", file.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}{}", stdout(&o), stderr(&o));
    assert!(stdout(&o).contains("scene.json: frames[5].ego.heding: unknown key"), "{}", stdout(&o));
    scene["frames"][5]["ego"].as_object_mut().unwrap().remove("heding");
    std::fs::write(&file, scene.to_string()).unwrap();
    let o = infer(&["data", "validate", file.to_str().unwrap()]);
    assert!(stdout(&o).contains("scene.json: frames[2].agents[1].length: footprint"), "{}", stdout(&o));

    // Training, the network's diagnosis and the transfer gate read it too: a short run on the
    // left-hand set, its per-step curves, and the gate from the left-hand set to the mirrored one.
    let run = dir.path().join("run");
    let o = infer(&[
        "train",
        "--data",
        lh.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--grid-size",
        "16",
        "--resolution",
        "8",
        "--epochs",
        "1",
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
    assert!(stderr(&o).contains("training infer-skip on"), "{}", stderr(&o));
    let best = run.join("best");
    let diag = dir.path().join("diag");
    let o = infer(&[
        "diagnose",
        best.to_str().unwrap(),
        "--data",
        lh.to_str().unwrap(),
        "--folds",
        "3",
        "--only-fold",
        "0",
        "--out",
        diag.to_str().unwrap(),
        "--strips",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(diag.join("per-step.png").exists() && diag.join("per-step.json").exists());
    // Tracking on data recorded without a detector: detections made from the labels.
    let json = dir.path().join("track.json");
    let o =
        infer(&["track", "--data", lh.to_str().unwrap(), "--detection-noise", "0", "--json", json.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("with the labelled vehicles of"), "{}", stdout(&o));
    let reports: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let cv = &reports[0];
    assert_eq!(cv["predictor"], "cv");
    // Exact detections of a few well-separated cars: constant velocity picks its own car.
    assert!(cv["tracks"].as_u64().unwrap() >= 4 && cv["accuracy"].as_f64().unwrap() >= 0.9, "{cv}");
    let o = infer(&["track", "--data", lh.to_str().unwrap(), "--model", best.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).lines().any(|l| l.starts_with("infer-skip")), "{}", stdout(&o));
    let o = infer(&["track", "--data", lh.to_str().unwrap(), "--detections", "recorded"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("only KITTI has recorded detections"), "{}", stderr(&o));
    let o = infer(&[
        "check",
        "transfer",
        "--model",
        "cv",
        "--data",
        lh.to_str().unwrap(),
        "--test-data",
        rh.to_str().unwrap(),
        "--train-domain",
        "lht",
        "--test-domain",
        "rht",
        "--protocol",
        "strict",
        "--max-ratio",
        "1.0001",
    ]);
    assert!(o.status.success(), "{}{}", stdout(&o), stderr(&o));

    // A sweep over both imported sets, and its report.
    let sweep = dir.path().join("sweep.toml");
    std::fs::write(
        &sweep,
        "name = \"imported\"\nprotocol = \"strict\"\nfilter = \"paper\"\nfolds = 3\nbootstrap = 20\n\
         [[model]]\nname = \"cv\"\nbaseline = \"cv\"\ndomain = \"lht\"\n\
         [[test_set]]\nname = \"lh\"\ndata = \"lh\"\n[[test_set]]\nname = \"rh\"\ndata = \"rh\"\n\
         [axes]\nhandedness = [\"lht\", \"rht\"]\n",
    )
    .unwrap();
    let sweep_out = dir.path().join("sweep-out");
    let o = infer(&["sweep", sweep.to_str().unwrap(), "--out", sweep_out.to_str().unwrap(), "--jobs", "1"]);
    assert!(o.status.success(), "{}{}", stdout(&o), stderr(&o));
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sweep_out.join("results.json")).unwrap()).unwrap();
    assert_eq!(results["cells"].as_array().unwrap().len(), 4, "2 test sets x 2 handednesses");
    let report = dir.path().join("report");
    let o = infer(&["report", sweep_out.join("results.json").to_str().unwrap(), "--out", report.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(report.join("index.html").exists());

    // Importing over an existing dataset needs --force.
    let o = import("left", &lh);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("exists; pass --force"), "{}", stderr(&o));
}

#[test]
fn a_bad_table_is_refused_with_its_line_and_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("t.csv");
    let good = std::fs::read_to_string(format!("{FIXTURES}/left-hand.csv")).unwrap();
    let mut lines: Vec<String> = good.lines().map(String::from).collect();
    lines[7] = lines[7].replacen(",car,", ",boat,", 1);
    std::fs::write(&csv, lines.join("\n")).unwrap();
    let o = import_table(csv.to_str().unwrap(), None, "left", &dir.path().join("ds"));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("t.csv: line 8: unknown class `boat`"), "{}", stderr(&o));
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(left, vec![std::ffi::OsString::from("t.csv")], "no partial dataset");
}
