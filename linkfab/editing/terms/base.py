"""What every term of the edit objective shares: the evaluation of one or a batch of
designs that the terms read, the measured value of a term (`Measure`), and the base
class `Term`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from linkfab.editing.scope import Scope
from linkfab.kinematics.motion import Motion


@dataclass(frozen=True)
class Evaluation:
    """What the terms read at z, B + (V,): x̄ B + (J, 2), the motion (positions
    B + (n, J, 2)), ∂x/∂z (n, J, 2, V; a `StateJacobian`) or None, the triangle margins
    B + (n, T) and their ∂/∂z (n, T, V) or None. Jacobians are only formed for a single z."""

    z: np.ndarray
    xbar: np.ndarray
    motion: Motion
    Jx: StateJacobian | None
    marg: np.ndarray | None
    dmarg: np.ndarray | None

    @property
    def pos(self) -> np.ndarray:
        return self.motion.positions

    @classmethod
    def of(
        cls,
        scope: Scope,
        z: np.ndarray,
        xbar: np.ndarray,
        m: Motion,
        jac: bool,
        near: float = math.inf,
    ) -> Evaluation:
        """The evaluation of the design(s) x̄ = design(z) with motion `m` (with derivatives
        if `jac`). `near`: ∂margin/∂z is only formed where the margin is below it (zero
        elsewhere), for terms that act only near the floor."""
        Jx = StateJacobian(m.jacobian, scope.free, scope.V) if jac else None
        if jac:
            marg, dmarg = triangle_margins(scope, xbar, m.positions, Jx, near)
        else:  # the simulation's own margins (the same values, NaN where it locks)
            marg, dmarg = (m.triangle_margins if scope.T else None), None
        return cls(z, xbar, m, Jx, marg, dmarg)


class StateJacobian:
    """∂x/∂z of one design, (n, J, 2, V), formed lazily: `Jx[S, k]` (the rows of one
    joint k at samples S, what most terms read) is taken from the simulation's storage
    directly; any other index forms the whole array once (copying all n·J·2·V entries
    out of the strided storage took as long as the simulation's derivatives)."""

    def __init__(self, jacobian: np.ndarray, free: np.ndarray, V: int):
        self._st = jacobian.transpose(1, 3, 4, 0, 2)  # (J_k, J_m, 2_b, n, 2_c): storage order
        self._free, self._V = free, V
        n, J = jacobian.shape[0], jacobian.shape[1]
        self.shape = (n, J, 2, V)
        self._full: np.ndarray | None = None

    def rows(self, samples, k: int) -> np.ndarray:
        """Jx[samples, k], shape samples.shape + (2, V)."""
        sel = self._st[k][self._free]  # (F, 2_b, n, 2_c)
        sel = sel[:, :, samples]  # (F, 2_b) + S + (2_c,)
        nd = sel.ndim
        out = np.moveaxis(sel, (0, 1), (nd - 2, nd - 1))  # S + (2_c, F, 2_b)
        out = out.reshape(out.shape[:-2] + (2 * len(self._free),))
        if self._V > out.shape[-1]:
            pad = np.zeros(out.shape[:-1] + (self._V - out.shape[-1],))
            out = np.concatenate([out, pad], axis=-1)
        return out

    def full(self) -> np.ndarray:
        """The whole ∂x/∂z (n, J, 2, V), formed on first use."""
        if self._full is None:
            self._full = self._whole()
        return self._full

    def _whole(self) -> np.ndarray:
        n, J, _, V = self.shape
        sel = self._st[:, self._free]  # (J_k, F, 2_b, n, 2_c)
        out = np.zeros((n, J, 2, V))
        nf = 2 * len(self._free)
        out[..., :nf] = sel.transpose(3, 0, 4, 1, 2).reshape(n, J, 2, nf)
        return out

    def __getitem__(self, idx):
        if (
            isinstance(idx, tuple)
            and len(idx) == 2
            and isinstance(idx[1], (int, np.integer))
            and self._full is None
        ):
            return self.rows(idx[0], int(idx[1]))
        return self.full()[idx]


def triangle_margins(
    scope: Scope,
    xbar: np.ndarray,
    pos: np.ndarray,
    Jx: np.ndarray | None = None,
    near: float = math.inf,
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """1 − |t| of each triangle rule, B + (n, T), and ∂/∂z (n, T, V) if Jx is given,
    formed only at the samples and triangles whose margin is below `near` (zero elsewhere:
    the barrier and the margin limit act only near the floor, and forming all n·T rows
    was most of an evaluation's cost).

    t = p / l̄_ik with p = (l² + l̄_ik² − l̄_jk²) / (2 l), l = |x_j − x_i|: the cosine of
    the triangle rule. It depends on x̄ through x_i, x_j (the position Jacobian) and
    directly through the constant lengths l̄_ik, l̄_jk."""
    if not scope.triangles:
        return None, None
    I, Jj, K = (np.array(a) for a in zip(*scope.triangles))  # (T,)
    with np.errstate(invalid="ignore", divide="ignore"):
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
        D = scope.D
        V = Jx.shape[-1]
        out = np.zeros(marg.shape + (V,))
        si, ti = np.nonzero(~(marg >= near))  # NaN rows too: such a design is refused
        if not len(si):
            return marg, out
        da = np.einsum("ta,tav->tv", u / a[0, :, None], D[K] - D[I])  # (T, V)
        db = np.einsum("ta,tav->tv", v / b[0, :, None], D[K] - D[Jj])
        ls, as_, bs, ts = l[si, ti], a[0, ti], b[0, ti], t[si, ti]
        dxs = _pair_rows(Jx, si, Jj[ti]) - _pair_rows(Jx, si, I[ti])  # (P, 2, V)
        dl = np.einsum("pa,pav->pv", d[si, ti] / ls[:, None], dxs)  # (P, V)
        pl = 0.5 - (as_ * as_ - bs * bs) / (2.0 * ls * ls)  # ∂p/∂l
        dt = (pl[:, None] * dl + (as_ / ls)[:, None] * da[ti] - (bs / ls)[:, None] * db[ti])
        dt = dt / as_[:, None] - (ts / as_)[:, None] * da[ti]
        out[si, ti] = -np.sign(ts)[:, None] * dt
    return marg, out


def _pair_rows(Jx, si: np.ndarray, ki: np.ndarray) -> np.ndarray:
    """Jx[si, ki] for pairs of samples and joints, (P, 2, V), one joint at a time."""
    if isinstance(Jx, np.ndarray):
        return Jx[si, ki]
    out = np.empty((len(si), 2, Jx.shape[-1]))
    for k in np.unique(ki):
        w = ki == k
        out[w] = Jx.rows(si[w], int(k))
    return out


@dataclass(frozen=True)
class Measure:
    """A term measured at one design: its cost ½Σr² at base weights, its value (the
    largest error in mm; for the margin the smallest 1 − |t|; for a shrinking enclosure
    the box's area ratio), the limit it must meet and whether it does."""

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


@dataclass(frozen=True, kw_only=True, eq=False)
class Term:
    """One term of the edit objective: `count` rows of the residual vector (`rows`, placed
    by the problem), each `scale` × its value. A constraint g ≤ 0 (`constraint`) has rows
    scale·max(0, g + σ) with the augmented-Lagrangian shift σ ≥ 0; a term without rows
    (a drag, the part lengths) is only measured."""

    kind: ClassVar[str]
    constraint: ClassVar[bool] = False
    name: str
    count: int = 0
    scale: float = 1.0
    rows: slice = field(default_factory=lambda: slice(0, 0))

    @classmethod
    def build(cls, scope: Scope) -> list[Term]:
        """The terms of this kind that the edit asks for (its spec entries checked)."""
        raise NotImplementedError

    def residual(self, ev: Evaluation) -> tuple[np.ndarray, np.ndarray | None]:
        """The term's value B + (count,) (an error, or g for a constraint) and its
        Jacobian (count, V) when `ev` has derivatives, else None."""
        raise NotImplementedError(f"{self.kind} has no residual rows")

    def measure(self, ev: Evaluation, value: np.ndarray, cost: float) -> Measure:
        """The term at a single design; `value` is `residual(ev)[0]`, cost ½Σr²."""
        return Measure(self.name, self.kind, cost, math.nan, math.nan, True, goal=False, unit="")

    def path_joint(self) -> int | None:
        """The joint whose path this term is about, if any."""
        return None

    def variables(self) -> np.ndarray:
        """Initial values of the variables this term adds after the joints (none)."""
        return np.empty(0)
