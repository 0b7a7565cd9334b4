"""A Layering as text (what `linkfab layers` prints) and as JSON data (its --json and
report.json["layering"])."""

from __future__ import annotations

import math

from linkfab.layering.assign import Conflict, Layering
from linkfab.model.design import Linkage


def _deg(rad: float) -> float:
    return round(math.degrees(rad), 6)


def _pin_z(lay: Layering, span: tuple[int, int]) -> tuple[float, float]:
    return lay.z[span[0]][0], lay.z[span[1]][1]


def layers_summary(lk: Linkage, lay: Layering) -> str:
    """The human-readable report printed by `linkfab layers`."""
    proven = lay.proof
    sproven = "proven minimal" if lay.span_optimal else "not proven minimal"
    out = [
        (f"{lk.name}: {lay.count} layer{'s' if lay.count != 1 else ''} ({proven}), "
         f"total pin span {lay.span} ({sproven})"),
        f"checked over {lay.samples} samples"
        + (", closed cycle" if lay.closed else ", open profile (last step not wrapped)")
        + f", {lay.refined} extra poses between samples",
        "",
        "layer  z (mm)           components",
    ]
    for k, comps in enumerate(lay.layers):
        z0, z1 = lay.z[k]
        out.append(f"{k:5d}  {z0:6.2f} – {z1:6.2f}  {', '.join(comps) or '(empty)'}")
    if lay.pins:
        w = max(len(p) for p in lay.pins)
        out += ["", f"{'pin':<{w}}  layers  z (mm)           hardware         joins"]
        for p, span in lay.pins.items():
            z0, z1 = _pin_z(lay, span)
            joins = ", ".join(lk.components_of(p))
            below, above = lay.keepout[p]
            hw = f"-{below} +{above}" if below or above else "none"
            hw += " head down" if p in lay.heads_down else ""
            out.append(f"{p:<{w}}  {span[0]:>2}–{span[1]:<3}  {z0:6.2f} – {z1:6.2f}  "
                       f"{hw:<15}  {joins}")
        out.append(f"{'':<{w}}  (hardware: layers the bolt's nut and head reach below and "
                   f"above the span; head up unless it says head down)")
    kinds = {"joint": 0, "overlap": 0, "sweep": 0}
    for c in lay.conflicts:
        kinds[c.kind] += 1
    out += [
        "",
        f"{len(lay.conflicts)} component pairs may not share a layer "
        f"({kinds['joint']} share a joint, {kinds['overlap']} overlap"
        + (f", {kinds['sweep']} not proven apart between samples" if kinds["sweep"] else "")
        + f"); {len(lay.pin_conflicts)} part/pin pair"
        + ("s" if len(lay.pin_conflicts) != 1 else "")
        + " where the part must stay clear of the pin and its hardware"
        + f"; {len(lay.pin_pairs)} pin pair" + ("s" if len(lay.pin_pairs) != 1 else "")
        + " that may not share a layer",
    ]
    mc = lay.min_clearance
    if mc is None:
        out.append("no two parts share a layer")
    else:
        a = f"pin '{mc.a}'" if mc.pin else f"'{mc.a}'"
        b = f"pin '{mc.b}'" if mc.b in lay.pins else f"'{mc.b}'"
        out.append(
            f"minimal clearance on a layer: {mc.value:.3f} mm between {a} and {b} "
            f"at sample {mc.sample} (motor angle {math.degrees(mc.angle):.3f}°)"
        )
        out.append(
            f"guaranteed over the continuous motion: at least {lay.clearance_bound:.3f} mm"
        )
    return "\n".join(out)


def _conflict_dict(c: Conflict) -> dict:
    d = {
        "a": c.a,
        "b": c.b,
        "kind": c.kind,
        "sample": c.sample,
        "angle_deg": _deg(c.angle),
        "clearance": round(c.clearance, 6),
    }
    if c.joint is not None:
        d["joint"] = c.joint
    return d


def layering_dict(lk: Linkage, lay: Layering) -> dict:
    """The layering as plain JSON data (lengths in mm, angles in degrees)."""
    mc = lay.min_clearance
    return {
        "design": lk.name,
        "source": lk.source,
        "count": lay.count,
        "optimal": lay.optimal,
        "directions_optimal": lay.directions_optimal,
        "span": lay.span,
        "span_optimal": lay.span_optimal,
        "method": lay.method,
        "samples": lay.samples,
        "closed": lay.closed,
        "refined": lay.refined,
        "layers": [
            {"index": k, "z": list(lay.z[k]), "components": list(comps)}
            for k, comps in enumerate(lay.layers)
        ],
        "components": dict(lay.layer),
        "pins": {
            p: {
                "layers": list(span),
                "z": list(_pin_z(lay, span)),
                "hardware_layers": {"below": lay.keepout[p][0], "above": lay.keepout[p][1]},
                "head": "none" if lay.keepout[p] == (0, 0) else
                ("down" if p in lay.heads_down else "up"),
                "components": list(lk.components_of(p)),
            }
            for p, span in lay.pins.items()
        },
        "conflicts": [_conflict_dict(c) for c in lay.conflicts],
        "pin_conflicts": [_conflict_dict(c) for c in lay.pin_conflicts],
        "pin_pairs": [_conflict_dict(c) for c in lay.pin_pairs],
        "min_clearance": None
        if mc is None
        else {
            "a": mc.a,
            "b": mc.b,
            "pin": mc.pin,
            "sample": mc.sample,
            "angle_deg": _deg(mc.angle),
            "clearance": round(mc.value, 6),
        },
        "clearance_bound": None if lay.clearance_bound is None else round(lay.clearance_bound, 6),
    }
