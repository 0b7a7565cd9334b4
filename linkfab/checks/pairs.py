"""One pair of parts over the sampled poses: every pose covered by an exact manifold3d
test or by an exact certificate (the displacement bound and the revolution envelope of
the module `linkfab.checks.interference` describes), closest poses first."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from linkfab.checks.report import Collision, PairResult
from linkfab.fabrication.meshes import PartMesh

VOLUME_TOL = 1e-6  # mm³: intersection volumes above this are collisions
ENVELOPE_SEGMENTS = 128

# -- one pair ------------------------------------------------------------------------------------


@dataclass
class PairContext:
    meshes: Sequence[PartMesh]
    T: np.ndarray  # (m, P, 3, 4)
    search: float
    resolution: float
    contact: float
    envelopes: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        # the planar motions as complex numbers: x -> rot·x + shift (z never changes)
        self.rot = self.T[..., 0, 0] + 1j * self.T[..., 1, 0]  # (m, P)
        self.shift = self.T[..., 0, 3] + 1j * self.T[..., 1, 3]


@dataclass
class PairOutcome:
    gap: np.ndarray  # (m,) exact gap where tested, NaN elsewhere
    volume: np.ndarray  # (m,) intersection volume where tested, NaN elsewhere
    bound: np.ndarray  # (m,) certified lower bound of the gap
    tests: int
    method: str


def _relative(ctx: PairContext, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
    """Planar pose of part b in the frame of part a (A⁻¹ B) at every pose, as complex
    (rot, shift), each shape (m,)."""
    inv = np.conj(ctx.rot[:, a])
    return inv * ctx.rot[:, b], inv * (ctx.shift[:, b] - ctx.shift[:, a])


def _matrix(rot: complex, shift: complex) -> np.ndarray:
    """The 3x4 matrix [R | t] of a planar rigid motion."""
    c, s = rot.real, rot.imag
    return np.array([[c, -s, 0.0, shift.real], [s, c, 0.0, shift.imag], [0.0, 0.0, 1.0, 0.0]])


def displacement_bound(rot: np.ndarray, shift: np.ndarray, mesh: PartMesh, i: int) -> np.ndarray:
    """Upper bound of how far any point of `mesh` moves between relative pose i and every
    relative pose, shape (m,): the displacement (Δrot)·x + Δshift is affine, so over
    conv(core) it is largest at a core vertex, and the disc adds radius·|Δrot|."""
    core = mesh.core[:, 0] + 1j * mesh.core[:, 1]  # (4,)
    drot, dshift = rot - rot[i], shift - shift[i]
    d = np.abs(drot[:, None] * core[None, :] + dshift[:, None]).max(axis=1)
    return d + mesh.radius * np.abs(drot)


def check_pair(ctx: PairContext, ab: tuple[int, int], box: np.ndarray) -> PairOutcome:
    """Cover every pose of one pair by an exact test or an exact bound (see module doc)."""
    a, b = ab
    A, B = ctx.meshes[a], ctx.meshes[b]
    m = len(box)
    gap = np.full(m, np.nan)
    vol = np.full(m, np.nan)
    bound = box.copy()
    tests = 0
    if np.min(box) >= ctx.search:
        return PairOutcome(gap, vol, bound, 0, "boxes")

    rb, sb = _relative(ctx, a, b)  # b in a's frame
    ra, sa = _relative(ctx, b, a)  # a in b's frame

    def displacement(i: int) -> np.ndarray:
        return np.minimum(displacement_bound(rb, sb, B, i), displacement_bound(ra, sa, A, i))

    moving_b = len(B.triangles) <= len(A.triangles)  # let the smaller mesh move

    def exact(i: int) -> tuple[float, float]:
        nonlocal tests
        if moving_b:
            fixed, moved = A.manifold, B.manifold.transform(_matrix(rb[i], sb[i]))
        else:
            fixed, moved = B.manifold, A.manifold.transform(_matrix(ra[i], sa[i]))
        v = 0.0
        if box[i] <= ctx.contact:
            tests += 1
            v = float((fixed ^ moved).volume())
            if v > VOLUME_TOL:
                return 0.0, v
        tests += 1
        reach = 2.0 * ctx.search  # measure beyond `search` so one test clears neighbours
        s = min(reach, max(2.0 * float(bound[i]), float(bound[i]) + 0.25, 10 * ctx.contact))
        while True:
            g = float(fixed.min_gap(moved, s))
            if g < s - 1e-12 or s >= reach:
                return g, v
            tests += 1
            s = min(reach, 4.0 * s)

    scale = 1.0 + float(np.max(np.abs(sb)))
    if np.max(np.abs(rb - rb[0])) <= 1e-12 and np.max(np.abs(sb - sb[0])) <= 1e-12 * scale:
        g, v = exact(0)  # the relative pose never changes: one test covers all
        gap[:] = g
        vol[:] = v
        return PairOutcome(gap, vol, np.full(m, g), tests, "static")

    method = "poses"
    if np.sum(box <= ctx.contact) > 2:
        env = _envelope_bound(ctx, a, b, rb, sb)
        if env is not None:
            tests += 2
            if env > ctx.contact:
                bound = np.maximum(bound, env)
                method = "envelope"

    done = np.zeros(m, dtype=bool)
    best = math.inf
    while True:
        cand = np.flatnonzero(~done)
        if not len(cand):
            break
        i = int(cand[np.argmin(bound[cand])])
        L = float(bound[i])
        if L >= ctx.search:
            break
        if L > ctx.contact and L >= best - ctx.resolution:
            break
        g, v = exact(i)
        done[i] = True
        gap[i], vol[i] = g, v
        best = min(best, g)
        if g > ctx.contact:
            bound = np.maximum(bound, g - displacement(i))
        bound[done] = gap[done]
    return PairOutcome(gap, vol, bound, tests, method)


def _envelope_bound(ctx: PairContext, a: int, b: int, rot: np.ndarray,
                    shift: np.ndarray) -> float | None:
    """If b turns about a fixed vertical axis in a's frame (relative motion rot, shift),
    the exact gap between one part and the revolution envelope of the other about that
    axis: a lower bound of their gap at every pose (0 if they touch or overlap). None if
    the motion is not such a turn."""
    q = _fixed_axis(rot, shift)
    if q is None:
        return None
    A, B = ctx.meshes[a], ctx.meshes[b]
    ra = np.max(np.linalg.norm(A.hull[:, :2] - q, axis=1))
    rb = np.max(np.linalg.norm(B.hull[:, :2] - q, axis=1))
    turn, other = (b, A) if rb <= ra else (a, B)
    key = (turn, round(float(q[0]), 9), round(float(q[1]), 9))
    if key not in ctx.envelopes:
        ctx.envelopes[key] = revolution_envelope(ctx.meshes[turn], q)
    env = ctx.envelopes[key]
    if env is None:
        return None
    if float((other.manifold ^ env).volume()) > VOLUME_TOL:
        return 0.0
    return float(other.manifold.min_gap(env, ctx.search))


def _fixed_axis(rot: np.ndarray, shift: np.ndarray, tol: float = 1e-7) -> np.ndarray | None:
    """The point q (2,) with rot_i·q + shift_i = q at every pose, if the relative motion
    (complex rot, shift, shape (m,)) turns about one fixed vertical axis; else None."""
    w = 1.0 - rot
    k = int(np.argmax(np.abs(w)))
    if abs(w[k]) < 1e-6:
        return None
    q = shift[k] / w[k]
    if np.max(np.abs(w * q - shift)) > tol * (1.0 + abs(q)):
        return None
    return np.array([q.real, q.imag])


def revolution_envelope(mesh: PartMesh, q: np.ndarray,
                        segments: int = ENVELOPE_SEGMENTS) -> Any | None:
    """A solid that contains the part turned by any angle about the vertical axis at q.

    Between consecutive vertex heights z_k < z_k+1, every point of the part lies on or
    inside a boundary triangle spanning that height, within the largest vertex distance
    ρ_k of those triangles from the axis (distance to an axis is convex, so its maximum
    over a triangle is at a vertex). The envelope stacks discs of radius ρ_k, as
    polygons circumscribing the circles.

    Args:
        mesh: the part.
        q: the axis point (x, y), shape (2,).
        segments: polygon sides of the envelope's discs.
    Returns:
        A manifold3d.Manifold, or None if the part has height levels with no triangle.
    """
    import manifold3d as m3

    V, F = mesh.vertices, mesh.triangles
    z = V[:, 2]
    rho = np.linalg.norm(V[:, :2] - np.asarray(q, float), axis=1)
    tz = z[F]
    tlo, thi, trho = tz.min(axis=1), tz.max(axis=1), rho[F].max(axis=1)
    eps = 1e-9 * (1.0 + float(np.max(np.abs(z))))
    levels = np.unique(np.round(z / eps) * eps)
    if len(levels) < 2:
        return None
    zl, zh = levels[:-1], levels[1:]
    cover = (tlo[None, :] <= zh[:, None] + eps) & (thi[None, :] >= zl[:, None] - eps)
    r = np.max(np.where(cover, trho[None, :], 0.0), axis=1)  # (L-1,)
    if np.any(r <= 0):
        return None
    r = r / math.cos(math.pi / segments) + 1e-9
    prof = [(0.0, float(levels[0]))]
    for k in range(len(r)):
        prof += [(float(r[k]), float(zl[k])), (float(r[k]), float(zh[k]))]
    prof.append((0.0, float(levels[-1])))
    cs = m3.CrossSection([np.array(prof, dtype=float)])
    env = m3.Manifold.revolve(cs, segments)
    return env.translate((float(q[0]), float(q[1]), 0.0))


def summarise(a: str, b: str, relation: str, r: PairOutcome, samples: np.ndarray,
               angles: np.ndarray, ctx: PairContext) -> tuple[PairResult, list[Collision]]:
    """The PairResult and the collisions of one pair's outcome."""
    contact, search = ctx.contact, ctx.search
    tested = ~np.isnan(r.gap)
    cols = []
    for i in np.flatnonzero(tested & ((r.volume > VOLUME_TOL) | (r.gap < contact))):
        v = float(r.volume[i])
        kind = "overlap" if v > VOLUME_TOL else "contact"
        cols.append(Collision(a, b, int(samples[i]), float(angles[i]), v if v > VOLUME_TOL else 0.0,
                              float(r.gap[i]), kind))
    if np.any(tested):
        g = np.where(tested, r.gap, np.inf)
        i = int(np.argmin(g))
        clearance, exact = float(g[i]), bool(g[i] < search)
    else:
        i = int(np.argmin(r.bound))
        clearance, exact = float(r.bound[i]), False
    pr = PairResult(a, b, relation, clearance, int(samples[i]), exact,
                    float(np.min(r.bound)), len(cols), r.tests, r.method)
    return pr, cols
