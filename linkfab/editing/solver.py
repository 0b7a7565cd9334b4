"""The edit's solver: joint drags by homotopy, then Levenberg–Marquardt with the exact
Jacobian and continuation rounds, and the edited design it ends with.

    spec → EditProblem → drags by homotopy → least squares, then continuation rounds
    (augmented Lagrangian for the constraints, heavier weights for unmet goals)
    → the design rounded to the file's 1e-6 mm, measured → EditResult
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from threadpoolctl import ThreadpoolController

from linkfab.editing.diagnosis import Ending, blocked, held_back, limit_stops
from linkfab.editing.parts import DECIMALS
from linkfab.editing.problem import EditProblem
from linkfab.editing.result import EditReport, EditResult
from linkfab.editing.spec import EditSpec, SolverSettings, as_spec
from linkfab.editing.terms import Measure
from linkfab.errors import DesignError, EditError
from linkfab.kinematics.motion import Motion, simulate
from linkfab.model.design import Linkage

MOVE_FRACTIONS = (1.0, 0.75, 0.5, 0.25, 0.125, 1 / 16, 1 / 32, 1 / 64)
DRAG_ROUNDS = 40  # homotopy rounds of a drag
DRAG_EVALUATIONS = 50  # evaluations of the least squares after each drag step
JACOBIANS = ("analytic", "2-point", "batched-fd")


@dataclass
class Counts:
    """Residual evaluations and Jacobians over the whole edit."""

    evaluations: int = 0
    jacobians: int = 0


def edit(
    linkage: Linkage,
    spec: EditSpec | Mapping[str, Any] | str | Path,
    *,
    jacobian: str = "analytic",
) -> EditResult:
    """Edit `linkage` to meet the goals of `spec`, never accepting a broken design.

    Args:
        linkage: the design to edit (its cycle must complete).
        spec: an EditSpec, the edit-file structure as a dict, or an edit file path.
        jacobian: "analytic" (the exact state derivatives), or for benchmarks and checks
            "2-point" (forward differences as scipy's, one simulate per variable) or
            "batched-fd" (the same forward differences, all V + 1 designs in one
            batched simulate); the same solver with each.
    Returns:
        The EditResult; `met` tells whether every goal was reached.
    Raises:
        EditError: the spec is invalid or impossible (names the entry and the joint).
        LockupError: `linkage` itself locks up.
    """
    spec = as_spec(spec)
    if jacobian not in JACOBIANS:
        raise EditError(f"jacobian must be 'analytic', '2-point' or 'batched-fd', got {jacobian!r}")
    with one_blas_thread():
        pb = EditProblem(linkage, spec)
        counts = Counts()
        before = pb.at_fraction(0.0).report(pb.z_original, pb.reference)
        pb, z, stop = _drag(pb, pb.z_original.copy(), jacobian, counts)
        z, cur, ending = _continuation(pb, z, spec.solver, jacobian, counts)
        return _finish(pb, cur, z, stop, before, counts, ending)


def one_blas_thread():
    """A context that limits BLAS/LAPACK to one thread.

    The edit's matrices are small (about 2000 × 16): threaded BLAS only adds overhead,
    and on a busy machine its spinning threads make an edit 2–20× slower. Hold this
    around `EditProblem.step` calls in an interactive editor as well. The libraries are
    looked up again only when modules were imported since the last look-up (threadpoolctl's
    look-up takes 0.3 ms, a tenth of an edit).
    """
    global _CONTROLLER
    if _CONTROLLER is None or _CONTROLLER[0] != len(sys.modules):
        _CONTROLLER = (len(sys.modules), ThreadpoolController())
    return _CONTROLLER[1].limit(limits=1, user_api="blas")


_CONTROLLER: tuple[int, ThreadpoolController] | None = None


def _drag(
    pb: EditProblem, z: np.ndarray, jacobian: str, counts: Counts
) -> tuple[EditProblem, np.ndarray, np.ndarray | None]:
    """Drag the moved joints by homotopy: step them as far along their way as the linkage
    stays unbroken, the free joints as they are or moved along the tangent of the solution
    path (whichever costs less), adapt the free joints, repeat.

    Returns:
        (the problem at the fraction reached, z, the first broken design one step further
        or None).
    """
    if not len(pb.moved):
        return pb, z, None
    fraction, stop = 0.0, None
    budget = min(pb.spec.solver.max_evaluations, DRAG_EVALUATIONS)
    for _ in range(DRAG_ROUNDS):
        fr = fraction + (1.0 - fraction) * np.array(MOVE_FRACTIONS)
        dz = _tangent(pb, z, counts)
        zs = np.stack([np.broadcast_to(z, (len(fr), len(z))), z + (fr - fraction)[:, None] * dz])
        cost = pb.at_fraction(np.r_[fr, fr]).cost(zs.reshape(2 * len(fr), len(z))).reshape(2, -1)
        ok = np.flatnonzero(np.isfinite(np.min(cost, axis=0)))
        c = (ok[0] if len(ok) else len(fr)) - 1  # the shortest broken step
        stop = pb.at_fraction(fr[c]).design(z) if c >= 0 else stop
        if not len(ok):
            break
        fraction = float(fr[ok[0]])
        pb = pb.at_fraction(fraction)
        z = _solve(pb, zs[np.argmin(cost[:, ok[0]]), ok[0]], budget, jacobian, counts)[0]
        if fraction >= 1.0:
            break
    return pb.at_fraction(fraction), z, stop


def _tangent(pb: EditProblem, z: np.ndarray, counts: Counts) -> np.ndarray:
    """dz/d(fraction) of the least-squares solution as the drag goes on (Gauss–Newton:
    J dz = −∂r/∂fraction in the least-squares sense), or zero where it is not defined."""
    if pb.V == 0:
        return np.zeros_like(z)
    r, Jr = pb.evaluate(z)
    h = 1e-6
    dr = (pb.at_fraction(pb.fraction + h).residuals(z) - r) / h
    counts.evaluations += 1
    counts.jacobians += 1
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(dr))):
        return np.zeros_like(z)
    return np.linalg.lstsq(Jr, -dr, rcond=None)[0]


def _continuation(
    pb: EditProblem, z: np.ndarray, solver: SolverSettings, jacobian: str, counts: Counts
) -> tuple[np.ndarray, EditProblem, Ending]:
    """Least squares, then continuation: constraints by augmented-Lagrangian shifts
    (σ ← max(0, σ + g), weight ×10 when the violation stalls), unmet goals ×10. Stops
    when every goal is met, when the margin barrier holds the design back, or when two
    rounds in a row gain less than 10 %.

    Returns:
        (z, weighted problem, how it ended) of the round that falls least short.
    """
    weight: dict[str, float] = {}
    shift: dict[str, np.ndarray] = {}
    worst: dict[str, float] = {}
    best, stalls, reason = (math.inf, z, pb, 1), 0, "rounds"
    for _ in range(solver.rounds):
        cur = pb.weighted(weight, shift)
        z, status = _solve(cur, z, solver.max_evaluations, jacobian, counts)
        m = pb.simulate(z)
        terms = pb.terms(z, m)
        short = _shortfall(terms)
        stalls = stalls + 1 if short > 0.9 * best[0] else 0
        if short < best[0]:
            best = (short, z, cur, status)
        if short == 0 or stalls >= 2 or blocked(cur, z):
            reason = "met" if short == 0 else "stalled" if stalls >= 2 else "blocked"
            break  # done, no longer gaining, or held back by the margin
        _stiffen(cur, cur.constraints(z, m), terms, weight, shift, worst)
    return best[1], best[2], Ending(best[3], reason)


def _stiffen(
    cur: EditProblem,
    g: Mapping[str, np.ndarray],
    terms: tuple[Measure, ...],
    weight: dict[str, float],
    shift: dict[str, np.ndarray],
    worst: dict[str, float],
) -> None:
    """The next round's weights and shifts (updated in place): per constraint with values
    `g`, σ ← max(0, σ + g), and weight ×10 (σ / 10) when its violation fell by less than
    ×4; every unmet target or preserve weight ×10."""
    for name, gv in g.items():
        v = float(max(0.0, np.max(gv)))
        w = weight.get(name, 1.0)
        sig = np.maximum(cur.shift[name] + gv, 0.0)
        if v > 0.25 * worst.get(name, np.inf):
            w, sig = 10.0 * w, sig / 10.0  # same multiplier μ = w·σ, stiffer penalty
        weight[name], shift[name], worst[name] = w, sig, v
    for t in terms:
        if t.kind in ("target", "preserve") and not t.met:
            weight[t.name] = weight.get(t.name, 1.0) * 10.0


def _shortfall(terms: tuple[Measure, ...]) -> float:
    """How far the goals fall short, summed relative to their limits (0 when all are met)."""
    out = 0.0
    for t in terms:
        if not t.goal or t.met:
            continue
        if t.kind in ("margin", "parts"):
            out += (t.limit - t.value) / t.limit if t.limit > 0 else 1.0
        elif t.kind == "move":
            out += t.value
        else:
            out += t.value / t.limit - 1.0 if t.limit > 0 else t.value
    return out


LADDER = np.array([0.003, 0.03, 0.3, 3.0])  # damping of the trial steps, × λ
LAMBDA0 = 0.1  # the first λ, relative to diag(JᵀJ) (× LADDER: 3e-4 … 0.3)
LAMBDA_MAX = 1e10  # no trial step gains even this damped: a minimum
FTOL = 1e-10  # stop when a step gains less than this fraction of the cost
XTOL = 1e-10  # or moves z less than this (relative)
GTOL = 1e-12  # or the gradient is this small
FAST_RHO = 0.75  # a least damped step that gained this share of its model's prediction:
# the next iteration tries that step alone, with derivatives (one simulate, not two)


def _solve(
    pb: EditProblem, z: np.ndarray, max_nfev: int, jacobian: str, counts: Counts
) -> tuple[np.ndarray, int]:
    """Levenberg–Marquardt from z with the exact Jacobian; broken candidates are refused.

    Each iteration forms the damped Gauss–Newton steps for the 4 dampings λ·LADDER, over
    the joints (z + δ) and over the link lengths (`LengthCoordinates`: p + δ mapped back
    to z), evaluates those 8 designs in one batched simulate, and moves to the cheapest
    if it lowers the cost; then one simulate with derivatives there gives the next
    residuals and Jacobian. λ follows the damping taken (×100 when none gains). After a
    least damped step that gained as its model predicted (FAST_RHO), the next iteration
    first tries that step alone, evaluated with derivatives at once: near the solution
    one simulate per iteration. The first
    λ keeps the first steps short (a full Gauss–Newton step from a ±5 % start can land in
    another branch of the linkage). It stops at the evaluation budget (status 0), when a
    step gains less than FTOL (2), moves less than XTOL (3) or the gradient vanishes (1),
    or one step past the first design on its way that meets every goal but a drag with no
    constraint pressing (4): that step takes the goals inside their tolerances, not on
    their edge; going on would only move the joints further from the design the edit
    started from. (A constraint that presses, like a shrinking enclosure, holds the
    solution on its edge: then it converges as by the tolerances.)

    Returns:
        (z', status: 0 when it used all `max_nfev` simulates).
    """
    if pb.V == 0:
        return z, 1
    lin = _Linearization(pb, jacobian, counts)
    r, J, met = lin.at(z)
    if r is None:
        return z, 1
    if met and not _pressing(pb, r):  # already there (a polished start, a later round)
        return z, 4
    coords = pb.coordinates()
    c, lam, status, was_met, fast = 0.5 * float(r @ r), LAMBDA0, 1, False, None
    L = len(LADDER)
    while True:
        if lin.calls >= max_nfev:
            status = 0
            break
        g = J.T @ r
        if float(np.max(np.abs(g))) <= GTOL:
            status = 1
            break
        x = pb.design(z)
        step = None
        if fast is not None:  # the model predicts well: the least damped step alone
            cand, pred = _candidates(J, r, lam, z, x, coords, fast)
            out = lin.at(cand[0]) if np.all(np.isfinite(cand[0])) else (None, None, False)
            if out[0] is not None and 0.5 * float(out[0] @ out[0]) < c:
                lam = max(lam * LADDER[0], 1e-12)
                step = (cand[0], out, fast, pred[0])
            fast = None
        if step is None:
            cand, pred = _candidates(J, r, lam, z, x, coords)
            cost = pb.cost(cand)
            counts.evaluations += 1
            lin.calls += 1
            b = int(np.argmin(cost))
            if not cost[b] < c:
                lam *= 100.0
                if lam > LAMBDA_MAX:
                    status = 2
                    break
                continue
            lam = max(lam * LADDER[b % L], 1e-12)
            out = lin.at(cand[b])
            if out[0] is None:  # pragma: no cover (the same design evaluated twice)
                lam *= 100.0
                continue
            step = (cand[b], out, b // L if b % L == 0 else None, pred[b])
        z_new, (r_new, J_new, met), space, predicted = step
        c_new = 0.5 * float(r_new @ r_new)
        gain = (c - c_new) / c if c > 0 else 0.0
        if space is not None and predicted > 0 and (c - c_new) > FAST_RHO * predicted:
            fast = space
        small = float(np.linalg.norm(z_new - z)) <= XTOL * (XTOL + float(np.linalg.norm(z)))
        z, r, J, c = z_new, r_new, J_new, c_new
        if gain < FTOL:
            status = 2
            break
        if small:
            status = 3
            break
        met = met and not _pressing(pb, r)
        if met and was_met:  # one step past the first design that meets every goal
            status = 4
            break
        was_met = met
    return z, status


def _pressing(pb: EditProblem, r: np.ndarray) -> bool:
    """Whether a constraint block (enclosure, bar lengths, margin) has a row > 0 at the
    design of the residuals r: it still presses on the solution."""
    return any(b.constraint and np.any(r[b.rows] > 0) for b in pb.blocks)


def _candidates(
    J: np.ndarray, r: np.ndarray, lam: float, z: np.ndarray, x: np.ndarray, coords,
    only: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The trial designs (S, V) and the reductions of ½|r|² their Gauss–Newton models
    predict (S,): the damped steps λ·LADDER over z, then over the link lengths when any
    free joint has them (JᵀJ and Jᵀr carried over: TᵀJᵀJT, TᵀJᵀr); a row whose lengths
    do not close a triangle is z itself (no gain: never taken). `only` (0: z, 1: the
    lengths): the least damped step of that set alone."""
    A, g = J.T @ J, J.T @ r
    sets = [(A, g, None)]
    if coords.active:
        T = coords.dz(x)
        sets.append((T.T @ A @ T, T.T @ g, T))
    out, pred = [], []
    for k, (Ak, gk, T) in enumerate(sets):
        if only is not None and k != only:
            continue
        d = _damped(Ak, gk, lam, 1 if only is not None else None)
        pred.append(-(d @ gk + 0.5 * np.einsum("sv,vw,sw->s", d, Ak, d)))
        out.append(z + d if T is None else coords.z_of(coords.p_of(z, x) + d, x))
    cand = np.concatenate(out)
    cand = np.where(np.isfinite(cand).all(axis=-1, keepdims=True), cand, z)
    return cand, np.concatenate(pred)


def _damped(A: np.ndarray, g: np.ndarray, lam: float, first: int | None = None) -> np.ndarray:
    """The steps δ solving (A + λ·s·diag A) δ = −g for s in LADDER (its `first` only),
    (S, V)."""
    s = LADDER if first is None else LADDER[:first]
    d = np.maximum(A.diagonal(), 1e-12 * max(float(A.diagonal().max()), 1e-300))
    M = A[None] + (lam * s)[:, None, None] * (d * np.eye(len(d)))[None]
    return np.linalg.solve(M, -np.broadcast_to(g, (len(s), len(g)))[..., None])[..., 0]


class _Linearization:
    """Residuals, Jacobian and whether the goals are met at a design, by the Jacobian
    kind of the edit; `calls` counts its simulates (the evaluation budget)."""

    def __init__(self, pb: EditProblem, jacobian: str, counts: Counts):
        self.pb, self.kind, self.counts, self.calls = pb, jacobian, counts, 0

    def at(self, z: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None, bool]:
        """(r, J, goals met) at z; (None, None, False) where the design is broken."""
        pb = self.pb
        if self.kind == "analytic":
            m = pb._reference_at(z)
            if m is None:
                m = pb.simulate(z, derivatives=True)
                self.calls += 1
                self.counts.jacobians += 1
            ev, r, J, values = pb.linearize(z, m)
        else:
            m = self._fd_motion(z)
            ev, r, _, values = pb._assemble(z, m, False)
            J = ((self.rows - r) / self.h[:, None]).T
        if not np.all(np.isfinite(r)):
            return None, None, False
        return r, J, pb.goals_met(ev, values)

    def _fd_motion(self, z: np.ndarray) -> Motion:
        """The motion of z itself; the residuals of the forward-difference designs z + h_v
        e_v go to `rows` (V, R), their steps to `h`."""
        pb = self.pb
        step = np.sqrt(np.finfo(float).eps) * np.maximum(1.0, np.abs(z))
        self.h = step
        pts = z + np.diag(step)
        if self.kind == "batched-fd":  # all V + 1 designs in one simulate
            mb = pb.simulate(np.concatenate([pts, z[None]]))
            self.rows = pb._assemble(pts, _pick(mb, slice(0, -1)), False)[1]
            m = _pick(mb, -1)
            self.calls += 1
            self.counts.evaluations += 1
        else:  # one simulate per design, as scipy's "2-point"
            self.rows = np.stack([pb.residuals(p) for p in pts])
            m = pb.simulate(z)
            self.calls += len(pts) + 1
            self.counts.evaluations += len(pts) + 1
        self.counts.jacobians += 1
        return m


def _pick(m: Motion, i) -> Motion:
    """Design(s) `i` of the batched motion `m` (without derivatives)."""
    return Motion(
        positions=m.positions[i],
        angles=m.angles[i],
        joint_names=m.joint_names,
        valid=m.valid[i],
        margin=m.margin[i],
        triangle_joints=m.triangle_joints,
        t2=None if m.t2 is None else m.t2[i],
        closing=m.closing,
    )


def _finish(
    pb: EditProblem,
    cur: EditProblem,
    z_solved: np.ndarray,
    stop: np.ndarray | None,
    before: EditReport,
    counts: Counts,
    ending: Ending,
) -> EditResult:
    """The edited design at 1e-6 mm (what its file says), measured by its own simulation,
    and the message of what it met and what stopped it."""
    linkage = pb.linkage
    pb, z, new, motion = _rounded(pb, z_solved)
    m_opt = pb.simulate(z)
    after = pb.report(z, m_opt)
    consistent = motion.complete and np.allclose(motion.positions, m_opt.positions, atol=1e-5)
    unmet = [t for t in after.terms if t.goal and not t.met]
    stuck = blocked(cur, z_solved) if unmet else None
    at_margin = (stuck is not None and stuck[0] == "margin") or pb.fraction < 1.0
    parts = limit_stops(pb, stuck, stop, after)
    if not consistent:  # pragma: no cover (a plan of the new x̄ that places joints otherwise)
        parts.append("the edited design's own reconstruction differs from the optimised one")
    held = {}
    if unmet:
        parts.append("unmet: " + "; ".join(t.describe() for t in unmet))
        held = _held(cur, z_solved, unmet, stuck, ending)
        if any(text for _, text in held.values()):
            parts.append("what stopped it: " + "; ".join(text for _, text in held.values()))
    met = not unmet and consistent
    moves = {
        n: float(np.linalg.norm(new.initial[k] - linkage.initial[k]))
        for k, n in enumerate(linkage.joint_names)
    }
    return EditResult(
        linkage=new,
        original=linkage,
        met=met,
        message="all goals met" if met else "stopped short: " + "; ".join(parts),
        before=before,
        after=after,
        moves=MappingProxyType(moves),
        evaluations=counts.evaluations,
        iterations=counts.jacobians,
        at_margin=at_margin,
        motion=motion,
        spec=pb.spec,
        stopped_by=MappingProxyType({name: by for name, (by, _) in held.items()}),
    )


def _held(
    cur: EditProblem,
    z: np.ndarray,
    unmet: list[Measure],
    stuck: tuple[str, str, int] | None,
    ending: Ending,
) -> dict[str, tuple[str, str]]:
    """Unmet goal -> (what holds it, the sentence; empty when `limit_stops` said it)."""
    if stuck is None:
        return held_back(cur, z, unmet, ending)
    by = "margin" if stuck[0] == "margin" else "part length"
    return {t.name: (by, "") for t in unmet}


def _rounded(pb: EditProblem, z: np.ndarray) -> tuple[EditProblem, np.ndarray, Linkage, Motion]:
    """(problem, z, design, its motion) of z rounded to DECIMALS; never a broken design:
    if it does not validate or complete its cycle, the original."""
    z = z.copy()
    z[: pb.nf] = np.round(z[: pb.nf], DECIMALS)
    try:
        new = pb.linkage.replace(initial=np.round(pb.design(z), DECIMALS))
        motion = simulate(new, strict=False)
    except DesignError:  # pragma: no cover (the part guard keeps joints of a part apart)
        motion = None
    if motion is None or not motion.complete:  # pragma: no cover (see above)
        original = pb.at_fraction(0.0 if len(pb.moved) else 1.0)
        return original, pb.z_original.copy(), pb.linkage, pb.reference
    return pb, z, new, motion
