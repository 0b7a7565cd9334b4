"""`build`: verify a design (`stages.verify`) and write all its fabrication files into
one folder, atomically (`outdir`): STEP/STL of every part, the assembly, laser sheets or
print plates, the BOM, report.html (`present.report_html`), preview.png
(`present.preview`) and report.json."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from linkfab.checks.interference import InterferenceReport
from linkfab.errors import LinkfabError, stage
from linkfab.fabrication import export, print_in_place, threemf
from linkfab.fabrication.export import Sheet
from linkfab.fabrication.parts import PartSet
from linkfab.kinematics.motion import Motion
from linkfab.layering.assign import Layering
from linkfab.model.design import Linkage, load
from linkfab.pipeline import outdir
from linkfab.pipeline.progress import Progress, Timer
from linkfab.pipeline.report import report_dict
from linkfab.pipeline.stages import STAGES, BuildOptions, Verified, verify
from linkfab.present import preview, report_html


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
    motion: Motion
    layering: Layering
    parts: PartSet
    out_dir: Path
    files: dict = field(default_factory=dict)
    report: dict = field(default_factory=dict)
    sheets: tuple[Sheet, ...] = ()
    interference: InterferenceReport | None = None
    timings: dict = field(default_factory=dict)
    options: BuildOptions = field(default_factory=BuildOptions)
    verified: Verified | None = None

    @staticmethod
    def of(v: Verified, out_dir: Path) -> BuildResult:
        """The result of writing Verified `v` into `out_dir` (before the files exist)."""
        return BuildResult(v.linkage, v.motion, v.layering, v.parts, out_dir, sheets=v.sheets,
                           interference=v.interference, options=v.options, verified=v)


def build(linkage: Linkage | str | Path | Verified, out_dir: str | Path, **options: Any,
          ) -> BuildResult:
    """Verify a design and write all its fabrication files into `out_dir`.

    Args:
        linkage: a Linkage or the path of a design file; or what `verify` returned, to
            write it without verifying again (its options are the build's then).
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
    if isinstance(linkage, Verified) and set(options) - {"progress"}:
        raise LinkfabError("build: a verified design is written with the options it was "
                           f"verified with; got {', '.join(sorted(options))}")
    try:
        opts = BuildOptions(**options).validated()
    except TypeError as e:
        raise LinkfabError(f"build: {e}") from None
    if isinstance(linkage, Verified):
        opts = replace(linkage.options, progress=opts.progress)
    out = Path(out_dir)
    outdir.check_replaceable(out)
    n = len(STAGES) - (1 if opts.no_check else 0)
    timer = Timer(Progress.make(opts.progress, f"build {_stem(linkage)}", n))
    try:
        with outdir.locked(out):
            outdir.check_replaceable(out)
            if isinstance(linkage, Verified):
                ver = linkage
            else:
                lk = timer("load", lambda: linkage if isinstance(linkage, Linkage)
                           else load(linkage))
                ver = verify(lk, opts, timer)
            res = BuildResult.of(ver, out)
            res = timer("write", lambda: _write(res, timer))
        return replace(res, timings=dict(timer.times))
    finally:
        timer.progress.close()


def _write(res: BuildResult, timer: Timer) -> BuildResult:
    """Write every file into a staging folder, then rename it to `res.out_dir`."""
    t0 = time.perf_counter()
    with outdir.Staging(res.out_dir) as tmp:
        rep = _write_all(res, tmp)
        timer.progress.close()
        times = {**timer.times, "write": time.perf_counter() - t0}
        rep["timings"] = {k: round(v, 4) for k, v in times.items()}
        (tmp / "report.json").write_text(json.dumps(rep, indent=1) + "\n", encoding="utf-8")
    files = {k: v["sha256"] for k, v in rep["files"].items()}
    return replace(res, files=files, report=rep)


def _write_all(res: BuildResult, d: Path) -> dict:
    """Write every file of the build into folder `d`; returns the report (files hashed)."""
    lk, ps = res.linkage, res.parts
    if print_in_place.printed(ps):
        print_in_place.check_bed(ps, res.options.bed)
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
    import trimesh

    for p in ps.flat:  # the flat parts as written, for the 3MF files and the print plates
        meshes[p.name] = trimesh.load(d / f"{part_files[p.name]}.stl", force="mesh")
    with stage("write", "parts.3mf"):
        threemf.write_3mf(threemf.in_a_row(meshes), d / "parts.3mf", title=lk.name)
    pip = {}
    if print_in_place.printed(ps):  # the bodies as they print: one object each, assembled
        with stage("write", "print-in-place.3mf"):
            pip = print_in_place.body_meshes(ps)
            threemf.write_3mf(pip, d / "print-in-place.3mf", title=f"{lk.name}, in place")
    sheets_info = []
    if lk.fabrication.process == "laser":
        (d / "sheets").mkdir()
        for sh in res.sheets:
            labels = export.sheet_labels(sh, ps)
            with stage("write", f"sheets/sheet-{sh.index}.dxf"):
                export.write_dxf(sh, labels, d / "sheets" / f"sheet-{sh.index}.dxf")
            with stage("write", f"sheets/sheet-{sh.index}.svg"):
                export.write_svg(sh, labels, d / "sheets" / f"sheet-{sh.index}.svg")
            sheets_info.append(_sheet_info(sh, f"sheets/sheet-{sh.index}"))
    else:
        (d / "print").mkdir()
        if pip:
            with stage("write", "print/print-in-place.stl"):
                trimesh.util.concatenate(list(pip.values())).export(
                    str(d / "print" / "print-in-place.stl"))
        for sh in res.sheets:
            with stage("write", f"print/plate-{sh.index}.stl"):
                export.write_plate_stl(sh, meshes, d / "print" / f"plate-{sh.index}.stl")
            with stage("write", f"print/plate-{sh.index}.3mf"):
                threemf.write_3mf(threemf.on_sheet(meshes, sh),
                                  d / "print" / f"plate-{sh.index}.3mf",
                                  title=f"{lk.name}, plate {sh.index}")
            sheets_info.append(_sheet_info(sh, f"print/plate-{sh.index}.stl"))
    bom = list(ps) + list(ps.mount_screws())  # (the frames' mounting screws and tubes too)
    (d / "bom.csv").write_text(export.bom_csv(bom), encoding="utf-8")
    rep = report_dict(res.verified, part_files, sheets_info)
    if pip:
        rep["print_in_place"] = print_in_place.clearances(ps, res.interference)
    with stage("write", "report.html"):
        sc = report_html.build_scene(res)
        page = report_html.build_page(res, rep, d, sc)
        (d / "report.html").write_text(page, encoding="utf-8")
    with stage("write", "preview.png"):
        preview.write_preview(sc, rep["layering"], d / "preview.png", ps.fasteners(),
                              ps.spacers)
    rep["files"] = {
        str(f.relative_to(d)): {"sha256": outdir.sha256(f), "bytes": f.stat().st_size}
        for f in sorted(d.rglob("*"))
        if f.is_file()
    }
    return rep


def _sheet_info(sh: Sheet, file: str) -> dict:
    """report.json's entry of one sheet or print plate."""
    return {"file": file, "size": list(sh.size), "parts": [pl.name for pl in sh.placements]}


def _stem(linkage: Linkage | str | Path | Verified) -> str:
    if isinstance(linkage, Verified):
        linkage = linkage.linkage
    return Path(linkage.source if isinstance(linkage, Linkage) else linkage).stem
