"""Parts stage: every component, pin and spacer of a layered linkage as a build123d solid.

Each component becomes one flat solid of `thickness` on its layer, z0 = layer·(thickness +
layer_gap): a bar is the stadium of `bar_width` around its two joints, a plate the convex
hull of its joints grown by bar_width/2, both with holes of pin_diameter + clearance at
the joints that are pins (a joint of one component only is a point, not a hole). A
motor-driven component is a crank with a D-shaped motor-shaft hole at the motor joint; a
fixed component is a frame plate with mounting holes besides its pivots. Every pin spans
exactly the layers it joins; a spacer ring fills each empty layer a pin crosses, so the
stack cannot collapse.

Outlines are exact: a `Profile` is the convex hull of K points grown by a radius (lines
and arcs), minus its holes. The same Profile gives the build123d solid, the laser cut
(grown by kerf/2) and the DXF/SVG drawing, so every file describes one geometry.
Solids are placed in assembly coordinates at the initial configuration x̄ (sample 0 for
a motor phase of 0): x-y in the design plane, z on the part's layer.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any

import numpy as np

from linkfab.errors import DesignError, stage
from linkfab.fabrication.profile import (  # noqa: F401  (public here too)
    Arc,
    Hole,
    Line,
    Profile,
    hole_segments,
)
from linkfab.kinematics.motion import simulate
from linkfab.layering.result import Layering
from linkfab.model.design import Fabrication, Linkage, shaft_hole
from linkfab.model.geometry import component_frames, convex_hull, polygon_distance
from linkfab.model.motors import MOTORS

KINDS = ("bar", "plate", "crank", "frame", "pin", "shaft", "spacer", "hardware")
FLAT_KINDS = ("bar", "plate", "crank", "frame", "spacer")
MATERIALS = {"laser": "plywood", "fdm": "PLA"}
PIN_MATERIAL = "steel"
# MIN_WEB: mm of material required between two holes of one part and around every hole
# (defined with the design limits, which refuse files that break them)


# -- parts ----------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Part:
    """One fabricated part (or one standard part of the BOM).

    Attributes:
        name: unique, file-safe name (the component's name for components,
            ``pin-<joint>``, ``shaft-<joint>``, ``spacer-<joint>-<layer>``).
        kind: one of KINDS.
        component: the component it is made from, or None (pins, shafts, spacers).
        joint: pins, shafts, spacers: the joint they sit on (they move by that joint's
            translation); None for components (they move by the component's rigid frame,
            `geometry.component_frames`).
        solid: build123d solid in assembly coordinates at x̄: x-y in the design plane,
            z in `z`.
        layer: the layer of a flat part; for pins and shafts the lowest layer they span.
        layers: (lowest, highest) layer the part spans.
        z: (z_min, z_max) in mm.
        quantity: how many to make (1: every part is listed separately).
        material: e.g. "plywood", "PLA", "steel".
        thickness: sheet thickness of flat parts (mm), None for pins and shafts.
        length: pins and shafts: length along z (mm); None for flat parts.
        diameter: pins and shafts: nominal diameter (mm); None for flat parts.
        profile: flat parts: the outline and holes in the design plane; None otherwise.
        description: standard parts: what to buy (e.g. the bolt, nut and washers).
        hardware: standard parts: ((item, quantity), ...) for the purchase list.
        fused: print-in-place (printed pins and their caps): the name of the flat part
            they are printed as one body with (`PartSet.bodies`); None otherwise.
    """

    name: str
    kind: str
    component: str | None
    joint: str | None
    solid: Any
    layer: int
    layers: tuple[int, int]
    z: tuple[float, float]
    quantity: int = 1
    material: str = ""
    thickness: float | None = None
    length: float | None = None
    diameter: float | None = None
    profile: Profile | None = None
    description: str = ""
    hardware: tuple[tuple[str, int], ...] = ()
    fused: str | None = None

    @property
    def flat(self) -> bool:
        """Whether the part is cut or printed flat (it has a Profile)."""
        return self.profile is not None

    @property
    def volume(self) -> float:
        """Nominal volume in mm³, from the exact profile (flat parts) or the cylinder."""
        h = self.z[1] - self.z[0]
        if self.profile is not None:
            return self.profile.area * h
        return math.pi * (self.diameter or 0.0) ** 2 / 4 * h


@dataclass(frozen=True, eq=False)
class PartSet(Sequence[Part]):
    """Every part of a layered linkage, in a stable order: components (file order), then
    pins and shafts (joint order), then spacers. Index by position or by part name."""

    parts: tuple[Part, ...]
    linkage: Linkage
    layering: Layering

    def __len__(self) -> int:
        return len(self.parts)

    def __iter__(self) -> Iterator[Part]:
        return iter(self.parts)

    def __getitem__(self, key):  # type: ignore[override]
        if isinstance(key, str):
            for p in self.parts:
                if p.name == key:
                    return p
            raise KeyError(key)
        return self.parts[key]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parts)

    @property
    def flat(self) -> tuple[Part, ...]:
        """Parts cut from sheet or printed flat (components and spacers)."""
        return tuple(p for p in self.parts if p.flat)

    @property
    def components(self) -> tuple[Part, ...]:
        return tuple(p for p in self.parts if p.component is not None)

    @property
    def pins(self) -> tuple[Part, ...]:
        """Pins and motor shafts."""
        return tuple(p for p in self.parts if p.kind in ("pin", "shaft"))

    @property
    def spacers(self) -> tuple[Part, ...]:
        return tuple(p for p in self.parts if p.kind == "spacer")

    def fasteners(self) -> tuple[Part, ...]:
        """The hardware solids of the 3D check (`_fasteners`), made once per PartSet: the
        check, the assembly, the report and the preview use the same solids (and so the
        same meshes)."""
        return self._fasteners

    @cached_property
    def _fasteners(self) -> tuple[Part, ...]:
        """The hardware at every pin (not motor shafts) as solids, for the 3D check: the
        two ends of each pin's own fastener kind (`hardware.End`): above the pin its head
        (``head-<joint>``: a bolt head on its washer, a Chicago screw's head, a clip, a
        printed cap), below it the other end (``nut-<joint>``: washer, nut and bolt end as
        long as bought or cut, a post flange, a clip, a rivet's set end), the other way
        round for the pins in the layering's `heads_down`; each a cylinder of its widest
        diameter (a hex nut's across corners), moving with its joint. Not fabricated: the
        BOM lists them with the pins (a printed cap is printed with its pin's body,
        `bodies`). An end of zero height (a printed pin's fused foot) has no solid."""
        down = self.layering.heads_down
        out = []
        for pin in self.parts:
            if pin.kind != "pin":
                continue
            f = self.linkage.fastener(pin.joint)
            x, y = (float(v) for v in self.linkage.initial[self.linkage.joint_index(pin.joint)])
            z0, z1 = pin.z
            head, nut = f.head, f.nut
            below = f.reach_below(z1 - z0)
            if pin.joint in down:  # head down, nut up
                bodies = ((f"head-{pin.joint}", z0 - head.height, z0, head.diameter),
                          (f"nut-{pin.joint}", z1, z1 + below, nut.diameter))
            else:
                bodies = ((f"head-{pin.joint}", z1, z1 + head.height, head.diameter),
                          (f"nut-{pin.joint}", z0 - below, z0, nut.diameter))
            material = PIN_MATERIAL if f.bought else pin.material
            for name, za, zb, d in bodies:
                if zb - za <= 1e-9:
                    continue
                out.append(Part(name=name, kind="hardware", component=None, joint=pin.joint,
                                solid=_cylinder(x, y, za, zb, d / 2, name), layer=pin.layer,
                                layers=pin.layers, z=(za, zb), material=material,
                                length=zb - za, diameter=d, description=f.size,
                                fused=pin.fused))
        return tuple(out) + self.mount_screws() + self._tools(out)

    def mount_screws(self) -> tuple[Part, ...]:
        """The frames' mounting screws in their tubes (`_mount_screws`), made once."""
        return self._mount_screws

    @cached_property
    def _mount_screws(self) -> tuple[Part, ...]:
        """Under a frame above the lowest layer, each mounting screw in its standoff tube
        down to the base at z = 0 (``mount-<frame>-<k>``: a cylinder of bar_width, kind
        "hardware", component the frame), for the 3D check, when every hole of the frame
        keeps its tube MOUNT_MARGIN from what lies under it: the moving parts over the
        cycle, the fixed ones at x̄. A frame that cannot be mounted so gets none."""
        lk, fab = self.linkage, self.linkage.fabrication
        frames = [p for p in self.parts if p.kind == "frame" and p.profile is not None
                  and p.z[0] > 1e-9 and any(h.kind == "mount" for h in p.profile.holes)]
        if not frames:
            return ()
        moving = {p.component: p.profile for p in self.parts if p.component is not None
                  and p.profile is not None and not lk.components[p.component].fixed}
        under = Under(lk, self.layering, moving)
        need = fab.bar_width / 2 + MOUNT_MARGIN
        out = []
        for p in frames:
            holes = [h for h in p.profile.holes if h.kind == "mount"]
            q = np.array([h.center for h in holes])
            if np.any(under.clearance(p.component, q) < need - 1e-9):
                continue
            lower = [f for f in self.parts if f.kind == "frame" and f.profile is not None
                     and f.layer < p.layer]
            if any(np.any(polygon_distance(q[:, None, :], f.profile.points[None])
                          - f.profile.radius < need - 1e-9) for f in lower):
                continue  # (a tube through a frame under this one)
            m = max(2, round(fab.pin_diameter))  # the metric screw of the pins' size
            need = p.z[1] + MOUNT_DEPTH
            L = next((s for s in MOUNT_SCREW_LENGTHS if s >= need - 1e-9), math.ceil(need))
            screw = f"M{m}x{L} countersunk screw DIN 965"
            tube = (f"standoff tube Ø{fab.bar_width:g}/Ø{m + fab.clearance:g} x "
                    f"{p.z[0]:.1f} mm")
            for k, h in enumerate(holes, 1):
                name = f"mount-{p.name}-{k}"
                x, y = h.center
                out.append(Part(name=name, kind="hardware", component=p.component,
                                joint=None, solid=_cylinder(x, y, 0.0, p.z[0],
                                                            fab.bar_width / 2, name),
                                layer=0, layers=(0, p.layer), z=(0.0, p.z[0]),
                                material=PIN_MATERIAL, length=p.z[0],
                                diameter=fab.bar_width,
                                description=(f"mounting screw of {p.name} ({screw}, flush in "
                                             f"its countersunk hole, {MOUNT_DEPTH:g} mm into "
                                             f"the base) in a {tube}"),
                                hardware=((screw, 1), (tube, 1))))
        return tuple(out)

    def bodies(self) -> dict[str, tuple[Part, ...]]:
        """Print-in-place: the bodies to print, body name -> its parts: every flat part
        (component or spacer), with the printed pins fused to it and their caps
        (`Part.fused`). Bought pins and shafts are not printed."""
        out: dict[str, list[Part]] = {p.name: [p] for p in self.flat}
        for p in (*self.pins, *self.fasteners()):
            if p.fused is not None:
                out[p.fused].append(p)
        return {k: tuple(v) for k, v in out.items()}

    def _tools(self, hardware: Sequence[Part]) -> tuple[Part, ...]:
        """Each tool (``tool-<name>``) as a cylinder of its diameter moving with its
        joint, from the paper (a layer gap under the lowest part or bolt end) up through
        its part, to its part's top: the path the layering keeps clear. (Above its part
        the tool is not guarded: parts above may cross over it.)"""
        lk, fab = self.linkage, self.linkage.fabrication
        if not lk.tools:
            return ()
        paper = min(p.z[0] for p in (*self.parts, *hardware)) - fab.layer_gap
        out = []
        for t in lk.tools:
            carrier = next(p for p in self.parts if p.component is not None
                           and t.joint in lk.components[p.component].joints)
            x, y = (float(v) for v in lk.initial[lk.joint_index(t.joint)])
            top = carrier.z[1]
            name = f"tool-{t.name}"
            out.append(Part(name=name, kind="hardware", component=None, joint=t.joint,
                            solid=_cylinder(x, y, paper, top, t.diameter / 2, name),
                            layer=carrier.layer, layers=carrier.layers, z=(paper, top),
                            material="tool", length=top - paper, diameter=t.diameter,
                            description=f"tool '{t.name}' Ø{t.diameter:g} mm"))
        return tuple(out)


def layer_z(fab: Fabrication, layer: int) -> tuple[float, float]:
    """(z0, z1) of a layer: z0 = layer·(thickness + layer_gap), z1 = z0 + thickness."""
    z0 = layer * (fab.thickness + fab.layer_gap)
    return z0, z0 + fab.thickness


def make_parts(linkage: Linkage, layering: Layering, *, material: str | None = None,
               servo: bool = False, motor: bool = True, mounts: bool = True) -> PartSet:
    """Build every part of `linkage` on the layers of `layering`.

    Args:
        linkage: the design; parts are placed at its initial configuration x̄.
        layering: the stack (``.layer``: component -> layer index, ``.pins``: joint ->
            (lowest, highest) layer, ``.heads_down``).
        material: material of the flat parts (default: plywood for laser, PLA for fdm).
        servo: the input only rocks: a servo with a horn drives it (the BOM says so).
        motor: mount a catalogue motor (`fabrication.mount.with_motor`: screw holes in
            the frame, the body and screws as parts); a machine mounts its own.
        mounts: place the frames' mounting holes clear of the parts under them
            (`_mount_points`); a machine's frame plates carry standoffs instead.
    Returns:
        The PartSet: one part per component, one pin (or motor shaft) per pin joint, one
        spacer ring per empty layer crossed by a pin.
    Raises:
        DesignError: a component has no layer, or two holes of a part overlap.
    """
    fab = linkage.fabrication
    material = material or MATERIALS[fab.process]
    layer_of = dict(layering.layer)
    missing = [c for c in linkage.components if c not in layer_of]
    if missing:
        raise DesignError(f"{linkage.source}: layering gives no layer to component '{missing[0]}'")
    names = _NameBook()
    motor_of = {m.drives: m for m in linkage.motors}
    motor_joints = {m.joint for m in linkage.motors}

    profiles = component_profiles(linkage, layering if mounts else None)
    spans = _pin_spans(linkage, layering, layer_of)
    bases = _fused_bases(linkage, layering, spans, layer_of)
    part_of: dict[str, str] = {}
    parts: list[Part] = []
    for comp in linkage.components.values():
        prof = _fused_solid(profiles[comp.name], comp.name, bases)
        kind = (
            "frame"
            if comp.fixed
            else "crank"
            if comp.name in motor_of
            else ("bar" if len(comp.joints) == 2 else "plate")
        )
        L = layer_of[comp.name]
        part_of[comp.name] = names.take(comp.name)
        parts.append(
            _flat_part(part_of[comp.name], kind, comp.name, None, prof, L, fab, material)
        )

    spacers: list[Part] = []
    for j in linkage.pins:
        lo, hi = spans[j]
        z0, z1 = layer_z(fab, lo)[0], layer_z(fab, hi)[1]
        x, y = (float(v) for v in linkage.initial[linkage.joint_index(j)])
        shaft = j in motor_joints
        kind = "shaft" if shaft else "pin"
        if shaft:
            desc, hw = _shaft_text(linkage, z1 - z0, servo)
            diameter, pin_material = linkage.drive.shaft.diameter, PIN_MATERIAL
        else:
            f = linkage.fastener(j)
            desc, hw = f.bom(z1 - z0)
            diameter = fab.pin_diameter
            pin_material = PIN_MATERIAL if f.bought else material
        base = bases.get(j)  # print-in-place: (layer, component) the pin is fused to
        if base is not None:  # ... and through the layer gap to its cap
            up = j not in layering.heads_down
            z0, z1 = (z0, z1 + fab.layer_gap) if up else (z0 - fab.layer_gap, z1)
            desc += (", fused to the lowest part" if up else
                     ", fused to the top part, cap below")
        elif j in layering.heads_down:
            desc += ", head down (nut on top)"
        name = names.take(f"{kind}-{j}")
        parts.append(
            Part(
                name=name,
                kind=kind,
                component=None,
                joint=j,
                solid=_cylinder(x, y, z0, z1, diameter / 2, name),
                layer=lo,
                layers=(lo, hi),
                z=(z0, z1),
                material=pin_material,
                length=z1 - z0,
                diameter=diameter,
                description=desc,
                hardware=hw,
                fused=None if base is None or base[1] is None else part_of[base[1]],
            )
        )
        pin_at = len(parts) - 1
        used = {layer_of[c] for c in linkage.components_of(j)}
        for L in range(lo, hi + 1):
            if L in used:
                continue
            bore = diameter + fab.clearance  # a pin's hole; a motor shaft's, running free
            fuse = base == (L, None)  # a printed pin fused to the spacer at its end: no hole
            ring = Profile(
                np.array([[x, y]]), fab.bar_width / 2,
                () if fuse else (Hole((x, y), bore, "pin", j),),
                f"{linkage.source}: spacer at joint '{j}' on layer {L}",
            )
            spacers.append(
                _flat_part(names.take(f"spacer-{j}-{L}"), "spacer", None, j, ring, L, fab, material)
            )
            if fuse:
                parts[pin_at] = replace(parts[pin_at], fused=spacers[-1].name)
    ps = PartSet(tuple(parts + spacers), linkage, layering)
    if not motor:
        return ps
    from linkfab.fabrication.mount import with_motor  # (mount builds on this module)

    return with_motor(ps)  # a catalogue motor: its mount on the frame, body and screws


def printed_pins(linkage: Linkage) -> tuple[str, ...]:
    """The pins printed in place (fastener "printed", not motor shafts), in joint order."""
    shafts = {m.joint for m in linkage.motors}
    return tuple(j for j in linkage.pins
                 if j not in shafts and linkage.fastener(j).kind == "printed")


def _fused_bases(linkage: Linkage, layering: Layering, spans: Mapping[str, tuple[int, int]],
                 layer_of: Mapping[str, int]) -> dict[str, tuple[int, str | None]]:
    """Print-in-place: printed pin -> (layer, component) of the part it is fused to: the
    lowest layer of its span (the highest for a pin in `heads_down`: its cap below), the
    component on that layer, or None for a spacer there."""
    out = {}
    for j in printed_pins(linkage):
        lo, hi = spans[j]
        L = hi if j in layering.heads_down else lo
        on = [c for c in linkage.components_of(j) if layer_of[c] == L]
        out[j] = (L, on[0] if on else None)
    return out


def _fused_solid(prof: Profile, component: str,
                 bases: Mapping[str, tuple[int, str | None]]) -> Profile:
    """The profile without its holes at the printed pins fused to `component`: the pin
    grows out of solid material."""
    fused = {j for j, (_, c) in bases.items() if c == component}
    if not fused:
        return prof
    return replace(prof, holes=tuple(h for h in prof.holes
                                     if not (h.kind == "pin" and h.joint in fused)))


def component_profiles(linkage: Linkage, layering: Layering | None = None) -> dict[str, Profile]:
    """component -> its outline and holes in the design plane at x̄: the cut that
    `make_parts` extrudes and the sheets draw, without the CAD kernel (for figures and
    animations). With the `layering`, a frame's mounting holes keep clear of the parts
    on the layers below it (`_mount_points`); without it, of none."""
    pin_joints = set(linkage.pins)
    motor_of = {m.drives: m for m in linkage.motors}
    out = {c: _component_profile(linkage, c, pin_joints, motor_of.get(c))
           for c, comp in linkage.components.items() if not comp.fixed}
    under = None
    if layering is not None and any(
            layering.layer[d] < layering.layer[c] for c, comp in linkage.components.items()
            if comp.fixed for d in out):
        under = Under(linkage, layering, out)
    for c, comp in linkage.components.items():
        if comp.fixed:
            out[c] = _component_profile(linkage, c, pin_joints, motor_of.get(c), under)
    return {c: out[c] for c in linkage.components}


class Under:
    """What lies under the frames of a layered design, for their mounting holes: the
    moving parts' real outlines over the cycle (at most MOUNT_POSES poses) and the fixed
    parts' at x̄, each on its layer."""

    def __init__(self, linkage: Linkage, layering: Layering, profiles: Mapping[str, Profile]):
        self.linkage, self.layering, self.profiles = linkage, layering, profiles
        m = simulate(linkage, strict=False)
        pos = m.positions[::max(1, -(-m.samples // MOUNT_POSES))]
        self.frames = component_frames(linkage, pos)  # (n, C, 2, 3)
        self.index = {c: k for k, c in enumerate(linkage.components)}

    def clearance(self, frame: str, q: np.ndarray) -> np.ndarray:
        """The least distance from each point (M, 2) to the outline of any moving part on
        a layer under `frame`, over the cycle (NaN poses left out), shape (M,); inf when
        none lies under it."""
        lf = self.layering.layer[frame]
        q = np.asarray(q, float).reshape(-1, 2)
        best = np.full(len(q), np.inf)
        for c, prof in self.profiles.items():
            if self.layering.layer[c] >= lf:
                continue
            T = self.frames[:, self.index[c]]  # (n, 2, 3)
            P = np.einsum("nij,hj->nhi", T[..., :2], prof.points) + T[:, None, :, 2]
            P = P[np.all(np.isfinite(P), axis=(1, 2))]
            if not len(P):
                continue
            step = max(1, 200_000 // (len(P) * len(prof.points)))
            for s in range(0, len(q), step):
                d = polygon_distance(q[s:s + step, None, None, :], P[None])  # (m, n)
                best[s:s + step] = np.minimum(best[s:s + step], d.min(axis=1) - prof.radius)
        return best


def _pin_spans(linkage: Linkage, layering: Layering, layer_of: Mapping[str, int]) -> dict:
    """joint -> (lowest, highest) layer, from the layering (checked to cover the layers of
    the components at that joint)."""
    given = dict(getattr(layering, "pins", {}) or {})
    out = {}
    for j in linkage.pins:
        ls = [layer_of[c] for c in linkage.components_of(j)]
        lo, hi = min(ls), max(ls)
        if j in given:
            glo, ghi = (int(v) for v in given[j])
            if glo > lo or ghi < hi:
                raise DesignError(
                    f"{linkage.source}: layering spans pin '{j}' over layers {glo}..{ghi} but "
                    f"its components lie on layers {lo}..{hi}"
                )
            lo, hi = glo, ghi
        out[j] = (lo, hi)
    return out


def _component_profile(linkage: Linkage, name: str, pin_joints: set, motor,
                       under: Under | None = None) -> Profile:
    """Outline and holes of one component in the design plane."""
    fab = linkage.fabrication
    comp = linkage.components[name]
    shaft_joints = {m.joint for m in linkage.motors}
    pts = np.array([linkage.initial[linkage.joint_index(j)] for j in comp.joints])
    holes: list[Hole] = []
    for j, p in zip(comp.joints, pts):
        if motor is not None and j == motor.joint:  # the crank: the shaft's own profile
            others = pts[[k for k, jj in enumerate(comp.joints) if jj != j]] - p
            far = others[np.argmax(np.linalg.norm(others, axis=1))]
            diameter, flat = shaft_hole(linkage)
            holes.append(Hole((float(p[0]), float(p[1])), diameter, "shaft", j, flat,
                              math.atan2(far[1], far[0])))
        elif j in shaft_joints:  # the frame: the shaft runs free through it
            holes.append(Hole((float(p[0]), float(p[1])),
                              linkage.drive.shaft.diameter + fab.clearance, "pin", j))
        elif j in pin_joints:
            holes.append(Hole((float(p[0]), float(p[1])), fab.hole_diameter, "pin", j))
    outline_pts = pts
    if comp.fixed:
        mounts = _mount_points(linkage, pts, name, under)
        outline_pts = np.vstack([pts, mounts])
        holes += [Hole((float(m[0]), float(m[1])), fab.hole_diameter, "mount") for m in mounts]
    for t in linkage.tools:
        if t.joint in comp.joints:  # the tool's hole, the part widened to keep its rim
            c = linkage.initial[linkage.joint_index(t.joint)]
            hole = t.diameter + fab.clearance
            holes.append(Hole((float(c[0]), float(c[1])), hole, "tool", t.joint))
            grow = (hole - fab.hole_diameter) / 2  # the pins' rim around the tool hole too
            if grow > 0:
                a = np.linspace(0.0, 2 * math.pi, TOOL_SIDES, endpoint=False)
                ring = grow / math.cos(math.pi / TOOL_SIDES)  # the polygon holds the circle
                outline_pts = np.vstack(
                    [outline_pts, c + ring * np.stack([np.cos(a), np.sin(a)], axis=1)])
    prof = Profile.around(outline_pts, fab.bar_width / 2, holes,
                          f"{linkage.source}: component '{name}'")
    prof.check_web()
    return prof


TOOL_SIDES = 16  # a part is widened around a tool's hole by a 16-gon grown by bar_width/2


def _mount_candidates(pts: np.ndarray, fab: Fabrication) -> np.ndarray:
    """Mounting-hole places on the frame alone, with joints `pts` (P, 2), shape (M, 2),
    M >= 1: along the hull edges where they keep bar_width from every joint (two on the only edge
    of a two-pivot frame when it is long enough, else one per edge at its middle); when
    no edge is long enough, on a tab beyond the outermost joint.
    """
    w = fab.bar_width
    hull = convex_hull(pts)
    cands: list[np.ndarray] = []
    if len(hull) == 2:
        a, b = hull
        L = float(np.linalg.norm(b - a))
        n = 2 if L >= 3 * w else 1
        cands = [a + (b - a) * (k + 1) / (n + 1) for k in range(n)]
    else:
        cands = [(hull[i] + hull[(i + 1) % len(hull)]) / 2 for i in range(len(hull))]
    keep: list[np.ndarray] = []
    for c in cands:
        if np.min(np.linalg.norm(pts - c, axis=1)) >= w and all(
            np.linalg.norm(c - k) >= w for k in keep
        ):
            keep.append(c)
    if not keep:
        centre = pts.mean(axis=0)
        d = np.linalg.norm(pts - centre, axis=1)
        v = pts[int(np.argmax(d))]
        u = v - centre
        u = u / np.linalg.norm(u) if np.linalg.norm(u) > 1e-9 else np.array([1.0, 0.0])
        keep = [v + w * u]
    return np.array(keep).reshape(-1, 2)


MOUNT_MARGIN = 1.0
"""mm between a mounting screw and any outline that passes under its frame."""
MOUNT_POSES = 360  # poses of the cycle the mounting holes keep clear over
MOUNT_GRID = 4000  # candidate points at most when a hole must move
MOUNT_DEPTH = 10.0  # mm a frame's mounting screw reaches into the base under the stack
MOUNT_SCREW_LENGTHS = (6, 8, 10, 12, 16, 20, 25, 30, 35, 40, 45, 50, 60, 70, 80, 90, 100)


def _mount_points(linkage: Linkage, pts: np.ndarray, frame: str = "",
                  under: Under | None = None) -> np.ndarray:
    """Mounting-hole centres of a frame with joints `pts` (P, 2), shape (M, 2).

    A frame is screwed to the base under the stack with countersunk screws, flush with
    its top face (a frame above other layers on standoff tubes of bar_width,
    `PartSet.mount_screws`): a screw reaches only the layers under its frame. So the
    frame's own places (`_mount_candidates`) stay, except where a moving part on a layer
    under it (its real outline, `under`) comes within MOUNT_MARGIN of the tube over the
    design's cycle: that place moves to the nearest free point of a grid (1 mm, coarser
    on a large frame) that keeps bar_width from the joints and the other holes and grows
    the plate least (within two bar widths of its hull). Where none is free the place
    stays, and the frame gets no tubes in the 3D check (`PartSet.mount_screws`)."""
    fab = linkage.fabrication
    w = fab.bar_width
    cands = _mount_candidates(pts, fab)
    if under is None:
        return cands
    need = w / 2 + MOUNT_MARGIN  # the standoff tube under the frame
    free = under.clearance(frame, cands) >= need
    if free.all():
        return cands
    hull = convex_hull(pts)
    lo, hi = pts.min(axis=0) - 2 * w, pts.max(axis=0) + 2 * w
    step = max(1.0, math.sqrt(float(np.prod(hi - lo)) / MOUNT_GRID))  # at most ~MOUNT_GRID
    xs, ys = np.arange(lo[0], hi[0] + 1e-9, step), np.arange(lo[1], hi[1] + 1e-9, step)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    out = polygon_distance(grid[:, None, :], hull[None])  # 0 inside the hull
    near = (out <= 2 * w) & (np.linalg.norm(grid[:, None] - pts[None], axis=-1).min(1) >= w)
    grid, out = grid[near], out[near]
    ok = under.clearance(frame, grid) >= need
    grid, out = grid[ok], out[ok]
    keep = [c for c, f in zip(cands, free) if f]
    for c in (c for c, f in zip(cands, free) if not f):
        room = np.ones(len(grid), bool)
        for k in keep:
            room &= np.linalg.norm(grid - k, axis=1) >= w
        if room.any():
            cost = np.linalg.norm(grid - c, axis=1) + 2.0 * out
            keep.append(grid[np.flatnonzero(room)[np.argmin(cost[room])]])
    return np.array(keep).reshape(-1, 2) if keep else cands


def _flat_part(
    name: str,
    kind: str,
    component: str | None,
    joint: str | None,
    prof: Profile,
    layer: int,
    fab: Fabrication,
    material: str,
) -> Part:
    import build123d as bd

    z0, z1 = layer_z(fab, layer)
    with stage("parts", f"part '{name}'"):
        solid = bd.Pos(0, 0, z0) * bd.extrude(prof.face(), fab.thickness)
    solid.label = name
    return Part(
        name=name,
        kind=kind,
        component=component,
        joint=joint,
        solid=solid,
        layer=layer,
        layers=(layer, layer),
        z=(z0, z1),
        material=material,
        thickness=fab.thickness,
        profile=prof,
    )


def _cylinder(x: float, y: float, z0: float, z1: float, r: float, label: str) -> Any:
    import build123d as bd

    align = (bd.Align.CENTER, bd.Align.CENTER, bd.Align.MIN)
    with stage("parts", f"part '{label}'"):
        s = bd.Pos(x, y, z0) * bd.Cylinder(r, z1 - z0, align=align)
    s.label = label
    return s


def _shaft_text(linkage: Linkage, length: float, servo: bool = False,
                ) -> tuple[str, tuple[tuple[str, int], ...]]:
    """What drives the crank: the catalogue motor of [drive], else a motor with a round
    3 mm shaft (to glue or clamp: name the motor for a keyed hole); for an input that
    only rocks, a servo with its horn screwed to the crank."""
    d = linkage.drive
    sh = d.shaft
    if servo:
        m = MOTORS[d.motor] if d.motor else None
        title = m.title if m else "micro servo (e.g. SG90)"
        return (f"{title} with a horn screwed to the crank (the input only rocks: a "
                "continuous motor would lock it), at least "
                f"{length:.1f} mm of free output through the stack",
                ((f"{title}, with horn and screws", 1),))
    if d.motor:
        m = MOTORS[d.motor]
        return (f"{m.title} ({sh.text}), at least {length:.1f} mm of free shaft through the "
                "stack (frame to crank)", ((f"{m.title}", 1),))
    return (f"motor with a {sh.text}, at least {length:.1f} mm of free shaft through the stack "
            "(frame to crank); fix the crank to it with glue or a clamp, or name the motor in "
            "[drive] for a keyed hole", ((f"motor, {sh.text} >= {length:.1f} mm", 1),))


_SAFE = re.compile(r"[^A-Za-z0-9_.-]+")


class _NameBook:
    """Hands out unique, file-safe part names."""

    def __init__(self) -> None:
        self.used: set[str] = set()

    def take(self, want: str) -> str:
        base = _SAFE.sub("_", want).strip("._") or "part"
        name, k = base, 2
        while name.lower() in self.used:
            name, k = f"{base}-{k}", k + 1
        self.used.add(name.lower())
        return name
