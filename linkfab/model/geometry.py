"""Geometry shared by layers, parts and interference: rigid frames of components over
the cycle, footprints of parts in the plane (rounded convex hulls, capsules, pin discs)
and their outlines, and vectorised distances (point–segment, segment–segment, convex
polygon–polygon, bounding-box gaps). One place for each piece of geometry.

Shapes: S is any broadcast shape (e.g. samples × pairs); points are (..., 2) arrays."""

from __future__ import annotations

import numpy as np

from linkfab.errors import DesignError
from linkfab.model.design import Linkage


def frame_joints(linkage: Linkage) -> dict[str, tuple[int, int]]:
    """For each component, the pair of its joint indices (farthest apart in x̄) that
    defines its rigid frame."""
    out = {}
    for c in linkage.components.values():
        idx = [linkage.joint_index(j) for j in c.joints]
        p = linkage.initial[idx]
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)
        a, b = np.unravel_index(np.argmax(d), d.shape)
        out[c.name] = (idx[min(a, b)], idx[max(a, b)])
    return out


def component_frames(linkage: Linkage, positions: np.ndarray) -> np.ndarray:
    """Rigid transforms of every component at every sample.

    Args:
        linkage: the design (x̄ is the reference pose).
        positions: joint positions, shape B + (n, J, 2) (e.g. `Motion.positions`).
    Returns:
        Affine matrices T, shape B + (n, C, 2, 3), components in `linkage.components`
        order, such that x = T[..., :2] @ x̄ + T[..., 2] maps a point of the component in
        the initial configuration to its place at that sample.
    """
    pairs = frame_joints(linkage)
    i = np.array([p[0] for p in pairs.values()])
    j = np.array([p[1] for p in pairs.values()])
    xb = linkage.initial
    w = (xb[j, 0] - xb[i, 0]) + 1j * (xb[j, 1] - xb[i, 1])  # (C,)
    z = (positions[..., j, 0] - positions[..., i, 0]) + 1j * (
        positions[..., j, 1] - positions[..., i, 1]
    )  # B + (n, C)
    rot = z / w
    rot = rot / np.abs(rot)
    c, s = rot.real, rot.imag
    T = np.empty(positions.shape[:-2] + (len(pairs), 2, 3))
    T[..., 0, 0], T[..., 0, 1] = c, -s
    T[..., 1, 0], T[..., 1, 1] = s, c
    xi = positions[..., i, :]  # B + (n, C, 2)
    T[..., 0, 2] = xi[..., 0] - (c * xb[i, 0] - s * xb[i, 1])
    T[..., 1, 2] = xi[..., 1] - (s * xb[i, 0] + c * xb[i, 1])
    return T


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Convex hull of 2D points (Andrew's monotone chain), counter-clockwise, shape (H, 2).
    Collinear input gives its two extreme points."""
    p = np.unique(np.asarray(points, dtype=float), axis=0)
    if len(p) <= 2:
        return p
    p = p[np.lexsort((p[:, 1], p[:, 0]))]

    def half(seq):
        out: list[np.ndarray] = []
        for q in seq:
            while len(out) >= 2:
                a, b = out[-2], out[-1]
                if (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0]) > 1e-12:
                    break
                out.pop()
            out.append(q)
        return out

    lower, upper = half(p), half(p[::-1])
    return np.array(lower[:-1] + upper[:-1])


# -- footprints ------------------------------------------------------------------------
#
# Every fabricated part is a convex "core" (a point, a segment or a convex polygon whose
# vertices are joints) grown by a radius r (a Minkowski sum with a disc):
#   bar:   the segment between its two joints, r = bar_width / 2 (a capsule);
#   plate: the convex hull of its joints,       r = bar_width / 2 (a rounded hull);
#   pin:   the joint itself,                    r = (pin_diameter + clearance) / 2.
# A rigid part keeps the same hull joints in the same counter-clockwise order in every
# pose, so placed cores are just `positions[..., hull_joints(...), :]`.


def footprint_radius(linkage: Linkage) -> float:
    """Growth r of bar and plate footprints: bar_width / 2 (mm)."""
    return 0.5 * linkage.fabrication.bar_width


def pin_radius(linkage: Linkage) -> float:
    """Radius of a pin's footprint disc: (pin_diameter + clearance) / 2 (mm)."""
    return 0.5 * linkage.fabrication.hole_diameter


def hull_joints(linkage: Linkage, component: str) -> np.ndarray:
    """Indices of the joints of `component` on its convex hull, counter-clockwise in x̄.

    Returns:
        Joint indices, shape (H,): H = 2 for a bar or a plate whose joints are collinear
        (its two extreme joints), H >= 3 for a proper plate (joints strictly inside the
        hull or on a hull edge are left out).
    Raises:
        DesignError: unknown component.
    """
    try:
        c = linkage.components[component]
    except KeyError:
        raise DesignError(f"{linkage.source}: unknown component '{component}'") from None
    idx = np.array([linkage.joint_index(j) for j in c.joints])
    hull = convex_hull(linkage.initial[idx])
    # map hull vertices back to joint indices (joints of a component never coincide)
    d = np.linalg.norm(hull[:, None, :] - linkage.initial[idx][None, :, :], axis=-1)
    return idx[np.argmin(d, axis=1)]


def placed_hull(linkage: Linkage, component: str, positions: np.ndarray) -> np.ndarray:
    """The core polygon of `component` in every pose.

    Args:
        positions: joint positions, shape B + (n, J, 2) (or (J, 2) for one pose).
    Returns:
        Hull vertices, shape B + (n, H, 2), counter-clockwise (see `hull_joints`).
    """
    return np.asarray(positions)[..., hull_joints(linkage, component), :]


def rounded_outline(
    vertices: np.ndarray, r: float, arc_segments: int = 16, *, outer: bool = False
) -> np.ndarray:
    """Outline of conv(vertices) grown by r (a rounded convex hull; a capsule for two
    points, a circle for one), as a polygon.

    Args:
        vertices: points, shape (H, 2), any order (the hull is taken).
        r: growth radius, > 0.
        arc_segments: segments per full turn of the rounded corners (>= 3).
        outer: False puts every outline vertex on the true boundary (the polygon lies
            inside the true shape, by at most r·(1 − cos(π/arc_segments))); True scales
            the arcs so that the polygon contains the true shape (for conservative tests).
    Returns:
        Closed polygon, shape (M, 2), counter-clockwise, first vertex not repeated.
    """
    hull = convex_hull(vertices)
    m = max(3, int(arc_segments))
    rr = r / np.cos(np.pi / m) if outer else r
    if len(hull) == 1:
        t = 2 * np.pi * np.arange(m) / m
        return hull[0] + rr * np.stack([np.cos(t), np.sin(t)], -1)
    pts: list[np.ndarray] = []
    H = len(hull)
    for i in range(H):
        prev, cur, nxt = hull[i - 1], hull[i], hull[(i + 1) % H]
        # outward normals of the edges (prev, cur) and (cur, nxt) of a ccw polygon
        e0, e1 = cur - prev, nxt - cur
        a0 = np.arctan2(-e0[0], e0[1])  # angle of normal (e_y, -e_x)
        a1 = np.arctan2(-e1[0], e1[1])
        if H == 2:
            a0 = a1 - np.pi  # a capsule: each end is a half circle
        sweep = (a1 - a0) % (2 * np.pi)
        k = max(1, int(np.ceil(sweep / (2 * np.pi) * m)))
        t = a0 + sweep * np.arange(k + 1) / k
        pts.append(cur + rr * np.stack([np.cos(t), np.sin(t)], -1))
    out = np.concatenate(pts)
    keep = np.ones(len(out), bool)  # drop consecutive duplicates (zero-length edges)
    keep[1:] = np.linalg.norm(np.diff(out, axis=0), axis=1) > 1e-12 * max(1.0, r)
    out = out[keep]
    if np.linalg.norm(out[0] - out[-1]) <= 1e-12 * max(1.0, r):
        out = out[:-1]
    return out


def footprint_outline(
    linkage: Linkage,
    component: str,
    r: float | None = None,
    *,
    positions: np.ndarray | None = None,
    arc_segments: int = 32,
    outer: bool = False,
) -> np.ndarray:
    """The footprint of `component` in the plane as fabricated (for CAD and plots).

    Args:
        linkage: the design.
        component: component name.
        r: growth radius (default `footprint_radius(linkage)` = bar_width / 2).
        positions: one pose, shape (J, 2) (default x̄, the initial configuration).
        arc_segments, outer: see `rounded_outline`.
    Returns:
        Closed polygon, shape (M, 2), counter-clockwise, first vertex not repeated.
    """
    pos = linkage.initial if positions is None else np.asarray(positions, float)
    rad = footprint_radius(linkage) if r is None else float(r)
    return rounded_outline(placed_hull(linkage, component, pos), rad, arc_segments, outer=outer)


# -- vectorised distances ---------------------------------------------------------------


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p to segments [a, b], broadcasting.

    Args:
        p, a, b: shapes broadcastable to S + (2,) (a == b is a point).
    Returns:
        Distances, shape S.
    """
    p, a, b = (np.asarray(v, float) for v in (p, a, b))
    return _to_edge(p[..., 0] - a[..., 0], p[..., 1] - a[..., 1], b[..., 0] - a[..., 0],
                    b[..., 1] - a[..., 1])


def segment_distance(
    a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray
) -> np.ndarray:
    """Distance between segments [a0, a1] and [b0, b1], broadcasting (0 if they cross).

    Args:
        a0, a1, b0, b1: shapes broadcastable to S + (2,); degenerate segments are points.
    Returns:
        Distances, shape S.
    """
    d = np.minimum(
        np.minimum(point_segment_distance(a0, b0, b1), point_segment_distance(a1, b0, b1)),
        np.minimum(point_segment_distance(b0, a0, a1), point_segment_distance(b1, a0, a1)),
    )
    ea, eb = a1 - a0, b1 - b0
    o1, o2 = _cross(ea, b0 - a0), _cross(ea, b1 - a0)
    o3, o4 = _cross(eb, a0 - b0), _cross(eb, a1 - b0)
    crossing = (o1 * o2 < 0) & (o3 * o4 < 0)
    return np.where(crossing, 0.0, d)


def _inside(poly: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Whether points q (S + (2,)) lie in the convex polygons poly (S + (H, 2), either
    orientation); False for polygons of zero area (points, segments)."""
    e = np.roll(poly, -1, axis=-2) - poly
    c = _cross(e, q[..., None, :] - poly)
    area = 0.5 * np.sum(_cross(poly, np.roll(poly, -1, axis=-2)), axis=-1)
    scale = np.max(np.abs(poly), axis=(-2, -1)) + 1.0
    c = c * np.sign(area)[..., None]
    return np.all(c >= 0, axis=-1) & (np.abs(area) > 1e-12 * scale * scale)


def polygon_distance(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Distance between convex polygons (0 where they intersect or one contains the
    other), vectorised: two disjoint polygons are closest between a vertex of one and an
    edge of the other, so the distance is the least vertex–edge distance both ways;
    they meet where an edge of one crosses an edge of the other, or one contains the
    other (each vertex–edge and edge–edge test once, over (Hp, Hq) matrices).

    Args:
        P: vertices of a convex polygon in order (either orientation), shape
            S + (Hp, 2); Hp = 1 is a point, Hp = 2 a segment. Repeating a vertex
            (padding, e.g. a segment as (a, b, b, b)) is allowed.
        Q: vertices, shape S + (Hq, 2), the same conventions (S broadcasts).
    Returns:
        Distances, shape S.
    """
    P = np.asarray(P, float)
    Q = np.asarray(Q, float)
    px, py = P[..., :, None, 0], P[..., :, None, 1]  # S + (Hp, 1)
    qx, qy = Q[..., None, :, 0], Q[..., None, :, 1]  # S + (1, Hq)
    ex, ey = np.roll(px, -1, axis=-2) - px, np.roll(py, -1, axis=-2) - py  # P's edges
    fx, fy = np.roll(qx, -1, axis=-1) - qx, np.roll(qy, -1, axis=-1) - qy  # Q's edges
    dx, dy = qx - px, qy - py  # Q_j − P_i, S + (Hp, Hq)
    d = np.minimum(_to_edge(-dx, -dy, fx, fy).min(axis=(-2, -1)),  # P_i to Q's edge j
                   _to_edge(dx, dy, ex, ey).min(axis=(-2, -1)))  # Q_j to P's edge i
    c1 = ex * dy - ey * dx  # side of Q_j from P's edge i
    c3 = fx * dy - fy * dx  # −(side of P_i from Q's edge j)
    c2, c4 = np.roll(c1, -1, axis=-1), np.roll(c3, -1, axis=-2)  # Q_j+1, P_i+1
    crossing = np.any((c1 * c2 < 0) & (c3 * c4 < 0), axis=(-2, -1))
    inside = _inside(P, Q[..., 0, :]) | _inside(Q, P[..., 0, :])
    return np.where(crossing | inside, 0.0, d)


def _to_edge(vx, vy, ex, ey):
    """Distance from a point at offset v from an edge's start to the edge e (arrays that
    broadcast; e = 0 is a point)."""
    den = ex * ex + ey * ey
    t = vx * ex + vy * ey
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(den > 0, np.clip(t / den, 0.0, 1.0), 0.0)
    return np.hypot(vx - t * ex, vy - t * ey)


def footprint_distance(P: np.ndarray, rp: float, Q: np.ndarray, rq: float) -> np.ndarray:
    """Signed clearance between rounded convex footprints conv(P) ⊕ D(rp) and
    conv(Q) ⊕ D(rq): `polygon_distance(P, Q) − rp − rq`, shape S. Negative means the
    footprints overlap (by at least −clearance); where the cores intersect it is
    −(rp + rq)."""
    return polygon_distance(P, Q) - rp - rq


def max_displacement(V0: np.ndarray, V1: np.ndarray) -> np.ndarray:
    """Largest distance any point of a rigid convex core moves between two poses.

    The displacement of a point x̄ of a rigid body, (R1 − R0) x̄ + (t1 − t0), is affine
    in x̄, so its norm is convex and its maximum over the convex core is attained at a
    hull vertex: this is exact, not a bound. Growth by a disc is rotation invariant, so
    the same number bounds how far the rounded footprint moves (as a set).

    Args:
        V0, V1: the core's hull vertices in two poses, shapes S + (H, 2).
    Returns:
        max_h |V1[h] − V0[h]|, shape S.
    """
    return np.max(np.linalg.norm(np.asarray(V1) - np.asarray(V0), axis=-1), axis=-1)


def bounding_boxes(V: np.ndarray, r: float | np.ndarray = 0.0) -> np.ndarray:
    """Axis-aligned boxes of point sets grown by r.

    Args:
        V: points, shape S + (H, 2); r: growth, broadcastable to S.
    Returns:
        Boxes (xmin, ymin, xmax, ymax), shape S + (4,).
    """
    r = np.asarray(r, float)[..., None]
    lo = np.min(V, axis=-2) - r
    hi = np.max(V, axis=-2) + r
    return np.concatenate([lo, hi], axis=-1)


def box_gap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distance between axis-aligned boxes (0 where they overlap), a lower
    bound of the distance between anything inside them.

    Args:
        a, b: boxes (xmin, ymin, xmax, ymax), shapes broadcastable to S + (4,).
    Returns:
        Gaps, shape S.
    """
    dx = np.maximum(0.0, np.maximum(a[..., 0] - b[..., 2], b[..., 0] - a[..., 2]))
    dy = np.maximum(0.0, np.maximum(a[..., 1] - b[..., 3], b[..., 1] - a[..., 3]))
    return np.hypot(dx, dy)
