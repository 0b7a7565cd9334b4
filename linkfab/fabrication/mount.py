"""The motor mount: a catalogue motor (`[drive] motor`) screwed to the frame part that
carries its shaft, as parts the 3D check and the BOM see.

The catalogue (`model.motors`) gives the mounting pattern relative to the shaft axis and
the screw size. The frame gets a clearance hole per screw (countersunk on the crank's
side: the heads sit flush, so nothing of the mount reaches the next layer); the motor
body hangs on the frame's other face, and each screw (ISO 7046 / DIN 965 countersunk
head) runs from the flush head through the frame into the motor's tapped hole. A single
design may turn the pattern about the shaft (`motor_mount` picks the turn that keeps the
holes off the frame's other holes and grows the plate least); a machine keeps it as the
catalogue draws it (its standoffs are placed around that footprint).

The body and the screws are "hardware" at the motor joint for the 3D check: they bear on
the frame, the motor's shaft and the crank it drives, and are checked against every
other part. Pure numpy here; the solids are made with build123d in `motor_parts`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from linkfab.errors import stage
from linkfab.fabrication.parts import PIN_MATERIAL, Hole, Part, PartSet, Profile, layer_z
from linkfab.layering.result import Layering
from linkfab.model.design import MIN_WEB, Fabrication, Linkage
from linkfab.model.geometry import convex_hull
from linkfab.model.motors import MOTORS, MotorModel

SCREW_DIAMETERS = {"M1.6": 1.6, "M2": 2.0, "M2.5": 2.5, "M3": 3.0, "M4": 4.0}
"""Screw size -> nominal diameter, mm."""
COUNTERSUNK = {"M1.6": (3.0, 1.0), "M2": (3.8, 1.2), "M2.5": (4.7, 1.5), "M3": (5.5, 1.65),
               "M4": (8.4, 2.7)}
"""Screw size -> (head diameter dk, head height k) of ISO 7046-1 / DIN 965, mm."""
SCREW_LENGTHS = (3, 4, 5, 6, 8, 10, 12, 16, 20, 25, 30)
"""Standard lengths of small countersunk screws, mm."""
TURN_STEP_DEG = 15.0  # the pattern's turns tried about the shaft (single designs)


@dataclass(frozen=True)
class MotorMount:
    """Where the catalogue motor sits: `frame` (the fixed component carrying the motor
    joint `joint` at `axis`), the pattern turned by `angle` (radians, ccw), the screw
    hole centres `holes` (M, 2) with their clearance `hole_diameter`, and the body's
    footprint `box` (4, 2)."""

    motor: MotorModel
    frame: str
    joint: str
    axis: tuple[float, float]
    angle: float
    holes: np.ndarray
    hole_diameter: float
    box: np.ndarray

    @property
    def screw(self) -> tuple[float, float, float]:
        """(shank diameter, head diameter, head height) of its screws, mm."""
        d = SCREW_DIAMETERS.get(self.motor.screw, 2.0)
        dk, k = COUNTERSUNK.get(self.motor.screw, (2 * d, 0.6 * d))
        return d, dk, k

    def screw_length(self, fab: Fabrication) -> int:
        """The shortest standard screw through the frame with 1.5 d of thread in the
        motor, mm."""
        need = fab.thickness + 1.5 * self.screw[0]
        return next((L for L in SCREW_LENGTHS if L >= need - 1e-9), math.ceil(need))


def _pattern(m: MotorModel, axis, angle: float) -> tuple[np.ndarray, np.ndarray]:
    """(hole centres (M, 2), body corners (4, 2)) of motor `m` turned by `angle`."""
    c, s = math.cos(angle), math.sin(angle)
    R = np.array([[c, -s], [s, c]])
    mount = np.array(m.mount, float).reshape(-1, 2)
    w, d, _ = m.body
    centre = 0.5 * mount.mean(axis=0)
    box = centre + np.array([[-w, -d], [w, -d], [w, d], [-w, d]]) / 2
    o = np.asarray(axis, float)
    return o + mount @ R.T, o + box @ R.T


def motor_mount(linkage: Linkage, angle: float | None = None,
                avoid: tuple[Hole, ...] = ()) -> MotorMount | None:
    """The mount of the linkage's catalogue motor on the frame part at its (first)
    motor joint, or None (no catalogue motor, or no fixed component at that joint).

    Args:
        angle: the pattern's turn (radians); None: the turn (in TURN_STEP_DEG steps)
            whose screw holes keep MIN_WEB of material to every hole of `avoid` (the
            frame's own), then grow the hull of the frame's joints least, then the
            smallest turn.
    """
    d = linkage.drive
    if not d.motor or not linkage.motors:
        return None
    m = MOTORS[d.motor]
    joint = linkage.motors[0].joint
    frame = next((c for c in linkage.components.values() if c.fixed and joint in c.joints),
                 None)
    if frame is None:
        return None
    fab = linkage.fabrication
    dia = SCREW_DIAMETERS.get(m.screw, 2.0) + fab.clearance
    axis = linkage.initial[linkage.joint_index(joint)]
    ax = (float(axis[0]), float(axis[1]))
    if angle is None:
        pts = np.array([linkage.initial[linkage.joint_index(j)] for j in frame.joints])
        hull = convex_hull(pts)
        c = np.array([h.center for h in avoid], float).reshape(-1, 2)
        need = np.array([h.radius for h in avoid], float) + dia / 2 + MIN_WEB
        best = None
        for k in range(round(360 / TURN_STEP_DEG)):
            a = math.radians(k * TURN_STEP_DEG)
            holes, _ = _pattern(m, ax, a)
            web = (np.linalg.norm(holes[:, None] - c[None], axis=-1) - need[None]).min(
                initial=np.inf)
            key = (web < -1e-9, round(float(_outside(hull, holes).sum()), 6), k)
            if best is None or key < best[0]:
                best = (key, a)
        angle = best[1]
    holes, box = _pattern(m, ax, angle)
    return MotorMount(m, frame.name, joint, ax, float(angle), holes, dia, box)


def _outside(hull: np.ndarray, q: np.ndarray) -> np.ndarray:
    """How far each point q (P, 2) lies outside the convex polygon (or segment, point)
    `hull` (0 inside), (P,)."""
    if len(hull) == 1:
        return np.linalg.norm(q - hull[0], axis=1)
    a, b = hull, np.roll(hull, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("pkj,kj->pk", q[:, None] - a[None], ab)
                / np.maximum(np.einsum("kj,kj->k", ab, ab), 1e-12), 0.0, 1.0)
    d = np.linalg.norm(q[:, None] - (a[None] + t[..., None] * ab[None]), axis=-1).min(axis=1)
    if len(hull) < 3:
        return d
    cross = ab[None, :, 0] * (q[:, None, 1] - a[None, :, 1]) - ab[None, :, 1] * (
        q[:, None, 0] - a[None, :, 0])
    inside = np.all(cross >= -1e-12, axis=1) | np.all(cross <= 1e-12, axis=1)
    return np.where(inside, 0.0, d)


def motor_solids(mount: MotorMount, fab: Fabrication, face: float, down: bool,
                 ) -> tuple[Any, list[Any]]:
    """(the motor body, its screws) as build123d solids: the body on the frame's face at
    z = `face` (below it when `down`, else above), each screw from its head flush in the
    frame's other face through the frame into the body."""
    import build123d as bd

    w, d, h = mount.motor.body
    d_s, dk, k = mount.screw
    L = mount.screw_length(fab)
    cx, cy = (float(v) for v in mount.box.mean(axis=0))
    align = (bd.Align.CENTER, bd.Align.CENTER, bd.Align.MIN)
    with stage("parts", "part 'motor'"):
        z0 = face - h if down else face
        body = bd.Pos(cx, cy, z0) * bd.Rot(0, 0, math.degrees(mount.angle)) * bd.Box(
            w, d, h, align=align)
    body.label = "motor"
    screws = []
    top = face + fab.thickness if down else face - fab.thickness  # the flush heads' face
    for i, (x, y) in enumerate(mount.holes, 1):
        name = f"screw-motor-{i}"
        with stage("parts", f"part '{name}'"):
            head = bd.Cone(d_s / 2, dk / 2, k, align=align)
            shank = bd.Pos(0, 0, -(L - k)) * bd.Cylinder(d_s / 2, L - k, align=align)
            s = (head + shank).solid()
            s = bd.Pos(float(x), float(y), top - k) * s if down else (
                bd.Pos(float(x), float(y), top + k) * bd.Rot(180, 0, 0) * s)
        s.label = name
        screws.append(s)
    return body, screws


def screw_volume(mount: MotorMount, fab: Fabrication) -> float:
    """The volume of one screw solid (a cone frustum head and its shank), mm³."""
    d_s, dk, k = mount.screw
    r, R = d_s / 2, dk / 2
    L = mount.screw_length(fab)
    return math.pi * k * (R * R + R * r + r * r) / 3 + math.pi * r * r * (L - k)


# -- the parts -------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class MachinePart(Part):
    """A part whose volume is not a profile's or a plain cylinder's (a tube, a D rod, the
    motor's box, a countersunk screw): `nominal_volume` in mm³."""

    nominal_volume: float | None = None

    @property
    def volume(self) -> float:
        if self.nominal_volume is not None:
            return self.nominal_volume
        return super().volume


def motor_parts(linkage: Linkage, layering: Layering, mount: MotorMount, *,
                body_kind: str = "hardware", listed: bool = False) -> list[Part]:
    """The motor body (``motor``) and its screws (``screw-motor-<i>``) on the frame part
    `mount.frame`, the body on the face away from the crank the motor drives.

    Args:
        body_kind: the body's part kind ("hardware": a bought part at the motor joint
            for the 3D check; a machine says "motor" and maps it in its own check view).
        listed: the body carries the motor's BOM line (a machine's; a single design's
            motor shaft carries it).
    """
    fab = linkage.fabrication
    crank = linkage.motors[0].drives
    lf = layering.layer[mount.frame]
    down = layering.layer[crank] > lf  # the crank above the frame: the motor under it
    z0, z1 = layer_z(fab, lf)
    face = z0 if down else z1
    body, screws = motor_solids(mount, fab, face, down)
    m = mount.motor
    w, d, h = m.body
    L = mount.screw_length(fab)
    side = "under" if down else "on top of"
    turn = (f", turned {math.degrees(mount.angle):g}° about its shaft"
            if abs(mount.angle) > 1e-12 else "")
    out: list[Part] = [MachinePart(
        name="motor", kind=body_kind, component=None, joint=mount.joint, solid=body,
        layer=lf, layers=(lf, lf), z=(face - h, face) if down else (face, face + h),
        material="", length=h, diameter=None,
        description=(f"{m.title}: body {w:g} x {d:g} x {h:g} mm {side} {mount.frame}"
                     f"{turn}, {m.shaft.text}, screwed to {mount.frame} with "
                     f"{len(mount.holes)} countersunk {m.screw} screws"),
        hardware=((f"motor: {m.title}", 1),) if listed else (), nominal_volume=w * d * h)]
    d_s, dk, k = mount.screw
    top = z1 if down else z0
    item = (f"{m.screw}x{L} countersunk screw DIN 965 (countersink {mount.frame}'s motor "
            f"holes Ø{dk:g} mm on the crank's side: the heads sit flush)")
    for s in screws:
        zs = (top - L, top) if down else (top, top + L)
        out.append(MachinePart(
            name=s.label, kind="hardware", component=None, joint=mount.joint, solid=s,
            layer=lf, layers=(lf, lf), z=zs, material=PIN_MATERIAL, length=float(L),
            diameter=dk, description=f"motor screw: {item}", hardware=((item, 1),),
            nominal_volume=screw_volume(mount, fab)))
    return out


def with_motor(parts: PartSet) -> PartSet:
    """The parts of a single design with its catalogue motor mounted: the frame part at
    the motor joint gets the motor's screw holes (its outline grown round them), and the
    motor body and its screws are added (`motor_parts`). Unchanged without a catalogue
    motor.

    Raises:
        DesignError: a screw hole too close to another hole of the frame (naming it).
    """
    lk, lay = parts.linkage, parts.layering
    frame = next((p for p in parts if p.kind == "frame" and lk.drive.motor and lk.motors
                  and lk.motors[0].joint in lk.components[p.component].joints), None)
    if frame is None or frame.profile is None:
        return parts
    prof = frame.profile
    mount = motor_mount(lk, avoid=prof.holes)
    if mount is None:
        return parts
    r = mount.hole_diameter / 2 + MIN_WEB
    keep = tuple(h for h in prof.holes if h.kind != "mount" or np.linalg.norm(
        mount.holes - np.array(h.center), axis=1).min() >= h.radius + r)
    if not any(h.kind == "mount" for h in keep):  # the frame keeps one base mount
        keep = prof.holes
    holes = keep + tuple(Hole((float(x), float(y)), mount.hole_diameter, "mount")
                         for x, y in mount.holes)
    new = Profile.around(np.vstack([prof.points, mount.holes]), prof.radius, holes,
                         prof.where)
    new.check_web()
    import build123d as bd

    with stage("parts", f"part '{frame.name}'"):
        solid = bd.Pos(0, 0, frame.z[0]) * bd.extrude(new.face(), frame.z[1] - frame.z[0])
    solid.label = frame.name
    m = mount.motor
    desc = ((frame.description + "; " if frame.description else "")
            + f"{m.title} mount: {len(mount.holes)} x {m.screw} countersunk")
    out = [replace(p, profile=new, solid=solid, description=desc) if p is frame else p
           for p in parts]
    return PartSet(tuple(out) + tuple(motor_parts(lk, lay, mount)), lk, lay)
