//! Reading the KITTI layout: registration, errors that name the file, and the real folder.

mod common;

use common::*;

#[test]
fn a_mirrored_scaled_raw_drive_is_found_and_registered_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let root = write_fixture(dir.path(), 80);
    let o = infer(&["data", "summary", "--kitti-root", root.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let info: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let seq = &info[0];
    assert_eq!(seq["name"], "0000");
    assert_eq!(seq["map"], "2011_09_26_drive_0099_sync");
    let reg = &seq["registration"];
    assert_eq!(reg["reflected"], true);
    assert!((reg["scale"].as_f64().unwrap() - 0.97).abs() < 1e-3, "{reg}");
    assert!(reg["global"]["p90"].as_f64().unwrap() < 0.01, "{reg}");
    assert_eq!(seq["detections"], 4 * 80);
    // The drive is the same recording, so it is not also loaded as a raw-only scene.
    assert_eq!(info.as_array().unwrap().len(), 1);
}

#[test]
fn the_registered_map_lands_under_the_ego_in_the_rendered_grid() {
    let dir = tempfile::tempdir().unwrap();
    let root = write_fixture(dir.path(), 80);
    let out = dir.path().join("png");
    let o = infer(&[
        "data",
        "render",
        "--kitti-root",
        root.to_str().unwrap(),
        "--sequence",
        "0000",
        "--frames",
        "0,40",
        "--voi",
        "0",
        "--size",
        "128",
        "--resolution",
        "0.5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // A frame past the end is refused before anything is written.
    let bad = dir.path().join("bad");
    let (root_s, bad_s) = (root.to_str().unwrap(), bad.to_str().unwrap());
    let args = ["data", "render", "--kitti-root", root_s, "--sequence", "0000", "--frames", "0,999", "--out", bad_s];
    let o = infer(&args);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("frame 999 is past the end of 0000"), "{}", stderr(&o));
    assert!(!bad.join("0000_0000.png").exists(), "no PNG of the valid frame left behind");
    let img = image::open(out.join("0000_0040.png")).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (128, 128));
    let teal = |x: u32, y: u32| img.get_pixel(x, y).0 == [0, 150, 160];
    let magenta = |x: u32, y: u32| img.get_pixel(x, y).0 == [190, 40, 190];
    // Road within 6 m (12 rows) of the ego's axis, buildings beyond 12 m: check 20 m ahead.
    assert!(teal(40, 64 + 8) && teal(40, 64 - 10));
    assert!(magenta(40, 64 + 30) && magenta(40, 64 - 30));
    // The car: 3 m left (6 rows up), 12 + (8 - 5) * 4 = 24 m ahead of the ego at frame 40
    // (col 48): the cells around that corner are near the Gaussian's peak, painted orange.
    let p = img.get_pixel(48, 64 - 6).0;
    assert!(p[0] > 220 && p[2] < 40, "{p:?}");
}

#[test]
fn malformed_files_are_reported_with_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let root = write_fixture(dir.path(), 40);
    let labels = root.join("tracking/training/label_02/0000.txt");
    let mut text = std::fs::read_to_string(&labels).unwrap();
    text = text.replacen("0 0 Car 0 0 0 0 0 10 10 1.5 1.8 4.2", "0 0 Car 0 0 0 0 0 10 10 1.5 1.8 four", 1);
    assert!(text.starts_with("0 0 Car 0 0 0 0 0 10 10 1.5 1.8 four"));
    std::fs::write(&labels, text).unwrap();
    let o = infer(&["data", "summary", "--kitti-root", root.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(err.contains("label_02/0000.txt:1: column 13: 'four' is not a number"), "{err}");

    let root = write_fixture(dir.path(), 40);
    std::fs::write(root.join("tracking/training/poses/0000.txt"), "1 0 0 0 0 1 0 0 0 0 1 0\n").unwrap();
    let o = infer(&["data", "summary", "--kitti-root", root.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("poses/0000.txt: 1 poses, but label_02/0000.txt has frames up to 39"),
        "{}",
        stderr(&o)
    );

    let o = infer(&["data", "summary", "--kitti-root", "/nonexistent/kitti"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("/nonexistent/kitti: KITTI folder not found"), "{}", stderr(&o));
}

#[test]
fn the_real_folder_pairs_eleven_sequences_with_their_raw_drives() {
    let o = infer(&["data", "summary", "--kitti-root", KITTI, "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let info: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let paired: Vec<&serde_json::Value> =
        info.as_array().unwrap().iter().filter(|s| !s["registration"].is_null()).collect();
    let names: Vec<&str> = paired.iter().map(|s| s["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["0000", "0001", "0002", "0003", "0004", "0005", "0006", "0008", "0010", "0012", "0013"]);
    assert_eq!(paired[0]["map"], "2011_09_26_drive_0005_sync");
    for s in paired {
        let r = &s["registration"];
        // The data README measured 0.25-0.81 m median for one global similarity, with a 0.95-1.02 scale.
        let (g, w) = (r["global"]["median"].as_f64().unwrap(), r["windowed"]["median"].as_f64().unwrap());
        assert!(g < 0.9 && w <= g, "{}: {r}", s["name"]);
        assert_eq!(r["reflected"], true);
        assert!((0.94..1.03).contains(&r["scale"].as_f64().unwrap()), "{r}");
    }
    let text = stdout(&infer(&["data", "summary", "--kitti-root", KITTI]));
    assert!(text.contains("Lane channel: empty"));
}

#[test]
fn a_vehicles_own_labels_never_move_the_map_drawn_for_it() {
    // Two copies of the fixture; in the second, car 2's labels drift 0.6 m sideways from frame
    // 40 on while the raw drive keeps it in its lane (a mismatch the registration must absorb).
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (root_a, root_b) = (write_fixture(a.path(), 80), write_fixture(b.path(), 80));
    let labels = root_b.join("tracking/training/label_02/0000.txt");
    let drifted: String = std::fs::read_to_string(&labels)
        .unwrap()
        .lines()
        .map(|l| {
            let mut cols: Vec<String> = l.split(' ').map(str::to_string).collect();
            if cols[1] == "2" && cols[0].parse::<usize>().unwrap() >= 40 {
                cols[13] = format!("{:.1}", cols[13].parse::<f64>().unwrap() + 0.6);
            }
            cols.join(" ") + "\n"
        })
        .collect();
    std::fs::write(&labels, drifted).unwrap();
    let load = |root: &std::path::Path| infer_eval::kitti::load(&infer_eval::kitti::KittiOptions::new(root)).unwrap();
    let (da, db) = (load(&root_a), load(&root_b));
    let raster = |d: &infer_eval::kitti::KittiDataset| match &d.scenes[0].map[0] {
        infer_sim::MapLayer::Raster(r) => r.clone(),
        other => panic!("expected the registered raster map, got {other:?}"),
    };
    let (ra, rb) = (raster(&da), raster(&db));
    assert_eq!(ra.target_georefs.keys().copied().collect::<Vec<_>>(), [0, 1, 2, 3], "one per vehicle");
    let target = Some(infer_sim::AgentId(2));
    // Car 2's labels moved the registration everyone else's grids use ...
    assert_ne!(ra.georef_for(None), rb.georef_for(None));
    // ... but not the one its own grids use.
    assert_eq!(ra.georef_for(target), rb.georef_for(target));
    // And the rasteriser draws that one for it.
    let r = infer_sim::Rasterizer::new(infer_sim::GridSpec::square(64, 1.0));
    let scene_b = &db.scenes[0];
    let only_map = |layer: infer_sim::RasterLayer| infer_sim::Scene {
        map: vec![infer_sim::MapLayer::Raster(layer)],
        ..scene_b.clone()
    };
    let mut own = rb.clone();
    own.georef = rb.georef_for(target).clone();
    own.target_georefs.clear();
    let view = scene_b.frames[60].ego;
    let (mut g1, mut g2) = (infer_sim::Grid::zeros(r.spec), infer_sim::Grid::zeros(r.spec));
    r.draw_static(&mut g1, scene_b, 60, target, &view);
    r.draw_static(&mut g2, &only_map(own), 60, None, &view);
    assert_eq!(g1, g2);
}
