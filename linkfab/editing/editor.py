"""Edit stage: move the joints x̄ of a linkage to meet motion goals, with the exact state
derivatives ∂x/∂x̄ of `simulate(derivatives=True)`.

The user states what should change (trace targets, joint moves, an enclosure) and what
must stay (preserved paths, limits). `edit` optimises the free joint positions by
Gauss–Newton (scipy's trust-region `least_squares` with the analytic Jacobian) and never
accepts a broken design: a candidate whose cycle locks up, or whose margin 1 − |t| falls
to the floor at any sample, evaluates to NaN and the trust region shrinks.

Flow (see `edit`):

    spec (read_spec / spec_from_dict) → EditProblem (residual blocks and their Jacobians)
    → joint moves by homotopy → least squares, then continuation rounds (augmented
    Lagrangian for the constraints, heavier weights for unmet goals) → EditResult

Edit files are specified in README.md ("Editing a design"); `spec_from_dict` accepts the
same structure as a dict. Lengths are mm, sample indices refer to the design's [motion].
"""

from __future__ import annotations

import contextlib
import copy
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from linkfab.editing.spec import (  # noqa: F401  (re-exported: the spec is part of the edit API)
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
from linkfab.errors import DesignError, EditError
from linkfab.kinematics.motion import Motion, simulate
from linkfab.model.design import Linkage
from linkfab.model.plan import plan

BAR_TOLERANCE = 0.01  # mm: a bar length bound is met within this
MARGIN_TOLERANCE = 1e-3  # the margin limit is met within 0.1 × this
# residual scales (one residual unit per ...): targets in mm, preserves in their tolerance
TARGET_SCALE = 1.0  # mm
ENCLOSURE_SCALE = 1.0  # mm
BAR_SCALE = 1.0  # mm
MARGIN_SCALE = 0.01  # of 1 − |t|
BARRIER_WEIGHT = 1.0  # μ of the margin barrier
BLOCK_STEP = 0.05  # mm: a goal step this short that breaks the margin means "at the margin"
FLOOR_FRACTION = 0.9  # floor = min(margin, 0.9 × the design's margin) when it starts below
MOVE_FRACTIONS = (1.0, 0.75, 0.5, 0.25, 0.125, 1 / 16, 1 / 32, 1 / 64)
# Parts: the pin holes of two joints of one component must not overlap and must leave a
# web of material between them, PART_WEB hole diameters wide. So two joints of a component
# stay at least (1 + PART_WEB) × hole_diameter apart (6.4 mm with the default 3 mm pins,
# 0.2 mm clearance); a part the design already has shorter than that may not get shorter.
PART_WEB = 1.0
PART_TOLERANCE = 1e-5  # mm: rounding the edited coordinates to 1e-6 mm stays within this


def min_part_length(linkage: Linkage) -> float:
    """The shortest distance (mm) the editor allows between two joints of one component:
    two pin holes (`fabrication.hole_diameter`) and a web of PART_WEB hole diameters."""
    return (1.0 + PART_WEB) * linkage.fabrication.hole_diameter


# -- the least-squares problem ---------------------------------------------------------


@dataclass(frozen=True)
class Block:
    """One named term of the objective: rows `rows` of the residual vector.

    kind: "target", "preserve", "barrier" (the margin safeguard), "regularization", or a
    constraint g ≤ 0 — "enclosure", "bar_length", "margin" (shortfall below the limit) —
    whose rows are c·max(0, g + σ) with the augmented-Lagrangian shift σ ≥ 0.
    """

    name: str
    kind: str
    rows: slice
    index: int = -1  # position in spec.targets / problem.preserves
    scale: float = 1.0  # c: residual per unit of g (or of the error)

    @property
    def constraint(self) -> bool:
        return self.kind in _CONSTRAINTS


_CONSTRAINTS = ("enclosure", "bar_length", "margin")


@dataclass(frozen=True)
class Term:
    """A goal (or a safeguard term) measured at one design: its cost ½Σr² at base weights,
    its value (the largest error in mm; for the margin the smallest 1 − |t|; for a
    shrinking enclosure the box's area ratio), the limit it must meet and whether it does."""

    name: str
    kind: str
    cost: float
    value: float
    limit: float
    met: bool
    goal: bool = True
    unit: str = "mm"  # "mm", "" (margin, safeguards) or "ratio" (shrinking enclosure)
    detail: str = ""  # "parts": the shortest part, e.g. "part 'crank' (O-A)"

    def describe(self) -> str:
        """E.g. "target[1] G off by 0.8 mm (tolerance 0.01 mm)"."""
        if self.kind == "parts":
            return (
                f"{self.detail} is {self.value:.4g} mm long, shorter than {self.limit:g} mm "
                "(its two pin holes and the web between them): a degenerate part"
            )
        if self.kind == "margin":
            return f"{self.name} {self.value:.4f} below {self.limit:g}"
        if self.unit == "ratio":
            return f"{self.name} area ratio {self.value:.3f} above {self.limit:g}"
        return f"{self.name} off by {self.value:.4g} mm (tolerance {self.limit:g} mm)"

    def limit_text(self) -> str:
        if self.kind == "margin":
            return f">= {self.limit:g}"
        if self.kind == "parts":
            return f">= {self.limit:g} mm"
        if self.unit == "ratio":
            return f"<= {self.limit:g} (area ratio)"
        return f"<= {self.limit:g} mm"


class EditProblem:
    """An edit as a least-squares problem over z = (x̄ of the free joints, 2F values in
    joint order; then xmin, ymin, xmax, ymax of the box when the enclosure shrinks).

    `residuals(z)` maps z of shape B + (V,) to B + (R,) with one batched `simulate`: NaN
    rows where the design is broken (the cycle locks, or the margin reaches `floor`).
    `evaluate(z)` gives residuals and the Jacobian (R, V) from the exact state
    derivatives; `step(z)` is one Gauss–Newton iteration with a batched line search, for
    interactive editors. Treat it as immutable: `at_fraction`, `weighted` return copies.

    Attributes:
        linkage: the original design; reference: its Motion (with derivatives), whose
            paths the preserve terms keep.
        free: indices of the joints whose x̄ are variables, shape (F,).
        moved: indices of the dragged joints; fraction: how far along their drag (0..1).
        floor: the margin the solver never reaches; limit: the requested margin.
        parts: (component, joint a, joint b) of every pair of joints of one component
            that the edit can move apart or together; part_limit: the shortest each may
            become (`min_part_length`, or its length in the design if that is shorter).
            A candidate with a shorter part is broken, like one below the margin floor.
        blocks: the named terms, in row order; R rows, V variables.
    """

    def __init__(self, linkage: Linkage, spec: EditSpec | Mapping[str, Any] | str | Path):
        spec = as_spec(spec)
        self.linkage, self.spec = linkage, spec
        src = spec.source
        names = linkage.joint_names
        known = set(names)

        def check(joint: str, where: str) -> int:
            if joint not in known:
                raise EditError(
                    f"{src}: {where}: unknown joint '{joint}' (design {linkage.source} has "
                    + ", ".join(names)
                    + ")"
                )
            return linkage.joint_index(joint)

        # LockupError if the design itself is broken
        self.reference: Motion = simulate(linkage, derivatives=True)
        ref = self.reference
        self.n, self.J = ref.samples, len(names)
        fixed = linkage.fixed_joints
        lim = spec.limits

        free_names = lim.free if lim.free is not None else tuple(n for n in names if n not in fixed)
        free_set = {names[check(j, "[limits] free")] for j in free_names}
        self.moved = np.array(
            [check(m.joint, f"[[move]] #{a + 1}") for a, m in enumerate(spec.moves)], int
        )
        seen: set[str] = set()
        for a, m in enumerate(spec.moves):
            if m.joint in seen:
                raise EditError(f"{src}: [[move]] #{a + 1}: joint '{m.joint}' is moved twice")
            seen.add(m.joint)
            if m.joint in fixed and m.joint not in free_set:
                raise EditError(
                    f"{src}: [[move]] #{a + 1}: joint '{m.joint}' is on a fixed component; "
                    "list it in [limits] free to move it"
                )
        self.move_to = np.array([m.to for m in spec.moves], float).reshape(-1, 2)
        self.move_from = linkage.initial[self.moved].copy()
        self.fraction = 0.0 if len(self.moved) else 1.0
        self.free = np.array(
            [k for k, n in enumerate(names) if n in free_set and n not in seen], int
        )
        if not len(self.free) and not len(self.moved):
            raise EditError(
                f"{src}: no joint may move ([limits] free is empty and nothing is moved)"
            )
        self._parts(src)
        self.nf = 2 * len(self.free)
        self.shrink = spec.enclosure is not None and spec.enclosure.shrink is not None
        self.V = self.nf + (4 if self.shrink else 0)
        D = np.zeros((self.J, 2, self.V))  # ∂x̄/∂z
        for a, k in enumerate(self.free):
            D[k, 0, 2 * a] = D[k, 1, 2 * a + 1] = 1.0
        self.D = D
        self.regularization = spec.solver.regularization

        # joints whose paths the edit can change: they depend on a free or a moved joint
        cols = np.r_[self.free, self.moved].astype(int)
        dep = np.zeros(self.J, bool)
        if len(cols):
            dep = np.max(np.abs(ref.jacobian[:, :, :, cols, :]), axis=(0, 2, 3, 4)) > 0

        self.triangles = [(s.sources[0], s.sources[1], s.joint) for s in plan(linkage).triangles]
        self.m0 = float(np.min(ref.margin)) if self.triangles else 1.0
        if self.triangles and self.m0 <= 1e-9:
            raise EditError(
                f"{src}: the design {linkage.source} is singular (margin 1-|t| = 0) at sample "
                f"{int(np.argmin(ref.margin))}; it cannot be edited safely"
            )
        self.limit = lim.margin
        self.floor = min(lim.margin, FLOOR_FRACTION * self.m0)
        self.band = self.floor  # the barrier acts where margin < floor + band

        rows = 0
        blocks: list[Block] = []

        def add(name: str, kind: str, count: int, index: int = -1, scale: float = 1.0) -> None:
            nonlocal rows
            blocks.append(Block(name, kind, slice(rows, rows + count), index, scale))
            rows += count

        def sample_range(v: int, where: str) -> int:
            if v >= self.n:
                raise EditError(
                    f"{src}: {where}: sample {v} out of range (the design has {self.n} "
                    f"samples, 0..{self.n - 1})"
                )
            return v

        self.t_joint, self.t_points, self.t_samples = [], [], []
        for a, t in enumerate(spec.targets):
            where = f"[[target]] #{a + 1}"
            k = check(t.joint, where)
            if not dep[k]:
                raise EditError(
                    f"{src}: {where}: the path of joint '{t.joint}' cannot change "
                    "(it depends on no free or moved joint; see [limits] free)"
                )
            S = None if t.samples is None else np.array([sample_range(s, where) for s in t.samples])
            self.t_joint.append(k)
            self.t_points.append(np.array(t.points, float))
            self.t_samples.append(S)
            add(
                f"target[{a + 1}] {t.joint}",
                "target",
                2 * len(t.points),
                a,
                math.sqrt(t.weight / len(t.points)) / TARGET_SCALE,
            )

        preserves = list(spec.preserves)
        if not preserves and not spec.targets and spec.moves:
            preserves = [Preserve(j) for j in linkage.motion.trace]  # default: keep the traces
        self.preserves = tuple(preserves)
        self.p_joint, self.p_samples = [], []
        for a, p in enumerate(preserves):
            where = f"[[preserve]] #{a + 1}"
            k = check(p.joint, where)
            if p.samples is None:
                S = np.arange(self.n)
            else:
                lo, hi = (sample_range(v, where) for v in p.samples)
                S = (
                    np.arange(lo, hi + 1)
                    if lo <= hi
                    else np.r_[np.arange(lo, self.n), np.arange(hi + 1)]
                )
            self.p_joint.append(k)
            self.p_samples.append(S)
            add(
                f"preserve[{a + 1}] {p.joint}",
                "preserve",
                2 * len(S),
                a,
                math.sqrt(p.weight / len(S)) / p.tolerance,
            )

        enc = spec.enclosure
        if enc is not None:
            ej = enc.joints if enc.joints is not None else names
            self.e_joints = np.array([check(j, "[enclosure] joints") for j in ej], int)
            X = ref.positions[:, self.e_joints, :].reshape(-1, 2)
            self.box0 = np.stack([X.min(0), X.max(0)])  # (2, 2): rows min, max
            size0 = self.box0[1] - self.box0[0]
            self.area0 = float(size0[0] * size0[1])
            self.perimeter0 = float(size0.sum())
            if not self.shrink:
                lo, hi = np.array(enc.min), np.array(enc.max)
                for k in self.e_joints:
                    path = ref.positions[:, k, :]
                    out = float(np.max(np.maximum(path - hi, lo - path)))
                    if not dep[k] and out > enc.tolerance:
                        raise EditError(
                            f"{src}: [enclosure]: joint '{names[k]}' cannot move (it depends on "
                            f"no free or moved joint) and lies {out:.3f} mm outside the box"
                        )
            add(
                "enclosure",
                "enclosure",
                4 * len(self.e_joints) + (1 if self.shrink else 0),
                scale=math.sqrt(enc.weight) / ENCLOSURE_SCALE,
            )

        self.bars = []
        if lim.bar_length is not None:
            lo, hi = lim.bar_length
            var = set(self.free.tolist()) | set(self.moved.tolist())
            for c in linkage.components.values():
                if not c.is_bar:
                    continue
                a, b = (linkage.joint_index(j) for j in c.joints)
                L = float(np.linalg.norm(linkage.initial[a] - linkage.initial[b]))
                if a in var or b in var:
                    self.bars.append((a, b))
                elif not lo - BAR_TOLERANCE <= L <= hi + BAR_TOLERANCE:
                    raise EditError(
                        f"{src}: [limits] bar_length: bar '{c.name}' is {L:.3f} mm long, outside "
                        f"[{lo:g}, {hi:g}], and neither of its joints may move"
                    )
            if self.bars:
                add("bar_length", "bar_length", 2 * len(self.bars), scale=1.0 / BAR_SCALE)

        T = len(self.triangles)
        if T and self.limit > self.floor:
            add("margin", "margin", self.n * T, scale=1.0 / MARGIN_SCALE)
        if T:
            add("barrier", "barrier", self.n * T, scale=math.sqrt(BARRIER_WEIGHT))
        if self.regularization > 0 and self.nf:
            add("regularization", "regularization", self.nf, scale=math.sqrt(self.regularization))
        self.blocks = tuple(blocks)
        self.R = rows
        self.weight = {b.name: 1.0 for b in blocks}  # multipliers of ½r² (continuation)
        self.shift = {b.name: np.zeros(b.rows.stop - b.rows.start) for b in blocks if b.constraint}
        self.z_original = self.variables(linkage.initial)

    def _parts(self, src: str) -> None:
        """The part-length guard (see `parts`), and the refusal of drags that put a joint
        onto (or too close to) a joint of one of its components that cannot move away."""
        lk, names = self.linkage, self.linkage.joint_names
        self.min_part = min_part_length(lk)
        var = set(self.free.tolist()) | set(self.moved.tolist())
        parts, limits = [], []
        for c in lk.components.values():
            idx = [lk.joint_index(j) for j in c.joints]
            for a, i in enumerate(idx):
                for j in idx[a + 1 :]:
                    if i in var or j in var:
                        L = float(np.linalg.norm(lk.initial[i] - lk.initial[j]))
                        parts.append((c.name, i, j))
                        limits.append(min(self.min_part, L))
        self.parts = tuple(parts)
        self.part_limit = np.array(limits, float)
        self.part_a = np.array([p[1] for p in parts], int)
        self.part_b = np.array([p[2] for p in parts], int)
        where_to = {int(k): self.move_to[a] for a, k in enumerate(self.moved)}
        free = set(self.free.tolist())
        for a, mv in enumerate(self.spec.moves):
            k = int(self.moved[a])
            to = self.move_to[a]
            where = f"[[move]] #{a + 1} (joint '{mv.joint}' to [{to[0]:g}, {to[1]:g}])"
            for (comp, i, j), lim in zip(self.parts, self.part_limit):
                if k not in (i, j):
                    continue
                o = j if i == k else i
                if o in free:
                    continue  # the editor may move it out of the way (the guard keeps it)
                if o in where_to:
                    if o in self.moved[:a]:
                        continue  # reported by the earlier move
                    other = where_to[o]
                else:
                    other = lk.initial[o]
                d = float(np.linalg.norm(to - other))
                if d >= lim - PART_TOLERANCE:
                    continue
                if d <= 10.0**-DECIMALS:
                    raise EditError(
                        f"{src}: {where}: would put '{mv.joint}' onto '{names[o]}', which share "
                        f"component '{comp}'"
                    )
                raise EditError(
                    f"{src}: {where}: would put '{mv.joint}' {d:.3g} mm from '{names[o]}', which "
                    f"share component '{comp}'; their pin holes ({lk.fabrication.hole_diameter:g}"
                    f" mm) need {lim:.3g} mm between centres"
                )

    # -- variables ------------------------------------------------------------------
    def variables(self, xbar: np.ndarray) -> np.ndarray:
        """z (V,) for the design x̄ (J, 2); the box starts as the current motion's box."""
        z = np.asarray(xbar, float)[self.free].reshape(-1)
        if self.shrink:
            z = np.r_[z, self.box0.reshape(-1)]
        return z

    def design(self, z: np.ndarray) -> np.ndarray:
        """x̄ for z: B + (V,) -> B + (J, 2), the moved joints `fraction` of their way."""
        z = np.asarray(z, float)
        xbar = np.array(np.broadcast_to(self.linkage.initial, z.shape[:-1] + (self.J, 2)))
        if len(self.moved):
            xbar[..., self.moved, :] = self.move_from + self.fraction * (
                self.move_to - self.move_from
            )
        xbar[..., self.free, :] = z[..., : self.nf].reshape(z.shape[:-1] + (-1, 2))
        return xbar

    def at_fraction(self, fraction: float) -> EditProblem:
        """A copy with the dragged joints `fraction` of the way to their targets."""
        p = copy.copy(self)
        p.fraction = float(fraction)
        return p

    def weighted(self, weight: Mapping[str, float], shift: Mapping[str, np.ndarray]) -> EditProblem:
        """A copy with block weights multiplied by `weight[name]` and constraint shifts σ."""
        p = copy.copy(self)
        p.weight = {**self.weight, **weight}
        p.shift = {**self.shift, **shift}
        return p

    # -- evaluation -----------------------------------------------------------------
    def simulate(self, z: np.ndarray, derivatives: bool = False) -> Motion:
        """The motion of the design(s) z (B + (V,)), batched, non-strict."""
        return simulate(self.linkage, initial=self.design(z), strict=False, derivatives=derivatives)

    def residuals(self, z: np.ndarray) -> np.ndarray:
        """Residual vector, shape B + (R,) for z of shape B + (V,) (one batched simulate)."""
        z = np.asarray(z, float)
        return self._assemble(z, self.simulate(z), False)[0]

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        """∂r/∂z at a single z (V,), shape (R, V), from the exact state derivatives."""
        return self.evaluate(z)[1]

    def evaluate(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (R,) and Jacobian (R, V) at a single z (V,), one simulate."""
        z = np.asarray(z, float)
        r, Jr, _ = self._assemble(z, self.simulate(z, derivatives=True), True)
        return r, Jr

    def constraints(self, z: np.ndarray, m: Motion | None = None) -> dict[str, np.ndarray]:
        """The constraint values g (≤ 0 when met) of each constraint block at a single z."""
        z = np.asarray(z, float)
        return self._assemble(z, self.simulate(z) if m is None else m, False)[2]

    def cost(self, z: np.ndarray) -> np.ndarray:
        """½|r|², shape B (inf where the design is broken)."""
        r = self.residuals(z)
        c = 0.5 * np.sum(r * r, axis=-1)
        return np.where(np.isfinite(c), c, np.inf)

    def broken(self, m: Motion, xbar: np.ndarray | None = None) -> np.ndarray:
        """Which designs the solver must refuse, shape B: a lockup, margin <= floor, or a
        part shorter than its limit (see `parts`). `xbar` B + (J, 2): the designs of `m`
        (default: the positions at sample 0; a component's joints keep their distances)."""
        bad = ~np.all(m.valid, axis=-1)
        if self.triangles:
            with np.errstate(invalid="ignore"):
                tm = np.where(m.valid[..., None], m.triangle_margins, np.inf)
                bad |= ~(np.min(tm, axis=(-2, -1)) > self.floor)
        if self.parts:
            short = self.part_lengths(m, xbar) < self.part_limit - self.part_slack
            bad |= np.any(short, axis=-1)
        return bad

    part_slack = 0.0  # mm: the solver's guard is exact; measuring (`terms`) allows rounding

    def part_lengths(self, m: Motion | None, xbar: np.ndarray | None = None) -> np.ndarray:
        """Length of each part in `parts` (mm), shape B + (P,), from `xbar` B + (J, 2) if
        given, else from the positions of `m` at sample 0."""
        x = m.positions[..., 0, :, :] if xbar is None else np.asarray(xbar, float)
        with np.errstate(invalid="ignore"):
            L = np.linalg.norm(x[..., self.part_a, :] - x[..., self.part_b, :], axis=-1)
        return np.where(np.isfinite(L), L, 0.0)

    def why_broken(self, m: Motion, xbar: np.ndarray | None = None) -> tuple[str, str, int]:
        """Why the single design of `m` is broken: ("part", "part 'crank' (O-A)", -1) for a
        part shorter than its limit, else ("margin", joint, sample) of the first triangle
        that locks or reaches the floor."""
        if self.parts:
            short = np.flatnonzero(self.part_lengths(m, xbar) < self.part_limit)
            if len(short):
                return ("part", self._part_name(int(short[0])), -1)
        if not self.triangles:
            return ("margin", "", int(np.argmin(m.valid)))
        tm = m.triangle_margins  # the failing triangle is < floor; those after it NaN
        i, t = np.unravel_index(int(np.argmin(np.where(np.isfinite(tm), tm, np.inf))), tm.shape)
        return ("margin", m.triangle_joints[t], int(i))

    def _part_name(self, p: int) -> str:
        comp, i, j = self.parts[p]
        names = self.linkage.joint_names
        return f"part '{comp}' ({names[i]}-{names[j]})"

    def _assemble(self, z, m, jac):
        """Residuals B + (R,), Jacobian (R, V) or None, constraint values {name: g}."""
        r = np.empty(z.shape[:-1] + (self.R,))
        Jr = np.empty((self.R, self.V)) if jac else None
        pos, xbar = m.positions, self.design(z)
        Jx = None
        if jac:  # ∂x/∂z, shape (n, J, 2, V); a flat take on the last axis is fastest
            # select the free columns first: the Jacobian is a strided view, and only the
            # selected part is copied
            Jx = m.jacobian[..., self.free, :].reshape(self.n, self.J, 2, self.nf)
            if self.V > self.nf:
                Jx = np.concatenate([Jx, np.zeros((self.n, self.J, 2, self.V - self.nf))], axis=-1)
        gs = {}
        with np.errstate(invalid="ignore", divide="ignore"):
            ctx = _Ctx(z, xbar, pos, Jx, *self._margins(xbar, pos, Jx))
            for b in self.blocks:
                w = b.scale * math.sqrt(self.weight[b.name])
                v, dv = getattr(self, "_" + b.kind)(b, ctx)
                if b.constraint:
                    gs[b.name] = v
                    a = v + self.shift[b.name]
                    r[..., b.rows] = w * np.maximum(a, 0.0)
                    if jac:
                        Jr[b.rows] = (w * (a > 0))[:, None] * dv
                else:
                    r[..., b.rows] = w * v
                    if jac:
                        Jr[b.rows] = w * dv
            r[self.broken(m, xbar)] = np.nan
        return r, Jr, gs

    # -- blocks: each returns (value B + (rows,), ∂value/∂z (rows, V) or None) -----------
    # objectives return the error (scaled by Block.scale), constraints g (≤ 0 when met)
    def _target(self, b, cx):
        k, P, S = self.t_joint[b.index], self.t_points[b.index], self.t_samples[b.index]
        path = cx.pos[..., :, k, :]  # B + (n, 2)
        if S is None:  # each point binds to its closest sample, B + (m,)
            d2 = np.sum((path[..., :, None, :] - P) ** 2, axis=-1)
            S = np.argmin(np.where(np.isfinite(d2), d2, np.inf), axis=-2)
        else:
            S = np.broadcast_to(S, path.shape[:-2] + S.shape)
        xs = np.take_along_axis(path, S[..., None], axis=-2)  # B + (m, 2)
        e = (xs - P).reshape(xs.shape[:-2] + (-1,))
        return e, (cx.Jx[S, k].reshape(-1, self.V) if cx.Jx is not None else None)

    def _preserve(self, b, cx):
        k, S = self.p_joint[b.index], self.p_samples[b.index]
        dev = cx.pos[..., S, k, :] - self.reference.positions[S, k, :]
        e = dev.reshape(dev.shape[:-2] + (-1,))
        return e, (cx.Jx[S, k].reshape(-1, self.V) if cx.Jx is not None else None)

    def _enclosure(self, b, cx):
        """g per enclosure joint, coordinate and side (E, 2, 2): how far the path's extreme
        sample lies outside the box (mm); then, when the box shrinks, the area excess
        (A − shrink·A₀)/(W₀ + H₀). The extreme of a smooth closed path is a smooth
        function of x̄ (envelope theorem): its derivative is ∂x at the extreme sample."""
        E = self.e_joints
        X = cx.pos[..., :, E, :]  # B + (n, E, 2)
        z = cx.z
        if self.shrink:
            box = z[..., self.nf :].reshape(z.shape[:-1] + (2, 2))
            lo, hi = box[..., 0, None, :], box[..., 1, None, :]  # B + (1, 2)
        else:
            lo, hi = np.array(self.spec.enclosure.min), np.array(self.spec.enclosure.max)
        Xf = np.where(np.isfinite(X), X, 0.0)
        smin, smax = np.argmin(Xf, axis=-3), np.argmax(Xf, axis=-3)  # B + (E, 2)
        xmin = np.take_along_axis(X, smin[..., None, :, :], axis=-3)[..., 0, :, :]
        xmax = np.take_along_axis(X, smax[..., None, :, :], axis=-3)[..., 0, :, :]
        g = np.stack([lo - xmin, xmax - hi], axis=-1).reshape(X.shape[:-3] + (-1,))
        dg = None
        if cx.Jx is not None:
            dg = np.zeros((len(E), 2, 2, self.V))
            ax = np.arange(2)
            dg[:, :, 0] = -cx.Jx[smin, E[:, None], ax]
            dg[:, :, 1] = cx.Jx[smax, E[:, None], ax]
            if self.shrink:
                for a in range(2):
                    dg[:, a, 0, self.nf + a] = 1.0
                    dg[:, a, 1, self.nf + 2 + a] = -1.0
            dg = dg.reshape(-1, self.V)
        if not self.shrink:
            return g, dg
        size = box[..., 1, :] - box[..., 0, :]  # B + (2,)
        area = size[..., 0] * size[..., 1]
        ga = (area - self.spec.enclosure.shrink * self.area0) / self.perimeter0
        g = np.concatenate([g, ga[..., None]], axis=-1)
        if dg is not None:
            da = np.zeros((1, self.V))
            w, h = size
            da[0, self.nf :] = np.array([-h, -w, h, w]) / self.perimeter0
            dg = np.concatenate([dg, da])
        return g, dg

    def _bar_length(self, b, cx):
        """g = (lo − l̄, l̄ − hi) per bar (mm)."""
        lo, hi = self.spec.limits.bar_length
        i, j = np.array(self.bars).T
        d = cx.xbar[..., i, :] - cx.xbar[..., j, :]  # B + (P, 2)
        L = np.linalg.norm(d, axis=-1)
        g = np.stack([lo - L, L - hi], axis=-1).reshape(L.shape[:-1] + (-1,))
        dg = None
        if cx.Jx is not None:
            dL = np.einsum("pa,pav->pv", d / L[:, None], self.D[i] - self.D[j])
            dg = np.stack([-dL, dL], axis=1).reshape(-1, self.V)
        return g, dg

    def _margin(self, b, cx):
        """g = limit − (1 − |t|) per sample and triangle."""
        g = (self.limit - cx.marg).reshape(cx.marg.shape[:-2] + (-1,))
        return g, (None if cx.dmarg is None else -cx.dmarg.reshape(-1, self.V))

    def _barrier(self, b, cx):
        """−log((m − floor)/band) where the margin m is within `band` of the floor."""
        u = (cx.marg - self.floor) / self.band
        act = u < 1.0
        e = -np.log(np.where(act, u, 1.0))
        e = e.reshape(e.shape[:-2] + (-1,))
        de = None
        if cx.dmarg is not None:
            g = np.where(act, -1.0 / (cx.marg - self.floor), 0.0)
            de = (g[..., None] * cx.dmarg).reshape(-1, self.V)
        return e, de

    def _regularization(self, b, cx):
        e = cx.z[..., : self.nf] - self.z_original[: self.nf]
        de = None
        if cx.Jx is not None:
            de = np.zeros((self.nf, self.V))
            de[:, : self.nf] = np.eye(self.nf)
        return e, de

    def _margins(self, xbar, pos, Jx):
        """1 − |t| of each non-rigid triangle, B + (n, T), and ∂/∂z (n, T, V) if Jx given.

        t = p / l̄_ik with p = (l² + l̄_ik² − l̄_jk²) / (2 l), l = |x_j − x_i|: the cosine
        of the triangle rule. It depends on x̄ through x_i, x_j (the position Jacobian)
        and directly through the constant lengths l̄_ik, l̄_jk."""
        if not self.triangles:
            return None, None
        I, Jj, K = (np.array(a) for a in zip(*self.triangles))  # (T,)
        d = pos[..., Jj, :] - pos[..., I, :]  # B + (n, T, 2)
        l = np.linalg.norm(d, axis=-1)  # B + (n, T)
        u = xbar[..., K, :] - xbar[..., I, :]  # B + (T, 2)
        v = xbar[..., K, :] - xbar[..., Jj, :]
        a = np.linalg.norm(u, axis=-1)[..., None, :]  # B + (1, T)
        b = np.linalg.norm(v, axis=-1)[..., None, :]
        p = (l * l + a * a - b * b) / (2.0 * l)
        t = p / a
        marg = 1.0 - np.abs(t)
        if Jx is None:
            return marg, None
        dl = np.einsum("nta,ntav->ntv", d / l[..., None], Jx[:, Jj] - Jx[:, I])  # (n, T, V)
        da = np.einsum("ta,tav->tv", u / a[0, :, None], self.D[K] - self.D[I])  # (T, V)
        db = np.einsum("ta,tav->tv", v / b[0, :, None], self.D[K] - self.D[Jj])
        pl = 0.5 - (a * a - b * b) / (2.0 * l * l)  # ∂p/∂l, (n, T)
        dt = (pl[..., None] * dl + (a / l)[..., None] * da - (b / l)[..., None] * db) / a[..., None]
        dt -= (t / a)[..., None] * da
        return marg, -np.sign(t)[..., None] * dt

    # -- goals ----------------------------------------------------------------------
    def terms(self, z: np.ndarray, m: Motion | None = None) -> tuple[Term, ...]:
        """Every block (and every move) measured at a single z: cost at base weights and
        no shifts, value, limit, met."""
        z = np.asarray(z, float)
        m = self.simulate(z) if m is None else m
        base = copy.copy(self)
        base.weight = {k: 1.0 for k in self.weight}
        base.shift = {k: np.zeros_like(v) for k, v in self.shift.items()}
        base.part_slack = PART_TOLERANCE  # the file's 1e-6 mm rounding is no broken part
        r, _, gs = base._assemble(z, m, False)
        pos = m.positions
        out = []
        for b in self.blocks:
            cost = 0.5 * float(np.sum(r[b.rows] ** 2))
            if b.kind == "target":
                tol = self.spec.targets[b.index].tolerance
                err = float(np.max(np.linalg.norm(r[b.rows].reshape(-1, 2), axis=-1))) / b.scale
                out.append(Term(b.name, b.kind, cost, err, tol, err <= tol))
            elif b.kind == "preserve":
                tol = self.preserves[b.index].tolerance
                k, S = self.p_joint[b.index], self.p_samples[b.index]
                err = float(
                    np.max(np.linalg.norm(pos[S, k] - self.reference.positions[S, k], axis=-1))
                )
                out.append(Term(b.name, b.kind, cost, err, tol, err <= tol))
            elif b.kind == "enclosure":
                enc = self.spec.enclosure
                X = pos[:, self.e_joints, :].reshape(-1, 2)
                if self.shrink:
                    size = X.max(0) - X.min(0)
                    ratio = float(size[0] * size[1]) / self.area0
                    met = ratio <= enc.shrink + enc.tolerance * float(size.sum()) / self.area0
                    out.append(Term(b.name, b.kind, cost, ratio, enc.shrink, met, unit="ratio"))
                else:
                    lo, hi = np.array(enc.min), np.array(enc.max)
                    err = float(max(0.0, np.max(np.maximum(X - hi, lo - X))))
                    out.append(Term(b.name, b.kind, cost, err, enc.tolerance, err <= enc.tolerance))
            elif b.kind == "bar_length":
                err = float(max(0.0, np.max(gs[b.name])))
                out.append(Term(b.name, b.kind, cost, err, BAR_TOLERANCE, err <= BAR_TOLERANCE))
            elif b.kind == "margin":
                v = float(np.min(m.margin))
                met = v >= self.limit - 0.1 * MARGIN_TOLERANCE
                out.append(Term(b.name, b.kind, cost, v, self.limit, met, unit=""))
            else:
                out.append(
                    Term(b.name, b.kind, cost, math.nan, math.nan, True, goal=False, unit="")
                )
        xb = self.design(z)
        for a, mv in enumerate(self.spec.moves):
            e = float(np.linalg.norm(xb[self.moved[a]] - self.move_to[a]))
            out.append(Term(f"move[{a + 1}] {mv.joint}", "move", 0.0, e, 0.0, e <= 1e-9))
        if self.parts:
            L = self.part_lengths(None, xb)
            p = int(np.argmin(L - self.part_limit))
            met = bool(np.all(L >= self.part_limit - PART_TOLERANCE))
            out.append(
                Term(
                    "part length",
                    "parts",
                    0.0,
                    float(L[p]),
                    float(self.part_limit[p]),
                    met,
                    detail=self._part_name(p),
                )
            )
        return tuple(out)

    # -- one interactive iteration ---------------------------------------------------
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


@dataclass(frozen=True)
class _Ctx:
    """What the blocks read: z B + (V,), x̄ B + (J, 2), x B + (n, J, 2), ∂x/∂z (n, J, 2, V)
    or None, margins B + (n, T) and their ∂/∂z (n, T, V) or None."""

    z: np.ndarray
    xbar: np.ndarray
    pos: np.ndarray
    Jx: np.ndarray | None
    marg: np.ndarray | None
    dmarg: np.ndarray | None


# -- the editor ------------------------------------------------------------------------


@dataclass(frozen=True)
class EditReport:
    """One design measured for the edit.

    Attributes:
        terms: every objective term (goals and safeguards), see `Term`.
        margin: smallest 1 − |t| over the cycle; margin_sample, margin_joint: where.
        box: bounding box of every joint over the cycle, shape (2, 2) rows min, max.
        trace_boxes: joint -> its path's bounding box (2, 2), for the traced, targeted and
            preserved joints.
    """

    terms: tuple[Term, ...]
    margin: float
    margin_sample: int
    margin_joint: str
    box: np.ndarray
    trace_boxes: Mapping[str, np.ndarray]

    def term(self, name: str) -> Term:
        for t in self.terms:
            if t.name == name:
                return t
        raise KeyError(name)


DECIMALS = 6  # edited coordinates are rounded to 1e-6 mm: a file a person can read


@dataclass(frozen=True, eq=False)
class EditResult:
    """The outcome of `edit`.

    Attributes:
        linkage: the edited design (always one whose cycle completes above the margin floor).
        original: the design before the edit.
        met: every goal is met (targets, preserves, moves, enclosure, limits).
        message: one line: what happened, and what stopped the editor short if it did.
        before, after: the two designs measured (`EditReport`).
        moves: joint -> how far its x̄ moved, mm.
        evaluations, iterations: residual evaluations and Jacobians over the whole edit.
        at_margin: the editor stopped because the margin limit held it back.
        motion: the edited design's Motion.
    """

    linkage: Linkage
    original: Linkage
    met: bool
    message: str
    before: EditReport
    after: EditReport
    moves: Mapping[str, float]
    evaluations: int
    iterations: int
    at_margin: bool
    motion: Motion
    spec: EditSpec

    @property
    def largest_move(self) -> tuple[str, float]:
        """(joint, distance in mm) of the joint that moved most."""
        name = max(self.moves, key=lambda j: self.moves[j])
        return name, self.moves[name]

    def to_toml(self) -> str:
        """The edited design as a format-1 design file, headed by the original file's
        comments (its source citation) and a note of the edit."""
        note = f"Edited by linkfab edit from {self.original.source}: {self.message}"
        return self.linkage.to_toml(header="\n".join([note, ""] + _leading_comments(self.original)))

    def summary(self) -> str:
        """Before/after report: objective terms, margin, bounding boxes, largest move."""
        lines = [f"edit {self.original.source}: {self.message}"]
        lines.append(f"  {'term':<22}{'before':>14}{'after':>14}   limit")
        for b, a in zip(self.before.terms, self.after.terms):
            if not a.goal:
                lines.append(
                    f"  {a.name:<22}{_fmt_cost(b.cost):>14}{_fmt_cost(a.cost):>14}   (cost)"
                )
                continue
            lines.append(
                f"  {a.name:<22}{_fmt(b.value, a.unit):>14}{_fmt(a.value, a.unit):>14}   "
                f"{a.limit_text()}  {'ok' if a.met else 'NOT MET'}"
            )
        bm, am = self.before, self.after
        lines.append(
            f"  {'margin min 1-|t|':<22}{bm.margin:>14.4f}{am.margin:>14.4f}   "
            f">= {self.spec.limits.margin:g} (at sample {am.margin_sample}, joint {am.margin_joint})"
        )
        lines.append(f"  {'box (all joints)':<22}{_fmt_box(bm.box):>30}  ->  {_fmt_box(am.box)}")
        for j in am.trace_boxes:
            lines.append(
                f"  {'box ' + j:<22}{_fmt_box(bm.trace_boxes[j]):>30}  ->  {_fmt_box(am.trace_boxes[j])}"
            )
        name, dist = self.largest_move
        lines.append(f"  largest joint move: {name} by {dist:.3f} mm")
        lines.append(f"  solver: {self.iterations} Jacobians, {self.evaluations} evaluations")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """JSON-ready form of the report."""

        def term(t: Term) -> dict:
            d = asdict(t)
            return {
                k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in d.items()
            }

        def rep(r: EditReport) -> dict:
            return {
                "terms": [term(t) for t in r.terms],
                "margin": r.margin,
                "box": r.box.tolist(),
                "trace_boxes": {k: v.tolist() for k, v in r.trace_boxes.items()},
            }

        return {
            "met": self.met,
            "message": self.message,
            "at_margin": self.at_margin,
            "before": rep(self.before),
            "after": rep(self.after),
            "moves": dict(self.moves),
            "evaluations": self.evaluations,
            "iterations": self.iterations,
        }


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
            "2-point" (scipy's forward differences, one simulate per variable) or
            "batched-fd" (the same forward differences, all V + 1 designs in one
            batched simulate).
    Returns:
        The EditResult; `met` tells whether every goal was reached.
    Raises:
        EditError: the spec is invalid or impossible (names the entry and the joint).
        LockupError: `linkage` itself locks up.
    """
    spec = as_spec(spec)
    if jacobian not in ("analytic", "2-point", "batched-fd"):
        raise EditError(f"jacobian must be 'analytic', '2-point' or 'batched-fd', got {jacobian!r}")
    with one_blas_thread():
        return _edit(linkage, spec, jacobian)


def one_blas_thread():
    """A context that limits BLAS/LAPACK to one thread (threadpoolctl, if installed).

    The edit's matrices are small (about 2000 × 16): threaded BLAS only adds overhead,
    and on a busy machine its spinning threads make an edit 2–20× slower. Hold this
    around `EditProblem.step` calls in an interactive editor as well.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def _edit(linkage: Linkage, spec: EditSpec, jacobian: str) -> EditResult:
    pb = EditProblem(linkage, spec)
    z = pb.z_original.copy()
    stats = [0, 0]
    before = _report(pb.at_fraction(0.0), z, pb.reference)
    budget = spec.solver.max_evaluations

    # 1. joint moves by homotopy: drag as far as the linkage stays unbroken, adapt, repeat.
    fraction = 1.0
    stop = None  # the design one step further than the drag got (broken)
    if len(pb.moved):
        fraction = 0.0
        for _ in range(40):
            fr = fraction + (1.0 - fraction) * np.array(MOVE_FRACTIONS)
            xb = np.array(np.broadcast_to(pb.design(z), fr.shape + (pb.J, 2)))
            xb[:, pb.moved, :] = pb.move_from + fr[:, None, None] * (pb.move_to - pb.move_from)
            m = simulate(linkage, initial=xb, strict=False)
            ok = np.flatnonzero(~pb.broken(m, xb))
            c = (ok[0] if len(ok) else len(fr)) - 1  # the shortest broken step
            stop = xb[c] if c >= 0 else stop
            if not len(ok):
                break
            fraction = float(fr[ok[0]])
            pb = pb.at_fraction(fraction)
            z = _solve(pb, z, min(budget, 50), jacobian, stats)
            if fraction >= 1.0:
                break
        pb = pb.at_fraction(fraction)

    # 2. least squares, then continuation: constraints by augmented-Lagrangian shifts
    #    (σ ← max(0, σ + g), weight ×10 when the violation stalls), unmet objectives ×10.
    #    Stops when every goal is met, when the margin barrier holds the design back, or
    #    when two rounds in a row gain less than 10 %; keeps the round that falls least short.
    weight: dict[str, float] = {}
    shift: dict[str, np.ndarray] = {}
    worst: dict[str, float] = {}
    best, stalls = (math.inf, z, pb), 0
    for _ in range(spec.solver.rounds):
        cur = pb.weighted(weight, shift)
        z = _solve(cur, z, budget, jacobian, stats)
        m = pb.simulate(z)
        terms = pb.terms(z, m)
        short = _shortfall(terms)
        stalls = stalls + 1 if short > 0.9 * best[0] else 0
        if short < best[0]:
            best = (short, z, cur)
        if short == 0 or stalls >= 2 or _blocked(cur, z):
            break  # done, no longer gaining, or held back by the margin
        for name, g in cur.constraints(z, m).items():
            v = float(max(0.0, np.max(g)))
            w = weight.get(name, 1.0)
            sig = np.maximum(cur.shift[name] + g, 0.0)
            if v > 0.25 * worst.get(name, np.inf):
                w, sig = 10.0 * w, sig / 10.0  # same multiplier μ = w·σ, stiffer penalty
            weight[name], shift[name], worst[name] = w, sig, v
        for t in terms:
            if t.kind in ("target", "preserve") and not t.met:
                weight[t.name] = weight.get(t.name, 1.0) * 10.0
    _, z, cur = best
    z_solved = z

    # 3. the edited design, at 1e-6 mm (what its file says), measured by its own simulation.
    #    Never a broken one: if it does not validate or complete its cycle, the original.
    z = z.copy()
    z[: pb.nf] = np.round(z[: pb.nf], DECIMALS)
    try:
        new = linkage.replace(initial=np.round(pb.design(z), DECIMALS))
        motion = simulate(new, strict=False)
    except DesignError:  # pragma: no cover (the part guard keeps joints of a part apart)
        new, motion = None, None
    if motion is None or not motion.complete:  # pragma: no cover (see above)
        z, fraction, pb = pb.z_original.copy(), 0.0, pb.at_fraction(0.0)
        new, motion = linkage, pb.reference
    m_opt = pb.simulate(z)
    after = _report(pb, z, m_opt)
    unmet = [t for t in after.terms if t.goal and not t.met]
    consistent = motion.complete and np.allclose(motion.positions, m_opt.positions, atol=1e-5)
    blocked = _blocked(cur, z_solved) if unmet else None
    at_margin = (blocked is not None and blocked[0] == "margin") or fraction < 1.0
    parts = []
    if blocked is not None and blocked[0] == "margin":
        parts.append(
            f"stopped at the margin: a {BLOCK_STEP:g} mm step towards the goals would bring "
            f"1-|t| of joint '{blocked[1]}' below {pb.floor:.4g} at sample {blocked[2]} (or "
            f"lock the linkage); min 1-|t| now {after.margin:.4f} at sample {after.margin_sample}"
        )
    elif blocked is not None:
        parts.append(
            f"stopped at a part's length: a {BLOCK_STEP:g} mm step towards the goals would make "
            f"{blocked[1]} shorter than {pb.min_part:g} mm (two "
            f"{linkage.fabrication.hole_diameter:g} mm pin holes and the web between them)"
        )
    if fraction < 1.0:
        moved = ", ".join(f"'{mv.joint}'" for mv in spec.moves)
        why_stop = (
            None
            if stop is None
            else pb.why_broken(simulate(linkage, initial=stop, strict=False), stop)
        )
        if why_stop is not None and why_stop[0] == "part":
            why = f"{why_stop[1]} gets shorter than {pb.min_part:g} mm (its pin holes)"
        else:
            why = "the linkage locks up or its margin falls to the floor"
        parts.append(f"moved {moved} only {100 * fraction:.1f} % of the way: further on {why}")
    if not consistent:  # pragma: no cover (a plan of the new x̄ that places joints otherwise)
        parts.append("the edited design's own reconstruction differs from the optimised one")
    if unmet:
        parts.append("unmet: " + "; ".join(t.describe() for t in unmet))
    met = not unmet and consistent
    message = "all goals met" if met else "stopped short: " + "; ".join(parts)
    moves = {
        n: float(np.linalg.norm(new.initial[k] - linkage.initial[k]))
        for k, n in enumerate(linkage.joint_names)
    }
    return EditResult(
        linkage=new,
        original=linkage,
        met=met,
        message=message,
        before=before,
        after=after,
        moves=MappingProxyType(moves),
        evaluations=stats[0],
        iterations=stats[1],
        at_margin=at_margin,
        motion=motion,
        spec=spec,
    )


def _shortfall(terms: tuple[Term, ...]) -> float:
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


def _blocked(pb: EditProblem, z: np.ndarray) -> tuple[str, str, int] | None:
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
    m = pb.simulate(zs)
    bad = np.flatnonzero(pb.broken(m, pb.design(zs)))
    if not len(bad):
        return None
    c = int(bad[0])
    return pb.why_broken(pb.simulate(zs[c]), pb.design(zs[c]))


def _solve(
    pb: EditProblem, z: np.ndarray, max_nfev: int, jacobian: str, stats: list[int]
) -> np.ndarray:
    """Trust-region least squares from z; broken candidates are NaN and shrink the region."""
    from scipy.optimize import least_squares

    if pb.V == 0 or not np.all(np.isfinite(pb.residuals(z))):
        return z
    jac: Any = {
        "analytic": pb.jacobian,
        "2-point": "2-point",  # scipy: one simulate per variable
        "batched-fd": lambda x: pb.fd_jacobian(x, central=False),  # V + 1 designs, one simulate
    }[jacobian]
    sol = least_squares(
        pb.residuals,
        z,
        jac=jac,
        method="trf",
        tr_solver="exact",
        ftol=1e-12,
        xtol=1e-12,
        gtol=1e-12,
        max_nfev=max_nfev,
    )
    stats[0] += int(sol.nfev)
    stats[1] += int(sol.njev or 0)
    if not np.all(np.isfinite(pb.residuals(sol.x))):  # pragma: no cover (trf keeps x finite)
        return z
    return sol.x


def _report(pb: EditProblem, z: np.ndarray, m: Motion) -> EditReport:
    lk = pb.linkage
    names = lk.joint_names
    terms = pb.terms(z, m)
    if pb.triangles:
        i, t = np.unravel_index(int(np.argmin(m.triangle_margins)), m.triangle_margins.shape)
        margin, sample, joint = float(m.triangle_margins[i, t]), int(i), m.triangle_joints[t]
    else:
        margin, sample, joint = 1.0, 0, ""
    P = m.positions.reshape(-1, 2)
    box = np.stack([P.min(0), P.max(0)])
    shown = list(lk.motion.trace)
    for j in [t.joint for t in pb.spec.targets] + [p.joint for p in pb.preserves]:
        if j not in shown:
            shown.append(j)
    boxes = {}
    for j in shown:
        path = m.positions[:, names.index(j), :]
        boxes[j] = np.stack([path.min(0), path.max(0)])
    return EditReport(terms, margin, sample, joint, box, MappingProxyType(boxes))


def _fmt(v: float, unit: str) -> str:
    return f"{v:.4f}" + (" mm" if unit == "mm" else "")


def _fmt_cost(c: float) -> str:
    return f"{c:.4g}"


def _fmt_box(b: np.ndarray) -> str:
    w, h = b[1] - b[0]
    return f"{w:.1f} x {h:.1f} mm"


def _leading_comments(lk: Linkage) -> list[str]:
    """The comment lines that open the design file of `lk` (without "#"), if readable."""
    try:
        lines = Path(lk.source).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return []
    out = []
    for line in lines:
        if not line.startswith("#"):
            break
        out.append(line[1:].removeprefix(" "))
    return out
