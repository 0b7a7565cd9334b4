"""Matplotlib figures of a linkage (imported only by commands that plot)."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

from linkfab.design import Linkage
from linkfab.geometry import convex_hull
from linkfab.motion import Motion
from linkfab.plan import plan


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


def lockup(lk: Linkage, m: Motion) -> tuple[int, int | None, tuple[str, ...]] | None:
    """Where a single design's motion locks up, or None when the cycle completes.

    Returns:
        (sample, shown, joints): the first invalid sample i; the last valid sample before
        it, i − 1 (None when i = 0); and the joints that cannot be
        placed there: the triangles that fail to close from placed sources (the cause,
        not the joints placed from them), in plan order.
    """
    if m.complete:
        return None
    i = int(np.argmin(m.valid))
    shown = i - 1 if i > 0 else None
    ok = np.isfinite(m.positions[i]).all(axis=-1)
    roots = tuple(
        lk.joint_names[s.joint]
        for s in plan(lk).triangles
        if not ok[s.joint] and all(ok[q] for q in s.sources)
    )
    if not roots:  # placed, but a redundant length fails (over-constrained): name the joints
        roots = tuple(n for n, good in zip(lk.joint_names, ok) if not good)
    return i, shown, roots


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
    for k, n in enumerate(lk.joint_names):
        ax.annotate(n, pose[k], textcoords="offset points", xytext=(4, 4), fontsize=8)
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
    if lk.motion.trace:
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def plot_motion(lk: Linkage, m: Motion, path: str | Path) -> None:
    """PNG of the linkage with the paths of its trace joints (see `motion_figure`: sample
    0, or the last valid pose and the joint that fails when the cycle locks up)."""
    motion_figure(lk, m).savefig(path, format="png")
