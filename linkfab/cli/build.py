"""`linkfab build DESIGN... -o DIR`: verify designs and write their fabrication files.

One design builds into DIR itself; several build into DIR/<design-file-stem>/ each, with
a summary table. Exit 0 when everything was built, 1 when a design failed a check (or,
for several designs, failed at all), 2 for bad input (options, design file, output).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from linkfab.errors import EXIT_FAIL, EXIT_OK, CheckError, LinkfabError
from linkfab.model.design import load
from linkfab.model.machine import is_machine
from linkfab.pipeline.batch import build_many, failure_details, summary_table
from linkfab.pipeline.build import build
from linkfab.pipeline.machine import build_machine, pivot_lines
from linkfab.pipeline.outdir import check_stem
from linkfab.pipeline.progress import timings_text
from linkfab.pipeline.stages import CHECK_ERRORS, BuildOptions
from linkfab.present.report_html import verified_line


def cmd_build(args: argparse.Namespace) -> int:
    _note_unused_options(args)
    opts = BuildOptions(
        sheet=args.sheet or "300x200", bed=args.bed or "220x220", kerf=args.kerf,
        no_check=args.no_check,
        min_margin=args.min_margin,
    ).validated()  # LinkfabError -> exit 2
    kw = {"sheet": opts.sheet, "bed": opts.bed, "kerf": opts.kerf, "no_check": opts.no_check,
          "min_margin": opts.min_margin}
    if len(args.designs) == 1 and is_machine(args.designs[0]):
        return _build_machine(args, kw)
    machines = [d for d in args.designs if is_machine(d)]
    if machines:
        return _batch_with_machines(args, kw, machines)
    if len(args.designs) == 1:
        try:
            res = build(args.designs[0], args.out, **kw)
        except CHECK_ERRORS as e:
            print(f"linkfab: refused, nothing written: {e}", file=sys.stderr)
            return EXIT_FAIL
        lk = res.linkage
        sheets = len(res.sheets)
        what = "sheet" if lk.fabrication.process == "laser" else "print plate"
        print(
            f"built {lk.name} ({args.designs[0]}) into {res.out_dir}: "
            f"{res.layering.count} layers, {len(res.parts)} parts, "
            f"{sheets} {what}{'s' if sheets != 1 else ''}, {len(res.files) + 1} files"
        )
        print("  " + _verified(res))
        if args.verbose:
            print("time per stage:")
            print(timings_text(res.timings))
        return EXIT_OK
    items = build_many(args.designs, args.out, jobs=args.jobs,
                       scheduler=getattr(args, "scheduler", None), **kw)
    print(summary_table(items))
    details = failure_details(items)
    if details:
        print(details, file=sys.stderr)
        print(f"(also in {Path(args.out) / 'batch.log'})", file=sys.stderr)
    if args.verbose:
        for it in items:
            if it.timings:
                print(f"time per stage, {it.design}:")
                print(timings_text(it.timings))
    return EXIT_OK if all(it.ok for it in items) else EXIT_FAIL


def _build_machine(args: argparse.Namespace, kw: dict) -> int:
    """One machine file (`[[modules]]`): `pipeline.machine.build_machine`."""

    try:
        res = build_machine(args.designs[0], args.out, **kw)
    except CheckError as e:
        print(f"linkfab: refused, nothing written: {e}", file=sys.stderr)
        return EXIT_FAIL
    m = res.report["machine"]
    lay = res.verified.layering
    sheets = len(res.verified.sheets)
    what = "sheet" if res.verified.machine.fabrication.process == "laser" else "print plate"
    print(f"built machine {m['name']} ({args.designs[0]}) into {res.out_dir}: "
          f"{m['modules']} module{'s' if m['modules'] != 1 else ''}, {m['legs']} "
          f"leg{'s' if m['legs'] != 1 else ''}, 1 motor, {lay.count} layers "
          f"({m['stack_height_mm']:.1f} mm), {m['parts']} parts, {sheets} "
          f"{what}{'s' if sheets != 1 else ''}, {len(res.files) + 1} files")
    for st in m["stack"]:
        print(f"  module {st['module']}: {st['design']}, phase {st['phase_deg']:g}°"
              f"{', mirrored pair' if st['mirror'] else ''}: {st['layers']} layers "
              f"(machine layers {st['machine_layers'][0]}–{st['machine_layers'][1]}, "
              f"{st['proof']})")
    for line in pivot_lines(m["pivots"]):
        print(line)
    rep = res.verified.interference
    if rep is None:
        check = "3D check skipped (--no-check)"
    else:
        least = m["least_moving_clearance"] or m["least_clearance"]
        kit = "bolt heads, nuts and the motor" if "motor" in rep.parts else "bolt heads and nuts"
        check = (f"no collisions ({len(rep.parts)} parts, {kit}) "
                 f"over {len(rep.samples)} poses"
                 + (f", least clearance between moving parts {least['clearance']:.3f} mm "
                    f"({least['a']} / {least['b']}, sample {least['sample']})" if least else ""))
    print(f"  verified: cycle complete; {check}")
    if args.verbose:
        print("time per stage:")
        print(timings_text(res.timings))
    return EXIT_OK


def _batch_with_machines(args: argparse.Namespace, kw: dict, machines: list[str]) -> int:
    """Several files, some of them machines: the designs as a batch (as without
    machines), then each machine into OUT/<file stem>, one line each."""
    import time


    designs = [d for d in args.designs if d not in machines]
    stems = [Path(d).stem for d in args.designs]
    clash = next((s for s in stems if stems.count(s) > 1), None)
    if clash is not None:
        raise LinkfabError(f"two files of the batch would build into {Path(args.out) / clash}")
    for d in machines:
        check_stem(Path(d).stem, Path(d))
    ok = True
    if designs:
        items = build_many(designs, args.out, jobs=args.jobs, **kw)
        print(summary_table(items))
        details = failure_details(items)
        if details:
            print(details, file=sys.stderr)
        ok = all(it.ok for it in items)
    for d in machines:
        out = Path(args.out) / Path(d).stem
        t0 = time.perf_counter()
        try:
            res = build_machine(d, out, **kw)
        except LinkfabError as e:
            ok = False
            print(f"machine {d}: FAILED: {e}")
            continue
        m = res.report["machine"]
        print(f"machine {d}: built into {out}: {m['modules']} modules, {m['layers']} layers, "
              f"{m['parts']} parts, {time.perf_counter() - t0:.1f} s")
    return EXIT_OK if ok else EXIT_FAIL


def _note_unused_options(args: argparse.Namespace) -> None:
    """Say when an option cannot apply to a design's process (e.g. --kerf for fdm)."""
    laser_opts = [o for o, v in (("--sheet", args.sheet), ("--kerf", args.kerf)) if v is not None]
    fdm_opts = ["--bed"] if args.bed is not None else []
    if not (laser_opts or fdm_opts):
        return
    for d in args.designs:
        try:
            process = load(d).fabrication.process
        except LinkfabError:
            continue  # reported by the build itself
        unused = laser_opts if process == "fdm" else fdm_opts
        if unused:
            print(f"linkfab: note: {d} is built for {process}: {', '.join(unused)} "
                  "does not apply", file=sys.stderr)


def _verified(res) -> str:
    """One line of what the build proved before writing (report.html says the same)."""
    return verified_line(res.report["cycle"], res.layering, res.interference,
                         res.report.get("print_in_place"))
