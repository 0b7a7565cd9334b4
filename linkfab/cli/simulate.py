"""`linkfab simulate DESIGN`: the motion cycle, its summary (with the gait of a walker and,
with --range, the input's reachable range), JSON, CSV and a figure. DESIGN may be a
machine file: its whole cycle, every module at its phase, and the gait of all its feet.
It imports neither build123d nor trimesh."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from linkfab.cli.common import load_any, machine_line
from linkfab.errors import EXIT_FAIL, EXIT_OK
from linkfab.kinematics import summary as report
from linkfab.kinematics.cycle import DEFAULT_MIN_MARGIN
from linkfab.kinematics.motion import simulate
from linkfab.kinematics.reach import reach
from linkfab.model.machine import Machine
from linkfab.pipeline.outdir import check_outputs, write_atomic, write_text_atomic


def cmd_simulate(args: argparse.Namespace) -> int:
    check_outputs(args.json, args.csv, png=(args.plot,))
    lk, machine = load_any(args.design, args.samples)
    m = simulate(lk, samples=args.samples, strict=False)
    if machine is not None:
        print(machine_line(machine))
    print(report.simulate_summary(lk, m))
    reached = None
    if args.range:

        reached = reach(lk)
        print(reached.summary())
    if not m.complete:
        la = report.cycle_summary(lk, m)["locks_at"]
        print(f"linkfab: {lk.source}: the motion cycle locks up at sample {la['sample']} "
              f"({la['angle_deg']:.3f}°): cannot place {', '.join(la['joints'])}", file=sys.stderr)
    low = np.nanmin(m.margin) if m.complete and m.triangle_margins.shape[-1] else None
    if low is not None and low < DEFAULT_MIN_MARGIN:
        print(f"  warning: margin below {DEFAULT_MIN_MARGIN}: `linkfab build` refuses this design "
              "unless --min-margin is lowered")
    if args.json:
        # no indent: the C encoder (indent forces the pure-Python one, 100x slower)
        data = report.motion_dict(lk, m)
        if reached is not None:
            data["range"] = reached.to_dict()
        if machine is not None:
            data["machine"] = _machine_dict(machine)
        write_text_atomic(args.json, json.dumps(data) + "\n")
    if args.csv:
        write_text_atomic(args.csv, report.motion_csv(lk, m))
    if args.plot:
        from linkfab.present import figures as plot

        write_atomic(args.plot, lambda p: plot.plot_motion(lk, m, p))
    return EXIT_OK if m.complete else EXIT_FAIL


def _machine_dict(machine: Machine) -> dict:
    """The `machine` entry of a machine's `simulate --json`: its modules and their feet
    (the gait of all the feet together is the top-level `gait`)."""
    return {
        "modules": [{"module": x.index, "design": x.design, "phase_deg": x.phase,
                     "mirror": x.mirror, "feet": list(x.feet)} for x in machine.modules],
        "feet": list(machine.feet), "axis": list(machine.axis),
        "direction": machine.direction, "motor": machine.drive.motor,
    }
