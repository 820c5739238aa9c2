//! `--executor ray`: generation and sweeps as Ray tasks give the same bytes as local processes,
//! a killed worker is retried, and an interrupted run resumes. The test starts its own Ray
//! cluster of 2 CPUs (`ray start --head`) from the project's .venv and stops it at the end.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::*;

/// A private Ray head node, stopped when dropped.
struct RayHead {
    _temp: tempfile::TempDir,
    address: String,
    ray: PathBuf,
    /// Its authentication token's file: Ray 2.61 starts clusters with token authentication,
    /// and every client (the `infer` processes here) must present the token, which Ray reads
    /// from `RAY_AUTH_TOKEN_PATH`.
    token: PathBuf,
}

impl RayHead {
    fn start() -> Self {
        let ray = std::fs::canonicalize(".venv/bin/ray").expect("the ray CLI in .venv (bash .ci/setup installs it)");
        // Short: Ray's socket paths must fit in 107 bytes.
        let temp = tempfile::Builder::new().prefix("ray").tempdir_in("/tmp").unwrap();
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        // A fresh token for this cluster alone (32 random bytes in hex, Ray's own format).
        let mut bytes = [0u8; 32];
        std::io::Read::read_exact(&mut std::fs::File::open("/dev/urandom").unwrap(), &mut bytes).unwrap();
        let token = temp.path().join("auth_token");
        std::fs::write(&token, bytes.iter().map(|b| format!("{b:02x}")).collect::<String>()).unwrap();
        let o = Command::new(&ray)
            .env("RAY_AUTH_MODE", "token")
            .env("RAY_AUTH_TOKEN_PATH", &token)
            .args(["start", "--head", "--num-cpus", "2", "--port", &port.to_string(), "--node-ip-address", "127.0.0.1"])
            .args(["--include-dashboard", "false", "--disable-usage-stats", "--object-store-memory", "100000000"])
            .arg("--temp-dir")
            .arg(temp.path())
            .output()
            .unwrap();
        assert!(o.status.success(), "ray start: {}{}", stdout(&o), stderr(&o));
        RayHead { _temp: temp, address: format!("127.0.0.1:{port}"), ray, token }
    }

    /// `infer` with `args`, as a client of this cluster. Results files carry their creation
    /// minute; a fixed `SOURCE_DATE_EPOCH` keeps two runs that straddle a minute byte-equal.
    fn infer(&self, args: &[String]) -> Command {
        let mut c = Command::new(env!("CARGO_BIN_EXE_infer"));
        c.args(args).env("RAY_AUTH_MODE", "token").env("RAY_AUTH_TOKEN_PATH", &self.token);
        c.env("SOURCE_DATE_EPOCH", "1797292800");
        c
    }

    /// Runs `infer` with `args` to success; its stderr and stdout.
    fn run(&self, args: &[String]) -> String {
        let o = self.infer(args).output().unwrap();
        assert!(o.status.success(), "infer {}: {}", args.join(" "), stderr(&o));
        stderr(&o) + &stdout(&o)
    }

    /// Starts `infer` with `args`, its output piped.
    fn spawn(&self, args: &[String]) -> std::process::Child {
        let piped = std::process::Stdio::piped;
        self.infer(args).stdout(piped()).stderr(piped()).spawn().expect("the infer binary starts")
    }
}

impl Drop for RayHead {
    fn drop(&mut self) {
        let _ = Command::new(&self.ray)
            .env("RAY_AUTH_MODE", "token")
            .env("RAY_AUTH_TOKEN_PATH", &self.token)
            .args(["stop", "--force"])
            .output();
    }
}

fn scenario(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios").join(format!("{name}.toml")).display().to_string()
}

fn generate_args<'a>(out: &'a Path, executor: &'a [&'a str]) -> Vec<String> {
    let mut a = vec!["generate".to_string(), scenario("arterial-lht"), "--out".into(), out.display().to_string()];
    a.extend(["--shards", "3"].map(String::from));
    a.extend(executor.iter().map(|s| s.to_string()));
    a
}

/// Every file of a folder (names and bytes), sorted.
fn tree(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.file_type().unwrap().is_file())
        .map(|e| (e.file_name().to_string_lossy().into_owned(), std::fs::read(e.path()).unwrap()))
        .collect();
    files.sort();
    files
}

fn assert_same_tree(a: &Path, b: &Path, what: &str) {
    let (ta, tb) = (tree(a), tree(b));
    let names = |t: &[(String, Vec<u8>)]| t.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>();
    assert_eq!(names(&ta), names(&tb), "{what}: the same files");
    for ((name, x), (_, y)) in ta.iter().zip(&tb) {
        assert!(x == y, "{what}: {name} differs");
    }
}

/// The two files hold the same bytes; else the first line where they part, so that a failure
/// says what differs.
fn assert_same_file(a: &Path, b: &Path, what: &str) {
    let (x, y) = (std::fs::read_to_string(a).unwrap(), std::fs::read_to_string(b).unwrap());
    if x != y {
        let (n, (l, r)) = x.lines().zip(y.lines()).enumerate().find(|(_, (l, r))| l != r).unwrap_or((0, ("", "")));
        panic!("{what}: {} and {} differ, first at line {}:\n  {l}\n  {r}", a.display(), b.display(), n + 1);
    }
}

/// Waits for a process whose command line mentions `needle`; its pid.
fn wait_for_process(needle: &str) -> String {
    let started = Instant::now();
    loop {
        if let Some(p) = processes_mentioning(needle).first() {
            return p.split_whitespace().next().unwrap().to_string();
        }
        assert!(started.elapsed().as_secs() < 180, "no process running {needle}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn wait_until_gone(needle: &str) {
    let started = Instant::now();
    while !processes_mentioning(needle).is_empty() {
        assert!(started.elapsed().as_secs() < 60, "still running: {:?}", processes_mentioning(needle));
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn ray_runs_give_the_bytes_of_local_runs_retry_killed_workers_and_resume() {
    assert_sigint_is_not_ignored();
    let dir = tempfile::tempdir().unwrap();
    let head = RayHead::start();
    let ray = ["--executor", "ray", "--ray-address", head.address.as_str()];

    let local = dir.path().join("local");
    let t = Instant::now();
    head.run(&generate_args(&local, &["--jobs", "2"]));
    let local_s = t.elapsed().as_secs_f64();
    let through_ray = dir.path().join("ray");
    let t = Instant::now();
    let log = head.run(&generate_args(&through_ray, &ray));
    let ray_s = t.elapsed().as_secs_f64();
    eprintln!("3 shards: --jobs 2 {local_s:.1} s, Ray (2 CPUs) {ray_s:.1} s");
    assert!(log.contains("running 3 shards on the Ray cluster at "), "{log}");
    assert!(log.contains("3 shards (3 new)"), "{log}");
    assert_same_tree(&local, &through_ray, "Ray against --jobs 2");

    // A worker killed as the out-of-memory killer would: Ray runs its shard again.
    let killed = dir.path().join("killed");
    let child = head.spawn(&generate_args(&killed, &ray));
    let pid = wait_for_process(&format!("worker generate shard 1 of {}", killed.display()));
    assert!(Command::new("kill").args(["-KILL", &pid]).status().unwrap().success());
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_same_tree(&local, &killed, "a run with a killed worker");

    // A run stopped as a whole (SIGTERM) stops its tasks; the rerun makes what is missing.
    let stopped = dir.path().join("stopped");
    let child = head.spawn(&generate_args(&stopped, &ray));
    wait_for_process(&format!("worker generate shard 0 of {}", stopped.display()));
    assert!(Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap().success());
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130));
    wait_until_gone(&stopped.display().to_string());
    assert!(std::fs::read_dir(&stopped).unwrap().count() > 0, "the stopped run had started");
    let log = head.run(&generate_args(&stopped, &ray));
    assert!(log.contains("3 shards ("), "{log}");
    assert_same_tree(&local, &stopped, "a resumed run");

    // A sweep's cells as Ray tasks: the same results.json as local processes.
    let kitti = std::fs::canonicalize(KITTI).unwrap();
    let sweep = dir.path().join("s.toml");
    std::fs::write(
        &sweep,
        format!(
            "name = \"ray\"\nbootstrap = 50\nkitti_root = \"{}\"\n[[model]]\nname = \"cv\"\nbaseline = \"cv\"\ndomain = \"rht\"\n\
             [[model]]\nname = \"frozen\"\nbaseline = \"frozen\"\ndomain = \"rht\"\n\
             [[test_set]]\nname = \"synthetic\"\ndata = \"{}\"\n[axes]\nhandedness = [\"rht\", \"lht\"]\n",
            kitti.display(),
            local.display()
        ),
    )
    .unwrap();
    let sweep_into = |out: &Path, executor: &[&str]| {
        let mut a = vec!["sweep".to_string(), sweep.display().to_string(), "--out".into(), out.display().to_string()];
        a.extend(executor.iter().map(|s| s.to_string()));
        head.run(&a)
    };
    let (a, b) = (dir.path().join("sweep-local"), dir.path().join("sweep-ray"));
    sweep_into(&a, &["--jobs", "2"]);
    let log = sweep_into(&b, &ray);
    assert!(log.contains("running 4 cells on the Ray cluster"), "{log}");
    assert!(log.contains("4 cells (4 computed, 0 cached)"), "{log}");
    assert_same_file(&a.join("results.json"), &b.join("results.json"), "--jobs 2 against Ray");
    assert_same_tree(&a.join("cache"), &b.join("cache"), "the sweep's cache");

    // A sweep whose cell worker is killed: Ray scores the cell again, and the results are those
    // of local processes. (markov with 2,000 resamples: a cell lasts over a second, long enough
    // to be caught running.)
    let slow = dir.path().join("slow.toml");
    std::fs::write(
        &slow,
        format!(
            "name = \"slow\"\nbootstrap = 2000\nkitti_root = \"{}\"\n[[model]]\nname = \"markov\"\nbaseline = \"markov\"\n\
             [[test_set]]\nname = \"kitti\"\ndata = \"kitti\"\n[axes]\nhandedness = [\"rht\", \"lht\"]\n",
            kitti.display()
        ),
    )
    .unwrap();
    let sweep_args = |out: &Path, executor: &[&str]| {
        let mut a = vec!["sweep".to_string(), slow.display().to_string(), "--out".into(), out.display().to_string()];
        a.extend(executor.iter().map(|s| s.to_string()));
        a
    };
    let (c, d) = (dir.path().join("slow-local"), dir.path().join("slow-ray"));
    head.run(&sweep_args(&c, &["--jobs", "2"]));
    let child = head.spawn(&sweep_args(&d, &ray));
    let pid = wait_for_process(&format!("{}/", d.join("cache").display()));
    assert!(Command::new("kill").args(["-KILL", &pid]).status().unwrap().success());
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_same_file(&c.join("results.json"), &d.join("results.json"), "after a killed cell worker");
}

#[test]
fn an_unreachable_cluster_is_an_error_that_names_it() {
    let dir = tempfile::tempdir().unwrap();
    // Nothing listens on port 1.
    let o = infer(&[
        "generate",
        &scenario("arterial-lht"),
        "--out",
        dir.path().join("x").to_str().unwrap(),
        "--shards",
        "1",
        "--executor",
        "ray",
        "--ray-address",
        "127.0.0.1:1",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("the Ray cluster at 127.0.0.1:1"), "{}", stderr(&o));
}
