"""infer's Ray driver: runs worker command lines as Ray tasks, one CPU each.

Built into the `infer` binary and run as `python -c` in the venv that has the `ray` package.
Reads one JSON line on stdin:

    {"address": "host:port" | "auto" | "local", "local_cpus": 2, "max_retries": 3,
     "env": [["INFER_VENV", "..."]], "tasks": [{"argv": ["/path/infer", ...], "cwd": "/data", "input": "..." | null}]}

and prints one JSON object per line on stdout: `started` once connected, then `done` (with the
worker's stdout) or `failed` (how it ended, its stderr tail) for each task as it ends, or one
`fatal` when it cannot run at all. Closing stdin (the parent stopping or dying) cancels the
tasks still pending or running. The parent decides what a failure means; the driver only runs.

A task whose worker process is killed by a signal (out of memory, a lost node) raises
ChildProcessError, which Ray retries up to max_retries times; a worker that exits with an error
code is reported at once, since running it again would fail again.
"""

import json
import os
import sys
import threading

os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")

# Seconds to start a local cluster or connect to one before giving up.
CONNECT_TIMEOUT_S = 180


def emit(**message):
    sys.stdout.write(json.dumps(message) + "\n")
    sys.stdout.flush()


def run_worker(argv, cwd, env, input=None):
    """One worker process (`input` on its stdin); its stdout, or ChildProcessError when a
    signal killed it."""
    import ctypes
    import signal
    import subprocess

    def die_with_this_task():
        # If Ray kills this task's worker (cancel, lost node), the infer worker goes with it.
        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (AttributeError, OSError):
            pass

    p = subprocess.run(
        argv,
        cwd=cwd,
        env={**os.environ, **dict(env)},
        input=(input or "").encode("utf-8"),
        capture_output=True,
        preexec_fn=die_with_this_task,
    )
    stdout = p.stdout.decode("utf-8", "replace")
    stderr = p.stderr.decode("utf-8", "replace")[-8000:]
    if p.returncode < 0:
        raise ChildProcessError(f"killed by signal {-p.returncode}", stderr)
    return p.returncode, stdout, stderr


def failure(task, error):
    """A `failed` message from what ray.get raised."""
    import ray

    cause = getattr(error, "cause", None) if isinstance(error, ray.exceptions.RayTaskError) else error
    if isinstance(cause, ChildProcessError) and len(cause.args) == 2:
        exit, stderr = cause.args
        return dict(kind="failed", task=task, exit=f"{exit}, after retries", stderr=stderr)
    reason = type(error).__name__
    return dict(kind="failed", task=task, exit=reason, stderr=str(error)[-8000:])


def main():
    spec = json.loads(sys.stdin.readline())
    try:
        import ray
    except ImportError as e:
        emit(kind="fatal", error=f"the Ray package is not installed in {sys.prefix} ({e}); `bash .ci/setup` installs it")
        return 2
    local = spec["address"] == "local"
    if local:
        options = dict(num_cpus=spec["local_cpus"], include_dashboard=False, object_store_memory=100 * 1024 * 1024)
    else:
        options = dict(address=spec["address"])
    where = "a local Ray cluster" if local else f"the Ray cluster at {spec['address']}"
    host, _, port = spec["address"].rpartition(":")
    if host and port.isdigit():
        # ray.init retries an address that nothing answers at for minutes; ask once first.
        import socket

        try:
            socket.create_connection((host, int(port)), timeout=10).close()
        except OSError as e:
            emit(kind="fatal", error=f"could not reach {where}: {e}")
            return 2

    def give_up():
        emit(kind="fatal", error=f"could not start or reach {where} within {CONNECT_TIMEOUT_S} s")
        os._exit(2)

    watchdog = threading.Timer(CONNECT_TIMEOUT_S, give_up)
    watchdog.daemon = True
    watchdog.start()
    try:
        ray.init(log_to_driver=False, logging_level="ERROR", **options)
    except Exception as e:  # a wrong address, a cluster that is down
        emit(kind="fatal", error=f"could not start or reach {where}: {type(e).__name__}: {e}")
        return 2
    watchdog.cancel()
    remote = ray.remote(run_worker).options(
        num_cpus=1, max_retries=spec["max_retries"], retry_exceptions=[ChildProcessError]
    )
    refs = {remote.remote(t["argv"], t["cwd"], spec["env"], t.get("input")): i for i, t in enumerate(spec["tasks"])}
    address = ray.get_runtime_context().gcs_address
    emit(kind="started", address=address, cpus=float(ray.cluster_resources().get("CPU", 0.0)))

    stopped = threading.Event()

    def watch_parent():
        sys.stdin.read()  # returns at end of file: the parent closed it or died
        stopped.set()

    threading.Thread(target=watch_parent, daemon=True).start()
    pending = list(refs)
    while pending and not stopped.is_set():
        done, pending = ray.wait(pending, num_returns=1, timeout=0.2)
        for ref in done:
            task = refs[ref]
            try:
                code, stdout, stderr = ray.get(ref)
            except Exception as e:  # RayTaskError, WorkerCrashedError, NodeDiedError, ...
                emit(**failure(task, e))
                continue
            if code == 0:
                emit(kind="done", task=task, stdout=stdout)
            else:
                emit(kind="failed", task=task, exit=f"exit status {code}", stderr=stderr)
    for ref in pending:
        ray.cancel(ref, force=True)
    ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
