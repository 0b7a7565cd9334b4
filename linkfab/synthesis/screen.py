"""Screening: the variants of a sweep, evaluated a chunk at a time with one batched
`simulate(initial=(b, J, 2))` and the vectorised objectives (no loop over variants).

Variant i of a sweep is defined by the spec and i alone, whatever the chunking: on a
grid, i is unravelled over the grid's steps (the last variable fastest); at random,
variant i is row i % BLOCK of the uniform draws of `default_rng([seed, i // BLOCK])`.
So a chunk evaluates the same variants on any worker, in any order, bit for bit.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from linkfab.kinematics.motion import simulate
from linkfab.model.design import Linkage, loads
from linkfab.synthesis import objectives as obj
from linkfab.synthesis.spec import Bound, Objective, SweepSpec

BLOCK = 1024
"""Random variants drawn per seed block (variant i: block i // BLOCK, row i % BLOCK)."""


def variant_values(bound: Bound, start: int, stop: int) -> np.ndarray:
    """The values of variants start..stop−1, shape (stop − start, V)."""
    spec = bound.spec
    idx = np.arange(start, stop, dtype=np.int64)
    lo, hi = bound.lo, bound.hi
    if spec.method == "grid":
        k = np.stack(np.unravel_index(idx, tuple(bound.steps)), axis=-1).astype(float)
        steps = bound.steps.astype(float)
        frac = np.where(steps > 1, k / np.maximum(steps - 1, 1), 0.5)
        return lo + frac * (hi - lo)
    out = np.empty((stop - start, bound.V))
    for b in range(start // BLOCK, -(-stop // BLOCK)):
        u = np.random.default_rng([spec.seed, b]).random((BLOCK, bound.V))
        a, z = max(start, b * BLOCK), min(stop, (b + 1) * BLOCK)
        out[a - start:z - start] = u[a - b * BLOCK:z - b * BLOCK]
    return lo + out * (hi - lo)


def designs(bound: Bound, values: np.ndarray) -> np.ndarray:
    """x̄ of the variants with `values` (b, V): the design's x̄ with the varied
    coordinates replaced, shape (b, J, 2)."""
    X = np.broadcast_to(bound.linkage.initial, (len(values),) + bound.linkage.initial.shape).copy()
    X[:, bound.cols[:, 0], bound.cols[:, 1]] = values
    return X


@dataclass(frozen=True)
class Chunk:
    """The screening of variants start..stop−1 (b of them).

    Attributes:
        start, stop: the variant indices.
        values: (b, V) the varied coordinates.
        margin: (b,) smallest 1 − |t| over the cycle (NaN where the cycle does not
            complete).
        feasible: (b,) the cycle completes with margin ≥ the spec's, and the component
            lengths are within the spec's bounds.
        objectives: (b, O) each objective's value (NaN where infeasible or undefined).
        score: (b,) Σ weight·s (NaN where not kept); lower is better.
    """

    start: int
    stop: int
    values: np.ndarray
    margin: np.ndarray
    feasible: np.ndarray
    objectives: np.ndarray
    score: np.ndarray

    @property
    def kept(self) -> np.ndarray:
        return np.isfinite(self.score)


def screen(bound: Bound, start: int, stop: int) -> Chunk:
    """Evaluate variants start..stop−1 of `bound` (one batched simulate)."""
    return screen_values(bound, variant_values(bound, start, stop), start, stop)


def screen_values(bound: Bound, values: np.ndarray, start: int = -1,
                  stop: int = -1) -> Chunk:
    """Evaluate the designs with varied coordinates `values` (b, V), one batched
    simulate (variants start..stop−1 of a screening, or any others: −1)."""
    spec, lk = bound.spec, bound.linkage
    X = designs(bound, values)
    m = simulate(lk, initial=X, samples=spec.samples, strict=False)
    ok = m.valid.all(axis=-1)
    with np.errstate(invalid="ignore"):
        margin = np.where(ok, np.min(np.where(ok[:, None], m.margin, 1.0), axis=-1), np.nan)
        feasible = ok & (margin >= spec.margin)
    if spec.lengths is not None:
        feasible &= lengths_within(lk, X, spec.lengths)
    vals = np.full((len(values), len(spec.objectives)), np.nan)
    rows = np.flatnonzero(feasible)
    if len(rows):
        vals[rows] = evaluate(spec, lk, m.positions[rows], margin[rows], m.closing is not None)
    return Chunk(start, stop, values, margin, feasible, vals, scores(spec, vals))


def lengths_within(lk: Linkage, X: np.ndarray, bounds: tuple[float, float]) -> np.ndarray:
    """Whether every distance between two joints of one component lies in `bounds`,
    for each design of X (b, J, 2), shape (b,)."""
    ok = np.ones(len(X), bool)
    for c in lk.components.values():
        k = [lk.joint_index(j) for j in c.joints]
        for a in range(len(k)):
            for b in range(a + 1, len(k)):
                d = np.hypot(*(X[:, k[a]] - X[:, k[b]]).T)
                ok &= (d >= bounds[0]) & (d <= bounds[1])
    return ok


def evaluate(spec: SweepSpec, lk: Linkage, positions: np.ndarray, margin: np.ndarray,
             closed: bool = True) -> np.ndarray:
    """Every objective of `spec` for designs with motion `positions` (B, n, J, 2) and
    smallest margins (B,), shape (B, O)."""
    out = np.empty((len(positions), len(spec.objectives)))
    phases: dict[str, obj.Phases] = {}
    for c, o in enumerate(spec.objectives):
        path = None if o.joint is None else positions[:, :, lk.joint_index(o.joint)]
        if o.kind == "curve":
            out[:, c] = obj.curve_distance(path, np.array(o.points), o.closed, o.measure)
        elif o.kind == "points":
            out[:, c] = obj.point_distance(path, np.array(o.points), o.measure)
        elif o.kind in ("stride", "step_height", "flatness"):
            if o.joint not in phases:
                phases[o.joint] = obj.ground_phases(path, closed)
            out[:, c] = getattr(phases[o.joint], o.kind)
        elif o.kind == "area":
            cols = (slice(None) if o.joints is None
                    else [lk.joint_index(j) for j in o.joints])
            out[:, c] = obj.box_area(positions[:, :, cols])
        else:  # margin
            out[:, c] = margin
    return out


def scores(spec: SweepSpec, values: np.ndarray) -> np.ndarray:
    """Σ weight·s over the objectives, s = value ("min"), −value ("max") or
    |value − target|, shape (B,); NaN where any value is NaN."""
    s = np.zeros(len(values))
    for c, o in enumerate(spec.objectives):
        s += o.weight * _signed(o, values[:, c])
    return s


def _signed(o: Objective, v: np.ndarray) -> np.ndarray:
    if o.goal == "max":
        return -v
    if o.goal == "target":
        return np.abs(v - o.target)
    return v


# -- what a worker receives ----------------------------------------------------------------


@dataclass(frozen=True)
class Job:
    """What a task needs to screen chunks on a worker: the design as its file text (a
    Linkage does not pickle), the spec, and `force`."""

    design_text: str
    design_source: str
    spec: SweepSpec
    force: bool = False

    @classmethod
    def of(cls, bound: Bound) -> Job:
        return cls(bound.linkage.to_toml(), bound.linkage.source, bound.spec, True)

    def bound(self) -> Bound:
        """The Bound, built once per process and job."""
        from linkfab.synthesis.spec import bind

        key = hashlib.sha256(repr((self.design_text, self.design_source, self.spec))
                             .encode()).hexdigest()
        hit = _BOUND.get(key)
        if hit is None:
            lk = loads(self.design_text, source=self.design_source)
            hit = _BOUND[key] = bind(self.spec, lk, force=True)
            while len(_BOUND) > 8:
                _BOUND.pop(next(iter(_BOUND)))
        return hit


_BOUND: dict[str, Bound] = {}


def screen_task(job: Job, start: int, stop: int) -> Chunk:
    """A Dask task (module level: workers import it): screen one chunk of `job`."""
    return screen(job.bound(), start, stop)
