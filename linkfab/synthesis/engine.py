"""The one engine that runs batch builds, sweeps and syntheses: tasks on Dask.

`Engine(jobs, scheduler)` runs a list of tasks `fn(*args)` and hands each result to a
callback as it arrives (the caller streams it to disk at once), with a progress bar:

- `scheduler` given: the tasks run on that Dask cluster (`dask scheduler` and `dask
  worker` started by the user); an address that does not answer within
  CONNECT_TIMEOUT seconds (or $LINKFAB_SCHEDULER_TIMEOUT) is refused with one line.
- otherwise, with jobs > 1: an embedded `distributed.LocalCluster` of `jobs` worker
  processes (one thread each), started for the run and closed after it; its workers
  load `linkfab.synthesis.worker` (they ignore Ctrl-C, stop on SIGTERM after cleaning
  up, and die with their parent).
- jobs = 1 and no scheduler: the same tasks, called in this process in order (no cluster
  to start: Dask's own "synchronous" scheduler does the same).

A worker lost mid-task (a crash, a kill) loses only that task: Dask's nanny starts a new
worker and the scheduler runs the task again, up to RETRIES times in all (the embedded
cluster's `allowed-failures`); then it is reported as failed (`on_failure`), and the
others go on. Ctrl-C or SIGTERM in the parent stops every worker of the embedded cluster
(SIGTERM, SIGKILL after STOP_GRACE seconds), calls `on_stop` (which removes what a
stopped worker could not), and propagates.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import time
import uuid
from collections.abc import Callable, Sequence
from typing import Any

from linkfab.errors import LinkfabError, signals_blocked
from linkfab.pipeline.progress import Progress
from linkfab.synthesis import worker as W

CONNECT_TIMEOUT = 10.0
"""Seconds to wait for a --scheduler to answer."""
TIMEOUT_ENV = "LINKFAB_SCHEDULER_TIMEOUT"
RETRIES = 3
"""Times a task whose worker died is started in all (Dask's allowed-failures + 1)."""
STOP_GRACE = W.STOP_GRACE
START_TIMEOUT = 120.0
"""Seconds the embedded cluster's workers get to start."""
CRASHED = "the worker process crashed"


class EngineError(LinkfabError):
    """The engine cannot start (no Dask installed, a scheduler that does not answer)."""


def auto_jobs(jobs: int | None, tasks: int) -> int:
    """`jobs`, or when None one worker per CPU, at most one per task (1: in process)."""
    if jobs is not None:
        return jobs
    return max(1, min(os.cpu_count() or 1, tasks))


def connect_timeout() -> float:
    """CONNECT_TIMEOUT, or the seconds in $LINKFAB_SCHEDULER_TIMEOUT."""
    text = os.environ.get(TIMEOUT_ENV)
    if not text:
        return CONNECT_TIMEOUT
    try:
        v = float(text)
    except ValueError:
        v = -1.0
    if not 0 < v < 1e6:
        raise EngineError(f"${TIMEOUT_ENV} = {text!r}: expected a number of seconds > 0")
    return v


class Engine:
    """Runs tasks in this process, on an embedded LocalCluster or on a Dask cluster.

    Use as a context manager: entering connects or starts the cluster (EngineError if it
    cannot), leaving closes what it started.

    Args:
        jobs: worker processes of the embedded cluster (1: in this process).
        scheduler: the address of a Dask scheduler ("tcp://host:8786"), or None.
        label: the progress bar's label.
        progress: show the bar (None: when stderr is a terminal).
        on_stop: called after the workers were stopped by Ctrl-C, SIGTERM or an error.
    """

    def __init__(self, jobs: int = 1, scheduler: str | None = None, *, label: str = "",
                 progress: bool | None = None, on_stop: Callable[[], None] | None = None):
        if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
            raise LinkfabError(f"--jobs: expected a positive integer, got {jobs!r}")
        if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
            raise EngineError(f"--scheduler: expected an address such as tcp://host:8786, "
                              f"got {scheduler!r}")
        self.jobs, self.scheduler, self.label = jobs, scheduler, label
        self.progress, self.on_stop = progress, on_stop
        self.client: Any = None
        self.cluster: Any = None
        self.failed: dict[int, str] = {}

    @property
    def local(self) -> bool:
        """Tasks run in this process."""
        return self.scheduler is None and self.jobs == 1

    @property
    def workers(self) -> int:
        """How many tasks run at once."""
        if self.client is None:
            return 1
        return max(1, len(self.client.scheduler_info(n_workers=-1).get("workers", {})))

    # -- starting and closing ------------------------------------------------------
    def __enter__(self) -> Engine:  # noqa: PYI034
        if not self.local and self.client is None:  # (entered again: started already)
            self._start()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None and not self.local:
            self._stop()
            self._close(quick=True)
        else:
            self._close()

    def _start(self) -> None:
        try:
            import dask
            from distributed import Client, LocalCluster
        except ImportError as e:
            raise EngineError(
                f"the engine needs dask[distributed] for --jobs > 1 or --scheduler "
                f"({e}); install it: pip install 'dask[distributed]'") from None
        quiet_logs()
        if self.scheduler is not None:
            timeout = connect_timeout()
            try:
                self.client = Client(self.scheduler, timeout=f"{timeout}s",
                                     set_as_default=False)
            except BaseException as e:
                if isinstance(e, KeyboardInterrupt):
                    raise
                raise EngineError(
                    f"--scheduler {self.scheduler}: no Dask scheduler answered within "
                    f"{timeout:g} s ({type(e).__name__}: {' '.join(str(e).split())[:200]})"
                ) from None
            return
        os.environ[W.PARENT_ENV] = str(os.getpid())
        config = {"distributed.scheduler.allowed-failures": RETRIES - 1,
                  # Dask sets MALLOC_TRIM_THRESHOLD_=65536 in its workers, which also turns
                  # off glibc's dynamic mmap threshold: every array of a chunk (tens of
                  # MB) is then mapped afresh and page-faulted in, 40 % more CPU a chunk
                  "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": 1 << 30,
                  "distributed.nanny.pre-spawn-environ.MALLOC_MMAP_THRESHOLD_": 1 << 30,
                  "distributed.scheduler.worker-saturation": 1.0,  # one task per worker
                  "distributed.admin.system-monitor.gil.enabled": False}
        try:
            # Ctrl-C and SIGTERM are held while the cluster starts, then delivered (the
            # workers exist by then and are stopped); the workers' standard error is
            # /dev/null: a Ctrl-C from the terminal reaches a worker still importing
            # its modules before it can ignore it (see linkfab.synthesis.worker)
            with dask.config.set(config), _stderr_to_devnull(), _Held() as held:
                self.cluster = LocalCluster(
                    n_workers=0, threads_per_worker=1, processes=True,
                    dashboard_address="127.0.0.1:0",  # a free port: clusters never clash
                    silence_logs=logging.CRITICAL,
                    host="127.0.0.1", preload=["linkfab.synthesis.worker"],
                )
                self.client = Client(self.cluster, set_as_default=False)  # no workers yet:
                self.cluster.scale(self.jobs)  # (2024.8's Client waits for a scale to settle)
                deadline = time.monotonic() + START_TIMEOUT
                while not held.got and self.workers < self.jobs:
                    if self._failed_start():
                        raise RuntimeError(
                            "its worker processes exit while they start (a script that "
                            "runs linkfab with jobs > 1 needs an `if __name__ == "
                            "\"__main__\":` guard, and cannot be read from stdin)")
                    if time.monotonic() > deadline:
                        raise TimeoutError(f"{self.jobs} workers did not start within "
                                           f"{START_TIMEOUT:g} s")
                    time.sleep(0.05)
        except Exception as e:  # noqa: BLE001
            self._stop()
            self._close(quick=True)
            raise EngineError(f"cannot start the local Dask cluster: {type(e).__name__}: "
                              f"{e}") from None
        except BaseException:
            self._stop()
            self._close(quick=True)
            raise

    def _failed_start(self) -> bool:
        """Whether a worker of the embedded cluster failed to start."""
        for n in list(getattr(self.cluster, "workers", {}).values()):
            status = getattr(getattr(n, "status", None), "name", "")
            if status in ("failed", "closed"):
                return True
        return False

    def pids(self) -> list[int]:
        """The worker processes of the embedded cluster."""
        if self.cluster is None:
            return []
        out = []
        for n in list(getattr(self.cluster, "workers", {}).values()):
            pid = getattr(n, "pid", None)
            if pid:
                out.append(int(pid))
        return out

    def _stop(self) -> None:
        """Stop every worker of the embedded cluster (SIGTERM, SIGKILL after STOP_GRACE:
        a worker in a task cleans up first), then `on_stop`. Ctrl-C and SIGTERM are
        held meanwhile. A remote cluster's futures are cancelled; its workers stay."""
        with signals_blocked(signal.SIGINT, signal.SIGTERM):
            if self.cluster is not None:
                for n in list(self.cluster.workers.values()):
                    with contextlib.suppress(Exception):
                        n.close_gracefully("linkfab-stop")  # no restart of a stopped worker
                pids = self.pids()
                for pid in pids:
                    with contextlib.suppress(OSError):
                        os.kill(pid, signal.SIGTERM)
                # a worker in a task gets STOP_GRACE seconds to clean up; before any task
                # (the cluster still starts) there is nothing to clean up
                deadline = time.monotonic() + (STOP_GRACE if self._futures else 0.2)
                while time.monotonic() < deadline and any(_alive(p) for p in pids):
                    time.sleep(0.02)
                for pid in pids:
                    if _alive(pid):
                        with contextlib.suppress(OSError):
                            os.kill(pid, signal.SIGKILL)
                deadline = time.monotonic() + 2.0  # gone before on_stop takes their locks
                while time.monotonic() < deadline and any(_alive(p) for p in pids):
                    time.sleep(0.01)
            elif self.client is not None:
                with contextlib.suppress(Exception):
                    self.client.cancel(list(self._futures), force=True)
            if self.on_stop is not None:
                with contextlib.suppress(Exception):
                    self.on_stop()

    def _close(self, quick: bool = False) -> None:
        """Close the client and the embedded cluster (`quick`: its workers were stopped
        already; do not wait long for what is left)."""
        wait = 1 if quick else 5
        with signals_blocked(signal.SIGINT, signal.SIGTERM):
            client, cluster = self.client, self.cluster
            self.client = self.cluster = None
            if client is not None:
                with contextlib.suppress(BaseException):
                    client.close(timeout=wait)
            if cluster is not None:
                with contextlib.suppress(BaseException):
                    cluster.close(timeout=wait)
                if quick:  # not again at exit (distributed's atexit waits 10 s more)
                    cluster.shutdown_on_close = False

    # -- running -------------------------------------------------------------------
    _futures: Sequence[Any] = ()

    def run(self, fn: Callable[..., Any], tasks: Sequence[tuple],
            on_result: Callable[[int, Any], None],
            on_failure: Callable[[int, str], None] | None = None,
            what: Callable[[int], str] | None = None, *, pure: bool = True) -> None:
        """Run `fn(*tasks[i])` for every i; `on_result(i, result)` as each arrives (in the
        order they finish), `on_failure(i, reason)` for a task whose worker died RETRIES
        times or that raised (without `on_failure`: the exception propagates).

        `fn` must be a module-level function (workers import it by name). `what(i)` names
        a task on the progress bar. `pure`: a task's result depends only on its
        arguments (not for builds, which write files).
        """
        bar = Progress.make(self.progress, self.label, len(tasks))
        done = 0
        name = (what or (lambda i: ""))
        try:
            bar.update(0, name(0) if tasks else "")
            if self.client is None:
                for i, t in enumerate(tasks):
                    bar.update(done, name(i))
                    on_result(i, fn(*t))
                    done += 1
            else:
                done = self._run_dask(fn, tasks, on_result, on_failure, bar, name, pure)
            bar.update(len(tasks), "done")
        finally:
            bar.close()

    def _run_dask(self, fn, tasks, on_result, on_failure, bar, name, pure) -> int:
        from distributed import as_completed

        tag = uuid.uuid4().hex[:12]
        futs = [self.client.submit(W.run_task, fn, *t, key=f"linkfab-{self.label}-{tag}-{i}",
                                   pure=False)
                for i, t in enumerate(tasks)]
        index = {f.key: i for i, f in enumerate(futs)}
        self._futures = futs
        done = 0
        try:
            for f in as_completed(futs, loop=self.client.loop):
                i = index[f.key]
                try:
                    res = f.result()
                except Exception as e:
                    reason = CRASHED if type(e).__name__ == "KilledWorker" else (
                        f"{type(e).__name__}: {e}")
                    self.failed[i] = reason
                    if on_failure is None:
                        raise
                    on_failure(i, reason)
                else:
                    on_result(i, res)
                finally:
                    f.release()
                done += 1
                bar.update(done, name(i))
        finally:
            self._futures = ()
        return done


class _Held:
    """SIGINT and SIGTERM recorded, not delivered, in the block (main thread only; a
    plain block elsewhere); the first one recorded is raised at its end (KeyboardInterrupt
    or Terminated). `got` says whether one came."""

    def __enter__(self) -> _Held:  # noqa: PYI034
        import threading

        self.got: list[int] = []
        self.old: dict = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.old[sig] = signal.signal(sig, lambda n, f: self.got.append(n))
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        for sig, h in self.old.items():
            signal.signal(sig, h)
        if self.got and exc_type is None:
            from linkfab.errors import Terminated

            raise KeyboardInterrupt if self.got[0] == signal.SIGINT else Terminated()


@contextlib.contextmanager
def _stderr_to_devnull():
    """File descriptor 2 points at /dev/null for the block (processes started meanwhile
    keep it); this process's own stderr is back afterwards."""
    saved = os.dup(2)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


def _alive(pid: int) -> bool:
    """Whether process `pid` runs (a zombie does not)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        try:
            os.kill(pid, 0)
        except OSError:
            return False
        return True


def quiet_logs() -> None:
    """Dask's loggers say nothing below CRITICAL: a lost worker, a restart, a closing
    cluster are the engine's business, and the command line prints one line."""
    for name in ("distributed", "distributed.nanny", "distributed.scheduler",
                 "distributed.worker", "distributed.core", "distributed.comm",
                 "distributed.deploy", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)
