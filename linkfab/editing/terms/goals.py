"""Goals on paths and joints: a target (a joint passes through points), a preserve (a
joint keeps its path), a drag (a joint lands on a point; reached by homotopy, only
measured here)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from linkfab.editing.scope import Scope
from linkfab.editing.spec import Preserve, Target
from linkfab.editing.terms.base import Evaluation, Measure, Term
from linkfab.errors import EditError

TARGET_SCALE = 1.0  # mm: one residual unit per mm of a target's error
MOVE_TOLERANCE = 1e-9  # mm: a dragged joint is on its target


@dataclass(frozen=True, kw_only=True, eq=False)
class TargetTerm(Term):
    """Joint `joint` passes through `points` (m, 2): at `samples` (m,), or each point at
    its closest sample (re-bound at every evaluation) when `samples` is None."""

    kind = "target"
    spec: Target
    joint: int
    points: np.ndarray
    samples: np.ndarray | None

    @classmethod
    def build(cls, scope: Scope) -> list[TargetTerm]:
        out = []
        for a, t in enumerate(scope.spec.targets):
            where = f"[[target]] #{a + 1}"
            k = scope.joint(t.joint, where)
            if not scope.depends[k]:
                raise EditError(
                    f"{scope.spec.source}: {where}: the path of joint '{t.joint}' cannot "
                    "change (it depends on no free or moved joint; see [limits] free)"
                )
            S = None if t.samples is None else np.array(t.samples, dtype=np.intp)
            if S is not None and len(S) and S.max() >= scope.n:  # names the first one out
                scope.sample(int(S[np.argmax(S >= scope.n)]), where)
            m = len(t.points)
            out.append(
                cls(
                    name=f"target[{a + 1}] {t.joint}",
                    count=2 * m,
                    scale=math.sqrt(t.weight / m) / TARGET_SCALE,
                    spec=t,
                    joint=k,
                    points=np.array(t.points, float),
                    samples=S,
                )
            )
        return out

    def path_joint(self) -> int:
        return self.joint

    def residual(self, ev: Evaluation) -> tuple[np.ndarray, np.ndarray | None]:
        path = ev.pos[..., :, self.joint, :]  # B + (n, 2)
        S = self.samples
        if S is None:  # each point binds to its closest sample, B + (m,)
            d2 = np.sum((path[..., :, None, :] - self.points) ** 2, axis=-1)
            S = np.argmin(np.where(np.isfinite(d2), d2, np.inf), axis=-2)
        else:
            S = np.broadcast_to(S, path.shape[:-2] + S.shape)
        xs = np.take_along_axis(path, S[..., None], axis=-2)  # B + (m, 2)
        e = (xs - self.points).reshape(xs.shape[:-2] + (-1,))
        return e, (None if ev.Jx is None else ev.Jx[S, self.joint].reshape(-1, ev.Jx.shape[-1]))

    def measure(self, ev: Evaluation, value: np.ndarray, cost: float) -> Measure:
        err = float(np.max(np.linalg.norm(value.reshape(-1, 2), axis=-1)))
        tol = self.spec.tolerance
        return Measure(self.name, self.kind, cost, err, tol, err <= tol)


@dataclass(frozen=True, kw_only=True, eq=False)
class PreserveTerm(Term):
    """Joint `joint` keeps its path of the original design at `samples`."""

    kind = "preserve"
    spec: Preserve
    joint: int
    samples: np.ndarray
    reference: np.ndarray  # the original path at `samples`, (s, 2)

    @classmethod
    def build(cls, scope: Scope) -> list[PreserveTerm]:
        out = []
        for a, p in enumerate(preserves(scope)):
            where = f"[[preserve]] #{a + 1}"
            k = scope.joint(p.joint, where)
            n = scope.n
            if p.samples is None:
                S = np.arange(n)
            else:
                lo, hi = (scope.sample(v, where) for v in p.samples)
                S = (
                    np.arange(lo, hi + 1)
                    if lo <= hi
                    else np.r_[np.arange(lo, n), np.arange(hi + 1)]
                )
            out.append(
                cls(
                    name=f"preserve[{a + 1}] {p.joint}",
                    count=2 * len(S),
                    scale=math.sqrt(p.weight / len(S)) / p.tolerance,
                    spec=p,
                    joint=k,
                    samples=S,
                    reference=scope.reference.positions[S, k, :],
                )
            )
        return out

    def path_joint(self) -> int:
        return self.joint

    def residual(self, ev: Evaluation) -> tuple[np.ndarray, np.ndarray | None]:
        dev = ev.pos[..., self.samples, self.joint, :] - self.reference
        e = dev.reshape(dev.shape[:-2] + (-1,))
        J = None if ev.Jx is None else ev.Jx[self.samples, self.joint].reshape(-1, ev.Jx.shape[-1])
        return e, J

    def measure(self, ev: Evaluation, value: np.ndarray, cost: float) -> Measure:
        err = float(np.max(np.linalg.norm(value.reshape(-1, 2), axis=-1)))
        tol = self.spec.tolerance
        return Measure(self.name, self.kind, cost, err, tol, err <= tol)


def preserves(scope: Scope) -> tuple[Preserve, ...]:
    """The spec's preserves; with drags and no target or preserve, the design's traces."""
    spec = scope.spec
    if not spec.preserves and not spec.targets and spec.moves:
        return tuple(Preserve(j) for j in scope.linkage.motion.trace)
    return spec.preserves


@dataclass(frozen=True, kw_only=True, eq=False)
class MoveTerm(Term):
    """Dragged joint `joint` (index `k`) lands on `to`; met when it is there."""

    kind = "move"
    joint: int
    to: np.ndarray

    @classmethod
    def build(cls, scope: Scope) -> list[MoveTerm]:
        return [
            cls(name=f"move[{a + 1}] {mv.joint}", joint=int(scope.moved[a]), to=scope.move_to[a])
            for a, mv in enumerate(scope.spec.moves)
        ]

    def measure(self, ev: Evaluation, value: np.ndarray, cost: float) -> Measure:
        e = float(np.linalg.norm(ev.xbar[self.joint] - self.to))
        return Measure(self.name, self.kind, 0.0, e, 0.0, e <= MOVE_TOLERANCE)
