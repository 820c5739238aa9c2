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
