"""`linkfab edit DESIGN --spec EDITS.toml -o NEW.toml [--plot FILE.png]`.

Exit codes (as for `simulate`): 0 the edit met every goal; 1 it stopped short (held back
by the margin, a move only partly done, a goal not reached) or the input design locks up;
2 bad input (design or edit file refused, unknown joint, impossible spec). On 0 and 1 the
edited design is written to NEW.toml: it always completes its cycle above the margin
floor, so a partial edit is a usable design; the report on stdout says what is missing.

NEW.toml may not be the design file itself (nor the edit file, nor the plot) unless
`--in-place` is given, and even then a design is overwritten only by an edit that met
every goal: a failed edit (exit 1) leaves it byte for byte as it was.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from linkfab import design
from linkfab.cli.main import EXIT_FAIL, EXIT_OK, check_outputs, write_atomic, write_text_atomic
from linkfab.editing.editor import EditResult, edit, read_spec
from linkfab.errors import InternalError, OutputError
from linkfab.motion import simulate


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Whether paths `a` and `b` name one file: equal once resolved (symlinks, "..",
    relative paths), or, when both exist, the same file (`os.path.samefile`: hard links,
    bind mounts, case-insensitive file systems)."""
    pa, pb = Path(a), Path(b)
    if pa.resolve() == pb.resolve():
        return True
    try:
        return os.path.samefile(pa, pb)
    except OSError:  # one does not exist (or cannot be examined): not the same file
        return False


def check_edit_paths(args: argparse.Namespace, in_place: bool) -> bool:
    """Refuse outputs that would overwrite an input (OutputError, exit 2), before any
    work: -o the design without --in-place, -o the edit file, --plot any of the others.

    Returns:
        whether -o is the design file (allowed by --in-place).
    """
    over_design = same_file(args.out, args.design)
    if over_design and not in_place:
        raise OutputError(
            f"-o {args.out} is the design file {args.design}: give another -o, or --in-place "
            "to overwrite it (only with an edit that meets every goal)"
        )
    if same_file(args.out, args.spec):
        raise OutputError(f"-o {args.out} is the edit file {args.spec}: give another -o")
    if args.plot:
        for what, other in (("design", args.design), ("edit", args.spec), ("-o", args.out)):
            if same_file(args.plot, other):
                name = "the -o file" if what == "-o" else f"the {what} file"
                raise OutputError(f"--plot {args.plot} is {name} {other}: give another --plot")
    return over_design


def cmd_edit(args: argparse.Namespace) -> int:
    """Run the edit of `args.design` by `args.spec`; write `args.out` (and `args.plot`).

    `args.in_place` (--in-place; absent means False) allows `args.out` to be the design."""
    in_place = bool(getattr(args, "in_place", False))
    over_design = check_edit_paths(args, in_place)
    check_outputs(args.out, png=(args.plot,))
    lk = design.load(args.design)
    spec = read_spec(args.spec)
    res = edit(lk, spec)
    print(res.summary())
    text = res.to_toml()
    _check_working(res, text, args.out)
    if over_design and not res.met:
        print(
            f"linkfab: {args.design} left unchanged: --in-place overwrites the design only "
            "with an edit that meets every goal; give another -o to keep this partial edit",
            file=sys.stderr,
        )
    else:
        write_text_atomic(args.out, text)
    if args.plot:
        write_atomic(args.plot, lambda p: plot_edit(res, p))
    return EXIT_OK if res.met else EXIT_FAIL


def _check_working(res: EditResult, text: str, out: str) -> None:
    """The text to be written must read back as the edited design and complete its cycle
    (the editor guarantees it; this guards the file against a bug). Nothing is written
    otherwise."""
    try:
        new = design.loads(text, source=str(out))
        ok = new == res.linkage and simulate(new, strict=False).complete
    except Exception as e:  # pragma: no cover (a bug in the editor or the writer)
        raise InternalError("edit", str(out), e) from e
    if not ok:  # pragma: no cover (see above)
        cause = AssertionError("the edited design does not read back as edited; not written")
        raise InternalError("edit", str(out), cause)


def plot_edit(res: EditResult, path) -> None:
    """Overlay the old (grey, dashed) and new linkage at sample 0 and their trace paths;
    mark target points, dragged joints and the enclosure box. Writes a PNG to `path`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from linkfab.present.figures import draw_linkage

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
