"""Batch builds (`linkfab build A B … --jobs N`, on the engine's embedded Dask
LocalCluster) and signals: the worker processes die with their parent (even a SIGKILLed
one), Ctrl-C and SIGTERM stop the batch at once with the one-line message of a single
build and no traceback, leave no worker and no staging folder; a crashed worker's design
is built again (Dask's retry), one that always crashes is reported."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import psutil
import pytest

import linkfab.pipeline.batch as B
from linkfab.errors import Terminated

ROOT = Path(__file__).resolve().parents[1]
FOURBAR = ROOT / "tests" / "fixtures" / "build-fourbar.toml"
LINKFAB = [sys.executable, "-m", "linkfab.cli"]
N_DESIGNS = 6  # ~1 s each in a warm worker, the first of each worker a few s (CAD import)


def _designs(tmp_path: Path, n: int = N_DESIGNS) -> list[str]:
    d = tmp_path / "designs"
    d.mkdir()
    for k in range(n):
        (d / f"leg{k}.toml").write_text(FOURBAR.read_text())
    return [str(d / f"leg{k}.toml") for k in range(n)]


def _start(tmp_path: Path, jobs: int = 2) -> tuple[subprocess.Popen, Path, Path]:
    """A batch in its own session (its own process group); stderr to a file, since the
    workers inherit it (a pipe would stay open as long as any of them lives)."""
    out, err = tmp_path / "out", tmp_path / "stderr.txt"
    with open(err, "w") as f:
        p = subprocess.Popen(
            [
                *LINKFAB,
                "build",
                *_designs(tmp_path),
                "-o",
                str(out),
                "--no-check",
                "--jobs",
                str(jobs),
            ],
            stdout=subprocess.DEVNULL,
            stderr=f,
            start_new_session=True,
        )
    return p, out, err


def _workers(p: subprocess.Popen) -> list[psutil.Process]:
    """The batch's worker processes (and multiprocessing's resource tracker)."""
    try:
        kids = psutil.Process(p.pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    found = []
    for k in kids:
        try:
            if "multiprocessing" in " ".join(k.cmdline()):
                found.append(k)
        except psutil.Error:
            pass
    return found


def _wait_for(cond, timeout: float, what: str):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = cond()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def _spawned(p: subprocess.Popen, n: int) -> list[psutil.Process]:
    def enough():
        ws = _workers(p)
        return ws if sum("spawn_main" in " ".join(w.cmdline()) for w in ws) >= n else None

    return _wait_for(enough, 60, f"{n} workers")


def _staging(out: Path) -> list[Path]:
    return (
        [q for q in out.iterdir() if q.name.startswith(".") and ".tmp-" in q.name]
        if out.is_dir()
        else []
    )


def _locks(out: Path) -> list[Path]:
    return [q for q in out.iterdir() if q.name.endswith(".lock")] if out.is_dir() else []


def _wait(p: subprocess.Popen, moment: str, out: Path, jobs: int = 2) -> list[psutil.Process]:
    """Wait for `moment`: "starting" (the workers exist and import their modules: a
    KeyboardInterrupt there is a traceback), "building" (a design's build has begun: it
    holds the lock of its output folder) or "writing" (a worker writes a design's files
    into its staging folder); returns the workers."""
    ws = _spawned(p, jobs) if jobs > 1 else []
    if moment == "starting":
        time.sleep(0.3)
    if moment == "building":
        _wait_for(lambda: _locks(out), 60, "a build to start")
    if moment == "writing":
        _wait_for(lambda: _staging(out), 60, "a staging folder")
    return (_workers(p) or ws) if jobs > 1 else []


def _alive(procs: list[psutil.Process]) -> list[int]:
    left = []
    for w in procs:
        try:
            if w.is_running() and w.status() != psutil.STATUS_ZOMBIE:
                left.append(w.pid)
        except psutil.NoSuchProcess:
            pass
    return left


def _reap(procs: list[psutil.Process]) -> None:
    """Kill what a failed test left behind (by pid: only the processes it started)."""
    for w in procs:
        try:
            w.kill()
        except psutil.Error:
            pass


def _built(out: Path) -> list[str]:
    return sorted(q.name for q in out.iterdir() if (q / "report.json").is_file())


@pytest.mark.parametrize("moment", ["starting", "writing"])
def test_the_workers_die_with_a_killed_parent(tmp_path, moment):
    p, out, _ = _start(tmp_path)
    ws = []
    try:
        ws = _wait(p, moment, out)
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=10)
        t_end = time.monotonic() + 8
        while _alive(ws) and time.monotonic() < t_end:
            time.sleep(0.05)
        assert not _alive(ws), "workers outlived their SIGKILLed parent"
        # a worker stopped in a build removes its staging folder (SIGTERM, not SIGKILL)
        assert not _staging(out)
    finally:
        _reap([*ws, psutil.Process(p.pid)] if p.poll() is None else ws)


@pytest.mark.parametrize(
    ("sig", "target", "moment"),
    [
        pytest.param(signal.SIGINT, "group", "starting", id="ctrl-c-starting"),  # a terminal
        pytest.param(signal.SIGINT, "group", "writing", id="ctrl-c-writing"),  # signals all
        pytest.param(signal.SIGINT, "parent", "starting", id="sigint-parent-starting"),
        pytest.param(signal.SIGINT, "parent", "writing", id="sigint-parent-writing"),
        pytest.param(signal.SIGTERM, "group", "building", id="sigterm-group-building"),
    ],
)
def test_ctrl_c_stops_the_batch_with_one_line(tmp_path, sig, target, moment):
    p, out, err = _start(tmp_path)
    ws = []
    try:
        ws = _wait(p, moment, out)
        before = _built(out)
        if target == "group":
            os.killpg(p.pid, sig)
        else:
            p.send_signal(sig)
        # (a guard against a hang, not a timing: the stop is bounded by the designs
        # built after the signal, asserted below)
        rc = p.wait(timeout=60)
        _wait_for(lambda: not _alive(ws), 10, "the workers to end")
        text = err.read_text()
        if sig == signal.SIGINT:
            assert (rc, text) == (130, "linkfab: interrupted\n")
        else:
            assert (rc, text) == (143, "linkfab: terminated\n")
        assert not _alive(ws)
        assert out.is_dir() and not _staging(out)
        assert not [q.name for q in out.iterdir() if q.name.startswith(".")]  # locks too
        built = _built(out)  # at most the designs being written may still have finished
        assert len(built) <= len(before) + 2, f"the batch went on after the signal: {built}"
        assert sorted(q.name for q in out.iterdir()) == built  # nothing half-written
    finally:
        _reap([*ws, psutil.Process(p.pid)] if p.poll() is None else ws)


def test_ctrl_c_in_a_serial_batch(tmp_path):
    p, out, err = _start(tmp_path, jobs=1)
    try:
        _wait(p, "writing", out, jobs=1)  # (not in the CAD import: see the report)
        before = _built(out)
        os.killpg(p.pid, signal.SIGINT)
        rc = p.wait(timeout=60)
        text = err.read_text()
        assert (rc, text) == (130, "linkfab: interrupted\n"), text
        assert not [q.name for q in out.iterdir() if q.name.startswith(".")]
        assert len(_built(out)) <= len(before) + 1
    finally:
        if p.poll() is None:
            p.kill()


# -- a build that crashes its worker: `build_many(build_one=_crashy)` ---------------------


def _crashy(design: str, out_dir: str, kw: dict) -> B.BatchItem:
    """Crash (like a segfault in the CAD kernel) for `crash-*` designs: `crash-once` only
    the first time, `crash-always` every time; build nothing for the others."""
    stem = Path(design).stem
    marker = Path(out_dir).with_name(f"{stem}.crashed")
    if stem == "crash-always" or (stem == "crash-once" and not marker.exists()):
        marker.touch()
        os._exit(70)
    time.sleep(0.3)
    return B.BatchItem(design, out_dir, "ok", 1, 1, 0.3, "")


def test_a_crashed_worker_designs_are_built_again_each_alone(tmp_path):
    names = ["a", "crash-once", "b", "crash-always", "c"]
    paths = [tmp_path / f"{n}.toml" for n in names]
    for q in paths:
        q.write_text(FOURBAR.read_text())
    items = B.build_many(paths, tmp_path / "out", jobs=2, no_check=True, progress=False,
                         build_one=_crashy)  # pickled by name: the workers import it
    assert [Path(it.design).stem for it in items] == names
    assert [it.status for it in items] == ["ok", "ok", "ok", "failed", "ok"]
    assert items[3].reason == "the build process crashed"
    assert (tmp_path / "out" / "crash-once.crashed").exists()
    assert "the build process crashed" in (tmp_path / "out" / "batch.log").read_text()


def test_a_dropped_terminated_is_raised_again_not_printed(capsys):
    """In a worker, a Terminated that Python drops (raised in a weakref callback) is not
    printed ("Exception ignored in …") but marked to be raised again."""
    state = B.WorkerState(busy=True, stopping=True, raised=1e300)
    state.unraisable(
        SimpleNamespace(
            exc_value=Terminated(),
            exc_type=Terminated,
            exc_traceback=None,
            err_msg=None,
            object=None,
        )
    )
    assert state.raised == float("-inf")
    assert capsys.readouterr().err == ""


def test_ctrl_c_while_a_finished_build_exits(tmp_path):
    """A Ctrl-C after the build has finished (its output is printed) must not kill the
    process by SIGINT without a message: the build is complete, the exit is 0."""
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "linkfab_entry",
            "build",
            str(FOURBAR),
            "-o",
            str(tmp_path / "b"),
            "--no-check",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        cwd=ROOT,
        env={k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"},
    )
    first = p.stdout.readline()  # a buffered pipe: flushed once main() has returned
    assert first.startswith("built ")
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert (p.returncode, err) == (0, "")
