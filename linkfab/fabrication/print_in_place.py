"""Print-in-place FDM (process "fdm", fastener "printed"): the bodies a linkage prints as,
the pieces they hold together in, their meshes for ``print-in-place.3mf``, and the least
clearances the 3D check measured at the printed pins.

A printed pin is one body with the part at its foot (the lowest part it joins:
`parts.make_parts` leaves that part no hole there) and its cap (``head-<joint>``, one
layer gap above the top part). It passes through the holes of the other parts at the
design's clearance, so they turn on it, captive under the cap: the bodies print in
their assembled places, as one piece where printed pins join them all.
"""

from __future__ import annotations

import itertools
from typing import TYPE_CHECKING, Any

import numpy as np

from linkfab.errors import LinkfabError, stage
from linkfab.fabrication.meshes import mesh_part
from linkfab.fabrication.parts import Part, PartSet

if TYPE_CHECKING:
    from linkfab.checks.report import InterferenceReport


def printed(ps: PartSet) -> tuple[Part, ...]:
    """The pins of `ps` printed in place (fused to a part), in joint order."""
    return tuple(p for p in ps.pins if p.fused is not None)


def at_joint(ps: PartSet, pin: Part) -> tuple[Part, ...]:
    """The flat parts a pin joins: the components with its joint and the spacers on it,
    within its layers."""
    lk, (lo, hi) = ps.linkage, pin.layers
    return tuple(p for p in ps.flat if lo <= p.layer <= hi and (
        pin.joint in lk.components[p.component].joints if p.component is not None
        else p.joint == pin.joint))


def pieces(ps: PartSet) -> list[tuple[str, ...]]:
    """The bodies (`PartSet.bodies`) grouped into the pieces that come off the printer:
    bodies joined by a printed pin are captive to each other. Each piece is a tuple of
    body names in part order; the pieces in order of their first body."""
    names = list(ps.bodies())
    root = {n: n for n in names}

    def find(n: str) -> str:
        while root[n] != n:
            root[n] = root[root[n]]
            n = root[n]
        return n

    for pin in printed(ps):
        for p in at_joint(ps, pin):
            root[find(p.name)] = find(pin.fused)
    groups: dict[str, list[str]] = {}
    for n in names:
        groups.setdefault(find(n), []).append(n)
    return [tuple(g) for g in groups.values()]


def footprint(ps: PartSet) -> tuple[float, float]:
    """(width, depth) in mm of the assembled print at x̄: the bounds of every flat part's
    outline and every cap's disc (the pins lie within their parts)."""
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for p in ps.flat:
        x0, y0, x1, y1 = p.profile.bounds
        lo, hi = np.minimum(lo, [x0, y0]), np.maximum(hi, [x1, y1])
    lk = ps.linkage
    for c in ps.fasteners():
        if c.fused is not None:
            xy = lk.initial[lk.joint_index(c.joint)]
            lo, hi = np.minimum(lo, xy - c.diameter / 2), np.maximum(hi, xy + c.diameter / 2)
    w, h = hi - lo
    return float(w), float(h)


def check_bed(ps: PartSet, bed: tuple[float, float]) -> None:
    """Refuse a print-in-place linkage whose assembled footprint does not fit on `bed`
    (width, depth) mm, either way round (LinkfabError naming the design)."""
    w, h = footprint(ps)
    W, H = bed
    if not ((w <= W + 1e-9 and h <= H + 1e-9) or (h <= W + 1e-9 and w <= H + 1e-9)):
        raise LinkfabError(f"{ps.linkage.source}: printed in place, the linkage is {w:.1f} x "
                           f"{h:.1f} mm at sample 0; it does not fit on the {W:g}x{H:g} mm "
                           "bed (--bed)")


def body_meshes(ps: PartSet) -> dict[str, Any]:
    """Each body as one watertight `trimesh.Trimesh`, the union of its parts' meshes
    (`meshes.mesh_part`), in its assembled place at x̄ (design x-y), the lowest body on
    z = 0: the print as it comes off the bed.

    Returns:
        body name -> mesh, in part order.
    """
    import manifold3d as m3
    import trimesh

    out = {}
    for name, parts in ps.bodies().items():
        with stage("write", f"print-in-place body '{name}'"):
            ms = [mesh_part(p).manifold for p in parts]
            mf = ms[0] if len(ms) == 1 else m3.Manifold.batch_boolean(ms, m3.OpType.Add)
            mesh = mf.to_mesh64()
            V = np.asarray(mesh.vert_properties, dtype=float)[:, :3]
            out[name] = trimesh.Trimesh(V, np.asarray(mesh.tri_verts, dtype=np.int64),
                                        process=False)
    z0 = min(float(m.bounds[0][2]) for m in out.values())
    for m in out.values():
        m.apply_translation([0.0, 0.0, -z0])
    return out


def clearances(ps: PartSet, report: InterferenceReport | None = None) -> dict:
    """What report.json says of print-in-place: the bodies and pieces, and per printed
    pin the least clearance the 3D check found (mm, over the tested poses) between the
    pin and the parts that turn on it (radial: the design's clearance/2), between its
    cap and the top part, and between the parts it stacks (vertical: the layer gap).

    Args:
        ps: the parts (`make_parts`).
        report: the 3D check of `ps` with its hardware; None: no clearances.
    Returns:
        {"bodies", "pieces", "nominal": {"radial", "vertical"}, "pins": [...],
        "radial", "vertical"}; the last three only with a report.
    """
    fab = ps.linkage.fabrication
    out: dict[str, Any] = {
        "bodies": len(ps.bodies()), "pieces": [list(p) for p in pieces(ps)],
        "nominal": {"radial": round(fab.clearance / 2, 6), "vertical": fab.layer_gap}}
    if report is None:
        return out
    pairs = {frozenset((r.a, r.b)): r for r in report.pairs}
    caps = {p.joint: p for p in ps.fasteners() if p.fused is not None}

    def least(a: str, others: Any) -> tuple[float, str | None]:
        found = [(pairs[frozenset((a, b))].clearance, b) for b in others
                 if frozenset((a, b)) in pairs]
        return min(found) if found else (float("nan"), None)

    rows = []
    for pin in printed(ps):
        at = [p.name for p in at_joint(ps, pin)]
        radial, turner = least(pin.name, at)
        cap, top = (least(caps[pin.joint].name, at) if pin.joint in caps
                    else (float("nan"), None))
        stacked = [pairs[frozenset(ab)].clearance for ab in itertools.combinations(at, 2)
                   if frozenset(ab) in pairs]
        rows.append({"pin": pin.name, "fused_to": pin.fused, "radial": round(radial, 6),
                     "radial_to": turner, "cap": round(cap, 6), "cap_over": top,
                     "layers": round(min(stacked), 6) if stacked else None})
    out["pins"] = rows
    out["radial"] = min((r["radial"] for r in rows), default=None)
    vert = [v for r in rows for v in (r["cap"], r["layers"]) if v is not None]
    out["vertical"] = min(vert, default=None)
    return out
