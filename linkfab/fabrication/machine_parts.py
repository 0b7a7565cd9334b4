"""Parts of a machine: the modules' parts (`parts.make_parts` on the machine's linkage),
the built-up crankshaft, the frame plates, the standoffs and the motor.

The crankshaft, as real walkers build it:

- ``m<k>_web0`` / ``m<k>_web1`` (kind "shaft-web"): a crank web at each face of module
  k, a stadium from the journal to the throw, with a hole of the journal's profile (the
  motor shaft's D or double D, grown by `shaft_clearance`) whose flat points the same
  way in every web: the web's arm sits at the module's phase from it, so the webs lock
  the modules to the shaft at their phases;
- ``throw-m<k>`` (kind "throw"): the throw pin carrying the module's legs between its
  webs, a steel dowel glued (or pressed) flush into both webs;
- ``shaft-J0`` (kind "shaft"): the motor's own shaft, through frame0 into m1_web0;
  ``journal-J<k>`` (kind "journal"): a D rod from module k's web1 through the bearing
  hole of frame k into module k+1's web0; the last one ends in the top frame.

The frame plates ``frame<k>`` (kind "frame"): the rounded hull of their holes: the
journal's bearing, the through-axles, the posts of the module above (fixed pivots glued
into it, with an e-clip at their free end: ``post-<joint>``, ``clip-<joint>``), the
standoffs, and in frame0 the motor's mounting holes. The standoffs: a tube between every
two plates (``standoff-<S>-<k>``, kind "standoff") on a bolt through all of them (the
pin ``pin-<S>`` with its head and nut outside the stack). The motor body (kind "motor")
hangs under frame0, screwed to it with countersunk screws from inside (heads flush).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from linkfab.errors import stage
from linkfab.fabrication.mount import SCREW_DIAMETERS, MachinePart, motor_mount, motor_parts
from linkfab.fabrication.parts import (
    MATERIALS,
    PIN_MATERIAL,
    Hole,
    Part,
    PartSet,
    Profile,
    layer_z,
    make_parts,
)
from linkfab.layering.result import Layering
from linkfab.model.design import shaft_hole
from linkfab.model.hardware import fastener, keepout_layers
from linkfab.model.machine import Machine
from linkfab.model.motors import MOTORS

__all__ = ["CHECK_KINDS", "SCREW_DIAMETERS", "CheckPart", "MachinePart", "check_view",
           "machine_parts", "post_reach", "shaft_reach"]

CHECK_KINDS = {"standoff": "hardware", "motor": "hardware", "post": "pin", "throw": "pin"}
"""How the 3D check sees the machine's own kinds: bought parts that bear on the parts at
their joint (a standoff tube on the plates, the motor on frame0) as "hardware", pins
through holes as "pin"; the webs, journals and the motor shaft turn with their web."""


@dataclass(frozen=True)
class CheckPart:
    """What the 3D check reads of a part (see CHECK_KINDS)."""

    name: str
    kind: str
    component: str | None
    joint: str | None
    solid: Any


def check_view(parts) -> list[CheckPart]:
    """The parts as the interference check sees them."""
    return [CheckPart(p.name, CHECK_KINDS.get(p.kind, p.kind), p.component, p.joint, p.solid)
            for p in parts]


def post_reach(fab) -> int:
    """Layers a post's e-clip reaches above its top part (the post is flush in its frame
    below: it reaches nothing there)."""
    return keepout_layers(fab, _clip(fab))[1]


def _clip(fab):
    try:
        return fastener(fab, "rod-clip")
    except ValueError:  # no e-clip for this pin: the design's own fastener's head
        return fastener(fab)


def shaft_reach(machine: Machine, layering: Layering) -> tuple[float, float]:
    """(the shaft length the stack needs from the motor's face to the far face of
    m1_web0, the motor's free shaft length), mm."""
    fab = machine.fabrication
    web = machine.modules[0].webs[0]
    need = layer_z(fab, layering.layer[web])[1] - layer_z(fab, layering.layer["frame0"])[0]
    return need, machine.drive.shaft.length


# -- the parts -------------------------------------------------------------------------------


def machine_parts(machine: Machine, layering: Layering, *, material: str | None = None,
                  ) -> PartSet:
    """Every part of the machine on the layers of `layering` (see the module docstring).

    Returns:
        A PartSet of the machine's linkage: the modules' parts as `make_parts` makes them
        (bars, plates, pins, spacers), the crankshaft, frames, standoffs, posts and motor
        in their place; its `fasteners()` are the bolt heads and nuts of the pins (leg
        pins, axles, standoff bolts).
    Raises:
        DesignError: holes of a frame plate too close together (naming the plate).
    """
    lk = machine.linkage
    fab = lk.fabrication
    material = material or MATERIALS[fab.process]
    base = make_parts(lk, layering, material=material, motor=False, mounts=False)
    webs = {w: m for m in machine.modules for w in m.webs}
    throws = {m.throw: m for m in machine.modules}
    posts = set(machine.posts)
    standoffs = set(machine.standoffs)
    journals = set(machine.journals)
    flat = _flat_angle(machine)
    out: list[Part] = []
    for p in base:
        if p.kind == "frame":
            out.append(_frame(machine, p, layering, material))
        elif p.component in webs:
            out.append(_web(machine, p, webs[p.component], flat, material))
        elif p.kind in ("pin", "shaft") and p.joint in journals:
            out.append(_journal(machine, p, layering, flat))
        elif p.kind == "pin" and p.joint in throws:
            out.append(_throw(machine, p))
        elif p.kind == "pin" and p.joint in posts:
            out += _post(machine, p, layering)
        elif p.kind == "spacer" and p.joint in standoffs:
            continue  # the standoff tubes hold the plates apart
        elif p.kind == "spacer" and p.joint == machine.journals[-1]:
            out.append(_ring(machine, p, lk.drive.shaft.diameter + fab.clearance, material))
        else:
            out.append(p)
    out += _standoffs(machine, layering, material)
    mount = motor_mount(lk, angle=0.0)  # as `place_standoffs` kept it clear
    if mount is not None:
        out += motor_parts(lk, layering, mount, body_kind="motor", listed=True)
    return PartSet(tuple(out), lk, layering)


def _extrude(prof: Profile, name: str, z0: float, h: float) -> Any:
    import build123d as bd

    with stage("parts", f"part '{name}'"):
        s = bd.Pos(0, 0, z0) * bd.extrude(prof.face(), h)
    s.label = name
    return s


def _flat(p: Part, prof: Profile, kind: str, material: str, **kw) -> Part:
    return replace(p, kind=kind, profile=prof, material=material,
                   solid=_extrude(prof, p.name, p.z[0], p.z[1] - p.z[0]), **kw)


def _flat_angle(machine: Machine) -> float:
    """The direction (radians) of the journal's flat in the assembly at sample 0: module
    1's throw, as the motor shaft's flat sits in a plain crank."""
    lk = machine.linkage
    m = machine.modules[0]
    a = lk.initial[lk.joint_index(m.throw)] - np.array(machine.axis)
    return math.atan2(a[1], a[0])


def _web(machine: Machine, p: Part, module, flat: float, material: str) -> Part:
    lk = machine.linkage
    fab = lk.fabrication
    J, A = lk.components[p.component].joints
    pj = tuple(float(v) for v in lk.initial[lk.joint_index(J)])
    pa = tuple(float(v) for v in lk.initial[lk.joint_index(A)])
    d, off = shaft_hole(lk)
    holes = (Hole(pj, d, "shaft", J, off, flat), Hole(pa, fab.hole_diameter, "pin", A))
    where = f"{machine.source}: {module.label}: crank web '{p.name}'"
    prof = Profile.around(np.array([pj, pa]), fab.bar_width / 2, holes, where)
    prof.check_web()
    ang = math.degrees(math.atan2(pa[1] - pj[1], pa[0] - pj[0]) - flat) % 360
    return _flat(p, prof, "shaft-web", material,
                 description=f"crank web of module {module.index}: its arm at "
                             f"{ang:.1f}° ccw from the journal's flat")


def _frame(machine: Machine, p: Part, layering: Layering, material: str) -> Part:
    lk = machine.linkage
    fab = lk.fabrication
    comp = lk.components[p.component]
    holes, pts = [], []
    shaft = lk.drive.shaft
    for j in comp.joints:
        c = tuple(float(v) for v in lk.initial[lk.joint_index(j)])
        d = shaft.diameter + fab.clearance if j in machine.journals else fab.hole_diameter
        holes.append(Hole(c, d, "pin", j))
        pts.append(c)
    what = "bearing, axles, posts, standoffs"
    mount = motor_mount(lk, angle=0.0)
    if mount is not None and p.component == mount.frame:
        m = mount.motor
        for x, y in mount.holes:
            c = (float(x), float(y))
            holes.append(Hole(c, mount.hole_diameter, "mount"))
            pts.append(c)
        pts += [tuple(v) for v in mount.box]  # the plate covers the motor's face
        what += f", {m.title} mount ({len(m.mount)} x {m.screw} countersunk)"
    where = f"{machine.source}: frame plate '{p.name}'"
    prof = Profile.around(np.array(pts), fab.bar_width / 2, tuple(holes), where)
    prof.check_web()
    return _flat(p, prof, "frame", material, description=f"frame plate: {what}")


def _d_rod(x: float, y: float, z0: float, z1: float, shaft, flat: float, label: str) -> Any:
    """A round rod of the shaft's diameter with its flat(s) at `flat`, from z0 to z1."""
    import build123d as bd

    r = shaft.diameter / 2
    with stage("parts", f"part '{label}'"):
        face = bd.Circle(r)
        off = shaft.flat_offset
        if off is not None:
            deg = math.degrees(flat)
            for k in range(shaft.flats):
                cut = bd.Rot(0, 0, deg + 180 * k) * bd.Pos(off + r, 0) * bd.Rectangle(2 * r,
                                                                                       4 * r)
                face = face - cut
        s = bd.Pos(x, y, z0) * bd.extrude(face, z1 - z0)
    s.label = label
    return s


def _d_area(shaft) -> float:
    r = shaft.diameter / 2
    a = math.pi * r * r
    if shaft.flat_offset is not None:
        f = shaft.flat_offset
        a -= shaft.flats * (r * r * math.acos(f / r) - f * math.sqrt(r * r - f * f))
    return a


def _journal(machine: Machine, p: Part, layering: Layering, flat: float) -> Part:
    """The motor shaft (J0), a journal between two modules, or the journal's end in the
    top frame: a D rod keyed into the webs, turning with them."""
    lk = machine.linkage
    fab = lk.fabrication
    shaft = lk.drive.shaft
    k = machine.journals.index(p.joint)
    n = len(machine.modules)
    x, y = machine.axis
    if k == 0:
        web = machine.modules[0].webs[0]
        z0 = layer_z(fab, layering.layer[machine.frames[0]])[0]
        z1 = layer_z(fab, layering.layer[web])[1]
        name, kind = f"shaft-{p.joint}", "shaft"
        m = MOTORS.get(lk.drive.motor or "")
        owner = m.title if m else f"the motor ({shaft.text})"
        cut = (f", cut to {z1 - z0:.1f} mm" if shaft.length > z1 - z0 + 1e-9 else "")
        desc = (f"the output shaft of {owner}: {z1 - z0:.1f} mm of its {shaft.length:g} mm "
                f"through frame0 into m1_web0{cut}")
        hw: tuple = ()
    else:
        below = machine.modules[k - 1].webs[1]
        web = machine.modules[k].webs[0] if k < n else below
        z0 = layer_z(fab, layering.layer[below])[0]
        z1 = layer_z(fab, layering.layer[web if k < n else machine.frames[k]])[1]
        name, kind = f"journal-{p.joint}", "journal"
        into = (f"into {machine.modules[k].webs[0]}" if k < n
                else f"ending in the bearing of {machine.frames[k]}")
        desc = (f"journal: {shaft.text} rod {z1 - z0:.1f} mm, from {below} through "
                f"{machine.frames[k]} {into}")
        hw = ((f"{shaft.text} rod, cut to {z1 - z0:.1f} mm", 1),)
    solid = _d_rod(x, y, z0, z1, shaft, flat, name)
    lo = min(layering.layer[below] if k else layering.layer[machine.frames[0]],
             layering.layer[web])
    hi = max(layering.layer[web], layering.layer[machine.frames[k]])
    return MachinePart(name=name, kind=kind, component=web, joint=p.joint, solid=solid,
                       layer=lo, layers=(lo, hi), z=(z0, z1), material=PIN_MATERIAL,
                       length=z1 - z0, diameter=shaft.diameter, description=desc,
                       hardware=hw, nominal_volume=_d_area(shaft) * (z1 - z0))


def _throw(machine: Machine, p: Part) -> Part:
    m = next(m for m in machine.modules if m.throw == p.joint)
    d = machine.fabrication.pin_diameter
    L = p.z[1] - p.z[0]
    return replace(p, name=f"throw-{m.prefix}", kind="throw",
                   description=(f"throw pin of module {m.index}: Ø{d:g} x {L:.1f} mm steel "
                                f"dowel, glued (or pressed) flush into {m.webs[0]} and "
                                f"{m.webs[1]}"),
                   hardware=((f"Ø{d:g} x {L:.1f} mm steel dowel pin ISO 8734", 1),))


def _post(machine: Machine, p: Part, layering: Layering) -> list[Part]:
    """A fixed pivot of one module: a steel post glued into its frame plate, its parts
    held by an e-clip at the free end; or, held at both ends (`Machine.two_sided`), a
    dowel glued flush into both plates of the module."""
    fab = machine.fabrication
    lk = machine.linkage
    frame = next(f for f in machine.frames if p.joint in lk.components[f].joints)
    d = fab.pin_diameter
    L = p.z[1] - p.z[0]
    if p.joint in machine.two_sided:  # held by both plates of its module
        other = [f for f in machine.frames if p.joint in lk.components[f].joints][-1]
        return [replace(p, kind="post", name=f"post-{p.joint}",
                        description=(f"fixed pivot held at both ends: Ø{d:g} x {L:.1f} mm "
                                     f"steel dowel glued flush into {frame} and {other}"),
                        hardware=((f"Ø{d:g} x {L:.1f} mm steel dowel pin ISO 8734", 1),))]
    f = _clip(fab)
    L += f.head.height
    clip = "e-clip DIN 6799" if f.kind == "rod-clip" else f"{f.size} {f.kind} head"
    post = replace(p, kind="post", name=f"post-{p.joint}",
                   description=(f"fixed pivot post: Ø{d:g} x {L:.1f} mm steel pin glued "
                                f"flush into {frame}, {clip} at its free end"),
                   hardware=((f"Ø{d:g} x {L:.1f} mm steel pin with a groove at one end", 1),
                             (f"{clip} for a Ø{d:g} mm pin", 1)))
    if layering.layer[frame] == p.layers[0]:
        z0, z1 = p.z[1], p.z[1] + f.head.height  # glued into the frame below it
    else:
        z0, z1 = p.z[0] - f.head.height, p.z[0]  # into the frame above it
    name = f"clip-{p.joint}"
    clip = MachinePart(name=name, kind="hardware", component=None, joint=p.joint,
                       solid=_cylinder(*_xy(lk, p.joint), z0, z1, f.head.diameter / 2, name),
                       layer=p.layers[1], layers=p.layers, z=(z0, z1), material=PIN_MATERIAL,
                       length=z1 - z0, diameter=f.head.diameter,
                       description=f"e-clip of post {p.joint}")
    return [post, clip]


def _ring(machine: Machine, p: Part, bore: float, material: str) -> Part:
    c = p.profile.holes[0].center
    prof = Profile(np.array([c]), machine.fabrication.bar_width / 2,
                   (Hole(c, bore, "pin", p.joint),), p.profile.where)
    return _flat(p, prof, "spacer", material)


def _xy(lk, joint: str) -> tuple[float, float]:
    x, y = lk.initial[lk.joint_index(joint)]
    return float(x), float(y)


def _cylinder(x: float, y: float, z0: float, z1: float, r: float, label: str,
              bore: float = 0.0) -> Any:
    import build123d as bd

    align = (bd.Align.CENTER, bd.Align.CENTER, bd.Align.MIN)
    with stage("parts", f"part '{label}'"):
        s = bd.Cylinder(r, z1 - z0, align=align)
        if bore > 0:
            s = s - bd.Cylinder(bore / 2, z1 - z0, align=align)
        s = bd.Pos(x, y, z0) * s
    s.label = label
    return s


def _standoffs(machine: Machine, layering: Layering, material: str) -> list[Part]:
    """A tube on each standoff bolt between every two frame plates."""
    lk = machine.linkage
    fab = lk.fabrication
    od, bore = fab.bar_width, fab.hole_diameter
    bought = fab.process == "laser"
    out = []
    for s in machine.standoffs:
        x, y = _xy(lk, s)
        for k in range(1, len(machine.frames)):
            la, lb = layering.layer[machine.frames[k - 1]], layering.layer[machine.frames[k]]
            z0, z1 = layer_z(fab, la)[1], layer_z(fab, lb)[0]
            name = f"standoff-{s}-{k}"
            what = (f"standoff tube Ø{od:g}/Ø{bore:g} mm x {z1 - z0:.1f} mm" if bought
                    else f"printed standoff tube Ø{od:g}/Ø{bore:g} mm x {z1 - z0:.1f} mm")
            out.append(MachinePart(
                name=name, kind="standoff", component=None, joint=s,
                solid=_cylinder(x, y, z0, z1, od / 2, name, bore), layer=la,
                layers=(la, lb), z=(z0, z1),
                material="aluminium" if bought else MATERIALS[fab.process],
                length=z1 - z0, diameter=od,
                description=f"{what}, between {machine.frames[k - 1]} and {machine.frames[k]}",
                hardware=((what, 1),) if bought else (),
                nominal_volume=math.pi / 4 * (od * od - bore * bore) * (z1 - z0)))
    return out
