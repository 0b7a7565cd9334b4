"""Minimax refinement of path targets: the largest distance of a target's points from its
joint's closed path, made as small as it gets from several starts at once.

The editor's least squares minimises the sum of squared distances, which leaves the
largest one where the sum balances; a synthesis like Pyslvs's 11 points is judged by the
largest. Here every start is refined at once: Levenberg–Marquardt on the p-norm of the
distances (residuals (d_i/D)^(p/2), D the largest distance when the stage starts), p
raised stage by stage (4, 16, 64, 256) towards the maximum. The distance is to the
closest point of the polyline through the samples (the objective's measure), and its
exact derivative comes from the state derivatives of the two samples of that segment
(`simulate(initial=(K, J, 2), derivatives=True)`: one call for all starts). Each
iteration tries 4 dampings for every start in one batched simulate and keeps, per start,
the best that lowers its cost and stays feasible: the cycle completes with the margin,
the component lengths within their bounds, and the `within` joints inside their ranges
(steps are clipped to them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from linkfab.kinematics.motion import simulate
from linkfab.model.design import Linkage
from linkfab.synthesis.screen import lengths_within

STAGES = (4.0, 16.0, 64.0, 256.0)  # the p of the p-norm, stage by stage
ITERATIONS = 10  # per stage
LADDER = np.array([0.001, 0.01, 0.1, 1.0])  # dampings tried at once, × λ
LAMBDA0 = 0.01


@dataclass(frozen=True)
class Problem:
    """What the refinement keeps: the targets (joint index, points (m, 2)), the free
    coordinates (cols (V, 2): joint, axis), their bounds lo, hi (V,; ±inf where free),
    the smallest margin and the component length bounds (or None); and the samples the
    motion is evaluated at."""

    linkage: Linkage
    targets: tuple[tuple[int, np.ndarray], ...]
    cols: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    margin: float
    lengths: tuple[float, float] | None
    samples: int | None = None  # the motion's samples (None: the design's)

    def designs(self, z: np.ndarray) -> np.ndarray:
        """x̄ (K, J, 2) for the free coordinates z (K, V)."""
        X = np.broadcast_to(self.linkage.initial, (len(z),) + self.linkage.initial.shape).copy()
        X[:, self.cols[:, 0], self.cols[:, 1]] = z
        return X

    def variables(self, X: np.ndarray) -> np.ndarray:
        return X[:, self.cols[:, 0], self.cols[:, 1]]

    def feasible(self, m, X: np.ndarray) -> np.ndarray:
        """(K,) the cycle completes with the margin and the lengths within bounds."""
        ok = m.valid.all(axis=-1)
        if m.triangle_joints:
            with np.errstate(invalid="ignore"):
                ok &= np.nan_to_num(m.margin, nan=-1.0).min(axis=-1) >= self.margin
        if self.lengths is not None:
            ok &= lengths_within(self.linkage, X, self.lengths)
        return ok


def distances(path: np.ndarray, q: np.ndarray):
    """Distance of each point q (m, 2) from the closed polyline through path (K, n, 2):
    (d (K, m), segment s (K, m), parameter t (K, m), offset e = q − foot (K, m, 2)).

    The foot is sought on the two segments at the sample closest to the point (the
    squared sample distances by one matrix product), not on all n: the same foot
    wherever the path does not come back closer than its segments are long, at a
    fraction of the cost."""
    K, n = path.shape[:2]
    d2v = (np.sum(path * path, axis=-1)[..., None] - 2.0 * path @ q.T
           + np.sum(q * q, axis=-1))  # (K, n, m)
    v = np.argmin(d2v, axis=1)  # (K, m) the closest sample
    k = np.arange(K)[:, None]
    best = None
    for s in ((v - 1) % n, v):  # the segments s → s + 1 that end and start there
        a = path[k, s]  # (K, m, 2)
        ab = path[k, (s + 1) % n] - a
        ll = np.sum(ab * ab, axis=-1)
        aq = q - a
        t = np.clip(np.sum(aq * ab, axis=-1) / np.where(ll > 0, ll, 1.0), 0.0, 1.0)
        e = aq - t[..., None] * ab
        d = np.sqrt(np.sum(e * e, axis=-1))
        if best is None:
            best = [d, s, t, e]
        else:
            w = d < best[0]
            best = [np.where(w, d, best[0]), np.where(w, s, best[1]),
                    np.where(w, t, best[2]), np.where(w[..., None], e, best[3])]
    return tuple(best)


def all_distances(pb: Problem, pos: np.ndarray) -> np.ndarray:
    """(K, M) every target point's distance, targets in turn."""
    return np.concatenate([distances(pos[:, :, j], q)[0] for j, q in pb.targets], axis=-1)


def linearize(pb: Problem, z: np.ndarray):
    """Distances d (K, M) and ∂d/∂z (K, M, V) at z (K, V), one simulate with derivatives;
    None rows where a design is infeasible."""
    X = pb.designs(z)
    m = simulate(pb.linkage, initial=X, samples=pb.samples, strict=False, derivatives=True)
    ok = pb.feasible(m, X)
    n = m.positions.shape[1]
    jac = m.jacobian[..., pb.cols[:, 0], pb.cols[:, 1]]  # (K, n, J, 2, V)
    ds, grads = [], []
    K = np.arange(len(z))[:, None]
    for j, q in pb.targets:
        d, s, t, e = distances(m.positions[:, :, j], q)
        Ja = jac[K, s, j]  # (K, m, 2, V)
        Jb = jac[K, (s + 1) % n, j]
        Jf = (1.0 - t)[..., None, None] * Ja + t[..., None, None] * Jb
        u = e / np.where(d > 0, d, 1.0)[..., None]
        grads.append(-np.einsum("kma,kmav->kmv", u, Jf))
        ds.append(d)
    return np.concatenate(ds, axis=-1), np.concatenate(grads, axis=1), ok


def refine(pb: Problem, z0: np.ndarray, stages=STAGES, iterations: int = ITERATIONS):
    """Refine the starts z0 (K, V) (feasible designs) towards the smallest largest
    distance. Returns (z (K, V), largest distance (K,), simulate calls with derivatives,
    without)."""
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        return _refine(pb, z0, stages, iterations)


def _refine(pb: Problem, z0: np.ndarray, stages, iterations: int):
    z = np.array(z0, float)
    K, V = z.shape
    d, G, ok = linearize(pb, z)
    calls = [1, 0]
    best_z, best = z.copy(), np.where(ok, d.max(axis=-1), np.inf)
    for p in stages:
        D = np.where(ok, d.max(axis=-1), 1.0)[:, None]  # per start, for this stage
        lam = np.full(K, LAMBDA0)
        h = p / 2.0

        def cost(dd):
            return np.sum((dd / D) ** p, axis=-1)

        c = np.where(ok, cost(d), np.inf)
        for _ in range(iterations):
            r = (d / D) ** h  # (K, M)
            Jr = (h * (d / D) ** (h - 1.0) / D)[..., None] * G  # (K, M, V)
            live = ok & np.isfinite(Jr).all(axis=(1, 2)) & np.isfinite(r).all(axis=-1)
            Jr = np.where(live[:, None, None], Jr, 0.0)
            A = np.einsum("kmv,kmw->kvw", Jr, Jr)
            g = np.einsum("kmv,km->kv", Jr, np.where(live[:, None], r, 0.0))
            dg = np.einsum("kvv->kv", A)
            dg = np.maximum(dg, 1e-6 * dg.max(axis=-1, keepdims=True) + 1e-300)
            M = A[:, None] + (lam[:, None, None, None] * LADDER[None, :, None, None]
                              * (dg[:, None, :, None] * np.eye(V)))
            step = np.linalg.solve(M, -np.broadcast_to(g[:, None, :, None],
                                                        (K, len(LADDER), V, 1)))[..., 0]
            cand = np.clip(z[:, None] + step, pb.lo, pb.hi).reshape(-1, V)  # (K·L, V)
            X = pb.designs(cand)
            m = simulate(pb.linkage, initial=X, samples=pb.samples, strict=False)
            calls[1] += 1
            good = pb.feasible(m, X)
            dc = np.full((len(cand), d.shape[1]), np.inf)
            if good.any():
                dc[good] = all_distances(pb, m.positions[good])
            cc = np.where(good, np.sum((dc / np.repeat(D, len(LADDER), 0)) ** p, axis=-1),
                          np.inf).reshape(K, len(LADDER))
            b = np.argmin(cc, axis=-1)
            gain = cc[np.arange(K), b] < c
            lam = np.where(gain, np.maximum(lam * LADDER[b] * 3.0, 1e-8), lam * 100.0)
            if not gain.any():
                if np.all(lam > 1e8):
                    break
                continue
            z = np.where(gain[:, None], cand.reshape(K, len(LADDER), V)[np.arange(K), b], z)
            d, G, ok = linearize(pb, z)
            calls[0] += 1
            c = np.where(ok, cost(d), np.inf)
            mx = np.where(ok, d.max(axis=-1), np.inf)
            better = mx < best
            best_z[better], best[better] = z[better], mx[better]
    return best_z, best, calls[0], calls[1]


def largest(pb: Problem, X: np.ndarray) -> np.ndarray:
    """The largest distance of any target point from its path for designs X (K, J, 2)
    (inf where infeasible)."""
    m = simulate(pb.linkage, initial=X, samples=pb.samples, strict=False)
    ok = pb.feasible(m, X)
    out = np.full(len(X), np.inf)
    if ok.any():
        out[ok] = all_distances(pb, m.positions[ok]).max(axis=-1)
    return out
