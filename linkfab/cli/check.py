"""`linkfab check DESIGN [--poses N] [--json FILE] [--html FILE]`: the 3D interference check.

Exit 0 when no two parts collide at any tested pose, 1 when some do (the first
collision is named on stderr) or the design fails an earlier check (it locks up, no
layering exists), 2 on bad input. `--html` writes a page of the failing pose with the
colliding parts in red (`present.report_html.check_page`; where no layering exists, the
page of `linkfab layers --html`), or, when nothing collides, of the least clearance.

DESIGN may be a machine file: the 3D check of the whole machine (`pipeline.machine.
check_machine`: every module, the crankshaft, frames, standoffs, bolts and the motor),
a collision named with its modules, parts and sample.
"""

from __future__ import annotations

import argparse
import json
import sys

from linkfab.checks.interference import check_interference
from linkfab.cli.common import machine_line
from linkfab.errors import EXIT_FAIL, EXIT_OK, LayeringError
from linkfab.fabrication.parts import make_parts
from linkfab.kinematics.motion import simulate
from linkfab.layering.assign import assign_layers, pinned_layering
from linkfab.model.design import Linkage, load
from linkfab.model.machine import is_machine, load_machine
from linkfab.pipeline.machine import check_machine, collisions_text
from linkfab.pipeline.outdir import check_outputs, write_atomic, write_text_atomic
from linkfab.present.report_html import check_page, layers_page


def cmd_check(args: argparse.Namespace) -> int:
    check_outputs(args.json, args.html)
    if is_machine(args.design):
        return _check_machine(args)
    lk = load(args.design)
    if args.poses and args.poses > lk.motion.samples:
        print(f"linkfab: note: --poses {args.poses} is more than the design's "
              f"{lk.motion.samples} samples: every sample is checked", file=sys.stderr)
    try:
        if args.html:
            rep, motion, parts = _check_with_parts(lk, args.poses)
        else:
            rep = check_interference(lk, poses=args.poses)
    except LayeringError as e:
        print(f"linkfab: {e}", file=sys.stderr)
        if args.html:

            page = layers_page(lk, simulate(lk), error=e)
            write_atomic(args.html, lambda p: p.write_text(page, encoding="utf-8"))
        return EXIT_FAIL
    print(rep.summary())
    if rep.note:
        print(f"note: {rep.note}")
    if args.json:
        write_text_atomic(args.json, json.dumps(rep.to_dict(), indent=1) + "\n")
    if args.html:

        page = check_page(lk, motion, rep, parts)
        write_atomic(args.html, lambda p: p.write_text(page, encoding="utf-8"))
    if not rep.ok:
        more = len(rep.collisions) - 1
        tail = f" (and {more} more colliding pair-poses)" if more else ""
        print(f"linkfab: {lk.source}: parts collide: {rep.first}{tail}", file=sys.stderr)
        return EXIT_FAIL
    return EXIT_OK


def _check_with_parts(lk: Linkage, poses: int | None):
    """(report, motion, checked parts with their hardware) of the check of `lk`: the
    stages `check_interference` runs on a design, kept for the page. A stack the layering
    refuses but the design pins is checked as `check_interference` checks it."""

    m = simulate(lk)
    try:
        lay = assign_layers(lk, m)
    except LayeringError:
        if not any(c.layer is not None for c in lk.components.values()):
            raise
        rep = check_interference(lk, poses=poses, motion=m)  # its note says why
        ps = make_parts(lk, pinned_layering(lk, m))
    else:
        ps = make_parts(lk, lay)
        rep = check_interference(lk, poses=poses, motion=m, layering=lay, parts=ps)
    return rep, m, list(ps) + list(ps.fasteners())


def _check_machine(args: argparse.Namespace) -> int:
    """`linkfab check MACHINE`: the whole machine's 3D check, as `linkfab build` runs it."""
    machine = load_machine(args.design)
    if args.poses and args.poses > machine.linkage.motion.samples:
        print(f"linkfab: note: --poses {args.poses} is more than the machine's "
              f"{machine.linkage.motion.samples} samples: every sample is checked",
              file=sys.stderr)
    print(machine_line(machine))
    try:
        res = check_machine(machine, poses=args.poses)
    except LayeringError as e:
        print(f"linkfab: {e}", file=sys.stderr)
        if args.html:
            lk = machine.linkage
            page = layers_page(lk, simulate(lk), error=e)
            write_atomic(args.html, lambda p: p.write_text(page, encoding="utf-8"))
        return EXIT_FAIL
    rep, m = res.report, res.machine
    print(rep.summary())
    if rep.note:
        print(f"note: {rep.note}")
    if args.json:
        data = rep.to_dict()
        data["machine"] = {"source": m.source, "modules": len(m.modules),
                           "layers": res.stack.layering.count,
                           "parts": len(res.parts), "hardware_solids": len(res.parts.fasteners())}
        write_text_atomic(args.json, json.dumps(data, indent=1) + "\n")
    if args.html:
        checked = list(res.parts) + list(res.parts.fasteners())
        page = check_page(m.linkage, res.motion, rep, checked)
        write_atomic(args.html, lambda p: p.write_text(page, encoding="utf-8"))
    if not rep.ok:
        print(f"linkfab: {m.source}: parts collide: {collisions_text(m, rep)}", file=sys.stderr)
        return EXIT_FAIL
    return EXIT_OK
