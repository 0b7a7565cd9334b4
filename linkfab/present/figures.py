"""Every figure of linkfab (matplotlib; imported only by commands that plot): the motion
and its lock-up, the layer stack and the no-stack picture, the edit's before and after."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib
import numpy as np

from linkfab.errors import LayeringError
from linkfab.kinematics import motion
from linkfab.kinematics.motion import Motion, simulate
from linkfab.kinematics.summary import lockup
from linkfab.layering.assign import Conflict, Layering, pin_keepout
from linkfab.model import geometry as geo
from linkfab.model.design import Linkage
from linkfab.model.geometry import convex_hull

if TYPE_CHECKING:
    from linkfab.editing.editor import EditResult


def draw_linkage(ax, lk: Linkage, pos: np.ndarray, *, color=None, alpha=1.0, label=None,
                 ls: str = "-") -> None:
    """Draw the components of `lk` with joint positions `pos` (J, 2) on axes `ax`: bars
    as thick lines, plates as their filled convex hull, motors as squares."""
    cmap = matplotlib.colormaps["tab10"]
    for ci, c in enumerate(lk.components.values()):
        idx = [lk.joint_index(j) for j in c.joints]
        p = pos[idx]
        col = color or ("0.35" if c.fixed else cmap(ci % 10))
        if len(p) > 2:
            h = convex_hull(p)
            if len(h) > 2:
                ax.fill(h[:, 0], h[:, 1], color=col, alpha=0.25 * alpha, lw=0)
                h = np.vstack([h, h[:1]])
            ax.plot(h[:, 0], h[:, 1], ls, color=col, lw=2, alpha=alpha)
        else:
            ax.plot(p[:, 0], p[:, 1], ls, color=col, lw=3 if c.fixed else 2, alpha=alpha,
                    solid_capstyle="round", label=label if ci == 0 else None)
    ax.plot(pos[:, 0], pos[:, 1], "o", ms=4, mfc="white", mec="k", alpha=alpha)
    for m in lk.motors:
        k = lk.joint_index(m.joint)
        ax.plot(*pos[k], "s", ms=8, mfc="none", mec="k", alpha=alpha)


def motion_figure(lk: Linkage, m: Motion):
    """The Figure `plot_motion` saves: the linkage with the paths of its trace joints, at
    sample 0 when the cycle completes; when it locks up, at the last valid sample before
    the lock-up, with each joint that cannot be placed marked by a red X (gid "lockup")
    labelled "<joint>: cannot be placed at sample k"."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 6), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    lock = lockup(lk, m)
    if lock is None:
        pose = m.positions[0]
    else:
        i, shown, failed = lock
        pose = m.positions[shown] if shown is not None else lk.initial
    draw_linkage(ax, lk, pose)
    dark2 = matplotlib.colormaps["Dark2"]
    for ti, t in enumerate(lk.motion.trace):
        p = m.joint(t)
        ax.plot(p[:, 0], p[:, 1], "--", lw=1.3, color=dark2(ti % 8), label=f"path of {t}")
    if lock is None:
        ax.set_title(f"{lk.name}: {m.samples} samples, min margin {np.nanmin(m.margin):.3f}")
    else:
        deg = np.degrees(m.angles[i])
        where = (f"last valid pose: sample {shown} ({np.degrees(m.angles[shown]):.1f}°)"
                 if shown is not None else "no valid sample before it: design pose shown")
        ax.set_title(f"{lk.name}: locks up at sample {i} ({deg:.1f}°)\n{where}", color="red",
                     fontsize=10)
        for n in failed:
            x, y = pose[lk.joint_index(n)]
            ax.plot(x, y, "x", color="red", ms=16, mew=3, zorder=50, gid="lockup")
            ax.annotate(f"{n}: cannot be placed at sample {i}", (x, y), textcoords="offset points",
                        xytext=(10, -14), fontsize=9, color="red", fontweight="bold", zorder=51,
                        gid="lockup",
                        bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "red", "alpha": 0.85})
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    # room for the labels around the linkage, then fix the layout before placing them
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    grow = 0.06 * max(x1 - x0, y1 - y0)
    ax.set_xlim(x0 - grow, x1 + grow)
    ax.set_ylim(y0 - grow, y1 + grow)
    if lk.motion.trace:
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    place_labels(ax, lk, pose)
    return fig


JOINT_MARKER_PT = 2.0
"""Radius of the joint circles `draw_linkage` draws (markersize 4 points)."""
LABEL_MARGIN_PX = 3.0
"""Labels keep this much room beyond every joint's circle."""


def label_clearance(ax, lk: Linkage) -> float:
    """The distance in display pixels that labels keep from every joint: its circle (the
    drawn marker or the pin's hole at scale, whichever is larger) plus LABEL_MARGIN_PX."""
    fig = ax.figure
    marker = JOINT_MARKER_PT * fig.dpi / 72.0
    a, b = ax.transData.transform([[0.0, 0.0], [1.0, 0.0]])
    hole = 0.5 * lk.fabrication.hole_diameter * float(np.hypot(*(b - a)))
    return max(marker, hole) + LABEL_MARGIN_PX


def place_labels(ax, lk: Linkage, pose: np.ndarray) -> None:
    """Name every joint and every component on `ax` (the layout must be final): each label
    goes at the nearest spot around its anchor (the joint; a bar's middle or a plate's
    centroid) whose text box keeps `label_clearance` from every joint and does not cover
    a label placed before it. Labels carry gid "label:joint:<name>" and
    "label:component:<name>".

    Args:
        pose: joint positions drawn, shape (J, 2).
    """
    fig = ax.figure
    fig.canvas.draw()  # the transforms of the final layout (aspect applied)
    renderer = fig.canvas.get_renderer()
    to_px = ax.transData.transform
    ok = np.isfinite(pose).all(axis=1)
    joints = to_px(np.where(ok[:, None], pose, 0.0))[ok]
    clear = label_clearance(ax, lk)
    frame = ax.get_window_extent(renderer)
    pt = fig.dpi / 72.0
    angles = np.radians(np.arange(0, 360, 22.5) + 45.0)  # up-right first
    radii_pt = (9, 13, 18, 25, 34, 46, 60, 80)
    taken: list[tuple[float, float, float, float]] = []
    labels = [(n, pose[k], "joint", {"fontsize": 8}) for k, n in enumerate(lk.joint_names)
              if ok[k]]
    cmap = matplotlib.colormaps["tab10"]
    for ci, c in enumerate(lk.components.values()):
        idx = [lk.joint_index(j) for j in c.joints]
        if not ok[idx].all():
            continue
        anchor = pose[idx].mean(axis=0)
        colour = "0.3" if c.fixed else cmap(ci % 10)
        labels.append((c.name, anchor, "component",
                       {"fontsize": 7, "fontstyle": "italic", "color": colour}))
    for name, anchor, kind, style in labels:
        t = ax.annotate(name, anchor, textcoords="offset points", xytext=(0, 0), ha="center",
                        va="center", gid=f"label:{kind}:{name}", zorder=60, **style)
        box = t.get_window_extent(renderer)
        hw, hh = box.width / 2, box.height / 2
        a = to_px(anchor)
        best, best_score = (0.0, 0.0), -np.inf
        for r in radii_pt:
            dx, dy = r * pt * np.cos(angles), r * pt * np.sin(angles)
            cx, cy = a[0] + dx, a[1] + dy
            # distance of each candidate box to every joint (candidates x joints)
            gx = np.maximum(np.abs(joints[None, :, 0] - cx[:, None]) - hw, 0.0)
            gy = np.maximum(np.abs(joints[None, :, 1] - cy[:, None]) - hh, 0.0)
            near = np.hypot(gx, gy).min(axis=1) if len(joints) else np.full(len(cx), np.inf)
            inside = ((cx - hw >= frame.x0) & (cx + hw <= frame.x1)
                      & (cy - hh >= frame.y0) & (cy + hh <= frame.y1))
            free = np.array([not any(cx[q] - hw < b[2] and cx[q] + hw > b[0]
                                     and cy[q] - hh < b[3] and cy[q] + hh > b[1]
                                     for b in taken) for q in range(len(cx))])
            good = (near >= clear) & inside & free
            if good.any():
                q = int(np.argmax(good))
                best = (dx[q], dy[q])
                break
            score = np.where(inside, near, -1.0) + np.where(free, 0.0, -0.5 * clear)
            q = int(np.argmax(score))
            if score[q] > best_score:  # nothing good yet: the farthest from the joints
                best, best_score = (dx[q], dy[q]), float(score[q])
        t.xyann = (best[0] / pt, best[1] / pt)
        c = a + np.array(best)
        taken.append((c[0] - hw, c[1] - hh, c[0] + hw, c[1] + hh))


def plot_motion(lk: Linkage, m: Motion, path: str | Path) -> None:
    """PNG of the linkage with the paths of its trace joints (see `motion_figure`: sample
    0, or the last valid pose and the joint that fails when the cycle locks up)."""
    motion_figure(lk, m).savefig(path, format="png")


def plot_layers(lk: Linkage, positions: np.ndarray, lay: Layering, path: str | Path) -> None:
    """PNG of the footprints coloured by layer at the sample of least clearance (sample
    0 if no two parts share a layer); pins drawn as discs, the closest pair outlined.

    Args:
        positions: the motion's poses, shape (n, J, 2).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon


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
    keep = pin_keepout(lk)  # the disc the layering keeps clear: hardware and spacer rings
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
    keep = pin_keepout(lk)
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


def plot_edit(res: EditResult, path) -> None:
    """Overlay the old (grey, dashed) and new linkage at sample 0 and their trace paths;
    mark target points, dragged joints and the enclosure box. Writes a PNG to `path`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    old, new = res.original, res.linkage
    spec = res.spec
    fig, ax = plt.subplots(figsize=(8, 7), dpi=100)
    shown = list(res.after.trace_boxes)
    m_old = simulate(old, strict=False)
    for lk, m, style, alpha, label in (
        (old, m_old, "--", 0.45, "before"),
        (new, res.motion, "-", 1.0, "after"),
    ):
        colour = "0.5" if label == "before" else "C0"
        draw_linkage(ax, lk, lk.initial, color=colour, alpha=alpha, ls=style)
        for j in shown:
            trace = m.positions[:, lk.joint_index(j), :]
            loop = np.vstack([trace, trace[:1]])
            ax.plot(
                loop[:, 0],
                loop[:, 1],
                style,
                lw=1.2,
                alpha=alpha,
                color="0.5" if label == "before" else "C1",
                label=f"{j} {label}",
            )
    for k, n in enumerate(new.joint_names):
        ax.annotate(n, new.initial[k], textcoords="offset points", xytext=(4, 4), fontsize=8)
    for t in spec.targets:
        p = np.array(t.points)
        ax.plot(p[:, 0], p[:, 1], "x", color="C3", ms=7, mew=2, label=f"target {t.joint}")
    for mv in spec.moves:
        a = old.initial[old.joint_index(mv.joint)]
        ax.annotate("", xy=mv.to, xytext=a, arrowprops={"arrowstyle": "->", "color": "C3"})
    enc = spec.enclosure
    if enc is not None:
        box = res.after.box if enc.shrink is not None else np.array([enc.min, enc.max])
        ax.add_patch(
            Rectangle(
                box[0], *(box[1] - box[0]), fill=False, ec="C2", ls=":", lw=1.5, label="enclosure"
            )
        )
    ax.set_aspect("equal")
    ax.grid(True, lw=0.3)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(f"{new.name}: {'goals met' if res.met else 'stopped short'}", fontsize=10)
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    ax.legend(uniq.values(), uniq.keys(), fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, format="png")
    plt.close(fig)
