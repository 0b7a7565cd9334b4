"""The edit as a least-squares problem: the terms assembled into one residual vector and
its exact Jacobian, over the variables of the scope."""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from linkfab.editing.coords import LengthCoordinates
from linkfab.editing.parts import PART_TOLERANCE
from linkfab.editing.result import EditReport
from linkfab.editing.scope import Scope
from linkfab.editing.spec import EditSpec, as_spec
from linkfab.editing.terms import Evaluation, Measure, Term, build_terms, preserves
from linkfab.kinematics.motion import Motion, simulate
from linkfab.model.design import Linkage


class EditProblem:
    """An edit as a least-squares problem over z = (x̄ of the free joints, 2F values in
    joint order; then xmin, ymin, xmax, ymax of the box when the enclosure shrinks).

    `residuals(z)` maps z of shape B + (V,) to B + (R,) with one batched `simulate`: NaN
    rows where the design is broken (the cycle locks, the margin reaches `floor`, or a
    part gets shorter than its limit). `evaluate(z)` gives residuals and the Jacobian
    (R, V) from the exact state derivatives; `step(z)` is one Gauss–Newton iteration with a
    batched line search, for interactive editors. Treat it as immutable: `at_fraction`,
    `weighted` return copies.

    Attributes:
        scope: the variables and what they act on (`Scope`): linkage, spec, reference
            (the original's Motion with derivatives), free, moved, floor, limit, ...
        fraction: how far along their drag the dragged joints are (0..1).
        blocks: the terms with residual rows, in row order; checks: the terms that are
            only measured (drags, part lengths); R rows, V variables.
        weight, shift: multipliers of ½r² and constraint shifts σ per block (continuation).
    """

    def __init__(self, linkage: Linkage, spec: EditSpec | Mapping[str, Any] | str | Path):
        self.scope = Scope.build(linkage, as_spec(spec))
        placed: list[Term] = []
        rows = 0
        for t in build_terms(self.scope):
            placed.append(replace(t, rows=slice(rows, rows + t.count)))
            rows += t.count
        self.blocks = tuple(t for t in placed if t.count)
        self.checks = tuple(t for t in placed if not t.count)
        self.R = rows
        self.preserves = preserves(self.scope)
        self.fraction = 0.0 if len(self.scope.moved) else 1.0
        self.weight = {b.name: 1.0 for b in self.blocks}
        self.shift = {b.name: np.zeros(b.count) for b in self.blocks if b.constraint}
        self.z_original = self.variables(linkage.initial)
        self._coords = LengthCoordinates(self.scope)

    # -- what the scope holds ---------------------------------------------------------
    linkage = property(lambda self: self.scope.linkage)
    spec = property(lambda self: self.scope.spec)
    reference = property(lambda self: self.scope.reference)
    free = property(lambda self: self.scope.free)
    moved = property(lambda self: self.scope.moved)
    floor = property(lambda self: self.scope.floor)
    limit = property(lambda self: self.scope.limit)
    triangles = property(lambda self: self.scope.triangles)
    shrink = property(lambda self: self.scope.shrink)
    nf = property(lambda self: self.scope.nf)
    V = property(lambda self: self.scope.V)
    parts = property(lambda self: self.scope.guard.parts)
    part_limit = property(lambda self: self.scope.guard.limit)
    min_part = property(lambda self: self.scope.guard.min_part)

    # -- variables ----------------------------------------------------------------------
    def coordinates(self) -> LengthCoordinates:
        """The link-length coordinates of the free joints (the solver's second set of
        step directions)."""
        return self._coords

    def variables(self, xbar: np.ndarray) -> np.ndarray:
        """z (V,) for the design x̄ (J, 2); a shrinking box starts as the motion's box."""
        z = np.asarray(xbar, float)[self.scope.free].reshape(-1)
        return np.concatenate([z, *(t.variables() for t in self.blocks)])

    def design(self, z: np.ndarray) -> np.ndarray:
        """x̄ for z: B + (V,) -> B + (J, 2), the dragged joints `fraction` of their way."""
        return self.scope.design(z, self.fraction)

    def at_fraction(self, fraction: float | np.ndarray) -> EditProblem:
        """A copy with the dragged joints `fraction` of the way to their targets (or, for
        batched evaluations only, one fraction per design)."""
        p = copy.copy(self)
        p.fraction = fraction if isinstance(fraction, np.ndarray) else float(fraction)
        return p

    def weighted(self, weight: Mapping[str, float], shift: Mapping[str, np.ndarray]) -> EditProblem:
        """A copy with block weights multiplied by `weight[name]` and constraint shifts σ."""
        p = copy.copy(self)
        p.weight = {**self.weight, **weight}
        p.shift = {**self.shift, **shift}
        return p

    # -- evaluation ---------------------------------------------------------------------
    def simulate(self, z: np.ndarray, derivatives: bool = False) -> Motion:
        """The motion of the design(s) z (B + (V,)), batched, non-strict."""
        return simulate(self.linkage, initial=self.design(z), strict=False, derivatives=derivatives)

    def residuals(self, z: np.ndarray) -> np.ndarray:
        """Residual vector, shape B + (R,) for z of shape B + (V,) (one batched simulate)."""
        z = np.asarray(z, float)
        return self._assemble(z, self.simulate(z), False)[1]

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        """∂r/∂z at a single z (V,), shape (R, V), from the exact state derivatives."""
        return self.evaluate(z)[1]

    def evaluate(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (R,) and Jacobian (R, V) at a single z (V,), one simulate."""
        z = np.asarray(z, float)
        _, r, Jr, _ = self._assemble(z, self.simulate(z, derivatives=True), True)
        return r, Jr

    def linearize(self, z: np.ndarray, m: Motion | None = None):
        """(evaluation, residuals (R,), Jacobian (R, V), {block: value}) at a single z, from
        one simulate with derivatives (or `m`, a motion of z with derivatives). At the
        original design the scope's reference motion is used: no simulate at all."""
        z = np.asarray(z, float)
        if m is None:
            m = self._reference_at(z)
        return self._assemble(z, self.simulate(z, derivatives=True) if m is None else m, True)

    def _reference_at(self, z: np.ndarray) -> Motion | None:
        """The reference motion if z (V,) is the original design, else None."""
        if self.fraction != 0.0 and len(self.moved):
            return None
        xbar = self.design(z)
        return self.reference if np.array_equal(xbar, self.linkage.initial) else None

    def goals_met(self, ev, values: Mapping[str, np.ndarray]) -> bool:
        """Whether every goal but a drag is met at the single design of `ev` (the values
        of its blocks from `linearize`): the solver may stop there."""
        for b in self.blocks:
            if b.kind in ("barrier", "regularization"):
                continue
            t = b.measure(ev, values[b.name], 0.0)
            if t.goal and not t.met:
                return False
        for c in self.checks:
            if c.kind != "move":
                t = c.measure(ev, np.empty(0), 0.0)
                if t.goal and not t.met:
                    return False
        return True

    def near(self) -> float:
        """The margin below which the barrier or the margin limit act (their rows are zero
        above it, so ∂margin/∂z is only formed below it)."""
        out = -math.inf
        for b in self.blocks:
            if b.kind == "barrier":
                out = max(out, b.floor + b.band)
            elif b.kind == "margin":
                out = max(out, b.limit + float(np.max(self.shift[b.name], initial=0.0)))
        return out

    def constraints(self, z: np.ndarray, m: Motion | None = None) -> dict[str, np.ndarray]:
        """The constraint values g (≤ 0 when met) of each constraint block at a single z."""
        z = np.asarray(z, float)
        values = self._assemble(z, self.simulate(z) if m is None else m, False)[3]
        return {b.name: values[b.name] for b in self.blocks if b.constraint}

    def cost(self, z: np.ndarray) -> np.ndarray:
        """½|r|², shape B (inf where the design is broken)."""
        r = self.residuals(z)
        c = 0.5 * np.sum(r * r, axis=-1)
        return np.where(np.isfinite(c), c, np.inf)

    def broken(self, m: Motion, xbar: np.ndarray | None = None) -> np.ndarray:
        """Which designs the solver must refuse, shape B (see `Scope.broken`)."""
        return self.scope.broken(m, xbar)

    def why_broken(self, m: Motion, xbar: np.ndarray | None = None) -> tuple[str, str, int]:
        """Why the single design of `m` is broken (see `Scope.why_broken`)."""
        return self.scope.why_broken(m, xbar)

    def part_lengths(self, m: Motion | None, xbar: np.ndarray | None = None) -> np.ndarray:
        """Length of each part in `parts` (mm), shape B + (P,) (see `PartGuard.lengths`)."""
        return self.scope.guard.lengths(m, xbar)

    def _assemble(self, z: np.ndarray, m: Motion, jac: bool, base: bool = False):
        """(evaluation, residuals B + (R,), Jacobian (R, V) or None, {block: its value}).
        `base`: at base weights, without shifts, and allowing the file's rounding of parts."""
        xbar = self.design(z)
        r = np.empty(z.shape[:-1] + (self.R,))
        Jr = np.empty((self.R, self.V)) if jac else None
        values = {}
        with np.errstate(invalid="ignore", divide="ignore"):
            ev = Evaluation.of(self.scope, z, xbar, m, jac, self.near() if jac else math.inf)
            for b in self.blocks:
                v, dv = b.residual(ev)
                values[b.name] = v
                w = b.scale * math.sqrt(1.0 if base else self.weight[b.name])
                if b.constraint:
                    a = v + (0.0 if base else self.shift[b.name])
                    r[..., b.rows] = w * np.maximum(a, 0.0)
                    if jac:
                        Jr[b.rows] = (w * (a > 0))[:, None] * dv
                else:
                    r[..., b.rows] = w * v
                    if jac:
                        Jr[b.rows] = w * dv
            r[self.scope.broken(m, xbar, PART_TOLERANCE if base else 0.0)] = np.nan
        return ev, r, Jr, values

    # -- measures -----------------------------------------------------------------------
    def terms(self, z: np.ndarray, m: Motion | None = None) -> tuple[Measure, ...]:
        """Every term measured at a single z: cost at base weights and no shifts, value,
        limit, met."""
        z = np.asarray(z, float)
        ev, r, _, values = self._assemble(z, self.simulate(z) if m is None else m, False, True)
        out = [
            b.measure(ev, values[b.name], 0.5 * float(np.sum(r[b.rows] ** 2))) for b in self.blocks
        ]
        return tuple(out + [c.measure(ev, np.empty(0), 0.0) for c in self.checks])

    def report(self, z: np.ndarray, m: Motion) -> EditReport:
        """The design z with motion m measured: terms, margin, boxes."""
        lk = self.linkage
        if self.triangles:
            tm = m.triangle_margins
            i, t = np.unravel_index(int(np.argmin(tm)), tm.shape)
            margin, sample, joint = float(tm[i, t]), int(i), m.triangle_joints[t]
        else:
            margin, sample, joint = 1.0, 0, ""
        P = m.positions.reshape(-1, 2)
        shown = list(lk.motion.trace)
        for j in [t.joint for t in self.spec.targets] + [p.joint for p in self.preserves]:
            if j not in shown:
                shown.append(j)
        boxes = {}
        for j in shown:
            path = m.positions[:, lk.joint_names.index(j), :]
            boxes[j] = np.stack([path.min(0), path.max(0)])
        box = np.stack([P.min(0), P.max(0)])
        return EditReport(self.terms(z, m), margin, sample, joint, box, MappingProxyType(boxes))

    # -- one interactive iteration, and finite differences ------------------------------
    def step(self, z: np.ndarray, damping: float = 1e-3) -> tuple[np.ndarray, float]:
        """One Levenberg–Marquardt iteration from z (V,): solve (JᵀJ + λ diag JᵀJ) δ = −Jᵀr,
        then a batched backtracking line search (one simulate of the 6 designs
        z + αδ, α = 1, ½, …, 1/32) that takes the largest α whose design is unbroken and
        lowers the cost.

        Returns:
            (z', ½|r(z')|²); z' = z when no step helps.
        """
        z = np.asarray(z, float)
        r, Jr = self.evaluate(z)
        c0 = 0.5 * float(r @ r)
        A = Jr.T @ Jr
        A[np.diag_indices_from(A)] *= 1.0 + damping
        A[np.diag_indices_from(A)] += 1e-12
        delta = np.linalg.solve(A, -(Jr.T @ r))
        cand = z + (0.5 ** np.arange(6))[:, None] * delta
        costs = self.cost(cand)
        ok = np.flatnonzero(costs < c0)
        if not len(ok):
            return z, c0
        return cand[ok[0]], float(costs[ok[0]])

    def fd_jacobian(
        self, z: np.ndarray, h: float | None = None, batched: bool = True, central: bool = True
    ) -> np.ndarray:
        """Finite differences of `residuals`, shape (R, V), for checks and benchmarks.

        Central (2V designs, h = 1e-6 mm by default) or forward (V + 1 designs, h =
        √ε·max(1, |z_v|) like scipy's "2-point" by default); all designs in one batched
        simulate (batched=True) or one simulate each.
        """
        z = np.asarray(z, float)
        if central:
            E = (1e-6 if h is None else h) * np.eye(self.V)
            pts = np.concatenate([z + E, z - E])
        else:
            step = (np.sqrt(np.finfo(float).eps) if h is None else h) * np.maximum(1.0, np.abs(z))
            E = np.diag(step)
            pts = np.concatenate([z + E, z[None]])
        r = self.residuals(pts) if batched else np.stack([self.residuals(p) for p in pts])
        if central:
            return ((r[: self.V] - r[self.V :]) / (2 * E.diagonal()[:, None])).T
        return ((r[: self.V] - r[self.V]) / E.diagonal()[:, None]).T
