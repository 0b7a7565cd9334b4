"""`linkfab animate DESIGN -o FILE`: the motion cycle as a GIF, a self-contained HTML page
or an MP4 (with imageio-ffmpeg). DESIGN may be a machine file: every module at its
phase, coloured by the machine's stack (frames, webs and legs of every module). It
imports neither build123d nor trimesh nor matplotlib."""

from __future__ import annotations

import argparse
import sys

from linkfab.cli.common import load_any, machine_line
from linkfab.errors import EXIT_FAIL, EXIT_OK
from linkfab.pipeline.machine import stack_machine
from linkfab.pipeline.outdir import check_outputs, write_atomic
from linkfab.present import animate


def cmd_animate(args: argparse.Namespace) -> int:
    # every option is refused before any work, so a refused run writes nothing
    fmt = animate.output_format(args.out)
    frames = animate.parse_frames(args.frames)
    fps = animate.parse_fps(args.fps)
    size = animate.parse_size(args.size)
    if frames is not None:
        animate.check_raster(fmt, frames, size)
    check_outputs(args.out)
    lk, machine = load_any(args.design)
    if machine is None:
        sc = animate.scene(lk, frames=frames, size=size)
    else:
        print(machine_line(machine))
        st = stack_machine(machine)  # a machine without a stack is refused (exit 1)
        lk = st.machine.linkage
        sc = animate.scene(lk, frames=frames, size=size, layering=st.layering, mounts=False)
    animate.check_raster(fmt, sc.frames, size)
    write_atomic(args.out, lambda p: animate.write(sc, p, fmt, fps))
    print(sc.summary())
    print(f"  wrote {args.out}")
    if sc.lock is not None:
        print(f"linkfab: {lk.source}: the motion cycle {sc.lock[1]}; animated up to the "
              "last valid frame", file=sys.stderr)
        return EXIT_FAIL
    return EXIT_OK
