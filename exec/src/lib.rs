//! Runs `infer`'s worker processes, on this machine or as tasks on a Ray cluster.
//!
//! `infer generate` (one worker per shard) and `infer sweep` (one per cell) hand their work to
//! an [`Executor`] as a list of [`Task`]s, command lines with a request on their stdin whose
//! results land in files, and read what each worker prints through [`Event`]s. Which engine
//! runs them does not change what a worker computes, so a dataset or sweep made through Ray is
//! the same bytes as one made with local processes.
//!
//! - [`Executor::Local`] starts at most `jobs` processes at a time, each leading its own process
//!   group (a worker's SUMO tools go with it), streams their stdout lines as they come, and on
//!   Ctrl-C / SIGTERM stops every group (and runs the caller's cleanup) before exiting with 130.
//! - [`Executor::Ray`] runs a small Python driver (`ray_driver.py`, built into the binary) in
//!   the venv that has the `ray` package: it connects to a cluster (or starts a local one),
//!   submits one task per command line with one CPU each, and reports each task when it ends.
//!   A task whose worker process is killed (out of memory, a node lost) is retried by Ray
//!   (`max_retries`); a worker that exits with an error is not, since it would fail again.
//!   Stopping the driver (closing its stdin, which also happens when this process dies)
//!   cancels what is left.
//!
//! The first failed task stops the run: the other tasks are stopped and the error is a
//! [`TaskFailure`] naming the task, how it ended and the tail of its stderr.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, mpsc};

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};

/// The driver run by [`Executor::Ray`].
const RAY_DRIVER: &str = include_str!("ray_driver.py");

/// Lines of a worker's stderr kept for its failure message.
const STDERR_TAIL_LINES: usize = 20;

/// One worker command line, and what it reads on stdin.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Task {
    /// The program (an absolute path: Ray workers run it on other machines' file systems).
    pub program: PathBuf,
    /// Its arguments.
    pub args: Vec<String>,
    /// The working directory it runs in (relative paths in `args` resolve against it).
    pub cwd: PathBuf,
    /// The worker's whole stdin (a serialised request); without it stdin is empty.
    pub input: Option<String>,
}

impl Task {
    /// `program args...` run in the current working directory.
    pub fn new(program: impl Into<PathBuf>, args: Vec<String>) -> anyhow::Result<Self> {
        let cwd = std::env::current_dir().context("reading the working directory")?;
        Ok(Task { program: program.into(), args, cwd, input: None })
    }

    /// The same task reading `input` on its stdin.
    pub fn with_input(self, input: String) -> Self {
        Task { input: Some(input), ..self }
    }
}

/// What a run reports, in the order it happens for each task.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Event {
    /// The engine is up (e.g. `Ray cluster at 127.0.0.1:6379 with 2 CPUs`).
    Ready(String),
    /// A line the task's worker printed on stdout. Local workers' lines arrive as they are
    /// printed; a Ray task's all arrive when it ends.
    Line(usize, String),
    /// The task's worker exited successfully (all its lines were reported before).
    Done(usize),
    /// The engine reran a task whose worker was killed (its words).
    Retry(String),
}

/// A task that did not succeed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TaskFailure {
    /// Its index in the task list.
    pub task: usize,
    /// How it ended: `exit status 1`, `killed by signal 9`, or the engine's reason.
    pub exit: String,
    /// The last lines of its stderr.
    pub stderr: String,
}

impl TaskFailure {
    /// The last non-empty line of the worker's stderr (its error message), without `Error: `.
    pub fn last_line(&self) -> Option<&str> {
        let line = self.stderr.lines().map(str::trim).rfind(|l| !l.is_empty())?;
        Some(line.strip_prefix("Error: ").unwrap_or(line))
    }
}

impl std::fmt::Display for TaskFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "task {} failed ({})", self.task, self.exit)?;
        if let Some(l) = self.last_line() {
            write!(f, ": {l}")?;
        }
        Ok(())
    }
}

impl std::error::Error for TaskFailure {}

/// A Ray cluster to run tasks on.
#[derive(Clone, Debug)]
pub struct RayCluster {
    /// `host:port` of a running cluster (`ray start --head` prints it), `auto` for the one
    /// this machine belongs to, or `local` to start a private one for this run.
    pub address: String,
    /// The Python interpreter that has the `ray` package (the project's `.venv`), on this
    /// machine; the cluster's nodes need the same venv and `infer` binary at the same paths.
    pub python: PathBuf,
    /// CPUs of a `local` cluster.
    pub local_cpus: usize,
    /// How often Ray retries a task whose worker was killed.
    pub max_retries: u32,
}

/// Where tasks run.
#[derive(Clone, Debug)]
pub enum Executor {
    /// Processes on this machine, at most `jobs` at a time.
    Local {
        /// Processes at once.
        jobs: usize,
    },
    /// Tasks on a Ray cluster.
    Ray(RayCluster),
}

impl Executor {
    /// Runs every task, calling `on_event` for what they report. Returns after every task
    /// succeeded, or at the first failure (a [`TaskFailure`], downcastable from the error) or
    /// the first error `on_event` returns, after stopping the tasks still running.
    pub fn run(&self, tasks: &[Task], on_event: &mut dyn FnMut(Event) -> anyhow::Result<()>) -> anyhow::Result<()> {
        self.run_cleaning(tasks, || {}, on_event)
    }

    /// [`Executor::run`], and when the run is interrupted (SIGINT, SIGTERM, SIGHUP) `cleanup`
    /// runs after the workers are stopped and before the process exits with 130: it removes
    /// what the killed workers left half-written (their scratch folders, temporary files), so
    /// an interrupted run leaves no more behind than a failed one.
    pub fn run_cleaning(
        &self,
        tasks: &[Task],
        cleanup: impl Fn() + Send + 'static,
        on_event: &mut dyn FnMut(Event) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        if tasks.is_empty() {
            return Ok(());
        }
        forward_interrupts();
        *ON_INTERRUPT.lock().unwrap_or_else(|e| e.into_inner()) = Some(Box::new(cleanup));
        let result = match self {
            Executor::Local { jobs } => run_local(*jobs, tasks, on_event),
            Executor::Ray(cluster) => run_ray(cluster, tasks, on_event),
        };
        // An interrupt being handled takes the cleanup itself; otherwise the finished run's
        // cleanup is dropped here, so a later signal never runs it.
        if !INTERRUPTED.load(std::sync::atomic::Ordering::SeqCst) {
            ON_INTERRUPT.lock().unwrap_or_else(|e| e.into_inner()).take();
        }
        // The interrupt handler kills the workers and then exits with 130; their deaths end
        // the run here with an error a moment later. Returning it would race the handler's
        // exit with the caller's (two threads in exit() at once can crash the process, which
        // then reports a signal instead of 130), so this thread waits for the handler instead.
        if result.is_err() && INTERRUPTED.load(std::sync::atomic::Ordering::SeqCst) {
            loop {
                std::thread::park();
            }
        }
        result
    }
}

/// Set by the interrupt handler before it stops the workers.
static INTERRUPTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Process groups of the running local workers, for the interrupt handler (a signal handler is
/// process-wide by nature).
static WORKER_GROUPS: Mutex<Vec<u32>> = Mutex::new(Vec::new());

/// What the run in progress removes when it is interrupted ([`Executor::run_cleaning`]).
static ON_INTERRUPT: Mutex<Option<Box<dyn Fn() + Send>>> = Mutex::new(None);

/// Local workers lead their own process groups, so that a failed one can be stopped with the
/// tools it started; that also keeps the terminal's Ctrl-C from reaching them, so the parent
/// forwards it (and SIGTERM). A Ray driver sees its stdin close when this process exits, and
/// cancels its tasks. Either way the run's cleanup runs and the exit status is 130.
///
/// SIGTERM is always handled. SIGINT and SIGHUP are handled only where they are not ignored:
/// `nohup` ignores SIGHUP and a script's `&` ignores SIGINT, and a handler would undo that
/// choice. (Installing all three as one, as ctrlc does, failed as a whole under either, and a
/// SIGTERM then killed this process and orphaned its workers.)
fn forward_interrupts() {
    static INSTALLED: std::sync::Once = std::sync::Once::new();
    INSTALLED.call_once(|| {
        use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
        let wanted: Vec<i32> =
            [SIGTERM, SIGINT, SIGHUP].into_iter().filter(|s| *s == SIGTERM || !is_ignored(*s)).collect();
        let Ok(mut signals) = signal_hook::iterator::Signals::new(&wanted) else { return };
        std::thread::spawn(move || {
            if signals.forever().next().is_some() {
                INTERRUPTED.store(true, std::sync::atomic::Ordering::SeqCst);
                for pgid in WORKER_GROUPS.lock().map(|g| g.clone()).unwrap_or_default() {
                    kill_group(pgid);
                }
                if let Some(cleanup) = ON_INTERRUPT.lock().unwrap_or_else(|e| e.into_inner()).take() {
                    cleanup();
                }
                exit_now(130);
            }
        });
    });
}

/// Whether `signal`'s disposition is "ignore" (inherited from whoever started this process).
#[allow(unsafe_code)]
fn is_ignored(signal: i32) -> bool {
    // SAFETY: a null new action only reads the current one into `old`, a zeroed sigaction
    // owned by this frame; sigaction touches nothing else.
    unsafe {
        let mut old: libc::sigaction = std::mem::zeroed();
        libc::sigaction(signal, std::ptr::null(), &mut old) == 0 && old.sa_sigaction == libc::SIG_IGN
    }
}

/// Ends the process with `code` at once. `std::process::exit` runs the C exit handlers and
/// destructors (the allocator's among them) while the main thread and the workers' reader
/// threads still run, which can crash the process, so that it reports a signal instead of 130
/// (seen in CI, after the main thread had been made to wait); `_exit` skips them. Stderr is
/// unbuffered, so no message is lost.
#[allow(unsafe_code)]
fn exit_now(code: i32) -> ! {
    // SAFETY: `_exit` takes no pointers, touches no Rust state and never returns.
    unsafe { libc::_exit(code) }
}

/// Drops a finished worker's group from the list (groups are added where they are spawned).
fn untrack_group(pgid: u32) {
    if let Ok(mut g) = WORKER_GROUPS.lock() {
        g.retain(|p| *p != pgid);
    }
}

/// Sends SIGKILL to the process group `pgid` (a worker and the tools it started), through
/// kill(1) (no unsafe code beyond [`exit_now`]); a group that is gone is no error.
fn kill_group(pgid: u32) {
    let _ = Command::new("kill")
        .args(["-KILL", "--", &format!("-{pgid}")])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
}

/// How a process ended, in words (`exit status 1`, `killed by signal 9`).
pub fn describe_exit(status: &std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(sig)) => format!("killed by signal {sig}"),
        _ => status.to_string(),
    }
}

/// The last `STDERR_TAIL_LINES` lines of `text`.
fn tail(text: &str) -> String {
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(STDERR_TAIL_LINES)..].join("\n")
}

/// Reads `from` to the end on a thread (a pipe left unread would block the writer).
fn drain(mut from: impl Read + Send + 'static) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut bytes = Vec::new();
        let _ = from.read_to_end(&mut bytes);
        String::from_utf8_lossy(&bytes).into_owned()
    })
}

struct Running {
    task: usize,
    child: Child,
    stderr: std::thread::JoinHandle<String>,
}

fn run_local(jobs: usize, tasks: &[Task], on_event: &mut dyn FnMut(Event) -> anyhow::Result<()>) -> anyhow::Result<()> {
    on_event(Event::Ready(format!("{} local process{} at a time", jobs, if jobs == 1 { "" } else { "es" })))?;
    // A line, or None when the task's stdout closed.
    let (tx, rx) = mpsc::channel::<(usize, Option<String>)>();
    let mut queue = 0..tasks.len();
    let mut running: Vec<Running> = Vec::new();
    let stop_all = |running: &mut Vec<Running>| {
        for mut r in running.drain(..) {
            kill_group(r.child.id());
            // The worker itself directly too, so the wait cannot hang without kill(1).
            let _ = r.child.kill();
            let _ = r.child.wait();
            untrack_group(r.child.id());
        }
    };
    loop {
        while running.len() < jobs.max(1) {
            let Some(i) = queue.next() else { break };
            let t = &tasks[i];
            // Each worker leads its own process group, so stopping it stops the tools it
            // started too. The group list stays locked from before the spawn until the new
            // group is in it, so an interrupt cannot fall between the two: the handler waits
            // for the lock and then stops this worker as well.
            let mut groups = WORKER_GROUPS.lock().unwrap_or_else(|e| e.into_inner());
            let spawned = Command::new(&t.program)
                .args(&t.args)
                .current_dir(&t.cwd)
                .stdin(if t.input.is_some() { Stdio::piped() } else { Stdio::null() })
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .process_group(0)
                .spawn()
                .with_context(|| format!("starting {}", t.program.display()));
            if let Ok(c) = &spawned {
                groups.push(c.id());
            }
            drop(groups);
            let mut child = match spawned {
                Ok(c) => c,
                Err(e) => {
                    stop_all(&mut running);
                    return Err(e);
                }
            };
            // The request is written from its own thread, so a worker that does not read it
            // all cannot block this loop; a worker that exits early just ends the write.
            if let (Some(input), Some(mut stdin)) = (t.input.clone(), child.stdin.take()) {
                std::thread::spawn(move || {
                    let _ = stdin.write_all(input.as_bytes());
                });
            }
            let out = child.stdout.take().expect("piped");
            let stderr = drain(child.stderr.take().expect("piped"));
            let tx = tx.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(out).lines().map_while(Result::ok) {
                    let _ = tx.send((i, Some(line)));
                }
                let _ = tx.send((i, None));
            });
            running.push(Running { task: i, child, stderr });
        }
        if running.is_empty() {
            return Ok(());
        }
        let (i, line) = rx.recv().expect("a reader thread holds a sender");
        let result = match line {
            Some(l) => on_event(Event::Line(i, l)),
            None => {
                let slot = running.iter().position(|r| r.task == i).expect("a running task");
                let mut r = running.remove(slot);
                let status = r.child.wait().context("waiting for a worker")?;
                untrack_group(r.child.id());
                let stderr = r.stderr.join().unwrap_or_default();
                if status.success() {
                    on_event(Event::Done(i))
                } else {
                    // A worker that died (killed, out of memory) leaves the tools it started
                    // running in its group.
                    kill_group(r.child.id());
                    Err(TaskFailure { task: i, exit: describe_exit(&status), stderr: tail(&stderr) }.into())
                }
            }
        };
        if let Err(e) = result {
            stop_all(&mut running);
            return Err(e);
        }
    }
}

/// What the driver is sent on stdin (one line).
#[derive(Serialize)]
struct DriverSpec<'a> {
    address: &'a str,
    local_cpus: usize,
    max_retries: u32,
    /// Variables the workers need that a Ray worker would not inherit (it runs in the
    /// environment its node was started with, not the driver's).
    env: Vec<(String, String)>,
    tasks: Vec<DriverTask<'a>>,
}

#[derive(Serialize)]
struct DriverTask<'a> {
    argv: Vec<&'a str>,
    cwd: &'a str,
    /// The worker's stdin.
    input: Option<&'a str>,
}

/// What the driver prints, one JSON object per line.
#[derive(Deserialize, Debug)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum DriverMessage {
    Started { address: String, cpus: f64 },
    Done { task: usize, stdout: String },
    Failed { task: usize, exit: String, stderr: String },
    Fatal { error: String },
}

/// A line from one of the driver's streams, or the end of one.
enum DriverOutput {
    Message(String),
    Log(String),
    /// The driver's stdout closed: it has ended (its stderr may stay open in the processes of
    /// a local cluster it started, so that end is not waited for).
    MessagesEnd,
    LogEnd,
}

/// Sends each line of `from` through `tx` (wrapped by `wrap`), then `end`.
fn forward_lines(
    from: impl Read + Send + 'static,
    tx: mpsc::Sender<DriverOutput>,
    wrap: fn(String) -> DriverOutput,
    end: DriverOutput,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        for line in BufReader::new(from).lines().map_while(Result::ok) {
            if tx.send(wrap(line)).is_err() {
                return;
            }
        }
        let _ = tx.send(end);
    })
}

/// `text` without terminal colour codes (`ESC [ ... m`).
fn strip_ansi(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// The environment variables forwarded to Ray tasks: the project's own and Rust's.
fn forwarded_env() -> Vec<(String, String)> {
    let mut env: Vec<(String, String)> =
        std::env::vars().filter(|(k, _)| k.starts_with("INFER_") || k.starts_with("RUST_")).collect();
    env.sort();
    env
}

fn utf8<'a>(p: &'a std::path::Path, what: &str) -> anyhow::Result<&'a str> {
    p.to_str().with_context(|| format!("{what} {} is not UTF-8 (Ray tasks take text)", p.display()))
}

fn run_ray(
    cluster: &RayCluster,
    tasks: &[Task],
    on_event: &mut dyn FnMut(Event) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let mut specs = Vec::with_capacity(tasks.len());
    for t in tasks {
        anyhow::ensure!(t.program.is_absolute(), "{}: Ray tasks need an absolute program path", t.program.display());
        let mut argv = vec![utf8(&t.program, "program")?];
        argv.extend(t.args.iter().map(String::as_str));
        specs.push(DriverTask { argv, cwd: utf8(&t.cwd, "working directory")?, input: t.input.as_deref() });
    }
    let spec = DriverSpec {
        address: &cluster.address,
        local_cpus: cluster.local_cpus.max(1),
        max_retries: cluster.max_retries,
        env: forwarded_env(),
        tasks: specs,
    };
    let mut driver = Command::new(&cluster.python)
        .arg("-c")
        .arg(RAY_DRIVER)
        .env("PYTHONUNBUFFERED", "1")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("starting the Ray driver with {}", cluster.python.display()))?;
    let mut stdin = driver.stdin.take().expect("piped");
    writeln!(stdin, "{}", serde_json::to_string(&spec).expect("serialisable"))
        .context("sending the Ray driver its tasks")?;
    // Both of the driver's streams, in the order they come: stdout carries its messages,
    // stderr Ray's log (kept for when the driver fails, and telling of retries).
    let (tx, rx) = mpsc::channel::<DriverOutput>();
    let readers = [
        forward_lines(
            driver.stdout.take().expect("piped"),
            tx.clone(),
            DriverOutput::Message,
            DriverOutput::MessagesEnd,
        ),
        forward_lines(driver.stderr.take().expect("piped"), tx, DriverOutput::Log, DriverOutput::LogEnd),
    ];
    // Closing stdin tells the driver to cancel what is left; it exits once it has.
    let stop = |driver: &mut Child, stdin: std::process::ChildStdin| {
        drop(stdin);
        for _ in 0..300 {
            if matches!(driver.try_wait(), Ok(Some(_))) {
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        let _ = driver.kill();
        let _ = driver.wait();
    };
    let mut finished = vec![false; tasks.len()];
    let mut log = VecDeque::<String>::new();
    let mut result = Ok(());
    // Ends when the driver's stdout closes, or when the driver has exited and nothing more
    // came for a while (a process it started may hold its pipes open).
    let mut quiet_since_exit = 0;
    loop {
        let output = match rx.recv_timeout(std::time::Duration::from_millis(500)) {
            Ok(o) => o,
            Err(mpsc::RecvTimeoutError::Timeout) => {
                if matches!(driver.try_wait(), Ok(Some(_))) {
                    quiet_since_exit += 1;
                    if quiet_since_exit >= 4 {
                        break;
                    }
                }
                continue;
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        };
        let line = match output {
            DriverOutput::MessagesEnd => break,
            DriverOutput::LogEnd => continue,
            DriverOutput::Log(line) => {
                let line = strip_ansi(&line);
                // Ray's raylet says so when it reruns a task whose worker was killed.
                let step = match line.find("Task run_worker failed") {
                    Some(at) if line.contains("will be retried") => {
                        on_event(Event::Retry(line[at..].trim().to_string()))
                    }
                    _ => Ok(()),
                };
                log.push_back(line);
                if log.len() > STDERR_TAIL_LINES {
                    log.pop_front();
                }
                if let Err(e) = step {
                    result = Err(e);
                    break;
                }
                continue;
            }
            DriverOutput::Message(line) => line,
        };
        let msg: DriverMessage = match serde_json::from_str(&line) {
            Ok(m) => m,
            // Something a library printed on stdout: not ours.
            Err(_) => continue,
        };
        let step = match msg {
            DriverMessage::Started { address, cpus } => {
                on_event(Event::Ready(format!("Ray cluster at {address} with {cpus} CPUs")))
            }
            DriverMessage::Done { task, .. } if task >= tasks.len() => {
                Err(anyhow::anyhow!("the Ray driver reported task {task} of {}", tasks.len()))
            }
            DriverMessage::Done { task, stdout } => {
                finished[task] = true;
                stdout
                    .lines()
                    .try_for_each(|l| on_event(Event::Line(task, l.to_string())))
                    .and_then(|()| on_event(Event::Done(task)))
            }
            DriverMessage::Failed { task, exit, stderr } => {
                Err(TaskFailure { task, exit, stderr: tail(&stderr) }.into())
            }
            DriverMessage::Fatal { error } => Err(anyhow::anyhow!("{error}")),
        };
        if let Err(e) = step {
            result = Err(e);
            break;
        }
        if finished.iter().all(|f| *f) {
            break;
        }
    }
    stop(&mut driver, stdin);
    result?;
    if let Some(missing) = finished.iter().position(|f| !f) {
        // The driver's last words (a traceback) may still be on their way.
        while let Ok(DriverOutput::Log(line)) = rx.recv_timeout(std::time::Duration::from_millis(300)) {
            log.push_back(strip_ansi(&line));
            if log.len() > STDERR_TAIL_LINES {
                log.pop_front();
            }
        }
        let status = driver.try_wait().ok().flatten().map_or("still running".to_string(), |s| describe_exit(&s));
        bail!(
            "the Ray driver ended ({status}) before task {missing} finished{}",
            Some(Vec::from(log).join("\n")).filter(|t| !t.is_empty()).map_or(String::new(), |t| format!(":\n{t}"))
        );
    }
    // The readers are not joined: a process the driver started (a local cluster's) may still
    // hold its pipes.
    drop((rx, readers));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sh(script: &str) -> Task {
        Task::new("/bin/sh", vec!["-c".into(), script.into()]).unwrap()
    }

    #[test]
    fn local_tasks_report_their_lines_then_done_and_run_at_most_jobs_at_once() {
        let dir = tempfile::tempdir().unwrap();
        let lock = dir.path().join("running");
        // Each task fails if another is inside its critical section (jobs = 1).
        let script =
            format!("set -e; [ ! -e {l} ]; touch {l}; echo start; sleep 0.05; echo end; rm {l}", l = lock.display());
        let tasks: Vec<Task> = (0..3).map(|_| sh(&script)).collect();
        let mut events = Vec::new();
        Executor::Local { jobs: 1 }
            .run(&tasks, &mut |e| {
                events.push(e);
                Ok(())
            })
            .unwrap();
        let per_task: Vec<Vec<String>> = (0..3)
            .map(|i| {
                events
                    .iter()
                    .filter_map(|e| match e {
                        Event::Line(t, l) if *t == i => Some(l.clone()),
                        Event::Done(t) if *t == i => Some("done".into()),
                        _ => None,
                    })
                    .collect()
            })
            .collect();
        for lines in per_task {
            assert_eq!(lines, ["start", "end", "done"]);
        }
    }

    #[test]
    fn a_tasks_input_is_its_whole_stdin_and_a_task_without_one_reads_nothing() {
        // A request far larger than a pipe's buffer, so a blocking write would hang the loop.
        let big = "x".repeat(200_000);
        let tasks = vec![
            sh("wc -c").with_input(big),
            sh("cat").with_input("first line\nsecond line".into()),
            sh("cat; echo end"),
        ];
        let mut lines = vec![Vec::new(); tasks.len()];
        Executor::Local { jobs: 3 }
            .run(&tasks, &mut |e| {
                if let Event::Line(t, l) = e {
                    lines[t].push(l.trim().to_string());
                }
                Ok(())
            })
            .unwrap();
        assert_eq!(lines[0], ["200000"]);
        assert_eq!(lines[1], ["first line", "second line"]);
        assert_eq!(lines[2], ["end"], "no input: stdin is empty, not the parent's");
    }

    #[test]
    fn a_failed_local_task_stops_the_others_and_names_its_exit_and_message() {
        let dir = tempfile::tempdir().unwrap();
        let marker = dir.path().join("late");
        let tasks = vec![
            sh(&format!("sleep 5; touch {}", marker.display())),
            sh("echo 'Error: no road in scene 3' >&2; exit 3"),
        ];
        let err = Executor::Local { jobs: 2 }.run(&tasks, &mut |_| Ok(())).unwrap_err();
        let f = err.downcast_ref::<TaskFailure>().expect("a task failure");
        assert_eq!((f.task, f.exit.as_str(), f.last_line()), (1, "exit status 3", Some("no road in scene 3")));
        std::thread::sleep(std::time::Duration::from_millis(100));
        assert!(!marker.exists(), "the other task was stopped");
    }

    #[test]
    fn a_handler_error_stops_the_run() {
        let tasks = vec![sh("echo one; sleep 5"), sh("sleep 5")];
        let started = std::time::Instant::now();
        let err = Executor::Local { jobs: 2 }
            .run(&tasks, &mut |e| match e {
                Event::Line(_, l) => anyhow::bail!("bad line {l}"),
                _ => Ok(()),
            })
            .unwrap_err();
        assert_eq!(err.to_string(), "bad line one");
        assert!(started.elapsed().as_secs() < 4, "the sleeping tasks were killed");
    }

    #[test]
    fn a_large_stderr_does_not_block_a_worker() {
        // 1 MB of stderr: more than a pipe holds, so a parent that read it only at exit would hang.
        let tasks = vec![sh("head -c 1000000 /dev/zero | tr '\\0' x >&2; echo ok")];
        let mut lines = Vec::new();
        Executor::Local { jobs: 1 }
            .run(&tasks, &mut |e| {
                if let Event::Line(_, l) = e {
                    lines.push(l);
                }
                Ok(())
            })
            .unwrap();
        assert_eq!(lines, ["ok"]);
    }

    #[test]
    fn stderr_tails_keep_the_last_lines() {
        let text: String = (0..50).map(|i| format!("line {i}\n")).collect();
        let t = tail(&text);
        assert_eq!(t.lines().count(), STDERR_TAIL_LINES);
        assert!(t.ends_with("line 49"));
    }
}
