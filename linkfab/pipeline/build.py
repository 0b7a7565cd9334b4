"""The build pipeline: design → simulate → cycle check → layering → parts → layout →
interference check → files, written atomically; and batch builds of many designs.

`stages()` lists the stages in order. A build that fails a check (the cycle locks up,
no layering exists, parts collide) raises before anything is written; the files go to a
temporary folder beside the output folder that is renamed into place at the very end,
so a failed build never leaves a half-written folder.
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from linkfab.cycle import DEFAULT_MIN_MARGIN
from linkfab.design import Linkage, load
from linkfab.errors import (
    EXIT_TERMINATED,
    InterferenceError,
    LayeringError,
    LinkfabError,
    LockupError,
    MarginError,
    OutputError,
    Terminated,
    signals_deferred,
    stage,
)
from linkfab.pipeline import outdir

CHECK_ERRORS = (LockupError, MarginError, LayeringError, InterferenceError)  # the design fails a check


@dataclass(frozen=True)
class BuildOptions:
    """Options of `build` (and of `linkfab build`).

    Attributes:
        sheet: laser sheet (width, height) in mm, or "300x200".
        bed: printer bed (width, height) in mm, or "220x220".
        kerf: laser kerf in mm (None: the design's `kerf`).
        no_check: skip the 3D interference check.
        material: material of the flat parts (None: plywood for laser, PLA for fdm).
        progress: show a progress line on stderr (None: only when stderr is a terminal).
        min_margin: smallest 1 − |t| accepted over the cycle (see `cycle.check_cycle`).
    """

    sheet: Any = (300.0, 200.0)
    bed: Any = (220.0, 220.0)
    kerf: float | None = None
    no_check: bool = False
    material: str | None = None
    progress: bool | None = None
    min_margin: float = DEFAULT_MIN_MARGIN

    def validated(self) -> BuildOptions:
        from linkfab.fabrication.export import parse_size

        kerf = self.kerf
        if kerf is not None:
            if (
                isinstance(kerf, bool)
                or not isinstance(kerf, (int, float))
                or not math.isfinite(kerf)
                or kerf < 0
            ):
                raise LinkfabError(f"--kerf: expected a kerf >= 0 in mm, got {kerf!r}")
            kerf = float(kerf)
        mm = self.min_margin
        if isinstance(mm, bool) or not isinstance(mm, (int, float)) or not 0 <= mm < 1:
            raise LinkfabError(f"--min-margin: expected a number in [0, 1), got {mm!r}")
        return replace(
            self,
            sheet=parse_size(self.sheet, "--sheet"),
            bed=parse_size(self.bed, "--bed"),
            kerf=kerf,
        )


@dataclass(frozen=True, eq=False)
class BuildResult:
    """Everything a build made.

    Attributes:
        linkage: the design.
        motion: its simulated cycle.
        layering: the layer assignment.
        parts: the `parts.PartSet`.
        out_dir: the output folder.
        files: relative path -> sha256 of every file written except report.json
            (which lists them); empty before writing.
        report: the content of report.json.
        sheets: the laser sheets or print beds (`export.Sheet`).
        interference: the interference report, or None when not checked.
        timings: stage -> seconds.
    """

    linkage: Linkage
    motion: Any
    layering: Any
    parts: Any
    out_dir: Path
    files: dict = field(default_factory=dict)
    report: dict = field(default_factory=dict)
    sheets: tuple = ()
    interference: Any = None
    timings: dict = field(default_factory=dict)
    options: BuildOptions = field(default_factory=BuildOptions)


def build(linkage: Linkage | str | Path, out_dir: str | Path, **options: Any) -> BuildResult:
    """Verify a design and write all its fabrication files into `out_dir`.

    Args:
        linkage: a Linkage or the path of a design file.
        out_dir: output folder; created, or replaced if it holds an earlier build.
        **options: fields of `BuildOptions` (sheet, bed, kerf, no_check, material, progress).
    Returns:
        The BuildResult.
    Raises:
        LockupError: the cycle locks up. LayeringError: no layering exists.
        InterferenceError: parts collide (unless no_check).
        LinkfabError / DesignError: bad design, bad options, a part larger than the sheet,
            an output folder that is not an earlier build. Nothing is written then.
    """
    try:
        opts = BuildOptions(**options).validated()
    except TypeError as e:
        raise LinkfabError(f"build: {e}") from None
    out = Path(out_dir)
    outdir.check_replaceable(out)
    n = len(STAGES) - (1 if opts.no_check else 0)
    timer = _Timer(_Progress.make(opts.progress, f"build {_stem(linkage)}", n))
    try:
        with outdir.locked(out):
            outdir.check_replaceable(out)
            lk = timer("load", lambda: linkage if isinstance(linkage, Linkage) else load(linkage))
            res = stages(lk, out, opts, timer)
        return replace(res, timings=dict(timer.times))
    finally:
        timer.progress.close()


STAGES = (
    "load",
    "simulate",
    "cycle check",
    "layering",
    "cad import",
    "parts",
    "layout",
    "interference",
    "write",
)


def stages(lk: Linkage, out: Path, opts: BuildOptions, timer: _Timer) -> BuildResult:
    """The pipeline, in order; each stage is timed by `timer`. Nothing is written before
    the last stage, and that one writes into a folder renamed to `out` when complete."""
    from linkfab.motion import simulate
    from linkfab.parts import make_parts

    motion = timer("simulate", lambda: simulate(lk))  # LockupError at the first bad sample
    cycle = timer("cycle check", lambda: _cycle_check(lk, motion, opts))  # MarginError
    layering = timer("layering", lambda: _layering(lk, motion))  # LayeringError
    timer("cad import", _import_cad)  # build123d / OCCT load once: a few seconds
    ps = timer("parts", lambda: make_parts(lk, layering, material=opts.material))
    sheets = timer("layout", lambda: _layout(lk, ps, opts))  # a part larger than the sheet
    res = BuildResult(lk, motion, layering, ps, out, sheets=tuple(sheets), options=opts)
    if not opts.no_check:
        res = replace(res, interference=timer("interference", lambda: _interference(res)))
    return timer("write", lambda: _write(res, cycle, timer))


# -- stages -------------------------------------------------------------------------------


def _cycle_check(lk: Linkage, motion: Any, opts: BuildOptions) -> dict:
    from linkfab.cycle import check_cycle

    return check_cycle(lk, motion, min_margin=opts.min_margin)


def _import_cad() -> None:
    import build123d  # noqa: F401

    with signals_deferred():  # trimesh swallows BaseException around its optional imports
        import trimesh  # noqa: F401


def _layering(lk: Linkage, motion: Any) -> Any:
    from linkfab.layers import assign_layers

    lay = assign_layers(lk, motion)
    if getattr(lay, "feasible", True) is False:
        raise LayeringError(f"{lk.source}: no collision-free layering exists")
    return lay


def _layout(lk: Linkage, ps: Any, opts: BuildOptions) -> list:
    from linkfab.fabrication import export

    fab = lk.fabrication
    if fab.process == "laser":
        kerf = fab.kerf if opts.kerf is None else opts.kerf
        return export.nest(ps.flat, opts.sheet, grow=kerf / 2, what="sheet")
    return export.nest(ps.flat, opts.bed, grow=0.0, what="bed")


def _interference(res: BuildResult) -> Any:
    from linkfab.interference import check_interference

    rep = check_interference(res)
    if not rep.ok:
        cols = list(rep.collisions)
        pairs = list(dict.fromkeys((c.a, c.b) for c in cols))
        shown = "; ".join(next(c for c in cols if (c.a, c.b) == ab).text() for ab in pairs[:3])
        more = f" (and {len(pairs) - 3} more pairs)" if len(pairs) > 3 else ""
        err = InterferenceError(f"{res.linkage.source}: parts collide: {shown}{more}")
        err.report = rep  # type: ignore[attr-defined]
        raise err
    return rep


def _write(res: BuildResult, cycle: dict, timer: _Timer) -> BuildResult:
    """Write every file into a staging folder, then rename it to `res.out_dir`."""
    t0 = time.perf_counter()
    with outdir.Staging(res.out_dir) as tmp:
        rep = _write_all(res, cycle, tmp)
        timer.progress.close()
        times = {**timer.times, "write": time.perf_counter() - t0}
        rep["timings"] = {k: round(v, 4) for k, v in times.items()}
        (tmp / "report.json").write_text(json.dumps(rep, indent=1) + "\n", encoding="utf-8")
    files = {k: v["sha256"] for k, v in rep["files"].items()}
    return replace(res, files=files, report=rep)


def _write_all(res: BuildResult, cycle: dict, d: Path) -> dict:
    """Write every file of the build into folder `d`; returns the report (files hashed)."""
    from linkfab.fabrication import export

    lk, ps = res.linkage, res.parts
    (d / "parts").mkdir()
    (d / "pins").mkdir()
    part_files: dict[str, str] = {}
    meshes: dict[str, Any] = {}
    for p in ps:
        sub = "parts" if p.component is not None else "pins"
        with stage("write", f"{sub}/{p.name}.step"):
            flat = export.flat_solid(p)
            export.write_step(flat, d / sub / f"{p.name}.step")
        with stage("write", f"{sub}/{p.name}.stl"):
            export.write_stl(flat, d / sub / f"{p.name}.stl")
        part_files[p.name] = f"{sub}/{p.name}"
    with stage("write", "assembly.step"):
        asm = export.assembly(list(ps) + list(ps.fasteners()), lk, res.motion.positions[0],
                              lk.name)
        export.write_step(asm, d / "assembly.step")
    sheets_info = []
    if lk.fabrication.process == "laser":
        (d / "sheets").mkdir()
        for sh in res.sheets:
            labels = export.sheet_labels(sh, ps)
            with stage("write", f"sheets/sheet-{sh.index}.dxf"):
                export.write_dxf(sh, labels, d / "sheets" / f"sheet-{sh.index}.dxf")
            with stage("write", f"sheets/sheet-{sh.index}.svg"):
                export.write_svg(sh, labels, d / "sheets" / f"sheet-{sh.index}.svg")
            sheets_info.append(
                {
                    "file": f"sheets/sheet-{sh.index}",
                    "size": list(sh.size),
                    "parts": [pl.name for pl in sh.placements],
                }
            )
    else:
        import trimesh

        (d / "print").mkdir()
        for p in ps.flat:
            meshes[p.name] = trimesh.load(d / f"{part_files[p.name]}.stl", force="mesh")
        for sh in res.sheets:
            with stage("write", f"print/plate-{sh.index}.stl"):
                export.write_plate_stl(sh, meshes, d / "print" / f"plate-{sh.index}.stl")
            sheets_info.append(
                {
                    "file": f"print/plate-{sh.index}.stl",
                    "size": list(sh.size),
                    "parts": [pl.name for pl in sh.placements],
                }
            )
    (d / "bom.csv").write_text(export.bom_csv(ps), encoding="utf-8")
    rep = _report(res, cycle, part_files, sheets_info)
    rep["files"] = {
        str(f.relative_to(d)): {"sha256": outdir.sha256(f), "bytes": f.stat().st_size}
        for f in sorted(d.rglob("*"))
        if f.is_file()
    }
    return rep


def _report(res: BuildResult, cycle: dict, part_files: dict, sheets_info: list) -> dict:
    from linkfab import __version__
    from linkfab.versions import versions

    lk, lay, opts = res.linkage, res.layering, res.options
    fab = asdict(lk.fabrication)
    kerf = lk.fabrication.kerf if opts.kerf is None else opts.kerf
    parts = []
    for p in res.parts:
        parts.append(
            {
                "name": p.name,
                "kind": p.kind,
                "component": p.component,
                "joint": p.joint,
                "layer": p.layer,
                "layers": list(p.layers),
                "z": [round(v, 6) for v in p.z],
                "quantity": p.quantity,
                "material": p.material,
                "thickness": p.thickness,
                "length": None if p.length is None else round(p.length, 6),
                "volume_mm3": round(p.volume, 4),
                "files": [f"{part_files[p.name]}.step", f"{part_files[p.name]}.stl"],
                "description": p.description,
            }
        )
    inter = res.interference
    return {
        "linkfab": __version__,
        "versions": versions(),
        "design": {
            "name": lk.name,
            "source": lk.source,
            "sha256": lk.source_sha256,
            "joints": len(lk.joint_names),
            "components": len(lk.components),
        },
        "settings": {
            **fab,
            "kerf": kerf if lk.fabrication.process == "laser" else None,
            "hole_diameter": lk.fabrication.hole_diameter,
            "sheet": list(opts.sheet),
            "bed": list(opts.bed),
            "interference_check": not opts.no_check,
            "material": res.parts[0].material,
        },
        "cycle": cycle,
        "layering": {
            "count": int(lay.count),
            "optimal": bool(lay.optimal),
            "directions_optimal": bool(lay.directions_optimal),
            "span_optimal": bool(lay.span_optimal),
            "proof": lay.proof,
            "layer": {c: int(v) for c, v in lay.layer.items()},
            "pins": {j: [int(a), int(b)] for j, (a, b) in dict(getattr(lay, "pins", {})).items()},
            "hardware_layers": {j: {"below": int(a), "above": int(b)}
                                for j, (a, b) in dict(getattr(lay, "keepout", {})).items()},
            "heads_down": sorted(getattr(lay, "heads_down", ())),
            "z": {p.component: list(p.z) for p in res.parts.components},
        },
        "parts": parts,
        "layout": sheets_info,
        "interference": (
            inter.to_dict()
            if inter is not None and hasattr(inter, "to_dict")
            else {"checked": False, "reason": "--no-check"}
        ),
    }


# -- timing and progress ------------------------------------------------------------------


class _Progress:
    """A one-line progress bar on stderr (only when enabled, e.g. stderr is a terminal)."""

    def __init__(self, label: str, total: int, enabled: bool):
        self.label, self.total, self.enabled, self.done, self.shown = (
            label,
            total,
            enabled,
            0,
            False,
        )

    @staticmethod
    def make(flag: bool | None, label: str, total: int) -> _Progress:
        enabled = sys.stderr.isatty() if flag is None else bool(flag)
        return _Progress(label, total, enabled)

    def update(self, done: int, what: str = "") -> None:
        self.done = done
        if not self.enabled:
            return
        width = 24
        k = int(width * min(done, self.total) / max(1, self.total))
        line = f"\r{self.label} [{'#' * k}{'.' * (width - k)}] {done}/{self.total} {what}"
        sys.stderr.write(line[:110].ljust(110))
        sys.stderr.flush()
        self.shown = True

    def close(self) -> None:
        if self.enabled and self.shown:
            sys.stderr.write("\r" + " " * 110 + "\r")
            sys.stderr.flush()
            self.shown = False


class _Timer:
    """Runs stages, records their wall time, advances the progress bar."""

    def __init__(self, progress: _Progress):
        self.progress = progress
        self.times: dict[str, float] = {}

    def __call__(self, name: str, fn: Callable[[], Any]) -> Any:
        self.progress.update(len(self.times), name)
        t0 = time.perf_counter()
        try:
            with stage(name):
                return fn()
        finally:
            self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - t0
            self.progress.update(len(self.times), name)


def timings_text(timings: dict[str, float]) -> str:
    """Stage times as aligned lines, with the total."""
    w = max([len(k) for k in timings] + [5])
    lines = [f"  {k:<{w}}  {v:7.3f} s" for k, v in timings.items()]
    lines.append(f"  {'total':<{w}}  {sum(timings.values()):7.3f} s")
    return "\n".join(lines)


def _stem(linkage: Any) -> str:
    return Path(linkage).stem if not isinstance(linkage, Linkage) else Path(linkage.source).stem


# -- batch --------------------------------------------------------------------------------


@dataclass(frozen=True)
class BatchItem:
    """The outcome of one design of a batch.

    Attributes:
        design: the design file.
        out_dir: its output folder (out/<design-file-stem>).
        status: "ok" or "failed".
        layers: layer count (None if the build stopped before layering).
        parts: number of parts (None if it stopped before).
        seconds: wall time of this design.
        reason: why it failed ("" when ok).
        timings: stage -> seconds.
    """

    design: str
    out_dir: str
    status: str
    layers: int | None = None
    parts: int | None = None
    seconds: float = 0.0
    reason: str = ""
    timings: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def build_many(
    paths: Iterable[str | Path], out_dir: str | Path, jobs: int = 1, **options: Any
) -> list[BatchItem]:
    """Build many designs, each into out_dir/<design-file-stem>/, `jobs` at a time.

    A design that fails (check, bad file, anything) never stops the others; it is
    reported by name in its BatchItem. Items come back in the order of `paths`. With
    jobs > 1 the designs build in worker processes started by "spawn", so a script that
    calls this must guard its entry point with ``if __name__ == "__main__":``.

    Raises:
        LinkfabError: bad options, jobs < 1, or two designs with the same file stem
            (nothing is built then).
    """
    paths = [Path(p) for p in paths]
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise LinkfabError(f"--jobs: expected a positive integer, got {jobs!r}")
    progress_flag = options.pop("progress", None)
    try:
        opts = BuildOptions(**options).validated()
    except TypeError as e:
        raise LinkfabError(f"build_many: {e}") from None
    seen: dict[str, Path] = {}
    for p in paths:
        outdir.check_stem(p.stem, p)
        if p.stem in seen:
            raise LinkfabError(
                f"designs {seen[p.stem]} and {p} would both build into "
                f"{Path(out_dir) / p.stem}; rename one"
            )
        seen[p.stem] = p
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise LinkfabError(f"output {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    kw = {f.name: getattr(opts, f.name) for f in fields(BuildOptions)}
    kw["progress"] = False
    tasks = [(str(p), str(out / p.stem), kw) for p in paths]
    bar = _Progress.make(progress_flag, "build", len(tasks))
    results: list[BatchItem | None] = [None] * len(tasks)
    try:
        bar.update(0, paths[0].stem if paths else "")
        if jobs == 1 or len(tasks) <= 1:
            for i, t in enumerate(tasks):
                bar.update(sum(r is not None for r in results), Path(t[0]).stem)
                results[i] = _batch_one(*t)
        else:
            _run_parallel(tasks, jobs, results, bar)
        bar.update(len(tasks), "done")
    finally:
        bar.close()
    items = [r for r in results if r is not None]
    write_batch_log(items, out)
    return items


def _run_parallel(tasks: list, jobs: int, results: list, bar: _Progress) -> None:
    """Build `tasks` in `jobs` worker processes (see `_worker_init`). A worker that dies
    breaks the pool: its design and every one not finished are built again, each alone.
    Ctrl-C or SIGTERM (or any exception) stops every worker before it propagates."""
    import multiprocessing as mp
    from concurrent.futures import as_completed

    ctx = mp.get_context("spawn")
    outs = [t[1] for t in tasks]
    retry = []
    with _worker_pool(min(jobs, len(tasks)), ctx, outs) as pool:
        with _sigint_blocked():  # the workers start here: see _sigint_blocked
            futs = {pool.submit(_batch_worker, *t): i for i, t in enumerate(tasks)}
        for f in as_completed(futs):
            i = futs[f]
            try:
                results[i] = f.result()
            except BrokenProcessPool:
                retry.append(i)
            except Exception as e:  # noqa: BLE001  # pragma: no cover - _batch_one catches all
                results[i] = _failed(tasks[i], f"internal error: {type(e).__name__}: {e}", 0.0)
            bar.update(sum(r is not None for r in results), Path(tasks[i][0]).stem)
    for i in sorted(retry):  # a worker died (e.g. a crash in the CAD kernel): each alone, once more
        with _worker_pool(1, ctx, [tasks[i][1]]) as pool:
            with _sigint_blocked():
                fut = pool.submit(_batch_worker, *tasks[i])
            try:
                results[i] = fut.result()
            except BrokenProcessPool:
                results[i] = _failed(tasks[i], "the build process crashed", 0.0)
        bar.update(sum(r is not None for r in results), Path(tasks[i][0]).stem)


STOP_GRACE = 5.0  # seconds a stopped worker gets to remove its staging folder before SIGKILL


@contextlib.contextmanager
def _worker_pool(n: int, ctx: Any, outs: Sequence[str]) -> Iterator[ProcessPoolExecutor]:
    """A pool of `n` batch workers building into the folders `outs`. Leaving the block
    normally waits for the workers; leaving it by an exception (KeyboardInterrupt,
    Terminated, …) stops them first (`_stop_workers`)."""
    import os

    pool = ProcessPoolExecutor(
        max_workers=n, mp_context=ctx, initializer=_worker_init, initargs=(os.getpid(),)
    )
    try:
        yield pool
        pool.shutdown(wait=True)
    except BaseException:
        _stop_workers(pool, outs)
        raise


def _stop_workers(pool: ProcessPoolExecutor, outs: Sequence[str]) -> None:
    """Cancel the designs not started and end every worker of `pool`: SIGTERM (a worker in
    a build removes its staging folder, then exits), SIGKILL after STOP_GRACE seconds.
    Then remove what a worker could not: the staging folders of `outs`, under their locks
    (`outdir.locked`). Ctrl-C and SIGTERM are held meanwhile: a second Ctrl-C cannot leave
    workers behind."""
    import signal

    with _signals_blocked(signal.SIGINT, signal.SIGTERM):
        procs = list((getattr(pool, "_processes", None) or {}).values())
        manager = getattr(pool, "_executor_manager_thread", None)
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            with contextlib.suppress(Exception):
                p.terminate()
        deadline = time.monotonic() + STOP_GRACE
        for p in procs:
            with contextlib.suppress(Exception):
                p.join(max(0.0, deadline - time.monotonic()))
        for p in procs:
            with contextlib.suppress(Exception):
                if p.is_alive():
                    p.kill()
                    p.join(2.0)
        if manager is not None:
            with contextlib.suppress(Exception):
                manager.join(2.0)
        for o in outs:
            with contextlib.suppress(Exception), outdir.locked(Path(o)):
                pass  # OutputError: another build holds it (not ours to clean)


@contextlib.contextmanager
def _signals_blocked(*sigs: int) -> Iterator[None]:
    """Block signals `sigs` in this thread for the block (delivered after it). Processes
    and threads started meanwhile inherit the mask."""
    import signal

    old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _sigint_blocked() -> contextlib.AbstractContextManager:
    """Block SIGINT while workers are spawned: they start with it blocked, so a Ctrl-C
    cannot interrupt their start-up with a traceback before `_worker_init` ignores it. The
    parent gets a Ctrl-C of that moment right after."""
    import signal

    return _signals_blocked(signal.SIGINT)


# -- inside a batch worker process --

_WORKER = {"busy": False, "stopping": False, "raised": 0.0}  # state of this worker process
PARENT_POLL = 0.2  # seconds between a worker's checks that its parent is alive
RERAISE = 1.0  # seconds after which a Terminated that did not stop the build is raised again


def _worker_init(parent: int) -> None:
    """Initializer of a batch worker (`parent`: the pid of the process running the batch).

    - Ctrl-C is the parent's business: the worker ignores SIGINT (a terminal sends it to
      the whole process group) and is stopped by the parent.
    - SIGTERM stops it: in a build it raises Terminated, so the build's staging folder is
      removed (`outdir.Staging`), then the worker exits; idle, it exits at once.
    - It dies with its parent, even a SIGKILLed one: PR_SET_PDEATHSIG (Linux) sends it
      SIGTERM, and a thread checks every PARENT_POLL seconds that the parent is there.
    """
    import os
    import signal
    import threading

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # discards a Ctrl-C held since the start
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    signal.signal(signal.SIGTERM, _worker_sigterm)
    sys.unraisablehook = _worker_unraisable
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            import ctypes

            PR_SET_PDEATHSIG = 1
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != parent:  # the parent died before this point
        os._exit(EXIT_TERMINATED)
    threading.Thread(
        target=_watch_parent, args=(parent,), name="linkfab-parent-watch", daemon=True
    ).start()


def _watch_parent(parent: int) -> None:
    """Stop this worker (SIGTERM to itself) once its parent is gone, and force the exit if
    the build does not stop within STOP_GRACE seconds (e.g. busy in the CAD kernel).

    A Terminated can be lost: Python drops an exception raised in a weakref callback or a
    __del__, and trimesh catches BaseException around its optional imports. While the
    build still runs RERAISE seconds after one, this sends SIGTERM again."""
    import os
    import signal

    deadline = None
    while True:
        time.sleep(PARENT_POLL)
        w = _WORKER
        if w["stopping"] and w["busy"] and time.monotonic() - w["raised"] > RERAISE:
            w["stopping"] = False
            os.kill(os.getpid(), signal.SIGTERM)
        if deadline is None and os.getppid() != parent:
            os.kill(os.getpid(), signal.SIGTERM)
            deadline = time.monotonic() + STOP_GRACE
        if deadline is not None and time.monotonic() > deadline:
            os._exit(EXIT_TERMINATED)


def _worker_sigterm(signum: int, frame: Any) -> None:
    """SIGTERM in a batch worker: raise Terminated in a build (it cleans up and lets
    `_batch_worker` end the process), exit at once when idle. Another SIGTERM during the
    clean-up does not interrupt it."""
    import os

    if _WORKER["stopping"]:
        return
    _WORKER["stopping"] = True
    if _WORKER["busy"]:
        _WORKER["raised"] = time.monotonic()
        raise Terminated()
    os._exit(EXIT_TERMINATED)


def _worker_unraisable(u: Any) -> None:
    """sys.unraisablehook of a worker: our Terminated, dropped by Python because it was
    raised in a weakref callback or a __del__, is not printed but raised again soon (by
    `_watch_parent`); anything else goes to the default hook."""
    if isinstance(u.exc_value, KeyboardInterrupt) and _WORKER["busy"]:
        _WORKER["raised"] = float("-inf")
        return
    sys.__unraisablehook__(u)


def _batch_worker(design: str, out_dir: str, kw: dict) -> BatchItem:
    """`_batch_one` in a worker process; a stopped build (Terminated) ends the process once
    its staging folder is removed, instead of going back to the pool with a traceback."""
    import os

    try:
        try:
            _WORKER["busy"] = True
            if _WORKER["stopping"]:
                raise Terminated()
            return _batch_one(design, out_dir, kw)
        finally:
            _WORKER["busy"] = False
    except KeyboardInterrupt:
        os._exit(EXIT_TERMINATED)


def _batch_one(design: str, out_dir: str, kw: dict) -> BatchItem:
    """Build one design of a batch; never raises (the failure goes into the item)."""
    t0 = time.perf_counter()
    try:
        res = build(design, out_dir, **kw)
    except CHECK_ERRORS as e:
        return _failed((design, out_dir), f"refused: {e}", time.perf_counter() - t0)
    except OutputError as e:  # the folder is not ours to clear: leave it as it is
        return _failed((design, out_dir), f"error: {e}", time.perf_counter() - t0, remove=False)
    except LinkfabError as e:
        return _failed((design, out_dir), f"error: {e}", time.perf_counter() - t0)
    except Exception as e:  # noqa: BLE001 - an internal error must not stop the batch
        return _failed(
            (design, out_dir), f"internal error: {type(e).__name__}: {e}", time.perf_counter() - t0
        )
    return BatchItem(
        design,
        out_dir,
        "ok",
        int(res.layering.count),
        len(res.parts),
        time.perf_counter() - t0,
        "",
        dict(res.timings),
    )


def _failed(task: Sequence, reason: str, seconds: float, *, remove: bool = True) -> BatchItem:
    """The item of a design that failed. Unless the failure is its output folder itself,
    the files of its earlier build there are removed (never leave an outdated build
    looking current), but only those that build wrote and nobody changed since."""
    note = outdir.remove_earlier_build(Path(task[1])) if remove else ""
    if note:
        reason += f" ({note})"
    return BatchItem(
        str(task[0]), str(task[1]), "failed", None, None, seconds, " ".join(reason.split())
    )


REASON_WIDTH = 72  # characters of a failure's reason in the summary table


def _short_reason(reason: str) -> str:
    """The first clause of a reason, on one line, at most REASON_WIDTH characters."""
    text = " ".join(reason.split())
    return text if len(text) <= REASON_WIDTH else text[: REASON_WIDTH - 1] + "…"


def failure_details(items: Sequence[BatchItem]) -> str:
    """The whole reason of every failed design, one paragraph each (after the table)."""
    return "\n".join(f"{it.design}: {it.reason}" for it in items if not it.ok)


def write_batch_log(items: Sequence[BatchItem], out_dir: str | Path) -> Path:
    """OUT/batch.log: the summary table, then each failure's whole reason."""
    from linkfab.cli.main import write_text_atomic

    path = Path(out_dir) / "batch.log"
    details = failure_details(items)
    write_text_atomic(path, summary_table(items) + ("\n\n" + details if details else "") + "\n")
    return path


def summary_table(items: Sequence[BatchItem]) -> str:
    """The batch summary: design, status, layers, parts, time, reason."""
    head = ("design", "status", "layers", "parts", "time", "reason")
    rows = [
        (
            Path(it.design).name,
            it.status,
            "-" if it.layers is None else str(it.layers),
            "-" if it.parts is None else str(it.parts),
            f"{it.seconds:.1f} s",
            _short_reason(it.reason),
        )
        for it in items
    ]
    w = [max(len(r[k]) for r in rows + [head]) for k in range(5)]
    fmt = lambda r: "  ".join(r[k].ljust(w[k]) for k in range(5)) + "  " + r[5]
    lines = [fmt(head).rstrip(), fmt(tuple("-" * n for n in w) + ("-" * 6,)).rstrip()]
    lines += [fmt(r).rstrip() for r in rows]
    ok = sum(it.ok for it in items)
    lines.append(f"{ok} of {len(items)} designs built")
    return "\n".join(lines)


__all__ = [
    "BatchItem",
    "BuildOptions",
    "BuildResult",
    "build",
    "build_many",
    "stages",
    "summary_table",
    "timings_text",
]
