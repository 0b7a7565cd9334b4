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

from linkfab.editing.editor import EditResult, edit, read_spec
from linkfab.errors import EXIT_FAIL, EXIT_OK, InternalError, OutputError
from linkfab.kinematics.motion import simulate
from linkfab.model import design
from linkfab.pipeline.outdir import check_outputs, write_atomic, write_text_atomic
from linkfab.present.figures import plot_edit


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
