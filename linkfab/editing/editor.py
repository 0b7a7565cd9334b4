"""Edit stage: move the joints x̄ of a linkage to meet motion goals, with the exact state
derivatives ∂x/∂x̄ of `simulate(derivatives=True)`.

The user states what should change (trace targets, joint moves, an enclosure) and what
must stay (preserved paths, limits). `edit` optimises the free joint positions by
Levenberg–Marquardt with the analytic Jacobian (several dampings at once, over the joint
coordinates and over the link lengths, in one batched simulate) and never accepts a
broken design: a candidate whose cycle locks up, or whose margin 1 − |t| falls to the
floor at any sample, evaluates to NaN and is refused; it stops one step past the first
design that meets every goal.

The modules of `linkfab.editing`, in the order an edit runs:

    spec       the edit file (read_spec / spec_from_dict) → EditSpec
    scope      the variables and what they act on, checked against the design
    parts      the part-length guard
    terms      one class per term kind: residual, Jacobian, measure
    problem    EditProblem: the terms assembled into one least-squares problem
    coords     the link-length coordinates of the free joints (the second step set)
    solver     edit: drags by homotopy, least squares, continuation rounds
    diagnosis  what stopped an edit short: the margin, a part, a term or a limit
    result     EditReport, EditResult (summary, to_dict, to_toml)
    writer     the edited design file (tomlkit: the original's comments and layout)

This module gathers the edit API. Edit files are specified in README.md ("Editing a
design"). Lengths are mm, sample indices refer to the design's [motion].
"""

from __future__ import annotations

from linkfab.editing.parts import DECIMALS, PART_TOLERANCE, PART_WEB, min_part_length
from linkfab.editing.problem import EditProblem
from linkfab.editing.result import EditReport, EditResult
from linkfab.editing.solver import edit, one_blas_thread
from linkfab.editing.spec import (
    DEFAULT_ENCLOSURE_TOLERANCE,
    DEFAULT_MARGIN,
    DEFAULT_PRESERVE_TOLERANCE,
    DEFAULT_TARGET_TOLERANCE,
    EditSpec,
    Enclosure,
    Limits,
    Move,
    Preserve,
    SolverSettings,
    Target,
    as_spec,
    loads_spec,
    read_spec,
    spec_from_dict,
)
from linkfab.editing.terms import Measure, Term

__all__ = [
    "DECIMALS",
    "DEFAULT_ENCLOSURE_TOLERANCE",
    "DEFAULT_MARGIN",
    "DEFAULT_PRESERVE_TOLERANCE",
    "DEFAULT_TARGET_TOLERANCE",
    "PART_TOLERANCE",
    "PART_WEB",
    "EditProblem",
    "EditReport",
    "EditResult",
    "EditSpec",
    "Enclosure",
    "Limits",
    "Measure",
    "Move",
    "Preserve",
    "SolverSettings",
    "Target",
    "Term",
    "as_spec",
    "edit",
    "loads_spec",
    "min_part_length",
    "one_blas_thread",
    "read_spec",
    "spec_from_dict",
]
