"""`linkfab layers DESIGN`: the collision-free stack, as text, JSON, a figure and a page.
DESIGN may be a machine file: each module's stack between its frame plates, stacked
(`pipeline.machine.stack_machine`), the motor shaft's reach checked."""

from __future__ import annotations

import argparse
import json
import sys

from linkfab.cli.common import load_any, machine_line
from linkfab.errors import EXIT_FAIL, EXIT_OK, LayeringError
from linkfab.kinematics import motion
from linkfab.layering import assign as layers
from linkfab.pipeline.machine import stack_machine
from linkfab.pipeline.outdir import check_outputs, write_atomic, write_text_atomic
from linkfab.present.figures import plot_layers, plot_no_stack
from linkfab.present.report_html import layers_page


def cmd_layers(args: argparse.Namespace) -> int:
    check_outputs(args.json, args.html, png=(args.plot,))
    lk, machine = load_any(args.design, args.samples)
    m = motion.simulate(lk, samples=args.samples, strict=True)
    if machine is not None:
        print(machine_line(machine))
    try:
        if machine is None:
            lay = layers.assign_layers(lk, m)
            result = lay
        else:
            result = stack_machine(machine)  # ShaftError (exit 1) passes up
            lay, lk = result.layering, result.machine.linkage
    except LayeringError as e:
        print(f"linkfab: {e}", file=sys.stderr)
        if args.plot:  # the picture helps most here: the parts that meet, where they meet
            write_atomic(args.plot, lambda p, e=e: plot_no_stack(lk, m, e, p))
        if args.html:
            _write_page(args.html, lk, m, error=e)
        return EXIT_FAIL
    print(result.summary())
    if args.json:
        write_text_atomic(args.json, json.dumps(result.to_dict(), indent=1) + "\n")
    if args.plot:
        write_atomic(args.plot, lambda p: plot_layers(lk, m.positions, lay, p))
    if args.html:
        _write_page(args.html, lk, m, layering=lay)
    return EXIT_OK


def _write_page(path: str, lk, m, **what) -> None:

    page = layers_page(lk, m, **what)
    write_atomic(path, lambda p: p.write_text(page, encoding="utf-8"))
