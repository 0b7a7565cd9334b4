"""The machine pipeline: `verify_machine` runs every stage of a machine file in order and
returns an immutable `VerifiedMachine`; `build_machine` writes one, atomically, with the
helpers of `pipeline.build`.

Stages (`verify_machine`, in code order):

    load (machine file and every leg) → simulate (the whole machine, vectorised over
    samples) → cycle check → layering (each module on its own, between its frame plates,
    then stacked) → shaft (the motor's shaft reaches through the stack) → parts (the
    modules' parts, the crankshaft, frames, standoffs, motor) → layout → interference
    (every part, bolt head and nut, the motor body, over the sampled poses)

A machine that fails a check raises a `CheckError` (exit 1) naming the module, the part
and the sample, before anything is written; a malformed file a `DesignError` (exit 2).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from linkfab.checks.interference import InterferenceReport, check_interference
from linkfab.errors import CheckError, InterferenceError, LayeringError, LinkfabError
from linkfab.fabrication.export import Sheet
from linkfab.fabrication.machine_parts import (
    check_view,
    machine_parts,
    post_reach,
    shaft_reach,
)
from linkfab.fabrication.parts import PartSet, layer_z
from linkfab.kinematics.cycle import check_cycle
from linkfab.kinematics.gait import gait
from linkfab.kinematics.motion import Motion, simulate
from linkfab.layering import assign as lay
from linkfab.layering.assign import pin_keepout, pin_spans
from linkfab.layering.result import Conflict, Layering
from linkfab.layering.solve import solve, turn_bolts
from linkfab.model import geometry as geo
from linkfab.model.machine import Machine, Module, load_machine
from linkfab.pipeline import build as single
from linkfab.pipeline import outdir
from linkfab.pipeline.progress import Progress, Timer, quiet
from linkfab.pipeline.stages import BuildOptions, Verified, import_cad, layout

STAGES = ("load", "simulate", "cycle check", "layering", "cad import", "parts", "layout",
          "interference", "write")


class ShaftError(CheckError):
    """The motor's shaft does not reach through the stack to the first crank web (exit 1).

    Attributes:
        need, length: the shaft length the stack needs and the motor's, mm.
    """

    def __init__(self, message: str, *, need: float, length: float):
        super().__init__(message)
        self.need, self.length = need, length


# -- layering ------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ModuleLayering:
    """One module's stack between its frame plates: `layering` (module layers, 0: the
    frame below, `top`: the frame above), and `base`, the machine layer of its layer 0."""

    module: Module
    layering: Layering
    base: int

    @property
    def top(self) -> int:
        return self.layering.count - 1


def layer_module(machine: Machine, module: Module, motion: Motion | None = None) -> Layering:
    """The fewest layers of one module between its frame plates.

    The module alone (`Machine.module_linkage`) is laid out by the layering stage's own
    sweep and solver (`layering.assign.sweep`, `problem`, `solve`, `turn_bolts`), with the
    machine's rules added:

    - the frame plate below is layer 0 and the one above the top layer;
    - the throw pin is pressed or glued flush into the webs, the journals, axles and
      standoffs end outside the module: their hardware reaches no layer of it; a post
      (a fixed pivot in the frame below) has its e-clip at its free end only;
    - every other pin's hardware stays inside the module (it keeps out of both frame
      layers), so no module's hardware ever reaches another's: two modules cannot meet
      at any phase.

    Raises:
        LayeringError: no stack exists (naming the module, the parts or pin and part, and
            the sample).
    """

    sub = machine.module_linkage(module)
    if motion is None:
        motion = simulate(sub)
    phi = np.asarray(motion.angles, float)
    pos = np.asarray(motion.positions, float)
    try:
        sw = lay.sweep(sub, phi, pos, motion.closing)
        prob = lay.problem(sub, sw)
    except LayeringError as e:
        raise e.named(module.label) from None
    quiet_pins = {module.throw, *module.journals, *machine.axles, *machine.standoffs,
                  *(p for p in module.posts if p in machine.two_sided)}
    comps = list(prob.comps)
    lo, hi = comps.index(module.frames[0]), comps.index(module.frames[1])
    post = post_reach(sub.fabrication)
    margin = tuple((0, 0) if p in quiet_pins else (post, post) if p in module.posts else m
                   for p, m in zip(prob.pins, prob.margin))
    blocks = {tuple(b) for b in prob.blocks.tolist()}
    add, why = [], []
    for i, p in enumerate(prob.pins):
        if p in quiet_pins:
            continue
        for f in (lo, hi):
            if (i, f) not in blocks and f not in prob.members[i]:
                add.append((i, f))
                why.append(Conflict(p, comps[f], "band", 0, 0.0, 0.0, pin=True))
    prob = replace(prob, margin=margin,
                   blocks=np.concatenate([prob.blocks, np.array(add, int).reshape(-1, 2)]),
                   block_why=prob.block_why + tuple(why))
    free = replace(prob, pinned=MappingProxyType({}))
    try:
        sol = solve(free)
        turned, sol, directions = turn_bolts(free, sol)
    except LayeringError as e:
        raise LayeringError(f"{machine.source}: {module.label}: {e}", conflicts=e.conflicts,
                            pinned=e.pinned) from None
    l = sol.layer
    K = int(l.max()) + 1
    if {int(l[lo]), int(l[hi])} == {0, K - 1}:  # the frames close the stack already
        if l[lo] != 0:  # upside down: turn the stack over, and every bolt with it
            sol = replace(sol, layer=K - 1 - l)
            turned = replace(turned, margin=tuple(m[::-1] for m in turned.margin))
    else:  # frames pinned at both ends, the fewest layers from K on
        directions = False
        found = None
        for top in range(K - 1, K - 1 + 12):
            for trial in (turned, prob):
                pinned = replace(trial, pinned=MappingProxyType({lo: 0, hi: top}))
                try:
                    s = solve(pinned)
                except LayeringError:
                    continue
                if int(s.layer.max()) == top:
                    found = (pinned, replace(s, optimal=False))
                    break
            if found:
                break
        if found is None:
            raise LayeringError(f"{machine.source}: {module.label}: no stack with the frame "
                                f"plates at its two ends within {K + 11} layers")
        turned, sol = found
    heads_down = frozenset(p for p, a, b in zip(prob.pins, prob.margin, turned.margin)
                           if a != b)
    res = lay.layering_of(sub, pos, phi, sw, turned, sol, heads_down, directions)
    return res


def machine_layering(machine: Machine, parts: list[ModuleLayering]) -> Layering:
    """The whole stack: each module's layers offset by its base (frame k at the top of
    module k and the bottom of module k+1), every pin spanning the layers of the parts it
    joins (axles and standoffs the whole machine)."""
    lk = machine.linkage
    layer: dict[str, int] = {}
    for ml in parts:
        for c, k in ml.layering.layer.items():
            layer[c] = ml.base + k
    count = max(layer.values()) + 1
    pins = pin_spans(lk, layer)

    keep = pin_keepout(lk)
    quiet = {*machine.journals} | {m.throw for m in machine.modules}
    keepout = {}
    for j in lk.pins:
        if j in quiet:
            keepout[j] = (0, 0)
        else:
            keepout[j] = keep[j][1]
    for ml in parts:
        for j, k in ml.layering.keepout.items():
            if j in keepout and j not in machine.axles and j not in machine.standoffs:
                keepout[j] = tuple(k)
    heads = frozenset(j for ml in parts for j in ml.layering.heads_down
                      if j not in machine.axles and j not in machine.standoffs)
    fab = lk.fabrication
    pitch = fab.thickness + fab.layer_gap
    clears = [ml.layering.min_clearance for ml in parts if ml.layering.min_clearance]
    bounds = [ml.layering.clearance_bound for ml in parts
              if ml.layering.clearance_bound is not None]
    lays = [ml.layering for ml in parts]
    return Layering(
        layer=MappingProxyType({c: layer[c] for c in lk.components}),
        count=count,
        pins=MappingProxyType(pins),
        keepout=MappingProxyType(keepout),
        heads_down=heads,
        directions_optimal=all(x.directions_optimal for x in lays),
        conflicts=tuple(c for x in lays for c in x.conflicts),
        pin_conflicts=tuple(c for x in lays for c in x.pin_conflicts if c.kind != "band"),
        pin_pairs=tuple(c for x in lays for c in x.pin_pairs),
        optimal=all(x.optimal for x in lays),
        span=sum(b - a for a, b in pins.values()),
        span_optimal=all(x.span_optimal for x in lays),
        method="+".join(sorted({x.method for x in lays})),
        z=tuple((k * pitch, k * pitch + fab.thickness) for k in range(count)),
        min_clearance=min(clears, key=lambda c: c.value) if clears else None,
        clearance_bound=min(bounds) if bounds else None,
        samples=lays[0].samples,
        closed=all(x.closed for x in lays),
        refined=sum(x.refined for x in lays),
        design=lk.name,
        source=lk.source,
        joins=MappingProxyType({j: tuple(lk.components_of(j)) for j in lk.pins}),
    )


def layer_machine(machine: Machine) -> tuple[ModuleLayering, ...]:
    """Every module's stack, stacked: module k+1's layer 0 is module k's top layer (the
    frame plate between them)."""
    out, base = [], 0
    for mod in machine.modules:
        lay = layer_module(machine, mod)
        out.append(ModuleLayering(mod, lay, base))
        base += lay.count - 1
    return tuple(out)


@dataclass(frozen=True, eq=False)
class MachineStack:
    """The machine's stack: the machine with its posts on the side chosen (`machine`),
    each module's layering and base layer (`modules`), the whole stack (`layering`) and
    the motor shaft the stack needs (`need`) and has (`length`), mm."""

    machine: Machine
    modules: tuple[ModuleLayering, ...]
    layering: Layering
    need: float
    length: float

    def to_dict(self) -> dict:
        """`linkfab layers --json` of a machine: the whole stack's `Layering.to_dict()`
        with a `machine` entry per module."""
        out = self.layering.to_dict()
        out["machine"] = {
            "source": self.machine.source, "modules": len(self.machine.modules),
            "post_side": self.machine.post_side,
            "frames": {f: self.layering.layer[f] for f in self.machine.frames},
            "shaft": {"needed_mm": round(self.need, 6), "motor_shaft_mm": self.length},
            "pivots": pivot_support(self.machine, self.modules),
            "stack": [{"module": ml.module.index, "design": ml.module.design,
                       "phase_deg": ml.module.phase, "mirror": ml.module.mirror,
                       "layers": ml.layering.count,
                       "machine_layers": [ml.base, ml.base + ml.top],
                       "proof": ml.layering.proof,
                       "layering": ml.layering.to_dict()} for ml in self.modules],
        }
        return out

    def summary(self) -> str:
        """The text `linkfab layers` prints of a machine: one line per module, then the
        whole stack's table."""
        m = self.machine
        lines = [f"{m.name} ({m.source}): {len(m.modules)} module"
                 f"{'s' if len(m.modules) != 1 else ''}, {self.layering.count} layers "
                 f"(frame plates on layers "
                 + ", ".join(str(self.layering.layer[f]) for f in m.frames) + "), "
                 f"posts in the frame {m.post_side} each module; motor shaft "
                 f"{self.need:.1f} mm of its {self.length:g} mm"]
        for ml in self.modules:
            lines.append(f"  {ml.module.label}: {ml.layering.count} layers, machine layers "
                         f"{ml.base}–{ml.base + ml.top} ({ml.layering.proof})")
        lines.append("fixed pivots:")
        lines += pivot_lines(pivot_support(m, self.modules))
        return "\n".join(lines) + "\n\n" + self.layering.summary()


def pivot_support(machine: Machine, modules: tuple[ModuleLayering, ...],
                  motion: Motion | None = None) -> list[dict]:
    """How every fixed pivot is held, and why a post is not held at both ends.

    A through-axle (``axle_<name>``) runs through every frame plate: held at both ends in
    every module. A post (``m<k>_<name>``) is glued into one frame plate of its module; a
    column from it to the module's other plate would span every layer of the module, so
    it is possible only when no part of the module must stay out of the pin's span: the
    layering's pin rule (the part's footprint meets the pin's disc somewhere in the
    continuous cycle, `layering.clearance`). Each post names the part that sweeps across
    the column most deeply (its sample, motor angle and the overlap with the disc), or,
    when the module has none, why it is a post anyway (``[machine] pivots = "posts"``,
    or a part of another module passes over the same point: one axle through every
    plate cannot be made there).

    Returns:
        One dict per pivot: ``pivot``, ``module`` (None for an axle), ``support``
        ("both ends" or "one end"), ``frames`` (the plates holding it) and, for a post,
        ``crossed_by`` ({part, sample, angle_deg, overlap_mm} or None) and ``why``.
    """
    lk = machine.linkage
    disc = pin_keepout(lk)
    out = []
    for a in machine.axles:
        out.append({"pivot": a, "module": None, "support": "both ends",
                    "frames": [f for f in machine.frames if a in lk.components[f].joints],
                    "crossed_by": None, "why": "a through-axle: no moving part of any "
                    "module passes over it"})
    for ml in modules:
        mod = ml.module
        for p in mod.posts:
            frames = [f for f in mod.frames if p in lk.components[f].joints]
            if p in machine.two_sided:
                out.append({"pivot": p, "module": mod.index, "support": "both ends",
                            "frames": frames, "crossed_by": None,
                            "why": (f"a dowel glued flush into {frames[0]} and {frames[1]}: "
                                    f"no part of {mod.label} crosses its column (parts of "
                                    "other modules pass over the point, across a plate)")})
                continue
            far = next(f for f in mod.frames if f not in frames)
            hits = sorted({c.b for c in ml.layering.pin_conflicts
                           if c.a == p and c.kind != "band" and c.b not in mod.frames})
            if hits:
                if motion is None:
                    motion = simulate(lk)
                deep = [_deepest(lk, motion, p, c, disc[p][0]) for c in hits]
                k, worst = min(enumerate(deep), key=lambda kv: kv[1][2])
                sample, deg, gap = worst
                part = hits[k]
                why = (f"'{part}' sweeps across its column to {far}: deepest at sample "
                       f"{sample} ({deg:.1f}°), {-gap:.2f} mm into the pin's "
                       f"{disc[p][0]:g} mm disc")
                crossed = {"part": part, "sample": sample, "angle_deg": round(deg, 6),
                           "overlap_mm": round(-gap, 6), "disc_mm": disc[p][0]}
            else:
                crossed = None
                why = (f"its column to {far} is clear in {mod.label}; "
                       + ("[machine] pivots = \"posts\" makes it a post"
                          if _pivots_mode(machine) == "posts" else
                          "a part of another module passes over the same point, so no "
                          "axle through every plate fits there"))
            out.append({"pivot": p, "module": mod.index, "support": "one end",
                        "frames": frames, "crossed_by": crossed, "why": why})
    return out


def _deepest(lk, motion: Motion, pin: str, comp: str, disc: float,
             ) -> tuple[int, float, float]:
    """(sample, motor angle in degrees, clearance) where component `comp`'s footprint
    comes deepest into the disc of the fixed pin `pin` over the sampled cycle (the
    clearance < 0: an overlap)."""
    P = np.asarray(motion.positions, float)
    q = lk.initial[lk.joint_index(pin)]
    V = P[:, geo.hull_joints(lk, comp)]  # (n, H, 2)
    d = geo.point_segment_distance(q, V, np.roll(V, -1, axis=1)).min(axis=1)
    if V.shape[1] >= 3:
        d = np.where(geo._inside(V, np.broadcast_to(q, (len(V), 2))), 0.0, d)
    d = d - geo.footprint_radius(lk) - disc
    i = int(np.argmin(d))
    return i, math.degrees(float(motion.angles[i])), float(d[i])


def _pivots_mode(machine: Machine) -> str:
    """The machine file's [machine] pivots ("auto" when not read from a file)."""
    try:
        from linkfab.model.tomlio import parse, read_source

        text, _ = read_source(machine.source, "machine", LinkfabError)
        return str(parse(text, machine.source, LinkfabError).get("machine", {}).get(
            "pivots", "auto"))
    except (LinkfabError, OSError, AttributeError):
        return "auto"


def pivot_lines(pivots: list[dict]) -> list[str]:
    """The text of `pivot_support`: one line per axle, one per crossing part of posts."""
    axles = [p for p in pivots if p["module"] is None]
    both = [p for p in pivots if p["module"] is not None and p["support"] == "both ends"]
    posts = [p for p in pivots if p["support"] == "one end"]
    lines = []
    if axles:
        lines.append("  held at both ends (through every frame plate): "
                     + ", ".join(p["pivot"] for p in axles))
    if both:
        lines.append("  held at both ends (by both plates of their module): "
                     + ", ".join(f"{p['pivot']} ({' + '.join(p['frames'])})" for p in both))
    if posts:
        lines.append(f"  held at one end (posts glued into one plate): {len(posts)} pivots")
        for p in posts:
            lines.append(f"    {p['pivot']} (module {p['module']}, in "
                         f"{', '.join(p['frames'])}): {p['why']}")
    return lines


def stack_machine(machine: Machine) -> MachineStack:
    """The machine's stack (see `_stack`), as a `MachineStack`.

    Raises:
        LayeringError: no stack exists. ShaftError: the motor's shaft is too short.
    """
    return MachineStack(*_stack(machine))


def _stack(m: Machine) -> tuple[Machine, tuple, Layering, float, float]:
    """The stack of the machine, with its posts in the frames below the modules or above
    them (unless the file says which): whichever lets the motor's shaft reach the first
    crank web, then the fewer layers, then the shorter shaft (below on a tie).

    Raises:
        LayeringError: no side has a stack. ShaftError: the shaft is too short on both.
    """
    sides = [m.post_side] if (m.post_side_given or not m.posts) else ["below", "above"]
    found, errors = [], []
    for side in sides:
        mm = m if side == m.post_side else m.with_post_side(side)
        try:
            mods = layer_machine(mm)
        except LayeringError as e:
            errors.append(e)
            continue
        lay = machine_layering(mm, list(mods))
        need, length = shaft_reach(mm, lay)
        found.append((length < need - 1e-9, lay.count, need, len(found), mm, mods, lay))
    if not found:
        raise errors[0]
    short, _, need, _, mm, mods, lay = min(found, key=lambda f: f[:4])
    length = mm.drive.shaft.length
    if short:
        web = mm.modules[0].webs[0]
        raise ShaftError(
            f"{mm.source}: module 1 ({mm.modules[0].design}): the motor's shaft "
            f"({mm.drive.shaft.text}, {length:g} mm free) is too short for the stack: from "
            f"the motor's face under frame0 to the far face of the crank web '{web}' "
            f"(layer {lay.layer[web]}) is {need:.1f} mm, at every sample (the stack does "
            "not move along the shaft)", need=need, length=length)
    return mm, mods, lay, need, length


# -- the 3D check ----------------------------------------------------------------------------


def machine_interference(machine: Machine, motion: Motion, layering: Layering,
                         parts: PartSet, poses: int | None = None) -> InterferenceReport:
    """The 3D check of every part, bolt head and nut, standoff and the motor body over
    every sample, one band of the stack at a time.

    Band k runs from the bottom of module k's frame below to the top of its frame above
    (band 1 down to anything under the stack, band N up to anything over it); a part is
    checked in every band its z range meets. Two parts whose z ranges overlap meet a
    common band (the bands cover the stack and overlap at the frames), so every pair that
    could touch is checked; pairs in different bands are apart along z at every pose.

    Args:
        poses: None (every sample) or N samples spread over the cycle (plus the
            layering's sample of least clearance), as `check_interference` takes them.
    Raises:
        InterferenceError: two parts collide (naming the modules, the parts, the sample).
    """
    rep = machine_report(machine, motion, layering, parts, poses)
    if not rep.ok:
        raise InterferenceError(f"{machine.source}: parts collide: "
                                f"{collisions_text(machine, rep)}", report=rep)
    return rep


def machine_report(machine: Machine, motion: Motion, layering: Layering, parts: PartSet,
                   poses: int | None = None) -> InterferenceReport:
    """The 3D check of `machine_interference`, returned whether or not parts collide."""
    lk = machine.linkage
    fab = lk.fabrication
    every = list(parts) + list(parts.fasteners())
    zf = [layer_z(fab, layering.layer[f]) for f in machine.frames]
    bands = []
    for k in range(len(machine.modules)):
        lo = -math.inf if k == 0 else zf[k][0]
        hi = math.inf if k == len(machine.modules) - 1 else zf[k + 1][1]
        bands.append((lo, hi))
    reports = []
    for lo, hi in bands:
        group = [p for p in every if p.z[1] >= lo - 1e-6 and p.z[0] <= hi + 1e-6]
        reports.append(check_interference(lk, poses=poses, motion=motion,
                                          layering=layering, parts=check_view(group)))
    return _merge(machine, every, reports)


def collisions_text(machine: Machine, rep: InterferenceReport) -> str:
    """The first three colliding pairs of `rep`, each with its modules, sample and angle."""
    cols = list(rep.collisions)
    pairs = list(dict.fromkeys((c.a, c.b) for c in cols))
    shown = "; ".join(_collision_text(machine, next(c for c in cols if (c.a, c.b) == ab))
                      for ab in pairs[:3])
    return shown + (f" (and {len(pairs) - 3} more pairs)" if len(pairs) > 3 else "")


def part_module(machine: Machine, name: str) -> str:
    """Which module (or "the frame", "the crankshaft") a part belongs to, for messages."""
    lk = machine.linkage
    for m in machine.modules:
        if name in m.components or name in (f"throw-{m.prefix}",):
            return m.label
        for j in (*m.joints.values(), *m.mirror_joints.values(), m.throw, *m.posts):
            if name.endswith(f"-{j}") or f"-{j}-" in name:
                return m.label
    if name.startswith(("shaft-", "journal-")):
        return "the crankshaft"
    if name == "motor":
        return "the motor"
    del lk
    return "the frame"


def _collision_text(machine: Machine, c) -> str:
    return (f"'{c.a}' ({part_module(machine, c.a)}) and '{c.b}' "
            f"({part_module(machine, c.b)}) at sample {c.sample} (shaft at {c.angle:.1f}°): "
            + (f"overlap {c.volume:.4g} mm³" if c.kind == "overlap"
               else f"contact (gap {c.gap:.4g} mm)"))


def _merge(machine: Machine, every: list, reports: list[InterferenceReport],
           ) -> InterferenceReport:
    """One report of the bands' checks (a pair checked in two bands is counted once)."""
    names = [p.name for p in every]
    rank = {n: i for i, n in enumerate(names)}
    pairs, seen = [], set()
    for r in reports:
        for p in r.pairs:
            key = frozenset((p.a, p.b))
            if key not in seen:
                seen.add(key)
                pairs.append(p)
    cols, cseen = [], set()
    for r in reports:
        for c in r.collisions:
            key = (c.a, c.b, c.sample)
            if key not in cseen:
                cseen.add(key)
                cols.append(c)
    cols.sort(key=lambda c: (c.sample, rank[c.a], rank[c.b]))
    attached = list(dict.fromkeys(ab for r in reports for ab in r.attached))
    first = reports[0]
    P = len(every)
    apart = P * (P - 1) // 2 - len(pairs) - len(attached)
    return InterferenceReport(
        design=machine.name, source=machine.source, parts=tuple(names),
        samples=first.samples, angles=first.angles, pairs=tuple(pairs),
        attached=tuple(attached), collisions=tuple(cols),
        pair_poses=len(pairs) * len(first.samples),
        exact_tests=sum(r.exact_tests for r in reports),
        seconds=sum(r.seconds for r in reports),
        mesh_seconds=sum(r.mesh_seconds for r in reports),
        prepare_seconds=sum(r.prepare_seconds for r in reports),
        settings={**first.settings, "bands": len(reports)},
        repaired=tuple(dict.fromkeys(n for r in reports for n in r.repaired)),
        note=(f"checked in {len(reports)} bands of the stack (one per module, frames and "
              f"through-parts in each band they reach); {max(apart, 0)} pairs of parts in "
              "different bands are apart along z at every pose"))


# -- the pipeline ----------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class VerifiedMachine:
    """What the pipeline proved of a machine, before anything is written.

    Attributes:
        machine: the Machine. motion: the whole machine's cycle (every module at its
        phase). cycle: the cycle summary. modules: each module's stack and base layer.
        layering: the whole stack. shaft: {"need", "length"} of the motor shaft, mm.
        parts: every part. sheets: laser sheets or print beds. interference: the 3D check
        (None when skipped). options: the validated options. timings: stage -> seconds.
    """

    machine: Machine
    motion: Motion
    cycle: dict
    modules: tuple[ModuleLayering, ...]
    layering: Layering
    shaft: dict
    parts: PartSet
    sheets: tuple[Sheet, ...]
    interference: InterferenceReport | None
    options: BuildOptions
    timings: dict = field(default_factory=dict)

    @property
    def linkage(self):
        return self.machine.linkage

    def verified(self) -> Verified:
        """The same as the single-design pipeline's result (for its writer)."""
        return Verified(self.machine.linkage, self.motion, self.cycle, self.layering,
                        self.parts, self.sheets, self.interference, self.options,
                        dict(self.timings))


def verify_machine(machine: Machine | str | Path, options: BuildOptions | None = None,
                   timer: Timer | None = None) -> VerifiedMachine:
    """Run every stage of the machine pipeline and return what it proved.

    Raises:
        DesignError: a malformed machine or leg file (exit 2).
        LockupError, MarginError, LayeringError, ShaftError, InterferenceError: a check
            fails (exit 1), naming the module, the part and the sample.
    """
    opts = (options or BuildOptions()).validated()
    timer = timer or quiet()
    m = machine if isinstance(machine, Machine) else timer("load", lambda: load_machine(machine))
    lk = m.linkage
    motion = timer("simulate", lambda: simulate(lk))
    cycle = timer("cycle check", lambda: check_cycle(lk, motion, min_margin=opts.min_margin))
    m, mods, layering, need, length = timer("layering", lambda: _stack(m))
    timer("cad import", import_cad)
    ps = timer("parts", lambda: machine_parts(m, layering, material=opts.material))
    sheets = timer("layout", lambda: layout(lk, ps, opts))
    rep = None
    if not opts.no_check:
        rep = timer("interference", lambda: machine_interference(m, motion, layering, ps))
    return VerifiedMachine(m, motion, cycle, mods, layering,
                           {"need": need, "length": length}, ps, tuple(sheets), rep, opts,
                           dict(timer.times))


@dataclass(frozen=True, eq=False)
class MachineCheck:
    """`linkfab check` of a machine: its stack, cycle, parts and the 3D check's report
    (`report.ok` False when parts collide)."""

    stack: MachineStack
    motion: Motion
    parts: PartSet
    report: InterferenceReport

    @property
    def machine(self) -> Machine:
        return self.stack.machine


def check_machine(machine: Machine | str | Path, poses: int | None = None,
                  timer: Timer | None = None) -> MachineCheck:
    """The 3D check of the whole machine (the stages of `verify_machine` up to the
    interference check, without the sheets' layout), over every sample or `poses` of them.

    Raises:
        DesignError: a malformed machine or leg file (exit 2).
        LockupError, LayeringError, ShaftError: an earlier check fails (exit 1).
    """
    timer = timer or quiet()
    m = machine if isinstance(machine, Machine) else timer("load", lambda: load_machine(machine))
    motion = timer("simulate", lambda: simulate(m.linkage))
    st = timer("layering", lambda: stack_machine(m))
    timer("cad import", import_cad)
    ps = timer("parts", lambda: machine_parts(st.machine, st.layering))
    rep = timer("interference",
                lambda: machine_report(st.machine, motion, st.layering, ps, poses))
    return MachineCheck(st, motion, ps, rep)


# -- report and writer -----------------------------------------------------------------------


def machine_entry(v: VerifiedMachine) -> dict:
    """report.json's `machine` entry."""
    m, lay, fab = v.machine, v.layering, v.machine.fabrication
    g = gait(m.linkage, v.motion)
    shaft_parts = []
    for p in v.parts:
        if p.kind not in ("shaft-web", "journal", "shaft", "throw"):
            continue
        mod = m.module_of(p.component) if p.component else None
        if p.kind == "throw":
            mod = next(x for x in m.modules if p.name == f"throw-{x.prefix}")
        if p.kind in ("shaft", "journal"):
            mod = None
        shaft_parts.append({
            "name": p.name, "kind": p.kind, "module": mod.index if mod else None,
            "phase_deg": mod.phase if mod else None, "layers": list(p.layers),
            "z": [round(z, 6) for z in p.z], "length": round(p.length, 6) if p.length else None,
        })
    z0 = min(p.z[0] for p in v.parts)
    z1 = max(p.z[1] for p in v.parts)
    inter = v.interference
    least = least_moving = None
    if inter is not None and inter.pairs:
        free = [p for p in inter.pairs if p.relation == "free"]
        t = min(free or inter.pairs, key=lambda p: p.clearance)
        least = _pair(t)
        moving = [p for p in free if p.method != "static"]
        least_moving = _pair(min(moving, key=lambda p: p.clearance)) if moving else None
    return {
        "name": m.name,
        "source": m.source,
        "sha256": m.source_sha256,
        "modules": len(m.modules),
        "motors": 1,
        "legs": sum(x.legs for x in m.modules),
        "feet": len(g.feet) if g is not None else 0,
        "shaft": {
            "axis": list(m.axis),
            "direction": m.direction,
            "motor": m.drive.motor,
            "profile": m.drive.shaft.text,
            "motor_shaft_mm": v.shaft["length"],
            "needed_mm": round(v.shaft["need"], 6),
            "phases_deg": [x.phase for x in m.modules],
            "parts": shaft_parts,
        },
        "stack": [{
            "module": ml.module.index,
            "design": ml.module.design,
            "sha256": ml.module.leg.source_sha256,
            "phase_deg": ml.module.phase,
            "mirror": ml.module.mirror,
            "legs": ml.module.legs,
            "layers": ml.layering.count,
            "machine_layers": [ml.base, ml.base + ml.top],
            "proof": ml.layering.proof,
            "min_clearance_mm": (None if ml.layering.min_clearance is None
                                 else round(ml.layering.min_clearance.value, 6)),
            "clearance_bound_mm": (None if ml.layering.clearance_bound is None
                                   else round(ml.layering.clearance_bound, 6)),
        } for ml in v.modules],
        "layers": lay.count,
        "height_mm": round(z1 - z0, 6),
        "stack_height_mm": round(layer_z(fab, lay.count - 1)[1], 6),
        "frames": [{"name": f, "layer": lay.layer[f]} for f in m.frames],
        "axles": {a: list(p) for a, p in m.axles.items()},
        "posts": {a: list(p) for a, p in m.posts.items()},
        "standoffs": {s: list(p) for s, p in m.standoffs.items()},
        "standoffs_placed": "file" if m.standoffs_given else "auto",
        "parts": len(v.parts),
        "hardware_solids": len(v.parts.fasteners()),
        "least_clearance": least,
        "least_moving_clearance": least_moving,
        "post_side": m.post_side,
        "pivots": pivot_support(m, v.modules, v.motion),
        "gait": None if g is None else g.to_dict(),
    }


def _pair(p) -> dict:
    return {"a": p.a, "b": p.b, "clearance": round(p.clearance, 6), "sample": p.sample,
            "bound": round(p.bound, 6), "relation": p.relation, "method": p.method}


@dataclass(frozen=True, eq=False)
class MachineBuildResult:
    """A written machine build: `verified`, the folder, the files (relative path ->
    sha256, report.json aside), the report and the stage times."""

    verified: VerifiedMachine
    out_dir: Path
    files: dict
    report: dict
    timings: dict


def build_machine(machine: Machine | str | Path, out_dir: str | Path, **options: Any,
                  ) -> MachineBuildResult:
    """Verify a machine and write every part, assembly.step, sheets or print plates, the
    BOM, report.html, preview.png and report.json (with its `machine` entry) into
    `out_dir`, whole or not at all (`pipeline.outdir`): a refused build writes nothing.

    Args:
        machine: a Machine or the path of a machine file.
        **options: fields of `BuildOptions`.
    """

    try:
        opts = BuildOptions(**options).validated()
    except TypeError as e:
        raise LinkfabError(f"build: {e}") from None
    out = Path(out_dir)
    outdir.check_replaceable(out)
    n = len(STAGES) - (1 if opts.no_check else 0)
    stem = Path(machine.source if isinstance(machine, Machine) else machine).stem
    timer = Timer(Progress.make(opts.progress, f"build {stem}", n))
    try:
        with outdir.locked(out):
            outdir.check_replaceable(out)
            v = verify_machine(machine, opts, timer)
            res = single.BuildResult.of(v.verified(), out)
            t0 = time.perf_counter()
            with outdir.Staging(out) as tmp:
                rep = timer("write", lambda: single._write_all(res, tmp))
                rep["design"]["sha256"] = v.machine.source_sha256
                rep["design"]["kind"] = "machine"
                rep["machine"] = machine_entry(v)
                timer.progress.close()
                times = {**timer.times, "write": time.perf_counter() - t0}
                rep["timings"] = {k: round(t, 4) for k, t in times.items()}
                (tmp / "report.json").write_text(json.dumps(rep, indent=1) + "\n",
                                                 encoding="utf-8")
        files = {k: x["sha256"] for k, x in rep["files"].items()}
        return MachineBuildResult(v, out, files, rep, dict(times))
    finally:
        timer.progress.close()
