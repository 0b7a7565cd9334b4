"""Tests of linkfab.geometry against independent computations (dense sampling of the
shapes, closed forms)."""

import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import Delaunay

import linkfab
from linkfab.model import geometry as geo

ROOT = Path(__file__).resolve().parents[1]
JANSEN = (ROOT / "designs" / "jansen-leg.toml").read_text()  # the bundled leg


def dense_segment(a, b, k=400):
    t = np.linspace(0, 1, k)[:, None]
    return a + t * (b - a)


def dense_polygon_boundary(P, k=200):
    P = np.asarray(P, float)
    if len(P) == 1:
        return P
    return np.concatenate([dense_segment(P[i], P[(i + 1) % len(P)], k) for i in range(len(P))])


def test_point_segment_distance_matches_dense_sampling():
    rng = np.random.default_rng(1)
    for _ in range(50):
        p, a, b = rng.normal(0, 10, (3, 2))
        ref = np.min(np.linalg.norm(dense_segment(a, b, 20001) - p, axis=1))
        assert geo.point_segment_distance(p, a, b) == pytest.approx(ref, abs=2e-3)
    # degenerate segment is a point; broadcasting over S
    assert geo.point_segment_distance(np.array([3.0, 4.0]), np.zeros(2), np.zeros(2)) == 5.0
    P = rng.normal(0, 1, (7, 5, 2))
    assert geo.point_segment_distance(P, np.zeros(2), np.ones(2)).shape == (7, 5)


def test_segment_distance_crossing_parallel_and_apart():
    z = np.zeros(2)
    # crossing diagonals of a square: 0
    d = geo.segment_distance(z, np.array([2.0, 2.0]), np.array([0.0, 2.0]), np.array([2.0, 0.0]))
    assert d == 0.0
    # parallel at distance 3
    d = geo.segment_distance(z, np.array([5.0, 0]), np.array([1.0, 3.0]), np.array([4.0, 3.0]))
    assert d == pytest.approx(3.0)
    # collinear, apart by 2
    d = geo.segment_distance(z, np.array([1.0, 0]), np.array([3.0, 0.0]), np.array([4.0, 0.0]))
    assert d == pytest.approx(2.0)
    rng = np.random.default_rng(2)
    a0, a1, b0, b1 = rng.normal(0, 5, (4, 200, 2))
    d = geo.segment_distance(a0, a1, b0, b1)
    for i in range(0, 200, 20):
        pa, pb = dense_segment(a0[i], a1[i], 1500), dense_segment(b0[i], b1[i], 1500)
        ref = np.min(np.linalg.norm(pa[:, None] - pb[None], axis=-1))
        assert d[i] == pytest.approx(ref, abs=2e-2)


def _hull_ccw(P):
    return geo.convex_hull(P)


def test_polygon_distance_against_dense_boundaries_and_containment():
    rng = np.random.default_rng(3)
    hits = 0
    for trial in range(40):
        P = _hull_ccw(rng.normal(0, 5, (rng.integers(1, 6), 2)))
        Q = _hull_ccw(rng.normal(0, 5, (rng.integers(1, 6), 2)) + rng.normal(0, 8, 2))
        d = geo.polygon_distance(P, Q)
        bp, bq = dense_polygon_boundary(P), dense_polygon_boundary(Q)
        ref = np.min(np.linalg.norm(bp[:, None] - bq[None], axis=-1))
        if d > 0:
            assert d == pytest.approx(ref, abs=0.05)
        else:  # the boundaries meet, or one polygon contains the other
            inside = (len(P) >= 3 and Delaunay(P).find_simplex(Q[:1])[0] >= 0) or (
                len(Q) >= 3 and Delaunay(Q).find_simplex(P[:1])[0] >= 0
            )
            assert ref < 0.05 or inside
        hits += d == 0
    assert 3 <= hits <= 37  # both cases were exercised
    # containment without crossing edges: a small triangle inside a big one
    big = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    small = np.array([[1.0, 1.0], [2.0, 1.0], [1.0, 2.0]])
    assert geo.polygon_distance(big, small) == 0.0
    assert geo.polygon_distance(small, big) == 0.0
    assert geo.polygon_distance(big[::-1], small[::-1]) == 0.0  # clockwise too
    # a segment inside a triangle, a point inside a triangle
    assert geo.polygon_distance(big, np.array([[1.0, 1.0], [3.0, 2.0]])) == 0.0
    assert geo.polygon_distance(np.array([[2.0, 2.0]]), big) == 0.0
    # padded (repeated vertex) polygons give the same distance; segments never "contain"
    seg = np.array([[20.0, 0.0], [30.0, 0.0]])
    padded = np.array([[20.0, 0.0], [30.0, 0.0], [30.0, 0.0]])
    pt = np.array([[25.0, 0.0], [25.0, 0.0], [25.0, 0.0]])
    assert geo.polygon_distance(seg, big) == pytest.approx(10.0)
    assert geo.polygon_distance(padded, big) == pytest.approx(10.0)
    assert geo.polygon_distance(padded, np.array([[25.0, 3.0]])) == pytest.approx(3.0)
    assert geo.polygon_distance(pt, np.array([[25.0, 3.0]])) == pytest.approx(3.0)
    # vectorised over a leading axis
    S = np.stack([big + [k, 0.0] for k in range(5)])
    d = geo.polygon_distance(S, seg)
    assert d.shape == (5,)
    assert np.allclose(d, [10.0, 9.0, 8.0, 7.0, 6.0])
    assert geo.footprint_distance(seg, 2.0, big, 1.0) == pytest.approx(7.0)


def test_rounded_outline_area_and_distance_to_core():
    P = np.array([[0.0, 0.0], [30.0, 0.0], [10.0, 20.0]])
    r = 4.0
    out = geo.rounded_outline(P, r, arc_segments=720)
    x, y = out[:, 0], out[:, 1]
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    hull_area = 300.0
    perim = 30 + np.hypot(20, 20) + np.hypot(10, 20)
    assert area > 0  # counter-clockwise
    assert area == pytest.approx(hull_area + perim * r + np.pi * r * r, rel=1e-4)
    # every outline vertex lies on the true boundary: at distance r from the core
    d = geo.polygon_distance(P[None], out[:, None, :])
    assert np.allclose(d, r, atol=1e-9)
    # capsule of two points and a circle of one point
    cap = geo.rounded_outline(np.array([[0.0, 0.0], [10.0, 0.0]]), 2.0, arc_segments=400)
    xa, ya = cap[:, 0], cap[:, 1]
    a = 0.5 * np.sum(xa * np.roll(ya, -1) - np.roll(xa, -1) * ya)
    assert a == pytest.approx(10 * 4 + np.pi * 4, rel=1e-4)
    circ = geo.rounded_outline(np.array([[1.0, 1.0]]), 3.0, arc_segments=12)
    assert circ.shape == (12, 2)
    assert np.allclose(np.linalg.norm(circ - 1.0, axis=1), 3.0)


def test_rounded_outline_outer_contains_true_shape():
    P = np.array([[0.0, 0.0], [30.0, 0.0], [10.0, 20.0]])
    out = geo.rounded_outline(P, 4.0, arc_segments=8, outer=True)
    # points on the true boundary (distance exactly 4 from the core) are inside `out`
    t = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    pts = []
    for v in P:
        ring = v + 4.0 * np.stack([np.cos(t), np.sin(t)], -1)
        d = geo.polygon_distance(P[None], ring[:, None, :])
        pts.append(ring[np.isclose(d, 4.0, atol=1e-9)])
    pts = np.concatenate(pts)
    e = np.roll(out, -1, axis=0) - out
    cross = e[None, :, 0] * (pts[:, None, 1] - out[None, :, 1]) - e[None, :, 1] * (
        pts[:, None, 0] - out[None, :, 0]
    )
    assert np.all(cross >= -1e-9)


def test_hull_joints_and_outline_of_components():
    text = JANSEN.replace('joints = ["F", "D", "G"]', 'joints = ["F", "D", "G", "X"]')
    text = re.sub(r"(\nG = \[[^\n]*\])", r"\1\nX = [-45.0, -50.0]", text, count=1)
    lk = linkfab.loads(text)
    assert "X" in lk.joint_names
    h = geo.hull_joints(lk, "foot")  # X lies inside triangle F, D, G
    names = [lk.joint_names[i] for i in h]
    assert sorted(names) == ["D", "F", "G"]
    V = lk.initial[h]
    area = 0.5 * np.sum(V[:, 0] * np.roll(V[:, 1], -1) - np.roll(V[:, 0], -1) * V[:, 1])
    assert area > 0
    assert len(geo.hull_joints(lk, "crank")) == 2
    with pytest.raises(linkfab.DesignError, match="unknown component 'nope'"):
        geo.hull_joints(lk, "nope")
    out = geo.footprint_outline(lk, "crank", arc_segments=64)
    # a capsule of width bar_width = 8 around O-A (length 15)
    d = geo.point_segment_distance(out, lk.initial[lk.joint_index("O")], lk.initial[lk.joint_index("A")])
    assert np.allclose(d, 4.0)


def test_component_frames_reproduce_every_joint():
    lk = linkfab.loads(JANSEN)
    m = linkfab.simulate(lk, samples=60)
    T = geo.component_frames(lk, m.positions)
    assert T.shape == (60, len(lk.components), 2, 3)
    for ci, c in enumerate(lk.components.values()):
        for j in c.joints:
            k = lk.joint_index(j)
            x = np.einsum("nab,b->na", T[:, ci, :, :2], lk.initial[k]) + T[:, ci, :, 2]
            assert np.allclose(x, m.positions[:, k], atol=1e-9)
        R = T[:, ci, :, :2]
        assert np.allclose(np.einsum("nab,nac->nbc", R, R), np.eye(2), atol=1e-12)


def test_max_displacement_is_the_max_over_the_whole_rigid_core():
    lk = linkfab.loads(JANSEN)
    m = linkfab.simulate(lk, samples=36)
    T = geo.component_frames(lk, m.positions)
    ci = list(lk.components).index("upper")
    h = geo.hull_joints(lk, "upper")
    V = m.positions[:, h]
    rho = geo.max_displacement(V[:-1], V[1:])
    # dense points inside the core, moved rigidly
    rng = np.random.default_rng(4)
    w = rng.dirichlet(np.ones(3), 4000)
    xb = w @ lk.initial[h]
    x = np.einsum("nab,pb->npa", T[:, ci, :, :2], xb) + T[:, ci, None, :, 2]
    dense = np.max(np.linalg.norm(x[1:] - x[:-1], axis=-1), axis=1)
    assert np.all(dense <= rho + 1e-9)
    assert np.allclose(dense, rho, rtol=0.02)


def test_bounding_boxes_and_gap():
    V = np.array([[[0.0, 0.0], [2.0, 1.0]], [[5.0, 5.0], [6.0, 7.0]]])
    bb = geo.bounding_boxes(V, 0.5)
    assert np.allclose(bb, [[-0.5, -0.5, 2.5, 1.5], [4.5, 4.5, 6.5, 7.5]])
    assert geo.box_gap(bb[0], bb[1]) == pytest.approx(np.hypot(2.0, 3.0))
    assert geo.box_gap(bb[0], bb[0]) == 0.0
    assert geo.footprint_radius(linkfab.loads(JANSEN)) == 4.0
    assert geo.pin_radius(linkfab.loads(JANSEN)) == pytest.approx(1.6)
