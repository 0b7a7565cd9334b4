"""Exact part outlines: a `Profile` is the convex hull of K points grown by a radius
(lines and arcs), minus its `Hole`s (round, D-shaped or double-D). The same Profile gives
the build123d solid, the laser cut (grown by kerf/2) and the DXF/SVG drawing, so every
file describes one geometry."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from linkfab.errors import DesignError
from linkfab.model.design import MIN_WEB
from linkfab.model.geometry import convex_hull, point_segment_distance

# -- 2D geometry: holes and exact rounded-hull profiles -----------------------------------


@dataclass(frozen=True)
class Hole:
    """A through hole of a flat part, in the part's plane coordinates.

    Attributes:
        center: (x, y) in mm.
        diameter: mm (pin_diameter + clearance for pins, shafts and mounts).
        kind: "pin" (a pivot), "shaft" (the D-shaped motor-shaft hole of a crank),
            "mount" (a mounting hole of a frame) or "tool" (a pen's hole at a trace point).
        joint: the joint at the hole (None for mounting holes).
        flat: shaft holes only: distance of the D flat from the centre (mm).
        flat_angle: shaft holes only: direction of the flat's outward normal (radians).
    """

    center: tuple[float, float]
    diameter: float
    kind: str = "pin"
    joint: str | None = None
    flat: float | None = None
    flat_angle: float = 0.0

    @property
    def radius(self) -> float:
        return self.diameter / 2.0

    @property
    def area(self) -> float:
        r = self.radius
        if self.flat is None:
            return math.pi * r * r
        f = self.flat
        return math.pi * r * r - (r * r * math.acos(f / r) - f * math.sqrt(r * r - f * f))

    def flat_ends(self) -> tuple[np.ndarray, np.ndarray]:
        """Shaft holes: the two ends of the flat, counter-clockwise order of the arc
        (the arc runs the long way from the first to the second), each shape (2,)."""
        assert self.flat is not None
        half = math.acos(self.flat / self.radius)
        c = np.asarray(self.center)
        a0, a1 = self.flat_angle + half, self.flat_angle - half + 2 * math.pi
        return (
            c + self.radius * np.array([math.cos(a0), math.sin(a0)]),
            c + self.radius * np.array([math.cos(a1), math.sin(a1)]),
        )

    def offset(self, d: float, where: str = "") -> Hole:
        """The hole with its boundary moved by d into the material (d > 0 shrinks it).
        `where` ("<file>: part 'x'") starts the message of the error a closing hole
        raises."""
        if self.radius - d <= 0 or (self.flat is not None and self.flat - d <= 0):
            what = "D-shaped motor-shaft hole" if self.flat is not None else "hole"
            size = (f"its flat is {self.flat:g} mm from the centre" if self.flat is not None
                    else f"its diameter is {self.diameter:g} mm")
            raise DesignError(f"{where + ': ' if where else ''}a kerf of {2 * d:g} mm closes "
                              f"the {what} at {self._where()} ({size}; the kerf must be less "
                              f"than {2 * (self.flat if self.flat is not None else self.radius):g}"
                              " mm)")
        flat = None if self.flat is None else self.flat - d
        return replace(self, diameter=self.diameter - 2 * d, flat=flat)

    def transformed(self, angle: float, shift: Sequence[float]) -> Hole:
        """The hole rotated by `angle` (radians) about the origin, then moved by `shift`."""
        c, s = math.cos(angle), math.sin(angle)
        x, y = self.center
        center = (c * x - s * y + shift[0], s * x + c * y + shift[1])
        return replace(self, center=center, flat_angle=self.flat_angle + angle)

    def _where(self) -> str:
        return (
            f"joint '{self.joint}'"
            if self.joint
            else f"({self.center[0]:.2f}, {self.center[1]:.2f})"
        )


@dataclass(frozen=True)
class Arc:
    """A counter-clockwise circular arc from angle a0 over `sweep` radians (> 0)."""

    center: tuple[float, float]
    radius: float
    a0: float
    sweep: float

    def point(self, t: float) -> np.ndarray:
        a = self.a0 + t * self.sweep
        return np.array(self.center) + self.radius * np.array([math.cos(a), math.sin(a)])


@dataclass(frozen=True)
class Line:
    start: tuple[float, float]
    end: tuple[float, float]


@dataclass(frozen=True, eq=False)
class Profile:
    """A flat part in its plane: the convex hull of `points` grown by `radius`, minus holes.

    Attributes:
        points: hull vertices, counter-clockwise, shape (K, 2), K >= 1 (K = 1: a disc,
            K = 2: a stadium).
        radius: growth radius (bar_width / 2 for parts), mm.
        holes: the through holes.
        where: what the profile is, for error messages ("<design file>: part 'crank'").
    """

    points: np.ndarray
    radius: float
    holes: tuple[Hole, ...] = ()
    where: str = ""

    @staticmethod
    def around(points: np.ndarray, radius: float, holes: Sequence[Hole] = (),
               where: str = "") -> Profile:
        """The rounded hull of any points, shape (P, 2)."""
        return Profile(
            convex_hull(np.asarray(points, dtype=float).reshape(-1, 2)), radius, tuple(holes),
            where,
        )

    # -- queries ------------------------------------------------------------------------
    def segments(self) -> list[Arc | Line]:
        """The outline, counter-clockwise: for each hull vertex an arc, then the tangent
        line to the next vertex's arc (no line for K = 1, a full-circle arc)."""
        P, r, K = np.asarray(self.points, float), self.radius, len(self.points)
        if K == 1:
            return [Arc((float(P[0, 0]), float(P[0, 1])), r, 0.0, 2 * math.pi)]
        d = np.roll(P, -1, axis=0) - P  # edge i: P[i] -> P[i+1]
        out_angle = np.arctan2(-d[:, 0], d[:, 1])  # outward normal (dy, -dx) of edge i
        turn = (out_angle - np.roll(out_angle, 1)) % (2 * math.pi)
        flat = (turn < 1e-9) | (turn > 2 * math.pi - 1e-9)  # a vertex on a straight edge
        if flat.any() and (~flat).sum() >= 2:  # (no arc of zero sweep: the kernel refuses it)
            P, K = P[~flat], int((~flat).sum())
            d = np.roll(P, -1, axis=0) - P
            out_angle = np.arctan2(-d[:, 0], d[:, 1])
        segs: list[Arc | Line] = []
        for i in range(K):
            a_in = out_angle[i - 1]  # normal of the edge arriving at vertex i
            sweep = (out_angle[i] - a_in) % (2 * math.pi)
            c = (float(P[i, 0]), float(P[i, 1]))
            arc = Arc(c, r, float(a_in), float(sweep))
            segs.append(arc)
            nxt = P[(i + 1) % K] + r * np.array([math.cos(out_angle[i]), math.sin(out_angle[i])])
            segs.append(Line(tuple(arc.point(1.0)), (float(nxt[0]), float(nxt[1]))))
        return segs

    @property
    def area(self) -> float:
        """Exact area in mm² (hull + perimeter·r + πr², minus the holes)."""
        P, r = np.asarray(self.points, float), self.radius
        x, y = P[:, 0], P[:, 1]
        hull = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
        per = float(np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1).sum()) if len(P) > 1 else 0.0
        return hull + per * r + math.pi * r * r - sum(h.area for h in self.holes)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the outline."""
        P, r = np.asarray(self.points, float), self.radius
        lo, hi = P.min(axis=0) - r, P.max(axis=0) + r
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def contains(self, q: Sequence[float], margin: float = 0.0) -> bool:
        """Whether point q lies inside the outline by at least `margin`."""
        return self.boundary_distance(q) >= margin

    def boundary_distance(self, q: Sequence[float]) -> float:
        """Signed distance of point q to the outline (positive inside)."""
        return self.radius - _hull_distance(np.asarray(self.points, float), np.asarray(q, float))

    def check_web(self) -> None:
        """Refuse holes that overlap or leave less than MIN_WEB of material between them,
        naming the part (`where`) and the two holes."""
        hs = self.holes
        for a in range(len(hs)):
            for b in range(a + 1, len(hs)):
                d = math.dist(hs[a].center, hs[b].center)
                need = hs[a].radius + hs[b].radius + MIN_WEB
                if d < need:
                    def what(h: Hole) -> str:
                        return f"joint '{h.joint}'" if h.joint else "a mounting hole"

                    raise DesignError(
                        f"{self.where + ': ' if self.where else ''}the holes at {what(hs[a])} "
                        f"and {what(hs[b])} are {d:.2f} mm apart; holes of "
                        f"{hs[a].diameter:g} mm need at least {need:.2f} mm")

    # -- transforms ---------------------------------------------------------------------
    def offset(self, d: float) -> Profile:
        """The cut for a laser of kerf 2d: the outline grown by d, the holes shrunk by d."""
        return Profile(self.points, self.radius + d,
                       tuple(h.offset(d, self.where) for h in self.holes), self.where)

    def transformed(self, angle: float, shift: Sequence[float]) -> Profile:
        """Rotated by `angle` (radians) about the origin, then moved by `shift` (x, y)."""
        c, s = math.cos(angle), math.sin(angle)
        R = np.array([[c, -s], [s, c]])
        pts = np.asarray(self.points, float) @ R.T + np.asarray(shift, float)
        return Profile(pts, self.radius, tuple(h.transformed(angle, shift) for h in self.holes),
                       self.where)

    # -- build123d ----------------------------------------------------------------------
    def face(self) -> Any:
        """The profile as a build123d Face at z = 0, holes cut in one batch."""
        import build123d as bd

        outer = bd.Face(_wire(self.segments()))
        if not self.holes:
            return outer
        cut = outer - [_hole_face(h) for h in self.holes]
        faces = cut.faces()
        if len(faces) != 1:  # (design.py refuses rims and webs that could do it)
            rim = self.radius - max(h.radius for h in self.holes)
            raise DesignError(
                f"{self.where + ': ' if self.where else ''}the holes split the part into "
                f"{len(faces)} pieces (the rim around its holes is {rim:.3g} mm; holes must "
                f"keep {MIN_WEB:g} mm of material from each other and from the outline)"
            )
        return faces[0]


def _hull_distance(P: np.ndarray, q: np.ndarray) -> float:
    """Signed distance from q to the convex polygon P (K, 2) ccw: > 0 outside, < 0 inside
    (for K <= 2 the polygon is a point or a segment, and inside distances are 0)."""
    K = len(P)
    if K == 1:
        return float(np.linalg.norm(q - P[0]))
    A, B = P, np.roll(P, -1, axis=0)
    AB = B - A
    dist = float(np.min(point_segment_distance(q, A, B)))
    if K >= 3:
        cross = AB[:, 0] * (q[1] - A[:, 1]) - AB[:, 1] * (q[0] - A[:, 0])
        if np.all(cross >= 0):
            return -dist
    return dist


def _wire(segs: Sequence[Arc | Line]) -> Any:
    import build123d as bd

    edges = []
    for s in segs:
        if isinstance(s, Line):
            edges.append(bd.Edge.make_line(bd.Vector(*s.start), bd.Vector(*s.end)))
        elif s.sweep >= 2 * math.pi - 1e-12:
            plane = bd.Plane.XY.move(bd.Location((s.center[0], s.center[1], 0)))
            edges.append(bd.Edge.make_circle(s.radius, plane))
        else:
            p = [bd.Vector(*s.point(t)) for t in (0.0, 0.5, 1.0)]
            edges.append(bd.Edge.make_three_point_arc(*p))
    return bd.Wire(edges)


def _hole_face(h: Hole) -> Any:
    import build123d as bd

    if h.flat is None:
        return bd.Pos(h.center[0], h.center[1]) * bd.Circle(h.radius)
    return bd.Face(_wire(hole_segments(h)))


def hole_segments(h: Hole) -> list[Arc | Line]:
    """A hole's boundary: one full circle, or (shaft) the long arc and the flat."""
    if h.flat is None:
        return [Arc(h.center, h.radius, 0.0, 2 * math.pi)]
    half = math.acos(h.flat / h.radius)
    arc = Arc(h.center, h.radius, h.flat_angle + half, 2 * math.pi - 2 * half)
    p0, p1 = arc.point(0.0), arc.point(1.0)
    return [arc, Line((float(p1[0]), float(p1[1])), (float(p0[0]), float(p0[1])))]


