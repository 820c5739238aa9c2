//! `infer export` and `infer eval --predictions`: episodes out, predictions made elsewhere in.

mod common;

use common::*;

/// Reads a safetensors file by hand (8-byte header length, JSON header, raw data): what any
/// reader of the format sees, independent of the crate that wrote it.
fn read_safetensors(path: &std::path::Path) -> (serde_json::Value, Vec<u8>) {
    let bytes = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    (header, bytes[8 + n..].to_vec())
}

#[test]
fn constant_velocity_computed_outside_the_harness_scores_the_cv_table_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("export");
    let o = infer(&[
        "export",
        "--kitti-root",
        KITTI,
        "--only-fold",
        "0",
        "--grid-size",
        "16",
        "--resolution",
        "8",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let index: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("index.json")).unwrap()).unwrap();
    let episodes = index["episodes"].as_array().unwrap();
    assert_eq!(episodes.len(), 20);
    // Tensors: shapes as documented, and the first future label peaks where the vehicle is.
    let (header, data) = read_safetensors(&out.join("episodes.safetensors"));
    let e0 = &episodes[0];
    let (obs, fut) = (e0["observed"].as_u64().unwrap() as usize, e0["future"].as_u64().unwrap() as usize);
    let shape = |name: &str| header[format!("ep00000/{name}")]["shape"].clone();
    assert_eq!(shape("observed"), serde_json::json!([obs, 5, 16, 16]));
    assert_eq!(shape("future_context"), serde_json::json!([fut - 1, 4, 16, 16]));
    assert_eq!(shape("labels"), serde_json::json!([obs + fut - 1, 16, 16]));
    assert_eq!(header["ep00000/labels"]["dtype"], "F32");
    let range = header["ep00000/labels"]["data_offsets"].as_array().unwrap();
    let start = range[0].as_u64().unwrap() as usize + (obs - 1) * 256 * 4;
    let label: Vec<f32> =
        data[start..start + 256 * 4].chunks(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect();
    let peak = (0..256).max_by(|a, b| label[*a].total_cmp(&label[*b])).unwrap();
    let (p, pose) = (&e0["future_positions"][0], &e0["scoring_poses"][0]);
    let (dx, dy) =
        (p[0].as_f64().unwrap() - pose[0].as_f64().unwrap(), p[1].as_f64().unwrap() - pose[1].as_f64().unwrap());
    let h = pose[2].as_f64().unwrap();
    let (fwd, left) = (dx * h.cos() + dy * h.sin(), -dx * h.sin() + dy * h.cos());
    assert_eq!((peak % 16, peak / 16), ((fwd / 8.0) as usize, (8.0 - left / 8.0) as usize), "grid convention");

    // Python's safetensors reader (the one behind `safetensors.torch.load_file`) sees the same.
    let py = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    let script = "import sys; from safetensors.numpy import load_file; t = load_file(sys.argv[1]); \
                  print(len(t), list(t['ep00000/observed'].shape), t['ep00000/labels'].dtype)";
    let o = std::process::Command::new(&py)
        .args(["-c", script, out.join("episodes.safetensors").to_str().unwrap()])
        .output()
        .expect("the project's .venv (bash .ci/setup) has Python with safetensors");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), format!("60 [{obs}, 5, 16, 16] float32"));
    // PyTorch itself where it is installed (INFER_TORCH_PYTHON, or the benchmark peer's venv
    // at ~/.cache/torch-ref): the set-up script does not install its 5 GB, so CI checks the
    // format through the reader above and machines with torch check torch too.
    let torch = std::env::var_os("INFER_TORCH_PYTHON")
        .map(std::path::PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| std::path::Path::new(&h).join(".cache/torch-ref/bin/python")))
        .filter(|p| p.exists());
    if let Some(py) = torch {
        let script = "import sys, torch; from safetensors.torch import load_file; t = load_file(sys.argv[1]); \
                      x = t['ep00000/observed']; y = t['ep00000/labels']; \
                      batch = torch.stack([t[f'ep{i:05d}/observed'][-1] for i in range(20)]); \
                      print(x.dtype, list(x.shape), list(batch.shape), int(y[-1].flatten().argmax() >= 0))";
        let o = std::process::Command::new(&py)
            .args(["-c", script, out.join("episodes.safetensors").to_str().unwrap()])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(
            String::from_utf8_lossy(&o.stdout).trim(),
            format!("torch.float32 [{obs}, 5, 16, 16] [20, 5, 16, 16] 1")
        );
    } else {
        eprintln!("PyTorch not installed here: the export was read with safetensors.numpy only");
    }

    // Constant velocity from the exported states (0.5 s baseline), written as world positions.
    let tracks: Vec<serde_json::Value> = episodes
        .iter()
        .map(|e| {
            let s = e["observed_states"].as_array().unwrap();
            let xy = |i: usize| (s[i][0].as_f64().unwrap(), s[i][1].as_f64().unwrap());
            let fps = e["frame_rate"].as_f64().unwrap();
            let (n, m) = (s.len(), 5);
            let ((lx, ly), (px, py)) = (xy(n - 1), xy(n - 1 - m));
            let (vx, vy) = ((lx - px) * fps / m as f64, (ly - py) * fps / m as f64);
            let future = e["future"].as_u64().unwrap() as usize;
            let traj: Vec<[f64; 2]> =
                (0..future).map(|k| [lx + vx * ((k + 1) as f64 / fps), ly + vy * ((k + 1) as f64 / fps)]).collect();
            serde_json::json!({"sequence": e["sequence"], "vehicle": e["vehicle"], "first_frame": e["first_frame"], "trajectories": [traj]})
        })
        .collect();
    let preds = dir.path().join("mine.json");
    std::fs::write(&preds, serde_json::json!({"predictor": "my-cv", "tracks": tracks}).to_string()).unwrap();
    let report = |extra: &[&str]| {
        let json = dir.path().join("r.json");
        let mut args = vec!["eval", "--kitti-root", KITTI, "--only-fold", "0", "--json", json.to_str().unwrap()];
        args.extend_from_slice(extra);
        let o = infer(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
        r
    };
    let (mine, cv) = (report(&["--predictions", preds.to_str().unwrap()]), report(&["--predictor", "cv"]));
    assert_eq!(mine["predictor"], "my-cv");
    assert_eq!(mine["horizons"], cv["horizons"], "the same table, interval bounds included");

    // CSV of the same, and the errors a user meets.
    let mut csv = String::from("sequence,vehicle,first_frame,rank,step,x,y\n");
    for t in &tracks {
        for (k, p) in t["trajectories"][0].as_array().unwrap().iter().enumerate() {
            csv += &format!(
                "{},{},{},0,{k},{},{}\n",
                t["sequence"].as_str().unwrap(),
                t["vehicle"],
                t["first_frame"],
                p[0],
                p[1]
            );
        }
    }
    let csv_path = dir.path().join("mine.csv");
    std::fs::write(&csv_path, &csv).unwrap();
    assert_eq!(report(&["--predictions", csv_path.to_str().unwrap()])["horizons"], cv["horizons"]);
    let lines: Vec<&str> = csv.lines().collect();
    let short = dir.path().join("short.csv");
    std::fs::write(&short, lines[..lines.len() - 1].join("\n")).unwrap();
    let o = infer(&["eval", "--kitti-root", KITTI, "--only-fold", "0", "--predictions", short.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("short.csv") && stderr(&o).contains("future steps"), "{}", stderr(&o));
    let few = dir.path().join("few.json");
    std::fs::write(&few, serde_json::json!({"tracks": tracks[1..]}).to_string()).unwrap();
    let o = infer(&["eval", "--kitti-root", KITTI, "--only-fold", "0", "--predictions", few.to_str().unwrap()]);
    assert!(stderr(&o).contains("no predictions for track (sequence"), "{}", stderr(&o));
    // A track the data does not have (made for other data) is refused, not ignored.
    let mut extra = tracks.clone();
    let mut stray = tracks[0].clone();
    stray["vehicle"] = serde_json::json!(9999);
    extra.push(stray);
    let more = dir.path().join("more.json");
    std::fs::write(&more, serde_json::json!({"tracks": extra}).to_string()).unwrap();
    let o = infer(&["eval", "--kitti-root", KITTI, "--only-fold", "0", "--predictions", more.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("1 of its") && stderr(&o).contains("vehicle 9999"), "{}", stderr(&o));
    // Positions no vehicle can be at (1e30 printed as a finite ADE of 7e28 m).
    let mut absurd = tracks.clone();
    absurd[0]["trajectories"][0][3] = serde_json::json!([1e30, 0.0]);
    let far = dir.path().join("far.json");
    std::fs::write(&far, serde_json::json!({"tracks": absurd}).to_string()).unwrap();
    let o = infer(&["eval", "--kitti-root", KITTI, "--only-fold", "0", "--predictions", far.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("farther than 10 km"), "{}", stderr(&o));
}

#[test]
fn saved_predictions_rescore_to_the_same_table_and_name_a_model_everywhere() {
    let dir = tempfile::tempdir().unwrap();
    let saved = dir.path().join("ctrv.json");
    let run = |extra: &[&str]| {
        let mut a = vec!["eval", "--kitti-root", KITTI, "--only-fold", "0", "--bootstrap", "50"];
        a.extend_from_slice(extra);
        let o = infer(&a);
        assert!(o.status.success(), "{}", stderr(&o));
        stdout(&o).lines().filter(|l| !l.contains("predictor")).collect::<Vec<_>>().join("\n")
    };
    let direct = run(&["--model", "ctrv", "--save-predictions", saved.to_str().unwrap()]);
    let f: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&saved).unwrap()).unwrap();
    assert_eq!(f["predictor"], "ctrv");
    assert_eq!(f["tracks"].as_array().unwrap().len(), 20);
    // The file is a model: eval and compare read it where they read a baseline or checkpoint.
    assert_eq!(run(&["--model", saved.to_str().unwrap()]), direct);
    let o = infer(&["compare", saved.to_str().unwrap(), "ctrv", "--kitti-root", KITTI, "--only-fold", "0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("+0.000 [+0.000, +0.000]"), "{}", stdout(&o));
}
