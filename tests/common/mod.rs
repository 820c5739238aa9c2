//! Shared fixtures: a tiny KITTI-layout folder generated on the fly, and the binary's path.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The real KITTI folder beside the checkout (present in CI and on developer machines).
pub const KITTI: &str = "../shared/data/kitti";

/// Runs the `infer` binary with `args`.
pub fn infer(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_infer")).args(args).output().expect("the infer binary runs")
}

/// Starts the `infer` binary with `args` in the background, its output piped.
pub fn spawn_infer<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_infer"))
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the infer binary starts")
}

/// Processes whose command line mentions `needle` (`pgrep -af` lines).
pub fn processes_mentioning(needle: &str) -> Vec<String> {
    let o = Command::new("pgrep").args(["-af", needle]).output().unwrap();
    String::from_utf8_lossy(&o.stdout).lines().filter(|l| !l.contains("pgrep")).map(String::from).collect()
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Writes a minimal KITTI layout: one tracking sequence `0000` of `frames` frames in which the
/// ego drives along camera +z at 5 m/s and cars 0-3 drive ahead of it, car `k` at `8 + k` m/s
/// and `3 - 2k` m to its left (car 0: 8 m/s, 3 m left);
/// a raw drive recording the same run in mirrored, rotated, 3%-scaled coordinates; and its map:
/// road within 6 m of the ego's path, buildings beyond 12 m.
pub fn write_fixture(root: &Path, frames: usize) -> PathBuf {
    let t = root.join("tracking/training");
    for d in ["label_02", "poses", "det_02_pointrcnn"] {
        std::fs::create_dir_all(t.join(d)).unwrap();
    }
    std::fs::create_dir_all(root.join("raw/maps")).unwrap();
    let (mut labels, mut poses, mut dets) = (String::new(), String::new(), String::new());
    const CARS: usize = 4;
    let (mut ego_x, mut ego_y) = (vec![], vec![]);
    let (mut car_x, mut car_y) = (vec![vec![]; CARS], vec![vec![]; CARS]);
    // Raw frame: image coordinates (x right, y down) of the world (X, Z) rotated by 30 degrees,
    // scaled by 0.97 and mirrored, offset into the map.
    let (c, s, k) = (30f64.to_radians().cos(), 30f64.to_radians().sin(), 0.97);
    let to_raw = |x: f64, z: f64| (100.0 + k * (c * x - s * z), 150.0 + k * -(s * x + c * z));
    for f in 0..frames {
        let tz = 5.0 * f as f64 / 10.0;
        poses += &format!("1 0 0 0 0 1 0 0 0 0 1 {tz}\n");
        for k in 0..CARS {
            let car_z = 12.0 + (8.0 + k as f64) * f as f64 / 10.0;
            // Camera-frame position: x = 2k - 3 (negative is left), z relative to the ego.
            let x = 2.0 * k as f64 - 3.0;
            labels += &format!("{f} {k} Car 0 0 0 0 0 10 10 1.5 1.8 4.2 {x:.1} 1.6 {:.4} -1.5708\n", car_z - tz);
            dets += &format!("{f},2,0,0,10,10,0.9,1.5,1.8,4.2,{x:.1},1.6,{:.4},-1.5708,0\n", car_z - tz);
            let (cx, cy) = to_raw(x, car_z);
            car_x[k].push(cx);
            car_y[k].push(cy);
        }
        labels += &format!("{f} -1 DontCare -1 -1 -10 0 0 1 1 -1000 -1000 -1000 -10 -1 -1 -1\n");
        let (ex, ey) = to_raw(0.0, tz);
        ego_x.push(ex);
        ego_y.push(ey);
    }
    std::fs::write(t.join("label_02/0000.txt"), labels).unwrap();
    std::fs::write(t.join("poses/0000.txt"), poses).unwrap();
    std::fs::write(t.join("det_02_pointrcnn/0000.txt"), dets).unwrap();
    let end = frames - 1;
    let mut tracks =
        vec![format!(r#""track_0": {{"trajectory": [{ego_x:?}, {ego_y:?}], "cls": "Car", "start": 0, "end": {end}}}"#)];
    for k in 0..CARS {
        tracks.push(format!(
            r#""track_{}": {{"trajectory": [{:?}, {:?}], "cls": "Car", "start": 0, "end": {end}}}"#,
            k + 1,
            car_x[k],
            car_y[k]
        ));
    }
    let json = format!(r#"{{"2011_09_26_drive_0099_sync": {{{}}}}}"#, tracks.join(",\n"));
    std::fs::write(root.join("raw/trajectories.json"), json).unwrap();
    // Map: 0.5 m pixels; class by distance from the ego's straight path in raw coordinates.
    let (w, h) = (400u32, 400u32);
    let dir = (-s * k, -c * k); // raw direction of world +Z, per metre
    let norm = (dir.0 * dir.0 + dir.1 * dir.1).sqrt();
    let img = image::GrayImage::from_fn(w, h, |px, py| {
        let (x, y) = (px as f64 / 2.0 - 100.0, py as f64 / 2.0 - 150.0);
        let lateral = (x * dir.1 - y * dir.0).abs() / norm / k; // pose metres
        image::Luma([if lateral <= 6.0 {
            1
        } else if lateral >= 12.0 {
            3
        } else {
            0
        }])
    });
    img.save(root.join("raw/maps/2011_09_26_drive_0099_sync_map.png")).unwrap();
    root.to_path_buf()
}

/// Fails with the reason when this test process ignores SIGINT, as everything started by
/// `nohup` or by a non-interactive shell's `&` does: the `infer` it starts inherits that, its
/// interrupt handler is then not installed (ctrlc refuses to replace a disposition someone
/// set), and a test of what an interrupt does would fail with an exit status that says nothing.
pub fn assert_sigint_is_not_ignored() {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let ignored = status
        .lines()
        .find_map(|l| l.strip_prefix("SigIgn:"))
        .and_then(|m| u64::from_str_radix(m.trim(), 16).ok())
        .unwrap_or(0);
    // SigIgn is a mask of signal numbers, bit n - 1 for signal n; SIGINT is 2.
    const SIGINT_BIT: u64 = 1 << 1;
    assert!(
        ignored & SIGINT_BIT == 0,
        "SIGINT is ignored in this environment (nohup, or a background job of a script), and the \
         infer processes this test starts inherit that: run the tests in the foreground"
    );
}
