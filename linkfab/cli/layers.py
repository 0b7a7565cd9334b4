"""`linkfab layers DESIGN [--samples N] [--json FILE] [--plot FILE.png]`: assign the parts
to collision-free layers over the whole motion cycle and report the stack.

Exit codes as for `simulate`: 0 a stack was found, 1 the design fails the check (no
collision-free stack exists, or the cycle locks up), 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from linkfab.cli.main import (
    EXIT_FAIL,
    EXIT_OK,
    check_outputs,
    refuse_samples_on_profile,
    write_atomic,
    write_text_atomic,
)
from linkfab.design import Linkage
from linkfab.errors import LayeringError
from linkfab.layers import Conflict, Layering, _keepout
from linkfab.motion import Motion


def cmd_layers(args: argparse.Namespace) -> int:
    from linkfab import design, layers, motion

    check_outputs(args.json, png=(args.plot,))
    lk = design.load(args.design)
    refuse_samples_on_profile(lk, args.samples)
    m = motion.simulate(lk, samples=args.samples, strict=True)
    try:
        lay = layers.assign_layers(lk, m)
    except LayeringError as e:
        print(f"linkfab: {e}", file=sys.stderr)
        if args.plot:  # the picture helps most here: the parts that meet, where they meet
            write_atomic(args.plot, lambda p, e=e: plot_no_stack(lk, m, e, p))
        return EXIT_FAIL
    print(layers_summary(lk, lay))
    if args.json:
        write_text_atomic(args.json, json.dumps(layering_dict(lk, lay), indent=1) + "\n")
    if args.plot:
        write_atomic(args.plot, lambda p: plot_layers(lk, m.positions, lay, p))
    return EXIT_OK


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


def plot_layers(lk: Linkage, positions: np.ndarray, lay: Layering, path: str | Path) -> None:
    """PNG of the footprints coloured by layer at the sample of least clearance (sample
    0 if no two parts share a layer); pins drawn as discs, the closest pair outlined.

    Args:
        positions: the motion's poses, shape (n, J, 2).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon

    from linkfab import geometry as geo

    mc = lay.min_clearance
    s = mc.sample if mc is not None else 0
    pose = np.asarray(positions)[s]
    fig = Figure(figsize=(8, 7), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    colours = [f"C{k % 10}" for k in range(lay.count)]
    close = {mc.a, mc.b} if mc is not None else set()
    for name in lk.components:
        k = lay.layer[name]
        poly = geo.footprint_outline(lk, name, positions=pose)
        hot = name in close and not (mc.pin and name == mc.a)
        ax.add_patch(
            Polygon(
                poly,
                closed=True,
                facecolor=colours[k],
                alpha=0.45,
                edgecolor="black" if hot else colours[k],
                linewidth=2.0 if hot else 0.8,
                zorder=1 + k,
            )
        )
        c = poly.mean(axis=0)
        ax.annotate(name, c, fontsize=7, ha="center", va="center", zorder=100)
    rp = geo.pin_radius(lk)
    keep = _keepout(lk)  # the disc the layering keeps clear: hardware and spacer rings
    t = np.linspace(0, 2 * np.pi, 33)
    for p in lay.pins:
        x, y = pose[lk.joint_index(p)]
        hot = mc is not None and mc.pin and p == mc.a
        for r, style in ((rp, "-"), (keep[p][0], ":")):
            ax.plot(
                x + r * np.cos(t),
                y + r * np.sin(t),
                linestyle=style,
                color="red" if hot else "black",
                linewidth=1.5 if hot else 0.7,
                zorder=90,
            )
    for k in range(lay.count):
        ax.plot([], [], color=colours[k], linewidth=8, alpha=0.45, label=f"layer {k}")
    title = f"{lk.name}: {lay.count} layers at sample {s}"
    if mc is not None:
        who = f"pin {mc.a}" if mc.pin else mc.a
        title += f"\nleast clearance {mc.value:.2f} mm: {who} – {mc.b}"
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="best")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.grid(True, linewidth=0.3)
    fig.savefig(path, format="png")


# -- no stack: the parts that meet ---------------------------------------------------------


def _shown_conflict(err: LayeringError) -> Conflict | None:
    """The rule the no-stack plot shows: the first one the error names where two parts
    meet in the motion (a shared joint only when every rule named is one)."""
    named = tuple(getattr(err, "conflicts", ()))
    meet = [c for c in named if c.kind != "joint"]
    return (meet or list(named) or [None])[0]


def _conflict_text(lk: Linkage, c: Conflict) -> str:
    """'<a> meets <b> at sample k' (or 'share joint J'), as in the error's message."""
    if c.kind == "joint":
        return f"{c.a} and {c.b} share joint {c.joint}"
    if c.b in lk.pins and c.a in lk.pins:
        return f"the hardware of pins {c.a} and {c.b} meets at sample {c.sample}"
    who = f"pin {c.a}" if c.pin else c.a
    return f"{who} meets {c.b} at sample {c.sample}"


def no_stack_figure(lk: Linkage, m: Motion, err: LayeringError):
    """The Figure `plot_no_stack` saves: every part's footprint (and each pin's disc)
    drawn faintly at the pose where the first rule the error names is broken, and the
    parts of that rule filled red with their names, under a title "no collision-free
    stack: <a> meets <b> at sample k". For a pose between two samples (found by the
    refinement) that pose is simulated at the rule's motor angle.

    Artists of the culprits carry gid "conflict:<part>" (the footprint, or the pin's disc)
    and "conflict-label:<part>" (their names), and each drawn footprint "part:<name>".

    Args:
        m: the motion the layering was checked on (unbatched, complete).
        err: the LayeringError of `layers.assign_layers` (its `conflicts` and `pinned`).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Polygon

    from linkfab import geometry as geo
    from linkfab import motion

    c = _shown_conflict(err)
    phi = np.asarray(m.angles, float)
    s = c.sample if c is not None else 0
    between = c is not None and c.kind != "joint" and not np.isclose(c.angle, phi[s],
                                                                      rtol=0, atol=1e-12)
    if between:
        pose = motion.simulate(lk, angles=[c.angle], strict=True).positions[0]
    else:
        pose = np.asarray(m.positions)[s]
    hot = set() if c is None else {c.b} | ({c.a} if not c.pin else set())
    hot_pins = set() if c is None else ({c.a} if c.pin else set()) | (
        {c.b} if c.b in lk.pins else set())
    hot -= hot_pins
    pinned = dict(getattr(err, "pinned", {}))

    fig = Figure(figsize=(8, 7), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for name in lk.components:
        poly = geo.footprint_outline(lk, name, positions=pose)
        red = name in hot
        ax.add_patch(Polygon(
            poly, closed=True, facecolor="red" if red else "0.75", alpha=0.5 if red else 0.25,
            edgecolor="darkred" if red else "0.55", linewidth=1.8 if red else 0.6,
            zorder=10 if red else 1, gid=f"conflict:{name}" if red else f"part:{name}",
        ))
        label = name + (f" (pinned: layer {pinned[name]})" if name in pinned else "")
        ax.annotate(
            label, poly.mean(axis=0), ha="center", va="center", zorder=100,
            fontsize=9 if red else 7, color="darkred" if red else "0.45",
            fontweight="bold" if red else "normal",
            gid=f"conflict-label:{name}" if red else None,
        )
    rp = geo.pin_radius(lk)
    keep = _keepout(lk)
    for p in lk.pins:
        x, y = pose[lk.joint_index(p)]
        red = p in hot_pins
        ax.add_patch(Circle((x, y), rp, fill=False, edgecolor="darkred" if red else "0.45",
                            linewidth=1.2 if red else 0.5, zorder=20 if red else 2))
        ax.add_patch(Circle(
            (x, y), keep[p][0], facecolor="red" if red else "none", alpha=0.5 if red else 0.6,
            edgecolor="darkred" if red else "0.55", linestyle="-" if red else ":",
            linewidth=1.8 if red else 0.5, zorder=20 if red else 2,
            gid=f"conflict:{p}" if red else None,
        ))
        if red:
            ax.annotate(f"pin {p}", (x, y), textcoords="offset points", xytext=(0, 12),
                        ha="center", fontsize=9, color="darkred", fontweight="bold", zorder=100,
                        gid=f"conflict-label:{p}")
    if c is None or c.kind == "joint":
        title = "no collision-free stack" + ("" if c is None else f": {_conflict_text(lk, c)}")
        sub = f"shown at sample {s} (motor angle {math.degrees(phi[s]):.3f}°)"
    else:
        title = f"no collision-free stack: {_conflict_text(lk, c)}"
        sub = f"motor angle {math.degrees(c.angle):.3f}°"
        if between:
            sub += f", between samples {s} and {(s + 1) % len(phi)}"
        else:
            sub += f", clearance {c.clearance:.3f} mm"
    more = len(getattr(err, "conflicts", ())) - 1
    if more > 0:
        sub += f"; {more} more rule{'s' if more != 1 else ''} in the message"
    if pinned:
        sub += "\npinned: " + ", ".join(f"{k} on layer {v}" for k, v in pinned.items())
    ax.set_title(f"{lk.name}\n{title}\n{sub}", fontsize=9, color="darkred")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.grid(True, linewidth=0.3)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    fig.tight_layout()
    return fig


def plot_no_stack(lk: Linkage, m: Motion, err: LayeringError, path: str | Path) -> None:
    """PNG of the parts that meet where no stack exists (see `no_stack_figure`)."""
    no_stack_figure(lk, m, err).savefig(path, format="png")
