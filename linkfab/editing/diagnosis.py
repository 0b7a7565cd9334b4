"""What stopped an edit short: the margin or a part's length (a short step towards the
goals breaks the design), a drag the linkage cannot follow, or, for each unmet goal, the
term or limit that holds it where it is:

- the free joints: the goal is at a (local) minimum over them; the joints that may not
  move are named (a goal that needs a fixed pivot moved, for example);
- other terms: at the solution the goal's descent is balanced by the rise of other terms
  (another goal, a limit, the margin barrier, the regularization), named with their share;
- the solver's limits: its evaluations, its rounds, or its termination tolerances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from linkfab.editing.problem import EditProblem
from linkfab.editing.result import EditReport
from linkfab.editing.terms import Measure, Term
from linkfab.kinematics.motion import simulate

BLOCK_STEP = 0.05  # mm: a goal step this short that breaks the margin means "at the margin"
REACH = 0.01  # a goal is at a minimum when the free joints can remove < 1 % of its cost
HOLD = 0.2  # a term holds a goal back when it takes this share of the goal's descent


@dataclass(frozen=True)
class Ending:
    """How the least squares ended: the solver's `status` of the round kept (0: out of
    evaluations) and why the rounds stopped ("met", "stalled", "blocked", "rounds")."""

    status: int = 1
    reason: str = "met"


def blocked(pb: EditProblem, z: np.ndarray) -> tuple[str, str, int] | None:
    """Whether the margin (or a part's length) holds the design back: a step of BLOCK_STEP
    mm (or less) from z along the steepest descent of the goal terms (every term but the
    barrier and the regularization) breaks the design. All candidate steps are one batched
    simulate.

    Returns:
        ("margin", joint, sample) of the first triangle that reaches the floor or locks,
        ("part", "part 'crank' (O-A)", -1) for a part at its shortest, or None.
    """
    if pb.nf == 0:
        return None
    r, Jr = pb.evaluate(z)
    if not np.all(np.isfinite(r)):  # pragma: no cover (z is a design the solver accepted)
        return None
    keep = np.zeros(pb.R, bool)
    for b in pb.blocks:
        keep[b.rows] = b.kind not in ("barrier", "regularization")
    g = Jr[keep].T @ r[keep]
    ng = float(np.linalg.norm(g[: pb.nf]))
    if ng == 0.0:
        return None
    d = np.zeros(pb.V)
    d[: pb.nf] = -g[: pb.nf] / ng
    steps = BLOCK_STEP * np.array([0.1, 0.2, 0.5, 1.0])
    zs = z + steps[:, None] * d
    bad = np.flatnonzero(pb.broken(pb.simulate(zs), pb.design(zs)))
    if not len(bad):
        return None
    c = int(bad[0])
    return pb.why_broken(pb.simulate(zs[c]), pb.design(zs[c]))


def limit_stops(
    pb: EditProblem,
    stuck: tuple[str, str, int] | None,
    stop: np.ndarray | None,
    after: EditReport,
) -> list[str]:
    """What held the whole edit back: the margin or a part's length (`stuck`, from
    `blocked`), or a drag only partly done (`stop`: the first broken design beyond it)."""
    lk, parts = pb.linkage, []
    if stuck is not None and stuck[0] == "margin":
        parts.append(
            f"stopped at the margin: a {BLOCK_STEP:g} mm step towards the goals would bring "
            f"1-|t| of joint '{stuck[1]}' below {pb.floor:.4g} at sample {stuck[2]} (or "
            f"lock the linkage); min 1-|t| now {after.margin:.4f} at sample {after.margin_sample}"
        )
    elif stuck is not None:
        parts.append(
            f"stopped at a part's length: a {BLOCK_STEP:g} mm step towards the goals would make "
            f"{stuck[1]} shorter than {pb.min_part:g} mm (two "
            f"{lk.fabrication.hole_diameter:g} mm pin holes and the web between them)"
        )
    if pb.fraction < 1.0:
        moved = ", ".join(f"'{mv.joint}'" for mv in pb.spec.moves)
        why = "the linkage locks up or its margin falls to the floor"
        if stop is not None:
            cause = pb.why_broken(simulate(lk, initial=stop, strict=False), stop)
            if cause[0] == "part":
                why = f"{cause[1]} gets shorter than {pb.min_part:g} mm (its pin holes)"
        parts.append(f"moved {moved} only {100 * pb.fraction:.1f} % of the way: further on {why}")
    return parts


def held_back(
    cur: EditProblem, z: np.ndarray, unmet: list[Measure], ending: Ending
) -> dict[str, tuple[str, str]]:
    """For each unmet goal with residual rows: (what holds it, one sentence), from the
    weighted problem `cur` the solver ended with at z.

    A goal with residual r_u and Jacobian J_u is at a minimum over the free joints when
    the Gauss–Newton step of that goal alone would remove less than REACH of its cost.
    Otherwise the terms whose cost rises along its steepest descent d = −J_uᵀr_u/|J_uᵀr_u|
    hold it, each by its share (J_tᵀr_t)·d / |J_uᵀr_u| (the shares sum to 1 at a
    stationary point); with no such term the solver's limits stopped it.
    """
    if cur.V == 0:  # nothing is free: the drag's message says what stopped it
        return {}
    r, J = cur.evaluate(z)
    names = {t.name for t in unmet}
    goals = [b for b in cur.blocks if b.name in names]
    if not goals or not np.all(np.isfinite(r)):
        return {}
    grad = {b.name: J[b.rows].T @ r[b.rows] for b in cur.blocks}
    out = {}
    for b in goals:
        ru, Ju, gu = r[b.rows], J[b.rows], grad[b.name]
        step = np.linalg.lstsq(Ju, -ru, rcond=None)[0]
        reach = 1.0 - float(np.sum((ru + Ju @ step) ** 2) / max(np.sum(ru**2), 1e-300))
        ng = float(np.linalg.norm(gu))
        if reach < REACH or ng == 0.0:
            out[b.name] = ("free joints", _at_minimum(cur, b))
            continue
        shares = {o.name: float(grad[o.name] @ -gu) / ng**2 for o in cur.blocks if o is not b}
        holders = sorted((s, n) for n, s in shares.items() if s >= HOLD)[::-1]
        if holders:
            by = ", ".join(f"{_term_text(cur, n)} ({s:.0%})" for s, n in holders)
            out[b.name] = (holders[0][1], f"{b.name} is held back by {by}")
        else:
            out[b.name] = _solver_limit(cur, b, ending)
    return out


def _at_minimum(cur: EditProblem, b: Term) -> str:
    """The sentence for goal `b` at a minimum over the free joints."""
    s = cur.scope
    names = s.linkage.joint_names
    free = ", ".join(names[k] for k in s.free)
    fixed = [k for k in range(s.J) if k not in set(s.free.tolist()) | set(s.moved.tolist())]
    joint = b.path_joint()
    if joint is not None:  # only the joints its path depends on
        dep = np.max(np.abs(s.reference.jacobian[:, joint]), axis=(0, 1, 3)) > 0
        fixed = [k for k in fixed if dep[k]]
    text = f"{b.name} is at a minimum over the free joints {free}: no small move of them gets it closer"
    if fixed:
        held = ", ".join(names[k] for k in fixed)
        text += f"; it depends on {held}, which may not move (list them in [limits] free)"
    return text


def _term_text(cur: EditProblem, name: str) -> str:
    """How a term that holds a goal back is named in the message."""
    kind = next(t.kind for t in cur.blocks if t.name == name)
    s = cur.scope
    if kind == "barrier":
        return f"the margin barrier (1-|t| near its floor {s.floor:.4g})"
    if kind == "regularization":
        return f"the regularization ([solver] regularization = {s.spec.solver.regularization:g})"
    if kind == "margin":
        return f"the margin limit ([limits] margin = {s.limit:g})"
    if kind == "bar_length":
        return "the bar-length limit ([limits] bar_length)"
    return name


def _solver_limit(cur: EditProblem, b: Term, ending: Ending) -> tuple[str, str]:
    """(what, sentence) when no term holds goal `b`: the solver's own limits."""
    solver = cur.spec.solver
    if ending.status == 0:
        n = solver.max_evaluations
        text = f"the least squares used all its {n} evaluations ([solver] max_evaluations)"
        return "max_evaluations", f"{b.name}: {text}"
    if ending.reason == "rounds":
        return "rounds", f"{b.name}: still gaining after {solver.rounds} rounds ([solver] rounds)"
    text = "the solver's steps became too small to gain (its termination tolerances)"
    return "tolerances", f"{b.name}: {text}"
